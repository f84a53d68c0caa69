//! Helpers shared by the integration tests that run the `oneshot` binary (each test file
//! is its own crate and uses some of them).
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

mod ports;
#[allow(unused_imports)]
pub use ports::*;

/// The `oneshot` binary of this build.
pub fn oneshot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oneshot"))
}

/// Runs `cmd`, asserts that it succeeded (its stderr in the message) and returns stderr.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run oneshot");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{cmd:?}: {stderr}");
    stderr
}

/// `oneshot sim --preset PRESET --seed SEED --scale SCALE --out OUT` (add more arguments
/// before running it).
pub fn sim(preset: &str, seed: u64, scale: &str, out: &Path) -> Command {
    let mut c = oneshot();
    c.args(["sim", "--preset", preset, "--seed", &seed.to_string()])
        .args(["--scale", scale, "--out"])
        .arg(out);
    c
}

/// The repository root.
pub fn repo() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The ONNX Runtime library: `ORT_DYLIB_PATH`, else `make ort`'s; `None` when absent.
pub fn ort_lib() -> Option<std::path::PathBuf> {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(std::path::PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo().join(".ort/lib/libonnxruntime.so.1.31.1"));
    lib.is_file().then_some(lib)
}

/// A row-major 4 × 4 rigid transform as an isometry.
pub fn isometry(m: &nalgebra::Matrix4<f64>) -> nalgebra::Isometry3<f64> {
    let r: nalgebra::Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        nalgebra::UnitQuaternion::from_rotation_matrix(
            &nalgebra::Rotation3::from_matrix_unchecked(r),
        ),
    )
}

/// The camera path's fixture: a small urban-loop (seed 1, scale 0.02) with rendered
/// half-resolution images, mapped from every second frame of drive 00 with the eigen
/// describer and `models/fused.onnx`; a localizer on it with the fused model set; ten
/// query scans with their images from drive 01.
pub struct FusedFixture {
    /// Localizer with the map and both describers.
    pub localizer: oneshot::localizer::Localizer,
    /// The images' camera.
    pub model: oneshot::describe::patch::CameraModel,
    /// Query scans and their images.
    pub queries: Vec<(Vec<oneshot::cloud::Point>, image::RgbImage)>,
}

/// Builds the [`FusedFixture`] with the ONNX Runtime library `lib`.
pub fn fused_fixture(lib: &Path) -> FusedFixture {
    use oneshot::describe::SegmentDescriber;
    use oneshot::describe::fused::{CameraFrame, FusedDescriber};
    use oneshot::describe::onnx::OnnxConfig;
    use oneshot::describe::patch::CameraModel;
    use oneshot::localizer::{Localizer, LocalizerConfig};
    use oneshot::map::{MapBuildConfig, MapBuilder};
    use oneshot::segment::{SegmentationConfig, Segmenter};
    use oneshot::sensor::SensorModel;
    use oneshot::sim::{Sim, SimConfig};
    let fused = || {
        FusedDescriber::load(&OnnxConfig {
            model_path: repo().join("models/fused.onnx"),
            library_path: Some(lib.to_path_buf()),
            ..OnnxConfig::default()
        })
        .expect("fused.onnx")
    };
    let sim = Sim::new(SimConfig::new("urban-loop", 1, 0.02)).expect("sim");
    let cam = oneshot::sim::camera::Camera::kitti_left_colour().scaled(0.5);
    let model = CameraModel::new(
        cam.width,
        cam.height,
        &nalgebra::Matrix3x4::from_row_slice(&cam.p),
        &cam.t_cam0_lidar,
    );
    let mut scratch = Default::default();
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
    let mut eigen = oneshot::describe::EigenDescriber::new();
    let mut f = fused();
    let mut sha = [0u8; 32];
    for (i, b) in sha.iter_mut().enumerate() {
        *b = u8::from_str_radix(&f.model_sha256()[2 * i..2 * i + 2], 16).expect("hex");
    }
    let mut b = MapBuilder::new(
        eigen.model_id(),
        eigen.model_sha256(),
        eigen.dim(),
        "vlp16",
        MapBuildConfig::default(),
    )
    .with_fused(f.model_id(), sha, f.dim());
    let mut cs = oneshot::map::CameraScratch::default();
    for fr in (0..sim.frames(0)).step_by(2) {
        let pose = isometry(&sim.t_world_lidar(0, fr));
        let pts = sim.scan(0, fr, &mut scratch).points;
        let image = sim.render(0, fr, &cam, &mut scratch).image;
        let frame = CameraFrame {
            image: &image,
            camera: &model,
        };
        b.add_points_with_camera(
            &mut seg,
            &mut eigen,
            &mut f,
            Some(&frame),
            &mut cs,
            fr as u32,
            &pose,
            &pts,
        )
        .expect("add");
    }
    let mut localizer = Localizer::new(
        b.finish().expect("map"),
        Box::new(eigen),
        &sensor,
        None,
        LocalizerConfig::default(),
    )
    .expect("localizer");
    assert!(localizer.set_fused(fused()).expect("set_fused"));
    let n1 = sim.frames(1);
    let queries = (0..n1)
        .step_by((n1 / 10).max(1))
        .map(|fr| {
            (
                sim.scan(1, fr, &mut scratch).points,
                sim.render(1, fr, &cam, &mut scratch).image,
            )
        })
        .collect();
    FusedFixture {
        localizer,
        model,
        queries,
    }
}
