//! Ouster lidar packets: metadata json, pure decoding and assembly into frames.
//!
//! Supported packet formats (`udp_profile_lidar`):
//! - `LEGACY` (firmware ≤ 2.1, e.g. `ouster_example.pcap`): per column a 16-byte header
//!   (timestamp u64, measurement id u16, frame id u16, encoder count u32), 12 bytes per
//!   pixel (range u32 & 0xFFFFF mm, reflectivity u16, signal u16, near-IR u16, reserved)
//!   and a 4-byte status (0xFFFFFFFF = valid); no packet header.
//! - `RNG19_RFL8_SIG16_NIR16` (12 bytes per pixel), `RNG19_RFL8_SIG16_NIR16_DUAL`
//!   (16 bytes, two returns) and `RNG15_RFL8_NIR8` (4 bytes, range in 8 mm units): a
//!   32-byte packet header (packet type u16 = 1, frame id u16, initialisation id u24,
//!   serial number u40, ...), per column a 12-byte header (timestamp u64, measurement id
//!   u16, status u16 with bit 0 = valid), a 32-byte footer.
//!
//! Geometry follows the Ouster SDK (`make_xyz_lut`): encoder angle
//! `θe = 2π (1 − m / W)` for measurement id `m`, beam azimuth `θa = −beam_azimuth_angles`,
//! altitude `φ = beam_altitude_angles`, direction `(cos(θe+θa) cos φ, sin(θe+θa) cos φ,
//! sin φ)`, beam-origin offset `n (cos θe − dx, sin θe − dy, −dz)` with
//! `n = lidar_origin_to_beam_origin_mm`, then `lidar_to_sensor_transform`; points are in
//! the sensor frame, metres. Rings are the beams ordered by altitude (0 = highest);
//! columns are the direction's azimuth in the oneshot convention ([`column_of`]), so a
//! pixel's column already includes its beam's azimuth offset (the metadata's
//! `pixel_shift_by_row` staggering). Only columns inside `column_window` are expected.

use oneshot_frames::{LidarPointV1, SensorModelCode};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::frame::{ScanFrame, column_of};

/// Bytes of a legacy IMU packet (recognised and skipped).
pub const IMU_PACKET_BYTES: usize = 48;

/// Packet format of the lidar data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Firmware ≤ 2.1.
    Legacy,
    /// `RNG19_RFL8_SIG16_NIR16`.
    Single,
    /// `RNG19_RFL8_SIG16_NIR16_DUAL`.
    Dual,
    /// `RNG15_RFL8_NIR8` (low data rate).
    LowData,
}

impl Profile {
    /// From the metadata's `udp_profile_lidar`.
    pub fn from_name(name: &str) -> Option<Profile> {
        match name {
            "LEGACY" => Some(Profile::Legacy),
            "RNG19_RFL8_SIG16_NIR16" => Some(Profile::Single),
            "RNG19_RFL8_SIG16_NIR16_DUAL" => Some(Profile::Dual),
            "RNG15_RFL8_NIR8" => Some(Profile::LowData),
            _ => None,
        }
    }

    fn pixel_bytes(self) -> usize {
        match self {
            Profile::Legacy | Profile::Single => 12,
            Profile::Dual => 16,
            Profile::LowData => 4,
        }
    }

    fn packet_header_bytes(self) -> usize {
        if self == Profile::Legacy { 0 } else { 32 }
    }

    fn column_header_bytes(self) -> usize {
        if self == Profile::Legacy { 16 } else { 12 }
    }

    fn column_footer_bytes(self) -> usize {
        if self == Profile::Legacy { 4 } else { 0 }
    }

