//! The fused LiDAR–vision descriptor and its baselines, run with ONNX Runtime
//! (`models/fused.onnx`, `models/lidar.onnx`, `models/vision.onnx`; training in
//! `models/oneshot_models/fusion.py`).
//!
//! A model declares its inputs in the ONNX `metadata_props` `oneshot.inputs`:
//! `voxels,scales,patches` (fused), `voxels,scales` (LiDAR only) or `patches` (vision
//! only); a model without it (`edge.onnx`, `segmap.onnx`) is taken as LiDAR only;
//! `oneshot.patch_size` gives the side `S` of `patches` (`B × 3 × S × S` f32, RGB 0–255, see
//! [`super::patch`]). `voxels` and `scales` are as in [`super::onnx`]: the width of `scales`
//! (3, the extent, or 5, the extent then z_min, z_max in the sensor frame) is read from each
//! model at load and checked against its `oneshot.scales` exactly as
//! [`super::onnx::OnnxDescriber`] does (the same function), and the voxelizer fills scales of
//! that width ([`ScaleInputs`]). Every declared input is checked against the session at
//! load, as are `oneshot.model_id`, `oneshot.descriptor_dim` and the output `descriptor`
//! (`B × dim`).
//!
//! Buffers for `max_batch` segments are allocated at load; [`FusedDescriber::describe`]
//! voxelizes and converts patches into them and writes descriptors into the caller's slice.

use super::onnx::BatchTensors;
use super::onnx::{
    META_SCALES, OnnxConfig, OnnxError, open_session, scale_inputs_of, tensor_shape,
};
use super::patch::{CameraModel, PatchConfig, PatchError, PatchExtractor, patch_to_chw};
use super::voxel::{DEFAULT_GRID, SCALE_DIMS, ScaleInputs, Voxelizer};
use crate::cloud::Point;
use crate::segment::SegmentsView;
use image::RgbImage;
use ort::session::Session;
use ort::value::TensorElementType;
use std::ffi::CStr;
use std::path::PathBuf;

/// The patch input.
pub const INPUT_PATCHES: &str = "patches";

/// A camera image synchronised with a scan, and its calibration.
#[derive(Debug, Clone, Copy)]
pub struct CameraFrame<'a> {
    /// The image (RGB).
    pub image: &'a RgbImage,
    /// Its camera: size and the LiDAR → pixel projection.
    pub camera: &'a CameraModel,
}

/// Cuts the patches (`size × size`, the default [`PatchConfig`] otherwise) of the
/// segments of `view` that are in the camera's view: their indices go to `in_view`
/// (cleared first, ascending), patch `j` to `patches[j · size² · 3 ..]`. Segments beyond
/// the room of `patches` are taken as out of view. Allocates nothing when `in_view` has
/// room for the segments.
pub fn patches_in_view(
    size: usize,
    camera: &CameraFrame<'_>,
    view: &SegmentsView<'_>,
    in_view: &mut Vec<u32>,
    patches: &mut [u8],
) -> Result<(), OnnxError> {
    let ex = PatchExtractor::new(
        camera.camera.clone(),
        PatchConfig {
            size,
            ..PatchConfig::default()
        },
    )
    .map_err(|e: PatchError| OnnxError::Config(e.to_string()))?;
    in_view.clear();
    let plen = ex.patch_len();
    for (i, seg) in view.iter().enumerate() {
        let k = in_view.len();
        let Some(slot) = patches.get_mut(k * plen..(k + 1) * plen) else {
            break;
        };
        if ex
            .extract(camera.image, seg.points, slot)
            .map_err(|e| OnnxError::Config(e.to_string()))?
            .is_some()
        {
            in_view.push(i as u32);
        }
    }
    Ok(())
}

/// Which inputs a model takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inputs {
    /// `voxels`, `scales`, `patches`.
    Fused,
    /// `voxels`, `scales`.
    Lidar,
    /// `patches`.
    Vision,
}

impl Inputs {
    /// Uses the LiDAR inputs.
    pub fn lidar(self) -> bool {
        self != Inputs::Vision
    }
    /// Uses the patches.
    pub fn image(self) -> bool {
        self != Inputs::Lidar
    }
}

