//! The scan context of a segment (`ctx-v1`): what surrounds it in its own scan.
//!
//! A façade piece, a tree crown or a pole looks like hundreds of others in a map; what
//! differs is where it stands. [`context_of`] counts the other segments of the same scan
//! around a segment, by their horizontal centroid distance in the bins [`EDGES_M`], in two
//! histograms: neighbours whose top is at most [`TALL_Z_M`] above the sensor, and taller
//! ones (buildings, trees, lamp posts). Each count `n` enters as `WEIGHT · ln(1 + n)`.
//! Distances between centroids are invariant to the sensor's yaw and position, so the
//! context needs no prior pose, as the descriptor itself. [`ContextDescriber`] appends it
//! to any describer's rows (`edge-v4+ctx-v1`, `eigen-v1+ctx-v1`).
//!
//! Chosen on the validation worlds of `make model` (urban-loop seed 11, suburb seed 7,
//! 0.3 scale; never the test world) over bin layouts, weights and the tall split; the
//! measured figures and the case where it hurts (a large viewpoint change, the KITTI 05
//! revisit) are in `models/edge.md`. [`DEFINITION`] is hashed into the model's SHA-256, so
//! a map built with the context refuses a describer without it, and the reverse.

use super::{DescribeError, SegmentDescriber, check_buffer};
use crate::segment::SegmentsView;
use sha2::{Digest, Sha256};

/// Id appended to the inner describer's (`+ctx-v1`).
pub const CONTEXT_ID: &str = "ctx-v1";
/// Bin edges of the horizontal centroid distance (metres); a neighbour at `d` counts in
/// bin `k` when `EDGES_M[k] ≤ d < EDGES_M[k + 1]`; farther ones do not count.
pub const EDGES_M: [f32; 9] = [0.0, 2.0, 4.0, 7.0, 11.0, 16.0, 24.0, 35.0, 50.0];
/// Bins per histogram.
pub const BINS: usize = EDGES_M.len() - 1;
/// Values appended per segment: the low histogram, then the tall one.
pub const DIM: usize = 2 * BINS;
/// A neighbour is tall when its highest point is above this (metres, sensor frame).
pub const TALL_Z_M: f32 = 1.0;
/// Scale of each `ln(1 + count)` against the inner descriptor's distances.
pub const WEIGHT: f32 = 2.0;
/// The exact definition, hashed with the inner model's SHA-256.
pub const DEFINITION: &str = "ctx-v1: 2*ln(1+count) of the other segments of the scan by horizontal centroid distance, bins 0 2 4 7 11 16 24 35 50 m, top <= 1.0 m (sensor frame) then above";

/// The SHA-256 of a describer with the context, from its inner describer's:
/// SHA-256(inner SHA-256 bytes ‖ [`DEFINITION`]).
pub fn sha256_of(inner: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(inner);
    h.update(DEFINITION.as_bytes());
    h.finalize().into()
}

/// Writes the context of segment `i` of `view` into `out` (`DIM` values).
/// Returns `false` (and writes nothing) when `i` is not a segment of `view`.
pub fn context_of(view: &SegmentsView<'_>, i: usize, out: &mut [f32; DIM]) -> bool {
    let Some(me) = view.get(i) else {
        return false;
    };
    let c = me.info.centroid;
    let mut counts = [0u32; DIM];
    for (j, other) in view.iter().enumerate() {
        if j == i {
            continue;
        }
        let (dx, dy) = (other.info.centroid[0] - c[0], other.info.centroid[1] - c[1]);
        let d = (dx * dx + dy * dy).sqrt();
        // NaN fails every comparison and counts nowhere.
        let Some(bin) = EDGES_M.windows(2).position(|w| d >= w[0] && d < w[1]) else {
            continue;
        };
        let tall = other.info.max[2] > TALL_Z_M;
        counts[bin + if tall { BINS } else { 0 }] += 1;
    }
    for (o, n) in out.iter_mut().zip(counts) {
        *o = WEIGHT * (n as f32).ln_1p();
    }
    true
}

/// A describer whose rows are its inner describer's, then the segment's [`context_of`].
pub struct ContextDescriber {
    inner: Box<dyn SegmentDescriber>,
    id: String,
    sha256: [u8; 32],
}

impl ContextDescriber {
    /// Wraps `inner`.
    pub fn new(inner: Box<dyn SegmentDescriber>) -> Self {
        Self {
            id: format!("{}+{CONTEXT_ID}", inner.model_id()),
            sha256: sha256_of(&inner.model_sha256()),
            inner,
        }
    }

