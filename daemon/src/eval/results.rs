//! The localization results stream: JSON Lines, one record per query scan.
//!
//! ```text
//! {"frame":12,"stamp_s":1.2,"status":"localized","T_map_sensor":[r00,r01,r02,tx, r10,r11,r12,ty, r20,r21,r22,tz, 0,0,0,1],"confidence":0.93,"stage_ms":{"segment":4.1,"match":2.0}}
//! {"frame":13,"stamp_s":1.3,"status":"not_localized","T_map_sensor":null,"confidence":0.1}
//! ```
//!
//! - `frame`: index of the query scan in its sequence (the row of its ground-truth pose).
//! - `stamp_s`: the scan's time stamp in seconds.
//! - `status`: `localized`, `not_localized`, `no_segments`, `error`; any other string is
//!   kept as [`Status::Other`] so that newer producers stay readable.
//! - `T_map_sensor`: the sensor pose in the map frame, a 4×4 rigid transform in row-major
//!   order (16 numbers), or `null`/absent when there is no pose. Required when `status`
//!   is `localized`.
//! - `confidence`: in [0, 1].
//! - `stage_ms` (optional): per-stage wall time in milliseconds, stage name → ms.
//! - `covariance` (optional): 6×6 pose covariance, row-major (36 numbers).
//!
//! Blank lines are skipped; fields this version does not know are ignored. Every problem is reported with the file and the line number.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// Tolerance on ‖RᵀR − I‖ (largest element) and on the bottom row for a rigid transform.
pub const RIGID_TOLERANCE: f64 = 1e-4;

/// Outcome of one query scan.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Status {
    /// A verified pose above the localizer's default confidence threshold.
    Localized,
    /// No pose the localizer is willing to accept.
    NotLocalized,
    /// The scan had no segments to match.
    NoSegments,
    /// The localizer failed on this scan.
    Error,
    /// A status string this version does not know, kept verbatim.
    Other(String),
}

impl Status {
    /// The snake_case name as written in the stream.
    pub fn as_str(&self) -> &str {
        match self {
            Status::Localized => "localized",
            Status::NotLocalized => "not_localized",
            Status::NoSegments => "no_segments",
            Status::Error => "error",
            Status::Other(s) => s,
        }
    }

    /// Parses a status name; unknown names become [`Status::Other`].
    pub fn from_name(s: &str) -> Status {
        match s {
            "localized" => Status::Localized,
            "not_localized" => Status::NotLocalized,
            "no_segments" => Status::NoSegments,
            "error" => Status::Error,
            other => Status::Other(other.to_string()),
        }
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for Status {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for Status {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(Status::from_name(&s))
    }
}

/// One record of the results stream: the outcome for one query scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizationResult {
    /// Index of the query scan in its sequence.
    pub frame: u64,
    /// Time stamp of the scan, seconds.
    pub stamp_s: f64,
    /// Outcome.
    pub status: Status,
    /// Sensor pose in the map frame, when the localizer produced one.
    pub t_map_sensor: Option<Isometry3<f64>>,
    /// Confidence in [0, 1].
    pub confidence: f64,
    /// Per-stage wall time, stage name → milliseconds.
    pub stage_ms: Option<BTreeMap<String, f64>>,
    /// 6×6 pose covariance.
    pub covariance: Option<Matrix6<f64>>,
    /// Query segments described with the fused LiDAR–vision model (`oneshot localize
    /// --camera`; absent without a camera).
    pub fused_segments: Option<u64>,
    /// What verification saw, where the clique search ran (`oneshot localize` writes
    /// it; optional).
    pub verification: Option<Verification>,
}

/// A result's verification: how many query segments and candidate correspondences it
/// had, the clique it found, and whether the clique search proved that clique the
/// largest (false: it stopped at its budget, `clique_budget`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Verification {
    /// Query segments.
    pub segments: u64,
    /// Candidate correspondences.
    pub candidates: u64,
    /// Clique size.
    pub clique: u64,
    /// The search proved the clique the largest.
    pub clique_proven: bool,
}

/// The record as it is on the wire.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RawRecord {
    frame: u64,
    stamp_s: f64,
    status: Status,
    #[serde(rename = "T_map_sensor", default)]
    t_map_sensor: Option<Vec<f64>>,
    confidence: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    stage_ms: Option<BTreeMap<String, f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    covariance: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fused_segments: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    verification: Option<Verification>,
}

