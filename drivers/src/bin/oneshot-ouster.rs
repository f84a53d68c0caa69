//! `oneshot-ouster`: Ouster lidar packets from a pcap (or UDP) with the sensor's metadata
//! json, assembled into frames by frame id, published on `lidar/points` (or `--dump`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use oneshot_drivers::ouster::{Metadata, OusterAssembler, OusterConfig};
use oneshot_drivers::runtime::{self, OutputConfig, PacketSourceConfig, Sink};
use serde::{Deserialize, Serialize};

/// Ouster OS-0/OS-1 driver (legacy and RNG19/RNG15 packet profiles).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML); environment ONESHOT_OUSTER__<SECTION>__<KEY> overrides.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The sensor's metadata json (overrides ouster_driver.metadata).
    #[arg(long)]
    metadata: Option<PathBuf>,
    /// Replay this pcap instead of listening on UDP.
    #[arg(long)]
    pcap: Option<PathBuf>,
    /// Print one JSON line per frame instead of publishing.
    #[arg(long)]
    dump: bool,
    /// Replay rate (overrides source.rate): 1 real time, 0 as fast as possible.
    #[arg(long)]
    rate: Option<f64>,
    /// Replay the pcap in a loop.
    #[arg(long = "loop")]
    looped: bool,
    /// Dump or publish partial frames too.
    #[arg(long)]
    emit_partial: bool,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Config {
    output: OutputConfig,
    source: PacketSourceConfig,
    ouster: OusterConfig,
    /// Path of the metadata json.
    metadata: String,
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
    let mut cfg: Config = oneshot_drivers::config::load("OUSTER", args.config.as_deref())?;
    cfg.source.apply_cli(args.rate, args.looped, "0.0.0.0:7502");
    cfg.output.emit_partial |= args.emit_partial;
    let meta_path = args
        .metadata
        .clone()
        .or_else(|| (!cfg.metadata.is_empty()).then(|| PathBuf::from(&cfg.metadata)))
        .context("no metadata json: give --metadata or set metadata in the config")?;
    let text = std::fs::read_to_string(&meta_path)
        .with_context(|| format!("reading metadata '{}'", meta_path.display()))?;
    let meta =
        Metadata::parse(&text).with_context(|| format!("metadata '{}'", meta_path.display()))?;
    eprintln!(
        "oneshot-ouster: {} beams × {} columns, {:?} packets of {} bytes",
        meta.pixels_per_column,
        meta.columns_per_frame,
        meta.profile,
        meta.packet_bytes()
    );
    let mut dec = OusterAssembler::new(meta, cfg.ouster.clone());
    let stop = runtime::stop_flag().context("installing signal handlers")?;
    let mut sink = Sink::new(args.dump, "oneshot-ouster", &cfg.output)?;
    runtime::run_packets(
        "oneshot-ouster",
        &mut dec,
        args.pcap.as_deref(),
        &cfg.source,
        &mut sink,
        &cfg.output,
        &stop,
    )?;
    Ok(())
}
