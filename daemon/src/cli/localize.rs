//! `oneshot localize`: one scan, or every scan of a sequence, against a map.

use super::map::{load_fused, progress, read_camera, segmenter_for, select_frames};
use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::eval::results::{
    LocalizationResult, ResultsWriter, Status, Verification, to_json_line,
};
use oneshot::localizer::{LocalizationOutcome, Localizer, LocalizerConfig, OutcomeStatus};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `oneshot localize`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Map file from `oneshot map build`.
    #[arg(long)]
    pub map: PathBuf,
    /// One scan (KITTI `.bin`): prints one JSON line.
    #[arg(long, conflicts_with = "dataset")]
    pub scan: Option<PathBuf>,
    /// A sequence folder: every selected scan, written to --out as JSON Lines.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Frames of --dataset: `A..B` (inclusive) or a list `1,3,5`; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Sensor table, as for `map build`.
    #[arg(long, default_value = "vlp16")]
    pub sensor: String,
    /// Descriptor model (must be the map's), as for `map build`: `eigen`, an `.onnx` file,
    /// either with `+int` (or `+int:FULL_SCALE`), then `+ctx`, then `+pool`.
    #[arg(long, default_value = oneshot::describe::DEFAULT_MODEL)]
    pub model: String,
    /// Use the camera (the sequence's image_2/ and calib.txt, --dataset only): segments in
    /// view are described with the map's fused model (the map must be built with
    /// --camera; a map without fused descriptors falls back to LiDAR only).
    #[arg(long)]
    pub camera: bool,
    /// With --camera, describe the segments in view with the fused model only (not also
    /// with the LiDAR model against the LiDAR descriptors): faster, see models/fused.md.
    #[arg(long)]
    pub fused_only_in_view: bool,
    /// Map neighbours per in-view segment in the fused descriptor space (default: the
    /// localizer's, 10; 0: --k).
    #[arg(long)]
    pub fused_k: Option<usize>,
    /// The fused model for --camera (must be the map's).
    #[arg(long, default_value = "models/fused.onnx")]
    pub fused_model: PathBuf,
    /// Map neighbours per query segment (default: the localizer's).
    #[arg(long)]
    pub k: Option<usize>,
    /// Most candidate correspondences verified, the nearest in descriptor space over all
    /// query segments (default: the localizer's).
    #[arg(long)]
    pub max_candidates: Option<usize>,
    /// Fewest clique members for a pose.
    #[arg(long)]
    pub min_clique: Option<usize>,
    /// Consistency tolerance, metres.
    #[arg(long)]
    pub epsilon_m: Option<f32>,
    /// Most branch-and-bound expansions of the maximum-clique search per scan; past it
    /// the largest clique found so far is used (default: the localizer's).
    #[arg(long)]
    pub clique_budget: Option<u64>,
    /// Confidence threshold for `localized`.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Results file (JSON Lines, written atomically) for --dataset.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also record every scan, its segments, the matches and the pose for the rerun
    /// viewer (0.36) in this `.rrd` file; needs a build with `--features rerun`.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

#[cfg(feature = "rerun")]
use super::rrd::Recorder;

/// Without the `rerun` feature there is no recorder (never constructed).
#[cfg(not(feature = "rerun"))]
enum Recorder {}

#[cfg(not(feature = "rerun"))]
impl Recorder {
    fn log_scan(
        &mut self,
        _frame: u64,
        _stamp_s: f64,
        _points: &[oneshot::cloud::Point],
        _outcome: &LocalizationOutcome,
        _loc: &Localizer,
    ) -> anyhow::Result<()> {
        match *self {}
    }

    fn finish(self) -> anyhow::Result<PathBuf> {
        match self {}
    }
}

/// The `--rerun` recorder, with the map logged.
#[cfg(feature = "rerun")]
fn recorder(args: &Args, loc: &Localizer) -> anyhow::Result<Option<Recorder>> {
    let Some(path) = &args.rerun else {
        return Ok(None);
    };
    let mut rec = Recorder::create(path)?;
    rec.log_map(loc.map())?;
    Ok(Some(rec))
}

/// The error of `--rerun` in a build without the `rerun` feature.
pub const NEEDS_RERUN_FEATURE: &str = "--rerun needs oneshot built with the `rerun` feature: \
     cargo build --release -p oneshot --features rerun";

/// Without the `rerun` feature: none (`run` refuses `--rerun` first).
#[cfg(not(feature = "rerun"))]
fn recorder(_args: &Args, _loc: &Localizer) -> anyhow::Result<Option<Recorder>> {
    Ok(None)
}

fn finish_recording(rec: Option<Recorder>) -> anyhow::Result<()> {
    if let Some(rec) = rec {
        let path = rec.finish()?;
        eprintln!(
            "rerun recording → {} (view with `rerun {}`)",
            path.display(),
            path.display()
        );
    }
    Ok(())
}

/// The results-schema record of an outcome (`fused`: the scan was localized with
/// `--camera`, so its record says how many segments used the fused model).
pub fn record(
    frame: u64,
    stamp_s: f64,
    o: &LocalizationOutcome,
    fused: bool,
) -> LocalizationResult {
    LocalizationResult {
        frame,
        stamp_s,
        status: match o.status {
            OutcomeStatus::Localized => Status::Localized,
            OutcomeStatus::NotLocalized => Status::NotLocalized,
            OutcomeStatus::NoSegments => Status::NoSegments,
        },
        t_map_sensor: o.t_map_sensor,
        confidence: o.confidence,
        stage_ms: Some(
            o.stage_ms
                .named()
                .iter()
                .map(|(k, v)| ((*k).to_string(), *v))
                .collect::<BTreeMap<_, _>>(),
        ),
        covariance: o.covariance,
        fused_segments: fused.then_some(o.fused_segments as u64),
        // Only where the clique search ran (a scan without candidates has none).
        verification: (o.candidates > 0).then_some(Verification {
            segments: o.segments as u64,
            candidates: o.candidates as u64,
            clique: o.clique as u64,
            clique_proven: o.clique_proven,
        }),
    }
}

