//! Euclidean clustering baseline (for comparison; allocates per call).
//!
//! Points are hashed into a voxel grid with the tolerance as cell size; two points join
//! when closer than the tolerance (checked over the 27 neighbouring voxels, union–find).
//! Clusters with fewer than `min_points` or more than `max_points` points are dropped.

use super::{find, union};
use crate::cloud::Point;
use std::collections::HashMap;

/// Label of a point in no cluster.
pub const NONE: u32 = u32::MAX;

/// Connected components of the points `idx` (indices into `points`) under `joins`, which
/// is tried for the pairs in neighbouring voxels of `cell_m` (so it must be false for
/// points farther apart than that): per listed point, the position in `idx` of its
/// component's root. The baseline's clustering and a diagnostic share it.
pub(crate) fn grid_components(
    points: &[Point],
    idx: &[u32],
    cell_m: f32,
    joins: impl Fn(&Point, &Point) -> bool,
) -> Vec<u32> {
    let inv = 1.0 / cell_m;
    let key = |p: &Point| {
        (
            (p.x * inv).floor() as i32,
            (p.y * inv).floor() as i32,
            (p.z * inv).floor() as i32,
        )
    };
    let mut grid: HashMap<(i32, i32, i32), Vec<u32>> = HashMap::new();
    for (k, &i) in idx.iter().enumerate() {
        grid.entry(key(&points[i as usize]))
            .or_default()
            .push(k as u32);
    }
    let mut parent: Vec<u32> = (0..idx.len() as u32).collect();
    for (k, &i) in idx.iter().enumerate() {
        let p = &points[i as usize];
        let (gx, gy, gz) = key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(other) = grid.get(&(gx + dx, gy + dy, gz + dz)) else {
                        continue;
                    };
                    for &m in other {
                        if m as usize > k && joins(p, &points[idx[m as usize] as usize]) {
                            union(&mut parent, k as u32, m);
                        }
                    }
                }
            }
        }
    }
    (0..idx.len() as u32)
        .map(|k| find(&mut parent, k))
        .collect()
}

/// Clusters the points with `use_point[i]` true; returns a cluster id per point (0..n)
/// or [`NONE`], and the number of clusters.
pub fn cluster(
    points: &[Point],
    use_point: &[bool],
    tolerance_m: f32,
    min_points: usize,
    max_points: usize,
) -> (Vec<u32>, usize) {
    let n = points.len().min(use_point.len());
    let idx: Vec<u32> = (0..n as u32)
        .filter(|&i| use_point[i as usize] && points[i as usize].is_finite())
        .collect();
    let tol2 = tolerance_m * tolerance_m;
    let roots = grid_components(points, &idx, tolerance_m.max(1e-3), |a, b| {
        (a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2) <= tol2
    });
    let mut size = vec![0u32; idx.len()];
    for &r in &roots {
        size[r as usize] += 1;
    }
    // Numbered in the order of their first point.
    let mut id = vec![NONE; idx.len()];
    let mut next = 0u32;
    let mut labels = vec![NONE; n];
    for (k, &i) in idx.iter().enumerate() {
        let r = roots[k] as usize;
        let s = size[r] as usize;
        if s < min_points || s > max_points {
            continue;
        }
        if id[r] == NONE {
            id[r] = next;
            next += 1;
        }
        labels[i as usize] = id[r];
    }
    (labels, next as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_blobs_and_a_lonely_point() {
        let mut pts = Vec::new();
        for i in 0..10 {
            pts.push(Point {
                x: i as f32 * 0.3,
                y: 0.0,
                z: 0.0,
                intensity: 0.0,
            });
            pts.push(Point {
                x: i as f32 * 0.3,
                y: 5.0,
                z: 0.0,
                intensity: 0.0,
            });
        }
        pts.push(Point {
            x: 50.0,
            y: 0.0,
            z: 0.0,
            intensity: 0.0,
        });
        let use_point = vec![true; pts.len()];
        let (labels, n) = cluster(&pts, &use_point, 0.5, 2, 100);
        assert_eq!(n, 2);
        assert_eq!(labels[0], labels[18]);
        assert_ne!(labels[0], labels[1]);
        assert_eq!(labels[20], NONE);
        let (_, n) = cluster(&pts, &use_point, 0.25, 2, 100);
        assert_eq!(n, 0, "0.3 m spacing does not join at 0.25 m");
    }
}
