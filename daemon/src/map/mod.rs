//! The localization map: described segments in the map frame plus a voxelized point map
//! for ICP, built from a mapping drive with ground-truth poses, stored in a versioned,
//! checksummed binary file (see [`format`] for the layout).
//!
//! Building ([`MapBuilder`]): every scan is segmented and described; each segment's
//! centroid goes to the map frame with the scan's `T_world_lidar`. A segment whose
//! map-frame centroid lies within `merge_radius_m` of a map segment with a descriptor
//! within `merge_descriptor_distance` (over its first `merge_descriptor_dims` values, the
//! segment's shape) is a repeated observation: the map segment counts
//! it and keeps the observation with the most points (the most complete view: its
//! centroid, extent, descriptor and source frame). Otherwise it becomes a new map
//! segment. So the map grows with the distance driven, not with the scans. Scan points
//! within `max_point_range_m` go into a 0.2 m voxel grid (one centroid per voxel) that
//! becomes the [`PointMap`].
//!
//! Fused descriptors ([`MapFused`], `oneshot map build --camera`): when a scan comes with
//! its camera image ([`MapBuilder::add_points_with_camera`]), the segments in the camera's
//! view are also described with the fused LiDAR–vision model
//! ([`crate::describe::fused`]). A map segment keeps, beside its LiDAR descriptor, the
//! fused descriptor of its in-view observation with the most points (which may be
//! another observation than the one its LiDAR descriptor and centroid come from); a
//! segment never seen in the camera has none. Merging decides on the LiDAR descriptor.

pub mod format;

use crate::pose::{PointMap, PointMapConfig, PoseError};
use nalgebra::{Isometry3, Point3};
use std::collections::HashMap;

pub use format::{MapFileError, load, save};

/// What the map was built with.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMeta {
    /// Descriptor model id (e.g. `eigen-v1`).
    pub model_id: String,
    /// SHA-256 of the descriptor model.
    pub model_sha256: [u8; 32],
    /// Sensor table name the scans were segmented with.
    pub sensor: String,
    /// Descriptor length.
    pub dim: usize,
    /// Scans the map was built from.
    pub scans: u64,
    /// Length of the mapping trajectory, metres.
    pub trajectory_m: f64,
    /// Voxel edge of the point map, metres.
    pub voxel_m: f32,
    /// The segmentation the scans were segmented with ([`MapBuilder::add_points`] records
    /// its segmenter's): the localizer segments its scans the same way. `None` for maps
    /// built from segments made elsewhere ([`MapBuilder::add_scan`]) and for files of
    /// format versions 1 and 2, which were segmented with the defaults.
    pub segmentation: Option<crate::segment::SegmentationConfig>,
}

/// The fused model a map's fused descriptors were made with.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedMeta {
    /// `oneshot.model_id` of the fused model (e.g. `fused-v1`).
    pub model_id: String,
    /// SHA-256 of the fused model file.
    pub model_sha256: [u8; 32],
    /// Fused descriptor length.
    pub dim: usize,
}

/// Fused descriptors of the map segments that were seen in the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct MapFused {
    /// The model.
    pub meta: FusedMeta,
    /// Map segment of each row (distinct, each `< segments.len()`).
    pub segments: Vec<u32>,
    /// Descriptors, `segments.len() × meta.dim` row-major.
    pub descriptors: Vec<f32>,
}

impl MapFused {
    /// Rows (segments with a fused descriptor).
    pub fn len(&self) -> usize {
        self.segments.len()
    }

    /// True when no segment has one.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }
}

/// The segments of a map, structure of arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapSegments {
    /// Centroids, map frame, metres.
    pub centroids: Vec<[f32; 3]>,
    /// Axis-aligned extents in the source scan's sensor frame, metres.
    pub extents: Vec<[f32; 3]>,
    /// Descriptors, `len × dim` row-major.
    pub descriptors: Vec<f32>,
    /// Frame of the kept observation.
    pub source_frames: Vec<u32>,
    /// Number of observations merged into the segment.
    pub observations: Vec<u32>,
    /// Points of the kept observation (for merging; not stored in the file).
    pub points: Vec<u32>,
}

