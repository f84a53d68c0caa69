//! kNN descriptor matching: brute force (`oneshot::matching::Matcher`) against a `kiddo`
//! k-d tree and the localizer's own `oneshot::matching::KdTree`, on descriptors from a built map (`$ONESHOT_BENCH_MAP`, default
//! `out/demo/urban-loop.map`, which `make demo` builds and `make bench` makes when missing;
//! tiled with jitter to the map size) or, without one, synthetic
//! clustered descriptors; plus loading a 100k-segment map file.
//! Prints `BENCH<TAB>name<TAB>value<TAB>unit<TAB>note` lines.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use oneshot::describe::eigen::DIM;
use oneshot::matching::KD_INTENSITY_DIM;
use oneshot::matching::Matcher;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::num::NonZeroUsize;
use std::time::Instant;

const K: usize = 60;
const QUERIES: usize = 100;

/// `D`-wide rows of the built map (`$ONESHOT_BENCH_MAP`): its rows when they are `D` wide,
/// or their leading `D` values when the map is the eigen descriptor with values appended
/// (`eigen+int`: the first 15 are eigen-v1's); else 200 synthetic clusters of 50.
fn base_descriptors<const D: usize>(rng: &mut ChaCha8Rng) -> (Vec<f32>, String) {
    let path = std::env::var("ONESHOT_BENCH_MAP").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../out/demo/urban-loop.map").into()
    });
    if let Ok(map) = oneshot::map::load(std::path::Path::new(&path))
        && !map.segments.is_empty()
    {
        let dim = map.meta.dim;
        if dim == D {
            return (
                map.segments.descriptors,
                format!("map descriptors ({})", map.meta.model_id),
            );
        }
        if dim > D && D == DIM && map.meta.model_id.starts_with("eigen-v1+") {
            let rows = map.segments.descriptors.chunks_exact(dim);
            return (
                rows.flat_map(|r| r[..D].iter().copied()).collect(),
                format!(
                    "map descriptors (the eigen-v1 part of {})",
                    map.meta.model_id
                ),
            );
        }
    }
    let mut d = Vec::new();
    for _ in 0..200 {
        let c: Vec<f32> = (0..D).map(|_| rng.random_range(0.0..1.5)).collect();
        for _ in 0..50 {
            d.extend(c.iter().map(|v| v + rng.random_range(-0.05..0.05)));
        }
    }
    (d, "synthetic clusters".to_string())
}

fn tile(base: &[f32], dim: usize, n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let rows = base.len() / dim;
    let mut out = Vec::with_capacity(n * dim);
    for i in 0..n {
        let r = &base[(i % rows) * dim..(i % rows + 1) * dim];
        let jitter = if i < rows { 0.0 } else { 0.03 };
        out.extend(r.iter().map(|v| v + rng.random_range(-1.0..=1.0) * jitter));
    }
    out
}

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // The eigen descriptor (15 values) and the default describer, eigen+int (33 values):
    // both matched with the localizer's k-d tree.
    bench_tree::<DIM>("", &mut rng);
    bench_tree::<KD_INTENSITY_DIM>("_int", &mut rng);
    bench_dim64(&mut rng);
    bench_learned(&mut rng);
    bench_load(&mut rng);
}

