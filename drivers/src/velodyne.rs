//! Velodyne VLP-16 and HDL-32E packets: pure decoding and assembly into rotations.
//!
//! A data packet is 1206 bytes: 12 blocks of 100 bytes (flag `0xFFEE`, azimuth in
//! hundredths of a degree, then 32 channels of distance in 2 mm units and an 8-bit
//! reflectivity), a 4-byte timestamp (µs past the top of the hour, time of the first
//! firing), a return-mode byte (`0x37` strongest, `0x38` last, `0x39` dual) and a product
//! byte (`0x22` VLP-16, `0x21` HDL-32E). A VLP-16 block holds two firing sequences of 16
//! lasers (55.296 µs apart, lasers 2.304 µs apart); an HDL-32E block one sequence of 32
//! lasers (46.08 µs, lasers 1.152 µs apart). In dual mode consecutive blocks are pairs
//! (even: last return, odd: strongest or second strongest) with one azimuth. Position
//! packets (512 bytes, GPS NMEA) are recognised and skipped.
//!
//! Azimuths of the individual firings are interpolated between blocks; rings come from
//! the datasheet elevations through the `oneshot::sensor` tables (`vlp16`, `hdl32`;
//! ring 0 = highest beam); columns follow the oneshot convention ([`column_of`]).
//! Coordinates: x forward, y left, z up (`x = r cos ω cos α`, `y = -r cos ω sin α`,
//! `z = r sin ω`, α the clockwise azimuth).

use oneshot::sensor::SensorModel;
use oneshot_frames::{LidarPointV1, SensorModelCode};
use serde::{Deserialize, Serialize};

use crate::frame::{ScanFrame, column_of};

/// Bytes of a data packet.
pub const DATA_PACKET_BYTES: usize = 1206;
/// Bytes of a position (GPS) packet.
pub const POSITION_PACKET_BYTES: usize = 512;
/// Blocks per data packet.
pub const BLOCKS: usize = 12;
/// Channels per block.
pub const CHANNELS: usize = 32;
const BLOCK_BYTES: usize = 100;
const BLOCK_FLAG: u16 = 0xEEFF; // bytes FF EE read little-endian
/// µs in an hour: the packet timestamp counts from the top of the hour.
const HOUR_US: u32 = 3_600_000_000;

/// VLP-16 laser elevations in firing order (datasheet), degrees.
pub const VLP16_LASER_ELEVATIONS_DEG: [f32; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];

/// HDL-32E laser elevations in firing order (datasheet), degrees.
pub const HDL32_LASER_ELEVATIONS_DEG: [f32; 32] = [
    -30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00, -24.00, -2.67,
    -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33, 4.00, -16.00, 5.33, -14.67,
    6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67,
];

/// A supported Velodyne product.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Product {
    /// VLP-16 (Puck), product byte 0x22.
    Vlp16,
    /// HDL-32E, product byte 0x21.
    Hdl32,
}

impl Product {
    /// The product for a packet's product byte.
    pub fn from_id(id: u8) -> Option<Product> {
        match id {
            0x22 => Some(Product::Vlp16),
            0x21 => Some(Product::Hdl32),
            _ => None,
        }
    }

    /// Its product byte.
    pub fn id(self) -> u8 {
        match self {
            Product::Vlp16 => 0x22,
            Product::Hdl32 => 0x21,
        }
    }

    /// Lasers.
    pub fn lasers(self) -> usize {
        match self {
            Product::Vlp16 => 16,
            Product::Hdl32 => 32,
        }
    }

    /// Laser elevations in firing order.
    pub fn elevations_deg(self) -> &'static [f32] {
        match self {
            Product::Vlp16 => &VLP16_LASER_ELEVATIONS_DEG,
            Product::Hdl32 => &HDL32_LASER_ELEVATIONS_DEG,
        }
    }

    /// The `oneshot::sensor` table name.
    pub fn table_name(self) -> &'static str {
        match self {
            Product::Vlp16 => "vlp16",
            Product::Hdl32 => "hdl32",
        }
    }

    /// The frame contract's model code.
    pub fn model_code(self) -> SensorModelCode {
        match self {
            Product::Vlp16 => SensorModelCode::Vlp16,
            Product::Hdl32 => SensorModelCode::Hdl32,
        }
    }

    /// Time between firing sequences (µs) and between lasers of one sequence (µs).
    fn timing_us(self) -> (f32, f32) {
        match self {
            Product::Vlp16 => (55.296, 2.304),
            Product::Hdl32 => (46.08, 1.152),
        }
    }
}

