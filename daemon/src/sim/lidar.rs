//! The spinning LiDAR: one ray per beam and column, range noise, dropouts, reflectance
//! by material and incidence, points in the LiDAR frame ordered ring by ring.

use super::geometry::{Ray, V3};
use super::world::{Prim, Scratch, World};
use crate::cloud::Point;
use crate::sensor::SensorModel;
use nalgebra::Matrix4;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A simulated scan: points in the LiDAR frame and their labels (instance << 16 | class).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan {
    /// Points, ring 0 (highest) first, then by column.
    pub points: Vec<Point>,
    /// SemanticKITTI labels, one per point.
    pub labels: Vec<u32>,
    /// Ring of each point.
    pub rings: Vec<u16>,
}

/// A LiDAR with precomputed beam directions.
#[derive(Debug, Clone)]
pub struct Lidar {
    /// The beam table.
    pub sensor: SensorModel,
    dirs: Vec<V3>,
    /// Random dropout probability per ray.
    pub dropout: f32,
}

/// Rotation and translation of a pose as `f32`.
pub fn pose_f32(t: &Matrix4<f64>) -> ([[f32; 3]; 3], V3) {
    let mut r = [[0.0f32; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = t[(i, j)] as f32;
        }
    }
    (
        r,
        V3::new(t[(0, 3)] as f32, t[(1, 3)] as f32, t[(2, 3)] as f32),
    )
}

/// `R v`.
#[inline]
pub fn rotate(r: &[[f32; 3]; 3], v: V3) -> V3 {
    V3::new(
        r[0][0] * v.x + r[0][1] * v.y + r[0][2] * v.z,
        r[1][0] * v.x + r[1][1] * v.y + r[1][2] * v.z,
        r[2][0] * v.x + r[2][1] * v.y + r[2][2] * v.z,
    )
}

fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

impl Lidar {
    /// Precomputes the beam directions of `sensor` (column 0 at azimuth +180°, clockwise
    /// seen from above, as in [`crate::sensor`]).
    pub fn new(sensor: SensorModel) -> Lidar {
        let step = sensor.azimuth_step_rad();
        let mut dirs = Vec::with_capacity(sensor.rings() * sensor.columns);
        for &e in &sensor.elevations_deg {
            let e = e.to_radians();
            for c in 0..sensor.columns {
                let az = std::f32::consts::PI - c as f32 * step;
                dirs.push(V3::new(e.cos() * az.cos(), e.cos() * az.sin(), e.sin()));
            }
        }
        Lidar {
            sensor,
            dirs,
            dropout: 0.01,
        }
    }

    /// Scans `world` (drive `drive`) from `t_world_lidar` (simulation frame), with the
    /// dynamic primitives of this instant; `key` (unique per scan) seeds the noise and
    /// the porous volumes.
    pub fn scan(
        &self,
        world: &World,
        drive: usize,
        t_world_lidar: &Matrix4<f64>,
        dynamic: &[&Prim],
        key: u64,
        scratch: &mut Scratch,
    ) -> Scan {
        let (r, o) = pose_f32(t_world_lidar);
        let mut rng = ChaCha8Rng::seed_from_u64(key);
        let s = &self.sensor;
        let n = self.dirs.len();
        let mut out = Scan {
            points: Vec::with_capacity(n),
            labels: Vec::with_capacity(n),
            rings: Vec::with_capacity(n),
        };
        let max_range = s.max_range_m;
        for (i, &dl) in self.dirs.iter().enumerate() {
            let d = rotate(&r, dl);
            let ray = Ray { o, d };
            let rkey = key.wrapping_mul(0x1000_0000_01B3) ^ i as u64;
            let hit = world.cast(&ray, max_range, drive, rkey, dynamic, scratch);
            // Draw noise for every ray so the random stream does not depend on hits.
            let noise = gaussian(&mut rng);
            let drop_u: f32 = rng.random_range(0.0..1.0);
            let refl_noise = gaussian(&mut rng);
            let Some(hit) = hit else { continue };
            let p = o + d * hit.t;
            let surf = world.surface(hit, p, dynamic);
            let cos_inc = (-surf.normal.dot(d)).abs().clamp(0.0, 1.0);
            // Dark or grazing surfaces return less often and not as far.
            let p_drop = self.dropout
                + 0.25 * (1.0 - cos_inc).powi(6)
                + 0.1 * (1.0 - surf.reflectance).powi(4);
            let reach = max_range * (0.45 + surf.reflectance).min(1.0);
            if drop_u < p_drop || hit.t > reach {
                continue;
            }
            let range = hit.t + noise * s.range_noise_m;
            if range < s.min_range_m || range > max_range {
                continue;
            }
            let q = dl * range;
            let refl =
                (surf.reflectance * (0.55 + 0.45 * cos_inc) + 0.02 * refl_noise).clamp(0.0, 1.0);
            out.points.push(Point {
                x: q.x,
                y: q.y,
                z: q.z,
                intensity: refl,
            });
            out.labels.push((surf.instance << 16) | surf.class as u32);
            out.rings.push((i / s.columns) as u16);
        }
        out
    }
}
