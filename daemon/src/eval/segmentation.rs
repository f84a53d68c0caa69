//! Segmentation quality against instance labels (placeholder, filled below).
