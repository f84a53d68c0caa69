//! Sensor beam tables: the vertical angles of every beam and the horizontal resolution.
//!
//! Convention used everywhere in oneshot: `ring` is the row of the range image and
//! ring 0 is the **highest** beam (top row); elevations are sorted in descending order.
//! Columns count azimuth steps clockwise seen from above, starting at azimuth +180°
//! (behind the sensor), so that the forward direction (azimuth 0, +x) is the middle column.

use serde::{Deserialize, Serialize};

/// Errors from sensor tables.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// The name is not one of the built-in tables.
    #[error("unknown sensor '{name}' (known: {known})")]
    Unknown {
        /// The name that was asked for.
        name: String,
        /// Comma-separated list of built-in names.
        known: String,
    },
    /// A custom table is malformed.
    #[error("invalid sensor table '{name}': {why}")]
    Invalid {
        /// Table name.
        name: String,
        /// What is wrong with it.
        why: String,
    },
}

/// A spinning LiDAR's beam table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorModel {
    /// Table name (`vlp16`, `hdl64`, ...).
    pub name: String,
    /// Elevation of each beam in degrees, sorted descending (ring 0 = highest).
    pub elevations_deg: Vec<f32>,
    /// Number of azimuth columns in one rotation.
    pub columns: usize,
    /// Rotation rate.
    pub rate_hz: f32,
    /// Returns beyond this range are not reported.
    pub max_range_m: f32,
    /// Returns closer than this are not reported.
    pub min_range_m: f32,
    /// Range noise standard deviation.
    pub range_noise_m: f32,
}

/// KITTI HDL-64E elevations, measured on the real scans in `../shared/data/kitti`
/// (median elevation of each ring's returns beyond 8 m over 12 scans whose rings
/// could be separated by their storage order); degrees, top ring first.
pub const HDL64_KITTI_ELEVATIONS_DEG: [f32; 64] = [
    2.405, 2.158, 1.871, 1.468, 1.154, 0.776, 0.474, 0.138, -0.225, -0.616, -0.930, -1.256, -1.616,
    -1.948, -2.267, -2.591, -2.884, -3.274, -3.560, -3.911, -4.248, -4.560, -4.929, -5.266, -5.620,
    -5.939, -6.240, -6.507, -6.867, -7.207, -7.449, -7.796, -8.349, -8.851, -9.291, -9.674,
    -10.112, -10.686, -11.188, -11.644, -12.094, -12.609, -13.097, -13.425, -13.991, -14.452,
    -14.926, -15.322, -15.887, -16.465, -17.015, -17.519, -18.053, -18.479, -18.898, -19.424,
    -19.948, -20.501, -21.017, -21.464, -21.879, -22.458, -22.994, -23.504,
];

/// Names of the built-in tables.
pub const BUILTIN: [&str; 7] = [
    "vlp16", "hdl32", "hdl64", "hdl64-16", "os0-32", "os1-64", "os1-128",
];

fn linspace_desc(top_deg: f32, bottom_deg: f32, n: usize) -> Vec<f32> {
    let step = (top_deg - bottom_deg) / (n as f32 - 1.0);
    (0..n).map(|i| top_deg - step * i as f32).collect()
}

