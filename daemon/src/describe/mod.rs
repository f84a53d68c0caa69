//! Segment descriptors: a fixed-length `f32` vector per segment, compared by Euclidean
//! distance in the matching stage.
//!
//! A [`SegmentDescriber`] describes a whole frame's segments in one batch into a
//! caller-provided buffer (`segments × dim` floats, row-major), so a learned model can
//! run one inference per frame and the localizer allocates nothing per scan. Each
//! describer names its model (`model_id`) and the SHA-256 of its weights
//! (`model_sha256`): a map records both and refuses a describer with other values.
//!
//! Describers: [`eigen::EigenDescriber`] (hand-made shape features, no weights), used by
//! the localizer today; [`onnx::OnnxDescriber`] (SegMap voxelization, [`voxel`], and a
//! learned 3D CNN run with ONNX Runtime) has the same batched shape and is next to be
//! put behind this trait. [`dataset`] writes training segments, [`retrieval`] scores
//! descriptors with the paper's retrieval protocol.

pub mod context;
pub mod dataset;
pub mod eigen;
pub mod fused;
pub mod intensity;
pub mod onnx;
pub mod overlap;
pub mod patch;
pub mod pool;
pub mod retrieval;
pub mod voxel;

use crate::segment::SegmentsView;

pub use eigen::EigenDescriber;

/// Errors from description.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DescribeError {
    /// The output buffer cannot hold `segments × dim` values.
    #[error("descriptor buffer holds {got} floats, {segments} segments × {dim} need {needed}")]
    BufferTooSmall {
        /// Floats in the buffer.
        got: usize,
        /// Floats needed.
        needed: usize,
        /// Segments to describe.
        segments: usize,
        /// Descriptor dimension.
        dim: usize,
    },
    /// No describer of that name is known.
    #[error(
        "unknown descriptor model '{0}' (known: eigen, or an .onnx file; either with '+int' or \
         '+int:FULL_SCALE' (the returns' intensity), then '+ctx' (the scan context), then '+pool' \
         (the neighbours' pooled rows) appended)"
    )]
    UnknownModel(String),
    /// The model failed on a batch (learned describers).
    #[error("descriptor model '{model}': {why}")]
    Model {
        /// The model id.
        model: String,
        /// What went wrong.
        why: String,
    },
}

/// Turns segments into descriptor vectors.
pub trait SegmentDescriber: Send {
    /// Length of one descriptor.
    fn dim(&self) -> usize;
    /// The leading values of a row that describe the segment itself (its shape), not
    /// its surroundings: all of them, except for [`context::ContextDescriber`] and
    /// [`pool::PoolDescriber`] (their inner describer's). The map merges repeated observations of a segment on these.
    fn shape_dim(&self) -> usize {
        self.dim()
    }
    /// The model's name and version, e.g. `eigen-v1`.
    fn model_id(&self) -> &str;
    /// SHA-256 of the model's weights (for a weight-free describer: of its definition).
    fn model_sha256(&self) -> [u8; 32];
    /// Describes every segment of `segments`, segment `i` into
    /// `out[i·dim .. (i+1)·dim]`. `out` must hold at least `segments.len() × dim` floats.
    fn describe(
        &mut self,
        segments: &SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), DescribeError>;
    /// As [`SegmentDescriber::describe`], but the rows of the segments with `skip[i]`
    /// true need not be written (the localizer describes those with the fused model).
    /// The default describes every segment.
    fn describe_except(
        &mut self,
        segments: &SegmentsView<'_>,
        skip: &[bool],
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        let _ = skip;
        self.describe(segments, out)
    }
}

/// Spreads `n` rows of `d_in` floats, contiguous at the start of `out`, to a stride of
/// `d ≥ d_in` and lets `tail(i, row_tail)` write the `d − d_in` floats after row `i`
/// (what the wrapping describers `+int`, `+ctx` and `+pool` append). The last row moves
/// first: row `i` goes from `i·d_in` to `i·d ≥ i·d_in`, never over a row not yet moved.
pub(crate) fn spread_rows(
    out: &mut [f32],
    n: usize,
    d_in: usize,
    d: usize,
    mut tail: impl FnMut(usize, &mut [f32]),
) {
    for i in (0..n).rev() {
        out.copy_within(i * d_in..(i + 1) * d_in, i * d);
        tail(i, &mut out[i * d + d_in..(i + 1) * d]);
    }
}

