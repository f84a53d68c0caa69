//! The scan context of a segment (`ctx-v2`): what surrounds it in its own scan.
//!
//! A façade piece, a tree crown or a pole looks like hundreds of others in a map; what
//! differs is where it stands. [`context_of`] counts the other segments of the same scan
//! around a segment, by their horizontal centroid distance in the bins [`EDGES_M`], in two
//! histograms: neighbours whose top is at most [`TALL_Z_M`] above the sensor, and taller
//! ones (buildings, trees, lamp posts). Each count `n` enters as `WEIGHT · ln(1 + n)`
//! (that alone was `ctx-v1`). Distances between centroids are invariant to the sensor's
//! yaw and position, but which segments a scan has is not: they gather around its own
//! sensor, so these counts mostly say how far the segment is from the sensor, which
//! changes with the viewpoint (the KITTI 05 revisit, 8.9 m apart, lost its matches with
//! `ctx-v1`). [`scan_contexts`] therefore subtracts from each segment's histograms their
//! mean over the scan's other segments at a similar distance from the sensor (within
//! [`RANGE_BAND_M`]): what is left is how the segment's surroundings differ from those of
//! any segment as far from this sensor. No prior pose is needed, as for the descriptor
//! itself. [`ContextDescriber`] appends it to any describer's rows (`edge-v4+ctx-v2`,
//! `eigen-v1+ctx-v2`).
//!
//! Bins, weight and the tall split were chosen for `ctx-v1` on the validation worlds of
//! `make model` (urban-loop seed 11, suburb seed 7, 0.3 scale; never the test world);
//! the band with those worlds and the real KITTI 05 revisit in view (so the revisit is no
//! independent test of it). The measured figures are in `models/edge.md`. [`DEFINITION`]
//! is hashed into the model's SHA-256, so a map built with the context refuses a
//! describer without it or with another version, and the reverse.

use super::{DescribeError, SegmentDescriber, check_buffer, spread_rows};
use crate::segment::SegmentsView;
use sha2::{Digest, Sha256};

/// Id appended to the inner describer's (`+ctx-v2`).
pub const CONTEXT_ID: &str = "ctx-v2";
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
/// Segments whose horizontal distances from the sensor differ by at most this form the
/// set whose mean context is subtracted (metres).
pub const RANGE_BAND_M: f32 = 5.0;
/// Segments [`ContextDescriber`] holds scratch for without allocating (the default
/// `SegmentationConfig::max_segments`); a scan with more grows the scratch once.
pub const SCRATCH_SEGMENTS: usize = 1024;
/// The exact definition, hashed with the inner model's SHA-256.
pub const DEFINITION: &str = "ctx-v2: 2*ln(1+count) of the other segments of the scan by horizontal centroid distance, bins 0 2 4 7 11 16 24 35 50 m, top <= 1.0 m (sensor frame) then above; minus its mean over the other segments whose horizontal distance from the sensor is within 5.0 m of this one's";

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

/// Scratch of [`scan_contexts`]: each segment's [`context_of`] and distance from the sensor.
#[derive(Debug, Clone, Default)]
pub struct ContextScratch {
    raw: Vec<f32>,
    range_m: Vec<f32>,
}

impl ContextScratch {
    /// Scratch for scans of up to `segments` segments without allocating.
    pub fn with_capacity(segments: usize) -> Self {
        Self {
            raw: Vec::with_capacity(segments * DIM),
            range_m: Vec::with_capacity(segments),
        }
    }
}

/// Writes the `ctx-v2` context of every segment of `view` into `out` (segment `i` at
/// `i · DIM`): its [`context_of`] minus the mean [`context_of`] of the other segments
/// whose horizontal distance from the sensor is within [`RANGE_BAND_M`] of its own (none:
/// nothing subtracted). `out` must hold `view.len() · DIM` values.
pub fn scan_contexts(
    view: &SegmentsView<'_>,
    scratch: &mut ContextScratch,
    out: &mut [f32],
) -> Result<(), DescribeError> {
    let n = view.len();
    check_buffer(n, DIM, out)?;
    scratch.raw.clear();
    scratch.range_m.clear();
    let mut ctx = [0f32; DIM];
    for (i, s) in view.iter().enumerate() {
        // `i` is a segment of `view`: `context_of` writes its values.
        context_of(view, i, &mut ctx);
        scratch.raw.extend_from_slice(&ctx);
        let c = s.info.centroid;
        scratch.range_m.push((c[0] * c[0] + c[1] * c[1]).sqrt());
    }
    let (raw, range_m) = (&scratch.raw, &scratch.range_m);
    for (i, row) in out.chunks_exact_mut(DIM).take(n).enumerate() {
        let mut mean = [0f32; DIM];
        let mut count = 0u32;
        for (j, other) in raw.chunks_exact(DIM).enumerate() {
            // NaN distances fail the comparison and join no band.
            let in_band = (range_m[j] - range_m[i]).abs() <= RANGE_BAND_M;
            if j == i || !in_band {
                continue;
            }
            for (m, v) in mean.iter_mut().zip(other) {
                *m += v;
            }
            count += 1;
        }
        let own = &raw[i * DIM..(i + 1) * DIM];
        for ((o, v), m) in row.iter_mut().zip(own).zip(mean) {
            *o = if count > 0 { v - m / count as f32 } else { *v };
        }
    }
    Ok(())
}

