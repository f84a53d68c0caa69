//! `oneshot map build`: a localization map from a mapping drive with ground-truth poses.

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use oneshot::dataset::Sequence;
use oneshot::map::{MapBuildConfig, MapBuilder};
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use std::io::IsTerminal;
use std::path::PathBuf;

/// `oneshot map ...`
#[derive(clap::Subcommand, Debug)]
pub enum MapCommand {
    /// Build a map from a KITTI-layout sequence with poses.
    Build(BuildArgs),
}

/// Arguments of `oneshot map build`.
#[derive(clap::Args, Debug)]
pub struct BuildArgs {
    /// Sequence folder (KITTI layout: velodyne/, poses.txt, calib.txt).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Frames: `A..B` (inclusive) or a list `0,2,4`; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Sensor table of the segmenter (vlp16, hdl64, hdl64-16, ...); hdl64-16 reads
    /// 64-beam KITTI clouds.
    #[arg(long, default_value = "vlp16")]
    pub sensor: String,
    /// Descriptor model: `eigen`, an `.onnx` file, either with `+int` appended (the returns'
    /// intensity after its descriptor, `describe::intensity`; `+int:FULL_SCALE` states
    /// the sensor's full scale, else it is found per scan), then `+ctx` (the segment's
    /// scan context, `describe::context`), then `+pool` (the neighbours' pooled rows,
    /// `describe::pool`).
    #[arg(long, default_value = oneshot::describe::DEFAULT_MODEL)]
    pub model: String,
    /// Also store fused LiDAR–vision descriptors of the segments seen in the camera
    /// (the sequence's image_2/ and the P2 and Tr of calib.txt).
    #[arg(long)]
    pub camera: bool,
    /// The fused model for --camera.
    #[arg(long, default_value = "models/fused.onnx")]
    pub fused_model: PathBuf,
    /// Merge radius for repeated observations, metres.
    #[arg(long, default_value_t = MapBuildConfig::default().merge_radius_m)]
    pub merge_radius_m: f32,
    /// Segmentation config (JSON, `SegmentationConfig`'s keys; missing keys take the
    /// defaults), e.g. `daemon/assets/segmentation/merge-above-ground.json`. The map
    /// records it, and `localize` and the daemon segment their scans with the map's.
    #[arg(long, value_name = "FILE.json")]
    pub segmentation: Option<PathBuf>,
    /// Output map file (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// The segmenter for a `--sensor` name: the table, the table the clouds were recorded
/// with (`source_sensor`, else hdl64 for hdl64-16) and the default config (KITTI's ring
/// recovery for hdl64 clouds).
pub fn segmenter_for(
    sensor: &str,
    source_sensor: Option<&str>,
) -> anyhow::Result<(SensorModel, Option<SensorModel>, SegmentationConfig)> {
    segmenter_with(sensor, source_sensor, SegmentationConfig::default())
}

/// [`segmenter_for`] with the config `cfg` (KITTI's ring recovery added for hdl64 clouds
/// where `cfg` sets no ring recovery of its own, [`auto_rings`]).
pub fn segmenter_with(
    sensor: &str,
    source_sensor: Option<&str>,
    cfg: SegmentationConfig,
) -> anyhow::Result<(SensorModel, Option<SensorModel>, SegmentationConfig)> {
    let (table, source) = sensor_tables(sensor, source_sensor)?;
    let cfg = auto_rings(source.as_ref().unwrap_or(&table), cfg);
    Ok((table, source, cfg))
}

/// The segmenter's table for `--sensor` and the table the clouds were recorded with when
/// it differs (`source_sensor`, else hdl64 for hdl64-16).
pub fn sensor_tables(
    sensor: &str,
    source_sensor: Option<&str>,
) -> anyhow::Result<(SensorModel, Option<SensorModel>)> {
    let table = SensorModel::by_name(sensor)?;
    let source = match (source_sensor, sensor) {
        (Some(s), _) => Some(SensorModel::by_name(s)?),
        (None, "hdl64-16") => Some(SensorModel::by_name("hdl64")?),
        _ => None,
    };
    Ok((table, source))
}

/// `cfg` with KITTI's ring recovery when the clouds' table is hdl64 and `cfg` sets no ring
/// recovery of its own.
pub fn auto_rings(cloud_table: &SensorModel, cfg: SegmentationConfig) -> SegmentationConfig {
    if cloud_table.name == "hdl64"
        && cfg.ring_recovery_elevations_deg.is_none()
        && cfg.ring_origin_z_m == 0.0
    {
        Segmenter::with_kitti_hdl64_rings(cfg)
    } else {
        cfg
    }
}

/// A segmentation config file (JSON; missing keys take the defaults).
pub fn read_segmentation(path: &std::path::Path) -> anyhow::Result<SegmentationConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read segmentation config '{}'", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("segmentation config '{}'", path.display()))
}