    /// Spreads the inner rows (contiguous at the start of `out`) to this describer's
    /// stride and writes each segment's context after its row.
    fn append_context(&self, segments: &SegmentsView<'_>, out: &mut [f32]) {
        let (d_in, d) = (self.inner.dim(), self.dim());
        let mut ctx = [0f32; DIM];
        // Last row first: row i moves from i·d_in to i·d ≥ i·d_in, never over a row
        // not yet moved.
        for i in (0..segments.len()).rev() {
            out.copy_within(i * d_in..(i + 1) * d_in, i * d);
            if !context_of(segments, i, &mut ctx) {
                ctx = [0.0; DIM];
            }
            out[i * d + d_in..(i + 1) * d].copy_from_slice(&ctx);
        }
    }
}

impl SegmentDescriber for ContextDescriber {
    fn dim(&self) -> usize {
        self.inner.dim() + DIM
    }

    fn shape_dim(&self) -> usize {
        self.inner.shape_dim()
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
        self.append_context(segments, out);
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
        self.append_context(segments, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Point;
    use crate::describe::EigenDescriber;
    use crate::segment::synth::Aabb;
    use crate::segment::{SegmentationConfig, Segmenter};
    use crate::sensor::SensorModel;

    /// A scan of boxes (centre x, y; height above the ground), the sensor 1.73 m up.
    fn scan(boxes: &[(f32, f32, f32)]) -> Vec<Point> {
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

    fn segmenter() -> Segmenter {
        let sensor = SensorModel::by_name("vlp16").expect("vlp16");
        Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter")
    }

    #[test]
    fn counts_neighbours_by_distance_and_height() {
        // A low post at the origin's side, three neighbours at known distances: a low one
        // 3 m away (bin 2..4), a tall one 5 m away (4..7) and a tall one 30 m away (24..35).
        let pts = scan(&[
            (8.0, 0.0, 1.5),
            (8.0, 3.0, 1.5),
            (8.0, -5.0, 4.0),
            (8.0, 30.0, 4.0),
        ]);
        let mut seg = segmenter();
        let view = seg.segment(&pts, None).expect("segments");
        assert_eq!(view.len(), 4, "one segment per box");
        let first = (0..view.len())
            .find(|&i| {
                let c = view.get(i).expect("segment").info.centroid;
                (c[1]).abs() < 0.5
            })
            .expect("the box at y = 0");
        let mut ctx = [f32::NAN; DIM];
        assert!(context_of(&view, first, &mut ctx));
        let one = WEIGHT * 1f32.ln_1p();
        let mut want = [0f32; DIM];
        want[1] = one; // low, 2–4 m
        want[BINS + 2] = one; // tall, 4–7 m
        want[BINS + 6] = one; // tall, 24–35 m
        assert_eq!(ctx, want);
        assert!(!context_of(&view, 4, &mut ctx), "no fifth segment");
    }

    #[test]
    fn wraps_the_inner_rows_and_names_itself() {
        let pts = scan(&[(8.0, 0.0, 1.5), (8.0, 3.0, 1.5), (-6.0, 4.0, 3.0)]);
        let mut seg = segmenter();
        let view = seg.segment(&pts, None).expect("segments");
        let n = view.len();
        assert_eq!(n, 3);
        let mut plain = EigenDescriber::new();
        let d_in = plain.dim();
        let mut inner_rows = vec![0f32; n * d_in];
        plain.describe(&view, &mut inner_rows).expect("eigen");
        let mut with = ContextDescriber::new(Box::new(EigenDescriber::new()));
        assert_eq!(with.dim(), d_in + DIM);
        assert_eq!(with.shape_dim(), d_in);
        assert_eq!(with.model_id(), "eigen-v1+ctx-v1");
        assert_ne!(with.model_sha256(), plain.model_sha256());
        let d = with.dim();
        let mut out = vec![f32::NAN; n * d];
        with.describe(&view, &mut out).expect("context");
        for i in 0..n {
            assert_eq!(
                &out[i * d..i * d + d_in],
                &inner_rows[i * d_in..(i + 1) * d_in]
            );
            let mut ctx = [0f32; DIM];
            assert!(context_of(&view, i, &mut ctx));
            assert_eq!(&out[i * d + d_in..(i + 1) * d], &ctx[..]);
        }
        let mut small = vec![0f32; n * d - 1];
        assert!(matches!(
            with.describe(&view, &mut small),
            Err(DescribeError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn by_name_wraps_a_model_named_with_the_suffix() {
        let d = crate::describe::by_name("eigen+ctx").expect("eigen+ctx");
        assert_eq!(d.dim(), crate::describe::eigen::DIM + DIM);
        assert_eq!(d.model_id(), "eigen-v1+ctx-v1");
        assert_eq!(
            d.model_sha256(),
            sha256_of(&crate::describe::eigen::MODEL_SHA256)
        );
        for (name, unknown) in [("nope+ctx", "nope"), ("eigen+ctx+ctx", "eigen+ctx")] {
            assert!(matches!(
                crate::describe::by_name(name),
                Err(DescribeError::UnknownModel(m)) if m == unknown
            ));
        }
    }
}
