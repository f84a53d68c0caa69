//! `oneshot-kitti-replay`: a KITTI-layout sequence (`velodyne/*.bin`, `times.txt`,
//! `image_2/*.png`) replayed as a live sensor: scans on `lidar/points`, images on
//! `camera/image`, at the recorded or a chosen rate, once or looped.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use oneshot::dataset::kitti::Sequence;
use oneshot_drivers::cloud::RingAssigner;
use oneshot_drivers::counters::Counters;
use oneshot_drivers::frame::ScanFrame;
use oneshot_drivers::runtime::{self, CounterLog, OutputConfig, Pacer, Sink};
use oneshot_frames::SensorModelCode;
use serde::{Deserialize, Serialize};

/// KITTI sequence replay.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML); environment ONESHOT_KITTI__<SECTION>__<KEY> overrides.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The sequence folder (overrides replay.sequence).
    #[arg(long)]
    sequence: Option<PathBuf>,
    /// Print one JSON line per scan (and per image) instead of publishing.
    #[arg(long)]
    dump: bool,
    /// Frames per second (overrides replay.rate_hz; 0 = the recorded times).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// No pacing: as fast as possible.
    #[arg(long)]
    fast: bool,
    /// Replay again and again.
    #[arg(long = "loop")]
    looped: bool,
    /// Ring selection: hdl64 (all) or hdl64-16 (every 4th ring).
    #[arg(long)]
    sensor: Option<String>,
    /// Do not publish image_2.
    #[arg(long)]
    no_images: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Replay {
    /// Sequence folder.
    sequence: String,
    /// Frames per second; 0 = the recorded times (times.txt).
    rate_hz: f64,
    /// No pacing.
    fast: bool,
    /// Loop.
    r#loop: bool,
    /// hdl64 or hdl64-16.
    sensor: String,
    /// Publish image_2 frames.
    images: bool,
    /// `wall`: stamps are the wall-clock time of publishing; `log`: times.txt seconds.
    stamps: String,
}

impl Default for Replay {
    fn default() -> Self {
        Replay {
            sequence: String::new(),
            rate_hz: 0.0,
            fast: false,
            r#loop: false,
            sensor: "hdl64".to_string(),
            images: true,
            stamps: "wall".to_string(),
        }
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Config {
    output: OutputConfig,
    replay: Replay,
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut cfg: Config = oneshot_drivers::config::load("KITTI", args.config.as_deref())?;
    if let Some(s) = &args.sequence {
        cfg.replay.sequence = s.display().to_string();
    }
    if let Some(r) = args.rate_hz {
        cfg.replay.rate_hz = r;
    }
    cfg.replay.fast |= args.fast;
    cfg.replay.r#loop |= args.looped;
    cfg.replay.images &= !args.no_images;
    if let Some(s) = &args.sensor {
        cfg.replay.sensor = s.clone();
    }
    anyhow::ensure!(
        matches!(cfg.replay.stamps.as_str(), "wall" | "log"),
        "replay.stamps: '{}' is not wall or log",
        cfg.replay.stamps
    );
    anyhow::ensure!(
        !cfg.replay.sequence.is_empty(),
        "no sequence: give --sequence or replay.sequence"
    );
    let seq = Sequence::open(std::path::Path::new(&cfg.replay.sequence))?;
    let rings = RingAssigner::kitti(&cfg.replay.sensor)
        .with_context(|| format!("replay.sensor '{}'", cfg.replay.sensor))?;
    let frames = seq.frames().to_vec();
    anyhow::ensure!(!frames.is_empty(), "'{}' has no scans", cfg.replay.sequence);
    let stop = runtime::stop_flag().context("installing signal handlers")?;
    let mut sink = Sink::new(args.dump, "oneshot-kitti-replay", &cfg.output)?;
    let mut c = Counters::default();
    let mut log = CounterLog::new("oneshot-kitti-replay", cfg.output.log_every_s);
    let rate = if cfg.replay.fast { 0.0 } else { 1.0 };
    let mut pacer = Pacer::new(rate);
    let mut frame = ScanFrame::new(SensorModelCode::Hdl64, 64, 2083);
    let mut image_seq = 0u64;
    let start_ns = runtime::now_ns();
    let mut pass = 0u64;
    'replay: loop {
        pacer.reset();
        for (k, &i) in frames.iter().enumerate() {
            let t_log_s = if cfg.replay.rate_hz > 0.0 {
                k as f64 / cfg.replay.rate_hz
            } else {
                seq.time_s(i).unwrap_or(k as f64 * 0.1)
            };
            if !pacer.wait((t_log_s.max(0.0) * 1e9) as u64, &stop) {
                break 'replay;
            }
            c.packets += 1;
            let points = match seq.read_scan(i) {
                Ok(p) => p,
                Err(e) => {
                    runtime::count_bad(&mut c, "bad_scan", &e);
                    continue;
                }
            };
            let stamp_ns = if cfg.replay.stamps == "log" {
                (t_log_s.max(0.0) * 1e9) as u64
            } else {
                runtime::now_ns().max(start_ns)
            };
            rings.fill(&points, None, &mut frame);
            frame.stamp_ns = stamp_ns;
            frame.complete = true;
            // The image first: a daemon fusing the camera takes the image it holds when
            // the scan arrives (`[camera] max_offset_s`), so the scan's own image is there.
            if cfg.replay.images {
                match seq.read_image(i) {
                    Ok(Some(img)) => {
                        let mut ic = Counters::default();
                        if sink.image(image_seq, stamp_ns, &img, &cfg.output, &mut ic) {
                            image_seq += 1;
                        }
                        c.dropped += ic.dropped;
                    }
                    Ok(None) => {}
                    Err(e) => runtime::count_bad(&mut c, "bad_image", &e),
                }
            }
            sink.scan(&frame, &cfg.output, &mut c);
            log.tick(&c, &mut sink);
        }
        pass += 1;
        if !cfg.replay.r#loop || runtime::stopped(&stop) {
            break;
        }
    }
    eprintln!("oneshot-kitti-replay: {pass} pass(es), {image_seq} image(s)");
    log.last(&c, &mut sink);
    Ok(())
}
