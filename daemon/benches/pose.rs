//! Pose-stage benchmark: Kabsch on 20 correspondences, PointMap build, nearest-neighbour
//! lookups and ICP refinement of one VLP-16-sized scan (KITTI HDL-64E scan cut to the 16
//! `hdl64-16` rings, ~30k points) against a map of KITTI 00 frames 0, 2, 4; a synthetic
//! scene where the shared data is absent. Prints `BENCH\tname\tvalue\tunit\tnote`, and the
//! heap allocations per refine after the first (counting global allocator).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use oneshot::cloud::Point;
use oneshot::dataset::{Sequence, shared_data_dir};
use oneshot::pose::{Icp, IcpConfig, KabschConfig, PointMap, PointMapConfig, fit_rigid};
use oneshot::sensor::SensorModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::HashMap;
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn bench(name: &str, value: f64, unit: &str, note: &str) {
    println!("BENCH\t{name}\t{value:.4}\t{unit}\t{note}");
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn perturb(truth: &Isometry3<f64>, metres: f64, degrees: f64) -> Isometry3<f64> {
    let dir = Vector3::new(0.6, -0.7, 0.3).normalize();
    let axis = Vector3::new(0.2, 0.3, 1.0).normalize();
    truth
        * Isometry3::from_parts(
            Translation3::from(dir * metres),
            UnitQuaternion::from_scaled_axis(axis * degrees.to_radians()),
        )
}

fn world(t: &Isometry3<f64>, scan: &[Point]) -> impl Iterator<Item = [f32; 3]> {
    scan.iter().map(move |p| {
        let w = t * Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
        [w.x as f32, w.y as f32, w.z as f32]
    })
}

/// Keeps the 16 `hdl64-16` rings of an HDL-64E scan.
fn vlp16_like(scan: &[Point]) -> Vec<Point> {
    let (Ok(full), Ok(sub)) = (
        SensorModel::by_name("hdl64"),
        SensorModel::by_name("hdl64-16"),
    ) else {
        return scan.to_vec();
    };
    let keep = full.ring_map_to(&sub);
    scan.iter()
        .filter(|p| {
            let elevation = p.z.atan2((p.x * p.x + p.y * p.y).sqrt()).to_degrees();
            full.nearest_ring(elevation, 0.5)
                .is_some_and(|r| keep.get(r).is_some_and(Option::is_some))
        })
        .copied()
        .collect()
}

struct Scene {
    map_points: Vec<[f32; 3]>,
    scan: Vec<Point>,
    truth: Isometry3<f64>,
    note: String,
}

fn kitti_scene() -> Option<Scene> {
    let dir = shared_data_dir()?;
    let seq = Sequence::open(&dir.join("kitti/sequences/00")).ok()?;
    let mut map_points = Vec::new();
    for f in [0, 2, 4] {
        let scan = seq.read_scan(f).ok()?;
        map_points.extend(world(&seq.t_world_lidar(f)?, &scan));
    }
    let scan = vlp16_like(&seq.read_scan(3).ok()?);
    Some(Scene {
        map_points,
        note: format!(
            "KITTI 00 frame 3 cut to 16 rings ({} points) in a map of frames 0,2,4",
            scan.len()
        ),
        scan,
        truth: seq.t_world_lidar(3)?,
    })
}

fn synthetic_scene() -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut map_points = Vec::new();
    let mut push_rect =
        |o: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, out: &mut Vec<Vector3<f64>>| {
            for _ in 0..((a.norm() * b.norm() * 25.0) as usize) {
                out.push(o + a * rng.random::<f64>() + b * rng.random::<f64>());
            }
        };
    let mut pts = Vec::new();
    push_rect(
        Vector3::new(-30.0, -30.0, 0.0),
        Vector3::x() * 60.0,
        Vector3::y() * 60.0,
        &mut pts,
    );
    // Twelve 10 m × 5 m walls around the sensor, facing different ways.
    for i in 0..12 {
        let bearing = f64::from(i) * 0.52;
        let facing = bearing + 0.4 * f64::from(i % 3);
        let c = Vector3::new(bearing.cos(), bearing.sin(), 0.0) * (10.0 + 1.5 * f64::from(i));
        let a = Vector3::new(-facing.sin(), facing.cos(), 0.0) * 10.0;
        push_rect(c - a / 2.0, a, Vector3::z() * 5.0, &mut pts);
    }
    map_points.extend(pts.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]));
    let truth = Isometry3::from_parts(
        Translation3::new(1.0, 2.0, 1.7),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    );
    let inv = truth.inverse();
    let scan = (0..29_000)
        .map(|k| {
            let p = inv * Point3::from(pts[(k * 7919) % pts.len()]);
            Point {
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                intensity: 0.0,
            }
        })
        .collect::<Vec<_>>();
    // In azimuth order, as a spinning sensor delivers them.
    let mut scan = scan;
    scan.sort_by(|a, b| a.y.atan2(a.x).total_cmp(&b.y.atan2(b.x)));
    Scene {
        map_points,
        scan,
        truth,
        note: "synthetic ground + 12 walls, 29000 points in azimuth order (no shared data)".into(),
    }
}

