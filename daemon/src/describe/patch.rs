//! Camera patches of segments: the image half of the fused LiDAR–vision descriptor.
//!
//! A segment's points (LiDAR frame) are projected into the synchronised camera image with
//! `M = P2 · Tr` (`Tr` = `T_cam0_lidar`, KITTI `calib.txt`). A segment is out of view when
//! fewer than [`PatchConfig::min_in_image`] of its points land in front of the camera and
//! inside the image; otherwise the bounding box of its in-image pixels, made square around
//! its centre and grown by [`PatchConfig::margin`] on every side (at least
//! [`PatchConfig::min_side_px`]), is resampled bilinearly to `size × size` pixels (the
//! paper: 140 × 140). Pixels of the box outside the image are black.
//!
//! Everything is written into caller-provided buffers: [`PatchExtractor::extract`] writes
//! an RGB `u8` patch (row-major, `size × size × 3`); [`patch_to_chw`] converts it into a
//! model's `3 × size × size` `f32` input (values 0–255; the network normalises).
//! No allocation per segment.

use crate::cloud::Point;
use image::RgbImage;
use nalgebra::{Matrix3x4, Matrix4};

/// Errors of patch extraction.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PatchError {
    /// A configuration value is out of range.
    #[error("patch config: {0}")]
    Config(String),
    /// The output buffer has the wrong size.
    #[error("patch buffer holds {got} values, a {size}x{size} patch needs {needed}")]
    Buffer {
        /// Values in the buffer.
        got: usize,
        /// Values needed.
        needed: usize,
        /// Patch side, pixels.
        size: usize,
    },
    /// The image is not the size the camera was calibrated for.
    #[error("image is {got_w}x{got_h}, the camera is {want_w}x{want_h}")]
    ImageSize {
        /// Image width.
        got_w: u32,
        /// Image height.
        got_h: u32,
        /// Camera width.
        want_w: u32,
        /// Camera height.
        want_h: u32,
    },
}

/// A calibrated camera: image size and the LiDAR → pixel projection.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `P2 · Tr`: LiDAR-frame homogeneous point → homogeneous pixel (u·w, v·w, w).
    pub m_pixel_lidar: Matrix3x4<f64>,
}

impl CameraModel {
    /// From a projection matrix `P` (rectified camera-0 coordinates → pixels) and
    /// `T_cam0_lidar` (KITTI `Tr`).
    pub fn new(width: u32, height: u32, p: &Matrix3x4<f64>, t_cam0_lidar: &Matrix4<f64>) -> Self {
        Self {
            width,
            height,
            m_pixel_lidar: p * t_cam0_lidar,
        }
    }

    /// Pixel coordinates `(u, v)` (u right, v down; pixel (0, 0) spans 0..1) of a LiDAR
    /// point, when it is at least `min_depth_m` in front of the camera.
    #[inline]
    pub fn project(&self, p: &Point, min_depth_m: f64) -> Option<(f64, f64)> {
        let m = &self.m_pixel_lidar;
        let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
        let w = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)] * z + m[(2, 3)];
        if w.is_nan() || w < min_depth_m {
            return None;
        }
        let u = m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)] * z + m[(0, 3)];
        let v = m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)] * z + m[(1, 3)];
        Some((u / w, v / w))
    }
}

/// How patches are cut.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PatchConfig {
    /// Side of the output patch, pixels.
    pub size: usize,
    /// Margin added on each side of the square box, as a share of its side.
    pub margin: f32,
    /// Smallest side of the box before resampling, pixels.
    pub min_side_px: f32,
    /// Share of a segment's points that must project into the image.
    pub min_in_image: f32,
    /// Points closer than this to the camera plane do not project.
    pub min_depth_m: f32,
}

impl Default for PatchConfig {
    fn default() -> Self {
        Self {
            size: 64,
            margin: 0.15,
            min_side_px: 16.0,
            min_in_image: 0.5,
            min_depth_m: 0.5,
        }
    }
}

/// The image box a patch was cut from, pixels (`u0 <= u < u1`, `v0 <= v < v1`; may
/// extend beyond the image).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchBox {
    /// Left edge.
    pub u0: f32,
    /// Top edge.
    pub v0: f32,
    /// Side length (the box is square).
    pub side: f32,
    /// Share of the segment's points inside the image.
    pub in_image: f32,
}

