//! `oneshot-sim`: the simulator as a live LiDAR, driving through its world at the
//! sensor's rate and publishing each scan on `lidar/points` (or `--dump`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use oneshot::sim::{Sim, SimConfig, world::Scratch};
use oneshot_drivers::cloud::RingAssigner;
use oneshot_drivers::counters::Counters;
use oneshot_drivers::frame::ScanFrame;
use oneshot_drivers::runtime::{self, CounterLog, OutputConfig, Pacer, Sink};
use oneshot_frames::SensorModelCode;
use serde::{Deserialize, Serialize};

/// Simulated LiDAR.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML); environment ONESHOT_SIM__<SECTION>__<KEY> overrides.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print one JSON line per scan instead of publishing.
    #[arg(long)]
    dump: bool,
    /// World preset (overrides sim.preset).
    #[arg(long)]
    preset: Option<String>,
    /// Seed (overrides sim.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Scale of the drives (overrides sim.scale).
    #[arg(long)]
    scale: Option<f32>,
    /// Drive: 0 mapping, 1 query (overrides sim.drive).
    #[arg(long)]
    drive: Option<usize>,
    /// Stop after this many scans (overrides sim.frames; 0 = the whole drive).
    #[arg(long)]
    frames: Option<usize>,
    /// No pacing: as fast as the simulator renders.
    #[arg(long)]
    fast: bool,
    /// Drive again and again.
    #[arg(long = "loop")]
    looped: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct SimSection {
    /// urban-loop, suburb or campus-season.
    preset: String,
    /// World seed.
    seed: u64,
    /// Drive length relative to the preset.
    scale: f32,
    /// Beam table (vlp16, hdl32, hdl64, os0-32, os1-64, ...).
    sensor: String,
    /// 0 = the mapping drive, 1 = the query drive.
    drive: usize,
    /// Scans to publish per pass (0 = the whole drive).
    frames: usize,
    /// Scans per second; 0 = the sensor's rate.
    rate_hz: f64,
    /// No pacing.
    fast: bool,
    /// Loop.
    r#loop: bool,
}

impl Default for SimSection {
    fn default() -> Self {
        SimSection {
            preset: "urban-loop".to_string(),
            seed: 1,
            scale: 0.05,
            sensor: "vlp16".to_string(),
            drive: 1,
            frames: 0,
            rate_hz: 0.0,
            fast: false,
            r#loop: false,
        }
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Config {
    output: OutputConfig,
    sim: SimSection,
}

fn model_code(name: &str) -> SensorModelCode {
    match name {
        "vlp16" => SensorModelCode::Vlp16,
        "hdl32" => SensorModelCode::Hdl32,
        "hdl64" => SensorModelCode::Hdl64,
        "os0-32" => SensorModelCode::Os0_32,
        "os1-64" => SensorModelCode::Os1_64,
        "os1-128" => SensorModelCode::Os1_128,
        _ => SensorModelCode::Custom,
    }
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
    let mut cfg: Config = oneshot_drivers::config::load("SIM", args.config.as_deref())?;
    let s = &mut cfg.sim;
    if let Some(v) = &args.preset {
        s.preset = v.clone();
    }
    if let Some(v) = args.seed {
        s.seed = v;
    }
    if let Some(v) = args.scale {
        s.scale = v;
    }
    if let Some(v) = args.drive {
        s.drive = v;
    }
    if let Some(v) = args.frames {
        s.frames = v;
    }
    s.fast |= args.fast;
    s.r#loop |= args.looped;
    anyhow::ensure!(s.drive <= 1, "sim.drive: {} is not 0 or 1", s.drive);
    let mut sc = SimConfig::new(&s.preset, s.seed, s.scale);
    sc.sensor = s.sensor.clone();
    let sim = Sim::new(sc).context("building the simulation")?;
    let sensor = sim.lidar.sensor.clone();
    let rate_hz = if s.rate_hz > 0.0 {
        s.rate_hz
    } else {
        f64::from(sensor.rate_hz)
    };
    let total = sim.frames(s.drive);
    let n = if s.frames == 0 {
        total
    } else {
        s.frames.min(total)
    };
    eprintln!(
        "oneshot-sim: {} seed {} drive {} ({} of {total} frames), {} at {rate_hz} Hz",
        s.preset, s.seed, s.drive, n, sensor.name
    );
    let rings = RingAssigner::ideal(&sensor, model_code(&sensor.name));
    let stop = runtime::stop_flag().context("installing signal handlers")?;
    let mut sink = Sink::new(args.dump, "oneshot-sim", &cfg.output)?;
    let mut c = Counters::default();
    let mut log = CounterLog::new("oneshot-sim", cfg.output.log_every_s);
    let mut pacer = Pacer::new(if s.fast { 0.0 } else { 1.0 });
    let mut scratch = Scratch::default();
    let mut frame = ScanFrame::new(model_code(&sensor.name), rings.rings(), 0);
    'drive: loop {
        pacer.reset();
        for i in 0..n {
            if !pacer.wait((i as f64 / rate_hz * 1e9) as u64, &stop) {
                break 'drive;
            }
            let scan = sim.scan(s.drive, i, &mut scratch);
            c.packets += 1;
            let left_out = rings.fill(&scan.points, Some(&scan.rings), &mut frame);
            if left_out > 0 {
                runtime::count_bad(
                    &mut c,
                    "non_finite_points",
                    &format!("{left_out} simulated points were not finite"),
                );
            }
            frame.stamp_ns = runtime::now_ns();
            frame.complete = true;
            sink.scan(&frame, &cfg.output, &mut c);
            log.tick(&c, &mut sink);
        }
        if !s.r#loop || runtime::stopped(&stop) {
            break;
        }
    }
    log.last(&c, &mut sink);
    Ok(())
}
