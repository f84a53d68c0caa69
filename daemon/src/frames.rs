//! Conversions between the frame contract (`oneshot_frames`, shared memory) and the
//! pipeline's types. Pure functions, no IPC, no allocation: the daemon calls them once
//! per frame.
//!
//! - [`scan_points`]: a [`LidarScanV1`] → validated `&[Point]` in a caller buffer, or a
//!   typed [`ScanError`] (non-finite point, count above capacity, unknown or unexpected
//!   sensor model);
//! - [`check_image`] and [`image_rgb`]: a [`CameraImageV1`] → checked against its
//!   calibration's size, then RGB8 rows in a caller buffer, or a typed [`ImageError`];
//! - [`pose_frame`]: a [`LocalizationOutcome`] → [`PoseV1`];
//! - [`MessageBuf`]: formats into a fixed buffer (status messages without a `String`).

use crate::cloud::Point;
use crate::localizer::{LocalizationOutcome, OutcomeStatus};
use oneshot_frames::{
    CAMERA_MAX_BYTES, CameraImageV1, LIDAR_MAX_POINTS, LidarScanV1, POSE_STAGES, PoseStatus,
    PoseV1, STATUS_MESSAGE_BYTES, SensorModelCode, pixel_format, stage,
};

/// Why a scan frame was refused before localization.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// `point_count` exceeds the frame's capacity (or the daemon's buffer).
    #[error("scan {sequence}: point_count {count} above capacity {capacity}")]
    TooManyPoints {
        /// Scan sequence number.
        sequence: u64,
        /// Claimed count.
        count: u32,
        /// Capacity.
        capacity: usize,
    },
    /// A point has a NaN or infinite coordinate.
    #[error("scan {sequence}: point {index} is not finite ({x}, {y}, {z})")]
    NonFinite {
        /// Scan sequence number.
        sequence: u64,
        /// Index of the first bad point.
        index: usize,
        /// Its coordinates.
        x: f32,
        /// y.
        y: f32,
        /// z.
        z: f32,
    },
    /// `sensor_model` is not a code of the contract.
    #[error("scan {sequence}: unknown sensor_model code {code}")]
    UnknownSensor {
        /// Scan sequence number.
        sequence: u64,
        /// The code.
        code: u32,
    },
    /// `sensor_model` is known but not the one the daemon's map and segmenter use.
    #[error("scan {sequence}: sensor_model {code} ({got}), the daemon localizes '{expected}'")]
    WrongSensor {
        /// Scan sequence number.
        sequence: u64,
        /// The code.
        code: u32,
        /// Its table name.
        got: &'static str,
        /// The configured table.
        expected: &'static str,
    },
}

impl ScanError {
    /// The status `last_error_code` of this error (see [`error_code`]).
    pub fn code(&self) -> u32 {
        match self {
            ScanError::TooManyPoints { .. } => error_code::TOO_MANY_POINTS,
            ScanError::NonFinite { .. } => error_code::NON_FINITE,
            ScanError::UnknownSensor { .. } => error_code::UNKNOWN_SENSOR,
            ScanError::WrongSensor { .. } => error_code::WRONG_SENSOR,
        }
    }
}

/// Values of `StatusV1::last_error_code` written by `oneshot run`.
pub mod error_code {
    /// No error.
    pub const NONE: u32 = 0;
    /// A scan's `point_count` above capacity.
    pub const TOO_MANY_POINTS: u32 = 1;
    /// A scan with a NaN or infinite point.
    pub const NON_FINITE: u32 = 2;
    /// A scan with an unknown sensor model code.
    pub const UNKNOWN_SENSOR: u32 = 3;
    /// A scan of another sensor model than the configured one.
    pub const WRONG_SENSOR: u32 = 4;
    /// The localizer failed on a scan.
    pub const LOCALIZER: u32 = 10;
    /// No scan within the sensor timeout.
    pub const SENSOR_TIMEOUT: u32 = 20;
    /// Reloading configuration or map (SIGHUP) failed; the running map stays.
    pub const RELOAD: u32 = 30;
    /// Sending a frame or receiving one failed.
    pub const TRANSPORT: u32 = 40;
    /// A camera image was refused (unknown calibration, wrong size, bad format, stride or
    /// data size); scans go on LiDAR only.
    pub const CAMERA_IMAGE: u32 = 50;
}

