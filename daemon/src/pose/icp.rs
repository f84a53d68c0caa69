//! Point-to-plane ICP of a scan (sensor frame) against a [`PointMap`] (map frame).
//!
//! Each iteration transforms the subsampled scan points with the current `T_map_sensor`,
//! pairs each with its nearest map point within the correspondence distance, and takes one
//! Gauss–Newton step on the twist δ = (x, y, z, roll, pitch, yaw) of the right
//! perturbation `T ← T · exp(δ)` (δ in the sensor frame), minimising
//! Σ ρ(nᵀ(T·p − q)) with Huber's ρ; the 6×6 normal equations are solved by Cholesky. The
//! correspondence distance shrinks geometrically from `max_correspondence_m` to
//! `min_correspondence_m`, so a start a metre or a few degrees off still converges.
//!
//! Degeneracy: the information matrix JᵀWJ is examined with its rotational rows and
//! columns scaled by the RMS range of the points (so all six directions are in metres).
//! When its smallest eigenvalue is below `degeneracy_ratio` times its largest (a single
//! plane, a featureless tunnel), the step is taken only in the well-constrained
//! eigen-directions and the result is flagged `degenerate`; the pose never becomes NaN.
//!
//! All buffers are allocated by [`Icp::new`]; [`Icp::refine`] does not allocate.

use super::{PointMap, PoseError};
use crate::cloud::Point;
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// ICP settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpConfig {
    /// Most scan voxels held (sizes the voxel table). A scan with more voxels is
    /// subsampled again with the voxel edge doubled (up to three times, then the voxels
    /// met first are kept).
    pub max_scan_voxels: usize,
    /// Voxel edge for subsampling the scan (one point per voxel), metres.
    pub scan_voxel_m: f32,
    /// Most scan points used per iteration; the voxel points are strided down to it.
    pub max_points: usize,
    /// Scan points nearer than this (the vehicle itself) are ignored, metres.
    pub min_range_m: f32,
    /// Scan points farther than this are ignored, metres.
    pub max_range_m: f32,
    /// Correspondence distance of the first iteration, metres.
    pub max_correspondence_m: f32,
    /// Final correspondence distance (also the distance of the reported fitness), metres.
    pub min_correspondence_m: f32,
    /// Factor by which the correspondence distance shrinks per iteration.
    pub correspondence_decay: f32,
    /// Huber threshold on the point-to-plane residual, metres.
    pub huber_m: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Fewest correspondences for a step (at least 6).
    pub min_correspondences: usize,
    /// Converged when a step at the final distance moves less than this, metres …
    pub translation_tolerance_m: f64,
    /// … and rotates less than this, radians.
    pub rotation_tolerance_rad: f64,
    /// Degenerate when the smallest eigenvalue of the range-scaled information matrix is
    /// below this fraction of the largest.
    pub degeneracy_ratio: f64,
    /// Standard deviation given to a degenerate eigen-direction in the covariance (metres;
    /// for rotation, divided by the RMS point range to give radians): the geometry says
    /// nothing there, so the covariance must not claim certainty.
    pub degenerate_sigma_m: f64,
    /// Floor on the residual standard deviation σ in σ²(JᵀWJ)⁻¹, metres, so a
    /// near-perfect fit (e.g. synthetic data) does not claim sub-millimetre certainty.
    pub min_residual_sigma_m: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        IcpConfig {
            max_scan_voxels: 16_384,
            scan_voxel_m: 1.0,
            max_points: 1_000,
            min_range_m: 2.0,
            max_range_m: 100.0,
            max_correspondence_m: 2.0,
            min_correspondence_m: 0.5,
            correspondence_decay: 0.7,
            huber_m: 0.3,
            max_iterations: 40,
            min_correspondences: 30,
            translation_tolerance_m: 1e-3,
            rotation_tolerance_rad: 1e-4,
            degeneracy_ratio: 1e-3,
            degenerate_sigma_m: 10.0,
            min_residual_sigma_m: 0.01,
        }
    }
}

