//! `oneshot eval segmentation`: depth clustering and the Euclidean baseline scored
//! against SemanticKITTI instance labels on a KITTI-layout sequence.

use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::eval::segmentation::{GROUND_SEGMENT, NO_SEGMENT, Scores, score_scan, view_ids};
use oneshot::segment::{POINT_GROUND, SegmentationConfig, Segmenter, euclidean};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sequence folder (KITTI layout: velodyne/, labels/).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Sensor table of the segmenter (vlp16, hdl32, hdl64, hdl64-16, os0-32, ...).
    #[arg(long, default_value = "hdl64")]
    pub sensor: String,
    /// Table the clouds were recorded with, when it differs (default: hdl64 for
    /// hdl64-16, else the same as --sensor).
    #[arg(long)]
    pub source_sensor: Option<String>,
    /// Frames: `A..B` (inclusive) or a list `0,2,4`; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Segmentation config (JSON; missing keys take defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Ring recovery for unordered clouds: `table` (nearest beam of the table, elevation
    /// from the origin), `kitti-hdl64` (KITTI's HDL-64E model, see
    /// `segment::KITTI_HDL64_RING_ORIGIN_Z_M`), or `auto`: `kitti-hdl64` when the clouds'
    /// table is `hdl64` and the config sets no recovery model, else `table`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "table", "kitti-hdl64"])]
    pub ring_model: String,
    /// Euclidean baseline tolerance.
    #[arg(long, default_value_t = 0.5)]
    pub euclid_tolerance_m: f32,
    /// Objects with fewer points (among those the segmenter sees) are not scored.
    #[arg(long, default_value_t = 30)]
    pub min_object_points: usize,
    /// Report folder (report.json).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (sensor, source) = super::map::sensor_tables(&args.sensor, args.source_sensor.as_deref())?;
    let cfg = match &args.config {
        Some(p) => super::map::read_segmentation(p)?,
        None => SegmentationConfig::default(),
    };
    let cloud_table = source.as_ref().unwrap_or(&sensor);
    let cfg = match args.ring_model.as_str() {
        "kitti-hdl64" => Segmenter::with_kitti_hdl64_rings(cfg),
        "auto" => super::map::auto_rings(cloud_table, cfg),
        _ => cfg,
    };
    let seq = Sequence::open(&args.dataset)?;
    let frames = super::map::select_frames(&seq, args.frames.as_deref())?;
    let mut seg = Segmenter::new(&sensor, cfg.clone())?;
    seg.set_source_sensor(source.as_ref())?;
    let mut ours = Scores::default();
    let mut base = Scores::default();
    let mut skipped_no_labels = 0usize;
    let mut seg_time_s = Vec::new();
    let mut counters_sum = serde_json::Map::new();
    let bar = indicatif::ProgressBar::new(frames.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} scans {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for &frame in &frames {
        let Some(labels) = seq.read_labels(frame)? else {
            skipped_no_labels += 1;
            continue;
        };
        let points = seq.read_scan(frame)?;
        if labels.len() != points.len() {
            bail!(
                "'{}': {} labels for {} points in '{}'",
                seq.labels_path(frame).display(),
                labels.len(),
                points.len(),
                seq.scan_path(frame).display()
            );
        }
        let t0 = Instant::now();
        let view = seg
            .segment(&points, None)
            .with_context(|| format!("segmenting '{}'", seq.scan_path(frame).display()))?;
        seg_time_s.push(t0.elapsed().as_secs_f64());
        let (used, labels_ours) = view_ids(&view);
        score_scan(
            &labels,
            &used,
            &labels_ours,
            view.len(),
            args.min_object_points,
            &mut ours,
        );
        if let serde_json::Value::Object(m) = serde_json::to_value(view.counters)? {
            for (k, v) in m {
                let add = v.as_u64().unwrap_or(0);
                let e = counters_sum
                    .entry(k)
                    .or_insert(serde_json::Value::from(0u64));
                *e = serde_json::Value::from(e.as_u64().unwrap_or(0) + add);
            }
        }
        // Baseline on the same points the segmenter used, minus its ground.
        let non_ground: Vec<bool> = (0..points.len())
            .map(|i| used[i] && view.point_segments()[i] != POINT_GROUND)
            .collect();
        let (bl, nb) = euclidean::cluster(
            &points,
            &non_ground,
            args.euclid_tolerance_m,
            cfg.min_points,
            cfg.max_points,
        );
        let bl: Vec<u32> = bl
            .into_iter()
            .zip(&labels_ours)
            .map(|(l, &o)| match (l, o) {
                (_, GROUND_SEGMENT) => GROUND_SEGMENT,
                (euclidean::NONE, _) => NO_SEGMENT,
                (l, _) => l,
            })
            .collect();
        score_scan(&labels, &used, &bl, nb, args.min_object_points, &mut base);
        let s = ours.summary();
        bar.set_message(format!(
            "frame {frame}: {} segments (baseline {nb}); running purity {:.3} completeness {:.3}",
            view.len(),
            s.purity_mean,
            s.completeness_mean
        ));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if ours.scans == 0 {
        bail!(
            "no frame with labels in '{}' ({} frames looked at)",
            args.dataset.display(),
            frames.len()
        );
    }
    seg_time_s.sort_by(f64::total_cmp);
    let so = ours.summary();
    let sb = base.summary();
    let report = serde_json::json!({
        "dataset": args.dataset.display().to_string(),
        "sensor": sensor.name,
        "source_sensor": source.as_ref().map(|s| s.name.clone()),
        "frames_evaluated": ours.scans,
        "frames_skipped_no_labels": skipped_no_labels,
        "min_object_points": args.min_object_points,
        "purity_mean": so.purity_mean,
        "completeness_mean": so.completeness_mean,
        "segments_per_scan": so.segments_per_scan,
        "objects": so.objects,
        "segments_scored": so.segments_scored,
        "per_class": so.per_class,
        "segment_time_median_s": seg_time_s[seg_time_s.len() / 2],
        "counters_sum": counters_sum,
        "config": cfg,
        "baseline": {
            "method": "euclidean clustering of the same non-ground points",
            "tolerance_m": args.euclid_tolerance_m,
            "purity_mean": sb.purity_mean,
            "completeness_mean": sb.completeness_mean,
            "segments_per_scan": sb.segments_per_scan,
            "objects": sb.objects,
            "segments_scored": sb.segments_scored,
            "per_class": sb.per_class,
        },
    });
    let path = args.out.join("report.json");
    oneshot::io::write_atomic(&path, serde_json::to_string_pretty(&report)?.as_bytes())?;
    println!(
        "segmentation: purity {:.3} completeness {:.3} segments/scan {:.1} | baseline purity {:.3} completeness {:.3} segments/scan {:.1} → {}",
        so.purity_mean,
        so.completeness_mean,
        so.segments_per_scan,
        sb.purity_mean,
        sb.completeness_mean,
        sb.segments_per_scan,
        path.display()
    );
    Ok(())
}
