//! Segment correspondences without labels: SegMap's criterion, a large overlap of the
//! segments' convex hulls relative to their union, in the map (world) frame.
//!
//! Each segment becomes a [`Footprint`]: the 2-D convex hull of its world-frame points in
//! the ground plane, grown by `margin_m` (the hull of every hull vertex moved by the margin
//! in 8 directions: an octagon around the Minkowski sum with a disc), times its height
//! interval grown by the same margin. The margin absorbs range noise and pose error, which
//! would otherwise leave the thin hulls of two views of one wall side by side without
//! overlap. Two footprints' overlap is the volume of the intersection of these prisms over
//! the volume of their union ([`Footprint::iou`]). [`hull_objects`] links the segments of
//! different frames whose overlap reaches `min_iou` and numbers the linked groups (union-find):
//! object ids for `oneshot dataset segments` and `oneshot eval descriptors` on data without
//! instance labels (the KITTI 05 revisit).
//!
//! The hulls and their intersection come from the `geo` crate (`ConvexHull`, `BooleanOps`,
//! `Area`).

use geo::{Area, BooleanOps, ConvexHull, MultiPoint, Polygon};

/// Default growth of the footprints (metres).
pub const DEFAULT_MARGIN_M: f64 = 0.2;
/// Default overlap for a correspondence.
pub const DEFAULT_MIN_IOU: f64 = 0.5;

/// A segment's grown convex prism in the world frame.
#[derive(Debug, Clone)]
pub struct Footprint {
    hull: Polygon<f64>,
    area_m2: f64,
    z_min_m: f64,
    z_max_m: f64,
    /// min x, min y, max x, max y of the hull.
    bbox_m: [f64; 4],
}

impl Footprint {
    /// The footprint of a segment's world-frame points, grown by `margin_m` (> 0). `None`
    /// without a finite point.
    pub fn of_points(
        points_world_m: impl IntoIterator<Item = [f64; 3]>,
        margin_m: f64,
    ) -> Option<Self> {
        let mut xy = Vec::new();
        let (mut z_min, mut z_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points_world_m {
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                continue;
            }
            xy.push(geo::Point::new(p[0], p[1]));
            z_min = z_min.min(p[2]);
            z_max = z_max.max(p[2]);
        }
        if xy.is_empty() {
            return None;
        }
        let raw = MultiPoint::new(xy).convex_hull();
        let m = margin_m.max(1e-6);
        let grown: Vec<geo::Point<f64>> = raw
            .exterior()
            .points()
            .flat_map(|v| {
                (0..8).map(move |k| {
                    let a = k as f64 * std::f64::consts::FRAC_PI_4;
                    geo::Point::new(v.x() + m * a.cos(), v.y() + m * a.sin())
                })
            })
            .collect();
        let hull = MultiPoint::new(grown).convex_hull();
        let mut bbox_m = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for c in hull.exterior().coords() {
            bbox_m = [
                bbox_m[0].min(c.x),
                bbox_m[1].min(c.y),
                bbox_m[2].max(c.x),
                bbox_m[3].max(c.y),
            ];
        }
        Some(Self {
            area_m2: hull.unsigned_area(),
            hull,
            z_min_m: z_min - m,
            z_max_m: z_max + m,
            bbox_m,
        })
    }

    /// The footprint of a segment's points (sensor frame) placed in the world by
    /// `t_world_sensor`.
    pub fn of_segment(
        t_world_sensor: &nalgebra::Isometry3<f64>,
        points: &[crate::cloud::Point],
        margin_m: f64,
    ) -> Option<Self> {
        let world = points.iter().map(|p| {
            let w = t_world_sensor * nalgebra::Point3::new(p.x as f64, p.y as f64, p.z as f64);
            [w.x, w.y, w.z]
        });
        Self::of_points(world, margin_m)
    }

