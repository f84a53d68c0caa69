//! The KITTI reader on the real extracts in ../shared/data and on corrupted copies.

use oneshot::dataset::kitti::{self, DatasetError, Sequence, label_class, label_instance};
use oneshot::dataset::shared_data_dir;
use std::fs;
use std::path::{Path, PathBuf};

fn kitti_seq(n: &str) -> Option<PathBuf> {
    let Some(d) = shared_data_dir() else {
        eprintln!("SKIP: ../shared/data is absent; real-data reader tests skipped");
        return None;
    };
    Some(d.join("kitti/sequences").join(n))
}

#[test]
fn reads_all_real_kitti_sequences() {
    for (name, poses, frames, image_size) in
        [("00", 4541, 10, (1241, 376)), ("05", 2761, 12, (1226, 370))]
    {
        let Some(dir) = kitti_seq(name) else { return };
        let seq = Sequence::open(&dir).expect("open");
        assert_eq!(seq.pose_count(), poses, "{name} poses");
        assert_eq!(seq.frames().len(), frames, "{name} frames");
        assert!(seq.time_s(1).is_some());
        // The world frame is the LiDAR frame at frame 0.
        let p0 = seq.t_world_lidar(0).expect("pose 0");
        assert!(
            p0.translation.vector.norm() < 1e-3,
            "{name}: pose 0 at the origin"
        );
        assert!(p0.rotation.angle() < 1e-3);
        for &f in seq.frames() {
            let fr = seq.read_frame(f).expect("frame");
            assert!(
                (100_000..140_000).contains(&fr.points.len()),
                "{name}/{f}: {}",
                fr.points.len()
            );
            match fr.labels {
                Some(labels) => assert_eq!(labels.len(), fr.points.len()),
                None => assert!(f > 9, "frames 0..9 have labels"),
            }
            let img = seq.read_image(f).expect("image");
            if let Some(img) = img {
                assert_eq!((img.width(), img.height()), image_size);
            } else {
                assert!(f > 9, "frames 0..9 have images");
            }
        }
        let fr = seq.read_frame(0).expect("frame 0");
        let labels = fr.labels.expect("labels");
        // Most returns of a street scene are road, sidewalk, building, vegetation, car.
        let road = labels.iter().filter(|&&l| label_class(l) == 40).count();
        assert!(road > 5_000, "{name}: {road} road points");
        assert!(
            labels.iter().any(|&l| label_instance(l) != 0),
            "{name}: instances present"
        );
    }
}

#[test]
fn real_motion_and_revisit_match_the_data_readme() {
    let Some(dir) = kitti_seq("00") else { return };
    let seq = Sequence::open(&dir).expect("open 00");
    let step = (seq.t_world_lidar(1).expect("p1").translation.vector
        - seq.t_world_lidar(0).expect("p0").translation.vector)
        .norm();
    assert!(
        (step - 0.7).abs() < 0.15,
        "00 moves about 0.7 m per frame, got {step}"
    );
    // The LiDAR drives forward along its own +x axis.
    let rel = seq.t_world_lidar(0).expect("p0").inverse() * seq.t_world_lidar(9).expect("p9");
    assert!(
        rel.translation.vector.x > 5.0 && rel.translation.vector.y.abs() < 1.0,
        "{rel:?}"
    );

    let Some(dir) = kitti_seq("05") else { return };
    let seq = Sequence::open(&dir).expect("open 05");
    let a = seq.t_world_lidar(540).expect("540");
    let b = seq.t_world_lidar(1319).expect("1319");
    let rel = a.inverse() * b;
    let dist = rel.translation.vector.norm();
    let heading_deg = rel.rotation.angle().to_degrees();
    // The data README's 8.86 m is between camera-0 centres; the LiDAR origins, 0.33 m
    // behind the camera on a 27.7 degree turn, are 8.81 m apart.
    assert!(
        (dist - 8.805).abs() < 0.01,
        "revisit LiDAR origins 8.81 m apart, got {dist}"
    );
    assert!(
        (heading_deg - 27.7).abs() < 0.5,
        "revisit 27.7 deg apart, got {heading_deg}"
    );
}

