//! SegMap's voxelization of a segment for the 3D-CNN descriptors.
//!
//! Per segment: (1) yaw alignment by a 2-D PCA of the points' x, y: the major axis of
//! their covariance becomes +x. (2) The flip rule: the alignment is ambiguous up to a
//! half turn, so the segment is turned by π when the third central moment of the aligned
//! x is negative (when that moment is ~0, the aligned y's decides the same way); a segment
//! and any yawed copy of it give the same grid. (3) The aligned points' axis-aligned box is
//! centred in a grid of `nx × ny × nz` voxels of `voxel_m` (default 32 × 32 × 16 at
//! 0.1 m, i.e. a minimum extent of 3.2 × 3.2 × 1.6 m); a segment larger than that along an
//! axis is fitted into the grid by scaling that axis (voxels grow to extent / n). (4) A
//! voxel is 1.0 when a point falls in it, else 0.0. (5) The aligned extent in metres
//! (x, y, z) is the "scale" input beside the grid, so the network still sees the size of
//! segments that were shrunk to fit.
//!
//! Layout of the batch tensors (what the ONNX models take):
//! - `voxels`: `B × 1 × nz × ny × nx` f32, C order (index `((z · ny) + y) · nx + x`);
//! - `scales`: `B × 3` f32, metres ([`ScaleInputs::Extent`]), or `B × 5` f32
//!   ([`ScaleInputs::ExtentHeight`]): the extent, then the lowest and highest z of the
//!   segment in the input (sensor) frame, metres — the height above or below the sensor
//!   that the centring removes from the grid.
//!
//! Nothing allocates after [`Voxelizer::new`]: points are rotated on the fly twice (once
//! for the moments and the box, once to fill the grid).

use crate::cloud::Point;
use serde::{Deserialize, Serialize};

/// The grid of the shipped models.
pub const DEFAULT_GRID: VoxelGrid = VoxelGrid {
    nx: 32,
    ny: 32,
    nz: 16,
    voxel_m: 0.1,
};

/// Number of scale inputs per segment of [`ScaleInputs::Extent`] (the shipped models).
pub const SCALE_DIMS: usize = 3;

/// The most scale inputs per segment ([`ScaleInputs::ExtentHeight`]).
pub const MAX_SCALE_DIMS: usize = 5;

/// What a model's `scales` input holds per segment (its width).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScaleInputs {
    /// Aligned extent x, y, z in metres (width 3).
    Extent,
    /// The extent, then `z_min`, `z_max` of the segment in the sensor frame, metres
    /// (width 5).
    ExtentHeight,
}

impl ScaleInputs {
    /// Values per segment.
    pub fn width(self) -> usize {
        match self {
            Self::Extent => SCALE_DIMS,
            Self::ExtentHeight => MAX_SCALE_DIMS,
        }
    }

    /// The input of that width, if any.
    pub fn from_width(width: usize) -> Option<Self> {
        match width {
            SCALE_DIMS => Some(Self::Extent),
            MAX_SCALE_DIMS => Some(Self::ExtentHeight),
            _ => None,
        }
    }

    /// The names of its values, comma-separated: what the ONNX metadata key
    /// `oneshot.scales` of a model says.
    pub fn names(self) -> &'static str {
        match self {
            Self::Extent => "extent_x,extent_y,extent_z",
            Self::ExtentHeight => "extent_x,extent_y,extent_z,z_min_m,z_max_m",
        }
    }

    /// Writes the values of alignment `a` into `out` (exactly [`Self::width`] values, else
    /// a [`VoxelError::Buffer`]).
    pub fn fill(self, a: &Alignment, out: &mut [f32]) -> Result<(), VoxelError> {
        check_buffer("scales", out.len(), self.width(), 1)?;
        out[..SCALE_DIMS].copy_from_slice(&a.extent_m);
        if self == Self::ExtentHeight {
            out[SCALE_DIMS..].copy_from_slice(&a.z_range_m);
        }
        Ok(())
    }
}

/// Grid geometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoxelGrid {
    /// Voxels along the aligned x (major axis).
    pub nx: usize,
    /// Voxels along the aligned y.
    pub ny: usize,
    /// Voxels along z.
    pub nz: usize,
    /// Voxel edge for segments up to `n · voxel_m` along an axis.
    pub voxel_m: f32,
}

