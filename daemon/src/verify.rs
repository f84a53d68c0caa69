//! Geometric verification: the consistency graph over candidate matches and its exact
//! maximum clique.
//!
//! Candidate match `i` pairs query segment `qᵢ` (centroid `sᵢ`, sensor frame) with map
//! segment `mᵢ` (centroid `mᵢ`, map frame). Two candidates agree when a rigid motion can
//! explain both: `|‖sᵢ − sⱼ‖ − ‖mᵢ − mⱼ‖| ≤ ε`, and they use different query and different
//! map segments. The largest set of pairwise agreeing candidates (the maximum clique) is
//! the verified correspondence set.
//!
//! The solver is written here (the usual one, PMC, is GPL): vertices are visited in
//! reverse degeneracy order, each one's later neighbours are searched by branch and bound
//! with greedy-colouring bounds (Tomita's MCQ), and the core numbers prune whole
//! vertices. Every buffer is allocated once for a maximum candidate count; a work budget
//! bounds the time and returns the best clique found so far, flagged as not proven.

/// Errors from verification.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VerifyError {
    /// More candidates than the solver was sized for.
    #[error("{candidates} candidate matches exceed the verifier's capacity of {capacity}")]
    TooManyCandidates {
        /// Candidates given.
        candidates: usize,
        /// Capacity the solver was built with.
        capacity: usize,
    },
}

/// One candidate match between a query segment and a map segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Index of the query segment.
    pub query: u32,
    /// Index of the map segment.
    pub map: u32,
    /// Query centroid, sensor frame, metres.
    pub query_centroid: [f32; 3],
    /// Map centroid, map frame, metres.
    pub map_centroid: [f32; 3],
}

/// The outcome of one search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CliqueStats {
    /// Size of the clique found.
    pub size: usize,
    /// True when the search finished within its budget, so the clique is maximum.
    pub proven_maximum: bool,
    /// Branch-and-bound nodes expanded.
    pub expansions: u64,
    /// Edges of the consistency graph.
    pub edges: usize,
}

type Word = u64;

