//! Helpers of the end-to-end tests: a simulated drive and its map (built once per test
//! binary with the real `oneshot` binary), a daemon process with its own service prefix,
//! and an in-process client (scan publisher, pose and status subscribers).
//!
//! The `oneshot` binary is taken from the target folder next to the test executable;
//! `cargo test --workspace` builds it (with `-p oneshot-e2e` alone, build it first:
//! `cargo build -p oneshot`).

use nalgebra::Isometry3;
use oneshot::cloud::Point;
use oneshot::dataset::Sequence;
use oneshot_frames::transport::{
    FramePublisher, FrameSubscriber, Ipc, ServiceOptions, create_node,
};
use oneshot_frames::{DaemonState, LidarScanV1, PoseV1, SensorModelCode, StatusV1, service};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The target folder of this build (`target/debug`).
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    // target/debug/deps/<test> → target/debug
    exe.parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

/// The `oneshot` binary.
pub fn oneshot_bin() -> PathBuf {
    let p = target_dir().join("oneshot");
    assert!(
        p.exists(),
        "{} not built: run `cargo build -p oneshot` (cargo test --workspace builds it)",
        p.display()
    );
    p
}

/// A simulated drive: map from sequence 00, queries (with ground truth) from 01.
pub struct Drive {
    _dir: tempfile::TempDir,
    /// The map file.
    pub map: PathBuf,
    /// The query sequence folder.
    pub queries: PathBuf,
}

/// `oneshot map build --sensor vlp16` of `sequence` (the LiDAR-only map) into `out`.
pub fn build_map(sequence: &Path, out: &Path) {
    run_ok(
        Command::new(oneshot_bin())
            .args(["map", "build", "--sensor", "vlp16", "--dataset"])
            .arg(sequence)
            .arg("--out")
            .arg(out),
    );
}

/// Runs `cmd`, asserts that it succeeded (its stderr in the message) and returns its stdout.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The ONNX Runtime library: `ORT_DYLIB_PATH`, else `make ort`'s; `None` when absent.
pub fn ort_lib() -> Option<PathBuf> {
    let p = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo().join(".ort/lib/libonnxruntime.so.1.31.1"));
    p.is_file().then_some(p)
}

/// Translation (m) and rotation (°) error of a pose frame against ground truth.
pub fn pose_error(p: &PoseV1, truth: &Isometry3<f64>) -> (f64, f64) {
    let m = nalgebra::Matrix4::from_row_slice(&p.t_map_sensor);
    let est_t = nalgebra::Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    let dt = (est_t - truth.translation.vector).norm();
    let r_est = m.fixed_view::<3, 3>(0, 0).into_owned();
    let r_truth = truth.rotation.to_rotation_matrix().into_inner();
    let r = r_est.transpose() * r_truth;
    let cos = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    (dt, cos.acos().to_degrees())
}

/// The drive, simulated and mapped once per test process (`oneshot sim --scale 0.1`,
/// `oneshot map build`).
pub fn drive() -> &'static Drive {
    static DRIVE: OnceLock<Drive> = OnceLock::new();
    DRIVE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tmp");
        let sim = dir.path().join("ul");
        run_ok(
            Command::new(oneshot_bin())
                .args([
                    "sim",
                    "--preset",
                    "urban-loop",
                    "--seed",
                    "1",
                    "--scale",
                    "0.1",
                    "--out",
                ])
                .arg(&sim),
        );
        let map = dir.path().join("ul.map");
        build_map(&sim.join("sequences/00"), &map);
        Drive {
            map,
            queries: sim.join("sequences/01"),
            _dir: dir,
        }
    })
}

/// Scan `frame` of a sequence and its ground-truth pose.
pub fn query(seq: &Sequence, frame: usize) -> (Vec<Point>, Isometry3<f64>) {
    let mut pts = Vec::new();
    seq.read_scan_into(frame, &mut pts).expect("scan");
    (pts, seq.poses()[frame])
}

/// A unique service prefix for one test.
pub fn prefix(test: &str) -> String {
    format!("e2e-{test}-{}", std::process::id())
}

/// A running `oneshot run`.
pub struct Daemon {
    /// The process.
    pub child: Child,
    /// Its config file.
    pub config: PathBuf,
    _dir: tempfile::TempDir,
}

impl Daemon {
    /// Starts `oneshot run` with a config of `[service] prefix`, the map and `extra`
    /// TOML lines (after `[sensor]`-free defaults), and environment `env`.
    pub fn start(prefix: &str, map: &Path, extra: &str, env: &[(&str, &str)]) -> Daemon {
        let dir = tempfile::tempdir().expect("tmp");
        let config = dir.path().join("oneshot.toml");
        std::fs::write(
            &config,
            format!(
                "[service]\nprefix = \"{prefix}\"\nnode_name = \"oneshotd-{prefix}\"\n[map]\npath = \"{}\"\nmodel = \"{}\"\n{extra}\n",
                map.display(),
                oneshot::describe::DEFAULT_MODEL
            ),
        )
        .expect("config");
        let mut cmd = Command::new(oneshot_bin());
        cmd.arg("run")
            .arg("--config")
            .arg(&config)
            .stdin(Stdio::null())
            .env_remove("NOTIFY_SOCKET")
            .env_remove("WATCHDOG_USEC");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let child = cmd.spawn().expect("spawn oneshot run");
        Daemon {
            child,
            config,
            _dir: dir,
        }
    }

