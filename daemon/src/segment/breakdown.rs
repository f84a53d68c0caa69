//! Where objects lose completeness (issue #3): per labelled object, what became of its
//! points (its largest segment, other segments, ground, or no segment and why), how many
//! clusters of the β test its cells fell into, how large those fragments are, and
//! between neighbouring cells of one object in different clusters, which test split
//! them. Run on a labelled sequence with
//! `SEG_BREAKDOWN_SEQ=DIR [SEG_BREAKDOWN_STEP=10] [SEG_BREAKDOWN_CONFIG=FILE.json]
//! cargo test -p oneshot --lib segment::breakdown -- --ignored --nocapture` (DIR
//! absolute: tests run in `daemon/`). `completeness_breakdown` also gives each class's
//! completeness by object size; `building_pieces` lists, per building of each scan, the
//! kept segments holding it with their image spans and plane fits (what splits facades);
//! `component_completeness` measures completeness on instance-free components of a class
//! (the same on KITTI's stuff classes as on the simulator's) and how whole each instance is
//! within a link distance (a ceiling for any segmenter that joins only points that close);
//! `true_rings_against_recovered` segments KITTI at 64 beams with the true rings;
//! `oracle_merge` scores the configured fragment merging against the same merging judged
//! by the labels, and `merge_pairs_dump` / `merge_pairs_apply` do so for a judge learned
//! outside (`scripts/merge_judge_probe.py`).

// Several per-point and per-cell arrays are read side by side by index.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::eval::segmentation::is_object;
use std::collections::{BTreeMap, HashMap};

/// What became of an object's point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(crate) enum Fate {
    /// In the segment holding most of the object's points.
    Largest,
    /// In another segment.
    OtherSegment,
    /// On a ground cell.
    Ground,
    /// Lost its cell to a nearer return and was farther than `cell_join_m` from it.
    CellCollision,
    /// In a cluster dropped for having fewer than `min_points` cells.
    SmallCluster,
    /// In a cluster dropped by the extent limits (or `max_points`).
    ExtentOrMaxPoints,
}

/// Why two neighbouring cells of one object lie in different clusters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(crate) enum Split {
    /// β ≤ θ.
    Beta,
    /// β passes, the distance cap does not.
    DistanceCap,
}

/// Totals over objects of a class.
#[derive(Debug, Clone, Default)]
pub(crate) struct ClassLoss {
    pub objects: usize,
    pub points: usize,
    pub fate: BTreeMap<Fate, usize>,
    /// Clusters (of the β test, before merging) holding the object's cells, summed.
    pub clusters: usize,
    /// Cells of the non-largest clusters of objects, by cluster size bin.
    pub fragment_cells_by_size: BTreeMap<&'static str, usize>,
    /// Neighbouring cell pairs of one object in different clusters, by reason.
    pub splits: BTreeMap<Split, usize>,
    /// Fragments (non-largest clusters) with no neighbouring cell pair to another of
    /// the object's clusters: apart in the image (empty or foreign cells between).
    pub isolated_fragments: usize,
    pub fragments: usize,
    /// Fragments (non-largest clusters) whose cells lie over the horizontal footprint
    /// (axis-aligned box, grown by 0.5 m) of the object's largest cluster.
    pub fragments_over_footprint: usize,
    /// By the object's size (points in the image): objects and the sum of their
    /// completeness (share in the largest segment).
    pub completeness_by_size: BTreeMap<&'static str, (usize, f64)>,
}

