//! `oneshot eval segmentation` end to end on a small synthetic KITTI-layout sequence:
//! a VLP-16 scan of a ground plane and two boxes labelled as two car instances.

use oneshot::dataset::kitti::encode_bin;
use oneshot::segment::synth::{Aabb, scan};
use oneshot::sensor::SensorModel;
use std::process::Command;

fn label_of(p: &oneshot::cloud::Point, boxes: &[Aabb]) -> u32 {
    for (i, b) in boxes.iter().enumerate() {
        let inside = (0..3).all(|a| {
            let v = [p.x, p.y, p.z][a];
            v >= b.min[a] - 1e-3 && v <= b.max[a] + 1e-3
        });
        if inside && p.z > -1.72 {
            return 10 | ((i as u32 + 1) << 16); // car, instance i+1
        }
    }
    40 // road
}

#[test]
fn eval_segmentation_scores_a_synthetic_sequence() {
    let dir = tempfile::tempdir().expect("tempdir");
    let seq = dir.path().join("seq");
    std::fs::create_dir_all(seq.join("velodyne")).expect("mkdir");
    std::fs::create_dir_all(seq.join("labels")).expect("mkdir");
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    for frame in 0..3 {
        let dx = frame as f32;
        let boxes = [
            Aabb {
                min: [8.0 + dx, -1.0, -1.73],
                max: [12.0 + dx, 1.0, 0.5],
            },
            Aabb {
                min: [-1.0, 6.0, -1.73],
                max: [1.0, 8.0, 0.5],
            },
        ];
        let (pts, _) = scan(&sensor, Some(-1.73), &boxes);
        std::fs::write(
            seq.join(format!("velodyne/{frame:06}.bin")),
            encode_bin(&pts),
        )
        .expect("bin");
        // Frame 2 has no labels: skipped.
        if frame < 2 {
            let labels: Vec<u8> = pts
                .iter()
                .flat_map(|p| label_of(p, &boxes).to_le_bytes())
                .collect();
            std::fs::write(seq.join(format!("labels/{frame:06}.label")), labels).expect("label");
        }
    }
    let out = dir.path().join("report");
    let status = Command::new(env!("CARGO_BIN_EXE_oneshot"))
        .args(["eval", "segmentation", "--sensor", "vlp16", "--dataset"])
        .arg(&seq)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let text = std::fs::read_to_string(out.join("report.json")).expect("report");
    let r: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(r["frames_evaluated"], 2);
    assert_eq!(r["frames_skipped_no_labels"], 1);
    assert_eq!(r["objects"], 4, "{text}");
    let f = |v: &serde_json::Value| v.as_f64().expect("number");
    assert!(f(&r["purity_mean"]) > 0.99, "{text}");
    assert!(f(&r["completeness_mean"]) > 0.95, "{text}");
    assert!((f(&r["segments_per_scan"]) - 2.0).abs() < 1e-9, "{text}");
    // Per class: the four cars (class 10) and their shares, which add up to 1.
    let car = &r["per_class"]["10"];
    assert_eq!(car["objects"], 4, "{text}");
    let shares = f(&car["completeness_mean"])
        + f(&car["ground_share_mean"])
        + f(&car["none_share_mean"])
        + f(&car["other_segments_share_mean"]);
    assert!((shares - 1.0).abs() < 1e-9, "{text}");
    assert!(r["baseline"]["per_class"]["10"]["objects"].is_number());
    for k in ["purity_mean", "completeness_mean", "segments_per_scan"] {
        assert!(r["baseline"][k].is_number(), "baseline {k}");
    }
    // A missing dataset is an error (exit code 2), not a panic.
    let bad = Command::new(env!("CARGO_BIN_EXE_oneshot"))
        .args(["eval", "segmentation", "--dataset", "/nonexistent", "--out"])
        .arg(&out)
        .output()
        .expect("run");
    assert_eq!(bad.status.code(), Some(2));
}

/// Issue #3's real-data target with the above-ground preset: on SemanticKITTI 00 and 05
/// (frames 0–9, 16 of 64 beams) both measures above the Euclidean baseline's (the
/// measured margins are thin on 05's purity: 0.9344 against 0.9331, see the README).
#[test]
fn above_ground_preset_beats_the_baseline_on_real_kitti_at_16_beams() {
    let Some(data) = oneshot::dataset::shared_data_dir() else {
        eprintln!("skipped: ../shared/data absent");
        return;
    };
    let preset = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/segmentation/merge-above-ground.json"
    );
    for seq in ["00", "05"] {
        let dataset = data.join("kitti/sequences").join(seq);
        if !dataset.join("labels").is_dir() {
            eprintln!("skipped: {} has no labels", dataset.display());
            return;
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let status = Command::new(env!("CARGO_BIN_EXE_oneshot"))
            .args([
                "eval",
                "segmentation",
                "--sensor",
                "hdl64-16",
                "--frames",
                "0..9",
            ])
            .args(["--config", preset, "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(dir.path())
            .status()
            .expect("run oneshot");
        assert!(status.success(), "eval on {seq}");
        let text = std::fs::read_to_string(dir.path().join("report.json")).expect("report");
        let r: serde_json::Value = serde_json::from_str(&text).expect("json");
        let f = |v: &serde_json::Value| v.as_f64().expect("number");
        for key in ["purity_mean", "completeness_mean"] {
            let (ours, base) = (f(&r[key]), f(&r["baseline"][key]));
            assert!(
                ours > base,
                "{seq} {key}: {ours} against the baseline's {base}"
            );
        }
        assert_eq!(r["frames_evaluated"], 10, "{seq}");
    }
}
