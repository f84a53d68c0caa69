use super::synth::{Aabb, scan};
use super::*;

fn vlp16() -> SensorModel {
    SensorModel::by_name("vlp16").expect("vlp16")
}

fn two_boxes() -> [Aabb; 2] {
    [
        // A car-sized box ahead, another to the left.
        Aabb {
            min: [8.0, -1.0, -1.73],
            max: [12.0, 1.0, 0.5],
        },
        Aabb {
            min: [-1.0, 6.0, -1.73],
            max: [1.0, 8.0, 0.5],
        },
    ]
}

fn centroid_of_hits(points: &[Point], b: &Aabb) -> [f32; 3] {
    let inside = |p: &&Point| {
        (0..3).all(|a| {
            let v = [p.x, p.y, p.z][a];
            v >= b.min[a] - 1e-3 && v <= b.max[a] + 1e-3
        }) && p.z > b.min[2] + 0.05
    };
    let hits: Vec<&Point> = points.iter().filter(inside).collect();
    let n = hits.len() as f32;
    [
        hits.iter().map(|p| p.x).sum::<f32>() / n,
        hits.iter().map(|p| p.y).sum::<f32>() / n,
        hits.iter().map(|p| p.z).sum::<f32>() / n,
    ]
}

fn check_two_boxes(layout: bool) {
    let s = vlp16();
    let boxes = two_boxes();
    let (pts, lay) = scan(&s, Some(-1.73), &boxes);
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    let view = seg
        .segment(&pts, layout.then_some(&lay[..]))
        .expect("segment");
    assert_eq!(view.len(), 2, "counters {:?}", view.counters);
    assert!(view.counters.ground_cells > 1000, "{:?}", view.counters);
    for b in &boxes {
        let want = centroid_of_hits(&pts, b);
        let found = view.iter().find(|sg| {
            let c = sg.info.centroid;
            (c[0] - want[0]).hypot(c[1] - want[1]) < 0.1
        });
        let sg = found.expect("segment at the box");
        assert!((sg.info.centroid[2] - want[2]).abs() < 0.1);
        // All its points are on the box.
        for p in sg.points {
            assert!(p.x >= b.min[0] - 0.01 && p.x <= b.max[0] + 0.01);
            assert!(p.y >= b.min[1] - 0.01 && p.y <= b.max[1] + 0.01);
        }
        let ext = sg.info.extent_m();
        assert!(ext[0] <= b.max[0] - b.min[0] + 0.01 && ext[1] <= b.max[1] - b.min[1] + 0.01);
        assert_eq!(sg.points.len(), sg.indices.len());
        for (p, &i) in sg.points.iter().zip(sg.indices) {
            assert_eq!(*p, pts[i as usize]);
        }
    }
    // Ground points are labelled ground.
    let labels = view.point_segments();
    let ground = pts
        .iter()
        .zip(labels)
        .filter(|(p, _)| p.z < -1.72)
        .filter(|(_, l)| **l == POINT_GROUND)
        .count();
    let on_plane = pts.iter().filter(|p| p.z < -1.72).count();
    assert!(
        ground as f32 > 0.95 * on_plane as f32,
        "{ground}/{on_plane}"
    );
}

#[test]
fn ground_and_two_boxes_give_two_segments_with_layout() {
    check_two_boxes(true);
}

#[test]
fn ground_and_two_boxes_give_two_segments_from_elevations() {
    check_two_boxes(false);
}

#[test]
fn wall_at_an_oblique_angle_stays_one_segment() {
    let s = vlp16();
    // A wall along x at y = 5 m from x = 2 to 14 m: seen at 20..70 degrees incidence.
    let wall = Aabb {
        min: [2.0, 5.0, -1.73],
        max: [14.0, 5.3, 2.0],
    };
    let (pts, lay) = scan(&s, Some(-1.73), &[wall]);
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    let view = seg.segment(&pts, Some(&lay)).expect("segment");
    assert_eq!(view.len(), 1, "{:?}", view.counters);
    let wall_pts = pts.iter().filter(|p| p.y > 4.99 && p.z > -1.6).count();
    let got = view.get(0).expect("one").points.len();
    assert!(got as f32 > 0.95 * wall_pts as f32, "{got} of {wall_pts}");
    let f = view.get(0).expect("one").info.features;
    // 12 m long, 3.7 m tall, flat: no scatter, horizontal principal axis.
    assert!(
        f.scattering < 0.01 && f.linearity + f.planarity > 0.99,
        "{f:?}"
    );
    assert!(f.pointing_up < 0.1, "{f:?}");
}

#[test]
fn box_behind_the_sensor_joins_across_the_azimuth_wrap() {
    let s = vlp16();
    let b = Aabb {
        min: [-9.0, -1.5, -1.73],
        max: [-7.0, 1.5, 0.5],
    };
    let (pts, lay) = scan(&s, Some(-1.73), &[b]);
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    let view = seg.segment(&pts, Some(&lay)).expect("segment");
    assert_eq!(view.len(), 1, "{:?}", view.counters);
    let sg = view.get(0).expect("one");
    let cols: Vec<u16> = sg.indices.iter().map(|&i| lay[i as usize].column).collect();
    assert!(cols.contains(&0) && cols.contains(&(s.columns as u16 - 1)));
    assert!(sg.info.min[1] < -1.0 && sg.info.max[1] > 1.0);
    // With the threshold at 89 degrees nothing joins (every pair has beta < 89 here).
    // (Fragment merging off: it would join them by distance.)
    let cfg = SegmentationConfig {
        theta_deg: 89.0,
        merge_distance_m: 0.0,
        ..Default::default()
    };
    let mut strict = Segmenter::new(&s, cfg).expect("segmenter");
    assert_eq!(strict.segment(&pts, Some(&lay)).expect("segment").len(), 0);
}

/// A porous object: the returns of a box 10 m ahead scattered in depth by up to 0.6 m,
/// and half of its rays passing through (as in a tree crown). The β test alone
/// shatters it; fragment merging gathers it.
/// Two solid boxes, the second 0.3 m behind the first and partly hidden by it, under a
/// merging `cfg` with `merge_max_cells` set: two segments; without the size limit, one.
fn large_boxes_stay_apart_only_with_the_size_limit(s: &SensorModel, cfg: SegmentationConfig) {
    let boxes = [
        Aabb {
            min: [8.0, -2.0, -1.73],
            max: [9.0, 0.2, 0.5],
        },
        Aabb {
            min: [8.3, 0.0, -1.73],
            max: [9.3, 2.0, 0.5],
        },
    ];
    let (pts, lay) = scan(s, Some(-1.73), &boxes);
    assert!(cfg.merge_max_cells > 0);
    let mut seg = Segmenter::new(s, cfg.clone()).expect("segmenter");
    assert_eq!(seg.segment(&pts, Some(&lay)).expect("segment").len(), 2);
    // Without the size limit they merge.
    let mut seg = Segmenter::new(
        s,
        SegmentationConfig {
            merge_max_cells: 0,
            ..cfg
        },
    )
    .expect("segmenter");
    assert_eq!(seg.segment(&pts, Some(&lay)).expect("segment").len(), 1);
}

