//! One VLP-16 scan localized end to end against a 100k-segment map, per stage.
//!
//! Uses the simulated urban-loop map and query drive when present
//! (`$ONESHOT_BENCH_MAP`, default `out/demo/urban-loop.map`; queries from
//! `$ONESHOT_BENCH_QUERIES`, default `out/demo/urban-loop/sequences/01`: what `make demo`
//! makes, and `make bench` runs the demo first when they are missing), described with
//! `$ONESHOT_BENCH_MODEL` (default `describe::DEFAULT_MODEL`, the model `make demo` maps with). The map's segments are padded to 100k with copies of
//! its own segments (descriptors jittered by ±0.03) moved 5 km away per copy, so the
//! matcher and verifier see 100k competitors. Prints BENCH lines (p50 over the scans).
//! The copies are a worst case for recall (every place repeats six times with nearly
//! equal descriptors, and the copies have no point map, so cliques there fail ICP); the
//! localized count in the note shows it.

use oneshot::dataset::Sequence;
use oneshot::localizer::{Localizer, LocalizerConfig, OutcomeStatus};
use oneshot::sensor::SensorModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn p50(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let map_path = PathBuf::from(std::env::var("ONESHOT_BENCH_MAP").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../out/demo/urban-loop.map").into()
    }));
    let queries = PathBuf::from(std::env::var("ONESHOT_BENCH_QUERIES").unwrap_or_else(|_| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../out/demo/urban-loop/sequences/01"
        )
        .into()
    }));
    let (Ok(mut map), Ok(seq)) = (oneshot::map::load(&map_path), Sequence::open(&queries)) else {
        println!(
            "BENCH\tlocalize_100k_total_p50\tnan\tms\tskipped: no map at {} or queries at {}",
            map_path.display(),
            queries.display()
        );
        return;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = &mut map.segments;
    let base = s.len();
    let dim = map.meta.dim;
    let target: usize = std::env::var("ONESHOT_BENCH_SEGMENTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let mut copy = 0;
    while s.len() < target {
        let i = s.len() % base;
        if i == 0 {
            copy += 1;
        }
        let mut c = s.centroids[i];
        c[0] += 5000.0 * copy as f32;
        s.centroids.push(c);
        s.extents.push(s.extents[i]);
        for j in 0..dim {
            let v = s.descriptors[i * dim + j] + rng.random_range(-0.03..0.03);
            s.descriptors.push(v);
        }
        s.source_frames.push(s.source_frames[i]);
        s.observations.push(s.observations[i]);
        s.points.push(s.points[i]);
    }
    let segments = s.len();
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let model = std::env::var("ONESHOT_BENCH_MODEL")
        .unwrap_or_else(|_| oneshot::describe::DEFAULT_MODEL.to_string());
    let describer =
        oneshot::describe::by_name(&model).unwrap_or_else(|e| panic!("model {model}: {e}"));
    let model_id = map.meta.model_id.clone();
    let mut loc = Localizer::new(map, describer, &sensor, None, LocalizerConfig::default())
        .unwrap_or_else(|e| panic!("localizer for {}: {e}", map_path.display()));
    let frames: Vec<usize> = seq.frames().iter().copied().step_by(12).collect();
    let mut stages: Vec<(&'static str, Vec<f64>)> = Vec::new();
    let mut localized = 0;
    let mut points = Vec::new();
    for &f in &frames {
        seq.read_scan_into(f, &mut points).expect("scan");
        let o = loc.localize(&points).expect("localize");
        localized += usize::from(o.status == OutcomeStatus::Localized);
        for (i, (name, ms)) in o.stage_ms.named().into_iter().enumerate() {
            if stages.len() <= i {
                stages.push((name, Vec::new()));
            }
            stages[i].1.push(ms);
        }
    }
    for (name, mut v) in stages {
        println!(
            "BENCH\tlocalize_100k_{name}_p50\t{:.2}\tms\t{} scans of the urban-loop query drive, {segments} map segments ({model_id}), {localized} localized",
            p50(&mut v),
            frames.len()
        );
    }
}
