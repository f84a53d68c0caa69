//! Learned segment descriptors run with ONNX Runtime (`ort`, library loaded at run time).
//!
//! A model takes `voxels` (`B × 1 × nz × ny × nx` f32, see [`super::voxel`]) and `scales`
//! (`B × 3` or `B × 5` f32, [`ScaleInputs`]) and returns `descriptor` (`B × dim` f32), with
//! a dynamic batch axis. Its ONNX `metadata_props` must name it: `oneshot.model_id` (e.g.
//! `edge-v4`), `oneshot.descriptor_dim` and `oneshot.grid` (`NXxNYxNZ`); a model whose
//! `scales` input has width 5 must also say `oneshot.scales` =
//! `extent_x,extent_y,extent_z,z_min_m,z_max_m` (width 3 may say
//! `extent_x,extent_y,extent_z` or nothing). All are checked against the session's inputs
//! and outputs and the voxel grid at load, so a wrong file is an error there and never a
//! wrong descriptor later.
//!
//! The ONNX Runtime library comes from [`OnnxConfig::library_path`], else from
//! `ORT_DYLIB_PATH` (`make ort` installs it under `.ort/lib/`). One ONNX Runtime
//! environment serves the whole process; the first library loaded stays.
//!
//! Buffers: the voxel and scale inputs and the descriptor output (`max_batch` segments
//! each) are allocated once at load, and so are ONNX Runtime tensors over them, one set
//! per batch size (`1..=max_batch`; a tensor is a shape and a pointer, no copy). A run
//! goes through ONNX Runtime's C `Run` with those inputs and the preallocated output, so
//! describing allocates nothing on the Rust side (`ort`'s safe `Session::run` builds its
//! name lists, input wrappers and `SessionOutputs` on the heap every call, ~350
//! allocations a frame). The descriptors are then copied into the caller's `&mut [f32]`
//! (`N × dim`). ONNX Runtime's own C++ allocations inside `Run` are not Rust's.

use super::voxel::{DEFAULT_GRID, SCALE_DIMS, ScaleInputs, VoxelError, VoxelGrid, Voxelizer};
use crate::cloud::Point;
use ort::AsPointer;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::sys::{ONNXTensorElementDataType, OrtAllocatorType, OrtMemType, OrtStatusPtr};
use ort::value::{TensorElementType, ValueType};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::ffi::CStr;
use std::path::{Path, PathBuf};
use std::ptr::null_mut;
use std::sync::{Mutex, OnceLock};

/// Input and output names of the models.
pub const INPUT_VOXELS: &str = "voxels";
/// The scale input.
pub const INPUT_SCALES: &str = "scales";
/// The descriptor output.
pub const OUTPUT_DESCRIPTOR: &str = "descriptor";
/// The metadata key naming the values of the `scales` input ([`ScaleInputs::names`]).
pub const META_SCALES: &str = "oneshot.scales";

const INPUT_NAMES: [&CStr; 2] = [c"voxels", c"scales"];
const OUTPUT_NAMES: [&CStr; 1] = [c"descriptor"];

/// An ONNX Runtime status: `Ok` for null, else its message (the status is released).
pub(crate) fn check_status(s: OrtStatusPtr) -> Result<(), String> {
    if s.0.is_null() {
        return Ok(());
    }
    let api = ort::api();
    // SAFETY: a non-null status from the C API; its message is a NUL-terminated string
    // owned by the status, read before the status is released.
    let msg = unsafe { CStr::from_ptr((api.GetErrorMessage)(s.0)) }
        .to_string_lossy()
        .into_owned();
    // SAFETY: released once, not used afterwards.
    unsafe { (api.ReleaseStatus)(s.0) };
    Err(msg)
}

/// ONNX Runtime tensors over a describer's heap buffers, for every batch size `n`
/// (index `n - 1`): one tensor per buffer, in the order given (the model's inputs, then
/// its output), each of shape `[n, sample…]`. Shared by [`OnnxDescriber`] and
/// [`super::fused::FusedDescriber`]. The tensors borrow the buffers (`Vec`s never resized
/// after load, so their addresses are fixed), which ONNX Runtime touches only inside
/// `Run`; so a run allocates nothing on the Rust side.
pub(super) struct BatchTensors {
    memory: *mut ort::sys::OrtMemoryInfo,
    pub(super) values: Vec<Vec<*mut ort::sys::OrtValue>>,
}

// SAFETY: the tensors are plain shape + pointer headers owned by this value (and the
// describer that owns their buffers); they move with it and are used from one thread
// at a time through the describer's `&mut self`.
unsafe impl Send for BatchTensors {}

impl Drop for BatchTensors {
    fn drop(&mut self) {
        let api = ort::api();
        for set in &self.values {
            for &v in set {
                if !v.is_null() {
                    // SAFETY: created by `CreateTensorWithDataAsOrtValue`, released once.
                    unsafe { (api.ReleaseValue)(v) };
                }
            }
        }
        if !self.memory.is_null() {
            // SAFETY: created by `CreateCpuMemoryInfo`, released once, after its tensors.
            unsafe { (api.ReleaseMemoryInfo)(self.memory) };
        }
    }
}

