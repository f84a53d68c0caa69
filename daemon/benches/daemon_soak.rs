//! Resident memory of the daemon's per-frame loop over many frames (BENCH lines):
//! `FrameLoop::handle_scan` (the code of `oneshot run`) on the simulated query drive,
//! received through iceoryx2, with the ONNX descriptor `models/edge.onnx` when present
//! (so ONNX Runtime's arena is covered; `eigen` otherwise). RSS after 100 warm-up frames
//! (start), at the end and its maximum; the target is flat within 1 MB.
//! `ONESHOT_SOAK_FRAMES` (default 10000) sets the frame count.

mod common;
#[path = "../src/cli/run/frame_loop.rs"]
mod frame_loop;

use frame_loop::{FrameLoop, Schedule};
use oneshot::localizer::{Localizer, LocalizerConfig};
use oneshot::sensor::SensorModel;
use oneshot_frames::transport::{FramePublisher, FrameSubscriber, ServiceOptions};
use oneshot_frames::{LIDAR_MAX_POINTS, PoseV1, SensorModelCode, service};
use std::time::Instant;

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let frames: u64 = std::env::var("ONESHOT_SOAK_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let onnx = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/edge.onnx");
    let model = if onnx.exists() && std::env::var_os("ORT_DYLIB_PATH").is_some() {
        onnx.to_string_lossy().into_owned()
    } else {
        "eigen".to_string()
    };
    let data = common::data(&model);
    let scans = common::scans(&data.queries);
    let localizer = Localizer::new(
        oneshot::map::load(&data.map).expect("map"),
        oneshot::describe::by_name(&model).expect("model"),
        &SensorModel::by_name("vlp16").expect("vlp16"),
        None,
        LocalizerConfig::default(),
    )
    .expect("localizer");
    let common::ScanPorts {
        node,
        prefix,
        lidar: sub,
        driver,
    } = common::scan_ports("bench-soak");
    let out = ServiceOptions::outputs();
    let poses = FrameSubscriber::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &out)
        .expect("pose subscriber");
    let mut fl = FrameLoop::new(
        localizer,
        SensorModelCode::Vlp16,
        LIDAR_MAX_POINTS,
        Schedule::EveryScan,
        FramePublisher::new(&node, &prefix, service::LOCALIZATION_POSE, &out).expect("pose"),
        FramePublisher::new(&node, &prefix, service::LOCALIZATION_STATUS, &out).expect("status"),
    );
    let warm_up = 100u64;
    let (mut start, mut max) = (0u64, 0u64);
    // RSS after 100, 300, 1000 and 3000 frames past the warm-up: where growth happens.
    let checkpoints = [100u64, 300, 1000, 3000];
    let mut at_checkpoint = [0u64; 4];
    let t = Instant::now();
    for i in 0..warm_up + frames {
        let pts = &scans[i as usize % scans.len()];
        driver
            .publish(|s| common::fill(s, i, frame_loop::now_ns(), pts))
            .expect("publish");
        let (sample, _) = sub.receive_latest().expect("receive").expect("scan");
        fl.handle_scan(sample.payload(), Instant::now())
            .expect("handle");
        drop(sample);
        while poses.receive_latest().expect("drain").is_some() {}
        if i + 1 == warm_up {
            start = common::rss_bytes();
        }
        if i >= warm_up {
            let rss = common::rss_bytes();
            max = max.max(rss);
            if let Some(k) = checkpoints.iter().position(|&c| i + 1 == warm_up + c) {
                at_checkpoint[k] = rss;
            }
        }
    }
    let end = common::rss_bytes();
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    let s = fl.status();
    let note = format!(
        "{frames} frames after {warm_up} warm-up, model {}, {} localized, {:.1} s; RSS start {:.2} MiB end {:.2} MiB max {:.2} MiB; target growth ≤ 1 MiB",
        if model == "eigen" {
            "eigen"
        } else {
            "edge.onnx"
        },
        s.scans_localized,
        t.elapsed().as_secs_f64(),
        mib(start),
        mib(end),
        mib(max)
    );
    println!(
        "BENCH\tdaemon_soak_rss_growth\t{:.3}\tMiB\t{note}",
        mib(max.saturating_sub(start))
    );
    for (c, rss) in checkpoints.iter().zip(at_checkpoint) {
        if rss > 0 {
            println!(
                "BENCH\tdaemon_soak_rss_growth_to_{c}\t{:.3}\tMiB\tgrowth over the first {c} frames after the warm-up",
                mib(rss.saturating_sub(start))
            );
        }
    }
    println!("BENCH\tdaemon_soak_rss_start\t{:.2}\tMiB\t", mib(start));
    println!("BENCH\tdaemon_soak_rss_end\t{:.2}\tMiB\t", mib(end));
    println!("BENCH\tdaemon_soak_rss_max\t{:.2}\tMiB\t", mib(max));
}
