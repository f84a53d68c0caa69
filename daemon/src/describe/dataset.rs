//! Training data for the learned descriptors: voxelized segments with correspondence ids.
//!
//! A segment's object is the majority SemanticKITTI instance among its points (instance
//! 0, "no instance", never counts as an object), kept when that instance holds at least
//! `min_purity` of the segment's points. The object id is global over a file: one id per
//! (world, instance), where the world is the folder above `sequences/` — the simulator
//! keeps instance ids across the drives of one world, so segments of one object seen from
//! both drives share an id, and worlds never share ids.
//!
//! # File format (`OSSEGS01`, little-endian)
//! | bytes | content |
//! |---|---|
//! | 8 | magic `OSSEGS01` |
//! | 4 | `u32` length `H` of the JSON header |
//! | H | JSON header: `grid` {nx, ny, nz, voxel_m}, `count` N, `sources` (one per input sequence: `dataset`, `world`), `fields` (the arrays below, in order) |
//! | 12 N | `scales`: `f32` N × 3 (aligned extent x, y, z, metres) |
//! | 4 N | `object`: `u32` object id |
//! | 4 N | `source`: `u32` index into `sources` |
//! | 4 N | `frame`: `u32` frame number |
//! | 4 N | `points`: `u32` points in the segment |
//! | 4 N | `purity`: `f32` share of points on the object |
//! | 4 N | `class`: `u32` SemanticKITTI class of the object |
//! | N · cells / 8 | `voxels`: occupancy bits of each `nz × ny × nx` grid (C order), least significant bit first (`numpy.unpackbits(..., bitorder="little")`) |
//! | 8 N | `z_range`: `f32` N × 2 (lowest and highest z of the segment's points in the sensor frame, metres; the 4th and 5th scale inputs of [`super::voxel::ScaleInputs::ExtentHeight`]) |
//!
//! Files written before `z_range` existed list only the first eight fields; they are
//! still read (with [`SegmentTable::z_range`] empty). Any other field list is an error.
//!
//! `models/oneshot_models/data.py` reads it.

use super::voxel::{VoxelGrid, pack_bits};
use serde::{Deserialize, Serialize};

/// File magic.
pub const MAGIC: &[u8; 8] = b"OSSEGS01";

/// Errors reading a segment file.
#[derive(Debug, thiserror::Error)]
pub enum SegmentFileError {
    /// Not a segment file, or cut short.
    #[error("segment file: {0}")]
    Format(String),
    /// The JSON header.
    #[error("segment file header: {0}")]
    Header(#[from] serde_json::Error),
}

/// An input sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Source {
    /// The sequence folder.
    pub dataset: String,
    /// The world it belongs to (folder above `sequences/`).
    pub world: String,
}

/// The file header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Voxel grid.
    pub grid: VoxelGrid,
    /// Segments.
    pub count: usize,
    /// Input sequences.
    pub sources: Vec<Source>,
    /// Array names in file order.
    pub fields: Vec<String>,
}

/// One segment's labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Global object id.
    pub object: u32,
    /// Index of its sequence.
    pub source: u32,
    /// Frame.
    pub frame: u32,
    /// Points in the segment.
    pub points: u32,
    /// Share of its points on the object.
    pub purity: f32,
    /// Class of the object.
    pub class: u32,
}

/// Segments in memory, in file order.
#[derive(Debug, Clone)]
pub struct SegmentTable {
    /// Grid of every segment.
    pub grid: VoxelGrid,
    /// Input sequences.
    pub sources: Vec<Source>,
    /// Scales, 3 per segment.
    pub scales: Vec<f32>,
    /// Labels.
    pub records: Vec<Record>,
    /// Packed occupancy, `cells / 8` bytes per segment.
    pub bits: Vec<u8>,
    /// Lowest and highest z in the sensor frame, 2 per segment; empty when read from a
    /// file of the older format (no `z_range` field).
    pub z_range: Vec<f32>,
}

/// The fields of the current format, in file order.
pub const FIELDS: [&str; 9] = [
    "scales", "object", "source", "frame", "points", "purity", "class", "voxels", "z_range",
];

/// The fields of files written before `z_range`: still read.
const FIELDS_V1: usize = 8;

