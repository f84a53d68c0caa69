//! The frame contract between driver processes and `oneshotd`.
//!
//! Every type here is a fixed-size, heap-free `#[repr(C)]` struct that travels through
//! iceoryx2 shared memory without copying. Each carries a versioned type name
//! (`oneshot::LidarScanV1`, ...) that other languages use to open the same service: a
//! changed layout gets a new version, never a silent change. The byte layout is written
//! out for C (`include/oneshot_frames.h`) and Python (`python/oneshot_frames.py`); the
//! tests compare both with these definitions, so a change here that is not made there
//! fails the build's tests.
//!
//! Conventions: metres, seconds as nanoseconds in `u64`, little-endian (the native order
//! of every supported board), row-major matrices, transforms named `T_target_source`.

use iceoryx2::prelude::ZeroCopySend;

pub mod pooled;
pub mod transport;

/// Capacity of one LiDAR scan: 131,072 points (HDL-64E 120k, OS1-64 at 2048 columns).
pub const LIDAR_MAX_POINTS: usize = 131_072;

/// Capacity of one camera image in bytes: 1920 × 1200 RGB8.
pub const CAMERA_MAX_BYTES: usize = 1920 * 1200 * 3;

/// Capacity of the NUL-terminated UTF-8 message in [`StatusV1`].
pub const STATUS_MESSAGE_BYTES: usize = 128;

/// Number of per-stage timings in [`PoseV1`].
pub const POSE_STAGES: usize = 8;

/// Capacity of the NUL-terminated driver name in [`DriverStatusV1`].
pub const DRIVER_NAME_BYTES: usize = 32;

/// Number of per-kind malformed counters in [`DriverStatusV1`].
pub const DRIVER_KINDS: usize = 8;

/// Capacity of one NUL-terminated kind name in [`DriverStatusV1`].
pub const DRIVER_KIND_NAME_BYTES: usize = 24;

/// Capacity of the NUL-terminated last warning in [`DriverStatusV1`].
pub const DRIVER_WARNING_BYTES: usize = 128;

/// Services, relative to the configured prefix (default `oneshot/`). Each
/// publish-subscribe service is paired with an event service of the same name plus
/// [`EVENT_SUFFIX`], which the publisher notifies after each send.
pub mod service {
    /// LiDAR scans, driver → daemon, payload [`super::LidarScanV1`].
    pub const LIDAR_POINTS: &str = "lidar/points";
    /// Camera images, driver → daemon, payload [`super::CameraImageV1`].
    pub const CAMERA_IMAGE: &str = "camera/image";
    /// Poses, daemon → robot, payload [`super::PoseV1`].
    pub const LOCALIZATION_POSE: &str = "localization/pose";
    /// Daemon status, payload [`super::StatusV1`].
    pub const LOCALIZATION_STATUS: &str = "localization/status";
    /// Localization requests, robot → daemon: an event service (no payload). In the
    /// on-demand mode any notification makes the daemon localize scans again until the
    /// next confident pose (e.g. "tracking lost").
    pub const LOCALIZATION_REQUEST: &str = "localization/request";
    /// Driver status, driver → robot, payload [`super::DriverStatusV1`]: one service per
    /// driver kind, `drivers/<driver>/status` (see [`driver_status`]). Several instances
    /// of one driver (two Velodynes) share it and are told apart by `sensor_id`.
    pub const DRIVER_STATUS_PREFIX: &str = "drivers/";
    /// Suffix of a driver's status service.
    pub const DRIVER_STATUS_SUFFIX: &str = "/status";
    /// The status service of driver `driver` (`velodyne`, `ouster`, `kitti-replay`,
    /// `sim`, `camera-replay`, or an in-house driver's name): `drivers/<driver>/status`.
    pub fn driver_status(driver: &str) -> String {
        format!("{DRIVER_STATUS_PREFIX}{driver}{DRIVER_STATUS_SUFFIX}")
    }
    /// Suffix of the paired event service.
    pub const EVENT_SUFFIX: &str = "/event";
}