/// The segmentation to localize against `map` with: the one its scans were segmented
/// with (`map build --segmentation`, recorded in the map), else `default` (maps of
/// format versions 1 and 2 were segmented with the defaults).
pub fn map_segmentation(
    map: &oneshot::map::Map,
    default: SegmentationConfig,
) -> SegmentationConfig {
    map.meta.segmentation.clone().unwrap_or(default)
}

/// A ready segmenter for `--sensor` / `--source-sensor` (see [`segmenter_for`]).
pub fn build_segmenter(sensor: &str, source_sensor: Option<&str>) -> anyhow::Result<Segmenter> {
    let (table, source, cfg) = segmenter_for(sensor, source_sensor)?;
    let mut seg = Segmenter::new(&table, cfg)?;
    seg.set_source_sensor(source.as_ref())?;
    Ok(seg)
}

/// Frames of `seq` selected by `--frames`.
pub fn select_frames(seq: &Sequence, spec: Option<&str>) -> anyhow::Result<Vec<usize>> {
    let all = seq.frames();
    let Some(spec) = spec else {
        return Ok(all.to_vec());
    };
    let parse = |s: &str| -> anyhow::Result<usize> {
        s.trim()
            .parse()
            .with_context(|| format!("--frames '{spec}': '{s}' is not a frame number"))
    };
    let wanted: Vec<usize> = if let Some((a, b)) = spec.split_once("..") {
        let (a, b) = (parse(a)?, parse(b)?);
        if b < a {
            bail!("--frames '{spec}': B must not be less than A");
        }
        all.iter().copied().filter(|f| *f >= a && *f <= b).collect()
    } else {
        let list = spec
            .split(',')
            .map(parse)
            .collect::<anyhow::Result<Vec<_>>>()?;
        for f in &list {
            if !all.contains(f) {
                bail!(
                    "--frames '{spec}': frame {f} is not in '{}'",
                    seq.root().display()
                );
            }
        }
        list
    };
    if wanted.is_empty() {
        bail!(
            "--frames '{spec}' selects no frame of '{}'",
            seq.root().display()
        );
    }
    Ok(wanted)
}

/// The fused LiDAR–vision model (ONNX Runtime from `ORT_DYLIB_PATH`, one thread).
pub fn load_fused(
    path: &std::path::Path,
) -> anyhow::Result<oneshot::describe::fused::FusedDescriber> {
    let cfg = oneshot::describe::onnx::OnnxConfig {
        model_path: path.to_path_buf(),
        ..oneshot::describe::onnx::OnnxConfig::default()
    };
    let f = oneshot::describe::fused::FusedDescriber::load(&cfg)
        .with_context(|| format!("fused model '{}'", path.display()))?;
    if f.inputs() != oneshot::describe::fused::Inputs::Fused {
        bail!(
            "'{}' is not a fused LiDAR–vision model (inputs {:?})",
            path.display(),
            f.inputs()
        );
    }
    Ok(f)
}

/// The camera image of `frame` (image_2/) and its camera (P2 and Tr of calib.txt), or
/// `None` when the frame has no image.
pub fn read_camera(
    seq: &Sequence,
    frame: usize,
) -> anyhow::Result<Option<(image::RgbImage, oneshot::describe::patch::CameraModel)>> {
    let Some(image) = seq.read_image(frame)? else {
        return Ok(None);
    };
    let Some(calib) = seq.calib() else {
        bail!(
            "--camera: '{}' has no calib.txt (P2 and Tr are needed)",
            seq.root().display()
        );
    };
    let camera = oneshot::describe::patch::CameraModel::new(
        image.width(),
        image.height(),
        &calib.p[2],
        &calib.t_cam0_lidar_matrix,
    );
    Ok(Some((image, camera)))
}

/// A progress bar on stderr when it is a terminal.
pub fn progress(len: usize, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {eta}") {
        pb.set_style(style);
    }
    pb.set_message(what.to_string());
    pb
}

