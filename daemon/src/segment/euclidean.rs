//! Euclidean clustering baseline (for comparison; allocates per call).
//!
//! Points are hashed into a voxel grid with the tolerance as cell size; two points join
//! when closer than the tolerance (checked over the 27 neighbouring voxels, union–find).
//! Clusters with fewer than `min_points` or more than `max_points` points are dropped.

use crate::cloud::Point;
use std::collections::HashMap;

/// Label of a point in no cluster.
pub const NONE: u32 = u32::MAX;

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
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
    let inv = 1.0 / tolerance_m.max(1e-3);
    let key = |p: &Point| {
        (
            (p.x * inv).floor() as i32,
            (p.y * inv).floor() as i32,
            (p.z * inv).floor() as i32,
        )
    };
    let mut grid: HashMap<(i32, i32, i32), Vec<u32>> = HashMap::new();
    for i in 0..n {
        if use_point[i] && points[i].is_finite() {
            grid.entry(key(&points[i])).or_default().push(i as u32);
        }
    }
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let tol2 = tolerance_m * tolerance_m;
    for (&(kx, ky, kz), members) in &grid {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(other) = grid.get(&(kx + dx, ky + dy, kz + dz)) else {
                        continue;
                    };
                    for &a in members {
                        let pa = &points[a as usize];
                        for &b in other {
                            if b <= a {
                                continue;
                            }
                            let pb = &points[b as usize];
                            let d2 = (pa.x - pb.x).powi(2)
                                + (pa.y - pb.y).powi(2)
                                + (pa.z - pb.z).powi(2);
                            if d2 <= tol2 {
                                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                                if ra != rb {
                                    parent[ra.max(rb) as usize] = ra.min(rb);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let mut size = vec![0u32; n];
    let mut root = vec![NONE; n];
    for i in 0..n {
        if use_point[i] && points[i].is_finite() {
            let r = find(&mut parent, i as u32);
            root[i] = r;
            size[r as usize] += 1;
        }
    }
    let mut id = vec![NONE; n];
    let mut next = 0u32;
    let mut labels = vec![NONE; n];
    for i in 0..n {
        let r = root[i];
        if r == NONE {
            continue;
        }
        let s = size[r as usize] as usize;
        if s < min_points || s > max_points {
            continue;
        }
        if id[r as usize] == NONE {
            id[r as usize] = next;
            next += 1;
        }
        labels[i] = id[r as usize];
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