/// Brute force, `kiddo` and the localizer's k-d tree on `D`-wide rows tiled to 10k, 100k
/// and 1M; the names carry `suffix`.
fn bench_tree<const D: usize>(suffix: &str, rng: &mut ChaCha8Rng) {
    let (base, source) = base_descriptors::<D>(rng);
    let queries = tile(&base, D, QUERIES, rng)
        .iter()
        .map(|v| v + rng.random_range(-0.05..0.05))
        .collect::<Vec<f32>>();
    for n in [10_000usize, 100_000, 1_000_000] {
        let map = tile(&base, D, n, rng);
        let mut m = Matcher::new(K, D, QUERIES);
        m.knn(&map, &queries).expect("knn");
        let reps = if n >= 1_000_000 { 2 } else { 5 };
        let t = Instant::now();
        for _ in 0..reps {
            m.knn(&map, &queries).expect("knn");
        }
        let brute_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!(
            "BENCH\tmatch_brute{suffix}_{n}\t{brute_ms:.2}\tms\t{QUERIES} queries, k={K}, dim {D}, {source}"
        );
        let rows: Vec<[f32; D]> = map
            .chunks_exact(D)
            .map(|c| {
                let mut a = [0.0; D];
                a.copy_from_slice(c);
                a
            })
            .collect();
        let t = Instant::now();
        let tree: ImmutableKdTree<f32, D> = ImmutableKdTree::new_from_slice(&rows).expect("tree");
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        let k = NonZeroUsize::new(K).expect("k");
        let t = Instant::now();
        let mut agree = 0usize;
        for _ in 0..reps {
            agree = 0;
            for (q, row) in queries.chunks_exact(D).enumerate() {
                let mut a = [0.0; D];
                a.copy_from_slice(row);
                let nn = tree
                    .query(&a)
                    .nearest_n::<SquaredEuclidean<f32>>(k)
                    .execute();
                let first = nn.first().map(|x| x.distance);
                let bf = m.neighbours(q).first().map(|x| x.distance_sq);
                if let (Some(a), Some(b)) = (first, bf)
                    && (a - b).abs() <= 1e-4 * b.max(1.0)
                {
                    agree += 1;
                }
            }
        }
        let tree_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!(
            "BENCH\tmatch_kiddo{suffix}_{n}\t{tree_ms:.2}\tms\t{QUERIES} queries, k={K}; build {build_ms:.0} ms; nearest agrees with brute force on {agree}/{QUERIES}"
        );
        // The localizer's allocation-free tree.
        let t = Instant::now();
        let index = oneshot::matching::MatchIndex::build(&map, D);
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut mt = Matcher::new(K, D, QUERIES);
        mt.knn_indexed(&index, &map, &queries).expect("tree");
        let t = Instant::now();
        for _ in 0..reps {
            mt.knn_indexed(&index, &map, &queries).expect("tree");
        }
        let own_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let same = (0..QUERIES)
            .filter(|&q| {
                let (a, b) = (m.neighbours(q), mt.neighbours(q));
                a.len() == b.len()
                    && a.iter().zip(b).all(|(x, y)| {
                        (x.distance_sq - y.distance_sq).abs() <= 1e-4 * x.distance_sq.max(1.0)
                    })
            })
            .count();
        println!(
            "BENCH\tmatch_kdtree{suffix}_{n}\t{own_ms:.2}\tms\t{QUERIES} queries, k={K}; oneshot KdTree (no allocation); build {build_ms:.0} ms; all {K} distances agree with brute force on {same}/{QUERIES}"
        );
    }
}

/// A learned descriptor's map (`$ONESHOT_BENCH_LEARNED_MAP`; `make bench` builds one with
/// `--model models/edge.onnx`; skipped without one): brute force as the localizer runs
/// it, 40 queries (a scan's segments) taken from the map with noise, k = 60.
fn bench_learned(rng: &mut ChaCha8Rng) {
    let Ok(path) = std::env::var("ONESHOT_BENCH_LEARNED_MAP") else {
        println!(
            "# match_learned: skipped (set ONESHOT_BENCH_LEARNED_MAP to a map built with a learned model)"
        );
        return;
    };
    let map = match oneshot::map::load(std::path::Path::new(&path)) {
        Ok(m) => m,
        Err(e) => {
            println!("# match_learned: skipped ({path}: {e})");
            return;
        }
    };
    let (dim, d) = (map.meta.dim, &map.segments.descriptors);
    let nm = d.len() / dim;
    const NQ: usize = 40;
    let queries: Vec<f32> = (0..NQ)
        .flat_map(|i| {
            let r = (i * 7919) % nm;
            d[r * dim..(r + 1) * dim].to_vec()
        })
        .map(|v| v + rng.random_range(-0.05..0.05))
        .collect();
    let mut m = Matcher::new(K, dim, NQ);
    m.knn(d, &queries).expect("knn");
    let reps = 10;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        m.knn(d, &queries).expect("knn");
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "BENCH\tmatch_learned_brute\t{:.2}\tms\tmedian of {reps}; {NQ} queries, k={K}, {nm} map segments of dim {dim} ({}), best {:.2}",
        times[reps / 2],
        map.meta.model_id,
        times[0]
    );
}

