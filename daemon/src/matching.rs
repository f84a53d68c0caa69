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
//! [`MatchIndex`] picks the search per map: a `kiddo` k-d tree for the eigen
//! descriptor's dimension ([`crate::describe::eigen::DIM`] = 15), brute force for any
//! other dimension (learned descriptors of 32–64 floats, where a k-d tree degrades).
//! `benches/matching.rs` measured, on the 16k descriptors of the simulated urban-loop
//! map tiled with ±0.03 jitter to the map size, 100 queries, k = 60 (this 2-core
//! machine, release): 10k map segments brute force 7.5 ms / k-d tree 4.8 ms, 100k
//! 65 ms / 11.8 ms, 1M 0.65 s / 22 ms, both exact. Tiled maps are clustered, which
//! favours the tree (1M distinct real descriptors were not available); at 64 dimensions
//! on synthetic clusters, 100k: brute force 220 ms, k-d tree 33 ms, so learned
//! descriptors should be measured on real ones before choosing. The k-d tree query
//! allocates its result list inside `kiddo`; the
//! neighbours are copied into the preallocated buffers.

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

/// A search structure over a map's descriptors.
pub enum MatchIndex {
    /// Exact brute force over the row-major array.
    BruteForce,
    /// A k-d tree over the rows (dimension [`KD_DIM`] only).
    KdTree(Box<kiddo::ImmutableKdTree<f32, KD_DIM>>),
}

impl std::fmt::Debug for MatchIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MatchIndex::BruteForce => "BruteForce",
            MatchIndex::KdTree(_) => "KdTree",
        })
    }
}

impl MatchIndex {
    /// The index that wins for `dim`: a k-d tree for [`KD_DIM`] (when it can be built),
    /// else brute force.
    pub fn build(map: &[f32], dim: usize) -> Self {
        if dim != KD_DIM || map.is_empty() || !map.len().is_multiple_of(dim) {
            return MatchIndex::BruteForce;
        }
        let rows: Vec<[f32; KD_DIM]> = map
            .chunks_exact(KD_DIM)
            .map(|c| {
                let mut a = [0.0; KD_DIM];
                a.copy_from_slice(c);
                a
            })
            .collect();
        match kiddo::ImmutableKdTree::new_from_slice(&rows) {
            Ok(t) => MatchIndex::KdTree(Box::new(t)),
            Err(_) => MatchIndex::BruteForce,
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
        let MatchIndex::KdTree(tree) = index else {
            return self.knn(map, queries);
        };
        let dim = self.dim;
        if dim != KD_DIM || !queries.len().is_multiple_of(dim) {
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
        let k = std::num::NonZeroUsize::new(self.k).unwrap_or(std::num::NonZeroUsize::MIN);
        for (q, row) in queries.chunks_exact(dim).enumerate() {
            let mut a = [0.0; KD_DIM];
            a.copy_from_slice(row);
            let found = tree
                .query(&a)
                .nearest_n::<kiddo::SquaredEuclidean<f32>>(k)
                .execute();
            let out = &mut self.results[q * self.k..(q + 1) * self.k];
            let mut count = 0;
            for (o, nb) in out.iter_mut().zip(found.iter()) {
                *o = Neighbour {
                    map: nb.item,
                    distance_sq: nb.distance,
                };
                count += 1;
            }
            self.counts[q] = count;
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

    #[test]
    fn the_kd_tree_agrees_with_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let dim = KD_DIM;
        let (nm, nq, k) = (3000, 30, 12);
        let map: Vec<f32> = (0..nm * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let queries: Vec<f32> = (0..nq * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let index = MatchIndex::build(&map, dim);
        assert!(matches!(index, MatchIndex::KdTree(_)));
        let mut a = Matcher::new(k, dim, nq);
        let mut b = Matcher::new(k, dim, nq);
        a.knn(&map, &queries).expect("brute");
        b.knn_indexed(&index, &map, &queries).expect("tree");
        for q in 0..nq {
            let (x, y) = (a.neighbours(q), b.neighbours(q));
            assert_eq!(x.len(), k);
            assert_eq!(y.len(), k);
            for (u, v) in x.iter().zip(y) {
                assert!((u.distance_sq - v.distance_sq).abs() < 1e-4, "{u:?} {v:?}");
            }
            assert_eq!(x[0].map, y[0].map);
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