impl SegmentTable {
    /// An empty table.
    pub fn new(grid: VoxelGrid) -> Self {
        Self {
            grid,
            sources: Vec::new(),
            scales: Vec::new(),
            records: Vec::new(),
            bits: Vec::new(),
            z_range: Vec::new(),
        }
    }

    /// Bytes of packed occupancy per segment.
    pub fn bytes_per_grid(&self) -> usize {
        self.grid.cells().div_ceil(8)
    }

    /// Appends a voxelized segment: its grid, aligned extent and `z_range_m` (lowest,
    /// highest z in the sensor frame).
    pub fn push(
        &mut self,
        voxels: &[f32],
        scale: [f32; 3],
        z_range_m: [f32; 2],
        record: Record,
    ) -> Result<(), super::voxel::VoxelError> {
        if self.z_range.len() != 2 * self.records.len() {
            return Err(super::voxel::VoxelError::Buffer {
                what: "z_range (table read from an old file without it)",
                got: self.z_range.len(),
                expected: 2 * self.records.len(),
                segments: self.records.len(),
            });
        }
        if voxels.len() != self.grid.cells() {
            return Err(super::voxel::VoxelError::Buffer {
                what: "voxels",
                got: voxels.len(),
                expected: self.grid.cells(),
                segments: 1,
            });
        }
        let n = self.bytes_per_grid();
        let at = self.bits.len();
        self.bits.resize(at + n, 0);
        if let Err(e) = pack_bits(voxels, &mut self.bits[at..]) {
            self.bits.truncate(at);
            return Err(e);
        }
        self.scales.extend_from_slice(&scale);
        self.z_range.extend_from_slice(&z_range_m);
        self.records.push(record);
        Ok(())
    }

    /// Distinct object ids.
    pub fn objects(&self) -> usize {
        let mut ids: Vec<u32> = self.records.iter().map(|r| r.object).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    }

    /// The file's bytes (the current format: a table read from an old file, without
    /// `z_range`, is an error).
    pub fn encode(&self) -> Result<Vec<u8>, SegmentFileError> {
        if self.z_range.len() != 2 * self.records.len() {
            return Err(SegmentFileError::Format(format!(
                "{} z_range values for {} segments (a table read from a file without z_range \
                 cannot be written in the current format)",
                self.z_range.len(),
                self.records.len()
            )));
        }
        let header = Header {
            grid: self.grid,
            count: self.records.len(),
            sources: self.sources.clone(),
            fields: FIELDS.iter().map(|s| s.to_string()).collect(),
        };
        let h = serde_json::to_vec(&header)?;
        let mut out = Vec::with_capacity(12 + h.len() + self.bits.len() + 36 * self.records.len());
        out.extend_from_slice(MAGIC);
        let hl = u32::try_from(h.len())
            .map_err(|_| SegmentFileError::Format("header too long".into()))?;
        out.extend_from_slice(&hl.to_le_bytes());
        out.extend_from_slice(&h);
        for s in &self.scales {
            out.extend_from_slice(&s.to_le_bytes());
        }
        let cols: [fn(&Record) -> [u8; 4]; 6] = [
            |r| r.object.to_le_bytes(),
            |r| r.source.to_le_bytes(),
            |r| r.frame.to_le_bytes(),
            |r| r.points.to_le_bytes(),
            |r| r.purity.to_le_bytes(),
            |r| r.class.to_le_bytes(),
        ];
        for col in cols {
            for r in &self.records {
                out.extend_from_slice(&col(r));
            }
        }
        out.extend_from_slice(&self.bits);
        for z in &self.z_range {
            out.extend_from_slice(&z.to_le_bytes());
        }
        Ok(out)
    }