impl MapSegments {
    /// Number of segments.
    pub fn len(&self) -> usize {
        self.centroids.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.centroids.is_empty()
    }
}

/// A loaded or built map.
#[derive(Debug)]
pub struct Map {
    /// What it was built with.
    pub meta: MapMeta,
    /// The segments.
    pub segments: MapSegments,
    /// The point map for ICP.
    pub point_map: PointMap,
    /// Fused descriptors (maps built with a camera; `None` for LiDAR-only maps).
    pub fused: Option<MapFused>,
}

impl Map {
    /// Map segments per kilometre of mapping trajectory (`None` for a standing map).
    pub fn segments_per_km(&self) -> Option<f64> {
        (self.meta.trajectory_m > 1.0)
            .then(|| self.segments.len() as f64 / (self.meta.trajectory_m / 1000.0))
    }
}

/// How a map is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapBuildConfig {
    /// Observations closer than this (map-frame centroids) may merge, metres.
    pub merge_radius_m: f32,
    /// … when their descriptors are closer than this (Euclidean) …
    pub merge_descriptor_distance: f32,
    /// … over their first this many values (0: all; the describer's
    /// [`crate::describe::SegmentDescriber::shape_dim`]: a segment's scan context differs
    /// from scan to scan, its shape less).
    pub merge_descriptor_dims: usize,
    /// Point map voxel edge and normals.
    pub point_map: PointMapConfig,
    /// Scan points farther than this do not go into the point map, metres.
    pub max_point_range_m: f32,
    /// Scan points nearer than this (the vehicle) do not go into the point map, metres.
    pub min_point_range_m: f32,
}

impl Default for MapBuildConfig {
    fn default() -> Self {
        MapBuildConfig {
            merge_radius_m: 0.5,
            merge_descriptor_distance: 1.0,
            merge_descriptor_dims: 0,
            point_map: PointMapConfig::default(),
            max_point_range_m: 60.0,
            min_point_range_m: 2.0,
        }
    }
}

/// Accumulates scans into a map.
#[derive(Debug)]
pub struct MapBuilder {
    config: MapBuildConfig,
    meta: MapMeta,
    segments: MapSegments,
    grid: HashMap<[i32; 3], Vec<u32>>,
    voxels: HashMap<[i32; 3], ([f64; 3], u32)>,
    last_position: Option<[f64; 3]>,
    /// Last frame that observed each segment (two segments of one scan never merge).
    last_frame: Vec<u32>,
    /// Fused descriptors, when built with a camera.
    fused: Option<MapFused>,
    /// Per map segment, its row in `fused` (`NO_ROW`: none yet).
    fused_row: Vec<u32>,
    /// Per fused row, the points of the observation it came from.
    fused_points: Vec<u32>,
}

const NO_ROW: u32 = u32::MAX;

