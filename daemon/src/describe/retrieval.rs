//! The descriptor retrieval protocol (OneShot / SegMap): the Euclidean distance of every
//! (query, map) pair of descriptors, a pair being positive when both segments belong to the
//! same object; precision and recall over the distance threshold, the area under that
//! curve (`auc`), and `top10_retrieval`: the share of query segments whose object has a
//! map segment that is among their 10 nearest map descriptors.

use serde::Serialize;

/// One point of the PR curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PrPoint {
    /// Distance threshold (pairs at or below it are called matches).
    pub threshold: f32,
    /// Precision.
    pub precision: f64,
    /// Recall.
    pub recall: f64,
}

/// The protocol's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Retrieval {
    /// Map descriptors.
    pub map_segments: usize,
    /// Query descriptors.
    pub query_segments: usize,
    /// Query segments whose object is in the map.
    pub queries_with_match: usize,
    /// Positive pairs.
    pub positive_pairs: u64,
    /// All pairs.
    pub pairs: u64,
    /// Area under the PR curve (trapezoids over recall, from recall 0 at precision 1).
    pub auc: f64,
    /// Share of matchable queries with a true match among their 1 nearest.
    pub top1_retrieval: f64,
    /// Share of matchable queries with a true match among their 10 nearest.
    pub top10_retrieval: f64,
    /// The curve (`bins` thresholds).
    pub pr_curve: Vec<PrPoint>,
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Runs the protocol. `map`, `query`: `n × dim` descriptors; `map_obj`, `query_obj`: their
/// object ids. `bins` thresholds span 0 ..= the largest distance.
pub fn evaluate(
    map: &[f32],
    map_obj: &[u32],
    query: &[f32],
    query_obj: &[u32],
    dim: usize,
    bins: usize,
) -> Retrieval {
    let (nm, nq) = (map_obj.len(), query_obj.len());
    let bins = bins.max(2);
    // First pass: the largest distance (for the bins); distances are recomputed in the
    // second pass rather than stored (nm × nq can be large).
    let mut dmax = 0.0f32;
    for q in query.chunks_exact(dim) {
        for m in map.chunks_exact(dim) {
            dmax = dmax.max(dist2(q, m));
        }
    }
    let dmax = dmax.sqrt().max(1e-12);
    let mut pos = vec![0u64; bins];
    let mut neg = vec![0u64; bins];
    let (mut with_match, mut hit1, mut hit10) = (0usize, 0usize, 0usize);
    let mut near: Vec<(f32, u32)> = Vec::with_capacity(nm);
    for (q, &qo) in query.chunks_exact(dim).zip(query_obj) {
        near.clear();
        let mut has = false;
        for (m, &mo) in map.chunks_exact(dim).zip(map_obj) {
            let d = dist2(q, m).sqrt();
            let b = ((d / dmax) * (bins - 1) as f32).ceil() as usize;
            if mo == qo {
                pos[b.min(bins - 1)] += 1;
                has = true;
            } else {
                neg[b.min(bins - 1)] += 1;
            }
            near.push((d, mo));
        }
        if has {
            with_match += 1;
            let k = near.len().min(10);
            if k > 0 {
                near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
                let top = &mut near[..k];
                top.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
                hit1 += usize::from(top[0].1 == qo);
                hit10 += usize::from(top.iter().any(|t| t.1 == qo));
            }
        }
    }
    let p_total: u64 = pos.iter().sum();
    let mut curve = Vec::with_capacity(bins);
    let (mut tp, mut fp) = (0u64, 0u64);
    let mut auc = 0.0;
    let (mut prev_r, mut prev_p) = (0.0f64, 1.0f64);
    for b in 0..bins {
        tp += pos[b];
        fp += neg[b];
        let recall = if p_total > 0 {
            tp as f64 / p_total as f64
        } else {
            0.0
        };
        let precision = if tp + fp > 0 {
            tp as f64 / (tp + fp) as f64
        } else {
            1.0
        };
        auc += (recall - prev_r) * 0.5 * (precision + prev_p);
        prev_r = recall;
        prev_p = precision;
        curve.push(PrPoint {
            threshold: dmax * b as f32 / (bins - 1) as f32,
            precision,
            recall,
        });
    }
    let share = |h: usize| {
        if with_match > 0 {
            h as f64 / with_match as f64
        } else {
            0.0
        }
    };
    Retrieval {
        map_segments: nm,
        query_segments: nq,
        queries_with_match: with_match,
        positive_pairs: p_total,
        pairs: (nm * nq) as u64,
        auc,
        top1_retrieval: share(hit1),
        top10_retrieval: share(hit10),
        pr_curve: curve,
    }
}

/// The `k` nearest map descriptors of every query (Euclidean), nearest first: `nq × k'`
/// map indices, `k' = min(k, map segments)`, row-major.
pub fn nearest(map: &[f32], query: &[f32], dim: usize, k: usize) -> Vec<usize> {
    let nm = map.len().checked_div(dim).unwrap_or(0);
    let k = k.min(nm);
    let mut out = Vec::with_capacity(k * query.len().checked_div(dim).unwrap_or(0));
    if k == 0 {
        return out;
    }
    let mut near: Vec<(f32, usize)> = Vec::with_capacity(nm);
    for q in query.chunks_exact(dim) {
        near.clear();
        near.extend(
            map.chunks_exact(dim)
                .enumerate()
                .map(|(i, m)| (dist2(q, m), i)),
        );
        near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
        let top = &mut near[..k];
        top.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.extend(top.iter().map(|t| t.1));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_reversed_descriptors() {
        // 1-d descriptors: objects at 0, 10, 20; queries exactly on their object.
        let map = [0.0, 10.0, 20.0];
        let obj = [1, 2, 3];
        let r = evaluate(&map, &obj, &[0.0, 10.0, 20.0], &obj, 1, 101);
        assert!((r.auc - 1.0).abs() < 1e-9, "{}", r.auc);
        assert_eq!((r.top1_retrieval, r.top10_retrieval), (1.0, 1.0));
        assert_eq!((r.positive_pairs, r.pairs, r.queries_with_match), (3, 9, 3));
        // Queries farthest from their own object: AUC = precision at full recall only.
        let r = evaluate(&map, &obj, &[20.0, 0.0, 0.0], &obj, 1, 101);
        assert_eq!(r.top1_retrieval, 0.0);
        assert_eq!(r.top10_retrieval, 1.0); // 3 map segments are all within the top 10
        assert!(r.auc < 0.5, "{}", r.auc);
        // A query whose object is not in the map does not count for top-k.
        let r = evaluate(&map, &obj, &[0.0, 5.0], &[1, 9], 1, 11);
        assert_eq!(r.queries_with_match, 1);
        assert_eq!(r.top1_retrieval, 1.0);
    }

    #[test]
    fn nearest_lists_map_indices_nearest_first() {
        let map = [0.0, 10.0, 20.0, 11.0];
        assert_eq!(nearest(&map, &[10.4, -3.0], 1, 2), vec![1, 3, 0, 1]);
        // k beyond the map: every map segment.
        assert_eq!(nearest(&map, &[19.0], 1, 10), vec![2, 3, 1, 0]);
        assert!(nearest(&[], &[1.0], 1, 10).is_empty());
    }
}
