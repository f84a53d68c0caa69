//! Subcommands of the `oneshot` binary; each file parses its arguments and calls the library.

pub mod dataset;
pub mod eval;
pub mod eval_descriptors;
pub mod eval_localization;
pub mod eval_segmentation;
pub mod localize;
pub mod map;
#[cfg(feature = "rerun")]
pub mod rrd;
pub mod run;
pub mod sim;
