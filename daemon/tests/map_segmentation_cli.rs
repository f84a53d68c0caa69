//! `oneshot map build --segmentation FILE`: the map records the segmentation, and
//! `oneshot localize` segments its scans with the map's (checked against the library's
//! segmenter, scan by scan); a bad file is refused naming it.

use oneshot::dataset::Sequence;
use oneshot::eval::results::read_results;
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use std::path::Path;

mod common;
use common::{oneshot, repo, run_ok, sim};

/// Per query scan, the segments `oneshot localize` saw against `map`.
fn localized_segments(map: &Path, query: &Path, out: &Path) -> Vec<(u64, u64)> {
    run_ok(
        oneshot()
            .args(["localize", "--sensor", "vlp16", "--model", "eigen", "--map"])
            .arg(map)
            .arg("--dataset")
            .arg(query)
            .arg("--out")
            .arg(out),
    );
    read_results(out)
        .expect("results")
        .iter()
        .filter_map(|r| r.verification.as_ref().map(|v| (r.frame, v.segments)))
        .collect()
}

/// Per scan of `seq`, the segments of the library's segmenter with `cfg`.
fn library_segments(seq: &Sequence, cfg: &SegmentationConfig) -> Vec<(u64, u64)> {
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut seg = Segmenter::new(&sensor, cfg.clone()).expect("segmenter");
    seq.frames()
        .iter()
        .map(|&f| {
            let pts = seq.read_scan(f).expect("scan");
            (
                f as u64,
                seg.segment(&pts, None).expect("segment").len() as u64,
            )
        })
        .collect()
}

#[test]
fn the_map_records_its_segmentation_and_localize_uses_it() {
    let dir = tempfile::tempdir().expect("tmp");
    let world = dir.path().join("world");
    run_ok(&mut sim("urban-loop", 3, "0.02", &world));
    let (mapping, query) = (world.join("sequences/00"), world.join("sequences/01"));
    let preset_file = repo().join("daemon/assets/segmentation/merge-above-ground.json");
    let preset = SegmentationConfig::above_ground();
    let seq = Sequence::open(&query).expect("query drive");
    let mut seen = Vec::new();
    for (name, file, cfg) in [
        ("defaults", None, SegmentationConfig::default()),
        ("preset", Some(&preset_file), preset.clone()),
    ] {
        let map = dir.path().join(format!("{name}.map"));
        let mut build = oneshot();
        build
            .args(["map", "build", "--sensor", "vlp16", "--model", "eigen"])
            .arg("--dataset")
            .arg(&mapping)
            .arg("--out")
            .arg(&map);
        if let Some(f) = file {
            build.arg("--segmentation").arg(f);
        }
        let out = build.output().expect("map build");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        let says = file.map_or("segmentation defaults".to_string(), |f| {
            format!("segmentation '{}'", f.display())
        });
        assert!(stdout.contains(&says), "{stdout}");
        let loaded = oneshot::map::load(&map).expect("map");
        assert_eq!(loaded.meta.segmentation.as_ref(), Some(&cfg), "{name}");
        let got = localized_segments(&map, &query, &dir.path().join(format!("{name}.jsonl")));
        let want = library_segments(&seq, &cfg);
        assert!(got.len() > 40, "{name}: {} scans verified", got.len());
        for (frame, n) in &got {
            let w = want.iter().find(|(f, _)| f == frame).map(|(_, n)| *n);
            assert_eq!(Some(*n), w, "{name}: frame {frame}");
        }
        seen.push(got);
    }
    // The two segmentations differ on these scans, so the check above tells them apart.
    let differ = seen[0]
        .iter()
        .zip(&seen[1])
        .filter(|(a, b)| a.1 != b.1)
        .count();
    assert!(
        differ * 2 > seen[0].len(),
        "{differ} of {} scans",
        seen[0].len()
    );
}

#[test]
fn a_bad_segmentation_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tmp");
    let world = dir.path().join("world");
    run_ok(&mut sim("urban-loop", 3, "0.003", &world));
    // `None`: no file at all.
    for (text, says) in [
        (
            Some("{\"theta_deg\": 10, \"no_such_key\": 1}"),
            "no_such_key",
        ),
        (Some("{\"theta_deg\": 95}"), "theta_deg"),
        (Some("not json"), "expected"),
        (None, "cannot read"),
    ] {
        let file = dir.path().join(if text.is_some() {
            "seg.json"
        } else {
            "missing.json"
        });
        if let Some(t) = text {
            std::fs::write(&file, t).expect("write");
        }
        let out = oneshot()
            .args(["map", "build", "--sensor", "vlp16", "--model", "eigen"])
            .arg("--dataset")
            .arg(world.join("sequences/00"))
            .arg("--segmentation")
            .arg(&file)
            .arg("--out")
            .arg(dir.path().join("m.map"))
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{text:?}: {stderr}");
        assert!(stderr.contains(says), "{text:?}: {stderr}");
        assert!(
            stderr.contains(&file.display().to_string()),
            "{text:?}: {stderr}"
        );
        assert!(
            !dir.path().join("m.map").exists(),
            "{text:?}: no map written"
        );
    }
}