/// Which product the decoder assumes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// From each packet's product byte; unknown bytes are rejected.
    #[default]
    Auto,
    /// Always VLP-16, whatever the product byte says.
    Vlp16,
    /// Always HDL-32E.
    Hdl32,
}

/// The sensor's return mode (packet byte 1204).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReturnMode {
    /// 0x37.
    Strongest,
    /// 0x38.
    Last,
    /// 0x39: blocks come in pairs.
    Dual,
}

/// Which returns of a dual-return packet become points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnSelect {
    /// The stronger of the pair (higher reflectivity; the last return on a tie).
    #[default]
    Strongest,
    /// The last return.
    Last,
    /// Both, without the duplicate when they are the same return.
    Both,
}

/// Why a Velodyne packet was rejected. [`VelodyneError::kind`] names the counter.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VelodyneError {
    /// Neither a data (1206 bytes) nor a position (512 bytes) packet.
    #[error("packet of {len} bytes is neither a data (1206) nor a position (512) packet")]
    Size {
        /// Its length.
        len: usize,
    },
    /// A block does not start with 0xFFEE.
    #[error("block {block} at byte offset {offset} has flag {flag:#06x}, not 0xffee")]
    BlockFlag {
        /// Block index.
        block: usize,
        /// Byte offset of the block.
        offset: usize,
        /// The flag read (big-endian as on the wire).
        flag: u16,
    },
    /// A block azimuth of 360° or more.
    #[error("block {block} at byte offset {offset} has azimuth {azimuth_cdeg} (>= 36000)")]
    Azimuth {
        /// Block index.
        block: usize,
        /// Byte offset of the block.
        offset: usize,
        /// The raw azimuth in hundredths of a degree.
        azimuth_cdeg: u16,
    },
    /// Dual-mode blocks of one pair with different azimuths.
    #[error("dual-return blocks {block} and {} differ in azimuth", block + 1)]
    DualPair {
        /// First block of the pair.
        block: usize,
    },
    /// A return-mode byte other than 0x37, 0x38, 0x39.
    #[error("unknown return mode byte {mode:#04x} at byte offset 1204")]
    ReturnMode {
        /// The byte.
        mode: u8,
    },
    /// A product byte that is not a supported product (with `model = auto`).
    #[error(
        "unknown product byte {id:#04x} at byte offset 1205 (known: 0x22 VLP-16, 0x21 HDL-32E)"
    )]
    Product {
        /// The byte.
        id: u8,
    },
    /// A timestamp past the end of the hour.
    #[error("timestamp {us} µs at byte offset 1200 is past the hour")]
    Timestamp {
        /// The value.
        us: u32,
    },
}

impl VelodyneError {
    /// Counter name of this kind of rejection.
    pub fn kind(&self) -> &'static str {
        match self {
            VelodyneError::Size { .. } => "bad_size",
            VelodyneError::BlockFlag { .. } => "bad_block_flag",
            VelodyneError::Azimuth { .. } => "bad_azimuth",
            VelodyneError::DualPair { .. } => "bad_dual_pair",
            VelodyneError::ReturnMode { .. } => "unknown_return_mode",
            VelodyneError::Product { .. } => "unknown_product",
            VelodyneError::Timestamp { .. } => "bad_timestamp",
        }
    }
}

/// A validated data packet.
#[derive(Debug, Clone, Copy)]
pub struct DataPacket<'a> {
    bytes: &'a [u8],
    /// µs past the top of the hour of the first firing.
    pub timestamp_us: u32,
    /// Return mode.
    pub return_mode: ReturnMode,
    /// Product byte.
    pub product_id: u8,
}

/// A parsed packet.
#[derive(Debug, Clone, Copy)]
pub enum Packet<'a> {
    /// Returns.
    Data(DataPacket<'a>),
    /// A position (GPS) packet: recognised, not decoded.
    Position,
}