/// The outcome of one refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The refined pose of the sensor in the map.
    pub t_map_sensor: Isometry3<f64>,
    /// Share of the used scan points whose nearest map point lies within
    /// `min_correspondence_m` at the final pose.
    pub fitness: f64,
    /// RMS of the point-to-plane residuals of those correspondences, metres.
    pub rms_residual_m: f64,
    /// Gauss–Newton iterations taken.
    pub iterations: usize,
    /// True when the last step was below the tolerances at the final distance.
    pub converged: bool,
    /// True when the geometry does not constrain all six degrees of freedom.
    pub degenerate: bool,
    /// Smallest over largest eigenvalue of the range-scaled information matrix.
    pub condition_ratio: f64,
    /// Correspondences at the final pose.
    pub correspondences: usize,
    /// Scan points used per iteration (after range filtering and subsampling).
    pub points_used: usize,
    /// Occupied scan voxels before striding to `max_points`.
    pub scan_voxels: usize,
    /// The scan voxel edge used (`scan_voxel_m`, or a multiple when the scan had more
    /// than `max_scan_voxels` voxels), metres.
    pub scan_voxel_used_m: f32,
    /// Covariance σ²(JᵀWJ)⁻¹ of the right-perturbation twist δ = (x, y, z, roll, pitch,
    /// yaw) with `T_true = T_map_sensor · exp(δ)`: translation in metres along the SENSOR
    /// axes, rotation in radians about the sensor axes; σ² is the weighted residual
    /// variance (floored at `min_residual_sigma_m`²). A degenerate eigen-direction gets
    /// the variance `degenerate_sigma_m`² instead (large, finite).
    pub covariance: Matrix6<f64>,
}

/// Point-to-plane ICP with preallocated buffers.
#[derive(Debug)]
pub struct Icp {
    config: IcpConfig,
    /// Open-addressing voxel table: 48-bit voxel key << 16 | 16-bit generation; entries
    /// of an older generation are free, so the table is cleared only when it wraps.
    table: Vec<u64>,
    generation: u16,
    voxel_points: Vec<[f32; 3]>,
    voxel_used_m: f32,
    used: Vec<[f32; 3]>,
}

struct Normal {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    count: usize,
    sq_weighted: f64,
    sq: f64,
    range_sq: f64,
}