/// The learned descriptors' case: 64 floats, synthetic clusters, 100k map segments.
fn bench_dim64(rng: &mut ChaCha8Rng) {
    const D: usize = 64;
    let n = 100_000;
    let centres: Vec<f32> = (0..1000 * D).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut map = Vec::with_capacity(n * D);
    for i in 0..n {
        let c = &centres[(i % 1000) * D..(i % 1000 + 1) * D];
        map.extend(c.iter().map(|v| v + rng.random_range(-0.1..0.1)));
    }
    let queries: Vec<f32> = map[..QUERIES * D]
        .iter()
        .map(|v| v + rng.random_range(-0.05..0.05))
        .collect();
    let mut m = Matcher::new(K, D, QUERIES);
    m.knn(&map, &queries).expect("knn");
    let t = Instant::now();
    for _ in 0..3 {
        m.knn(&map, &queries).expect("knn");
    }
    let brute_ms = t.elapsed().as_secs_f64() * 1e3 / 3.0;
    println!(
        "BENCH\tmatch_brute_dim64_{n}\t{brute_ms:.2}\tms\t{QUERIES} queries, k={K}, synthetic clusters"
    );
    let rows: Vec<[f32; D]> = map
        .chunks_exact(D)
        .map(|c| {
            let mut a = [0.0; D];
            a.copy_from_slice(c);
            a
        })
        .collect();
    let tree: ImmutableKdTree<f32, D> = ImmutableKdTree::new_from_slice(&rows).expect("tree");
    let k = NonZeroUsize::new(K).expect("k");
    let t = Instant::now();
    for row in queries.chunks_exact(D) {
        let mut a = [0.0; D];
        a.copy_from_slice(row);
        let nn = tree
            .query(&a)
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute();
        assert!(!nn.is_empty());
    }
    let tree_ms = t.elapsed().as_secs_f64() * 1e3;
    println!(
        "BENCH\tmatch_kiddo_dim64_{n}\t{tree_ms:.2}\tms\t{QUERIES} queries, k={K}, synthetic clusters"
    );
}

fn bench_load(rng: &mut ChaCha8Rng) {
    use oneshot::map::{Map, MapMeta, MapSegments};
    let n = 100_000;
    let np = 200_000;
    let segments = MapSegments {
        centroids: (0..n)
            .map(|_| {
                [
                    rng.random_range(0.0..1000.0),
                    rng.random_range(0.0..1000.0),
                    1.0,
                ]
            })
            .collect(),
        extents: vec![[1.0, 1.0, 2.0]; n],
        descriptors: (0..n * DIM).map(|_| rng.random_range(0.0..1.0)).collect(),
        source_frames: vec![0; n],
        observations: vec![1; n],
        points: vec![100; n],
    };
    let points: Vec<[f32; 3]> = (0..np)
        .map(|_| {
            [
                rng.random_range(0.0..1000.0),
                rng.random_range(0.0..1000.0),
                0.0,
            ]
        })
        .collect();
    let normals = vec![[0.0, 0.0, 1.0]; np];
    let map = Map {
        meta: MapMeta {
            model_id: "eigen-v1".into(),
            model_sha256: [0; 32],
            sensor: "vlp16".into(),
            dim: DIM,
            scans: 1,
            trajectory_m: 1.0,
            voxel_m: 0.2,
            segmentation: None,
        },
        segments,
        point_map: oneshot::pose::PointMap::from_parts(points, normals).expect("points"),
        fused: None,
    };
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("m.map");
    oneshot::map::save(&map, &path).expect("save");
    let t = Instant::now();
    let back = oneshot::map::load(&path).expect("load");
    let ms = t.elapsed().as_secs_f64() * 1e3;
    assert_eq!(back.segments.len(), n);
    println!(
        "BENCH\tmap_load_100k\t{ms:.1}\tms\t{n} segments (dim {DIM}) + {np} point-map points, read + CRC + parse + k-d tree"
    );
}
