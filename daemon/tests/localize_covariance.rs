//! The reported 6×6 covariance is calibrated: over the scans of a small simulated
//! urban-loop query drive, the normalised estimation error squared δᵀΣ⁻¹δ (δ the
//! right-perturbation twist from the estimate to the ground truth, sensor frame) has a
//! mean near 6, the mean of a χ² with 6 degrees of freedom, where ICP's raw
//! σ²(JᵀWJ)⁻¹ (`covariance_scale` 1) is several times too confident.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector6};
use oneshot::describe::{EigenDescriber, SegmentDescriber};
use oneshot::localizer::{COVARIANCE_SCALE, Localizer, LocalizerConfig, OutcomeStatus};
use oneshot::map::{MapBuildConfig, MapBuilder};
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use oneshot::sim::{Sim, SimConfig};

fn isometry(m: &nalgebra::Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// Mean NEES of the localized, correct scans with the default configuration, and their
/// count.
fn mean_nees(sim: &Sim, map: oneshot::map::Map) -> (f64, usize) {
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let config = LocalizerConfig::default();
    assert_eq!(config.covariance_scale, COVARIANCE_SCALE);
    let mut loc = Localizer::new(map, Box::new(EigenDescriber::new()), &sensor, None, config)
        .expect("localizer");
    let mut scratch = Default::default();
    let (mut sum, mut n) = (0.0, 0usize);
    for f in (0..sim.frames(1)).step_by(3).take(60) {
        let pts = sim.scan(1, f, &mut scratch).points;
        let o = loc.localize(&pts).expect("localize");
        if o.status != OutcomeStatus::Localized {
            continue;
        }
        let (Some(t), Some(cov)) = (o.t_map_sensor, o.covariance) else {
            continue;
        };
        let gt = isometry(&sim.t_world_lidar(1, f));
        let e = t.inverse() * gt;
        if e.translation.vector.norm() > 2.0 {
            continue;
        }
        let r = e.rotation.scaled_axis();
        let d = Vector6::new(
            e.translation.vector.x,
            e.translation.vector.y,
            e.translation.vector.z,
            r.x,
            r.y,
            r.z,
        );
        let Some(inv) = cov.try_inverse() else {
            continue;
        };
        sum += (d.transpose() * inv * d)[(0, 0)];
        n += 1;
    }
    (sum / n.max(1) as f64, n)
}

#[test]
fn the_reported_covariance_is_calibrated_on_a_simulated_drive() {
    let sim = Sim::new(SimConfig::new("urban-loop", 3, 0.08)).expect("sim");
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
    let mut d = EigenDescriber::new();
    let mut b = MapBuilder::new(
        d.model_id(),
        d.model_sha256(),
        d.dim(),
        "vlp16",
        MapBuildConfig::default(),
    );
    let mut scratch = Default::default();
    let mut desc = Vec::new();
    for f in (0..sim.frames(0)).step_by(2) {
        let pts = sim.scan(0, f, &mut scratch).points;
        let pose = isometry(&sim.t_world_lidar(0, f));
        b.add_points(&mut seg, &mut d, &mut desc, f as u32, &pose, &pts)
            .expect("add");
    }
    let map = b.finish().expect("map");
    let (cal, n) = mean_nees(&sim, map);
    // The covariance is ICP's times the scale, so ICP's own gives the NEES times it.
    let raw = cal * COVARIANCE_SCALE;
    eprintln!("mean NEES over {n} scans: raw {raw:.2}, calibrated {cal:.2} (6 if calibrated)");
    assert!(n >= 30, "only {n} correct localized scans");
    // χ²₆ has mean 6; over ≥ 30 scans a calibrated mean lies well within [3, 12], and the
    // raw covariance is too confident by more than a factor of 2.
    assert!((3.0..=12.0).contains(&cal), "calibrated mean NEES {cal}");
    assert!(raw > 12.0, "raw mean NEES {raw}");
}