/// The label of the first bin whose upper bound (inclusive) holds `v`, else the last's.
fn bin(v: usize, bins: &[(usize, &'static str)]) -> &'static str {
    bins.iter()
        .find(|(hi, _)| v <= *hi)
        .or(bins.last())
        .map_or("", |(_, label)| label)
}

fn object_size_bin(points: usize) -> &'static str {
    bin(
        points,
        &[
            (59, "a:30-59"),
            (119, "b:60-119"),
            (239, "c:120-239"),
            (479, "d:240-479"),
            (usize::MAX, "e:480+"),
        ],
    )
}

fn size_bin(cells: usize) -> &'static str {
    bin(
        cells,
        &[
            (1, "a:1"),
            (4, "b:2-4"),
            (14, "c:5-14"),
            (29, "d:15-29"),
            (usize::MAX, "e:30+"),
        ],
    )
}

/// Owner point of each cell: the first point whose range is the cell's.
fn cell_owners(seg: &Segmenter, n: usize) -> Vec<u32> {
    let mut owner = vec![u32::MAX; seg.rows * seg.cols];
    for i in 0..n {
        let c = seg.point_cell[i];
        if c != EMPTY
            && owner[c as usize] == u32::MAX
            && seg.point_range[i] == seg.cell_xyzr[c as usize][3]
        {
            owner[c as usize] = i as u32;
        }
    }
    owner
}

/// Per cluster of the β test of the last frame (index = label − 1), its lowest and mean
/// height over the ground, as the height gate of fragment merging computes them
/// (`merge_min_height_m`, [`ground_under_cells`]).
fn cluster_heights_of(seg: &Segmenter) -> Vec<[f32; 2]> {
    let mut column = vec![0.0; seg.cols];
    let mut ground = vec![0.0; seg.rows * seg.cols];
    let mean = ground_under_cells(
        seg.rows,
        &seg.cell_label,
        &seg.cell_xyzr,
        &mut column,
        &mut ground,
    );
    // The queue holds each cluster's cells in row-major order, as the segmenter sums them.
    let cells: Vec<[u32; 2]> = seg.queue[..seg.queue_end].iter().map(|&c| [c, 0]).collect();
    let n = seg.cluster_start.len();
    let counts: Vec<u32> = std::iter::once(0)
        .chain((0..n).map(|k| cluster_span(&seg.cluster_start, k, seg.queue_end).len() as u32))
        .collect();
    let mut out = vec![[0.0; 2]; n + 1];
    heights_over_ground(
        &cells,
        &seg.cell_label,
        &seg.cell_xyzr,
        &ground,
        mean,
        &counts,
        &mut out,
    );
    out.split_off(1)
}

/// A cell's right (wrapping) and lower neighbours as the labelling finds them (across at
/// most the gaps it bridges), with the sine and cosine of the angle between the beams:
/// each pair of cells once.
fn right_and_down(seg: &Segmenter, cell: usize) -> Vec<(usize, f32, f32)> {
    let (rows, cols) = (seg.rows, seg.cols);
    let gr = seg.cfg.max_gap_rows + 1;
    let gc = (seg.cfg.max_gap_cells + 1).min(cols.saturating_sub(1));
    let (row, col) = (cell / cols, cell % cols);
    let mut nbs = Vec::new();
    for k in 1..gc + 1 {
        let nb = row * cols + (col + k) % cols;
        if seg.cell_label[nb] == LABEL_EMPTY {
            continue;
        }
        nbs.push((nb, seg.col_sin[k - 1], seg.col_cos[k - 1]));
        break;
    }
    for k in 1..gr.min(rows - 1 - row) + 1 {
        let nb = cell + k * cols;
        if seg.cell_label[nb] == LABEL_EMPTY {
            continue;
        }
        let g = row * gr + k - 1;
        nbs.push((nb, seg.row_sin[g], seg.row_cos[g]));
        break;
    }
    nbs
}

/// The labelling's β test between cells `a` and `b`, and the depth step between their
/// returns in return spacings (|d₁ − d₂| / (d₂ sin α)).
fn beta(seg: &Segmenter, a: usize, b: usize, sin_a: f32, cos_a: f32) -> (bool, f32) {
    let (a, b) = (seg.cell_xyzr[a], seg.cell_xyzr[b]);
    let (d1, d2) = if a[3] > b[3] {
        (a[3], b[3])
    } else {
        (b[3], a[3])
    };
    // The arithmetic of `Join::joins` (kept apart: sharing a helper with the labelling's
    // hot loop measured 0.05-0.14 ms slower on an HDL-64 scan).
    let lhs = d2 * sin_a;
    let rhs = d1 - d2 * cos_a;
    let ok = lhs > seg.tan_theta * rhs || (rhs <= 0.0 && lhs > 0.0);
    (ok, (d1 - d2) / lhs.max(1e-6))
}

/// Adds one segmented scan (`seg` just ran on `points`) to `out`, per class.
pub(crate) fn add_scan(
    seg: &mut Segmenter,
    points: &[Point],
    labels: &[u32],
    out: &mut BTreeMap<u16, ClassLoss>,
) {
    let n = points.len().min(labels.len());
    let (rows, cols) = (seg.rows, seg.cols);
    let owner = cell_owners(seg, n);
    // Canonical object label (instance, majority class) as the evaluation has it.
    let mut counts: HashMap<(u32, u32), usize> = HashMap::new();
    for i in 0..n {
        if seg.point_cell[i] != EMPTY && is_object(labels[i]) {
            *counts
                .entry((labels[i] >> 16, labels[i] & 0xFFFF))
                .or_default() += 1;
        }
    }
    let mut majority: HashMap<u32, (u32, usize)> = HashMap::new();
    for (&(inst, class), &c) in &counts {
        let e = majority.entry(inst).or_insert((class, c));
        if c > e.1 || (c == e.1 && class < e.0) {
            *e = (class, c);
        }
    }
    let object_of = |i: usize| -> Option<u32> {
        let l = labels[i];
        is_object(l).then_some(l >> 16)
    };
    // Cluster (before merging) of each cell; its root's size.
    let cell_cluster = |cell: usize| -> Option<u32> {
        let l = seg.cell_label[cell];
        (l != LABEL_EMPTY && l != LABEL_GROUND && l != LABEL_NONE).then_some(l)
    };
    let mut root_cells: HashMap<u32, usize> = HashMap::new();
    let mut cluster_cells: HashMap<u32, usize> = HashMap::new();
    for cell in 0..rows * cols {
        if let Some(l) = cell_cluster(cell) {
            *cluster_cells.entry(l).or_default() += 1;
            let r = find(&mut seg.parent, l);
            *root_cells.entry(r).or_default() += 1;
        }
    }
    // Per object: points, fates, clusters.
    #[derive(Default)]
    struct Obj {
        points: usize,
        in_segment: HashMap<u32, usize>,
        fates: Vec<(usize, Option<Fate>)>,
        cluster_cells: HashMap<u32, usize>,
    }
    let mut objects: HashMap<u32, Obj> = HashMap::new();
    let seg_of = &seg.point_segment;
    for i in 0..n {
        let cell = seg.point_cell[i];
        if cell == EMPTY {
            continue;
        }
        let Some(obj) = object_of(i) else {
            continue;
        };
        let o = objects.entry(obj).or_default();
        o.points += 1;
        let s = seg_of[i];
        let fate = if s == POINT_GROUND {
            Some(Fate::Ground)
        } else if s != POINT_NONE {
            *o.in_segment.entry(s).or_default() += 1;
            None
        } else {
            let cell = cell as usize;
            match cell_cluster(cell) {
                None => Some(Fate::SmallCluster),
                Some(l) => {
                    let r = find(&mut seg.parent, l);
                    let kept = seg.cluster_keep[l as usize + 1] != u32::MAX;
                    if kept {
                        Some(Fate::CellCollision)
                    } else if root_cells[&r] < seg.cfg.min_points {
                        Some(Fate::SmallCluster)
                    } else {
                        Some(Fate::ExtentOrMaxPoints)
                    }
                }
            }
        };
        o.fates.push((i, fate));
        if owner[cell as usize] == i as u32
            && let Some(l) = cell_cluster(cell as usize)
        {
            *o.cluster_cells.entry(l).or_default() += 1;
        }
    }
    // Neighbour pairs (4-neighbourhood with the gap rules, wrapping in azimuth) between
    // cells of one object in different clusters.
    let mut splits: HashMap<u32, BTreeMap<Split, usize>> = HashMap::new();
    let mut linked: HashMap<u32, Vec<(u32, u32)>> = HashMap::new();
    for cell in 0..rows * cols {
        let Some(la) = cell_cluster(cell) else {
            continue;
        };
        let oa = owner[cell];
        if oa == u32::MAX {
            continue;
        }
        let Some(obj) = object_of(oa as usize) else {
            continue;
        };
        for (nb, sin_a, cos_a) in right_and_down(seg, cell) {
            let Some(lb) = cell_cluster(nb) else {
                continue;
            };
            let ob = owner[nb];
            if ob == u32::MAX || object_of(ob as usize) != Some(obj) {
                continue;
            }
            if la == lb {
                continue;
            }
            linked.entry(obj).or_default().push((la, lb));
            // Neighbours in different clusters: the β test or, when it passes, the
            // distance cap kept them apart.
            let reason = if beta(seg, cell, nb, sin_a, cos_a).0 {
                Split::DistanceCap
            } else {
                Split::Beta
            };
            *splits.entry(obj).or_default().entry(reason).or_default() += 1;
        }
    }
    for (obj, o) in objects {
        if o.points < 30 {
            continue;
        }
        let class = majority.get(&obj).map_or(0, |m| m.0) as u16;
        let e = out.entry(class).or_default();
        e.objects += 1;
        e.points += o.points;
        let best = o
            .in_segment
            .iter()
            .max_by_key(|(s, c)| (**c, u32::MAX - **s));
        let best_seg = best.map(|(s, _)| *s);
        let size = e
            .completeness_by_size
            .entry(object_size_bin(o.points))
            .or_default();
        size.0 += 1;
        size.1 += best.map_or(0, |(_, c)| *c) as f64 / o.points as f64;
        for &(i, fate) in &o.fates {
            let f = fate.unwrap_or(if Some(seg_of[i]) == best_seg {
                Fate::Largest
            } else {
                Fate::OtherSegment
            });
            *e.fate.entry(f).or_default() += 1;
        }
        e.clusters += o.cluster_cells.len();
        let main = o
            .cluster_cells
            .iter()
            .max_by_key(|(l, c)| (**c, u32::MAX - **l))
            .map(|(l, _)| *l);
        // Footprint of the main cluster (its cells, grown by 0.5 m).
        let mut foot = [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut frag_boxes: HashMap<u32, [f32; 4]> = HashMap::new();
        for cell in 0..rows * cols {
            let Some(l) = cell_cluster(cell) else {
                continue;
            };
            if !o.cluster_cells.contains_key(&l) || owner[cell] == u32::MAX {
                continue;
            }
            if object_of(owner[cell] as usize) != Some(obj) {
                continue;
            }
            let p = seg.cell_xyzr[cell];
            let b = if Some(l) == main {
                &mut foot
            } else {
                frag_boxes.entry(l).or_insert([
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                ])
            };
            b[0] = b[0].min(p[0]);
            b[1] = b[1].min(p[1]);
            b[2] = b[2].max(p[0]);
            b[3] = b[3].max(p[1]);
        }
        let links = linked.get(&obj).cloned().unwrap_or_default();
        for (&l, &c) in &o.cluster_cells {
            if Some(l) == main {
                continue;
            }
            e.fragments += 1;
            *e.fragment_cells_by_size
                .entry(size_bin(cluster_cells[&l]))
                .or_default() += c;
            if !links.iter().any(|&(a, b)| a == l || b == l) {
                e.isolated_fragments += 1;
            }
            if let Some(b) = frag_boxes.get(&l) {
                let g = 0.5;
                if b[0] <= foot[2] + g
                    && b[2] >= foot[0] - g
                    && b[1] <= foot[3] + g
                    && b[3] >= foot[1] - g
                {
                    e.fragments_over_footprint += 1;
                }
            }
        }
        if let Some(s) = splits.get(&obj) {
            for (k, v) in s {
                *e.splits.entry(*k).or_default() += v;
            }
        }
    }
}

/// "bin objects mean-completeness" per size bin.
fn by_size(sizes: &BTreeMap<&'static str, (usize, f64)>) -> String {
    let parts: Vec<String> = sizes
        .iter()
        .map(|(b, (k, sum))| format!("{b} {k} {:.3}", sum / (*k).max(1) as f64))
        .collect();
    parts.join(", ")
}

fn print(out: &BTreeMap<u16, ClassLoss>) {
    println!(
        "class objects points | largest other ground collision small extent | clusters/obj fragments isolated over_footprint | frag cells 1/2-4/5-14/15-29/30+ | splits beta cap"
    );
    let mut all = ClassLoss::default();
    for (class, e) in out {
        let p = e.points.max(1) as f64;
        let f = |k: Fate| *e.fate.get(&k).unwrap_or(&0) as f64 / p;
        let fc: Vec<String> = ["a:1", "b:2-4", "c:5-14", "d:15-29", "e:30+"]
            .iter()
            .map(|b| format!("{}", e.fragment_cells_by_size.get(b).unwrap_or(&0)))
            .collect();
        println!(
            "{class:>3} {:>6} {:>8} | {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} | {:.1} {} {} {} | {} | {} {}",
            e.objects,
            e.points,
            f(Fate::Largest),
            f(Fate::OtherSegment),
            f(Fate::Ground),
            f(Fate::CellCollision),
            f(Fate::SmallCluster),
            f(Fate::ExtentOrMaxPoints),
            e.clusters as f64 / e.objects.max(1) as f64,
            e.fragments,
            e.isolated_fragments,
            e.fragments_over_footprint,
            fc.join("/"),
            e.splits.get(&Split::Beta).unwrap_or(&0),
            e.splits.get(&Split::DistanceCap).unwrap_or(&0),
        );
        println!(
            "    completeness by object points: {}",
            by_size(&e.completeness_by_size)
        );
        all.objects += e.objects;
        all.points += e.points;
        for (b, (k, sum)) in &e.completeness_by_size {
            let a = all.completeness_by_size.entry(b).or_default();
            a.0 += k;
            a.1 += sum;
        }
        for (k, v) in &e.fate {
            *all.fate.entry(*k).or_default() += v;
        }
    }
    let p = all.points.max(1) as f64;
    let total: usize = all.fate.values().sum();
    assert_eq!(total, all.points);
    println!(
        "all {} objects, {} points: {:?}",
        all.objects,
        all.points,
        all.fate
            .iter()
            .map(|(k, v)| format!("{k:?} {:.3}", *v as f64 / p))
            .collect::<Vec<_>>()
    );
    println!(
        "all, completeness by object points: {}",
        by_size(&all.completeness_by_size)
    );
}

/// The diagnostics' set-up from the environment: `SEG_BREAKDOWN_SEQ` (a labelled
/// sequence; `None` without it), `SEG_BREAKDOWN_STEP` (every n-th scan, 10),
/// `SEG_BREAKDOWN_FRAMES` (at most this many), `SEG_BREAKDOWN_SENSOR` (`vlp16`),
/// `SEG_BREAKDOWN_CONFIG` (a segmentation config file).
fn diagnostic_setup() -> Option<(Segmenter, crate::dataset::Sequence, usize, usize)> {
    let Ok(dir) = std::env::var("SEG_BREAKDOWN_SEQ") else {
        eprintln!("SEG_BREAKDOWN_SEQ not set");
        return None;
    };
    let var = |k: &str, default: usize| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (step, max_frames) = (
        var("SEG_BREAKDOWN_STEP", 10),
        var("SEG_BREAKDOWN_FRAMES", usize::MAX),
    );
    let sensor_name = std::env::var("SEG_BREAKDOWN_SENSOR").unwrap_or_else(|_| "vlp16".into());
    let mut cfg: SegmentationConfig = match std::env::var("SEG_BREAKDOWN_CONFIG") {
        Ok(f) => serde_json::from_str(&std::fs::read_to_string(f).expect("config")).expect("json"),
        Err(_) => SegmentationConfig::default(),
    };
    let sensor = SensorModel::by_name(&sensor_name).expect("sensor");
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    if sensor_name.starts_with("hdl64") {
        cfg = Segmenter::with_kitti_hdl64_rings(cfg);
    }
    let mut seg = Segmenter::new(&sensor, cfg).expect("segmenter");
    seg.set_queue_for_diagnostics(true);
    if sensor_name == "hdl64-16" {
        seg.set_source_sensor(Some(&h64)).expect("source");
    }
    let s = crate::dataset::Sequence::open(std::path::Path::new(&dir)).expect("sequence");
    Some((seg, s, step, max_frames))
}

/// Hands the scans [`diagnostic_setup`] picks that have labels to `f`, with the segmenter
/// and the frame number; false without `SEG_BREAKDOWN_SEQ`.
fn over_labelled_frames(mut f: impl FnMut(&mut Segmenter, usize, &[Point], &[u32])) -> bool {
    let Some((mut seg, s, step, max_frames)) = diagnostic_setup() else {
        return false;
    };
    for &frame in s.frames().iter().step_by(step).take(max_frames) {
        let pts = s.read_scan(frame).expect("scan");
        let Some(labels) = s.read_labels(frame).expect("labels") else {
            continue;
        };
        f(&mut seg, frame, &pts, &labels);
    }
    true
}

/// [`over_labelled_frames`], each scan segmented before `f` sees it.
fn over_labelled_scans(mut f: impl FnMut(&mut Segmenter, &[Point], &[u32])) -> bool {
    over_labelled_frames(|seg, _, pts, labels| {
        seg.segment(pts, None).expect("segment");
        f(seg, pts, labels);
    })
}

#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ (a labelled sequence)"]
fn completeness_breakdown() {
    let mut out = BTreeMap::new();
    if !over_labelled_scans(|seg, pts, labels| add_scan(seg, pts, labels, &mut out)) {
        return;
    }
    print(&out);
}

/// Per class, instance-free (so it reads KITTI's stuff classes too): neighbouring cell
/// pairs (right and down, with the gap rules) whose owners share the class, how many of
/// them the clustering joined, how many the β test alone would join, and the share of the
/// class's non-ground points that end in a kept segment.
#[derive(Debug, Clone, Default)]
pub(crate) struct ClassJoins {
    /// Neighbouring cell pairs of the class.
    pub pairs: usize,
    /// Of them, in one cluster.
    pub same_cluster: usize,
    /// Of them, passing the β test.
    pub beta_ok: usize,
    /// Of them, by depth step |d₁ − d₂| / (d₂ sin α): < 1, 1–3, 3–10, ≥ 10.
    pub step_bins: [usize; 4],
    /// Non-ground points of the class.
    pub points: usize,
    /// Of them, in a kept segment.
    pub kept: usize,
}

pub(crate) fn add_class_joins(
    seg: &mut Segmenter,
    points: &[Point],
    labels: &[u32],
    out: &mut BTreeMap<u16, ClassJoins>,
) {
    let n = points.len().min(labels.len());
    let (rows, cols) = (seg.rows, seg.cols);
    let owner = cell_owners(seg, n);
    for i in 0..n {
        if seg.point_cell[i] == EMPTY || seg.point_segment[i] == POINT_GROUND {
            continue;
        }
        let e = out.entry((labels[i] & 0xFFFF) as u16).or_default();
        e.points += 1;
        if seg.point_segment[i] != POINT_NONE {
            e.kept += 1;
        }
    }
    let solid = |l: u32| l != LABEL_EMPTY && l != LABEL_GROUND;
    for cell in 0..rows * cols {
        if !solid(seg.cell_label[cell]) || owner[cell] == u32::MAX {
            continue;
        }
        let class = labels[owner[cell] as usize] & 0xFFFF;
        for (nb, sin_a, cos_a) in right_and_down(seg, cell) {
            if !solid(seg.cell_label[nb]) || owner[nb] == u32::MAX {
                continue;
            }
            if labels[owner[nb] as usize] & 0xFFFF != class {
                continue;
            }
            let e = out.entry(class as u16).or_default();
            e.pairs += 1;
            let (la, lb) = (seg.cell_label[cell], seg.cell_label[nb]);
            if la != LABEL_NONE
                && lb != LABEL_NONE
                && find(&mut seg.parent, la) == find(&mut seg.parent, lb)
            {
                e.same_cluster += 1;
            }
            let (ok, step) = beta(seg, cell, nb, sin_a, cos_a);
            if ok {
                e.beta_ok += 1;
            }
            let bin = if step < 1.0 {
                0
            } else if step < 3.0 {
                1
            } else if step < 10.0 {
                2
            } else {
                3
            };
            e.step_bins[bin] += 1;
        }
    }
}

#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ (a labelled sequence)"]
fn class_joins() {
    let mut out = BTreeMap::new();
    if !over_labelled_scans(|seg, pts, labels| add_class_joins(seg, pts, labels, &mut out)) {
        return;
    }
    println!("class points kept | pairs same_cluster beta_ok | step/spacing <1 1-3 3-10 >=10");
    for (class, e) in &out {
        if e.pairs < 100 {
            continue;
        }
        let p = e.pairs as f64;
        println!(
            "{class:>3} {:>8} {:.3} | {:>8} {:.3} {:.3} | {:.3} {:.3} {:.3} {:.3}",
            e.points,
            e.kept as f64 / e.points.max(1) as f64,
            e.pairs,
            e.same_cluster as f64 / p,
            e.beta_ok as f64 / p,
            e.step_bins[0] as f64 / p,
            e.step_bins[1] as f64 / p,
            e.step_bins[2] as f64 / p,
            e.step_bins[3] as f64 / p,
        );
    }
}

/// Per building object (class 50) of each scan: the kept segments holding its points,
/// with their cells' column and row spans, plane fit (normal, RMS) and median range.
#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ (a labelled sequence)"]
fn building_pieces() {
    let _ = over_labelled_scans(|seg, pts, labels| {
        let n = pts.len().min(labels.len());
        // Points per kept segment, counted once per scan.
        let mut seg_points: HashMap<u32, usize> = HashMap::new();
        for &s in &seg.point_segment[..n] {
            *seg_points.entry(s).or_default() += 1;
        }
        let mut by_obj: HashMap<u32, HashMap<u32, Vec<usize>>> = HashMap::new();
        for i in 0..n {
            let l = labels[i];
            if (l & 0xFFFF) != 50 || l >> 16 == 0 || seg.point_cell[i] == EMPTY {
                continue;
            }
            let s = seg.point_segment[i];
            by_obj
                .entry(l >> 16)
                .or_default()
                .entry(s)
                .or_default()
                .push(i);
        }
        for (obj, segs) in by_obj {
            let total: usize = segs.values().map(|v| v.len()).sum();
            let kept: Vec<_> = segs.iter().filter(|(s, _)| **s < POINT_GROUND).collect();
            if total < 200 || kept.len() < 2 {
                continue;
            }
            println!("object {obj}: {total} points, {} kept segments", kept.len());
            for (s, idx) in kept {
                let span = |f: &dyn Fn(usize) -> usize| {
                    let v = idx.iter().map(|&i| f(seg.point_cell[i] as usize));
                    (v.clone().min().unwrap_or(0), v.max().unwrap_or(0))
                };
                let (cols, rows) = (span(&|c| c % seg.cols), span(&|c| c / seg.cols));
                let m = idx.iter().fold([0f64; 3], |a, &i| {
                    [
                        a[0] + pts[i].x as f64,
                        a[1] + pts[i].y as f64,
                        a[2] + pts[i].z as f64,
                    ]
                });
                let k = idx.len() as f64;
                let m = [m[0] / k, m[1] / k, m[2] / k];
                let mut cov = nalgebra::Matrix3::<f64>::zeros();
                for &i in idx {
                    let d = nalgebra::Vector3::new(
                        pts[i].x as f64 - m[0],
                        pts[i].y as f64 - m[1],
                        pts[i].z as f64 - m[2],
                    );
                    cov += d * d.transpose() / k;
                }
                let eig = nalgebra::SymmetricEigen::new(cov);
                let mut o = [0usize, 1, 2];
                o.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
                let nv = eig.eigenvectors.column(o[0]);
                let seg_total = seg_points.get(s).copied().unwrap_or(0);
                println!(
                    "  seg {s}: {} pts (of {seg_total} in seg), cols {}..{} rows {}..{} range {:.1} n ({:.2},{:.2},{:.2}) d {:.2} rms {:.2} mid {:.2}",
                    idx.len(),
                    cols.0,
                    cols.1,
                    rows.0,
                    rows.1,
                    pts[idx[idx.len() / 2]].range_m(),
                    nv[0],
                    nv[1],
                    nv[2],
                    nv[0] * m[0] + nv[1] * m[1] + nv[2] * m[2],
                    eig.eigenvalues[o[0]].max(0.0).sqrt(),
                    eig.eigenvalues[o[1]].max(0.0).sqrt()
                );
            }
        }
    });
}

/// Instance-free objects of one class: the class's points in the image (ground cells
/// included), joined into components when within `link_m` of each other (3D). KITTI
/// gives stuff classes (building, vegetation) no instance ids; these components let the
/// same completeness be measured on real and simulated scans alike.
/// With `spacing_rad` > 0 the link grows with range: two points also join when closer
/// than the nearer one's range times `spacing_rad` (e.g. 1.5 beam spacings: the distance
/// cap of the β test's joins, so that the rows of a far wall stay one component).
pub(crate) fn class_components(
    points: &[Point],
    idx: &[usize],
    link_m: f32,
    spacing_rad: f32,
) -> Vec<u32> {
    let max_range = idx.iter().map(|&i| points[i].range_m()).fold(0.0, f32::max);
    let idx: Vec<u32> = idx.iter().map(|&i| i as u32).collect();
    super::euclidean::grid_components(points, &idx, link_m.max(max_range * spacing_rad), |p, q| {
        let link = link_m.max(p.range_m().min(q.range_m()) * spacing_rad);
        (p.x - q.x).powi(2) + (p.y - q.y).powi(2) + (p.z - q.z).powi(2) < link * link
    })
}

/// Per class (`SEG_BREAKDOWN_CLASSES`, default `10,50,70`): the completeness of its
/// instance-free components ([`class_components`], `SEG_BREAKDOWN_LINK_M`, default 1.0)
/// of at least 30 points, and where the class has instance ids, that of its instances
/// on the same scans: whether a simulated class is as whole as the real one.
#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ (a labelled sequence)"]
fn component_completeness() {
    let classes: Vec<u32> = std::env::var("SEG_BREAKDOWN_CLASSES")
        .unwrap_or_else(|_| "10,50,70".into())
        .split(',')
        .filter_map(|c| c.trim().parse().ok())
        .collect();
    let link_m: f32 = std::env::var("SEG_BREAKDOWN_LINK_M")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0);
    // `SEG_BREAKDOWN_LINK_SPACINGS` (default 0): the link's growth with range, in the
    // sensor's mean beam spacing.
    let spacings: f32 = std::env::var("SEG_BREAKDOWN_LINK_SPACINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let mut spacing_rad = None;
    // class -> (components, sum of completeness, instances, sum of completeness, sum of
    // the share of each instance's points in its largest component, the same in the
    // largest component of its cells in the image)
    let mut out: BTreeMap<u32, (usize, f64, usize, f64, f64, f64)> = BTreeMap::new();
    let largest_share = |groups: &HashMap<u32, Vec<usize>>, seg: &Segmenter| {
        groups
            .values()
            .filter(|v| v.len() >= 30)
            .map(|v| {
                let mut per_seg: HashMap<u32, usize> = HashMap::new();
                for &i in v {
                    let s = seg.point_segment[i];
                    if s < POINT_GROUND {
                        *per_seg.entry(s).or_default() += 1;
                    }
                }
                per_seg.values().copied().max().unwrap_or(0) as f64 / v.len() as f64
            })
            .collect::<Vec<f64>>()
    };
    let ran = over_labelled_scans(|seg, pts, labels| {
        let n = pts.len().min(labels.len());
        // Cells joined when image neighbours (as the labelling finds them) whose returns
        // belong to one instance: how whole an instance is in the image at best.
        let owner = cell_owners(seg, n);
        let inst_of = |c: usize| match owner[c] {
            u32::MAX => 0,
            o => labels[o as usize] >> 16,
        };
        let mut cell_parent: Vec<u32> = (0..(seg.rows * seg.cols) as u32).collect();
        for cell in 0..seg.rows * seg.cols {
            let inst = inst_of(cell);
            if inst == 0 {
                continue;
            }
            for (nb, _, _) in right_and_down(seg, cell) {
                if inst_of(nb) == inst {
                    union(&mut cell_parent, cell as u32, nb as u32);
                }
            }
        }
        let spacing_rad = *spacing_rad.get_or_insert_with(|| {
            let e = &seg.sensor().elevations_deg;
            let mean_deg = (e[0] - e[e.len() - 1]) / (e.len() - 1).max(1) as f32;
            spacings * mean_deg.to_radians()
        });
        for &class in &classes {
            let idx: Vec<usize> = (0..n)
                .filter(|&i| labels[i] & 0xFFFF == class && seg.point_cell[i] != EMPTY)
                .collect();
            let comp = class_components(pts, &idx, link_m, spacing_rad);
            let mut by_comp: HashMap<u32, Vec<usize>> = HashMap::new();
            let mut by_inst: HashMap<u32, Vec<usize>> = HashMap::new();
            for (k, &i) in idx.iter().enumerate() {
                by_comp.entry(comp[k]).or_default().push(i);
                if labels[i] >> 16 != 0 {
                    by_inst.entry(labels[i] >> 16).or_default().push(i);
                }
            }
            let e = out.entry(class).or_default();
            let c = largest_share(&by_comp, seg);
            e.0 += c.len();
            e.1 += c.iter().sum::<f64>();
            let c = largest_share(&by_inst, seg);
            e.2 += c.len();
            e.3 += c.iter().sum::<f64>();
            for v in by_inst.values().filter(|v| v.len() >= 30) {
                let comp = class_components(pts, v, link_m, spacing_rad);
                let mut sizes: HashMap<u32, usize> = HashMap::new();
                for c in comp {
                    *sizes.entry(c).or_default() += 1;
                }
                e.4 += sizes.values().copied().max().unwrap_or(0) as f64 / v.len() as f64;
                let mut in_image: HashMap<u32, usize> = HashMap::new();
                for &i in v {
                    let c = seg.point_cell[i] as usize;
                    if inst_of(c) == labels[i] >> 16 {
                        *in_image
                            .entry(find(&mut cell_parent, c as u32))
                            .or_default() += 1;
                    }
                }
                e.5 += in_image.values().copied().max().unwrap_or(0) as f64 / v.len() as f64;
            }
        }
    });
    if !ran {
        return;
    }
    println!(
        "class | components (link {link_m} m, {spacings} spacings) completeness | instances completeness, \
         share in their largest component, in their largest image component"
    );
    for (class, (nc, sc, ni, si, ci, ii)) in &out {
        println!(
            "{class:>3} | {nc:>6} {:.3} | {ni:>6} {:.3} {:.3} {:.3}",
            sc / (*nc).max(1) as f64,
            si / (*ni).max(1) as f64,
            ci / (*ni).max(1) as f64,
            ii / (*ni).max(1) as f64
        );
    }
}

#[test]
fn class_components_link_by_distance_and_by_range() {
    let p = |x: f32, y: f32| Point {
        x,
        y,
        z: 0.0,
        intensity: 0.0,
    };
    // Two rows 0.9 m apart at 10 m, and a point 5 m away from both.
    let pts = [
        p(10.0, 0.0),
        p(10.0, 0.5),
        p(10.9, 0.0),
        p(10.9, 0.5),
        p(16.0, 0.0),
    ];
    let idx = [0, 1, 2, 3, 4];
    let c = class_components(&pts, &idx, 0.7, 0.0);
    assert_eq!(c[0], c[1]);
    assert_eq!(c[2], c[3]);
    assert_ne!(c[0], c[2], "0.9 m apart: beyond the fixed 0.7 m link");
    assert_ne!(c[0], c[4]);
    // 0.1 rad per unit of range: 1.0 m at 10 m joins the rows, not the far point.
    let c = class_components(&pts, &idx, 0.7, 0.1);
    assert!(c[..4].iter().all(|&k| k == c[0]));
    assert_ne!(c[0], c[4]);
    // Only the listed points take part.
    let c = class_components(&pts, &[0, 4], 0.7, 0.0);
    assert_eq!(c.len(), 2);
    assert_ne!(c[0], c[1]);
}

/// KITTI 05 frames 0–9 at 64 beams, segmented with the rings recovered from elevation and
/// with the true rings of storage order (as in `ring_recovery_on_real_kitti_scans`; only
/// for checking) given as a driver layout: what better ring recovery could gain.
#[test]
#[ignore = "diagnostic: reads ../shared/data (about 10 s)"]
fn true_rings_against_recovered() {
    use crate::eval::segmentation::Scores;
    let Some(dir) = crate::dataset::shared_data_dir() else {
        eprintln!("skipped: ../shared/data absent");
        return;
    };
    let seq = crate::dataset::Sequence::open(&dir.join("kitti/sequences/05")).expect("seq");
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let cfg = Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default());
    let mut seg = Segmenter::new(&h64, cfg).expect("seg");
    let inv_step = 1.0 / h64.azimuth_step_rad();
    let (mut rec, mut truth) = (Scores::default(), Scores::default());
    for frame in 0..10 {
        let points = seq.read_scan(frame).expect("scan");
        let labels = seq.read_labels(frame).expect("labels").expect("labels");
        let a0 = points[0].y.atan2(points[0].x);
        let (mut run, mut prev) = (0i32, a0);
        let layout: Vec<RingColumn> = points
            .iter()
            .map(|p| {
                let az = p.y.atan2(p.x);
                if (az - prev).abs() > std::f32::consts::PI {
                    run += 1;
                }
                prev = az;
                let ring = (run - i32::from(az < a0)).clamp(0, 63) as u16;
                let column = column_of(ground::fast_atan2(p.y, p.x), inv_step, h64.columns) as u16;
                RingColumn { ring, column }
            })
            .collect();
        for (layout, scores) in [(None, &mut rec), (Some(&layout[..]), &mut truth)] {
            let view = seg.segment(&points, layout).expect("segment");
            score_view(&view, &labels, scores);
        }
    }
    print_scores([("recovered", rec), ("true rings", truth)]);
}

/// The configured fragment merging as it is and as a perfect judge of objects would do
/// it: two clusters of the β test may merge only when the labels most of their cells'
/// returns carry are the same object ([`oracle_point_keys`]: the instance, or the class
/// where a point has none; unlabelled and outlier points unknown). Scored as `oneshot
/// eval segmentation` scores: how much of the purity that merging costs is the merging's
/// judgement. Set `SEG_BREAKDOWN_CONFIG` to a merging configuration (without one, the
/// defaults do not merge and both rows are the same).
#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ (a labelled sequence)"]
fn oracle_merge() {
    use crate::eval::segmentation::Scores;
    let (mut plain, mut oracle) = (Scores::default(), Scores::default());
    let ran = over_labelled_frames(|seg, _, pts, labels| {
        seg.set_merge_allowed(None);
        let view = seg.segment(pts, None).expect("segment");
        score_view(&view, labels, &mut plain);
        // Every pair of clusters of one known key may merge.
        let keys = oracle_point_keys(labels);
        let mut by_key: HashMap<u32, Vec<u32>> = HashMap::new();
        let owner = cell_owners(seg, labels.len());
        for (k, &(key, _)) in cluster_majors(seg, &owner, labels, &keys)
            .iter()
            .enumerate()
        {
            if key != u32::MAX {
                by_key.entry(key).or_default().push(k as u32 + 1);
            }
        }
        let mut allowed = std::collections::HashSet::new();
        for group in by_key.values() {
            for (i, &a) in group.iter().enumerate() {
                for &b in &group[i + 1..] {
                    allowed.insert((a.min(b), a.max(b)));
                }
            }
        }
        seg.set_merge_allowed(Some(allowed));
        let view = seg.segment(pts, None).expect("segment");
        score_view(&view, labels, &mut oracle);
    });
    if !ran {
        return;
    }
    print_scores([("as configured", plain), ("oracle merges", oracle)]);
}

/// Shape of one cluster of the β test from its cells' returns: cells, centroid, mean
/// range, sorted eigenvalue ratios, |z| of its normal and of its main axis, z extent.
fn cluster_shape(seg: &Segmenter, cells: &[u32]) -> [f32; 12] {
    let n = cells.len() as f64;
    let mut m = [0f64; 4];
    let (mut zlo, mut zhi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &c in cells {
        let p = &seg.cell_xyzr[c as usize];
        for a in 0..4 {
            m[a] += p[a] as f64 / n;
        }
        zlo = zlo.min(p[2]);
        zhi = zhi.max(p[2]);
    }
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for &c in cells {
        let p = &seg.cell_xyzr[c as usize];
        let d = nalgebra::Vector3::new(p[0] as f64 - m[0], p[1] as f64 - m[1], p[2] as f64 - m[2]);
        cov += d * d.transpose() / n;
    }
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut o = [0usize, 1, 2];
    o.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let l = |k: usize| eig.eigenvalues[o[k]].max(0.0);
    let l1 = l(0).max(1e-12);
    [
        (n as f32).ln(),
        m[0] as f32,
        m[1] as f32,
        m[2] as f32,
        m[3] as f32,
        (l(1) / l1) as f32,
        (l(2) / l(1).max(1e-12)) as f32,
        l1.sqrt() as f32,
        eig.eigenvectors.column(o[2])[2].abs() as f32,
        eig.eigenvectors.column(o[0])[2].abs() as f32,
        zhi - zlo,
        zlo,
    ]
}

/// The cluster pairs fragment merging would test and find near (its window and distance
/// rule), each with the least distance found and, at that closest pair of cells, their
/// range difference and whether they lie in different rows: `(smaller label, larger) ->
/// (m, m, 0 or 1)`.
fn merge_candidates(seg: &Segmenter) -> BTreeMap<(u32, u32), (f32, f32, f32)> {
    let (rows, cols) = (seg.rows, seg.cols);
    let (mr, mc) = (seg.cfg.merge_rows, seg.cfg.merge_cols.min(cols / 2));
    let fixed2 = seg.cfg.merge_distance_m.powi(2);
    let sp2 = seg.cfg.merge_spacings.powi(2);
    let mut out: BTreeMap<(u32, u32), (f32, f32, f32)> = BTreeMap::new();
    let solid = |l: u32| l != LABEL_NONE && l < LABEL_EMPTY;
    for cell in 0..rows * cols {
        let l = seg.cell_label[cell];
        if !solid(l) {
            continue;
        }
        let (row, col) = (cell / cols, cell % cols);
        let a = &seg.cell_xyzr[cell];
        for r2 in row..(row + mr).min(rows - 1) + 1 {
            let sv = seg.merge_row_sin[row * (mr + 1) + (r2 - row)];
            let from = if r2 == row { 1 } else { -(mc as isize) };
            for dc in from..mc as isize + 1 {
                let c2 = (col as isize + dc).rem_euclid(cols as isize) as usize;
                let nb = r2 * cols + c2;
                let ln = seg.cell_label[nb];
                if !solid(ln) || ln == l {
                    continue;
                }
                let b = &seg.cell_xyzr[nb];
                let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
                let near = a[3].min(b[3]);
                let sh = seg.merge_col_sin[dc.unsigned_abs()];
                if d2 > fixed2 && d2 > sp2 * near * near * (sv * sv + sh * sh) {
                    continue;
                }
                let e = out
                    .entry((l.min(ln), l.max(ln)))
                    .or_insert((f32::INFINITY, 0.0, 0.0));
                if d2.sqrt() < e.0 {
                    *e = (
                        d2.sqrt(),
                        (a[3] - b[3]).abs(),
                        f32::from(u8::from(r2 != row)),
                    );
                }
            }
        }
    }
    out
}

/// Scores a segmented scan as `oneshot eval segmentation` does (objects of at least 30
/// points).
fn score_view(
    view: &SegmentsView<'_>,
    labels: &[u32],
    scores: &mut crate::eval::segmentation::Scores,
) {
    let (used, ids) = crate::eval::segmentation::view_ids(view);
    crate::eval::segmentation::score_scan(labels, &used, &ids, view.len(), 30, scores);
}

/// One line per scored variant: its means, segments per scan and objects; with
/// `SEG_BREAKDOWN_PER_CLASS` set, then one line per class with objects or segments.
fn print_scores<const N: usize>(rows: [(&str, crate::eval::segmentation::Scores); N]) {
    let per_class = std::env::var("SEG_BREAKDOWN_PER_CLASS").is_ok();
    for (name, s) in rows {
        let s = s.summary();
        println!(
            "{name}: purity {:.4} completeness {:.4} segments/scan {:.1} objects {}",
            s.purity_mean, s.completeness_mean, s.segments_per_scan, s.objects
        );
        for (class, c) in s.per_class.iter().filter(|_| per_class) {
            println!(
                "  class {class}: objects {} completeness {:.3} (ground {:.3}, none {:.3}, \
                 other segments {:.3}); segments {} purity {:.3}",
                c.objects,
                c.completeness_mean,
                c.ground_share_mean,
                c.none_share_mean,
                c.other_segments_share_mean,
                c.segments,
                c.purity_mean
            );
        }
    }
}

/// Per cluster of the β test of the last frame (index = label − 1): the oracle key and
/// the class most of its cells' returns carry (`u32::MAX` / 0 where unknown; the
/// smallest on a tie).
/// `owner`: [`cell_owners`] of the frame.
fn cluster_majors(seg: &Segmenter, owner: &[u32], labels: &[u32], keys: &[u32]) -> Vec<(u32, u32)> {
    let most = |m: &HashMap<u32, usize>| {
        m.iter()
            .max_by_key(|(k, c)| (**c, std::cmp::Reverse(**k)))
            .map_or(u32::MAX, |(k, _)| *k)
    };
    (0..seg.cluster_start.len())
        .map(|k| {
            let (mut count, mut classes) = (HashMap::new(), HashMap::new());
            for &c in &seg.queue[cluster_span(&seg.cluster_start, k, seg.queue_end)] {
                let (key, class) = match owner[c as usize] {
                    u32::MAX => (u32::MAX, 0),
                    o => (keys[o as usize], labels[o as usize] & 0xFFFF),
                };
                *count.entry(key).or_insert(0usize) += 1;
                *classes.entry(class).or_insert(0usize) += 1;
            }
            (most(&count), most(&classes))
        })
        .collect()
}

/// The oracle key of each input point (unlabelled and outlier points: `u32::MAX`,
/// unknown), by `SEG_ORACLE_KEYS`:
/// - `instance` (the default): its instance, or its class where it has none;
/// - `instance-class`: the same, but an instance's points of different classes (a tree's
///   trunk and crown in the simulator) get different keys, as KITTI's stuff classes do;
/// - `class`: its class alone (a judge that knows what a cluster is, not which one).
fn oracle_point_keys(labels: &[u32]) -> Vec<u32> {
    let keys = std::env::var("SEG_ORACLE_KEYS").unwrap_or_else(|_| "instance".into());
    let (by_class, class_only) = match keys.as_str() {
        "instance" => (false, false),
        "instance-class" => (true, false),
        "class" => (false, true),
        other => panic!("SEG_ORACLE_KEYS: {other}: not instance, instance-class or class"),
    };
    labels
        .iter()
        .map(|&l| match (l & 0xFFFF, l >> 16) {
            (0 | 1, _) => u32::MAX,
            (class, 0) => class,
            (class, _) if class_only => class,
            (class, instance) if by_class => (instance << 8 | class & 0xFF) | 0x8000_0000,
            (_, instance) => instance | 0x8000_0000,
        })
        .collect()
}

/// Per scan, the pairs of clusters of the β test that the configured merging would test
/// and find near, with both clusters' shapes ([`cluster_shape`]) and whether the oracle
/// keys they hold most are the same (1, 0; -1 unknown), as CSV to `SEG_MERGE_DUMP`:
/// `frame,label_a,label_b,same,distance_m,` then both shapes, both main classes, the
/// contact's range difference and row flag, both mean intensities, and both clusters'
/// lowest and mean height over the ground ([`cluster_heights_of`]). For a judge of pairs
/// learned outside (`scripts/merge_judge_probe.py`).
#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ and SEG_MERGE_DUMP"]
fn merge_pairs_dump() {
    use std::io::Write;
    let Ok(path) = std::env::var("SEG_MERGE_DUMP") else {
        return;
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("dump"));
    let ran = over_labelled_frames(|seg, frame, pts, labels| {
        let keys = oracle_point_keys(labels);
        seg.segment(pts, None).expect("segment");
        let end = seg.queue_end;
        let cells_of = |k: usize| &seg.queue[cluster_span(&seg.cluster_start, k, end)];
        let owner = cell_owners(seg, pts.len());
        let majors = cluster_majors(seg, &owner, labels, &keys);
        let heights = cluster_heights_of(seg);
        let mut shapes: HashMap<u32, ([f32; 12], (u32, u32))> = HashMap::new();
        // Mean intensity of a cluster's cells' returns.
        let intensity = |k: usize| {
            let cells = cells_of(k);
            let sum: f32 = cells
                .iter()
                .map(|&c| match owner[c as usize] {
                    u32::MAX => 0.0,
                    o => pts[o as usize].intensity,
                })
                .sum();
            sum / cells.len().max(1) as f32
        };
        for ((la, lb), (d, dr, vertical)) in merge_candidates(seg) {
            let mut get = |l: u32| {
                *shapes.entry(l).or_insert_with(|| {
                    (
                        cluster_shape(seg, cells_of(l as usize - 1)),
                        majors[l as usize - 1],
                    )
                })
            };
            let (sa, (ka, ca)) = get(la);
            let (sb, (kb, cb)) = get(lb);
            let same = if ka == u32::MAX || kb == u32::MAX {
                -1
            } else {
                i32::from(ka == kb)
            };
            let fa: Vec<String> = sa.iter().map(|v| format!("{v:.4}")).collect();
            let fb: Vec<String> = sb.iter().map(|v| format!("{v:.4}")).collect();
            let [ha, hb] = [la, lb].map(|l| heights[l as usize - 1]);
            writeln!(
                f,
                "{frame},{la},{lb},{same},{d:.4},{},{},{ca},{cb},{dr:.4},{vertical},{:.4},{:.4},\
                 {:.4},{:.4},{:.4},{:.4}",
                fa.join(","),
                fb.join(","),
                intensity(la as usize - 1),
                intensity(lb as usize - 1),
                ha[0],
                ha[1],
                hb[0],
                hb[1]
            )
            .expect("write");
        }
    });
    if !ran {}
}

/// The configured merging as it is and restricted to the cluster pairs listed in
/// `SEG_MERGE_ALLOWED` (lines `frame,label_a,label_b`, as [`merge_pairs_dump`] numbers
/// them for the same sequence and config), scored as in [`oracle_merge`].
#[test]
#[ignore = "diagnostic: needs SEG_BREAKDOWN_SEQ and SEG_MERGE_ALLOWED"]
fn merge_pairs_apply() {
    use crate::eval::segmentation::Scores;
    let Ok(path) = std::env::var("SEG_MERGE_ALLOWED") else {
        return;
    };
    let mut allowed: HashMap<usize, std::collections::HashSet<(u32, u32)>> = HashMap::new();
    for line in std::fs::read_to_string(path).expect("allowed").lines() {
        let v: Vec<u64> = line
            .split(',')
            .filter_map(|x| x.trim().parse().ok())
            .collect();
        if v.len() == 3 {
            allowed
                .entry(v[0] as usize)
                .or_default()
                .insert((v[1] as u32, v[2] as u32));
        }
    }
    let (mut plain, mut judged) = (Scores::default(), Scores::default());
    let ran = over_labelled_frames(|seg, frame, pts, labels| {
        for (with, scores) in [(false, &mut plain), (true, &mut judged)] {
            seg.set_merge_allowed(with.then(|| allowed.get(&frame).cloned().unwrap_or_default()));
            let view = seg.segment(pts, None).expect("segment");
            score_view(&view, labels, scores);
        }
    });
    if !ran {
        return;
    }
    print_scores([("as configured", plain), ("listed pairs only", judged)]);
}
