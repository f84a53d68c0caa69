//! Segmentation speed, one thread: median and p99 over many frames.
//! VLP-16-sized scans (~29k points, synthetic; and a real KITTI scan at `hdl64-16`) and
//! HDL-64 scans (~120k points: real KITTI when `../shared/data` is present, else synthetic).
//! `SEGMENT_BENCH_ONLY=NAME` runs only the figures of that name (e.g. `kitti_hdl64`).

use oneshot::cloud::Point;
use oneshot::dataset::{Sequence, shared_data_dir};
use oneshot::segment::synth::street as city;
use oneshot::segment::{RingColumn, SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use std::time::Instant;

fn bench(
    name: &str,
    note: &str,
    seg: &mut Segmenter,
    frames: &[Vec<Point>],
    layouts: Option<&[Vec<RingColumn>]>,
    reps: usize,
) {
    // `SEGMENT_BENCH_REPS=1` (e.g. under `valgrind --tool=callgrind`) overrides the
    // repetitions.
    let reps = std::env::var("SEGMENT_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(reps);
    if std::env::var("SEGMENT_BENCH_ONLY").is_ok_and(|o| o != name) {
        return;
    }
    let mut times = Vec::with_capacity(frames.len() * reps);
    let mut stages: [Vec<f64>; 5] = Default::default();
    let mut segments = 0usize;
    for _ in 0..reps {
        for (i, pts) in frames.iter().enumerate() {
            let t0 = Instant::now();
            let v = seg
                .segment(pts, layouts.map(|l| &l[i][..]))
                .expect("segment");
            segments += v.len();
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            let st = seg.stage_times();
            for (k, t) in [
                st.projection_s,
                st.ground_s,
                st.labelling_s,
                st.merge_filter_s,
                st.segments_s,
            ]
            .into_iter()
            .enumerate()
            {
                stages[k].push(t * 1e3);
            }
        }
    }
    times.sort_by(f64::total_cmp);
    let med = times[times.len() / 2];
    let p99 = times[(times.len() * 99 / 100).min(times.len() - 1)];
    let pts = frames.iter().map(Vec::len).sum::<usize>() / frames.len();
    let per = segments as f64 / times.len() as f64;
    println!(
        "BENCH\tsegment_{name}_median\t{med:.3}\tms\t{note}, {pts} points, {per:.0} segments, {} frames",
        times.len()
    );
    println!(
        "BENCH\tsegment_{name}_p99\t{p99:.3}\tms\t{note}, {pts} points, {} frames",
        times.len()
    );
    // Median of each stage (Segmenter::stage_times), to see where the time goes.
    for (stage, mut v) in [
        "projection",
        "ground",
        "labelling",
        "merge_filter",
        "segments",
    ]
    .into_iter()
    .zip(stages)
    {
        v.sort_by(f64::total_cmp);
        println!(
            "BENCH\tsegment_{name}_{stage}_median\t{:.3}\tms\tstage of the above",
            v[v.len() / 2]
        );
    }
}

/// Ring and column of every point as the segmenter placed it (a point it skipped gets a
/// ring outside the table, so it is skipped again).
fn driver_layout(seg: &mut Segmenter, pts: &[Point]) -> Vec<RingColumn> {
    let view = seg.segment(pts, None).expect("segment");
    (0..pts.len())
        .map(|i| {
            view.point_ring_column(i).unwrap_or(RingColumn {
                ring: u16::MAX,
                column: 0,
            })
        })
        .collect()
}

fn main() {
    let cfg = SegmentationConfig::default();
    let vlp = SensorModel::by_name("vlp16").expect("vlp16");
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");

    let (pts, lay) = city(&vlp);
    let mut seg = Segmenter::new(&vlp, cfg.clone()).expect("segmenter");
    bench(
        "vlp16_synthetic_layout",
        "synthetic VLP-16 city, driver ring/column",
        &mut seg,
        std::slice::from_ref(&pts),
        Some(std::slice::from_ref(&lay)),
        300,
    );
    // The above-ground preset (gated fragment merging and the foot trim, issue #3).
    let above = SegmentationConfig::above_ground();
    let mut seg_above = Segmenter::new(&vlp, above.clone()).expect("segmenter");
    bench(
        "vlp16_synthetic_layout_above_ground",
        "synthetic VLP-16 city, driver ring/column, merge-above-ground.json",
        &mut seg_above,
        std::slice::from_ref(&pts),
        Some(std::slice::from_ref(&lay)),
        300,
    );
    bench(
        "vlp16_synthetic_unordered",
        "synthetic VLP-16 city, rings from elevation",
        &mut seg,
        &[pts],
        None,
        300,
    );

    let real: Vec<Vec<Point>> = shared_data_dir()
        .and_then(|d| Sequence::open(&d.join("kitti/sequences/00")).ok())
        .map(|s| {
            s.frames()
                .iter()
                .filter_map(|&f| s.read_scan(f).ok())
                .collect()
        })
        .unwrap_or_default();
    if real.is_empty() {
        eprintln!("../shared/data/kitti absent: HDL-64 figures from a synthetic scan");
        let (pts, _) = city(&h64);
        let mut seg = Segmenter::new(&h64, cfg.clone()).expect("segmenter");
        bench(
            "hdl64_synthetic",
            "synthetic HDL-64 city, rings from elevation",
            &mut seg,
            &[pts],
            None,
            50,
        );
    } else {
        let kitti = Segmenter::with_kitti_hdl64_rings(cfg.clone());
        let mut seg16 = Segmenter::new(&h16, kitti.clone()).expect("segmenter");
        seg16.set_source_sensor(Some(&h64)).expect("source");
        bench(
            "kitti_hdl64_16",
            "real KITTI 00 scans at 16 of 64 beams (input ~120k points, ~30k kept)",
            &mut seg16,
            &real,
            None,
            20,
        );
        let mut seg16_above =
            Segmenter::new(&h16, Segmenter::with_kitti_hdl64_rings(above)).expect("segmenter");
        seg16_above.set_source_sensor(Some(&h64)).expect("source");
        bench(
            "kitti_hdl64_16_above_ground",
            "real KITTI 00 scans at 16 of 64 beams, merge-above-ground.json",
            &mut seg16_above,
            &real,
            None,
            20,
        );
        let mut seg64 = Segmenter::new(&h64, kitti).expect("segmenter");
        bench(
            "kitti_hdl64",
            "real KITTI 00 scans, 64 beams",
            &mut seg64,
            &real,
            None,
            20,
        );
        // The same scans as an HDL-64 driver delivers them: ring and column per point
        // (here the cells the ring recovery found, so the segments are the same).
        let layouts: Vec<Vec<RingColumn>> = real
            .iter()
            .map(|pts| driver_layout(&mut seg64, pts))
            .collect();
        bench(
            "kitti_hdl64_layout",
            "real KITTI 00 scans, 64 beams, driver ring/column",
            &mut seg64,
            &real,
            Some(&layouts),
            20,
        );
        // The same scans without a layout, in the order a spinning sensor fires (column
        // by column, across the rings), as a driver may send them: the projection's lanes
        // then find each point's ring from its elevation's bin instead of the last one's.
        let firing: Vec<Vec<Point>> = real
            .iter()
            .zip(&layouts)
            .map(|(pts, lay)| {
                let mut order: Vec<usize> = (0..pts.len()).collect();
                order.sort_by_key(|&i| (lay[i].column, lay[i].ring));
                order.iter().map(|&i| pts[i]).collect()
            })
            .collect();
        bench(
            "kitti_hdl64_firing_order",
            "real KITTI 00 scans, 64 beams, rings from elevation, points in firing order",
            &mut seg64,
            &firing,
            None,
            20,
        );
        // A longer smoothing window (9 angles; the ground stage's streaming form serves the
        // windows of 5 to 11).
        let mut window9 = Segmenter::with_kitti_hdl64_rings(cfg.clone());
        window9.ground.savgol_window = 9;
        let mut seg64_w9 = Segmenter::new(&h64, window9).expect("segmenter");
        bench(
            "kitti_hdl64_window9",
            "real KITTI 00 scans, 64 beams, ground.savgol_window 9",
            &mut seg64_w9,
            &real,
            None,
            20,
        );
    }
}
