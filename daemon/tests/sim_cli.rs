//! End-to-end: `oneshot sim` through the built binary — determinism, layout, errors,
//! statistics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod common;
use common::oneshot;

fn sim(out: &Path, seed: u64, extra: &[&str]) -> std::process::Output {
    common::sim("urban-loop", seed, "0.003", out)
        .args(extra)
        .output()
        .expect("run oneshot")
}

/// Every file under `dir` with its bytes, by relative path.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(base: &Path, d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(d).expect("read_dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).expect("prefix").to_path_buf();
                out.insert(rel, std::fs::read(&p).expect("read"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn same_seed_same_bytes_and_kitti_layout() {
    let tmp = tempfile::tempdir().expect("tmp");
    // (Another seed giving another world is tested in the library: sim::tests.)
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for (dir, seed) in [(&a, 5), (&b, 5)] {
        let o = sim(dir, seed, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (ta, tb) = (tree(&a), tree(&b));
    assert!(ta.len() > 20, "{} files", ta.len());
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(tb[k] == *v, "{} differs between two runs", k.display());
    }

    // KITTI layout.
    for seq in ["00", "01"] {
        let s = a.join("sequences").join(seq);
        let poses = std::fs::read_to_string(s.join("poses.txt")).expect("poses");
        let times = std::fs::read_to_string(s.join("times.txt")).expect("times");
        let n = poses.lines().count();
        assert!(n >= 5);
        assert_eq!(times.lines().count(), n);
        for f in 0..n {
            let bin = std::fs::metadata(s.join(format!("velodyne/{f:06}.bin")))
                .expect("bin")
                .len();
            let lab = std::fs::metadata(s.join(format!("labels/{f:06}.label")))
                .expect("label")
                .len();
            assert_eq!(bin % 16, 0);
            assert_eq!(bin / 16, lab / 4);
            assert!(bin / 16 > 10_000);
        }
        for line in poses.lines() {
            assert_eq!(line.split_whitespace().count(), 12);
        }
        let calib = std::fs::read_to_string(s.join("calib.txt")).expect("calib");
        assert!(
            calib
                .lines()
                .any(|l| l.starts_with("Tr: 4.276802385584e-04"))
        );
    }
    // P(0) of the mapping drive is the identity.
    let p0: Vec<f64> = std::fs::read_to_string(a.join("sequences/00/poses.txt"))
        .expect("poses")
        .lines()
        .next()
        .expect("line")
        .split_whitespace()
        .map(|v| v.parse().expect("number"))
        .collect();
    let eye = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    for (v, e) in p0.iter().zip(eye) {
        assert!((v - e).abs() < 1e-6, "{p0:?}");
    }
    // The KITTI reader reads it back: poses in the LiDAR frame equal the simulator's,
    // and a scan equals the library's scan of that frame.
    let s =
        oneshot::sim::Sim::new(oneshot::sim::SimConfig::new("urban-loop", 5, 0.003)).expect("sim");
    let mut scratch = oneshot::sim::world::Scratch::default();
    for (d, seq) in ["00", "01"].iter().enumerate() {
        let rd = oneshot::dataset::kitti::Sequence::open(&a.join("sequences").join(seq))
            .expect("reader opens the simulator output");
        assert_eq!(rd.frames().len(), s.frames(d));
        for f in 0..s.frames(d) {
            let t = rd.t_world_lidar(f).expect("pose").to_homogeneous();
            let e = s.t_world_lidar(d, f);
            assert!((t - e).norm() < 1e-4, "seq {seq} frame {f}: {t} vs {e}");
        }
        let f = s.frames(d) / 2;
        let pts = rd.read_scan(f).expect("scan");
        let labels = rd.read_labels(f).expect("labels").expect("present");
        let sim_scan = s.scan(d, f, &mut scratch);
        assert_eq!(pts, sim_scan.points);
        assert_eq!(labels, sim_scan.labels);
    }
    assert!(a.join("README.md").exists());
    let json: serde_json::Value =
        serde_json::from_slice(&ta[Path::new("sim.json")]).expect("sim.json");
    assert_eq!(json["preset"], "urban-loop");
    assert_eq!(json["seed"], 5);
    // No temporary folders are left beside the output.
    let names: Vec<String> = std::fs::read_dir(tmp.path())
        .expect("ls")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");

    // Statistics of the output, as a table and as JSON.
    let js = tmp.path().join("stats.json");
    let o = oneshot()
        .args(["sim", "--stats"])
        .arg(&a)
        .arg("--json")
        .arg(&js)
        .output()
        .expect("stats");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("ground_fraction") && table.contains("objects_50"),
        "{table}"
    );
    let st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&js).expect("json")).expect("parse");
    assert_eq!(st.as_array().map(|a| a.len()), Some(2));
    let gf = st[0]["summary"]["ground_fraction"]["mean"]
        .as_f64()
        .expect("gf");
    assert!((0.2..0.7).contains(&gf), "{gf}");
}

#[test]
fn bad_input_exits_with_code_2() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("x");
    let o = oneshot()
        .args(["sim", "--preset", "atlantis", "--out"])
        .arg(&out)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown preset 'atlantis'"));
    let o = sim(&out, 1, &["--sensor", "hdl999"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("hdl999"));
    let o = sim(Path::new("/proc/oneshot-no/out"), 1, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    let bad = tmp.path().join("poses.txt");
    std::fs::write(&bad, "1 0 0 0 0 1 0 0 0 0 1\n").expect("write");
    let o = sim(&out, 1, &["--trajectory", bad.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("line 1"));
    let o = oneshot()
        .args(["sim", "--stats"])
        .arg(tmp.path().join("missing"))
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn stats_on_real_kitti_with_16_rings() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/kitti/sequences/00");
    if !seq.join("velodyne").is_dir() {
        eprintln!("skipping: {} not present", seq.display());
        return;
    }
    let full = oneshot()
        .args(["sim", "--stats"])
        .arg(&seq)
        .output()
        .expect("run");
    assert!(full.status.success());
    let o16 = oneshot()
        .args(["sim", "--stats"])
        .arg(&seq)
        .args(["--sensor", "hdl64-16"])
        .output()
        .expect("run");
    assert!(
        o16.status.success(),
        "{}",
        String::from_utf8_lossy(&o16.stderr)
    );
    let mean_points = |out: &[u8]| -> f64 {
        String::from_utf8_lossy(out)
            .lines()
            .find(|l| l.contains(" points "))
            .and_then(|l| l.split_whitespace().rev().nth(2).map(str::to_string))
            .and_then(|v| v.parse().ok())
            .expect("points row")
    };
    let (n64, n16) = (mean_points(&full.stdout), mean_points(&o16.stdout));
    // 16 of 64 rings: about a quarter of the points.
    assert!(n64 > 100_000.0, "{n64}");
    let r = n16 / n64;
    assert!((0.2..0.32).contains(&r), "{n16} / {n64} = {r}");
}
