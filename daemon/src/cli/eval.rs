//! `oneshot eval ...`

use clap::Subcommand;

/// What to evaluate.
#[derive(Subcommand, Debug)]
pub enum EvalCommand {
    /// Score a localization results stream (JSON Lines) against ground-truth poses.
    Localization(super::eval_localization::Args),
    /// Score single-scan segmentation against instance labels.
    Segmentation(super::eval_segmentation::Args),
}

/// Runs one evaluation.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    match cmd {
        EvalCommand::Localization(a) => super::eval_localization::run(a),
        EvalCommand::Segmentation(a) => super::eval_segmentation::run(a),
    }
}
