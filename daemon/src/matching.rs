//! Segment matching: the `k` nearest map descriptors (squared Euclidean distance) of
//! every query descriptor, by exact brute force over the map's row-major descriptor
//! array.
//!
//! The map is walked in blocks of rows that stay in cache while the queries, four at a
//! time, get their distances to the block (each map row read once per group of four)
//! into a scratch buffer; each query keeps its `k` smallest by insertion into a sorted
//! list. A distance is summed in eight lanes (element `i` in lane `i % 8`), the lanes
//! added in a fixed order, the remainder last, with no fused multiply-add: the same bits
//! on every machine, whether the lanes are two SSE or NEON registers (portable code the
//! compiler vectorises) or one AVX2 register (explicit intrinsics, chosen at run time
//! when the CPU has AVX2; `cargo` builds for the x86-64 baseline). Results go to buffers
//! sized at construction for `max_queries × k`; nothing is allocated per query.
//! `benches/matching.rs`, on the edge-v4 map of the demo's mapping drive (34,212
//! segments of 64 floats, 40 queries, k = 60): 31.1–31.6 ms with the single-query loop
//! of four accumulators this replaced, 7.3–7.5 ms now (AVX2 here; 20–23 ms with the
//! portable lanes alone).
//!
//! [`MatchIndex`] picks the search per map: a k-d tree ([`KdTree`], exact, queried
//! without heap allocation) for the eigen descriptor's dimension
//! ([`crate::describe::eigen::DIM`] = 15), brute force for any other dimension (learned
//! descriptors of 32–64 floats, where a k-d tree degrades). `benches/matching.rs`
//! measured, on the 16k descriptors of the simulated urban-loop map tiled with ±0.03
//! jitter to the map size, 100 queries, k = 60 (this 2-core machine, release; the
//! brute force before the grouped lanes): 10k map
//! segments brute force 7.5 ms / `kiddo` k-d tree 4.8 ms, 100k 65 ms / 11.8 ms, 1M
//! 0.65 s / 22 ms, all exact; the bench prints [`KdTree`]'s figures beside `kiddo`'s
//! (README). Tiled maps are clustered, which favours a tree (1M distinct real
//! descriptors were not available); at 64 dimensions on synthetic clusters, 100k: brute
//! force 220 ms (50 ms grouped), k-d tree 33 ms, so learned descriptors should be measured on real ones
//! before choosing. `kiddo` 6.3's `nearest_n` returns a `Vec` per query, which is why
//! the localizer uses [`KdTree`] (same distances, bit for bit).

/// One neighbour: map segment index and squared descriptor distance.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Neighbour {
    /// Index of the map segment.
    pub map: u32,
    /// Squared Euclidean descriptor distance.
    pub distance_sq: f32,
}

/// Errors from matching.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MatchError {
    /// More queries than the matcher was sized for.
    #[error("{queries} query descriptors exceed the matcher's capacity of {capacity}")]
    TooManyQueries {
        /// Queries given.
        queries: usize,
        /// Capacity.
        capacity: usize,
    },
    /// The descriptor arrays do not fit the dimension.
    #[error("descriptor array of {len} floats is not a multiple of the dimension {dim}")]
    BadLength {
        /// Floats given.
        len: usize,
        /// Dimension.
        dim: usize,
    },
}

const BLOCK: usize = 256;

/// Dimension of the descriptors searched with a k-d tree.
pub const KD_DIM: usize = crate::describe::eigen::DIM;
/// The dimension of `eigen+ctx` (the eigen descriptor, then its scan context), which
/// also gets a k-d tree: the context's counts take few distinct values, so the tree
/// prunes well (`benches/matching.rs` measures it).
pub const KD_CONTEXT_DIM: usize = crate::describe::eigen::DIM + crate::describe::context::DIM;
/// The dimension of `eigen+int` (the eigen descriptor, then the returns' intensity), which
/// gets a k-d tree too: most of the intensity histogram's bins are empty for a segment, so
/// the tree prunes on them.
pub const KD_INTENSITY_DIM: usize = crate::describe::eigen::DIM + crate::describe::intensity::DIM;