fn cell(p: &[f32; 3], inv: f32) -> [i32; 3] {
    [
        (p[0] * inv).floor() as i32,
        (p[1] * inv).floor() as i32,
        (p[2] * inv).floor() as i32,
    ]
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl MapBuilder {
    /// A builder for descriptors of `model_id` / `model_sha256` with `dim` floats, scans
    /// segmented with the sensor table `sensor`.
    pub fn new(
        model_id: &str,
        model_sha256: [u8; 32],
        dim: usize,
        sensor: &str,
        config: MapBuildConfig,
    ) -> Self {
        MapBuilder {
            meta: MapMeta {
                model_id: model_id.to_string(),
                model_sha256,
                sensor: sensor.to_string(),
                dim,
                scans: 0,
                trajectory_m: 0.0,
                voxel_m: config.point_map.voxel_m,
                segmentation: None,
            },
            config,
            segments: MapSegments::default(),
            grid: HashMap::new(),
            voxels: HashMap::new(),
            last_position: None,
            last_frame: Vec::new(),
            fused: None,
            fused_row: Vec::new(),
            fused_points: Vec::new(),
        }
    }

    /// Also stores fused descriptors of `dim` floats made with the fused model
    /// `model_id` / `model_sha256` (given per scan to [`MapBuilder::add_scan_fused`] or
    /// [`MapBuilder::add_points_with_camera`]).
    pub fn with_fused(mut self, model_id: &str, model_sha256: [u8; 32], dim: usize) -> Self {
        self.fused = Some(MapFused {
            meta: FusedMeta {
                model_id: model_id.to_string(),
                model_sha256,
                dim,
            },
            segments: Vec::new(),
            descriptors: Vec::new(),
        });
        self
    }

    /// Map segments with a fused descriptor so far.
    pub fn fused_segments(&self) -> usize {
        self.fused.as_ref().map_or(0, MapFused::len)
    }

    /// Segments so far.
    pub fn segments(&self) -> usize {
        self.segments.len()
    }

    /// Adds one scan: its segments (sensor-frame centroids and extents, point counts,
    /// `descriptors` row-major), its points, and its pose `t_world_lidar`.
    #[allow(clippy::too_many_arguments)]
    pub fn add_scan(
        &mut self,
        frame: u32,
        t_world_lidar: &Isometry3<f64>,
        centroids: &[[f32; 3]],
        extents: &[[f32; 3]],
        point_counts: &[u32],
        descriptors: &[f32],
        points: &[crate::cloud::Point],
    ) {
        self.add_scan_fused(
            frame,
            t_world_lidar,
            centroids,
            extents,
            point_counts,
            descriptors,
            &[],
            &[],
            points,
        );
    }

    /// As [`MapBuilder::add_scan`], with the fused descriptors of the scan's segments in
    /// the camera's view: segment `fused_segments[j]` (ascending) has the descriptor
    /// `fused_descriptors[j · fused dim ..]`. Ignored unless the builder was made
    /// [`MapBuilder::with_fused`].
    #[allow(clippy::too_many_arguments)]
    pub fn add_scan_fused(
        &mut self,
        frame: u32,
        t_world_lidar: &Isometry3<f64>,
        centroids: &[[f32; 3]],
        extents: &[[f32; 3]],
        point_counts: &[u32],
        descriptors: &[f32],
        fused_segments: &[u32],
        fused_descriptors: &[f32],
        points: &[crate::cloud::Point],
    ) {
        let dim = self.meta.dim;
        let fdim = self.fused.as_ref().map_or(0, |f| f.meta.dim);
        let pos = t_world_lidar.translation.vector;
        if let Some(last) = self.last_position {
            let d = [pos.x - last[0], pos.y - last[1], pos.z - last[2]];
            self.meta.trajectory_m += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        }
        self.last_position = Some([pos.x, pos.y, pos.z]);
        self.meta.scans += 1;
        let radius = self.config.merge_radius_m.max(1e-3);
        let inv = 1.0 / radius;
        let max_d2 = self.config.merge_descriptor_distance.powi(2);
        let merge_dims = match self.config.merge_descriptor_dims {
            0 => dim,
            d => d.min(dim),
        };
        for (i, c) in centroids.iter().enumerate() {
            let w = t_world_lidar * Point3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]));
            let w = [w.x as f32, w.y as f32, w.z as f32];
            let Some(desc) = descriptors.get(i * dim..(i + 1) * dim) else {
                break;
            };
            if !w.iter().all(|v| v.is_finite()) {
                continue;
            }
            let key = cell(&w, inv);
            let mut best: Option<(u32, f32)> = None;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let k = [key[0] + dx, key[1] + dy, key[2] + dz];
                        let Some(list) = self.grid.get(&k) else {
                            continue;
                        };
                        for &m in list {
                            if self.last_frame[m as usize] == frame {
                                continue;
                            }
                            let mc = &self.segments.centroids[m as usize];
                            if dist2(mc, &w) > radius * radius {
                                continue;
                            }
                            let md = &self.segments.descriptors
                                [m as usize * dim..m as usize * dim + merge_dims];
                            let dd = dist2(md, &desc[..merge_dims]);
                            if dd <= max_d2 && best.is_none_or(|(_, b)| dd < b) {
                                best = Some((m, dd));
                            }
                        }
                    }
                }
            }
            let count = point_counts.get(i).copied().unwrap_or(0);
            let extent = extents.get(i).copied().unwrap_or([0.0; 3]);
            let fdesc = if fdim == 0 {
                None
            } else {
                fused_segments
                    .binary_search(&(i as u32))
                    .ok()
                    .and_then(|j| fused_descriptors.get(j * fdim..(j + 1) * fdim))
            };
            let m = match best {
                Some((m, _)) => {
                    let m = m as usize;
                    self.segments.observations[m] += 1;
                    self.last_frame[m] = frame;
                    if count > self.segments.points[m] {
                        // Keep the most complete view; re-file it if its cell changed.
                        let old = cell(&self.segments.centroids[m], inv);
                        if old != key {
                            if let Some(list) = self.grid.get_mut(&old) {
                                list.retain(|&x| x as usize != m);
                            }
                            self.grid.entry(key).or_default().push(m as u32);
                        }
                        self.segments.centroids[m] = w;
                        self.segments.extents[m] = extent;
                        self.segments.points[m] = count;
                        self.segments.source_frames[m] = frame;
                        self.segments.descriptors[m * dim..(m + 1) * dim].copy_from_slice(desc);
                    }
                    m
                }
                None => {
                    let m = self.segments.len() as u32;
                    self.segments.centroids.push(w);
                    self.segments.extents.push(extent);
                    self.segments.descriptors.extend_from_slice(desc);
                    self.segments.source_frames.push(frame);
                    self.segments.observations.push(1);
                    self.segments.points.push(count);
                    self.last_frame.push(frame);
                    self.fused_row.push(NO_ROW);
                    self.grid.entry(key).or_default().push(m);
                    m as usize
                }
            };
            // The fused descriptor of the in-view observation with the most points.
            if let (Some(fd), Some(f)) = (fdesc, self.fused.as_mut()) {
                match self.fused_row[m] {
                    NO_ROW => {
                        self.fused_row[m] = f.segments.len() as u32;
                        f.segments.push(m as u32);
                        f.descriptors.extend_from_slice(fd);
                        self.fused_points.push(count);
                    }
                    r if count > self.fused_points[r as usize] => {
                        let r = r as usize;
                        f.descriptors[r * fdim..(r + 1) * fdim].copy_from_slice(fd);
                        self.fused_points[r] = count;
                    }
                    _ => {}
                }
            }
        }
        let vinv = 1.0 / self.config.point_map.voxel_m.max(1e-3);
        let (rmin, rmax) = (self.config.min_point_range_m, self.config.max_point_range_m);
        for p in points {
            let r = p.range_m();
            if !p.is_finite() || r < rmin || r > rmax {
                continue;
            }
            let w = t_world_lidar * Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
            let wf = [w.x as f32, w.y as f32, w.z as f32];
            let e = self.voxels.entry(cell(&wf, vinv)).or_insert(([0.0; 3], 0));
            e.0[0] += w.x;
            e.0[1] += w.y;
            e.0[2] += w.z;
            e.1 += 1;
        }
    }

    /// Builds the point map and returns the map.
    pub fn finish(self) -> Result<Map, PoseError> {
        let points = self.voxels.values().map(|(s, n)| {
            let n = f64::from(*n);
            [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
        });
        let point_map = PointMap::build(points, &self.config.point_map)?;
        Ok(Map {
            meta: self.meta,
            segments: self.segments,
            point_map,
            fused: self.fused,
        })
    }
}

