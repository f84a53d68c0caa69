//! Point types shared by every stage.

/// One LiDAR return in the sensor frame (x forward, y left, z up), metres.
/// The layout is that of a KITTI `.bin` record: four little-endian `f32`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Point {
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Reflectance or intensity, 0..1 in KITTI files.
    pub intensity: f32,
}

impl Point {
    /// Range from the sensor origin.
    pub fn range_m(&self) -> f32 {
        (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }

    /// True when all coordinates are finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
}