/// A search structure over a map's descriptors.
pub enum MatchIndex {
    /// Exact brute force over the row-major array.
    BruteForce,
    /// A k-d tree over the rows (dimension [`KD_DIM`], the eigen descriptor's).
    KdTree(Box<KdTree>),
    /// A k-d tree for [`KD_CONTEXT_DIM`] (the eigen descriptor with its scan context).
    KdTreeContext(Box<KdTree<KD_CONTEXT_DIM>>),
    /// A k-d tree for [`KD_INTENSITY_DIM`] (the eigen descriptor with the intensity).
    KdTreeIntensity(Box<KdTree<KD_INTENSITY_DIM>>),
}

impl std::fmt::Debug for MatchIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MatchIndex::BruteForce => "BruteForce",
            MatchIndex::KdTree(_) => "KdTree",
            MatchIndex::KdTreeContext(_) => "KdTreeContext",
            MatchIndex::KdTreeIntensity(_) => "KdTreeIntensity",
        })
    }
}

impl MatchIndex {
    /// The index that wins for `dim`: a k-d tree for [`KD_DIM`], [`KD_CONTEXT_DIM`] or
    /// [`KD_INTENSITY_DIM`] (when it can be built), else brute force.
    pub fn build(map: &[f32], dim: usize) -> Self {
        if let Some(t) = KdTree::<KD_DIM>::build(map, dim) {
            return MatchIndex::KdTree(Box::new(t));
        }
        if let Some(t) = KdTree::<KD_CONTEXT_DIM>::build(map, dim) {
            return MatchIndex::KdTreeContext(Box::new(t));
        }
        match KdTree::<KD_INTENSITY_DIM>::build(map, dim) {
            Some(t) => MatchIndex::KdTreeIntensity(Box::new(t)),
            None => MatchIndex::BruteForce,
        }
    }
}

/// Points per k-d tree leaf at most.
const LEAF: usize = 16;

/// Deepest k-d tree: a balanced tree of `u32` rows with leaves of [`LEAF`] is far
/// shallower; the bound sizes the search's stack-allocated state.
const MAX_DEPTH: usize = 40;

#[derive(Debug, Clone, Copy)]
enum KdNode {
    /// Rows `start..end` of the reordered points.
    Leaf { start: u32, end: u32 },
    /// Rows with `x[dim] <= split` in the left child (`index + 1`), `>= split` in `right`.
    Split { dim: u8, split: f32, right: u32 },
}

/// A static, balanced k-d tree for exact k-nearest-neighbour queries in `D`
/// dimensions ([`KD_DIM`] by default), queried without heap allocation.
///
/// Built by median splits on the axis of largest spread down to leaves of at most 16
/// rows; the rows are stored reordered and contiguous. A query walks depth-first, the
/// nearer child first, and visits a far child only when its lower bound (the
/// incremental distance to the cell, Arya & Mount) beats the current k-th distance.
/// Distances are summed axis by axis in order, as `kiddo`'s squared Euclidean metric
/// does, so both give bit-identical distances.
#[derive(Debug, Clone)]
pub struct KdTree<const D: usize = KD_DIM> {
    nodes: Vec<KdNode>,
    points: Vec<[f32; D]>,
    ids: Vec<u32>,
}

