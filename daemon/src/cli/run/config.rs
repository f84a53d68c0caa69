//! Configuration of `oneshot run`: built-in defaults → `/etc/oneshot/oneshot.toml` (or
//! `--config FILE`) → `ONESHOT_*` environment variables, `__` between nested keys
//! (`ONESHOT_SENSOR__TIMEOUT_MS=500` sets `sensor.timeout_ms`). Every key is documented
//! in `systemd/oneshot.toml`. Validation errors name the key.

use anyhow::{Context, bail};
use oneshot_frames::transport::ServiceOptions;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The system-wide configuration file, read when it exists and no `--config` is given.
pub const SYSTEM_CONFIG: &str = "/etc/oneshot/oneshot.toml";

/// All settings of the daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct DaemonConfig {
    /// iceoryx2 naming.
    pub service: ServiceSection,
    /// The LiDAR.
    pub sensor: SensorSection,
    /// Map and descriptor model.
    pub map: MapSection,
    /// When to localize.
    pub mode: ModeSection,
    /// Localizer parameters.
    pub localizer: LocalizerSection,
    /// Shared-memory buffer sizes.
    pub buffers: BuffersSection,
    /// Status publication.
    pub status: StatusSection,
    /// The camera (LiDAR–vision fusion).
    pub camera: CameraSection,
}

/// `[service]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ServiceSection {
    /// Prefix of every service name (`{prefix}/lidar/points`, ...).
    pub prefix: String,
    /// iceoryx2 node name.
    pub node_name: String,
}

impl Default for ServiceSection {
    fn default() -> Self {
        Self {
            prefix: oneshot_frames::transport::DEFAULT_PREFIX.to_string(),
            node_name: "oneshotd".to_string(),
        }
    }
}

/// `[sensor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorSection {
    /// Beam table of the LiDAR (`vlp16`, `hdl32`, `hdl64`, `os0-32`, `os1-64`, `os1-128`, ...).
    pub model: String,
    /// No scan for this long: the status says "sensor timeout". Milliseconds.
    pub timeout_ms: u64,
}

impl Default for SensorSection {
    fn default() -> Self {
        Self {
            model: "vlp16".to_string(),
            timeout_ms: 1000,
        }
    }
}

/// `[map]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapSection {
    /// Map file from `oneshot map build`.
    pub path: PathBuf,
    /// Descriptor model the map was built with: `eigen` or a `.onnx` path, either with
    /// `+int` or `+int:FULL_SCALE`, then `+ctx`, then `+pool` (default `eigen+int`).
    pub model: String,
}

impl Default for MapSection {
    fn default() -> Self {
        Self {
            path: PathBuf::from("/var/lib/oneshot/oneshot.map"),
            model: oneshot::describe::DEFAULT_MODEL.to_string(),
        }
    }
}

/// When scans are localized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Every scan received.
    EveryScan,
    /// Every scan until the first confident pose (at boot, and again after each request
    /// on `{prefix}/localization/request`), then one scan per `1 / rate_hz` seconds.
    OnDemand,
}

/// `[mode]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModeSection {
    /// `every_scan` or `on_demand`.
    pub kind: Mode,
    /// In `on_demand`: localizations per second after the first confident pose; 0 = only
    /// on request.
    pub rate_hz: f64,
}

impl Default for ModeSection {
    fn default() -> Self {
        Self {
            kind: Mode::EveryScan,
            rate_hz: 0.0,
        }
    }
}

/// `[localizer]`: the parameters of `oneshot localize`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LocalizerSection {
    /// Map neighbours per query segment.
    pub k: usize,
    /// Most candidate correspondences verified (the nearest in descriptor space over all
    /// query segments), 1..=4096.
    pub max_candidates: usize,
    /// Fewest clique members for a pose.
    pub min_clique: usize,
    /// Consistency tolerance, metres.
    pub epsilon_m: f32,
    /// Most branch-and-bound expansions of the maximum-clique search per scan (≥ 1); past
    /// it the largest clique found so far is used. Bounds the verification's worst case.
    pub clique_budget: u64,
    /// Confidence threshold for `localized`.
    pub confidence_threshold: f64,
    /// Most segments per scan (sizes the segment and descriptor buffers).
    pub max_segments: usize,
}