    /// Range (mm) and reflectivity of `ret` (0 or 1) of one pixel.
    #[inline]
    fn pixel(self, px: &[u8], ret: usize) -> (u32, u16) {
        let u32_at = |at: usize| u32::from_le_bytes([px[at], px[at + 1], px[at + 2], px[at + 3]]);
        match (self, ret) {
            (Profile::Legacy, _) => (u32_at(0) & 0x000f_ffff, u16::from_le_bytes([px[4], px[5]])),
            (Profile::Single, _) => (u32_at(0) & 0x0007_ffff, u16::from(px[4])),
            (Profile::Dual, 0) => (u32_at(0) & 0x0007_ffff, u16::from(px[3])),
            (Profile::Dual, _) => (u32_at(4) & 0x0007_ffff, u16::from(px[7])),
            (Profile::LowData, _) => (
                u32::from(u16::from_le_bytes([px[0], px[1]]) & 0x7fff) * 8,
                u16::from(px[2]),
            ),
        }
    }
}

/// A metadata json that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetadataError {
    /// Not json.
    #[error("metadata is not json: {0}")]
    Json(String),
    /// A key is missing or has a bad value.
    #[error("metadata key '{key}': {why}")]
    Key {
        /// The key.
        key: &'static str,
        /// What is wrong.
        why: String,
    },
}

/// The parts of an Ouster metadata json the decoder uses. Both the flat layout of
/// firmware 2.x / SDK ≤ 0.10 and the nested one (`beam_intrinsics`, `lidar_data_format`,
/// `config_params`, `lidar_intrinsics`, `sensor_info`) are read.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    /// Beam elevations, degrees, in pixel order.
    pub beam_altitude_angles: Vec<f64>,
    /// Beam azimuth offsets, degrees, in pixel order.
    pub beam_azimuth_angles: Vec<f64>,
    /// Columns of a full frame (from `columns_per_frame` or `lidar_mode`).
    pub columns_per_frame: usize,
    /// Columns per packet (16 unless the json says otherwise).
    pub columns_per_packet: usize,
    /// Pixels per column (the beams).
    pub pixels_per_column: usize,
    /// First and last measurement id sent (inclusive).
    pub column_window: (usize, usize),
    /// Packet format.
    pub profile: Profile,
    /// Distance from the lidar origin to the beam origin, mm (12.163 for OS-1 when the
    /// json does not say).
    pub lidar_origin_to_beam_origin_mm: f64,
    /// Lidar → sensor frame, 4×4 row-major, translation in mm.
    pub lidar_to_sensor_transform: [f64; 16],
    /// The sensor's initialisation id, when the json has one (checked against packets).
    pub initialization_id: Option<u32>,
    /// Product line (`OS-0-32-U1`, ...), when given.
    pub prod_line: Option<String>,
}

fn get<'a>(v: &'a Value, paths: &[&[&str]]) -> Option<&'a Value> {
    paths.iter().find_map(|p| {
        let mut cur = v;
        for k in *p {
            cur = cur.get(k)?;
        }
        Some(cur)
    })
}

