//! Datasets on disk. Real recordings and the simulator's output share the KITTI odometry
//! layout, so every tool reads them alike.

pub mod kitti;

pub use kitti::{Calib, DatasetError, Frame, Sequence};

use std::path::PathBuf;

/// The real sensor data that tests use: `$ONESHOT_SHARED_DATA`, else `../shared/data`
/// beside the project root. `None` when absent, so tests can skip with a message.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("ONESHOT_SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    dir.join("README.md").exists().then_some(dir)
}
