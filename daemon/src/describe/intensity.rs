//! The intensity of a segment's returns (`int-v1`): what its surface is made of.
//!
//! Shape alone leaves many segments alike: a façade piece, a tree crown or a parked car
//! looks like hundreds of others in a map, at the few rings a 16-beam scan puts on it. The
//! returns' intensity (reflectance, remission) depends on the material and far less on the
//! viewpoint, so two views of one object agree in it where two objects of one shape often do
//! not. [`intensity_of`] writes a segment's intensity as `2 + BINS` values: the mean and the
//! standard deviation of its returns' intensities divided by the sensor's full scale
//! (clamped to `[0, 1]`), and the histogram of those values over `[0, 1)` in [`BINS`] equal
//! bins as shares of the returns (1 falls in the last bin), each times [`WEIGHT`]. Returns whose
//! intensity is not finite do not count; a segment without any gets zeros.
//!
//! The full scale is what the sensor's intensity reads at full reflectance: 1 for KITTI's
//! `.bin` files and the simulator (remission 0..1), 255 for a driver that passes 8-bit
//! Velodyne or Ouster reflectivity as it comes (the frame contract carries intensity "as the
//! sensor reports it"). [`FullScale::Auto`] (`+int`, the default) takes it per scan from the
//! largest finite intensity of the scan's segments: 1 when that is at most 1, else 255 when
//! at most 255, else 65535 (a real 8- or 16-bit scan always has returns above 1: a scan that
//! does not is read as 0..1). `+int:S` states it. It is not part of the hashed
//! [`DEFINITION`]: a map built from one sensor stays usable from another.
//!
//! Weight and bins were chosen on the validation worlds of `make model` (urban-loop seed 11,
//! suburb seed 7, 0.3 scale; never the test world), the measured figures are in the README
//! ("Descriptors") and `models/edge.md`. [`IntensityDescriber`] appends it to any
//! describer's rows (`eigen+int`, `models/edge.onnx+int`, and with the scan context
//! `models/edge.onnx+int+ctx`).

use super::{DescribeError, SegmentDescriber, check_buffer, spread_rows};
use crate::cloud::Point;
use crate::segment::SegmentsView;
use sha2::{Digest, Sha256};

/// Id appended to the inner describer's (`+int-v1`).
pub const INTENSITY_ID: &str = "int-v1";
/// Histogram bins over `[0, 1)` of intensity / full scale.
pub const BINS: usize = 16;
/// Values appended per segment: mean, standard deviation, then the histogram.
pub const DIM: usize = 2 + BINS;
/// Scale of every value against the inner descriptor's distances.
pub const WEIGHT: f32 = 7.0;
/// The exact definition, hashed with the inner model's SHA-256.
pub const DEFINITION: &str = "int-v1: of the returns' intensity / full scale (finite ones, clamped to [0, 1]): 7 * mean, 7 * standard deviation, then 7 * the share in each of 16 equal bins over [0, 1), 1 in the last";

/// The SHA-256 of a describer with the intensity, from its inner describer's:
/// SHA-256(inner SHA-256 bytes ‖ [`DEFINITION`]).
pub fn sha256_of(inner: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(inner);
    h.update(DEFINITION.as_bytes());
    h.finalize().into()
}

/// Writes the intensity values of `points` (intensity divided by `full_scale`) into `out`.
pub fn intensity_of(points: &[Point], full_scale: f32, out: &mut [f32; DIM]) {
    *out = [0.0; DIM];
    let scale = 1.0 / full_scale;
    let (mut n, mut sum, mut sum2) = (0u32, 0f64, 0f64);
    for p in points {
        let v = p.intensity * scale;
        if !v.is_finite() {
            continue;
        }
        // Above the full scale (or below 0) counts as the full scale (or 0): a sensor
        // whose full scale was not stated gives a block of bounded values, not one that
        // outweighs the shape.
        let v = v.clamp(0.0, 1.0);
        n += 1;
        sum += f64::from(v);
        sum2 += f64::from(v) * f64::from(v);
        // Clamped into [0, BINS - 1]; the cast of a finite, clamped value is exact.
        let bin = (v * BINS as f32).clamp(0.0, (BINS - 1) as f32) as usize;
        out[2 + bin] += 1.0;
    }
    if n == 0 {
        return;
    }
    let nf = f64::from(n);
    let mean = sum / nf;
    let var = (sum2 / nf - mean * mean).max(0.0);
    out[0] = WEIGHT * mean as f32;
    out[1] = WEIGHT * var.sqrt() as f32;
    let share = WEIGHT / n as f32;
    for v in &mut out[2..] {
        *v *= share;
    }
}