/// A loaded fused (or baseline) model with its input buffers.
pub struct FusedDescriber {
    session: Session,
    path: PathBuf,
    inputs: Inputs,
    voxelizer: Voxelizer,
    /// What `scales` holds per segment (unused by a vision-only model).
    scale_inputs: ScaleInputs,
    dim: usize,
    patch_size: usize,
    model_id: String,
    sha256: String,
    max_batch: usize,
    voxels: Vec<f32>,
    scales: Vec<f32>,
    patches: Vec<f32>,
    output: Vec<f32>,
    // Declared after the buffers it points into; it never reads them when dropped.
    tensors: BatchTensors,
}

impl std::fmt::Debug for FusedDescriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FusedDescriber")
            .field("path", &self.path)
            .field("model_id", &self.model_id)
            .field("inputs", &self.inputs)
            .field("scale_inputs", &self.scale_inputs)
            .field("dim", &self.dim)
            .field("patch_size", &self.patch_size)
            .finish()
    }
}

impl FusedDescriber {
    /// Loads the model and checks its metadata and inputs.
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
        let get = |key: &str| {
            meta.custom(key)
                .ok_or_else(|| mismatch(format!("no {key} in metadata_props")))
        };
        let model_id = get("oneshot.model_id")?;
        if let Some(want) = &cfg.expected_model_id
            && want != &model_id
        {
            return Err(mismatch(format!(
                "model id '{model_id}', expected '{want}'"
            )));
        }
        let dim: usize = get("oneshot.descriptor_dim")?
            .parse()
            .ok()
            .filter(|&d| d > 0)
            .ok_or_else(|| mismatch("oneshot.descriptor_dim is not a positive integer".into()))?;
        // Without `oneshot.inputs` (the LiDAR-only models of `describe::onnx`, e.g.
        // edge.onnx): LiDAR inputs, checked below like any other.
        let inputs = match meta.custom("oneshot.inputs").as_deref() {
            Some("voxels,scales,patches") => Inputs::Fused,
            Some("voxels,scales") | None => Inputs::Lidar,
            Some("patches") => Inputs::Vision,
            Some(other) => {
                return Err(mismatch(format!("oneshot.inputs '{other}' is not known")));
            }
        };
        let grid = DEFAULT_GRID;
        if inputs.lidar() {
            let g = get("oneshot.grid")?;
            let want = format!("{}x{}x{}", grid.nx, grid.ny, grid.nz);
            if g != want {
                return Err(mismatch(format!("grid {g}, the voxelizer's is {want}")));
            }
        }
        let patch_size: usize = if inputs.image() {
            get("oneshot.patch_size")?
                .parse()
                .ok()
                .filter(|&s| (1..=1024).contains(&s))
                .ok_or_else(|| mismatch("oneshot.patch_size is not in 1..=1024".into()))?
        } else {
            0
        };
        let scales_meta = meta.custom(META_SCALES);
        drop(meta);
        // The width of `scales`, as `OnnxDescriber::load` reads it (3 or 5, with the
        // `oneshot.scales` check); a vision-only model has no `scales`.
        let scale_inputs = if inputs.lidar() {
            scale_inputs_of(&session, scales_meta.as_deref()).map_err(mismatch)?
        } else {
            ScaleInputs::Extent
        };
        let sw = scale_inputs.width();
        let mut want: Vec<(&str, Vec<i64>, bool)> = Vec::new();
        if inputs.lidar() {
            want.push((
                super::onnx::INPUT_VOXELS,
                vec![1, grid.nz as i64, grid.ny as i64, grid.nx as i64],
                true,
            ));
            want.push((super::onnx::INPUT_SCALES, vec![sw as i64], true));
        }
        if inputs.image() {
            let s = patch_size as i64;
            want.push((INPUT_PATCHES, vec![3, s, s], true));
        }
        want.push((super::onnx::OUTPUT_DESCRIPTOR, vec![dim as i64], false));
        let n_in = want.iter().filter(|w| w.2).count();
        if session.inputs().len() != n_in {
            return Err(mismatch(format!(
                "{} inputs, oneshot.inputs names {n_in}",
                session.inputs().len()
            )));
        }
        for (name, rest, is_input) in &want {
            let outlets = if *is_input {
                session.inputs()
            } else {
                session.outputs()
            };
            let (ty, shape) = outlets
                .iter()
                .find(|o| o.name() == *name)
                .and_then(|o| tensor_shape(o.dtype()))
                .ok_or_else(|| mismatch(format!("no tensor named '{name}'")))?;
            if ty != TensorElementType::Float32 {
                return Err(mismatch(format!("'{name}' is {ty:?}, expected float32")));
            }
            if shape.len() != rest.len() + 1 || shape[1..] != rest[..] || shape[0] > 0 {
                return Err(mismatch(format!(
                    "'{name}' has shape {shape:?}, expected [batch (dynamic), {rest:?}]"
                )));
            }
        }
        let b = cfg.max_batch;
        let cells = grid.cells();
        let mut voxels = vec![0.0; if inputs.lidar() { b * cells } else { 0 }];
        let mut scales = vec![0.0; if inputs.lidar() { b * sw } else { 0 }];
        let mut patches = vec![0.0; b * 3 * patch_size * patch_size];
        let mut output = vec![0.0; b * dim];
        let (gz, gy, gx) = (grid.nz as i64, grid.ny as i64, grid.nx as i64);
        let ps = patch_size as i64;
        let mut buffers: Vec<(&mut [f32], Vec<i64>)> = Vec::new();
        if inputs.lidar() {
            buffers.push((&mut voxels, vec![1, gz, gy, gx]));
            buffers.push((&mut scales, vec![sw as i64]));
        }
        if inputs.image() {
            buffers.push((&mut patches, vec![3, ps, ps]));
        }
        buffers.push((&mut output, vec![dim as i64]));
        let tensors = BatchTensors::new(&mut buffers, b).map_err(|e| OnnxError::Runtime {
            path: path.clone(),
            why: format!("input/output tensors: {e}"),
        })?;
        drop(buffers);
        let d = Self {
            session,
            path,
            inputs,
            voxelizer: Voxelizer::new(grid)?,
            scale_inputs,
            dim,
            patch_size,
            model_id,
            sha256,
            max_batch: b,
            voxels,
            scales,
            patches,
            output,
            tensors,
        };
        // One run at the largest batch (zero inputs) sizes ONNX Runtime's arena at load,
        // as `OnnxDescriber::load` does.
        d.tensors
            .run(&d.session, b, input_names(d.inputs))
            .map_err(|why| OnnxError::Runtime {
                path: d.path.clone(),
                why,
            })?;
        Ok(d)
    }

    /// Descriptor size.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The model's inputs.
    pub fn inputs(&self) -> Inputs {
        self.inputs
    }

    /// What the model's `scales` input holds per segment (width 3 or 5; meaningless for a
    /// vision-only model, which has no `scales`).
    pub fn scale_inputs(&self) -> ScaleInputs {
        self.scale_inputs
    }

    /// Side of the patches it takes (0 for a LiDAR-only model).
    pub fn patch_size(&self) -> usize {
        self.patch_size
    }

    /// The model's `oneshot.model_id`.
    pub fn model_id(&self) -> &str {
        &self.model_id
    }

    /// SHA-256 of the model file, lower-case hex.
    pub fn model_sha256(&self) -> &str {
        &self.sha256
    }

    /// Describes segments: `segments[i]` (its points; unused by a vision-only model) with
    /// `patches[i · S·S·3 ..]` (RGB `u8`, row-major; unused by a LiDAR-only model, which
    /// accepts an empty slice); descriptor `i` goes to `out[i · dim ..]`.
    pub fn describe(
        &mut self,
        segments: &[&[Point]],
        patches: &[u8],
        out: &mut [f32],
    ) -> Result<(), OnnxError> {
        self.describe_by(segments.len(), |i| segments.get(i).copied(), patches, out)
    }

    /// As [`FusedDescriber::describe`] for the segments `which` of `view` (patch `j` and
    /// descriptor `j` belong to segment `which[j]`); allocates nothing.
    pub fn describe_view(
        &mut self,
        view: &SegmentsView<'_>,
        which: &[u32],
        patches: &[u8],
        out: &mut [f32],
    ) -> Result<(), OnnxError> {
        self.describe_by(
            which.len(),
            |j| {
                which
                    .get(j)
                    .and_then(|&i| view.get(i as usize))
                    .map(|s| s.points)
            },
            patches,
            out,
        )
    }

    fn describe_by<'p>(
        &mut self,
        n: usize,
        segment: impl Fn(usize) -> Option<&'p [Point]>,
        patches: &[u8],
        out: &mut [f32],
    ) -> Result<(), OnnxError> {
        if out.len() != n * self.dim {
            return Err(OnnxError::Output {
                got: out.len(),
                expected: n * self.dim,
                segments: n,
                dim: self.dim,
            });
        }
        let plen = 3 * self.patch_size * self.patch_size;
        if self.inputs.image() && patches.len() != n * plen {
            return Err(OnnxError::Config(format!(
                "{} patch bytes for {n} segments of {plen}",
                patches.len()
            )));
        }
        let cells = self.voxelizer.grid().cells();
        let sw = self.scale_inputs.width();
        let mb = self.max_batch;
        for (c, o) in out.chunks_mut(mb * self.dim).enumerate() {
            let lo = c * mb;
            let k = o.len() / self.dim;
            if self.inputs.lidar() {
                for j in 0..k {
                    let pts = segment(lo + j)
                        .ok_or_else(|| OnnxError::Config(format!("segment {} missing", lo + j)))?;
                    let mut extent = [0f32; SCALE_DIMS];
                    let a = self.voxelizer.voxelize_into(
                        pts,
                        lo + j,
                        &mut self.voxels[j * cells..(j + 1) * cells],
                        &mut extent,
                    )?;
                    self.scale_inputs
                        .fill(&a, &mut self.scales[j * sw..(j + 1) * sw])?;
                }
            }
            if self.inputs.image() {
                // One planar patch after the other (`B × 3 × S × S`).
                for (src, dst) in patches[lo * plen..(lo + k) * plen]
                    .chunks_exact(plen)
                    .zip(self.patches[..k * plen].chunks_exact_mut(plen))
                {
                    patch_to_chw(src, dst).map_err(|e| OnnxError::Config(e.to_string()))?;
                }
            }
            self.run(k, o)?;
        }
        Ok(())
    }

    fn run(&mut self, n: usize, out: &mut [f32]) -> Result<(), OnnxError> {
        if n == 0 {
            return Ok(());
        }
        let rt = |why: String| OnnxError::Runtime {
            path: self.path.clone(),
            why,
        };
        if n > self.max_batch {
            return Err(rt(format!(
                "batch of {n} is not in 1..=max_batch {}",
                self.max_batch
            )));
        }
        super::onnx::check_output(out, n, self.dim)?;
        self.tensors
            .run(&self.session, n, input_names(self.inputs))
            .map_err(rt)?;
        out[..n * self.dim].copy_from_slice(&self.output[..n * self.dim]);
        Ok(())
    }
}

