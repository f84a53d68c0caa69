//! Ouster (to do).