impl Default for VoxelGrid {
    fn default() -> Self {
        DEFAULT_GRID
    }
}

impl VoxelGrid {
    /// Voxels per segment.
    pub fn cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// The minimum extent (grid size at `voxel_m`), x, y, z in metres.
    pub fn min_extent_m(&self) -> [f32; 3] {
        [
            self.nx as f32 * self.voxel_m,
            self.ny as f32 * self.voxel_m,
            self.nz as f32 * self.voxel_m,
        ]
    }
}

/// Errors from voxelization.
#[derive(Debug, thiserror::Error)]
pub enum VoxelError {
    /// The grid is unusable.
    #[error("invalid voxel grid {nx}x{ny}x{nz} at {voxel_m} m: {why}")]
    Grid {
        /// Voxels along x.
        nx: usize,
        /// Voxels along y.
        ny: usize,
        /// Voxels along z.
        nz: usize,
        /// Voxel edge.
        voxel_m: f32,
        /// What is wrong.
        why: &'static str,
    },
    /// An output buffer has the wrong length.
    #[error("{what} buffer holds {got} values, {expected} needed for {segments} segments")]
    Buffer {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length needed.
        expected: usize,
        /// Segments in the batch.
        segments: usize,
    },
    /// A segment has no finite point.
    #[error("segment {index} has no finite point")]
    Empty {
        /// Its index in the batch.
        index: usize,
    },
}

/// `Ok` when buffer `what` holds exactly `expected` values (for `segments` segments), else
/// the [`VoxelError::Buffer`] that says so.
fn check_buffer(
    what: &'static str,
    got: usize,
    expected: usize,
    segments: usize,
) -> Result<(), VoxelError> {
    if got == expected {
        Ok(())
    } else {
        Err(VoxelError::Buffer {
            what,
            got,
            expected,
            segments,
        })
    }
}

/// The alignment found for one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// Yaw of the segment's major axis in the input frame (flip included), radians:
    /// aligned = R(−yaw) · (p − centre).
    pub yaw_rad: f32,
    /// Centre of the aligned box in the input frame (x, y) and z.
    pub centre: [f32; 3],
    /// Aligned extent, metres (the scale inputs).
    pub extent_m: [f32; 3],
    /// Lowest and highest z of the segment's points in the input frame, metres.
    pub z_range_m: [f32; 2],
    /// Finite points used.
    pub points: usize,
}

/// Voxelizes segments into batch tensors; see the module documentation.
#[derive(Debug, Clone)]
pub struct Voxelizer {
    grid: VoxelGrid,
}

impl Voxelizer {
    /// Checks the grid.
    pub fn new(grid: VoxelGrid) -> Result<Self, VoxelError> {
        let bad = |why| VoxelError::Grid {
            nx: grid.nx,
            ny: grid.ny,
            nz: grid.nz,
            voxel_m: grid.voxel_m,
            why,
        };
        if grid.nx == 0 || grid.ny == 0 || grid.nz == 0 {
            return Err(bad("every dimension must be > 0"));
        }
        if grid.nx.max(grid.ny).max(grid.nz) > 1024 {
            return Err(bad("at most 1024 voxels per axis"));
        }
        if !(grid.voxel_m.is_finite() && grid.voxel_m > 0.0) {
            return Err(bad("voxel_m must be finite and > 0"));
        }
        Ok(Self { grid })
    }

    /// The grid.
    pub fn grid(&self) -> &VoxelGrid {
        &self.grid
    }

