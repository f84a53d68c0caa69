//! The simulator: generated worlds (streets, buildings, vegetation, cars), spinning
//! LiDARs, a camera and drives with revisits, written as KITTI odometry datasets.
//!
//! ```text
//! presets  -> layout (roads, drive pieces) -> drive paths and poses
//! objects  -> world (primitives over a 2-D grid, ground height field)
//! lidar / camera -> scans, labels, images -> output (KITTI layout) ; stats reads them
//! ```
//!
//! Everything is deterministic in the seed: random numbers come from `ChaCha8Rng`
//! streams, one per purpose, and porous volumes are decided by a hash of the ray.

pub mod camera;
pub mod drive;
pub mod geometry;
pub mod lidar;
pub mod objects;
pub mod output;
pub mod presets;
pub mod stats;
pub mod world;

use crate::io::AtomicDir;
use crate::sensor::SensorModel;
use nalgebra::Matrix4;
use std::path::{Path, PathBuf};

/// Version written to `sim.json` (2: foliage as leaf clumps by default).
pub const SIM_VERSION: &str = "2";

/// How foliage (crowns, bushes, hedges) returns rays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Foliage {
    /// Leaf clumps on a fixed lattice (see [`world::Prim::foliage`]): the default,
    /// set beside real KITTI vegetation in the README.
    #[default]
    Clumps,
    /// The model before version 2: each ray returns with the volume's probability from a
    /// depth spread uniformly over its front half, independently per ray. It shatters
    /// crowns far more than real scans do; kept to reproduce data made with it (the
    /// shipped descriptor models' training worlds).
    PerRay,
}

impl Foliage {
    /// The model by its name (`clumps`, `per-ray`).
    pub fn by_name(name: &str) -> Result<Foliage, SimError> {
        match name {
            "clumps" => Ok(Foliage::Clumps),
            "per-ray" => Ok(Foliage::PerRay),
            _ => Err(SimError::Param(format!(
                "unknown foliage model {name:?} (clumps, per-ray)"
            ))),
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Foliage::Clumps => "clumps",
            Foliage::PerRay => "per-ray",
        }
    }
}

/// Errors of the simulator and of its statistics.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The preset name is unknown.
    #[error("unknown preset '{0}' (known: urban-loop, suburb, campus-season)")]
    UnknownPreset(String),
    /// Bad sensor.
    #[error(transparent)]
    Sensor(#[from] crate::sensor::SensorError),
    /// A bad parameter.
    #[error("invalid parameter: {0}")]
    Param(String),
    /// The layout cannot be built.
    #[error("cannot build the world: {0}")]
    Layout(String),
    /// I/O on a path failed (the cause is the error's source).
    #[error("cannot read or write '{path}'")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// Atomic output failed.
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
    /// A malformed input file.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and where (line, byte offset).
        what: String,
    },
    /// Reading a dataset failed.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::kitti::DatasetError),
    /// PNG encoding failed.
    #[error("cannot write image '{path}': {why}")]
    Image {
        /// The file.
        path: PathBuf,
        /// Why.
        why: String,
    },
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Preset name.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// Sensor name.
    pub sensor: String,
    /// Size of the drives relative to the preset.
    pub scale: f32,
    /// Render camera images.
    pub camera: bool,
    /// Drive along this xy trajectory instead of the preset's loop.
    pub trajectory: Option<Vec<[f32; 2]>>,
    /// How foliage returns rays.
    pub foliage: Foliage,
}

impl SimConfig {
    /// A configuration with the default sensor and no camera.
    pub fn new(preset: &str, seed: u64, scale: f32) -> SimConfig {
        SimConfig {
            preset: preset.to_string(),
            seed,
            sensor: "vlp16".to_string(),
            scale,
            camera: false,
            trajectory: None,
            foliage: Foliage::default(),
        }
    }
}

/// One drive: LiDAR poses in the simulation frame, times, and moving actors.
#[derive(Debug, Clone)]
pub struct Drive {
    /// `T_sim_lidar` per frame.
    pub poses_sim: Vec<Matrix4<f64>>,
    /// Seconds since the start of the drive.
    pub times_s: Vec<f64>,
    /// Start of the drive on the common clock.
    pub start_s: f64,
    /// Moving cars and pedestrians.
    pub actors: Vec<objects::Actor>,
}