/// Returns of `boxes` over the ground at −1.73 m, the boxes' porous: half the rays pass
/// through, the rest return up to `depth_m` deeper (a fixed pseudo-random sequence from
/// `seed`), so the β test breaks each box into fragments. With their layout.
fn porous_boxes(
    s: &SensorModel,
    boxes: &[Aabb],
    seed: u32,
    depth_m: f32,
) -> (Vec<Point>, Vec<RingColumn>) {
    let (all, all_lay) = scan(s, Some(-1.73), boxes);
    let mut k = seed;
    let mut rand = || {
        k = k.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (k >> 8) as f32 / (1u32 << 24) as f32
    };
    let (mut pts, mut lay) = (Vec::new(), Vec::new());
    for (mut p, l) in all.into_iter().zip(all_lay) {
        if p.z > -1.7 {
            if rand() < 0.5 {
                continue; // the ray passes through
            }
            let r = p.range_m();
            let f = (r + depth_m * rand()) / r;
            p.x *= f;
            p.y *= f;
            p.z *= f;
        }
        pts.push(p);
        lay.push(l);
    }
    (pts, lay)
}

#[test]
fn fragment_merging_gathers_a_porous_object_and_keeps_touching_objects_apart() {
    let s = vlp16();
    let b = Aabb {
        min: [10.0, -2.0, -1.0],
        max: [12.0, 2.0, 2.0],
    };
    let on_box = |p: &Point| p.z > -1.7;
    // Scattered 0..0.6 m along the ray.
    let (pts, lay) = porous_boxes(&s, &[b], 0, 0.6);
    let total = pts.iter().filter(|p| on_box(p)).count();
    let largest_share = |cfg: SegmentationConfig| {
        let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
        let view = seg.segment(&pts, Some(&lay)).expect("segment");
        let best = view.iter().map(|sg| sg.points.len()).max().unwrap_or(0);
        best as f32 / total as f32
    };
    let off = largest_share(SegmentationConfig {
        merge_distance_m: 0.0,
        ..Default::default()
    });
    let on = largest_share(SegmentationConfig {
        merge_distance_m: 0.7,
        merge_cols: 4,
        merge_max_cells: 0,
        ..Default::default()
    });
    assert!(off < 0.5, "without merging {off}");
    assert!(on > 0.9, "with merging {on}");

    // Two solid boxes, the second 0.3 m behind the first and partly hidden by it: the
    // β test splits them at the depth jump, and as both are far larger than
    // `merge_max_cells` they stay two.
    large_boxes_stay_apart_only_with_the_size_limit(
        &s,
        SegmentationConfig {
            merge_distance_m: 0.7,
            merge_cols: 4,
            merge_max_cells: 30,
            ..Default::default()
        },
    );
}

