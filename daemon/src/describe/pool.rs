//! The neighbourhood of a segment (`pool-v1`): what the segments around it look like.
//!
//! The scan context ([`super::context`]) counts a segment's neighbours by distance and
//! height; it does not say what they are. Two façade pieces of one street have alike
//! counts, but one stands beside a hedge and a lamp post, the other beside a parked car.
//! [`pool_rows`] appends to each segment's row the mean of the shape rows (the leading
//! [`SegmentDescriber::shape_dim`] values: the learned or eigenvalue descriptor and any
//! intensity, never the context) of the other segments of the same scan whose horizontal
//! centroid distance from it is below [`RADIUS_M`], times [`WEIGHT`]; zeros where it has
//! none. Distances between centroids and the shape rows are invariant to the sensor's yaw
//! and position, so no prior pose is needed; which neighbours a scan sees still changes
//! with the viewpoint, which is why the radius is kept short of the context's 50 m.
//!
//! Radius and weight were chosen on the validation worlds of `make model` (urban-loop
//! seed 11, suburb seed 7, 0.3 scale; never the test world); the measured figures are in
//! the README ("Descriptors") and `models/edge.md`. [`DEFINITION`] is hashed into the
//! model's SHA-256, so a map built with the pooling refuses a describer without it, and the
//! reverse. [`PoolDescriber`] appends it to any describer's rows (`edge.onnx+int+ctx+pool`).

use super::{DescribeError, SegmentDescriber, check_buffer, spread_rows};
use crate::segment::SegmentsView;
use sha2::{Digest, Sha256};

/// Id appended to the inner describer's (`+pool-v1`).
pub const POOL_ID: &str = "pool-v1";
/// Neighbours whose horizontal centroid distance is below this are pooled (metres).
pub const RADIUS_M: f32 = 20.0;
/// Scale of the pooled mean against the inner descriptor's distances.
pub const WEIGHT: f32 = 1.0;
/// Segments [`PoolDescriber`] holds scratch for without allocating (the default
/// `SegmentationConfig::max_segments`); a scan with more grows the scratch once.
pub const SCRATCH_SEGMENTS: usize = 1024;
/// The exact definition, hashed with the inner model's SHA-256.
pub const DEFINITION: &str = "pool-v1: 1 * the mean of the shape rows of the other segments of the scan whose horizontal centroid distance is below 20 m, zeros when none";

/// The SHA-256 of a describer with the pooling, from its inner describer's:
/// SHA-256(inner SHA-256 bytes ‖ [`DEFINITION`]).
pub fn sha256_of(inner: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(inner);
    h.update(DEFINITION.as_bytes());
    h.finalize().into()
}

/// Writes into `out` (segment `i` at `i · shape`) the pooled rows of every segment of
/// `view`: [`WEIGHT`] times the mean of the first `shape` values of the `rows` (segment
/// `j` at `j · stride`) of the other segments within [`RADIUS_M`], zeros when none.
/// `rows` must hold `view.len()` rows of `stride ≥ shape` values, `out` `view.len() ·
/// shape` values.
pub fn pool_rows(
    view: &SegmentsView<'_>,
    rows: &[f32],
    stride: usize,
    shape: usize,
    out: &mut [f32],
) -> Result<(), DescribeError> {
    let n = view.len();
    check_buffer(n, stride, rows)?;
    check_buffer(n, shape, out)?;
    let shape = shape.min(stride);
    let r2 = RADIUS_M * RADIUS_M;
    for (i, me) in view.iter().enumerate() {
        let pooled = &mut out[i * shape..(i + 1) * shape];
        pooled.fill(0.0);
        let c = me.info.centroid;
        let mut count = 0u32;
        for (j, other) in view.iter().enumerate() {
            let (dx, dy) = (other.info.centroid[0] - c[0], other.info.centroid[1] - c[1]);
            // A NaN distance is not within the radius: it pools nowhere.
            let within = (dx * dx + dy * dy).partial_cmp(&r2) == Some(std::cmp::Ordering::Less);
            if j == i || !within {
                continue;
            }
            for (p, v) in pooled.iter_mut().zip(&rows[j * stride..j * stride + shape]) {
                *p += v;
            }
            count += 1;
        }
        if count > 0 {
            let scale = WEIGHT / count as f32;
            pooled.iter_mut().for_each(|p| *p *= scale);
        }
    }
    Ok(())
}

/// A describer whose rows are its inner describer's, then the pooled shape rows of the
/// segment's neighbours ([`pool_rows`]).
pub struct PoolDescriber {
    inner: Box<dyn SegmentDescriber>,
    id: String,
    sha256: [u8; 32],
    pooled: Vec<f32>,
}

impl PoolDescriber {
    /// Wraps `inner`.
    pub fn new(inner: Box<dyn SegmentDescriber>) -> Self {
        let shape = inner.shape_dim();
        Self {
            id: format!("{}+{POOL_ID}", inner.model_id()),
            sha256: sha256_of(&inner.model_sha256()),
            inner,
            pooled: Vec::with_capacity(SCRATCH_SEGMENTS * shape),
        }
    }