/// Why a camera image was refused (the scans it came with are localized LiDAR only).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// `calibration_id` is not one of the daemon's calibrations.
    #[error("image {sequence}: calibration_id {id} not configured")]
    UnknownCalibration {
        /// Image sequence number.
        sequence: u64,
        /// The id.
        id: u32,
    },
    /// `format` is not RGB8, BGR8 or MONO8.
    #[error("image {sequence}: pixel format {format} (not 1 RGB8, 2 BGR8, 3 MONO8)")]
    BadFormat {
        /// Image sequence number.
        sequence: u64,
        /// The format code.
        format: u32,
    },
    /// `width × height` is not the size of its calibration.
    #[error(
        "image {sequence}: size {width}x{height}, calibration {id} is {want_width}x{want_height}"
    )]
    WrongSize {
        /// Image sequence number.
        sequence: u64,
        /// Its calibration id.
        id: u32,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// The calibration's width.
        want_width: u32,
        /// The calibration's height.
        want_height: u32,
    },
    /// `stride_bytes` is less than `width × channels`.
    #[error("image {sequence}: stride_bytes {stride} below width x channels {needed}")]
    BadStride {
        /// Image sequence number.
        sequence: u64,
        /// The stride.
        stride: u32,
        /// `width × channels`.
        needed: u64,
    },
    /// `data_bytes` is less than `stride × height`, or above the frame's capacity.
    #[error("image {sequence}: data_bytes {data_bytes}, needs {needed} (capacity {capacity})")]
    Truncated {
        /// Image sequence number.
        sequence: u64,
        /// The claimed size.
        data_bytes: u32,
        /// `stride × height`.
        needed: u64,
        /// [`CAMERA_MAX_BYTES`].
        capacity: usize,
    },
    /// The RGB image does not fit the caller's buffer (its capacity is never grown).
    #[error("image {sequence}: {needed} RGB bytes above the buffer's {capacity}")]
    BufferTooSmall {
        /// Image sequence number.
        sequence: u64,
        /// `width × height × 3`.
        needed: usize,
        /// The buffer's capacity.
        capacity: usize,
    },
}

impl ImageError {
    /// The status `last_error_code` of every image error.
    pub fn code(&self) -> u32 {
        error_code::CAMERA_IMAGE
    }
}

/// Bytes per pixel of a [`pixel_format`] code; `None` for an unknown one.
pub fn pixel_channels(format: u32) -> Option<u32> {
    match format {
        pixel_format::RGB8 | pixel_format::BGR8 => Some(3),
        pixel_format::MONO8 => Some(1),
        _ => None,
    }
}

/// Checks an image's header: `calibration` is the `(width, height)` of the calibration
/// its `calibration_id` names (`None`: not configured); the format must be RGB8, BGR8 or
/// MONO8, `stride_bytes ≥ width × channels` and `stride_bytes × height ≤ data_bytes ≤`
/// [`CAMERA_MAX_BYTES`].
pub fn check_image(
    image: &CameraImageV1,
    calibration: Option<(u32, u32)>,
) -> Result<(), ImageError> {
    let sequence = image.sequence;
    let Some((want_width, want_height)) = calibration else {
        return Err(ImageError::UnknownCalibration {
            sequence,
            id: image.calibration_id,
        });
    };
    let Some(channels) = pixel_channels(image.format) else {
        return Err(ImageError::BadFormat {
            sequence,
            format: image.format,
        });
    };
    if (image.width, image.height) != (want_width, want_height)
        || image.width == 0
        || image.height == 0
    {
        return Err(ImageError::WrongSize {
            sequence,
            id: image.calibration_id,
            width: image.width,
            height: image.height,
            want_width,
            want_height,
        });
    }
    let row = u64::from(image.width) * u64::from(channels);
    if u64::from(image.stride_bytes) < row {
        return Err(ImageError::BadStride {
            sequence,
            stride: image.stride_bytes,
            needed: row,
        });
    }
    let needed = u64::from(image.stride_bytes) * u64::from(image.height);
    if u64::from(image.data_bytes) < needed || image.data_bytes as usize > CAMERA_MAX_BYTES {
        return Err(ImageError::Truncated {
            sequence,
            data_bytes: image.data_bytes,
            needed,
            capacity: CAMERA_MAX_BYTES,
        });
    }
    Ok(())
}