fn f64_array(
    v: &Value,
    key: &'static str,
    paths: &[&[&str]],
) -> Result<Option<Vec<f64>>, MetadataError> {
    let Some(a) = get(v, paths) else {
        return Ok(None);
    };
    let bad = |why: &str| MetadataError::Key {
        key,
        why: why.to_string(),
    };
    let a = a.as_array().ok_or_else(|| bad("not an array"))?;
    let out: Vec<f64> = a
        .iter()
        .map(|x| {
            x.as_f64()
                .filter(|f| f.is_finite())
                .ok_or_else(|| bad("not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    Ok(Some(out))
}

fn usize_at(
    v: &Value,
    key: &'static str,
    paths: &[&[&str]],
) -> Result<Option<usize>, MetadataError> {
    match get(v, paths) {
        None => Ok(None),
        Some(x) => x
            .as_u64()
            .and_then(|u| usize::try_from(u).ok())
            .map(Some)
            .ok_or(MetadataError::Key {
                key,
                why: format!("{x} is not a non-negative integer"),
            }),
    }
}

/// The OS-1's lidar-to-sensor transform (a half turn about z, 36.18 mm up), used when the
/// json does not give one.
pub const DEFAULT_LIDAR_TO_SENSOR: [f64; 16] = [
    -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 36.18, 0.0, 0.0, 0.0, 1.0,
];

impl Metadata {
    /// Parses and validates a metadata json.
    pub fn parse(text: &str) -> Result<Metadata, MetadataError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| MetadataError::Json(e.to_string()))?;
        let key = |key: &'static str, why: String| MetadataError::Key { key, why };
        let alt = f64_array(
            &v,
            "beam_altitude_angles",
            &[
                &["beam_altitude_angles"],
                &["beam_intrinsics", "beam_altitude_angles"],
            ],
        )?
        .ok_or_else(|| key("beam_altitude_angles", "missing".into()))?;
        let az = f64_array(
            &v,
            "beam_azimuth_angles",
            &[
                &["beam_azimuth_angles"],
                &["beam_intrinsics", "beam_azimuth_angles"],
            ],
        )?
        .ok_or_else(|| key("beam_azimuth_angles", "missing".into()))?;
        if alt.is_empty() || alt.len() > 256 {
            return Err(key(
                "beam_altitude_angles",
                format!("{} beams (1..=256 expected)", alt.len()),
            ));
        }
        if az.len() != alt.len() {
            return Err(key(
                "beam_azimuth_angles",
                format!("{} entries for {} beams", az.len(), alt.len()),
            ));
        }
        if alt.iter().chain(&az).any(|a| a.abs() > 90.0) {
            return Err(key("beam_altitude_angles", "angles beyond ±90°".into()));
        }
        // `data_format` (flat layout) or `lidar_data_format` (nested layout).
        let in_format =
            |k: &'static str| get(&v, &[&["data_format", k], &["lidar_data_format", k]]);
        let lookup_usize = |k: &'static str| -> Result<Option<usize>, MetadataError> {
            usize_at(&v, k, &[&["data_format", k], &["lidar_data_format", k]])
        };
        let mode_w = get(&v, &[&["lidar_mode"], &["config_params", "lidar_mode"]])
            .and_then(Value::as_str)
            .map(|m| {
                m.split('x')
                    .next()
                    .and_then(|w| w.parse::<usize>().ok())
                    .ok_or_else(|| key("lidar_mode", format!("'{m}' is not WIDTHxRATE")))
            })
            .transpose()?;
        let columns_per_frame = lookup_usize("columns_per_frame")?
            .or(mode_w)
            .ok_or_else(|| key("columns_per_frame", "missing (and no lidar_mode)".into()))?;
        if !(16..=8192).contains(&columns_per_frame) {
            return Err(key(
                "columns_per_frame",
                format!("{columns_per_frame} outside 16..=8192"),
            ));
        }
        let columns_per_packet = lookup_usize("columns_per_packet")?.unwrap_or(16);
        if !(1..=128).contains(&columns_per_packet) {
            return Err(key(
                "columns_per_packet",
                format!("{columns_per_packet} outside 1..=128"),
            ));
        }
        let pixels_per_column = lookup_usize("pixels_per_column")?.unwrap_or(alt.len());
        if pixels_per_column != alt.len() {
            return Err(key(
                "pixels_per_column",
                format!("{pixels_per_column} but {} beam angles", alt.len()),
            ));
        }
        let window = {
            match in_format("column_window") {
                None => (0, columns_per_frame - 1),
                Some(w) => {
                    let pair = w
                        .as_array()
                        .filter(|a| a.len() == 2)
                        .and_then(|a| Some((a[0].as_u64()? as usize, a[1].as_u64()? as usize)))
                        .ok_or_else(|| key("column_window", format!("{w} is not [first, last]")))?;
                    if pair.0 >= columns_per_frame || pair.1 >= columns_per_frame {
                        return Err(key(
                            "column_window",
                            format!("{w} outside 0..{columns_per_frame}"),
                        ));
                    }
                    pair
                }
            }
        };
        let profile_name = in_format("udp_profile_lidar")
            .or_else(|| get(&v, &[&["config_params", "udp_profile_lidar"]]))
            .and_then(Value::as_str)
            .unwrap_or("LEGACY");
        let profile = Profile::from_name(profile_name).ok_or_else(|| {
            key(
                "udp_profile_lidar",
                format!("unsupported profile '{profile_name}'"),
            )
        })?;
        let n = match get(
            &v,
            &[
                &["lidar_origin_to_beam_origin_mm"],
                &["beam_intrinsics", "lidar_origin_to_beam_origin_mm"],
            ],
        ) {
            None => 12.163,
            Some(x) => x
                .as_f64()
                .filter(|f| f.is_finite() && f.abs() < 1000.0)
                .ok_or_else(|| {
                    key(
                        "lidar_origin_to_beam_origin_mm",
                        format!("{x} is not a distance"),
                    )
                })?,
        };
        let t = match f64_array(
            &v,
            "lidar_to_sensor_transform",
            &[
                &["lidar_to_sensor_transform"],
                &["lidar_intrinsics", "lidar_to_sensor_transform"],
            ],
        )? {
            None => DEFAULT_LIDAR_TO_SENSOR,
            Some(a) => a.try_into().map_err(|a: Vec<f64>| {
                key(
                    "lidar_to_sensor_transform",
                    format!("{} numbers, not 16", a.len()),
                )
            })?,
        };
        let initialization_id = match get(
            &v,
            &[
                &["initialization_id"],
                &["sensor_info", "initialization_id"],
            ],
        ) {
            None => None,
            Some(x) => Some(
                x.as_u64()
                    .and_then(|u| u32::try_from(u).ok())
                    .ok_or_else(|| key("initialization_id", format!("{x} is not an integer")))?,
            ),
        };
        let prod_line = get(&v, &[&["prod_line"], &["sensor_info", "prod_line"]])
            .and_then(Value::as_str)
            .map(str::to_string);
        Ok(Metadata {
            beam_altitude_angles: alt,
            beam_azimuth_angles: az,
            columns_per_frame,
            columns_per_packet,
            pixels_per_column,
            column_window: window,
            profile,
            lidar_origin_to_beam_origin_mm: n,
            lidar_to_sensor_transform: t,
            initialization_id,
            prod_line,
        })
    }

    /// Bytes of one lidar packet of this format.
    pub fn packet_bytes(&self) -> usize {
        let p = self.profile;
        2 * p.packet_header_bytes()
            + self.columns_per_packet
                * (p.column_header_bytes()
                    + self.pixels_per_column * p.pixel_bytes()
                    + p.column_footer_bytes())
    }

    /// Measurement ids a whole frame holds (the column window, which may wrap).
    pub fn window_columns(&self) -> usize {
        let (a, b) = self.column_window;
        if b >= a {
            b - a + 1
        } else {
            self.columns_per_frame - a + b + 1
        }
    }

    fn in_window(&self, m: usize) -> bool {
        let (a, b) = self.column_window;
        if b >= a {
            (a..=b).contains(&m)
        } else {
            m >= a || m <= b
        }
    }

    /// The frame contract's model code, from the product line or the beam count.
    pub fn model_code(&self) -> SensorModelCode {
        let line = self
            .prod_line
            .as_deref()
            .unwrap_or("")
            .replace('-', "")
            .to_ascii_uppercase();
        match (self.pixels_per_column, line.get(..3)) {
            (32, Some("OS0")) => SensorModelCode::Os0_32,
            (64, Some("OS1") | None) => SensorModelCode::Os1_64,
            (128, Some("OS1") | None) => SensorModelCode::Os1_128,
            _ => SensorModelCode::Custom,
        }
    }
}

/// Which returns of a dual-return profile become points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OusterReturns {
    /// The first (strongest) return.
    #[default]
    First,
    /// Both returns (the second only where it is nonzero).
    Both,
}

