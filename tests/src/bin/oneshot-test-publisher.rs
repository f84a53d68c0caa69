//! A minimal Rust driver for the end-to-end tests: replays the scans of a KITTI-layout
//! sequence into `{prefix}/lidar/points` through `oneshot_frames::transport`.
//!
//! `oneshot-test-publisher PREFIX SEQ_DIR RATE_HZ [COUNT]`: publishes the sequence's
//! scans in order at RATE_HZ (sequence numbers from 0, looping over the sequence) until
//! COUNT scans (default: forever), printing one line per scan.

use oneshot::dataset::Sequence;
use oneshot_e2e::fill_scan;
use oneshot_frames::service;
use oneshot_frames::transport::{FramePublisher, ServiceOptions, create_node};
use std::time::Duration;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: oneshot-test-publisher PREFIX SEQ_DIR RATE_HZ [COUNT]".into());
    }
    let prefix = &args[1];
    let seq = Sequence::open(std::path::Path::new(&args[2]))?;
    let rate: f64 = args[3].parse()?;
    let count: u64 = match args.get(4) {
        Some(c) => c.parse()?,
        None => u64::MAX,
    };
    let (node, _) = create_node(&format!("test-publisher-{}", std::process::id()))?;
    let publisher = FramePublisher::new(
        &node,
        prefix,
        service::LIDAR_POINTS,
        &ServiceOptions::default(),
    )?;
    let frames = seq.frames().to_vec();
    let mut points = Vec::new();
    for sequence in 0..count {
        let frame = frames[sequence as usize % frames.len()];
        seq.read_scan_into(frame, &mut points)?;
        publisher.publish(|s| fill_scan(s, sequence, &points))?;
        println!("published {sequence} (frame {frame})");
        std::thread::sleep(Duration::from_secs_f64(1.0 / rate));
    }
    Ok(())
}
