//! The KITTI odometry layout (also SemanticKITTI labels), read with errors that name the
//! file and the line or byte offset.
//!
//! ```text
//! SEQ_DIR/velodyne/NNNNNN.bin    float32 LE x y z reflectance per point, LiDAR frame
//! SEQ_DIR/labels/NNNNNN.label    uint32 LE per point: instance << 16 | class
//! SEQ_DIR/image_2/NNNNNN.png     left colour camera
//! SEQ_DIR/poses.txt              per frame a 3x4 row-major camera-0 pose P(i)
//! SEQ_DIR/calib.txt              P0..P3 (3x4) and Tr (3x4, LiDAR -> camera 0)
//! SEQ_DIR/times.txt              seconds per frame
//! ```
//!
//! Poses are converted to the LiDAR frame: `T_world_lidar(i) = Tr⁻¹ · P(i) · Tr`, so the
//! world frame is the LiDAR frame at frame 0 of the sequence.

use crate::cloud::Point;
use nalgebra::{Isometry3, Matrix3, Matrix3x4, Matrix4, Rotation3, Translation3, UnitQuaternion};
use std::fs;
use std::path::{Path, PathBuf};

/// Bytes per point record in a `.bin` scan.
pub const POINT_RECORD_BYTES: usize = 16;

/// How far a pose's rotation may be from orthonormal (max abs entry of RᵀR − I).
const ROTATION_TOLERANCE: f64 = 1e-3;

/// Errors reading a dataset. Every variant names the file; parse errors name the line,
/// binary errors the byte offset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file or folder could not be read.
    #[error("cannot read '{path}': {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A `.bin` or `.label` file ends inside a record.
    #[error(
        "'{path}' is truncated: {len_bytes} bytes is not a whole number of {record_bytes}-byte records; the incomplete record starts at byte offset {offset_bytes}"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Its size.
        len_bytes: usize,
        /// Size of one record.
        record_bytes: usize,
        /// Offset of the incomplete record.
        offset_bytes: usize,
    },
    /// A point coordinate is NaN or infinite.
    #[error("'{path}': point {index} at byte offset {offset_bytes} has a non-finite coordinate")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Point index.
        index: usize,
        /// Byte offset of the point record.
        offset_bytes: usize,
    },
    /// A text file has a malformed line.
    #[error("'{path}' line {line}: {why}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// A required entry of `calib.txt` is missing.
    #[error("'{path}' has no '{key}:' line")]
    MissingCalib {
        /// The calibration file.
        path: PathBuf,
        /// The missing key (e.g. `Tr`).
        key: &'static str,
    },
    /// Poses exist but no calibration to convert them to the LiDAR frame.
    #[error("'{path}' is missing: poses.txt needs calib.txt with a Tr line to give LiDAR poses")]
    MissingCalibFile {
        /// The expected calib.txt path.
        path: PathBuf,
    },
    /// The folder is not a KITTI sequence.
    #[error("'{path}' is not a KITTI-layout sequence folder (no velodyne/ folder)")]
    NotASequence {
        /// The folder.
        path: PathBuf,
    },
    /// A label file does not have one label per point.
    #[error("'{path}' has {labels} labels but its scan has {points} points")]
    LabelCount {
        /// The label file.
        path: PathBuf,
        /// Labels in the file.
        labels: usize,
        /// Points in the scan.
        points: usize,
    },
    /// A frame that was asked for has no scan.
    #[error("frame {frame} has no scan in '{path}'")]
    NoSuchFrame {
        /// The sequence folder.
        path: PathBuf,
        /// The frame number.
        frame: usize,
    },
    /// An image could not be decoded.
    #[error("cannot decode image '{path}': {source}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Camera calibration of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Calib {
    /// Projection matrices P0..P3 (camera i, rectified, from camera-0 coordinates).
    pub p: [Matrix3x4<f64>; 4],
    /// `Tr`: the LiDAR → camera-0 transform as read (4×4, last row 0 0 0 1).
    pub t_cam0_lidar_matrix: Matrix4<f64>,
}