/// Bits of [`LidarScanV1::layout`].
pub mod layout {
    /// `ring` and `column` of every point are filled in by the driver (organised cloud).
    pub const RING_COLUMN: u32 = 1;
    /// `time_offset_ns` of every point is filled in.
    pub const TIME_OFFSET: u32 = 2;
}

/// Sensor model codes of [`LidarScanV1::sensor_model`]; the daemon uses the matching
/// beam table. `CUSTOM` means the daemon's configured custom table.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorModelCode {
    /// Unknown or not given.
    Unknown = 0,
    /// Velodyne VLP-16.
    Vlp16 = 1,
    /// Velodyne HDL-32E.
    Hdl32 = 2,
    /// Velodyne HDL-64E (KITTI).
    Hdl64 = 3,
    /// Ouster OS0-32.
    Os0_32 = 4,
    /// Ouster OS1-64.
    Os1_64 = 5,
    /// Ouster OS1-128.
    Os1_128 = 6,
    /// The configured custom table.
    Custom = 255,
}

impl SensorModelCode {
    /// The code for a raw value, `None` if unknown to this version.
    pub fn from_u32(v: u32) -> Option<Self> {
        use SensorModelCode::*;
        Some(match v {
            0 => Unknown,
            1 => Vlp16,
            2 => Hdl32,
            3 => Hdl64,
            4 => Os0_32,
            5 => Os1_64,
            6 => Os1_128,
            255 => Custom,
            _ => return None,
        })
    }

    /// The beam-table name used in oneshot's configuration.
    pub fn table_name(self) -> Option<&'static str> {
        use SensorModelCode::*;
        match self {
            Vlp16 => Some("vlp16"),
            Hdl32 => Some("hdl32"),
            Hdl64 => Some("hdl64"),
            Os0_32 => Some("os0-32"),
            Os1_64 => Some("os1-64"),
            Os1_128 => Some("os1-128"),
            Unknown | Custom => None,
        }
    }
}

/// One LiDAR return, 24 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("oneshot::LidarPointV1")]
pub struct LidarPointV1 {
    /// Forward, metres, sensor frame.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Intensity or reflectance as the sensor reports it.
    pub intensity: f32,
    /// Row of the range image, 0 = highest beam (when `layout::RING_COLUMN`).
    pub ring: u16,
    /// Azimuth column (when `layout::RING_COLUMN`).
    pub column: u16,
    /// Time of the return after `stamp_ns` (when `layout::TIME_OFFSET`).
    pub time_offset_ns: u32,
}

/// One LiDAR scan (a full rotation), driver → daemon. 40-byte header, then points;
/// only the first `point_count` points are valid.
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("oneshot::LidarScanV1")]
pub struct LidarScanV1 {
    /// Increments by one per scan from each driver; gaps mean dropped scans.
    pub sequence: u64,
    /// Time of the scan's first return, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Which sensor (a robot may have several).
    pub sensor_id: u32,
    /// A [`SensorModelCode`].
    pub sensor_model: u32,
    /// Valid points, at most [`LIDAR_MAX_POINTS`].
    pub point_count: u32,
    /// Rings of the sensor (rows of the range image).
    pub rings: u16,
    /// Columns of one rotation.
    pub columns: u16,
    /// [`layout`] bits.
    pub layout: u32,
    /// Zero.
    pub reserved: u32,
    /// The points.
    pub points: [LidarPointV1; LIDAR_MAX_POINTS],
}

/// Pixel formats of [`CameraImageV1::format`].
pub mod pixel_format {
    /// 8-bit red, green, blue.
    pub const RGB8: u32 = 1;
    /// 8-bit blue, green, red.
    pub const BGR8: u32 = 2;
    /// 8-bit grey.
    pub const MONO8: u32 = 3;
}

