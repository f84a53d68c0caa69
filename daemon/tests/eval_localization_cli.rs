//! `oneshot eval localization` end to end on a tiny KITTI-layout sequence.

use std::fs;
use std::path::Path;
use std::process::Command;

const IDENTITY_3X4: &str = "1 0 0 0 0 1 0 0 0 0 1 0";

/// A 10-frame sequence driving 1 m per frame along x (identity `Tr`, so the LiDAR poses
/// equal the camera poses).
fn write_sequence(dir: &Path) {
    fs::create_dir_all(dir.join("velodyne")).expect("velodyne");
    let mut calib = String::new();
    for k in 0..4 {
        calib.push_str(&format!("P{k}: {IDENTITY_3X4}\n"));
    }
    calib.push_str(&format!("Tr: {IDENTITY_3X4}\n"));
    fs::write(dir.join("calib.txt"), calib).expect("calib");
    let poses: String = (0..10)
        .map(|i| format!("1 0 0 {i} 0 1 0 0 0 0 1 0\n"))
        .collect();
    fs::write(dir.join("poses.txt"), poses).expect("poses");
    let times: String = (0..10)
        .map(|i| format!("{:.1}\n", i as f64 * 0.1))
        .collect();
    fs::write(dir.join("times.txt"), times).expect("times");
    for i in 0..10 {
        fs::write(dir.join(format!("velodyne/{i:06}.bin")), []).expect("bin");
    }
}

fn pose_json(x: f64) -> String {
    format!("[1,0,0,{x}, 0,1,0,0, 0,0,1,0, 0,0,0,1]")
}

/// Frames 0–3 not localized, 4 wrong (confidence 0.2), 5–9 correct (0.9; frame 9 exactly
/// 2.0 m off, which still counts as correct), each with stage timings.
fn write_results(path: &Path) {
    let mut text = String::new();
    for f in 0..10u32 {
        let (status, pose, conf) = match f {
            0..=3 => ("not_localized", "null".to_string(), 0.0),
            4 => ("localized", pose_json(40.0), 0.2),
            9 => ("localized", pose_json(11.0), 0.9),
            _ => ("localized", pose_json(f64::from(f)), 0.9),
        };
        text.push_str(&format!(
            "{{\"frame\":{f},\"stamp_s\":{},\"status\":\"{status}\",\"T_map_sensor\":{pose},\"confidence\":{conf},\"stage_ms\":{{\"segment\":{},\"match\":1}}}}\n",
            f64::from(f) * 0.1,
            f + 1
        ));
    }
    fs::write(path, text).expect("results");
}

fn oneshot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oneshot"))
}

#[test]
fn report_values_and_plots() {
    let tmp = tempfile::tempdir().expect("tmp");
    let seq = tmp.path().join("seq");
    write_sequence(&seq);
    let results = tmp.path().join("r.jsonl");
    write_results(&results);
    let out = tmp.path().join("report");
    let run = oneshot()
        .args(["eval", "localization", "--gt"])
        .arg(&seq)
        .arg("--results")
        .arg(&results)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run oneshot");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("recall@full-precision 0.500"), "{stdout}");
    assert!(stdout.contains("pr_curve.png"), "{stdout}");

    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    let f = |k: &str| report[k].as_f64().unwrap_or(f64::NAN);
    assert_eq!(f("recall_at_full_precision"), 0.5);
    assert_eq!(f("recall_at_full_precision_threshold"), 0.9);
    assert!((f("precision") - 5.0 / 6.0).abs() < 1e-12);
    assert_eq!(f("recall"), 0.5);
    assert_eq!(f("wakeup_first_scan_fraction"), 0.5);
    assert_eq!(report["pr_curve"].as_array().map(Vec::len), Some(2));
    assert_eq!(report["counts"]["queries"], 10);
    assert_eq!(report["counts"]["wrong"], 1);
    assert_eq!(report["wakeup"]["wrong_before_correct"], 5);
    // Translation errors of the 5 correct: 0, 0, 0, 0, 2 → mean 0.4.
    let t = &report["translation_error_m"];
    assert!(
        (t["mean"].as_f64().unwrap_or(f64::NAN) - 0.4).abs() < 1e-12,
        "{t}"
    );
    assert_eq!(t["median"], 0.0);
    assert_eq!(t["count"], 5);
    assert!(report["rotation_error_deg"]["mean"].is_number());
    // Latency: segment 1..=10 ms → p50 5.5; total = segment + 1.
    assert_eq!(report["latency_ms"]["segment"]["p50"], 5.5);
    assert_eq!(report["latency_ms"]["total"]["max"], 11.0);
    assert_eq!(report["config"]["max_translation_m"], 2.0);
    let wake = report["wakeup_curve"].as_array().expect("curve");
    assert_eq!(wake[0]["probability"], 0.5);

    for png in [
        "pr_curve.png",
        "wakeup_curve.png",
        "translation_error_hist.png",
    ] {
        let bytes = fs::read(out.join(png)).expect(png);
        assert!(bytes.starts_with(b"\x89PNG"), "{png}");
        assert!(bytes.len() > 2000, "{png}: {} bytes", bytes.len());
    }

    // A stricter translation threshold from the command line makes frame 9 wrong.
    let strict = oneshot()
        .args(["eval", "localization", "--max-translation-m", "1.5", "--gt"])
        .arg(&seq)
        .arg("--results")
        .arg(&results)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run oneshot");
    assert!(strict.status.success());
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    assert_eq!(report["counts"]["correct"], 4);
    assert_eq!(report["config"]["max_translation_m"], 1.5);
}