    /// Area of the grown hull (m²).
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// Volume of the grown prism (m³).
    pub fn volume_m3(&self) -> f64 {
        self.area_m2 * (self.z_max_m - self.z_min_m)
    }

    /// True when the two prisms' boxes overlap (a cheap test before [`Self::iou`]).
    pub fn boxes_overlap(&self, other: &Footprint) -> bool {
        let (a, b) = (&self.bbox_m, &other.bbox_m);
        a[0] <= b[2]
            && b[0] <= a[2]
            && a[1] <= b[3]
            && b[1] <= a[3]
            && self.z_min_m <= other.z_max_m
            && other.z_min_m <= self.z_max_m
    }

    /// Volume of the intersection of the two prisms over the volume of their union.
    pub fn iou(&self, other: &Footprint) -> f64 {
        if !self.boxes_overlap(other) {
            return 0.0;
        }
        let dz = self.z_max_m.min(other.z_max_m) - self.z_min_m.max(other.z_min_m);
        if dz <= 0.0 {
            return 0.0;
        }
        let inter = self.hull.intersection(&other.hull).unsigned_area() * dz;
        let union = self.volume_m3() + other.volume_m3() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }
}

/// Object ids from overlaps: segments `i` and `j` of different frames (`frames[i] !=
/// frames[j]`) whose footprints overlap by at least `min_iou` get the same id, and so do
/// chains of such pairs. Ids are numbered from 1 in the order of each group's first
/// segment. Segments without a footprint get id 0 (no object).
pub fn hull_objects(frames: &[usize], footprints: &[Option<&Footprint>], min_iou: f64) -> Vec<u32> {
    let n = footprints.len().min(frames.len());
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    // Sweep over the boxes' x: only pairs whose x ranges overlap are tested.
    let mut order: Vec<usize> = (0..n).filter(|&i| footprints[i].is_some()).collect();
    let min_x = |i: usize| footprints[i].map_or(f64::INFINITY, |f| f.bbox_m[0]);
    order.sort_by(|&a, &b| min_x(a).total_cmp(&min_x(b)));
    for (k, &i) in order.iter().enumerate() {
        let Some(fi) = footprints[i] else {
            continue;
        };
        for &j in &order[k + 1..] {
            let Some(fj) = footprints[j] else {
                continue;
            };
            if fj.bbox_m[0] > fi.bbox_m[2] {
                break;
            }
            if frames[i] == frames[j] || fi.iou(fj) < min_iou {
                continue;
            }
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut id_of_root = vec![0u32; n];
    let mut next = 0u32;
    (0..n)
        .map(|i| {
            if footprints[i].is_none() {
                return 0;
            }
            let r = find(&mut parent, i);
            if id_of_root[r] == 0 {
                next += 1;
                id_of_root[r] = next;
            }
            id_of_root[r]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A filled box of points: `nx × ny × nz` on a grid from `lo` to `hi`.
    fn block(lo: [f64; 3], hi: [f64; 3]) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        for i in 0..=10 {
            for j in 0..=10 {
                for k in 0..=4 {
                    let t = |a: usize, n: f64, d: usize| lo[d] + (hi[d] - lo[d]) * a as f64 / n;
                    v.push([t(i, 10.0, 0), t(j, 10.0, 1), t(k, 4.0, 2)]);
                }
            }
        }
        v
    }

    #[test]
    fn overlap_of_known_prisms() {
        let m = 1e-6;
        let a = Footprint::of_points(block([0.0, 0.0, 0.0], [2.0, 2.0, 1.0]), m).expect("a");
        assert!((a.area_m2() - 4.0).abs() < 1e-4, "{}", a.area_m2());
        assert!((a.volume_m3() - 4.0).abs() < 1e-4);
        // Identical: 1. Shifted by half its width: 2 / (4 + 4 − 2) = 1/3.
        assert!((a.iou(&a) - 1.0).abs() < 1e-4, "{}", a.iou(&a));
        let b = Footprint::of_points(block([1.0, 0.0, 0.0], [3.0, 2.0, 1.0]), m).expect("b");
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-4, "{}", a.iou(&b));
        assert!((b.iou(&a) - a.iou(&b)).abs() < 1e-12);
        // Half the height above: the same 1/3 from z.
        let c = Footprint::of_points(block([0.0, 0.0, 0.5], [2.0, 2.0, 1.5]), m).expect("c");
        assert!((a.iou(&c) - 1.0 / 3.0).abs() < 1e-4, "{}", a.iou(&c));
        // Apart: 0.
        let d = Footprint::of_points(block([5.0, 5.0, 0.0], [6.0, 6.0, 1.0]), m).expect("d");
        assert_eq!(a.iou(&d), 0.0);
        // Interior points do not change the hull; a triangle's area is its own.
        let tri = Footprint::of_points(
            [
                [0.0, 0.0, 0.0],
                [4.0, 0.0, 1.0],
                [0.0, 3.0, 0.0],
                [1.0, 1.0, 0.5],
            ],
            m,
        )
        .expect("tri");
        assert!((tri.area_m2() - 6.0).abs() < 1e-4, "{}", tri.area_m2());
        // No finite point: none.
        assert!(Footprint::of_points([[f64::NAN, 0.0, 0.0]], m).is_none());
    }

    #[test]
    fn the_margin_lets_two_noisy_views_of_a_thin_wall_overlap() {
        // One wall 10 m long, seen twice 8 cm apart across its face (pose error): the
        // raw hulls are slivers side by side; grown by 0.2 m they are bands 0.4 m wide,
        // 0.08 m apart: (0.4 − 0.08) / (0.4 + 0.08) = 2/3 of their union (the ends,
        // octagons around the 10 m wall, change it by under 0.01).
        let wall = |y: f64| {
            (0..=100)
                .flat_map(move |i| (0..=5).map(move |k| [i as f64 * 0.1, y, k as f64 * 0.5]))
                .collect::<Vec<_>>()
        };
        let raw_a = Footprint::of_points(wall(0.0), 1e-6).expect("a");
        let raw_b = Footprint::of_points(wall(0.08), 1e-6).expect("b");
        assert_eq!(raw_a.iou(&raw_b), 0.0);
        let a = Footprint::of_points(wall(0.0), DEFAULT_MARGIN_M).expect("a");
        let b = Footprint::of_points(wall(0.08), DEFAULT_MARGIN_M).expect("b");
        let iou = a.iou(&b);
        assert!(
            (iou - 2.0 / 3.0).abs() < 0.01 && iou > DEFAULT_MIN_IOU,
            "{iou}"
        );
    }

    #[test]
    fn objects_link_overlapping_segments_of_different_frames_only() {
        let m = DEFAULT_MARGIN_M;
        let f = |lo: [f64; 3], hi: [f64; 3]| Footprint::of_points(block(lo, hi), m);
        let box1 = f([0.0, 0.0, 0.0], [2.0, 2.0, 1.0]);
        let box1_moved = f([0.1, 0.0, 0.0], [2.1, 2.0, 1.0]);
        let box2 = f([10.0, 0.0, 0.0], [12.0, 2.0, 1.0]);
        let (b1, b2, moved) = (box1.as_ref(), box2.as_ref(), box1_moved.as_ref());
        let segments = [b1, b2, moved, None, b2, b1];
        let frames = [0, 0, 1, 1, 1, 0];
        let ids = hull_objects(&frames, &segments, DEFAULT_MIN_IOU);
        // Frame 0's two views of box 1 (segments 0 and 5) are linked through frame 1's
        // (segment 2); box 2 in both frames is one object; no footprint: 0.
        assert_eq!(ids, vec![1, 2, 1, 0, 2, 1]);
        // Within one frame nothing links.
        let ids = hull_objects(&[0, 0], &[moved, moved], DEFAULT_MIN_IOU);
        assert_eq!(ids, vec![1, 2]);
    }
}