/// One camera image, driver → daemon. 48-byte header, then pixels.
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("oneshot::CameraImageV1")]
pub struct CameraImageV1 {
    /// Increments by one per image.
    pub sequence: u64,
    /// Exposure time, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Which camera.
    pub camera_id: u32,
    /// A [`pixel_format`] value.
    pub format: u32,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from one row to the next.
    pub stride_bytes: u32,
    /// Which calibration (intrinsics, camera–LiDAR extrinsics) of the daemon's config.
    pub calibration_id: u32,
    /// Valid bytes of `pixels` (`stride_bytes * height`), at most [`CAMERA_MAX_BYTES`].
    pub data_bytes: u32,
    /// Zero.
    pub reserved: u32,
    /// Row-major pixel data.
    pub pixels: [u8; CAMERA_MAX_BYTES],
}

/// The header of a [`CameraImageV1`] a publisher chooses (the rest follows from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImageHeader {
    /// [`CameraImageV1::sequence`].
    pub sequence: u64,
    /// [`CameraImageV1::stamp_ns`].
    pub stamp_ns: u64,
    /// [`CameraImageV1::camera_id`].
    pub camera_id: u32,
    /// [`CameraImageV1::format`], a [`pixel_format`] value.
    pub format: u32,
    /// [`CameraImageV1::width`].
    pub width: u32,
    /// [`CameraImageV1::height`].
    pub height: u32,
    /// [`CameraImageV1::stride_bytes`].
    pub stride_bytes: u32,
    /// [`CameraImageV1::calibration_id`].
    pub calibration_id: u32,
}

impl CameraImageV1 {
    /// Writes every header field: `header`'s, `data_bytes` = `stride_bytes × height`
    /// (saturating; the daemon refuses more than [`CAMERA_MAX_BYTES`]) and `reserved` = 0.
    /// The pixels are the caller's to write.
    pub fn set_header(&mut self, header: &ImageHeader) {
        self.sequence = header.sequence;
        self.stamp_ns = header.stamp_ns;
        self.camera_id = header.camera_id;
        self.format = header.format;
        self.width = header.width;
        self.height = header.height;
        self.stride_bytes = header.stride_bytes;
        self.calibration_id = header.calibration_id;
        self.data_bytes = header.stride_bytes.saturating_mul(header.height);
        self.reserved = 0;
    }
}

/// Values of [`PoseV1::status`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseStatus {
    /// A verified pose above the confidence threshold.
    Localized = 0,
    /// No pose could be trusted; `t_map_sensor` is the identity.
    NotLocalized = 1,
    /// The scan gave no segments.
    NoSegments = 2,
    /// The scan was rejected (NaN points, too many points, unknown sensor).
    Rejected = 3,
}

/// Indices of [`PoseV1::stage_us`].
pub mod stage {
    /// Segmentation.
    pub const SEGMENT: usize = 0;
    /// Descriptors.
    pub const DESCRIBE: usize = 1;
    /// kNN matching.
    pub const MATCH: usize = 2;
    /// Max-clique verification.
    pub const VERIFY: usize = 3;
    /// Least-squares pose.
    pub const POSE: usize = 4;
    /// ICP refinement.
    pub const REFINE: usize = 5;
    /// Whole frame.
    pub const TOTAL: usize = 6;
    /// The fused LiDAR–vision description of the segments in the camera's view (patches
    /// and the fused model; part of [`DESCRIBE`]); 0 when no camera image was used.
    pub const FUSED: usize = 7;
}

/// A localization result, daemon → robot. 496 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("oneshot::PoseV1")]
pub struct PoseV1 {
    /// `sequence` of the scan this pose is for.
    pub source_sequence: u64,
    /// `stamp_ns` of that scan.
    pub source_stamp_ns: u64,
    /// When the daemon published, nanoseconds since the Unix epoch.
    pub publish_stamp_ns: u64,
    /// `T_map_sensor`, 4×4 row-major.
    pub t_map_sensor: [f64; 16],
    /// 6×6 row-major covariance of (x, y, z, roll, pitch, yaw) in the map frame.
    pub covariance: [f64; 36],
    /// 0..1.
    pub confidence: f64,
    /// A [`PoseStatus`].
    pub status: u32,
    /// Segments found in the scan.
    pub segments: u32,
    /// Candidate matches.
    pub matches: u32,
    /// Size of the verified clique.
    pub clique_size: u32,
    /// Microseconds per [`stage`].
    pub stage_us: [u32; POSE_STAGES],
}