fn le16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// Parses and validates one UDP payload.
pub fn parse(payload: &[u8]) -> Result<Packet<'_>, VelodyneError> {
    match payload.len() {
        POSITION_PACKET_BYTES => return Ok(Packet::Position),
        DATA_PACKET_BYTES => {}
        len => return Err(VelodyneError::Size { len }),
    }
    let return_mode = match payload[1204] {
        0x37 => ReturnMode::Strongest,
        0x38 => ReturnMode::Last,
        0x39 => ReturnMode::Dual,
        mode => return Err(VelodyneError::ReturnMode { mode }),
    };
    for block in 0..BLOCKS {
        let offset = block * BLOCK_BYTES;
        let flag = le16(payload, offset);
        if flag != BLOCK_FLAG {
            return Err(VelodyneError::BlockFlag {
                block,
                offset,
                flag: flag.swap_bytes(),
            });
        }
        let azimuth_cdeg = le16(payload, offset + 2);
        if azimuth_cdeg >= 36000 {
            return Err(VelodyneError::Azimuth {
                block,
                offset,
                azimuth_cdeg,
            });
        }
    }
    if return_mode == ReturnMode::Dual {
        for block in (0..BLOCKS).step_by(2) {
            if le16(payload, block * BLOCK_BYTES + 2)
                != le16(payload, (block + 1) * BLOCK_BYTES + 2)
            {
                return Err(VelodyneError::DualPair { block });
            }
        }
    }
    let timestamp_us =
        u32::from_le_bytes([payload[1200], payload[1201], payload[1202], payload[1203]]);
    if timestamp_us >= HOUR_US {
        return Err(VelodyneError::Timestamp { us: timestamp_us });
    }
    Ok(Packet::Data(DataPacket {
        bytes: payload,
        timestamp_us,
        return_mode,
        product_id: payload[1205],
    }))
}

impl DataPacket<'_> {
    /// Azimuth of `block` in hundredths of a degree.
    pub fn azimuth_cdeg(&self, block: usize) -> u16 {
        le16(self.bytes, block * BLOCK_BYTES + 2)
    }

    /// Raw distance (2 mm units, 0 = no return) and reflectivity of one channel.
    pub fn channel(&self, block: usize, channel: usize) -> (u16, u8) {
        let at = block * BLOCK_BYTES + 4 + channel * 3;
        (le16(self.bytes, at), self.bytes[at + 2])
    }

    /// Channels with a return (distance ≠ 0), all blocks.
    pub fn nonzero_returns(&self) -> usize {
        (0..BLOCKS)
            .flat_map(|b| (0..CHANNELS).map(move |c| (b, c)))
            .filter(|&(b, c)| self.channel(b, c).0 != 0)
            .count()
    }
}

/// One decoded return before it becomes a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    /// Laser in firing order.
    pub laser: u8,
    /// Interpolated clockwise azimuth, degrees in [0, 360).
    pub azimuth_deg: f32,
    /// Metres.
    pub distance_m: f32,
    /// Calibrated reflectivity, 0..255.
    pub reflectivity: u8,
    /// After the packet's first firing, ns.
    pub time_offset_ns: u32,
}