    /// Parses a file's bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, SegmentFileError> {
        let short = |what: &str, at: usize| {
            SegmentFileError::Format(format!(
                "cut short in {what} at byte {at} of {}",
                bytes.len()
            ))
        };
        if bytes.len() < 12 || &bytes[..8] != MAGIC {
            return Err(SegmentFileError::Format(
                "not an OSSEGS01 file (bad magic)".into(),
            ));
        }
        let hl = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
        let hb = bytes.get(12..12 + hl).ok_or_else(|| short("header", 12))?;
        let header: Header = serde_json::from_slice(hb)?;
        let with_z = if header.fields == FIELDS {
            true
        } else if header.fields == FIELDS[..FIELDS_V1] {
            false
        } else {
            return Err(SegmentFileError::Format(format!(
                "unknown fields {:?} in the header (byte 12), expected {FIELDS:?} or, in \
                 older files, the first {FIELDS_V1} of them",
                header.fields
            )));
        };
        let n = header.count;
        let mut at = 12 + hl;
        let mut words = |what: &str, k: usize| -> Result<Vec<[u8; 4]>, SegmentFileError> {
            let b = bytes.get(at..at + 4 * k).ok_or_else(|| short(what, at))?;
            at += 4 * k;
            Ok(b.chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect())
        };
        let scales = words("scales", 3 * n)?
            .into_iter()
            .map(f32::from_le_bytes)
            .collect();
        let mut cols = Vec::new();
        for f in &FIELDS[1..7] {
            cols.push(words(f, n)?);
        }
        let records = (0..n)
            .map(|i| Record {
                object: u32::from_le_bytes(cols[0][i]),
                source: u32::from_le_bytes(cols[1][i]),
                frame: u32::from_le_bytes(cols[2][i]),
                points: u32::from_le_bytes(cols[3][i]),
                purity: f32::from_le_bytes(cols[4][i]),
                class: u32::from_le_bytes(cols[5][i]),
            })
            .collect();
        let mut t = Self::new(header.grid);
        let nb = t.bytes_per_grid() * n;
        let bits = bytes.get(at..at + nb).ok_or_else(|| short("voxels", at))?;
        let mut end = at + nb;
        if with_z {
            let zb = bytes
                .get(end..end + 8 * n)
                .ok_or_else(|| short("z_range", end))?;
            t.z_range = zb
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            end += 8 * n;
        }
        if bytes.len() != end {
            return Err(SegmentFileError::Format(format!(
                "{} trailing bytes after the last field, at byte {end}",
                bytes.len() - end
            )));
        }
        t.bits = bits.to_vec();
        t.sources = header.sources;
        t.scales = scales;
        t.records = records;
        Ok(t)
    }
}

