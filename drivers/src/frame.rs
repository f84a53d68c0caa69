//! An assembled LiDAR frame (one rotation) before it is written into a
//! [`LidarScanV1`], and its `--dump` line.

use oneshot_frames::{LIDAR_MAX_POINTS, LidarPointV1, LidarScanV1, SensorModelCode, layout};

/// One assembled rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanFrame {
    /// Time of the first return, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Sensor model code.
    pub sensor_model: SensorModelCode,
    /// Rings (rows) of the sensor.
    pub rings: u16,
    /// Columns of one rotation.
    pub columns: u16,
    /// [`layout`] bits that hold for every point.
    pub layout: u32,
    /// The returns, at most [`LIDAR_MAX_POINTS`].
    pub points: Vec<LidarPointV1>,
    /// Returns that did not fit [`LIDAR_MAX_POINTS`].
    pub overflow_points: u64,
    /// True when the frame covers a whole rotation (it started and ended at the cut and
    /// had no gap); partial frames are not published unless asked for.
    pub complete: bool,
}

impl ScanFrame {
    /// An empty frame.
    pub fn new(sensor_model: SensorModelCode, rings: u16, columns: u16) -> ScanFrame {
        ScanFrame {
            stamp_ns: 0,
            sensor_model,
            rings,
            columns,
            layout: layout::RING_COLUMN | layout::TIME_OFFSET,
            points: Vec::with_capacity(LIDAR_MAX_POINTS.min(1 << 16)),
            overflow_points: 0,
            complete: false,
        }
    }

    /// Appends a point, or counts it in `overflow_points` when the frame is full.
    #[inline]
    pub fn push(&mut self, p: LidarPointV1) {
        if self.points.len() < LIDAR_MAX_POINTS {
            self.points.push(p);
        } else {
            self.overflow_points += 1;
        }
    }

    /// Number of distinct rings that hold at least one point.
    pub fn rings_seen(&self) -> usize {
        let mut seen = vec![false; usize::from(self.rings).max(1)];
        for p in &self.points {
            if let Some(s) = seen.get_mut(usize::from(p.ring)) {
                *s = true;
            }
        }
        seen.iter().filter(|&&s| s).count()
    }

    /// Writes the header and points into a (loaned, shared-memory) scan.
    pub fn write_into(&self, sequence: u64, sensor_id: u32, scan: &mut LidarScanV1) {
        let n = self.points.len().min(LIDAR_MAX_POINTS);
        scan.sequence = sequence;
        scan.stamp_ns = self.stamp_ns;
        scan.sensor_id = sensor_id;
        scan.sensor_model = self.sensor_model as u32;
        scan.point_count = n as u32;
        scan.rings = self.rings;
        scan.columns = self.columns;
        scan.layout = self.layout;
        scan.reserved = 0;
        scan.points[..n].copy_from_slice(&self.points[..n]);
    }

    /// The `--dump` JSON line: `frame`, `stamp_s`, `points`, `rings`, `columns` (plus
    /// `rings_seen` and `complete`).
    pub fn dump_line(&self, frame: u64) -> String {
        serde_json::json!({
            "frame": frame,
            "stamp_s": self.stamp_ns as f64 * 1e-9,
            "points": self.points.len(),
            "rings": self.rings,
            "columns": self.columns,
            "rings_seen": self.rings_seen(),
            "complete": self.complete,
        })
        .to_string()
    }
}

/// Column of a direction in the oneshot convention (`sensor.rs`): columns count azimuth
/// steps clockwise seen from above, starting behind the sensor (azimuth +180°), so that
/// forward is the middle column. `azimuth_ccw_rad` is `atan2(y, x)`.
#[inline]
pub fn column_of(azimuth_ccw_rad: f32, columns: u16) -> u16 {
    let n = i64::from(columns.max(1));
    let c = ((std::f32::consts::PI - azimuth_ccw_rad) / std::f32::consts::TAU * n as f32).floor();
    if !c.is_finite() {
        return 0;
    }
    (c as i64).rem_euclid(n) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_follow_the_sensor_convention() {
        // Forward (+x) is the middle column, behind is column 0, left (+y, 90° ccw) is
        // a quarter turn before the middle (clockwise counting).
        assert_eq!(column_of(0.0, 1800), 900);
        assert_eq!(column_of(std::f32::consts::PI - 1e-6, 1800), 0);
        assert_eq!(column_of(std::f32::consts::FRAC_PI_2, 1800), 450);
        assert_eq!(column_of(-std::f32::consts::FRAC_PI_2, 1800), 1350);
        assert_eq!(column_of(f32::NAN, 1800), 0);
    }

    #[test]
    fn push_stops_at_capacity_and_dump_has_the_keys() {
        let mut f = ScanFrame::new(SensorModelCode::Vlp16, 16, 1800);
        for i in 0..(LIDAR_MAX_POINTS + 5) {
            f.push(LidarPointV1 {
                ring: (i % 3) as u16,
                ..Default::default()
            });
        }
        assert_eq!(f.points.len(), LIDAR_MAX_POINTS);
        assert_eq!(f.overflow_points, 5);
        assert_eq!(f.rings_seen(), 3);
        f.stamp_ns = 1_500_000_000;
        let v: serde_json::Value = serde_json::from_str(&f.dump_line(7)).expect("json");
        assert_eq!(v["frame"], 7);
        assert_eq!(v["points"], LIDAR_MAX_POINTS);
        assert_eq!(v["rings"], 16);
        assert_eq!(v["columns"], 1800);
        assert!((v["stamp_s"].as_f64().expect("f64") - 1.5).abs() < 1e-9);
    }
}
