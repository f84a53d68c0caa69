//! Descriptor cost: voxelization and ONNX Runtime inference of the shipped models,
//! batch 64 on one intra-op thread. Prints `BENCH` lines.

use oneshot::cloud::Point;
use oneshot::describe::onnx::{OnnxConfig, OnnxDescriber};
use oneshot::describe::voxel::{DEFAULT_GRID, Voxelizer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

const BATCH: usize = 64;

fn segments() -> Vec<Vec<Point>> {
    let mut r = ChaCha8Rng::seed_from_u64(7);
    (0..BATCH)
        .map(|_| {
            let ext = [
                r.random_range(0.3..4.0f32),
                r.random_range(0.2..2.0f32),
                r.random_range(0.3..3.0f32),
            ];
            let (x0, y0) = (
                r.random_range(-30.0..30.0f32),
                r.random_range(-30.0..30.0f32),
            );
            (0..r.random_range(100..800))
                .map(|_| Point {
                    x: x0 + r.random_range(0.0..ext[0]),
                    y: y0 + r.random_range(0.0..ext[1]),
                    z: r.random_range(0.0..ext[2]) - 1.5,
                    intensity: 0.0,
                })
                .collect()
        })
        .collect()
}

fn main() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let segs = segments();
    let refs: Vec<&[Point]> = segs.iter().map(|s| &s[..]).collect();
    let vz = Voxelizer::new(DEFAULT_GRID).expect("grid");
    let mut vox = vec![0.0; BATCH * DEFAULT_GRID.cells()];
    let mut sc = vec![0.0; BATCH * 3];
    let t = Instant::now();
    let reps = 50;
    for _ in 0..reps {
        vz.voxelize_batch(&refs, &mut vox, &mut sc)
            .expect("voxelize");
    }
    let us = t.elapsed().as_secs_f64() * 1e6 / (reps * BATCH) as f64;
    println!("BENCH\tdescribe/voxelize\t{us:.1}\tus/segment\tbatch 64, 100-800 points");
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo.join(".ort/lib/libonnxruntime.so.1.31.1"));
    if !lib.is_file() {
        eprintln!("skipping inference: ONNX Runtime library not installed (make ort)");
        return;
    }
    // DESCRIBE_BENCH_MODEL=PATH.onnx times one more model (a candidate), named by its
    // file stem, after the shipped ones.
    let mut models: Vec<(String, PathBuf, usize)> = [("edge", 20), ("segmap", 3)]
        .into_iter()
        .map(|(n, r)| {
            (
                n.to_string(),
                repo.join("models").join(format!("{n}.onnx")),
                r,
            )
        })
        .collect();
    if let Some(p) = std::env::var_os("DESCRIBE_BENCH_MODEL").map(PathBuf::from) {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned());
        models.push((stem.unwrap_or_else(|| "extra".into()), p, 20));
    }
    for (name, model, reps) in models {
        if !model.is_file() {
            eprintln!("skipping {name}: {} absent", model.display());
            continue;
        }
        let cfg = OnnxConfig {
            model_path: model,
            library_path: Some(lib.clone()),
            intra_threads: 1,
            max_batch: BATCH,
            expected_model_id: None,
        };
        let mut d = OnnxDescriber::load(&cfg).expect("load");
        let mut out = vec![0.0; BATCH * d.dim()];
        d.describe(&refs, &mut out).expect("warm-up");
        let mut best = f64::INFINITY;
        let t = Instant::now();
        for _ in 0..reps {
            let t1 = Instant::now();
            d.describe(&refs, &mut out).expect("describe");
            best = best.min(t1.elapsed().as_secs_f64());
        }
        let mean = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "BENCH\tdescribe/{name}_ms_per_segment\t{:.3}\tms\t{}, batch 64, 1 thread, mean of {reps} (voxelization included)",
            mean * 1e3 / BATCH as f64,
            d.model_id()
        );
        println!(
            "BENCH\tdescribe/{name}_ms_per_segment_best\t{:.3}\tms\tbatch 64, 1 thread, best of {reps}",
            best * 1e3 / BATCH as f64
        );
    }
}
