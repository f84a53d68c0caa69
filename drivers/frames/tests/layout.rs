//! The byte layout of the frame contract: pinned numbers, and the C header and the Python
//! module checked against the Rust definitions field by field.

use iceoryx2::prelude::ZeroCopySend;
use oneshot_frames::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

type FieldKey = (String, String);

fn rust_fields() -> BTreeMap<FieldKey, (usize, usize)> {
    layout_table()
        .into_iter()
        .map(|(t, f, off, size)| ((t.to_string(), f.to_string()), (off, size)))
        .collect()
}

/// A change to any of these numbers breaks every driver built against version 1: make a
/// `...V2` type instead.
#[test]
fn layout_v1_is_pinned() {
    let sizes: BTreeMap<_, _> = size_table()
        .into_iter()
        .map(|(t, s, a)| (t, (s, a)))
        .collect();
    assert_eq!(sizes["LidarPointV1"], (24, 4));
    assert_eq!(sizes["LidarScanV1"], (40 + 24 * LIDAR_MAX_POINTS, 8));
    assert_eq!(sizes["CameraImageV1"], (48 + CAMERA_MAX_BYTES, 8));
    assert_eq!(sizes["PoseV1"], (496, 8));
    assert_eq!(sizes["StatusV1"], (184, 8));
    assert_eq!(sizes["DriverStatusV1"], (488, 8));
    assert_eq!((LIDAR_MAX_POINTS, CAMERA_MAX_BYTES), (131_072, 6_912_000));
    let f = rust_fields();
    let at = |t: &str, n: &str| f[&(t.to_string(), n.to_string())].0;
    assert_eq!(at("LidarPointV1", "ring"), 16);
    assert_eq!(at("LidarPointV1", "time_offset_ns"), 20);
    assert_eq!(at("LidarScanV1", "point_count"), 24);
    assert_eq!(at("LidarScanV1", "layout"), 32);
    assert_eq!(at("LidarScanV1", "points"), 40);
    assert_eq!(at("CameraImageV1", "pixels"), 48);
    assert_eq!(at("PoseV1", "t_map_sensor"), 24);
    assert_eq!(at("PoseV1", "covariance"), 152);
    assert_eq!(at("PoseV1", "confidence"), 440);
    assert_eq!(at("PoseV1", "status"), 448);
    assert_eq!(at("PoseV1", "stage_us"), 464);
    assert_eq!(at("StatusV1", "state"), 40);
    assert_eq!(at("StatusV1", "map_segments"), 48);
    assert_eq!(at("StatusV1", "message"), 56);
    assert_eq!(at("DriverStatusV1", "sensor_id"), 56);
    assert_eq!(at("DriverStatusV1", "state"), 60);
    assert_eq!(at("DriverStatusV1", "driver"), 64);
    assert_eq!(at("DriverStatusV1", "kind_count"), 96);
    assert_eq!(at("DriverStatusV1", "kind_counts"), 104);
    assert_eq!(at("DriverStatusV1", "kind_names"), 168);
    assert_eq!(at("DriverStatusV1", "last_warning"), 360);
    // Fields are listed in declaration order without gaps the compiler could reorder.
    let mut by_type: BTreeMap<&str, Vec<(usize, usize)>> = BTreeMap::new();
    for (t, _, off, size) in layout_table() {
        by_type.entry(t).or_default().push((off, size));
    }
    for (t, fields) in by_type {
        for w in fields.windows(2) {
            assert!(
                w[0].0 + w[0].1 <= w[1].0,
                "{t}: fields overlap or are out of order"
            );
        }
    }
}

#[test]
fn type_names_are_versioned() {
    // SAFETY: type_name only returns the name; the layouts are checked by the other tests.
    let names = unsafe {
        [
            <LidarPointV1 as ZeroCopySend>::type_name(),
            <LidarScanV1 as ZeroCopySend>::type_name(),
            <CameraImageV1 as ZeroCopySend>::type_name(),
            <PoseV1 as ZeroCopySend>::type_name(),
            <StatusV1 as ZeroCopySend>::type_name(),
            <DriverStatusV1 as ZeroCopySend>::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "oneshot::LidarPointV1",
            "oneshot::LidarScanV1",
            "oneshot::CameraImageV1",
            "oneshot::PoseV1",
            "oneshot::StatusV1",
            "oneshot::DriverStatusV1"
        ]
    );
}

