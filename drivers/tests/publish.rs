//! Drivers publishing through iceoryx2: a subscriber (standing in for `oneshotd`)
//! receives the scans with the expected header and point counts, a subscriber that goes
//! away and comes back (a daemon restart) receives again, SIGTERM stops the driver
//! cleanly.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use oneshot_frames::transport::{self, FrameSubscriber, ServiceOptions};
use oneshot_frames::{CameraImageV1, LidarScanV1, layout, service};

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