impl Calib {
    /// Parses `calib.txt`. `P0`..`P3` and `Tr` are required.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let text = fs::read_to_string(path).map_err(io_error(path))?;
        Self::parse(&text, path)
    }

    /// Parses the text of a `calib.txt`; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, DatasetError> {
        let mut p: [Option<Matrix3x4<f64>>; 4] = [None; 4];
        let mut tr = None;
        for (i, line) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let Some((key, rest)) = line.split_once(':') else {
                return Err(DatasetError::Parse {
                    path: path.to_path_buf(),
                    line: line_no,
                    why: "expected 'KEY: numbers'".into(),
                });
            };
            let slot = match key.trim() {
                "P0" => &mut p[0],
                "P1" => &mut p[1],
                "P2" => &mut p[2],
                "P3" => &mut p[3],
                "Tr" => &mut tr,
                _ => continue, // other keys (e.g. Tr_imu_velo) are not needed
            };
            *slot = Some(parse_3x4(rest, path, line_no)?);
        }
        let take = |m: Option<Matrix3x4<f64>>, key: &'static str| {
            m.ok_or(DatasetError::MissingCalib {
                path: path.to_path_buf(),
                key,
            })
        };
        let tr = take(tr, "Tr")?;
        Ok(Calib {
            p: [
                take(p[0], "P0")?,
                take(p[1], "P1")?,
                take(p[2], "P2")?,
                take(p[3], "P3")?,
            ],
            t_cam0_lidar_matrix: to_4x4(&tr),
        })
    }

    /// Converts a camera-0 pose `P(i)` (4×4) to the LiDAR pose `Tr⁻¹ · P(i) · Tr`.
    /// Returns `None` when `Tr` is singular.
    pub fn lidar_pose_matrix(&self, p_cam: &Matrix4<f64>) -> Option<Matrix4<f64>> {
        let tr = self.t_cam0_lidar_matrix;
        let tr_inv = tr.try_inverse()?;
        Some(tr_inv * p_cam * tr)
    }
}

fn parse_numbers(text: &str, path: &Path, line: usize) -> Result<Vec<f64>, DatasetError> {
    text.split_whitespace()
        .map(|t| {
            let v: f64 = t.parse().map_err(|_| DatasetError::Parse {
                path: path.to_path_buf(),
                line,
                why: format!("'{t}' is not a number"),
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DatasetError::Parse {
                    path: path.to_path_buf(),
                    line,
                    why: format!("'{t}' is not finite"),
                })
            }
        })
        .collect()
}

fn parse_3x4(text: &str, path: &Path, line: usize) -> Result<Matrix3x4<f64>, DatasetError> {
    let v = parse_numbers(text, path, line)?;
    if v.len() != 12 {
        return Err(DatasetError::Parse {
            path: path.to_path_buf(),
            line,
            why: format!(
                "expected 12 numbers (a 3x4 matrix, row-major), found {}",
                v.len()
            ),
        });
    }
    Ok(Matrix3x4::from_row_slice(&v))
}

fn to_4x4(m: &Matrix3x4<f64>) -> Matrix4<f64> {
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 4>(0, 0).copy_from(m);
    out
}

