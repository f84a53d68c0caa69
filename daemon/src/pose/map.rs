//! The map's point cloud for ICP: voxel-downsampled points (map frame) with normals from a
//! local PCA of their neighbours, in a 3-D k-d tree (`kiddo`) for nearest-neighbour lookups.

use super::PoseError;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;
use std::num::NonZeroUsize;

/// How a [`PointMap`] is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMapConfig {
    /// Voxel edge for downsampling: one point (the centroid of its points) per voxel, metres.
    pub voxel_m: f32,
    /// Neighbours (including the point itself) used for a point's normal.
    pub normal_neighbours: usize,
    /// Neighbours farther than this are not used for normals, metres.
    pub normal_radius_m: f32,
    /// Points with fewer neighbours within the radius get no normal and are dropped.
    pub min_normal_neighbours: usize,
}

impl Default for PointMapConfig {
    fn default() -> Self {
        PointMapConfig {
            voxel_m: 0.2,
            normal_neighbours: 12,
            normal_radius_m: 1.0,
            min_normal_neighbours: 6,
        }
    }
}

/// Map-frame points with unit normals and a k-d tree over the points.
pub struct PointMap {
    points: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    tree: ImmutableKdTree<f32, 3>,
    occupied: Occupancy,
}

/// Edge of the [`Occupancy`] cells, metres: a lookup within less than this distance can be
/// answered "none" from the cells alone (ICP's largest correspondence distance is 2 m).
pub const OCCUPANCY_CELL_M: f32 = 2.5;
/// Most cells of the [`Occupancy`] grid (8 MiB of bits); a larger map's extent gets the
/// bounding box test only.
const OCCUPANCY_MAX_CELLS: u64 = 1 << 26;

/// Which [`OCCUPANCY_CELL_M`] cells of the horizontal plane lie within one cell of a map
/// point, and the points' bounding box. A k-d tree query from far outside the points
/// (a wrong clique's pose, off the map's structure) visits a large share of the tree's
/// leaves, because every point is about equally far: tens of milliseconds per ICP
/// iteration on a 2.6 M-point map. A query point in a cell this marks empty has no map
/// point within one cell edge, so lookups within that distance skip the tree.
#[derive(Debug, Clone)]
struct Occupancy {
    min: [f32; 3],
    max: [f32; 3],
    /// Cells along x and y; 0 when the extent has more than [`OCCUPANCY_MAX_CELLS`].
    nx: usize,
    ny: usize,
    bits: Vec<u64>,
}

impl Occupancy {
    fn build(points: &[[f32; 3]]) -> Self {
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        // One cell of margin on each side holds the dilation.
        let cells = |a: usize| ((max[a] - min[a]) / OCCUPANCY_CELL_M) as u64 + 3;
        let (nx, ny) = (cells(0), cells(1));
        let mut occ = Occupancy {
            min,
            max,
            nx: 0,
            ny: 0,
            bits: Vec::new(),
        };
        if points.is_empty() || nx.saturating_mul(ny) > OCCUPANCY_MAX_CELLS {
            return occ;
        }
        let (nx, ny) = (nx as usize, ny as usize);
        occ.nx = nx;
        occ.ny = ny;
        occ.bits = vec![0u64; (nx * ny).div_ceil(64)];
        for p in points {
            let (cx, cy) = occ.cell(p);
            for y in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                for x in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                    let i = y * nx + x;
                    occ.bits[i / 64] |= 1 << (i % 64);
                }
            }
        }
        occ
    }

    /// The cell of a point inside the grid (one cell of margin around the bounding box).
    fn cell(&self, p: &[f32; 3]) -> (usize, usize) {
        let c = |a: usize| ((p[a] - self.min[a]) / OCCUPANCY_CELL_M) as usize + 1;
        (c(0), c(1))
    }

    /// False only when no map point can lie within `sqrt(max_sq)` of `p`: `p` is farther
    /// than that from the bounding box, or `max_sq` is below one cell edge squared and no
    /// point lies in `p`'s cell or the eight around it (every other point is at least one
    /// cell edge away horizontally).
    fn may_have_within(&self, p: &[f32; 3], max_sq: f32) -> bool {
        // Squared distance from the bounding box.
        let d_sq: f32 = (0..3)
            .map(|a| {
                let d = (self.min[a] - p[a]).max(p[a] - self.max[a]).max(0.0);
                d * d
            })
            .sum();
        if d_sq > max_sq {
            return false;
        }
        if self.nx == 0 || max_sq >= OCCUPANCY_CELL_M * OCCUPANCY_CELL_M {
            return true;
        }
        // Inside the box grown by at most one cell edge: the cell is on the grid.
        let (cx, cy) = self.cell(p);
        if cx >= self.nx || cy >= self.ny {
            return true;
        }
        let i = cy * self.nx + cx;
        self.bits[i / 64] & (1 << (i % 64)) != 0
    }
}

impl std::fmt::Debug for PointMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointMap")
            .field("points", &self.points.len())
            .finish()
    }
}