    /// Finds the alignment of a segment (`None` when no point is finite).
    pub fn align(&self, points: &[Point]) -> Option<Alignment> {
        // Mean and covariance of x, y (f64: segments can be far from the sensor).
        let (mut n, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
        for p in points.iter().filter(|p| p.is_finite()) {
            n += 1;
            sx += p.x as f64;
            sy += p.y as f64;
        }
        if n == 0 {
            return None;
        }
        let (mx, my) = (sx / n as f64, sy / n as f64);
        let (mut cxx, mut cyy, mut cxy) = (0.0f64, 0.0f64, 0.0f64);
        for p in points.iter().filter(|p| p.is_finite()) {
            let (dx, dy) = (p.x as f64 - mx, p.y as f64 - my);
            cxx += dx * dx;
            cyy += dy * dy;
            cxy += dx * dy;
        }
        let mut yaw = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        // Third central moments of the aligned coordinates (the mean is unchanged by
        // the rotation, so the aligned mean is 0).
        let (s, c) = yaw.sin_cos();
        let (mut m3x, mut m3y, mut m2) = (0.0f64, 0.0f64, 0.0f64);
        for p in points.iter().filter(|p| p.is_finite()) {
            let (dx, dy) = (p.x as f64 - mx, p.y as f64 - my);
            let ax = c * dx + s * dy;
            let ay = -s * dx + c * dy;
            m3x += ax * ax * ax;
            m3y += ay * ay * ay;
            m2 += ax * ax + ay * ay;
        }
        // "~0" relative to the spread: |m3| below 1e-6 · n · σ³.
        let sigma = (m2 / n as f64).sqrt();
        let tiny = 1e-6 * n as f64 * sigma * sigma * sigma;
        let decide = if m3x.abs() > tiny { m3x } else { m3y };
        if decide < -tiny {
            yaw += std::f64::consts::PI;
        }
        let (s, c) = yaw.sin_cos();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points.iter().filter(|p| p.is_finite()) {
            let (dx, dy) = (p.x as f64 - mx, p.y as f64 - my);
            let a = [c * dx + s * dy, -s * dx + c * dy, p.z as f64];
            for k in 0..3 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(a[k]);
            }
        }
        let mid = [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ];
        // The aligned box's centre back in the input frame.
        let centre = [
            (mx + c * mid[0] - s * mid[1]) as f32,
            (my + s * mid[0] + c * mid[1]) as f32,
            mid[2] as f32,
        ];
        let wrapped = (yaw + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        Some(Alignment {
            yaw_rad: wrapped as f32,
            centre,
            extent_m: [
                (hi[0] - lo[0]) as f32,
                (hi[1] - lo[1]) as f32,
                (hi[2] - lo[2]) as f32,
            ],
            z_range_m: [lo[2] as f32, hi[2] as f32],
            points: n,
        })
    }

    /// Voxelizes one segment into `voxels` (`cells()` values, overwritten) and its
    /// scale into `scale`. `index` names the segment in errors.
    pub fn voxelize_into(
        &self,
        points: &[Point],
        index: usize,
        voxels: &mut [f32],
        scale: &mut [f32; SCALE_DIMS],
    ) -> Result<Alignment, VoxelError> {
        let g = &self.grid;
        check_buffer("voxels", voxels.len(), g.cells(), 1)?;
        let a = self.align(points).ok_or(VoxelError::Empty { index })?;
        voxels.fill(0.0);
        let n = [g.nx, g.ny, g.nz];
        let min_ext = g.min_extent_m();
        // Voxels per metre along each axis.
        let inv = [
            n[0] as f64 / a.extent_m[0].max(min_ext[0]) as f64,
            n[1] as f64 / a.extent_m[1].max(min_ext[1]) as f64,
            n[2] as f64 / a.extent_m[2].max(min_ext[2]) as f64,
        ];
        let (s, c) = (a.yaw_rad as f64).sin_cos();
        let (cx, cy, cz) = (a.centre[0] as f64, a.centre[1] as f64, a.centre[2] as f64);
        for p in points.iter().filter(|p| p.is_finite()) {
            let (dx, dy) = (p.x as f64 - cx, p.y as f64 - cy);
            let q = [c * dx + s * dy, -s * dx + c * dy, p.z as f64 - cz];
            let mut idx = [0usize; 3];
            for k in 0..3 {
                let f = (q[k] * inv[k] + 0.5 * n[k] as f64).floor();
                idx[k] = f.clamp(0.0, (n[k] - 1) as f64) as usize;
            }
            voxels[(idx[2] * g.ny + idx[1]) * g.nx + idx[0]] = 1.0;
        }
        *scale = a.extent_m;
        Ok(a)
    }

    /// Voxelizes a batch: segment `i` goes to `voxels[i · cells ..]` and
    /// `scales[3 i ..]`. Both buffers must hold exactly `segments.len()` entries.
    pub fn voxelize_batch(
        &self,
        segments: &[&[Point]],
        voxels: &mut [f32],
        scales: &mut [f32],
    ) -> Result<(), VoxelError> {
        self.voxelize_batch_with(segments, voxels, scales, ScaleInputs::Extent)
    }

    /// [`Self::voxelize_batch`] with `inputs.width()` scale values per segment
    /// (`scales[w i ..]`).
    pub fn voxelize_batch_with(
        &self,
        segments: &[&[Point]],
        voxels: &mut [f32],
        scales: &mut [f32],
        inputs: ScaleInputs,
    ) -> Result<(), VoxelError> {
        let w = inputs.width();
        let cells = self.grid.cells();
        let b = segments.len();
        check_buffer("voxels", voxels.len(), b * cells, b)?;
        check_buffer("scales", scales.len(), b * w, b)?;
        for (i, ((pts, vox), sc)) in segments
            .iter()
            .zip(voxels.chunks_exact_mut(cells))
            .zip(scales.chunks_exact_mut(w))
            .enumerate()
        {
            let mut s = [0.0f32; SCALE_DIMS];
            let a = self.voxelize_into(pts, i, vox, &mut s)?;
            inputs.fill(&a, sc)?;
        }
        Ok(())
    }
}

/// Packs a 0/1 grid into bits, least significant bit first (numpy's
/// `unpackbits(..., bitorder="little")`); `bits` must hold `ceil(voxels.len() / 8)` bytes.
pub fn pack_bits(voxels: &[f32], bits: &mut [u8]) -> Result<(), VoxelError> {
    let need = voxels.len().div_ceil(8);
    check_buffer("bits", bits.len(), need, 1)?;
    bits.fill(0);
    for (i, &v) in voxels.iter().enumerate() {
        if v > 0.5 {
            bits[i / 8] |= 1 << (i % 8);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn p(x: f32, y: f32, z: f32) -> Point {
        Point {
            x,
            y,
            z,
            intensity: 0.0,
        }
    }

    /// A solid lattice box centred at the origin, `sx × sy × sz` points at 5 cm whose
    /// outermost points sit 2.5 cm inside the box's faces.
    fn lattice_box(lx: f32, ly: f32, lz: f32) -> Vec<Point> {
        let mut v = Vec::new();
        let (nx, ny, nz) = (
            (lx / 0.05).round() as usize,
            (ly / 0.05).round() as usize,
            (lz / 0.05).round() as usize,
        );
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    v.push(p(
                        -lx / 2.0 + 0.025 + 0.05 * i as f32,
                        -ly / 2.0 + 0.025 + 0.05 * j as f32,
                        -lz / 2.0 + 0.025 + 0.05 * k as f32,
                    ));
                }
            }
        }
        v
    }

