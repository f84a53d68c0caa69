//! `oneshot eval descriptors`: the retrieval protocol (`describe::retrieval`) for a learned
//! descriptor (`.onnx`) or the eigenvalue baseline (`eigen`: the localizer's
//! `describe::EigenDescriber`, `eigen-v1`) on labelled sequences, with a per-query
//! breakdown (class, size, map views, same physical place) in `report.json`.
//!
//! Ground truth: the segments' majority instance labels (`--truth labels`, the default),
//! or, for sequences without labels (the KITTI 05 revisit), SegMap's criterion
//! (`--truth hull`: overlap of the segments' convex hulls in the world frame, from the
//! sequence poses; `describe::overlap`).

use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::describe::dataset::majority_instance;
use oneshot::describe::fused::FusedDescriber;
use oneshot::describe::onnx::{OnnxConfig, OnnxDescriber};
use oneshot::describe::overlap::{Footprint, hull_objects};
use oneshot::describe::patch::PatchConfig;
use oneshot::describe::retrieval::{evaluate, nearest};
use oneshot::describe::{SegmentDescriber, context, intensity};
use oneshot::segment::Segmenter;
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
    /// An `.onnx` model, or `eigen` (the localizer's `eigen-v1` describer, as it is);
    /// either with `+int` (or `+int:FULL_SCALE`) appended: the returns' intensity after
    /// its descriptor (`describe::intensity`), and then with `+ctx` the segment's scan
    /// context (`describe::context`), and then with `+pool` the neighbours' pooled rows
    /// (`describe::pool`), as the localizer's describers of that name.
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
    /// Ground truth.
    #[command(flatten)]
    pub truth: super::dataset::TruthArgs,
    /// Diagnostics: a map segment of the query's object counts as the same place when
    /// their world-frame centroids are within this distance (metres).
    #[arg(long, default_value_t = 3.0)]
    pub near_m: f32,
    /// ONNX Runtime library (default: ORT_DYLIB_PATH).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
    /// Report folder (report.json).
    #[arg(long)]
    pub out: PathBuf,
}

enum Describer {
    /// The localizer's eigenvalue describer (`eigen-v1`), run on whole frames.
    Eigen(oneshot::describe::EigenDescriber),
    Onnx(Box<OnnxDescriber>),
    /// The localizer's whole describer of the name (any `+pool` model: the pooling needs
    /// every segment's row), run on whole frames.
    Whole(Box<dyn SegmentDescriber>),
}

/// The labelled segments of the selected frames: descriptors, object ids, and what the
/// breakdown of the report needs (class, points, world-frame centroid).
struct Set {
    desc: Vec<f32>,
    obj: Vec<u32>,
    class: Vec<u32>,
    points: Vec<u32>,
    /// World-frame centroid (sequence poses; NaN without poses).
    centroid_world_m: Vec<[f32; 3]>,
    /// `--truth hull`: each segment's frame and world-frame footprint.
    frame: Vec<usize>,
    footprint: Vec<Option<Footprint>>,
    frames: usize,
    /// Each segment's scan context (`describe::context`, `context::DIM` values), only
    /// for `--model ...+ctx`.
    ctx: Vec<f32>,
    /// Each segment's intensity (`describe::intensity`, `intensity::DIM` values), only
    /// for `--model ...+int`.
    int: Vec<f32>,
}