fn dist(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Builds consistency graphs and finds their maximum cliques in preallocated memory.
#[derive(Debug)]
pub struct CliqueSolver {
    capacity: usize,
    words: usize,
    n: usize,
    /// Adjacency matrix, one bitset row per vertex.
    adjacency: Vec<Word>,
    /// Degeneracy ordering (Batagelj–Zaversnik): `order` lists vertices by
    /// non-decreasing core number, `position` is the inverse, `core` the core numbers.
    order: Vec<u32>,
    position: Vec<u32>,
    core: Vec<u32>,
    bins: Vec<u32>,
    /// Candidate set P of every search depth, one bitset each.
    depth_sets: Vec<Word>,
    /// Colouring scratch (colouring finishes before the search descends).
    uncoloured: Vec<Word>,
    colour_scratch: Vec<Word>,
    /// (vertex, colour) lists of every depth, stacked; P shrinks with depth, so
    /// capacity·(capacity+1)/2 entries bound them.
    coloured: Vec<(u32, u32)>,
    current: Vec<u32>,
    best: Vec<u32>,
    /// Per vertex, the first candidate with the same query segment: candidates of one
    /// query segment are never adjacent, so a clique holds at most one of each group.
    group: Vec<u32>,
    /// `epoch` where a group was last counted (the distinct-group bound of `expand`).
    group_seen: Vec<u64>,
    epoch: u64,
    budget: u64,
    expansions: u64,
}

impl CliqueSolver {
    /// A solver for up to `capacity` candidates, expanding at most `budget` search nodes
    /// per solve.
    pub fn new(capacity: usize, budget: u64) -> Self {
        let words = capacity.div_ceil(64).max(1);
        CliqueSolver {
            capacity,
            words,
            n: 0,
            adjacency: vec![0; capacity * words],
            order: vec![0; capacity],
            position: vec![0; capacity],
            core: vec![0; capacity],
            bins: vec![0; capacity + 1],
            depth_sets: vec![0; (capacity + 1) * words],
            uncoloured: vec![0; words],
            colour_scratch: vec![0; words],
            coloured: vec![(0, 0); capacity * (capacity + 1) / 2 + 1],
            current: Vec::with_capacity(capacity),
            best: Vec::with_capacity(capacity),
            group: vec![0; capacity],
            group_seen: vec![0; capacity],
            epoch: 0,
            budget,
            expansions: 0,
        }
    }

    /// The candidate capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn row(&self, v: usize) -> &[Word] {
        &self.adjacency[v * self.words..(v + 1) * self.words]
    }

    fn adjacent(&self, i: usize, j: usize) -> bool {
        (self.adjacency[i * self.words + j / 64] >> (j % 64)) & 1 == 1
    }

    fn connect(&mut self, i: usize, j: usize) {
        self.adjacency[i * self.words + j / 64] |= 1 << (j % 64);
        self.adjacency[j * self.words + i / 64] |= 1 << (i % 64);
    }

    fn reset(&mut self, n: usize) -> Result<(), VerifyError> {
        if n > self.capacity {
            return Err(VerifyError::TooManyCandidates {
                candidates: n,
                capacity: self.capacity,
            });
        }
        self.n = n;
        self.adjacency[..n * self.words].fill(0);
        for (v, g) in self.group[..n].iter_mut().enumerate() {
            *g = v as u32;
        }
        Ok(())
    }

    /// Builds the consistency graph of `candidates` with tolerance `epsilon_m`.
    /// Returns the number of edges.
    pub fn build_graph(
        &mut self,
        candidates: &[Candidate],
        epsilon_m: f32,
    ) -> Result<usize, VerifyError> {
        self.reset(candidates.len())?;
        let mut edges = 0;
        for (i, a) in candidates.iter().enumerate() {
            for (j, b) in candidates.iter().enumerate().skip(i + 1) {
                if a.query == b.query || a.map == b.map {
                    // `i` ascends, so the first candidate of a query segment names the
                    // group of every later one.
                    if a.query == b.query && self.group[j] == j as u32 {
                        self.group[j] = self.group[i];
                    }
                    continue;
                }
                let ds = dist(&a.query_centroid, &b.query_centroid);
                let dm = dist(&a.map_centroid, &b.map_centroid);
                if (ds - dm).abs() <= epsilon_m {
                    self.connect(i, j);
                    edges += 1;
                }
            }
        }
        Ok(edges)
    }

    /// Sets the graph from an edge list over `n` vertices (for callers with their own
    /// consistency test, and for tests). Self-loops and out-of-range edges are ignored.
    pub fn set_graph(&mut self, n: usize, edges: &[(usize, usize)]) -> Result<usize, VerifyError> {
        self.reset(n)?;
        let mut count = 0;
        for &(i, j) in edges {
            if i < n && j < n && i != j && !self.adjacent(i, j) {
                self.connect(i, j);
                count += 1;
            }
        }
        Ok(count)
    }

    /// Batagelj–Zaversnik core decomposition in O(n + m) with bucket arrays.
    fn degeneracy_order(&mut self) {
        let n = self.n;
        let mut max_degree = 0usize;
        for v in 0..n {
            let d: u32 = self.row(v).iter().map(|w| w.count_ones()).sum();
            self.core[v] = d;
            max_degree = max_degree.max(d as usize);
        }
        let bins = &mut self.bins[..=max_degree];
        bins.fill(0);
        for v in 0..n {
            bins[self.core[v] as usize] += 1;
        }
        let mut start = 0;
        for b in bins.iter_mut() {
            let count = *b;
            *b = start;
            start += count;
        }
        for v in 0..n {
            let d = self.core[v] as usize;
            self.position[v] = bins[d];
            self.order[bins[d] as usize] = v as u32;
            bins[d] += 1;
        }
        for d in (1..=max_degree).rev() {
            bins[d] = bins[d - 1];
        }
        bins[0] = 0;
        for i in 0..n {
            let v = self.order[i] as usize;
            for w in 0..self.words {
                let mut word = self.adjacency[v * self.words + w];
                while word != 0 {
                    let u = w * 64 + word.trailing_zeros() as usize;
                    word &= word - 1;
                    if self.core[u] > self.core[v] {
                        let du = self.core[u] as usize;
                        let pu = self.position[u] as usize;
                        let pw = bins[du] as usize;
                        let x = self.order[pw] as usize;
                        if u != x {
                            self.position[u] = pw as u32;
                            self.order[pu] = x as u32;
                            self.position[x] = pu as u32;
                            self.order[pw] = u as u32;
                        }
                        bins[du] += 1;
                        self.core[u] -= 1;
                    }
                }
            }
        }
    }

    /// Finds a maximum clique of the current graph. The clique's vertices (candidate
    /// indices, ascending) are in [`CliqueSolver::clique`] afterwards.
    pub fn solve(&mut self) -> CliqueStats {
        let n = self.n;
        self.current.clear();
        self.best.clear();
        self.expansions = 0;
        let edges = (0..n)
            .map(|v| {
                self.row(v)
                    .iter()
                    .map(|w| w.count_ones() as usize)
                    .sum::<usize>()
            })
            .sum::<usize>()
            / 2;
        if n == 0 {
            return CliqueStats {
                size: 0,
                proven_maximum: true,
                expansions: 0,
                edges,
            };
        }
        self.degeneracy_order();
        self.best.push(self.order[n - 1]);
        let mut proven = true;
        // Highest cores first: they hold the large cliques, which then prune the rest.
        for i in (0..n).rev() {
            let v = self.order[i] as usize;
            if (self.core[v] as usize) < self.best.len() {
                // Core numbers are non-decreasing along `order`: no later vertex can do better.
                break;
            }
            // P = neighbours of v that come later in the degeneracy order.
            let words = self.words;
            for w in 0..words {
                self.depth_sets[w] = self.adjacency[v * words + w];
            }
            for u in 0..n {
                if self.position[u] as usize <= i {
                    self.depth_sets[u / 64] &= !(1 << (u % 64));
                }
            }
            self.current.push(v as u32);
            let finished = self.expand(0, 0);
            self.current.pop();
            if !finished {
                proven = false;
                break;
            }
        }
        self.best.sort_unstable();
        CliqueStats {
            size: self.best.len(),
            proven_maximum: proven,
            expansions: self.expansions,
            edges,
        }
    }

    /// Branch and bound over the candidate set of `depth` (MCQ colour bounds, tightened by
    /// the count of distinct query segments). Returns false when the work budget ran out.
    fn expand(&mut self, depth: usize, list_offset: usize) -> bool {
        self.expansions += 1;
        if self.expansions > self.budget {
            return false;
        }
        let words = self.words;
        let set = depth * words;
        if self.depth_sets[set..set + words].iter().all(|&w| w == 0) {
            if self.current.len() > self.best.len() {
                self.best.clear();
                self.best.extend_from_slice(&self.current);
            }
            return true;
        }
        // Greedy sequential colouring of P: vertices listed by non-decreasing colour.
        self.uncoloured
            .copy_from_slice(&self.depth_sets[set..set + words]);
        let mut len = 0;
        let mut colour = 0u32;
        while self.uncoloured.iter().any(|&w| w != 0) {
            colour += 1;
            self.colour_scratch.copy_from_slice(&self.uncoloured);
            for w in 0..words {
                while self.colour_scratch[w] != 0 {
                    let v = w * 64 + self.colour_scratch[w].trailing_zeros() as usize;
                    self.colour_scratch[w] &= self.colour_scratch[w] - 1;
                    self.uncoloured[w] &= !(1 << (v % 64));
                    // Later vertices of this colour must not be adjacent to v.
                    for k in w..words {
                        self.colour_scratch[k] &= !self.adjacency[v * words + k];
                    }
                    self.coloured[list_offset + len] = (v as u32, colour);
                    len += 1;
                }
            }
        }
        // A clique in the first idx + 1 listed vertices has at most as many vertices as
        // they have colours, and at most one per query segment: each entry's bound is the
        // smaller of the two (both grow along the list, so the prune below stays valid).
        self.epoch += 1;
        let mut groups = 0u32;
        for entry in &mut self.coloured[list_offset..list_offset + len] {
            let g = self.group[entry.0 as usize] as usize;
            if self.group_seen[g] != self.epoch {
                self.group_seen[g] = self.epoch;
                groups += 1;
            }
            entry.1 = entry.1.min(groups);
        }
        let next_offset = list_offset + len;
        for idx in (0..len).rev() {
            let (v, c) = self.coloured[list_offset + idx];
            if self.current.len() + c as usize <= self.best.len() {
                return true;
            }
            let v = v as usize;
            let child = (depth + 1) * words;
            for w in 0..words {
                self.depth_sets[child + w] =
                    self.depth_sets[set + w] & self.adjacency[v * words + w];
            }
            self.current.push(v as u32);
            let ok = self.expand(depth + 1, next_offset);
            self.current.pop();
            if !ok {
                return false;
            }
            self.depth_sets[set + v / 64] &= !(1 << (v % 64));
        }
        true
    }

    /// The clique found by the last [`CliqueSolver::solve`], candidate indices ascending.
    pub fn clique(&self) -> &[u32] {
        &self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Exhaustive maximum clique size for small graphs.
    fn brute_force(n: usize, adj: &dyn Fn(usize, usize) -> bool) -> usize {
        let mut best = 0;
        for mask in 0u32..(1 << n) {
            let vs: Vec<usize> = (0..n).filter(|&i| mask >> i & 1 == 1).collect();
            if vs.len() > best && vs.iter().all(|&a| vs.iter().all(|&b| a == b || adj(a, b))) {
                best = vs.len();
            }
        }
        best
    }

    fn is_clique(s: &CliqueSolver) -> bool {
        let c = s.clique();
        c.iter().all(|&a| {
            c.iter()
                .all(|&b| a == b || s.adjacent(a as usize, b as usize))
        })
    }

    #[test]
    fn known_graphs() {
        let mut s = CliqueSolver::new(16, 1_000_000);
        // Empty graph and isolated vertices.
        s.set_graph(0, &[]).expect("graph");
        assert_eq!(s.solve().size, 0);
        s.set_graph(3, &[]).expect("graph");
        assert_eq!(s.solve().size, 1);
        // A triangle 0-1-2 plus a 4-clique 3-4-5-6 joined by an edge 2-3.
        let e = [
            (0, 1),
            (1, 2),
            (0, 2),
            (2, 3),
            (3, 4),
            (3, 5),
            (3, 6),
            (4, 5),
            (4, 6),
            (5, 6),
        ];
        s.set_graph(7, &e).expect("graph");
        let st = s.solve();
        assert_eq!(st.size, 4);
        assert!(st.proven_maximum);
        assert_eq!(s.clique(), &[3, 4, 5, 6]);
        assert_eq!(st.edges, 10);
        // Too many vertices.
        assert_eq!(
            s.set_graph(17, &[]),
            Err(VerifyError::TooManyCandidates {
                candidates: 17,
                capacity: 16
            })
        );
    }

    #[test]
    fn matches_brute_force_on_random_graphs() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut s = CliqueSolver::new(70, 10_000_000);
        for trial in 0..200 {
            let n = rng.random_range(1..=14);
            let p: f64 = rng.random_range(0.1..0.95);
            let mut edges = Vec::new();
            for i in 0..n {
                for j in i + 1..n {
                    if rng.random_bool(p) {
                        edges.push((i, j));
                    }
                }
            }
            s.set_graph(n, &edges).expect("graph");
            let st = s.solve();
            let adj = |a: usize, b: usize| edges.contains(&(a.min(b), a.max(b)));
            assert_eq!(st.size, brute_force(n, &adj), "trial {trial}: n={n} p={p}");
            assert!(is_clique(&s), "trial {trial}");
            assert!(st.proven_maximum);
        }
        // Larger graphs spanning several bitset words: a planted 12-clique in G(70, 0.3).
        for trial in 0..20 {
            let n = 70;
            let planted: Vec<usize> = (0..12).map(|k| (k * 5 + trial) % n).collect();
            let mut edges = Vec::new();
            for i in 0..n {
                for j in i + 1..n {
                    if (planted.contains(&i) && planted.contains(&j)) || rng.random_bool(0.3) {
                        edges.push((i, j));
                    }
                }
            }
            s.set_graph(n, &edges).expect("graph");
            let st = s.solve();
            assert!(st.size >= 12, "trial {trial}: found {}", st.size);
            assert!(is_clique(&s));
        }
    }

    #[test]
    fn consistency_graphs_with_many_candidates_per_query_match_brute_force() {
        // The query-segment bound of `expand` on graphs `build_graph` makes: several map
        // candidates per query segment (near-duplicate map segments), mostly consistent.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut s = CliqueSolver::new(32, 10_000_000);
        for trial in 0..150 {
            let queries = rng.random_range(2..=7u32);
            let n = rng.random_range(2..=16usize);
            let candidates: Vec<Candidate> = (0..n)
                .map(|i| {
                    let q = rng.random_range(0..queries);
                    let p = [q as f32 * 3.0, (q * q) as f32 * 0.7, 0.0];
                    // The true place, a duplicate 0.3 m off, or a wrong one.
                    let off = match rng.random_range(0..3) {
                        0 => [0.0, 0.0, 0.0],
                        1 => [0.3, 0.0, 0.1],
                        _ => [
                            rng.random_range(-9.0..9.0),
                            rng.random_range(-9.0..9.0),
                            0.0,
                        ],
                    };
                    Candidate {
                        query: q,
                        map: i as u32,
                        query_centroid: p,
                        map_centroid: [p[0] + 50.0 + off[0], p[1] + off[1], p[2] + off[2]],
                    }
                })
                .collect();
            s.build_graph(&candidates, 0.6).expect("graph");
            let st = s.solve();
            let adj = |a: usize, b: usize| {
                let (x, y) = (&candidates[a], &candidates[b]);
                x.query != y.query
                    && x.map != y.map
                    && (dist(&x.query_centroid, &y.query_centroid)
                        - dist(&x.map_centroid, &y.map_centroid))
                    .abs()
                        <= 0.6
            };
            assert_eq!(st.size, brute_force(n, &adj), "trial {trial}: n={n}");
            assert!(is_clique(&s) && st.proven_maximum, "trial {trial}");
            let clique = s.clique();
            for (k, &a) in clique.iter().enumerate() {
                for &b in &clique[k + 1..] {
                    assert_ne!(candidates[a as usize].query, candidates[b as usize].query);
                }
            }
        }
    }

    #[test]
    fn budget_gives_best_so_far() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 60;
        let mut edges = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if rng.random_bool(0.8) {
                    edges.push((i, j));
                }
            }
        }
        let mut s = CliqueSolver::new(n, 5);
        s.set_graph(n, &edges).expect("graph");
        let st = s.solve();
        assert!(!st.proven_maximum);
        assert!(st.size >= 1 && is_clique(&s));
        let mut full = CliqueSolver::new(n, u64::MAX);
        full.set_graph(n, &edges).expect("graph");
        let fst = full.solve();
        assert!(fst.proven_maximum && fst.size >= st.size);
    }

    #[test]
    fn consistency_graph_recovers_a_rigid_motion() {
        // Eight map segments; the query sees six of them moved by a rigid motion, plus
        // wrong candidates pairing query segments with other map segments.
        let map: Vec<[f32; 3]> = vec![
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 1.0],
            [0.0, 12.0, 0.5],
            [8.0, 9.0, 2.0],
            [-7.0, 3.0, 0.0],
            [15.0, -6.0, 1.5],
            [3.0, -11.0, 0.2],
            [-12.0, -9.0, 3.0],
        ];
        let (c, s) = (0.6f32.cos(), 0.6f32.sin());
        let t = [4.0, -2.0, 0.3];
        let to_query = |p: &[f32; 3]| {
            // query = R⁻¹ (p - t), a yaw of -0.6 rad.
            let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
            [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]
        };
        let mut cands = Vec::new();
        for q in 0..6u32 {
            cands.push(Candidate {
                query: q,
                map: q,
                query_centroid: to_query(&map[q as usize]),
                map_centroid: map[q as usize],
            });
            // Two wrong map candidates per query segment.
            for wrong in [(q + 3) % 8, (q + 5) % 8] {
                cands.push(Candidate {
                    query: q,
                    map: wrong,
                    query_centroid: to_query(&map[q as usize]),
                    map_centroid: map[wrong as usize],
                });
            }
        }
        let mut solver = CliqueSolver::new(64, 1_000_000);
        solver.build_graph(&cands, 0.2).expect("graph");
        let st = solver.solve();
        assert_eq!(st.size, 6);
        let mut found: Vec<(u32, u32)> = solver
            .clique()
            .iter()
            .map(|&i| (cands[i as usize].query, cands[i as usize].map))
            .collect();
        found.sort_unstable();
        assert_eq!(found, (0..6).map(|q| (q, q)).collect::<Vec<_>>());
    }
}