impl BatchTensors {
    /// `buffers`: per tensor, its buffer for `max_batch` samples and the shape of one
    /// sample.
    pub(super) fn new(
        buffers: &mut [(&mut [f32], Vec<i64>)],
        max_batch: usize,
    ) -> Result<Self, String> {
        let api = ort::api();
        let mut t = BatchTensors {
            memory: null_mut(),
            values: Vec::with_capacity(max_batch),
        };
        // SAFETY: a valid out-pointer; the result is released in `Drop`.
        check_status(unsafe {
            (api.CreateCpuMemoryInfo)(
                OrtAllocatorType::OrtArenaAllocator,
                OrtMemType::OrtMemTypeDefault,
                &mut t.memory,
            )
        })?;
        for (buf, sample) in buffers.iter() {
            let per: i64 = sample.iter().product();
            if (buf.len() as i64) < per * max_batch as i64 {
                return Err("tensor buffers smaller than max_batch".into());
            }
        }
        for n in 1..=max_batch {
            let mut set = vec![null_mut(); buffers.len()];
            for ((buf, sample), slot) in buffers.iter_mut().zip(set.iter_mut()) {
                let mut shape = Vec::with_capacity(sample.len() + 1);
                shape.push(n as i64);
                shape.extend_from_slice(sample);
                let len = shape.iter().product::<i64>() as usize;
                // SAFETY: the buffer holds at least `len` f32s (checked above) and
                // outlives the tensor (see the type's comment); `shape` lives through
                // the call, which copies it.
                check_status(unsafe {
                    (api.CreateTensorWithDataAsOrtValue)(
                        t.memory,
                        buf.as_mut_ptr().cast(),
                        len * std::mem::size_of::<f32>(),
                        shape.as_ptr(),
                        shape.len(),
                        ONNXTensorElementDataType::ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT,
                        slot,
                    )
                })?;
            }
            t.values.push(set);
        }
        Ok(t)
    }

    /// Runs `session` on the tensors of batch `n` (`1..=max_batch`): the set's first
    /// `input_names.len()` tensors are the inputs (at most 3), the last one is the output
    /// `descriptor`, written in place into its buffer.
    pub(super) fn run(
        &self,
        session: &Session,
        n: usize,
        input_names: &[&CStr],
    ) -> Result<(), String> {
        let Some(set) = n.checked_sub(1).and_then(|i| self.values.get(i)) else {
            return Err(format!(
                "batch of {n} is not in 1..=max_batch {}",
                self.values.len()
            ));
        };
        let k = input_names.len();
        if k > 3 || set.len() != k + 1 {
            return Err(format!(
                "{k} input names for {} tensors (inputs + output)",
                set.len()
            ));
        }
        let mut names = [std::ptr::null(); 3];
        let mut inputs = [std::ptr::null(); 3];
        for j in 0..k {
            names[j] = input_names[j].as_ptr();
            inputs[j] = set[j].cast_const();
        }
        let descriptor = set[k];
        let output_names = OUTPUT_NAMES.map(CStr::as_ptr);
        let mut outputs = [descriptor];
        let api = ort::api();
        // SAFETY: the session is live; names are NUL-terminated statics; the input and
        // output tensors were created for batch `n` over the describer's buffers, which are
        // never resized and which no Rust reference touches during the call (the
        // describers call this through `&mut self`). With a non-null output value ONNX
        // Runtime writes the result into it rather than allocating one.
        check_status(unsafe {
            (api.Run)(
                session.ptr().cast_mut(),
                std::ptr::null(),
                names.as_ptr(),
                inputs.as_ptr(),
                k,
                output_names.as_ptr(),
                output_names.len(),
                outputs.as_mut_ptr(),
            )
        })?;
        if outputs[0] != descriptor {
            return Err("ONNX Runtime replaced the preallocated output".into());
        }
        Ok(())
    }
}

/// How to load a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnnxConfig {
    /// The `.onnx` file.
    pub model_path: PathBuf,
    /// The ONNX Runtime shared library; `None`: `ORT_DYLIB_PATH`.
    pub library_path: Option<PathBuf>,
    /// Intra-op threads of the session.
    pub intra_threads: usize,
    /// Segments per inference call at most (the input buffers hold this many).
    pub max_batch: usize,
    /// When set, the model's `oneshot.model_id` must equal it.
    pub expected_model_id: Option<String>,
}

impl Default for OnnxConfig {
    fn default() -> Self {
        Self {
            model_path: PathBuf::from("models/edge.onnx"),
            library_path: None,
            intra_threads: 1,
            max_batch: 64,
            expected_model_id: None,
        }
    }
}

/// Errors of the ONNX describer.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// No library path.
    #[error(
        "ONNX Runtime library not configured: set onnx.library_path or ORT_DYLIB_PATH \
         (`make ort` installs .ort/lib/libonnxruntime.so.1.31.1)"
    )]
    NoLibrary,
    /// The library file is missing.
    #[error("ONNX Runtime library '{0}' does not exist (run `make ort`)")]
    LibraryMissing(PathBuf),
    /// Loading the library or creating the environment failed.
    #[error("cannot load ONNX Runtime from '{path}': {why}")]
    Library {
        /// The library.
        path: PathBuf,
        /// ONNX Runtime's message.
        why: String,
    },
    /// The model file is missing.
    #[error("model '{0}' does not exist")]
    ModelMissing(PathBuf),
    /// ONNX Runtime rejected the model or a run failed.
    #[error("model '{path}': {why}")]
    Runtime {
        /// The model.
        path: PathBuf,
        /// What failed.
        why: String,
    },
    /// The model does not match what the describer feeds it.
    #[error("model '{path}' does not match: {why}")]
    Mismatch {
        /// The model.
        path: PathBuf,
        /// What differs.
        why: String,
    },
    /// Bad configuration.
    #[error("invalid onnx config: {0}")]
    Config(String),
    /// Voxelization.
    #[error(transparent)]
    Voxel(#[from] VoxelError),
    /// An output buffer of the wrong length.
    #[error(
        "descriptor buffer holds {got} values, {expected} needed ({segments} segments × {dim})"
    )]
    Output {
        /// Its length.
        got: usize,
        /// Needed.
        expected: usize,
        /// Segments.
        segments: usize,
        /// Descriptor size.
        dim: usize,
    },
}