#[test]
fn c_header_matches_rust() {
    let Ok(cc) = which_cc() else {
        eprintln!("SKIP: no C compiler (cc) found; the C header was not checked");
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("include");
    let mut src = String::from(
        "#include <stdio.h>\n#include <stddef.h>\n#include \"oneshot_frames.h\"\nint main(void) {\n",
    );
    for (t, f, _, _) in layout_table() {
        src.push_str(&format!(
            "  printf(\"{t} {f} %zu %zu\\n\", offsetof(oneshot_{t}, {f}), sizeof(((oneshot_{t}*)0)->{f}));\n"
        ));
    }
    for (t, _, _) in size_table() {
        src.push_str(&format!(
            "  printf(\"{t} SIZE %zu %zu\\n\", sizeof(oneshot_{t}), _Alignof(oneshot_{t}));\n"
        ));
    }
    src.push_str("  return 0;\n}\n");
    let c = dir.path().join("layout.c");
    let exe = dir.path().join("layout");
    std::fs::write(&c, src).expect("write c");
    let out = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Werror", "-I"])
        .arg(&include)
        .arg(&c)
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("run cc");
    assert!(
        out.status.success(),
        "header does not compile: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(&exe).output().expect("run layout");
    let text = String::from_utf8(out.stdout).expect("utf8");
    let mut c_fields = BTreeMap::new();
    let mut c_sizes = BTreeMap::new();
    for line in text.lines() {
        let parts: Vec<&str> = line.split_whitespace().collect();
        let (a, b): (usize, usize) = (
            parts[2].parse().expect("num"),
            parts[3].parse().expect("num"),
        );
        if parts[1] == "SIZE" {
            c_sizes.insert(parts[0].to_string(), (a, b));
        } else {
            c_fields.insert((parts[0].to_string(), parts[1].to_string()), (a, b));
        }
    }
    assert_eq!(c_fields, rust_fields());
    for (t, s, a) in size_table() {
        assert_eq!(c_sizes[t], (s, a), "{t}");
    }
}

fn which_cc() -> Result<String, ()> {
    for cc in ["cc", "gcc", "clang"] {
        if Command::new(cc)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            return Ok(cc.to_string());
        }
    }
    Err(())
}

#[test]
fn python_module_matches_rust() {
    let module = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/oneshot_frames.py");
    let Ok(out) = Command::new("python3")
        .arg(&module)
        .arg("--layout")
        .output()
    else {
        eprintln!("SKIP: python3 not found; the Python module was not checked");
        return;
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let mut py_fields = BTreeMap::new();
    for f in v["fields"].as_array().expect("fields") {
        let key = (
            f[0].as_str().expect("t").to_string(),
            f[1].as_str().expect("f").to_string(),
        );
        py_fields.insert(
            key,
            (
                f[2].as_u64().expect("off") as usize,
                f[3].as_u64().expect("size") as usize,
            ),
        );
    }
    assert_eq!(py_fields, rust_fields());
    for (i, (t, s, a)) in size_table().into_iter().enumerate() {
        let row = &v["types"][i];
        assert_eq!(row[0].as_str(), Some(t));
        assert_eq!(
            (row[1].as_u64(), row[2].as_u64()),
            (Some(s as u64), Some(a as u64)),
            "{t}"
        );
        assert_eq!(
            v["type_names"][t].as_str(),
            Some(format!("oneshot::{t}").as_str())
        );
    }
}

#[test]
fn status_message_truncates_at_char_boundary() {
    let mut s = StatusV1 {
        stamp_ns: 0,
        scans_received: 0,
        scans_localized: 0,
        scans_rejected: 0,
        scans_dropped: 0,
        state: DaemonState::Ready as u32,
        last_error_code: 0,
        map_segments: 0,
        message: [0; STATUS_MESSAGE_BYTES],
    };
    s.set_message("map loaded");
    assert_eq!(s.message_str(), "map loaded");
    let long = "é".repeat(100); // 200 bytes
    s.set_message(&long);
    assert_eq!(s.message_str(), "é".repeat(63));
    assert_eq!(SensorModelCode::from_u32(3), Some(SensorModelCode::Hdl64));
    assert_eq!(
        SensorModelCode::from_u32(3).and_then(|c| c.table_name()),
        Some("hdl64")
    );
    assert_eq!(SensorModelCode::from_u32(77), None);
}

#[test]
fn driver_status_texts_and_kinds() {
    let mut s: DriverStatusV1 = transport::zeroed_frame();
    write_text(&mut s.driver, "velodyne");
    write_text(&mut s.kind_names[0], "bad_size");
    write_text(&mut s.kind_names[1], "unknown_product");
    s.kind_counts[..2].copy_from_slice(&[3, 9]);
    s.kind_count = 2;
    assert_eq!(s.driver_str(), "velodyne");
    assert_eq!((s.kind("bad_size"), s.kind("unknown_product")), (3, 9));
    assert_eq!(s.kind("corrupt_pcap"), 0);
    // Entries past kind_count are not read.
    s.kind_count = 1;
    assert_eq!(s.kind("unknown_product"), 0);
    // A long name is cut so that its NUL fits; a shorter one overwrites it whole.
    write_text(&mut s.kind_names[2], &"x".repeat(40));
    assert_eq!(
        read_text(&s.kind_names[2]).len(),
        DRIVER_KIND_NAME_BYTES - 1
    );
    write_text(&mut s.kind_names[2], "ab");
    assert_eq!(read_text(&s.kind_names[2]), "ab");
    assert_eq!(s.last_warning_str(), "");
    assert_eq!(service::driver_status("ouster"), "drivers/ouster/status");
}

#[test]
fn image_header_sets_every_header_field() {
    // SAFETY: CameraImageV1 is plain numeric data; all-ones bytes are a valid value.
    let mut m: Box<CameraImageV1> = unsafe {
        let mut b = Box::<CameraImageV1>::new_uninit();
        std::ptr::write_bytes(b.as_mut_ptr(), 0xFF, 1);
        b.assume_init()
    };
    m.set_header(&ImageHeader {
        sequence: 7,
        stamp_ns: 9,
        camera_id: 2,
        format: pixel_format::BGR8,
        width: 4,
        height: 3,
        stride_bytes: 16,
        calibration_id: 5,
    });
    assert_eq!((m.sequence, m.stamp_ns, m.camera_id), (7, 9, 2));
    assert_eq!((m.format, m.width, m.height), (pixel_format::BGR8, 4, 3));
    assert_eq!((m.stride_bytes, m.calibration_id), (16, 5));
    assert_eq!((m.data_bytes, m.reserved), (48, 0));
    // The pixels are left as they were.
    assert_eq!(m.pixels[0], 0xFF);
    m.set_header(&ImageHeader {
        stride_bytes: u32::MAX,
        height: 2,
        ..ImageHeader::default()
    });
    assert_eq!(m.data_bytes, u32::MAX);
}