/// Turns a 4×4 rigid transform into an isometry; `None` when its rotation part is not
/// orthonormal within tolerance or it is not finite.
pub fn isometry_from_matrix(m: &Matrix4<f64>) -> Option<Isometry3<f64>> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
        return None;
    }
    // Nearest rotation (removes the small non-orthonormality of stored poses).
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
    let t = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Some(Isometry3::from_parts(
        t,
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// One scan with its optional labels.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// Frame number.
    pub frame: usize,
    /// The points, LiDAR frame.
    pub points: Vec<Point>,
    /// One SemanticKITTI label per point, when the sequence has labels.
    pub labels: Option<Vec<u32>>,
}

/// The class of a SemanticKITTI label (lower 16 bits).
pub fn label_class(label: u32) -> u16 {
    (label & 0xFFFF) as u16
}

/// The instance id of a SemanticKITTI label (upper 16 bits).
pub fn label_instance(label: u32) -> u16 {
    (label >> 16) as u16
}

/// A KITTI-layout sequence folder.
#[derive(Debug, Clone)]
pub struct Sequence {
    root: PathBuf,
    calib: Option<Calib>,
    t_world_lidar: Vec<Isometry3<f64>>,
    times_s: Vec<f64>,
    frames: Vec<usize>,
}

impl Sequence {
    /// Opens a sequence: lists its scans and reads calibration, poses and times when present.
    /// `poses.txt` requires `calib.txt` with `Tr`.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let velodyne = dir.join("velodyne");
        if !velodyne.is_dir() {
            return Err(DatasetError::NotASequence {
                path: dir.to_path_buf(),
            });
        }
        let mut frames = Vec::new();
        for entry in fs::read_dir(&velodyne).map_err(io_error(&velodyne))? {
            let entry = entry.map_err(io_error(&velodyne))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if let Some(stem) = name.strip_suffix(".bin")
                && let Ok(n) = stem.parse::<usize>()
            {
                frames.push(n);
            }
        }
        frames.sort_unstable();

        let calib_path = dir.join("calib.txt");
        let calib = if calib_path.exists() {
            Some(Calib::read(&calib_path)?)
        } else {
            None
        };

        let poses_path = dir.join("poses.txt");
        let t_world_lidar = if poses_path.exists() {
            let Some(calib) = calib.as_ref() else {
                return Err(DatasetError::MissingCalibFile { path: calib_path });
            };
            read_poses(&poses_path, calib)?
        } else {
            Vec::new()
        };

        let times_path = dir.join("times.txt");
        let times_s = if times_path.exists() {
            read_times(&times_path)?
        } else {
            Vec::new()
        };

        Ok(Sequence {
            root: dir.to_path_buf(),
            calib,
            t_world_lidar,
            times_s,
            frames,
        })
    }

    /// The sequence folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Frame numbers that have a scan, ascending.
    pub fn frames(&self) -> &[usize] {
        &self.frames
    }

    /// The calibration, when `calib.txt` exists.
    pub fn calib(&self) -> Option<&Calib> {
        self.calib.as_ref()
    }

    /// Number of poses in `poses.txt` (0 without one); may exceed the number of scans.
    pub fn pose_count(&self) -> usize {
        self.t_world_lidar.len()
    }

    /// Every LiDAR pose `T_world_lidar`, indexed by frame.
    pub fn poses(&self) -> &[Isometry3<f64>] {
        &self.t_world_lidar
    }

    /// The LiDAR pose of a frame.
    pub fn t_world_lidar(&self, frame: usize) -> Option<Isometry3<f64>> {
        self.t_world_lidar.get(frame).copied()
    }

    /// The timestamp of a frame in seconds.
    pub fn time_s(&self, frame: usize) -> Option<f64> {
        self.times_s.get(frame).copied()
    }

    /// Path of a frame's scan.
    pub fn scan_path(&self, frame: usize) -> PathBuf {
        self.root.join("velodyne").join(format!("{frame:06}.bin"))
    }

    /// Path of a frame's label file.
    pub fn labels_path(&self, frame: usize) -> PathBuf {
        self.root.join("labels").join(format!("{frame:06}.label"))
    }

    /// Path of a frame's camera-2 image.
    pub fn image_path(&self, frame: usize) -> PathBuf {
        self.root.join("image_2").join(format!("{frame:06}.png"))
    }

    /// Reads a frame's scan.
    pub fn read_scan(&self, frame: usize) -> Result<Vec<Point>, DatasetError> {
        let mut points = Vec::new();
        self.read_scan_into(frame, &mut points)?;
        Ok(points)
    }

    /// Reads a frame's scan into `points` (cleared first), reusing its capacity.
    pub fn read_scan_into(
        &self,
        frame: usize,
        points: &mut Vec<Point>,
    ) -> Result<(), DatasetError> {
        let path = self.scan_path(frame);
        if !path.exists() {
            return Err(DatasetError::NoSuchFrame {
                path: self.root.clone(),
                frame,
            });
        }
        read_bin_into(&path, points)
    }

    /// Reads a frame's labels; `None` when the sequence has no label file for it.
    pub fn read_labels(&self, frame: usize) -> Result<Option<Vec<u32>>, DatasetError> {
        let path = self.labels_path(frame);
        if !path.exists() {
            return Ok(None);
        }
        read_labels(&path).map(Some)
    }

    /// Reads a frame's scan and labels, checking that there is one label per point.
    pub fn read_frame(&self, frame: usize) -> Result<Frame, DatasetError> {
        let points = self.read_scan(frame)?;
        let labels = self.read_labels(frame)?;
        if let Some(l) = &labels
            && l.len() != points.len()
        {
            return Err(DatasetError::LabelCount {
                path: self.labels_path(frame),
                labels: l.len(),
                points: points.len(),
            });
        }
        Ok(Frame {
            frame,
            points,
            labels,
        })
    }

    /// Reads a frame's camera-2 image; `None` when there is none.
    pub fn read_image(&self, frame: usize) -> Result<Option<image::RgbImage>, DatasetError> {
        let path = self.image_path(frame);
        if !path.exists() {
            return Ok(None);
        }
        let img = image::open(&path).map_err(|source| DatasetError::Image {
            path: path.clone(),
            source,
        })?;
        Ok(Some(img.to_rgb8()))
    }
}