    /// Pools the inner rows (contiguous at the start of `out`), spreads them to this
    /// describer's stride and writes each segment's pooled rows after its row.
    fn append_pooled(
        &mut self,
        segments: &SegmentsView<'_>,
        out: &mut [f32],
    ) -> Result<(), DescribeError> {
        let (d_in, shape, d) = (self.inner.dim(), self.inner.shape_dim(), self.dim());
        let n = segments.len();
        self.pooled.resize(n * shape, 0.0);
        pool_rows(segments, &out[..n * d_in], d_in, shape, &mut self.pooled)?;
        let pooled = &self.pooled;
        spread_rows(out, n, d_in, d, |i, tail| {
            tail.copy_from_slice(&pooled[i * shape..(i + 1) * shape]);
        });
        Ok(())
    }
}

impl SegmentDescriber for PoolDescriber {
    fn dim(&self) -> usize {
        self.inner.dim() + self.inner.shape_dim()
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
        self.append_pooled(segments, out)
    }

    // `describe_except` is the trait's default, which describes every row: a skipped row
    // would not be written by the inner describer, so its neighbours could not pool it.
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::describe::test_scenes::{scan, segmenter};

    #[test]
    fn pools_the_rows_of_the_neighbours_within_the_radius() {
        // Three posts near each other (8, 0), (8, 4), (12, 0) and one behind the sensor,
        // over 21 m from each: each near post pools the other two, the far one nothing.
        let pts = scan(&[
            (8.0, 0.0, 1.5),
            (8.0, 4.0, 2.5),
            (12.0, 0.0, 3.5),
            (-13.0, 0.0, 2.0),
        ]);
        let mut seg = segmenter();
        let view = seg.segment(&pts, None).expect("segments");
        assert_eq!(view.len(), 4, "one segment per box");
        let far = (0..4)
            .find(|&i| view.get(i).expect("segment").info.centroid[0] < 0.0)
            .expect("the far post");
        // Known rows: segment i's row is [i, 10 i, 100 i], the stride 4 (one value unused).
        let rows: Vec<f32> = (0..4)
            .flat_map(|i| [i as f32, 10.0 * i as f32, 100.0 * i as f32, f32::NAN])
            .collect();
        let mut out = vec![f32::NAN; 4 * 3];
        pool_rows(&view, &rows, 4, 3, &mut out).expect("pooled");
        for i in 0..4 {
            let got = &out[i * 3..(i + 1) * 3];
            if i == far {
                assert_eq!(got, [0.0; 3], "no neighbour within {RADIUS_M} m");
                continue;
            }
            let others: Vec<usize> = (0..4).filter(|&j| j != i && j != far).collect();
            let mean = (others[0] + others[1]) as f32 / 2.0;
            let want = [WEIGHT * mean, WEIGHT * 10.0 * mean, WEIGHT * 100.0 * mean];
            assert_eq!(got, want, "segment {i} pools {others:?}");
        }
        let mut short = vec![0f32; 4 * 3 - 1];
        assert!(matches!(
            pool_rows(&view, &rows, 4, 3, &mut short),
            Err(DescribeError::BufferTooSmall { .. })
        ));
        assert!(matches!(
            pool_rows(&view, &rows[..15], 4, 3, &mut out),
            Err(DescribeError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn wraps_the_inner_rows_and_pools_only_their_shape_part() {
        let pts = scan(&[(8.0, 0.0, 1.5), (8.0, 3.0, 1.5), (-6.0, 4.0, 3.0)]);
        let mut seg = segmenter();
        let view = seg.segment(&pts, None).expect("segments");
        let n = view.len();
        assert_eq!(n, 3);
        // Inner: eigen with the context, whose shape part is eigen's alone.
        let inner = crate::describe::by_name("eigen+ctx").expect("eigen+ctx");
        let (d_in, shape) = (inner.dim(), inner.shape_dim());
        assert_eq!(shape, crate::describe::eigen::DIM);
        let mut with = PoolDescriber::new(inner);
        assert_eq!(with.dim(), d_in + shape);
        assert_eq!(with.shape_dim(), shape);
        assert_eq!(with.model_id(), "eigen-v1+ctx-v2+pool-v1");
        let mut plain = crate::describe::by_name("eigen+ctx").expect("eigen+ctx");
        assert_ne!(with.model_sha256(), plain.model_sha256());
        let mut inner_rows = vec![0f32; n * d_in];
        plain.describe(&view, &mut inner_rows).expect("inner");
        let d = with.dim();
        let mut out = vec![f32::NAN; n * d];
        with.describe(&view, &mut out).expect("pooled");
        let mut pooled = vec![f32::NAN; n * shape];
        pool_rows(&view, &inner_rows, d_in, shape, &mut pooled).expect("pool");
        for i in 0..n {
            assert_eq!(
                &out[i * d..i * d + d_in],
                &inner_rows[i * d_in..(i + 1) * d_in]
            );
            assert_eq!(
                &out[i * d + d_in..(i + 1) * d],
                &pooled[i * shape..(i + 1) * shape]
            );
        }
        // All three posts are within 20 m of each other: nothing pooled is zero.
        assert!(pooled.iter().all(|v| v.is_finite()));
        assert!(
            pooled
                .chunks_exact(shape)
                .all(|r| r.iter().any(|&v| v != 0.0))
        );
        let mut small = vec![0f32; n * d - 1];
        assert!(matches!(
            with.describe(&view, &mut small),
            Err(DescribeError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn the_hashed_definition_states_the_constants() {
        for part in [
            format!("{POOL_ID}:"),
            format!("{WEIGHT} * the mean"),
            format!("below {RADIUS_M} m"),
        ] {
            assert!(DEFINITION.contains(&part), "{part:?} not in {DEFINITION:?}");
        }
    }
}
