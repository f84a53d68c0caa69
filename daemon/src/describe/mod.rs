//! Segment descriptors: SegMap voxelization and learned descriptors run with ONNX
//! Runtime.

pub mod dataset;
pub mod onnx;
pub mod retrieval;
pub mod voxel;
