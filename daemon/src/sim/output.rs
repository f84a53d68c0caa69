//! KITTI odometry output: calibration, poses in the camera-0 convention, scans, labels,
//! times and the README that documents the frames.

use super::SimError;
use super::lidar::Scan;
use nalgebra::Matrix4;
use std::fmt::Write as _;
use std::path::Path;

/// KITTI odometry sequence 00 `Tr` (velodyne → camera 0), row-major 3×4.
pub const KITTI_TR: [f64; 12] = [
    4.276802385584e-04,
    -9.999672484946e-01,
    -8.084491683471e-03,
    -1.198459927713e-02,
    -7.210626507497e-03,
    8.081198471645e-03,
    -9.999413164504e-01,
    -5.403984729748e-02,
    9.999738645903e-01,
    4.859485810390e-04,
    -7.206933692422e-03,
    -2.921968648686e-01,
];

/// KITTI odometry sequence 00 projection matrices P0..P3 (row-major 3×4).
pub const KITTI_P: [[f64; 12]; 4] = [
    [
        718.856, 0.0, 607.1928, 0.0, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0,
    ],
    [
        718.856, 0.0, 607.1928, -386.1448, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0,
    ],
    [
        718.856,
        0.0,
        607.1928,
        45.38225,
        0.0,
        718.856,
        185.2157,
        -0.1130887,
        0.0,
        0.0,
        1.0,
        3.779761e-03,
    ],
    [
        718.856,
        0.0,
        607.1928,
        -337.2877,
        0.0,
        718.856,
        185.2157,
        2.369057,
        0.0,
        0.0,
        1.0,
        4.915215e-03,
    ],
];

/// A 3×4 row-major matrix made 4×4.
pub fn mat4_from_3x4(v: &[f64; 12]) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    for r in 0..3 {
        for c in 0..4 {
            m[(r, c)] = v[r * 4 + c];
        }
    }
    m
}

/// `Tr` as a 4×4 matrix (T_cam0_lidar).
pub fn kitti_tr() -> Matrix4<f64> {
    mat4_from_3x4(&KITTI_TR)
}

/// `Tr⁻¹` (the exact inverse: KITTI's `Tr` is only nearly orthonormal).
pub fn kitti_tr_inv() -> Matrix4<f64> {
    let tr = kitti_tr();
    tr.try_inverse().unwrap_or_else(|| rigid_inverse(&tr))
}

/// Inverse of a rigid transform.
pub fn rigid_inverse(t: &Matrix4<f64>) -> Matrix4<f64> {
    let r = t.fixed_view::<3, 3>(0, 0).transpose();
    let p = -(r * t.fixed_view::<3, 1>(0, 3));
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
    m
}

/// `P(i) = Tr · T_world_lidar · Tr⁻¹` (camera-0 pose in the camera-0 frame of frame 0).
pub fn camera_pose(t_world_lidar: &Matrix4<f64>) -> Matrix4<f64> {
    kitti_tr() * t_world_lidar * kitti_tr_inv()
}

/// `T_world_lidar = Tr⁻¹ · P · Tr`.
pub fn lidar_pose_from_camera(p: &Matrix4<f64>) -> Matrix4<f64> {
    kitti_tr_inv() * p * kitti_tr()
}

/// C `printf("%.{prec}e")`: `1.000000e+00`.
pub fn fmt_e(v: f64, prec: usize) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    let s = format!("{v:.prec$e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let exp: i32 = e.parse().unwrap_or(0);
            format!("{m}e{}{:02}", if exp < 0 { '-' } else { '+' }, exp.abs())
        }
        None => s,
    }
}

/// One `poses.txt` line: the 3×4 top of `p`, `%e`.
pub fn pose_line(p: &Matrix4<f64>) -> String {
    let mut s = String::new();
    for r in 0..3 {
        for c in 0..4 {
            if !s.is_empty() {
                s.push(' ');
            }
            // Rounding noise of Tr · I · Tr⁻¹ is written as the exact value.
            let v = p[(r, c)];
            let v = if v.abs() < 1e-12 {
                0.0
            } else if (v - 1.0).abs() < 1e-12 {
                1.0
            } else {
                v
            };
            s.push_str(&fmt_e(v, 6));
        }
    }
    s
}