/// A describer whose rows are its inner describer's, then the segment's intensity
/// ([`intensity_of`]).
pub struct IntensityDescriber {
    inner: Box<dyn SegmentDescriber>,
    id: String,
    sha256: [u8; 32],
    full_scale: FullScale,
}

/// The intensity's full scale: stated, or found per scan ([`auto_full_scale`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FullScale {
    /// From the scan's largest finite intensity ([`auto_full_scale`]).
    Auto,
    /// Stated (finite, > 0).
    Fixed(f32),
}

impl FullScale {
    /// The full scale for a scan whose segments are `segments`.
    pub fn of_scan(self, segments: &SegmentsView<'_>) -> f32 {
        match self {
            FullScale::Fixed(v) => v,
            FullScale::Auto => {
                let max = segments
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .map(|p| p.intensity)
                    .filter(|v| v.is_finite())
                    .fold(0f32, f32::max);
                auto_full_scale(max)
            }
        }
    }
}

/// The full scale of a scan whose largest finite intensity is `max`: 1 (0..1 remission)
/// when `max` ≤ 1, 255 (8-bit reflectivity) when ≤ 255, else 65535.
pub fn auto_full_scale(max: f32) -> f32 {
    if max <= 1.0 {
        1.0
    } else if max <= 255.0 {
        255.0
    } else {
        65535.0
    }
}

impl IntensityDescriber {
    /// Wraps `inner`; intensities are divided by `full_scale` (a stated one finite and
    /// > 0, else an error naming it).
    pub fn new(
        inner: Box<dyn SegmentDescriber>,
        full_scale: FullScale,
    ) -> Result<Self, DescribeError> {
        if let FullScale::Fixed(v) = full_scale
            && !(v.is_finite() && v > 0.0)
        {
            return Err(DescribeError::Model {
                model: format!("{}+{INTENSITY_ID}", inner.model_id()),
                why: format!("intensity full scale {v} must be finite and > 0"),
            });
        }
        Ok(Self {
            id: format!("{}+{INTENSITY_ID}", inner.model_id()),
            sha256: sha256_of(&inner.model_sha256()),
            inner,
            full_scale,
        })
    }

    /// Spreads the inner rows (contiguous at the start of `out`) to this describer's
    /// stride and writes each segment's intensity after its row.
    fn append_intensity(&self, segments: &SegmentsView<'_>, out: &mut [f32]) {
        let (d_in, d) = (self.inner.dim(), self.dim());
        let n = segments.len();
        let mut row = [0f32; DIM];
        let full_scale = self.full_scale.of_scan(segments);
        spread_rows(out, n, d_in, d, |i, tail| {
            if let Some(s) = segments.get(i) {
                intensity_of(s.points, full_scale, &mut row);
            }
            tail.copy_from_slice(&row);
        });
    }
}

impl SegmentDescriber for IntensityDescriber {
    fn dim(&self) -> usize {
        self.inner.dim() + DIM
    }

    /// The intensity describes the segment itself: the map merges observations on it too.
    fn shape_dim(&self) -> usize {
        self.inner.shape_dim() + DIM
    }

    fn model_id(&self) -> &str {
        &self.id
    }

    fn model_sha256(&self) -> [u8; 32] {
        self.sha256
    }

    fn describe(
        &mut self,
        segments: &SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        check_buffer(segments.len(), self.dim(), out)?;
        self.inner.describe(segments, out)?;
        self.append_intensity(segments, out);
        Ok(())
    }

