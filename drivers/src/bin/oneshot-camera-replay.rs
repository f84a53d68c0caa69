//! `oneshot-camera-replay`: the PNG images of a folder, in name order, published on
//! `camera/image` (RGB8) with timestamps from `times.txt` (seconds, one line per image)
//! or a fixed rate.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Parser;
use oneshot_drivers::counters::Counters;
use oneshot_drivers::runtime::{self, CounterLog, OutputConfig, Pacer, Sink};
use serde::{Deserialize, Serialize};

/// Camera image-folder replay.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Configuration file (TOML); environment ONESHOT_CAMERA__<SECTION>__<KEY> overrides.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The image folder (overrides replay.folder).
    #[arg(long)]
    folder: Option<PathBuf>,
    /// Print one JSON line per image instead of publishing.
    #[arg(long)]
    dump: bool,
    /// Images per second (overrides replay.rate_hz; 0 = times.txt).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// No pacing.
    #[arg(long)]
    fast: bool,
    /// Replay again and again.
    #[arg(long = "loop")]
    looped: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Replay {
    /// Folder of PNG images.
    folder: String,
    /// Timestamps file (seconds, one per image); relative paths are in the folder; used
    /// when rate_hz = 0.
    times: String,
    /// Images per second; 0 = the times file (10 Hz when it is absent).
    rate_hz: f64,
    /// No pacing.
    fast: bool,
    /// Loop.
    r#loop: bool,
}

impl Default for Replay {
    fn default() -> Self {
        Replay {
            folder: String::new(),
            times: "times.txt".to_string(),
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
    replay: Replay,
}

fn images(folder: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("reading '{}'", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    v.sort();
    Ok(v)
}

fn times(path: &Path) -> anyhow::Result<Option<Vec<f64>>> {
    if !path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading '{}'", path.display()))?;
    let mut v = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        let t: f64 = l
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .with_context(|| {
                format!(
                    "'{}' line {}: '{l}' is not a time in seconds",
                    path.display(),
                    i + 1
                )
            })?;
        v.push(t);
    }
    Ok(Some(v))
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
    let mut cfg: Config = oneshot_drivers::config::load("CAMERA", args.config.as_deref())?;
    if let Some(f) = &args.folder {
        cfg.replay.folder = f.display().to_string();
    }
    if let Some(r) = args.rate_hz {
        cfg.replay.rate_hz = r;
    }
    cfg.replay.fast |= args.fast;
    cfg.replay.r#loop |= args.looped;
    anyhow::ensure!(
        !cfg.replay.folder.is_empty(),
        "no folder: give --folder or replay.folder"
    );
    let folder = PathBuf::from(&cfg.replay.folder);
    let files = images(&folder)?;
    anyhow::ensure!(
        !files.is_empty(),
        "'{}' holds no .png images",
        folder.display()
    );
    let stamps = if cfg.replay.rate_hz > 0.0 {
        None
    } else {
        times(&folder.join(&cfg.replay.times))?
    };
    if let Some(t) = &stamps {
        anyhow::ensure!(
            t.len() >= files.len(),
            "replay.times: {} times for {} images",
            t.len(),
            files.len()
        );
    }
    let rate = if cfg.replay.rate_hz > 0.0 {
        cfg.replay.rate_hz
    } else {
        10.0
    };
    let stop = runtime::stop_flag().context("installing signal handlers")?;
    let mut sink = Sink::new(args.dump, "oneshot-camera-replay", &cfg.output)?;
    let mut c = Counters::default();
    let mut log = CounterLog::new("oneshot-camera-replay", cfg.output.log_every_s);
    let mut pacer = Pacer::new(if cfg.replay.fast { 0.0 } else { 1.0 });
    let start_ns = runtime::now_ns();
    let mut seq = 0u64;
    'replay: loop {
        pacer.reset();
        for (k, f) in files.iter().enumerate() {
            let t_s = stamps
                .as_ref()
                .and_then(|t| t.get(k).copied())
                .unwrap_or(k as f64 / rate);
            let t_ns = (t_s * 1e9) as u64;
            if !pacer.wait(t_ns, &stop) {
                break 'replay;
            }
            c.packets += 1;
            let img = match image::open(f) {
                Ok(i) => i.to_rgb8(),
                Err(e) => {
                    runtime::count_bad(&mut c, "bad_image", &format!("'{}': {e}", f.display()));
                    continue;
                }
            };
            // Stamps: the times file's seconds are kept as they are (a log's clock);
            // with a fixed rate they count from the start of the replay.
            let stamp_ns = if stamps.is_some() {
                t_ns
            } else {
                start_ns + t_ns
            };
            if sink.image(seq, stamp_ns, &img, &cfg.output, &mut c) {
                seq += 1;
            }
            log.tick(&c, &mut sink);
        }
        if !cfg.replay.r#loop || runtime::stopped(&stop) {
            break;
        }
    }
    log.last(&c, &mut sink);
    Ok(())
}