/// Reads a KITTI `.bin` scan.
pub fn read_bin(path: &Path) -> Result<Vec<Point>, DatasetError> {
    let mut points = Vec::new();
    read_bin_into(path, &mut points)?;
    Ok(points)
}

/// Reads a KITTI `.bin` scan into `points` (cleared first). A size that is not a multiple
/// of 16 bytes, or a non-finite coordinate, is an error naming the byte offset.
pub fn read_bin_into(path: &Path, points: &mut Vec<Point>) -> Result<(), DatasetError> {
    let bytes = fs::read(path).map_err(io_error(path))?;
    let rem = bytes.len() % POINT_RECORD_BYTES;
    if rem != 0 {
        return Err(DatasetError::Truncated {
            path: path.to_path_buf(),
            len_bytes: bytes.len(),
            record_bytes: POINT_RECORD_BYTES,
            offset_bytes: bytes.len() - rem,
        });
    }
    points.clear();
    points.reserve(bytes.len() / POINT_RECORD_BYTES);
    for (index, rec) in bytes.chunks_exact(POINT_RECORD_BYTES).enumerate() {
        let f = |k: usize| {
            f32::from_le_bytes([rec[4 * k], rec[4 * k + 1], rec[4 * k + 2], rec[4 * k + 3]])
        };
        let p = Point {
            x: f(0),
            y: f(1),
            z: f(2),
            intensity: f(3),
        };
        if !p.is_finite() || !p.intensity.is_finite() {
            return Err(DatasetError::NonFinite {
                path: path.to_path_buf(),
                index,
                offset_bytes: index * POINT_RECORD_BYTES,
            });
        }
        points.push(p);
    }
    Ok(())
}

/// Encodes points as a KITTI `.bin` (the inverse of [`read_bin`]).
pub fn encode_bin(points: &[Point]) -> Vec<u8> {
    let mut out = Vec::with_capacity(points.len() * POINT_RECORD_BYTES);
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Reads a SemanticKITTI `.label` file.
pub fn read_labels(path: &Path) -> Result<Vec<u32>, DatasetError> {
    let bytes = fs::read(path).map_err(io_error(path))?;
    let rem = bytes.len() % 4;
    if rem != 0 {
        return Err(DatasetError::Truncated {
            path: path.to_path_buf(),
            len_bytes: bytes.len(),
            record_bytes: 4,
            offset_bytes: bytes.len() - rem,
        });
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Reads `poses.txt` and converts every row to `T_world_lidar` with the calibration.
pub fn read_poses(path: &Path, calib: &Calib) -> Result<Vec<Isometry3<f64>>, DatasetError> {
    let text = fs::read_to_string(path).map_err(io_error(path))?;
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let p = to_4x4(&parse_3x4(line, path, line_no)?);
        let bad = |why: &str| DatasetError::Parse {
            path: path.to_path_buf(),
            line: line_no,
            why: why.into(),
        };
        let m = calib
            .lidar_pose_matrix(&p)
            .ok_or_else(|| bad("calibration Tr is singular"))?;
        let iso = isometry_from_matrix(&m)
            .ok_or_else(|| bad("the pose's rotation is not orthonormal"))?;
        poses.push(iso);
    }
    Ok(poses)
}

/// Reads `times.txt` (one number of seconds per line).
pub fn read_times(path: &Path) -> Result<Vec<f64>, DatasetError> {
    let text = fs::read_to_string(path).map_err(io_error(path))?;
    let mut times = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = parse_numbers(line, path, i + 1)?;
        if v.len() != 1 {
            return Err(DatasetError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                why: format!("expected one number of seconds, found {}", v.len()),
            });
        }
        times.push(v[0]);
    }
    Ok(times)
}
