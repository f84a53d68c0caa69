//! The shipped drivers (`oneshot-drivers`) as processes feeding `oneshot run`: a Velodyne
//! capture replayed by `oneshot-velodyne`, and the simulator's query drive published by
//! `oneshot-sim`, whose poses must match the ground truth.

use nalgebra::Matrix4;
use oneshot::dataset::Sequence;
use oneshot_e2e::{Client, Daemon, drive, prefix, target_dir};
use oneshot_frames::transport::{FrameSubscriber, ServiceOptions};
use oneshot_frames::{LidarScanV1, PoseStatus, PoseV1, SensorModelCode, layout, service};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(30);

struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn driver(name: &str, args: &[&str], env: &[(&str, &str)]) -> Driver {
    let bin = target_dir().join(name);
    assert!(
        bin.exists(),
        "{} not built: cargo build -p oneshot-drivers",
        bin.display()
    );
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    for (k, v) in env {
        cmd.env(k, v);
    }
    Driver(cmd.spawn().expect("spawn driver"))
}

#[test]
fn velodyne_capture_into_the_daemon() {
    let pcap =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/pcap/velodyne_example.pcap");
    if !pcap.is_file() {
        eprintln!("skipping: {} is absent", pcap.display());
        return;
    }
    let d = drive();
    let prefix = prefix("velodyne");
    let client = Client::new(&prefix);
    let _daemon = Daemon::start(&prefix, &d.map, "", &[]);
    client.wait_ready(WAIT);
    // The one whole rotation of the capture (28,384 returns), replayed in a loop.
    let _drv = driver(
        "oneshot-velodyne",
        &[
            "--pcap",
            &pcap.display().to_string(),
            "--cut-azimuth-deg",
            "240",
            "--loop",
            "--rate",
            "1",
        ],
        &[("ONESHOT_VELODYNE__OUTPUT__PREFIX", &prefix)],
    );
    // A second subscriber on the scan service sees what the daemon receives: the whole
    // rotation, every return with its ring and column.
    let scans = FrameSubscriber::<LidarScanV1>::new(
        &client.node,
        &prefix,
        service::LIDAR_POINTS,
        &ServiceOptions::default(),
    )
    .expect("scan subscriber");
    let mut seen = 0;
    let t = std::time::Instant::now();
    while seen < 2 && t.elapsed() < WAIT {
        while let Some(f) = scans.receive().expect("receive") {
            let s = f.payload();
            assert_eq!(s.point_count, 28_384, "scan {}", s.sequence);
            assert_eq!(s.sensor_model, SensorModelCode::Vlp16 as u32);
            assert_eq!(s.rings, 16);
            assert_ne!(s.layout & layout::RING_COLUMN, 0);
            let pts = &s.points[..s.point_count as usize];
            assert!(pts.iter().all(|p| p.ring < 16 && p.column < s.columns));
            assert!(
                pts.iter()
                    .all(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            );
            seen += 1;
        }
        let _ = scans.wait(Duration::from_millis(20));
    }
    assert_eq!(seen, 2, "the driver's scans reach a subscriber");
    for seq in 0..3u64 {
        let p = client.pose_of(seq, WAIT).expect("a pose for each scan");
        // A real street against a simulated map: not localized, but accepted.
        assert_ne!(p.status, PoseStatus::Rejected as u32, "scan {seq} rejected");
        assert!(p.segments > 0, "scan {seq}: no segments from 28,384 points");
    }
    let s = client
        .status_where(WAIT, |s| s.scans_received >= 3)
        .expect("status");
    assert_eq!(s.scans_rejected, 0, "{}", s.message_str());
}

/// Translation (m) of a pose frame against ground truth.
fn translation_error(p: &PoseV1, truth: &nalgebra::Isometry3<f64>) -> f64 {
    let m = Matrix4::from_row_slice(&p.t_map_sensor);
    (nalgebra::Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]) - truth.translation.vector).norm()
}

#[test]
fn simulated_drive_from_oneshot_sim_is_localized() {
    let d = drive();
    let prefix = prefix("simdrv");
    let client = Client::new(&prefix);
    let _daemon = Daemon::start(&prefix, &d.map, "", &[]);
    client.wait_ready(WAIT);
    // The same world and query drive as the map's `oneshot sim --seed 1 --scale 0.1`,
    // at 2 scans per second so that the daemon keeps up.
    let _drv = driver(
        "oneshot-sim",
        &[
            "--preset",
            "urban-loop",
            "--seed",
            "1",
            "--scale",
            "0.1",
            "--drive",
            "1",
            "--frames",
            "8",
        ],
        &[
            ("ONESHOT_SIM__OUTPUT__PREFIX", &prefix),
            ("ONESHOT_SIM__SIM__RATE_HZ", "2"),
        ],
    );
    let truth = Sequence::open(&d.queries).expect("queries");
    let mut localized = 0;
    for seq in 0..8u64 {
        let p = client.pose_of(seq, WAIT).expect("a pose for each scan");
        assert_ne!(p.status, PoseStatus::Rejected as u32);
        if p.status == PoseStatus::Localized as u32 {
            localized += 1;
            let e = translation_error(&p, &truth.poses()[seq as usize]);
            assert!(e < 0.5, "scan {seq}: {e:.3} m");
        }
    }
    assert!(localized >= 6, "{localized}/8 localized");
}
