//! oneshot's drivers: pure packet decoders (Velodyne, Ouster), pcap reading, frame
//! assembly, and the shared runtime of the driver binaries in `src/bin/`.
//!
//! The decoders are pure functions over byte slices: no I/O, no panics on any input
//! (fuzzed in `drivers/fuzz/`). Bad input is a typed error that the caller counts; a frame
//! is only handed out when it is whole (see [`frame::ScanFrame::complete`]).

pub mod cloud;
pub mod config;
pub mod counters;
pub mod frame;
pub mod net;
pub mod ouster;
pub mod runtime;
pub mod velodyne;