/// Errors reading or writing a results stream.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// The file could not be opened or read.
    #[error("cannot read results '{path}'")]
    Read {
        /// The results file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The stream could not be written.
    #[error("cannot write results '{path}'")]
    Write {
        /// The results file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Writing the finished file atomically failed.
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
    /// A line is not a valid JSON record of the schema.
    #[error("{path}:{line}: malformed results record: {cause}")]
    Malformed {
        /// The results file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parser's message (part of this error's text, so not a `source`).
        cause: serde_json::Error,
    },
    /// A record is well-formed JSON but its values are invalid.
    #[error("{path}:{line}: invalid results record: {reason}")]
    Invalid {
        /// The results file (or `<memory>` when writing).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(path: &Path, line: usize, reason: String) -> ResultsError {
    ResultsError::Invalid {
        path: path.to_path_buf(),
        line,
        reason,
    }
}

/// Builds a rigid transform from 16 row-major numbers, or says why they are not one.
pub fn isometry_from_row_major(m: &[f64]) -> Result<Isometry3<f64>, String> {
    if m.len() != 16 {
        return Err(format!("T_map_sensor has {} numbers, expected 16", m.len()));
    }
    if let Some(i) = m.iter().position(|v| !v.is_finite()) {
        return Err(format!("T_map_sensor element {i} is not finite"));
    }
    let bottom = [m[12], m[13], m[14], m[15]];
    let expected = [0.0, 0.0, 0.0, 1.0];
    if bottom
        .iter()
        .zip(expected)
        .any(|(a, b)| (a - b).abs() > RIGID_TOLERANCE)
    {
        return Err(format!(
            "T_map_sensor bottom row is {bottom:?}, expected [0, 0, 0, 1]: not rigid"
        ));
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
    if ortho > RIGID_TOLERANCE {
        return Err(format!(
            "T_map_sensor rotation is not orthonormal (|RᵀR − I| = {ortho:.3e}): not rigid"
        ));
    }
    if r.determinant() <= 0.0 {
        return Err("T_map_sensor rotation has determinant ≤ 0 (a reflection): not rigid".into());
    }
    // Project the (nearly orthonormal) matrix onto the closest rotation.
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 50, Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// The 16 row-major numbers of a rigid transform.
pub fn isometry_to_row_major(t: &Isometry3<f64>) -> [f64; 16] {
    let h = t.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = h[(r, c)];
        }
    }
    out
}

impl RawRecord {
    fn validate(self, path: &Path, line: usize) -> Result<LocalizationResult, ResultsError> {
        if !self.stamp_s.is_finite() {
            return Err(invalid(path, line, "stamp_s is not finite".into()));
        }
        if !self.confidence.is_finite() || !(0.0..=1.0).contains(&self.confidence) {
            return Err(invalid(
                path,
                line,
                format!("confidence {} is not in [0, 1]", self.confidence),
            ));
        }
        let t_map_sensor = match &self.t_map_sensor {
            None => None,
            Some(m) => Some(
                isometry_from_row_major(m)
                    .map_err(|r| invalid(path, line, format!("frame {}: {r}", self.frame)))?,
            ),
        };
        if self.status == Status::Localized && t_map_sensor.is_none() {
            return Err(invalid(
                path,
                line,
                format!(
                    "frame {}: status localized without T_map_sensor",
                    self.frame
                ),
            ));
        }
        if let Some(stages) = &self.stage_ms
            && let Some((name, v)) = stages.iter().find(|(_, v)| !v.is_finite() || **v < 0.0)
        {
            return Err(invalid(
                path,
                line,
                format!("stage_ms.{name} = {v} is not a finite non-negative time"),
            ));
        }
        let covariance = match &self.covariance {
            None => None,
            Some(c) => {
                if c.len() != 36 {
                    return Err(invalid(
                        path,
                        line,
                        format!("covariance has {} numbers, expected 36", c.len()),
                    ));
                }
                if c.iter().any(|v| !v.is_finite()) {
                    return Err(invalid(path, line, "covariance is not finite".into()));
                }
                Some(Matrix6::from_row_slice(c))
            }
        };
        Ok(LocalizationResult {
            frame: self.frame,
            stamp_s: self.stamp_s,
            status: self.status,
            t_map_sensor,
            confidence: self.confidence,
            stage_ms: self.stage_ms,
            covariance,
            fused_segments: self.fused_segments,
            verification: self.verification,
        })
    }

    fn from_result(r: &LocalizationResult) -> RawRecord {
        RawRecord {
            frame: r.frame,
            stamp_s: r.stamp_s,
            status: r.status.clone(),
            t_map_sensor: r.t_map_sensor.map(|t| isometry_to_row_major(&t).to_vec()),
            confidence: r.confidence,
            fused_segments: r.fused_segments,
            verification: r.verification,
            stage_ms: r.stage_ms.clone(),
            covariance: r.covariance.map(|c| {
                let mut v = Vec::with_capacity(36);
                for row in 0..6 {
                    for col in 0..6 {
                        v.push(c[(row, col)]);
                    }
                }
                v
            }),
        }
    }
}

/// Parses one line (1-based `line` of `path`, for messages) into a validated record.
pub fn parse_record(
    text: &str,
    path: &Path,
    line: usize,
) -> Result<LocalizationResult, ResultsError> {
    let raw: RawRecord = serde_json::from_str(text).map_err(|cause| ResultsError::Malformed {
        path: path.to_path_buf(),
        line,
        cause,
    })?;
    raw.validate(path, line)
}

/// Reads a whole results stream from `reader`; `path` names it in messages.
pub fn read_results_from<R: BufRead>(
    reader: R,
    path: &Path,
) -> Result<Vec<LocalizationResult>, ResultsError> {
    let mut out = Vec::new();
    for (i, line) in reader.lines().enumerate() {
        let line = line.map_err(|source| ResultsError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        out.push(parse_record(&line, path, i + 1)?);
    }
    Ok(out)
}

/// Reads a whole results file.
pub fn read_results(path: &Path) -> Result<Vec<LocalizationResult>, ResultsError> {
    let f = std::fs::File::open(path).map_err(|source| ResultsError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    read_results_from(BufReader::new(f), path)
}

/// One record as one JSON line (without the newline). Refuses records that the reader
/// would refuse (non-finite values, non-rigid pose, `localized` without a pose).
pub fn to_json_line(r: &LocalizationResult) -> Result<String, ResultsError> {
    let raw = RawRecord::from_result(r);
    raw.clone().validate(Path::new("<memory>"), 1)?;
    serde_json::to_string(&raw)
        .map_err(|e| invalid(Path::new("<memory>"), 1, format!("frame {}: {e}", r.frame)))
}

/// Writes records one JSON line each, as they come (e.g. to a file being filled by a
/// localizer run). `path` names the destination in messages.
#[derive(Debug)]
pub struct ResultsWriter<W: Write> {
    inner: W,
    path: PathBuf,
    line: usize,
}

impl<W: Write> ResultsWriter<W> {
    /// A writer onto `inner`.
    pub fn new(inner: W, path: &Path) -> Self {
        ResultsWriter {
            inner,
            path: path.to_path_buf(),
            line: 0,
        }
    }

    /// Appends one record.
    pub fn write(&mut self, r: &LocalizationResult) -> Result<(), ResultsError> {
        self.line += 1;
        let text = to_json_line(r).map_err(|e| match e {
            ResultsError::Invalid { reason, .. } => invalid(&self.path, self.line, reason),
            other => other,
        })?;
        writeln!(self.inner, "{text}").map_err(|source| ResultsError::Write {
            path: self.path.clone(),
            source,
        })
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, ResultsError> {
        self.inner.flush().map_err(|source| ResultsError::Write {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.inner)
    }
}

/// The whole stream as JSON Lines text.
pub fn results_to_string(results: &[LocalizationResult]) -> Result<String, ResultsError> {
    let mut w = ResultsWriter::new(Vec::new(), Path::new("<memory>"));
    for r in results {
        w.write(r)?;
    }
    let bytes = w.finish()?;
    // serde_json writes UTF-8 only.
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Writes a whole results file atomically (temporary name, then rename).
pub fn write_results(path: &Path, results: &[LocalizationResult]) -> Result<(), ResultsError> {
    let mut w = ResultsWriter::new(Vec::new(), path);
    for r in results {
        w.write(r)?;
    }
    let bytes = w.finish()?;
    crate::io::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn p() -> &'static Path {
        Path::new("r.jsonl")
    }

    fn sample() -> LocalizationResult {
        let mut stages = BTreeMap::new();
        stages.insert("segment".to_string(), 4.5);
        stages.insert("match".to_string(), 1.25);
        LocalizationResult {
            frame: 7,
            stamp_s: 0.7,
            status: Status::Localized,
            t_map_sensor: Some(Isometry3::new(
                Vector3::new(1.0, -2.0, 0.5),
                Vector3::new(0.1, -0.2, 2.9),
            )),
            confidence: 0.8,
            stage_ms: Some(stages),
            covariance: Some(Matrix6::from_fn(|r, c| (r * 6 + c) as f64 * 1e-3)),
            fused_segments: Some(12),
            verification: Some(Verification {
                segments: 40,
                candidates: 900,
                clique: 12,
                clique_proven: false,
            }),
        }
    }

    #[test]
    fn round_trip_whole_stream() {
        let a = sample();
        let b = LocalizationResult {
            frame: 8,
            stamp_s: 0.8,
            status: Status::NotLocalized,
            t_map_sensor: None,
            confidence: 0.0,
            stage_ms: None,
            covariance: None,
            fused_segments: None,
            verification: None,
        };
        let text = results_to_string(&[a.clone(), b.clone()]).expect("write");
        assert_eq!(text.lines().count(), 2);
        assert!(text.contains("\"T_map_sensor\":null"), "{text}");
        assert!(text.contains("\"status\":\"not_localized\""), "{text}");
        assert_eq!(text.matches("\"fused_segments\":12").count(), 1, "{text}");
        let back = read_results_from(text.as_bytes(), p()).expect("read");
        assert_eq!(back.len(), 2);
        assert_eq!(back[1], b);
        assert_eq!(back[0].frame, 7);
        assert_eq!(back[0].stage_ms, a.stage_ms);
        assert_eq!(back[0].fused_segments, Some(12));
        assert!(
            text.contains(
                "\"verification\":{\"segments\":40,\"candidates\":900,\"clique\":12,\"clique_proven\":false}"
            ),
            "{text}"
        );
        assert_eq!(back[0].verification, a.verification);
        assert!(
            !text
                .lines()
                .nth(1)
                .is_some_and(|l| l.contains("verification"))
        );
        // serde_json's default float parser may be off by one ulp.
        let (c0, c1) = (back[0].covariance.expect("cov"), a.covariance.expect("cov"));
        assert!((c0 - c1).abs().max() < 1e-15);
        assert_eq!(
            c0[(0, 1)],
            0.001,
            "row-major: element (0, 1) is the second number"
        );
        let (t0, t1) = (
            back[0].t_map_sensor.expect("pose"),
            a.t_map_sensor.expect("pose"),
        );
        assert!((t0.translation.vector - t1.translation.vector).norm() < 1e-12);
        assert!(t0.rotation.angle_to(&t1.rotation) < 1e-9);
    }

    #[test]
    fn file_round_trip() {
        let dir = tempfile::tempdir().expect("tmp");
        let f = dir.path().join("r.jsonl");
        write_results(&f, &[sample()]).expect("write");
        let back = read_results(&f).expect("read");
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].status, Status::Localized);
    }

    #[test]
    fn row_major_layout() {
        let line = r#"{"frame":0,"stamp_s":0,"status":"localized","T_map_sensor":[0,-1,0,5, 1,0,0,6, 0,0,1,7, 0,0,0,1],"confidence":1}"#;
        let r = parse_record(line, p(), 1).expect("parse");
        let t = r.t_map_sensor.expect("pose");
        assert_eq!(t.translation.vector, Vector3::new(5.0, 6.0, 7.0));
        // x axis of the sensor maps to +y of the map: a +90° yaw.
        let x = t.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
        assert_eq!(isometry_to_row_major(&t)[3], 5.0);
        assert!((isometry_to_row_major(&t)[1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn statuses_and_unknown_strings() {
        for (name, st) in [
            ("localized", Status::Localized),
            ("not_localized", Status::NotLocalized),
            ("no_segments", Status::NoSegments),
            ("error", Status::Error),
            ("degraded", Status::Other("degraded".into())),
        ] {
            let line = format!(
                r#"{{"frame":1,"stamp_s":0.1,"status":"{name}","confidence":0.5,"T_map_sensor":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}}"#
            );
            let r = parse_record(&line, p(), 3).expect("parse");
            assert_eq!(r.status, st);
            assert_eq!(r.status.as_str(), name);
        }
        // Absent pose is allowed for anything but localized.
        let r = parse_record(
            r#"{"frame":1,"stamp_s":0.1,"status":"no_segments","confidence":0}"#,
            p(),
            1,
        )
        .expect("parse");
        assert!(r.t_map_sensor.is_none());
    }

    fn err_text(text: &str) -> String {
        match read_results_from(text.as_bytes(), p()) {
            Ok(_) => panic!("accepted: {text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn malformed_lines_name_the_line() {
        let good = r#"{"frame":0,"stamp_s":0,"status":"not_localized","confidence":0}"#;
        let e = err_text(&format!("{good}\n\n{good}\n{{\"frame\":3,\"stamp_s\":\n"));
        assert!(e.starts_with("r.jsonl:4:"), "{e}");
        assert!(e.contains("malformed"), "{e}");
        let e = err_text(&format!(
            "{good}\n{{\"frame\":-1,\"stamp_s\":0,\"status\":\"error\",\"confidence\":0}}\n"
        ));
        assert!(e.starts_with("r.jsonl:2:"), "{e}");
        let e = err_text(r#"{"stamp_s":0,"status":"error","confidence":0}"#);
        assert!(e.starts_with("r.jsonl:1:") && e.contains("frame"), "{e}");
        let e = err_text(&format!("{good}\n{good}\n{good}\nnot json\n"));
        assert!(e.starts_with("r.jsonl:4:"), "{e}");
    }

    #[test]
    fn invalid_values_name_the_line() {
        let pose = |m: &str| {
            format!(
                r#"{{"frame":9,"stamp_s":0,"status":"localized","confidence":0.5,"T_map_sensor":[{m}]}}"#
            )
        };
        let good = pose("1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1");
        // Non-rigid: scaled rotation.
        let e = err_text(&format!(
            "{good}\n{}",
            pose("2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1")
        ));
        assert!(
            e.starts_with("r.jsonl:2:") && e.contains("not rigid"),
            "{e}"
        );
        // Reflection.
        let e = err_text(&pose("-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1"));
        assert!(
            e.starts_with("r.jsonl:1:") && e.contains("reflection"),
            "{e}"
        );
        // Bad bottom row.
        let e = err_text(&pose("1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1"));
        assert!(e.contains("bottom row"), "{e}");
        // Wrong length.
        let e = err_text(&pose("1,0,0,0, 0,1,0,0, 0,0,1,0"));
        assert!(e.contains("12 numbers"), "{e}");
        // Non-finite: JSON has no NaN literal, but huge numbers overflow to infinity.
        let e = err_text(&pose("1,0,0,1e999, 0,1,0,0, 0,0,1,0, 0,0,0,1"));
        assert!(e.starts_with("r.jsonl:1:"), "{e}");
        // Null inside the matrix is malformed.
        let e = err_text(&pose("1,0,0,null, 0,1,0,0, 0,0,1,0, 0,0,0,1"));
        assert!(e.starts_with("r.jsonl:1:"), "{e}");
        // Localized without a pose.
        let e = err_text(r#"{"frame":2,"stamp_s":0,"status":"localized","confidence":0.5}"#);
        assert!(e.contains("without T_map_sensor"), "{e}");
        // Confidence outside [0, 1].
        let e = err_text(r#"{"frame":2,"stamp_s":0,"status":"error","confidence":1.5}"#);
        assert!(e.contains("confidence"), "{e}");
        // Negative stage time.
        let e = err_text(
            r#"{"frame":2,"stamp_s":0,"status":"error","confidence":0,"stage_ms":{"icp":-1}}"#,
        );
        assert!(e.contains("stage_ms.icp"), "{e}");
        // Covariance of the wrong size.
        let e = err_text(
            r#"{"frame":2,"stamp_s":0,"status":"error","confidence":0,"covariance":[1,2]}"#,
        );
        assert!(e.contains("covariance has 2"), "{e}");
    }

    #[test]
    fn empty_stream_and_blank_lines() {
        assert!(read_results_from(&b""[..], p()).expect("empty").is_empty());
        assert!(
            read_results_from(&b"\n  \n"[..], p())
                .expect("blank")
                .is_empty()
        );
    }

    #[test]
    fn writer_refuses_what_the_reader_would_refuse() {
        let mut r = sample();
        r.stamp_s = f64::NAN;
        assert!(to_json_line(&r).is_err());
        let mut r = sample();
        r.t_map_sensor = None;
        let e = to_json_line(&r).expect_err("localized without pose");
        assert!(e.to_string().contains("without T_map_sensor"), "{e}");
        let mut r = sample();
        r.confidence = f64::INFINITY;
        assert!(to_json_line(&r).is_err());
    }

    #[test]
    fn missing_file_names_it() {
        let e = read_results(Path::new("/nonexistent/r.jsonl")).expect_err("missing");
        assert!(e.to_string().contains("/nonexistent/r.jsonl"), "{e}");
    }
}
