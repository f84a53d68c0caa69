//! `oneshot run` with `[camera]` enabled, as a process: a simulated drive rendered with
//! `oneshot sim --camera`, a fused map (`oneshot map build --camera`), and this test as
//! the driver, publishing camera images on `camera/image` and scans on `lidar/points`
//! through `oneshot_frames` with stamps it chooses:
//!
//! - an image 10 ms before each scan → the pose is correct (0.3 m / 1°, as the other
//!   end-to-end tests) and says that fusion was used (`stage_us[FUSED] > 0`; the status
//!   message counts the fused segments);
//! - an image 200 ms before the scan, beyond `max_offset_s` = 0.05 → LiDAR only
//!   (`FUSED` = 0), the pose still correct; an image sent after its scan → LiDAR only
//!   with `wait_ms` = 0, fused with `wait_ms` = 300 (SIGHUP), and a scan whose image
//!   never comes is published LiDAR only after the wait;
//! - bad images (unknown calibration id, truncated `data_bytes`, a stride below the row)
//!   → a status error naming what and the image's sequence; the scan after each is
//!   localized LiDAR only and correctly; the daemon keeps running, and a good image
//!   afterwards is used again;
//! - SIGHUP with a calibration file that does not exist → the status says why and the
//!   running camera setup stays (the next matching image fuses); SIGHUP to a map without
//!   fused descriptors, and SIGHUP with the camera disabled → images are no longer used;
//! - a `fused_model` that is not a fused model fails the start (exit 2) naming the key.
//!
//! Skipped with a message without the ONNX Runtime library (`make ort`).

use oneshot::dataset::Sequence;
use oneshot::frames::error_code;
use oneshot_e2e::{
    Client, Daemon, build_map, oneshot_bin, ort_lib, pose_error, prefix, query, repo, run_ok,
    transport_now_ns,
};
use oneshot_frames::transport::{FramePublisher, ServiceOptions};
use oneshot_frames::{
    CameraImageV1, ImageHeader, PoseStatus, PoseV1, pixel_format, service, stage,
};

use std::process::Command;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

/// A change that spoils an image header.
type Spoil = dyn Fn(&mut CameraImageV1);

/// The calibration id the daemon is configured with.
const CALIBRATION: u32 = 3;

/// Publishes the RGB `pixels` (`w × h`) as camera frame `sequence` with `stamp_ns`, in
/// BGR8 with 8 bytes of row padding when `bgr`; `edit` may spoil the header.
fn publish_image(
    camera: &FramePublisher<CameraImageV1>,
    sequence: u64,
    stamp_ns: u64,
    (pixels, w, h): (&[u8], u32, u32),
    bgr: bool,
    edit: impl FnOnce(&mut CameraImageV1),
) {
    let row = w as usize * 3;
    let stride = row + if bgr { 8 } else { 0 };
    camera
        .publish(|m| {
            m.set_header(&ImageHeader {
                sequence,
                stamp_ns,
                camera_id: 0,
                format: if bgr {
                    pixel_format::BGR8
                } else {
                    pixel_format::RGB8
                },
                width: w,
                height: h,
                stride_bytes: stride as u32,
                calibration_id: CALIBRATION,
            });
            for (y, src) in pixels.chunks_exact(row).enumerate() {
                let dst = &mut m.pixels[y * stride..y * stride + row];
                if bgr {
                    for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(3)) {
                        d.copy_from_slice(&[s[2], s[1], s[0]]);
                    }
                } else {
                    dst.copy_from_slice(src);
                }
            }
            edit(m);
        })
        .expect("publish image");
}

