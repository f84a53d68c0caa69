//! Segment matching: the `k` nearest map descriptors (squared Euclidean distance) of
//! every query descriptor, by exact brute force over the map's row-major descriptor
//! array.
//!
//! The map is walked in blocks of rows that stay in cache while every query's
//! distances to the block go into a scratch buffer (straight-line `f32` arithmetic with
//! four accumulators, which the compiler vectorises); each query keeps its `k` smallest
//! by insertion into a sorted list. Results go
//! to buffers sized at construction for `max_queries × k`; nothing is allocated per
//! query.
//!
//! [`MatchIndex`] picks the search per map: a k-d tree ([`KdTree`], exact, queried
//! without heap allocation) for the eigen descriptor's dimension
//! ([`crate::describe::eigen::DIM`] = 15), brute force for any other dimension (learned
//! descriptors of 32–64 floats, where a k-d tree degrades). `benches/matching.rs`
//! measured, on the 16k descriptors of the simulated urban-loop map tiled with ±0.03
//! jitter to the map size, 100 queries, k = 60 (this 2-core machine, release): 10k map
//! segments brute force 7.5 ms / `kiddo` k-d tree 4.8 ms, 100k 65 ms / 11.8 ms, 1M
//! 0.65 s / 22 ms, all exact; the bench prints [`KdTree`]'s figures beside `kiddo`'s
//! (README). Tiled maps are clustered, which favours a tree (1M distinct real
//! descriptors were not available); at 64 dimensions on synthetic clusters, 100k: brute
//! force 220 ms, k-d tree 33 ms, so learned descriptors should be measured on real ones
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

/// A search structure over a map's descriptors.
pub enum MatchIndex {
    /// Exact brute force over the row-major array.
    BruteForce,
    /// A k-d tree over the rows (dimension [`KD_DIM`], the eigen descriptor's).
    KdTree(Box<KdTree>),
    /// A k-d tree for [`KD_CONTEXT_DIM`] (the eigen descriptor with its scan context).
    KdTreeContext(Box<KdTree<KD_CONTEXT_DIM>>),
}

impl std::fmt::Debug for MatchIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MatchIndex::BruteForce => "BruteForce",
            MatchIndex::KdTree(_) => "KdTree",
            MatchIndex::KdTreeContext(_) => "KdTreeContext",
        })
    }
}

impl MatchIndex {
    /// The index that wins for `dim`: a k-d tree for [`KD_DIM`] (when it can be built),
    /// else brute force.
    pub fn build(map: &[f32], dim: usize) -> Self {
        if let Some(t) = KdTree::<KD_DIM>::build(map, dim) {
            return MatchIndex::KdTree(Box::new(t));
        }
        match KdTree::<KD_CONTEXT_DIM>::build(map, dim) {
            Some(t) => MatchIndex::KdTreeContext(Box::new(t)),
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
    scratch: Vec<f32>,
}

/// Squared distance of two rows of equal length.
#[inline]
fn dist_sq(a: &[f32], b: &[f32]) -> f32 {
    // Four independent accumulators let the compiler vectorise and pipeline.
    let mut acc = [0.0f32; 4];
    let chunks = a.len() / 4;
    for c in 0..chunks {
        for l in 0..4 {
            let d = a[c * 4 + l] - b[c * 4 + l];
            acc[l] += d * d;
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in chunks * 4..a.len() {
        let d = a[i] - b[i];
        s += d * d;
    }
    s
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
            scratch: vec![0.0; BLOCK],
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
        // Map blocks outside, queries inside: a block stays in cache for every query.
        let mut start = 0;
        while start < nm {
            let end = (start + BLOCK).min(nm);
            let block = &map[start * dim..end * dim];
            for (q, row) in queries.chunks_exact(dim).enumerate() {
                for (d, m) in self.scratch.iter_mut().zip(block.chunks_exact(dim)) {
                    *d = dist_sq(row, m);
                }
                let out = &mut self.results[q * k..(q + 1) * k];
                let mut count = self.counts[q];
                let mut worst = self.worst[q];
                for (off, &d) in self.scratch[..end - start].iter().enumerate() {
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
                self.counts[q] = count;
                self.worst[q] = worst;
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
        let mut a = Matcher::new(k, dim, nq);
        let mut b = Matcher::new(k, dim, nq);
        a.knn(&map, &queries).expect("brute");
        b.knn_indexed(&index, &map, &queries).expect("tree");
        same_distances(&a, &b, nq, k);
        assert_eq!(b.neighbours(0)[0].map, 9);
        assert_eq!(b.neighbours(0)[0].distance_sq, 0.0);
        // A width neither tree takes is searched by brute force.
        let other = MatchIndex::build(&map[..(dim - 1) * 100], dim - 1);
        assert!(matches!(other, MatchIndex::BruteForce));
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