/// Writes the pixels of a checked image ([`check_image`]) as RGB8 rows without padding
/// into `out` (cleared; never grown beyond its capacity, so a buffer reserved at start
/// is never reallocated): RGB8 rows are copied, BGR8 swapped, MONO8 repeated in the three
/// channels. The format, stride and data size are checked again (an unchecked image is
/// refused, never read out of bounds).
pub fn image_rgb(image: &CameraImageV1, out: &mut Vec<u8>) -> Result<(), ImageError> {
    check_image(image, Some((image.width, image.height)))?;
    let sequence = image.sequence;
    let (w, h, stride) = (
        image.width as usize,
        image.height as usize,
        image.stride_bytes as usize,
    );
    let needed = w * h * 3;
    if needed > out.capacity() {
        return Err(ImageError::BufferTooSmall {
            sequence,
            needed,
            capacity: out.capacity(),
        });
    }
    out.clear();
    let channels = if image.format == pixel_format::MONO8 {
        1
    } else {
        3
    };
    for row in image.pixels[..stride * h].chunks_exact(stride) {
        let row = &row[..w * channels];
        match image.format {
            pixel_format::RGB8 => out.extend_from_slice(row),
            pixel_format::BGR8 => {
                out.extend(row.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]));
            }
            _ => out.extend(row.iter().flat_map(|&g| [g, g, g])),
        }
    }
    Ok(())
}