/// Where frame times come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OusterTime {
    /// Host (capture) time of the frame's first packet.
    #[default]
    Host,
    /// The first column's timestamp as nanoseconds since the epoch (sensor in PTP mode).
    Sensor,
}

/// Decoder settings (`[ouster]` of the driver's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OusterConfig {
    /// `first` or `both` (dual-return profile).
    pub returns: OusterReturns,
    /// Returns closer than this are dropped.
    pub min_range_m: f32,
    /// Returns farther than this are dropped.
    pub max_range_m: f32,
    /// `host` or `sensor`.
    pub time_source: OusterTime,
}

impl Default for OusterConfig {
    fn default() -> Self {
        OusterConfig {
            returns: OusterReturns::First,
            min_range_m: 0.0,
            max_range_m: 1000.0,
            time_source: OusterTime::Host,
        }
    }
}

/// Why an Ouster packet was rejected. [`OusterError::kind`] names the counter.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OusterError {
    /// The size is not the metadata's packet size: a truncated packet or a metadata json
    /// of another sensor, mode or profile.
    #[error(
        "packet of {len} bytes; the metadata ({profile:?}, {columns} columns × {pixels} pixels) gives {expected}: truncated packet or metadata of another sensor"
    )]
    Size {
        /// Its length.
        len: usize,
        /// The metadata's packet size.
        expected: usize,
        /// The metadata's profile.
        profile: Profile,
        /// Columns per packet.
        columns: usize,
        /// Pixels per column.
        pixels: usize,
    },
    /// A packet header whose type is not 1 (lidar data).
    #[error("packet type {0} at byte offset 0 is not 1 (lidar data)")]
    PacketType(u16),
    /// The packet's initialisation id is not the metadata's.
    #[error(
        "packet initialisation id {packet} (byte offset 4) differs from the metadata's {metadata}"
    )]
    InitId {
        /// In the packet.
        packet: u32,
        /// In the metadata.
        metadata: u32,
    },
    /// A valid column whose measurement id is past the frame's width.
    #[error(
        "column {column} (byte offset {offset}) has measurement id {id} >= {width} columns per frame"
    )]
    MeasurementId {
        /// Column of the packet.
        column: usize,
        /// Its byte offset.
        offset: usize,
        /// The id.
        id: u16,
        /// Columns per frame.
        width: usize,
    },
}