/// Copies a real sequence's small files and a few scans into a temporary folder.
fn corrupt_copy(src: &Path, tmp: &Path) -> PathBuf {
    let dst = tmp.join("seq");
    fs::create_dir_all(dst.join("velodyne")).expect("mkdir");
    fs::create_dir_all(dst.join("labels")).expect("mkdir");
    for f in ["calib.txt", "poses.txt", "times.txt"] {
        fs::copy(src.join(f), dst.join(f)).expect("copy");
    }
    for f in 0..2 {
        let n = format!("{f:06}");
        fs::copy(
            src.join(format!("velodyne/{n}.bin")),
            dst.join(format!("velodyne/{n}.bin")),
        )
        .expect("bin");
        fs::copy(
            src.join(format!("labels/{n}.label")),
            dst.join(format!("labels/{n}.label")),
        )
        .expect("label");
    }
    dst
}

fn synthetic_seq(tmp: &Path) -> PathBuf {
    // A self-made sequence, so the corruption tests run without ../shared/data too.
    let dst = tmp.join("synthetic");
    fs::create_dir_all(dst.join("velodyne")).expect("mkdir");
    fs::create_dir_all(dst.join("labels")).expect("mkdir");
    let id = "1 0 0 0 0 1 0 0 0 0 1 0";
    let calib = format!("P0: {id}\nP1: {id}\nP2: {id}\nP3: {id}\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n");
    fs::write(dst.join("calib.txt"), calib).expect("calib");
    fs::write(
        dst.join("poses.txt"),
        format!("{id}\n1 0 0 0 0 1 0 0 0 0 1 2.5\n"),
    )
    .expect("poses");
    fs::write(dst.join("times.txt"), "0.0\n0.1\n").expect("times");
    for f in 0..2 {
        let pts: Vec<oneshot::cloud::Point> = (0..100)
            .map(|i| oneshot::cloud::Point {
                x: i as f32,
                y: 1.0,
                z: -1.0,
                intensity: 0.5,
            })
            .collect();
        fs::write(
            dst.join(format!("velodyne/{f:06}.bin")),
            kitti::encode_bin(&pts),
        )
        .expect("bin");
        let labels: Vec<u8> = (0..100u32)
            .flat_map(|i| (((i % 3) << 16) | 40).to_le_bytes())
            .collect();
        fs::write(dst.join(format!("labels/{f:06}.label")), labels).expect("label");
    }
    dst
}

fn sources(tmp: &Path) -> Vec<PathBuf> {
    let mut v = vec![synthetic_seq(tmp)];
    if let Some(real) = kitti_seq("00") {
        v.push(corrupt_copy(&real, tmp));
    }
    v
}

#[test]
fn synthetic_sequence_round_trips_and_converts_poses() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = synthetic_seq(tmp.path());
    let seq = Sequence::open(&dir).expect("open");
    assert_eq!(seq.frames(), &[0, 1]);
    let fr = seq.read_frame(1).expect("frame");
    assert_eq!(fr.points.len(), 100);
    assert_eq!(fr.points[7].x, 7.0);
    assert_eq!(fr.labels.as_ref().map(|l| label_instance(l[5])), Some(2));
    // Camera z (forward) 2.5 m is LiDAR x 2.5 m with this Tr.
    let p1 = seq.t_world_lidar(1).expect("pose");
    assert!(
        (p1.translation.vector - nalgebra::Vector3::new(2.5, 0.0, 0.0)).norm() < 1e-12,
        "{p1:?}"
    );
}

