//! Zero heap allocations per frame in `Localizer::localize` after warm-up: a counting
//! global allocator over many scans (40 scans of a small simulated urban-loop query
//! drive, plus scans of another simulated town and an empty scan, which are refused,
//! repeated), for the eigen describer (alone and with its scan context, `eigen+ctx`) and for `models/edge.onnx` (edge-v4) and
//! `models/edge-v3.onnx` (skipped with a message when the ONNX Runtime library is not
//! installed).
//!
//! Scans counted: 1000 per describer in an optimised build (`cargo test --release --test
//! localize_alloc`), 50 in a debug build (a debug scan costs ~40–60 ms here, which would
//! make 1000 scans take minutes); `ONESHOT_ALLOC_SCANS` overrides both.
//!
//! ONNX Runtime's own C++ allocations do not go through Rust's allocator and are not
//! counted here.

use nalgebra::Isometry3;
mod common;
use common::{isometry, ort_lib as lib, repo};
use oneshot::cloud::Point;
use oneshot::describe::SegmentDescriber;
use oneshot::describe::onnx::{OnnxConfig, OnnxDescriber};
use oneshot::localizer::{Localizer, LocalizerConfig, OutcomeStatus};
use oneshot::map::{Map, MapBuildConfig, MapBuilder};
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use oneshot::sim::{Sim, SimConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

/// A small urban-loop: the mapping drive's scans with poses, the query drive's scans.
struct Drive {
    map_scans: Vec<(Isometry3<f64>, Vec<Point>)>,
    queries: Vec<Vec<Point>>,
}

fn drive() -> Drive {
    let sim = Sim::new(SimConfig::new("urban-loop", 1, 0.08)).expect("sim");
    let mut scratch = Default::default();
    let map_scans = (0..sim.frames(0))
        .step_by(2)
        .map(|f| {
            let pose = isometry(&sim.t_world_lidar(0, f));
            (pose, sim.scan(0, f, &mut scratch).points)
        })
        .collect();
    let mut queries: Vec<Vec<Point>> = (0..sim.frames(1))
        .step_by(3)
        .take(40)
        .map(|f| sim.scan(1, f, &mut scratch).points)
        .collect();
    // Places the map has never seen, and nothing at all: refused scans.
    let other = Sim::new(SimConfig::new("urban-loop", 11, 0.08)).expect("sim");
    queries.extend(
        (0..other.frames(1))
            .step_by(17)
            .take(6)
            .map(|f| other.scan(1, f, &mut scratch).points),
    );
    queries.push(Vec::new());
    Drive { map_scans, queries }
}

fn build_map(d: &Drive, describer: &mut dyn SegmentDescriber) -> Map {
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
    let mut b = MapBuilder::new(
        describer.model_id(),
        describer.model_sha256(),
        describer.dim(),
        "vlp16",
        MapBuildConfig {
            merge_descriptor_dims: describer.shape_dim(),
            ..MapBuildConfig::default()
        },
    );
    let mut scratch = Vec::new();
    for (i, (pose, pts)) in d.map_scans.iter().enumerate() {
        b.add_points(&mut seg, describer, &mut scratch, i as u32, pose, pts)
            .expect("add");
    }
    b.finish().expect("map")
}

/// Localizes every query once (warm-up), then again until `scans` were counted.
/// Returns (scans localized while counting, allocations, localized share).
fn count(loc: &mut Localizer, queries: &[Vec<Point>], scans: usize) -> (usize, usize, f64) {
    for q in queries {
        loc.localize(q).expect("warm-up");
    }
    let mut done = 0;
    let mut localized = 0;
    let before = allocs();
    while done < scans {
        for q in queries {
            let o = loc.localize(q).expect("localize");
            localized += usize::from(o.status == OutcomeStatus::Localized);
            done += 1;
        }
    }
    let after = allocs();
    (done, after - before, localized as f64 / done as f64)
}

fn localizer(map: Map, describer: Box<dyn SegmentDescriber>) -> Localizer {
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    Localizer::new(map, describer, &sensor, None, LocalizerConfig::default()).expect("localizer")
}

fn scans_to_count() -> usize {
    std::env::var("ONESHOT_ALLOC_SCANS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(if cfg!(debug_assertions) { 50 } else { 1000 })
}

fn check(name: &str, mut describer: Box<dyn SegmentDescriber>) {
    let d = drive();
    assert!(d.map_scans.len() >= 10 && d.queries.len() >= 10);
    let map = build_map(&d, describer.as_mut());
    let mut loc = localizer(map, describer);
    let (scans, n, share) = count(&mut loc, &d.queries, scans_to_count());
    eprintln!("{name}: {scans} scans, {n} allocations, {share:.3} localized");
    assert_eq!(n, 0, "{name}: {n} heap allocations in {scans} scans");
    // The scans ran the whole pipeline: most of them localize, the others are refused.
    assert!(share > 0.5 && share < 1.0, "{name}: {share} localized");
    // The counter works.
    let before = allocs();
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(allocs() > before);
    drop(v);
}

#[test]
fn localize_with_eigen_allocates_nothing_per_frame_after_warm_up() {
    check("eigen", Box::new(oneshot::describe::EigenDescriber::new()));
}

/// `eigen+ctx`: the scan context after each row, matched with the context k-d tree.
#[test]
fn localize_with_eigen_and_context_allocates_nothing_per_frame_after_warm_up() {
    check(
        "eigen+ctx",
        oneshot::describe::by_name("eigen+ctx").expect("eigen+ctx"),
    );
}

/// `eigen+int`: the returns' intensity after each row, matched with the intensity k-d
/// tree.
#[test]
fn localize_with_eigen_and_intensity_allocates_nothing_per_frame_after_warm_up() {
    check(
        "eigen+int",
        oneshot::describe::by_name("eigen+int").expect("eigen+int"),
    );
}

/// `eigen+int+ctx+pool`: every wrapper of the describer chain (intensity, scan context,
/// the neighbours' pooled rows), matched by brute force.
#[test]
fn localize_with_every_wrapper_allocates_nothing_per_frame_after_warm_up() {
    check(
        "eigen+int+ctx+pool",
        oneshot::describe::by_name("eigen+int+ctx+pool").expect("eigen+int+ctx+pool"),
    );
}

/// `check` with the shipped ONNX model `models/{file}` (skipped without ONNX Runtime).
fn check_onnx(file: &str) {
    let Some(lib) = lib() else {
        eprintln!("skipping the ONNX case: ONNX Runtime library not installed (run `make ort`)");
        return;
    };
    let cfg = OnnxConfig {
        model_path: repo().join("models").join(file),
        library_path: Some(lib),
        ..OnnxConfig::default()
    };
    check(file, Box::new(OnnxDescriber::load(&cfg).expect(file)));
}

/// `models/edge.onnx` (edge-v4): its `scales` input has width 5 (the height of the segment).
#[test]
fn localize_with_edge_onnx_allocates_nothing_per_frame_after_warm_up() {
    check_onnx("edge.onnx");
}

/// `models/edge-v3.onnx`: `scales` of width 3 (the extent only).
#[test]
fn localize_with_edge_v3_onnx_allocates_nothing_per_frame_after_warm_up() {
    check_onnx("edge-v3.onnx");
}

/// The camera path: segments in view described with `models/fused.onnx` against a map
/// with fused descriptors (a small urban-loop with rendered half-resolution images; the
/// other segments with the eigen describer).
#[test]
fn localize_with_camera_allocates_nothing_per_frame_after_warm_up() {
    use oneshot::describe::fused::CameraFrame;
    let Some(lib) = lib() else {
        eprintln!("skipping the fused case: ONNX Runtime library not installed (run `make ort`)");
        return;
    };
    let common::FusedFixture {
        localizer: mut loc,
        model,
        queries,
    } = common::fused_fixture(&lib);
    let run = |loc: &mut Localizer, q: &(Vec<Point>, image::RgbImage)| {
        let frame = CameraFrame {
            image: &q.1,
            camera: &model,
        };
        loc.localize_with_camera(&q.0, Some(&frame))
            .expect("localize")
    };
    for q in &queries {
        run(&mut loc, q);
    }
    let scans = scans_to_count().min(200);
    let (mut done, mut fused_scans) = (0, 0);
    let before = allocs();
    while done < scans {
        for q in &queries {
            fused_scans += usize::from(run(&mut loc, q).fused_segments > 0);
            done += 1;
        }
    }
    let n = allocs() - before;
    eprintln!("fused: {done} scans ({fused_scans} with segments in view), {n} allocations");
    assert!(
        fused_scans * 2 > done,
        "{fused_scans} of {done} used fusion"
    );
    assert_eq!(n, 0, "fused: {n} heap allocations in {done} scans");
}
