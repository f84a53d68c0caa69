//! `oneshot run` figures (BENCH lines):
//! - `daemon_latency_vlp16_p50/p99`: a VLP-16 scan from the driver's `send` (stamp taken
//!   after filling the frame) to the daemon side holding validated points: WaitSet
//!   wake-up on the event, receive, validation into the point buffer (driver and daemon
//!   in two threads, iceoryx2 IPC services); also the stages (`_wake`: send + notify +
//!   wake-up, `_receive`, `_validate`) and `_in_hand` (send → sample in hand);
//! - `daemon_overhead_vs_library`: receive + `FrameLoop::handle_scan` (validate,
//!   localize, publish pose and status) against `Localizer::localize` alone on the same
//!   scans, mean per scan;
//! - `daemon_boot_to_first_pose_100k`: spawning the release `oneshot run` with a
//!   100k-segment map (the simulated map padded with jittered copies 5 km apart, as in
//!   `benches/localize.rs`) until the first pose arrives, scans offered every 20 ms;
//! - `daemon_camera_*` (`[camera]` enabled, issue #8): whether the camera path adds to a
//!   LiDAR-only scan. Two loops localize the same scans in turn, one without a camera and
//!   one with a 1241×376 camera holding an image 1 s older than each scan (beyond the
//!   tolerance, so the scan goes the LiDAR path): the paired per-scan difference of
//!   `handle_scan`, with the real localizer (14 ms a scan, so the figure is noisy) and
//!   with a constant-time stand-in that returns a recorded outcome (the loop's own
//!   cost: validation, the camera decision, pose and status); and the camera work of the
//!   loop beside it: taking an image
//!   (receive + `handle_image`: check and hold the sample), the empty receive the daemon
//!   does before each scan, and the RGB conversion of a matching image (fused scans only).

mod common;
#[path = "../src/cli/run/frame_loop.rs"]
mod frame_loop;

use frame_loop::{CameraSetup, FrameLoop, Schedule};
use oneshot::describe::EigenDescriber;
use oneshot::localizer::{Localizer, LocalizerConfig};
use oneshot::sensor::SensorModel;
use oneshot_frames::transport::{
    FramePublisher, FrameSubscriber, ServiceOptions, create_node, waitset,
};
use oneshot_frames::{LIDAR_MAX_POINTS, LidarScanV1, PoseV1, SensorModelCode, service};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// A frame loop (every scan) around `localizer`, publishing pose and status under `prefix`.
fn frame_loop_on<L: frame_loop::Localize>(
    node: &iceoryx2::node::Node<oneshot_frames::transport::Ipc>,
    prefix: &str,
    localizer: L,
) -> FrameLoop<L> {
    let out = ServiceOptions::outputs();
    FrameLoop::new(
        localizer,
        SensorModelCode::Vlp16,
        LIDAR_MAX_POINTS,
        Schedule::EveryScan,
        FramePublisher::<PoseV1>::new(node, prefix, service::LOCALIZATION_POSE, &out)
            .expect("pose"),
        FramePublisher::new(node, prefix, service::LOCALIZATION_STATUS, &out).expect("status"),
    )
}

/// Publishes `points` as scan `seq` and times the frame loop's `handle_scan` of it, µs.
fn handle_us<L: frame_loop::Localize>(
    ports: (&FramePublisher<LidarScanV1>, &FrameSubscriber<LidarScanV1>),
    fl: &mut FrameLoop<L>,
    seq: u64,
    stamp: u64,
    points: &[oneshot::cloud::Point],
) -> f64 {
    let (driver, sub) = ports;
    driver
        .publish(|s| common::fill(s, seq, stamp, points))
        .expect("publish");
    let (sample, _) = sub.receive_latest().expect("receive").expect("scan");
    let t = Instant::now();
    fl.handle_scan(sample.payload(), Instant::now())
        .expect("handle");
    t.elapsed().as_secs_f64() * 1e6
}

