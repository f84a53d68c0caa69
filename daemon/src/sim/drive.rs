//! Drives: paths along a street centreline (lanes, lane changes, U-turns), a speed
//! profile (accelerate, cruise, slow down in curves) and the LiDAR poses at 10 Hz.

use super::geometry::Ground;
use nalgebra::{Matrix4, Vector3};

/// A stretch of a drive along the centreline from arc length `s0` to `s1` (backwards when
/// `s1 < s0`), `offset_m` to the right of the direction of travel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// Start arc length on the centreline.
    pub s0: f32,
    /// End arc length.
    pub s1: f32,
    /// Lateral offset to the right of travel.
    pub offset_m: f32,
}

/// A polyline with arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// Vertices.
    pub pts: Vec<[f32; 2]>,
    /// Cumulative arc length at each vertex.
    pub s: Vec<f32>,
}

impl Polyline {
    /// From vertices.
    pub fn new(pts: Vec<[f32; 2]>) -> Polyline {
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                acc += (p[0] - pts[i - 1][0]).hypot(p[1] - pts[i - 1][1]);
            }
            s.push(acc);
        }
        Polyline { pts, s }
    }
    /// Total length.
    pub fn length(&self) -> f32 {
        self.s.last().copied().unwrap_or(0.0)
    }
    /// Point at arc length `s` (clamped).
    pub fn at(&self, s: f32) -> [f32; 2] {
        let n = self.pts.len();
        if n == 0 {
            return [0.0, 0.0];
        }
        if s <= 0.0 || n == 1 {
            return self.pts[0];
        }
        if s >= self.length() {
            return self.pts[n - 1];
        }
        let i = self.s.partition_point(|&v| v <= s).clamp(1, n - 1);
        let (s0, s1) = (self.s[i - 1], self.s[i]);
        let u = if s1 > s0 { (s - s0) / (s1 - s0) } else { 0.0 };
        let (a, b) = (self.pts[i - 1], self.pts[i]);
        [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
    }
    /// Unit tangent at `s` (central difference over ±1 m).
    pub fn tangent(&self, s: f32) -> [f32; 2] {
        let a = self.at(s - 1.0);
        let b = self.at(s + 1.0);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let n = dx.hypot(dy);
        if n > 1e-9 {
            [dx / n, dy / n]
        } else {
            [1.0, 0.0]
        }
    }
}

fn smooth(pts: &[[f32; 2]], half_window: usize, closed: bool) -> Vec<[f32; 2]> {
    let n = pts.len();
    if n < 3 || half_window == 0 {
        return pts.to_vec();
    }
    (0..n)
        .map(|i| {
            let mut acc = [0.0f32; 2];
            let mut cnt = 0.0;
            // Open lines: a symmetric window that shrinks at the ends keeps them fixed.
            let hw = if closed {
                half_window
            } else {
                half_window.min(i).min(n - 1 - i)
            } as isize;
            for k in -hw..=hw {
                let j = i as isize + k;
                let j = if closed {
                    j.rem_euclid(n as isize) as usize
                } else {
                    j.clamp(0, n as isize - 1) as usize
                };
                acc[0] += pts[j][0];
                acc[1] += pts[j][1];
                cnt += 1.0;
            }
            [acc[0] / cnt, acc[1] / cnt]
        })
        .collect()
}

/// Samples a centreline polyline every `step` metres, closed or open, and rounds its
/// corners (moving average over about 24 m).
pub fn sampled_centreline(vertices: &[[f32; 2]], closed: bool) -> Polyline {
    let step = 0.5;
    let mut v = vertices.to_vec();
    if closed && let Some(f) = vertices.first() {
        v.push(*f);
    }
    let raw = Polyline::new(v);
    let n = (raw.length() / step).ceil() as usize;
    let pts: Vec<[f32; 2]> = (0..n.max(1)).map(|i| raw.at(i as f32 * step)).collect();
    let mut sm = smooth(&pts, 24, closed);
    if closed && let Some(f) = sm.first().copied() {
        sm.push(f);
    }
    Polyline::new(sm)
}