impl Default for LocalizerSection {
    fn default() -> Self {
        let d = oneshot::localizer::LocalizerConfig::default();
        Self {
            k: d.k,
            max_candidates: d.max_candidates,
            min_clique: d.min_clique,
            epsilon_m: d.epsilon_m,
            clique_budget: d.clique_budget,
            confidence_threshold: d.confidence_threshold,
            max_segments: d.segmentation.max_segments,
        }
    }
}

/// `[buffers]`: shared-memory limits (they size `/dev/shm` use, see the transport docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BuffersSection {
    /// Scans queued for the daemon (latest wins when full).
    pub lidar_queue: usize,
    /// Drivers publishing scans at once.
    pub lidar_max_publishers: usize,
    /// Subscribers of the scan service (the daemon, a recorder, ...).
    pub lidar_max_subscribers: usize,
    /// Points per scan the daemon accepts (at most 131072, the frame capacity).
    pub max_points: usize,
    /// Subscribers of the pose and status services.
    pub output_max_subscribers: usize,
    /// Poses and statuses queued per subscriber.
    pub output_queue: usize,
    /// Camera images queued for the daemon (latest wins when full).
    pub camera_queue: usize,
    /// Camera drivers publishing at once.
    pub camera_max_publishers: usize,
    /// Subscribers of the camera service.
    pub camera_max_subscribers: usize,
}

impl Default for BuffersSection {
    fn default() -> Self {
        let s = ServiceOptions::default();
        let o = ServiceOptions::outputs();
        Self {
            lidar_queue: s.subscriber_buffer,
            lidar_max_publishers: s.max_publishers,
            lidar_max_subscribers: s.max_subscribers,
            max_points: oneshot_frames::LIDAR_MAX_POINTS,
            output_max_subscribers: o.max_subscribers,
            output_queue: o.subscriber_buffer,
            camera_queue: s.subscriber_buffer,
            camera_max_publishers: s.max_publishers,
            camera_max_subscribers: s.max_subscribers,
        }
    }
}

/// `[camera]`: images on `{prefix}/camera/image` for the fused LiDAR–vision descriptor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraSection {
    /// Subscribe to camera images and use the fused model for the segments in view.
    pub enabled: bool,
    /// An image is used with a scan when their stamps differ by at most this. Seconds.
    pub max_offset_s: f64,
    /// A scan without such an image waits up to this long for one (drivers that send
    /// the image after the scan); 0: localized at once. Milliseconds.
    pub wait_ms: u64,
    /// The fused LiDAR–vision model; the map must carry its fused descriptors (`oneshot
    /// map build --camera --fused-model`).
    pub fused_model: PathBuf,
    /// Map neighbours per in-view segment in the fused descriptor space (0: `localizer.k`).
    pub fused_k: usize,
    /// Describe the segments in view with the fused model only (not also with the LiDAR
    /// model).
    pub fused_only_in_view: bool,
    /// The calibrations that images name by `calibration_id`.
    pub calibrations: Vec<CalibrationSection>,
}

impl Default for CameraSection {
    fn default() -> Self {
        let d = oneshot::localizer::LocalizerConfig::default();
        Self {
            enabled: false,
            max_offset_s: 0.05,
            wait_ms: 0,
            fused_model: PathBuf::from("/var/lib/oneshot/fused.onnx"),
            fused_k: d.fused_k,
            fused_only_in_view: !d.fused_lidar_in_view,
            calibrations: Vec::new(),
        }
    }
}

/// One `[[camera.calibrations]]` entry: the image size and either a KITTI `calib_file`
/// (its `P2` and `Tr`) or `p` and `t_cam_lidar`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationSection {
    /// The `calibration_id` of the images taken with it.
    pub id: u32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// A KITTI `calib.txt`: `P2` is the projection, `Tr` the LiDAR → camera transform.
    pub calib_file: Option<PathBuf>,
    /// Projection matrix, 3×4 row-major (rectified camera coordinates → pixels).
    pub p: Vec<f64>,
    /// `T_cam_lidar`, LiDAR → camera, 3×4 or 4×4 row-major.
    pub t_cam_lidar: Vec<f64>,
}

/// `[status]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StatusSection {
    /// The status is published on every change and at least this often. Milliseconds.
    pub period_ms: u64,
}

