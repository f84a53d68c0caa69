//! Pose estimation: the rigid motion that explains a verified clique of segment matches,
//! refined by point-to-plane ICP of the scan against the map's point cloud.
//!
//! 1. [`fit_rigid`] / [`fit_clique`]: weighted least squares (Umeyama / Kabsch, rotation
//!    and translation, no scale) from query centroids (sensor frame) to map centroids
//!    (map frame) → `T_map_sensor`. Degenerate configurations (fewer than 3 points,
//!    coincident or collinear centroids) are [`PoseError::Degenerate`], never a NaN pose.
//! 2. [`Icp::refine`]: point-to-plane ICP of the scan (sensor frame) against a
//!    [`PointMap`] (voxelized map-frame points with PCA normals and a 3-D k-d tree),
//!    Gauss–Newton on the 6-DOF twist with Huber weights, preallocated buffers, a 6×6
//!    covariance and a degeneracy flag.

mod icp;
mod kabsch;
mod map;

pub use icp::{Icp, IcpConfig, IcpResult};
pub use kabsch::{KabschConfig, RigidFit, fit_clique, fit_clique_upright, fit_rigid};
pub use map::{PointMap, PointMapConfig};

/// Why correspondences do not determine a pose: a typed value (no text is formatted until
/// it is displayed), with the numbers that show it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Degeneracy {
    /// Too few correspondences.
    TooFew {
        /// Given.
        n: usize,
        /// Needed.
        needed: usize,
    },
    /// The weights do not sum to a positive finite number.
    WeightSum {
        /// Their sum.
        sum: f64,
    },
    /// The source points are (nearly) one point.
    Coincident {
        /// Points.
        n: usize,
        /// Their spread, metres.
        spread_m: f64,
        /// The limit, metres.
        min_m: f64,
    },
    /// The source points are (nearly) on one line.
    Collinear {
        /// Points.
        n: usize,
        /// Second over first singular value.
        ratio: f64,
        /// The limit.
        min_ratio: f64,
    },
    /// The source points are (nearly) on one vertical line: no heading for an upright fit.
    Vertical {
        /// Points.
        n: usize,
        /// Horizontal spread, metres.
        spread_m: f64,
        /// The limit, metres.
        min_m: f64,
    },
    /// The SVD did not converge.
    Svd,
    /// The rotation came out non-finite.
    NonFiniteRotation,
}

impl std::fmt::Display for Degeneracy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Degeneracy::TooFew { n, needed } => {
                write!(f, "{n} correspondences, at least {needed} are needed")
            }
            Degeneracy::WeightSum { sum } => write!(f, "the weights sum to {sum}"),
            Degeneracy::Coincident { n, spread_m, min_m } => write!(
                f,
                "the {n} source points are coincident: spread {spread_m:.3e} m < {min_m:.3e} m"
            ),
            Degeneracy::Collinear {
                n,
                ratio,
                min_ratio,
            } => write!(
                f,
                "the {n} source points are collinear: second/first singular value {ratio:.3e} < {min_ratio:.3e}"
            ),
            Degeneracy::Vertical { n, spread_m, min_m } => write!(
                f,
                "the {n} source points are on a vertical line: horizontal spread {spread_m:.3e} m < {min_m:.3e} m"
            ),
            Degeneracy::Svd => write!(f, "the SVD of the cross-covariance did not converge"),
            Degeneracy::NonFiniteRotation => write!(f, "the rotation is not finite"),
        }
    }
}

/// Errors from pose estimation.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum PoseError {
    /// The correspondences (or the geometry) do not determine a unique rigid motion.
    #[error("degenerate configuration: {0}")]
    Degenerate(Degeneracy),
    /// Source, target and weight lists differ in length.
    #[error(
        "{sources} source points, {targets} target points and {weights} weights: the lengths must agree"
    )]
    LengthMismatch {
        /// Source points given.
        sources: usize,
        /// Target points given.
        targets: usize,
        /// Weights given.
        weights: usize,
    },
    /// An input coordinate or weight is NaN or infinite, or a weight is negative.
    #[error("correspondence {index}: {what} is not finite (or is a negative weight)")]
    NonFinite {
        /// Index of the offending correspondence.
        index: usize,
        /// Which value: `source`, `target` or `weight`.
        what: &'static str,
    },
    /// A clique refers to a candidate that does not exist.
    #[error(
        "clique member {member} refers to candidate {candidate}, but there are only {candidates}"
    )]
    BadCliqueIndex {
        /// Position in the clique.
        member: usize,
        /// The candidate index.
        candidate: u32,
        /// Number of candidates.
        candidates: usize,
    },
    /// The point map could not be built.
    #[error("cannot build the point map: {why}")]
    Map {
        /// What went wrong.
        why: String,
    },
    /// ICP found too few correspondences to solve for six degrees of freedom.
    #[error(
        "ICP found {found} correspondences within {max_distance_m} m, at least {needed} are needed"
    )]
    TooFewCorrespondences {
        /// Correspondences found in the last iteration.
        found: usize,
        /// The minimum from the configuration.
        needed: usize,
        /// The correspondence distance used.
        max_distance_m: f32,
    },
}

#[cfg(test)]
mod kitti_tests {
    //! ICP on real KITTI scans (skipped with a message where the shared data is absent).
    use super::icp::tests::{perturb, pose_error};
    use super::*;
    use crate::dataset::{Sequence, shared_data_dir};
    use nalgebra::{Isometry3, Point3};

