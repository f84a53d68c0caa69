//! `oneshot dataset segments` writes each segment's height relative to the sensor
//! (`z_range`: z_min, z_max in the sensor frame) beside its aligned extent, and
//! `oneshot eval descriptors` runs a model whose `scales` input has width 5
//! (`models/edge.onnx`, edge-v4) on a tiny simulated world; `--truth hull` gives object
//! ids without labels.

mod common;
use common::{oneshot, ort_lib, repo, run_ok, sim};
use oneshot::describe::dataset::{FIELDS, SegmentTable};

#[test]
fn segment_file_has_the_z_range_of_each_segment_and_edge_v4_evaluates() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("w");
    run_ok(&mut sim("urban-loop", 1, "0.003", &world));
    let (s0, s1) = (world.join("sequences/00"), world.join("sequences/01"));
    let seg = tmp.path().join("t.seg");
    run_ok(
        oneshot()
            .args(["dataset", "segments", "--dataset"])
            .args([&s0, &s1])
            .arg("--out")
            .arg(&seg),
    );
    let t = SegmentTable::decode(&std::fs::read(&seg).expect("read")).expect("decode");
    let n = t.records.len();
    assert!(n > 20, "{n} segments");
    assert_eq!(t.z_range.len(), 2 * n);
    // The header lists the new field last.
    let b = std::fs::read(&seg).expect("read");
    let hl = u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize;
    let h: serde_json::Value = serde_json::from_slice(&b[12..12 + hl]).expect("header");
    assert_eq!(h["fields"], serde_json::json!(FIELDS));
    let mut below_sensor = 0;
    for i in 0..n {
        let (lo, hi) = (t.z_range[2 * i], t.z_range[2 * i + 1]);
        // The aligned z extent is the z range (yaw alignment keeps z).
        assert!(
            (hi - lo - t.scales[3 * i + 2]).abs() < 1e-4,
            "segment {i}: z {lo}..{hi}, extent {}",
            t.scales[3 * i + 2]
        );
        // The simulated sensor rides ~1.7 m above a flat road: nothing far below it.
        assert!(lo > -3.0 && lo <= hi, "segment {i}: z {lo}..{hi}");
        below_sensor += usize::from(lo < 0.0);
    }
    // Most objects stand on the road, below the sensor.
    assert!(
        below_sensor * 2 > n,
        "{below_sensor} of {n} start below the sensor"
    );

    let Some(lib) = ort_lib() else {
        eprintln!("skipping eval descriptors with edge-v4: ONNX Runtime not installed");
        return;
    };
    let out = tmp.path().join("eval");
    run_ok(
        oneshot()
            .env("ORT_DYLIB_PATH", &lib)
            .args(["eval", "descriptors", "--map"])
            .arg(&s0)
            .arg("--query")
            .arg(&s1)
            .arg("--model")
            .arg(repo().join("models/edge.onnx"))
            .arg("--out")
            .arg(&out),
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    assert_eq!(r["model_id"], "edge-v4");
    let top10 = r["top10_retrieval"].as_f64().expect("top10");
    assert!((0.0..=1.0).contains(&top10) && top10 > 0.0, "top10 {top10}");
}

/// `--truth hull` (no labels needed): the same drive given twice makes every segment of the
/// second copy overlap its twin completely, so the twins share their object ids; purity is
/// NaN and class 0 (unknown without labels).
#[test]
fn hull_truth_links_the_twins_of_a_drive_given_twice() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("w");
    run_ok(&mut sim("urban-loop", 1, "0.003", &world));
    let s0 = world.join("sequences/00");
    let seg = tmp.path().join("hull.seg");
    run_ok(
        oneshot()
            .args([
                "dataset",
                "segments",
                "--truth",
                "hull",
                "--every",
                "5",
                "--dataset",
            ])
            .args([&s0, &s0])
            .arg("--out")
            .arg(&seg),
    );
    let t = SegmentTable::decode(&std::fs::read(&seg).expect("read")).expect("decode");
    let n = t.records.len();
    assert!(n > 20 && n.is_multiple_of(2), "{n} segments");
    let (a, b) = t.records.split_at(n / 2);
    for (x, y) in a.iter().zip(b) {
        assert_eq!((x.source, y.source), (0, 1));
        assert_eq!((x.frame, x.points), (y.frame, y.points));
        assert_eq!(
            x.object, y.object,
            "frame {} segment of {} points",
            x.frame, x.points
        );
        assert!(x.purity.is_nan() && x.class == 0);
    }
    // Objects seen in several scans of the drive (every 5th frame) exist.
    assert!(
        t.objects() < n / 2,
        "{} objects, {} segments a copy",
        t.objects(),
        n / 2
    );
}
