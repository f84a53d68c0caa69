//! Camera fusion in the localizer, with known answers, on a small simulated urban-loop with
//! a camera (seed 1, the demo's world, which the fused model never trained on): a map
//! built with fused descriptors from the mapping drive; query scans of the other drive
//! near the mapping trajectory, each with its rendered image.
//!
//! - with the camera, segments in view use the fused model and the localizer recovers
//!   the ground-truth pose of every such query within 0.2 m and 1°;
//! - without the camera (`localize`), the same map and queries give the LiDAR-only
//!   result, and `localize_with_camera(_, None)` is the same outcome;
//! - a map without fused descriptors still localizes scans with a camera (LiDAR only);
//! - a map whose fused descriptors are of another model is refused, as is a model that
//!   is not fused.
//!
//! Skipped with a message without the ONNX Runtime library (`make ort`). The camera is
//! the KITTI left colour camera at half resolution, to keep the debug build's ray caster
//! quick.

use nalgebra::{Isometry3, Matrix3, Matrix3x4, Rotation3, Translation3, UnitQuaternion};
use oneshot::cloud::Point;
use oneshot::describe::SegmentDescriber;
use oneshot::describe::fused::{CameraFrame, FusedDescriber};
use oneshot::describe::onnx::OnnxConfig;
use oneshot::describe::patch::CameraModel;
use oneshot::localizer::{Localizer, LocalizerConfig, LocalizerError, OutcomeStatus};
use oneshot::map::{CameraScratch, Map, MapBuildConfig, MapBuilder};
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use oneshot::sim::camera::Camera;
use oneshot::sim::{Sim, SimConfig};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn lib() -> Option<PathBuf> {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo().join(".ort/lib/libonnxruntime.so.1.31.1"));
    lib.is_file().then_some(lib)
}

fn isometry(m: &nalgebra::Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

fn load(lib: &Path, model: &str) -> FusedDescriber {
    FusedDescriber::load(&OnnxConfig {
        model_path: repo().join("models").join(model),
        library_path: Some(lib.to_path_buf()),
        ..OnnxConfig::default()
    })
    .expect(model)
}

struct Shot {
    pose: Isometry3<f64>,
    points: Vec<Point>,
    image: image::RgbImage,
}

fn sha(hex: &str) -> [u8; 32] {
    let mut s = [0u8; 32];
    for (i, b) in s.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("hex");
    }
    s
}