    /// Sends a signal (`TERM`, `HUP`, ...) with kill(1).
    pub fn signal(&self, sig: &str) {
        run_ok(
            Command::new("kill")
                .arg(format!("-{sig}"))
                .arg(self.child.id().to_string()),
        );
    }

    /// Waits for the exit code, at most `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if let Some(status) = self.child.try_wait().expect("wait") {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The robot side: publishes scans, receives poses and statuses.
pub struct Client {
    /// The node.
    pub node: iceoryx2::prelude::Node<Ipc>,
    /// Scan publisher.
    pub scans: FramePublisher<LidarScanV1>,
    /// Pose subscriber.
    pub poses: FrameSubscriber<PoseV1>,
    /// Status subscriber.
    pub status: FrameSubscriber<StatusV1>,
}

impl Client {
    /// Opens the services of `prefix` (before or after the daemon).
    pub fn new(prefix: &str) -> Client {
        let (node, _) = create_node(&format!("client-{prefix}")).expect("node");
        let scans = FramePublisher::new(
            &node,
            prefix,
            service::LIDAR_POINTS,
            &ServiceOptions::default(),
        )
        .expect("scan publisher");
        let out = ServiceOptions::outputs();
        let poses =
            FrameSubscriber::new(&node, prefix, service::LOCALIZATION_POSE, &out).expect("poses");
        let status = FrameSubscriber::new(&node, prefix, service::LOCALIZATION_STATUS, &out)
            .expect("status");
        Client {
            node,
            scans,
            poses,
            status,
        }
    }

    /// Publishes `points` as scan `sequence` (VLP-16); `edit` may spoil the frame.
    pub fn publish(&self, sequence: u64, points: &[Point], edit: impl FnOnce(&mut LidarScanV1)) {
        self.scans
            .publish(|s| {
                fill_scan(s, sequence, points);
                edit(s);
            })
            .expect("publish");
    }

    /// The first pose of scan `sequence` within `timeout`.
    pub fn pose_of(&self, sequence: u64, timeout: Duration) -> Option<PoseV1> {
        let t = Instant::now();
        while t.elapsed() < timeout {
            while let Some(p) = self.poses.receive().expect("receive") {
                if p.payload().source_sequence == sequence {
                    return Some(*p.payload());
                }
            }
            let _ = self.poses.wait(Duration::from_millis(20));
        }
        None
    }

    /// The first status satisfying `pred` within `timeout`.
    pub fn status_where(
        &self,
        timeout: Duration,
        pred: impl Fn(&StatusV1) -> bool,
    ) -> Option<StatusV1> {
        let t = Instant::now();
        while t.elapsed() < timeout {
            while let Some(s) = self.status.receive().expect("receive") {
                if pred(s.payload()) {
                    return Some(*s.payload());
                }
            }
            let _ = self.status.wait(Duration::from_millis(20));
        }
        None
    }

    /// Waits until the daemon is ready (its status says ready or later).
    pub fn wait_ready(&self, timeout: Duration) -> StatusV1 {
        self.status_where(timeout, |s| s.state != DaemonState::Starting as u32)
            .expect("daemon ready")
    }
}

/// Writes a VLP-16 scan frame of `points` in place.
pub fn fill_scan(s: &mut LidarScanV1, sequence: u64, points: &[Point]) {
    s.sequence = sequence;
    s.stamp_ns = transport_now_ns();
    s.sensor_id = 0;
    s.sensor_model = SensorModelCode::Vlp16 as u32;
    let n = points.len().min(s.points.len());
    s.point_count = n as u32;
    s.rings = 16;
    s.columns = 0;
    s.layout = 0;
    s.reserved = 0;
    for (d, p) in s.points[..n].iter_mut().zip(points) {
        d.x = p.x;
        d.y = p.y;
        d.z = p.z;
        d.intensity = p.intensity;
        d.ring = 0;
        d.column = 0;
        d.time_offset_ns = 0;
    }
}

/// Nanoseconds since the Unix epoch.
pub fn transport_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Services whose name starts with `prefix` that exist in the system now.
pub fn services_with_prefix(prefix: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let mut names = Vec::new();
    ipc::Service::list(Config::global_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(prefix) {
            names.push(name);
        }
        CallbackProgression::Continue
    })
    .expect("list services");
    names
}
