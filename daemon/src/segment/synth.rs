//! Synthetic scans for tests and benchmarks: the beams of a sensor table ray-cast
//! against a flat ground plane and axis-aligned boxes.

use crate::cloud::Point;
use crate::sensor::SensorModel;

/// An axis-aligned box, sensor frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: [f32; 3],
    /// Maximum corner.
    pub max: [f32; 3],
}

fn ray_box(dir: [f32; 3], b: &Aabb) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = f32::INFINITY;
    #[allow(clippy::needless_range_loop)] // three arrays indexed by axis
    for a in 0..3 {
        if dir[a].abs() < 1e-9 {
            if 0.0 < b.min[a] || 0.0 > b.max[a] {
                return None;
            }
        } else {
            let ta = b.min[a] / dir[a];
            let tb = b.max[a] / dir[a];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// One scan: for every ring and column, the first hit of the beam against the ground
/// plane `z = ground_z_m` (when `Some`) and `boxes`, within the sensor's range limits.
/// Points come ring by ring, column by column. Returns the points and each point's
/// (ring, column).
pub fn scan(
    sensor: &SensorModel,
    ground_z_m: Option<f32>,
    boxes: &[Aabb],
) -> (Vec<Point>, Vec<super::RingColumn>) {
    let mut pts = Vec::new();
    let mut layout = Vec::new();
    let step = sensor.azimuth_step_rad();
    for (ring, &e) in sensor.elevations_deg.iter().enumerate() {
        let (se, ce) = e.to_radians().sin_cos();
        for col in 0..sensor.columns {
            // Column centre; column 0 starts at azimuth +180 deg, clockwise.
            let az = std::f32::consts::PI - (col as f32 + 0.5) * step;
            let (sa, ca) = az.sin_cos();
            let dir = [ce * ca, ce * sa, se];
            let mut best = f32::INFINITY;
            if let Some(gz) = ground_z_m
                && dir[2] < -1e-6
            {
                best = gz / dir[2];
            }
            for b in boxes {
                if let Some(t) = ray_box(dir, b) {
                    best = best.min(t);
                }
            }
            if best.is_finite() && best >= sensor.min_range_m && best <= sensor.max_range_m {
                pts.push(Point {
                    x: dir[0] * best,
                    y: dir[1] * best,
                    z: dir[2] * best,
                    intensity: 0.5,
                });
                layout.push(super::RingColumn {
                    ring: ring as u16,
                    column: col as u16,
                });
            }
        }
    }
    (pts, layout)
}

/// A street scene for tests and benchmarks: ground at −1.73 m, walls all around (every
/// beam returns), and eight cars and eight poles.
pub fn street(sensor: &SensorModel) -> (Vec<Point>, Vec<super::RingColumn>) {
    let mut boxes = vec![
        Aabb {
            min: [-40.0, 14.0, -1.73],
            max: [40.0, 15.0, 30.0],
        },
        Aabb {
            min: [-40.0, -15.0, -1.73],
            max: [40.0, -14.0, 30.0],
        },
        Aabb {
            min: [39.0, -15.0, -1.73],
            max: [40.0, 15.0, 30.0],
        },
        Aabb {
            min: [-40.0, -15.0, -1.73],
            max: [-39.0, 15.0, 30.0],
        },
    ];
    for k in 0..8 {
        let x = -30.0 + 8.0 * k as f32;
        let y = if k % 2 == 0 { 6.0 } else { -8.0 };
        boxes.push(Aabb {
            min: [x, y, -1.73],
            max: [x + 4.2, y + 1.8, -0.3],
        });
        boxes.push(Aabb {
            min: [x + 5.0, 12.0, -1.73],
            max: [x + 5.3, 12.3, 3.0],
        });
    }
    scan(sensor, Some(-1.73), &boxes)
}