#[test]
fn fused_localization_recovers_known_poses_and_falls_back_without_fused_descriptors() {
    let Some(lib) = lib() else {
        eprintln!("skipping: ONNX Runtime library not installed (run `make ort`)");
        return;
    };
    let sim = Sim::new(SimConfig::new("urban-loop", 1, 0.02)).expect("sim");
    let cam = Camera::kitti_left_colour().scaled(0.5);
    let model = CameraModel::new(
        cam.width,
        cam.height,
        &Matrix3x4::from_row_slice(&cam.p),
        &cam.t_cam0_lidar,
    );
    let mut scratch = Default::default();
    let mut shot = |drive: usize, f: usize| Shot {
        pose: isometry(&sim.t_world_lidar(drive, f)),
        points: sim.scan(drive, f, &mut scratch).points,
        image: sim.render(drive, f, &cam, &mut scratch).image,
    };
    let mapping: Vec<Shot> = (0..sim.frames(0)).step_by(2).map(|f| shot(0, f)).collect();
    // Query scans of drive 1 within 3 m of a mapping pose, at most 8 spread over it.
    let near: Vec<usize> = (0..sim.frames(1))
        .filter(|&f| {
            let p = isometry(&sim.t_world_lidar(1, f)).translation.vector;
            mapping
                .iter()
                .any(|m| (m.pose.translation.vector - p).norm() < 3.0)
        })
        .collect();
    assert!(near.len() >= 4, "{} query scans near the map", near.len());
    let step = near.len().div_ceil(8);
    let queries: Vec<Shot> = near.iter().step_by(step).map(|&f| shot(1, f)).collect();

    // The map, with and without fused descriptors (same LiDAR part).
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
    let mut eigen = oneshot::describe::EigenDescriber::new();
    let mut fused = load(&lib, "fused.onnx");
    let builder = || {
        MapBuilder::new(
            eigen.model_id(),
            eigen.model_sha256(),
            eigen.dim(),
            "vlp16",
            MapBuildConfig::default(),
        )
    };
    let mut with = builder().with_fused(fused.model_id(), sha(fused.model_sha256()), fused.dim());
    let mut without = builder();
    let mut cs = CameraScratch::default();
    let mut desc = Vec::new();
    let mut seen = 0;
    for (i, m) in mapping.iter().enumerate() {
        let frame = CameraFrame {
            image: &m.image,
            camera: &model,
        };
        let (_, nv) = with
            .add_points_with_camera(
                &mut seg,
                &mut eigen,
                &mut fused,
                Some(&frame),
                &mut cs,
                i as u32,
                &m.pose,
                &m.points,
            )
            .expect("add with camera");
        seen += nv;
        without
            .add_points(
                &mut seg, &mut eigen, &mut desc, i as u32, &m.pose, &m.points,
            )
            .expect("add");
    }
    let map_fused = with.finish().expect("map");
    let map_plain = without.finish().expect("map");
    let rows = map_fused.fused.as_ref().map_or(0, |f| f.len());
    assert!(
        seen > 0 && rows > 0 && rows < map_fused.segments.len(),
        "{seen} {rows}"
    );
    assert_eq!(map_fused.segments, map_plain.segments, "same LiDAR part");
    // Through the file format and back.
    let tmp = tempfile::tempdir().expect("tmp");
    let path = tmp.path().join("fused.map");
    oneshot::map::save(&map_fused, &path).expect("save");
    let back = oneshot::map::load(&path).expect("load");
    assert_eq!(back.fused, map_fused.fused);
    let map_fused = back;

    let localizer = |map: Map| {
        Localizer::new(
            map,
            Box::new(oneshot::describe::EigenDescriber::new()),
            &sensor,
            None,
            LocalizerConfig::default(),
        )
        .expect("localizer")
    };
    let mut loc = localizer(map_fused);
    assert!(loc.set_fused(load(&lib, "fused.onnx")).expect("set_fused"));
    assert!(loc.fusion_active());
    let mut plain = localizer(map_plain);
    assert!(
        !plain
            .set_fused(load(&lib, "fused.onnx"))
            .expect("no fused descriptors")
    );
    let mut lidar_only = localizer(oneshot::map::load(&path).expect("load"));
    let mut fused_used = 0;
    for (i, q) in queries.iter().enumerate() {
        let frame = CameraFrame {
            image: &q.image,
            camera: &model,
        };
        let check = |name: &str, o: &oneshot::localizer::LocalizationOutcome| {
            assert_eq!(
                o.status,
                OutcomeStatus::Localized,
                "{name} query {i}: {o:?}"
            );
            let est = o.t_map_sensor.expect("pose");
            let dt = (est.translation.vector - q.pose.translation.vector).norm();
            let dr = (est.rotation.inverse() * q.pose.rotation)
                .angle()
                .to_degrees();
            assert!(dt < 0.2 && dr < 1.0, "{name} query {i}: {dt} m, {dr}°");
        };
        let o = loc
            .localize_with_camera(&q.points, Some(&frame))
            .expect("fused");
        check("fused", &o);
        assert!(o.fused_segments <= o.segments);
        fused_used += usize::from(o.fused_segments > 0);
        // Without a camera: the LiDAR-only way, on the same map.
        let a = loc.localize(&q.points).expect("lidar");
        let b = loc.localize_with_camera(&q.points, None).expect("lidar");
        let c = lidar_only.localize(&q.points).expect("lidar");
        assert_eq!(a.fused_segments, 0);
        for x in [&b, &c] {
            assert_eq!(
                (x.status, x.t_map_sensor, x.clique, x.candidates),
                (a.status, a.t_map_sensor, a.clique, a.candidates)
            );
        }
        check("lidar", &a);
        // A map without fused descriptors: the camera is not used.
        let o = plain
            .localize_with_camera(&q.points, Some(&frame))
            .expect("plain");
        assert_eq!(o.fused_segments, 0);
        assert_eq!((o.status, o.t_map_sensor), (a.status, a.t_map_sensor));
    }
    assert!(
        fused_used * 2 >= queries.len(),
        "fusion used in {fused_used} of {} queries",
        queries.len()
    );

    // Another fused model than the map's, or a model that is not fused: refused.
    let mut other = oneshot::map::load(&path).expect("load");
    if let Some(f) = other.fused.as_mut() {
        f.meta.model_sha256[0] ^= 1;
    }
    let e = localizer(other)
        .set_fused(load(&lib, "fused.onnx"))
        .expect_err("other fused model");
    assert!(
        matches!(e, LocalizerError::FusedModelMismatch { .. })
            && e.to_string().contains("fused-v1"),
        "{e}"
    );
    let e = localizer(oneshot::map::load(&path).expect("load"))
        .set_fused(load(&lib, "vision.onnx"))
        .expect_err("vision only");
    assert!(matches!(e, LocalizerError::NotFused { .. }), "{e}");
}
