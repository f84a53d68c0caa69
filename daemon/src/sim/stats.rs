//! Per-scan statistics of KITTI-layout sequences (synthetic or real): points, ground
//! fraction, objects with at least 50 points; optionally only the rings of a sub-table
//! (`hdl64-16` of a 64-beam cloud).

use super::SimError;
use super::world::GROUND_CLASSES;
use crate::cloud::Point;
use crate::dataset::kitti::Sequence;
use crate::sensor::SensorModel;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Points an object needs to be counted.
pub const MIN_OBJECT_POINTS: usize = 50;

/// Statistics of one scan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanStats {
    /// Frame number.
    pub frame: usize,
    /// Points kept.
    pub points: usize,
    /// Fraction of points with a ground class (None without labels).
    pub ground_fraction: Option<f64>,
    /// Distinct nonzero instance ids with at least 50 points.
    pub objects: Option<usize>,
    /// Of those, vehicles and persons (classes 10–32 and 252–259).
    pub vehicles_persons: Option<usize>,
}

/// Mean, min, max of one column.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Mean.
    pub mean: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

/// Statistics of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceStats {
    /// The sequence folder.
    pub path: PathBuf,
    /// Scans without a label file (their ground fraction and objects are not counted).
    pub unlabelled_scans: usize,
    /// Per scan.
    pub scans: Vec<ScanStats>,
    /// Summaries by column name.
    pub summary: BTreeMap<String, Summary>,
}

/// Sequence folders under `dir`: `dir` itself when it has `velodyne/`, else
/// `dir/sequences/*` (or `dir/*`) that have one, sorted by name.
pub fn sequence_dirs(dir: &Path) -> Result<Vec<PathBuf>, SimError> {
    if dir.join("velodyne").is_dir() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let base = if dir.join("sequences").is_dir() {
        dir.join("sequences")
    } else {
        dir.to_path_buf()
    };
    let rd = std::fs::read_dir(&base).map_err(|source| SimError::Io {
        path: base.clone(),
        source,
    })?;
    let mut out: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("velodyne").is_dir())
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(SimError::Format {
            path: dir.to_path_buf(),
            what: "no sequence with a velodyne/ folder".into(),
        });
    }
    Ok(out)
}

/// Keeps the rings of `subset` of a cloud from the `parent` table, by elevation.
#[derive(Debug, Clone)]
pub struct RingFilter {
    parent: SensorModel,
    keep: Vec<bool>,
}

impl RingFilter {
    /// A filter for a sensor name: `hdl64-16` keeps its 16 rings of an `hdl64` cloud.
    /// Other names keep the points whose elevation fits that table.
    pub fn for_sensor(name: &str) -> Result<RingFilter, SimError> {
        let subset = SensorModel::by_name(name)?;
        if name == "hdl64-16" {
            let parent = SensorModel::by_name("hdl64")?;
            let keep = parent
                .ring_map_to(&subset)
                .iter()
                .map(Option::is_some)
                .collect();
            return Ok(RingFilter { parent, keep });
        }
        let keep = vec![true; subset.rings()];
        Ok(RingFilter {
            parent: subset,
            keep,
        })
    }

    /// Whether a point is kept.
    pub fn keeps(&self, p: &Point) -> bool {
        let e = p.z.atan2(p.x.hypot(p.y)).to_degrees();
        self.parent
            .nearest_ring(e, 0.5)
            .is_some_and(|r| self.keep[r])
    }
}

fn is_vehicle_or_person(c: u32) -> bool {
    (10..=32).contains(&c) || (252..=259).contains(&c)
}

/// Statistics of one scan's points and labels.
pub fn scan_stats(
    frame: usize,
    points: &[Point],
    labels: Option<&[u32]>,
    filter: Option<&RingFilter>,
) -> ScanStats {
    let keep: Vec<bool> = points
        .iter()
        .map(|p| filter.is_none_or(|f| f.keeps(p)))
        .collect();
    let n = keep.iter().filter(|k| **k).count();
    let (ground_fraction, objects, vp) = match labels {
        Some(l) => {
            let mut ground = 0usize;
            let mut counts: BTreeMap<u32, (usize, u32)> = BTreeMap::new();
            for (lab, _) in l.iter().zip(&keep).filter(|(_, k)| **k) {
                let cls = lab & 0xFFFF;
                if GROUND_CLASSES.contains(&(cls as u16)) {
                    ground += 1;
                }
                let inst = lab >> 16;
                if inst != 0 {
                    // Instance ids are unique per class in SemanticKITTI: key on both.
                    let e = counts.entry(*lab).or_insert((0, cls));
                    e.0 += 1;
                }
            }
            let big: Vec<u32> = counts
                .values()
                .filter(|(c, _)| *c >= MIN_OBJECT_POINTS)
                .map(|(_, cls)| *cls)
                .collect();
            (
                Some(if n > 0 { ground as f64 / n as f64 } else { 0.0 }),
                Some(big.len()),
                Some(big.iter().filter(|c| is_vehicle_or_person(**c)).count()),
            )
        }
        None => (None, None, None),
    };
    ScanStats {
        frame,
        points: n,
        ground_fraction,
        objects,
        vehicles_persons: vp,
    }
}

