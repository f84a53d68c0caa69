//! `oneshot eval localization --gt SEQ_DIR --results R.jsonl --out REPORT_DIR`

use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::eval::localization::{self, LocalizationEvalConfig, LocalizationReport};
use oneshot::eval::plot::{self, Histogram, LinePlot, Series};
use oneshot::eval::results;
use std::path::{Path, PathBuf};

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Ground truth: a KITTI-layout sequence folder (poses.txt and calib.txt) whose frames
    /// the results refer to.
    #[arg(long, value_name = "SEQ_DIR")]
    pub gt: PathBuf,
    /// The localizer's results, JSON Lines, one record per query scan.
    #[arg(long, value_name = "R.jsonl")]
    pub results: PathBuf,
    /// Folder for report.json and the plots (created; other files in it are kept).
    #[arg(long, value_name = "REPORT_DIR")]
    pub out: PathBuf,
    /// Largest translation error of a correct localization, metres.
    #[arg(long, default_value_t = 2.0)]
    pub max_translation_m: f64,
    /// Largest rotation error of a correct localization, degrees.
    #[arg(long, default_value_t = 5.0)]
    pub max_rotation_deg: f64,
    /// Spacing of the wake-up curve's distance grid, metres.
    #[arg(long, default_value_t = 0.5)]
    pub wakeup_step_m: f64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = LocalizationEvalConfig {
        max_translation_m: args.max_translation_m,
        max_rotation_deg: args.max_rotation_deg,
        wakeup_step_m: args.wakeup_step_m,
        ..Default::default()
    };
    let seq = Sequence::open(&args.gt)
        .with_context(|| format!("cannot open ground truth '{}'", args.gt.display()))?;
    if seq.pose_count() == 0 {
        bail!(
            "ground truth '{}' has no poses (poses.txt missing or empty)",
            args.gt.display()
        );
    }
    let stream = results::read_results(&args.results)?;
    let report = localization::evaluate(&stream, seq.poses(), &config)
        .with_context(|| format!("evaluating '{}'", args.results.display()))?;
    let scored = localization::score(&stream, seq.poses(), &config)?;

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create report folder '{}'", args.out.display()))?;
    let plots = write_plots(&args.out, &report, &scored)?;

    let mut json = serde_json::to_value(&report).context("serialising the report")?;
    if let Some(obj) = json.as_object_mut() {
        obj.insert(
            "inputs".into(),
            serde_json::json!({
                "gt": args.gt.display().to_string(),
                "results": args.results.display().to_string(),
            }),
        );
        obj.insert(
            "plots".into(),
            serde_json::json!(
                plots
                    .iter()
                    .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .collect::<Vec<_>>()
            ),
        );
    }
    let text = serde_json::to_string_pretty(&json).context("serialising the report")?;
    let report_path = args.out.join("report.json");
    oneshot::io::write_atomic(&report_path, format!("{text}\n").as_bytes())?;

    print!("{}", localization::summary(&report));
    println!("report: {}", report_path.display());
    for p in &plots {
        println!("plot: {}", p.display());
    }
    Ok(())
}

fn write_plots(
    out: &Path,
    report: &LocalizationReport,
    scored: &[localization::ScoredResult],
) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();

    let pr = out.join("pr_curve.png");
    let pr_plot = LinePlot {
        x_range: Some((0.0, 1.0)),
        y_range: Some((0.0, 1.02)),
        series: vec![Series {
            // Markers show the individual thresholds while they are few enough to see.
            markers: report.pr_curve.len() <= 60,
            ..Series::line(
                &format!(
                    "recall@full precision {:.3}",
                    report.recall_at_full_precision
                ),
                report
                    .pr_curve
                    .iter()
                    .map(|p| (p.recall, p.precision))
                    .collect(),
            )
        }],
        ..LinePlot::new(
            "Precision-recall over confidence thresholds",
            "recall",
            "precision",
        )
    };
    plot::write_line_plot(&pr, &pr_plot)?;
    written.push(pr);

    let wake = out.join("wakeup_curve.png");
    let wake_plot = LinePlot {
        y_range: Some((0.0, 1.02)),
        series: vec![Series {
            step: true,
            ..Series::line(
                &format!("first scan {:.3}", report.wakeup_first_scan_fraction),
                report
                    .wakeup_curve
                    .iter()
                    .map(|w| (w.distance_m, w.probability))
                    .collect(),
            )
        }],
        ..LinePlot::new(
            "Wake-up: travelled more than d without a correct localization",
            "distance travelled d [m]",
            "P(not localized after d)",
        )
    };
    plot::write_line_plot(&wake, &wake_plot)?;
    written.push(wake);

    let t_err = localization::correct_translation_errors(scored);
    let hist = out.join("translation_error_hist.png");
    plot::write_histogram(
        &hist,
        &Histogram::new(
            &format!(
                "Translation error of correct localizations (n = {})",
                t_err.len()
            ),
            "translation error [m]",
            t_err,
            30,
        ),
    )?;
    written.push(hist);
    Ok(written)
}