impl Default for StatusSection {
    fn default() -> Self {
        Self { period_ms: 1000 }
    }
}

impl DaemonConfig {
    /// The sensor timeout.
    pub fn sensor_timeout(&self) -> Duration {
        Duration::from_millis(self.sensor.timeout_ms)
    }

    /// Options of the scan service.
    pub fn lidar_options(&self) -> ServiceOptions {
        ServiceOptions {
            max_publishers: self.buffers.lidar_max_publishers,
            max_subscribers: self.buffers.lidar_max_subscribers,
            subscriber_buffer: self.buffers.lidar_queue,
            ..ServiceOptions::default()
        }
    }

    /// Options of the camera image service.
    pub fn camera_options(&self) -> ServiceOptions {
        ServiceOptions {
            max_publishers: self.buffers.camera_max_publishers,
            max_subscribers: self.buffers.camera_max_subscribers,
            subscriber_buffer: self.buffers.camera_queue,
            ..ServiceOptions::default()
        }
    }

    /// The camera models of `[camera] calibrations` (calibration files read), each with
    /// its id; errors name the key.
    pub fn camera_models(
        &self,
    ) -> anyhow::Result<Vec<(u32, oneshot::describe::patch::CameraModel)>> {
        use nalgebra::{Matrix3x4, Matrix4};
        let mut out: Vec<(u32, oneshot::describe::patch::CameraModel)> = Vec::new();
        for (i, c) in self.camera.calibrations.iter().enumerate() {
            let key = format!("camera.calibrations[{i}]");
            if out.iter().any(|(id, _)| *id == c.id) {
                bail!(
                    "config key {key}.id = {}: used by an earlier calibration",
                    c.id
                );
            }
            if c.width == 0 || c.height == 0 {
                bail!(
                    "config key {key}: width {} and height {} must be at least 1",
                    c.width,
                    c.height
                );
            }
            let bytes = u64::from(c.width) * u64::from(c.height) * 3;
            if bytes > oneshot_frames::CAMERA_MAX_BYTES as u64 {
                bail!(
                    "config key {key}: {}x{} RGB is {bytes} bytes, above the image frame's {}",
                    c.width,
                    c.height,
                    oneshot_frames::CAMERA_MAX_BYTES
                );
            }
            let (p, t) = match (&c.calib_file, c.p.is_empty() && c.t_cam_lidar.is_empty()) {
                (Some(f), true) => {
                    let calib = oneshot::dataset::Calib::read(f).with_context(|| {
                        format!("config key {key}.calib_file = '{}'", f.display())
                    })?;
                    (calib.p[2], calib.t_cam0_lidar_matrix)
                }
                (Some(_), false) => {
                    bail!("config key {key}: give calib_file or p and t_cam_lidar, not both")
                }
                (None, _) => {
                    if c.p.len() != 12 {
                        bail!(
                            "config key {key}.p: {} numbers, needs 12 (3x4 row-major) or a calib_file",
                            c.p.len()
                        );
                    }
                    let mut t = Matrix4::identity();
                    match c.t_cam_lidar.len() {
                        12 | 16 => {
                            for (k, v) in c.t_cam_lidar.iter().take(12).enumerate() {
                                t[(k / 4, k % 4)] = *v;
                            }
                        }
                        n => bail!(
                            "config key {key}.t_cam_lidar: {n} numbers, needs 12 or 16 (row-major)"
                        ),
                    }
                    if c.t_cam_lidar.len() == 16 && c.t_cam_lidar[12..] != [0.0, 0.0, 0.0, 1.0] {
                        bail!("config key {key}.t_cam_lidar: the last row must be 0 0 0 1");
                    }
                    (Matrix3x4::from_row_slice(&c.p), t)
                }
            };
            if p.iter().chain(t.iter()).any(|v| !v.is_finite()) {
                bail!("config key {key}: p and t_cam_lidar must be finite");
            }
            out.push((
                c.id,
                oneshot::describe::patch::CameraModel::new(c.width, c.height, &p, &t),
            ));
        }
        Ok(out)
    }

