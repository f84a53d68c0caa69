//! Drivers publishing through iceoryx2: a subscriber (standing in for `oneshotd`)
//! receives the scans with the expected header and point counts, a subscriber that goes
//! away and comes back (a daemon restart) receives again, SIGTERM stops the driver
//! cleanly.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use oneshot_frames::transport::{self, FrameSubscriber, ServiceOptions};
use oneshot_frames::{CameraImageV1, DriverState, DriverStatusV1, LidarScanV1, layout, service};

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sigterm(child: &Child) {
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
}

/// Receives scans until `n` arrived; returns (sequence, point_count, rings, columns,
/// sensor_model, layout) of each.
fn receive_scans(node_name: &str, prefix: &str, n: usize) -> Vec<(u64, u32, u16, u16, u32, u32)> {
    let (node, _) = transport::create_node(node_name).expect("node");
    let sub = FrameSubscriber::<LidarScanV1>::new(
        &node,
        prefix,
        service::LIDAR_POINTS,
        &ServiceOptions::default(),
    )
    .expect("subscriber");
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        sub.wait(Duration::from_millis(200)).expect("wait");
        if let Some((s, _skipped)) = sub.receive_latest().expect("receive") {
            let s: &LidarScanV1 = &s;
            got.push((
                s.sequence,
                s.point_count,
                s.rings,
                s.columns,
                s.sensor_model,
                s.layout,
            ));
        }
    }
    got
}

#[test]
fn velodyne_publishes_and_survives_a_subscriber_restart() {
    let pcap =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/pcap/hdl32_example.pcap");
    if !pcap.is_file() {
        eprintln!("skipping: {} is absent", pcap.display());
        return;
    }
    let prefix = format!("oneshot-test-{}", std::process::id());
    let child = Command::new(env!("CARGO_BIN_EXE_oneshot-velodyne"))
        .args([
            "--pcap",
            &pcap.display().to_string(),
            "--loop",
            "--rate",
            "1",
        ])
        .env("ONESHOT_VELODYNE__OUTPUT__PREFIX", &prefix)
        .env("ONESHOT_VELODYNE__OUTPUT__SENSOR_ID", "7")
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut child = Killed(child);
    let expected = [43_908u32, 44_157, 44_596, 44_535];
    for round in 0..2 {
        // Each round is a fresh subscriber node, as after a daemon restart.
        let got = receive_scans(&format!("test-sub-{round}"), &prefix, 3);
        assert_eq!(got.len(), 3, "round {round}: {got:?}");
        for &(_, count, rings, columns, model, lay) in &got {
            assert!(expected.contains(&count), "{count}");
            assert_eq!((rings, columns, model), (32, 2170, 2));
            assert_eq!(lay, layout::RING_COLUMN | layout::TIME_OFFSET);
        }
        assert!(got.windows(2).all(|w| w[1].0 > w[0].0), "{got:?}");
    }
    sigterm(&child.0);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().expect("wait") {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(2),
            "no exit within 2 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "{status:?}");
    let mut err = String::new();
    if let Some(mut e) = child.0.stderr.take() {
        use std::io::Read;
        e.read_to_string(&mut err).expect("stderr");
    }
    assert!(err.contains("stopped: packets="), "{err}");
}

#[test]
fn kitti_replay_publishes_scans_and_images() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/kitti/sequences/00");
    if !seq.is_dir() {
        eprintln!("skipping: {} is absent", seq.display());
        return;
    }
    let prefix = format!("oneshot-test-kitti-{}", std::process::id());
    let (node, _) = transport::create_node("test-kitti-sub").expect("node");
    // Subscribers first, so that no frame is missed.
    let scans = FrameSubscriber::<LidarScanV1>::new(
        &node,
        &prefix,
        service::LIDAR_POINTS,
        &ServiceOptions::default(),
    )
    .expect("scan subscriber");
    let images = FrameSubscriber::<CameraImageV1>::new(
        &node,
        &prefix,
        service::CAMERA_IMAGE,
        &ServiceOptions::default(),
    )
    .expect("image subscriber");
    let child = Command::new(env!("CARGO_BIN_EXE_oneshot-kitti-replay"))
        .args([
            "--sequence",
            &seq.display().to_string(),
            "--loop",
            "--rate-hz",
            "5",
            "--sensor",
            "hdl64-16",
        ])
        .env("ONESHOT_KITTI__OUTPUT__PREFIX", &prefix)
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let child = Killed(child);
    let deadline = Instant::now() + Duration::from_secs(20);
    let (mut scan, mut image) = (None, None);
    while (scan.is_none() || image.is_none()) && Instant::now() < deadline {
        scans.wait(Duration::from_millis(100)).expect("wait");
        if let Some((s, _)) = scans.receive_latest().expect("receive") {
            scan = Some((s.point_count, s.rings, s.columns, s.sensor_model));
        }
        if let Some((m, _)) = images.receive_latest().expect("receive") {
            image = Some((m.width, m.height, m.stride_bytes, m.data_bytes, m.format));
        }
    }
    let (count, rings, columns, model) = scan.expect("a scan");
    assert!((20_000..40_000).contains(&count), "{count}");
    assert_eq!((rings, columns, model), (16, 2083, 255));
    assert_eq!(image, Some((1241, 376, 1241 * 3, 1241 * 376 * 3, 1)));
    sigterm(&child.0);
}