    fn transform(pts: &[Point], yaw: f32, t: [f32; 3]) -> Vec<Point> {
        let (s, c) = yaw.sin_cos();
        pts.iter()
            .map(|q| {
                p(
                    c * q.x - s * q.y + t[0],
                    s * q.x + c * q.y + t[1],
                    q.z + t[2],
                )
            })
            .collect()
    }

    fn grid_of(pts: &[Point]) -> (Vec<f32>, [f32; 3]) {
        let vz = Voxelizer::new(DEFAULT_GRID).expect("grid");
        let mut v = vec![0.0; DEFAULT_GRID.cells()];
        let mut s = [0.0; 3];
        vz.voxelize_into(pts, 0, &mut v, &mut s).expect("voxelize");
        (v, s)
    }

    fn occupied_range(v: &[f32]) -> ([usize; 3], [usize; 3], usize) {
        let g = DEFAULT_GRID;
        let mut lo = [usize::MAX; 3];
        let mut hi = [0; 3];
        let mut n = 0;
        for z in 0..g.nz {
            for y in 0..g.ny {
                for x in 0..g.nx {
                    if v[(z * g.ny + y) * g.nx + x] > 0.5 {
                        n += 1;
                        for (k, i) in [x, y, z].into_iter().enumerate() {
                            lo[k] = lo[k].min(i);
                            hi[k] = hi[k].max(i);
                        }
                    }
                }
            }
        }
        (lo, hi, n)
    }

