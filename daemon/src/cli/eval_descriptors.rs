//! `oneshot eval descriptors`: the retrieval protocol (`describe::retrieval`) for a learned
//! descriptor (`.onnx`) or the eigenvalue baseline (`eigen`) on labelled sequences.

use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::describe::dataset::majority_instance;
use oneshot::describe::fused::FusedDescriber;
use oneshot::describe::onnx::{OnnxConfig, OnnxDescriber};
use oneshot::describe::patch::PatchConfig;
use oneshot::describe::retrieval::evaluate;
use oneshot::segment::{EigenFeatures, Segmenter};
use std::path::{Path, PathBuf};

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Map sequence (KITTI layout with labels/).
    #[arg(long)]
    pub map: PathBuf,
    /// Query sequence (may be the map's, with other frames).
    #[arg(long)]
    pub query: PathBuf,
    /// An `.onnx` model, or `eigen` (eigenvalue features, standardised on the map).
    #[arg(long, required_unless_present = "fused")]
    pub model: Option<String>,
    /// A fused LiDAR-vision model (`models/fused.onnx`): evaluates it and its LiDAR-only
    /// and vision-only baselines on the segments in the camera's view (report objects
    /// `fused`, `lidar`, `vision`). Needs image_2/ and calib.txt.
    #[arg(long, conflicts_with = "model")]
    pub fused: Option<PathBuf>,
    /// The LiDAR-only baseline (default: lidar.onnx beside --fused; any LiDAR-only model,
    /// e.g. models/edge.onnx).
    #[arg(long)]
    pub lidar_model: Option<PathBuf>,
    /// The vision-only baseline (default: vision.onnx beside --fused).
    #[arg(long)]
    pub vision_model: Option<PathBuf>,
    /// Sensor table of the segmenter.
    #[arg(long, default_value = "vlp16")]
    pub sensor: String,
    /// Table the clouds were recorded with (default: hdl64 for hdl64-16).
    #[arg(long)]
    pub source_sensor: Option<String>,
    /// Frames of both sequences: `A..B` (inclusive) or a list `0,2,4`; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Map frames: all, even or odd.
    #[arg(long, default_value = "all", value_parser = ["all", "even", "odd"])]
    pub map_frames: String,
    /// Query frames: all, even or odd.
    #[arg(long, default_value = "all", value_parser = ["all", "even", "odd"])]
    pub query_frames: String,
    /// Use every N-th of the selected frames.
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Segments count only with this share of points on their majority instance.
    #[arg(long, default_value_t = 0.8)]
    pub min_purity: f32,
    /// ONNX Runtime library (default: ORT_DYLIB_PATH).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
    /// Report folder (report.json).
    #[arg(long)]
    pub out: PathBuf,
}

enum Describer {
    Eigen,
    Onnx(Box<OnnxDescriber>),
}

const EIGEN_DIM: usize = 8;

fn eigen(f: &EigenFeatures) -> [f32; EIGEN_DIM] {
    [
        f.linearity,
        f.planarity,
        f.scattering,
        f.omnivariance,
        f.anisotropy,
        f.eigenentropy,
        f.change_of_curvature,
        f.pointing_up,
    ]
}

struct Set {
    desc: Vec<f32>,
    obj: Vec<u32>,
    frames: usize,
}