/// Errors while building a map from scans.
#[derive(Debug, thiserror::Error)]
pub enum MapBuildError {
    /// Segmentation failed.
    #[error(transparent)]
    Segment(#[from] crate::segment::SegmentError),
    /// Description failed.
    #[error(transparent)]
    Describe(#[from] crate::describe::DescribeError),
    /// Fused description (patches or the fused model) failed.
    #[error(transparent)]
    Fused(#[from] crate::describe::onnx::OnnxError),
    /// The builder stores no fused descriptors, or of another model.
    #[error("fused model '{model}' (dim {dim}) does not fit the map builder: {why}")]
    FusedModel {
        /// The describer's model id.
        model: String,
        /// Its descriptor size.
        dim: usize,
        /// What differs.
        why: String,
    },
    /// A scan came with a segmenter configured otherwise than the map's earlier scans
    /// (a map records one segmentation, [`MapMeta::segmentation`]).
    #[error(
        "frame {frame}: segmenter configured otherwise than for the map's earlier scans (one \
         map, one segmentation)"
    )]
    SegmentationChanged {
        /// The scan's frame.
        frame: u32,
    },
    /// The segmenter's configuration does not survive the map file's JSON (a
    /// non-finite number, which JSON cannot hold): the map could not say how its scans
    /// were segmented.
    #[error(
        "the segmenter's configuration cannot be recorded in the map (a number that is not \
         finite?): {why}"
    )]
    SegmentationNotRecordable {
        /// What differs after the JSON round trip.
        why: String,
    },
}