#[test]
fn bad_input_exits_2_naming_the_problem() {
    let tmp = tempfile::tempdir().expect("tmp");
    let seq = tmp.path().join("seq");
    write_sequence(&seq);
    let run = |results: &str| {
        let r = tmp.path().join("r.jsonl");
        fs::write(&r, results).expect("write");
        let o = oneshot()
            .args(["eval", "localization", "--gt"])
            .arg(&seq)
            .arg("--results")
            .arg(&r)
            .arg("--out")
            .arg(tmp.path().join("out"))
            .output()
            .expect("run oneshot");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let good = r#"{"frame":0,"stamp_s":0,"status":"not_localized","confidence":0}"#;
    let (code, err) = run(&format!("{good}\n{{\"frame\":1,\n"));
    assert_eq!(code, Some(2));
    assert!(err.contains("r.jsonl:2:"), "{err}");
    let (code, err) = run(r#"{"frame":12,"stamp_s":0,"status":"not_localized","confidence":0}"#);
    assert_eq!(code, Some(2));
    assert!(err.contains("frame 12"), "{err}");
    let (code, err) = run(
        r#"{"frame":1,"stamp_s":0,"status":"localized","confidence":1,"T_map_sensor":[1,0,0,0,0,1,0,0,0,0,3,0,0,0,0,1]}"#,
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains("r.jsonl:1:") && err.contains("not rigid"),
        "{err}"
    );
    assert!(!tmp.path().join("out/report.json").exists());
}

/// On the real KITTI sequence 00 (skipped where ../shared/data is absent): frames 0–8
/// not localized and frame 9 localized at its ground-truth pose. The wake-up distance
/// from frame 0 is the distance driven over 9 frames, about 0.7 m each (data README).
#[test]
fn real_kitti_sequence_wakeup_distance() {
    use oneshot::eval::results::{LocalizationResult, Status, write_results};
    let Some(data) = oneshot::dataset::shared_data_dir() else {
        eprintln!("skipped: ../shared/data not found");
        return;
    };
    let seq_dir = data.join("kitti/sequences/00");
    let seq = oneshot::dataset::Sequence::open(&seq_dir).expect("open sequence 00");
    let tmp = tempfile::tempdir().expect("tmp");
    let results: Vec<LocalizationResult> = (0..10u64)
        .map(|f| LocalizationResult {
            frame: f,
            stamp_s: seq.time_s(f as usize).unwrap_or(0.0),
            status: if f == 9 {
                Status::Localized
            } else {
                Status::NotLocalized
            },
            t_map_sensor: (f == 9).then(|| seq.t_world_lidar(9).expect("pose 9")),
            confidence: if f == 9 { 0.99 } else { 0.0 },
            stage_ms: None,
            covariance: None,
            fused_segments: None,
            verification: None,
        })
        .collect();
    let r = tmp.path().join("r.jsonl");
    write_results(&r, &results).expect("write results");
    let out = tmp.path().join("report");
    let run = oneshot()
        .args(["eval", "localization", "--gt"])
        .arg(&seq_dir)
        .arg("--results")
        .arg(&r)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run oneshot");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    assert_eq!(report["recall_at_full_precision"], 0.1);
    assert_eq!(report["wakeup_first_scan_fraction"], 0.1);
    let driven = report["wakeup"]["max_finite_m"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!(
        (driven - 9.0 * 0.7).abs() < 0.1 * 9.0 * 0.7,
        "driven {driven} m"
    );
    // Independently: the camera's path length straight from poses.txt (the LiDAR sits
    // rigidly beside the camera on a nearly straight path, so they drive about as far).
    let text = fs::read_to_string(seq_dir.join("poses.txt")).expect("poses");
    let cam: Vec<[f64; 3]> = text
        .lines()
        .take(10)
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|t| t.parse().expect("number"))
                .collect();
            [v[3], v[7], v[11]]
        })
        .collect();
    let cam_arc: f64 = cam
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|k| (w[1][k] - w[0][k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum();
    eprintln!("LiDAR path {driven:.4} m, camera path {cam_arc:.4} m");
    assert!(
        (driven - cam_arc).abs() < 0.02 * cam_arc,
        "{driven} vs {cam_arc}"
    );
    // The pose round-trips through the file exactly enough to have no error.
    let t = report["translation_error_m"]["max"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!(t < 1e-9, "{t}");
}