impl SensorModel {
    /// A built-in table by name.
    pub fn by_name(name: &str) -> Result<Self, SensorError> {
        let m = |elev: Vec<f32>, columns: usize, max_range_m: f32, min_range_m: f32, noise: f32| {
            SensorModel {
                name: name.to_string(),
                elevations_deg: elev,
                columns,
                rate_hz: 10.0,
                max_range_m,
                min_range_m,
                range_noise_m: noise,
            }
        };
        Ok(match name {
            // Velodyne VLP-16: -15..+15 deg in 2 deg steps, 0.2 deg azimuth at 10 Hz.
            "vlp16" => m(linspace_desc(15.0, -15.0, 16), 1800, 100.0, 0.5, 0.025),
            // Velodyne HDL-32E: +10.67..-30.67 deg, 1.33 deg steps.
            "hdl32" => m(linspace_desc(10.67, -30.67, 32), 2170, 100.0, 0.5, 0.02),
            // KITTI's HDL-64E; about 0.17 deg azimuth (2083 columns at 10 Hz).
            "hdl64" => m(HDL64_KITTI_ELEVATIONS_DEG.to_vec(), 2083, 120.0, 0.9, 0.02),
            // Every 4th ring of the HDL-64E: 16 beams over +2.4..-22.5 deg, spacing
            // 1.3-2 deg, approximating a VLP-16's vertical resolution (the paper's setup).
            "hdl64-16" => m(
                HDL64_KITTI_ELEVATIONS_DEG
                    .iter()
                    .step_by(4)
                    .copied()
                    .collect(),
                2083,
                120.0,
                0.9,
                0.02,
            ),
            // Ouster OS0-32: 90 deg vertical field of view, 1024 columns.
            "os0-32" => m(linspace_desc(45.0, -45.0, 32), 1024, 50.0, 0.3, 0.03),
            // Ouster OS1-64: 45 deg vertical field of view (uniform), 1024 columns.
            "os1-64" => m(linspace_desc(22.5, -22.5, 64), 1024, 120.0, 0.3, 0.03),
            "os1-128" => m(linspace_desc(22.5, -22.5, 128), 1024, 120.0, 0.3, 0.03),
            _ => {
                return Err(SensorError::Unknown {
                    name: name.to_string(),
                    known: BUILTIN.join(", "),
                });
            }
        })
    }

    /// A custom table; elevations are sorted descending.
    pub fn custom(
        name: &str,
        mut elevations_deg: Vec<f32>,
        columns: usize,
        max_range_m: f32,
    ) -> Result<Self, SensorError> {
        let invalid = |why: &str| SensorError::Invalid {
            name: name.to_string(),
            why: why.to_string(),
        };
        if elevations_deg.is_empty() {
            return Err(invalid("no beams"));
        }
        if elevations_deg
            .iter()
            .any(|e| !e.is_finite() || e.abs() > 90.0)
        {
            return Err(invalid("elevations must be finite and within +-90 degrees"));
        }
        if columns == 0 {
            return Err(invalid("columns must be > 0"));
        }
        if !(max_range_m.is_finite() && max_range_m > 0.0) {
            return Err(invalid("max_range_m must be > 0"));
        }
        elevations_deg.sort_by(|a, b| b.total_cmp(a));
        if elevations_deg.windows(2).any(|w| w[0] == w[1]) {
            return Err(invalid("two beams share one elevation"));
        }
        Ok(SensorModel {
            name: name.to_string(),
            elevations_deg,
            columns,
            rate_hz: 10.0,
            max_range_m,
            min_range_m: 0.3,
            range_noise_m: 0.02,
        })
    }

    /// Number of beams (rows of the range image).
    pub fn rings(&self) -> usize {
        self.elevations_deg.len()
    }

    /// The ring whose elevation is nearest to `elevation_deg`, or `None` when the angle
    /// lies outside the table by more than half the outermost beam spacing plus
    /// `tolerance_deg` (a cloud that does not fit the table).
    pub fn nearest_ring(&self, elevation_deg: f32, tolerance_deg: f32) -> Option<usize> {
        let e = &self.elevations_deg;
        let n = e.len();
        if n == 0 || !elevation_deg.is_finite() {
            return None;
        }
        let top_gap = if n > 1 { (e[0] - e[1]) * 0.5 } else { 1.0 };
        let bottom_gap = if n > 1 {
            (e[n - 2] - e[n - 1]) * 0.5
        } else {
            1.0
        };
        if elevation_deg > e[0] + top_gap + tolerance_deg
            || elevation_deg < e[n - 1] - bottom_gap - tolerance_deg
        {
            return None;
        }
        // Descending table: the first index whose elevation is <= the angle.
        let i = e.partition_point(|&x| x > elevation_deg);
        if i == 0 {
            return Some(0);
        }
        if i == n {
            return Some(n - 1);
        }
        if e[i - 1] - elevation_deg <= elevation_deg - e[i] {
            Some(i - 1)
        } else {
            Some(i)
        }
    }

