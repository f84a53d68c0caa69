//! Data of the daemon benchmarks: a simulated urban loop (map from sequence 00, queries
//! from 01) made once with the `oneshot` binary under `target/daemon-bench-data`
//! (`$ONESHOT_BENCH_DATA` overrides), and helpers.
#![allow(dead_code)]

use oneshot::cloud::Point;
use oneshot::dataset::Sequence;
use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "../../tests/common/ports.rs"]
mod ports;
#[allow(unused_imports)]
pub use ports::*;

/// Map and queries of one model (`eigen` or a `.onnx` path).
pub struct Data {
    /// The map file.
    pub map: PathBuf,
    /// The query sequence.
    pub queries: PathBuf,
}

fn run_ok(cmd: &mut Command) {
    let out = cmd.output().expect("spawn oneshot");
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The bench data folder.
pub fn data_dir() -> PathBuf {
    std::env::var_os("ONESHOT_BENCH_DATA").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/daemon-bench-data"),
        PathBuf::from,
    )
}

/// The drive (scale 0.3) and its map for `model`, made when missing.
pub fn data(model: &str) -> Data {
    let dir = data_dir();
    let sim = dir.join("ul-0.3");
    if !sim.join("sequences/01/poses.txt").exists() {
        run_ok(
            Command::new(env!("CARGO_BIN_EXE_oneshot"))
                .args([
                    "sim",
                    "--preset",
                    "urban-loop",
                    "--seed",
                    "1",
                    "--scale",
                    "0.3",
                    "--out",
                ])
                .arg(&sim),
        );
    }
    // The map's file name carries the model's SHA-256, so that a changed model file gets
    // its own map instead of a stale one that the localizer would refuse.
    let sha = oneshot::describe::by_name(model)
        .map(|d| oneshot::describe::hex(&d.model_sha256()))
        .unwrap_or_else(|e| panic!("model {model}: {e}"));
    let map = dir.join(format!("ul-0.3-{}.map", &sha[..16]));
    if !map.exists() {
        run_ok(
            Command::new(env!("CARGO_BIN_EXE_oneshot"))
                .args([
                    "map",
                    "build",
                    "--sensor",
                    "vlp16",
                    "--model",
                    model,
                    "--dataset",
                ])
                .arg(sim.join("sequences/00"))
                .arg("--out")
                .arg(&map),
        );
    }
    Data {
        map,
        queries: sim.join("sequences/01"),
    }
}

/// Every query scan.
pub fn scans(queries: &Path) -> Vec<Vec<Point>> {
    let seq = Sequence::open(queries).expect("queries");
    seq.frames()
        .iter()
        .map(|&f| {
            let mut p = Vec::new();
            seq.read_scan_into(f, &mut p).expect("scan");
            p
        })
        .collect()
}

/// Fills a VLP-16 scan frame in place (finite points).
pub fn fill(s: &mut oneshot_frames::LidarScanV1, sequence: u64, stamp_ns: u64, points: &[Point]) {
    fill_scan(s, sequence, stamp_ns, points, false);
}

/// Percentile `q` (0..1) of `v` (sorted in place).
pub fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Resident set size of this process, bytes.
pub fn rss_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    pages * 4096
}