impl OusterError {
    /// Counter name of this kind of rejection.
    pub fn kind(&self) -> &'static str {
        match self {
            OusterError::Size { .. } => "size_mismatch",
            OusterError::PacketType(_) => "bad_packet_type",
            OusterError::InitId { .. } => "init_id_mismatch",
            OusterError::MeasurementId { .. } => "bad_measurement_id",
        }
    }
}

/// What [`OusterAssembler::push`] did with a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OusterPushed {
    /// A lidar packet: valid columns and points added.
    Lidar {
        /// Valid columns.
        columns: usize,
        /// Points added.
        points: usize,
    },
    /// An IMU packet, skipped.
    Imu,
}

/// Precomputed per-pixel geometry.
struct Lut {
    /// direction (3) and offset (3), metres per mm and metres, per pixel `u * W + m`.
    dir_off: Vec<[f32; 6]>,
    column: Vec<u16>,
    ring: Vec<u16>,
}

fn lut(meta: &Metadata) -> Lut {
    let w = meta.columns_per_frame;
    let h = meta.pixels_per_column;
    let n = meta.lidar_origin_to_beam_origin_mm;
    let t = &meta.lidar_to_sensor_transform;
    let rot = |v: [f64; 3]| -> [f64; 3] {
        [
            t[0] * v[0] + t[1] * v[1] + t[2] * v[2],
            t[4] * v[0] + t[5] * v[1] + t[6] * v[2],
            t[8] * v[0] + t[9] * v[1] + t[10] * v[2],
        ]
    };
    let mut dir_off = Vec::with_capacity(w * h);
    let mut column = Vec::with_capacity(w * h);
    let cols = u16::try_from(w).unwrap_or(u16::MAX);
    for u in 0..h {
        let az = -meta.beam_azimuth_angles[u].to_radians();
        let alt = meta.beam_altitude_angles[u].to_radians();
        for m in 0..w {
            let enc = std::f64::consts::TAU * (1.0 - m as f64 / w as f64);
            let d = [
                (enc + az).cos() * alt.cos(),
                (enc + az).sin() * alt.cos(),
                alt.sin(),
            ];
            let o = [n * (enc.cos() - d[0]), n * (enc.sin() - d[1]), -n * d[2]];
            let dr = rot(d);
            let or = rot(o);
            dir_off.push([
                (dr[0] * 1e-3) as f32,
                (dr[1] * 1e-3) as f32,
                (dr[2] * 1e-3) as f32,
                ((or[0] + t[3]) * 1e-3) as f32,
                ((or[1] + t[7]) * 1e-3) as f32,
                ((or[2] + t[11]) * 1e-3) as f32,
            ]);
            column.push(column_of(dr[1].atan2(dr[0]) as f32, cols));
        }
    }
    let mut order: Vec<usize> = (0..h).collect();
    order.sort_by(|&a, &b| meta.beam_altitude_angles[b].total_cmp(&meta.beam_altitude_angles[a]));
    let mut ring = vec![0u16; h];
    for (r, &u) in order.iter().enumerate() {
        ring[u] = r as u16;
    }
    Lut {
        dir_off,
        column,
        ring,
    }
}