/// The foot trim: a box standing 10 m ahead keeps its lowest returns (the −9° beam,
/// 0.15 m over the ground) without it; with `trim_m` 0.2 they are ground and the box's
/// segment starts above them.
#[test]
fn foot_trim_takes_the_returns_just_above_the_ground() {
    let s = vlp16();
    let b = Aabb {
        min: [10.0, -2.0, -1.73],
        max: [12.0, 2.0, 0.5],
    };
    let (pts, lay) = scan(&s, Some(-1.73), &[b]);
    let run = |trim_m: f32| {
        let cfg = SegmentationConfig {
            ground: GroundConfig {
                trim_m,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
        let view = seg.segment(&pts, Some(&lay)).expect("segment");
        assert_eq!(view.len(), 1, "trim {trim_m}: {:?}", view.counters);
        let lowest = view
            .iter()
            .flat_map(|sg| sg.points.iter().map(|p| p.z))
            .fold(f32::INFINITY, f32::min);
        (lowest, view.counters.ground_cells)
    };
    let (low_off, ground_off) = run(0.0);
    let (low_on, ground_on) = run(0.2);
    assert!(
        low_off < -1.73 + 0.2,
        "without the trim the foot stays: {low_off}"
    );
    assert!(
        low_on >= -1.73 + 0.2,
        "with it the foot is ground: {low_on}"
    );
    assert!(ground_on > ground_off, "{ground_on} against {ground_off}");
}

/// The height gate: a porous crown 2.2–4.2 m over the ground gathers into one segment
/// with or without it; a porous hedge standing on the ground gathers only without it
/// (its lowest returns are on the ground, its mean height 0.9 m); without ground returns
/// in the frame, nothing passes the gate.
#[test]
fn height_gate_merges_off_the_ground_only() {
    let s = vlp16();
    let crown = Aabb {
        min: [10.0, -2.0, 0.5],
        max: [12.0, 2.0, 2.5],
    };
    let hedge = Aabb {
        min: [-12.0, -2.0, -1.73],
        max: [-10.0, 2.0, 0.0],
    };
    let (pts, lay) = porous_boxes(&s, &[crown, hedge], 0, 0.6);
    let inside = |p: &Point, b: &Aabb| p.x >= b.min[0] - 0.7 && p.x <= b.max[0] + 0.7 && p.z > -1.7;
    // The largest share of each box's returns in one segment.
    let shares = |cfg: SegmentationConfig| {
        let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
        let view = seg.segment(&pts, Some(&lay)).expect("segment");
        [crown, hedge].map(|b| {
            let total = pts.iter().filter(|p| inside(p, &b)).count();
            let best = view
                .iter()
                .map(|sg| sg.points.iter().filter(|p| inside(p, &b)).count())
                .max()
                .unwrap_or(0);
            best as f32 / total as f32
        })
    };
    let merging = SegmentationConfig {
        merge_distance_m: 0.7,
        merge_cols: 4,
        merge_max_cells: 0,
        ..Default::default()
    };
    let gated = SegmentationConfig {
        merge_min_height_m: Some(0.5),
        merge_min_mean_height_m: Some(2.0),
        ..merging.clone()
    };
    let [crown_off, hedge_off] = shares(SegmentationConfig::default());
    let [crown_on, hedge_on] = shares(merging.clone());
    let [crown_gated, hedge_gated] = shares(gated.clone());
    assert!(
        crown_off < 0.5 && hedge_off < 0.5,
        "without merging {crown_off} {hedge_off}"
    );
    assert!(
        crown_on > 0.9 && hedge_on > 0.8,
        "merging {crown_on} {hedge_on}"
    );
    assert!(crown_gated > 0.9, "gated crown {crown_gated}");
    assert!(hedge_gated < 0.5, "gated hedge {hedge_gated}");
    // The mean-height test alone lets the crown (mean 3.2 m over the ground) through.
    let [crown_mean, hedge_mean] = shares(SegmentationConfig {
        merge_min_height_m: None,
        ..gated.clone()
    });
    assert!(
        crown_mean > 0.9 && hedge_mean < 0.5,
        "mean test {crown_mean} {hedge_mean}"
    );
    // No ground returns (ground removal off): no height to judge by, so no merging.
    let no_ground = |cfg: SegmentationConfig| SegmentationConfig {
        ground: GroundConfig {
            enabled: false,
            ..Default::default()
        },
        ..cfg
    };
    let [crown_ungrounded, _] = shares(no_ground(gated));
    let [crown_ungrounded_plain, _] = shares(no_ground(SegmentationConfig::default()));
    assert!(
        crown_ungrounded_plain < 0.5 && (crown_ungrounded - crown_ungrounded_plain).abs() < 1e-6,
        "{crown_ungrounded} against {crown_ungrounded_plain} without merging"
    );
}

/// Merging by footprint: returns scattered up to 2 m in depth (farther apart than any
/// distance test here allows) over one box's footprint gather; two solid boxes whose
/// footprints overlap stay apart when both exceed `merge_max_cells`.
#[test]
fn footprint_merging_gathers_a_deep_porous_object() {
    let s = vlp16();
    let b = Aabb {
        min: [10.0, -2.0, -1.0],
        max: [12.0, 2.0, 2.0],
    };
    let on_box = |p: &Point| p.z > -1.7;
    let (pts, lay) = porous_boxes(&s, &[b], 7, 2.0);
    let total = pts.iter().filter(|p| on_box(p)).count();
    let largest_share = |cfg: SegmentationConfig| {
        let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
        let view = seg.segment(&pts, Some(&lay)).expect("segment");
        let best = view.iter().map(|sg| sg.points.len()).max().unwrap_or(0);
        best as f32 / total as f32
    };
    let off = largest_share(SegmentationConfig::default());
    let on = largest_share(SegmentationConfig {
        merge_footprint_m: 0.3,
        merge_max_cells: 0,
        merge_cols: 4,
        merge_rows: 2,
        ..Default::default()
    });
    // The distance test alone at the same 0.3 m and window gathers less.
    let by_distance = largest_share(SegmentationConfig {
        merge_distance_m: 0.3,
        merge_max_cells: 0,
        merge_cols: 4,
        merge_rows: 2,
        ..Default::default()
    });
    eprintln!(
        "footprint merging: largest share {off}, by distance {by_distance}, by footprint {on}"
    );
    assert!(off < 0.3, "without merging {off}");
    assert!(by_distance < 0.8, "by distance {by_distance}");
    assert!(on > 0.9, "with merging {on}");

    large_boxes_stay_apart_only_with_the_size_limit(
        &s,
        SegmentationConfig {
            merge_footprint_m: 0.3,
            merge_max_cells: 30,
            ..Default::default()
        },
    );
}

#[test]
fn bad_points_are_skipped_and_counted_and_empty_gives_nothing() {
    let s = vlp16();
    let (mut pts, _) = scan(&s, Some(-1.73), &two_boxes());
    let n = pts.len();
    pts.push(Point {
        x: f32::NAN,
        ..Default::default()
    });
    pts.push(Point {
        x: f32::INFINITY,
        y: 1.0,
        z: 0.0,
        intensity: 0.0,
    });
    pts.push(Point::default());
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    let view = seg.segment(&pts, None).expect("segment");
    assert_eq!(view.counters.skipped_non_finite, 2);
    assert_eq!(view.counters.skipped_zero_range, 1);
    assert_eq!(view.counters.input_points, n + 3);
    assert_eq!(view.len(), 2);
    let view = seg.segment(&[], None).expect("empty");
    assert!(view.is_empty());
    assert_eq!(view.counters, FrameCounters::default());
    let nan_only = [Point {
        x: f32::NAN,
        ..Default::default()
    }; 4];
    let view = seg.segment(&nan_only, None).expect("nan");
    assert!(view.is_empty());
    assert_eq!(view.counters.skipped_non_finite, 4);
}

#[test]
fn cloud_outside_the_table_is_an_error_at_the_first_frame() {
    let s = vlp16();
    let os = SensorModel::by_name("os0-32").expect("os0");
    // OS0 beams reach +-45 degrees; a VLP-16 table ends near +-16.
    let (pts, _) = scan(&os, Some(-1.73), &[]);
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    // An empty frame first does not use up the check.
    assert!(seg.segment(&[], None).expect("empty").is_empty());
    let err = seg.segment(&pts, None).expect_err("does not fit");
    let msg = err.to_string();
    assert!(msg.contains("vlp16") && msg.contains("outside"), "{msg}");
    // A fitting cloud is fine, and later frames only count outside points.
    let (good, _) = scan(&s, Some(-1.73), &two_boxes());
    assert_eq!(seg.segment(&good, None).expect("fits").len(), 2);
    let view = seg.segment(&pts, None).expect("later frame");
    assert!(view.counters.skipped_outside_table > pts.len() / 2);
}

#[test]
fn sixteen_of_sixty_four_rings_drop_the_others() {
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    let (pts, lay) = scan(&h64, Some(-1.73), &two_boxes());
    for layout in [true, false] {
        let mut seg = Segmenter::new(&h16, SegmentationConfig::default()).expect("segmenter");
        seg.set_source_sensor(Some(&h64)).expect("source");
        let view = seg
            .segment(&pts, layout.then_some(&lay[..]))
            .expect("segment");
        let kept_rings = lay.iter().filter(|rc| rc.ring % 4 == 0).count();
        assert_eq!(view.counters.skipped_dropped_ring, pts.len() - kept_rings);
        assert_eq!(view.len(), 2, "layout {layout}: {:?}", view.counters);
        for sg in view.iter() {
            assert!(sg.indices.iter().all(|&i| lay[i as usize].ring % 4 == 0));
        }
    }
    let mut seg = Segmenter::new(&h16, SegmentationConfig::default()).expect("segmenter");
    assert!(
        seg.set_source_sensor(Some(&SensorModel::by_name("vlp16").expect("v")))
            .is_err()
    );
}

#[test]
fn limits_truncate_and_count() {
    let s = vlp16();
    let (pts, lay) = scan(&s, Some(-1.73), &two_boxes());
    let cfg = SegmentationConfig {
        max_segments: 1,
        max_segment_points: 50,
        ..Default::default()
    };
    let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
    let view = seg.segment(&pts, Some(&lay)).expect("segment");
    assert_eq!(view.len(), 1);
    assert_eq!(view.counters.truncated_segments, 1);
    assert_eq!(view.get(0).expect("one").points.len(), 50);
    assert!(view.counters.truncated_segment_points > 0);
    let cfg = SegmentationConfig {
        max_points_per_frame: 100,
        ..Default::default()
    };
    let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
    let view = seg.segment(&pts, None).expect("segment");
    assert_eq!(view.counters.truncated_points, pts.len() - 100);
    // Layout length mismatch is an error.
    assert!(seg.segment(&pts, Some(&lay[..10])).is_err());
    // Extent filter: a minimum extent larger than the boxes leaves nothing.
    let cfg = SegmentationConfig {
        min_extent_m: 10.0,
        ..Default::default()
    };
    let mut seg = Segmenter::new(&s, cfg).expect("segmenter");
    assert!(seg.segment(&pts, Some(&lay)).expect("segment").is_empty());
}

#[test]
fn config_is_checked_and_round_trips() {
    let s = vlp16();
    let bad = SegmentationConfig {
        ground: GroundConfig {
            savgol_window: 4,
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(Segmenter::new(&s, bad).is_err());
    let nan_gate = SegmentationConfig {
        merge_min_mean_height_m: Some(f32::NAN),
        ..Default::default()
    };
    assert!(Segmenter::new(&s, nan_gate).is_err());
    let negative_trim = SegmentationConfig {
        ground: GroundConfig {
            trim_m: -0.1,
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(Segmenter::new(&s, negative_trim).is_err());
    let cfg: SegmentationConfig = serde_json::from_str(r#"{"theta_deg": 8.0}"#).expect("json");
    assert_eq!(cfg.theta_deg, 8.0);
    assert_eq!(cfg.min_points, SegmentationConfig::default().min_points);
    assert!(serde_json::from_str::<SegmentationConfig>(r#"{"theta": 8.0}"#).is_err());
}

/// KITTI `.bin` files are stored ring by ring; in `05/000000–000009` each ring starts at
/// the azimuth of the scan's first point, so storage order gives the true ring there
/// (only for checking). Measures ring recovery from elevation.
#[test]
fn ring_recovery_on_real_kitti_scans() {
    let Some(dir) = crate::dataset::shared_data_dir() else {
        eprintln!("skipped: ../shared/data absent");
        return;
    };
    let Ok(seq) = crate::dataset::Sequence::open(&dir.join("kitti/sequences/05")) else {
        eprintln!("skipped: kitti/sequences/05 absent");
        return;
    };
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    let plain = Segmenter::new(&h64, SegmentationConfig::default()).expect("plain");
    let kitti = Segmenter::new(
        &h64,
        Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default()),
    )
    .expect("kitti");
    let mut k16 = Segmenter::new(
        &h16,
        Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default()),
    )
    .expect("kitti16");
    k16.set_source_sensor(Some(&h64)).expect("source");
    let (mut total, mut ok_plain, mut ok_kitti, mut ok16) = (0usize, 0usize, 0usize, 0usize);
    for frame in 0..10 {
        let Ok(points) = seq.read_scan(frame) else {
            continue;
        };
        let a0 = points[0].y.atan2(points[0].x);
        let (mut run, mut prev) = (0i32, a0);
        for p in &points {
            let az = p.y.atan2(p.x);
            if (az - prev).abs() > std::f32::consts::PI {
                run += 1;
            }
            prev = az;
            let truth = (run - i32::from(az < a0)).clamp(0, 63) as usize;
            total += 1;
            ok_plain += usize::from(plain.ring_of(p) == Some(truth));
            ok_kitti += usize::from(kitti.ring_of(p) == Some(truth));
            // At 16 beams: kept when on a kept ring, on the right row.
            let want16 = truth.is_multiple_of(4).then_some(truth / 4);
            ok16 += usize::from(k16.ring_of(p) == want16);
        }
    }
    assert!(total > 1_000_000, "{total}");
    let (plain, kitti, k16) = (
        ok_plain as f64 / total as f64,
        ok_kitti as f64 / total as f64,
        ok16 as f64 / total as f64,
    );
    eprintln!(
        "ring recovery on 05/0-9: table {plain:.3}, kitti model {kitti:.3}, 16 of 64 {k16:.3}"
    );
    assert!(plain > 0.45 && plain < 0.6, "{plain}");
    assert!(kitti > 0.8, "{kitti}");
    assert!(k16 > 0.9, "{k16}");
}

/// The searches of the projection (ring regions from `z·|z|` against `r²`, columns from
/// the octant intervals of `t`, each from the previous point's) against the direct forms
/// they replace (the ring lookup at `z / r`, `column_of(fast_atan2(y, x))`): the same
/// cell but for points within float rounding of an edge. On the synthetic street in
/// storage order, reversed and shuffled (the searches' fallbacks), and on real KITTI.
#[test]
fn ring_and_column_searches_match_the_direct_forms() {
    fn mismatches(seg: &Segmenter, points: &[Point]) -> (usize, usize, usize) {
        let lut = &seg.lut;
        let origin_z = seg.cfg.ring_origin_z_m;
        let (mut region, mut col_state) = (0usize, (0usize, 0usize));
        let (mut rings, mut cols, mut n) = (0, 0, 0);
        for p in points {
            let z = p.z - origin_z;
            let w = p.x * p.x + p.y * p.y + z * z;
            if w <= 0.0 {
                continue;
            }
            n += 1;
            region = lut.region(z, w, region);
            let direct = lut.region_row[lut.bin_guess(z / w.sqrt())];
            rings += usize::from(lut.region_row[region] != direct);
            let (col, state) = seg.col_edges.column(p.x, p.y, col_state);
            col_state = state;
            let direct = column_of(
                ground::fast_atan2(p.y, p.x),
                1.0 / seg.sensor.azimuth_step_rad(),
                seg.cols,
            );
            cols += usize::from(col != direct);
        }
        (rings, cols, n)
    }
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    for sensor in [vlp16(), h64] {
        let seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");
        let (mut pts, _) = city(&sensor);
        for order in 0..3 {
            if order == 1 {
                pts.reverse();
            } else if order == 2 {
                // A fixed shuffle: every 7919th point in turn.
                let n = pts.len();
                pts = (0..n).map(|i| pts[(i * 7919) % n]).collect();
            }
            let (rings, cols, n) = mismatches(&seg, &pts);
            assert!(n > 20_000, "{n}");
            assert_eq!((rings, cols), (0, 0), "{} order {order}", sensor.name);
        }
    }
    let (mut rings, mut cols, mut total) = (0, 0, 0);
    let complete = on_kitti_scans(|seg, pts, _| {
        let (r, c, n) = mismatches(seg, pts);
        rings += r;
        cols += c;
        total += n;
    });
    if !complete {
        return;
    }
    eprintln!("searches vs direct forms on KITTI: {rings} rings, {cols} columns differ of {total}");
    assert!(total > 4_000_000, "{total}");
    assert!(
        rings * 100_000 < total && cols * 100_000 < total,
        "{rings} {cols} of {total}"
    );
}

/// Calls `f(segmenter, scan, what)` for every scan of KITTI 00 and 05 with the KITTI
/// ring model, at 64 beams and at 16 of them (`hdl64-16` from `hdl64`). Returns false,
/// having said so, where `../shared/data` or a sequence is absent.
fn on_kitti_scans(mut f: impl FnMut(&Segmenter, &[Point], &str)) -> bool {
    let Some(dir) = crate::dataset::shared_data_dir() else {
        eprintln!("skipped the KITTI part: ../shared/data absent");
        return false;
    };
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    let kitti = Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default());
    let s64 = Segmenter::new(&h64, kitti.clone()).expect("segmenter");
    let mut s16 = Segmenter::new(&h16, kitti).expect("segmenter");
    s16.set_source_sensor(Some(&h64)).expect("source");
    for seq in ["00", "05"] {
        let Ok(s) = crate::dataset::Sequence::open(&dir.join("kitti/sequences").join(seq)) else {
            eprintln!("skipped the KITTI part: kitti/sequences/{seq} absent");
            return false;
        };
        for &frame in s.frames() {
            let pts = s.read_scan(frame).expect("scan");
            for seg in [&s64, &s16] {
                f(
                    seg,
                    &pts,
                    &format!("KITTI {seq}/{frame} {}", seg.sensor.name),
                );
            }
        }
    }
    true
}

#[test]
fn division_by_multiplication_is_exact() {
    let mut ns: Vec<u32> = (0..100_000).collect();
    ns.extend([u32::MAX, u32::MAX - 1, 1 << 31, (1 << 31) - 1]);
    for d in [
        1u32,
        2,
        3,
        7,
        1024,
        1800,
        2083,
        2084,
        4000,
        65_535,
        u32::MAX,
    ] {
        let f = DivU32::new(d);
        for &n in ns
            .iter()
            .chain(&[d.wrapping_mul(64).wrapping_sub(1), d.wrapping_mul(64)])
        {
            assert_eq!(f.div(n), n / d, "{n} / {d}");
        }
    }
    // Every multiple and its neighbours for the HDL-64 table.
    let f = DivU32::new(2083);
    for k in 0..2_000_000u32 {
        let n = k * 2083;
        assert_eq!((f.div(n), f.div(n + 2082)), (k, k), "{n}");
    }
}

/// FNV-1a over 32-bit words.
struct Fnv(u64);

impl Fnv {
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x100_0000_01b3);
        }
    }
}

/// Hashes of one frame's output: (point assignments: per point its segment, per segment
/// its cells and point indices, the counters; summaries: the f32 bits of every centroid,
/// box and feature).
fn output_hashes(
    seg: &mut Segmenter,
    points: &[Point],
    layout: Option<&[RingColumn]>,
) -> (u64, u64) {
    let v = seg.segment(points, layout).expect("segment");
    let (mut a, mut s) = (Fnv(0xcbf2_9ce4_8422_2325), Fnv(0xcbf2_9ce4_8422_2325));
    for &p in v.point_segments() {
        a.word(p);
    }
    for i in 0..points.len() {
        a.word(u32::from(v.point_used(i)));
    }
    let c = v.counters;
    for w in [
        c.input_points,
        c.skipped_non_finite,
        c.skipped_zero_range,
        c.skipped_outside_table,
        c.skipped_dropped_ring,
        c.cell_collisions,
        c.ground_cells,
        c.clusters,
        c.truncated_points,
        c.truncated_segments,
        c.truncated_segment_points,
    ] {
        a.word(w as u32);
    }
    for segment in v.iter() {
        let info = segment.info;
        a.word(info.cells);
        a.word(segment.indices.len() as u32);
        for &i in segment.indices {
            a.word(i);
        }
        for (k, p) in segment.points.iter().enumerate() {
            assert_eq!(*p, points[segment.indices[k] as usize]);
        }
        let f = &info.features;
        for x in info
            .centroid
            .iter()
            .chain(&info.min)
            .chain(&info.max)
            .chain(&[
                f.linearity,
                f.planarity,
                f.scattering,
                f.omnivariance,
                f.anisotropy,
                f.eigenentropy,
                f.change_of_curvature,
                f.pointing_up,
            ])
            .chain(&f.eigenvalues)
        {
            s.word(x.to_bits());
        }
    }
    (a.0, s.0)
}

#[test]
fn above_ground_preset_is_a_gated_merge_with_a_foot_trim() {
    let cfg = SegmentationConfig::above_ground();
    assert!(cfg.merge_distance_m > 0.0);
    assert!(cfg.merge_min_height_m.is_some() && cfg.merge_min_mean_height_m.is_some());
    assert!(cfg.ground.trim_m > 0.0);
    assert!(Segmenter::new(&vlp16(), cfg).is_ok());
}

fn porous() -> SegmentationConfig {
    serde_json::from_str(include_str!("../../assets/segmentation/merge-porous.json"))
        .expect("merge-porous.json")
}

/// The street of [`super::synth::street`] (as in the benchmark), plus a few points that
/// share cells with nearer and farther returns.
fn city(sensor: &SensorModel) -> (Vec<Point>, Vec<RingColumn>) {
    let (mut pts, mut lay) = super::synth::street(sensor);
    let n = pts.len();
    for k in (0..n).step_by(97) {
        let p = pts[k];
        let f = if k % 2 == 0 { 1.003 } else { 0.9 };
        pts.push(Point {
            x: p.x * f,
            y: p.y * f,
            z: p.z * f,
            intensity: p.intensity,
        });
        lay.push(lay[k]);
    }
    (pts, lay)
}

/// Folds a frame's [`output_hashes`] into a sequence's two hashes.
fn fold_hashes(h: &mut Fnv, hs: &mut Fnv, (a, b): (u64, u64)) {
    h.word(a as u32);
    h.word((a >> 32) as u32);
    hs.word(b as u32);
    hs.word((b >> 32) as u32);
}

/// The output of the segmenter, bit for bit, on simulated scans and (when present) the
/// real KITTI frames, against the hashes of the reference implementation (commit
/// 5fa43d6, before the speed work of issue #3; the KITTI ones updated where stated):
/// optimisations must not change which point goes to which segment, nor any summary.
#[test]
fn output_is_unchanged_bit_for_bit() {
    let mut got = Vec::new();
    let vlp = vlp16();
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    for (sensor, cfg) in [
        (&vlp, SegmentationConfig::default()),
        (&vlp, porous()),
        (&h64, SegmentationConfig::default()),
        (&vlp, SegmentationConfig::above_ground()),
    ] {
        let (pts, lay) = city(sensor);
        let mut seg = Segmenter::new(sensor, cfg).expect("segmenter");
        got.push(output_hashes(&mut seg, &pts, Some(&lay)));
        got.push(output_hashes(&mut seg, &pts, None));
    }
    let want_sim: [(u64, u64); 8] = [
        (0x4f3f_5b8f_7d2d_7d01, 0x23af_9af7_9e83_1f1c),
        (0x4f3f_5b8f_7d2d_7d01, 0x23af_9af7_9e83_1f1c),
        (0xb990_0501_2eda_0f45, 0x0ade_62c4_dd4e_d7d8),
        (0xb990_0501_2eda_0f45, 0x0ade_62c4_dd4e_d7d8),
        (0xafdc_fa9e_8943_58b8, 0x1a0b_c3e6_379c_d812),
        (0xafdc_fa9e_8943_58b8, 0x1a0b_c3e6_379c_d812),
        (0xf238_c648_991d_6fea, 0x102a_c0fe_3bec_66ac),
        (0xf238_c648_991d_6fea, 0x102a_c0fe_3bec_66ac),
    ];
    assert_eq!(got, want_sim);
    let Some(dir) = crate::dataset::shared_data_dir() else {
        eprintln!("skipped the KITTI part: ../shared/data absent");
        return;
    };
    let mut got = Vec::new();
    for seq in ["00", "05"] {
        let Ok(s) = crate::dataset::Sequence::open(&dir.join("kitti/sequences").join(seq)) else {
            eprintln!("skipped the KITTI part: kitti/sequences/{seq} absent");
            return;
        };
        let kitti = Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default());
        let mut s64 = Segmenter::new(&h64, kitti.clone()).expect("segmenter");
        let mut s16 = Segmenter::new(&h16, kitti).expect("segmenter");
        s16.set_source_sensor(Some(&h64)).expect("source");
        let mut p16 =
            Segmenter::new(&h16, Segmenter::with_kitti_hdl64_rings(porous())).expect("segmenter");
        p16.set_source_sensor(Some(&h64)).expect("source");
        let (mut h, mut hs) = (Fnv(0xcbf2_9ce4_8422_2325), Fnv(0xcbf2_9ce4_8422_2325));
        for &f in s.frames() {
            let pts = s.read_scan(f).expect("scan");
            for seg in [&mut s64, &mut s16, &mut p16] {
                fold_hashes(&mut h, &mut hs, output_hashes(seg, &pts, None));
            }
        }
        got.push((h.0, hs.0));
    }
    // Updated for the projection's ring and column searches (issue #3, HDL-64 speed):
    // they reproduce the ring lookup and `column_of(fast_atan2)` but for points within
    // float rounding of an edge (2 rings and 8 columns of 5.5 M here, see
    // `ring_and_column_searches_match_the_direct_forms`), which moves a few clusters
    // and ground cells. `oneshot eval segmentation`, before → after: 00 hdl64 purity
    // 0.9314 → 0.9314, completeness 0.8154 → 0.8154; 05 hdl64 0.9281 → 0.9278, 0.7233
    // → 0.7233; 00 and 05 at hdl64-16 and the simulated urban-loop query drive
    // unchanged to 4 decimals (0.9755 / 0.5298 → 0.9754 / 0.5299).
    let want_kitti: [(u64, u64); 2] = [
        (0x73b9_4f83_25cd_b67a, 0xe5d9_5e73_2068_a1d7),
        (0xcdd0_c775_ce3b_3577, 0x6b28_e6df_7e89_44f4),
    ];
    assert_eq!(got, want_kitti);
    // The above-ground preset at 16 beams (its own hashes, so that the ones above stay
    // those of the earlier sessions).
    let mut got = Vec::new();
    for seq in ["00", "05"] {
        let s = crate::dataset::Sequence::open(&dir.join("kitti/sequences").join(seq))
            .expect("opened above");
        let cfg = Segmenter::with_kitti_hdl64_rings(SegmentationConfig::above_ground());
        let mut a16 = Segmenter::new(&h16, cfg).expect("segmenter");
        a16.set_source_sensor(Some(&h64)).expect("source");
        let (mut h, mut hs) = (Fnv(0xcbf2_9ce4_8422_2325), Fnv(0xcbf2_9ce4_8422_2325));
        for &f in s.frames() {
            let pts = s.read_scan(f).expect("scan");
            fold_hashes(&mut h, &mut hs, output_hashes(&mut a16, &pts, None));
        }
        got.push((h.0, hs.0));
    }
    let want_above: [(u64, u64); 2] = [
        (0x54d4_c987_7816_9c97, 0x0603_0be0_513a_1555),
        (0x51ee_db54_7e28_486f, 0x10cf_1a95_2cab_41d2),
    ];
    assert_eq!(got, want_above);
}

#[test]
fn last_view_repeats_the_last_frame_and_is_none_after_an_error() {
    let s = vlp16();
    let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    assert!(seg.last_view().is_none(), "no frame yet");
    let (pts, _) = scan(&s, Some(-1.73), &two_boxes());
    let (labels, centroids, counters) = {
        let v = seg.segment(&pts, None).expect("segment");
        let c: Vec<[f32; 3]> = v.iter().map(|sg| sg.info.centroid).collect();
        (v.point_segments().to_vec(), c, v.counters)
    };
    assert_eq!(centroids.len(), 2);
    let last = seg.last_view().expect("last frame");
    assert_eq!(last.point_segments(), &labels[..]);
    assert_eq!(last.counters, counters);
    let again: Vec<[f32; 3]> = last.iter().map(|sg| sg.info.centroid).collect();
    assert_eq!(again, centroids);
    for sg in last.iter() {
        for (p, &i) in sg.points.iter().zip(sg.indices) {
            assert_eq!(*p, pts[i as usize]);
        }
    }
    // A failed frame (a layout of the wrong length) leaves no last view.
    let (_, lay) = scan(&s, Some(-1.73), &two_boxes());
    seg.segment(&pts, Some(&lay[..1]))
        .expect_err("layout length");
    assert!(seg.last_view().is_none(), "the failed frame left no view");
    // Nor does a cloud outside the table at the first frame.
    let os = SensorModel::by_name("os0-32").expect("os0");
    let (outside, _) = scan(&os, Some(-1.73), &[]);
    let mut fresh = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
    fresh
        .segment(&outside, None)
        .map(|_| ())
        .expect_err("does not fit");
    assert!(fresh.last_view().is_none());
    // An empty frame is a frame: an empty view.
    seg.segment(&[], None).expect("empty");
    assert!(seg.last_view().expect("empty frame").is_empty());
}

/// The cells the ring recovery found, given back as a driver's layout, give the same
/// segments (what `benches/segment.rs` times as `kitti_hdl64_layout`).
#[test]
fn the_recovered_cells_as_a_driver_layout_give_the_same_segments() {
    let Some(dir) = crate::dataset::shared_data_dir() else {
        eprintln!("skipping: ../shared/data absent");
        return;
    };
    let seq = crate::dataset::Sequence::open(&dir.join("kitti/sequences/00")).expect("00");
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let cfg = Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default());
    let mut seg = Segmenter::new(&h64, cfg).expect("segmenter");
    for &f in &seq.frames()[..3] {
        let pts = seq.read_scan(f).expect("scan");
        let v = seg.segment(&pts, None).expect("segment");
        let unused = v.counters.skipped_outside_table + v.counters.skipped_dropped_ring;
        let layout: Vec<RingColumn> = (0..pts.len())
            .map(|i| {
                v.point_ring_column(i).unwrap_or(RingColumn {
                    ring: u16::MAX,
                    column: 0,
                })
            })
            .collect();
        let (segments, count) = (v.point_segments().to_vec(), v.len());
        assert!(count > 100, "frame {f}: {count} segments");
        let (_, summaries) = output_hashes(&mut seg, &pts, None);
        let v = seg
            .segment(&pts, Some(&layout))
            .expect("segment with layout");
        assert_eq!(v.len(), count, "frame {f}");
        assert_eq!(v.point_segments(), &segments[..], "frame {f}");
        // Skipped points come back as outside the table (ring u16::MAX).
        let c = v.counters;
        assert_eq!(c.skipped_outside_table, unused, "frame {f}");
        assert_eq!(output_hashes(&mut seg, &pts, Some(&layout)).1, summaries);
    }
}

/// Fragment merging without a size limit scans by runs of one cluster's cells; it must
/// find the sets that testing every cell's window finds. A size limit larger than any
/// cluster (`1 << 30`) takes the cell-by-cell scan with the same sets: every cluster is
/// a fragment, so every pair is tested in the first pass and none in the second.
#[test]
fn merging_by_runs_finds_the_sets_of_the_cell_by_cell_scan() {
    let vlp = vlp16();
    let configs = [
        porous(),
        SegmentationConfig::above_ground(),
        SegmentationConfig {
            merge_footprint_m: 0.3,
            merge_max_cells: 0,
            merge_cols: 4,
            merge_rows: 2,
            ..Default::default()
        },
        // A wide window: runs of many rows and columns, and windows that wrap.
        SegmentationConfig {
            merge_distance_m: 0.6,
            merge_spacings: 2.0,
            merge_max_cells: 0,
            merge_cols: 9,
            merge_rows: 3,
            ..Default::default()
        },
    ];
    let b = Aabb {
        min: [10.0, -2.0, -1.0],
        max: [12.0, 2.0, 2.0],
    };
    // Behind the sensor too, across the azimuth wrap (columns 0 and `cols - 1`).
    let behind = Aabb {
        min: [-12.0, -1.5, -1.0],
        max: [-10.0, 1.5, 1.5],
    };
    let mut scenes = vec![city(&vlp), porous_boxes(&vlp, &[b, behind], 3, 1.0)];
    scenes.push((scenes[1].0.clone(), Vec::new()));
    scenes.push((scenes[0].0.clone(), Vec::new()));
    // Whether merging by runs and cell by cell agree; then whether merging changed the
    // output at all.
    fn compare(
        sensor: &SensorModel,
        cfg: &SegmentationConfig,
        pts: &[Point],
        lay: &[RingColumn],
    ) -> bool {
        let lay = (!lay.is_empty()).then_some(lay);
        let hashes = |cfg: SegmentationConfig| {
            output_hashes(&mut Segmenter::new(sensor, cfg).expect("s"), pts, lay)
        };
        let runs = hashes(cfg.clone());
        let by_cell = hashes(SegmentationConfig {
            merge_max_cells: 1 << 30,
            ..cfg.clone()
        });
        assert_eq!(runs, by_cell, "{cfg:?}");
        let unmerged = hashes(SegmentationConfig {
            merge_distance_m: 0.0,
            merge_footprint_m: 0.0,
            ..cfg.clone()
        });
        unmerged != runs
    }
    // Per configuration, the outputs compared and those merging changed.
    let mut counts = [[0usize; 2]; 4];
    for (k, cfg) in configs.iter().enumerate() {
        for (pts, lay) in &scenes {
            counts[k][0] += 1;
            counts[k][1] += usize::from(compare(&vlp, cfg, pts, lay));
        }
    }
    if let Some(dir) = crate::dataset::shared_data_dir()
        && let Ok(s) = crate::dataset::Sequence::open(&dir.join("kitti/sequences/00"))
    {
        let h64 = SensorModel::by_name("hdl64").expect("hdl64");
        for &f in s.frames().iter().take(3) {
            let pts = s.read_scan(f).expect("scan");
            for (k, cfg) in configs.iter().enumerate() {
                let cfg = Segmenter::with_kitti_hdl64_rings(cfg.clone());
                counts[k][0] += 1;
                counts[k][1] += usize::from(compare(&h64, &cfg, &pts, &[]));
            }
        }
    } else {
        eprintln!("skipped the KITTI part: ../shared/data absent");
    }
    // Each configuration's merging changed outputs (the comparison is not of two
    // unmerged outputs).
    eprintln!("outputs compared and changed by merging, per configuration: {counts:?}");
    assert!(counts.iter().all(|&[n, m]| n >= 4 && m >= 2), "{counts:?}");
}

/// [`MergeCtx::by_runs`] against every cell's half window ([`MergeCtx::cell`], as the
/// merge without a size limit scanned before) on random label images: runs of random
/// labels, ground and empty cells (runs across the azimuth wrap included), returns at
/// random in a 3 m cube (so that a few pairs pass the 1 m test), windows of 0..2 rows
/// and 1..5 columns, with and without a height gate. The same sets.
#[test]
fn merging_by_runs_matches_every_cells_window_on_random_images() {
    let mut state = 0x2545_f491_u32;
    let mut rnd = |n: u32| {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state % n
    };
    let (mut nontrivial, mut wrapping) = (0, 0);
    for case in 0..400 {
        let rows = 2 + rnd(6) as usize;
        let cols = 12 + rnd(30) as usize;
        let (mr, mc) = (rnd(3) as usize, 1 + rnd(5) as usize);
        let k = 12u32;
        let mut labels = Vec::with_capacity(rows * cols);
        while labels.len() < rows * cols {
            let l = match rnd(8) {
                0 => LABEL_EMPTY,
                1 => LABEL_GROUND,
                _ => 1 + rnd(k),
            };
            for _ in 0..1 + rnd(6) {
                labels.push(l);
            }
        }
        labels.truncate(rows * cols);
        let xyzr: Vec<[f32; 4]> = (0..rows * cols)
            .map(|_| {
                let p = [0, 0, 0].map(|_| rnd(3000) as f32 / 1000.0 + 0.5);
                [
                    p[0],
                    p[1],
                    p[2],
                    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt(),
                ]
            })
            .collect();
        let mut own = vec![0u32; k as usize + 1];
        for &l in &labels {
            if l < LABEL_EMPTY {
                own[l as usize] += 1;
            }
        }
        let heights: Vec<[f32; 2]> = (0..=k).map(|_| [rnd(10) as f32 / 10.0, 0.0]).collect();
        let (row_sin, col_sin) = (vec![0.0; rows * (mr + 1)], vec![0.0; mc + 1]);
        let xy = vec![[0.0f32; 4]; k as usize + 1];
        let m = MergeCtx {
            cols,
            rows,
            mr,
            mc,
            fixed2: 1.0,
            sp2: 0.0,
            max_cells: u32::MAX,
            fragments_only: false,
            div_cols: DivU32::new(cols as u32),
            labels: &labels,
            xyzr: &xyzr,
            row_sin: &row_sin,
            col_sin: &col_sin,
            own: &own,
            footprint_m: 0.0,
            xy: &xy,
            height: (case % 3 == 0).then(|| HeightGate {
                cluster: &heights,
                min_m: 0.3,
                min_mean_m: f32::INFINITY,
            }),
            allowed: None,
        };
        let fresh = || ((0..=k).collect::<Vec<u32>>(), own.clone());
        let (mut p_cells, mut s_cells) = fresh();
        for cell in 0..rows * cols {
            m.cell(cell, true, &mut p_cells, &mut s_cells);
        }
        let labelled: Vec<[u32; 2]> = (0..rows * cols)
            .filter(|&c| labels[c] < LABEL_EMPTY)
            .map(|c| [c as u32, 0])
            .collect();
        let mut runs = vec![[0u32; 2]; rows * cols];
        let mut row_runs = vec![0u32; rows + 1];
        let n = cluster_runs(
            &labelled,
            &labels,
            m.div_cols,
            cols,
            &mut runs,
            &mut row_runs,
        );
        let (mut p_runs, mut s_runs) = fresh();
        let mut cursor = vec![0u32; mr + 1];
        m.by_runs(&runs[..n], &row_runs, &mut cursor, &mut p_runs, &mut s_runs);
        let roots = |p: &mut Vec<u32>| (0..=k).map(|l| find(p, l)).collect::<Vec<u32>>();
        let want = roots(&mut p_cells);
        assert_eq!(roots(&mut p_runs), want, "case {case}");
        for l in 0..=k as usize {
            if want[l] as usize == l {
                assert_eq!(s_runs[l], s_cells[l], "case {case}, size of {l}");
            }
        }
        nontrivial += usize::from(want.iter().enumerate().any(|(l, &r)| r as usize != l));
        // A set joined across the wrap: some merged label in the first and last `mc`
        // columns of a row.
        wrapping += usize::from((0..rows).any(|r| {
            (0..mc).any(|c| {
                let (a, b) = (labels[r * cols + c], labels[r * cols + cols - 1 - c]);
                a < LABEL_EMPTY && b < LABEL_EMPTY && a != b && want[a as usize] == want[b as usize]
            })
        }));
    }
    eprintln!("random label images: {nontrivial} of 400 merged, {wrapping} across the wrap");
    assert!(
        nontrivial > 300 && wrapping > 50,
        "{nontrivial}, {wrapping}"
    );
}

/// The cells the projection's lanes settle (`cells_with_lanes`) are those the scalar
/// searches give, bit for bit with their ranges: on simulated clouds in four orders (ring
/// by ring, reversed, shuffled, and column by column as a spinning sensor fires), on
/// points built on and beside every column's and ring region's edges, on invalid
/// points, and (when present) on the real KITTI scans. The lanes settle most points of
/// every order but the shuffle.
#[test]
fn lanes_give_the_cells_of_the_searches() {
    if !lanes::has_lanes() {
        eprintln!("skipped: this CPU has no lanes (the searches place every point)");
        return;
    }
    /// The searches' cell and range of a point, `Some((LANES_DROPPED, 0))` where its
    /// ring is one our table drops, `None` where they place it nowhere else.
    fn searched(
        seg: &Segmenter,
        p: &Point,
        state: &mut (usize, (usize, usize)),
    ) -> Option<(u32, u32)> {
        let r = p.range_m();
        if !(r > 1e-3 && r < f32::INFINITY) {
            return None;
        }
        let row = seg
            .lut
            .row_searched(p, seg.cfg.ring_origin_z_m, &mut state.0);
        if row == LUT_DROPPED {
            return Some((LANES_DROPPED, 0));
        }
        if row == LUT_OUTSIDE || row as usize >= seg.rows {
            return None;
        }
        let (col, s) = seg.col_edges.column(p.x, p.y, state.1);
        state.1 = s;
        (col < seg.cols).then_some(((row as usize * seg.cols + col) as u32, r.to_bits()))
    }
    /// Checks every settled point; returns how many the lanes settled and how many the
    /// searches place.
    fn check(seg: &Segmenter, pts: &[Point], what: &str) -> (usize, usize) {
        let ctx = LaneProjection {
            lut: &seg.lut,
            columns: &seg.col_edges,
            origin_z: seg.cfg.ring_origin_z_m,
            rows: seg.rows,
        };
        // Not `EMPTY`: the lanes write every point's entry.
        let (mut cells, mut ranges) = (vec![0xDEAD_BEEF; pts.len()], vec![0.0f32; pts.len()]);
        let mut region = 0;
        for start in (0..pts.len()).step_by(PROJECTION_BLOCK) {
            let end = (start + PROJECTION_BLOCK).min(pts.len());
            // SAFETY: the CPU has the lanes (checked above).
            unsafe {
                cells_with_lanes(
                    &ctx,
                    &pts[start..end],
                    &mut region,
                    &mut cells[start..end],
                    &mut ranges[start..end],
                )
            };
        }
        let mut state = (0, (0, 0));
        let (mut settled, mut placed) = (0, 0);
        for (i, p) in pts.iter().enumerate() {
            let want = searched(seg, p, &mut state);
            placed += usize::from(want.is_some());
            if cells[i] != EMPTY {
                settled += 1;
                let range = if cells[i] == LANES_DROPPED {
                    0
                } else {
                    ranges[i].to_bits()
                };
                assert_eq!(Some((cells[i], range)), want, "{what}: point {i} {p:?}");
            }
        }
        (settled, placed)
    }
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    // The third keeps 16 of an HDL-64's rings (the others' points are dropped).
    for (sensor, ours) in [
        (vlp16(), None),
        (h64.clone(), None),
        (h64.clone(), Some(&h16)),
    ] {
        let mut seg = Segmenter::new(ours.unwrap_or(&sensor), SegmentationConfig::default())
            .expect("segmenter");
        if ours.is_some() {
            seg.set_source_sensor(Some(&sensor)).expect("source");
        }
        let seg = seg;
        let (pts, lay) = city(&sensor);
        let n = pts.len();
        let mut by_column: Vec<usize> = (0..n).collect();
        by_column.sort_by_key(|&i| (lay[i].column, lay[i].ring));
        let orders: [(&str, Vec<Point>); 4] = [
            ("ring by ring", pts.clone()),
            ("reversed", pts.iter().rev().copied().collect()),
            // A fixed shuffle: every 7919th point in turn.
            ("shuffled", (0..n).map(|i| pts[(i * 7919) % n]).collect()),
            (
                "column by column",
                by_column.iter().map(|&i| pts[i]).collect(),
            ),
        ];
        for (order, pts) in &orders {
            let what = format!("{} {order}", seg.sensor.name);
            let (settled, placed) = check(&seg, pts, &what);
            eprintln!("{what}: lanes settled {settled} of {placed}");
            assert!(placed > 20_000, "{what}: {placed}");
            assert!(
                settled * 1000 > placed * 999,
                "{what}: {settled} of {placed}"
            );
        }
        // On and beside every column's edges (a = t·b and its neighbouring floats), in
        // each octant, on a ring's centre; on and beside every ring region's edges; and
        // points the projection skips.
        let mut edge_pts = Vec::new();
        let elev_of = |r: usize| sensor.elevations_deg[r].to_radians();
        for (o, intervals) in seg.col_edges.octants.iter().enumerate() {
            let swap = o & 1 != 0;
            for (k, &([t, _], _)) in intervals.iter().enumerate().skip(1) {
                let b = [3.7f32, 41.3][k % 2];
                let a0 = t * b;
                for a in [a0.next_down(), a0, a0.next_up()] {
                    let (ax, ay) = if swap { (a, b) } else { (b, a) };
                    let z = ax.hypot(ay) * elev_of(k % sensor.rings()).tan();
                    let x = if o & 4 != 0 { -ax } else { ax };
                    let y = if o & 2 != 0 { -ay } else { ay };
                    edge_pts.push(Point {
                        x,
                        y,
                        z,
                        intensity: 0.0,
                    });
                }
            }
        }
        let column_edges = edge_pts.len();
        for (j, &[e2, _]) in seg.lut.edges.iter().enumerate().skip(1) {
            let s = e2.signum() * e2.abs().sqrt();
            for (m, range_m) in [2.3f32, 17.0, 58.0].into_iter().enumerate() {
                let az = (j * 3 + m) as f32 * 0.37;
                let h = range_m * (1.0 - s * s).max(0.0).sqrt();
                let z0 = range_m * s + seg.cfg.ring_origin_z_m;
                for z in [z0.next_down(), z0, z0.next_up()] {
                    edge_pts.push(Point {
                        x: h * az.cos(),
                        y: h * az.sin(),
                        z,
                        intensity: 0.0,
                    });
                }
            }
        }
        for (x, y, z) in [
            (f32::NAN, 1.0, 0.0),
            (1.0, f32::INFINITY, 0.0),
            (0.0, 0.0, 0.0),
            (1e-4, 0.0, 0.0),
            (0.0, 0.0, 5.0),
            (-0.0, 5.0, -0.5),
            (5.0, -0.0, -0.5),
            (-5.0, -0.0, -0.5),
            (-5.0, -1e-30, -0.5),
            (1e30, 0.0, 0.0),
            (1e19, 1e18, 0.0),
            (3.0, 3.0, -0.4),
            (-3.0, 3.0, -0.4),
        ] {
            edge_pts.push(Point {
                x,
                y,
                z,
                intensity: 0.0,
            });
        }
        let what = format!("{} edges", seg.sensor.name);
        let (settled, placed) = check(&seg, &edge_pts, &what);
        eprintln!(
            "{what}: lanes settled {settled} of {placed} ({column_edges} on column edges, {} \
             on ring edges and invalid)",
            edge_pts.len() - column_edges
        );
        assert!(placed > column_edges / 2, "{what}: {placed}");
    }
    let (mut settled, mut placed) = (0, 0);
    let complete = on_kitti_scans(|seg, pts, what| {
        let (a, b) = check(seg, pts, what);
        settled += a;
        placed += b;
    });
    if !complete {
        return;
    }
    eprintln!("KITTI: lanes settled {settled} of {placed}");
    assert!(placed > 2_000_000, "{placed}");
    assert!(settled * 1000 > placed * 995, "{settled} of {placed}");
}