/// Scan `i` through `off` and `on`, taking turns at going first (even `i`: `off`); returns
/// the (off, on) values of `time(loop, sequence)`, with sequences `2 i` and `2 i + 1`.
fn paired<T>(
    i: usize,
    off: &mut T,
    on: &mut T,
    mut time: impl FnMut(&mut T, u64) -> f64,
) -> (f64, f64) {
    let (so, sn) = (2 * i as u64, 2 * i as u64 + 1);
    if i.is_multiple_of(2) {
        let a = time(off, so);
        (a, time(on, sn))
    } else {
        let b = time(on, sn);
        (time(off, so), b)
    }
}

fn localizer(map: &std::path::Path) -> Localizer {
    Localizer::new(
        oneshot::map::load(map).expect("map"),
        Box::new(EigenDescriber::new()),
        &SensorModel::by_name("vlp16").expect("vlp16"),
        None,
        LocalizerConfig::default(),
    )
    .expect("localizer")
}

fn latency(scans: &[Vec<oneshot::cloud::Point>]) {
    use iceoryx2::prelude::CallbackProgression;
    let prefix = format!("bench-latency-{}", std::process::id());
    let n = 2000usize;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let p2 = prefix.clone();
    let daemon = std::thread::spawn(move || {
        let (node, _) = create_node("bench-daemon").expect("node");
        let sub = FrameSubscriber::<LidarScanV1>::new(
            &node,
            &p2,
            service::LIDAR_POINTS,
            &ServiceOptions::default(),
        )
        .expect("sub");
        let ws = waitset().expect("waitset");
        let guard = ws
            .attach_deadline(sub.listener(), Duration::from_secs(2))
            .expect("attach");
        let mut points = Vec::with_capacity(LIDAR_MAX_POINTS);
        let mut stages = Vec::with_capacity(n);
        ready_tx.send(()).expect("ready");
        while stages.len() < n {
            let mut got = false;
            let mut missed = false;
            ws.wait_and_process_once(|id| {
                got |= id.has_event_from(&guard);
                missed |= id.has_missed_deadline(&guard);
                CallbackProgression::Continue
            })
            .expect("wait");
            let woke = frame_loop::now_ns();
            if missed && !got {
                break;
            }
            sub.drain_events().expect("drain");
            if let Some((s, _)) = sub.receive_latest().expect("receive") {
                let in_hand = frame_loop::now_ns();
                let scan = s.payload();
                let pts = oneshot::frames::scan_points(scan, SensorModelCode::Vlp16, &mut points)
                    .expect("valid");
                let now = frame_loop::now_ns();
                std::hint::black_box(pts);
                stages.push(Stages {
                    sequence: scan.sequence,
                    sent_ns: scan.stamp_ns,
                    woke_ns: woke,
                    in_hand_ns: in_hand,
                    valid_ns: now,
                });
            }
        }
        stages
    });
    ready_rx.recv().expect("daemon ready");
    let (node, _) = create_node("bench-driver").expect("node");
    let publ = FramePublisher::<LidarScanV1>::new(
        &node,
        &prefix,
        service::LIDAR_POINTS,
        &ServiceOptions::default(),
    )
    .expect("pub");
    std::thread::sleep(Duration::from_millis(50));
    let points_per_scan = scans[0].len();
    // When each publish (send + notify) returned, by sequence.
    let mut notified_ns = Vec::with_capacity(n + 50);
    for i in 0..n + 50 {
        let pts = &scans[i % scans.len()];
        publ.publish(|s| {
            common::fill(s, i as u64, 0, pts);
            s.stamp_ns = frame_loop::now_ns();
        })
        .expect("publish");
        notified_ns.push(frame_loop::now_ns());
        std::thread::sleep(Duration::from_millis(2));
        if daemon.is_finished() {
            break;
        }
    }
    let stages = daemon.join().expect("daemon thread");
    let count = stages.len();
    let us = |a: u64, b: u64| b.saturating_sub(a) as f64 / 1e3;
    let figure = |name: &str, f: &dyn Fn(&Stages) -> f64, what: &str| {
        let mut v: Vec<f64> = stages.iter().map(f).collect();
        let note = format!(
            "{count} VLP-16 scans (~{points_per_scan} points), {what}, 2 threads, WaitSet wake-up"
        );
        let p50 = common::pct(&mut v, 0.5);
        let p99 = common::pct(&mut v, 0.99);
        (name.to_string(), p50, p99, note)
    };
    let figures = [
        figure(
            "daemon_latency_vlp16",
            &|s| us(s.sent_ns, s.valid_ns),
            "driver send → daemon validated points; target p99 ≤ 200 µs",
        ),
        figure(
            "daemon_latency_vlp16_in_hand",
            &|s| us(s.sent_ns, s.in_hand_ns),
            "driver send → daemon holding the sample (before validation)",
        ),
        figure(
            "daemon_latency_vlp16_wake",
            &|s| us(s.sent_ns, s.woke_ns),
            "stage: send + notify + WaitSet wake-up",
        ),
        figure(
            "daemon_latency_vlp16_send_notify",
            &|s| us(s.sent_ns, notified_ns[s.sequence as usize]),
            "stage: the driver's send + notify (until publish returns)",
        ),
        figure(
            "daemon_latency_vlp16_wakeup",
            &|s| us(notified_ns[s.sequence as usize], s.woke_ns),
            "stage: notify returned → daemon back from the WaitSet (0 if it woke first)",
        ),
        figure(
            "daemon_latency_vlp16_receive",
            &|s| us(s.woke_ns, s.in_hand_ns),
            "stage: drain events + receive_latest",
        ),
        figure(
            "daemon_latency_vlp16_validate",
            &|s| us(s.in_hand_ns, s.valid_ns),
            "stage: scan_points, validate + convert into the point buffer",
        ),
    ];
    for (name, p50, p99, note) in figures {
        println!("BENCH\t{name}_p50\t{p50:.1}\tus\t{note}");
        println!("BENCH\t{name}_p99\t{p99:.1}\tus\t{note}");
    }
}