    /// For each ring of `self`, the ring of `subset` with the same elevation (within
    /// 0.01 degrees), or `None`: used to keep, say, the 16 `hdl64-16` beams of an `hdl64`
    /// cloud.
    pub fn ring_map_to(&self, subset: &SensorModel) -> Vec<Option<usize>> {
        self.elevations_deg
            .iter()
            .map(|&e| {
                subset
                    .elevations_deg
                    .iter()
                    .position(|&s| (s - e).abs() < 0.01)
            })
            .collect()
    }

    /// Azimuth step in radians.
    pub fn azimuth_step_rad(&self) -> f32 {
        std::f32::consts::TAU / self.columns as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_tables_are_sorted_and_sized() {
        for name in BUILTIN {
            let s = SensorModel::by_name(name).expect("built-in");
            assert!(
                s.elevations_deg.windows(2).all(|w| w[0] > w[1]),
                "{name} sorted"
            );
            assert_eq!(s.name, name);
        }
        assert_eq!(
            SensorModel::by_name("vlp16").map(|s| s.rings()).ok(),
            Some(16)
        );
        assert_eq!(
            SensorModel::by_name("hdl64-16").map(|s| s.rings()).ok(),
            Some(16)
        );
        assert_eq!(
            SensorModel::by_name("os1-128").map(|s| s.rings()).ok(),
            Some(128)
        );
        let v = SensorModel::by_name("vlp16").expect("vlp16");
        assert!((v.elevations_deg[0] - 15.0).abs() < 1e-5);
        assert!((v.elevations_deg[15] + 15.0).abs() < 1e-5);
        assert!((v.elevations_deg[1] - 13.0).abs() < 1e-5);
    }

    #[test]
    fn nearest_ring_and_subsets() {
        let v = SensorModel::by_name("vlp16").expect("vlp16");
        assert_eq!(v.nearest_ring(15.0, 0.0), Some(0));
        assert_eq!(v.nearest_ring(15.9, 0.0), Some(0));
        assert_eq!(v.nearest_ring(16.1, 0.0), None);
        assert_eq!(v.nearest_ring(12.1, 0.0), Some(1));
        assert_eq!(v.nearest_ring(11.9, 0.0), Some(2));
        assert_eq!(v.nearest_ring(-15.5, 0.0), Some(15));
        assert_eq!(v.nearest_ring(-16.5, 0.0), None);
        assert_eq!(v.nearest_ring(f32::NAN, 0.0), None);
        let h = SensorModel::by_name("hdl64").expect("hdl64");
        let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
        let map = h.ring_map_to(&h16);
        assert_eq!(map.iter().flatten().count(), 16);
        assert_eq!(map[0], Some(0));
        assert_eq!(map[4], Some(1));
        assert_eq!(map[1], None);
        assert_eq!(map[60], Some(15));
    }

    #[test]
    fn unknown_and_invalid_tables_are_errors() {
        assert!(matches!(
            SensorModel::by_name("hdl128"),
            Err(SensorError::Unknown { .. })
        ));
        assert!(SensorModel::custom("x", vec![], 100, 10.0).is_err());
        assert!(SensorModel::custom("x", vec![1.0, f32::NAN], 100, 10.0).is_err());
        assert!(SensorModel::custom("x", vec![1.0, 1.0], 100, 10.0).is_err());
        let c = SensorModel::custom("x", vec![-1.0, 3.0, 1.0], 360, 50.0).expect("valid");
        assert_eq!(c.elevations_deg, vec![3.0, 1.0, -1.0]);
    }
}
