//! Fused LiDAR–vision description of one scan's segments on one core: the segments in the
//! camera's view go through `models/fused.onnx` (patch extraction included), the others
//! through the LiDAR-only `models/edge.onnx`. Synthetic scans of 50 segments with 12, 25
//! and 50 of them in view (a 90° camera sees about a quarter of a 360° scan), and the real
//! KITTI 00 frame 0 (16 beams) when ../shared/data is present. Prints `BENCH` lines.

use oneshot::cloud::Point;
use oneshot::describe::fused::FusedDescriber;
use oneshot::describe::onnx::{OnnxConfig, OnnxDescriber};
use oneshot::describe::patch::{CameraModel, PatchConfig, PatchExtractor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

const SEGMENTS: usize = 50;

/// `n` box-shaped segments; the first `in_view` straight ahead of the camera (x 8–30 m),
/// the others behind it.
fn segments(n: usize, in_view: usize) -> Vec<Vec<Point>> {
    let mut r = ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|i| {
            let ext = [
                r.random_range(0.3..4.0f32),
                r.random_range(0.2..2.0f32),
                r.random_range(0.3..3.0f32),
            ];
            let x0 = r.random_range(8.0..30.0f32) * if i < in_view { 1.0 } else { -1.0 };
            let y0 = r.random_range(-0.4..0.4f32) * x0.abs();
            (0..r.random_range(100..800))
                .map(|_| Point {
                    x: x0 + r.random_range(0.0..ext[0]),
                    y: y0 + r.random_range(0.0..ext[1]),
                    z: r.random_range(0.0..ext[2]) - 1.5,
                    intensity: 0.0,
                })
                .collect()
        })
        .collect()
}

struct Pipeline {
    ex: PatchExtractor,
    fused: FusedDescriber,
    edge: OnnxDescriber,
    patches: Vec<u8>,
    out_fused: Vec<f32>,
    out_edge: Vec<f32>,
}

impl Pipeline {
    /// Describes one scan; returns the number of segments in view.
    fn scan(&mut self, image: &image::RgbImage, segs: &[&[Point]]) -> usize {
        let plen = self.ex.patch_len();
        let mut view: Vec<&[Point]> = Vec::with_capacity(segs.len());
        let mut other: Vec<&[Point]> = Vec::with_capacity(segs.len());
        for s in segs {
            let k = view.len();
            let slot = &mut self.patches[k * plen..(k + 1) * plen];
            match self.ex.extract(image, s, slot).expect("sizes") {
                Some(_) => view.push(s),
                None => other.push(s),
            }
        }
        let (nv, no) = (view.len(), other.len());
        self.fused
            .describe(
                &view,
                &self.patches[..nv * plen],
                &mut self.out_fused[..nv * 64],
            )
            .expect("fused");
        self.edge
            .describe(&other, &mut self.out_edge[..no * 64])
            .expect("edge");
        nv
    }
}

fn time_scan(p: &mut Pipeline, image: &image::RgbImage, segs: &[&[Point]], reps: usize) -> f64 {
    p.scan(image, segs);
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        p.scan(image, segs);
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    best
}