/// The xy path of a drive from its pieces over a (smoothed) centreline; arc length on
/// a closed centreline wraps around.
pub fn drive_path(centre: &Polyline, closed: bool, pieces: &[Piece]) -> Polyline {
    let len = centre.length().max(1e-3);
    let wrap = |s: f32| {
        if closed {
            s.rem_euclid(len)
        } else {
            s.clamp(0.0, len)
        }
    };
    let mut pts: Vec<[f32; 2]> = Vec::new();
    let mut last_dir: Option<[f32; 2]> = None;
    for pc in pieces {
        let dir = if pc.s1 >= pc.s0 { 1.0 } else { -1.0 };
        let n = ((pc.s1 - pc.s0).abs() / 0.5).ceil().max(1.0) as usize;
        let mut piece_pts = Vec::with_capacity(n + 1);
        for i in 0..=n {
            let s = pc.s0 + dir * (i as f32 * 0.5).min((pc.s1 - pc.s0).abs());
            let c = centre.at(wrap(s));
            let t = centre.tangent(wrap(s));
            // Right of the direction of travel.
            let right = [t[1] * dir, -t[0] * dir];
            piece_pts.push([c[0] + pc.offset_m * right[0], c[1] + pc.offset_m * right[1]]);
        }
        if let (Some(prev), Some(ld), Some(first)) =
            (pts.last().copied(), last_dir, piece_pts.first())
        {
            let gap = (first[0] - prev[0]).hypot(first[1] - prev[1]);
            let t_here = centre.tangent(wrap(pc.s0));
            let travel = [t_here[0] * dir, t_here[1] * dir];
            let reversing = travel[0] * ld[0] + travel[1] * ld[1] < 0.0;
            if reversing && gap > 0.5 {
                // U-turn: half circle bulging forward.
                let c = [(prev[0] + first[0]) * 0.5, (prev[1] + first[1]) * 0.5];
                let r = gap * 0.5;
                let u = [(prev[0] - c[0]) / r, (prev[1] - c[1]) / r];
                let m = (std::f32::consts::PI * r / 0.5).ceil().max(2.0) as usize;
                for k in 1..m {
                    let th = std::f32::consts::PI * k as f32 / m as f32;
                    pts.push([
                        c[0] + r * (u[0] * th.cos() + ld[0] * th.sin()),
                        c[1] + r * (u[1] * th.cos() + ld[1] * th.sin()),
                    ]);
                }
            }
        }
        let t_end = centre.tangent(wrap(pc.s1));
        last_dir = Some([t_end[0] * dir, t_end[1] * dir]);
        pts.extend(piece_pts);
    }
    // Drop repeated points, then blend lane changes over ~10 m.
    let mut dedup: Vec<[f32; 2]> = Vec::with_capacity(pts.len());
    for p in pts {
        if dedup
            .last()
            .is_none_or(|l| (p[0] - l[0]).hypot(p[1] - l[1]) > 0.05)
        {
            dedup.push(p);
        }
    }
    let sm = smooth(&smooth(&dedup, 6, false), 6, false);
    Polyline::new(sm)
}

/// Arc length of the drive at each scan time: start at 2 m/s, accelerate at 1.5 m/s²,
/// cruise, and keep lateral acceleration below 2 m/s² in curves.
pub fn speed_profile(path: &Polyline, cruise_mps: f32, dt_s: f32) -> Vec<f32> {
    let len = path.length();
    if len <= 0.0 {
        return vec![0.0];
    }
    let ds = 0.5f32;
    let n = (len / ds).ceil() as usize + 1;
    let mut vmax: Vec<f32> = (0..n)
        .map(|i| {
            let s = i as f32 * ds;
            let t0 = path.tangent(s - 2.0);
            let t1 = path.tangent(s + 2.0);
            let dtheta = (t0[0] * t1[1] - t0[1] * t1[0]).atan2(t0[0] * t1[0] + t0[1] * t1[1]);
            let kappa = dtheta.abs() / 4.0;
            let v_curve = if kappa > 1e-6 {
                (2.0 / kappa).sqrt()
            } else {
                f32::INFINITY
            };
            v_curve.clamp(2.0, cruise_mps)
        })
        .collect();
    let (acc, dec) = (1.5f32, 2.0f32);
    vmax[0] = vmax[0].min(2.0);
    for i in 1..n {
        vmax[i] = vmax[i].min((vmax[i - 1].powi(2) + 2.0 * acc * ds).sqrt());
    }
    for i in (0..n - 1).rev() {
        vmax[i] = vmax[i].min((vmax[i + 1].powi(2) + 2.0 * dec * ds).sqrt());
    }
    let v_at = |s: f32| {
        let i = ((s / ds) as usize).min(n - 1);
        vmax[i].max(1.0)
    };
    let mut out = vec![0.0f32];
    let mut s = 0.0f32;
    loop {
        for _ in 0..4 {
            s += v_at(s) * dt_s / 4.0;
        }
        if s >= len {
            break;
        }
        out.push(s);
    }
    out
}