fn main() {
    // Kabsch on 20 correspondences.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let src: Vec<Vector3<f64>> = (0..20)
        .map(|_| {
            Vector3::new(
                rng.random_range(-30.0..30.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-2.0..4.0),
            )
        })
        .collect();
    let truth = Isometry3::from_parts(
        Translation3::new(5.0, -3.0, 0.5),
        UnitQuaternion::from_euler_angles(0.02, -0.01, 1.2),
    );
    let dst: Vec<Vector3<f64>> = src
        .iter()
        .map(|p| (truth * Point3::from(*p)).coords)
        .collect();
    let cfg = KabschConfig::default();
    let mut per_call_us = Vec::new();
    for _ in 0..200 {
        let t0 = Instant::now();
        for _ in 0..100 {
            black_box(fit_rigid(black_box(&src), black_box(&dst), None, &cfg).ok());
        }
        per_call_us.push(t0.elapsed().as_secs_f64() * 1e6 / 100.0);
    }
    per_call_us.sort_by(f64::total_cmp);
    bench(
        "pose_kabsch_20_p50",
        percentile(&per_call_us, 0.5),
        "us",
        "weighted Kabsch, 20 correspondences",
    );
    bench(
        "pose_kabsch_20_p99",
        percentile(&per_call_us, 0.99),
        "us",
        "blocks of 100 calls",
    );

    let scene = kitti_scene().unwrap_or_else(synthetic_scene);
    let map_cfg = PointMapConfig::default();
    let mut build_ms = Vec::new();
    let mut map = None;
    for _ in 0..3 {
        let t0 = Instant::now();
        let m = PointMap::build(scene.map_points.iter().copied(), &map_cfg);
        build_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        map = m.ok();
    }
    let Some(map) = map else {
        eprintln!("point map build failed");
        std::process::exit(1);
    };
    build_ms.sort_by(f64::total_cmp);
    bench(
        "pose_pointmap_build",
        percentile(&build_ms, 0.5),
        "ms",
        &format!(
            "{} input points -> {} voxel points with normals, voxel {} m",
            scene.map_points.len(),
            map.len(),
            map_cfg.voxel_m
        ),
    );

    // Nearest-neighbour lookup (kiddo ImmutableKdTree) on scan points near the map.
    let queries: Vec<[f32; 3]> = world(&scene.truth, &scene.scan).step_by(10).collect();
    let t0 = Instant::now();
    let mut sink = 0usize;
    for _ in 0..5 {
        for q in &queries {
            sink = sink.wrapping_add(map.nearest(q).0);
        }
    }
    black_box(sink);
    let nn_us = t0.elapsed().as_secs_f64() * 1e6 / (5 * queries.len()) as f64;
    bench(
        "pose_nn_lookup",
        nn_us,
        "us",
        &format!("kiddo k-d tree nearest_one over {} points", map.len()),
    );

    // The alternative: a hash grid of 0.5 m cells (the final correspondence distance),
    // searching the 27 cells around the query (exact within 0.5 m only).
    let cell = 0.5f32;
    let key = |p: &[f32; 3]| {
        [
            (p[0] / cell).floor() as i32,
            (p[1] / cell).floor() as i32,
            (p[2] / cell).floor() as i32,
        ]
    };
    let mut grid: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
    for (i, p) in map.points().iter().enumerate() {
        grid.entry(key(p)).or_default().push(i as u32);
    }
    let pts = map.points();
    let grid_nearest = |q: &[f32; 3]| {
        let k = key(q);
        let mut best = (usize::MAX, f32::INFINITY);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for &i in list {
                            let p = pts[i as usize];
                            let d = (p[0] - q[0]).powi(2)
                                + (p[1] - q[1]).powi(2)
                                + (p[2] - q[2]).powi(2);
                            if d < best.1 {
                                best = (i as usize, d);
                            }
                        }
                    }
                }
            }
        }
        best
    };
    let t0 = Instant::now();
    let mut sink = 0usize;
    for _ in 0..5 {
        for q in &queries {
            sink = sink.wrapping_add(grid_nearest(q).0);
        }
    }
    black_box(sink);
    let grid_us = t0.elapsed().as_secs_f64() * 1e6 / (5 * queries.len()) as f64;
    let (mut within, mut agree) = (0usize, 0usize);
    for q in &queries {
        let (g, k) = (grid_nearest(q), map.nearest(q));
        if g.1 <= cell * cell {
            within += 1;
            agree += usize::from(g.0 == k.0 || (g.1 - k.1).abs() < 1e-9);
        }
    }
    bench(
        "pose_nn_lookup_hashgrid",
        grid_us,
        "us",
        &format!(
            "alternative: std HashMap grid, 0.5 m cells, 27-cell search; {agree} of {within} hits within 0.5 m agree with the k-d tree"
        ),
    );

    let icp_cfg = IcpConfig::default();
    // Fixed cost: subsampling plus one step and the final evaluation pass.
    let mut one = Icp::new(IcpConfig {
        max_iterations: 1,
        ..icp_cfg
    });
    let start = perturb(&scene.truth, 0.3, 1.0);
    let mut ms = Vec::new();
    for _ in 0..101 {
        let t0 = Instant::now();
        black_box(one.refine(&map, &scene.scan, &start).ok());
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    bench(
        "pose_icp_one_iteration_p50",
        percentile(&ms, 0.5),
        "ms",
        "subsample + 1 Gauss-Newton step + final pass (2 nearest-neighbour passes)",
    );
    let mut icp = Icp::new(icp_cfg);
    for (label, metres, degrees) in [("0.3m_1deg", 0.3, 1.0), ("1m_3deg", 1.0, 3.0)] {
        let start = perturb(&scene.truth, metres, degrees);
        let mut ms = Vec::new();
        let mut allocs = 0;
        let mut last = None;
        for i in 0..101 {
            let a0 = ALLOCATIONS.load(Ordering::Relaxed);
            let t0 = Instant::now();
            let r = icp.refine(&map, &scene.scan, &start);
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            if i > 0 {
                allocs += ALLOCATIONS.load(Ordering::Relaxed) - a0;
                ms.push(dt);
            }
            last = r.ok();
        }
        ms.sort_by(f64::total_cmp);
        let Some(r) = last else {
            eprintln!("ICP failed");
            std::process::exit(1);
        };
        let d = scene.truth.inverse() * r.t_map_sensor;
        let note = format!(
            "{}; start {metres} m / {degrees} deg; {} points used (scan voxel {} m, max {}), {} iterations, converged {}, degenerate {} (condition {:.1e}), error {:.3} m {:.3} deg",
            scene.note,
            r.points_used,
            icp_cfg.scan_voxel_m,
            icp_cfg.max_points,
            r.iterations,
            r.converged,
            r.degenerate,
            r.condition_ratio,
            d.translation.vector.norm(),
            d.rotation.angle().to_degrees()
        );
        bench(
            &format!("pose_icp_{label}_p50"),
            percentile(&ms, 0.5),
            "ms",
            &note,
        );
        bench(
            &format!("pose_icp_{label}_p99"),
            percentile(&ms, 0.99),
            "ms",
            "100 refinements",
        );
        bench(
            &format!("pose_icp_{label}_allocs"),
            allocs as f64 / 100.0,
            "allocs/refine",
            "after the first refine",
        );
    }
}