impl<const D: usize> KdTree<D> {
    /// A tree over `map` (row-major, `dim` floats a row); `None` when `dim` is not
    /// `D`, the map is empty or not a whole number of rows, or has more rows than
    /// `u32` indexes.
    pub fn build(map: &[f32], dim: usize) -> Option<Self> {
        if dim != D || map.is_empty() || !map.len().is_multiple_of(dim) {
            return None;
        }
        let n = map.len() / dim;
        if u32::try_from(n).is_err() {
            return None;
        }
        let rows: Vec<[f32; D]> = map
            .chunks_exact(D)
            .map(|c| {
                let mut a = [0.0; D];
                a.copy_from_slice(c);
                a
            })
            .collect();
        let mut ids: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n / LEAF + 2);
        Self::split(&rows, &mut ids, 0, &mut nodes, 0);
        let points = ids.iter().map(|&i| rows[i as usize]).collect();
        Some(Self { nodes, points, ids })
    }

    fn split(
        rows: &[[f32; D]],
        ids: &mut [u32],
        offset: usize,
        nodes: &mut Vec<KdNode>,
        depth: usize,
    ) {
        let leaf = KdNode::Leaf {
            start: offset as u32,
            end: (offset + ids.len()) as u32,
        };
        if ids.len() <= LEAF || depth + 1 >= MAX_DEPTH {
            nodes.push(leaf);
            return;
        }
        // The axis of largest spread.
        let mut lo = [f32::INFINITY; D];
        let mut hi = [f32::NEG_INFINITY; D];
        for &i in ids.iter() {
            for (d, &v) in rows[i as usize].iter().enumerate() {
                lo[d] = lo[d].min(v);
                hi[d] = hi[d].max(v);
            }
        }
        let (dim, spread) = (0..D)
            .map(|d| (d, hi[d] - lo[d]))
            .fold((0, f32::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        if spread.is_nan() || spread <= 0.0 {
            // All rows equal (or not finite) on every axis: one leaf.
            nodes.push(leaf);
            return;
        }
        let mid = ids.len() / 2;
        ids.select_nth_unstable_by(mid, |&a, &b| {
            rows[a as usize][dim].total_cmp(&rows[b as usize][dim])
        });
        let split = rows[ids[mid] as usize][dim];
        let me = nodes.len();
        nodes.push(KdNode::Split {
            dim: dim as u8,
            split,
            right: 0,
        });
        let (left, right) = ids.split_at_mut(mid);
        Self::split(rows, left, offset, nodes, depth + 1);
        let right_index = nodes.len() as u32;
        if let KdNode::Split { right: r, .. } = &mut nodes[me] {
            *r = right_index;
        }
        Self::split(rows, right, offset + mid, nodes, depth + 1);
    }

    /// Rows in the tree.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the tree is empty (never, once built).
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The `out.len()` nearest rows of `query` into `out`, nearest first; returns how
    /// many were found (fewer when the tree is smaller). Rows at a NaN distance are
    /// never returned.
    pub fn nearest_into(&self, query: &[f32; D], out: &mut [Neighbour]) -> usize {
        let k = out.len();
        if k == 0 || self.nodes.is_empty() {
            return 0;
        }
        let mut state = Search {
            out,
            count: 0,
            worst: f32::INFINITY,
        };
        let mut off = [0.0f32; D];
        self.search(0, query, 0.0, &mut off, &mut state);
        state.count
    }

    fn search(&self, node: usize, q: &[f32; D], rd: f32, off: &mut [f32; D], s: &mut Search<'_>) {
        match self.nodes[node] {
            KdNode::Leaf { start, end } => {
                let (start, end) = (start as usize, end as usize);
                for (p, &id) in self.points[start..end].iter().zip(&self.ids[start..end]) {
                    let mut d = 0.0f32;
                    for a in 0..D {
                        let x = p[a] - q[a];
                        d += x * x;
                    }
                    s.offer(id, d);
                }
            }
            KdNode::Split { dim, split, right } => {
                let dim = dim as usize;
                let diff = q[dim] - split;
                let (near, far) = if diff <= 0.0 {
                    (node + 1, right as usize)
                } else {
                    (right as usize, node + 1)
                };
                self.search(near, q, rd, off, s);
                let old = off[dim];
                let far_rd = rd - old * old + diff * diff;
                if s.count < s.out.len() || far_rd < s.worst {
                    off[dim] = diff;
                    self.search(far, q, far_rd, off, s);
                    off[dim] = old;
                }
            }
        }
    }
}

/// The running k-best list of one query.
struct Search<'a> {
    out: &'a mut [Neighbour],
    count: usize,
    worst: f32,
}

impl Search<'_> {
    #[inline]
    fn offer(&mut self, id: u32, d: f32) {
        let k = self.out.len();
        if d.is_nan() || (self.count == k && d >= self.worst) {
            return;
        }
        let mut i = if self.count < k { self.count } else { k - 1 };
        while i > 0 && self.out[i - 1].distance_sq > d {
            self.out[i] = self.out[i - 1];
            i -= 1;
        }
        self.out[i] = Neighbour {
            map: id,
            distance_sq: d,
        };
        if self.count < k {
            self.count += 1;
        }
        if self.count == k {
            self.worst = self.out[k - 1].distance_sq;
        }
    }
}

