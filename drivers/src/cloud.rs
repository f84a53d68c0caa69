//! Unordered clouds (KITTI `.bin`, the simulator) to frames: rings from elevations,
//! columns from azimuths, optional ring subsets (`hdl64-16`).

use oneshot::cloud::Point;
use oneshot::segment::{KITTI_HDL64_RECOVERY_ELEVATIONS_DEG, KITTI_HDL64_RING_ORIGIN_Z_M};
use oneshot::sensor::{SensorError, SensorModel};
use oneshot_frames::{LidarPointV1, SensorModelCode};

use crate::frame::{ScanFrame, column_of};

/// How the rings of a cloud are found.
#[derive(Debug, Clone)]
pub struct RingAssigner {
    /// Table whose rings are recovered (elevations as seen from `origin_z_m`).
    recovery: SensorModel,
    /// Height of the virtual origin of the elevations.
    origin_z_m: f32,
    /// Ring of the output for each recovered ring (`None`: not kept).
    keep: Vec<Option<u16>>,
    rings: u16,
    columns: u16,
    model: SensorModelCode,
    tolerance_deg: f32,
}

impl RingAssigner {
    /// KITTI's HDL-64E (`hdl64`, all 64 rings, or `hdl64-16`, every 4th ring: the
    /// paper's 16-beam setup), rings recovered with the library's KITTI model.
    pub fn kitti(sensor: &str) -> Result<RingAssigner, SensorError> {
        let hdl64 = SensorModel::by_name("hdl64")?;
        let recovery = SensorModel::custom(
            "hdl64-kitti-recovery",
            KITTI_HDL64_RECOVERY_ELEVATIONS_DEG.to_vec(),
            hdl64.columns,
            hdl64.max_range_m,
        )?;
        let out = SensorModel::by_name(sensor)?;
        let keep: Vec<Option<u16>> = hdl64
            .ring_map_to(&out)
            .into_iter()
            .map(|r| r.and_then(|r| u16::try_from(r).ok()))
            .collect();
        if keep.iter().all(Option::is_none) {
            return Err(SensorError::Invalid {
                name: sensor.to_string(),
                why: "no ring of hdl64 is in this table (use hdl64 or hdl64-16)".to_string(),
            });
        }
        let model = if sensor == "hdl64" {
            SensorModelCode::Hdl64
        } else {
            SensorModelCode::Custom
        };
        Ok(RingAssigner {
            recovery,
            origin_z_m: KITTI_HDL64_RING_ORIGIN_Z_M,
            keep,
            rings: out.rings() as u16,
            columns: out.columns.min(usize::from(u16::MAX)) as u16,
            model,
            tolerance_deg: 0.5,
        })
    }

    /// An ideal sensor of table `sensor` (the simulator): rings are given or recovered
    /// from the origin.
    pub fn ideal(sensor: &SensorModel, model: SensorModelCode) -> RingAssigner {
        RingAssigner {
            recovery: sensor.clone(),
            origin_z_m: 0.0,
            keep: (0..sensor.rings()).map(|r| Some(r as u16)).collect(),
            rings: sensor.rings() as u16,
            columns: sensor.columns.min(usize::from(u16::MAX)) as u16,
            model,
            tolerance_deg: 0.5,
        }
    }

    /// Rings of the output.
    pub fn rings(&self) -> u16 {
        self.rings
    }

    /// Fills `frame` with the points of `cloud` that land on a kept ring (`rings`, when
    /// given, are the source rings of each point). Returns the points left out.
    pub fn fill(&self, cloud: &[Point], rings: Option<&[u16]>, frame: &mut ScanFrame) -> usize {
        frame.points.clear();
        frame.sensor_model = self.model;
        frame.rings = self.rings;
        frame.columns = self.columns;
        frame.layout = oneshot_frames::layout::RING_COLUMN;
        let mut left_out = 0;
        for (i, p) in cloud.iter().enumerate() {
            if !p.is_finite() {
                left_out += 1;
                continue;
            }
            let src_ring = match rings.and_then(|r| r.get(i)) {
                Some(&r) => Some(usize::from(r)),
                None => {
                    let z = p.z - self.origin_z_m;
                    let d = (p.x * p.x + p.y * p.y + z * z).sqrt();
                    if d <= 1e-3 {
                        None
                    } else {
                        self.recovery
                            .nearest_ring((z / d).asin().to_degrees(), self.tolerance_deg)
                    }
                }
            };
            match src_ring.and_then(|r| self.keep.get(r).copied().flatten()) {
                Some(ring) => frame.push(LidarPointV1 {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    intensity: p.intensity,
                    ring,
                    column: column_of(p.y.atan2(p.x), self.columns),
                    time_offset_ns: 0,
                }),
                None => left_out += 1,
            }
        }
        left_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hdl64_16_keeps_every_fourth_recovered_ring() {
        let a = RingAssigner::kitti("hdl64-16").expect("table");
        assert_eq!(a.rings(), 16);
        // Points 20 m out on recovered rings 0, 1, 4 and 63 (elevations seen from 0.2 m).
        let at = |ring: usize| {
            let e = KITTI_HDL64_RECOVERY_ELEVATIONS_DEG[ring].to_radians();
            Point {
                x: 20.0 * e.cos(),
                y: 0.0,
                z: 20.0 * e.sin() + KITTI_HDL64_RING_ORIGIN_Z_M,
                intensity: 0.5,
            }
        };
        let cloud = [at(0), at(1), at(4), at(60), at(63)];
        let mut f = ScanFrame::new(SensorModelCode::Unknown, 0, 0);
        assert_eq!(a.fill(&cloud, None, &mut f), 2);
        let rings: Vec<u16> = f.points.iter().map(|p| p.ring).collect();
        assert_eq!(rings, vec![0, 1, 15]);
        assert_eq!(f.points[0].column, 2083 / 2);
        assert_eq!(f.sensor_model, SensorModelCode::Custom);
        let all = RingAssigner::kitti("hdl64").expect("table");
        assert_eq!(all.fill(&cloud, None, &mut f), 0);
        assert_eq!(f.sensor_model, SensorModelCode::Hdl64);
        assert!(RingAssigner::kitti("vlp16").is_err());
    }
}