/// A describer whose rows are its inner describer's, then the segment's context
/// ([`scan_contexts`]).
pub struct ContextDescriber {
    inner: Box<dyn SegmentDescriber>,
    id: String,
    sha256: [u8; 32],
    scratch: ContextScratch,
    contexts: Vec<f32>,
}

impl ContextDescriber {
    /// Wraps `inner`.
    pub fn new(inner: Box<dyn SegmentDescriber>) -> Self {
        Self {
            id: format!("{}+{CONTEXT_ID}", inner.model_id()),
            sha256: sha256_of(&inner.model_sha256()),
            inner,
            scratch: ContextScratch::with_capacity(SCRATCH_SEGMENTS),
            contexts: Vec::with_capacity(SCRATCH_SEGMENTS * DIM),
        }
    }

    /// Spreads the inner rows (contiguous at the start of `out`) to this describer's
    /// stride and writes each segment's context after its row.
    fn append_context(
        &mut self,
        segments: &SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        let (d_in, d) = (self.inner.dim(), self.dim());
        let n = segments.len();
        self.contexts.resize(n * DIM, 0.0);
        scan_contexts(segments, &mut self.scratch, &mut self.contexts)?;
        let contexts = &self.contexts;
        spread_rows(out, n, d_in, d, |i, tail| {
            tail.copy_from_slice(&contexts[i * DIM..(i + 1) * DIM]);
        });
        Ok(())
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
        self.append_context(segments, out)
    }

    fn describe_except(
        &mut self,
        segments: &SegmentsView<'_>,
        skip: &[bool],
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        check_buffer(segments.len(), self.dim(), out)?;
        self.inner.describe_except(segments, skip, out)?;
        self.append_context(segments, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::describe::EigenDescriber;
    use crate::describe::test_scenes::{scan, segmenter};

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
    fn subtracts_the_mean_context_of_segments_as_far_from_the_sensor() {
        // Two posts 8 and 9.5 m from the sensor (within the 5 m band of each other), one
        // 20 m away (alone in its band).
        let pts = scan(&[(8.0, 0.0, 1.5), (0.0, 9.5, 1.5), (-20.0, 0.0, 3.0)]);
        let mut seg = segmenter();
        let view = seg.segment(&pts, None).expect("segments");
        assert_eq!(view.len(), 3, "one segment per box");
        let range = |i: usize| {
            let c = view.get(i).expect("segment").info.centroid;
            (c[0] * c[0] + c[1] * c[1]).sqrt()
        };
        let near: Vec<usize> = (0..3).filter(|&i| range(i) < 12.0).collect();
        let far = (0..3).find(|&i| range(i) > 15.0).expect("the far post");
        assert_eq!(near.len(), 2);
        let raw = |i: usize| {
            let mut c = [0f32; DIM];
            assert!(context_of(&view, i, &mut c));
            c
        };
        let mut out = vec![f32::NAN; 3 * DIM];
        let mut scratch = ContextScratch::with_capacity(3);
        scan_contexts(&view, &mut scratch, &mut out).expect("contexts");
        let row = |i: usize| &out[i * DIM..(i + 1) * DIM];
        for (i, j) in [(near[0], near[1]), (near[1], near[0])] {
            let want: Vec<f32> = raw(i).iter().zip(raw(j)).map(|(a, b)| a - b).collect();
            assert_eq!(
                row(i),
                &want[..],
                "segment {i} minus its band's mean (segment {j})"
            );
        }
        assert_eq!(
            row(far),
            &raw(far)[..],
            "nothing in its band: its own counts"
        );
        // Each near post sees the other and the far one: one count each, so raw values
        // are non-zero, and the two near posts' differences cancel where they agree.
        assert!(raw(near[0]).iter().any(|&v| v > 0.0));
        let mut short = vec![0f32; 3 * DIM - 1];
        assert!(matches!(
            scan_contexts(&view, &mut scratch, &mut short),
            Err(DescribeError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn the_hashed_definition_states_the_constants() {
        // The map refuses a describer by this text's hash: a changed constant must change it.
        let edges: Vec<String> = EDGES_M.iter().map(|e| format!("{e}")).collect();
        for part in [
            format!("{CONTEXT_ID}:"),
            format!("{WEIGHT}*ln(1+count)"),
            format!("bins {} m", edges.join(" ")),
            format!("top <= {TALL_Z_M:.1} m"),
            format!("within {RANGE_BAND_M:.1} m"),
        ] {
            assert!(DEFINITION.contains(&part), "{part:?} not in {DEFINITION:?}");
        }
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
        assert_eq!(with.model_id(), "eigen-v1+ctx-v2");
        assert_ne!(with.model_sha256(), plain.model_sha256());
        let d = with.dim();
        let mut out = vec![f32::NAN; n * d];
        with.describe(&view, &mut out).expect("context");
        for i in 0..n {
            assert_eq!(
                &out[i * d..i * d + d_in],
                &inner_rows[i * d_in..(i + 1) * d_in]
            );
        }
        let mut contexts = vec![f32::NAN; n * DIM];
        scan_contexts(&view, &mut ContextScratch::default(), &mut contexts).expect("contexts");
        for i in 0..n {
            assert_eq!(
                &out[i * d + d_in..(i + 1) * d],
                &contexts[i * DIM..(i + 1) * DIM]
            );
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
        assert_eq!(d.model_id(), "eigen-v1+ctx-v2");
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