/// Checks the buffer size for a batch of `segments` descriptors of `dim` floats.
pub fn check_buffer(segments: usize, dim: usize, out: &[f32]) -> Result<(), DescribeError> {
    let needed = segments * dim;
    if out.len() < needed {
        return Err(DescribeError::BufferTooSmall {
            got: out.len(),
            needed,
            segments,
            dim,
        });
    }
    Ok(())
}

/// A `--model` name taken apart: `INNER[+int[:FULL_SCALE]][+ctx][+pool]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelName<'a> {
    /// `eigen` or the path of an `.onnx` model (not checked here).
    pub inner: &'a str,
    /// `+int` (the full scale found per scan) or `+int:FULL_SCALE`.
    pub intensity: Option<intensity::FullScale>,
    /// `+ctx`: the scan context.
    pub context: bool,
    /// `+pool`: the neighbours' pooled shape rows.
    pub pool: bool,
}

/// Takes a `--model` name apart ([`ModelName`]). A full scale that is not a finite
/// number above 0 is an error naming the whole name.
pub fn parse_model_name(name: &str) -> Result<ModelName<'_>, DescribeError> {
    let (rest, pool) = match name.strip_suffix(POOL_SUFFIX) {
        Some(rest) => (rest, true),
        None => (name, false),
    };
    let (rest, context) = match rest.strip_suffix(CONTEXT_SUFFIX) {
        Some(rest) => (rest, true),
        None => (rest, false),
    };
    let (inner, intensity) = match rest.rfind(INTENSITY_SUFFIX) {
        Some(at) => {
            let tail = &rest[at + INTENSITY_SUFFIX.len()..];
            if tail.is_empty() {
                (&rest[..at], Some(intensity::FullScale::Auto))
            } else if let Some(scale) = tail.strip_prefix(':') {
                match scale.parse::<f32>() {
                    Ok(v) if v.is_finite() && v > 0.0 => {
                        (&rest[..at], Some(intensity::FullScale::Fixed(v)))
                    }
                    _ => return Err(DescribeError::UnknownModel(name.to_string())),
                }
            } else {
                // "+int" inside a path, not a suffix.
                (rest, None)
            }
        }
        None => (rest, None),
    };
    Ok(ModelName {
        inner,
        intensity,
        context,
        pool,
    })
}

/// The `--model` of `map build` and `localize` and the daemon's `map.model` when none is
/// given: the eigenvalue descriptor and the returns' intensity (README, "Descriptors":
/// it localized every scan of the simulated demo drive, with no ONNX Runtime).
pub const DEFAULT_MODEL: &str = "eigen+int";

/// The describer for a `--model` name: `eigen`, or the path of an `.onnx`
/// model (ONNX Runtime from `ORT_DYLIB_PATH`, one thread, batches of 64); either with
/// `+int` (the intensity's full scale found per scan) or `+int:FULL_SCALE` appended gets
/// the returns' intensity of [`intensity`] after its rows, and then with `+ctx` the scan
/// context of [`context`], and then with `+pool` the neighbours' pooled rows of [`pool`].
pub fn by_name(name: &str) -> Result<Box<dyn SegmentDescriber>, DescribeError> {
    by_parsed_name(&parse_model_name(name)?, None)
}

/// The `--model` name that makes the describer with model id `id` and SHA-256 `sha256`
/// when that describer needs no file (`eigen-v1+int-v1` → `eigen+int`); `None` for an
/// ONNX model (its file's path is not in the id) or a model this build does not make
/// (e.g. `ctx-v1`, or another SHA-256).
pub fn name_for_model(id: &str, sha256: &[u8; 32]) -> Option<String> {
    let mut parts = id.split('+');
    if parts.next()? != eigen::MODEL_ID {
        return None;
    }
    let mut name = String::from("eigen");
    for part in parts {
        name.push_str(match part {
            intensity::INTENSITY_ID => INTENSITY_SUFFIX,
            context::CONTEXT_ID => CONTEXT_SUFFIX,
            pool::POOL_ID => POOL_SUFFIX,
            _ => return None,
        });
    }
    // The grammar fixes the order: a name that does not make this model is not its name.
    by_name(&name)
        .ok()
        .filter(|d| d.model_id() == id && d.model_sha256() == *sha256)
        .map(|_| name)
}

/// ` (--model NAME, config map.model = "NAME")` with the [`name_for_model`] of a map's
/// model, for the errors that refuse a describer; empty where it has none.
pub fn model_name_hint(id: &str, sha256: &[u8; 32]) -> Box<str> {
    name_for_model(id, sha256)
        .map(|n| format!(" (--model {n}, config map.model = \"{n}\")"))
        .unwrap_or_default()
        .into()
}