fn voxel_key(p: &[f32; 3], inv: f32) -> [i32; 3] {
    [
        (p[0] * inv).floor() as i32,
        (p[1] * inv).floor() as i32,
        (p[2] * inv).floor() as i32,
    ]
}

fn build_tree(points: &[[f32; 3]]) -> Result<ImmutableKdTree<f32, 3>, PoseError> {
    ImmutableKdTree::new_from_slice(points).map_err(|e| PoseError::Map {
        why: format!("k-d tree over {} points: {e:?}", points.len()),
    })
}

impl PointMap {
    /// Builds the map from map-frame points (non-finite ones are skipped): voxel
    /// downsampling, then a normal per voxel point from the PCA of its
    /// `normal_neighbours` nearest voxel points within `normal_radius_m` (the eigenvector
    /// of the smallest eigenvalue). Points without enough neighbours are dropped.
    pub fn build(
        points: impl IntoIterator<Item = [f32; 3]>,
        config: &PointMapConfig,
    ) -> Result<Self, PoseError> {
        if !config.voxel_m.is_finite() || config.voxel_m <= 0.0 {
            return Err(PoseError::Map {
                why: format!("voxel size {} m must be positive", config.voxel_m),
            });
        }
        let inv = 1.0 / config.voxel_m;
        let mut voxels: HashMap<[i32; 3], ([f64; 3], u32)> = HashMap::new();
        for p in points {
            if !p.iter().all(|c| c.is_finite()) {
                continue;
            }
            let e = voxels.entry(voxel_key(&p, inv)).or_insert(([0.0; 3], 0));
            for (sum, c) in e.0.iter_mut().zip(p) {
                *sum += f64::from(c);
            }
            e.1 += 1;
        }
        let mut cells: Vec<([i32; 3], [f32; 3])> = voxels
            .into_iter()
            .map(|(key, (s, n))| {
                let n = f64::from(n);
                (
                    key,
                    [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32],
                )
            })
            .collect();
        // Deterministic order, independent of the hash.
        cells.sort_unstable_by_key(|c| c.0);
        let centroids: Vec<[f32; 3]> = cells.into_iter().map(|c| c.1).collect();
        if centroids.len() < config.min_normal_neighbours.max(3) {
            return Err(PoseError::Map {
                why: format!("{} voxel points are too few", centroids.len()),
            });
        }
        let tree = build_tree(&centroids)?;
        let k = NonZeroUsize::new(config.normal_neighbours.max(3)).unwrap_or(NonZeroUsize::MIN);
        let radius_sq = config.normal_radius_m * config.normal_radius_m;
        let mut points = Vec::with_capacity(centroids.len());
        let mut normals = Vec::with_capacity(centroids.len());
        for p in &centroids {
            let neighbours = tree
                .query(p)
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .within(radius_sq)
                .execute();
            if neighbours.len() < config.min_normal_neighbours.max(3) {
                continue;
            }
            let mut mean = Vector3::<f64>::zeros();
            for nb in &neighbours {
                let q = centroids[nb.item as usize];
                mean += Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
            }
            mean /= neighbours.len() as f64;
            let mut cov = Matrix3::<f64>::zeros();
            for nb in &neighbours {
                let q = centroids[nb.item as usize];
                let d = Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2])) - mean;
                cov += d * d.transpose();
            }
            let eig = cov.symmetric_eigen();
            let (i_min, _) =
                eig.eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |best, (i, &l)| if l < best.1 { (i, l) } else { best },
                    );
            let n = eig.eigenvectors.column(i_min);
            let norm = n.norm();
            if norm.is_nan() || norm <= 0.0 || !n.iter().all(|c| c.is_finite()) {
                continue;
            }
            points.push(*p);
            normals.push([
                (n[0] / norm) as f32,
                (n[1] / norm) as f32,
                (n[2] / norm) as f32,
            ]);
        }
        Self::from_parts(points, normals)
    }

    /// A map from points and their unit normals as stored (e.g. in a map file); builds
    /// the k-d tree.
    pub fn from_parts(points: Vec<[f32; 3]>, normals: Vec<[f32; 3]>) -> Result<Self, PoseError> {
        if points.len() != normals.len() {
            return Err(PoseError::Map {
                why: format!("{} points but {} normals", points.len(), normals.len()),
            });
        }
        if points.len() < 6 {
            return Err(PoseError::Map {
                why: format!("{} points with normals are too few for ICP", points.len()),
            });
        }
        for (i, (p, n)) in points.iter().zip(&normals).enumerate() {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if !p.iter().all(|c| c.is_finite()) || len.is_nan() || (len - 1.0).abs() >= 1e-3 {
                return Err(PoseError::Map {
                    why: format!("point {i} is not finite or its normal is not a unit vector"),
                });
            }
        }
        let tree = build_tree(&points)?;
        let occupied = Occupancy::build(&points);
        Ok(PointMap {
            points,
            normals,
            tree,
            occupied,
        })
    }

    /// The points, map frame, metres.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// Unit normals, one per point (sign arbitrary).
    pub fn normals(&self) -> &[[f32; 3]] {
        &self.normals
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the map has no points (never, for a built map).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest map point to `p`: its index and squared distance. Allocation-free.
    pub fn nearest(&self, p: &[f32; 3]) -> (usize, f32) {
        let nn = self
            .tree
            .query(p)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        (nn.item as usize, nn.distance)
    }

    /// The nearest map point to `p` when it lies within `sqrt(max_sq)`: its index and
    /// squared distance; `None` otherwise. Points off the map's structure are answered
    /// from a coarse occupancy grid without a tree query. Allocation-free.
    pub fn nearest_within(&self, p: &[f32; 3], max_sq: f32) -> Option<(usize, f32)> {
        if !self.occupied.may_have_within(p, max_sq) {
            return None;
        }
        let (i, d_sq) = self.nearest(p);
        (d_sq <= max_sq).then_some((i, d_sq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsamples_to_voxels_and_finds_plane_normals() {
        // A dense 10 m × 10 m floor at z = 1 (2 cm grid) and a wall x = 3.
        let mut pts = Vec::new();
        for i in 0..500 {
            for j in 0..500 {
                pts.push([i as f32 * 0.02 - 5.0, j as f32 * 0.02 - 5.0, 1.0]);
            }
        }
        for i in 0..100 {
            for j in 0..150 {
                pts.push([3.0, i as f32 * 0.02 - 1.0, 1.5 + j as f32 * 0.02]);
            }
        }
        let map = PointMap::build(pts, &PointMapConfig::default()).expect("map");
        // 50×50 floor voxels plus 10 (y) × 16 (z from 1.5 to 4.48 m) wall voxels, each
        // with enough neighbours for a normal.
        assert_eq!(map.len(), 2500 + 160);
        for (p, n) in map.points().iter().zip(map.normals()) {
            if (p[2] - 1.0).abs() < 1e-4 && (p[0] - 3.0).abs() > 0.5 {
                assert!(n[2].abs() > 0.999, "floor normal {n:?} at {p:?}");
            }
            if (p[0] - 3.0).abs() < 1e-4 && p[2] > 2.0 {
                assert!(n[0].abs() > 0.999, "wall normal {n:?} at {p:?}");
            }
        }
        let (i, d2) = map.nearest(&[0.05, 0.05, 1.3]);
        assert!((d2 - 0.09).abs() < 0.02, "{d2}");
        assert!((map.points()[i][2] - 1.0).abs() < 1e-4);
    }

    #[test]
    fn bad_input_is_refused() {
        assert!(matches!(
            PointMap::build([[0.0, 0.0, 0.0]], &PointMapConfig::default()),
            Err(PoseError::Map { .. })
        ));
        let cfg = PointMapConfig {
            voxel_m: 0.0,
            ..PointMapConfig::default()
        };
        assert!(PointMap::build([[0.0; 3]; 10], &cfg).is_err());
        assert!(PointMap::from_parts(vec![[0.0; 3]; 6], vec![[0.0; 3]; 6]).is_err());
        assert!(PointMap::from_parts(vec![[0.0; 3]; 6], vec![[0.0, 0.0, 1.0]; 5]).is_err());
    }

    #[test]
    fn nearest_within_agrees_with_brute_force_on_and_off_the_structure() {
        use rand::{Rng, SeedableRng};
        // Two patches 40 m apart: the space between them lies inside the bounding box but
        // far from every point; queries also go far outside it, and one is NaN.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut points = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                points.push([
                    i as f32 * 0.1,
                    j as f32 * 0.1,
                    rng.random_range(-0.05..0.05),
                ]);
                points.push([40.0 + i as f32 * 0.1, j as f32 * 0.1, 2.0]);
            }
        }
        let map =
            PointMap::from_parts(points.clone(), vec![[0.0, 0.0, 1.0]; points.len()]).expect("map");
        let mut skipped = 0;
        for q in 0..4000 {
            let p = if q == 0 {
                [f32::NAN, 0.0, 0.0]
            } else {
                [
                    rng.random_range(-30.0..80.0),
                    rng.random_range(-20.0..30.0),
                    rng.random_range(-3.0..5.0),
                ]
            };
            for max_m in [0.3f32, 1.0, 2.0, 2.49, 3.0] {
                let max_sq = max_m * max_m;
                let truth = points
                    .iter()
                    .map(|m| (0..3).map(|a| (m[a] - p[a]) * (m[a] - p[a])).sum::<f32>())
                    .fold(f32::INFINITY, f32::min);
                let got = map.nearest_within(&p, max_sq);
                if truth <= max_sq {
                    let (i, d_sq) = got.unwrap_or_else(|| panic!("{p:?} within {max_m}: none"));
                    assert!((d_sq - truth).abs() <= 1e-4, "{p:?}: {d_sq} vs {truth}");
                    assert!(i < points.len());
                } else {
                    assert!(
                        got.is_none(),
                        "{p:?} within {max_m}: {got:?}, truth {truth}"
                    );
                }
                skipped += usize::from(!map.occupied.may_have_within(&p, max_sq));
            }
        }
        // Most queries lie off the patches and are answered without the tree.
        assert!(skipped > 15_000, "{skipped}");
    }
}