    /// Options of the pose and status services.
    pub fn output_options(&self) -> ServiceOptions {
        ServiceOptions {
            max_subscribers: self.buffers.output_max_subscribers,
            subscriber_buffer: self.buffers.output_queue,
            ..ServiceOptions::outputs()
        }
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        fn at_least<T: PartialOrd + std::fmt::Display>(
            key: &str,
            v: T,
            min: T,
        ) -> anyhow::Result<()> {
            if v < min {
                bail!("config key {key} = {v}: must be at least {min}");
            }
            Ok(())
        }
        if self.service.prefix.trim_matches('/').is_empty() {
            bail!("config key service.prefix is empty");
        }
        if self.service.node_name.is_empty() {
            bail!("config key service.node_name is empty");
        }
        oneshot::sensor::SensorModel::by_name(&self.sensor.model)
            .with_context(|| format!("config key sensor.model = {:?}", self.sensor.model))?;
        at_least("sensor.timeout_ms", self.sensor.timeout_ms, 10)?;
        if self.map.path.as_os_str().is_empty() {
            bail!("config key map.path is empty");
        }
        let inner = oneshot::describe::parse_model_name(&self.map.model)
            .map(|n| n.inner)
            .unwrap_or("");
        if inner != "eigen" && !inner.ends_with(".onnx") {
            bail!(
                "config key map.model = {:?}: must be \"eigen\" or a .onnx file, either \
                 with \"+int\" or \"+int:FULL_SCALE\" (the returns' intensity), then \
                 \"+ctx\" (the scan context), then \"+pool\" (the neighbours' pooled rows) \
                 appended",
                self.map.model
            );
        }
        if !(self.mode.rate_hz.is_finite() && self.mode.rate_hz >= 0.0) {
            bail!(
                "config key mode.rate_hz = {}: must be a finite number ≥ 0",
                self.mode.rate_hz
            );
        }
        at_least("localizer.k", self.localizer.k, 1)?;
        oneshot::localizer::check_max_candidates(self.localizer.max_candidates)
            .with_context(|| "config key localizer.max_candidates")?;
        at_least("localizer.min_clique", self.localizer.min_clique, 3)?;
        at_least("localizer.clique_budget", self.localizer.clique_budget, 1)?;
        if !(self.localizer.epsilon_m.is_finite() && self.localizer.epsilon_m > 0.0) {
            bail!(
                "config key localizer.epsilon_m = {}: must be > 0",
                self.localizer.epsilon_m
            );
        }
        if !(0.0..=1.0).contains(&self.localizer.confidence_threshold) {
            bail!(
                "config key localizer.confidence_threshold = {}: must be in [0, 1]",
                self.localizer.confidence_threshold
            );
        }
        at_least("localizer.max_segments", self.localizer.max_segments, 1)?;
        at_least("buffers.lidar_queue", self.buffers.lidar_queue, 1)?;
        at_least(
            "buffers.lidar_max_publishers",
            self.buffers.lidar_max_publishers,
            1,
        )?;
        at_least(
            "buffers.lidar_max_subscribers",
            self.buffers.lidar_max_subscribers,
            1,
        )?;
        at_least("buffers.max_points", self.buffers.max_points, 1)?;
        if self.buffers.max_points > oneshot_frames::LIDAR_MAX_POINTS {
            bail!(
                "config key buffers.max_points = {}: above the frame capacity {}",
                self.buffers.max_points,
                oneshot_frames::LIDAR_MAX_POINTS
            );
        }
        at_least(
            "buffers.output_max_subscribers",
            self.buffers.output_max_subscribers,
            1,
        )?;
        at_least("buffers.output_queue", self.buffers.output_queue, 1)?;
        at_least("status.period_ms", self.status.period_ms, 10)?;
        at_least("buffers.camera_queue", self.buffers.camera_queue, 1)?;
        at_least(
            "buffers.camera_max_publishers",
            self.buffers.camera_max_publishers,
            1,
        )?;
        at_least(
            "buffers.camera_max_subscribers",
            self.buffers.camera_max_subscribers,
            1,
        )?;
        let c = &self.camera;
        if !(c.max_offset_s.is_finite() && c.max_offset_s >= 0.0) {
            bail!(
                "config key camera.max_offset_s = {}: must be a finite number ≥ 0",
                c.max_offset_s
            );
        }
        if c.wait_ms > 1000 {
            bail!("config key camera.wait_ms = {}: at most 1000", c.wait_ms);
        }
        if c.enabled {
            if c.fused_model.as_os_str().is_empty() {
                bail!("config key camera.fused_model is empty");
            }
            if c.calibrations.is_empty() {
                bail!("config key camera.calibrations is empty (camera.enabled = true)");
            }
            self.camera_models()?;
        }
        Ok(())
    }
}