/// The majority instance among a segment's points: `(instance, class, purity)`, where
/// purity is its share of all the segment's points; `None` when the majority label has
/// instance 0 or the segment is empty. `scratch` is reused.
pub fn majority_instance(
    labels: &[u32],
    indices: &[u32],
    scratch: &mut Vec<u32>,
) -> Option<(u16, u16, f32)> {
    scratch.clear();
    scratch.extend(
        indices
            .iter()
            .filter_map(|&i| labels.get(i as usize).copied()),
    );
    if scratch.is_empty() {
        return None;
    }
    // Group by instance (upper 16 bits); the class is that of the instance's first label.
    scratch.sort_unstable_by_key(|l| l >> 16);
    let (mut best, mut best_n) = (scratch[0], 0usize);
    let mut i = 0;
    while i < scratch.len() {
        let inst = scratch[i] >> 16;
        let j = i + scratch[i..].iter().take_while(|l| *l >> 16 == inst).count();
        if j - i > best_n {
            best_n = j - i;
            best = scratch[i];
        }
        i = j;
    }
    let inst = (best >> 16) as u16;
    if inst == 0 {
        return None;
    }
    Some((
        inst,
        (best & 0xFFFF) as u16,
        best_n as f32 / indices.len() as f32,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::describe::voxel::DEFAULT_GRID;

    #[test]
    fn majority_and_purity() {
        let lab = |inst: u32, class: u32| (inst << 16) | class;
        let labels = vec![
            lab(5, 10),
            lab(5, 10),
            lab(5, 10),
            lab(7, 30),
            lab(0, 40),
            lab(5, 10),
        ];
        let mut s = Vec::new();
        assert_eq!(
            majority_instance(&labels, &[0, 1, 2, 3, 4], &mut s),
            Some((5, 10, 0.6))
        );
        assert_eq!(majority_instance(&labels, &[3], &mut s), Some((7, 30, 1.0)));
        // Majority is "no instance".
        assert_eq!(majority_instance(&labels, &[4, 4, 3], &mut s), None);
        assert_eq!(majority_instance(&labels, &[], &mut s), None);
    }

    #[test]
    fn file_round_trip() {
        let mut t = SegmentTable::new(DEFAULT_GRID);
        t.sources.push(Source {
            dataset: "a/sequences/00".into(),
            world: "a".into(),
        });
        let mut v = vec![0.0; DEFAULT_GRID.cells()];
        v[0] = 1.0;
        v[8191] = 1.0;
        let r = Record {
            object: 3,
            source: 0,
            frame: 12,
            points: 99,
            purity: 0.9,
            class: 10,
        };
        t.push(&v, [1.0, 2.0, 3.0], [-1.5, 0.25], r).expect("push");
        t.push(&v, [4.0, 5.0, 6.0], [0.5, 6.5], Record { object: 4, ..r })
            .expect("push");
        assert!(t.push(&v[1..], [0.0; 3], [0.0; 2], r).is_err());
        let bytes = t.encode().expect("encode");
        let back = SegmentTable::decode(&bytes).expect("decode");
        assert_eq!(back.records, t.records);
        assert_eq!(back.scales, t.scales);
        assert_eq!(back.bits, t.bits);
        assert_eq!(back.z_range, vec![-1.5, 0.25, 0.5, 6.5]);
        // The last 16 bytes are the z_range column.
        assert_eq!(bytes[bytes.len() - 4..], 6.5f32.to_le_bytes());
        assert_eq!(back.objects(), 2);
        assert_eq!(back.bits[0], 1);
        assert_eq!(back.bits[1023], 0x80);
        assert!(SegmentTable::decode(&bytes[..bytes.len() - 1]).is_err());
        assert!(SegmentTable::decode(b"OSSEGS02xxxx").is_err());
    }

    /// `t`'s file with the header's `fields` replaced and without the z column: with
    /// the first eight fields, a file in the format before `z_range`.
    fn old_file(t: &SegmentTable, fields: &[&str]) -> Vec<u8> {
        let new = t.encode().expect("encode");
        let hl = u32::from_le_bytes([new[8], new[9], new[10], new[11]]) as usize;
        let mut header: serde_json::Value =
            serde_json::from_slice(&new[12..12 + hl]).expect("header");
        header["fields"] = serde_json::json!(fields);
        let h = serde_json::to_vec(&header).expect("json");
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&(h.len() as u32).to_le_bytes());
        out.extend_from_slice(&h);
        out.extend_from_slice(&new[12 + hl..new.len() - 8 * t.records.len()]);
        out
    }

    #[test]
    fn old_files_without_z_range_are_read_and_unknown_fields_named() {
        let mut t = SegmentTable::new(DEFAULT_GRID);
        let v = vec![1.0; DEFAULT_GRID.cells()];
        let r = Record {
            object: 1,
            source: 0,
            frame: 0,
            points: 5,
            purity: 1.0,
            class: 50,
        };
        t.push(&v, [1.0, 2.0, 3.0], [0.0, 1.0], r).expect("push");
        let old = old_file(&t, &FIELDS[..FIELDS_V1]);
        let mut back = SegmentTable::decode(&old).expect("old format");
        assert_eq!(back.records, t.records);
        assert_eq!(back.scales, t.scales);
        assert_eq!(back.bits, t.bits);
        assert!(back.z_range.is_empty());
        // No z_range: neither appended to nor written in the new format.
        assert!(back.push(&v, [1.0; 3], [0.0; 2], r).is_err());
        let e = back.encode().expect_err("no z_range");
        assert!(e.to_string().contains("z_range"), "{e}");
        // An old file with the z column appended is not an old file.
        let mut long = old.clone();
        long.extend_from_slice(&[0u8; 8]);
        let e = SegmentTable::decode(&long).expect_err("trailing");
        assert!(e.to_string().contains("8 trailing bytes"), "{e}");
        // A new file cut in its z column names it.
        let new = t.encode().expect("encode");
        let e = SegmentTable::decode(&new[..new.len() - 3]).expect_err("short");
        assert!(e.to_string().contains("z_range"), "{e}");
        // Unknown field lists name themselves.
        let mut fields = FIELDS[..FIELDS_V1].to_vec();
        fields[5] = "purety";
        let e = SegmentTable::decode(&old_file(&t, &fields)).expect_err("unknown");
        assert!(e.to_string().contains("purety"), "{e}");
    }
}