/// Values of [`StatusV1::state`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DaemonState {
    /// Loading map and model.
    Starting = 0,
    /// Ready, waiting for scans.
    Ready = 1,
    /// Localizing scans.
    Localizing = 2,
    /// No scan within the sensor timeout.
    SensorTimeout = 3,
    /// An error; see `message`.
    Error = 4,
    /// Shutting down.
    Stopping = 5,
}

/// The daemon's status, published on change and periodically. 184 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("oneshot::StatusV1")]
pub struct StatusV1 {
    /// When published, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Scans received.
    pub scans_received: u64,
    /// Scans localized.
    pub scans_localized: u64,
    /// Scans rejected as bad input.
    pub scans_rejected: u64,
    /// Sequence gaps seen (dropped scans).
    pub scans_dropped: u64,
    /// A [`DaemonState`].
    pub state: u32,
    /// Nonzero identifies the last error kind.
    pub last_error_code: u32,
    /// Segments in the loaded map.
    pub map_segments: u64,
    /// NUL-terminated UTF-8 text of the last error or state change.
    pub message: [u8; STATUS_MESSAGE_BYTES],
}

impl StatusV1 {
    /// Writes `text` into `message`, truncated at a character boundary, NUL-terminated.
    pub fn set_message(&mut self, text: &str) {
        write_text(&mut self.message, text);
    }

    /// The message up to its NUL.
    pub fn message_str(&self) -> &str {
        read_text(&self.message)
    }
}

/// Writes `text` into `buf`, truncated at a character boundary so that a NUL fits, and
/// fills the rest with NULs.
pub fn write_text(buf: &mut [u8], text: &str) {
    let mut end = text.len().min(buf.len().saturating_sub(1));
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    buf.fill(0);
    buf[..end].copy_from_slice(&text.as_bytes()[..end]);
}

/// The UTF-8 text of `buf` up to its first NUL (or its end); invalid UTF-8 is cut at the
/// first bad byte.
pub fn read_text(buf: &[u8]) -> &str {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    match std::str::from_utf8(&buf[..end]) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&buf[..e.valid_up_to()]).unwrap_or_default(),
    }
}

/// Values of [`DriverStatusV1::state`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverState {
    /// Opening its input and services.
    Starting = 0,
    /// Reading its input and publishing frames.
    Running = 1,
    /// Publishing frames failed; re-opening the service (a daemon restart).
    Reopening = 2,
    /// Stopped (signal or end of input): the last status of this run.
    Stopped = 3,
}

/// A driver's status, published about once a second and when it stops, on
/// `drivers/<driver>/status`. 488 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("oneshot::DriverStatusV1")]
pub struct DriverStatusV1 {
    /// When published, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// When the driver started, nanoseconds since the Unix epoch.
    pub started_ns: u64,
    /// Packets (datagrams) or files read.
    pub packets: u64,
    /// Frames published.
    pub frames: u64,
    /// Frames not published: partial rotations, frames the transport could not send.
    pub dropped: u64,
    /// Bad inputs, all kinds together.
    pub malformed: u64,
    /// Packets skipped on purpose (GPS position, IMU, non-UDP).
    pub skipped: u64,
    /// `output.sensor_id` of the driver (tells instances of one driver apart).
    pub sensor_id: u32,
    /// A [`DriverState`].
    pub state: u32,
    /// Driver name (`velodyne`, ...), NUL-terminated.
    pub driver: [u8; DRIVER_NAME_BYTES],
    /// Valid entries of `kind_counts` / `kind_names`.
    pub kind_count: u32,
    /// Zero.
    pub reserved: u32,
    /// Bad inputs per kind (the first [`DRIVER_KINDS`] kinds in name order; `malformed`
    /// counts all of them).
    pub kind_counts: [u64; DRIVER_KINDS],
    /// The kinds' names (`bad_size`, `size_mismatch`, ...), NUL-terminated.
    pub kind_names: [[u8; DRIVER_KIND_NAME_BYTES]; DRIVER_KINDS],
    /// The last warning logged, NUL-terminated UTF-8 (empty: none).
    pub last_warning: [u8; DRIVER_WARNING_BYTES],
}

