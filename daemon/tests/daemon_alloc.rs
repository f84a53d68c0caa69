//! The daemon's per-frame loop allocates nothing on the heap after warm-up.
//!
//! A counting global allocator (per thread) around the real loop code of `oneshot run`
//! (`src/cli/run/frame_loop.rs`, included below) over 1000+ frames of a simulated drive,
//! received through iceoryx2 shared memory: receive → validate → localize → publish pose
//! and status, with a NaN frame every 10th. Per frame it counts the allocations of the
//! whole `handle_scan`, of the library's `Localizer::localize` inside it (the loop's
//! localizer is wrapped to count), of one iceoryx2 publish of each output (measured
//! separately) and of iceoryx2's receive; the daemon's own share is
//! `handle_scan − localize − publishes` and must be zero, and so must the library's
//! (`daemon/tests/localize_alloc.rs` covers it on its own); for one frame any library
//! allocation is attributed to the innermost `oneshot::` function (a backtrace each).
//!
//! iceoryx2's share is asserted too: zero per publish (pose, status, and the driver's
//! scan) and per receive. With iceoryx2's own `ipc::Service` every loan would allocate
//! once (`Publisher::loan_uninit` → `SampleMutUninit::new` → `ChunkMutSharedState::new` →
//! `ArcThreadSafetyPolicy::new`, an `Rc::new`); the transport's service type
//! (`oneshot_frames::pooled::Service`) takes that state from a static pool, and the test
//! checks that no loan fell back to the heap (`drivers/frames/tests/publish_alloc.rs`
//! measures loan, send + notify and receive separately, and the plain `ipc::Service`
//! loan for contrast).
//!
//! The camera case does the same with a camera image before each scan (the daemon's
//! `[camera]`): a map with fused descriptors, `models/fused.onnx`, images in RGB8 and
//! BGR8 with and without row padding, within the time tolerance (fused), beyond it, and
//! bad ones (unknown calibration, truncated data), besides NaN scans. It counts
//! `FrameLoop::handle_image` (check, hold the sample, or refuse it and publish the
//! status) and the image's receive too. Skipped with a message without the ONNX Runtime
//! library (`make ort`).

#[path = "../src/cli/run/frame_loop.rs"]
mod frame_loop;

