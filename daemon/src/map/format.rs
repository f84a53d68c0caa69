//! The map file, version 3 (versions 1 and 2 are still read). All numbers little-endian; the
//! file is read whole and validated before anything is used.
//!
//! ```text
//! offset  size  field
//! 0       8     magic  b"OSHOTMAP"
//! 8       4     version u32 = 3
//! 12      4     descriptor dim u32
//! 16      8     segment count u64
//! 24      8     point count u64 (point map)
//! 32      8     scans u64 (scans the map was built from)
//! 40      8     trajectory length f64, metres
//! 48      4     point map voxel edge f32, metres
//! 52      32    descriptor model SHA-256
//! 84      2     model id length u16, then the model id (UTF-8)
//! ..      2     sensor name length u16, then the sensor name (UTF-8)
//! ..      4     fused descriptor dim u32 (0: the map has no fused descriptors)     [v2]
//! ..      8     fused row count u64 (segments with a fused descriptor)              [v2]
//! ..      32    fused model SHA-256 (zeros without fused descriptors)               [v2]
//! ..      2     fused model id length u16, then the id (UTF-8; empty without)       [v2]
//! ..      4     segmentation length u32, then the segmenter's configuration         [v3]
//!                 (`SegmentationConfig` as JSON, UTF-8; 0: not recorded)
//! ..            segments section, one record per segment:
//!                 centroid 3×f32 (map frame, m), extent 3×f32 (m), source frame u32,
//!                 observations u32, points u32, descriptor dim×f32
//! ..            fused section, one record per fused row:                            [v2]
//!                 map segment index u32 (distinct, < segment count),
//!                 fused descriptor (fused dim)×f32
//! ..            point map section, one record per point: point 3×f32 (map frame, m),
//!                 unit normal 3×f32
//! end−4   4     CRC-32 (IEEE, `crc32fast`) of every byte before it
//! ```
//!
//! Version 2 is version 3 without the field marked `[v3]` (the segmentation, so the
//! defaults'), version 1 is version 2 without the fields marked `[v2]` (no fused
//! descriptors); [`load`] reads all three, [`save`] writes version 3. The segmentation
//! is the one the scans were segmented with ([`super::MapMeta::segmentation`]): the
//! localizer segments the same way. The fused descriptors are those of
//! the segments seen in the camera when the map was built with `--camera`
//! ([`super::MapFused`]); the fused model's id and SHA-256 let the localizer refuse
//! another fused model.
//!
//! [`load`] refuses, each with its own [`MapFileError`]: a file shorter than the fixed
//! header, another magic, another version, a checksum mismatch, section lengths that do
//! not add up to the file length (truncated or padded), non-UTF-8 names, non-finite
//! numbers, fused rows naming a segment that does not exist or twice, a fused dim of 0
//! with fused rows. [`check_model`] refuses a describer other than the one the map was
//! built with. [`save`] writes through [`crate::io::write_atomic`].

use super::{FusedMeta, Map, MapFused, MapMeta, MapSegments};
use crate::pose::PointMap;
use std::path::{Path, PathBuf};

/// The magic bytes.
pub const MAGIC: [u8; 8] = *b"OSHOTMAP";
/// The format version written (and the newest read).
pub const VERSION: u32 = 3;
/// The version before the recorded segmentation.
pub const VERSION_V2: u32 = 2;
/// The oldest version read (no fused descriptors).
pub const VERSION_V1: u32 = 1;
const FIXED_HEADER: usize = 84;