/// Calls `f` for every return of `packet` decoded as `product`, in firing order, with
/// `select` applied to dual-return pairs. Distances of 0 (no return) are skipped.
pub fn returns(
    packet: &DataPacket<'_>,
    product: Product,
    select: ReturnSelect,
    mut f: impl FnMut(Return),
) {
    let dual = packet.return_mode == ReturnMode::Dual;
    let step = if dual { 2 } else { 1 };
    let lasers = product.lasers();
    let sequences = CHANNELS / lasers; // 2 for VLP-16, 1 for HDL-32E
    let (seq_us, laser_us) = product.timing_us();
    let block_us = seq_us * sequences as f32;
    let firings = BLOCKS / step;
    // Azimuth advance per firing block (hundredths of a degree), from the next block;
    // the last block uses the previous gap. Implausible gaps (> 5°) interpolate as 0.
    let gap = |i: usize| -> f32 {
        let (a, b) = if i + 1 < firings {
            (i, i + 1)
        } else {
            (i.saturating_sub(1), i)
        };
        if a == b {
            return 0.0;
        }
        let d = (i32::from(packet.azimuth_cdeg(b * step))
            - i32::from(packet.azimuth_cdeg(a * step)))
        .rem_euclid(36000);
        if d > 500 { 0.0 } else { d as f32 }
    };
    for i in 0..firings {
        let block = i * step;
        let az0 = f32::from(packet.azimuth_cdeg(block));
        let g = gap(i);
        for ch in 0..CHANNELS {
            let laser = ch % lasers;
            let seq = ch / lasers;
            let t_us = seq as f32 * seq_us + laser as f32 * laser_us;
            let (d_raw, refl) = if dual {
                let a = packet.channel(block, ch);
                let b = packet.channel(block + 1, ch);
                match select {
                    ReturnSelect::Last => a,
                    ReturnSelect::Strongest => {
                        if a.0 == 0 || (b.0 != 0 && b.1 > a.1) {
                            b
                        } else {
                            a
                        }
                    }
                    ReturnSelect::Both => {
                        if b.0 != 0 && b != a {
                            emit(&mut f, laser, az0, g, t_us, block_us, i, b);
                        }
                        a
                    }
                }
            } else {
                packet.channel(block, ch)
            };
            emit(&mut f, laser, az0, g, t_us, block_us, i, (d_raw, refl));
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn emit(
    f: &mut impl FnMut(Return),
    laser: usize,
    az0_cdeg: f32,
    gap_cdeg: f32,
    t_us: f32,
    block_us: f32,
    firing: usize,
    (d_raw, refl): (u16, u8),
) {
    if d_raw == 0 {
        return;
    }
    let mut az = (az0_cdeg + gap_cdeg * t_us / block_us) * 0.01;
    if az >= 360.0 {
        az -= 360.0;
    }
    f(Return {
        laser: laser as u8,
        azimuth_deg: az,
        distance_m: f32::from(d_raw) * 0.002,
        reflectivity: refl,
        time_offset_ns: ((firing as f32 * block_us + t_us) * 1000.0).round() as u32,
    });
}

/// Where frame times come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TimeSource {
    /// The packet's µs-past-the-hour, with the hour taken from the host (or capture)
    /// clock nearest to it: for a sensor synchronised to GPS/PPS or PTP.
    Sensor,
    /// The host (or capture) time of the packet (plus the firing offsets within it).
    #[default]
    Host,
}

/// The time of a packet stamped `toh_us` past the hour, given a host time within half an
/// hour of it.
pub fn sensor_time_ns(host_ns: u64, toh_us: u32) -> u64 {
    const HOUR_NS: u64 = 3_600_000_000_000;
    let base = host_ns - host_ns % HOUR_NS;
    let t = base.saturating_add(u64::from(toh_us) * 1000);
    if t > host_ns.saturating_add(HOUR_NS / 2) {
        t.saturating_sub(HOUR_NS)
    } else if t.saturating_add(HOUR_NS / 2) < host_ns {
        t.saturating_add(HOUR_NS)
    } else {
        t
    }
}

/// Decoder and assembly settings (the `[velodyne]` section of the driver's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VelodyneConfig {
    /// `auto` (product byte), `vlp16` or `hdl32`.
    pub model: Model,
    /// Dual-return selection: `strongest`, `last` or `both`.
    pub returns: ReturnSelect,
    /// A rotation starts when the azimuth passes this angle (clockwise from forward).
    pub cut_azimuth_deg: f32,
    /// Columns of one rotation; 0 = the sensor table's (VLP-16 1800, HDL-32E 2170).
    pub columns: u16,
    /// Returns closer than this are dropped.
    pub min_range_m: f32,
    /// Returns farther than this are dropped.
    pub max_range_m: f32,
    /// An azimuth jump larger than this between firings (lost packets) makes the
    /// rotation incomplete.
    pub max_azimuth_gap_deg: f32,
    /// `sensor` (packet µs past the hour) or `host` (arrival/capture time).
    pub time_source: TimeSource,
}

impl Default for VelodyneConfig {
    fn default() -> Self {
        VelodyneConfig {
            model: Model::Auto,
            returns: ReturnSelect::Strongest,
            cut_azimuth_deg: 0.0,
            columns: 0,
            min_range_m: 0.0,
            max_range_m: 200.0,
            max_azimuth_gap_deg: 5.0,
            time_source: TimeSource::Host,
        }
    }
}

/// Errors in a [`VelodyneConfig`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("velodyne.{key}: {why}")]
pub struct ConfigError {
    /// The key.
    pub key: &'static str,
    /// What is wrong.
    pub why: String,
}

struct LaserTable {
    ring: Vec<u16>,
    cos_el: Vec<f32>,
    sin_el: Vec<f32>,
    rings: u16,
    columns: u16,
}

impl LaserTable {
    fn new(product: Product, columns: u16) -> LaserTable {
        // The built-in tables always exist; a missing one would leave rings from the
        // firing-order elevations sorted here.
        let table = SensorModel::by_name(product.table_name()).ok();
        let el = product.elevations_deg();
        let mut sorted: Vec<f32> = el.to_vec();
        sorted.sort_by(|a, b| b.total_cmp(a));
        let ring = el
            .iter()
            .map(|&e| {
                table
                    .as_ref()
                    .and_then(|t| t.nearest_ring(e, 0.1))
                    .unwrap_or_else(|| sorted.iter().position(|&s| s == e).unwrap_or(0))
                    as u16
            })
            .collect();
        let columns = if columns > 0 {
            columns
        } else {
            table
                .as_ref()
                .map_or(1800, |t| t.columns.min(usize::from(u16::MAX)) as u16)
        };
        LaserTable {
            ring,
            cos_el: el.iter().map(|e| e.to_radians().cos()).collect(),
            sin_el: el.iter().map(|e| e.to_radians().sin()).collect(),
            rings: el.len() as u16,
            columns,
        }
    }
}

/// What [`VelodyneAssembler::push`] did with a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pushed {
    /// A data packet; this many points were added.
    Data(usize),
    /// A position packet, skipped.
    Position,
}