/// A prepared simulation: world, sensor and both drives.
#[derive(Debug, Clone)]
pub struct Sim {
    /// Configuration.
    pub config: SimConfig,
    /// Preset parameters.
    pub preset: presets::Preset,
    /// The static world.
    pub world: world::World,
    /// Number of static objects (instance ids 1..=n).
    pub static_objects: u32,
    /// The LiDAR.
    pub lidar: lidar::Lidar,
    /// Mapping (0) and query (1) drive.
    pub drives: [Drive; 2],
    /// `T_world_sim`: the world frame is the LiDAR at frame 0 of the mapping drive.
    pub t_world_sim: Matrix4<f64>,
}

/// Counts of a written dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scans per sequence.
    pub scans: [usize; 2],
    /// Points per sequence.
    pub points: [u64; 2],
    /// Static objects.
    pub static_objects: u32,
    /// Static primitives.
    pub primitives: usize,
}

fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Sim {
    /// Builds the world and the drives.
    pub fn new(config: SimConfig) -> Result<Sim, SimError> {
        let preset = presets::Preset::by_name(&config.preset)
            .ok_or_else(|| SimError::UnknownPreset(config.preset.clone()))?;
        let sensor = SensorModel::by_name(&config.sensor)?;
        if !(config.scale.is_finite() && config.scale > 0.0 && config.scale <= 20.0) {
            return Err(SimError::Param(format!(
                "--scale must be in (0, 20], got {}",
                config.scale
            )));
        }
        let layout = match &config.trajectory {
            Some(xy) => {
                if xy.len() < 2 {
                    return Err(SimError::Param(
                        "the trajectory has fewer than 2 poses".into(),
                    ));
                }
                presets::trajectory_layout(&preset, xy, config.scale)
            }
            None => presets::grid_layout(&preset, config.scale),
        };
        let centre = drive::sampled_centreline(&layout.centreline, layout.closed);
        let paths = [
            drive::drive_path(&centre, layout.closed, &layout.map_pieces),
            drive::drive_path(&centre, layout.closed, &layout.query_pieces),
        ];
        // Keep the roads within reach of the sensor from either drive.
        let reach = sensor.max_range_m + 40.0;
        let samples: Vec<[f32; 2]> = paths
            .iter()
            .flat_map(|p| p.pts.iter().step_by(10).copied())
            .collect();
        let roads: Vec<world::Road> = layout
            .roads
            .into_iter()
            .filter(|r| samples.iter().any(|q| r.distance(q[0], q[1]).0 < reach))
            .collect();
        let corridors: Vec<&[[f32; 2]]> = paths.iter().map(|p| p.pts.as_slice()).collect();
        let (mut world, static_objects) =
            objects::generate(&preset, config.seed, roads, &corridors)?;
        if config.foliage == Foliage::PerRay {
            for p in &mut world.prims {
                p.foliage = false;
            }
        }
        let dt = 1.0 / sensor.rate_hz;
        let mut drives = Vec::with_capacity(2);
        let mut next_id = static_objects + 1;
        for (d, path) in paths.iter().enumerate() {
            let poses_sim = drive::drive_poses(&world.ground, path, preset.cruise_mps, dt, None);
            let times_s = (0..poses_sim.len()).map(|i| i as f64 * dt as f64).collect();
            let actors = objects::actors(&preset, config.seed, &world.roads, d, next_id);
            next_id += actors.len() as u32;
            drives.push(Drive {
                poses_sim,
                times_s,
                start_s: if d == 0 { 0.0 } else { preset.query_delay_s },
                actors,
            });
        }
        if next_id > objects::MAX_INSTANCE {
            return Err(SimError::Layout(format!(
                "{next_id} instances do not fit 16-bit instance ids (reduce --scale)"
            )));
        }
        let [d0, d1]: [Drive; 2] = drives
            .try_into()
            .map_err(|_| SimError::Layout("expected two drives".into()))?;
        let t_world_sim = d0
            .poses_sim
            .first()
            .map(output::rigid_inverse)
            .unwrap_or_else(Matrix4::identity);
        Ok(Sim {
            config,
            preset,
            world,
            static_objects,
            lidar: lidar::Lidar::new(sensor),
            drives: [d0, d1],
            t_world_sim,
        })
    }

    /// Number of frames of a drive.
    pub fn frames(&self, drive: usize) -> usize {
        self.drives[drive].poses_sim.len()
    }

    /// `T_world_lidar` of a frame (world = LiDAR at mapping frame 0).
    pub fn t_world_lidar(&self, drive: usize, frame: usize) -> Matrix4<f64> {
        if drive == 0 && frame == 0 {
            return Matrix4::identity();
        }
        self.t_world_sim * self.drives[drive].poses_sim[frame]
    }

    /// Dynamic objects near the sensor at a frame.
    pub fn dynamic_at(&self, drive: usize, frame: usize) -> Vec<world::DynObject> {
        let dr = &self.drives[drive];
        let t = dr.start_s + dr.times_s[frame];
        let p = &dr.poses_sim[frame];
        let (px, py) = (p[(0, 3)] as f32, p[(1, 3)] as f32);
        let reach = self.lidar.sensor.max_range_m + 5.0;
        dr.actors
            .iter()
            .map(|a| a.at(&self.world.ground, t))
            .filter(|o| {
                let d = (o.centre.x - px).hypot(o.centre.y - py);
                d < reach && d > o.radius + 1.5
            })
            .collect()
    }

    fn scan_key(&self, drive: usize, frame: usize) -> u64 {
        mix(
            mix(self.config.seed, 0x5CA7 + drive as u64),
            frame as u64 + 1,
        )
    }

    /// Simulates one scan of a drive.
    pub fn scan(&self, drive: usize, frame: usize, scratch: &mut world::Scratch) -> lidar::Scan {
        let dynamic = self.dynamic_at(drive, frame);
        let prims: Vec<&world::Prim> = dynamic.iter().flat_map(|o| o.prims.iter()).collect();
        self.lidar.scan(
            &self.world,
            drive,
            &self.drives[drive].poses_sim[frame],
            &prims,
            self.scan_key(drive, frame),
            scratch,
        )
    }

    /// Renders the camera-2 image of a frame.
    pub fn render(
        &self,
        drive: usize,
        frame: usize,
        cam: &camera::Camera,
        scratch: &mut world::Scratch,
    ) -> camera::Render {
        let dynamic = self.dynamic_at(drive, frame);
        let prims: Vec<&world::Prim> = dynamic.iter().flat_map(|o| o.prims.iter()).collect();
        cam.render(
            &self.world,
            drive,
            &self.drives[drive].poses_sim[frame],
            &prims,
            self.scan_key(drive, frame) ^ 0xCA3E_4A00,
            scratch,
        )
    }

    /// Writes the dataset to `out` atomically; `progress` shows a bar on stderr.
    pub fn write(&self, out: &Path, progress: bool) -> Result<Summary, SimError> {
        let dir = AtomicDir::new(out)?;
        let root = dir.path().to_path_buf();
        let total: usize = self.frames(0) + self.frames(1);
        let bar = if progress {
            indicatif::ProgressBar::new(total as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} scans ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_message("sim");
        let cam = camera::Camera::kitti_left_colour();
        let mut scratch = world::Scratch::default();
        let mut points = [0u64; 2];
        for (drive, n_points) in points.iter_mut().enumerate() {
            let seq = root.join("sequences").join(format!("{drive:02}"));
            output::mkdir(&seq.join("velodyne"))?;
            output::mkdir(&seq.join("labels"))?;
            if self.config.camera {
                output::mkdir(&seq.join("image_2"))?;
            }
            output::write_text(&seq.join("calib.txt"), &output::calib_text())?;
            let mut poses = String::new();
            let mut times = String::new();
            for frame in 0..self.frames(drive) {
                let scan = self.scan(drive, frame, &mut scratch);
                *n_points += scan.points.len() as u64;
                output::write_scan(&seq, frame, &scan)?;
                if self.config.camera {
                    let r = self.render(drive, frame, &cam, &mut scratch);
                    let path = seq.join("image_2").join(format!("{frame:06}.png"));
                    r.image.save(&path).map_err(|e| SimError::Image {
                        path: path.clone(),
                        why: e.to_string(),
                    })?;
                }
                let p = output::camera_pose(&self.t_world_lidar(drive, frame));
                poses.push_str(&output::pose_line(&p));
                poses.push('\n');
                times.push_str(&output::fmt_e(self.drives[drive].times_s[frame], 6));
                times.push('\n');
                bar.inc(1);
            }
            output::write_text(&seq.join("poses.txt"), &poses)?;
            output::write_text(&seq.join("times.txt"), &times)?;
        }
        bar.finish_and_clear();
        let counts = [self.frames(0), self.frames(1)];
        output::write_text(
            &root.join("README.md"),
            &output::readme(
                &self.config.preset,
                self.config.seed,
                &self.config.sensor,
                self.config.scale,
                &counts,
            ),
        )?;
        let json = serde_json::json!({
            "preset": self.config.preset,
            "seed": self.config.seed,
            "sensor": self.config.sensor,
            // The f32 scale as the decimal the user gave (0.1, not 0.10000000149).
            "scale": format!("{}", self.config.scale).parse::<f64>().unwrap_or(self.config.scale as f64),
            "camera": self.config.camera,
            "trajectory": self.config.trajectory.is_some(),
            "foliage": self.config.foliage.name(),
            "version": SIM_VERSION,
            "scans": counts,
            "points": points,
            "static_objects": self.static_objects,
            "primitives": self.world.prims.len(),
        });
        output::write_text(
            &root.join("sim.json"),
            &format!(
                "{}\n",
                serde_json::to_string_pretty(&json).unwrap_or_default()
            ),
        )?;
        dir.commit()?;
        Ok(Summary {
            scans: counts,
            points,
            static_objects: self.static_objects,
            primitives: self.world.prims.len(),
        })
    }
}

/// Reads the xy trajectory of the LiDAR from a KITTI `poses.txt` (camera-0 poses,
/// converted with the KITTI 00 `Tr`).
pub fn read_trajectory(path: &Path) -> Result<Vec<[f32; 2]>, SimError> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let vals: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        let vals = vals.map_err(|e| SimError::Format {
            path: path.to_path_buf(),
            what: format!("line {}: {e}", i + 1),
        })?;
        let arr: [f64; 12] = vals.as_slice().try_into().map_err(|_| SimError::Format {
            path: path.to_path_buf(),
            what: format!("line {}: expected 12 numbers, found {}", i + 1, vals.len()),
        })?;
        if arr.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Format {
                path: path.to_path_buf(),
                what: format!("line {}: non-finite number", i + 1),
            });
        }
        let t = output::lidar_pose_from_camera(&output::mat4_from_3x4(&arr));
        out.push([t[(0, 3)] as f32, t[(1, 3)] as f32]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn small() -> Sim {
        Sim::new(SimConfig::new("urban-loop", 3, 0.02)).expect("sim")
    }

    #[test]
    fn world_frame_is_mapping_frame_zero() {
        let s = small();
        assert!(
            s.frames(0) >= 10 && s.frames(1) >= 5,
            "{} {}",
            s.frames(0),
            s.frames(1)
        );
        let t0 = s.t_world_lidar(0, 0);
        assert!((t0 - Matrix4::identity()).norm() < 1e-9);
        let p0 = output::camera_pose(&t0);
        assert!((p0 - Matrix4::identity()).norm() < 1e-9);
        // Round trip through the camera-0 convention for both drives.
        for d in 0..2 {
            for f in [0, s.frames(d) - 1] {
                let t = s.t_world_lidar(d, f);
                let back = output::lidar_pose_from_camera(&output::camera_pose(&t));
                assert!((back - t).norm() < 1e-9);
                // The sensor stays 1.73 m above the ground (world z differs by the slope).
                let sim = s.drives[d].poses_sim[f];
                let g = s
                    .world
                    .ground
                    .height(sim[(0, 3)] as f32, sim[(1, 3)] as f32) as f64;
                assert!((sim[(2, 3)] - g - 1.73).abs() < 0.01);
            }
        }
        // The mapping drive moves forward (+x of the first LiDAR frame) first.
        let t5 = s.t_world_lidar(0, 5);
        assert!(t5[(0, 3)] > 0.5 && t5[(1, 3)].abs() < 0.5, "{t5}");
    }

    #[test]
    fn query_drive_revisits_in_other_lane_and_opposite_direction() {
        let s = Sim::new(SimConfig::new("urban-loop", 3, 0.1)).expect("sim");
        let map: Vec<Matrix4<f64>> = (0..s.frames(0)).map(|f| s.t_world_lidar(0, f)).collect();
        let mut same_lane = 0;
        let mut other_lane = 0;
        let mut opposite = 0;
        for f in 0..s.frames(1) {
            let q = s.t_world_lidar(1, f);
            let (best, d) = map
                .iter()
                .map(|m| {
                    let dx = m[(0, 3)] - q[(0, 3)];
                    let dy = m[(1, 3)] - q[(1, 3)];
                    (m, dx.hypot(dy))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("map poses");
            let cos_heading = best[(0, 0)] * q[(0, 0)] + best[(1, 0)] * q[(1, 0)];
            if cos_heading > 0.9 && d < 1.0 {
                same_lane += 1;
            } else if cos_heading > 0.9 && (2.0..=4.0).contains(&d) {
                other_lane += 1;
            } else if cos_heading < -0.9 && d < 12.0 {
                opposite += 1;
            }
        }
        assert!(same_lane > 10, "same lane {same_lane}");
        assert!(other_lane > 10, "other lane {other_lane}");
        assert!(opposite > 10, "opposite {opposite}");
    }

    #[test]
    fn scans_have_plausible_statistics_and_stable_ids() {
        let s = small();
        let mut scratch = world::Scratch::default();
        let mut class_of: BTreeMap<u32, u32> = BTreeMap::new();
        let mut seen = [
            std::collections::BTreeSet::new(),
            std::collections::BTreeSet::new(),
        ];
        for (d, seen_d) in seen.iter_mut().enumerate() {
            for f in (0..s.frames(d)).step_by(4) {
                let scan = s.scan(d, f, &mut scratch);
                let st = stats::scan_stats(f, &scan.points, Some(&scan.labels), None);
                let gf = st.ground_fraction.expect("labels");
                assert!(
                    scan.points.len() > 15_000 && scan.points.len() < 28_800,
                    "{}",
                    scan.points.len()
                );
                assert!((0.2..0.7).contains(&gf), "ground fraction {gf}");
                assert!(st.objects.expect("labels") >= 5);
                // Ring order: rings never decrease; within a ring columns never decrease.
                assert!(scan.rings.windows(2).all(|w| w[0] <= w[1]));
                for (p, l) in scan.points.iter().zip(&scan.labels) {
                    assert!(p.is_finite() && p.range_m() <= 100.0 + 0.2);
                    assert!((0.0..=1.0).contains(&p.intensity));
                    let inst = l >> 16;
                    if inst != 0 && inst <= s.static_objects {
                        // One static object has one class (trunk and crown of a tree
                        // share an id): record the first, check class families.
                        let fam = |c: u32| {
                            if c == 71 {
                                70
                            } else if c == 81 {
                                80
                            } else {
                                c
                            }
                        };
                        let c = *class_of.entry(inst).or_insert(fam(l & 0xFFFF));
                        assert_eq!(c, fam(l & 0xFFFF), "instance {inst}");
                        seen_d.insert(inst);
                    }
                }
            }
        }
        let both = seen[0].intersection(&seen[1]).count();
        assert!(both >= 10, "objects seen in both drives: {both}");
    }

    #[test]
    fn another_seed_gives_another_world() {
        let a = Sim::new(SimConfig::new("suburb", 1, 0.02)).expect("a");
        let b = Sim::new(SimConfig::new("suburb", 2, 0.02)).expect("b");
        let a2 = Sim::new(SimConfig::new("suburb", 1, 0.02)).expect("a2");
        assert_eq!(a.world.prims, a2.world.prims);
        assert_ne!(a.world.prims, b.world.prims);
        assert!(Sim::new(SimConfig::new("nowhere", 1, 0.02)).is_err());
        let mut c = SimConfig::new("suburb", 1, 0.02);
        c.sensor = "hdl128".into();
        assert!(Sim::new(c).is_err());
        assert!(Sim::new(SimConfig::new("suburb", 1, -1.0)).is_err());
    }

    #[test]
    fn campus_season_changes_cars_and_foliage() {
        let s = Sim::new(SimConfig::new("campus-season", 1, 0.02)).expect("sim");
        let only0 = s
            .world
            .prims
            .iter()
            .filter(|p| p.class == world::class::CAR && p.drives == 0b01)
            .count();
        let only1 = s
            .world
            .prims
            .iter()
            .filter(|p| p.class == world::class::CAR && p.drives == 0b10)
            .count();
        assert!(only0 > 0 && only1 > 0, "{only0} {only1}");
        let crowns: Vec<&world::Prim> = s
            .world
            .prims
            .iter()
            .filter(|p| p.class == world::class::VEGETATION && p.hit_prob[0] < 1.0)
            .collect();
        assert!(!crowns.is_empty());
        assert!(crowns.iter().all(|p| p.hit_prob[1] < p.hit_prob[0]));
    }

    #[test]
    fn foliage_model_is_chosen_per_config() {
        let clumps = Sim::new(SimConfig::new("urban-loop", 1, 0.05)).expect("sim");
        let mut c = SimConfig::new("urban-loop", 1, 0.05);
        c.foliage = Foliage::PerRay;
        let per_ray = Sim::new(c).expect("sim");
        let foliage = |s: &Sim| s.world.prims.iter().filter(|p| p.foliage).count();
        let vegetation = clumps
            .world
            .prims
            .iter()
            .filter(|p| p.class == world::class::VEGETATION)
            .count();
        assert!(vegetation > 0);
        assert_eq!(foliage(&clumps), vegetation);
        assert_eq!(foliage(&per_ray), 0);
        // The same world otherwise.
        assert_eq!(clumps.world.prims.len(), per_ray.world.prims.len());
        assert_eq!(Foliage::by_name("per-ray").expect("name"), Foliage::PerRay);
        assert_eq!(
            Foliage::by_name(Foliage::Clumps.name()).expect("name"),
            Foliage::Clumps
        );
        assert!(Foliage::by_name("leafy").is_err());
    }

    #[test]
    fn camera_pixels_agree_with_projected_lidar_points() {
        let mut s = small();
        // Porous volumes (foliage, fence mesh, glass) are decided per ray, so a camera
        // ray and a LiDAR ray through one may differ: take them out to compare geometry.
        for p in s.world.prims.iter_mut() {
            if p.hit_prob[0] < 1.0 || p.hit_prob[1] < 1.0 {
                p.drives = 0;
            }
        }
        let cam = camera::Camera::kitti_left_colour().scaled(0.5);
        let mut scratch = world::Scratch::default();
        // A camera whose extrinsics are off by 5 degrees of yaw must disagree.
        let mut bad = cam.clone();
        let yaw = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.087);
        bad.t_cam0_lidar = cam.t_cam0_lidar * yaw.to_homogeneous();
        let (mut n, mut agree, mut agree_bad) = (0usize, 0usize, 0usize);
        let mut wrong: BTreeMap<u32, usize> = BTreeMap::new();
        for (d, f) in [
            (0, s.frames(0) / 4),
            (0, s.frames(0) / 2),
            (1, s.frames(1) / 2),
        ] {
            let scan = s.scan(d, f, &mut scratch);
            let r = s.render(d, f, &cam, &mut scratch);
            for (p, l) in scan.points.iter().zip(&scan.labels) {
                if l >> 16 == 0 {
                    continue;
                }
                let Some((u, v)) = cam.project(p.x, p.y, p.z) else {
                    continue;
                };
                if u < 0.0 || v < 0.0 || u >= cam.width as f64 || v >= cam.height as f64 {
                    continue;
                }
                n += 1;
                let px = r.labels[v as usize * cam.width as usize + u as usize];
                if let Some((ub, vb)) = bad.project(p.x, p.y, p.z)
                    && ub >= 0.0
                    && vb >= 0.0
                    && ub < cam.width as f64
                    && vb < cam.height as f64
                    && r.labels[vb as usize * cam.width as usize + ub as usize] >> 16 == l >> 16
                {
                    agree_bad += 1;
                }
                if px >> 16 == l >> 16 {
                    agree += 1;
                } else {
                    *wrong.entry(l & 0xFFFF).or_default() += 1;
                }
            }
        }
        assert!(n > 300, "object points in view: {n}");
        let frac = agree as f64 / n as f64;
        eprintln!("camera agreement {agree}/{n} = {frac:.3}; misses by class {wrong:?}");
        assert!(frac >= 0.95, "agreement {frac}");
        let frac_bad = agree_bad as f64 / n as f64;
        eprintln!("with a 5 degree extrinsic error: {frac_bad:.3}");
        assert!(
            frac_bad < 0.8,
            "a wrong calibration still agrees: {frac_bad}"
        );
    }

    #[test]
    fn drives_follow_a_given_trajectory() {
        // An L: 120 m along +x, then 80 m along +y, as LiDAR positions written in the
        // camera-0 convention.
        let mut lidar_xy = Vec::new();
        for k in 0..=120 {
            lidar_xy.push([k as f64, 0.0]);
        }
        for k in 1..=80 {
            lidar_xy.push([120.0, k as f64]);
        }
        let mut text = String::new();
        for q in &lidar_xy {
            let mut t = Matrix4::identity();
            t[(0, 3)] = q[0];
            t[(1, 3)] = q[1];
            text.push_str(&output::pose_line(&output::camera_pose(&t)));
            text.push('\n');
        }
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("poses.txt");
        std::fs::write(&path, text).expect("write");
        let xy = read_trajectory(&path).expect("read");
        assert_eq!(xy.len(), lidar_xy.len());
        assert!((xy[130][0] - 120.0).abs() < 1e-3 && (xy[130][1] - 10.0).abs() < 1e-3);
        let mut c = SimConfig::new("urban-loop", 1, 1.0);
        c.trajectory = Some(xy);
        let s = Sim::new(c).expect("sim");
        // Every mapping pose lies within a lane or two of the L (world = first pose,
        // which is itself offset into the right-hand lane).
        let first = s.drives[0].poses_sim[0];
        assert!(
            (first[(1, 3)] + s.preset.map_lane_m() as f64).abs() < 0.5,
            "{first}"
        );
        let dist_to_l = |x: f64, y: f64| {
            let a = if x <= 120.0 {
                y.abs()
            } else {
                ((x - 120.0).powi(2) + y * y).sqrt()
            };
            let b = if y >= 0.0 {
                (x - 120.0).abs()
            } else {
                ((x - 120.0).powi(2) + y * y).sqrt()
            };
            a.min(b)
        };
        let mut travelled = 0.0;
        for (f, m) in s.drives[0].poses_sim.iter().enumerate() {
            assert!(dist_to_l(m[(0, 3)], m[(1, 3)]) < 8.0, "frame {f}: {m}");
            if f > 0 {
                let p = s.drives[0].poses_sim[f - 1];
                travelled += (m[(0, 3)] - p[(0, 3)]).hypot(m[(1, 3)] - p[(1, 3)]);
            }
        }
        assert!(travelled > 170.0 && travelled < 205.0, "{travelled}");
        assert!(s.frames(1) > 10);
        // A real KITTI trajectory reads where present.
        let kitti = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/kitti/sequences/00/poses.txt");
        if kitti.exists() {
            let xy = read_trajectory(&kitti).expect("kitti poses");
            assert_eq!(xy.len(), 4541);
            assert!(xy[0][0].abs() < 1e-3 && xy[0][1].abs() < 1e-3);
            // KITTI 00 frames 0..9 move forward about 0.7 m per frame (+x of the LiDAR).
            assert!(xy[9][0] > 4.0 && xy[9][1].abs() < 1.0, "{:?}", xy[9]);
        } else {
            eprintln!("skipping the KITTI part: {} not present", kitti.display());
        }
    }
}