fn localizer(args: &Args) -> anyhow::Result<Localizer> {
    let (map_path, sensor, model) = (
        args.map.as_path(),
        args.sensor.as_str(),
        args.model.as_str(),
    );
    let (table, source, seg_cfg) = segmenter_for(sensor, None)?;
    let describer = oneshot::describe::by_name(model)?;
    let map = oneshot::map::load(map_path)?;
    oneshot::map::format::check_model(
        &map,
        map_path,
        describer.model_id(),
        &describer.model_sha256(),
        describer.dim(),
    )?;
    if map.meta.sensor != table.name {
        eprintln!(
            "warning: map '{}' was built with sensor '{}', localizing with '{}'",
            map_path.display(),
            map.meta.sensor,
            table.name
        );
    }
    let d = LocalizerConfig::default();
    let config = LocalizerConfig {
        segmentation: super::map::map_segmentation(&map, seg_cfg),
        k: args.k.unwrap_or(d.k),
        max_candidates: args.max_candidates.unwrap_or(d.max_candidates),
        min_clique: args.min_clique.unwrap_or(d.min_clique),
        epsilon_m: args.epsilon_m.unwrap_or(d.epsilon_m),
        clique_budget: args.clique_budget.unwrap_or(d.clique_budget),
        confidence_threshold: args.threshold.unwrap_or(d.confidence_threshold),
        fused_lidar_in_view: !args.fused_only_in_view,
        fused_k: args.fused_k.unwrap_or(d.fused_k),
        ..d
    };
    let mut loc = Localizer::new(map, describer, &table, source.as_ref(), config)?;
    if args.camera {
        let f = load_fused(&args.fused_model)?;
        // A map without fused descriptors: the localizer warns once and uses LiDAR only.
        loc.set_fused(f)
            .with_context(|| format!("map '{}'", map_path.display()))?;
    }
    Ok(loc)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.rerun.is_some() && !cfg!(feature = "rerun") {
        bail!("{NEEDS_RERUN_FEATURE}");
    }
    if args.camera && args.scan.is_some() {
        bail!("--camera needs --dataset (the image and calibration come from the sequence)");
    }
    let mut loc = localizer(&args)?;
    let mut rec = recorder(&args, &loc)?;
    if let Some(scan) = &args.scan {
        let points = oneshot::dataset::kitti::read_bin(scan)?;
        let o = loc
            .localize(&points)
            .with_context(|| format!("'{}'", scan.display()))?;
        if let Some(r) = rec.as_mut() {
            r.log_scan(0, 0.0, &points, &o, &loc)?;
        }
        eprintln!(
            "{}: {} segments, {} candidates, clique {}, ICP fitness {:.3}, confidence {:.3}{}",
            o.status_str(),
            o.segments,
            o.candidates,
            o.clique,
            o.icp_fitness,
            o.confidence,
            o.reason
                .as_ref()
                .map_or(String::new(), |r| format!(" ({r})"))
        );
        println!("{}", to_json_line(&record(0, 0.0, &o, false))?);
        return finish_recording(rec);
    }
    let Some(dataset) = &args.dataset else {
        bail!("give --scan FILE.bin, or --dataset SEQ_DIR with --out R.jsonl");
    };
    let Some(out) = &args.out else {
        bail!("--dataset needs --out R.jsonl");
    };
    let seq = Sequence::open(dataset)?;
    let frames = select_frames(&seq, args.frames.as_deref())?;
    let mut writer = ResultsWriter::new(Vec::new(), out);
    let pb = progress(frames.len(), "localize");
    let mut points = Vec::new();
    let mut localized = 0usize;
    let (mut with_image, mut fused_scans, mut fused_segments) = (0usize, 0usize, 0usize);
    let mut times: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    for &frame in &frames {
        seq.read_scan_into(frame, &mut points)?;
        let cam = if args.camera {
            read_camera(&seq, frame)?
        } else {
            None
        };
        with_image += usize::from(cam.is_some());
        let cam_frame = cam
            .as_ref()
            .map(|(image, camera)| oneshot::describe::fused::CameraFrame { image, camera });
        let o = loc
            .localize_with_camera(&points, cam_frame.as_ref())
            .with_context(|| format!("'{}'", seq.scan_path(frame).display()))?;
        localized += usize::from(o.status == OutcomeStatus::Localized);
        fused_scans += usize::from(o.fused_segments > 0);
        fused_segments += o.fused_segments;
        for (k, v) in o.stage_ms.named() {
            times.entry(k).or_default().push(v);
        }
        let stamp = seq.time_s(frame).unwrap_or(0.0);
        if let Some(r) = rec.as_mut() {
            r.log_scan(frame as u64, stamp, &points, &o, &loc)?;
        }
        writer.write(&record(frame as u64, stamp, &o, args.camera))?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let bytes = writer.finish()?;
    oneshot::io::write_atomic(out, &bytes)?;
    let mut line = format!(
        "localized {localized}/{} scans → {}; median ms:",
        frames.len(),
        out.display()
    );
    for (k, mut v) in times {
        v.sort_by(f64::total_cmp);
        line.push_str(&format!(" {k} {:.2}", v[v.len() / 2]));
    }
    if args.camera {
        line.push_str(&format!(
            "; camera: {with_image} scans with an image, {fused_scans} used fusion \
             ({fused_segments} segments in view)"
        ));
    }
    println!("{line}");
    finish_recording(rec)
}