/// The LiDAR pose in the simulation frame at xy `p` with heading `yaw`: on the ground,
/// `mount_m` above it, pitched and rolled with the ground.
pub fn lidar_pose(ground: &Ground, p: [f32; 2], yaw: f32, mount_m: f32) -> Matrix4<f64> {
    let (gx, gy) = ground.gradient(p[0], p[1]);
    let (gx, gy) = (gx as f64, gy as f64);
    let (c, s) = ((yaw as f64).cos(), (yaw as f64).sin());
    let f = Vector3::new(c, s, gx * c + gy * s).normalize();
    let up_g = Vector3::new(-gx, -gy, 1.0).normalize();
    let left = up_g.cross(&f).normalize();
    let up = f.cross(&left);
    let z = ground.height(p[0], p[1]) as f64;
    let pos = Vector3::new(p[0] as f64, p[1] as f64, z) + up * mount_m as f64;
    let mut m = Matrix4::identity();
    for r in 0..3 {
        m[(r, 0)] = f[r];
        m[(r, 1)] = left[r];
        m[(r, 2)] = up[r];
        m[(r, 3)] = pos[r];
    }
    m
}

/// LiDAR poses (simulation frame) and arc lengths along a drive path at 10 Hz.
pub fn drive_poses(
    ground: &Ground,
    path: &Polyline,
    cruise_mps: f32,
    dt_s: f32,
    max_frames: Option<usize>,
) -> Vec<Matrix4<f64>> {
    let mut ss = speed_profile(path, cruise_mps, dt_s);
    if let Some(m) = max_frames {
        ss.truncate(m);
    }
    ss.iter()
        .map(|&s| {
            let t = path.tangent(s);
            lidar_pose(ground, path.at(s), t[1].atan2(t[0]), 1.73)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_uturn_and_speed() {
        let centre = sampled_centreline(&[[0.0, 0.0], [200.0, 0.0]], false);
        assert!((centre.length() - 199.5).abs() < 1.0);
        // Forward 3.5 m right of a +x street = y -3.5; back in the other direction = +3.5.
        let path = drive_path(
            &centre,
            false,
            &[
                Piece {
                    s0: 20.0,
                    s1: 80.0,
                    offset_m: 3.5,
                },
                Piece {
                    s0: 80.0,
                    s1: 20.0,
                    offset_m: 3.5,
                },
            ],
        );
        let a = path.at(10.0);
        assert!((a[1] + 3.5).abs() < 0.05, "{a:?}");
        let b = path.at(path.length() - 10.0);
        assert!((b[1] - 3.5).abs() < 0.05, "{b:?}");
        // The U-turn bulges beyond x = 80.
        let xmax = path.pts.iter().map(|p| p[0]).fold(f32::MIN, f32::max);
        assert!(xmax > 81.0 && xmax < 84.5, "{xmax}");
        let ss = speed_profile(&path, 10.0, 0.1);
        let steps: Vec<f32> = ss.windows(2).map(|w| w[1] - w[0]).collect();
        let vmax = steps.iter().cloned().fold(0.0, f32::max) / 0.1;
        let vmin = steps.iter().cloned().fold(f32::MAX, f32::min) / 0.1;
        assert!(vmax > 9.0 && vmax <= 10.01, "{vmax}");
        assert!(
            vmin < 3.0,
            "slows down in the U-turn / at the start: {vmin}"
        );
    }

    #[test]
    fn pose_sits_on_ground_at_mount_height() {
        let g = Ground::flat();
        let m = lidar_pose(&g, [3.0, 4.0], 0.5, 1.73);
        assert!((m[(2, 3)] - 1.73).abs() < 1e-6);
        assert!((m[(0, 0)] - 0.5f64.cos()).abs() < 1e-6);
        let r = m.fixed_view::<3, 3>(0, 0);
        assert!(((r.transpose() * r) - nalgebra::Matrix3::identity()).norm() < 1e-9);
    }
}