/// Cuts segment patches out of one camera's images.
#[derive(Debug, Clone)]
pub struct PatchExtractor {
    camera: CameraModel,
    cfg: PatchConfig,
}

impl PatchExtractor {
    /// Checks the configuration.
    pub fn new(camera: CameraModel, cfg: PatchConfig) -> Result<Self, PatchError> {
        if cfg.size == 0 || cfg.size > MAX_PATCH_SIZE {
            return Err(PatchError::Config(format!(
                "size {} (1..={MAX_PATCH_SIZE} pixels)",
                cfg.size
            )));
        }
        if !(cfg.margin >= 0.0 && cfg.margin <= 2.0) {
            return Err(PatchError::Config(format!("margin {} (0..=2)", cfg.margin)));
        }
        if !(cfg.min_in_image > 0.0 && cfg.min_in_image <= 1.0) {
            return Err(PatchError::Config(format!(
                "min_in_image {} (0 < share <= 1)",
                cfg.min_in_image
            )));
        }
        if !(cfg.min_side_px >= 1.0 && cfg.min_side_px.is_finite()) {
            return Err(PatchError::Config(format!(
                "min_side_px {} (>= 1)",
                cfg.min_side_px
            )));
        }
        if !(cfg.min_depth_m >= 0.0 && cfg.min_depth_m.is_finite()) {
            return Err(PatchError::Config(format!(
                "min_depth_m {} (>= 0)",
                cfg.min_depth_m
            )));
        }
        if camera.width == 0 || camera.height == 0 {
            return Err(PatchError::Config("camera image of size 0".into()));
        }
        Ok(Self { camera, cfg })
    }

    /// The configuration.
    pub fn config(&self) -> &PatchConfig {
        &self.cfg
    }

    /// The camera.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// `u8` values of one patch (`size × size × 3`).
    pub fn patch_len(&self) -> usize {
        self.cfg.size * self.cfg.size * 3
    }