#[allow(clippy::too_many_arguments)]
fn collect(
    dir: &Path,
    parity: &str,
    frames: Option<&str>,
    every: usize,
    min_purity: f32,
    truth: &super::dataset::TruthArgs,
    seg: &mut Segmenter,
    d: &mut Describer,
    dim: usize,
    with_context: bool,
    intensity_full_scale: Option<intensity::FullScale>,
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
        class: Vec::new(),
        points: Vec::new(),
        centroid_world_m: Vec::new(),
        frame: Vec::new(),
        footprint: Vec::new(),
        frames: 0,
        ctx: Vec::new(),
        int: Vec::new(),
    };
    let mut scratch = Vec::new();
    let mut frame_desc = Vec::new();
    let mut frame_ctx = Vec::new();
    let mut ctx_scratch = context::ContextScratch::default();
    for frame in frames {
        // One label per point, checked by the reader.
        let fr = seq.read_frame(frame)?;
        let hull_margin_m = truth.hull_margin_m();
        let labels = match (fr.labels, hull_margin_m) {
            (Some(l), None) => Some(l),
            (None, None) => continue,
            (_, Some(_)) => None,
        };
        let points = fr.points;
        set.frames += 1;
        let t_world_lidar = truth.pose(&seq, frame)?;
        let view = seg
            .segment(&points, None)
            .with_context(|| format!("segmenting '{}'", seq.scan_path(frame).display()))?;
        match d {
            Describer::Eigen(e) => {
                frame_desc.resize(view.len() * dim, 0.0);
                e.describe(&view, &mut frame_desc)?;
            }
            Describer::Whole(w) => {
                frame_desc.resize(view.len() * dim, 0.0);
                w.describe(&view, &mut frame_desc)?;
            }
            Describer::Onnx(_) => {}
        }
        if with_context {
            frame_ctx.resize(view.len() * context::DIM, 0.0);
            context::scan_contexts(&view, &mut ctx_scratch, &mut frame_ctx)?;
        }
        let scan_full_scale = intensity_full_scale.map(|f| f.of_scan(&view));
        let mut pts: Vec<&[oneshot::cloud::Point]> = Vec::new();
        for (i, s) in view.iter().enumerate() {
            if !s.points.iter().any(|p| p.is_finite()) {
                continue;
            }
            let (inst, class) = match (&labels, hull_margin_m, t_world_lidar) {
                (Some(labels), _, _) => {
                    let Some((inst, class, purity)) =
                        majority_instance(labels, s.indices, &mut scratch)
                    else {
                        continue;
                    };
                    if purity < min_purity {
                        continue;
                    }
                    (inst as u32, class as u32)
                }
                // Object ids come from the footprints once both sets are in; no class.
                (None, Some(margin_m), Some(t)) => {
                    set.footprint
                        .push(Footprint::of_segment(&t, s.points, margin_m));
                    set.frame.push(frame);
                    (0, 0)
                }
                _ => continue,
            };
            if with_context {
                set.ctx
                    .extend_from_slice(&frame_ctx[i * context::DIM..(i + 1) * context::DIM]);
            }
            if let Some(full_scale) = scan_full_scale {
                let mut row = [0f32; intensity::DIM];
                intensity::intensity_of(s.points, full_scale, &mut row);
                set.int.extend_from_slice(&row);
            }
            set.obj.push(inst);
            set.class.push(class);
            set.points.push(s.points.len() as u32);
            let c = s.info.centroid;
            set.centroid_world_m.push(match t_world_lidar {
                Some(t) => {
                    let w = t * nalgebra::Point3::new(c[0] as f64, c[1] as f64, c[2] as f64);
                    [w.x as f32, w.y as f32, w.z as f32]
                }
                None => [f32::NAN; 3],
            });
            match d {
                Describer::Eigen(_) | Describer::Whole(_) => set
                    .desc
                    .extend_from_slice(&frame_desc[i * dim..(i + 1) * dim]),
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
    let parsed = oneshot::describe::parse_model_name(&model)?;
    // `+pool`: the whole describer chain describes every segment of a frame; otherwise
    // the intensity and the context are added to the kept segments' rows below.
    let (inner, with_context, intensity_full_scale) = if parsed.pool {
        (parsed.inner.to_string(), false, None)
    } else {
        (parsed.inner.to_string(), parsed.context, parsed.intensity)
    };
    let (mut d, dim, model_id, sha) = if parsed.pool {
        let w = oneshot::describe::by_parsed_name(&parsed, args.ort_library.clone())?;
        let (dim, id, sha) = (w.dim(), w.model_id().to_string(), w.model_sha256());
        (Describer::Whole(w), dim, id, sha)
    } else if inner == "eigen" || inner == oneshot::describe::eigen::MODEL_ID {
        let e = oneshot::describe::EigenDescriber::new();
        let (dim, id, sha) = (e.dim(), e.model_id().to_string(), e.model_sha256());
        (Describer::Eigen(e), dim, id, sha)
    } else {
        let m = OnnxDescriber::load(&OnnxConfig {
            model_path: PathBuf::from(&inner),
            library_path: args.ort_library.clone(),
            ..OnnxConfig::default()
        })?;
        let (dim, id, sha) = (
            m.dim(),
            m.model_id().to_string(),
            SegmentDescriber::model_sha256(&m),
        );
        (Describer::Onnx(Box::new(m)), dim, id, sha)
    };
    let t0 = std::time::Instant::now();
    let hull_margin_m = args.truth.hull_margin_m();
    let mut map = collect(
        &args.map,
        &args.map_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        &args.truth,
        &mut seg,
        &mut d,
        dim,
        with_context,
        intensity_full_scale,
    )?;
    let mut query = collect(
        &args.query,
        &args.query_frames,
        args.frames.as_deref(),
        args.every,
        args.min_purity,
        &args.truth,
        &mut seg,
        &mut d,
        dim,
        with_context,
        intensity_full_scale,
    )?;
    // `+int`: the model id and SHA-256 the localizer's `IntensityDescriber` gives, and its
    // rows (the inner descriptor, then the intensity).
    let (dim, model_id, sha) = if intensity_full_scale.is_some() {
        for set in [&mut map, &mut query] {
            set.desc = set
                .desc
                .chunks_exact(dim)
                .zip(set.int.chunks_exact(intensity::DIM))
                .flat_map(|(row, int)| row.iter().chain(int).copied())
                .collect();
        }
        let id = format!("{model_id}+{}", intensity::INTENSITY_ID);
        (dim + intensity::DIM, id, intensity::sha256_of(&sha))
    } else {
        (dim, model_id, sha)
    };
    // `+ctx`: the model id and SHA-256 the localizer's `ContextDescriber` gives, and its
    // rows (the inner descriptor, then the context).
    let (dim, model_id, sha) = if with_context {
        for set in [&mut map, &mut query] {
            set.desc = set
                .desc
                .chunks_exact(dim)
                .zip(set.ctx.chunks_exact(context::DIM))
                .flat_map(|(row, ctx)| row.iter().chain(ctx).copied())
                .collect();
        }
        let id = format!("{model_id}+{}", context::CONTEXT_ID);
        (dim + context::DIM, id, context::sha256_of(&sha))
    } else {
        (dim, model_id, sha)
    };
    if hull_margin_m.is_some() {
        hull_truth(&mut map, &mut query, args.truth.hull_min_iou);
    }
    if map.obj.is_empty() || query.obj.is_empty() {
        bail!(
            "no labelled segment in the map ({}) or the query ({})",
            map.obj.len(),
            query.obj.len()
        );
    }
    let r = evaluate(&map.desc, &map.obj, &query.desc, &query.obj, dim, 1000);
    let report = serde_json::json!({
        "map": args.map.display().to_string(),
        "query": args.query.display().to_string(),
        "model": model,
        "model_id": model_id,
        "model_sha256": oneshot::describe::hex(&sha),
        "sensor": seg.sensor().name,
        "frames": args.frames,
        "map_frames": args.map_frames,
        "query_frames": args.query_frames,
        "every": args.every,
        "min_purity": args.min_purity,
        "truth": args.truth.truth,
        "hull_margin_m": hull_margin_m,
        "hull_min_iou": hull_margin_m.map(|_| args.truth.hull_min_iou),
        "map_frames_used": map.frames,
        "query_frames_used": query.frames,
        "elapsed_s": t0.elapsed().as_secs_f64(),
        "retrieval": r,
        "auc": r.auc,
        "top10_retrieval": r.top10_retrieval,
        "top1_retrieval": r.top1_retrieval,
        "breakdown": breakdown(&map, &query, dim, args.near_m),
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

/// `--truth hull`: object ids of both sets from their footprints (`hull_objects` over the
/// map's and the query's segments together; a query frame is never the map's frame of the
/// same number, so a sequence's frame in both sets still links). A segment left alone is
/// an object of its own: a query with no map segment of its object is not matchable.
fn hull_truth(map: &mut Set, query: &mut Set, min_iou: f64) {
    let offset = map.frame.iter().copied().max().map_or(0, |m| m + 1);
    let frames: Vec<usize> = map
        .frame
        .iter()
        .copied()
        .chain(query.frame.iter().map(|&f| f + offset))
        .collect();
    let footprints: Vec<Option<&Footprint>> = map
        .footprint
        .iter()
        .chain(&query.footprint)
        .map(Option::as_ref)
        .collect();
    let ids = hull_objects(&frames, &footprints, min_iou);
    let (m, q) = ids.split_at(map.obj.len());
    map.obj.copy_from_slice(m);
    query.obj.copy_from_slice(q);
}

/// Per-query diagnostics of the retrieval: hits by class, segment size and number of map
/// views of the object, and whether the top-10 hits of the query's object are the same
/// physical place (world-frame centroids within `near_m`). The protocol's figures
/// (`auc`, `top10_retrieval`) count any map segment of the object as a true match.
fn breakdown(map: &Set, query: &Set, dim: usize, near_m: f32) -> serde_json::Value {
    use std::collections::BTreeMap;
    let top = nearest(&map.desc, &query.desc, dim, 10);
    let k = if query.obj.is_empty() {
        0
    } else {
        top.len() / query.obj.len()
    };
    let mut views: BTreeMap<u32, u32> = BTreeMap::new();
    for &o in &map.obj {
        *views.entry(o).or_default() += 1;
    }
    let dist = |a: [f32; 3], b: [f32; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    #[derive(Default)]
    struct Tally {
        queries: u64,
        hit1: u64,
        hit10: u64,
    }
    impl Tally {
        fn add(&mut self, h1: bool, h10: bool) {
            self.queries += 1;
            self.hit1 += u64::from(h1);
            self.hit10 += u64::from(h10);
        }
        fn json(&self) -> serde_json::Value {
            let s = |h: u64| h as f64 / self.queries.max(1) as f64;
            serde_json::json!({"queries": self.queries, "top1": s(self.hit1), "top10": s(self.hit10)})
        }
    }
    let points_bin = |n: u32| match n {
        0..50 => "<50",
        50..100 => "50-99",
        100..200 => "100-199",
        200..500 => "200-499",
        500..1000 => "500-999",
        _ => ">=1000",
    };
    let views_bin = |n: u32| match n {
        1 => "1",
        2..5 => "2-4",
        5..20 => "5-19",
        20..100 => "20-99",
        _ => ">=100",
    };
    let mut by_class: BTreeMap<u32, Tally> = BTreeMap::new();
    let mut by_points: BTreeMap<&str, Tally> = BTreeMap::new();
    let mut by_views: BTreeMap<&str, Tally> = BTreeMap::new();
    let (mut near_q, mut near_hit10, mut near_any10) = (0u64, 0u64, 0u64);
    let (mut obj_hits, mut obj_hits_far) = (0u64, 0u64);
    let mut nearest_true_m: Vec<f32> = Vec::new();
    for (qi, &qo) in query.obj.iter().enumerate() {
        let Some(&nv) = views.get(&qo) else {
            continue;
        };
        let qc = query.centroid_world_m[qi];
        let row = &top[qi * k..(qi + 1) * k];
        let h1 = row.first().is_some_and(|&m| map.obj[m] == qo);
        let h10 = row.iter().any(|&m| map.obj[m] == qo);
        by_class.entry(query.class[qi]).or_default().add(h1, h10);
        by_points
            .entry(points_bin(query.points[qi]))
            .or_default()
            .add(h1, h10);
        by_views.entry(views_bin(nv)).or_default().add(h1, h10);
        // Same physical place.
        let d_true = map
            .obj
            .iter()
            .zip(&map.centroid_world_m)
            .filter(|(o, _)| **o == qo)
            .map(|(_, c)| dist(qc, *c))
            .fold(f32::INFINITY, f32::min);
        if d_true.is_finite() {
            nearest_true_m.push(d_true);
        }
        for &m in row {
            if map.obj[m] == qo {
                obj_hits += 1;
                // NaN (no poses) counts as far.
                let near = dist(qc, map.centroid_world_m[m]) <= near_m;
                obj_hits_far += u64::from(!near);
            }
        }
        if d_true <= near_m {
            near_q += 1;
            near_hit10 += u64::from(
                row.iter()
                    .any(|&m| map.obj[m] == qo && dist(qc, map.centroid_world_m[m]) <= near_m),
            );
            near_any10 += u64::from(h10);
        }
    }
    nearest_true_m.sort_unstable_by(f32::total_cmp);
    let quantile = |q: f64| {
        nearest_true_m
            .get(((nearest_true_m.len() as f64 - 1.0) * q).round().max(0.0) as usize)
            .copied()
    };
    let share = |a: u64, b: u64| a as f64 / b.max(1) as f64;
    serde_json::json!({
        "by_class": by_class.iter().map(|(c, t)| (c.to_string(), t.json())).collect::<serde_json::Map<_, _>>(),
        "by_points": by_points.iter().map(|(c, t)| (c.to_string(), t.json())).collect::<serde_json::Map<_, _>>(),
        "by_map_views_of_object": by_views.iter().map(|(c, t)| (c.to_string(), t.json())).collect::<serde_json::Map<_, _>>(),
        "same_place": {
            "near_m": near_m,
            "queries_with_near_match": near_q,
            "top10_same_place": share(near_hit10, near_q),
            "top10_retrieval_of_those": share(near_any10, near_q),
            "object_hits_in_top10": obj_hits,
            "object_hits_farther_than_near_m": share(obj_hits_far, obj_hits),
            "nearest_true_match_m_p50": quantile(0.5),
            "nearest_true_match_m_p90": quantile(0.9),
        },
    })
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