static ENV: OnceLock<ort::environment::Environment> = OnceLock::new();
static ENV_INIT: Mutex<()> = Mutex::new(());

pub(crate) fn environment(
    path: &Path,
) -> Result<&'static ort::environment::Environment, OnnxError> {
    if let Some(e) = ENV.get() {
        return Ok(e);
    }
    let _guard = ENV_INIT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(e) = ENV.get() {
        return Ok(e);
    }
    let lib = |why: String| OnnxError::Library {
        path: path.to_path_buf(),
        why,
    };
    let env = ort::init_from(path)
        .map_err(|e| lib(e.to_string()))?
        .with_name("oneshot")
        .build()
        .map_err(|e| lib(e.to_string()))?;
    Ok(ENV.get_or_init(|| env))
}

/// The library path: the config's, else `ORT_DYLIB_PATH`; checked to exist.
pub fn library_path(cfg: &OnnxConfig) -> Result<PathBuf, OnnxError> {
    let p = match &cfg.library_path {
        Some(p) => p.clone(),
        None => match std::env::var_os("ORT_DYLIB_PATH") {
            Some(p) if !p.is_empty() => PathBuf::from(p),
            _ => return Err(OnnxError::NoLibrary),
        },
    };
    if !p.is_file() {
        return Err(OnnxError::LibraryMissing(p));
    }
    Ok(p)
}

/// A loaded model with its input buffers.
pub struct OnnxDescriber {
    session: Session,
    path: PathBuf,
    voxelizer: Voxelizer,
    scale_inputs: ScaleInputs,
    dim: usize,
    model_id: String,
    sha256: String,
    max_batch: usize,
    voxels: Vec<f32>,
    scales: Vec<f32>,
    output: Vec<f32>,
    // Declared after the buffers it points into; it never reads them when dropped.
    tensors: BatchTensors,
}

impl std::fmt::Debug for OnnxDescriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxDescriber")
            .field("path", &self.path)
            .field("model_id", &self.model_id)
            .field("dim", &self.dim)
            .field("scale_inputs", &self.scale_inputs)
            .field("max_batch", &self.max_batch)
            .finish()
    }
}

/// Element type and shape of a tensor input or output (`None` for other value types).
pub(crate) fn tensor_shape(v: &ValueType) -> Option<(TensorElementType, Vec<i64>)> {
    match v {
        ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
        _ => None,
    }
}

/// Reads the model of `cfg` ([`read_model`]) and opens an ONNX Runtime session on it
/// (graph optimisation level 3, `cfg.intra_threads` intra-op threads, one inter-op
/// thread); returns the model path, its sha256 (hex) and the session.
pub(crate) fn open_session(cfg: &OnnxConfig) -> Result<(PathBuf, String, Session), OnnxError> {
    let (lib, path, bytes) = read_model(cfg)?;
    let sha256 = super::hex(&Sha256::digest(&bytes));
    let env = environment(&lib)?;
    let rt = |why: String| OnnxError::Runtime {
        path: path.clone(),
        why,
    };
    let session = Session::builder(env)
        .map_err(|e| rt(e.to_string()))?
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(|e| rt(e.to_string()))?
        .with_intra_threads(cfg.intra_threads)
        .map_err(|e| rt(e.to_string()))?
        .with_inter_threads(1)
        .map_err(|e| rt(e.to_string()))?
        .commit_from_memory(&bytes)
        .map_err(|e| rt(e.to_string()))?;
    Ok((path, sha256, session))
}

/// `out` has room for `n` descriptors of `dim` values, else [`OnnxError::Output`].
pub(super) fn check_output(out: &[f32], n: usize, dim: usize) -> Result<(), OnnxError> {
    if out.len() < n * dim {
        return Err(OnnxError::Output {
            got: out.len(),
            expected: n * dim,
            segments: n,
            dim,
        });
    }
    Ok(())
}

/// Checks the shared settings of `cfg` and reads the model file: (ONNX Runtime library,
/// model path, model bytes).
pub(crate) fn read_model(cfg: &OnnxConfig) -> Result<(PathBuf, PathBuf, Vec<u8>), OnnxError> {
    if cfg.intra_threads == 0 || cfg.max_batch == 0 {
        return Err(OnnxError::Config(
            "intra_threads and max_batch must be >= 1".into(),
        ));
    }
    let lib = library_path(cfg)?;
    let path = cfg.model_path.clone();
    let bytes = std::fs::read(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            OnnxError::ModelMissing(path.clone())
        } else {
            OnnxError::Runtime {
                path: path.clone(),
                why: format!("cannot read: {e}"),
            }
        }
    })?;
    Ok((lib, path, bytes))
}

/// What the `scales` input of `session`'s model holds: its width (the last axis of its
/// shape), checked against the model's `oneshot.scales` metadata (`meta`, [`META_SCALES`]):
/// required for width 5, optional for 3. Every loader of a model with a `scales` input
/// ([`OnnxDescriber`], [`super::fused::FusedDescriber`]) reads it here; the error (what
/// differs) goes into the caller's [`OnnxError::Mismatch`], which names the file.
pub(super) fn scale_inputs_of(
    session: &Session,
    meta: Option<&str>,
) -> Result<ScaleInputs, String> {
    let shape = session
        .inputs()
        .iter()
        .find(|o| o.name() == INPUT_SCALES)
        .and_then(|o| tensor_shape(o.dtype()))
        .map(|(_, s)| s)
        .ok_or_else(|| format!("no tensor named '{INPUT_SCALES}'"))?;
    let width = match shape[..] {
        [_, w] if w > 0 => w as usize,
        _ => {
            return Err(format!(
                "'{INPUT_SCALES}' has shape {shape:?}, expected [batch (dynamic), 3 or 5]"
            ));
        }
    };
    let inputs = ScaleInputs::from_width(width)
        .ok_or_else(|| format!("'{INPUT_SCALES}' has width {width}, the voxelizer fills 3 or 5"))?;
    match (inputs, meta) {
        (_, Some(m)) if m != inputs.names() => Err(format!(
            "{META_SCALES} is '{m}' but the '{INPUT_SCALES}' input of width {width} holds '{}'",
            inputs.names()
        )),
        (ScaleInputs::ExtentHeight, None) => Err(format!(
            "'{INPUT_SCALES}' has width {width} but no {META_SCALES} in metadata_props \
             (expected '{}')",
            inputs.names()
        )),
        _ => Ok(inputs),
    }
}

