//! oneshot: global localization in a prior map from a single LiDAR scan.
//!
//! The library is the pipeline, one module per stage, free of IPC:
//! segmentation → description → matching → verification → pose.
//! Around it: sensor tables, datasets (KITTI layout), the simulator and the evaluation
//! protocol that measure it.

#![warn(missing_docs)]

pub mod cloud;
pub mod dataset;
pub mod describe;
pub mod eval;
pub mod frames;
pub mod io;
pub mod localizer;
pub mod map;
pub mod matching;
pub mod pose;
pub mod segment;
pub mod sensor;
pub mod sim;
pub mod verify;