/// The `calib.txt` text (KITTI 00 values).
pub fn calib_text() -> String {
    let mut s = String::new();
    let row = |v: &[f64; 12]| {
        v.iter()
            .map(|x| fmt_e(*x, 12))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for (i, p) in KITTI_P.iter().enumerate() {
        let _ = writeln!(s, "P{i}: {}", row(p));
    }
    let _ = writeln!(s, "Tr: {}", row(&KITTI_TR));
    s
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `velodyne/NNNNNN.bin` and `labels/NNNNNN.label` of one scan.
pub fn write_scan(seq_dir: &Path, frame: usize, scan: &Scan) -> Result<(), SimError> {
    let mut bin = Vec::with_capacity(scan.points.len() * 16);
    for p in &scan.points {
        for v in [p.x, p.y, p.z, p.intensity] {
            bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    let path = seq_dir.join("velodyne").join(format!("{frame:06}.bin"));
    std::fs::write(&path, &bin).map_err(io_err(&path))?;
    let mut lab = Vec::with_capacity(scan.labels.len() * 4);
    for l in &scan.labels {
        lab.extend_from_slice(&l.to_le_bytes());
    }
    let path = seq_dir.join("labels").join(format!("{frame:06}.label"));
    std::fs::write(&path, &lab).map_err(io_err(&path))
}

/// Writes a text file.
pub fn write_text(path: &Path, text: &str) -> Result<(), SimError> {
    std::fs::write(path, text).map_err(io_err(path))
}

/// Creates a folder.
pub fn mkdir(path: &Path) -> Result<(), SimError> {
    std::fs::create_dir_all(path).map_err(io_err(path))
}

/// The README written beside the dataset.
pub fn readme(preset: &str, seed: u64, sensor: &str, scale: f32, counts: &[usize]) -> String {
    format!(
        "# Synthetic dataset: oneshot sim\n\n\
Preset `{preset}`, seed {seed}, sensor `{sensor}`, scale {scale}. Generated by \
`oneshot sim`; the same seed and flags give the same bytes.\n\n\
## Layout (KITTI odometry)\n\n\
- `sequences/00/`: the mapping drive ({m} scans). `sequences/01/`: the query drive \
({q} scans), later, over part of the same streets: partly in the same lane, partly in \
another lane, partly in the opposite direction.\n\
- `velodyne/NNNNNN.bin`: float32 little-endian x y z reflectance per point, in the LiDAR \
frame (x forward, y left, z up; sensor 1.73 m above the ground). Points are ordered ring \
by ring (ring 0 = highest beam), then by column (column 0 at azimuth +180 degrees, \
clockwise seen from above). Rays without a return (sky, dropouts) are omitted.\n\
- `labels/NNNNNN.label`: uint32 little-endian per point, `instance << 16 | class` \
(SemanticKITTI classes: car 10, person 30, road 40, parking 44, sidewalk 48, other-ground \
49, building 50, fence 51, other-structure 52, vegetation 70, trunk 71, terrain 72, pole \
80, traffic-sign 81). Stuff has instance 0. One physical object has the same instance id \
in both drives; parked cars that moved between the drives and moving cars and pedestrians \
get ids of their own.\n\
- `poses.txt`: per scan the 3x4 row-major camera-0 pose P(i), `%e`.\n\
- `calib.txt`: P0..P3 and `Tr` (velodyne to camera 0), KITTI odometry 00 values.\n\
- `times.txt`: seconds since the start of the sequence.\n\
- `image_2/NNNNNN.png`: with `--camera`, the left colour camera (1241x376, P2).\n\n\
## Frames\n\n\
The LiDAR pose of frame i is `T_world_lidar(i) = Tr^-1 * P(i) * Tr` (P(i) made 4x4). \
The world frame is the LiDAR frame at frame 0 of the MAPPING drive (sequence 00), so \
P(0) of sequence 00 is the identity, and BOTH sequences' poses are given in that one \
frame: the ground-truth pose of a query scan in the map is read directly from \
`sequences/01/poses.txt`.\n\n\
`sim.json` records the preset, seed, sensor, scale, foliage model, version and counts.\n",
        m = counts.first().copied().unwrap_or(0),
        q = counts.get(1).copied().unwrap_or(0),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_style_exponent() {
        assert_eq!(fmt_e(1.0, 6), "1.000000e+00");
        assert_eq!(fmt_e(0.0, 6), "0.000000e+00");
        assert_eq!(fmt_e(-0.0, 6), "0.000000e+00");
        assert_eq!(fmt_e(-0.00316351, 6), "-3.163510e-03");
        assert_eq!(fmt_e(718.856, 12), "7.188560000000e+02");
        assert_eq!(fmt_e(1.5e-120, 2), "1.50e-120");
    }

    #[test]
    fn calib_matches_kitti_text() {
        let c = calib_text();
        assert!(c.starts_with("P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02"));
        assert!(c.contains(
            "P2: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 4.538225000000e+01"
        ));
        assert!(c.contains("Tr: 4.276802385584e-04 -9.999672484946e-01"));
        assert_eq!(c.lines().count(), 5);
    }

    #[test]
    fn pose_round_trip() {
        let mut t = Matrix4::identity();
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        t[(0, 0)] = c;
        t[(0, 1)] = -s;
        t[(1, 0)] = s;
        t[(1, 1)] = c;
        t[(0, 3)] = 12.0;
        t[(1, 3)] = -4.0;
        t[(2, 3)] = 0.5;
        let p = camera_pose(&t);
        let back = lidar_pose_from_camera(&p);
        assert!((back - t).norm() < 1e-12);
        assert!((camera_pose(&Matrix4::identity()) - Matrix4::identity()).norm() < 1e-12);
        // Forward motion of the LiDAR (x) is forward motion of the camera (z).
        let mut f = Matrix4::identity();
        f[(0, 3)] = 1.0;
        let pf = camera_pose(&f);
        assert!((pf[(2, 3)] - 1.0).abs() < 1e-3, "{pf}");
    }
}
