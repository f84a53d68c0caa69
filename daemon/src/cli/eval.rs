//! `oneshot eval ...`

use clap::Subcommand;

/// What to evaluate.
#[derive(Subcommand, Debug)]
pub enum EvalCommand {
    /// Descriptor retrieval (PR curve, AUC, top-10) of a model or the eigen baseline.
    Descriptors(super::eval_descriptors::Args),
    /// Score a localization results stream (JSON Lines) against ground-truth poses.
    Localization(super::eval_localization::Args),
    /// Score single-scan segmentation against instance labels.
    Segmentation(super::eval_segmentation::Args),
}

/// Runs one evaluation.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    match cmd {
        EvalCommand::Descriptors(a) => super::eval_descriptors::run(a),
        EvalCommand::Localization(a) => super::eval_localization::run(a),
        EvalCommand::Segmentation(a) => super::eval_segmentation::run(a),
    }
}