    #[test]
    fn box_fills_the_expected_voxels() {
        // 2.0 × 1.0 × 0.8 m: points span ±0.975, ±0.475, ±0.375 → voxels 6..=25 in x,
        // 11..=20 in y, 4..=11 in z, every one of them occupied.
        let b = lattice_box(2.0, 1.0, 0.8);
        for (yaw, t) in [
            (0.0, [0.0; 3]),
            (0.6, [12.0, -7.0, -1.2]),
            (2.0, [-3.0, 40.0, 0.4]),
        ] {
            let (v, s) = grid_of(&transform(&b, yaw, t));
            let (lo, hi, n) = occupied_range(&v);
            assert_eq!(lo, [6, 11, 4], "yaw {yaw}");
            assert_eq!(hi, [25, 20, 11], "yaw {yaw}");
            assert_eq!(n, 20 * 10 * 8, "yaw {yaw}");
            assert!(
                (s[0] - 1.95).abs() < 1e-4 && (s[1] - 0.95).abs() < 1e-4,
                "{s:?}"
            );
            assert!((s[2] - 0.75).abs() < 1e-4, "{s:?}");
        }
    }

    #[test]
    fn height_inputs_are_the_z_range_in_the_input_frame() {
        // The 2.0 × 1.0 × 0.8 m lattice box spans z ±0.375 about its centre; moved to
        // z + 1.2 (yawed, shifted): z_min 0.825, z_max 1.575; the grid is unchanged.
        let b = lattice_box(2.0, 1.0, 0.8);
        let moved = transform(&b, 0.6, [12.0, -7.0, 1.2]);
        let vz = Voxelizer::new(DEFAULT_GRID).expect("grid");
        let cells = DEFAULT_GRID.cells();
        let mut vox = vec![0.0; 2 * cells];
        let mut sc = vec![0.0; 10];
        vz.voxelize_batch_with(&[&b, &moved], &mut vox, &mut sc, ScaleInputs::ExtentHeight)
            .expect("batch");
        let want = [
            [1.95, 0.95, 0.75, -0.375, 0.375],
            [1.95, 0.95, 0.75, 0.825, 1.575],
        ];
        for (got, want) in sc.chunks_exact(5).zip(want) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-4, "{got:?} vs {want:?}");
            }
        }
        assert_eq!(vox[..cells], vox[cells..]);
        // Width 3 is the extent only, as before; a wrong width is an error.
        let mut sc3 = vec![0.0; 6];
        vz.voxelize_batch(&[&b, &moved], &mut vox, &mut sc3)
            .expect("batch");
        assert_eq!(sc3[..3], sc[..3]);
        assert_eq!(sc3[3..], sc[5..8]);
        assert!(matches!(
            vz.voxelize_batch_with(&[&b, &moved], &mut vox, &mut sc3, ScaleInputs::ExtentHeight),
            Err(VoxelError::Buffer {
                what: "scales",
                expected: 10,
                ..
            })
        ));
        assert_eq!(ScaleInputs::from_width(5), Some(ScaleInputs::ExtentHeight));
        assert_eq!(ScaleInputs::from_width(3), Some(ScaleInputs::Extent));
        assert_eq!(ScaleInputs::from_width(4), None);
        assert_eq!(ScaleInputs::ExtentHeight.names().split(',').count(), 5);
    }

    #[test]
    fn large_segment_is_scaled_to_fit() {
        // 6.4 m along x: extent 6.35 m → 32 voxels of ~0.198 m, all of x occupied; y and
        // z stay at 0.1 m.
        let b = lattice_box(6.4, 1.0, 0.8);
        let (v, s) = grid_of(&transform(&b, 1.0, [5.0, 5.0, 0.0]));
        let (lo, hi, n) = occupied_range(&v);
        assert_eq!((lo[0], hi[0]), (0, 31));
        assert_eq!((lo[1], hi[1]), (11, 20));
        assert_eq!(n, 32 * 10 * 8);
        assert!((s[0] - 6.35).abs() < 1e-3);
        // A tall segment (3.2 m in z) is squeezed into 16 layers.
        let (v, _) = grid_of(&lattice_box(1.0, 0.5, 3.2));
        let (lo, hi, _) = occupied_range(&v);
        assert_eq!((lo[2], hi[2]), (0, 15));
    }

    /// A bar along one axis with a block at one end, random points (no lattice ties).
    fn asymmetric(seed: u64) -> Vec<Point> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let mut v = Vec::new();
        for _ in 0..400 {
            v.push(p(
                r.random_range(-1.0..1.0),
                r.random_range(-0.1..0.1),
                r.random_range(0.0..0.3),
            ));
        }
        for _ in 0..300 {
            v.push(p(
                r.random_range(0.6..1.0),
                r.random_range(-0.3..0.3),
                r.random_range(0.0..1.0),
            ));
        }
        v
    }

    #[test]
    fn yaw_gives_the_same_grid_and_flip_is_deterministic() {
        let a = asymmetric(3);
        let (v0, s0) = grid_of(&a);
        let mut differ_max = 0;
        for k in 0..12 {
            let yaw = -3.0 + 0.55 * k as f32;
            let (v, s) = grid_of(&transform(&a, yaw, [20.0, -4.0, 0.0]));
            let differ = v0.iter().zip(&v).filter(|(a, b)| a != b).count();
            differ_max = differ_max.max(differ);
            for k in 0..3 {
                assert!((s[k] - s0[k]).abs() < 1e-3, "yaw {yaw}: {s:?} vs {s0:?}");
            }
        }
        // Rotation error (~1e-6 m) may move a point that sits on a voxel face.
        assert!(differ_max <= 2, "{differ_max} voxels differ");
        // The flip rule: the block (heavy end) is the side the third moment does not
        // point to; it lands in the low-x half of the grid.
        let g = DEFAULT_GRID;
        let tall = |x0: usize, x1: usize| {
            (x0..x1)
                .map(|x| {
                    (8..g.nz)
                        .filter(|&z| (0..g.ny).any(|y| v0[(z * g.ny + y) * g.nx + x] > 0.5))
                        .count()
                })
                .sum::<usize>()
        };
        assert!(
            tall(0, 16) > 0 && tall(16, 32) == 0,
            "{} {}",
            tall(0, 16),
            tall(16, 32)
        );
    }

    #[test]
    fn batch_layout_and_errors() {
        let vz = Voxelizer::new(DEFAULT_GRID).expect("grid");
        let a = lattice_box(2.0, 1.0, 0.8);
        let b = lattice_box(1.0, 0.5, 0.4);
        let cells = DEFAULT_GRID.cells();
        let mut vox = vec![7.0; 2 * cells];
        let mut sc = vec![0.0; 6];
        vz.voxelize_batch(&[&a, &b], &mut vox, &mut sc)
            .expect("batch");
        assert_eq!(vox[..cells], grid_of(&a).0[..]);
        assert_eq!(vox[cells..], grid_of(&b).0[..]);
        assert!((sc[3] - 0.95).abs() < 1e-4);
        assert!(vz.voxelize_batch(&[&a], &mut vox, &mut sc).is_err());
        let nan = [p(f32::NAN, 0.0, 0.0)];
        assert!(matches!(
            vz.voxelize_batch(&[&a, &nan], &mut vox, &mut sc),
            Err(VoxelError::Empty { index: 1 })
        ));
        assert!(
            Voxelizer::new(VoxelGrid {
                voxel_m: 0.0,
                ..DEFAULT_GRID
            })
            .is_err()
        );
        let mut bits = vec![0u8; cells / 8];
        pack_bits(&vox[..cells], &mut bits).expect("pack");
        let ones: u32 = bits.iter().map(|b| b.count_ones()).sum();
        assert_eq!(ones, 1600);
        // Voxel (x 6, y 11, z 4) is the first occupied one: bit index (4·32 + 11)·32 + 6.
        let i = (4 * 32 + 11) * 32 + 6;
        assert_eq!(bits[i / 8] >> (i % 8) & 1, 1);
        assert_eq!(bits[(i - 1) / 8] >> ((i - 1) % 8) & 1, 0);
    }
}