/// Brute-force k-nearest-neighbour matcher with preallocated buffers.
#[derive(Debug)]
pub struct Matcher {
    k: usize,
    dim: usize,
    max_queries: usize,
    results: Vec<Neighbour>,
    counts: Vec<usize>,
    worst: Vec<f32>,
    /// Distances of a query group to a map block.
    scratch: Box<[[f32; BLOCK]; GROUP]>,
    /// The CPU has AVX2 ([`group_distances_avx2`]).
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

/// Lanes of the distance sums: element `i` of a row goes to lane `i % LANES` (for the
/// whole multiples of `LANES`), the lanes are added in a fixed tree and the remainder in
/// order, so a distance has the same bits on every machine (no fused multiply-add),
/// whichever vector width the compiler gives the lanes.
const LANES: usize = 8;

/// Queries whose distances one pass over a map row computes.
const GROUP: usize = 4;

/// The lanes' sum in the fixed order, then the remainder `a`, `b` (the elements after
/// the last whole multiple of [`LANES`]) in order.
#[inline(always)]
fn finish(acc: &[f32; LANES], a: &[f32], b: &[f32]) -> f32 {
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        s += d * d;
    }
    s
}

/// Squared distance of two rows of equal length (the sum described at [`LANES`]; the
/// reference the tests hold [`group_distances`] to).
#[cfg(test)]
#[inline(always)]
fn dist_sq(a: &[f32], b: &[f32]) -> f32 {
    let (ac, ar) = a.as_chunks::<LANES>();
    let (bc, br) = b.as_chunks::<LANES>();
    let mut acc = [0.0f32; LANES];
    for (x, y) in ac.iter().zip(bc) {
        for l in 0..LANES {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    finish(&acc, ar, br)
}

/// Squared distances of [`GROUP`] query rows to every row of `block` (rows of `dim`),
/// into `out[g][j]`: each map row is read once for the group. The same sums, bit for
/// bit, as [`dist_sq`].
#[inline(always)]
fn group_distances(
    group: &[&[f32]; GROUP],
    block: &[f32],
    dim: usize,
    out: &mut [[f32; BLOCK]; GROUP],
) {
    for (j, m) in block.chunks_exact(dim).enumerate().take(BLOCK) {
        let (mc, mr) = m.as_chunks::<LANES>();
        let n = mc.len();
        let qc: [&[[f32; LANES]]; GROUP] = std::array::from_fn(|g| &group[g].as_chunks().0[..n]);
        let mut acc = [[0.0f32; LANES]; GROUP];
        for (i, y) in mc.iter().enumerate() {
            for g in 0..GROUP {
                let x = &qc[g][i];
                for l in 0..LANES {
                    let d = x[l] - y[l];
                    acc[g][l] += d * d;
                }
            }
        }
        for g in 0..GROUP {
            out[g][j] = finish(&acc[g], &group[g][n * LANES..], mr);
        }
    }
}

/// Offers map rows `start..` at `distances` to one query's sorted list `out` (of `k` =
/// `out.len()`), holding `count` neighbours, the last at `worst`; returns the new count
/// and worst. Ties keep the earlier row; NaN distances are skipped.
#[inline]
fn offer(
    out: &mut [Neighbour],
    mut count: usize,
    mut worst: f32,
    start: usize,
    distances: &[f32],
) -> (usize, f32) {
    let k = out.len();
    for (off, &d) in distances.iter().enumerate() {
        if d.is_nan() || (count == k && d >= worst) {
            continue;
        }
        // Insert into the sorted list.
        let mut i = if count < k { count } else { k - 1 };
        while i > 0 && out[i - 1].distance_sq > d {
            out[i] = out[i - 1];
            i -= 1;
        }
        out[i] = Neighbour {
            map: (start + off) as u32,
            distance_sq: d,
        };
        if count < k {
            count += 1;
        }
        if count == k {
            worst = out[k - 1].distance_sq;
        }
    }
    (count, worst)
}

/// [`group_distances`] with AVX2 registers of eight lanes (one lane a `LANES` lane:
/// the same operations in the same order, no fused multiply-add, so the same bits).
///
/// # Safety
/// The CPU must support AVX2 (checked by [`Matcher::new`]), and every row of `group`
/// must have `dim` floats (as `block`'s rows have by their chunking).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn group_distances_avx2(
    group: &[&[f32]; GROUP],
    block: &[f32],
    dim: usize,
    out: &mut [[f32; BLOCK]; GROUP],
) {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps,
        _mm256_sub_ps,
    };
    debug_assert!(group.iter().all(|r| r.len() == dim));
    let n = dim / LANES;
    for (j, m) in block.chunks_exact(dim).enumerate().take(BLOCK) {
        let mut acc: [__m256; GROUP] = [_mm256_setzero_ps(); GROUP];
        for i in 0..n {
            // SAFETY: every row (map and query) has `dim` ≥ (i + 1) · LANES floats.
            let y = unsafe { _mm256_loadu_ps(m.as_ptr().add(i * LANES)) };
            for g in 0..GROUP {
                let x = unsafe { _mm256_loadu_ps(group[g].as_ptr().add(i * LANES)) };
                let d = _mm256_sub_ps(x, y);
                acc[g] = _mm256_add_ps(acc[g], _mm256_mul_ps(d, d));
            }
        }
        for g in 0..GROUP {
            let mut lanes = [0.0f32; LANES];
            // SAFETY: `lanes` holds eight floats.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc[g]) };
            out[g][j] = finish(&lanes, &group[g][n * LANES..], &m[n * LANES..]);
        }
    }
}

