//! The evaluation protocol: one way to score any localizer or segmenter output, on
//! synthetic and on real KITTI-layout data alike.
//!
//! - [`results`]: the JSON Lines results stream a localizer writes, one record per query scan.
//! - [`localization`]: localization metrics (precision/recall, PR curve, recall at full
//!   precision, pose errors, the wake-up curve, latency percentiles) and their report.
//! - [`plot`]: PNG line plots and histograms shared by every evaluation.
//! - [`segmentation`]: segment purity and object completeness against instance labels.

pub mod localization;
pub mod plot;
pub mod results;
pub mod segmentation;