#[test]
fn camera_images_within_the_tolerance_fuse_and_bad_ones_fall_back_to_lidar() {
    let Some(lib) = ort_lib() else {
        eprintln!("skipping: ONNX Runtime library not installed (run `make ort`)");
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let sim = dir.path().join("ul");
    run_ok(
        Command::new(oneshot_bin())
            .args(["sim", "--preset", "urban-loop", "--seed", "1"])
            .args(["--scale", "0.01", "--camera", "--out"])
            .arg(&sim),
    );
    let fused_model = repo().join("models/fused.onnx");
    let map = dir.path().join("ul.map");
    let built = run_ok(
        Command::new(oneshot_bin())
            .env("ORT_DYLIB_PATH", &lib)
            .args(["map", "build", "--sensor", "vlp16", "--camera", "--dataset"])
            .arg(sim.join("sequences/00"))
            .arg("--fused-model")
            .arg(&fused_model)
            .arg("--out")
            .arg(&map),
    );
    assert!(built.contains("with a fused descriptor"), "{built}");
    // The same map without fused descriptors, for a reload below (built now: building it
    // while the daemon waits for scans could outlast its sensor timeout on a loaded
    // machine, whose error would then stand in the status instead of "reloaded").
    let plain = dir.path().join("plain.map");
    build_map(&sim.join("sequences/00"), &plain);
    let queries = sim.join("sequences/01");
    let seq = Sequence::open(&queries).expect("queries");
    let first = seq.read_image(0).expect("read").expect("an image");
    let (w, h) = (first.width(), first.height());

    let prefix = prefix("camera");
    let client = Client::new(&prefix);
    let camera = FramePublisher::<CameraImageV1>::new(
        &client.node,
        &prefix,
        service::CAMERA_IMAGE,
        &ServiceOptions::default(),
    )
    .expect("camera publisher");
    // A sensor timeout far beyond the test's pauses. The reload below loads the map and
    // the fused model while no scan comes; once, in clean-clone CI, the daemon logged the
    // reload but the status never said "reloaded" within 20 s, and a sensor timeout (1 s
    // by default) standing in the status is the likely cause, as for `plain` above.
    // Timeouts have their own test (daemon.rs).
    let extra = format!(
        "[sensor]\ntimeout_ms = 60000\n\
         [camera]\nenabled = true\nmax_offset_s = 0.05\nfused_model = \"{}\"\n\
         [[camera.calibrations]]\nid = {CALIBRATION}\nwidth = {w}\nheight = {h}\n\
         calib_file = \"{}\"\n",
        fused_model.display(),
        queries.join("calib.txt").display()
    );
    let lib_s = lib.to_string_lossy().into_owned();
    let daemon = Daemon::start(&prefix, &map, &extra, &[("ORT_DYLIB_PATH", &lib_s)]);
    client.wait_ready(WAIT);

    // One scan with the image stamped `offset_ns` before it (none: no image; negative: an
    // image stamped after the scan and sent 20 ms after it); the pose, checked against
    // ground truth.
    let mut sequence = 0u64;
    let mut image_sequence = 0u64;
    let mut shot =
        |frame: usize, offset_ns: Option<i64>, bgr: bool, edit: &Spoil| -> (PoseV1, u64) {
            let (points, truth) = query(&seq, frame);
            let stamp = transport_now_ns();
            let this_image = image_sequence;
            let image = seq.read_image(frame).expect("read").expect("image");
            let send_image = |offset: i64| {
                let raw = (image.as_raw().as_slice(), image.width(), image.height());
                let at = (stamp as i64 - offset) as u64;
                publish_image(&camera, this_image, at, raw, bgr, edit);
            };
            if let Some(offset) = offset_ns.filter(|o| *o >= 0) {
                send_image(offset);
            }
            let s = sequence;
            sequence += 1;
            client.publish(s, &points, |scan| scan.stamp_ns = stamp);
            if let Some(offset) = offset_ns.filter(|o| *o < 0) {
                std::thread::sleep(Duration::from_millis(20));
                send_image(offset);
            }
            image_sequence += u64::from(offset_ns.is_some());
            let pose = client.pose_of(s, WAIT).expect("a pose per scan");
            assert_eq!(
                pose.status,
                PoseStatus::Localized as u32,
                "frame {frame}: status {}",
                pose.status
            );
            let (dt, dr) = pose_error(&pose, &truth);
            assert!(dt < 0.3 && dr < 1.0, "frame {frame}: {dt:.3} m, {dr:.2}°");
            (pose, this_image)
        };
    let keep = |_: &mut CameraImageV1| {};

    // Images 10 ms before their scans (RGB8, and BGR8 with padded rows): fused.
    let frames: Vec<usize> = seq.frames().iter().copied().step_by(12).collect();
    assert!(frames.len() >= 4, "{} query frames", frames.len());
    let mut fused = 0;
    for (k, &frame) in frames.iter().enumerate() {
        let (pose, _) = shot(frame, Some(10_000_000), k % 2 == 1, &keep);
        fused += usize::from(pose.stage_us[stage::FUSED] > 0);
        assert!(pose.stage_us[stage::FUSED] <= pose.stage_us[stage::DESCRIBE]);
    }
    assert!(
        fused * 4 >= frames.len() * 3,
        "{fused} of {} scans fused",
        frames.len()
    );
    let s = client
        .status_where(WAIT, |s| s.message_str().contains("fused"))
        .expect("a status that counts the fused segments");
    assert!(
        s.message_str().starts_with("localized, fused "),
        "{}",
        s.message_str()
    );
    assert_eq!(s.last_error_code, error_code::NONE);

    // An image 200 ms before the scan: beyond max_offset_s, LiDAR only.
    let (pose, _) = shot(frames[0], Some(200_000_000), false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0);
    // A scan long after the last image: LiDAR only too.
    std::thread::sleep(Duration::from_millis(100));
    let (pose, _) = shot(frames[1], None, false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0);

    // An image sent 20 ms after its scan (stamped 10 ms after it): with wait_ms = 0 the
    // scan is localized at once, LiDAR only.
    let (pose, _) = shot(frames[4], Some(-10_000_000), false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0);
    // With wait_ms = 300 (SIGHUP) the scan waits for it and fuses; a scan whose image
    // never comes is localized LiDAR only after the wait.
    let text = std::fs::read_to_string(&daemon.config).expect("config");
    let text = text.replace(
        "max_offset_s = 0.05\n",
        "max_offset_s = 0.05\nwait_ms = 300\n",
    );
    std::fs::write(&daemon.config, &text).expect("write");
    daemon.signal("HUP");
    client
        .status_where(WAIT, |s| s.message_str() == "reloaded")
        .expect("reloaded with wait_ms");
    let (pose, _) = shot(frames[4], Some(-10_000_000), true, &keep);
    assert!(pose.stage_us[stage::FUSED] > 0, "{:?}", pose.stage_us);
    std::thread::sleep(Duration::from_millis(100));
    let (pose, _) = shot(frames[5], None, false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0);
    let waited_ns = pose.publish_stamp_ns - pose.source_stamp_ns;
    assert!(
        waited_ns >= 300_000_000,
        "published {waited_ns} ns after the scan"
    );

    // Bad images: refused naming what and the image's sequence; the scan after each is
    // localized with LiDAR only.
    let bad: [(&Spoil, &str); 3] = [
        (&|m| m.calibration_id = 77, "calibration_id 77"),
        (&|m| m.data_bytes -= 1, "data_bytes"),
        (&|m| m.stride_bytes = m.width * 3 - 1, "stride_bytes"),
    ];
    for (edit, what) in bad {
        let (pose, img) = shot(frames[2], Some(10_000_000), false, edit);
        assert_eq!(pose.stage_us[stage::FUSED], 0, "{what}");
        let s = client
            .status_where(WAIT, |s| s.message_str().contains(&format!("image {img}:")))
            .expect("the refused image in the status");
        assert_eq!(s.last_error_code, error_code::CAMERA_IMAGE);
        assert!(
            s.message_str().contains(what),
            "{what}: {}",
            s.message_str()
        );
    }
    // A good image again: fused again.
    let (pose, _) = shot(frames[2], Some(5_000_000), true, &keep);
    assert!(pose.stage_us[stage::FUSED] > 0, "{:?}", pose.stage_us);

    let text = std::fs::read_to_string(&daemon.config).expect("config");
    // SIGHUP with a missing calibration file: refused, the running camera setup stays.
    let calib = queries.join("calib.txt").display().to_string();
    std::fs::write(&daemon.config, text.replace(&calib, "/absent/calib.txt")).expect("write");
    daemon.signal("HUP");
    let s = client
        .status_where(WAIT, |s| s.last_error_code == error_code::RELOAD)
        .expect("the failed reload in the status");
    assert!(
        s.message_str().contains("reload failed") && s.message_str().contains("camera.calib"),
        "{}",
        s.message_str()
    );
    let (pose, _) = shot(frames[3], Some(10_000_000), false, &keep);
    assert!(pose.stage_us[stage::FUSED] > 0, "{:?}", pose.stage_us);
    // SIGHUP to a map without fused descriptors: logged, the images are not used.
    let map_s = map.display().to_string();
    std::fs::write(
        &daemon.config,
        text.replace(&map_s, &plain.display().to_string()),
    )
    .expect("write");
    daemon.signal("HUP");
    client
        .status_where(WAIT, |s| {
            s.message_str() == "reloaded" && s.last_error_code == error_code::NONE
        })
        .expect("reloaded with the plain map");
    let (pose, _) = shot(frames[3], Some(10_000_000), false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0, "{:?}", pose.stage_us);
    // SIGHUP with the camera disabled: LiDAR only (the daemon re-creates its services
    // without the camera subscriber; scans sent before that is done would be lost).
    std::fs::write(
        &daemon.config,
        text.replace("enabled = true", "enabled = false"),
    )
    .expect("write");
    daemon.signal("HUP");
    client
        .status_where(WAIT, |s| {
            s.message_str() == "reloaded, services re-created"
                && s.last_error_code == error_code::NONE
        })
        .expect("reloaded");
    let (pose, _) = shot(frames[3], Some(10_000_000), false, &keep);
    assert_eq!(pose.stage_us[stage::FUSED], 0, "{:?}", pose.stage_us);
    let s = client
        .status_where(WAIT, |s| s.scans_received == sequence)
        .expect("status counts every scan");
    assert_eq!(s.scans_localized, sequence);
    assert_eq!(s.scans_rejected, 0);

    // A fused_model that is not fused (the vision-only baseline), or whose descriptors
    // the map does not carry (another fused map's model would be refused the same way):
    // the start fails with exit code 2 naming the key.
    let vision = repo().join("models/vision.onnx");
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        text.replace(
            &fused_model.display().to_string(),
            &vision.display().to_string(),
        )
        .replace(&prefix, &format!("{prefix}-bad")),
    )
    .expect("write");
    let out = Command::new(oneshot_bin())
        .args(["run", "--config"])
        .arg(&bad)
        .env("ORT_DYLIB_PATH", &lib)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("camera.fused_model") && err.contains("not a fused"),
        "{err}"
    );
}