impl Matcher {
    /// A matcher returning `k` neighbours for up to `max_queries` descriptors of `dim`.
    pub fn new(k: usize, dim: usize, max_queries: usize) -> Self {
        let k = k.max(1);
        Matcher {
            k,
            dim: dim.max(1),
            max_queries,
            results: vec![Neighbour::default(); max_queries * k],
            counts: vec![0; max_queries],
            worst: vec![f32::INFINITY; max_queries],
            scratch: Box::new([[0.0; BLOCK]; GROUP]),
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
        }
    }

    /// Neighbours per query.
    pub fn k(&self) -> usize {
        self.k
    }

    /// As [`Matcher::knn`], with `index` built over `map` by [`MatchIndex::build`].
    pub fn knn_indexed(
        &mut self,
        index: &MatchIndex,
        map: &[f32],
        queries: &[f32],
    ) -> Result<usize, MatchError> {
        match index {
            MatchIndex::KdTree(tree) => self.knn_tree(tree, queries),
            MatchIndex::KdTreeContext(tree) => self.knn_tree(tree, queries),
            MatchIndex::KdTreeIntensity(tree) => self.knn_tree(tree, queries),
            MatchIndex::BruteForce => self.knn(map, queries),
        }
    }

    fn knn_tree<const D: usize>(
        &mut self,
        tree: &KdTree<D>,
        queries: &[f32],
    ) -> Result<usize, MatchError> {
        let dim = self.dim;
        if dim != D || !queries.len().is_multiple_of(dim) {
            return Err(MatchError::BadLength {
                len: queries.len(),
                dim,
            });
        }
        let nq = queries.len() / dim;
        if nq > self.max_queries {
            return Err(MatchError::TooManyQueries {
                queries: nq,
                capacity: self.max_queries,
            });
        }
        for (q, row) in queries.chunks_exact(dim).enumerate() {
            let mut a = [0.0; D];
            a.copy_from_slice(row);
            let out = &mut self.results[q * self.k..(q + 1) * self.k];
            self.counts[q] = tree.nearest_into(&a, out);
        }
        Ok(nq)
    }

    /// Finds the `k` nearest rows of `map` (row-major, `dim` floats a row) for every
    /// row of `queries`. Returns the number of queries.
    pub fn knn(&mut self, map: &[f32], queries: &[f32]) -> Result<usize, MatchError> {
        let dim = self.dim;
        for len in [map.len(), queries.len()] {
            if !len.is_multiple_of(dim) {
                return Err(MatchError::BadLength { len, dim });
            }
        }
        let nq = queries.len() / dim;
        if nq > self.max_queries {
            return Err(MatchError::TooManyQueries {
                queries: nq,
                capacity: self.max_queries,
            });
        }
        let nm = map.len() / dim;
        let k = self.k;
        self.counts[..nq].fill(0);
        self.worst[..nq].fill(f32::INFINITY);
        // Map blocks outside, query groups inside: a block stays in cache for every
        // group, and each map row is read once per group.
        let mut start = 0;
        while start < nm {
            let end = (start + BLOCK).min(nm);
            let block = &map[start * dim..end * dim];
            for g0 in (0..nq).step_by(GROUP) {
                // A short last group repeats its last query (computed, not used).
                let group: [&[f32]; GROUP] = std::array::from_fn(|g| {
                    let q = (g0 + g).min(nq - 1);
                    &queries[q * dim..(q + 1) * dim]
                });
                #[cfg(target_arch = "x86_64")]
                if self.avx2 {
                    // SAFETY: `avx2` is set only when the CPU reports AVX2; the group's
                    // rows are `dim` floats each (sliced so above).
                    unsafe { group_distances_avx2(&group, block, dim, &mut self.scratch) };
                } else {
                    group_distances(&group, block, dim, &mut self.scratch);
                }
                #[cfg(not(target_arch = "x86_64"))]
                group_distances(&group, block, dim, &mut self.scratch);
                for g in 0..GROUP.min(nq - g0) {
                    let q = g0 + g;
                    let (count, worst) = offer(
                        &mut self.results[q * k..(q + 1) * k],
                        self.counts[q],
                        self.worst[q],
                        start,
                        &self.scratch[g][..end - start],
                    );
                    self.counts[q] = count;
                    self.worst[q] = worst;
                }
            }
            start = end;
        }
        if nm == 0 {
            self.counts[..nq].fill(0);
        }
        Ok(nq)
    }