/// Errors reading or writing a map file.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// The file cannot be read.
    #[error("cannot read map '{path}': {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file cannot be written.
    #[error("cannot write map '{path}': {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: crate::io::OutputError,
    },
    /// Not a map file.
    #[error("'{path}' is not a oneshot map (magic {found:?}, expected \"OSHOTMAP\")")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first bytes found.
        found: String,
    },
    /// A map of another format version.
    #[error(
        "map '{path}' has format version {found}; this build reads versions {VERSION_V1} to {VERSION}"
    )]
    BadVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
    },
    /// The file is shorter or longer than its header says.
    #[error("map '{path}' is truncated or malformed at offset {offset}: {why}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where reading stopped.
        offset: usize,
        /// What was expected there.
        why: String,
    },
    /// The checksum does not match.
    #[error("map '{path}' is corrupt: CRC-32 {stored:08x} stored, {computed:08x} computed")]
    BadChecksum {
        /// The file.
        path: PathBuf,
        /// In the file.
        stored: u32,
        /// Of the content.
        computed: u32,
    },
    /// A value in the file is invalid.
    #[error("map '{path}', offset {offset}: {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Where.
        offset: usize,
        /// What is wrong.
        why: String,
    },
    /// The map was built with another descriptor model.
    #[error(
        "map '{path}' was built with descriptor model '{map_model}' (sha256 {map_sha}), but the \
         localizer uses '{model}' (sha256 {sha}): rebuild the map with the localizer's model or \
         localize with the map's{map_model_hint}"
    )]
    ModelMismatch {
        /// The file.
        path: PathBuf,
        /// The map's model.
        map_model: String,
        /// Its hash, hex.
        map_sha: Box<str>,
        /// The describer's model.
        model: String,
        /// Its hash, hex.
        sha: Box<str>,
        /// How to name the map's model, where this build makes it without a file:
        /// ` (--model eigen, config map.model = "eigen")`; empty otherwise.
        map_model_hint: Box<str>,
    },
}

/// The file bytes of `map` (version [`VERSION`]).
pub fn encode(map: &Map) -> Vec<u8> {
    encode_version(map, VERSION)
}