    fn sequence(name: &str) -> Option<Sequence> {
        let Some(dir) = shared_data_dir() else {
            println!("skipped: no shared data (../shared/data or $ONESHOT_SHARED_DATA)");
            return None;
        };
        Some(Sequence::open(&dir.join("kitti/sequences").join(name)).expect("sequence"))
    }

    fn world_map(seq: &Sequence, frames: &[usize]) -> PointMap {
        let mut points = Vec::new();
        for &frame in frames {
            let t = seq.t_world_lidar(frame).expect("pose");
            let scan = seq.read_scan(frame).expect("scan");
            points.extend(scan.iter().map(|p| {
                let w = t * Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
                [w.x as f32, w.y as f32, w.z as f32]
            }));
        }
        PointMap::build(points, &PointMapConfig::default()).expect("map")
    }

    fn localize(
        seq: &Sequence,
        map: &PointMap,
        frame: usize,
        metres: f64,
        degrees: f64,
    ) -> (f64, f64, IcpResult) {
        let truth: Isometry3<f64> = seq.t_world_lidar(frame).expect("pose");
        let scan = seq.read_scan(frame).expect("scan");
        let start = perturb(&truth, metres, degrees);
        let mut icp = Icp::new(IcpConfig::default());
        let res = icp.refine(map, &scan, &start).expect("icp");
        let (dt, dr) = pose_error(&truth, &res.t_map_sensor);
        println!(
            "frame {frame} from {metres} m / {degrees}°: error {dt:.3} m {:.3}°, {} iterations, converged {}, fitness {:.3}, rms {:.3} m, condition {:.2e}, {} points of {} voxels ({} m), σx {:.3} m",
            dr.to_degrees(),
            res.iterations,
            res.converged,
            res.fitness,
            res.rms_residual_m,
            res.condition_ratio,
            res.points_used,
            res.scan_voxels,
            res.scan_voxel_used_m,
            res.covariance[(0, 0)].sqrt()
        );
        (dt, dr.to_degrees(), res)
    }

    #[test]
    fn kitti_00_frame_2_in_a_map_of_frame_0() {
        let Some(seq) = sequence("00") else { return };
        let map = world_map(&seq, &[0]);
        let (dt, dr, res) = localize(&seq, &map, 2, 1.0, 3.0);
        assert!(dt < 0.3, "translation error {dt} m");
        assert!(dr < 1.0, "rotation error {dr}°");
        assert!(!res.degenerate);
    }

    #[test]
    fn kitti_05_revisit_540_in_a_map_of_1319() {
        let Some(seq) = sequence("05") else { return };
        let map = world_map(&seq, &[1319]);
        let (dt, dr, _) = localize(&seq, &map, 540, 0.5, 2.0);
        assert!(dt < 0.5, "translation error {dt} m");
        assert!(dr < 2.0, "rotation error {dr}°");
    }

    #[test]
    fn kitti_05_revisit_1319_in_a_map_of_540() {
        let Some(seq) = sequence("05") else { return };
        let map = world_map(&seq, &[540]);
        let (dt, dr, _) = localize(&seq, &map, 1319, 0.5, 2.0);
        assert!(dt < 0.5, "translation error {dt} m");
        assert!(dr < 2.0, "rotation error {dr}°");
    }

    #[test]
    fn kitti_00_odd_frames_in_a_map_of_the_even_ones() {
        let Some(seq) = sequence("00") else { return };
        let map = world_map(&seq, &[0, 2, 4, 6, 8]);
        for frame in [1, 3, 5, 7, 9] {
            let (dt, dr, res) = localize(&seq, &map, frame, 1.0, 3.0);
            assert!(dt < 0.3, "frame {frame}: translation error {dt} m");
            assert!(dr < 1.0, "frame {frame}: rotation error {dr}°");
            assert!(res.converged && !res.degenerate, "frame {frame}: {res:?}");
        }
    }

    #[test]
    fn kitti_00_frame_3_cut_to_16_rings_in_a_map_of_frames_0_2_4() {
        // The product's sensor class: keep the 16 `hdl64-16` rings (~30k points).
        let Some(seq) = sequence("00") else { return };
        let full = crate::sensor::SensorModel::by_name("hdl64").expect("hdl64");
        let sub = crate::sensor::SensorModel::by_name("hdl64-16").expect("hdl64-16");
        let keep = full.ring_map_to(&sub);
        let scan: Vec<_> = seq
            .read_scan(3)
            .expect("scan")
            .into_iter()
            .filter(|p| {
                let elevation = p.z.atan2((p.x * p.x + p.y * p.y).sqrt()).to_degrees();
                full.nearest_ring(elevation, 0.5)
                    .is_some_and(|r| keep[r].is_some())
            })
            .collect();
        assert!(scan.len() > 20_000 && scan.len() < 40_000, "{}", scan.len());
        let map = world_map(&seq, &[0, 2, 4]);
        let truth = seq.t_world_lidar(3).expect("pose");
        let mut icp = Icp::new(IcpConfig::default());
        let res = icp
            .refine(&map, &scan, &perturb(&truth, 1.0, 3.0))
            .expect("icp");
        let (dt, dr) = pose_error(&truth, &res.t_map_sensor);
        println!(
            "16-ring frame 3 ({} points): error {dt:.3} m {:.3}°, {} iterations, fitness {:.3}",
            scan.len(),
            dr.to_degrees(),
            res.iterations,
            res.fitness
        );
        assert!(
            dt < 0.3 && dr.to_degrees() < 1.0,
            "{dt} m {}°",
            dr.to_degrees()
        );
        assert!(res.converged && !res.degenerate);
    }
}