/// Runs `bin` to the end of a pcap (`--rate 0`) with a status subscriber on
/// `drivers/<driver>/status` opened first; returns the statuses received, in order, and
/// the driver's stderr.
fn statuses_of_run(
    bin: &str,
    driver: &str,
    env_prefix: &str,
    args: &[&str],
) -> (Vec<DriverStatusV1>, String) {
    let prefix = format!("oneshot-test-status-{driver}-{}", std::process::id());
    let (node, _) = transport::create_node(&format!("test-status-{driver}")).expect("node");
    let sub = FrameSubscriber::<DriverStatusV1>::new(
        &node,
        &prefix,
        &service::driver_status(driver),
        &ServiceOptions::driver_status(),
    )
    .expect("status subscriber");
    assert_eq!(sub.name(), format!("{prefix}/drivers/{driver}/status"));
    let child = Command::new(bin)
        .args(args)
        .env(format!("ONESHOT_{env_prefix}__OUTPUT__PREFIX"), &prefix)
        .env(format!("ONESHOT_{env_prefix}__OUTPUT__SENSOR_ID"), "5")
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut child = Killed(child);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got: Vec<DriverStatusV1> = Vec::new();
    while Instant::now() < deadline {
        sub.wait(Duration::from_millis(100)).expect("wait");
        while let Some(s) = sub.receive().expect("receive") {
            got.push(*s.payload());
        }
        if got
            .last()
            .is_some_and(|s| s.state == DriverState::Stopped as u32)
        {
            break;
        }
    }
    let status = child.0.wait().expect("wait");
    assert!(status.success(), "{status:?}");
    let mut err = String::new();
    if let Some(mut e) = child.0.stderr.take() {
        use std::io::Read;
        e.read_to_string(&mut err).expect("stderr");
    }
    (got, err)
}

fn pcap_dir() -> Option<std::path::PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/pcap");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipping: {} is absent", d.display());
        None
    }
}

#[test]
fn velodyne_status_counts_the_hdl32_capture() {
    let Some(d) = pcap_dir() else {
        return;
    };
    let pcap = d.join("hdl32_example.pcap").display().to_string();
    let (got, err) = statuses_of_run(
        env!("CARGO_BIN_EXE_oneshot-velodyne"),
        "velodyne",
        "VELODYNE",
        &["--pcap", &pcap, "--rate", "0"],
    );
    let last = got.last().expect("a status");
    // The README's counts: 876 data + 100 position packets, 5 whole rotations, the
    // partial first and last dropped.
    assert_eq!(last.state, DriverState::Stopped as u32, "{got:?}");
    assert_eq!(
        (
            last.packets,
            last.frames,
            last.dropped,
            last.malformed,
            last.skipped
        ),
        (976, 5, 2, 0, 100)
    );
    assert_eq!(last.driver_str(), "velodyne");
    assert_eq!((last.sensor_id, last.kind_count), (5, 0));
    assert_eq!(last.last_warning_str(), "");
    assert!(last.started_ns > 0 && last.stamp_ns >= last.started_ns);
    assert!(
        err.contains("stopped: packets=976 frames=5 dropped=2 malformed=0 skipped=100"),
        "{err}"
    );
    assert_eq!(got[0].state, DriverState::Starting as u32, "{got:?}");
    assert_eq!(got[0].packets, 0);
    // Counters only grow from one status to the next.
    assert!(
        got.windows(2)
            .all(|w| w[1].packets >= w[0].packets && w[1].stamp_ns >= w[0].stamp_ns),
        "{got:?}"
    );
}

#[test]
fn ouster_status_counts_malformed_packets_by_kind() {
    let Some(d) = pcap_dir() else {
        return;
    };
    let p = |f: &str| d.join(f).display().to_string();
    // The OS-0 capture with the OS-1 json: every lidar packet has the wrong size.
    let (pcap, json) = (
        p("OS-0-32-U1_v2.2.0_1024x10.pcap"),
        p("ouster_example.json"),
    );
    let (got, err) = statuses_of_run(
        env!("CARGO_BIN_EXE_oneshot-ouster"),
        "ouster",
        "OUSTER",
        &["--pcap", &pcap, "--metadata", &json, "--rate", "0"],
    );
    let last = got.last().expect("a status");
    assert_eq!(last.state, DriverState::Stopped as u32, "{got:?}");
    // README: 0 frames, 64 x size_mismatch (the 10 IMU packets are skipped).
    assert_eq!(
        (last.packets, last.frames, last.malformed, last.skipped),
        (74, 0, 64, 10)
    );
    assert_eq!(last.kind_count, 1);
    assert_eq!(last.kind("size_mismatch"), 64);
    assert_eq!(last.kind("bad_size"), 0);
    assert_eq!(last.driver_str(), "ouster");
    // The logged warning, cut to the 127 bytes that fit before the NUL.
    let w = last.last_warning_str();
    assert!(
        w.starts_with("warning: packet of 8448 bytes; the metadata"),
        "{w:?}"
    );
    assert_eq!(w.len(), oneshot_frames::DRIVER_WARNING_BYTES - 1);
    assert!(err.contains(w), "{err}");
    assert!(err.contains("packets=74 frames=0"), "{err}");
}