impl OnnxDescriber {
    /// Loads the model, checks its metadata and allocates the buffers.
    pub fn load(cfg: &OnnxConfig) -> Result<Self, OnnxError> {
        let (path, sha256, session) = open_session(cfg)?;
        let rt = |why: String| OnnxError::Runtime {
            path: path.clone(),
            why,
        };
        let mismatch = |why: String| OnnxError::Mismatch {
            path: path.clone(),
            why,
        };
        let meta = session.metadata().map_err(|e| rt(e.to_string()))?;
        let model_id = meta
            .custom("oneshot.model_id")
            .ok_or_else(|| mismatch("no oneshot.model_id in metadata_props".into()))?;
        if let Some(want) = &cfg.expected_model_id
            && want != &model_id
        {
            return Err(mismatch(format!(
                "model id '{model_id}', expected '{want}'"
            )));
        }
        let dim: usize = meta
            .custom("oneshot.descriptor_dim")
            .and_then(|s| s.parse().ok())
            .filter(|&d| d > 0)
            .ok_or_else(|| mismatch("no valid oneshot.descriptor_dim in metadata_props".into()))?;
        let grid_s = meta
            .custom("oneshot.grid")
            .ok_or_else(|| mismatch("no oneshot.grid in metadata_props".into()))?;
        let scales_s = meta.custom(META_SCALES);
        drop(meta);
        let scale_inputs = scale_inputs_of(&session, scales_s.as_deref()).map_err(mismatch)?;
        let sw = scale_inputs.width();
        let grid = DEFAULT_GRID;
        let want_grid = format!("{}x{}x{}", grid.nx, grid.ny, grid.nz);
        if grid_s != want_grid {
            return Err(mismatch(format!(
                "grid {grid_s}, the voxelizer's is {want_grid}"
            )));
        }
        Self::check_io(&session, &grid, dim, sw).map_err(mismatch)?;
        let mut voxels = vec![0.0; cfg.max_batch * grid.cells()];
        let mut scales = vec![0.0; cfg.max_batch * sw];
        let mut output = vec![0.0; cfg.max_batch * dim];
        let (gz, gy, gx) = (grid.nz as i64, grid.ny as i64, grid.nx as i64);
        let tensors = BatchTensors::new(
            &mut [
                (&mut voxels[..], vec![1, gz, gy, gx]),
                (&mut scales[..], vec![sw as i64]),
                (&mut output[..], vec![dim as i64]),
            ],
            cfg.max_batch,
        )
        .map_err(|e| rt(format!("input/output tensors: {e}")))?;
        let mut d = Self {
            session,
            path,
            voxelizer: Voxelizer::new(grid)?,
            scale_inputs,
            dim,
            model_id,
            sha256,
            max_batch: cfg.max_batch,
            voxels,
            scales,
            output,
            tensors,
        };
        // One run at the largest batch (empty grids) sizes ONNX Runtime's arena now, at
        // load, instead of at the first scan with that many segments (the soak benchmark
        // saw RSS step up by ~1 MiB a few hundred scans in without it).
        d.infer(d.max_batch)?;
        Ok(d)
    }

