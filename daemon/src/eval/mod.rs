//! Work in progress.
pub mod segmentation;