/// The file bytes of `map` in format `version` (1 drops the fused descriptors).
fn encode_version(map: &Map, version: u32) -> Vec<u8> {
    let s = &map.segments;
    let dim = map.meta.dim;
    let pm = &map.point_map;
    let mut b =
        Vec::with_capacity(FIXED_HEADER + 64 + s.len() * (36 + 4 * dim) + pm.len() * 24 + 4);
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&version.to_le_bytes());
    b.extend_from_slice(&(dim as u32).to_le_bytes());
    b.extend_from_slice(&(s.len() as u64).to_le_bytes());
    b.extend_from_slice(&(pm.len() as u64).to_le_bytes());
    b.extend_from_slice(&map.meta.scans.to_le_bytes());
    b.extend_from_slice(&map.meta.trajectory_m.to_le_bytes());
    b.extend_from_slice(&map.meta.voxel_m.to_le_bytes());
    b.extend_from_slice(&map.meta.model_sha256);
    for name in [&map.meta.model_id, &map.meta.sensor] {
        let bytes = &name.as_bytes()[..name.len().min(u16::MAX as usize)];
        b.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
        b.extend_from_slice(bytes);
    }
    let fused = map.fused.as_ref().filter(|_| version >= 2);
    if version >= 2 {
        let (fdim, rows) = fused.map_or((0, 0), |f| (f.meta.dim, f.len()));
        b.extend_from_slice(&(fdim as u32).to_le_bytes());
        b.extend_from_slice(&(rows as u64).to_le_bytes());
        b.extend_from_slice(&fused.map_or([0; 32], |f| f.meta.model_sha256));
        let id = fused.map_or("", |f| f.meta.model_id.as_str());
        let bytes = &id.as_bytes()[..id.len().min(u16::MAX as usize)];
        b.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
        b.extend_from_slice(bytes);
    }
    if version >= 3 {
        // A config serialises (its fields are numbers, booleans and lists of them).
        let json = map
            .meta
            .segmentation
            .as_ref()
            .and_then(|c| serde_json::to_vec(c).ok())
            .unwrap_or_default();
        b.extend_from_slice(&(json.len() as u32).to_le_bytes());
        b.extend_from_slice(&json);
    }
    let f3 = |b: &mut Vec<u8>, v: &[f32; 3]| {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    };
    for i in 0..s.len() {
        f3(&mut b, &s.centroids[i]);
        f3(&mut b, &s.extents[i]);
        b.extend_from_slice(&s.source_frames[i].to_le_bytes());
        b.extend_from_slice(&s.observations[i].to_le_bytes());
        b.extend_from_slice(&s.points.get(i).copied().unwrap_or(0).to_le_bytes());
        for x in &s.descriptors[i * dim..(i + 1) * dim] {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    if let Some(f) = fused {
        let fdim = f.meta.dim;
        for (j, seg) in f.segments.iter().enumerate() {
            b.extend_from_slice(&seg.to_le_bytes());
            for x in &f.descriptors[j * fdim..(j + 1) * fdim] {
                b.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
    for (p, n) in pm.points().iter().zip(pm.normals()) {
        f3(&mut b, p);
        f3(&mut b, n);
    }
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// Writes `map` to `path` atomically.
pub fn save(map: &Map, path: &Path) -> Result<(), MapFileError> {
    crate::io::write_atomic(path, &encode(map)).map_err(|source| MapFileError::Write {
        path: path.to_path_buf(),
        source,
    })
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, what: &str) -> Result<&[u8], MapFileError> {
        if self.b.len() - self.at < n {
            return Err(MapFileError::Truncated {
                path: self.path.to_path_buf(),
                offset: self.at,
                why: format!(
                    "{n} bytes of {what} expected, {} left",
                    self.b.len() - self.at
                ),
            });
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self, what: &str) -> Result<[u8; N], MapFileError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }
    fn u16(&mut self, what: &str) -> Result<u16, MapFileError> {
        Ok(u16::from_le_bytes(self.arr(what)?))
    }
    fn u32(&mut self, what: &str) -> Result<u32, MapFileError> {
        Ok(u32::from_le_bytes(self.arr(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, MapFileError> {
        Ok(u64::from_le_bytes(self.arr(what)?))
    }
    fn f32(&mut self, what: &str) -> Result<f32, MapFileError> {
        let at = self.at;
        let v = f32::from_le_bytes(self.arr(what)?);
        if !v.is_finite() {
            return Err(MapFileError::Invalid {
                path: self.path.to_path_buf(),
                offset: at,
                why: format!("{what} is not finite"),
            });
        }
        Ok(v)
    }
    fn f3(&mut self, what: &str) -> Result<[f32; 3], MapFileError> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }
    fn name(&mut self, what: &str) -> Result<String, MapFileError> {
        let n = self.u16(what)? as usize;
        let at = self.at;
        let bytes = self.take(n, what)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| MapFileError::Invalid {
            path: self.path.to_path_buf(),
            offset: at,
            why: format!("{what} is not UTF-8"),
        })
    }
}

/// Parses and validates map file bytes (`path` names the file in errors).
pub fn decode(bytes: &[u8], path: &Path) -> Result<Map, MapFileError> {
    let p = || path.to_path_buf();
    if bytes.len() < 8 || bytes[..8] != MAGIC {
        return Err(MapFileError::BadMagic {
            path: p(),
            found: String::from_utf8_lossy(&bytes[..bytes.len().min(8)]).into_owned(),
        });
    }
    if bytes.len() < FIXED_HEADER + 8 {
        return Err(MapFileError::Truncated {
            path: p(),
            offset: bytes.len(),
            why: format!("the header needs at least {} bytes", FIXED_HEADER + 8),
        });
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if !(VERSION_V1..=VERSION).contains(&version) {
        return Err(MapFileError::BadVersion {
            path: p(),
            found: version,
        });
    }
    let body = &bytes[..bytes.len() - 4];
    let mut stored = [0u8; 4];
    stored.copy_from_slice(&bytes[bytes.len() - 4..]);
    let stored = u32::from_le_bytes(stored);
    let computed = crc32fast::hash(body);
    let mut r = Reader {
        b: body,
        at: 12,
        path,
    };
    let dim = r.u32("descriptor dim")? as usize;
    let n_seg = r.u64("segment count")?;
    let n_pts = r.u64("point count")?;
    let scans = r.u64("scan count")?;
    let trajectory_m = f64::from_le_bytes(r.arr("trajectory length")?);
    let voxel_m = r.f32("voxel edge")?;
    let model_sha256: [u8; 32] = r.arr("model sha256")?;
    let model_id = r.name("model id")?;
    let sensor = r.name("sensor name")?;
    let (fdim, n_fused, fused_sha, fused_id) = if version >= 2 {
        let fdim = r.u32("fused descriptor dim")? as usize;
        let n = r.u64("fused row count")?;
        let sha: [u8; 32] = r.arr("fused model sha256")?;
        let id = r.name("fused model id")?;
        (fdim, n, sha, id)
    } else {
        (0, 0, [0; 32], String::new())
    };
    // The segmentation's bytes; parsed once the checksum holds.
    let (seg_at, seg_json) = if version >= 3 {
        let n = r.u32("segmentation length")? as usize;
        let at = r.at;
        (at, r.take(n, "segmentation")?.to_vec())
    } else {
        (r.at, Vec::new())
    };
    if fdim == 0 && n_fused > 0 {
        return Err(MapFileError::Invalid {
            path: p(),
            offset: r.at,
            why: format!("{n_fused} fused rows of dimension 0"),
        });
    }
    // Section sizes must add up exactly (checked before the checksum so that a cut file
    // says "truncated").
    let seg_bytes = 36u64 + 4 * dim as u64;
    let fused_bytes = 4u64 + 4 * fdim as u64;
    let expected = (r.at as u64)
        .checked_add(n_seg.saturating_mul(seg_bytes))
        .and_then(|v| v.checked_add(n_fused.checked_mul(fused_bytes)?))
        .and_then(|v| v.checked_add(n_pts.checked_mul(24)?));
    if expected != Some(body.len() as u64) {
        return Err(MapFileError::Truncated {
            path: p(),
            offset: bytes.len(),
            why: format!(
                "header declares {n_seg} segments of {dim} floats, {n_fused} fused rows of \
                 {fdim} floats and {n_pts} points ({} bytes with the checksum), the file has \
                 {} bytes",
                expected.map_or("too many".to_string(), |e| (e + 4).to_string()),
                bytes.len()
            ),
        });
    }
    if stored != computed {
        return Err(MapFileError::BadChecksum {
            path: p(),
            stored,
            computed,
        });
    }
    let segmentation = if seg_json.is_empty() {
        None
    } else {
        Some(
            serde_json::from_slice(&seg_json).map_err(|e| MapFileError::Invalid {
                path: p(),
                offset: seg_at,
                why: format!("segmentation: {e}"),
            })?,
        )
    };
    let n_seg = n_seg as usize;
    let n_pts = n_pts as usize;
    let mut s = MapSegments {
        centroids: Vec::with_capacity(n_seg),
        extents: Vec::with_capacity(n_seg),
        descriptors: Vec::with_capacity(n_seg * dim),
        source_frames: Vec::with_capacity(n_seg),
        observations: Vec::with_capacity(n_seg),
        points: Vec::with_capacity(n_seg),
    };
    for _ in 0..n_seg {
        s.centroids.push(r.f3("segment centroid")?);
        s.extents.push(r.f3("segment extent")?);
        s.source_frames.push(r.u32("source frame")?);
        s.observations.push(r.u32("observations")?);
        s.points.push(r.u32("segment points")?);
        for _ in 0..dim {
            s.descriptors.push(r.f32("descriptor")?);
        }
    }
    let fused = if fdim > 0 {
        let n_fused = n_fused as usize;
        let mut f = MapFused {
            meta: FusedMeta {
                model_id: fused_id,
                model_sha256: fused_sha,
                dim: fdim,
            },
            segments: Vec::with_capacity(n_fused),
            descriptors: Vec::with_capacity(n_fused * fdim),
        };
        let mut seen = vec![false; n_seg];
        for _ in 0..n_fused {
            let at = r.at;
            let seg = r.u32("fused segment index")?;
            match seen.get_mut(seg as usize) {
                Some(s) if !*s => *s = true,
                _ => {
                    return Err(MapFileError::Invalid {
                        path: p(),
                        offset: at,
                        why: format!(
                            "fused row names segment {seg} (of {n_seg}) that does not exist \
                             or has a fused row already"
                        ),
                    });
                }
            }
            f.segments.push(seg);
            for _ in 0..fdim {
                f.descriptors.push(r.f32("fused descriptor")?);
            }
        }
        Some(f)
    } else {
        None
    };
    let mut points = Vec::with_capacity(n_pts);
    let mut normals = Vec::with_capacity(n_pts);
    for _ in 0..n_pts {
        points.push(r.f3("map point")?);
        normals.push(r.f3("map normal")?);
    }
    let at = r.at;
    let point_map = PointMap::from_parts(points, normals).map_err(|e| MapFileError::Invalid {
        path: p(),
        offset: at,
        why: e.to_string(),
    })?;
    Ok(Map {
        meta: MapMeta {
            model_id,
            model_sha256,
            sensor,
            dim,
            scans,
            trajectory_m,
            voxel_m,
            segmentation,
        },
        segments: s,
        point_map,
        fused,
    })
}

/// Reads `path` in one read and validates it.
pub fn load(path: &Path) -> Result<Map, MapFileError> {
    let bytes = std::fs::read(path).map_err(|source| MapFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    decode(&bytes, path)
}

/// Refuses a describer whose model differs from the map's.
pub fn check_model(
    map: &Map,
    path: &Path,
    model_id: &str,
    model_sha256: &[u8; 32],
    dim: usize,
) -> Result<(), MapFileError> {
    if map.meta.model_id != model_id
        || &map.meta.model_sha256 != model_sha256
        || map.meta.dim != dim
    {
        return Err(MapFileError::ModelMismatch {
            path: path.to_path_buf(),
            map_model: map.meta.model_id.clone(),
            map_sha: crate::describe::hex(&map.meta.model_sha256).into(),
            model: model_id.to_string(),
            sha: crate::describe::hex(model_sha256).into(),
            map_model_hint: crate::describe::model_name_hint(
                &map.meta.model_id,
                &map.meta.model_sha256,
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::MapMeta;

    pub(crate) fn small_map(model_id: &str) -> Map {
        let mut points = Vec::new();
        let mut normals = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                points.push([i as f32 * 0.2, j as f32 * 0.2, 0.0]);
                normals.push([0.0, 0.0, 1.0]);
            }
        }
        let dim = 3;
        Map {
            meta: MapMeta {
                model_id: model_id.to_string(),
                model_sha256: [7; 32],
                sensor: "vlp16".to_string(),
                dim,
                scans: 4,
                trajectory_m: 12.5,
                voxel_m: 0.2,
                segmentation: None,
            },
            segments: MapSegments {
                centroids: vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 0.25]],
                extents: vec![[0.5, 0.5, 2.0], [3.0, 0.2, 1.0]],
                descriptors: vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
                source_frames: vec![3, 9],
                observations: vec![2, 1],
                points: vec![120, 40],
            },
            point_map: PointMap::from_parts(points, normals).expect("point map"),
            fused: None,
        }
    }

    #[test]
    fn round_trip_keeps_everything() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("m.map");
        let map = small_map("eigen-v1");
        save(&map, &path).expect("save");
        let back = load(&path).expect("load");
        assert_eq!(back.meta, map.meta);
        assert_eq!(back.segments, map.segments);
        assert_eq!(back.point_map.points(), map.point_map.points());
        assert_eq!(back.point_map.normals(), map.point_map.normals());
        check_model(&back, &path, "eigen-v1", &[7; 32], 3).expect("same model");
    }

    #[test]
    fn every_corruption_has_its_error() {
        let path = Path::new("x.map");
        let bytes = encode(&small_map("eigen-v1"));
        // Truncated anywhere past the header's start.
        for cut in [bytes.len() - 1, bytes.len() - 30, 100, 90] {
            let e = decode(&bytes[..cut], path).expect_err("truncated");
            assert!(
                matches!(e, MapFileError::Truncated { .. }),
                "cut {cut}: {e}"
            );
        }
        let e = decode(&bytes[..5], path).expect_err("tiny");
        assert!(matches!(e, MapFileError::BadMagic { .. }), "{e}");
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(matches!(
            decode(&bad, path),
            Err(MapFileError::BadMagic { .. })
        ));
        let mut bad = bytes.clone();
        bad[8] = 4;
        assert!(matches!(
            decode(&bad, path),
            Err(MapFileError::BadVersion { found: 4, .. })
        ));
        // A flipped bit in a descriptor.
        let mut bad = bytes.clone();
        let i = bytes.len() - 4 - 100 * 24 - 5;
        bad[i] ^= 0x10;
        let e = decode(&bad, path).expect_err("checksum");
        assert!(matches!(e, MapFileError::BadChecksum { .. }), "{e}");
        // Wrong model.
        let map = decode(&bytes, path).expect("valid");
        let e = check_model(&map, path, "onnx-segmap-v1", &[7; 32], 3).expect_err("model");
        assert!(matches!(e, MapFileError::ModelMismatch { .. }));
        assert!(e.to_string().contains("eigen-v1") && e.to_string().contains("onnx-segmap-v1"));
        let e = check_model(&map, path, "eigen-v1", &[8; 32], 3).expect_err("sha");
        assert!(matches!(e, MapFileError::ModelMismatch { .. }));
        // This test map's SHA-256 is not eigen-v1's: no `--model` is offered for it.
        assert!(!e.to_string().contains("--model"), "{e}");
        let e = load(Path::new("/nonexistent/m.map")).expect_err("missing");
        assert!(matches!(e, MapFileError::Read { .. }));
    }

    fn with_fused(mut map: Map) -> Map {
        map.fused = Some(MapFused {
            meta: FusedMeta {
                model_id: "fused-v1".to_string(),
                model_sha256: [9; 32],
                dim: 2,
            },
            segments: vec![1],
            descriptors: vec![0.25, -0.5],
        });
        map
    }

    #[test]
    fn fused_descriptors_round_trip_and_version_1_still_loads() {
        let path = Path::new("f.map");
        let map = with_fused(small_map("eigen-v1"));
        let bytes = encode(&map);
        assert_eq!(bytes[8..12], 3u32.to_le_bytes());
        let back = decode(&bytes, path).expect("v3");
        assert_eq!(back.fused, map.fused);
        assert_eq!(
            (back.meta, back.segments),
            (map.meta.clone(), map.segments.clone())
        );
        // Version 2 without fused descriptors: 4 + 8 + 32 + 2 bytes more than version 1;
        // version 3 without a segmentation 4 more than version 2.
        let plain = small_map("eigen-v1");
        let v3 = encode(&plain);
        let v2 = encode_version(&plain, 2);
        let v1 = encode_version(&plain, 1);
        assert_eq!(v1[8..12], 1u32.to_le_bytes());
        assert_eq!(v2[8..12], 2u32.to_le_bytes());
        assert_eq!(v2.len(), v1.len() + 46);
        assert_eq!(v3.len(), v2.len() + 4);
        assert_eq!(
            encode_version(&map, 1),
            v1,
            "version 1 has no fused descriptors"
        );
        for b in [&v1, &v2, &v3] {
            let m = decode(b, path).expect("load");
            assert_eq!(m.fused, None);
            assert_eq!(m.segments, plain.segments);
            assert_eq!(m.point_map.points(), plain.point_map.points());
        }
        // Every cut of the fused map is refused as truncated.
        for cut in [bytes.len() - 1, bytes.len() - 100 * 24 - 6, 140, 120] {
            let e = decode(&bytes[..cut], path).expect_err("truncated");
            assert!(
                matches!(e, MapFileError::Truncated { .. }),
                "cut {cut}: {e}"
            );
        }
    }

    /// `bytes` with its checksum made right again.
    fn resealed(mut bytes: Vec<u8>) -> Vec<u8> {
        let n = bytes.len() - 4;
        let crc = crc32fast::hash(&bytes[..n]);
        bytes[n..].copy_from_slice(&crc.to_le_bytes());
        bytes
    }

    #[test]
    fn the_segmentation_round_trips_and_older_versions_have_none() {
        let path = Path::new("s.map");
        let mut map = small_map("eigen-v1");
        let preset = crate::segment::SegmentationConfig::above_ground();
        map.meta.segmentation = Some(preset.clone());
        let bytes = encode(&map);
        let back = decode(&bytes, path).expect("v3");
        assert_eq!(back.meta.segmentation, Some(preset));
        assert_eq!(back.meta, map.meta);
        assert_eq!(back.segments, map.segments);
        // Version 2 drops it: such maps were segmented with the defaults.
        let v2 = decode(&encode_version(&map, 2), path).expect("v2");
        assert_eq!(v2.meta.segmentation, None);
        assert_eq!(v2.segments, map.segments);
        // A recorded segmentation that is not a configuration (checksum right).
        let json = serde_json::to_vec(&map.meta.segmentation).expect("json");
        let at = bytes
            .windows(json.len())
            .position(|w| w == json)
            .expect("the JSON in the file");
        let mut bad = bytes.clone();
        assert_eq!(bad[at], b'{');
        bad[at] = b'[';
        let e = decode(&resealed(bad), path).expect_err("bad json");
        assert!(
            matches!(&e, MapFileError::Invalid { why, offset, .. }
                if why.starts_with("segmentation:") && *offset == at),
            "{e}"
        );
        // Cut inside it: truncated.
        let e = decode(&bytes[..at + 10], path).expect_err("cut");
        assert!(matches!(e, MapFileError::Truncated { .. }), "{e}");
    }

    #[test]
    fn fused_rows_must_name_distinct_existing_segments() {
        let path = Path::new("f.map");
        let mut map = with_fused(small_map("eigen-v1"));
        for (segments, descriptors) in [(vec![2], vec![0.0, 0.0]), (vec![0, 0], vec![0.0; 4])] {
            if let Some(f) = map.fused.as_mut() {
                f.segments = segments.clone();
                f.descriptors = descriptors;
            }
            let e = decode(&encode(&map), path).expect_err("bad row");
            assert!(
                matches!(&e, MapFileError::Invalid { why, .. } if why.contains("fused row")),
                "{segments:?}: {e}"
            );
        }
    }
}
