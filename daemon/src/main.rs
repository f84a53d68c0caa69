//! The `oneshot` command line: the daemon and the tools around the pipeline.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod cli;

/// oneshot: tells a robot where it is in a prior map from a single LiDAR scan.
#[derive(Parser, Debug)]
#[command(name = "oneshot", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate worlds, sensors and drives into KITTI-layout datasets, or print statistics.
    Sim(cli::sim::SimArgs),
    /// Build training data (voxelized segments with object ids).
    #[command(subcommand)]
    Dataset(cli::dataset::DatasetCommand),
    /// Evaluate localization or segmentation output against ground truth.
    #[command(subcommand)]
    Eval(cli::eval::EvalCommand),
    /// Build localization maps.
    #[command(subcommand)]
    Map(cli::map::MapCommand),
    /// Localize scans in a map.
    Localize(cli::localize::Args),
    /// The daemon (oneshotd): scans in over shared memory, poses out (see systemd/).
    Run(cli::run::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => cli::sim::run(args),
        Command::Dataset(cmd) => cli::dataset::run(cmd),
        Command::Eval(cmd) => cli::eval::run(cmd),
        Command::Map(cmd) => cli::map::run(cmd),
        Command::Localize(args) => cli::localize::run(args),
        Command::Run(args) => cli::run::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // Every failure the tools report is a problem with their input or output
            // (unknown preset, malformed file, unwritable folder): exit code 2.
            ExitCode::from(2)
        }
    }
}