#[test]
fn truncated_scan_names_file_and_offset() {
    let tmp = tempfile::tempdir().expect("tmp");
    for dir in sources(tmp.path()) {
        let bin = dir.join("velodyne/000001.bin");
        let len = fs::metadata(&bin).expect("meta").len() as usize;
        let bytes = fs::read(&bin).expect("read");
        fs::write(&bin, &bytes[..len - 7]).expect("truncate");
        let seq = Sequence::open(&dir).expect("open still works");
        let err = seq.read_scan(1).expect_err("truncated");
        match &err {
            DatasetError::Truncated {
                path, offset_bytes, ..
            } => {
                assert_eq!(path, &bin);
                assert_eq!(*offset_bytes, len - 16);
            }
            other => panic!("wrong error {other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("000001.bin") && msg.contains(&format!("{}", len - 16)),
            "{msg}"
        );
        assert!(seq.read_scan(0).is_ok(), "other frames still readable");
    }
}

#[test]
fn nan_point_names_file_and_offset() {
    let tmp = tempfile::tempdir().expect("tmp");
    for dir in sources(tmp.path()) {
        let bin = dir.join("velodyne/000000.bin");
        let mut bytes = fs::read(&bin).expect("read");
        let idx = 42;
        bytes[idx * 16 + 4..idx * 16 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        fs::write(&bin, &bytes).expect("write");
        let err = kitti::read_bin(&bin).expect_err("nan");
        assert!(
            matches!(
                err,
                DatasetError::NonFinite {
                    index: 42,
                    offset_bytes: 672,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("000000.bin"));
    }
}

#[test]
fn malformed_pose_row_names_the_line() {
    let tmp = tempfile::tempdir().expect("tmp");
    for dir in sources(tmp.path()) {
        let poses = dir.join("poses.txt");
        let text = fs::read_to_string(&poses).expect("read");
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines[1] = "1 0 0 0 0 1 0 0 0 0 1".into(); // 11 numbers
        fs::write(&poses, lines.join("\n")).expect("write");
        let err = Sequence::open(&dir).expect_err("bad row");
        assert!(
            matches!(err, DatasetError::Parse { line: 2, .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("poses.txt' line 2"), "{err}");

        lines[1] = "1 0 0 0 0 1 0 0 0 0 x 0".into();
        fs::write(&poses, lines.join("\n")).expect("write");
        let err = Sequence::open(&dir).expect_err("not a number");
        assert!(err.to_string().contains("'x' is not a number"), "{err}");

        lines[1] = "2 0 0 0 0 1 0 0 0 0 1 0".into(); // not a rotation
        fs::write(&poses, lines.join("\n")).expect("write");
        let err = Sequence::open(&dir).expect_err("not rigid");
        assert!(
            err.to_string().contains("line 2") && err.to_string().contains("orthonormal"),
            "{err}"
        );
    }
}

#[test]
fn missing_tr_and_missing_calib_are_errors() {
    let tmp = tempfile::tempdir().expect("tmp");
    for dir in sources(tmp.path()) {
        let calib = dir.join("calib.txt");
        let text = fs::read_to_string(&calib).expect("read");
        let without: String = text
            .lines()
            .filter(|l| !l.starts_with("Tr:"))
            .map(|l| format!("{l}\n"))
            .collect();
        fs::write(&calib, without).expect("write");
        let err = Sequence::open(&dir).expect_err("no Tr");
        assert!(
            matches!(err, DatasetError::MissingCalib { key: "Tr", .. }),
            "{err:?}"
        );
        assert!(
            err.to_string().contains("calib.txt' has no 'Tr:' line"),
            "{err}"
        );
        fs::remove_file(&calib).expect("rm");
        let err = Sequence::open(&dir).expect_err("no calib");
        assert!(
            matches!(err, DatasetError::MissingCalibFile { .. }),
            "{err:?}"
        );
    }
}

#[test]
fn label_count_mismatch_and_truncated_labels() {
    let tmp = tempfile::tempdir().expect("tmp");
    for dir in sources(tmp.path()) {
        let label = dir.join("labels/000000.label");
        let bytes = fs::read(&label).expect("read");
        fs::write(&label, &bytes[..bytes.len() - 8]).expect("short");
        let seq = Sequence::open(&dir).expect("open");
        let err = seq.read_frame(0).expect_err("count");
        assert!(matches!(err, DatasetError::LabelCount { .. }), "{err:?}");
        fs::write(&label, &bytes[..bytes.len() - 3]).expect("truncated");
        let err = seq.read_frame(0).expect_err("truncated");
        assert!(
            matches!(
                err,
                DatasetError::Truncated {
                    record_bytes: 4,
                    ..
                }
            ),
            "{err:?}"
        );
    }
}

#[test]
fn not_a_sequence_and_missing_frame() {
    let tmp = tempfile::tempdir().expect("tmp");
    let err = Sequence::open(tmp.path()).expect_err("empty folder");
    assert!(matches!(err, DatasetError::NotASequence { .. }));
    let dir = synthetic_seq(tmp.path());
    let seq = Sequence::open(&dir).expect("open");
    assert!(matches!(
        seq.read_scan(7),
        Err(DatasetError::NoSuchFrame { frame: 7, .. })
    ));
    assert!(seq.read_labels(7).expect("no labels is fine").is_none());
}
