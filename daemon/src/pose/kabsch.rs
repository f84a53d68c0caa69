//! Weighted Umeyama / Kabsch: the rigid motion (no scale) that best maps source points onto
//! target points in the least-squares sense, with the reflection fix.

use super::{Degeneracy, PoseError};
use crate::verify::Candidate;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Thresholds that decide when correspondences do not determine a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KabschConfig {
    /// Fewest correspondences accepted (at least 3).
    pub min_points: usize,
    /// Smallest accepted spread of the source points: the RMS distance from their centroid
    /// along their main axis (the largest singular value of the centred, weighted source
    /// points over √Σw), metres. Below it the points are coincident.
    pub min_spread_m: f64,
    /// Smallest accepted ratio of the second to the first singular value of the centred
    /// source points. Below it the points are collinear and the rotation about their line
    /// is undetermined.
    pub min_axis_ratio: f64,
}

impl Default for KabschConfig {
    fn default() -> Self {
        KabschConfig {
            min_points: 3,
            min_spread_m: 1e-3,
            min_axis_ratio: 0.02,
        }
    }
}

/// A least-squares rigid fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// The motion from the source frame to the target frame (for clique correspondences:
    /// sensor → map, `T_map_sensor`).
    pub t_map_sensor: Isometry3<f64>,
    /// Weighted RMS of the residuals ‖T·s − m‖, metres.
    pub rms_residual_m: f64,
    /// Correspondences used.
    pub count: usize,
    /// Singular values of the centred, weighted source points over √Σw (their RMS extent
    /// along the three principal axes), descending, metres.
    pub spread_m: [f64; 3],
}

/// Fits `T` minimising Σ wᵢ ‖T·sourceᵢ − targetᵢ‖². `weights` `None` means all 1.
/// Allocation-free.
pub fn fit_rigid(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    weights: Option<&[f64]>,
    config: &KabschConfig,
) -> Result<RigidFit, PoseError> {
    let n = source.len();
    if target.len() != n || weights.is_some_and(|w| w.len() != n) {
        return Err(PoseError::LengthMismatch {
            sources: n,
            targets: target.len(),
            weights: weights.map_or(n, <[f64]>::len),
        });
    }
    fit_core(
        n,
        |i| (source[i], target[i], weights.map_or(1.0, |w| w[i])),
        config,
    )
}

/// Fits `T_map_sensor` to the centroids of the clique members (indices into
/// `candidates`), all weighted equally. Allocation-free.
pub fn fit_clique(
    candidates: &[Candidate],
    clique: &[u32],
    config: &KabschConfig,
) -> Result<RigidFit, PoseError> {
    for (member, &c) in clique.iter().enumerate() {
        if c as usize >= candidates.len() {
            return Err(PoseError::BadCliqueIndex {
                member,
                candidate: c,
                candidates: candidates.len(),
            });
        }
    }
    let v = |a: [f32; 3]| Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
    fit_core(
        clique.len(),
        |i| {
            let c = &candidates[clique[i] as usize];
            (v(c.query_centroid), v(c.map_centroid), 1.0)
        },
        config,
    )
}