use frame_loop::{CameraSetup, FrameLoop, FrameResult, Schedule};
use oneshot::dataset::Sequence;
use oneshot::localizer::{Localizer, LocalizerConfig};
use oneshot::sensor::SensorModel;
use oneshot_frames::transport::{FramePublisher, FrameSubscriber, ServiceOptions};
use oneshot_frames::{LIDAR_MAX_POINTS, LidarScanV1, SensorModelCode, service};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::process::Command;
use std::time::Instant;

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    /// Record a backtrace per allocation (one diagnostic frame).
    static TRACE: Cell<bool> = const { Cell::new(false) };
    /// Inside the tracer: its own allocations are not counted.
    static IN_TRACE: Cell<bool> = const { Cell::new(false) };
    static SITES: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn count() {
    if IN_TRACE.try_with(|t| t.get()).unwrap_or(true) {
        return;
    }
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
    if TRACE.try_with(|t| t.get()).unwrap_or(false) {
        IN_TRACE.with(|t| t.set(true));
        let bt = std::backtrace::Backtrace::force_capture().to_string();
        // The innermost function of the library below Localizer::localize.
        let site = bt
            .lines()
            .map(str::trim)
            .filter_map(|l| l.split_once(": ").map(|(_, f)| f))
            .find(|f| f.starts_with("oneshot::") && !f.starts_with("oneshot::localizer"))
            .or_else(|| {
                bt.lines()
                    .map(str::trim)
                    .filter_map(|l| l.split_once(": ").map(|(_, f)| f))
                    .find(|f| f.starts_with("iceoryx2::"))
            })
            .unwrap_or("?")
            .to_string();
        SITES.with(|s| s.borrow_mut().push(site));
        IN_TRACE.with(|t| t.set(false));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// The library's localizer, counting the allocations of each call.
struct CountingLocalizer {
    inner: Localizer,
    last: u64,
}

impl frame_loop::Localize for CountingLocalizer {
    fn localize(
        &mut self,
        points: &[oneshot::cloud::Point],
        camera: Option<&oneshot::describe::fused::CameraFrame<'_>>,
    ) -> Result<oneshot::localizer::LocalizationOutcome, oneshot::localizer::LocalizerError> {
        let (r, n) = counted(|| self.inner.localize_with_camera(points, camera));
        self.last = n;
        r
    }
    fn map_segments(&self) -> usize {
        self.inner.map().segments.len()
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let a = allocs();
    let r = f();
    (r, allocs() - a)
}

mod common;
use common::{ort_lib, run_ok};

#[derive(Default, Debug)]
struct Share {
    frames: u64,
    frames_allocating: u64,
    total: u64,
    max: u64,
}

impl Share {
    fn add(&mut self, n: u64) {
        self.frames += 1;
        self.frames_allocating += u64::from(n > 0);
        self.total += n;
        self.max = self.max.max(n);
    }
    fn print(&self, name: &str) {
        println!(
            "ALLOC\t{name}\t{:.2} per frame\tmax {}\t{} of {} frames allocate",
            self.total as f64 / self.frames.max(1) as f64,
            self.max,
            self.frames_allocating,
            self.frames
        );
    }
}

/// The daemon's ports around a frame loop, as `oneshot run` opens them: scan subscriber,
/// a driver's scan publisher, pose and status publishers with a robot-side pose
/// subscriber (so that publishing really delivers), under a prefix of this process.
struct Rig {
    node: iceoryx2::node::Node<oneshot_frames::transport::Ipc>,
    prefix: String,
    lidar: FrameSubscriber<LidarScanV1>,
    driver: FramePublisher<LidarScanV1>,
    poses: FrameSubscriber<oneshot_frames::PoseV1>,
    fl: FrameLoop<CountingLocalizer>,
}

fn rig(name: &str, localizer: Localizer) -> Rig {
    let common::ScanPorts {
        node,
        prefix,
        lidar,
        driver,
    } = common::scan_ports(name);
    let out = ServiceOptions::outputs();
    let pose_pub =
        FramePublisher::new(&node, &prefix, service::LOCALIZATION_POSE, &out).expect("pose");
    let status_pub =
        FramePublisher::new(&node, &prefix, service::LOCALIZATION_STATUS, &out).expect("status");
    let poses = FrameSubscriber::<oneshot_frames::PoseV1>::new(
        &node,
        &prefix,
        service::LOCALIZATION_POSE,
        &out,
    )
    .expect("pose subscriber");
    let fl = FrameLoop::new(
        CountingLocalizer {
            inner: localizer,
            last: 0,
        },
        SensorModelCode::Vlp16,
        LIDAR_MAX_POINTS,
        Schedule::EveryScan,
        pose_pub,
        status_pub,
    );
    Rig {
        node,
        prefix,
        lidar,
        driver,
        poses,
        fl,
    }
}

/// The process pool's statistics now, after asserting that it never fell back to the heap
/// since `before` (every iceoryx2 shared state of the frames came from the pool).
fn pool_not_exhausted_since(
    before: &oneshot_frames::pooled::PoolStats,
) -> oneshot_frames::pooled::PoolStats {
    let after = oneshot_frames::pooled::process_pool_stats();
    assert_eq!(
        after.heap_exhausted, before.heap_exhausted,
        "{before:?} {after:?}"
    );
    after
}

#[test]
fn the_per_frame_loop_allocates_nothing_in_the_daemon_code() {
    let dir = tempfile::tempdir().expect("tmp");
    let sim = dir.path().join("ul");
    run_ok(&mut common::sim("urban-loop", 1, "0.1", &sim));
    let map_path = dir.path().join("ul.map");
    run_ok(
        Command::new(env!("CARGO_BIN_EXE_oneshot"))
            .args(["map", "build", "--sensor", "vlp16", "--dataset"])
            .arg(sim.join("sequences/00"))
            .arg("--out")
            .arg(&map_path),
    );
    let seq = Sequence::open(&sim.join("sequences/01")).expect("queries");
    let scans: Vec<Vec<oneshot::cloud::Point>> = seq
        .frames()
        .iter()
        .map(|&f| {
            let mut p = Vec::new();
            seq.read_scan_into(f, &mut p).expect("scan");
            p
        })
        .collect();

    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let localizer = Localizer::new(
        oneshot::map::load(&map_path).expect("map"),
        // The daemon's default describer, the one `map build` used.
        oneshot::describe::by_name(oneshot::describe::DEFAULT_MODEL).expect("default describer"),
        &sensor,
        None,
        LocalizerConfig::default(),
    )
    .expect("localizer");

    let Rig {
        lidar,
        driver,
        poses,
        mut fl,
        ..
    } = rig("alloc-test", localizer);
    let warm_up = 20u64;
    let frames = 1000u64;
    let (mut own, mut library, mut iox_publish, mut iox_receive, mut driver_share) = (
        Share::default(),
        Share::default(),
        Share::default(),
        Share::default(),
        Share::default(),
    );
    let (mut localized, mut rejected) = (0u64, 0u64);
    let pool_before = oneshot_frames::pooled::process_pool_stats();
    for i in 0..warm_up + frames {
        let points = &scans[i as usize % scans.len()];
        let nan = i % 10 == 9;
        let ((), d) = counted(|| {
            driver
                .publish(|s| common::fill_scan(s, i, i * 100_000_000, points, nan))
                .expect("publish scan");
        });
        let (received, r) = counted(|| lidar.receive_latest().expect("receive"));
        let (sample, _) = received.expect("the scan just published");
        let scan = sample.payload();
        assert_eq!(scan.sequence, i);
        let traced = i == warm_up;
        if traced {
            TRACE.with(|t| t.set(true));
        }
        let (result, h) = counted(|| fl.handle_scan(scan, Instant::now()).expect("handle"));
        TRACE.with(|t| t.set(false));
        // The library's share inside handle_scan (counted by the wrapper).
        let l = match result {
            FrameResult::Localized(_) => {
                localized += 1;
                fl.localizer().last
            }
            FrameResult::Rejected(_) => {
                rejected += 1;
                0
            }
            other => panic!("frame {i}: {other:?}"),
        };
        drop(sample);
        let (_, p_status) = counted(|| fl.publish_status().expect("status"));
        let (_, p_pose) = counted(|| fl.republish_pose().expect("pose"));
        while poses.receive_latest().expect("drain").is_some() {}
        if i < warm_up {
            continue;
        }
        let p = p_status + p_pose;
        own.add(h.saturating_sub(l + p));
        assert!(
            h <= l + p,
            "frame {i} ({result:?}): handle_scan allocated {h}, localize {l}, publishes {p}"
        );
        library.add(l);
        iox_publish.add(p);
        iox_receive.add(r);
        driver_share.add(d);
    }
    let mut sites: Vec<(String, usize)> = Vec::new();
    SITES.with(|s| {
        for site in s.borrow().iter() {
            // Drop the hash suffix of the symbol.
            let name = site
                .rsplit_once("::h")
                .map_or(site.as_str(), |(a, _)| a)
                .to_string();
            match sites.iter_mut().find(|(n, _)| *n == name) {
                Some(e) => e.1 += 1,
                None => sites.push((name, 1)),
            }
        }
    });
    for (site, n) in &sites {
        println!("ALLOC_SITE\tframe {warm_up}\t{n}\t{site}");
    }
    own.print("daemon_own");
    library.print("library_localize");
    iox_publish.print("iceoryx2_publish_pose_status");
    iox_receive.print("iceoryx2_receive");
    driver_share.print("driver_publish_scan");
    assert_eq!(own.total, 0, "{own:?}");
    assert_eq!(library.total, 0, "{library:?}");
    // iceoryx2: nothing per publish (pose + status per frame, the driver's scan) or
    // receive; every loan's shared state came from the pool.
    assert_eq!(iox_publish.total, 0, "{iox_publish:?}");
    assert_eq!(iox_receive.total, 0, "{iox_receive:?}");
    assert_eq!(driver_share.total, 0, "{driver_share:?}");
    let pool_after = pool_not_exhausted_since(&pool_before);
    assert!(
        pool_after.pooled >= pool_before.pooled + 3 * frames,
        "{pool_before:?} {pool_after:?}"
    );
    assert_eq!(rejected, (warm_up + frames) / 10);
    assert!(localized > 0);
    let s = fl.status();
    assert_eq!(s.scans_received, warm_up + frames);
    assert_eq!(s.scans_rejected, rejected);
}

/// What a camera frame of the test is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shot {
    /// Image 10 ms before the scan: fused.
    Matching,
    /// Image 80 ms before the scan, beyond the 50 ms tolerance: LiDAR only.
    Late,
    /// An image that is refused (unknown calibration id or truncated data).
    Bad,
    /// A matching image, and a scan with a NaN point (rejected).
    NanScan,
}

#[test]
fn the_per_frame_loop_with_camera_images_allocates_nothing_in_the_daemon_code() {
    use common::{FusedFixture, fused_fixture};
    use oneshot::describe::patch::CameraModel;
    use oneshot_frames::{CameraImageV1, pixel_format, stage};
    let Some(lib) = ort_lib() else {
        eprintln!("skipping the camera case: ONNX Runtime library not installed (run `make ort`)");
        return;
    };
    // The map, localizer and queries of localize_alloc's camera case.
    let FusedFixture {
        localizer,
        model,
        queries,
    } = fused_fixture(&lib);

    let Rig {
        node,
        prefix,
        lidar,
        driver,
        poses,
        mut fl,
    } = rig("alloc-cam-test", localizer);
    let sensor_opts = ServiceOptions::default();
    let images =
        FrameSubscriber::<CameraImageV1>::new(&node, &prefix, service::CAMERA_IMAGE, &sensor_opts)
            .expect("image subscriber");
    let camera_driver =
        FramePublisher::<CameraImageV1>::new(&node, &prefix, service::CAMERA_IMAGE, &sensor_opts)
            .expect("camera driver");
    let calibration_id = 4;
    fl.set_camera(Some(CameraSetup {
        max_offset_ns: 50_000_000,
        calibrations: vec![
            (
                1,
                CameraModel {
                    width: 320,
                    ..model.clone()
                },
            ),
            (calibration_id, model.clone()),
        ],
    }));

    let warm_up = 20u64;
    let frames = 1000u64;
    let (mut own, mut own_image, mut library, mut iox_receive) = (
        Share::default(),
        Share::default(),
        Share::default(),
        Share::default(),
    );
    let (mut fused_frames, mut matching_frames, mut refused_images) = (0u64, 0u64, 0u64);
    let pool_before = oneshot_frames::pooled::process_pool_stats();
    for i in 0..warm_up + frames {
        let (points, rgb) = &queries[i as usize % queries.len()];
        let shot = match i % 10 {
            0..=5 => Shot::Matching,
            6 | 7 => Shot::Late,
            8 => Shot::Bad,
            _ => Shot::NanScan,
        };
        let scan_stamp = 1_000_000_000_000 + i * 100_000_000;
        let image_stamp = match shot {
            Shot::Late => scan_stamp - 80_000_000,
            _ => scan_stamp - 10_000_000,
        };
        // RGB8 tight, BGR8 with 16 bytes of row padding, RGB8 with 5.
        let (format, pad) = match i % 3 {
            0 => (pixel_format::RGB8, 0usize),
            1 => (pixel_format::BGR8, 16),
            _ => (pixel_format::RGB8, 5),
        };
        let (w, h) = rgb.dimensions();
        camera_driver
            .publish(|m| {
                let stride = w as usize * 3 + pad;
                m.set_header(&oneshot_frames::ImageHeader {
                    sequence: i,
                    stamp_ns: image_stamp,
                    camera_id: 0,
                    format,
                    width: w,
                    height: h,
                    stride_bytes: stride as u32,
                    calibration_id,
                });
                if shot == Shot::Bad {
                    if i % 20 < 10 {
                        m.calibration_id = 9;
                    } else {
                        m.data_bytes -= 1;
                    }
                }
                for (y, row) in rgb.as_raw().chunks_exact(w as usize * 3).enumerate() {
                    let dst = &mut m.pixels[y * stride..y * stride + w as usize * 3];
                    if format == pixel_format::BGR8 {
                        for (d, s) in dst.chunks_exact_mut(3).zip(row.chunks_exact(3)) {
                            d.copy_from_slice(&[s[2], s[1], s[0]]);
                        }
                    } else {
                        dst.copy_from_slice(row);
                    }
                }
            })
            .expect("publish image");
        let (image, ri) = counted(|| images.receive().expect("receive image"));
        let image = image.expect("the image just published");
        assert_eq!(image.payload().sequence, i);
        let (held, hi) = counted(|| fl.handle_image(image).expect("handle image"));
        assert_eq!(held, shot != Shot::Bad, "frame {i} {shot:?}");
        let nan = shot == Shot::NanScan;
        driver
            .publish(|s| common::fill_scan(s, i, scan_stamp, points, nan))
            .expect("publish scan");
        let (received, r) = counted(|| lidar.receive_latest().expect("receive"));
        let (sample, _) = received.expect("the scan just published");
        let (result, hs) = counted(|| {
            fl.handle_scan(sample.payload(), Instant::now())
                .expect("handle")
        });
        drop(sample);
        let l = match result {
            FrameResult::Localized(_) => fl.localizer().last,
            FrameResult::Rejected(_) => {
                assert!(nan, "frame {i}: {result:?}");
                0
            }
            other => panic!("frame {i}: {other:?}"),
        };
        let fused_us = fl.pose().stage_us[stage::FUSED];
        match shot {
            Shot::Matching => {
                matching_frames += 1;
                fused_frames += u64::from(fused_us > 0);
            }
            Shot::Late | Shot::Bad | Shot::NanScan => {
                assert_eq!(fused_us, 0, "frame {i} {shot:?}")
            }
        }
        if shot == Shot::Bad {
            let s = fl.status();
            assert_eq!(s.last_error_code, oneshot::frames::error_code::CAMERA_IMAGE);
            assert!(
                s.message_str().contains(&format!("image {i}")),
                "{}",
                s.message_str()
            );
            refused_images += 1;
        }
        while poses.receive_latest().expect("drain").is_some() {}
        if i < warm_up {
            continue;
        }
        own_image.add(hi);
        own.add(hs.saturating_sub(l));
        library.add(l);
        iox_receive.add(r + ri);
    }
    own.print("daemon_own_scan_with_camera");
    own_image.print("daemon_own_handle_image");
    library.print("library_localize_with_camera");
    iox_receive.print("iceoryx2_receive_scan_and_image");
    println!(
        "CAMERA\t{fused_frames} of {matching_frames} matching frames fused, {refused_images} images refused"
    );
    assert_eq!(own.total, 0, "{own:?}");
    assert_eq!(own_image.total, 0, "{own_image:?}");
    assert_eq!(library.total, 0, "{library:?}");
    assert_eq!(iox_receive.total, 0, "{iox_receive:?}");
    pool_not_exhausted_since(&pool_before);
    assert!(
        fused_frames * 2 > matching_frames,
        "{fused_frames} of {matching_frames} matching frames fused"
    );
    assert_eq!(refused_images, (warm_up + frames) / 10);
}
