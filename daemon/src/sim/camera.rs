//! A pinhole camera (KITTI left colour camera, P2 and `Tr`) that ray-casts the world:
//! procedural textures, Lambert lighting with a sun, and a sky.

use super::geometry::{Ray, V3};
use super::lidar::{pose_f32, rotate};
use super::output::{KITTI_P, kitti_tr};
use super::world::{HitKind, Prim, Scratch, World, class, hash01};
use image::{Rgb, RgbImage};
use nalgebra::Matrix4;

/// A rectified pinhole camera rigidly mounted with the LiDAR.
#[derive(Debug, Clone)]
pub struct Camera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The 3×4 projection matrix (camera-0 rectified frame to pixels).
    pub p: [f64; 12],
    /// `T_cam0_lidar` (`Tr`).
    pub t_cam0_lidar: Matrix4<f64>,
}

/// A rendered image and the label (instance << 16 | class) seen at each pixel
/// (0 for sky).
#[derive(Debug, Clone)]
pub struct Render {
    /// Colour image.
    pub image: RgbImage,
    /// Labels, row-major.
    pub labels: Vec<u32>,
}

impl Camera {
    /// The KITTI left colour camera (image_2): 1241×376, P2, `Tr` of sequence 00.
    pub fn kitti_left_colour() -> Camera {
        Camera {
            width: 1241,
            height: 376,
            p: KITTI_P[2],
            t_cam0_lidar: kitti_tr(),
        }
    }

    /// The same camera with the image scaled by `f` (intrinsics scaled with it).
    pub fn scaled(&self, f: f64) -> Camera {
        let mut p = self.p;
        for v in p.iter_mut().take(8) {
            *v *= f;
        }
        Camera {
            width: ((self.width as f64) * f).round().max(1.0) as u32,
            height: ((self.height as f64) * f).round().max(1.0) as u32,
            p,
            t_cam0_lidar: self.t_cam0_lidar,
        }
    }

    /// Projects a LiDAR-frame point to pixel coordinates `(u, v)`, if in front.
    pub fn project(&self, x: f32, y: f32, z: f32) -> Option<(f64, f64)> {
        let t = &self.t_cam0_lidar;
        let q = t * nalgebra::Vector4::new(x as f64, y as f64, z as f64, 1.0);
        let p = &self.p;
        let u = p[0] * q[0] + p[1] * q[1] + p[2] * q[2] + p[3];
        let v = p[4] * q[0] + p[5] * q[1] + p[6] * q[2] + p[7];
        let w = p[8] * q[0] + p[9] * q[1] + p[10] * q[2] + p[11];
        (w > 1e-6).then(|| (u / w, v / w))
    }

    /// Camera centre and the ray direction through pixel centre (col, row), LiDAR frame.
    fn rays(&self) -> (V3, Vec<V3>) {
        let p = &self.p;
        let (fx, fy, cx, cy) = (p[0], p[5], p[2], p[6]);
        // P = K [I | t]: t = K^-1 p4.
        let tz = p[11];
        let ty = (p[7] - cy * tz) / fy;
        let tx = (p[3] - cx * tz) / fx;
        let inv = self
            .t_cam0_lidar
            .try_inverse()
            .unwrap_or_else(|| super::output::rigid_inverse(&self.t_cam0_lidar));
        let c = inv * nalgebra::Vector4::new(-tx, -ty, -tz, 1.0);
        let r = inv.fixed_view::<3, 3>(0, 0);
        let mut dirs = Vec::with_capacity((self.width * self.height) as usize);
        for row in 0..self.height {
            for col in 0..self.width {
                let d = nalgebra::Vector3::new(
                    (col as f64 + 0.5 - cx) / fx,
                    (row as f64 + 0.5 - cy) / fy,
                    1.0,
                );
                let dl = (r * d).normalize();
                dirs.push(V3::new(dl[0] as f32, dl[1] as f32, dl[2] as f32));
            }
        }
        (V3::new(c[0] as f32, c[1] as f32, c[2] as f32), dirs)
    }

    /// Renders the world from the LiDAR pose `t_world_lidar` (simulation frame).
    pub fn render(
        &self,
        world: &World,
        drive: usize,
        t_world_lidar: &Matrix4<f64>,
        dynamic: &[&Prim],
        key: u64,
        scratch: &mut Scratch,
    ) -> Render {
        let (r, o) = pose_f32(t_world_lidar);
        let (c_l, dirs) = self.rays();
        let origin = rotate(&r, c_l) + o;
        let sun = V3::new(0.45, 0.3, 0.84).normalized();
        let mut image = RgbImage::new(self.width, self.height);
        let mut labels = vec![0u32; dirs.len()];
        for (i, &dl) in dirs.iter().enumerate() {
            let d = rotate(&r, dl);
            let ray = Ray { o: origin, d };
            let row = i as u32 / self.width;
            let col = i as u32 % self.width;
            let rkey = key.wrapping_mul(0x1000_0000_01B3) ^ i as u64;
            let px = match world.cast(&ray, 200.0, drive, rkey, dynamic, scratch) {
                None => {
                    let a = (row as f32 / self.height as f32).clamp(0.0, 1.0);
                    [
                        (110.0 + 80.0 * a) as u8,
                        (160.0 + 60.0 * a) as u8,
                        (230.0 + 20.0 * a) as u8,
                    ]
                }
                Some(hit) => {
                    let p = ray.o + ray.d * hit.t;
                    let s = world.surface(hit, p, dynamic);
                    labels[i] = (s.instance << 16) | s.class as u32;
                    let lambert = s.normal.dot(sun).max(0.0);
                    let light = 0.4 + 0.6 * lambert;
                    let pattern = texture(s.class, s.instance, p, hit.kind);
                    let fog = (hit.t / 250.0).min(0.6);
                    s.colour.map(|c| {
                        let v = c as f32 * light * pattern;
                        (v * (1.0 - fog) + 200.0 * fog).clamp(0.0, 255.0) as u8
                    })
                }
            };
            image.put_pixel(col, row, Rgb(px));
        }
        Render { image, labels }
    }
}

/// Procedural texture factor: windows on buildings, speckle on vegetation and terrain,
/// a checker on other objects.
fn texture(cls: u16, instance: u32, p: V3, kind: HitKind) -> f32 {
    match cls {
        class::BUILDING => {
            let along = (p.x + p.y) / 1.4;
            let up = p.z / 1.5;
            let wx = along - along.floor();
            let wz = up - up.floor();
            if (0.25..0.75).contains(&wx) && (0.3..0.8).contains(&wz) {
                0.55
            } else {
                1.0
            }
        }
        class::VEGETATION | class::TERRAIN => {
            let h = hash01(
                ((p.x * 4.0).floor() as i64 as u64) << 32 ^ ((p.y * 4.0).floor() as i64 as u64),
                (p.z * 4.0).floor() as i64 as u64,
            );
            0.75 + 0.35 * h
        }
        _ if matches!(kind, HitKind::Ground) => 1.0,
        _ => {
            let c = ((p.x * 2.0).floor() + (p.y * 2.0).floor() + (p.z * 2.0).floor()) as i64;
            let base = 0.85 + 0.15 * hash01(instance as u64, 7);
            if c.rem_euclid(2) == 0 {
                base
            } else {
                base * 0.85
            }
        }
    }
}