    /// The neighbours of query `q` from the last [`Matcher::knn`], nearest first
    /// (fewer than `k` when the map is smaller).
    pub fn neighbours(&self, q: usize) -> &[Neighbour] {
        let n = self.counts.get(q).copied().unwrap_or(0);
        &self.results[q * self.k..q * self.k + n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Both matchers found `k` neighbours of every query at the same distances.
    fn same_distances(a: &Matcher, b: &Matcher, nq: usize, k: usize) {
        for q in 0..nq {
            let (x, y) = (a.neighbours(q), b.neighbours(q));
            assert_eq!(x.len(), k);
            assert_eq!(y.len(), k);
            for (u, v) in x.iter().zip(y) {
                assert!((u.distance_sq - v.distance_sq).abs() < 1e-4, "{u:?} {v:?}");
            }
        }
    }

    #[test]
    fn the_kd_tree_agrees_with_brute_force_and_kiddo() {
        use kiddo::{ImmutableKdTree, SquaredEuclidean};
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let dim = KD_DIM;
        // Uniform rows, clustered rows and exact duplicates.
        let (nm, nq, k) = (3000, 40, 12);
        let mut map: Vec<f32> = (0..nm * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        for i in 0..1000 {
            let c = (i % 10) as f32 * 0.3;
            for d in 0..dim {
                map[i * dim + d] = c + rng.random_range(-0.01..0.01);
            }
        }
        let dup: Vec<f32> = map[5 * dim..6 * dim].to_vec();
        map[7 * dim..8 * dim].copy_from_slice(&dup);
        let mut queries: Vec<f32> = (0..nq * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        queries[..dim].copy_from_slice(&map[20 * dim..21 * dim]);
        queries[dim..2 * dim].fill(0.3);
        let index = MatchIndex::build(&map, dim);
        assert!(matches!(index, MatchIndex::KdTree(_)));
        let mut a = Matcher::new(k, dim, nq);
        let mut b = Matcher::new(k, dim, nq);
        a.knn(&map, &queries).expect("brute");
        b.knn_indexed(&index, &map, &queries).expect("tree");
        let rows: Vec<[f32; KD_DIM]> = map
            .chunks_exact(dim)
            .map(|c| c.try_into().expect("row"))
            .collect();
        let kd: ImmutableKdTree<f32, KD_DIM> =
            ImmutableKdTree::new_from_slice(&rows).expect("kiddo");
        same_distances(&a, &b, nq, k);
        for q in 0..nq {
            let (x, y) = (a.neighbours(q), b.neighbours(q));
            assert_eq!(x[0].map, y[0].map);
            let qa: [f32; KD_DIM] = queries[q * dim..(q + 1) * dim].try_into().expect("q");
            let want = kd
                .query(&qa)
                .nearest_n::<SquaredEuclidean<f32>>(std::num::NonZeroUsize::new(k).expect("k"))
                .execute();
            for (g, w) in y.iter().zip(&want) {
                assert_eq!(g.distance_sq.to_bits(), w.distance.to_bits(), "query {q}");
            }
        }
        assert_eq!(b.neighbours(0)[0].distance_sq, 0.0);
        // Fewer rows than k, and k = 0.
        let small = MatchIndex::build(&map[..3 * dim], dim);
        let MatchIndex::KdTree(t) = &small else {
            panic!("tree")
        };
        let mut out = [Neighbour::default(); 5];
        assert_eq!(t.nearest_into(&[0.0; KD_DIM], &mut out), 3);
        assert_eq!(t.nearest_into(&[0.0; KD_DIM], &mut []), 0);
        assert!(KdTree::<KD_DIM>::build(&map[..dim * 2], 2 * dim).is_none());
        assert!(KdTree::<KD_DIM>::build(&[], dim).is_none());
    }

    /// `eigen+ctx` rows (15 continuous values, then 16 context values of a few levels)
    /// get the context tree, and it finds the brute force's neighbours exactly.
    #[test]
    fn the_context_tree_agrees_with_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let dim = KD_CONTEXT_DIM;
        let levels: Vec<f32> = (0..6).map(|n| 2.0 * (n as f32).ln_1p()).collect();
        let row = |rng: &mut ChaCha8Rng| -> Vec<f32> {
            (0..dim)
                .map(|d| {
                    if d < KD_DIM {
                        rng.random_range(0.0..1.0)
                    } else {
                        levels[rng.random_range(0..levels.len())]
                    }
                })
                .collect()
        };
        let (nm, nq, k) = (4000, 30, 10);
        let map: Vec<f32> = (0..nm).flat_map(|_| row(&mut rng)).collect();
        let mut queries: Vec<f32> = (0..nq).flat_map(|_| row(&mut rng)).collect();
        queries[..dim].copy_from_slice(&map[9 * dim..10 * dim]);
        let index = MatchIndex::build(&map, dim);
        assert!(matches!(index, MatchIndex::KdTreeContext(_)), "{index:?}");
        tree_agrees_with_brute_force(&index, &map, &queries, dim, k);
        // A width neither tree takes is searched by brute force.
        let other = MatchIndex::build(&map[..(dim - 1) * 100], dim - 1);
        assert!(matches!(other, MatchIndex::BruteForce));
    }

    /// `index`'s k nearest of every query are the brute force's, and query 0, a copy of map
    /// row 9, finds it at distance 0.
    fn tree_agrees_with_brute_force(
        index: &MatchIndex,
        map: &[f32],
        queries: &[f32],
        dim: usize,
        k: usize,
    ) {
        let nq = queries.len() / dim;
        let mut a = Matcher::new(k, dim, nq);
        let mut b = Matcher::new(k, dim, nq);
        a.knn(map, queries).expect("brute");
        b.knn_indexed(index, map, queries).expect("tree");
        same_distances(&a, &b, nq, k);
        assert_eq!(b.neighbours(0)[0].map, 9);
        assert_eq!(b.neighbours(0)[0].distance_sq, 0.0);
    }

    /// `eigen+int` rows (15 continuous values, then the intensity's mean, spread and a
    /// histogram with a few occupied bins) get the intensity tree, and it finds the brute
    /// force's neighbours exactly.
    #[test]
    fn the_intensity_tree_agrees_with_brute_force() {
        use crate::describe::intensity;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let dim = KD_INTENSITY_DIM;
        let row = |rng: &mut ChaCha8Rng| -> Vec<f32> {
            let mut r: Vec<f32> = (0..KD_DIM).map(|_| rng.random_range(0.0..1.0)).collect();
            let pts: Vec<crate::cloud::Point> = (0..rng.random_range(1..40))
                .map(|_| crate::cloud::Point {
                    x: 1.0,
                    y: 0.0,
                    z: 0.0,
                    intensity: rng.random_range(0.2..0.5),
                })
                .collect();
            let mut int = [0f32; intensity::DIM];
            intensity::intensity_of(&pts, 1.0, &mut int);
            r.extend_from_slice(&int);
            r
        };
        let (nm, nq, k) = (4000, 30, 10);
        let map: Vec<f32> = (0..nm).flat_map(|_| row(&mut rng)).collect();
        let mut queries: Vec<f32> = (0..nq).flat_map(|_| row(&mut rng)).collect();
        queries[..dim].copy_from_slice(&map[9 * dim..10 * dim]);
        let index = MatchIndex::build(&map, dim);
        assert!(matches!(index, MatchIndex::KdTreeIntensity(_)), "{index:?}");
        tree_agrees_with_brute_force(&index, &map, &queries, dim, k);
    }

    /// The grouped distances (portable and, where the CPU has it, AVX2) have the bits of
    /// the reference sum, for widths below, at and between multiples of the lanes; and
    /// the matcher's distances are those bits.
    #[test]
    fn grouped_distances_have_the_reference_bits_on_every_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for dim in [3, 8, 15, 31, 64, 80, 83] {
            let nm = BLOCK + 7;
            let map: Vec<f32> = (0..nm * dim).map(|_| rng.random_range(-3.0..3.0)).collect();
            let qs: Vec<f32> = (0..GROUP * dim)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect();
            let group: [&[f32]; GROUP] = std::array::from_fn(|g| &qs[g * dim..(g + 1) * dim]);
            let block = &map[..BLOCK * dim];
            let mut out = Box::new([[0.0f32; BLOCK]; GROUP]);
            group_distances(&group, block, dim, &mut out);
            #[cfg(target_arch = "x86_64")]
            let mut out_avx2 = Box::new([[f32::NAN; BLOCK]; GROUP]);
            #[cfg(target_arch = "x86_64")]
            let avx2 = std::arch::is_x86_feature_detected!("avx2");
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU reports AVX2; the rows are `dim` floats.
                unsafe { group_distances_avx2(&group, block, dim, &mut out_avx2) };
            }
            for g in 0..GROUP {
                for (j, m) in block.chunks_exact(dim).enumerate() {
                    let want = dist_sq(group[g], m);
                    assert_eq!(
                        out[g][j].to_bits(),
                        want.to_bits(),
                        "dim {dim} q {g} row {j}"
                    );
                    #[cfg(target_arch = "x86_64")]
                    if avx2 {
                        assert_eq!(out_avx2[g][j].to_bits(), want.to_bits(), "avx2 dim {dim}");
                    }
                }
            }
            // Five queries: a full group and a short one.
            let nq = GROUP + 1;
            let queries: Vec<f32> = (0..nq * dim).map(|_| rng.random_range(-3.0..3.0)).collect();
            let mut m = Matcher::new(4, dim, nq);
            m.knn(&map, &queries).expect("knn");
            for q in 0..nq {
                let row = &queries[q * dim..(q + 1) * dim];
                for n in m.neighbours(q) {
                    let r = n.map as usize;
                    let want = dist_sq(row, &map[r * dim..(r + 1) * dim]);
                    assert_eq!(
                        n.distance_sq.to_bits(),
                        want.to_bits(),
                        "dim {dim} query {q}"
                    );
                }
            }
        }
    }

    #[test]
    fn brute_force_agrees_with_a_naive_sort() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (dim, nm, nq, k) in [(15, 1000, 20, 10), (7, 300, 5, 3), (15, 4, 3, 10)] {
            let map: Vec<f32> = (0..nm * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let queries: Vec<f32> = (0..nq * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut m = Matcher::new(k, dim, nq);
            assert_eq!(m.knn(&map, &queries).expect("knn"), nq);
            for q in 0..nq {
                let qr = &queries[q * dim..(q + 1) * dim];
                let mut all: Vec<(f32, u32)> = (0..nm)
                    .map(|i| {
                        let d: f32 = qr
                            .iter()
                            .zip(&map[i * dim..(i + 1) * dim])
                            .map(|(a, b)| (a - b) * (a - b))
                            .sum();
                        (d, i as u32)
                    })
                    .collect();
                all.sort_by(|a, b| a.0.total_cmp(&b.0));
                let got = m.neighbours(q);
                assert_eq!(got.len(), k.min(nm));
                for (g, e) in got.iter().zip(&all) {
                    assert_eq!(g.map, e.1);
                    assert!((g.distance_sq - e.0).abs() < 1e-4);
                }
            }
        }
        let mut m = Matcher::new(3, 4, 1);
        assert!(matches!(
            MatchIndex::build(&[0.0; 8], 4),
            MatchIndex::BruteForce
        ));
        assert!(matches!(
            m.knn(&[0.0; 8], &[0.0; 8]),
            Err(MatchError::TooManyQueries { .. })
        ));
        assert!(matches!(
            m.knn(&[0.0; 7], &[0.0; 4]),
            Err(MatchError::BadLength { .. })
        ));
    }
}