/// Fits an upright `T_map_sensor` to the clique centroids: a rotation about the map's
/// z axis (heading) and a translation, minimising Σ ‖T·sᵢ − mᵢ‖² over those four degrees
/// of freedom. For a ground vehicle in a gravity-aligned map roll and pitch are near zero,
/// so this needs only a horizontal spread of the source points: a clique along one line
/// (a row of façades or trees beside the road), where the full fit leaves the rotation
/// about the line free, still fixes heading and position unless the line is vertical.
/// Allocation-free.
pub fn fit_clique_upright(
    candidates: &[Candidate],
    clique: &[u32],
    config: &KabschConfig,
) -> Result<RigidFit, PoseError> {
    for (member, &c) in clique.iter().enumerate() {
        if c as usize >= candidates.len() {
            return Err(PoseError::BadCliqueIndex {
                member,
                candidate: c,
                candidates: candidates.len(),
            });
        }
    }
    let n = clique.len();
    let min_points = config.min_points.max(3);
    if n < min_points {
        return Err(PoseError::Degenerate(Degeneracy::TooFew {
            n,
            needed: min_points,
        }));
    }
    let v = |a: [f32; 3]| Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
    let get = |i: usize| {
        let c = &candidates[clique[i] as usize];
        (v(c.query_centroid), v(c.map_centroid))
    };
    let mut mu_s = Vector3::zeros();
    let mut mu_t = Vector3::zeros();
    for i in 0..n {
        let (s, t) = get(i);
        if !s.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NonFinite {
                index: i,
                what: "source",
            });
        }
        if !t.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NonFinite {
                index: i,
                what: "target",
            });
        }
        mu_s += s;
        mu_t += t;
    }
    mu_s /= n as f64;
    mu_t /= n as f64;
    let (mut a, mut b) = (0.0, 0.0);
    let mut scatter = Matrix3::zeros();
    for i in 0..n {
        let (s, t) = get(i);
        let (ds, dt) = (s - mu_s, t - mu_t);
        a += ds.x * dt.x + ds.y * dt.y;
        b += ds.x * dt.y - ds.y * dt.x;
        scatter += ds * ds.transpose();
    }
    let mut spread = scatter.symmetric_eigenvalues() / n as f64;
    spread
        .as_mut_slice()
        .sort_unstable_by(|x, y| y.total_cmp(x));
    let spread_m = [
        spread[0].max(0.0).sqrt(),
        spread[1].max(0.0).sqrt(),
        spread[2].max(0.0).sqrt(),
    ];
    // Horizontal spread: the largest eigenvalue of the xy block of the scatter.
    let (sxx, syy, sxy) = (scatter[(0, 0)], scatter[(1, 1)], scatter[(0, 1)]);
    let h_max = 0.5 * (sxx + syy) + (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let h_spread_m = (h_max / n as f64).max(0.0).sqrt();
    if h_spread_m.is_nan() || h_spread_m < config.min_spread_m {
        return Err(PoseError::Degenerate(Degeneracy::Vertical {
            n,
            spread_m: h_spread_m,
            min_m: config.min_spread_m,
        }));
    }
    let yaw = b.atan2(a);
    if !yaw.is_finite() {
        return Err(PoseError::Degenerate(Degeneracy::NonFiniteRotation));
    }
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let translation = mu_t - rotation * mu_s;
    let t_map_sensor = Isometry3::from_parts(Translation3::from(translation), rotation);
    let mut sq = 0.0;
    for i in 0..n {
        let (s, t) = get(i);
        sq += (t_map_sensor * nalgebra::Point3::from(s) - nalgebra::Point3::from(t)).norm_squared();
    }
    Ok(RigidFit {
        t_map_sensor,
        rms_residual_m: (sq / n as f64).sqrt(),
        count: n,
        spread_m,
    })
}