impl MapBuilder {
    /// Records `segmenter`'s configuration as the map's segmentation (first scan) or
    /// checks that it is the same (later scans).
    fn record_segmentation(
        &mut self,
        segmenter: &crate::segment::Segmenter,
        frame: u32,
    ) -> Result<(), MapBuildError> {
        match &self.meta.segmentation {
            None => {
                // The file holds it as JSON ([`format`]): check it comes back the same.
                let c = segmenter.config();
                let back: Result<crate::segment::SegmentationConfig, _> =
                    serde_json::to_string(c).and_then(|j| serde_json::from_str(&j));
                match back {
                    Ok(b) if &b == c => self.meta.segmentation = Some(b),
                    Ok(b) => {
                        return Err(MapBuildError::SegmentationNotRecordable {
                            why: format!("{c:?} came back as {b:?}"),
                        });
                    }
                    Err(e) => {
                        return Err(MapBuildError::SegmentationNotRecordable {
                            why: e.to_string(),
                        });
                    }
                }
            }
            Some(c) if c != segmenter.config() => {
                return Err(MapBuildError::SegmentationChanged { frame });
            }
            Some(_) => {}
        }
        Ok(())
    }
}

impl MapBuilder {
    /// Segments and describes one scan (`descriptors` is scratch, grown as needed) and
    /// adds it. Returns the scan's segment count.
    pub fn add_points(
        &mut self,
        segmenter: &mut crate::segment::Segmenter,
        describer: &mut dyn crate::describe::SegmentDescriber,
        descriptors: &mut Vec<f32>,
        frame: u32,
        t_world_lidar: &Isometry3<f64>,
        points: &[crate::cloud::Point],
    ) -> Result<usize, MapBuildError> {
        self.record_segmentation(segmenter, frame)?;
        let view = segmenter.segment(points, None)?;
        let n = view.len();
        let dim = describer.dim();
        descriptors.resize(n * dim, 0.0);
        describer.describe(&view, descriptors)?;
        let centroids: Vec<[f32; 3]> = view.iter().map(|s| s.info.centroid).collect();
        let extents: Vec<[f32; 3]> = view.iter().map(|s| s.info.extent_m()).collect();
        let counts: Vec<u32> = view.iter().map(|s| s.points.len() as u32).collect();
        self.add_scan(
            frame,
            t_world_lidar,
            &centroids,
            &extents,
            &counts,
            descriptors,
            points,
        );
        Ok(n)
    }
}

/// Buffers of [`MapBuilder::add_points_with_camera`], kept between scans.
#[derive(Debug, Default)]
pub struct CameraScratch {
    /// LiDAR descriptors.
    pub descriptors: Vec<f32>,
    /// Segments in view.
    pub in_view: Vec<u32>,
    /// Their patches.
    pub patches: Vec<u8>,
    /// Their fused descriptors.
    pub fused: Vec<f32>,
}