/// The model's input names, in the order of its tensors.
fn input_names(inputs: Inputs) -> &'static [&'static CStr] {
    match inputs {
        Inputs::Fused => &[c"voxels", c"scales", c"patches"],
        Inputs::Lidar => &[c"voxels", c"scales"],
        Inputs::Vision => &[c"patches"],
    }
}

#[cfg(test)]
mod tests {
    use super::super::onnx::{test_library as lib, test_repo as repo};
    use super::*;

    /// The solid 2.0 × 1.0 × 0.8 m box of `describe::onnx`'s test (voxel x 6..=25,
    /// y 11..=20, z 4..=11), as a point lattice.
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

    /// `fusion.fixture_patch`: pixel (r, c) = (3r, 5c, 7(r + c)) mod 256, RGB row-major.
    fn fixture_patch(size: usize) -> Vec<u8> {
        let mut p = Vec::with_capacity(size * size * 3);
        for r in 0..size {
            for c in 0..size {
                p.push(((3 * r) % 256) as u8);
                p.push(((5 * c) % 256) as u8);
                p.push(((7 * (r + c)) % 256) as u8);
            }
        }
        p
    }

    /// The shipped fused model and its baselines reproduce torch's descriptors of the box
    /// and the fixture patch (written at export), through the Rust voxelizer and patch
    /// conversion; batches across `max_batch` give the same; wrong buffers are errors.
    #[test]
    fn shipped_fused_models_match_torch() {
        let Some(lib) = lib() else { return };
        for (name, id, inputs) in [
            ("vision", "fusion-vision-v1", Inputs::Vision),
            ("lidar", "fusion-lidar-v1", Inputs::Lidar),
            ("fused", "fused-v1", Inputs::Fused),
        ] {
            let path = repo().join("models").join(format!("{name}.onnx"));
            let cfg = OnnxConfig {
                model_path: path.clone(),
                library_path: Some(lib.clone()),
                max_batch: 4,
                ..OnnxConfig::default()
            };
            let mut d = FusedDescriber::load(&cfg).expect("load");
            assert_eq!((d.model_id(), d.inputs(), d.dim()), (id, inputs, 64));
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
            let s = d.patch_size().max(1);
            let b = lattice_box();
            let n = 6;
            let segs: Vec<&[Point]> = (0..n).map(|_| &b[..]).collect();
            let one = if inputs.image() {
                fixture_patch(s)
            } else {
                Vec::new()
            };
            let patches: Vec<u8> = (0..n).flat_map(|_| one.iter().copied()).collect();
            let mut out = vec![0.0; n * 64];
            d.describe(&segs, &patches, &mut out).expect("describe");
            for i in 0..n {
                for k in 0..64 {
                    let got = out[i * 64 + k];
                    assert!(
                        (got - want[k]).abs() < 1e-3,
                        "{name} [{i}][{k}] {got} vs {}",
                        want[k]
                    );
                }
            }
            let mut short = vec![0.0; 64];
            assert!(d.describe(&segs, &patches, &mut short).is_err());
            if inputs.image() {
                assert!(d.describe(&segs, &patches[1..], &mut out).is_err());
            }
        }
        // The edge models have no oneshot.inputs: loaded as LiDAR only, each reproduces
        // its own fixture (torch's descriptor of the same box), edge.onnx (edge-v4) with
        // scales of width 5, edge-v3.onnx with width 3.
        for (name, id, scales) in [
            ("edge", "edge-v4", ScaleInputs::ExtentHeight),
            ("edge-v3", "edge-v3", ScaleInputs::Extent),
        ] {
            let cfg = OnnxConfig {
                model_path: repo().join("models").join(format!("{name}.onnx")),
                library_path: Some(lib.clone()),
                ..OnnxConfig::default()
            };
            let mut d = FusedDescriber::load(&cfg).expect("edge model as a LiDAR-only model");
            assert_eq!(
                (d.model_id(), d.inputs(), d.patch_size(), d.scale_inputs()),
                (id, Inputs::Lidar, 0, scales)
            );
            let fx: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(
                    repo().join("models").join(format!("{name}.fixture.json")),
                )
                .expect("fixture"),
            )
            .expect("json");
            let b = lattice_box();
            let mut out = vec![0.0; 64];
            d.describe(&[&b], &[], &mut out).expect("describe");
            for (k, w) in fx["descriptor"]
                .as_array()
                .expect("array")
                .iter()
                .enumerate()
            {
                let w = w.as_f64().expect("number") as f32;
                assert!((out[k] - w).abs() < 1e-4, "{name} [{k}] {} vs {w}", out[k]);
            }
        }
    }

    /// A fused scan with the LiDAR-only model of width 5 (`edge.onnx`, edge-v4) loaded
    /// here: the segments in the camera's view go through `fused.onnx` (width 5 too, on
    /// edge-v4's trunk; edge-v3, width 3, is the LiDAR-only case of the test above), the
    /// others through the LiDAR model, whose descriptors are exactly those of
    /// `OnnxDescriber` with the same file; the width-5 probe model (it returns its `scales`
    /// input) gets each out-of-view segment's own z_min, z_max.
    #[test]
    fn fused_scan_with_a_width5_lidar_model_matches_onnx_describer() {
        use crate::describe::SegmentDescriber;
        use crate::describe::onnx::OnnxDescriber;
        use crate::describe::onnx::tests::{SIDE_BOXES, boxes_scan};
        use crate::segment::synth::Aabb;
        use crate::segment::{SegmentationConfig, Segmenter};
        let Some(lib) = lib() else { return };
        // One box ahead of the camera (+x), four beside or behind it.
        let [left, right] = SIDE_BOXES;
        let ahead = Aabb {
            min: [12.0, -1.0, -1.73],
            max: [14.0, 1.0, 0.5],
        };
        let behind = Aabb {
            min: [-9.0, -2.0, -1.73],
            max: [-7.0, 2.0, -0.5],
        };
        let behind_right = Aabb {
            min: [-5.0, -9.0, -1.73],
            max: [-4.0, -6.0, 0.8],
        };
        let (sensor, pts, layout) = boxes_scan(&[ahead, left, right, behind, behind_right]);
        let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let view = seg.segment(&pts, Some(&layout)).expect("segment");
        let cfg = |path: PathBuf| OnnxConfig {
            model_path: path,
            library_path: Some(lib.clone()),
            max_batch: 2,
            ..OnnxConfig::default()
        };
        let edge = repo().join("models/edge.onnx");
        let mut fused =
            FusedDescriber::load(&cfg(repo().join("models/fused.onnx"))).expect("fused");
        let mut lidar = FusedDescriber::load(&cfg(edge.clone())).expect("edge.onnx");
        assert_eq!(fused.scale_inputs(), ScaleInputs::ExtentHeight);
        assert_eq!(
            (lidar.model_id(), lidar.inputs(), lidar.scale_inputs()),
            ("edge-v4", Inputs::Lidar, ScaleInputs::ExtentHeight)
        );
        let camera = CameraModel::new(
            1241,
            376,
            &nalgebra::Matrix3x4::from_row_slice(&crate::sim::output::KITTI_P[2]),
            &crate::sim::output::kitti_tr(),
        );
        let image = RgbImage::from_pixel(1241, 376, image::Rgb([90, 120, 150]));
        let frame = CameraFrame {
            image: &image,
            camera: &camera,
        };
        let s = fused.patch_size();
        let plen = 3 * s * s;
        let mut in_view = Vec::with_capacity(view.len());
        let mut patches = vec![0u8; view.len() * plen];
        patches_in_view(s, &frame, &view, &mut in_view, &mut patches).expect("patches");
        let others: Vec<u32> = (0..view.len() as u32)
            .filter(|i| !in_view.contains(i))
            .collect();
        assert!(
            !in_view.is_empty() && others.len() >= 3,
            "{} in view, {} out of view",
            in_view.len(),
            others.len()
        );
        let nv = in_view.len();
        let mut fused_out = vec![0.0; nv * 64];
        fused
            .describe_view(&view, &in_view, &patches[..nv * plen], &mut fused_out)
            .expect("fused");
        assert!(fused_out.iter().all(|v| v.is_finite()));
        let mut lidar_out = vec![0.0; others.len() * 64];
        lidar
            .describe_view(&view, &others, &[], &mut lidar_out)
            .expect("lidar");
        // The localizer's way: OnnxDescriber on the segments not in view (same batches of 2).
        let mut onnx = OnnxDescriber::load(&cfg(edge)).expect("edge.onnx");
        let mut skip = vec![false; view.len()];
        for &i in &in_view {
            skip[i as usize] = true;
        }
        let mut want = vec![0f32; view.len() * 64];
        SegmentDescriber::describe_except(&mut onnx, &view, &skip, &mut want).expect("onnx");
        for (j, &i) in others.iter().enumerate() {
            let i = i as usize;
            assert_eq!(
                lidar_out[j * 64..(j + 1) * 64],
                want[i * 64..(i + 1) * 64],
                "segment {i}"
            );
        }
        // The height of each segment reaches a width-5 model loaded here.
        let probe = repo().join("models/tests/scales_probe/width5.onnx");
        let mut probe = FusedDescriber::load(&cfg(probe)).expect("probe");
        assert_eq!(probe.scale_inputs(), ScaleInputs::ExtentHeight);
        probe
            .describe_view(&view, &others, &[], &mut lidar_out)
            .expect("probe");
        for (j, &i) in others.iter().enumerate() {
            let seg = view.get(i as usize).expect("segment");
            let zs = seg.points.iter().filter(|p| p.is_finite()).map(|p| p.z);
            let lo = zs.clone().fold(f32::INFINITY, f32::min);
            let hi = zs.fold(f32::NEG_INFINITY, f32::max);
            let row = &lidar_out[j * 64..(j + 1) * 64];
            assert!(
                (row[3] - lo).abs() < 1e-5 && (row[4] - hi).abs() < 1e-5 && lo < hi,
                "segment {i}: {:?} vs z {lo}..{hi}",
                &row[..5]
            );
        }
    }

    /// The scales checks of `OnnxDescriber` apply to the models loaded here: width 5
    /// without `oneshot.scales`, or a width the voxelizer cannot fill, is a mismatch that
    /// names the file.
    #[test]
    fn fused_loader_checks_the_scales_width() {
        let Some(lib) = lib() else { return };
        for (name, says) in crate::describe::onnx::tests::BAD_SCALES_PROBES {
            let e = FusedDescriber::load(&OnnxConfig {
                model_path: repo().join("models/tests/scales_probe").join(name),
                library_path: Some(lib.clone()),
                max_batch: 2,
                ..OnnxConfig::default()
            })
            .expect_err(name);
            assert!(matches!(e, OnnxError::Mismatch { .. }), "{name}: {e}");
            let msg = e.to_string();
            assert!(msg.contains(says) && msg.contains(name), "{name}: {msg}");
        }
    }
}
