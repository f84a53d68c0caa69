//! `oneshot sim`: simulate a preset into a KITTI-layout dataset, or print statistics.

use anyhow::{Context, bail};
use oneshot::sim::{self, SimConfig, stats};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Arguments of `oneshot sim`.
#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// Preset: urban-loop, suburb, campus-season.
    #[arg(long)]
    pub preset: Option<String>,
    /// Random seed of the world and the drives.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output dataset folder (written atomically).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Sensor: vlp16 (default), hdl64, hdl64-16, os1-64. With --stats: keep only the
    /// rings of this table (hdl64-16 of a 64-beam cloud).
    #[arg(long)]
    pub sensor: Option<String>,
    /// Render camera images (image_2).
    #[arg(long)]
    pub camera: bool,
    /// Size of the drives and the world relative to the preset.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Foliage model: clumps (default; leaf clumps, as real scans of trees look) or
    /// per-ray (before sim version 2; reproduces the shipped models' training worlds).
    #[arg(long, default_value = "clumps")]
    pub foliage: String,
    /// Drive along the LiDAR trajectory of a KITTI poses.txt.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Print per-scan statistics of the sequences under this folder.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// With --stats: also write them as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    if let Some(dir) = &args.stats {
        let filter = args
            .sensor
            .as_deref()
            .map(stats::RingFilter::for_sensor)
            .transpose()?;
        let mut all = Vec::new();
        for seq in stats::sequence_dirs(dir)? {
            all.push(stats::sequence_stats(&seq, filter.as_ref())?);
        }
        print!("{}", stats::table(&all));
        if let Some(j) = &args.json {
            let text = serde_json::to_string_pretty(&all)?;
            oneshot::io::write_atomic(j, text.as_bytes())?;
        }
        return Ok(());
    }
    let Some(preset) = args.preset else {
        bail!("give --preset NAME and --out DIR (or --stats DIR)");
    };
    let Some(out) = args.out else {
        bail!("give --out DIR");
    };
    let trajectory = args
        .trajectory
        .as_deref()
        .map(sim::read_trajectory)
        .transpose()?;
    let config = SimConfig {
        preset,
        seed: args.seed,
        sensor: args.sensor.unwrap_or_else(|| "vlp16".to_string()),
        scale: args.scale,
        camera: args.camera,
        trajectory,
        foliage: sim::Foliage::by_name(&args.foliage)?,
    };
    let s = sim::Sim::new(config)?;
    let summary = s
        .write(&out, std::io::stderr().is_terminal())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!(
        "wrote {}: {} + {} scans, {} objects ({} primitives)",
        out.display(),
        summary.scans[0],
        summary.scans[1],
        summary.static_objects,
        summary.primitives
    );
    Ok(())
}