/// Wall-clock stamps of one scan in the latency bench.
struct Stages {
    /// The scan's sequence number (index of the publish).
    sequence: u64,
    /// The driver, after filling the frame, before `send`.
    sent_ns: u64,
    /// The daemon, back from the WaitSet.
    woke_ns: u64,
    /// The daemon, holding the sample.
    in_hand_ns: u64,
    /// The daemon, holding validated points.
    valid_ns: u64,
}

fn overhead(map: &std::path::Path, scans: &[Vec<oneshot::cloud::Point>]) {
    let common::ScanPorts {
        node,
        prefix,
        lidar: sub,
        driver,
    } = common::scan_ports("bench-overhead");
    let mut fl = frame_loop_on(&node, &prefix, localizer(map));
    let mut lib = localizer(map);
    let frames: Vec<&Vec<oneshot::cloud::Point>> = scans.iter().step_by(3).collect();
    // Warm-up.
    for p in frames.iter().take(5) {
        lib.localize(p).expect("localize");
    }
    let (mut t_lib, mut t_daemon) = (Vec::new(), Vec::new());
    for (i, p) in frames.iter().enumerate() {
        let t = Instant::now();
        std::hint::black_box(lib.localize(p).expect("localize"));
        t_lib.push(t.elapsed().as_secs_f64() * 1e3);

        driver
            .publish(|s| common::fill(s, i as u64, 0, p))
            .expect("publish");
        let t = Instant::now();
        let (sample, _) = sub.receive_latest().expect("receive").expect("scan");
        fl.handle_scan(sample.payload(), Instant::now())
            .expect("handle");
        drop(sample);
        t_daemon.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (ml, md) = (mean(&t_lib), mean(&t_daemon));
    let note = format!(
        "{} scans, map {} segments: library {ml:.2} ms, daemon {md:.2} ms mean per scan; target ≤ 10%",
        frames.len(),
        fl.localizer().map().segments.len()
    );
    println!(
        "BENCH\tdaemon_overhead_vs_library\t{:.1}\t%\t{note}",
        (md - ml) / ml * 100.0
    );
    println!(
        "BENCH\tdaemon_per_scan_p50\t{:.2}\tms\tlibrary p50 {:.2} ms",
        common::pct(&mut t_daemon, 0.5),
        common::pct(&mut t_lib, 0.5)
    );
}

fn padded_map(map: &std::path::Path) -> std::path::PathBuf {
    let out = common::data_dir().join("ul-0.3-eigen-100k.map");
    if out.exists() {
        return out;
    }
    let mut map = oneshot::map::load(map).expect("map");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = &mut map.segments;
    let base = s.len();
    let dim = map.meta.dim;
    let mut copy = 0;
    while s.len() < 100_000 {
        let i = s.len() % base;
        if i == 0 {
            copy += 1;
        }
        let mut c = s.centroids[i];
        c[0] += 5000.0 * copy as f32;
        s.centroids.push(c);
        s.extents.push(s.extents[i]);
        for j in 0..dim {
            let v = s.descriptors[i * dim + j] + rng.random_range(-0.03..0.03);
            s.descriptors.push(v);
        }
        s.source_frames.push(s.source_frames[i]);
        s.observations.push(s.observations[i]);
        s.points.push(s.points[i]);
    }
    oneshot::map::save(&map, &out).expect("save 100k map");
    out
}

fn boot(map: &std::path::Path, scans: &[Vec<oneshot::cloud::Point>]) {
    let map100k = padded_map(map);
    let dir = tempfile::tempdir().expect("tmp");
    let mut times = Vec::new();
    for run in 0..3 {
        let prefix = format!("bench-boot-{}-{run}", std::process::id());
        let config = dir.path().join(format!("boot-{run}.toml"));
        std::fs::write(
            &config,
            format!(
                "[service]\nprefix = \"{prefix}\"\nnode_name = \"bench-boot-{run}\"\n[map]\npath = \"{}\"\nmodel = \"eigen\"\n",
                map100k.display()
            ),
        )
        .expect("config");
        let (node, _) = create_node("bench-boot-client").expect("node");
        let driver = FramePublisher::<LidarScanV1>::new(
            &node,
            &prefix,
            service::LIDAR_POINTS,
            &ServiceOptions::default(),
        )
        .expect("driver");
        let poses = FrameSubscriber::<PoseV1>::new(
            &node,
            &prefix,
            service::LOCALIZATION_POSE,
            &ServiceOptions::outputs(),
        )
        .expect("poses");
        let t = Instant::now();
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_oneshot"))
            .arg("run")
            .arg("--config")
            .arg(&config)
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn oneshot run");
        let mut seq = 0u64;
        let mut got = None;
        while t.elapsed() < Duration::from_secs(30) {
            let pts = &scans[seq as usize % scans.len()];
            driver
                .publish(|s| common::fill(s, seq, frame_loop::now_ns(), pts))
                .expect("publish");
            seq += 1;
            if poses.wait(Duration::from_millis(20)).expect("wait")
                && poses.receive_latest().expect("receive").is_some()
            {
                got = Some(t.elapsed());
                break;
            }
        }
        let _ = child.kill();
        let _ = child.wait();
        if let Some(d) = got {
            times.push(d.as_secs_f64() * 1e3);
        }
    }
    if times.is_empty() {
        println!("BENCH\tdaemon_boot_to_first_pose_100k\tnan\tms\tno pose within 30 s");
        return;
    }
    let n = times.len();
    println!(
        "BENCH\tdaemon_boot_to_first_pose_100k\t{:.0}\tms\tmedian of {n} starts of the release binary, 100k-segment map, eigen descriptors; target ≤ 1000 ms",
        common::pct(&mut times, 0.5)
    );
}

/// A constant-time stand-in for the localizer: the recorded outcome of a real scan.
struct Recorded(oneshot::localizer::LocalizationOutcome, usize);

impl frame_loop::Localize for Recorded {
    fn localize(
        &mut self,
        _points: &[oneshot::cloud::Point],
        _camera: Option<&oneshot::describe::fused::CameraFrame<'_>>,
    ) -> Result<oneshot::localizer::LocalizationOutcome, oneshot::localizer::LocalizerError> {
        Ok(self.0.clone())
    }
    fn map_segments(&self) -> usize {
        self.1
    }
}

/// Publishes a packed 3-byte image of calibration 0: `(sequence, stamp_ns, format)`,
/// `(width, height)`, every byte set to `fill` when given (else the loan's bytes as they are).
fn publish_image(
    driver: &FramePublisher<oneshot_frames::CameraImageV1>,
    (sequence, stamp_ns, format): (u64, u64, u32),
    (w, h): (u32, u32),
    fill: Option<u8>,
) {
    driver
        .publish(|m| {
            m.set_header(&oneshot_frames::ImageHeader {
                sequence,
                stamp_ns,
                format,
                width: w,
                height: h,
                stride_bytes: w * 3,
                ..Default::default()
            });
            if let Some(v) = fill {
                m.pixels[..(w * h * 3) as usize].fill(v);
            }
        })
        .expect("publish image");
}

fn camera(map: &std::path::Path, scans: &[Vec<oneshot::cloud::Point>]) {
    use oneshot_frames::{CameraImageV1, pixel_format};
    let common::ScanPorts {
        node,
        prefix,
        lidar: sub,
        driver,
    } = common::scan_ports("bench-camera");
    let opts = ServiceOptions::default();
    let images =
        FrameSubscriber::<CameraImageV1>::new(&node, &prefix, service::CAMERA_IMAGE, &opts)
            .expect("image sub");
    let camera_driver =
        FramePublisher::<CameraImageV1>::new(&node, &prefix, service::CAMERA_IMAGE, &opts)
            .expect("camera driver");
    let mut plain = frame_loop_on(&node, &format!("{prefix}-plain"), localizer(map));
    let mut with_camera = frame_loop_on(&node, &format!("{prefix}-camera"), localizer(map));
    let cam = oneshot::sim::camera::Camera::kitti_left_colour();
    let (w, h) = (cam.width, cam.height);
    let model = oneshot::describe::patch::CameraModel::new(
        w,
        h,
        &nalgebra::Matrix3x4::from_row_slice(&cam.p),
        &cam.t_cam0_lidar,
    );
    with_camera.set_camera(Some(CameraSetup {
        max_offset_ns: 50_000_000,
        calibrations: vec![(0, model.clone())],
    }));
    let frames: Vec<&Vec<oneshot::cloud::Point>> = scans.iter().step_by(3).collect();
    let (mut diff_us, mut t_plain, mut t_cam) = (Vec::new(), Vec::new(), Vec::new());
    let (mut t_image, mut t_empty, mut t_drain) = (Vec::new(), Vec::new(), Vec::new());
    let ports = (&driver, &sub);
    for (i, p) in frames.iter().enumerate() {
        let stamp = 1_000_000_000_000 + i as u64 * 100_000_000;
        let shot = (i as u64, stamp - 1_000_000_000, pixel_format::RGB8);
        publish_image(&camera_driver, shot, (w, h), Some(i as u8));
        let t = Instant::now();
        let image = images.receive().expect("receive image").expect("image");
        assert!(with_camera.handle_image(image).expect("handle image"));
        t_image.push(t.elapsed().as_secs_f64() * 1e6);
        // What the daemon does before each scan with the camera on: nothing queued (a
        // scan's wake-up looks at the queue only; an image's drains its events too).
        let t = Instant::now();
        assert!(images.receive().expect("receive").is_none());
        t_empty.push(t.elapsed().as_secs_f64() * 1e6);
        let t = Instant::now();
        images.drain_events().expect("drain");
        t_drain.push(t.elapsed().as_secs_f64() * 1e6);
        // The same scan through both loops, in turns first.
        let (a, b) = paired(i, &mut plain, &mut with_camera, |fl, seq| {
            handle_us(ports, fl, seq, stamp, p)
        });
        assert_eq!(with_camera.pose().stage_us[oneshot_frames::stage::FUSED], 0);
        t_plain.push(a);
        t_cam.push(b);
        diff_us.push(b - a);
    }
    // The loop's own cost per scan, camera on (image 1 s off) and off, with the stand-in.
    // (The loops above release their held image: a subscriber holds at most 2.)
    drop((plain, with_camera));
    let mut real = localizer(map);
    let recorded = Recorded(
        real.localize(frames[0]).expect("localize"),
        real.map().segments.len(),
    );
    let make_fixed = |tag: &str| {
        let stand_in = Recorded(recorded.0.clone(), recorded.1);
        frame_loop_on(&node, &format!("{prefix}-{tag}"), stand_in)
    };
    let mut fixed_plain = make_fixed("fixed-plain");
    let mut fixed_camera = make_fixed("fixed-camera");
    fixed_camera.set_camera(Some(CameraSetup {
        max_offset_ns: 50_000_000,
        calibrations: vec![(0, model.clone())],
    }));
    let held = images.receive().expect("receive");
    assert!(held.is_none());
    let last_stamp = 1_000_000_000_000 + frames.len() as u64 * 100_000_000;
    publish_image(
        &camera_driver,
        (1, last_stamp, pixel_format::RGB8),
        (w, h),
        None,
    );
    let image = images.receive().expect("receive").expect("image");
    assert!(fixed_camera.handle_image(image).expect("hold"));
    let (mut f_plain, mut f_cam, mut f_diff) = (Vec::new(), Vec::new(), Vec::new());
    let reps = 2000usize;
    for i in 0..reps {
        let p = frames[i % frames.len()];
        // 1 s after the held image: beyond the tolerance, the LiDAR path.
        let stamp = last_stamp + 1_000_000_000 + i as u64;
        let (a, b) = paired(i, &mut fixed_plain, &mut fixed_camera, |fl, seq| {
            handle_us(ports, fl, seq, stamp, p)
        });
        f_plain.push(a);
        f_cam.push(b);
        f_diff.push(b - a);
    }
    println!(
        "BENCH\tdaemon_camera_loop_own_diff_p50\t{:.2}\tµs\tpaired handle_scan difference with a constant-time localizer stand-in, camera on (image held, 1 s off) minus off, {reps} scans; p50 {:.2} / {:.2} µs, p99 {:.2} / {:.2} µs",
        common::pct(&mut f_diff, 0.5),
        common::pct(&mut f_cam, 0.5),
        common::pct(&mut f_plain, 0.5),
        common::pct(&mut f_cam, 0.99),
        common::pct(&mut f_plain, 0.99)
    );

    drop((fixed_plain, fixed_camera));

    // The RGB conversion of a matching image (only scans that fuse pay it).
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut t_rgb = Vec::new();
    publish_image(
        &camera_driver,
        (0, last_stamp, pixel_format::BGR8),
        (w, h),
        None,
    );
    let image = images.receive().expect("receive").expect("image");
    for _ in 0..50 {
        let t = Instant::now();
        oneshot::frames::image_rgb(image.payload(), &mut rgb).expect("rgb");
        std::hint::black_box(&rgb);
        t_rgb.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let n = frames.len();
    let (mp, mc) = (mean(&t_plain), mean(&t_cam));
    println!(
        "BENCH\tdaemon_camera_lidar_scan_diff_p50\t{:.1}\tµs\tpaired per-scan handle_scan difference, camera on (image 1 s off: LiDAR path) minus off, {n} scans; means {:.3} / {:.3} ms ({:+.2}%)",
        common::pct(&mut diff_us, 0.5),
        mc / 1e3,
        mp / 1e3,
        (mc - mp) / mp * 100.0
    );
    println!(
        "BENCH\tdaemon_camera_take_image_p50\t{:.2}\tµs\treceive + handle_image (check, hold the sample) of a {w}x{h} RGB8 image, p99 {:.2}",
        common::pct(&mut t_image, 0.5),
        common::pct(&mut t_image, 0.99)
    );
    println!(
        "BENCH\tdaemon_camera_empty_receive_p50\t{:.2}\tµs\treceive nothing, before each scan with the camera on; p99 {:.2}",
        common::pct(&mut t_empty, 0.5),
        common::pct(&mut t_empty, 0.99)
    );
    println!(
        "BENCH\tdaemon_camera_drain_events_p50\t{:.2}\tµs\tconsume the image notifications (on the camera's wake-up only); p99 {:.2}",
        common::pct(&mut t_drain, 0.5),
        common::pct(&mut t_drain, 0.99)
    );
    println!(
        "BENCH\tdaemon_camera_rgb_convert_p50\t{:.3}\tms\tBGR8 {w}x{h} into the RGB buffer, fused scans only",
        common::pct(&mut t_rgb, 0.5)
    );
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    // `cargo bench --bench daemon -- latency` runs one part (latency, overhead, boot).
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let run = |part: &str| only.is_empty() || only.iter().any(|o| o == part);
    let data = common::data("eigen");
    let scans = common::scans(&data.queries);
    if run("latency") {
        latency(&scans);
    }
    if run("overhead") {
        overhead(&data.map, &scans);
    }
    if run("boot") {
        boot(&data.map, &scans);
    }
    if run("camera") {
        camera(&data.map, &scans);
    }
}