/// [`by_name`] of a name taken apart, its ONNX model loaded with ONNX Runtime from
/// `ort_library` (default: `ORT_DYLIB_PATH`).
pub fn by_parsed_name(
    parsed: &ModelName<'_>,
    ort_library: Option<std::path::PathBuf>,
) -> Result<Box<dyn SegmentDescriber>, DescribeError> {
    let mut d = plain_by_name(parsed.inner, ort_library)?;
    if let Some(full_scale) = parsed.intensity {
        d = Box::new(intensity::IntensityDescriber::new(d, full_scale)?);
    }
    if parsed.context {
        d = Box::new(context::ContextDescriber::new(d));
    }
    if parsed.pool {
        d = Box::new(pool::PoolDescriber::new(d));
    }
    Ok(d)
}

/// [`by_name`] without the suffixes.
fn plain_by_name(
    name: &str,
    ort_library: Option<std::path::PathBuf>,
) -> Result<Box<dyn SegmentDescriber>, DescribeError> {
    match name {
        "eigen" | eigen::MODEL_ID => Ok(Box::new(EigenDescriber::new())),
        path if path.ends_with(".onnx") => {
            let cfg = onnx::OnnxConfig {
                model_path: path.into(),
                library_path: ort_library,
                ..onnx::OnnxConfig::default()
            };
            let d = onnx::OnnxDescriber::load(&cfg).map_err(|e| DescribeError::Model {
                model: path.to_string(),
                why: e.to_string(),
            })?;
            Ok(Box::new(d))
        }
        other => Err(DescribeError::UnknownModel(other.to_string())),
    }
}

/// What a `--model` name ends with to add the neighbours' pooled rows (`eigen+pool`,
/// `edge.onnx+int+ctx+pool`).
pub const POOL_SUFFIX: &str = "+pool";
/// What a `--model` name ends with (before any `+pool`) to add the scan context (`eigen+ctx`).
pub const CONTEXT_SUFFIX: &str = "+ctx";
/// What a `--model` name has after the model (before any `+ctx`) to add the returns'
/// intensity (`eigen+int`, `eigen+int:255+ctx`).
pub const INTENSITY_SUFFIX: &str = "+int";

/// Lower-case hex of a digest.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Scenes for the wrapping describers' tests.
#[cfg(test)]
pub(crate) mod test_scenes {
    use crate::cloud::Point;
    use crate::segment::synth::Aabb;
    use crate::segment::{SegmentationConfig, Segmenter};
    use crate::sensor::SensorModel;

    /// A scan of boxes (centre x, y; height above the ground), the sensor 1.73 m up.
    pub(crate) fn scan(boxes: &[(f32, f32, f32)]) -> Vec<Point> {
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        let aabbs: Vec<Aabb> = boxes
            .iter()
            .map(|&(x, y, h)| Aabb {
                min: [x - 0.4, y - 0.4, -1.73],
                max: [x + 0.4, y + 0.4, h - 1.73],
            })
            .collect();
        crate::segment::synth::scan(&sensor, Some(-1.73), &aabbs).0
    }

    /// The default segmenter of a VLP-16.
    pub(crate) fn segmenter() -> Segmenter {
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_name_of_a_file_free_model_id_makes_that_describer() {
        for name in [
            "eigen",
            "eigen+int",
            "eigen+ctx",
            "eigen+pool",
            "eigen+int+ctx",
            "eigen+int+pool",
            "eigen+ctx+pool",
            "eigen+int+ctx+pool",
        ] {
            let d = by_name(name).expect(name);
            let (id, sha) = (d.model_id(), d.model_sha256());
            assert_eq!(name_for_model(id, &sha).as_deref(), Some(name), "{id}");
            let mut other = sha;
            other[0] ^= 1;
            assert_eq!(
                name_for_model(id, &other),
                None,
                "{id} with another SHA-256"
            );
        }
        let sha = by_name("eigen").expect("eigen").model_sha256();
        // An ONNX model's id does not say where its file is; an older or a reordered id is
        // not one this build makes.
        for id in [
            "edge-v4",
            "edge-v4+int-v1",
            "eigen-v1+ctx-v1",
            "eigen-v1+ctx-v2+int-v1",
            "eigen-v2",
            "",
        ] {
            assert_eq!(name_for_model(id, &sha), None, "{id}");
        }
    }
}