/// Decodes packets and assembles frames by frame id.
pub struct OusterAssembler {
    meta: Metadata,
    cfg: OusterConfig,
    lut: Lut,
    packet_bytes: usize,
    current: Option<Current>,
}

struct Current {
    frame_id: u16,
    frame: ScanFrame,
    seen: Vec<bool>,
    seen_count: usize,
    first_col_ts: Option<u64>,
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

impl OusterAssembler {
    /// A new assembler for sensors described by `meta`.
    pub fn new(meta: Metadata, cfg: OusterConfig) -> OusterAssembler {
        OusterAssembler {
            lut: lut(&meta),
            packet_bytes: meta.packet_bytes(),
            meta,
            cfg,
            current: None,
        }
    }

    /// The metadata.
    pub fn metadata(&self) -> &Metadata {
        &self.meta
    }

    /// Decodes one UDP payload received at `host_ns`; every frame it closes (a new frame
    /// id) is pushed onto `out`, complete when all columns of the window arrived.
    pub fn push(
        &mut self,
        payload: &[u8],
        host_ns: u64,
        out: &mut Vec<ScanFrame>,
    ) -> Result<OusterPushed, OusterError> {
        let meta = &self.meta;
        if payload.len() != self.packet_bytes {
            if payload.len() == IMU_PACKET_BYTES {
                return Ok(OusterPushed::Imu);
            }
            return Err(OusterError::Size {
                len: payload.len(),
                expected: self.packet_bytes,
                profile: meta.profile,
                columns: meta.columns_per_packet,
                pixels: meta.pixels_per_column,
            });
        }
        let p = meta.profile;
        let w = meta.columns_per_frame;
        let h = meta.pixels_per_column;
        let col_bytes = p.column_header_bytes() + h * p.pixel_bytes() + p.column_footer_bytes();
        let hdr = p.packet_header_bytes();
        let mut packet_frame_id = None;
        if p != Profile::Legacy {
            let ptype = u16_at(payload, 0);
            if ptype != 1 {
                return Err(OusterError::PacketType(ptype));
            }
            let init = u32_at(payload, 4) & 0x00ff_ffff;
            if let Some(m) = meta.initialization_id
                && m != init
            {
                return Err(OusterError::InitId {
                    packet: init,
                    metadata: m,
                });
            }
            packet_frame_id = Some(u16_at(payload, 2));
        }
        // Validate every column before any is used: a bad packet adds nothing.
        for c in 0..meta.columns_per_packet {
            let base = hdr + c * col_bytes;
            let (valid, id) = self.column_status(payload, base, col_bytes);
            if valid && usize::from(id) >= w {
                return Err(OusterError::MeasurementId {
                    column: c,
                    offset: base,
                    id,
                    width: w,
                });
            }
        }
        let (mut columns, mut points) = (0, 0);
        for c in 0..meta.columns_per_packet {
            let base = hdr + c * col_bytes;
            let (valid, id) = self.column_status(payload, base, col_bytes);
            let m = usize::from(id);
            if !valid || !self.meta.in_window(m) {
                continue;
            }
            let frame_id = packet_frame_id.unwrap_or_else(|| u16_at(payload, base + 10));
            if self
                .current
                .as_ref()
                .is_some_and(|cur| cur.frame_id != frame_id)
                && let Some(done) = self.current.take()
            {
                out.push(self.close(done));
            }
            if self.current.is_none() {
                let mut frame = ScanFrame::new(
                    self.meta.model_code(),
                    u16::try_from(h).unwrap_or(u16::MAX),
                    u16::try_from(w).unwrap_or(u16::MAX),
                );
                frame.stamp_ns = host_ns;
                self.current = Some(Current {
                    frame_id,
                    frame,
                    seen: vec![false; w],
                    seen_count: 0,
                    first_col_ts: None,
                });
            }
            let col_ts = u64_at(payload, base);
            let Some(cur) = self.current.as_mut() else {
                continue;
            };
            if cur.seen[m] {
                continue; // a repeated column: keep the first
            }
            cur.seen[m] = true;
            cur.seen_count += 1;
            columns += 1;
            let first_ts = *cur.first_col_ts.get_or_insert_with(|| {
                if self.cfg.time_source == OusterTime::Sensor {
                    cur.frame.stamp_ns = col_ts;
                }
                col_ts
            });
            let dt = u32::try_from(col_ts.saturating_sub(first_ts)).unwrap_or(u32::MAX);
            let px0 = base + p.column_header_bytes();
            let returns = if p == Profile::Dual && self.cfg.returns == OusterReturns::Both {
                2
            } else {
                1
            };
            for u in 0..h {
                let px = &payload[px0 + u * p.pixel_bytes()..px0 + (u + 1) * p.pixel_bytes()];
                let i = u * w + m;
                for ret in 0..returns {
                    let (r_mm, refl) = p.pixel(px, ret);
                    if r_mm == 0 {
                        continue;
                    }
                    let r_m = r_mm as f32 * 1e-3;
                    if !(r_m >= self.cfg.min_range_m && r_m <= self.cfg.max_range_m) {
                        continue;
                    }
                    let l = &self.lut.dir_off[i];
                    let r = r_mm as f32;
                    cur.frame.push(LidarPointV1 {
                        x: l[0] * r + l[3],
                        y: l[1] * r + l[4],
                        z: l[2] * r + l[5],
                        intensity: f32::from(refl),
                        ring: self.lut.ring[u],
                        column: self.lut.column[i],
                        time_offset_ns: dt,
                    });
                    points += 1;
                }
            }
        }
        Ok(OusterPushed::Lidar { columns, points })
    }

    /// (valid, measurement id) of the column at `base`.
    fn column_status(&self, payload: &[u8], base: usize, col_bytes: usize) -> (bool, u16) {
        let id = u16_at(payload, base + 8);
        let valid = match self.meta.profile {
            Profile::Legacy => u32_at(payload, base + col_bytes - 4) == 0xffff_ffff,
            _ => u16_at(payload, base + 10) & 1 == 1,
        };
        (valid, id)
    }

    /// Closes the frame in progress (end of a capture).
    pub fn finish(&mut self) -> Option<ScanFrame> {
        let c = self.current.take()?;
        Some(self.close(c))
    }

    fn close(&self, c: Current) -> ScanFrame {
        let mut f = c.frame;
        f.complete = c.seen_count == self.meta.window_columns();
        f
    }
}

#[cfg(test)]
mod tests;