#[allow(clippy::too_many_arguments)]
fn collect(
    dir: &Path,
    parity: &str,
    frames: Option<&str>,
    every: usize,
    min_purity: f32,
    seg: &mut Segmenter,
    d: &mut Describer,
    dim: usize,
) -> anyhow::Result<Set> {
    let seq = Sequence::open(dir)?;
    let frames: Vec<usize> = super::map::select_frames(&seq, frames)?
        .into_iter()
        .filter(|f| match parity {
            "even" => f % 2 == 0,
            "odd" => f % 2 == 1,
            _ => true,
        })
        .step_by(every)
        .collect();
    let mut set = Set {
        desc: Vec::new(),
        obj: Vec::new(),
        frames: 0,
    };
    let mut scratch = Vec::new();
    for frame in frames {
        // One label per point, checked by the reader.
        let fr = seq.read_frame(frame)?;
        let Some(labels) = fr.labels else {
            continue;
        };
        let points = fr.points;
        set.frames += 1;
        let view = seg
            .segment(&points, None)
            .with_context(|| format!("segmenting '{}'", seq.scan_path(frame).display()))?;
        let mut pts: Vec<&[oneshot::cloud::Point]> = Vec::new();
        for s in view.iter() {
            let Some((inst, _, purity)) = majority_instance(&labels, s.indices, &mut scratch)
            else {
                continue;
            };
            if purity < min_purity || !s.points.iter().any(|p| p.is_finite()) {
                continue;
            }
            set.obj.push(inst as u32);
            match d {
                Describer::Eigen => set.desc.extend_from_slice(&eigen(&s.info.features)),
                Describer::Onnx(_) => pts.push(s.points),
            }
        }
        if let Describer::Onnx(m) = d {
            let at = set.desc.len();
            set.desc.resize(at + pts.len() * dim, 0.0);
            m.describe(&pts, &mut set.desc[at..])?;
        }
    }
    Ok(set)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.every == 0 {
        bail!("--every must be >= 1");
    }
    let mut seg = super::map::build_segmenter(&args.sensor, args.source_sensor.as_deref())?;
    if let Some(fused) = args.fused.clone() {
        return run_fused(&args, &fused, &mut seg);
    }
    let model = args.model.clone().unwrap_or_default();
    let (mut d, dim, model_id, sha) = if model == "eigen" {
        (Describer::Eigen, EIGEN_DIM, "eigen".to_string(), None)
    } else {
        let m = OnnxDescriber::load(&OnnxConfig {
            model_path: PathBuf::from(&model),
            library_path: args.ort_library.clone(),
            ..OnnxConfig::default()
        })?;
        let (dim, id, sha) = (
            m.dim(),
            m.model_id().to_string(),
            m.model_sha256().to_string(),
        );
        (Describer::Onnx(Box::new(m)), dim, id, Some(sha))
    };
    let t0 = std::time::Instant::now();
    let mut map = collect(
        &args.map,
        &args.map_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        &mut seg,
        &mut d,
        dim,
    )?;
    let mut query = collect(
        &args.query,
        &args.query_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        &mut seg,
        &mut d,
        dim,
    )?;
    if map.obj.is_empty() || query.obj.is_empty() {
        bail!(
            "no labelled segment in the map ({}) or the query ({})",
            map.obj.len(),
            query.obj.len()
        );
    }
    if matches!(d, Describer::Eigen) {
        // Standardise each feature with the map's mean and deviation.
        for k in 0..EIGEN_DIM {
            let n = map.obj.len() as f64;
            let mean = map
                .desc
                .iter()
                .skip(k)
                .step_by(EIGEN_DIM)
                .map(|&v| v as f64)
                .sum::<f64>()
                / n;
            let var = map
                .desc
                .iter()
                .skip(k)
                .step_by(EIGEN_DIM)
                .map(|&v| (v as f64 - mean).powi(2))
                .sum::<f64>()
                / n;
            let sd = var.sqrt().max(1e-9);
            for set in [&mut map, &mut query] {
                for v in set.desc.iter_mut().skip(k).step_by(EIGEN_DIM) {
                    *v = ((*v as f64 - mean) / sd) as f32;
                }
            }
        }
    }
    let r = evaluate(&map.desc, &map.obj, &query.desc, &query.obj, dim, 1000);
    let report = serde_json::json!({
        "map": args.map.display().to_string(),
        "query": args.query.display().to_string(),
        "model": model,
        "model_id": model_id,
        "model_sha256": sha,
        "sensor": seg.sensor().name,
        "frames": args.frames,
        "map_frames": args.map_frames,
        "query_frames": args.query_frames,
        "every": args.every,
        "min_purity": args.min_purity,
        "map_frames_used": map.frames,
        "query_frames_used": query.frames,
        "elapsed_s": t0.elapsed().as_secs_f64(),
        "retrieval": r,
        "auc": r.auc,
        "top10_retrieval": r.top10_retrieval,
    });
    let dir = oneshot::io::AtomicDir::new(&args.out)?;
    oneshot::io::write_atomic(
        &dir.path().join("report.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    dir.commit()?;
    println!(
        "{}: auc {:.4}, top10_retrieval {:.4}, top1 {:.4} ({} map / {} query segments, {} matchable) -> {}",
        model_id,
        r.auc,
        r.top10_retrieval,
        r.top1_retrieval,
        r.map_segments,
        r.query_segments,
        r.queries_with_match,
        args.out.display()
    );
    Ok(())
}

/// The in-view segments of the selected frames: object ids, points, patches.
struct ViewSet {
    obj: Vec<u32>,
    points: Vec<Vec<oneshot::cloud::Point>>,
    patches: Vec<u8>,
    frames: usize,
    segments: usize,
}

#[allow(clippy::too_many_arguments)]
fn collect_in_view(
    dir: &Path,
    parity: &str,
    frames: Option<&str>,
    every: usize,
    min_purity: f32,
    patch_size: usize,
    seg: &mut Segmenter,
) -> anyhow::Result<ViewSet> {
    let seq = Sequence::open(dir)?;
    let ex = super::dataset::extractor_for(
        &seq,
        PatchConfig {
            size: patch_size,
            ..PatchConfig::default()
        },
    )?;
    let frames: Vec<usize> = super::map::select_frames(&seq, frames)?
        .into_iter()
        .filter(|f| match parity {
            "even" => f % 2 == 0,
            "odd" => f % 2 == 1,
            _ => true,
        })
        .step_by(every)
        .collect();
    let mut set = ViewSet {
        obj: Vec::new(),
        points: Vec::new(),
        patches: Vec::new(),
        frames: 0,
        segments: 0,
    };
    let mut scratch = Vec::new();
    let mut patch = vec![0u8; ex.patch_len()];
    for frame in frames {
        let fr = seq.read_frame(frame)?;
        let Some(labels) = fr.labels else {
            continue;
        };
        let Some(image) = seq.read_image(frame)? else {
            continue;
        };
        set.frames += 1;
        let view = seg
            .segment(&fr.points, None)
            .with_context(|| format!("segmenting '{}'", seq.scan_path(frame).display()))?;
        for s in view.iter() {
            let Some((inst, _, purity)) = majority_instance(&labels, s.indices, &mut scratch)
            else {
                continue;
            };
            if purity < min_purity || !s.points.iter().any(|p| p.is_finite()) {
                continue;
            }
            set.segments += 1;
            if ex.extract(&image, s.points, &mut patch)?.is_none() {
                continue;
            }
            set.obj.push(inst as u32);
            set.points.push(s.points.to_vec());
            set.patches.extend_from_slice(&patch);
        }
    }
    Ok(set)
}

fn run_fused(args: &Args, fused: &Path, seg: &mut Segmenter) -> anyhow::Result<()> {
    let dir = fused.parent().unwrap_or(Path::new("."));
    let paths = [
        ("fused", fused.to_path_buf()),
        (
            "lidar",
            args.lidar_model
                .clone()
                .unwrap_or_else(|| dir.join("lidar.onnx")),
        ),
        (
            "vision",
            args.vision_model
                .clone()
                .unwrap_or_else(|| dir.join("vision.onnx")),
        ),
    ];
    let mut models = Vec::new();
    for (name, path) in &paths {
        let m = FusedDescriber::load(&OnnxConfig {
            model_path: path.clone(),
            library_path: args.ort_library.clone(),
            ..OnnxConfig::default()
        })
        .with_context(|| format!("loading the {name} model"))?;
        models.push((*name, path, m));
    }
    let size = models[0].2.patch_size();
    if let Some((name, _, m)) = models
        .iter()
        .find(|(_, _, m)| m.patch_size() != 0 && m.patch_size() != size)
    {
        bail!(
            "the {name} model takes {} px patches, the fused one {size}",
            m.patch_size()
        );
    }
    let t0 = std::time::Instant::now();
    let map = collect_in_view(
        &args.map,
        &args.map_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        size,
        seg,
    )?;
    let query = collect_in_view(
        &args.query,
        &args.query_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        size,
        seg,
    )?;
    if map.obj.is_empty() || query.obj.is_empty() {
        bail!(
            "no labelled segment in the camera's view in the map ({}) or the query ({})",
            map.obj.len(),
            query.obj.len()
        );
    }
    let mut report = serde_json::json!({
        "map": args.map.display().to_string(),
        "query": args.query.display().to_string(),
        "sensor": seg.sensor().name,
        "frames": args.frames,
        "map_frames": args.map_frames,
        "query_frames": args.query_frames,
        "every": args.every,
        "min_purity": args.min_purity,
        "patch_size": size,
        "map_frames_used": map.frames,
        "query_frames_used": query.frames,
        "map_segments_labelled": map.segments,
        "query_segments_labelled": query.segments,
        "map_segments_in_view": map.obj.len(),
        "query_segments_in_view": query.obj.len(),
    });
    let mut line = Vec::new();
    for (name, path, m) in &mut models {
        let dim = m.dim();
        let mut describe = |set: &ViewSet| -> anyhow::Result<Vec<f32>> {
            let refs: Vec<&[oneshot::cloud::Point]> = set.points.iter().map(|p| &p[..]).collect();
            let mut out = vec![0.0; refs.len() * dim];
            m.describe(&refs, &set.patches, &mut out)?;
            Ok(out)
        };
        let dm = describe(&map)?;
        let dq = describe(&query)?;
        let r = evaluate(&dm, &map.obj, &dq, &query.obj, dim, 1000);
        line.push(format!(
            "{name} ({}): auc {:.4}, top10 {:.4}, top1 {:.4}",
            m.model_id(),
            r.auc,
            r.top10_retrieval,
            r.top1_retrieval
        ));
        report[*name] = serde_json::json!({
            "model": path.display().to_string(),
            "model_id": m.model_id(),
            "model_sha256": m.model_sha256(),
            "auc": r.auc,
            "top10_retrieval": r.top10_retrieval,
            "top1_retrieval": r.top1_retrieval,
            "retrieval": r,
        });
    }
    let ratio = report["fused"]["auc"].as_f64().unwrap_or(0.0)
        / report["lidar"]["auc"].as_f64().unwrap_or(f64::NAN);
    report["fused_over_lidar_auc"] = serde_json::json!(ratio);
    report["elapsed_s"] = serde_json::json!(t0.elapsed().as_secs_f64());
    let out = oneshot::io::AtomicDir::new(&args.out)?;
    oneshot::io::write_atomic(
        &out.path().join("report.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    out.commit()?;
    println!(
        "{} ({} map / {} query segments in view); fused/lidar auc {:.3} -> {}",
        line.join("; "),
        map.obj.len(),
        query.obj.len(),
        ratio,
        args.out.display()
    );
    Ok(())
}