    fn describe_except(
        &mut self,
        segments: &SegmentsView<'_>,
        skip: &[bool],
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        check_buffer(segments.len(), self.dim(), out)?;
        self.inner.describe_except(segments, skip, out)?;
        self.append_intensity(segments, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::describe::EigenDescriber;

    fn pt(intensity: f32) -> Point {
        Point {
            x: 5.0,
            y: 0.0,
            z: 0.0,
            intensity,
        }
    }

    #[test]
    fn mean_spread_and_shares_of_the_returns() {
        // Intensities 0.1, 0.1, 0.3, 0.5 (full scale 1): mean 0.25, standard deviation
        // sqrt((0.0225·2 + 0.0025 + 0.0625) / 4) = sqrt(0.0275); bins of 1/16: 0.1 → 1,
        // 0.3 → 4, 0.5 → 8.
        let pts = [pt(0.1), pt(0.1), pt(0.3), pt(0.5)];
        let mut out = [f32::NAN; DIM];
        intensity_of(&pts, 1.0, &mut out);
        assert!((out[0] - WEIGHT * 0.25).abs() < 1e-5, "{}", out[0]);
        assert!(
            (out[1] - WEIGHT * 0.0275f32.sqrt()).abs() < 1e-5,
            "{}",
            out[1]
        );
        let mut want = [0f32; BINS];
        want[1] = WEIGHT * 0.5;
        want[4] = WEIGHT * 0.25;
        want[8] = WEIGHT * 0.25;
        for (b, (g, w)) in out[2..].iter().zip(want).enumerate() {
            assert!((g - w).abs() < 1e-6, "bin {b}: {g} against {w}");
        }
        // The same returns as 8-bit reflectivity with full scale 255 give the same values.
        let raw = [pt(25.5), pt(25.5), pt(76.5), pt(127.5)];
        let mut out255 = [0f32; DIM];
        intensity_of(&raw, 255.0, &mut out255);
        for (a, b) in out.iter().zip(out255) {
            assert!((a - b).abs() < 1e-5, "{a} against {b}");
        }
    }

    #[test]
    fn bad_intensities_are_left_out_and_out_of_range_ones_clamped() {
        let pts = [pt(f32::NAN), pt(f32::INFINITY), pt(-0.5), pt(3.0)];
        let mut out = [f32::NAN; DIM];
        intensity_of(&pts, 1.0, &mut out);
        // Two finite returns, clamped: -0.5 → 0 in the first bin, 3.0 → 1 in the last.
        assert_eq!(out[2], WEIGHT * 0.5);
        assert_eq!(out[2 + BINS - 1], WEIGHT * 0.5);
        assert!((out[0] - WEIGHT * 0.5).abs() < 1e-5, "{}", out[0]);
        assert!((out[1] - WEIGHT * 0.5).abs() < 1e-5, "{}", out[1]);
        // 8-bit reflectivity read with the default full scale of 1: every value at full
        // scale, a bounded block (mean 7, no spread), not one that outweighs the shape.
        let raw = [pt(40.0), pt(200.0), pt(255.0)];
        intensity_of(&raw, 1.0, &mut out);
        assert!(out.iter().all(|v| v.abs() <= WEIGHT), "{out:?}");
        assert_eq!(out[0], WEIGHT);
        let mut none = [f32::NAN; DIM];
        intensity_of(&[pt(f32::NAN)], 1.0, &mut none);
        assert_eq!(none, [0.0; DIM], "no finite return: zeros");
        intensity_of(&[], 1.0, &mut none);
        assert_eq!(none, [0.0; DIM], "no return: zeros");
    }

    #[test]
    fn model_names_take_the_suffix_with_or_without_a_full_scale() {
        use crate::describe::{ModelName, by_name, parse_model_name};
        let parsed = |n| parse_model_name(n).expect("name");
        assert_eq!(
            parsed("eigen+int"),
            ModelName {
                inner: "eigen",
                intensity: Some(FullScale::Auto),
                context: false,
                pool: false
            }
        );
        assert_eq!(
            parsed("m/edge.onnx+int:255+ctx"),
            ModelName {
                inner: "m/edge.onnx",
                intensity: Some(FullScale::Fixed(255.0)),
                context: true,
                pool: false
            }
        );
        assert_eq!(
            parsed("a+int/edge.onnx+ctx"),
            ModelName {
                inner: "a+int/edge.onnx",
                intensity: None,
                context: true,
                pool: false
            }
        );
        assert_eq!(
            parsed("m/edge.onnx+int+ctx+pool"),
            ModelName {
                inner: "m/edge.onnx",
                intensity: Some(FullScale::Auto),
                context: true,
                pool: true
            }
        );
        assert_eq!(
            parsed("eigen+pool"),
            ModelName {
                inner: "eigen",
                intensity: None,
                context: false,
                pool: true
            }
        );
        for bad in [
            "eigen+int:0",
            "eigen+int:-3",
            "eigen+int:abc",
            "eigen+int:inf",
        ] {
            assert!(
                matches!(parse_model_name(bad), Err(DescribeError::UnknownModel(m)) if m == bad),
                "{bad}"
            );
        }
        let d = by_name("eigen+int+ctx").expect("eigen+int+ctx");
        assert_eq!(d.model_id(), "eigen-v1+int-v1+ctx-v2");
        assert_eq!(
            d.dim(),
            crate::describe::eigen::DIM + DIM + crate::describe::context::DIM
        );
        assert_eq!(d.shape_dim(), crate::describe::eigen::DIM + DIM);
        assert_eq!(
            d.model_sha256(),
            crate::describe::context::sha256_of(&sha256_of(&crate::describe::eigen::MODEL_SHA256))
        );
        // The full scale is not hashed: maps stay usable across sensors.
        let raw = by_name("eigen+int:255").expect("eigen+int:255");
        assert_eq!(
            raw.model_sha256(),
            by_name("eigen+int").expect("eigen+int").model_sha256()
        );
    }

    #[test]
    fn the_automatic_full_scale_reads_the_scans_largest_intensity() {
        assert_eq!(auto_full_scale(0.0), 1.0);
        assert_eq!(auto_full_scale(0.99), 1.0);
        assert_eq!(auto_full_scale(1.0), 1.0);
        assert_eq!(auto_full_scale(1.5), 255.0);
        assert_eq!(auto_full_scale(255.0), 255.0);
        assert_eq!(auto_full_scale(256.0), 65535.0);
    }

    #[test]
    fn the_hashed_definition_states_the_constants() {
        for part in [
            format!("{INTENSITY_ID}:"),
            format!("{WEIGHT} * mean"),
            format!("{BINS} equal bins over [0, 1)"),
        ] {
            assert!(DEFINITION.contains(&part), "{part:?} not in {DEFINITION:?}");
        }
    }

    #[test]
    fn wraps_the_inner_rows_and_names_itself() {
        use crate::segment::synth::Aabb;
        use crate::segment::{SegmentationConfig, Segmenter};
        use crate::sensor::SensorModel;
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        let boxes = [(8.0f32, 0.0f32), (0.0, 9.0), (-7.0, -3.0)];
        let aabbs: Vec<Aabb> = boxes
            .iter()
            .map(|&(x, y)| Aabb {
                min: [x - 0.4, y - 0.4, -1.73],
                max: [x + 0.4, y + 0.4, 0.5],
            })
            .collect();
        let mut pts = crate::segment::synth::scan(&sensor, Some(-1.73), &aabbs).0;
        // Each box its own intensity: 0.2 ahead, 0.6 to the left, 0.9 behind.
        for p in &mut pts {
            p.intensity = if p.x > 4.0 {
                0.2
            } else if p.y > 4.0 {
                0.6
            } else {
                0.9
            };
        }
        let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let view = seg.segment(&pts, None).expect("segments");
        let n = view.len();
        assert_eq!(n, 3, "one segment per box");
        let mut plain = EigenDescriber::new();
        let d_in = plain.dim();
        let mut inner_rows = vec![0f32; n * d_in];
        plain.describe(&view, &mut inner_rows).expect("eigen");
        let mut with = IntensityDescriber::new(Box::new(EigenDescriber::new()), FullScale::Auto)
            .expect("describer");
        assert_eq!(with.dim(), d_in + DIM);
        assert_eq!(with.shape_dim(), d_in + DIM);
        assert_eq!(with.model_id(), "eigen-v1+int-v1");
        assert_eq!(
            with.model_sha256(),
            sha256_of(&crate::describe::eigen::MODEL_SHA256)
        );
        let d = with.dim();
        let mut out = vec![f32::NAN; n * d];
        with.describe(&view, &mut out).expect("intensity");
        for i in 0..n {
            assert_eq!(
                &out[i * d..i * d + d_in],
                &inner_rows[i * d_in..(i + 1) * d_in]
            );
            let s = view.get(i).expect("segment");
            let want = if s.info.centroid[0] > 4.0 {
                0.2
            } else if s.info.centroid[1] > 4.0 {
                0.6
            } else {
                0.9
            };
            let row = &out[i * d + d_in..(i + 1) * d];
            assert!((row[0] - WEIGHT * want).abs() < 1e-5, "mean of segment {i}");
            assert!(row[1].abs() < 1e-3, "one intensity: no spread");
            let bin = (want * BINS as f32) as usize;
            assert!((row[2 + bin] - WEIGHT).abs() < 1e-5, "all in bin {bin}");
        }
        let mut small = vec![0f32; n * d - 1];
        assert!(matches!(
            with.describe(&view, &mut small),
            Err(DescribeError::BufferTooSmall { .. })
        ));
        // The same scan as 8-bit reflectivity: the automatic full scale finds 255 and gives
        // the same rows; so does a stated 255.
        let mut raw_pts = pts.clone();
        for p in &mut raw_pts {
            p.intensity *= 255.0;
        }
        let mut seg2 = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let raw_view = seg2.segment(&raw_pts, None).expect("segments");
        assert_eq!(FullScale::Auto.of_scan(&raw_view), 255.0);
        assert_eq!(FullScale::Auto.of_scan(&view), 1.0);
        for fs in [FullScale::Auto, FullScale::Fixed(255.0)] {
            let mut raw =
                IntensityDescriber::new(Box::new(EigenDescriber::new()), fs).expect("describer");
            let mut raw_out = vec![f32::NAN; n * d];
            raw.describe(&raw_view, &mut raw_out).expect("intensity");
            for (a, b) in out.iter().zip(&raw_out) {
                assert!((a - b).abs() < 1e-4, "{fs:?}: {a} against {b}");
            }
        }
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(
                IntensityDescriber::new(Box::new(EigenDescriber::new()), FullScale::Fixed(bad))
                    .is_err(),
                "full scale {bad}"
            );
        }
    }
}