    fn check_io(
        session: &Session,
        grid: &VoxelGrid,
        dim: usize,
        scale_width: usize,
    ) -> Result<(), String> {
        let find = |outlets: &[ort::value::Outlet], name: &str| {
            outlets
                .iter()
                .find(|o| o.name() == name)
                .and_then(|o| tensor_shape(o.dtype()))
                .ok_or_else(|| format!("no tensor named '{name}'"))
        };
        let want = [
            (
                INPUT_VOXELS,
                find(session.inputs(), INPUT_VOXELS)?,
                vec![1, grid.nz as i64, grid.ny as i64, grid.nx as i64],
            ),
            (
                INPUT_SCALES,
                find(session.inputs(), INPUT_SCALES)?,
                vec![scale_width as i64],
            ),
            (
                OUTPUT_DESCRIPTOR,
                find(session.outputs(), OUTPUT_DESCRIPTOR)?,
                vec![dim as i64],
            ),
        ];
        if session.inputs().len() != 2 {
            return Err(format!("{} inputs, expected 2", session.inputs().len()));
        }
        for (name, (ty, shape), rest) in want {
            if ty != TensorElementType::Float32 {
                return Err(format!("'{name}' is {ty:?}, expected float32"));
            }
            if shape.len() != rest.len() + 1 || shape[1..] != rest[..] || shape[0] > 0 {
                return Err(format!(
                    "'{name}' has shape {shape:?}, expected [batch (dynamic), {}]",
                    rest.iter()
                        .map(|d| d.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
        Ok(())
    }

    /// Descriptor size.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The model's `oneshot.model_id`.
    pub fn model_id(&self) -> &str {
        &self.model_id
    }

    /// SHA-256 of the model file, lower-case hex.
    pub fn model_sha256(&self) -> &str {
        &self.sha256
    }

    /// Segments per inference call.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// The voxelizer feeding the model.
    pub fn voxelizer(&self) -> &Voxelizer {
        &self.voxelizer
    }

    /// What the model's `scales` input holds per segment.
    pub fn scale_inputs(&self) -> ScaleInputs {
        self.scale_inputs
    }

    /// Describes segments: descriptor `i` goes to `out[i · dim ..]`; `out` must hold
    /// `segments.len() × dim` values. Runs in chunks of `max_batch`.
    pub fn describe(&mut self, segments: &[&[Point]], out: &mut [f32]) -> Result<(), OnnxError> {
        let need = segments.len() * self.dim;
        if out.len() != need {
            return Err(OnnxError::Output {
                got: out.len(),
                expected: need,
                segments: segments.len(),
                dim: self.dim,
            });
        }
        let cells = self.voxelizer.grid().cells();
        for (chunk, o) in segments
            .chunks(self.max_batch)
            .zip(out.chunks_mut(self.max_batch * self.dim))
        {
            let n = chunk.len();
            let sw = self.scale_inputs.width();
            self.voxelizer.voxelize_batch_with(
                chunk,
                &mut self.voxels[..n * cells],
                &mut self.scales[..n * sw],
                self.scale_inputs,
            )?;
            self.run(n, o)?;
        }
        Ok(())
    }

    /// Runs the model on already voxelized input (`n` segments in `voxels`, `scales`,
    /// laid out as in [`super::voxel`], [`Self::scale_inputs`]'s width per segment);
    /// `out` holds `n × dim` values.
    pub fn describe_voxels(
        &mut self,
        voxels: &[f32],
        scales: &[f32],
        out: &mut [f32],
    ) -> Result<(), OnnxError> {
        let cells = self.voxelizer.grid().cells();
        let sw = self.scale_inputs.width();
        let n = scales.len() / sw;
        if voxels.len() != n * cells || scales.len() != n * sw || n > self.max_batch {
            return Err(OnnxError::Config(format!(
                "describe_voxels: {} voxels and {} scales ({sw} per segment) for at most {} \
                 segments of {cells} cells",
                voxels.len(),
                scales.len(),
                self.max_batch
            )));
        }
        if out.len() != n * self.dim {
            return Err(OnnxError::Output {
                got: out.len(),
                expected: n * self.dim,
                segments: n,
                dim: self.dim,
            });
        }
        self.voxels[..voxels.len()].copy_from_slice(voxels);
        self.scales[..scales.len()].copy_from_slice(scales);
        self.run(n, out)
    }

    fn run(&mut self, n: usize, out: &mut [f32]) -> Result<(), OnnxError> {
        if n == 0 {
            return Ok(());
        }
        check_output(out, n, self.dim)?;
        self.infer(n)?;
        out[..n * self.dim].copy_from_slice(&self.output[..n * self.dim]);
        Ok(())
    }

    /// Runs the model on the first `n` segments of the input buffers; the descriptors
    /// are in `self.output[..n · dim]`.
    fn infer(&mut self, n: usize) -> Result<(), OnnxError> {
        let rt = |why: String| OnnxError::Runtime {
            path: self.path.clone(),
            why,
        };
        self.tensors.run(&self.session, n, &INPUT_NAMES).map_err(rt)
    }
}

impl OnnxDescriber {
    fn model_error(&self, why: String) -> super::DescribeError {
        super::DescribeError::Model {
            model: self.model_id.clone(),
            why,
        }
    }
}

impl super::SegmentDescriber for OnnxDescriber {
    fn dim(&self) -> usize {
        self.dim
    }

    fn model_id(&self) -> &str {
        &self.model_id
    }

    fn model_sha256(&self) -> [u8; 32] {
        let mut out = [0u8; 32];
        for (i, byte) in out.iter_mut().enumerate() {
            *byte = self
                .sha256
                .get(2 * i..2 * i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .unwrap_or(0);
        }
        out
    }

    /// Voxelizes each segment straight into the preallocated batch and runs the model
    /// per chunk of `max_batch` segments.
    fn describe(
        &mut self,
        segments: &crate::segment::SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), super::DescribeError> {
        let n = segments.len();
        super::check_buffer(n, self.dim, out)?;
        let cells = self.voxelizer.grid().cells();
        let sw = self.scale_inputs.width();
        let mut start = 0;
        while start < n {
            let m = self.max_batch.min(n - start);
            for j in 0..m {
                let Some(seg) = segments.get(start + j) else {
                    return Err(self.model_error(format!("segment {} missing", start + j)));
                };
                let mut scale = [0f32; SCALE_DIMS];
                let r = self
                    .voxelizer
                    .voxelize_into(
                        seg.points,
                        start + j,
                        &mut self.voxels[j * cells..(j + 1) * cells],
                        &mut scale,
                    )
                    .and_then(|a| {
                        self.scale_inputs
                            .fill(&a, &mut self.scales[j * sw..(j + 1) * sw])
                    });
                if let Err(e) = r {
                    return Err(self.model_error(e.to_string()));
                }
            }
            let r = self.run(m, &mut out[start * self.dim..(start + m) * self.dim]);
            if let Err(e) = r {
                return Err(self.model_error(e.to_string()));
            }
            start += m;
        }
        Ok(())
    }

    /// Voxelizes and runs only the segments not skipped (batches of `max_batch`), and
    /// writes their rows; skipped rows are left as they are.
    fn describe_except(
        &mut self,
        segments: &crate::segment::SegmentsView<'_>,
        skip: &[bool],
        out: &mut [f32],
    ) -> Result<(), super::DescribeError> {
        let n = segments.len();
        super::check_buffer(n, self.dim, out)?;
        let cells = self.voxelizer.grid().cells();
        let sw = self.scale_inputs.width();
        let dim = self.dim;
        let mut next = 0;
        while next < n {
            // Gather up to max_batch segments that are described; `first..next` spans them.
            let first = next;
            let mut m = 0;
            while next < n && m < self.max_batch {
                if !skip.get(next).copied().unwrap_or(false) {
                    let Some(seg) = segments.get(next) else {
                        return Err(self.model_error(format!("segment {next} missing")));
                    };
                    let mut scale = [0f32; SCALE_DIMS];
                    let r = self
                        .voxelizer
                        .voxelize_into(
                            seg.points,
                            next,
                            &mut self.voxels[m * cells..(m + 1) * cells],
                            &mut scale,
                        )
                        .and_then(|a| {
                            self.scale_inputs
                                .fill(&a, &mut self.scales[m * sw..(m + 1) * sw])
                        });
                    if let Err(e) = r {
                        return Err(self.model_error(e.to_string()));
                    }
                    m += 1;
                }
                next += 1;
            }
            if m == 0 {
                continue;
            }
            if let Err(e) = self.infer(m) {
                return Err(self.model_error(e.to_string()));
            }
            let mut row = 0;
            for i in first..next {
                if !skip.get(i).copied().unwrap_or(false) {
                    out[i * dim..(i + 1) * dim]
                        .copy_from_slice(&self.output[row * dim..(row + 1) * dim]);
                    row += 1;
                }
            }
        }
        Ok(())
    }
}

/// The repository root (tests).
#[cfg(test)]
pub(crate) fn test_repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The installed ONNX Runtime library, or `None` (with a message) when `make ort` has
/// not run (tests).
#[cfg(test)]
pub(crate) fn test_library() -> Option<PathBuf> {
    let p = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| test_repo().join(".ort/lib/libonnxruntime.so.1.31.1"));
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipping: ONNX Runtime library not installed (run `make ort`)");
        None
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::test_library as lib;
    use super::test_repo as repo;
    use super::*;

    fn cfg(model: &str, lib: PathBuf) -> OnnxConfig {
        OnnxConfig {
            model_path: repo().join("models").join(model),
            library_path: Some(lib),
            ..OnnxConfig::default()
        }
    }

    fn lattice_box() -> Vec<Point> {
        let mut v = Vec::new();
        for i in 0..40 {
            for j in 0..20 {
                for k in 0..16 {
                    v.push(Point {
                        x: -1.0 + 0.025 + 0.05 * i as f32,
                        y: -0.5 + 0.025 + 0.05 * j as f32,
                        z: -0.4 + 0.025 + 0.05 * k as f32,
                        intensity: 0.0,
                    });
                }
            }
        }
        v
    }

    /// `pts` turned by 0.7 rad about z, moved by (9, −3) m and raised by `dz_m`.
    fn yawed_copy(pts: &[Point], dz_m: f32) -> Vec<Point> {
        let (s, c) = 0.7f32.sin_cos();
        pts.iter()
            .map(|p| Point {
                x: c * p.x - s * p.y + 9.0,
                y: s * p.x + c * p.y - 3.0,
                z: p.z + dz_m,
                intensity: 0.0,
            })
            .collect()
    }

    /// A VLP-16 scan of three boxes on the ground (two low, one tall and thin), with its
    /// ring/column layout: segments of known, different heights.
    fn three_boxes_scan() -> (
        crate::sensor::SensorModel,
        Vec<crate::cloud::Point>,
        Vec<crate::segment::RingColumn>,
    ) {
        use crate::segment::synth::Aabb;
        let [left, right] = SIDE_BOXES;
        let ahead = Aabb {
            min: [6.0, -1.0, -1.73],
            max: [8.0, 1.0, 0.0],
        };
        boxes_scan(&[ahead, left, right])
    }

    /// Two boxes on the ground beside a VLP-16 (one low and wide, one tall and thin).
    pub(crate) const SIDE_BOXES: [crate::segment::synth::Aabb; 2] = [
        crate::segment::synth::Aabb {
            min: [-3.0, 5.0, -1.73],
            max: [-2.0, 9.0, 1.5],
        },
        crate::segment::synth::Aabb {
            min: [2.0, -9.0, -1.73],
            max: [2.5, -8.5, 3.0],
        },
    ];

    /// A VLP-16 scan of `boxes` on the ground 1.73 m below it, with its ring/column layout.
    pub(crate) fn boxes_scan(
        boxes: &[crate::segment::synth::Aabb],
    ) -> (
        crate::sensor::SensorModel,
        Vec<crate::cloud::Point>,
        Vec<crate::segment::RingColumn>,
    ) {
        let sensor = crate::sensor::SensorModel::by_name("vlp16").expect("vlp16");
        let (pts, layout) = crate::segment::synth::scan(&sensor, Some(-1.73), boxes);
        (sensor, pts, layout)
    }

    #[test]
    fn segment_describer_trait_matches_the_point_api() {
        use crate::describe::SegmentDescriber;
        use crate::segment::{SegmentationConfig, Segmenter};
        let Some(lib) = lib() else { return };
        let (sensor, pts, layout) = three_boxes_scan();
        let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let view = seg.segment(&pts, Some(&layout)).expect("segment");
        assert!(view.len() >= 3, "{} segments", view.len());
        let mut m = OnnxDescriber::load(&OnnxConfig {
            max_batch: 2,
            ..cfg("edge.onnx", lib)
        })
        .expect("load edge");
        let dim = SegmentDescriber::dim(&m);
        let mut via_trait = vec![0f32; view.len() * dim];
        SegmentDescriber::describe(&mut m, &view, &mut via_trait).expect("trait");
        let slices: Vec<&[Point]> = view.iter().map(|s| s.points).collect();
        let mut via_points = vec![0f32; view.len() * dim];
        m.describe(&slices, &mut via_points).expect("points");
        let max_diff = via_trait
            .iter()
            .zip(&via_points)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(max_diff < 1e-6, "max difference {max_diff}");
        assert!(via_trait.iter().all(|v| v.is_finite()));
        // describe_except: the rows not skipped as by describe (across batches of 2),
        // the skipped ones untouched.
        for skip_at in [0, 1, view.len() - 1] {
            let mut skip = vec![false; view.len()];
            skip[skip_at] = true;
            let mut some = vec![-7f32; view.len() * dim];
            SegmentDescriber::describe_except(&mut m, &view, &skip, &mut some).expect("except");
            for i in 0..view.len() {
                let row = &some[i * dim..(i + 1) * dim];
                if skip[i] {
                    assert!(row.iter().all(|&v| v == -7.0), "row {i} written");
                } else {
                    let want = &via_trait[i * dim..(i + 1) * dim];
                    let d = row.iter().zip(want).map(|(a, b)| (a - b).abs());
                    assert!(d.fold(0.0, f32::max) < 1e-6, "row {i} skipping {skip_at}");
                }
            }
        }
        assert_eq!(
            SegmentDescriber::model_sha256(&m)[..],
            hex_to_bytes(m.model_sha256())[..]
        );
        let mut small = vec![0f32; dim];
        assert!(SegmentDescriber::describe(&mut m, &view, &mut small).is_err());
    }

    fn hex_to_bytes(h: &str) -> Vec<u8> {
        (0..h.len() / 2)
            .map(|i| u8::from_str_radix(&h[2 * i..2 * i + 2], 16).expect("hex"))
            .collect()
    }

    #[test]
    fn missing_library_and_model_are_clear_errors() {
        let c = OnnxConfig {
            library_path: Some(PathBuf::from("/nonexistent/libonnxruntime.so")),
            ..OnnxConfig::default()
        };
        let e = OnnxDescriber::load(&c).expect_err("no library");
        assert!(matches!(e, OnnxError::LibraryMissing(_)), "{e}");
        assert!(e.to_string().contains("make ort"));
        let Some(lib) = lib() else { return };
        let e = OnnxDescriber::load(&cfg("nonexistent.onnx", lib)).expect_err("no model");
        assert!(matches!(e, OnnxError::ModelMissing(_)), "{e}");
    }

    #[test]
    fn shipped_models_match_torch_on_the_box() {
        let Some(lib) = lib() else { return };
        for (name, id) in [
            ("edge", "edge-v4"),
            ("edge-v3", "edge-v3"),
            ("segmap", "segmap-v1"),
        ] {
            let file = format!("{name}.onnx");
            if name == "segmap" && !repo().join("models").join(&file).is_file() {
                eprintln!("skipping: models/segmap.onnx not shipped");
                continue;
            }
            let mut d = OnnxDescriber::load(&cfg(&file, lib.clone())).expect("load");
            assert_eq!(d.model_id(), id);
            assert_eq!(d.dim(), 64);
            let bytes = std::fs::read(repo().join("models").join(&file)).expect("read");
            let sha: String = Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(d.model_sha256(), sha);
            // torch's descriptor of the same box (written at export).
            let fx: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(
                    repo().join("models").join(format!("{name}.fixture.json")),
                )
                .expect("fixture"),
            )
            .expect("json");
            let want: Vec<f32> = fx["descriptor"]
                .as_array()
                .expect("array")
                .iter()
                .map(|v| v.as_f64().expect("number") as f32)
                .collect();
            let b = lattice_box();
            // A yawed, shifted copy voxelizes identically: same descriptor. A model of
            // width 5 (edge-v4) sees the height, so its copy keeps z, and the same box
            // raised by 0.5 m (third row) gets another descriptor.
            let height = d.scale_inputs() == ScaleInputs::ExtentHeight;
            assert_eq!(height, id == "edge-v4", "{name}");
            let dz = if height { 0.0 } else { 0.5 };
            let moved = yawed_copy(&b, dz);
            let raised: Vec<Point> = b.iter().map(|p| Point { z: p.z + 0.5, ..*p }).collect();
            let mut out = vec![0.0; 3 * 64];
            d.describe(&[&b, &moved, &raised], &mut out)
                .expect("describe");
            let moved_by: f32 = (0..64).map(|k| (out[128 + k] - out[k]).powi(2)).sum();
            if height {
                assert!(moved_by.sqrt() > 1e-2, "{name}: raising changes nothing");
            } else {
                assert!(moved_by.sqrt() < 1e-4, "{name}: raised {}", moved_by.sqrt());
            }
            for k in 0..64 {
                assert!(
                    (out[k] - want[k]).abs() < 1e-4,
                    "{name} [{k}] {} vs {}",
                    out[k],
                    want[k]
                );
                assert!((out[64 + k] - want[k]).abs() < 1e-4, "{name} moved [{k}]");
            }
            assert!(d.describe(&[&b], &mut out).is_err());
            // Chunks of max_batch give the same as one batch.
            let many: Vec<&[Point]> = (0..70).map(|_| &b[..]).collect();
            let mut out = vec![0.0; 70 * 64];
            d.describe(&many, &mut out).expect("70");
            assert!((out[69 * 64] - want[0]).abs() < 1e-4);
        }
    }

    fn probe(name: &str, lib: PathBuf) -> OnnxConfig {
        OnnxConfig {
            model_path: repo().join("models/tests/scales_probe").join(name),
            library_path: Some(lib),
            max_batch: 2,
            ..OnnxConfig::default()
        }
    }

    /// `models/tests/scales_probe/width5.onnx` (`oneshot_models/probe.py`) returns its
    /// `scales` input in descriptor[0..5] and the occupied voxel count in descriptor[5].
    #[test]
    fn width5_model_gets_the_height_of_the_segment() {
        use crate::describe::SegmentDescriber;
        use crate::segment::{SegmentationConfig, Segmenter};
        let Some(lib) = lib() else { return };
        let mut d = OnnxDescriber::load(&probe("width5.onnx", lib)).expect("load probe");
        assert_eq!(d.scale_inputs(), ScaleInputs::ExtentHeight);
        assert_eq!(d.model_id(), "scales-probe-5");
        // The 2.0 × 1.0 × 0.8 m box (z −0.375..0.375), and a yawed copy raised by 1.2 m:
        // same grid (1600 voxels) and extent, z range 0.825..1.575.
        let b = lattice_box();
        let raised = yawed_copy(&b, 1.2);
        let mut out = vec![0.0; 3 * 64];
        d.describe(&[&b, &raised, &b], &mut out).expect("describe");
        let want = [
            [1.95, 0.95, 0.75, -0.375, 0.375, 1600.0],
            [1.95, 0.95, 0.75, 0.825, 1.575, 1600.0],
            [1.95, 0.95, 0.75, -0.375, 0.375, 1600.0],
        ];
        for (i, w) in want.iter().enumerate() {
            let row = &out[i * 64..(i + 1) * 64];
            for k in 0..6 {
                assert!(
                    (row[k] - w[k]).abs() < 1e-4,
                    "row {i} [{k}] {} vs {}",
                    row[k],
                    w[k]
                );
            }
            assert!(row[6..].iter().all(|&v| v == 0.0));
        }
        // Already voxelized input takes 5 scales per segment.
        let cells = DEFAULT_GRID.cells();
        let mut vox = vec![0.0; cells];
        vox[..7].fill(1.0);
        let mut one = vec![0.0; 64];
        d.describe_voxels(&vox, &[1.0, 2.0, 3.0, 4.0, 5.0], &mut one)
            .expect("voxels");
        assert_eq!(one[..7], [1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 0.0]);
        let e = d
            .describe_voxels(&vox, &[1.0, 2.0, 3.0], &mut one)
            .expect_err("3 scales");
        assert!(e.to_string().contains("5 per segment"), "{e}");
        // Through the localizer's trait, on segments of a synthetic scan: each row's
        // z_min, z_max are its points' lowest and highest z.
        let (sensor, pts, layout) = three_boxes_scan();
        let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let view = seg.segment(&pts, Some(&layout)).expect("segment");
        assert!(view.len() >= 3, "{} segments", view.len());
        let mut rows = vec![0f32; view.len() * 64];
        SegmentDescriber::describe(&mut d, &view, &mut rows).expect("trait");
        let mut some = vec![-7f32; view.len() * 64];
        let mut skip = vec![false; view.len()];
        skip[0] = true;
        SegmentDescriber::describe_except(&mut d, &view, &skip, &mut some).expect("except");
        for (i, s) in view.iter().enumerate() {
            let zs = s.points.iter().filter(|p| p.is_finite()).map(|p| p.z);
            let lo = zs.clone().fold(f32::INFINITY, f32::min);
            let hi = zs.fold(f32::NEG_INFINITY, f32::max);
            let row = &rows[i * 64..(i + 1) * 64];
            assert!(
                (row[3] - lo).abs() < 1e-5 && (row[4] - hi).abs() < 1e-5,
                "row {i}"
            );
            assert!(lo < hi && row[5] >= 1.0, "row {i}: {:?}", &row[..6]);
            if i > 0 {
                assert_eq!(some[i * 64..(i + 1) * 64], rows[i * 64..(i + 1) * 64]);
            }
        }
        assert!(some[..64].iter().all(|&v| v == -7.0));
    }

    /// Probe models (`models/tests/scales_probe/`) whose `scales` input a loader must refuse,
    /// with what its error says.
    pub(crate) const BAD_SCALES_PROBES: [(&str, &str); 3] = [
        ("width5_no_meta.onnx", "no oneshot.scales"),
        (
            "width3_wrong_meta.onnx",
            "oneshot.scales is 'extent_x,extent_y,extent_z,z_min_m",
        ),
        ("width4.onnx", "width 4"),
    ];

    #[test]
    fn scales_width_and_metadata_must_agree() {
        let Some(lib) = lib() else { return };
        for (name, says) in BAD_SCALES_PROBES {
            let e = OnnxDescriber::load(&probe(name, lib.clone())).expect_err(name);
            assert!(matches!(e, OnnxError::Mismatch { .. }), "{name}: {e}");
            let msg = e.to_string();
            assert!(msg.contains(says) && msg.contains(name), "{name}: {msg}");
        }
        // The shipped width-3 model, without the key, is read as the extent only.
        let d = OnnxDescriber::load(&cfg("edge-v3.onnx", lib)).expect("edge-v3");
        assert_eq!(d.scale_inputs(), ScaleInputs::Extent);
    }

    #[test]
    fn model_id_mismatch_is_an_error() {
        let Some(lib) = lib() else { return };
        let c = OnnxConfig {
            expected_model_id: Some("segmap-v1".into()),
            ..cfg("edge.onnx", lib)
        };
        let e = OnnxDescriber::load(&c).expect_err("mismatch");
        assert!(matches!(e, OnnxError::Mismatch { .. }), "{e}");
        assert!(e.to_string().contains("edge-v4"), "{e}");
    }
}