fn fit_core(
    n: usize,
    get: impl Fn(usize) -> (Vector3<f64>, Vector3<f64>, f64),
    config: &KabschConfig,
) -> Result<RigidFit, PoseError> {
    let min_points = config.min_points.max(3);
    if n < min_points {
        return Err(PoseError::Degenerate(Degeneracy::TooFew {
            n,
            needed: min_points,
        }));
    }
    let mut w_sum = 0.0;
    let mut mu_s = Vector3::zeros();
    let mut mu_t = Vector3::zeros();
    for i in 0..n {
        let (s, t, w) = get(i);
        if !s.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NonFinite {
                index: i,
                what: "source",
            });
        }
        if !t.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NonFinite {
                index: i,
                what: "target",
            });
        }
        if !w.is_finite() || w < 0.0 {
            return Err(PoseError::NonFinite {
                index: i,
                what: "weight",
            });
        }
        w_sum += w;
        mu_s += w * s;
        mu_t += w * t;
    }
    if w_sum <= 0.0 || !w_sum.is_finite() {
        return Err(PoseError::Degenerate(Degeneracy::WeightSum { sum: w_sum }));
    }
    mu_s /= w_sum;
    mu_t /= w_sum;
    // Cross-covariance H = Σ w (s−μs)(t−μt)ᵀ and the source scatter.
    let mut h = Matrix3::zeros();
    let mut scatter = Matrix3::zeros();
    for i in 0..n {
        let (s, t, w) = get(i);
        let ds = s - mu_s;
        h += w * ds * (t - mu_t).transpose();
        scatter += w * ds * ds.transpose();
    }
    let mut spread = scatter.symmetric_eigenvalues() / w_sum;
    spread
        .as_mut_slice()
        .sort_unstable_by(|a, b| b.total_cmp(a));
    let spread_m = [
        spread[0].max(0.0).sqrt(),
        spread[1].max(0.0).sqrt(),
        spread[2].max(0.0).sqrt(),
    ];
    if spread_m[0].is_nan() || spread_m[0] < config.min_spread_m {
        return Err(PoseError::Degenerate(Degeneracy::Coincident {
            n,
            spread_m: spread_m[0],
            min_m: config.min_spread_m,
        }));
    }
    let ratio = spread_m[1] / spread_m[0];
    if ratio.is_nan() || ratio < config.min_axis_ratio {
        return Err(PoseError::Degenerate(Degeneracy::Collinear {
            n,
            ratio,
            min_ratio: config.min_axis_ratio,
        }));
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(PoseError::Degenerate(Degeneracy::Svd));
    };
    let v = v_t.transpose();
    // Reflection fix: flip the axis of the smallest singular value when det(V Uᵀ) < 0.
    let mut d = Matrix3::identity();
    if (v * u.transpose()).determinant() < 0.0 {
        let smallest = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(2, |(i, _)| i);
        d[(smallest, smallest)] = -1.0;
    }
    let r = v * d * u.transpose();
    if !r.iter().all(|x| x.is_finite()) {
        return Err(PoseError::Degenerate(Degeneracy::NonFiniteRotation));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = mu_t - rotation * mu_s;
    let t_map_sensor = Isometry3::from_parts(Translation3::from(translation), rotation);
    let mut sq = 0.0;
    for i in 0..n {
        let (s, t, w) = get(i);
        sq += w
            * (t_map_sensor * nalgebra::Point3::from(s) - nalgebra::Point3::from(t)).norm_squared();
    }
    Ok(RigidFit {
        t_map_sensor,
        rms_residual_m: (sq / w_sum).sqrt(),
        count: n,
        spread_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_motion(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let angle = rng.random_range(0.1..3.0);
        Isometry3::from_parts(
            Translation3::new(
                rng.random_range(-50.0..50.0),
                rng.random_range(-50.0..50.0),
                rng.random_range(-5.0..5.0),
            ),
            UnitQuaternion::from_scaled_axis(axis.normalize() * angle),
        )
    }

    fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-2.0..5.0),
                )
            })
            .collect()
    }

    fn transform(t: &Isometry3<f64>, p: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        p.iter()
            .map(|s| t * nalgebra::Point3::from(*s))
            .map(|p| p.coords)
            .collect()
    }

    fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle())
    }

    #[test]
    fn recovers_a_random_motion_exactly_from_noise_free_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for trial in 0..20 {
            let truth = random_motion(&mut rng);
            let n = 3 + trial;
            let src = random_points(&mut rng, n);
            let dst = transform(&truth, &src);
            let fit = fit_rigid(&src, &dst, None, &KabschConfig::default()).expect("fit");
            let (dt, dr) = errors(&truth, &fit.t_map_sensor);
            assert!(dt < 1e-9 && dr < 1e-9, "trial {trial}: {dt} m, {dr} rad");
            assert!(fit.rms_residual_m < 1e-9);
            assert_eq!(fit.count, n);
        }
    }

    #[test]
    fn noisy_points_give_a_pose_within_the_noise_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let sigma = 0.05;
        for _ in 0..10 {
            let truth = random_motion(&mut rng);
            let src = random_points(&mut rng, 20);
            let mut dst = transform(&truth, &src);
            for d in &mut dst {
                // Uniform noise in [-√3σ, √3σ]: standard deviation σ per axis.
                for k in 0..3 {
                    d[k] += rng.random_range(-1.0..1.0) * sigma * 3f64.sqrt();
                }
            }
            let fit = fit_rigid(&src, &dst, None, &KabschConfig::default()).expect("fit");
            // 20 points spread over ±30 m: the centroid error is ~σ/√20 and the rotation
            // error ~σ/(spread·√20); bounds at several times that.
            let (_, dr) = errors(&truth, &fit.t_map_sensor);
            let centroid = src.iter().sum::<Vector3<f64>>() / 20.0;
            let c_err = (fit.t_map_sensor * nalgebra::Point3::from(centroid)
                - truth * nalgebra::Point3::from(centroid))
            .norm();
            assert!(c_err < 0.1, "centroid error {c_err} m");
            assert!(dr < 0.01, "rotation error {dr} rad");
            assert!(
                fit.rms_residual_m > 0.5 * sigma * 3f64.sqrt()
                    && fit.rms_residual_m < 2.0 * sigma * 3f64.sqrt(),
                "rms {}",
                fit.rms_residual_m
            );
        }
    }

    #[test]
    fn weights_select_the_consistent_correspondences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = random_motion(&mut rng);
        let src = random_points(&mut rng, 12);
        let mut dst = transform(&truth, &src);
        dst[0] += Vector3::new(5.0, -3.0, 1.0);
        let mut w = vec![1.0; 12];
        w[0] = 0.0;
        let fit = fit_rigid(&src, &dst, Some(&w), &KabschConfig::default()).expect("fit");
        let (dt, dr) = errors(&truth, &fit.t_map_sensor);
        assert!(dt < 1e-9 && dr < 1e-9, "{dt} {dr}");
        let unweighted = fit_rigid(&src, &dst, None, &KabschConfig::default()).expect("fit");
        assert!(errors(&truth, &unweighted.t_map_sensor).0 > 0.1);
    }

    #[test]
    fn coplanar_points_need_the_reflection_fix() {
        // Planar points: the cross-covariance has a zero singular value, so the SVD's
        // raw V·Uᵀ is a reflection about half the time; the fix must give a rotation.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut reflections_fixed = 0;
        for _ in 0..40 {
            let truth = random_motion(&mut rng);
            let src: Vec<_> = (0..6)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(-10.0..10.0),
                        rng.random_range(-10.0..10.0),
                        0.0,
                    )
                })
                .collect();
            let dst = transform(&truth, &src);
            let fit = fit_rigid(&src, &dst, None, &KabschConfig::default()).expect("fit");
            let r = fit.t_map_sensor.rotation.to_rotation_matrix();
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
            let (dt, dr) = errors(&truth, &fit.t_map_sensor);
            assert!(dt < 1e-9 && dr < 1e-9, "{dt} {dr}");
            let mut h = Matrix3::zeros();
            let ms = src.iter().sum::<Vector3<f64>>() / 6.0;
            let md = dst.iter().sum::<Vector3<f64>>() / 6.0;
            for (s, d) in src.iter().zip(&dst) {
                h += (s - ms) * (d - md).transpose();
            }
            let svd = h.svd(true, true);
            let (u, v_t) = (svd.u.expect("u"), svd.v_t.expect("v"));
            if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
                reflections_fixed += 1;
            }
        }
        assert!(
            reflections_fixed > 0,
            "no trial exercised the reflection fix"
        );
    }

    #[test]
    fn mirrored_targets_give_the_best_proper_rotation_not_a_reflection() {
        // Targets are the mirror image of a non-planar source: no rotation fits exactly.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let src = random_points(&mut rng, 10);
        let dst: Vec<_> = src.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let fit = fit_rigid(&src, &dst, None, &KabschConfig::default()).expect("fit");
        let r = fit.t_map_sensor.rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
        assert!(fit.rms_residual_m > 0.1);
    }

    #[test]
    fn two_points_collinear_and_coincident_are_degenerate() {
        let cfg = KabschConfig::default();
        let a = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)];
        assert!(matches!(
            fit_rigid(&a, &a, None, &cfg),
            Err(PoseError::Degenerate(_))
        ));
        let line: Vec<_> = (0..8)
            .map(|i| Vector3::new(1.0, 2.0, 3.0) * f64::from(i))
            .collect();
        let e = fit_rigid(&line, &line, None, &cfg);
        assert!(
            matches!(&e, Err(PoseError::Degenerate(Degeneracy::Collinear { .. }))),
            "{e:?}"
        );
        // Nearly collinear: 1 mm off a 20 m line.
        let mut near = line.clone();
        near[3].y += 1e-3;
        assert!(matches!(
            fit_rigid(&near, &near, None, &cfg),
            Err(PoseError::Degenerate(_))
        ));
        let same = vec![Vector3::new(4.0, 5.0, 6.0); 5];
        let e = fit_rigid(&same, &same, None, &cfg);
        assert!(
            matches!(
                &e,
                Err(PoseError::Degenerate(Degeneracy::Coincident { .. }))
            ),
            "{e:?}"
        );
        assert!(matches!(
            fit_rigid(&[], &[], None, &cfg),
            Err(PoseError::Degenerate(_))
        ));
    }

    #[test]
    fn bad_input_is_an_error() {
        let cfg = KabschConfig::default();
        let a = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        let mut b = a.clone();
        assert!(matches!(
            fit_rigid(&a, &b[..2], None, &cfg),
            Err(PoseError::LengthMismatch { .. })
        ));
        b[1].x = f64::NAN;
        assert_eq!(
            fit_rigid(&a, &b, None, &cfg),
            Err(PoseError::NonFinite {
                index: 1,
                what: "target"
            })
        );
        assert!(matches!(
            fit_rigid(&a, &a, Some(&[1.0, -1.0, 1.0]), &cfg),
            Err(PoseError::NonFinite {
                index: 1,
                what: "weight"
            })
        ));
        assert!(matches!(
            fit_rigid(&a, &a, Some(&[0.0, 0.0, 0.0]), &cfg),
            Err(PoseError::Degenerate(_))
        ));
    }

    #[test]
    fn fits_clique_candidates() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let truth = random_motion(&mut rng);
        let src = random_points(&mut rng, 8);
        let dst = transform(&truth, &src);
        let f = |v: &Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        let mut cands: Vec<Candidate> = src
            .iter()
            .zip(&dst)
            .enumerate()
            .map(|(i, (s, d))| Candidate {
                query: i as u32,
                map: i as u32,
                query_centroid: f(s),
                map_centroid: f(d),
            })
            .collect();
        // An outlier that is not in the clique.
        cands.push(Candidate {
            query: 9,
            map: 9,
            query_centroid: [0.0; 3],
            map_centroid: [100.0; 3],
        });
        let clique: Vec<u32> = (0..8).collect();
        let fit = fit_clique(&cands, &clique, &KabschConfig::default()).expect("fit");
        let (dt, dr) = errors(&truth, &fit.t_map_sensor);
        // f32 centroids: ~1e-5 m quantisation at 50 m.
        assert!(dt < 1e-3 && dr < 1e-5, "{dt} {dr}");
        assert!(matches!(
            fit_clique(&cands, &[0, 1, 42], &KabschConfig::default()),
            Err(PoseError::BadCliqueIndex {
                member: 2,
                candidate: 42,
                ..
            })
        ));
    }

    #[test]
    fn the_upright_fit_recovers_heading_and_position_from_a_row() {
        // Centroids along one horizontal line (a row of façades): the full fit is
        // degenerate, the upright one recovers yaw and translation exactly.
        let truth = Isometry3::from_parts(
            Translation3::new(12.0, -4.0, 0.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2.4),
        );
        let cands: Vec<Candidate> = (0..6)
            .map(|i| {
                let s = Vector3::new(3.0 * i as f64 - 7.0, 6.0, 0.5 + 0.01 * i as f64);
                let m = truth * nalgebra::Point3::from(s);
                Candidate {
                    query: i,
                    map: i,
                    query_centroid: [s.x as f32, s.y as f32, s.z as f32],
                    map_centroid: [m.x as f32, m.y as f32, m.z as f32],
                }
            })
            .collect();
        let clique: Vec<u32> = (0..6).collect();
        let cfg = KabschConfig {
            min_points: 3,
            min_spread_m: 0.5,
            min_axis_ratio: 0.1,
        };
        assert!(matches!(
            fit_clique(&cands, &clique, &cfg),
            Err(PoseError::Degenerate(Degeneracy::Collinear { .. }))
        ));
        let fit = fit_clique_upright(&cands, &clique, &cfg).expect("upright");
        let dt = (fit.t_map_sensor.translation.vector - truth.translation.vector).norm();
        let dr = fit.t_map_sensor.rotation.angle_to(&truth.rotation);
        assert!(dt < 1e-4 && dr < 1e-5, "{dt} m {dr} rad");
        assert!(fit.rms_residual_m < 1e-4);
        // A vertical line has no heading.
        let vertical: Vec<Candidate> = (0..5)
            .map(|i| Candidate {
                query: i,
                map: i,
                query_centroid: [1.0, 2.0, i as f32],
                map_centroid: [5.0, 2.0, i as f32],
            })
            .collect();
        let clique: Vec<u32> = (0..5).collect();
        assert!(matches!(
            fit_clique_upright(&vertical, &clique, &cfg),
            Err(PoseError::Degenerate(Degeneracy::Vertical { .. }))
        ));
        assert!(matches!(
            fit_clique_upright(&vertical, &[0, 9], &cfg),
            Err(PoseError::BadCliqueIndex { .. })
        ));
    }
}
