//! The eigenvalue descriptor (`eigen-v1`): 15 hand-made shape features per segment.
//!
//! Layout and scaling (every entry is O(1), so plain Euclidean distance weighs them
//! alike; `σₖ` are the square roots of the eigenvalues of the segment points' 3×3
//! covariance, descending, metres; extents are the segment's axis-aligned box in the
//! sensor frame):
//!
//! | index | value |
//! |-------|-------|
//! | 0–7 | linearity, planarity, scattering, 4·omnivariance, anisotropy, eigenentropy/ln 3, 3·change of curvature, pointing-up (the [`EigenFeatures`] of normalised eigenvalues, each in 0..1) |
//! | 8–10 | 2·ln(1 + σₖ), k = 1..3 (absolute size along the principal axes) |
//! | 11 | 2·ln(1 + z extent) |
//! | 12 | 2·ln(1 + horizontal extent), horizontal extent = √(x extent² + y extent²) |
//! | 13–14 | 0.25·z_min, 0.25·z_max (height of the box relative to the sensor, metres) |
//!
//! The features of normalised eigenvalues are scale-free; entries 8–12 carry the size
//! (logarithmic, so a 10 m wall and a 12 m wall are closer than a 0.3 m and a 2.3 m
//! post) and 13–14 the height above the road, which a ground vehicle keeps. The
//! [`MODEL_SHA256`] is the SHA-256 of [`DEFINITION`], the exact text of this table.
//!
//! [`EigenFeatures`]: crate::segment::EigenFeatures

use super::{DescribeError, SegmentDescriber, check_buffer};
use crate::segment::SegmentsView;
use nalgebra::{Matrix3, SymmetricEigen};

/// The model id written into maps.
pub const MODEL_ID: &str = "eigen-v1";
/// Descriptor length.
pub const DIM: usize = 15;
/// The definition of the descriptor, as hashed into [`MODEL_SHA256`].
pub const DEFINITION: &str = "eigen-v1: linearity planarity scattering omnivariance*4 anisotropy eigenentropy/ln3 change_of_curvature*3 pointing_up | 2*ln(1+sigma_k) k=1..3 | 2*ln(1+z_extent) 2*ln(1+horizontal_extent) | 0.25*z_min 0.25*z_max";
/// `sha256sum` of [`DEFINITION`].
pub const MODEL_SHA256: [u8; 32] = [
    0x3d, 0x9f, 0x91, 0x60, 0xb0, 0x2e, 0x39, 0x6d, 0x77, 0x91, 0x64, 0x50, 0x53, 0x90, 0x1f, 0x58,
    0x3e, 0x09, 0xc1, 0xfa, 0x71, 0x8b, 0x67, 0x5f, 0x49, 0x78, 0x83, 0x0a, 0x52, 0x0f, 0xc4, 0xf7,
];

/// The eigenvalue describer; stateless and allocation-free.
#[derive(Debug, Default, Clone)]
pub struct EigenDescriber;

impl EigenDescriber {
    /// A describer.
    pub fn new() -> Self {
        EigenDescriber
    }
}

/// Square roots of the covariance eigenvalues of `points`, descending (metres).
fn sigmas(points: &[crate::cloud::Point]) -> [f32; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let n = points.len() as f64;
    let mut mean = [0.0f64; 3];
    for p in points {
        mean[0] += f64::from(p.x);
        mean[1] += f64::from(p.y);
        mean[2] += f64::from(p.z);
    }
    for m in &mut mean {
        *m /= n;
    }
    let mut c = Matrix3::<f64>::zeros();
    for p in points {
        let d = [
            f64::from(p.x) - mean[0],
            f64::from(p.y) - mean[1],
            f64::from(p.z) - mean[2],
        ];
        for r in 0..3 {
            for k in 0..3 {
                c[(r, k)] += d[r] * d[k];
            }
        }
    }
    c /= n;
    let ev = SymmetricEigen::new(c).eigenvalues;
    let mut l = [ev[0].max(0.0), ev[1].max(0.0), ev[2].max(0.0)];
    l.sort_by(|a, b| b.total_cmp(a));
    let s = |v: f64| if v.is_finite() { v.sqrt() as f32 } else { 0.0 };
    [s(l[0]), s(l[1]), s(l[2])]
}

impl SegmentDescriber for EigenDescriber {
    fn dim(&self) -> usize {
        DIM
    }

    fn model_id(&self) -> &str {
        MODEL_ID
    }

    fn model_sha256(&self) -> [u8; 32] {
        MODEL_SHA256
    }

    fn describe(
        &mut self,
        segments: &SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        check_buffer(segments.len(), DIM, out)?;
        for (seg, row) in segments.iter().zip(out.chunks_exact_mut(DIM)) {
            let f = &seg.info.features;
            let e = seg.info.extent_m();
            let s = sigmas(seg.points);
            let values = [
                f.linearity,
                f.planarity,
                f.scattering,
                4.0 * f.omnivariance,
                f.anisotropy,
                f.eigenentropy / 3.0f32.ln(),
                3.0 * f.change_of_curvature,
                f.pointing_up,
                2.0 * s[0].ln_1p(),
                2.0 * s[1].ln_1p(),
                2.0 * s[2].ln_1p(),
                2.0 * e[2].max(0.0).ln_1p(),
                2.0 * (e[0] * e[0] + e[1] * e[1]).sqrt().ln_1p(),
                0.25 * seg.info.min[2],
                0.25 * seg.info.max[2],
            ];
            for (o, v) in row.iter_mut().zip(values) {
                *o = if v.is_finite() { v } else { 0.0 };
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Point;
    use crate::segment::synth::Aabb;
    use crate::segment::{SegmentationConfig, Segmenter};
    use crate::sensor::SensorModel;

    /// A VLP-16 scan of one wall: x 8..8.3 m, y −4..4 m, z −1.5..2 m, no ground.
    fn scene() -> Vec<Point> {
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        let wall = Aabb {
            min: [8.0, -4.0, -1.5],
            max: [8.3, 4.0, 2.0],
        };
        crate::segment::synth::scan(&sensor, None, &[wall]).0
    }

    #[test]
    fn describes_every_segment_with_finite_scaled_values() {
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("seg");
        let pts = scene();
        let view = seg.segment(&pts, None).expect("segment");
        assert!(!view.is_empty());
        let mut d = EigenDescriber::new();
        let mut out = vec![f32::NAN; view.len() * DIM];
        d.describe(&view, &mut out).expect("describe");
        assert!(out.iter().all(|v| v.is_finite() && v.abs() < 10.0));
        // The wall is flat (scattering ≈ 0), its main axis horizontal, 8 m long
        // (σ₁ = 8/√12 = 2.3 m for even spacing; returns bunch towards the middle), and
        // 3.5 m high.
        let row = &out[..DIM];
        assert!(row[2] < 0.02, "scattering {}", row[2]);
        assert!(row[7] < 0.1, "pointing up {}", row[7]);
        let sigma1 = (row[8] / 2.0).exp_m1();
        assert!(sigma1 > 1.5 && sigma1 < 2.4, "σ₁ {sigma1}");
        let z_extent = (row[11] / 2.0).exp_m1();
        assert!((z_extent - 3.5).abs() < 0.6, "z extent {z_extent}");
        let mut small = vec![0.0; DIM * view.len() - 1];
        assert!(matches!(
            d.describe(&view, &mut small),
            Err(DescribeError::BufferTooSmall { .. })
        ));
    }
}