fn main() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo.join(".ort/lib/libonnxruntime.so.1.31.1"));
    if !lib.is_file() {
        eprintln!("skipping: ONNX Runtime library not installed (make ort)");
        return;
    }
    let cfg = |m: &str| OnnxConfig {
        model_path: repo.join("models").join(m),
        library_path: Some(lib.clone()),
        intra_threads: 1,
        max_batch: 64,
        expected_model_id: None,
    };
    for m in ["fused.onnx", "edge.onnx"] {
        if !repo.join("models").join(m).is_file() {
            eprintln!("skipping: models/{m} absent");
            return;
        }
    }
    let fused = FusedDescriber::load(&cfg("fused.onnx")).expect("models/fused.onnx");
    let size = fused.patch_size();
    let cam = CameraModel::new(
        1241,
        376,
        &nalgebra::Matrix3x4::from_row_slice(&oneshot::sim::output::KITTI_P[2]),
        &oneshot::sim::output::kitti_tr(),
    );
    let ex = PatchExtractor::new(
        cam,
        PatchConfig {
            size,
            ..PatchConfig::default()
        },
    )
    .expect("patch config");
    let plen = ex.patch_len();
    let mut p = Pipeline {
        ex,
        fused,
        edge: OnnxDescriber::load(&cfg("edge.onnx")).expect("models/edge.onnx"),
        patches: vec![0; 512 * plen],
        out_fused: vec![0.0; 512 * 64],
        out_edge: vec![0.0; 512 * 64],
    };
    let mut r = ChaCha8Rng::seed_from_u64(3);
    let image = image::RgbImage::from_fn(1241, 376, |_, _| {
        image::Rgb([r.random(), r.random(), r.random()])
    });
    for in_view in [12, 25, 50] {
        let segs = segments(SEGMENTS, in_view);
        let refs: Vec<&[Point]> = segs.iter().map(|s| &s[..]).collect();
        let t = Instant::now();
        let reps = 40;
        let mut nv = 0;
        for _ in 0..reps {
            for (k, s) in refs.iter().enumerate().take(in_view) {
                if p.ex
                    .extract(&image, s, &mut p.patches[k * plen..(k + 1) * plen])
                    .expect("sizes")
                    .is_some()
                {
                    nv += 1;
                }
            }
        }
        let us = t.elapsed().as_secs_f64() * 1e6 / (reps * in_view) as f64;
        assert_eq!(nv, reps * in_view, "synthetic segments must be in view");
        println!(
            "BENCH\tfused/patch_extract\t{us:.1}\tus/segment\t{size}x{size} patch, projection of 100-800 points ({in_view} in view)"
        );
        let ms = time_scan(&mut p, &image, &refs, 15);
        if in_view == 12 {
            // The LiDAR-only description of the same scan in the same run (load reference).
            let mut out = vec![0.0; SEGMENTS * 64];
            p.edge.describe(&refs, &mut out).expect("edge");
            let mut best = f64::INFINITY;
            for _ in 0..15 {
                let t = Instant::now();
                p.edge.describe(&refs, &mut out).expect("edge");
                best = best.min(t.elapsed().as_secs_f64() * 1e3);
            }
            println!(
                "BENCH\tfused/scan_{SEGMENTS}seg_edge_only\t{best:.2}\tms/scan\tedge.onnx ({}, {} scales) for all {SEGMENTS} (LiDAR-only reference, same run)",
                p.edge.model_id(),
                p.edge.scale_inputs().width()
            );
            // Where the time of the fused scan goes: the three parts alone.
            let plen = p.ex.patch_len();
            let best_of = |f: &mut dyn FnMut()| {
                f();
                let mut best = f64::INFINITY;
                for _ in 0..15 {
                    let t = Instant::now();
                    f();
                    best = best.min(t.elapsed().as_secs_f64() * 1e3);
                }
                best
            };
            let (view, other) = refs.split_at(in_view);
            let patches_ms = best_of(&mut || {
                for (k, s) in view.iter().enumerate() {
                    let _ =
                        p.ex.extract(&image, s, &mut p.patches[k * plen..(k + 1) * plen]);
                }
            });
            let fused_ms = best_of(&mut || {
                p.fused
                    .describe(
                        view,
                        &p.patches[..in_view * plen],
                        &mut p.out_fused[..in_view * 64],
                    )
                    .expect("fused");
            });
            let edge_ms = best_of(&mut || {
                p.edge
                    .describe(other, &mut p.out_edge[..other.len() * 64])
                    .expect("edge");
            });
            println!(
                "BENCH\tfused/part_patches_{in_view}\t{patches_ms:.2}\tms/scan\tpatch extraction of the {in_view} in view"
            );
            println!(
                "BENCH\tfused/part_fused_{in_view}\t{fused_ms:.2}\tms/scan\tfused.onnx on {in_view} patches + voxel grids, one batch"
            );
            println!(
                "BENCH\tfused/part_edge_{}\t{edge_ms:.2}\tms/scan\tedge.onnx on the {} out of view",
                other.len(),
                other.len()
            );
        }
        println!(
            "BENCH\tfused/scan_{SEGMENTS}seg_{in_view}view\t{ms:.2}\tms/scan\tfused.onnx for {in_view} in view + edge.onnx for {}, patches included, 1 thread, best of 15",
            SEGMENTS - in_view
        );
    }
    // The real KITTI 00 frame 0 (16 beams), when present.
    let Some(dir) = oneshot::dataset::shared_data_dir() else {
        eprintln!("skipping the KITTI scan: ../shared/data absent");
        return;
    };
    let Ok(seq) = oneshot::dataset::Sequence::open(&dir.join("kitti/sequences/00")) else {
        eprintln!("skipping the KITTI scan: kitti/sequences/00 absent");
        return;
    };
    let (Ok(h64), Ok(h16)) = (
        oneshot::sensor::SensorModel::by_name("hdl64"),
        oneshot::sensor::SensorModel::by_name("hdl64-16"),
    ) else {
        return;
    };
    let points = seq.read_scan(0).expect("scan 0");
    let img = seq.read_image(0).expect("image").expect("image 0");
    let calib = seq.calib().expect("calib");
    p.ex = PatchExtractor::new(
        CameraModel::new(
            img.width(),
            img.height(),
            &calib.p[2],
            &calib.t_cam0_lidar_matrix,
        ),
        *p.ex.config(),
    )
    .expect("patch config");
    let mut seg = oneshot::segment::Segmenter::new(
        &h16,
        oneshot::segment::Segmenter::with_kitti_hdl64_rings(
            oneshot::segment::SegmentationConfig::default(),
        ),
    )
    .expect("segmenter");
    seg.set_source_sensor(Some(&h64)).expect("hdl64 source");
    let view = seg.segment(&points, None).expect("segment");
    let segs: Vec<Vec<Point>> = view.iter().map(|s| s.points.to_vec()).collect();
    let refs: Vec<&[Point]> = segs.iter().map(|s| &s[..]).collect();
    let nv = p.scan(&img, &refs);
    let ms = time_scan(&mut p, &img, &refs, 15);
    println!(
        "BENCH\tfused/scan_kitti00_0\t{ms:.2}\tms/scan\t{} segments, {nv} in view (fused), rest edge, 1 thread",
        refs.len()
    );
}
