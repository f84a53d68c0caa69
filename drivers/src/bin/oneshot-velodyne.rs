//! `oneshot-velodyne`: VLP-16 / HDL-32E packets from UDP or a pcap, assembled into
//! rotations, published on `lidar/points` (or printed with `--dump`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use oneshot_drivers::runtime::{self, OutputConfig, PacketSourceConfig, Sink};
use oneshot_drivers::velodyne::{VelodyneAssembler, VelodyneConfig};
use serde::{Deserialize, Serialize};

/// Velodyne VLP-16 / HDL-32E driver.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML); environment ONESHOT_VELODYNE__<SECTION>__<KEY> overrides.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Replay this pcap instead of listening on UDP.
    #[arg(long)]
    pcap: Option<PathBuf>,
    /// Print one JSON line per rotation instead of publishing.
    #[arg(long)]
    dump: bool,
    /// Replay rate (overrides source.rate): 1 real time, 0 as fast as possible.
    #[arg(long)]
    rate: Option<f64>,
    /// Replay the pcap in a loop (overrides source.loop).
    #[arg(long = "loop")]
    looped: bool,
    /// Cut azimuth in degrees (overrides velodyne.cut_azimuth_deg).
    #[arg(long)]
    cut_azimuth_deg: Option<f32>,
    /// Model: auto, vlp16 or hdl32 (overrides velodyne.model).
    #[arg(long)]
    model: Option<String>,
    /// Dump or publish partial rotations too (overrides output.emit_partial).
    #[arg(long)]
    emit_partial: bool,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Config {
    output: OutputConfig,
    source: PacketSourceConfig,
    velodyne: VelodyneConfig,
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
    let mut cfg: Config = oneshot_drivers::config::load("VELODYNE", args.config.as_deref())?;
    cfg.source.apply_cli(args.rate, args.looped, "0.0.0.0:2368");
    cfg.output.emit_partial |= args.emit_partial;
    if let Some(a) = args.cut_azimuth_deg {
        cfg.velodyne.cut_azimuth_deg = a;
    }
    if let Some(m) = &args.model {
        cfg.velodyne.model = serde_json::from_value(serde_json::Value::String(m.clone()))
            .with_context(|| format!("--model {m}: expected auto, vlp16 or hdl32"))?;
    }
    let mut dec = VelodyneAssembler::new(cfg.velodyne.clone())?;
    let stop = runtime::stop_flag().context("installing signal handlers")?;
    let mut sink = Sink::new(args.dump, "oneshot-velodyne", &cfg.output)?;
    runtime::run_packets(
        "oneshot-velodyne",
        &mut dec,
        args.pcap.as_deref(),
        &cfg.source,
        &mut sink,
        &cfg.output,
        &stop,
    )?;
    Ok(())
}