fn summarise(v: &[f64]) -> Option<Summary> {
    if v.is_empty() {
        return None;
    }
    Some(Summary {
        mean: v.iter().sum::<f64>() / v.len() as f64,
        min: v.iter().cloned().fold(f64::INFINITY, f64::min),
        max: v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Statistics of every scan of a sequence folder (read with
/// [`crate::dataset::kitti::Sequence`]).
pub fn sequence_stats(seq: &Path, filter: Option<&RingFilter>) -> Result<SequenceStats, SimError> {
    let rd = Sequence::open(seq)?;
    let mut scans = Vec::with_capacity(rd.frames().len());
    let mut unlabelled_scans = 0;
    for &n in rd.frames() {
        let pts = rd.read_scan(n)?;
        let labels = rd.read_labels(n)?;
        if let Some(l) = &labels
            && l.len() != pts.len()
        {
            return Err(SimError::Format {
                path: rd.labels_path(n),
                what: format!("{} labels for {} points", l.len(), pts.len()),
            });
        }
        unlabelled_scans += usize::from(labels.is_none());
        scans.push(scan_stats(n, &pts, labels.as_deref(), filter));
    }
    let mut summary = BTreeMap::new();
    let col = |f: &dyn Fn(&ScanStats) -> Option<f64>| -> Vec<f64> {
        scans.iter().filter_map(f).collect()
    };
    for (name, v) in [
        ("points", col(&|s| Some(s.points as f64))),
        ("ground_fraction", col(&|s| s.ground_fraction)),
        ("objects_50", col(&|s| s.objects.map(|x| x as f64))),
        (
            "vehicles_persons_50",
            col(&|s| s.vehicles_persons.map(|x| x as f64)),
        ),
    ] {
        if let Some(s) = summarise(&v) {
            summary.insert(name.to_string(), s);
        }
    }
    Ok(SequenceStats {
        path: seq.to_path_buf(),
        unlabelled_scans,
        scans,
        summary,
    })
}

/// A text table of the summaries.
pub fn table(stats: &[SequenceStats]) -> String {
    let mut s = format!(
        "{:<40} {:>6} {:<20} {:>10} {:>10} {:>10}\n",
        "sequence", "scans", "statistic", "mean", "min", "max"
    );
    for st in stats {
        let name = st.path.display().to_string();
        if st.unlabelled_scans > 0 {
            s.push_str(&format!(
                "{name:<40} ({} of {} scans have no labels: ground fraction and objects are over the labelled ones)\n",
                st.unlabelled_scans,
                st.scans.len()
            ));
        }
        for (k, v) in &st.summary {
            s.push_str(&format!(
                "{:<40} {:>6} {:<20} {:>10.3} {:>10.3} {:>10.3}\n",
                name,
                st.scans.len(),
                k,
                v.mean,
                v.min,
                v.max
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_ground_and_objects() {
        let pts: Vec<Point> = (0..200)
            .map(|i| Point {
                x: 10.0,
                y: i as f32 * 0.01,
                z: -1.0,
                intensity: 0.0,
            })
            .collect();
        // 100 road, 60 of car instance 5, 40 of pole instance 6.
        let mut labels = vec![40u32; 100];
        labels.extend(std::iter::repeat_n((5 << 16) | 10, 60));
        labels.extend(std::iter::repeat_n((6 << 16) | 80, 40));
        let s = scan_stats(3, &pts, Some(&labels), None);
        assert_eq!(s.points, 200);
        assert_eq!(s.ground_fraction, Some(0.5));
        assert_eq!(s.objects, Some(1));
        assert_eq!(s.vehicles_persons, Some(1));
        let s = scan_stats(3, &pts, None, None);
        assert_eq!(s.ground_fraction, None);
    }

    #[test]
    fn hdl64_16_filter_keeps_every_fourth_ring() {
        let f = RingFilter::for_sensor("hdl64-16").expect("filter");
        let h = SensorModel::by_name("hdl64").expect("hdl64");
        let kept: Vec<bool> = h
            .elevations_deg
            .iter()
            .map(|e| {
                let r = e.to_radians();
                f.keeps(&Point {
                    x: 20.0 * r.cos(),
                    y: 0.0,
                    z: 20.0 * r.sin(),
                    intensity: 0.0,
                })
            })
            .collect();
        assert_eq!(kept.iter().filter(|k| **k).count(), 16);
        assert!(kept[0] && !kept[1] && kept[4]);
    }
}