    /// The square box of a segment in the image, or `None` when it is out of view.
    pub fn patch_box(&self, points: &[Point]) -> Option<PatchBox> {
        let (w, h) = (self.camera.width as f64, self.camera.height as f64);
        let (mut u_min, mut u_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut v_min, mut v_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut inside = 0usize;
        let mut total = 0usize;
        for p in points {
            if !p.is_finite() {
                continue;
            }
            total += 1;
            let Some((u, v)) = self.camera.project(p, self.cfg.min_depth_m as f64) else {
                continue;
            };
            if (0.0..w).contains(&u) && (0.0..h).contains(&v) {
                inside += 1;
                u_min = u_min.min(u);
                u_max = u_max.max(u);
                v_min = v_min.min(v);
                v_max = v_max.max(v);
            }
        }
        if total == 0 || inside == 0 {
            return None;
        }
        let share = inside as f32 / total as f32;
        if share < self.cfg.min_in_image {
            return None;
        }
        let side = ((u_max - u_min).max(v_max - v_min) as f32 * (1.0 + 2.0 * self.cfg.margin))
            .max(self.cfg.min_side_px);
        let cu = (0.5 * (u_min + u_max)) as f32;
        let cv = (0.5 * (v_min + v_max)) as f32;
        Some(PatchBox {
            u0: cu - 0.5 * side,
            v0: cv - 0.5 * side,
            side,
            in_image: share,
        })
    }

    /// Cuts the patch of a segment into `out` (`size × size × 3` RGB, row-major).
    /// `Ok(None)` (and `out` untouched) when the segment is out of view.
    pub fn extract(
        &self,
        image: &RgbImage,
        points: &[Point],
        out: &mut [u8],
    ) -> Result<Option<PatchBox>, PatchError> {
        self.check(image, out)?;
        let Some(b) = self.patch_box(points) else {
            return Ok(None);
        };
        self.resample(image, &b, out);
        Ok(Some(b))
    }

    /// Resamples the box `b` of `image` into `out` (checked sizes).
    pub fn extract_box(
        &self,
        image: &RgbImage,
        b: &PatchBox,
        out: &mut [u8],
    ) -> Result<(), PatchError> {
        self.check(image, out)?;
        self.resample(image, b, out);
        Ok(())
    }

    fn check(&self, image: &RgbImage, out: &[u8]) -> Result<(), PatchError> {
        if image.width() != self.camera.width || image.height() != self.camera.height {
            return Err(PatchError::ImageSize {
                got_w: image.width(),
                got_h: image.height(),
                want_w: self.camera.width,
                want_h: self.camera.height,
            });
        }
        if out.len() != self.patch_len() {
            return Err(PatchError::Buffer {
                got: out.len(),
                needed: self.patch_len(),
                size: self.cfg.size,
            });
        }
        Ok(())
    }

    /// Bilinear resampling at the centres of the output pixels; outside the image: black.
    /// The sample columns (left tap, weight, all taps inside) are computed once per patch,
    /// not per pixel, and rounding avoids `f32::round` (a libm call on baseline x86-64):
    /// the same values as the plain per-pixel form, bit for bit (a test compares them).
    fn resample(&self, image: &RgbImage, b: &PatchBox, out: &mut [u8]) {
        let n = self.cfg.size;
        let (w, h) = (image.width() as i64, image.height() as i64);
        let raw = image.as_raw();
        let step = b.side / n as f32;
        // `PatchExtractor::new` bounds `size` by MAX_PATCH_SIZE.
        let mut col_x0 = [0i64; MAX_PATCH_SIZE];
        let mut col_fx = [0f32; MAX_PATCH_SIZE];
        for c in 0..n {
            // Continuous image coordinate of the sample, minus 0.5: pixel centres at k + 0.5.
            let x = b.u0 + (c as f32 + 0.5) * step - 0.5;
            let x0f = x.floor();
            col_fx[c] = x - x0f;
            col_x0[c] = x0f as i64;
        }
        let row_stride = (w * 3) as usize;
        for r in 0..n {
            let y = b.v0 + (r as f32 + 0.5) * step - 0.5;
            let y0f = y.floor();
            let fy = y - y0f;
            let y0 = y0f as i64;
            let row_inside = y0 >= 0 && y0 + 1 < h;
            let out_row = &mut out[r * n * 3..(r + 1) * n * 3];
            for ((o, &x0), &fx) in out_row
                .chunks_exact_mut(3)
                .zip(&col_x0[..n])
                .zip(&col_fx[..n])
            {
                let (p00, p10, p01, p11) = if row_inside && x0 >= 0 && x0 + 1 < w {
                    // Fast path: all four taps inside.
                    let i = ((y0 * w + x0) * 3) as usize;
                    let j = i + row_stride;
                    let g = |k: usize| [raw[k] as f32, raw[k + 1] as f32, raw[k + 2] as f32];
                    (g(i), g(i + 3), g(j), g(j + 3))
                } else {
                    (
                        tap(raw, w, h, x0, y0),
                        tap(raw, w, h, x0 + 1, y0),
                        tap(raw, w, h, x0, y0 + 1),
                        tap(raw, w, h, x0 + 1, y0 + 1),
                    )
                };
                for ch in 0..3 {
                    let top = p00[ch] + (p10[ch] - p00[ch]) * fx;
                    let bot = p01[ch] + (p11[ch] - p01[ch]) * fx;
                    o[ch] = round_to_u8(top + (bot - top) * fy);
                }
            }
        }
    }
}

/// RGB of pixel `(x, y)` of an RGB8 image `w × h` as `f32`; black outside the image.
#[inline]
fn tap(raw: &[u8], w: i64, h: i64, x: i64, y: i64) -> [f32; 3] {
    if x < 0 || y < 0 || x >= w || y >= h {
        [0.0; 3]
    } else {
        let i = ((y * w + x) * 3) as usize;
        [raw[i] as f32, raw[i + 1] as f32, raw[i + 2] as f32]
    }
}

/// Largest patch side, pixels.
pub const MAX_PATCH_SIZE: usize = 1024;

/// `v.round().clamp(0.0, 255.0) as u8` without the libm call: for `v >= 0`, `v - trunc(v)`
/// is exact, so comparing it with 0.5 rounds half away from zero as `round` does.
#[inline]
fn round_to_u8(v: f32) -> u8 {
    if v <= 0.0 {
        return 0;
    }
    let t = v as i32;
    let r = t + i32::from(v - t as f32 >= 0.5);
    r.min(255) as u8
}

/// Converts an RGB `u8` patch (`size × size × 3`) into the model's planar input
/// (`3 × size × size` `f32`, values 0–255). Both lengths must match.
pub fn patch_to_chw(patch: &[u8], out: &mut [f32]) -> Result<(), PatchError> {
    if out.len() != patch.len() || !patch.len().is_multiple_of(3) {
        return Err(PatchError::Buffer {
            got: out.len(),
            needed: patch.len(),
            size: ((patch.len() / 3) as f64).sqrt() as usize,
        });
    }
    let plane = patch.len() / 3;
    for (i, px) in patch.chunks_exact(3).enumerate() {
        out[i] = px[0] as f32;
        out[plane + i] = px[1] as f32;
        out[2 * plane + i] = px[2] as f32;
    }
    Ok(())
}

/// Magic of a patch sidecar file.
pub const PATCH_MAGIC: &[u8; 8] = b"OSPATCH1";

/// Camera patches of the segments of an `OSSEGS01` file, in its order (the sidecar that
/// `oneshot dataset segments --patches` writes).
///
/// # File format (`OSPATCH1`, little-endian)
/// | bytes | content |
/// |---|---|
/// | 8 | magic `OSPATCH1` |
/// | 4 | `u32` length `H` of the JSON header |
/// | H | JSON header: `size` S, `count` N (segments), `in_view` M |
/// | N | `u8` 1 when segment i is in the camera's view |
/// | 16 N | `f32` N × 4: box `u0`, `v0`, `side` (pixels), `in_image` share (zeros out of view) |
/// | M · S · S · 3 | RGB `u8` patches (row-major) of the in-view segments, in order |
///
/// `models/oneshot_models/data.py` reads it.
#[derive(Debug, Clone, Default)]
pub struct PatchFile {
    size: usize,
    in_view: Vec<u8>,
    boxes: Vec<f32>,
    patches: Vec<u8>,
}

impl PatchFile {
    /// An empty file of `size × size` patches.
    pub fn new(size: usize) -> Self {
        Self {
            size,
            ..Self::default()
        }
    }