fn hash(key: u64) -> u64 {
    // splitmix64 finaliser.
    let mut z = key.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Icp {
    /// Allocates every buffer for `config`.
    pub fn new(config: IcpConfig) -> Self {
        let max_voxels = config.max_scan_voxels.max(1);
        let table_len = (2 * max_voxels).next_power_of_two();
        Icp {
            config,
            table: vec![0; table_len],
            generation: 0,
            voxel_points: Vec::with_capacity(max_voxels),
            voxel_used_m: config.scan_voxel_m,
            used: Vec::with_capacity(config.max_points.max(1)),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &IcpConfig {
        &self.config
    }

    /// The scan points used by the last refinement (sensor frame).
    pub fn used_points(&self) -> &[[f32; 3]] {
        &self.used
    }

    fn subsample(&mut self, scan: &[Point]) {
        let mut voxel_m = self.config.scan_voxel_m.max(1e-3);
        for attempt in 0..4 {
            if self.voxelize(scan, voxel_m) || attempt == 3 {
                break;
            }
            voxel_m *= 2.0;
        }
        self.voxel_used_m = voxel_m;
        self.used.clear();
        let max_points = self.used.capacity();
        let step = self.voxel_points.len().div_ceil(max_points.max(1)).max(1);
        for p in self.voxel_points.iter().step_by(step).take(max_points) {
            self.used.push(*p);
        }
    }

    /// One point (the first) per occupied voxel into `voxel_points`; false when the
    /// voxels exceeded the capacity (those met first are kept).
    fn voxelize(&mut self, scan: &[Point], voxel_m: f32) -> bool {
        let c = &self.config;
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.table.fill(0);
            self.generation = 1;
        }
        let generation = u64::from(self.generation);
        self.voxel_points.clear();
        let capacity = self.voxel_points.capacity();
        let inv = 1.0 / voxel_m;
        let mask = self.table.len() - 1;
        let (min_sq, max_sq) = (c.min_range_m * c.min_range_m, c.max_range_m * c.max_range_m);
        for p in scan {
            if !p.is_finite() {
                continue;
            }
            let r_sq = p.x * p.x + p.y * p.y + p.z * p.z;
            if r_sq < min_sq || r_sq > max_sq {
                continue;
            }
            // 16 bits per axis: voxels 65536 apart share a key, which only merges them.
            let k = |v: f32| (((v * inv).floor() as i64) & 0xFFFF) as u64;
            let key = k(p.x) | (k(p.y) << 16) | (k(p.z) << 32);
            let mut slot = hash(key) as usize & mask;
            loop {
                let entry = self.table[slot];
                if entry & 0xFFFF != generation {
                    if self.voxel_points.len() == capacity {
                        return false;
                    }
                    self.table[slot] = (key << 16) | generation;
                    self.voxel_points.push([p.x, p.y, p.z]);
                    break;
                }
                if entry >> 16 == key {
                    break;
                }
                slot = (slot + 1) & mask;
            }
        }
        true
    }

    fn accumulate(&self, map: &PointMap, t: &Isometry3<f64>, max_distance_m: f32) -> Normal {
        let r = t.rotation.to_rotation_matrix();
        let r = r.matrix();
        let tr = t.translation.vector;
        let max_sq = max_distance_m * max_distance_m;
        let huber = self.config.huber_m;
        let mut acc = Normal {
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
            count: 0,
            sq_weighted: 0.0,
            sq: 0.0,
            range_sq: 0.0,
        };
        let (points, normals) = (map.points(), map.normals());
        for p in &self.used {
            let ps = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let pm = r * ps + tr;
            let Some((i, _)) = map.nearest_within(&[pm.x as f32, pm.y as f32, pm.z as f32], max_sq)
            else {
                continue;
            };
            let (Some(q), Some(n)) = (points.get(i), normals.get(i)) else {
                continue;
            };
            let q = Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
            let n = Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            let res = n.dot(&(pm - q));
            let ns = r.transpose() * n;
            let rot = ps.cross(&ns);
            let j = Vector6::new(ns.x, ns.y, ns.z, rot.x, rot.y, rot.z);
            let w = if res.abs() <= huber {
                1.0
            } else {
                huber / res.abs()
            };
            acc.h += (w * j) * j.transpose();
            acc.g += (w * res) * j;
            acc.count += 1;
            acc.sq_weighted += w * res * res;
            acc.sq += res * res;
            acc.range_sq += ps.norm_squared();
        }
        acc
    }

    /// Refines `initial` (`T_map_sensor`) by aligning `scan` (sensor frame) to `map`.
    /// Errors only when too few correspondences are found; degenerate geometry is a flag.
    pub fn refine(
        &mut self,
        map: &PointMap,
        scan: &[Point],
        initial: &Isometry3<f64>,
    ) -> Result<IcpResult, PoseError> {
        let finite = initial.translation.vector.iter().all(|x| x.is_finite())
            && initial.rotation.coords.iter().all(|x| x.is_finite());
        if !finite {
            return Err(PoseError::NonFinite {
                index: 0,
                what: "initial pose",
            });
        }
        self.subsample(scan);
        let c = self.config;
        let needed = c.min_correspondences.max(6);
        let min_d = c.min_correspondence_m.min(c.max_correspondence_m);
        let decay = c.correspondence_decay.clamp(0.0, 1.0);
        let mut t = *initial;
        let mut distance = c.max_correspondence_m.max(min_d);
        let mut iterations = 0;
        let mut converged = false;
        let mut degenerate = false;
        while iterations < c.max_iterations {
            let acc = self.accumulate(map, &t, distance);
            if acc.count < needed {
                return Err(PoseError::TooFewCorrespondences {
                    found: acc.count,
                    needed,
                    max_distance_m: distance,
                });
            }
            iterations += 1;
            let (step, is_degenerate) = solve(&acc, c.degeneracy_ratio);
            degenerate = is_degenerate;
            let dt = Vector3::new(step[0], step[1], step[2]);
            let dr = Vector3::new(step[3], step[4], step[5]);
            t *=
                Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::from_scaled_axis(dr));
            if distance <= min_d
                && dt.norm() < c.translation_tolerance_m
                && dr.norm() < c.rotation_tolerance_rad
            {
                converged = true;
                break;
            }
            distance = (distance * decay).max(min_d);
        }
        let acc = self.accumulate(map, &t, min_d);
        if acc.count < needed {
            return Err(PoseError::TooFewCorrespondences {
                found: acc.count,
                needed,
                max_distance_m: min_d,
            });
        }
        let (scale, eig_values, eig_vectors) = scaled_eigen(&acc);
        let l_max = eig_values.max();
        let l_min = eig_values.min();
        let condition_ratio = if l_max > 0.0 {
            (l_min / l_max).max(0.0)
        } else {
            0.0
        };
        let final_degenerate =
            degenerate || condition_ratio.is_nan() || condition_ratio < c.degeneracy_ratio;
        let sigma_sq = (acc.sq_weighted / (acc.count.saturating_sub(6).max(1)) as f64)
            .max(c.min_residual_sigma_m * c.min_residual_sigma_m);
        let mut cov_scaled = Matrix6::zeros();
        for k in 0..6 {
            let v = eig_vectors.column(k);
            let variance = if l_max > 0.0 && eig_values[k] >= c.degeneracy_ratio * l_max {
                sigma_sq / eig_values[k]
            } else {
                c.degenerate_sigma_m * c.degenerate_sigma_m
            };
            cov_scaled += v * v.transpose() * variance;
        }
        let covariance = scale * cov_scaled * scale;
        Ok(IcpResult {
            t_map_sensor: t,
            fitness: acc.count as f64 / self.used.len().max(1) as f64,
            rms_residual_m: (acc.sq / acc.count as f64).sqrt(),
            iterations,
            converged,
            degenerate: final_degenerate,
            condition_ratio,
            correspondences: acc.count,
            points_used: self.used.len(),
            scan_voxels: self.voxel_points.len(),
            scan_voxel_used_m: self.voxel_used_m,
            covariance,
        })
    }
}

/// Eigen-decomposition of S·H·S with S = diag(1, 1, 1, 1/L, 1/L, 1/L), L the RMS range.
fn scaled_eigen(acc: &Normal) -> (Matrix6<f64>, Vector6<f64>, Matrix6<f64>) {
    let l = (acc.range_sq / acc.count.max(1) as f64).sqrt().max(1.0);
    let s = Matrix6::from_diagonal(&Vector6::new(1.0, 1.0, 1.0, 1.0 / l, 1.0 / l, 1.0 / l));
    let hs = s * acc.h * s;
    let eig = hs.symmetric_eigen();
    (s, eig.eigenvalues, eig.eigenvectors)
}

/// The Gauss–Newton step −H⁻¹g: by Cholesky when H is well conditioned, else restricted
/// to the well-constrained eigen-directions of the scaled H.
fn solve(acc: &Normal, degeneracy_ratio: f64) -> (Vector6<f64>, bool) {
    let (s, values, vectors) = scaled_eigen(acc);
    let l_max = values.max();
    let ok = l_max > 0.0 && values.min() >= degeneracy_ratio * l_max;
    if ok && let Some(ch) = acc.h.cholesky() {
        let step = -ch.solve(&acc.g);
        if step.iter().all(|x| x.is_finite()) {
            return (step, false);
        }
    }
    // Projected solve: δ' = −Σ_k v_k v_kᵀ (S g) / λ_k over λ_k ≥ ratio·λmax; δ = S δ'.
    let gs = s * acc.g;
    let mut step_s = Vector6::zeros();
    for k in 0..6 {
        if l_max > 0.0 && values[k] >= degeneracy_ratio * l_max {
            let v = vectors.column(k);
            step_s -= v * (v.dot(&gs) / values[k]);
        }
    }
    let step = s * step_s;
    if step.iter().all(|x| x.is_finite()) {
        (step, true)
    } else {
        (Vector6::zeros(), true)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pose::PointMapConfig;
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Translation (m) and rotation (rad) between two poses.
    pub(crate) fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle())
    }

    /// `truth · Δ`, Δ a translation of `metres` and a rotation of `degrees` about a
    /// tilted axis.
    pub(crate) fn perturb(truth: &Isometry3<f64>, metres: f64, degrees: f64) -> Isometry3<f64> {
        let dir = Vector3::new(0.6, -0.7, 0.3).normalize();
        let axis = Vector3::new(0.2, 0.3, 1.0).normalize();
        truth
            * Isometry3::from_parts(
                Translation3::from(dir * metres),
                UnitQuaternion::from_scaled_axis(axis * degrees.to_radians()),
            )
    }

    /// Points on the rectangle `origin + s·a + t·b`, s, t ∈ [0, 1], on a grid of `step_m`.
    fn rectangle(
        out: &mut Vec<Vector3<f64>>,
        origin: Vector3<f64>,
        a: Vector3<f64>,
        b: Vector3<f64>,
        step_m: f64,
    ) {
        let (na, nb) = (
            (a.norm() / step_m).ceil() as usize,
            (b.norm() / step_m).ceil() as usize,
        );
        for i in 0..=na {
            for j in 0..=nb {
                out.push(origin + a * (i as f64 / na as f64) + b * (j as f64 / nb as f64));
            }
        }
    }

    /// An open box (no bottom) standing on z = 0, yawed by `yaw_deg` and tilted by `tilt_deg`.
    fn open_box(
        out: &mut Vec<Vector3<f64>>,
        centre: Vector3<f64>,
        size: Vector3<f64>,
        yaw_deg: f64,
        tilt_deg: f64,
        step_m: f64,
    ) {
        let r = UnitQuaternion::from_euler_angles(tilt_deg.to_radians(), 0.0, yaw_deg.to_radians());
        let (ex, ey, ez) = (
            r * Vector3::x() * size.x,
            r * Vector3::y() * size.y,
            r * Vector3::z() * size.z,
        );
        let o = centre - ex / 2.0 - ey / 2.0;
        rectangle(out, o, ex, ez, step_m);
        rectangle(out, o + ey, ex, ez, step_m);
        rectangle(out, o, ey, ez, step_m);
        rectangle(out, o + ex, ey, ez, step_m);
        rectangle(out, o + ez, ex, ey, step_m);
    }

    fn scene(step_m: f64, only_ground: bool) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        rectangle(
            &mut pts,
            Vector3::new(-30.0, -30.0, 0.0),
            Vector3::x() * 60.0,
            Vector3::y() * 60.0,
            step_m,
        );
        if only_ground {
            return pts;
        }
        open_box(
            &mut pts,
            Vector3::new(8.0, 3.0, 0.0),
            Vector3::new(3.0, 2.0, 2.5),
            0.0,
            0.0,
            step_m,
        );
        open_box(
            &mut pts,
            Vector3::new(-6.0, 9.0, 0.0),
            Vector3::new(4.0, 1.5, 3.0),
            30.0,
            0.0,
            step_m,
        );
        open_box(
            &mut pts,
            Vector3::new(-10.0, -7.0, 0.0),
            Vector3::new(2.0, 5.0, 2.0),
            65.0,
            8.0,
            step_m,
        );
        open_box(
            &mut pts,
            Vector3::new(4.0, -12.0, 0.0),
            Vector3::new(6.0, 1.0, 4.0),
            -20.0,
            0.0,
            step_m,
        );
        // A long wall along one side.
        rectangle(
            &mut pts,
            Vector3::new(-25.0, 20.0, 0.0),
            Vector3::new(45.0, 5.0, 0.0),
            Vector3::z() * 5.0,
            step_m,
        );
        pts
    }

    fn map_of(pts: &[Vector3<f64>]) -> PointMap {
        PointMap::build(
            pts.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]),
            &PointMapConfig::default(),
        )
        .expect("map")
    }

    /// Random samples of the scene seen from `t_map_sensor`, in the sensor frame.
    fn scan_of(
        pts: &[Vector3<f64>],
        t_map_sensor: &Isometry3<f64>,
        n: usize,
        seed: u64,
    ) -> Vec<Point> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let inv = t_map_sensor.inverse();
        (0..n)
            .map(|_| {
                let p = pts[rng.random_range(0..pts.len())];
                let s = inv * Point3::from(p);
                Point {
                    x: s.x as f32,
                    y: s.y as f32,
                    z: s.z as f32,
                    intensity: 0.0,
                }
            })
            .collect()
    }

    fn sensor_pose() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(1.5, -2.0, 1.8),
            UnitQuaternion::from_euler_angles(0.01, -0.02, 0.7),
        )
    }

    #[test]
    fn recovers_a_perturbation_of_half_a_metre_and_five_degrees() {
        let pts = scene(0.1, false);
        let map = map_of(&pts);
        let truth = sensor_pose();
        let scan = scan_of(&pts, &truth, 30_000, 1);
        let mut icp = Icp::new(IcpConfig::default());
        let start = perturb(&truth, 0.5, 5.0);
        let (t0, r0) = pose_error(&truth, &start);
        assert!(t0 > 0.49 && r0.to_degrees() > 4.9);
        let res = icp.refine(&map, &scan, &start).expect("icp");
        let (dt, dr) = pose_error(&truth, &res.t_map_sensor);
        println!(
            "synthetic ICP: {:.4} m {:.4}° after {} iterations, fitness {:.3}, rms {:.4} m, condition {:.3e}",
            dt,
            dr.to_degrees(),
            res.iterations,
            res.fitness,
            res.rms_residual_m,
            res.condition_ratio
        );
        assert!(dt < 0.01, "translation error {dt} m");
        assert!(dr.to_degrees() < 0.1, "rotation error {}°", dr.to_degrees());
        assert!(res.converged && !res.degenerate, "{res:?}");
        assert!(res.fitness > 0.95, "{}", res.fitness);
        assert!(res.points_used <= IcpConfig::default().max_points);
        // Covariance: symmetric, positive on the diagonal, small in this well-posed scene.
        for i in 0..6 {
            assert!(res.covariance[(i, i)] > 0.0 && res.covariance[(i, i)] < 1e-4);
            for j in 0..6 {
                assert!((res.covariance[(i, j)] - res.covariance[(j, i)]).abs() < 1e-12);
            }
        }
        // A second refinement with the same buffers gives the same answer.
        let again = icp.refine(&map, &scan, &start).expect("icp");
        assert_eq!(again.t_map_sensor, res.t_map_sensor);
    }

    #[test]
    fn a_scan_with_more_voxels_than_the_table_is_subsampled_coarser() {
        let pts = scene(0.1, false);
        let map = map_of(&pts);
        let truth = sensor_pose();
        let scan = scan_of(&pts, &truth, 30_000, 4);
        let mut icp = Icp::new(IcpConfig {
            max_scan_voxels: 800,
            ..IcpConfig::default()
        });
        let res = icp
            .refine(&map, &scan, &perturb(&truth, 0.3, 2.0))
            .expect("icp");
        assert!(res.scan_voxel_used_m >= 2.0, "{}", res.scan_voxel_used_m);
        assert!(
            res.scan_voxels <= 800 && res.scan_voxels > 100,
            "{}",
            res.scan_voxels
        );
        let (dt, dr) = pose_error(&truth, &res.t_map_sensor);
        assert!(dt < 0.01 && dr.to_degrees() < 0.1, "{dt} {dr}");
        // The default table holds this scan's voxels at the configured edge.
        let mut icp = Icp::new(IcpConfig::default());
        let res = icp
            .refine(&map, &scan, &perturb(&truth, 0.3, 2.0))
            .expect("icp");
        assert_eq!(res.scan_voxel_used_m, IcpConfig::default().scan_voxel_m);
    }

    #[test]
    fn a_single_plane_is_flagged_degenerate_and_stays_finite() {
        let pts = scene(0.1, true);
        let map = map_of(&pts);
        let truth = sensor_pose();
        let scan = scan_of(&pts, &truth, 20_000, 2);
        let mut icp = Icp::new(IcpConfig::default());
        let start = perturb(&truth, 0.5, 3.0);
        let res = icp.refine(&map, &scan, &start).expect("icp");
        println!(
            "single plane: degenerate {}, condition {:.3e}, σ x y z roll pitch yaw = {:.3e} {:.3e} {:.3e} {:.3e} {:.3e} {:.3e}",
            res.degenerate,
            res.condition_ratio,
            res.covariance[(0, 0)].sqrt(),
            res.covariance[(1, 1)].sqrt(),
            res.covariance[(2, 2)].sqrt(),
            res.covariance[(3, 3)].sqrt(),
            res.covariance[(4, 4)].sqrt(),
            res.covariance[(5, 5)].sqrt()
        );
        assert!(res.degenerate, "{res:?}");
        // The covariance shows which directions are free: in-plane translation and yaw
        // (about the sensor's z, which is nearly the plane normal) are far less certain
        // than height, roll and pitch.
        let var = |i: usize| res.covariance[(i, i)];
        assert!(var(0) > 1.0 && var(1) > 1.0, "{}", res.covariance);
        assert!(
            var(0) > 100.0 * var(2) && var(1) > 100.0 * var(2),
            "{}",
            res.covariance
        );
        assert!(
            var(5) > 100.0 * var(3) && var(5) > 100.0 * var(4),
            "{}",
            res.covariance
        );
        assert!(res.condition_ratio < 1e-3);
        assert!(
            res.t_map_sensor
                .translation
                .vector
                .iter()
                .all(|x| x.is_finite())
        );
        assert!(res.covariance.iter().all(|x| x.is_finite()));
        // The constrained directions are still corrected: height, roll and pitch.
        let (tz, truth_z) = (res.t_map_sensor.translation.z, truth.translation.z);
        assert!((tz - truth_z).abs() < 0.01, "height {tz} vs {truth_z}");
        let up = res.t_map_sensor.rotation * Vector3::z();
        let up_truth = truth.rotation * Vector3::z();
        assert!(up.angle(&up_truth).to_degrees() < 0.1);
        // The unconstrained directions keep their start, not drifted away.
        let (dt, _) = pose_error(&start, &res.t_map_sensor);
        assert!(dt < 0.6, "{dt}");
    }

    #[test]
    fn too_far_from_the_map_is_an_error() {
        let pts = scene(0.2, false);
        let map = map_of(&pts);
        let far = Isometry3::translation(500.0, 0.0, 0.0);
        let scan = scan_of(&pts, &sensor_pose(), 5_000, 3);
        let mut icp = Icp::new(IcpConfig::default());
        assert!(matches!(
            icp.refine(&map, &scan, &far),
            Err(PoseError::TooFewCorrespondences { found: 0, .. })
        ));
        assert!(icp.refine(&map, &[], &sensor_pose()).is_err());
        let nan_pose = Isometry3::translation(f64::NAN, 0.0, 0.0);
        assert_eq!(
            icp.refine(&map, &scan, &nan_pose),
            Err(PoseError::NonFinite {
                index: 0,
                what: "initial pose"
            })
        );
        let nan = vec![
            Point {
                x: f32::NAN,
                y: 0.0,
                z: 0.0,
                intensity: 0.0
            };
            100
        ];
        assert!(icp.refine(&map, &nan, &sensor_pose()).is_err());
    }
}