/// Loads and validates the configuration: defaults, then `file` (required when given)
/// or [`SYSTEM_CONFIG`] (when it exists), then `env` (`None`: the process environment).
pub fn load(
    file: Option<&Path>,
    env: Option<HashMap<String, String>>,
) -> anyhow::Result<DaemonConfig> {
    let defaults = config::Config::try_from(&DaemonConfig::default())
        .context("serialising the default configuration")?;
    let mut builder = config::Config::builder().add_source(defaults);
    let file_name = match file {
        Some(f) => {
            builder = builder.add_source(config::File::from(f).required(true));
            Some(f.to_path_buf())
        }
        None if Path::new(SYSTEM_CONFIG).exists() => {
            builder = builder.add_source(config::File::with_name(SYSTEM_CONFIG).required(true));
            Some(PathBuf::from(SYSTEM_CONFIG))
        }
        None => None,
    };
    let environment = config::Environment::with_prefix("ONESHOT")
        .prefix_separator("_")
        .separator("__")
        .try_parsing(true)
        .source(env);
    let where_ = file_name
        .as_ref()
        .map_or("defaults and ONESHOT_* environment".to_string(), |f| {
            format!("'{}' and ONESHOT_* environment", f.display())
        });
    let cfg: DaemonConfig = builder
        .add_source(environment)
        .build()
        .and_then(|c| c.try_deserialize())
        .with_context(|| format!("configuration from {where_}"))?;
    cfg.validate()
        .with_context(|| format!("configuration from {where_}"))?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> Option<HashMap<String, String>> {
        Some(
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        )
    }

    #[test]
    fn defaults_then_file_then_environment() {
        let dir = tempfile::tempdir().expect("tmp");
        let f = dir.path().join("oneshot.toml");
        std::fs::write(
            &f,
            "[sensor]\ntimeout_ms = 250\nmodel = \"hdl64\"\n[map]\npath = \"/maps/a.map\"\n[mode]\nkind = \"on_demand\"\nrate_hz = 0.5\n",
        )
        .expect("write");
        let c = load(Some(&f), env(&[])).expect("load");
        assert_eq!(c.sensor.timeout_ms, 250);
        assert_eq!(c.sensor.model, "hdl64");
        assert_eq!(c.map.path, PathBuf::from("/maps/a.map"));
        assert_eq!(c.mode.kind, Mode::OnDemand);
        assert_eq!(c.mode.rate_hz, 0.5);
        // Untouched keys keep their defaults.
        assert_eq!(c.localizer, LocalizerSection::default());
        assert_eq!(c.service.prefix, "oneshot");

        let c = load(
            Some(&f),
            env(&[
                ("ONESHOT_SENSOR__TIMEOUT_MS", "40"),
                ("ONESHOT_SERVICE__PREFIX", "robot2"),
                ("ONESHOT_LOCALIZER__MIN_CLIQUE", "6"),
            ]),
        )
        .expect("load");
        assert_eq!(c.sensor.timeout_ms, 40);
        assert_eq!(c.service.prefix, "robot2");
        assert_eq!(c.localizer.min_clique, 6);
        assert_eq!(c.sensor.model, "hdl64");
    }

    #[test]
    fn errors_name_the_key() {
        let e = load(None, env(&[("ONESHOT_SENSOR__TIMEOUT_MS", "5")])).expect_err("small");
        assert!(format!("{e:#}").contains("sensor.timeout_ms"), "{e:#}");
        let e = load(None, env(&[("ONESHOT_SENSOR__MODEL", "vlp17")])).expect_err("sensor");
        assert!(format!("{e:#}").contains("sensor.model"), "{e:#}");
        let e = load(None, env(&[("ONESHOT_BUFFERS__MAX_POINTS", "200000")])).expect_err("cap");
        assert!(format!("{e:#}").contains("buffers.max_points"), "{e:#}");
        let e = load(None, env(&[("ONESHOT_LOCALIZER__CLIQUE_BUDGET", "0")])).expect_err("budget");
        assert!(
            format!("{e:#}").contains("localizer.clique_budget"),
            "{e:#}"
        );
        for bad in ["0", "4097"] {
            let e = load(None, env(&[("ONESHOT_LOCALIZER__MAX_CANDIDATES", bad)])).expect_err(bad);
            assert!(
                format!("{e:#}").contains("localizer.max_candidates"),
                "{e:#}"
            );
        }
        let c = load(None, env(&[("ONESHOT_LOCALIZER__MAX_CANDIDATES", "4096")])).expect("4096");
        assert_eq!(c.localizer.max_candidates, 4096);
        let e = load(None, env(&[("ONESHOT_MODE__KIND", "sometimes")])).expect_err("mode");
        assert!(format!("{e:#}").contains("mode.kind"), "{e:#}");
        for good in [
            "eigen+ctx",
            "/m/edge.onnx+ctx",
            "/m/edge.onnx",
            "eigen+int",
            "/m/edge.onnx+int:255+ctx",
            "/m/edge.onnx+int+ctx+pool",
            "eigen+pool",
        ] {
            let c = load(None, env(&[("ONESHOT_MAP__MODEL", good)])).expect(good);
            assert_eq!(c.map.model, good);
        }
        for bad in [
            "eigen2",
            "edge+ctx",
            "eigen+ctx+ctx",
            "eigen+int:0",
            "eigen+ctx+int",
            "eigen+pool+ctx",
        ] {
            let e = load(None, env(&[("ONESHOT_MAP__MODEL", bad)])).expect_err(bad);
            assert!(format!("{e:#}").contains("map.model"), "{e:#}");
        }
        let e = load(None, env(&[("ONESHOT_SENSOR__TIMEOUT_MS", "soon")])).expect_err("type");
        assert!(format!("{e:#}").contains("timeout_ms"), "{e:#}");
        let dir = tempfile::tempdir().expect("tmp");
        let missing = dir.path().join("absent.toml");
        let e = load(Some(&missing), env(&[])).expect_err("missing");
        assert!(format!("{e:#}").contains("absent.toml"), "{e:#}");
    }

    #[test]
    fn camera_section_with_both_kinds_of_calibration() {
        let dir = tempfile::tempdir().expect("tmp");
        let calib = dir.path().join("calib.txt");
        // KITTI layout: P0..P3 and Tr; P2 = diag(700, 700, 1) with the centre (600, 180).
        let p = "700 0 600 0 0 700 180 0 0 0 1 0";
        std::fs::write(
            &calib,
            format!(
                "P0: {p}\nP1: {p}\nP2: 700 0 600 10 0 700 180 0 0 0 1 0\nP3: {p}\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n"
            ),
        )
        .expect("calib");
        let f = dir.path().join("oneshot.toml");
        let text = format!(
            "[camera]\nenabled = true\nmax_offset_s = 0.02\nfused_model = \"/m/fused.onnx\"\nfused_k = 5\n\
             [[camera.calibrations]]\nid = 3\nwidth = 1241\nheight = 376\ncalib_file = \"{}\"\n\
             [[camera.calibrations]]\nid = 7\nwidth = 640\nheight = 480\n\
             p = [500, 0, 320, 0, 0, 500, 240, 0, 0, 0, 1, 0]\n\
             t_cam_lidar = [0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0.5, 0, 0, 0, 1]\n",
            calib.display()
        );
        std::fs::write(&f, &text).expect("write");
        let c = load(Some(&f), env(&[])).expect("load");
        assert!(c.camera.enabled);
        assert_eq!(c.camera.max_offset_s, 0.02);
        assert_eq!(c.camera.fused_k, 5);
        assert!(!c.camera.fused_only_in_view);
        let models = c.camera_models().expect("models");
        assert_eq!(models.len(), 2);
        // A point 10 m ahead of the LiDAR (x forward) is at the principal point, shifted
        // by P2's 10 / depth in u for the file, and 0.5 m farther for the second.
        let ahead = oneshot::cloud::Point {
            x: 10.0,
            y: 0.0,
            z: 0.0,
            intensity: 0.0,
        };
        let (id, m) = &models[0];
        assert_eq!((*id, m.width, m.height), (3, 1241, 376));
        let (u, v) = m.project(&ahead, 0.1).expect("in front");
        assert!(
            (u - 601.0).abs() < 1e-9 && (v - 180.0).abs() < 1e-9,
            "{u} {v}"
        );
        let (id, m) = &models[1];
        assert_eq!((*id, m.width, m.height), (7, 640, 480));
        let left = oneshot::cloud::Point {
            x: 10.0,
            y: 1.05,
            z: 0.0,
            intensity: 0.0,
        };
        let (u, v) = m.project(&left, 0.1).expect("in front");
        // x_cam = -y = -1.05, z_cam = 10.5: u = 320 - 500 · 0.1 = 270 (y is an f32).
        assert!(
            (u - 270.0).abs() < 1e-4 && (v - 240.0).abs() < 1e-9,
            "{u} {v}"
        );

        let bad = |extra: &str, key: &str| {
            std::fs::write(&f, format!("{text}{extra}")).expect("write");
            let e = load(Some(&f), env(&[])).expect_err(key);
            assert!(format!("{e:#}").contains(key), "{key}: {e:#}");
        };
        bad(
            "[[camera.calibrations]]\nid = 3\nwidth = 4\nheight = 4\np = [1,0,0,0,0,1,0,0,0,0,1,0]\nt_cam_lidar = [1,0,0,0,0,1,0,0,0,0,1,0]\n",
            "camera.calibrations[2].id",
        );
        bad(
            "[[camera.calibrations]]\nid = 4\nwidth = 4\nheight = 4\np = [1,0,0]\nt_cam_lidar = [1,0,0,0,0,1,0,0,0,0,1,0]\n",
            "camera.calibrations[2].p",
        );
        bad(
            "[[camera.calibrations]]\nid = 4\nwidth = 4\nheight = 4\np = [1,0,0,0,0,1,0,0,0,0,1,0]\nt_cam_lidar = [1,0,0]\n",
            "camera.calibrations[2].t_cam_lidar",
        );
        bad(
            "[[camera.calibrations]]\nid = 4\nwidth = 0\nheight = 4\n",
            "camera.calibrations[2]",
        );
        bad(
            "[[camera.calibrations]]\nid = 4\nwidth = 4000\nheight = 4000\np = [1,0,0,0,0,1,0,0,0,0,1,0]\nt_cam_lidar = [1,0,0,0,0,1,0,0,0,0,1,0]\n",
            "above the image frame",
        );
        bad(
            "[[camera.calibrations]]\nid = 4\nwidth = 4\nheight = 4\ncalib_file = \"/absent/calib.txt\"\n",
            "camera.calibrations[2].calib_file",
        );
        let e = load(Some(&f), env(&[("ONESHOT_CAMERA__WAIT_MS", "5000")])).expect_err("wait");
        assert!(format!("{e:#}").contains("camera.wait_ms"), "{e:#}");
        let e = load(Some(&f), env(&[("ONESHOT_CAMERA__MAX_OFFSET_S", "-1")])).expect_err("offset");
        assert!(format!("{e:#}").contains("camera.max_offset_s"), "{e:#}");
        std::fs::write(&f, "[camera]\nenabled = true\n").expect("write");
        let e = load(Some(&f), env(&[])).expect_err("no calibration");
        assert!(format!("{e:#}").contains("camera.calibrations"), "{e:#}");
        // Disabled: the calibrations are not read.
        std::fs::write(&f, "[camera]\nenabled = false\n[[camera.calibrations]]\nid = 1\nwidth = 4\nheight = 4\ncalib_file = \"/absent\"\n").expect("write");
        load(Some(&f), env(&[])).expect("disabled camera");
    }

    #[test]
    fn the_documented_example_is_the_defaults() {
        let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/oneshot.toml");
        let c = load(Some(&example), env(&[])).expect("example loads");
        assert_eq!(c, DaemonConfig::default());
        // Every key of the defaults appears in the example.
        let text = std::fs::read_to_string(&example).expect("read");
        let defaults = serde_json::to_value(DaemonConfig::default()).expect("json");
        for (section, keys) in defaults.as_object().expect("object") {
            assert!(
                text.contains(&format!("[{section}]")),
                "[{section}] missing"
            );
            for key in keys.as_object().expect("table").keys() {
                assert!(
                    text.lines().any(|l| l.starts_with(&format!("{key} ="))),
                    "{section}.{key} not documented in systemd/oneshot.toml"
                );
            }
        }
    }
}