/// Copies the valid points of `scan` into `out` (cleared; never grown beyond its
/// capacity, so a buffer of [`LIDAR_MAX_POINTS`] reserved at start is never
/// reallocated) and returns them. `expected` is the sensor the daemon localizes;
/// `Unknown` (0) in the frame is accepted as "not given".
pub fn scan_points<'a>(
    scan: &LidarScanV1,
    expected: SensorModelCode,
    out: &'a mut Vec<Point>,
) -> Result<&'a [Point], ScanError> {
    let sequence = scan.sequence;
    let capacity = LIDAR_MAX_POINTS.min(out.capacity());
    if scan.point_count as usize > capacity {
        return Err(ScanError::TooManyPoints {
            sequence,
            count: scan.point_count,
            capacity,
        });
    }
    let Some(code) = SensorModelCode::from_u32(scan.sensor_model) else {
        return Err(ScanError::UnknownSensor {
            sequence,
            code: scan.sensor_model,
        });
    };
    if code != SensorModelCode::Unknown && code != expected {
        return Err(ScanError::WrongSensor {
            sequence,
            code: scan.sensor_model,
            got: code.table_name().unwrap_or("custom"),
            expected: expected.table_name().unwrap_or("custom"),
        });
    }
    out.clear();
    let valid = &scan.points[..scan.point_count as usize];
    // One pass over the shared-memory points, without branches so that it vectorises:
    // convert each point and OR together whether any coordinate is NaN or infinite
    // (exponent bits all ones). Only a refused scan is looked at again, for the index.
    let mut non_finite = 0u32;
    out.extend(valid.iter().map(|p| {
        non_finite |=
            u32::from(not_finite(p.x)) | u32::from(not_finite(p.y)) | u32::from(not_finite(p.z));
        Point {
            x: p.x,
            y: p.y,
            z: p.z,
            intensity: p.intensity,
        }
    }));
    if non_finite != 0 {
        out.clear();
        if let Some((index, p)) = valid
            .iter()
            .enumerate()
            .find(|(_, p)| not_finite(p.x) || not_finite(p.y) || not_finite(p.z))
        {
            return Err(ScanError::NonFinite {
                sequence,
                index,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
    }
    Ok(out.as_slice())
}

/// NaN or ±infinity: all exponent bits set (`!is_finite`, without a branch).
#[inline(always)]
fn not_finite(v: f32) -> bool {
    const EXPONENT: u32 = 0x7f80_0000;
    v.to_bits() & EXPONENT == EXPONENT
}

/// The contract's sensor code of a beam-table name (`vlp16` → `Vlp16`); `None` for
/// tables the contract has no code for.
pub fn sensor_code(table: &str) -> Option<SensorModelCode> {
    use SensorModelCode::*;
    [Vlp16, Hdl32, Hdl64, Os0_32, Os1_64, Os1_128]
        .into_iter()
        .find(|c| c.table_name() == Some(table))
}

fn us(ms: f64) -> u32 {
    (ms * 1e3).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

/// Writes the pose frame of `outcome` for the scan (`sequence`, `stamp_ns`) into `pose`.
/// Without a pose `t_map_sensor` is the identity and the covariance zero.
pub fn pose_frame(
    outcome: &LocalizationOutcome,
    sequence: u64,
    stamp_ns: u64,
    publish_stamp_ns: u64,
    pose: &mut PoseV1,
) {
    pose.source_sequence = sequence;
    pose.source_stamp_ns = stamp_ns;
    pose.publish_stamp_ns = publish_stamp_ns;
    let m = outcome
        .t_map_sensor
        .map(|t| t.to_homogeneous())
        .unwrap_or_else(nalgebra::Matrix4::identity);
    for r in 0..4 {
        for c in 0..4 {
            pose.t_map_sensor[r * 4 + c] = m[(r, c)];
        }
    }
    pose.covariance = [0.0; 36];
    if let Some(cov) = &outcome.covariance {
        for r in 0..6 {
            for c in 0..6 {
                pose.covariance[r * 6 + c] = cov[(r, c)];
            }
        }
    }
    pose.confidence = outcome.confidence;
    pose.status = match outcome.status {
        OutcomeStatus::Localized => PoseStatus::Localized,
        OutcomeStatus::NotLocalized => PoseStatus::NotLocalized,
        OutcomeStatus::NoSegments => PoseStatus::NoSegments,
    } as u32;
    pose.segments = outcome.segments.min(u32::MAX as usize) as u32;
    pose.matches = outcome.candidates.min(u32::MAX as usize) as u32;
    pose.clique_size = outcome.clique.min(u32::MAX as usize) as u32;
    let t = &outcome.stage_ms;
    let mut stages = [0u32; POSE_STAGES];
    stages[stage::SEGMENT] = us(t.segment);
    stages[stage::DESCRIBE] = us(t.describe);
    stages[stage::MATCH] = us(t.matching);
    stages[stage::VERIFY] = us(t.verify);
    stages[stage::POSE] = us(t.pose);
    stages[stage::REFINE] = us(t.icp);
    stages[stage::TOTAL] = us(t.total);
    // At least 1 µs when the camera was used, so that a nonzero FUSED says "fused".
    stages[stage::FUSED] = if outcome.fused_segments > 0 {
        us(t.fused).max(1)
    } else {
        0
    };
    pose.stage_us = stages;
}

/// Writes a `Rejected` pose frame (identity, confidence 0) for a refused scan.
pub fn rejected_pose_frame(sequence: u64, stamp_ns: u64, publish_stamp_ns: u64, pose: &mut PoseV1) {
    pose.source_sequence = sequence;
    pose.source_stamp_ns = stamp_ns;
    pose.publish_stamp_ns = publish_stamp_ns;
    pose.t_map_sensor = [0.0; 16];
    for i in 0..4 {
        pose.t_map_sensor[i * 5] = 1.0;
    }
    pose.covariance = [0.0; 36];
    pose.confidence = 0.0;
    pose.status = PoseStatus::Rejected as u32;
    pose.segments = 0;
    pose.matches = 0;
    pose.clique_size = 0;
    pose.stage_us = [0; POSE_STAGES];
}

/// A fixed-capacity text buffer for status messages: `write!` into it formats without
/// allocating; text beyond the capacity is cut at a character boundary.
#[derive(Clone, Copy)]
pub struct MessageBuf {
    buf: [u8; STATUS_MESSAGE_BYTES - 1],
    len: usize,
}

impl Default for MessageBuf {
    fn default() -> Self {
        Self {
            buf: [0; STATUS_MESSAGE_BYTES - 1],
            len: 0,
        }
    }
}

impl std::fmt::Debug for MessageBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("MessageBuf").field(&self.as_str()).finish()
    }
}

impl MessageBuf {
    /// Empties the buffer.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The text so far.
    pub fn as_str(&self) -> &str {
        // Only whole characters are ever copied in.
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or_default()
    }
}

impl std::fmt::Write for MessageBuf {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let room = self.buf.len() - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localizer::StageTimes;
    use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};
    use oneshot_frames::LidarPointV1;
    use std::fmt::Write;

    /// A scan on the heap (3 MB: not on the test thread's stack).
    fn scan(points: &[[f32; 3]]) -> Box<LidarScanV1> {
        // SAFETY: LidarScanV1 is plain numeric data; all-zero is a valid value.
        let mut s: Box<LidarScanV1> = unsafe { Box::new_zeroed().assume_init() };
        s.sequence = 5;
        s.stamp_ns = 77;
        s.sensor_model = SensorModelCode::Vlp16 as u32;
        s.point_count = points.len() as u32;
        for (i, p) in points.iter().enumerate() {
            s.points[i] = LidarPointV1 {
                x: p[0],
                y: p[1],
                z: p[2],
                intensity: i as f32,
                ..Default::default()
            };
        }
        s
    }

    #[test]
    fn valid_points_are_copied_without_growing_the_buffer() {
        let s = scan(&[[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]]);
        let mut out = Vec::with_capacity(LIDAR_MAX_POINTS);
        let ptr = out.as_ptr();
        let pts = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect("valid");
        assert_eq!(
            pts,
            &[
                Point {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                    intensity: 0.0
                },
                Point {
                    x: -4.0,
                    y: 0.5,
                    z: 0.0,
                    intensity: 1.0
                }
            ]
        );
        assert_eq!(out.as_ptr(), ptr);
        // Sensor "unknown" (0) is accepted.
        let mut s = s;
        s.sensor_model = 0;
        assert_eq!(
            scan_points(&s, SensorModelCode::Vlp16, &mut out)
                .expect("valid")
                .len(),
            2
        );
    }

    #[test]
    fn the_first_non_finite_point_is_reported_and_extremes_pass() {
        let mut out = Vec::with_capacity(LIDAR_MAX_POINTS);
        // Largest, smallest normal and subnormal, negative zero: finite.
        let ok = [[f32::MAX, f32::MIN, f32::MIN_POSITIVE], [1e-45, -0.0, 0.0]];
        let s = scan(&ok);
        let pts = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect("finite");
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[0].y, f32::MIN);
        assert_eq!(pts[1].x, 1e-45);
        // Several bad points (-inf in z, NaN with a payload, +inf): the first is named and
        // the buffer is left empty.
        let mut pts: Vec<[f32; 3]> = (0..1000).map(|i| [i as f32, 1.0, 2.0]).collect();
        pts[700] = [1.0, 2.0, f32::NEG_INFINITY];
        pts[701] = [f32::from_bits(0x7fc0_1234), 0.0, 0.0];
        pts[900] = [f32::INFINITY, 0.0, 0.0];
        let s = scan(&pts);
        let e = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect_err("inf");
        assert!(
            matches!(e, ScanError::NonFinite { index: 700, z, .. } if z == f32::NEG_INFINITY),
            "{e}"
        );
        assert!(out.is_empty());
    }

    #[test]
    fn bad_scans_are_refused_with_the_reason() {
        let mut out = Vec::with_capacity(LIDAR_MAX_POINTS);
        let s = scan(&[[1.0, 2.0, 3.0], [f32::NAN, 0.0, 0.0]]);
        let e = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect_err("nan");
        assert!(matches!(e, ScanError::NonFinite { index: 1, .. }), "{e}");
        assert_eq!(e.code(), error_code::NON_FINITE);
        let s = scan(&[[1.0, f32::INFINITY, 3.0]]);
        assert!(matches!(
            scan_points(&s, SensorModelCode::Vlp16, &mut out),
            Err(ScanError::NonFinite { index: 0, .. })
        ));

        let mut s = scan(&[[1.0, 2.0, 3.0]]);
        s.point_count = LIDAR_MAX_POINTS as u32 + 1;
        let e = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect_err("count");
        assert_eq!(
            e,
            ScanError::TooManyPoints {
                sequence: 5,
                count: LIDAR_MAX_POINTS as u32 + 1,
                capacity: LIDAR_MAX_POINTS
            }
        );
        // A smaller daemon buffer is the capacity.
        let mut small = Vec::with_capacity(1);
        let s = scan(&[[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]);
        assert!(matches!(
            scan_points(&s, SensorModelCode::Vlp16, &mut small),
            Err(ScanError::TooManyPoints {
                count: 2,
                capacity: 1,
                ..
            })
        ));

        let mut s = scan(&[[1.0, 2.0, 3.0]]);
        s.sensor_model = 42;
        let e = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect_err("code");
        assert_eq!(
            e,
            ScanError::UnknownSensor {
                sequence: 5,
                code: 42
            }
        );
        s.sensor_model = SensorModelCode::Os1_64 as u32;
        let e = scan_points(&s, SensorModelCode::Vlp16, &mut out).expect_err("other");
        assert_eq!(e.code(), error_code::WRONG_SENSOR);
        assert!(
            e.to_string().contains("os1-64") && e.to_string().contains("vlp16"),
            "{e}"
        );
    }

    #[test]
    fn sensor_codes_of_table_names() {
        assert_eq!(sensor_code("vlp16"), Some(SensorModelCode::Vlp16));
        assert_eq!(sensor_code("hdl64"), Some(SensorModelCode::Hdl64));
        assert_eq!(sensor_code("hdl64-16"), None);
    }

    #[test]
    fn outcome_becomes_a_pose_frame() {
        let t = Isometry3::from_parts(
            Translation3::new(10.0, -2.0, 0.5),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let mut cov = Matrix6::zeros();
        cov[(0, 0)] = 0.01;
        cov[(5, 5)] = 0.002;
        cov[(0, 5)] = 0.0005;
        let o = LocalizationOutcome {
            status: OutcomeStatus::Localized,
            t_map_sensor: Some(t),
            confidence: 0.8,
            covariance: Some(cov),
            segments: 40,
            fused_segments: 0,
            candidates: 900,
            clique: 12,
            clique_proven: true,
            icp_fitness: 0.9,
            reason: None,
            stage_ms: StageTimes {
                segment: 1.5,
                describe: 2.0,
                matching: 0.25,
                verify: 3.0,
                pose: 0.001,
                icp: 4.0,
                total: 10.751,
                fused: 0.0,
            },
        };
        let mut p: PoseV1 = oneshot_frames::transport::zeroed_frame();
        pose_frame(&o, 9, 1234, 5678, &mut p);
        assert_eq!(
            (p.source_sequence, p.source_stamp_ns, p.publish_stamp_ns),
            (9, 1234, 5678)
        );
        // Rotation of 90° about z: row 0 = (0, -1, 0, 10).
        let r0 = &p.t_map_sensor[0..4];
        assert!((r0[0]).abs() < 1e-12 && (r0[1] + 1.0).abs() < 1e-12 && r0[3] == 10.0);
        assert_eq!(p.t_map_sensor[7], -2.0);
        assert_eq!(p.t_map_sensor[11], 0.5);
        assert_eq!(p.t_map_sensor[15], 1.0);
        assert_eq!(p.covariance[0], 0.01);
        assert_eq!(p.covariance[5], 0.0005);
        assert_eq!(p.covariance[35], 0.002);
        assert_eq!(p.status, PoseStatus::Localized as u32);
        assert_eq!((p.segments, p.matches, p.clique_size), (40, 900, 12));
        assert_eq!(p.stage_us, [1500, 2000, 250, 3000, 1, 4000, 10751, 0]);
        // With segments described by the fused model: its time in stage FUSED.
        let fused = LocalizationOutcome {
            fused_segments: 7,
            stage_ms: StageTimes {
                fused: 1.25,
                ..o.stage_ms
            },
            ..o.clone()
        };
        pose_frame(&fused, 9, 1234, 5678, &mut p);
        assert_eq!(p.stage_us[stage::FUSED], 1250);
        assert_eq!(p.stage_us[stage::DESCRIBE], 2000);

        let none = LocalizationOutcome {
            status: OutcomeStatus::NoSegments,
            t_map_sensor: None,
            covariance: None,
            confidence: 0.0,
            ..o
        };
        pose_frame(&none, 10, 0, 0, &mut p);
        assert_eq!(p.status, PoseStatus::NoSegments as u32);
        assert_eq!(p.t_map_sensor[0], 1.0);
        assert_eq!(p.t_map_sensor[3], 0.0);
        assert!(p.covariance.iter().all(|&v| v == 0.0));

        rejected_pose_frame(11, 1, 2, &mut p);
        assert_eq!(p.status, PoseStatus::Rejected as u32);
        assert_eq!(p.t_map_sensor[5], 1.0);
        assert_eq!(p.t_map_sensor[1], 0.0);
    }

    /// An image frame on the heap (7 MB), `w × h` in `format` with a stride of `stride`,
    /// pixel (x, y) channel c = `(x + 2y + 50c) mod 256`.
    fn image(format: u32, w: u32, h: u32, stride: u32) -> Box<CameraImageV1> {
        // SAFETY: CameraImageV1 is plain numeric data; all-zero is a valid value.
        let mut m: Box<CameraImageV1> = unsafe { Box::new_zeroed().assume_init() };
        m.set_header(&oneshot_frames::ImageHeader {
            sequence: 31,
            format,
            width: w,
            height: h,
            stride_bytes: stride,
            calibration_id: 2,
            ..Default::default()
        });
        let ch = pixel_channels(format).unwrap_or(3) as usize;
        for y in 0..h as usize {
            for x in 0..w as usize {
                for c in 0..ch {
                    m.pixels[y * stride as usize + x * ch + c] = ((x + 2 * y + 50 * c) % 256) as u8;
                }
            }
        }
        m
    }

    #[test]
    fn images_of_each_format_become_rgb_rows_without_growing_the_buffer() {
        let (w, h) = (5u32, 3u32);
        let want = |x: usize, y: usize, c: usize| ((x + 2 * y + 50 * c) % 256) as u8;
        let mut out = Vec::with_capacity(64 * 64 * 3);
        let ptr = out.as_ptr();
        // RGB8 with a padded stride.
        let m = image(pixel_format::RGB8, w, h, 17);
        check_image(&m, Some((w, h))).expect("valid");
        image_rgb(&m, &mut out).expect("rgb");
        assert_eq!(out.len(), 45);
        assert_eq!(
            &out[..6],
            &[
                want(0, 0, 0),
                want(0, 0, 1),
                want(0, 0, 2),
                want(1, 0, 0),
                want(1, 0, 1),
                want(1, 0, 2)
            ]
        );
        assert_eq!(out[(2 * 5 + 4) * 3 + 1], want(4, 2, 1));
        // BGR8: the channels swapped back.
        let m = image(pixel_format::BGR8, w, h, 15);
        image_rgb(&m, &mut out).expect("bgr");
        assert_eq!(&out[..3], &[want(0, 0, 2), want(0, 0, 1), want(0, 0, 0)]);
        assert_eq!(out[(5 + 3) * 3], want(3, 1, 2));
        // MONO8: grey in all three channels.
        let m = image(pixel_format::MONO8, w, h, 8);
        image_rgb(&m, &mut out).expect("mono");
        assert_eq!(&out[(5 + 2) * 3..(5 + 2) * 3 + 3], &[want(2, 1, 0); 3]);
        assert_eq!(out.len(), 45);
        assert_eq!(out.as_ptr(), ptr);
        // A buffer too small is refused, not grown.
        let mut small = Vec::with_capacity(10);
        assert!(matches!(
            image_rgb(&m, &mut small),
            Err(ImageError::BufferTooSmall {
                needed: 45,
                capacity: 10,
                ..
            })
        ));
    }

    #[test]
    fn bad_images_are_refused_with_the_reason_and_sequence() {
        let m = image(pixel_format::RGB8, 4, 2, 12);
        let e = check_image(&m, None).expect_err("unknown");
        assert_eq!(
            e,
            ImageError::UnknownCalibration {
                sequence: 31,
                id: 2
            }
        );
        assert!(
            e.to_string().contains("image 31") && e.to_string().contains("calibration_id 2"),
            "{e}"
        );
        assert_eq!(e.code(), error_code::CAMERA_IMAGE);
        let e = check_image(&m, Some((4, 3))).expect_err("size");
        assert!(
            matches!(
                e,
                ImageError::WrongSize {
                    width: 4,
                    height: 2,
                    want_height: 3,
                    ..
                }
            ),
            "{e}"
        );
        let mut bad = image(pixel_format::RGB8, 4, 2, 12);
        bad.format = 9;
        assert_eq!(
            check_image(&bad, Some((4, 2))),
            Err(ImageError::BadFormat {
                sequence: 31,
                format: 9
            })
        );
        bad.format = pixel_format::RGB8;
        bad.stride_bytes = 11;
        assert_eq!(
            check_image(&bad, Some((4, 2))),
            Err(ImageError::BadStride {
                sequence: 31,
                stride: 11,
                needed: 12
            })
        );
        // MONO8 needs only width bytes per row.
        bad.format = pixel_format::MONO8;
        check_image(&bad, Some((4, 2))).expect("mono stride");
        bad.format = pixel_format::RGB8;
        bad.stride_bytes = 12;
        bad.data_bytes = 23;
        let e = check_image(&bad, Some((4, 2))).expect_err("truncated");
        assert!(
            matches!(
                e,
                ImageError::Truncated {
                    data_bytes: 23,
                    needed: 24,
                    ..
                }
            ),
            "{e}"
        );
        let mut out = Vec::with_capacity(100);
        assert!(image_rgb(&bad, &mut out).is_err());
        bad.data_bytes = CAMERA_MAX_BYTES as u32 + 1;
        assert!(matches!(
            check_image(&bad, Some((4, 2))),
            Err(ImageError::Truncated { .. })
        ));
        // A huge stride × height does not overflow.
        bad.data_bytes = 24;
        bad.stride_bytes = u32::MAX;
        bad.height = 2;
        assert!(matches!(
            check_image(&bad, Some((4, 2))),
            Err(ImageError::Truncated { .. })
        ));
    }

    #[test]
    fn message_buffer_cuts_at_a_character_boundary() {
        let mut m = MessageBuf::default();
        write!(m, "scan {} rejected", 42).expect("fmt");
        assert_eq!(m.as_str(), "scan 42 rejected");
        m.clear();
        let long = "é".repeat(100); // 200 bytes
        m.write_str(&long).expect("fmt");
        assert_eq!(m.as_str().len(), 126);
        assert!(m.as_str().chars().all(|c| c == 'é'));
    }
}