impl MapBuilder {
    /// As [`MapBuilder::add_points`], and with the camera image of the scan (`None`: no
    /// image for this scan): the segments in view are also described with `fused` (the
    /// builder must be [`MapBuilder::with_fused`] of that model). Returns the scan's
    /// segment count and how many of them were in view.
    #[allow(clippy::too_many_arguments)]
    pub fn add_points_with_camera(
        &mut self,
        segmenter: &mut crate::segment::Segmenter,
        describer: &mut dyn crate::describe::SegmentDescriber,
        fused: &mut crate::describe::fused::FusedDescriber,
        camera: Option<&crate::describe::fused::CameraFrame<'_>>,
        scratch: &mut CameraScratch,
        frame: u32,
        t_world_lidar: &Isometry3<f64>,
        points: &[crate::cloud::Point],
    ) -> Result<(usize, usize), MapBuildError> {
        let Some(meta) = self.fused.as_ref().map(|f| &f.meta) else {
            return Err(MapBuildError::FusedModel {
                model: fused.model_id().to_string(),
                dim: fused.dim(),
                why: "the builder was not made with_fused".into(),
            });
        };
        if meta.model_id != fused.model_id()
            || crate::describe::hex(&meta.model_sha256) != fused.model_sha256()
            || meta.dim != fused.dim()
        {
            return Err(MapBuildError::FusedModel {
                model: fused.model_id().to_string(),
                dim: fused.dim(),
                why: format!("the builder stores '{}' (dim {})", meta.model_id, meta.dim),
            });
        }
        self.record_segmentation(segmenter, frame)?;
        let view = segmenter.segment(points, None)?;
        let n = view.len();
        let dim = describer.dim();
        scratch.descriptors.resize(n * dim, 0.0);
        describer.describe(&view, &mut scratch.descriptors)?;
        scratch.in_view.clear();
        let fdim = fused.dim();
        if let Some(cam) = camera {
            let plen = 3 * fused.patch_size() * fused.patch_size();
            scratch.patches.resize(n * plen, 0);
            crate::describe::fused::patches_in_view(
                fused.patch_size(),
                cam,
                &view,
                &mut scratch.in_view,
                &mut scratch.patches,
            )?;
            let nv = scratch.in_view.len();
            scratch.fused.resize(nv * fdim, 0.0);
            fused.describe_view(
                &view,
                &scratch.in_view,
                &scratch.patches[..nv * plen],
                &mut scratch.fused,
            )?;
        }
        let centroids: Vec<[f32; 3]> = view.iter().map(|s| s.info.centroid).collect();
        let extents: Vec<[f32; 3]> = view.iter().map(|s| s.info.extent_m()).collect();
        let counts: Vec<u32> = view.iter().map(|s| s.points.len() as u32).collect();
        let nv = scratch.in_view.len();
        self.add_scan_fused(
            frame,
            t_world_lidar,
            &centroids,
            &extents,
            &counts,
            &scratch.descriptors,
            &scratch.in_view,
            &scratch.fused[..nv * fdim],
            points,
        );
        Ok((n, nv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builder_records_one_segmentation() {
        use crate::describe::SegmentDescriber;
        use crate::segment::{SegmentationConfig, Segmenter};
        let s = crate::sensor::SensorModel::by_name("vlp16").expect("vlp16");
        let (pts, _) = crate::segment::synth::street(&s);
        let mut d = crate::describe::EigenDescriber::new();
        let builder = |d: &crate::describe::EigenDescriber| {
            MapBuilder::new(
                d.model_id(),
                d.model_sha256(),
                d.dim(),
                "vlp16",
                MapBuildConfig::default(),
            )
        };
        let mut b = builder(&d);
        assert_eq!(b.meta.segmentation, None);
        let preset = SegmentationConfig::above_ground();
        let mut seg = Segmenter::new(&s, preset.clone()).expect("segmenter");
        let mut other = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
        let (mut scratch, pose) = (Vec::new(), Isometry3::identity());
        let n = b
            .add_points(&mut seg, &mut d, &mut scratch, 0, &pose, &pts)
            .expect("first scan");
        assert!(n > 0);
        assert_eq!(b.meta.segmentation.as_ref(), Some(&preset));
        let observed = b.segments.observations.iter().sum::<u32>();
        let e = b
            .add_points(&mut other, &mut d, &mut scratch, 1, &pose, &pts)
            .expect_err("another segmentation");
        assert!(
            matches!(e, MapBuildError::SegmentationChanged { frame: 1 }),
            "{e}"
        );
        // Nothing of the refused scan was added.
        assert_eq!(b.segments.observations.iter().sum::<u32>(), observed);
        b.add_points(&mut seg, &mut d, &mut scratch, 2, &pose, &pts)
            .expect("the map's segmentation again");
        let map = b.finish().expect("map");
        assert_eq!(map.meta.segmentation, Some(preset));
        // A configuration JSON cannot hold is refused, not recorded as something else.
        let mut b = builder(&d);
        let inf = SegmentationConfig {
            max_extent_m: f32::INFINITY,
            ..SegmentationConfig::default()
        };
        let mut seg = Segmenter::new(&s, inf).expect("segmenter");
        let e = b
            .add_points(&mut seg, &mut d, &mut scratch, 0, &pose, &pts)
            .expect_err("not recordable");
        assert!(
            matches!(e, MapBuildError::SegmentationNotRecordable { .. }),
            "{e}"
        );
        assert_eq!(b.meta.segmentation, None);
    }

    fn add(
        b: &mut MapBuilder,
        frame: u32,
        centroids: &[[f32; 3]],
        counts: &[u32],
        fused: &[u32],
        fused_desc: &[f32],
    ) {
        let n = centroids.len();
        b.add_scan_fused(
            frame,
            &Isometry3::identity(),
            centroids,
            &vec![[1.0; 3]; n],
            counts,
            &vec![0.5; n * 2],
            fused,
            fused_desc,
            &[],
        );
    }

    /// Two observations at one place whose descriptors agree on their first values (the
    /// shape) and differ after them (the scan context) are one segment when the merge
    /// looks at the first values only, two when it looks at all.
    #[test]
    fn merge_compares_the_leading_descriptor_values_only_when_told() {
        let a = [[0.0f32, 0.0, 0.0]];
        let scans: [[f32; 3]; 2] = [[0.2, 0.1, 0.0], [0.2, 0.1, 3.0]];
        for (dims, want) in [(0usize, vec![1, 1]), (2, vec![2]), (3, vec![1, 1])] {
            let cfg = MapBuildConfig {
                merge_descriptor_dims: dims,
                ..MapBuildConfig::default()
            };
            let mut b = MapBuilder::new("m", [0; 32], 3, "vlp16", cfg);
            for (frame, desc) in scans.iter().enumerate() {
                b.add_scan(
                    frame as u32,
                    &Isometry3::identity(),
                    &a,
                    &[[1.0; 3]],
                    &[10],
                    desc,
                    &[],
                );
            }
            assert_eq!(
                b.segments.observations, want,
                "merge_descriptor_dims {dims}"
            );
        }
    }

    /// A map segment keeps the fused descriptor of its in-view observation with the most
    /// points; segments never in view have none; a builder without `with_fused` stores none.
    #[test]
    fn fused_descriptor_of_the_largest_in_view_observation() {
        let (a, c) = ([0.0, 0.0, 0.0], [5.0, 0.0, 0.0]);
        let cfg = MapBuildConfig::default();
        let mut b = MapBuilder::new("m", [0; 32], 2, "vlp16", cfg).with_fused("f", [1; 32], 2);
        // Segment 0 in view (100 points), segment 1 not.
        add(&mut b, 0, &[a, c], &[100, 50], &[0], &[1.0, 1.0]);
        // Both in view; segment 0 with fewer points (kept), segment 1 for the first time.
        add(
            &mut b,
            1,
            &[a, c],
            &[80, 60],
            &[0, 1],
            &[2.0, 2.0, 3.0, 3.0],
        );
        // Segment 0 with more points: replaced; segment 1 out of view.
        add(&mut b, 2, &[a, c], &[120, 90], &[0], &[4.0, 4.0]);
        // A new segment out of view.
        add(&mut b, 3, &[[20.0, 0.0, 0.0]], &[30], &[], &[]);
        assert_eq!(b.fused_segments(), 2);
        let f = b.fused.clone().expect("fused");
        assert_eq!(f.segments, vec![0, 1]);
        assert_eq!(f.descriptors, vec![4.0, 4.0, 3.0, 3.0]);
        assert_eq!((f.meta.model_id.as_str(), f.meta.dim), ("f", 2));
        assert_eq!(b.segments.observations, vec![3, 3, 1]);
        // Without with_fused, fused descriptors given per scan are ignored.
        let mut plain = MapBuilder::new("m", [0; 32], 2, "vlp16", cfg);
        add(&mut plain, 0, &[a], &[100], &[0], &[1.0, 1.0]);
        assert_eq!(plain.fused_segments(), 0);
        assert!(plain.fused.is_none());
    }
}