    /// Appends a segment: its box and patch when in view, `None` when not.
    pub fn push(&mut self, b: Option<&PatchBox>, patch: &[u8]) {
        match b {
            Some(b) => {
                self.in_view.push(1);
                self.boxes
                    .extend_from_slice(&[b.u0, b.v0, b.side, b.in_image]);
                self.patches.extend_from_slice(patch);
            }
            None => {
                self.in_view.push(0);
                self.boxes.extend_from_slice(&[0.0; 4]);
            }
        }
    }

    /// Segments.
    pub fn len(&self) -> usize {
        self.in_view.len()
    }

    /// No segments.
    pub fn is_empty(&self) -> bool {
        self.in_view.is_empty()
    }

    /// Segments in view.
    pub fn in_view(&self) -> usize {
        self.in_view.iter().filter(|&&v| v == 1).count()
    }

    /// The file's bytes.
    pub fn encode(&self) -> Result<Vec<u8>, PatchError> {
        let header = serde_json::json!({
            "size": self.size,
            "count": self.len(),
            "in_view": self.in_view(),
        })
        .to_string();
        let hl = u32::try_from(header.len())
            .map_err(|_| PatchError::Config("patch file header too long".into()))?;
        let mut out = Vec::with_capacity(12 + header.len() + self.len() * 17 + self.patches.len());
        out.extend_from_slice(PATCH_MAGIC);
        out.extend_from_slice(&hl.to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(&self.in_view);
        for v in &self.boxes {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.patches);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn pt(x: f32, y: f32, z: f32) -> Point {
        Point {
            x,
            y,
            z,
            intensity: 0.0,
        }
    }

    /// A camera looking along LiDAR +x: camera x = -y_lidar, camera y = -z_lidar,
    /// camera z = x_lidar; f = 100 px, principal point (50, 40), 100 × 80 image.
    fn synthetic() -> CameraModel {
        #[rustfmt::skip]
        let p = Matrix3x4::new(
            100.0, 0.0, 50.0, 0.0,
            0.0, 100.0, 40.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
        );
        #[rustfmt::skip]
        let tr = Matrix4::new(
            0.0, -1.0, 0.0, 0.0,
            0.0, 0.0, -1.0, 0.0,
            1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
        );
        CameraModel::new(100, 80, &p, &tr)
    }

    /// Bilinear resampling written plainly, pixel by pixel: the reference of `resample`.
    fn per_pixel_resample(image: &RgbImage, b: &PatchBox, n: usize, out: &mut [u8]) {
        let (w, h) = (image.width() as i64, image.height() as i64);
        let step = b.side / n as f32;
        for (k, o) in out.chunks_exact_mut(3).enumerate() {
            let (r, c) = (k / n, k % n);
            let y = b.v0 + (r as f32 + 0.5) * step - 0.5;
            let x = b.u0 + (c as f32 + 0.5) * step - 0.5;
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let p = |dx: i64, dy: i64| tap(image.as_raw(), w, h, x0 as i64 + dx, y0 as i64 + dy);
            let (p00, p10, p01, p11) = (p(0, 0), p(1, 0), p(0, 1), p(1, 1));
            for ch in 0..3 {
                let top = p00[ch] + (p10[ch] - p00[ch]) * fx;
                let bot = p01[ch] + (p11[ch] - p01[ch]) * fx;
                o[ch] = (top + (bot - top) * fy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }

    #[test]
    fn resample_equals_the_per_pixel_reference_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let image = RgbImage::from_fn(100, 80, |_, _| Rgb([r.random(), r.random(), r.random()]));
        for size in [1usize, 7, 16, 64, 140] {
            let ex = PatchExtractor::new(
                synthetic(),
                PatchConfig {
                    size,
                    ..PatchConfig::default()
                },
            )
            .expect("config");
            let (mut fast, mut slow) = (vec![0u8; ex.patch_len()], vec![1u8; ex.patch_len()]);
            for _ in 0..200 {
                // Boxes inside, across the borders and entirely outside the image.
                let b = PatchBox {
                    u0: r.random_range(-60.0..110.0),
                    v0: r.random_range(-60.0..90.0),
                    side: r.random_range(0.5..120.0),
                    in_image: 1.0,
                };
                ex.resample(&image, &b, &mut fast);
                per_pixel_resample(&image, &b, size, &mut slow);
                assert_eq!(fast, slow, "size {size}, box {b:?}");
            }
        }
        // Rounding: halves away from zero, the clamp at 0 and 255, as `f32::round` does.
        for v in [
            0.0f32, 0.49999997, 0.5, 1.5, 2.4999998, 254.5, 254.49998, 255.0, 300.0, -0.3, -2.0,
        ] {
            assert_eq!(round_to_u8(v), v.round().clamp(0.0, 255.0) as u8, "{v}");
        }
    }

    #[test]
    fn projects_a_point_to_the_hand_computed_pixel() {
        let cam = synthetic();
        // (10, 1, -0.5): camera (-1, 0.5, 10): u = 100·(-1)/10 + 50 = 40, v = 100·0.5/10 + 40 = 45.
        let (u, v) = cam.project(&pt(10.0, 1.0, -0.5), 0.5).expect("in front");
        assert!(
            (u - 40.0).abs() < 1e-9 && (v - 45.0).abs() < 1e-9,
            "{u} {v}"
        );
        // Behind the camera, and nearer than the minimum depth.
        assert!(cam.project(&pt(-5.0, 0.0, 0.0), 0.5).is_none());
        assert!(cam.project(&pt(0.2, 0.0, 0.0), 0.5).is_none());
    }

    #[test]
    fn real_kitti_calibration_projects_forward_points_into_the_image() {
        let cam = CameraModel::new(
            1241,
            376,
            &Matrix3x4::from_row_slice(&crate::sim::output::KITTI_P[2]),
            &crate::sim::output::kitti_tr(),
        );
        // A point 20 m straight ahead lands near the principal point (607, 185): the
        // LiDAR and camera axes are nearly parallel and ~0.3 m apart.
        let (u, v) = cam.project(&pt(20.0, 0.0, 0.0), 0.5).expect("in front");
        assert!(
            (u - 607.0).abs() < 15.0 && (v - 185.0).abs() < 40.0,
            "{u} {v}"
        );
        // A point to the left (y > 0) appears left in the image.
        let (ul, _) = cam.project(&pt(20.0, 5.0, 0.0), 0.5).expect("in front");
        assert!(ul < u - 100.0);
        assert!(cam.project(&pt(-20.0, 0.0, 0.0), 0.5).is_none());
    }

    #[test]
    fn box_is_square_with_margin_and_out_of_view_segments_are_skipped() {
        let cfg = PatchConfig {
            size: 8,
            margin: 0.25,
            min_side_px: 4.0,
            min_in_image: 0.5,
            min_depth_m: 0.5,
        };
        let ex = PatchExtractor::new(synthetic(), cfg).expect("config");
        // Pixels (40, 45) and (60, 35): u 40..60, v 35..45 -> side 20, with margin 30,
        // centre (50, 40).
        let seg = [pt(10.0, 1.0, -0.5), pt(10.0, -1.0, 0.5)];
        let b = ex.patch_box(&seg).expect("in view");
        assert!((b.side - 30.0).abs() < 1e-4, "{b:?}");
        assert!(
            (b.u0 - 35.0).abs() < 1e-4 && (b.v0 - 25.0).abs() < 1e-4,
            "{b:?}"
        );
        assert_eq!(b.in_image, 1.0);
        // Behind the camera: skipped.
        assert!(ex.patch_box(&[pt(-10.0, 0.0, 0.0)]).is_none());
        // 1 of 3 points in the image (< 50 %): skipped; 2 of 3: kept.
        let far_left = pt(10.0, 10.0, 0.0); // u = -50
        assert!(ex.patch_box(&[seg[0], far_left, far_left]).is_none());
        let b = ex
            .patch_box(&[seg[0], seg[1], far_left])
            .expect("2/3 in view");
        assert!((b.in_image - 2.0 / 3.0).abs() < 1e-6);
        // A single point gives the minimum side.
        assert_eq!(ex.patch_box(&seg[..1]).expect("in view").side, 4.0);
    }

    #[test]
    fn extract_resamples_the_box_and_checks_buffers() {
        let cfg = PatchConfig {
            size: 4,
            margin: 0.0,
            min_side_px: 1.0,
            min_in_image: 0.5,
            min_depth_m: 0.5,
        };
        let ex = PatchExtractor::new(synthetic(), cfg).expect("config");
        // Left half of the image red, right half blue.
        let img = RgbImage::from_fn(100, 80, |x, _| {
            if x < 50 {
                Rgb([200, 0, 0])
            } else {
                Rgb([0, 0, 100])
            }
        });
        // Box u 40..60, v 35..55 (points at (40, 35) and (60, 55)).
        // (10, 1, 0.5): u = 40, v = 35; (10, -1, -1.5): u = 60, v = 55.
        let seg = [pt(10.0, 1.0, 0.5), pt(10.0, -1.0, -1.5)];
        let mut out = vec![0u8; 4 * 4 * 3];
        let b = ex
            .extract(&img, &seg, &mut out)
            .expect("ok")
            .expect("in view");
        assert_eq!((b.u0, b.v0, b.side), (40.0, 35.0, 20.0));
        // Output columns sample u = 42.5, 47.5, 52.5, 57.5: red, red, blue, blue.
        for r in 0..4 {
            assert_eq!(&out[(r * 4) * 3..(r * 4) * 3 + 3], &[200, 0, 0]);
            assert_eq!(&out[(r * 4 + 1) * 3..(r * 4 + 1) * 3 + 3], &[200, 0, 0]);
            assert_eq!(&out[(r * 4 + 2) * 3..(r * 4 + 2) * 3 + 3], &[0, 0, 100]);
            assert_eq!(&out[(r * 4 + 3) * 3..(r * 4 + 3) * 3 + 3], &[0, 0, 100]);
        }
        // A box straddling the right edge is black outside the image.
        let edge = PatchBox {
            u0: 90.0,
            v0: 0.0,
            side: 20.0,
            in_image: 1.0,
        };
        ex.extract_box(&img, &edge, &mut out).expect("ok");
        assert_eq!(&out[0..3], &[0, 0, 100]);
        assert_eq!(&out[3 * 3..3 * 3 + 3], &[0, 0, 0]);
        // Wrong buffer and wrong image size are errors.
        let mut small = vec![0u8; 10];
        assert!(matches!(
            ex.extract(&img, &seg, &mut small),
            Err(PatchError::Buffer { needed: 48, .. })
        ));
        let other = RgbImage::new(10, 10);
        assert!(matches!(
            ex.extract(&other, &seg, &mut out),
            Err(PatchError::ImageSize { .. })
        ));
        // Planar conversion.
        let mut chw = vec![0.0f32; 48];
        ex.extract(&img, &seg, &mut out).expect("ok");
        patch_to_chw(&out, &mut chw).expect("sizes");
        assert_eq!((chw[0], chw[16], chw[32]), (200.0, 0.0, 0.0));
        assert_eq!((chw[3], chw[16 + 3], chw[32 + 3]), (0.0, 0.0, 100.0));
    }

    #[test]
    fn bad_configs_are_errors() {
        let bad = [
            PatchConfig {
                size: 0,
                ..PatchConfig::default()
            },
            PatchConfig {
                min_in_image: 0.0,
                ..PatchConfig::default()
            },
            PatchConfig {
                margin: f32::NAN,
                ..PatchConfig::default()
            },
        ];
        for cfg in bad {
            assert!(PatchExtractor::new(synthetic(), cfg).is_err(), "{cfg:?}");
        }
    }

    /// KITTI 00 frame 0: 1483 of its 4234 car points (class 10) project into image_2
    /// (counted independently with numpy from the same files: `P2 · Tr`, depth ≥ 0.5 m);
    /// car instances 213–219 are in view, 208–212 and 504 are not. The in-view cars'
    /// patches are written as PNG and read back.
    #[test]
    fn real_kitti_frame_car_points_and_patches() {
        let Some(dir) = crate::dataset::shared_data_dir() else {
            eprintln!("skipped: ../shared/data absent");
            return;
        };
        let Ok(seq) = crate::dataset::Sequence::open(&dir.join("kitti/sequences/00")) else {
            eprintln!("skipped: kitti/sequences/00 absent");
            return;
        };
        let calib = seq.calib().expect("calib.txt");
        let img = seq
            .read_image(0)
            .expect("readable")
            .expect("image_2/000000.png");
        let cam = CameraModel::new(
            img.width(),
            img.height(),
            &calib.p[2],
            &calib.t_cam0_lidar_matrix,
        );
        let fr = seq.read_frame(0).expect("frame 0");
        let labels = fr.labels.expect("labels");
        let cars: Vec<(u16, Point)> = fr
            .points
            .iter()
            .zip(&labels)
            .filter(|(_, l)| crate::dataset::kitti::label_class(**l) == 10)
            .map(|(p, l)| (crate::dataset::kitti::label_instance(*l), *p))
            .collect();
        let inside = cars
            .iter()
            .filter(|(_, p)| {
                cam.project(p, 0.5)
                    .is_some_and(|(u, v)| (0.0..1241.0).contains(&u) && (0.0..376.0).contains(&v))
            })
            .count();
        assert_eq!((cars.len(), inside), (4234, 1483));
        let ex = PatchExtractor::new(cam, PatchConfig::default()).expect("config");
        let tmp = tempfile::tempdir().expect("tempdir");
        let mut patch = vec![0u8; ex.patch_len()];
        let mut in_view = Vec::new();
        let mut ids: Vec<u16> = cars.iter().map(|c| c.0).collect();
        ids.sort_unstable();
        ids.dedup();
        for id in ids {
            let pts: Vec<Point> = cars.iter().filter(|c| c.0 == id).map(|c| c.1).collect();
            if let Some(b) = ex.extract(&img, &pts, &mut patch).expect("sizes") {
                assert!(b.side >= 16.0 && b.in_image == 1.0, "{id}: {b:?}");
                let path = tmp.path().join(format!("car{id}.png"));
                let s = ex.config().size as u32;
                let im = RgbImage::from_raw(s, s, patch.clone()).expect("size");
                im.save(&path).expect("png written");
                let back = image::open(&path).expect("png read").to_rgb8();
                assert_eq!(back.as_raw(), &patch);
                // A real image region: not one flat colour.
                let (lo, hi) = patch
                    .iter()
                    .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
                assert!(hi - lo > 40, "{id}: flat patch {lo}..{hi}");
                in_view.push(id);
            }
        }
        assert_eq!(in_view, vec![213, 214, 215, 216, 217, 218, 219]);
    }
}