/// Runs `oneshot map ...`.
pub fn run(cmd: MapCommand) -> anyhow::Result<()> {
    let MapCommand::Build(args) = cmd;
    let base = match &args.segmentation {
        Some(p) => read_segmentation(p)?,
        None => SegmentationConfig::default(),
    };
    let (table, source, cfg) = segmenter_with(&args.sensor, None, base)?;
    let mut describer = oneshot::describe::by_name(&args.model)?;
    let seq = Sequence::open(&args.dataset)?;
    let frames = select_frames(&seq, args.frames.as_deref())?;
    let mut seg = Segmenter::new(&table, cfg).with_context(|| match &args.segmentation {
        Some(p) => format!("segmentation config '{}'", p.display()),
        None => "the default segmentation".to_string(),
    })?;
    seg.set_source_sensor(source.as_ref())?;
    let config = MapBuildConfig {
        merge_radius_m: args.merge_radius_m,
        merge_descriptor_dims: describer.shape_dim(),
        ..MapBuildConfig::default()
    };
    let mut builder = MapBuilder::new(
        describer.model_id(),
        describer.model_sha256(),
        describer.dim(),
        &table.name,
        config,
    );
    let mut fused = if args.camera {
        let f = load_fused(&args.fused_model)?;
        let mut sha = [0u8; 32];
        for (i, b) in sha.iter_mut().enumerate() {
            *b = u8::from_str_radix(&f.model_sha256()[2 * i..2 * i + 2], 16)?;
        }
        builder = builder.with_fused(f.model_id(), sha, f.dim());
        Some(f)
    } else {
        None
    };
    let pb = progress(frames.len(), "map");
    let mut scratch = Vec::new();
    let mut cam_scratch = oneshot::map::CameraScratch::default();
    let mut points = Vec::new();
    let mut observed = 0usize;
    let (mut in_view, mut images) = (0usize, 0usize);
    for &frame in &frames {
        let Some(t) = seq.t_world_lidar(frame) else {
            bail!("'{}': frame {frame} has no pose", args.dataset.display());
        };
        seq.read_scan_into(frame, &mut points)?;
        let ctx = || format!("'{}'", seq.scan_path(frame).display());
        if let Some(f) = fused.as_mut() {
            let cam = read_camera(&seq, frame)?;
            images += usize::from(cam.is_some());
            let frame_ref = cam
                .as_ref()
                .map(|(image, camera)| oneshot::describe::fused::CameraFrame { image, camera });
            let (n, nv) = builder
                .add_points_with_camera(
                    &mut seg,
                    describer.as_mut(),
                    f,
                    frame_ref.as_ref(),
                    &mut cam_scratch,
                    frame as u32,
                    &t,
                    &points,
                )
                .with_context(ctx)?;
            observed += n;
            in_view += nv;
        } else {
            observed += builder
                .add_points(
                    &mut seg,
                    describer.as_mut(),
                    &mut scratch,
                    frame as u32,
                    &t,
                    &points,
                )
                .with_context(ctx)?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    if args.camera {
        if images == 0 {
            bail!(
                "--camera: no image_2/ image in '{}' for the selected frames",
                args.dataset.display()
            );
        }
        println!(
            "camera: {images} of {} scans with an image, {in_view} segment observations in \
             view, {} map segments with a fused descriptor ({})",
            frames.len(),
            builder.fused_segments(),
            args.fused_model.display()
        );
    }
    let map = builder.finish().context("building the point map")?;
    oneshot::map::save(&map, &args.out)?;
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    println!(
        "map {}: {} scans, {} segment observations → {} segments ({:.1} observations each), \
         trajectory {:.3} km, {} segments/km, point map {} points, {:.1} MB, model {}, \
         segmentation {}",
        args.out.display(),
        frames.len(),
        observed,
        map.segments.len(),
        observed as f64 / map.segments.len().max(1) as f64,
        map.meta.trajectory_m / 1000.0,
        map.segments_per_km()
            .map_or("n/a".to_string(), |v| format!("{v:.0}")),
        map.point_map.len(),
        bytes as f64 / 1e6,
        map.meta.model_id,
        args.segmentation
            .as_ref()
            .map_or("defaults".to_string(), |p| format!("'{}'", p.display()))
    );
    Ok(())
}