impl DriverStatusV1 {
    /// The driver name.
    pub fn driver_str(&self) -> &str {
        read_text(&self.driver)
    }

    /// The last warning.
    pub fn last_warning_str(&self) -> &str {
        read_text(&self.last_warning)
    }

    /// The count of bad inputs of `kind` (0 when not among the published kinds).
    pub fn kind(&self, kind: &str) -> u64 {
        let n = (self.kind_count as usize).min(DRIVER_KINDS);
        (0..n)
            .find(|&i| read_text(&self.kind_names[i]) == kind)
            .map_or(0, |i| self.kind_counts[i])
    }
}

/// Field offsets of every type, the single list that the C and Python tests compare with.
/// Each entry: (type, field, offset, size).
pub fn layout_table() -> Vec<(&'static str, &'static str, usize, usize)> {
    use core::mem::{offset_of, size_of};
    macro_rules! f {
        ($t:ty, $name:literal, $field:ident, $fty:ty) => {
            (
                $name,
                stringify!($field),
                offset_of!($t, $field),
                size_of::<$fty>(),
            )
        };
    }
    vec![
        f!(LidarPointV1, "LidarPointV1", x, f32),
        f!(LidarPointV1, "LidarPointV1", y, f32),
        f!(LidarPointV1, "LidarPointV1", z, f32),
        f!(LidarPointV1, "LidarPointV1", intensity, f32),
        f!(LidarPointV1, "LidarPointV1", ring, u16),
        f!(LidarPointV1, "LidarPointV1", column, u16),
        f!(LidarPointV1, "LidarPointV1", time_offset_ns, u32),
        f!(LidarScanV1, "LidarScanV1", sequence, u64),
        f!(LidarScanV1, "LidarScanV1", stamp_ns, u64),
        f!(LidarScanV1, "LidarScanV1", sensor_id, u32),
        f!(LidarScanV1, "LidarScanV1", sensor_model, u32),
        f!(LidarScanV1, "LidarScanV1", point_count, u32),
        f!(LidarScanV1, "LidarScanV1", rings, u16),
        f!(LidarScanV1, "LidarScanV1", columns, u16),
        f!(LidarScanV1, "LidarScanV1", layout, u32),
        f!(LidarScanV1, "LidarScanV1", reserved, u32),
        f!(
            LidarScanV1,
            "LidarScanV1",
            points,
            [LidarPointV1; LIDAR_MAX_POINTS]
        ),
        f!(CameraImageV1, "CameraImageV1", sequence, u64),
        f!(CameraImageV1, "CameraImageV1", stamp_ns, u64),
        f!(CameraImageV1, "CameraImageV1", camera_id, u32),
        f!(CameraImageV1, "CameraImageV1", format, u32),
        f!(CameraImageV1, "CameraImageV1", width, u32),
        f!(CameraImageV1, "CameraImageV1", height, u32),
        f!(CameraImageV1, "CameraImageV1", stride_bytes, u32),
        f!(CameraImageV1, "CameraImageV1", calibration_id, u32),
        f!(CameraImageV1, "CameraImageV1", data_bytes, u32),
        f!(CameraImageV1, "CameraImageV1", reserved, u32),
        f!(
            CameraImageV1,
            "CameraImageV1",
            pixels,
            [u8; CAMERA_MAX_BYTES]
        ),
        f!(PoseV1, "PoseV1", source_sequence, u64),
        f!(PoseV1, "PoseV1", source_stamp_ns, u64),
        f!(PoseV1, "PoseV1", publish_stamp_ns, u64),
        f!(PoseV1, "PoseV1", t_map_sensor, [f64; 16]),
        f!(PoseV1, "PoseV1", covariance, [f64; 36]),
        f!(PoseV1, "PoseV1", confidence, f64),
        f!(PoseV1, "PoseV1", status, u32),
        f!(PoseV1, "PoseV1", segments, u32),
        f!(PoseV1, "PoseV1", matches, u32),
        f!(PoseV1, "PoseV1", clique_size, u32),
        f!(PoseV1, "PoseV1", stage_us, [u32; POSE_STAGES]),
        f!(StatusV1, "StatusV1", stamp_ns, u64),
        f!(StatusV1, "StatusV1", scans_received, u64),
        f!(StatusV1, "StatusV1", scans_localized, u64),
        f!(StatusV1, "StatusV1", scans_rejected, u64),
        f!(StatusV1, "StatusV1", scans_dropped, u64),
        f!(StatusV1, "StatusV1", state, u32),
        f!(StatusV1, "StatusV1", last_error_code, u32),
        f!(StatusV1, "StatusV1", map_segments, u64),
        f!(StatusV1, "StatusV1", message, [u8; STATUS_MESSAGE_BYTES]),
        f!(DriverStatusV1, "DriverStatusV1", stamp_ns, u64),
        f!(DriverStatusV1, "DriverStatusV1", started_ns, u64),
        f!(DriverStatusV1, "DriverStatusV1", packets, u64),
        f!(DriverStatusV1, "DriverStatusV1", frames, u64),
        f!(DriverStatusV1, "DriverStatusV1", dropped, u64),
        f!(DriverStatusV1, "DriverStatusV1", malformed, u64),
        f!(DriverStatusV1, "DriverStatusV1", skipped, u64),
        f!(DriverStatusV1, "DriverStatusV1", sensor_id, u32),
        f!(DriverStatusV1, "DriverStatusV1", state, u32),
        f!(
            DriverStatusV1,
            "DriverStatusV1",
            driver,
            [u8; DRIVER_NAME_BYTES]
        ),
        f!(DriverStatusV1, "DriverStatusV1", kind_count, u32),
        f!(DriverStatusV1, "DriverStatusV1", reserved, u32),
        f!(
            DriverStatusV1,
            "DriverStatusV1",
            kind_counts,
            [u64; DRIVER_KINDS]
        ),
        f!(
            DriverStatusV1,
            "DriverStatusV1",
            kind_names,
            [[u8; DRIVER_KIND_NAME_BYTES]; DRIVER_KINDS]
        ),
        f!(
            DriverStatusV1,
            "DriverStatusV1",
            last_warning,
            [u8; DRIVER_WARNING_BYTES]
        ),
    ]
}

/// Total size of every type: (type, size, alignment).
pub fn size_table() -> Vec<(&'static str, usize, usize)> {
    use core::mem::{align_of, size_of};
    vec![
        (
            "LidarPointV1",
            size_of::<LidarPointV1>(),
            align_of::<LidarPointV1>(),
        ),
        (
            "LidarScanV1",
            size_of::<LidarScanV1>(),
            align_of::<LidarScanV1>(),
        ),
        (
            "CameraImageV1",
            size_of::<CameraImageV1>(),
            align_of::<CameraImageV1>(),
        ),
        ("PoseV1", size_of::<PoseV1>(), align_of::<PoseV1>()),
        ("StatusV1", size_of::<StatusV1>(), align_of::<StatusV1>()),
        (
            "DriverStatusV1",
            size_of::<DriverStatusV1>(),
            align_of::<DriverStatusV1>(),
        ),
    ]
}