/// Decodes packets and assembles rotations cut at `cut_azimuth_deg`.
pub struct VelodyneAssembler {
    cfg: VelodyneConfig,
    vlp16: LaserTable,
    hdl32: LaserTable,
    current: Option<Current>,
    last_rel_deg: Option<f32>,
    scratch: Vec<Return>,
}

struct Current {
    frame: ScanFrame,
    product: Product,
    started_at_cut: bool,
    gap: bool,
    has_stamp: bool,
}

impl VelodyneAssembler {
    /// A new assembler; the configuration is validated.
    pub fn new(cfg: VelodyneConfig) -> Result<VelodyneAssembler, ConfigError> {
        let bad = |key, why: &str| ConfigError {
            key,
            why: why.to_string(),
        };
        if !(cfg.cut_azimuth_deg.is_finite() && (0.0..360.0).contains(&cfg.cut_azimuth_deg)) {
            return Err(bad("cut_azimuth_deg", "must be in [0, 360)"));
        }
        if !(cfg.min_range_m.is_finite() && cfg.min_range_m >= 0.0) {
            return Err(bad("min_range_m", "must be >= 0"));
        }
        if !(cfg.max_range_m.is_finite() && cfg.max_range_m > cfg.min_range_m) {
            return Err(bad("max_range_m", "must be > min_range_m"));
        }
        if !(cfg.max_azimuth_gap_deg.is_finite()
            && cfg.max_azimuth_gap_deg > 0.0
            && cfg.max_azimuth_gap_deg < 90.0)
        {
            return Err(bad("max_azimuth_gap_deg", "must be in (0, 90)"));
        }
        Ok(VelodyneAssembler {
            vlp16: LaserTable::new(Product::Vlp16, cfg.columns),
            hdl32: LaserTable::new(Product::Hdl32, cfg.columns),
            cfg,
            current: None,
            last_rel_deg: None,
            scratch: Vec::with_capacity(2 * BLOCKS * CHANNELS),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &VelodyneConfig {
        &self.cfg
    }

    /// Decodes one UDP payload received at `host_ns`; every rotation it closes is pushed
    /// onto `out` (complete or not: see [`ScanFrame::complete`]).
    pub fn push(
        &mut self,
        payload: &[u8],
        host_ns: u64,
        out: &mut Vec<ScanFrame>,
    ) -> Result<Pushed, VelodyneError> {
        let packet = match parse(payload)? {
            Packet::Position => return Ok(Pushed::Position),
            Packet::Data(d) => d,
        };
        let product = match self.cfg.model {
            Model::Vlp16 => Product::Vlp16,
            Model::Hdl32 => Product::Hdl32,
            Model::Auto => Product::from_id(packet.product_id).ok_or(VelodyneError::Product {
                id: packet.product_id,
            })?,
        };
        if self.current.as_ref().is_some_and(|c| c.product != product) {
            // The product changed: what was assembled is not a whole rotation of it.
            if let Some(c) = self.current.take() {
                out.push(Self::close(c, false));
            }
            self.last_rel_deg = None;
        }
        let packet_ns = match self.cfg.time_source {
            TimeSource::Sensor => sensor_time_ns(host_ns, packet.timestamp_us),
            TimeSource::Host => host_ns,
        };
        let cfg = self.cfg.clone();
        let mut added = 0usize;
        let mut pending = std::mem::take(&mut self.scratch);
        pending.clear();
        returns(&packet, product, cfg.returns, |r| pending.push(r));
        for &r in &pending {
            let rel = (r.azimuth_deg - cfg.cut_azimuth_deg).rem_euclid(360.0);
            if let Some(prev) = self.last_rel_deg {
                let step = (rel - prev).rem_euclid(360.0);
                let backwards = step > 360.0 - cfg.max_azimuth_gap_deg;
                if !backwards {
                    if rel < prev {
                        // Crossed the cut: close the rotation.
                        let ended_at_cut = prev > 360.0 - cfg.max_azimuth_gap_deg
                            && step <= cfg.max_azimuth_gap_deg;
                        if let Some(c) = self.current.take() {
                            out.push(Self::close(c, ended_at_cut));
                        }
                        let started = rel < cfg.max_azimuth_gap_deg;
                        self.current = Some(self.open(product, started));
                    } else if step > cfg.max_azimuth_gap_deg
                        && let Some(c) = self.current.as_mut()
                    {
                        c.gap = true;
                    }
                    self.last_rel_deg = Some(rel);
                }
            } else {
                self.last_rel_deg = Some(rel);
            }
            if self.current.is_none() {
                self.current = Some(self.open(product, false));
            }
            if !(r.distance_m >= cfg.min_range_m && r.distance_m <= cfg.max_range_m) {
                continue;
            }
            let table = match product {
                Product::Vlp16 => &self.vlp16,
                Product::Hdl32 => &self.hdl32,
            };
            let l = usize::from(r.laser);
            let (Some(&ring), Some(&ce), Some(&se)) =
                (table.ring.get(l), table.cos_el.get(l), table.sin_el.get(l))
            else {
                continue;
            };
            let columns = table.columns;
            let Some(c) = self.current.as_mut() else {
                continue;
            };
            let t_ns = packet_ns.saturating_add(u64::from(r.time_offset_ns));
            if !c.has_stamp {
                c.frame.stamp_ns = t_ns;
                c.has_stamp = true;
            }
            let a = r.azimuth_deg.to_radians();
            let xy = r.distance_m * ce;
            c.frame.push(LidarPointV1 {
                x: xy * a.cos(),
                y: -xy * a.sin(),
                z: r.distance_m * se,
                intensity: f32::from(r.reflectivity),
                ring,
                column: column_of(-a, columns),
                time_offset_ns: u32::try_from(t_ns.saturating_sub(c.frame.stamp_ns))
                    .unwrap_or(u32::MAX),
            });
            added += 1;
        }
        self.scratch = pending;
        Ok(Pushed::Data(added))
    }

    /// Closes the rotation in progress (end of a capture); it is incomplete.
    pub fn finish(&mut self) -> Option<ScanFrame> {
        self.last_rel_deg = None;
        self.current.take().map(|c| Self::close(c, false))
    }

    fn open(&self, product: Product, started_at_cut: bool) -> Current {
        let table = match product {
            Product::Vlp16 => &self.vlp16,
            Product::Hdl32 => &self.hdl32,
        };
        Current {
            frame: ScanFrame::new(product.model_code(), table.rings, table.columns),
            product,
            started_at_cut,
            gap: false,
            has_stamp: false,
        }
    }

    fn close(c: Current, ended_at_cut: bool) -> ScanFrame {
        let mut f = c.frame;
        f.complete = c.started_at_cut && ended_at_cut && !c.gap;
        f
    }
}

#[cfg(test)]
mod tests;
