//! Localization metrics: pure functions of a results stream and the ground-truth poses.
//!
//! Definitions (the world frame of the ground truth is the map frame of the results):
//! - A result is *accepted at threshold c* when it has a pose and `confidence ≥ c`;
//!   *accepted by default* when its status is `localized`.
//! - It is *correct* when its translation error `‖t_est − t_gt‖ ≤ max_translation_m` and
//!   its rotation error `angle(R_gtᵀ·R_est) ≤ max_rotation_deg` (both inclusive, with a
//!   1e-9 allowance for rounding).
//! - `precision` = correct accepted / accepted; `recall` = correct accepted / query scans.
//! - PR curve: one point per distinct confidence among results with a pose, from the
//!   highest threshold down. `recall_at_full_precision` is the highest recall over those
//!   thresholds with no wrong accepted pose (0 when every threshold accepts a wrong one).
//! - Wake-up: from every start frame s (each result's frame), the distance travelled along
//!   the ground-truth trajectory (arc length over all ground-truth poses between the two
//!   frames) until the first correct default-accepted result at a frame ≥ s. Starts never
//!   localized are censored (infinite distance). The wake-up curve is P(D > d).
//! - Percentiles interpolate linearly between order statistics (NumPy's default); the
//!   median is the 50th percentile.

use super::results::{LocalizationResult, Status};
use nalgebra::Isometry3;
use serde::Serialize;
use std::collections::{BTreeMap, HashSet};

/// Allowance on the thresholds so that an error of exactly the threshold, computed with
/// rounding, still counts as correct.
const THRESHOLD_SLACK: f64 = 1e-9;

/// What counts as a correct localization, and how the wake-up curve is sampled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocalizationEvalConfig {
    /// Largest translation error of a correct pose, metres.
    pub max_translation_m: f64,
    /// Largest rotation error of a correct pose, degrees.
    pub max_rotation_deg: f64,
    /// Spacing of the wake-up curve's distance grid, metres.
    pub wakeup_step_m: f64,
    /// The wake-up distance reported as "localized within", metres.
    pub wakeup_within_m: f64,
}

impl Default for LocalizationEvalConfig {
    fn default() -> Self {
        LocalizationEvalConfig {
            max_translation_m: 2.0,
            max_rotation_deg: 5.0,
            wakeup_step_m: 0.5,
            wakeup_within_m: 2.5,
        }
    }
}

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LocalizationEvalError {
    /// A result refers to a frame without a ground-truth pose.
    #[error("results frame {frame} has no ground-truth pose (the sequence has {poses} poses)")]
    MissingGroundTruth {
        /// The frame.
        frame: u64,
        /// How many ground-truth poses there are.
        poses: usize,
    },
    /// Two results for the same frame.
    #[error("results frame {frame} appears more than once")]
    DuplicateFrame {
        /// The frame.
        frame: u64,
    },
    /// A configuration value is unusable.
    #[error("invalid evaluation config: {0}")]
    Config(String),
}

/// One result scored against its ground truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScoredResult {
    /// Frame of the query scan.
    pub frame: u64,
    /// The result's status.
    pub status: Status,
    /// The result's confidence.
    pub confidence: f64,
    /// Whether it carries a pose.
    pub has_pose: bool,
    /// Whether it is accepted by default (status `localized`).
    pub accepted: bool,
    /// Translation error, metres (when it has a pose).
    pub translation_error_m: Option<f64>,
    /// Rotation error, degrees (when it has a pose).
    pub rotation_error_deg: Option<f64>,
    /// Within both thresholds.
    pub correct: bool,
}

/// Mean, median and 95th percentile of an error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorStats {
    /// How many values.
    pub count: usize,
    /// Mean (null when there are none).
    pub mean: Option<f64>,
    /// Median.
    pub median: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// Largest value.
    pub max: Option<f64>,
}

/// One point of the precision–recall curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PrPoint {
    /// Confidence threshold (results with `confidence ≥ threshold` and a pose are accepted).
    pub threshold: f64,
    /// Correct accepted / accepted.
    pub precision: f64,
    /// Correct accepted / query scans.
    pub recall: f64,
    /// Accepted results.
    pub accepted: usize,
    /// Correct accepted results.
    pub correct: usize,
    /// Wrong accepted results.
    pub wrong: usize,
}

/// One point of the wake-up curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WakeupPoint {
    /// Distance travelled, metres.
    pub distance_m: f64,
    /// Share of starts that travelled more than `distance_m` without a correct localization.
    pub probability: f64,
}

/// Wake-up statistics beyond the curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WakeupStats {
    /// Number of start frames (one per result).
    pub starts: usize,
    /// Share of starts localized correctly at the first scan.
    pub first_scan_fraction: f64,
    /// The distance of `within_fraction`, metres.
    pub within_m: f64,
    /// Share of starts localized correctly within `within_m` metres.
    pub within_fraction: f64,
    /// Starts never localized correctly (censored).
    pub never_localized: usize,
    /// Starts that met a wrong default-accepted pose before their first correct one.
    pub wrong_before_correct: usize,
    /// Median wake-up distance over all starts (null when at least half are censored).
    pub median_m: Option<f64>,
    /// Largest finite wake-up distance.
    pub max_finite_m: Option<f64>,
}

/// Latency percentiles of one stage, milliseconds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatencyStats {
    /// Results that report this stage.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// Counts behind the metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Counts {
    /// Query scans (results).
    pub queries: usize,
    /// Results with a pose.
    pub with_pose: usize,
    /// Results accepted by default (status `localized`).
    pub accepted: usize,
    /// Correct default-accepted results.
    pub correct: usize,
    /// Wrong default-accepted results.
    pub wrong: usize,
    /// Results with a pose that is correct, accepted or not.
    pub correct_with_pose: usize,
    /// Results per status.
    pub by_status: BTreeMap<String, usize>,
    /// Results whose clique search stopped at its budget, unproven (of those that say;
    /// see [`crate::eval::results::Verification`]).
    pub clique_unproven: usize,
}

/// The whole evaluation; serialised as `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocalizationReport {
    /// Highest recall over confidence thresholds with no wrong accepted pose.
    pub recall_at_full_precision: f64,
    /// The threshold achieving it (null when none has full precision).
    pub recall_at_full_precision_threshold: Option<f64>,
    /// Precision by status (null when nothing is accepted).
    pub precision: Option<f64>,
    /// Recall by status.
    pub recall: f64,
    /// The PR curve, highest threshold first.
    pub pr_curve: Vec<PrPoint>,
    /// Translation error of correct default-accepted results, metres.
    pub translation_error_m: ErrorStats,
    /// Rotation error of correct default-accepted results, degrees.
    pub rotation_error_deg: ErrorStats,
    /// Share of starts localized correctly at the first scan.
    pub wakeup_first_scan_fraction: f64,
    /// P(travelled > d unlocalized) over a distance grid.
    pub wakeup_curve: Vec<WakeupPoint>,
    /// Further wake-up statistics.
    pub wakeup: WakeupStats,
    /// Latency percentiles per stage, and `total` (the sum of a result's stages, or its
    /// own `total` stage when it reports one); empty when no result carries `stage_ms`.
    pub latency_ms: BTreeMap<String, LatencyStats>,
    /// Counts.
    pub counts: Counts,
    /// The configuration used.
    pub config: LocalizationEvalConfig,
}

/// The p-th percentile (0..=100) of sorted values, linear interpolation between order
/// statistics; None for no values.
pub fn percentile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let rank = (p.clamp(0.0, 100.0) / 100.0) * (n - 1) as f64;
    let lo = rank.floor() as usize;
    let hi = rank.ceil() as usize;
    let frac = rank - lo as f64;
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * frac)
}

fn sorted(values: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    v
}

/// Mean, median, p95 and max of values.
pub fn error_stats(values: &[f64]) -> ErrorStats {
    let s = sorted(values.iter().copied());
    ErrorStats {
        count: s.len(),
        mean: (!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64),
        median: percentile_sorted(&s, 50.0),
        p95: percentile_sorted(&s, 95.0),
        max: s.last().copied(),
    }
}

/// Latency percentiles of values (None for no values).
pub fn latency_stats(values: &[f64]) -> Option<LatencyStats> {
    let s = sorted(values.iter().copied());
    Some(LatencyStats {
        count: s.len(),
        p50: percentile_sorted(&s, 50.0)?,
        p90: percentile_sorted(&s, 90.0)?,
        p99: percentile_sorted(&s, 99.0)?,
        max: *s.last()?,
    })
}

/// Translation (metres) and rotation (degrees) error of `est` against `gt`.
pub fn pose_error(est: &Isometry3<f64>, gt: &Isometry3<f64>) -> (f64, f64) {
    let dt = (est.translation.vector - gt.translation.vector).norm();
    let dr = gt.rotation.angle_to(&est.rotation).to_degrees();
    (dt, dr)
}

fn check_config(config: &LocalizationEvalConfig) -> Result<(), LocalizationEvalError> {
    let positive = |v: f64, name: &str| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(LocalizationEvalError::Config(format!(
                "{name} must be a positive number, got {v}"
            )))
        }
    };
    positive(config.max_translation_m, "max_translation_m")?;
    positive(config.max_rotation_deg, "max_rotation_deg")?;
    positive(config.wakeup_step_m, "wakeup_step_m")?;
    if !(config.wakeup_within_m.is_finite() && config.wakeup_within_m >= 0.0) {
        return Err(LocalizationEvalError::Config(format!(
            "wakeup_within_m must be ≥ 0, got {}",
            config.wakeup_within_m
        )));
    }
    Ok(())
}

fn gt_pose(gt: &[Isometry3<f64>], frame: u64) -> Result<&Isometry3<f64>, LocalizationEvalError> {
    usize::try_from(frame).ok().and_then(|f| gt.get(f)).ok_or(
        LocalizationEvalError::MissingGroundTruth {
            frame,
            poses: gt.len(),
        },
    )
}

/// Scores every result against its ground truth, sorted by frame. Errors on a frame
/// without ground truth and on duplicate frames.
pub fn score(
    results: &[LocalizationResult],
    gt: &[Isometry3<f64>],
    config: &LocalizationEvalConfig,
) -> Result<Vec<ScoredResult>, LocalizationEvalError> {
    check_config(config)?;
    let mut seen = HashSet::with_capacity(results.len());
    let mut out = Vec::with_capacity(results.len());
    for r in results {
        if !seen.insert(r.frame) {
            return Err(LocalizationEvalError::DuplicateFrame { frame: r.frame });
        }
        let truth = gt_pose(gt, r.frame)?;
        let errors = r.t_map_sensor.as_ref().map(|est| pose_error(est, truth));
        let correct = errors.is_some_and(|(dt, dr)| {
            dt <= config.max_translation_m + THRESHOLD_SLACK
                && dr <= config.max_rotation_deg + THRESHOLD_SLACK
        });
        out.push(ScoredResult {
            frame: r.frame,
            status: r.status.clone(),
            confidence: r.confidence,
            has_pose: r.t_map_sensor.is_some(),
            accepted: r.status == Status::Localized,
            translation_error_m: errors.map(|e| e.0),
            rotation_error_deg: errors.map(|e| e.1),
            correct,
        });
    }
    out.sort_by_key(|s| s.frame);
    Ok(out)
}

/// The PR curve over every distinct confidence of results with a pose, highest first.
pub fn pr_curve(scored: &[ScoredResult]) -> Vec<PrPoint> {
    let n = scored.len();
    let mut posed: Vec<&ScoredResult> = scored.iter().filter(|s| s.has_pose).collect();
    posed.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let mut curve = Vec::new();
    let (mut correct, mut wrong) = (0usize, 0usize);
    let mut i = 0;
    while i < posed.len() {
        let c = posed[i].confidence;
        while i < posed.len() && posed[i].confidence == c {
            if posed[i].correct {
                correct += 1;
            } else {
                wrong += 1;
            }
            i += 1;
        }
        let accepted = correct + wrong;
        curve.push(PrPoint {
            threshold: c,
            precision: correct as f64 / accepted as f64,
            recall: correct as f64 / n as f64,
            accepted,
            correct,
            wrong,
        });
    }
    curve
}

/// The highest recall with no wrong accepted pose, and its threshold.
pub fn recall_at_full_precision(curve: &[PrPoint]) -> (f64, Option<f64>) {
    curve
        .iter()
        .filter(|p| p.wrong == 0)
        .max_by(|a, b| a.recall.total_cmp(&b.recall))
        .map_or((0.0, None), |p| (p.recall, Some(p.threshold)))
}

/// Cumulative arc length of the ground-truth trajectory: `out[i]` is the distance
/// travelled from frame 0 to frame i.
pub fn arc_length(gt: &[Isometry3<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(gt.len());
    let mut acc = 0.0;
    for (i, p) in gt.iter().enumerate() {
        if i > 0 {
            acc += (p.translation.vector - gt[i - 1].translation.vector).norm();
        }
        out.push(acc);
    }
    out
}

/// Wake-up distance from each start (the scored results, sorted by frame): the distance
/// travelled until the first correct default-accepted result at or after it (None when
/// never), and whether a wrong default-accepted pose came first.
pub fn wakeup_distances(
    scored: &[ScoredResult],
    gt: &[Isometry3<f64>],
) -> Result<Vec<(Option<f64>, bool)>, LocalizationEvalError> {
    let arc = arc_length(gt);
    let at = |frame: u64| -> Result<f64, LocalizationEvalError> {
        usize::try_from(frame)
            .ok()
            .and_then(|f| arc.get(f).copied())
            .ok_or(LocalizationEvalError::MissingGroundTruth {
                frame,
                poses: gt.len(),
            })
    };
    // Walk backwards keeping the next correct frame and whether a wrong one precedes it.
    let mut out = vec![(None, false); scored.len()];
    let mut next_correct: Option<f64> = None;
    let mut wrong_before = false;
    for (i, s) in scored.iter().enumerate().rev() {
        let here = at(s.frame)?;
        if s.accepted && s.correct {
            next_correct = Some(here);
            wrong_before = false;
        } else if s.accepted {
            wrong_before = true;
        }
        out[i] = (next_correct.map(|c| (c - here).max(0.0)), wrong_before);
    }
    Ok(out)
}

/// P(D > d) on a grid 0, step, 2·step, … up to the largest finite distance (at least
/// 10 m), censored starts counting as larger than every d.
pub fn wakeup_curve(distances: &[Option<f64>], step_m: f64) -> Vec<WakeupPoint> {
    let n = distances.len();
    let finite = sorted(distances.iter().flatten().copied());
    let censored = n - finite.len();
    let end = finite.last().copied().unwrap_or(0.0).max(10.0);
    let steps = (end / step_m).ceil() as usize;
    (0..=steps)
        .map(|k| {
            let d = k as f64 * step_m;
            let above = censored + finite.len() - finite.partition_point(|&x| x <= d);
            WakeupPoint {
                distance_m: d,
                probability: if n == 0 { 0.0 } else { above as f64 / n as f64 },
            }
        })
        .collect()
}

/// Latency percentiles per stage and for `total`.
pub fn latency(results: &[LocalizationResult]) -> BTreeMap<String, LatencyStats> {
    let mut per_stage: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for stages in results.iter().filter_map(|r| r.stage_ms.as_ref()) {
        let total = stages
            .get("total")
            .copied()
            .unwrap_or_else(|| stages.values().sum());
        for (name, ms) in stages {
            if name != "total" {
                per_stage.entry(name.clone()).or_default().push(*ms);
            }
        }
        per_stage.entry("total".into()).or_default().push(total);
    }
    per_stage
        .into_iter()
        .filter_map(|(name, v)| latency_stats(&v).map(|s| (name, s)))
        .collect()
}

fn fraction(num: usize, den: usize) -> f64 {
    if den == 0 {
        0.0
    } else {
        num as f64 / den as f64
    }
}

/// Evaluates a results stream against ground-truth poses `gt` (T_world_lidar indexed by
/// frame; the world frame is the map frame).
pub fn evaluate(
    results: &[LocalizationResult],
    gt: &[Isometry3<f64>],
    config: &LocalizationEvalConfig,
) -> Result<LocalizationReport, LocalizationEvalError> {
    let scored = score(results, gt, config)?;
    let n = scored.len();
    let accepted = scored.iter().filter(|s| s.accepted).count();
    let correct = scored.iter().filter(|s| s.accepted && s.correct).count();
    let mut by_status = BTreeMap::new();
    for s in &scored {
        *by_status.entry(s.status.as_str().to_string()).or_insert(0) += 1;
    }
    let counts = Counts {
        queries: n,
        with_pose: scored.iter().filter(|s| s.has_pose).count(),
        accepted,
        correct,
        wrong: accepted - correct,
        correct_with_pose: scored.iter().filter(|s| s.correct).count(),
        by_status,
        clique_unproven: results
            .iter()
            .filter(|r| r.verification.is_some_and(|v| !v.clique_proven))
            .count(),
    };

    let curve = pr_curve(&scored);
    let (rafp, rafp_threshold) = recall_at_full_precision(&curve);

    let good = || scored.iter().filter(|s| s.accepted && s.correct);
    let t_err: Vec<f64> = good().filter_map(|s| s.translation_error_m).collect();
    let r_err: Vec<f64> = good().filter_map(|s| s.rotation_error_deg).collect();

    let wake = wakeup_distances(&scored, gt)?;
    let distances: Vec<Option<f64>> = wake.iter().map(|w| w.0).collect();
    let first = distances.iter().filter(|d| **d == Some(0.0)).count();
    let within = distances
        .iter()
        .filter(|d| d.is_some_and(|d| d <= config.wakeup_within_m + THRESHOLD_SLACK))
        .count();
    // Median over all starts, censored ones sorting last as +∞.
    let all = sorted(distances.iter().map(|d| d.unwrap_or(f64::INFINITY)));
    let median_m = percentile_sorted(&all, 50.0).filter(|m| m.is_finite());
    let wakeup = WakeupStats {
        starts: n,
        first_scan_fraction: fraction(first, n),
        within_m: config.wakeup_within_m,
        within_fraction: fraction(within, n),
        never_localized: distances.iter().filter(|d| d.is_none()).count(),
        wrong_before_correct: wake.iter().filter(|w| w.1).count(),
        median_m,
        max_finite_m: distances.iter().flatten().copied().reduce(f64::max),
    };

    Ok(LocalizationReport {
        recall_at_full_precision: rafp,
        recall_at_full_precision_threshold: rafp_threshold,
        precision: (accepted > 0).then(|| correct as f64 / accepted as f64),
        recall: fraction(correct, n),
        pr_curve: curve,
        translation_error_m: error_stats(&t_err),
        rotation_error_deg: error_stats(&r_err),
        wakeup_first_scan_fraction: wakeup.first_scan_fraction,
        wakeup_curve: wakeup_curve(&distances, config.wakeup_step_m),
        wakeup,
        latency_ms: latency(results),
        counts,
        config: config.clone(),
    })
}

/// Translation errors (metres) of correct default-accepted results, for histograms.
pub fn correct_translation_errors(scored: &[ScoredResult]) -> Vec<f64> {
    scored
        .iter()
        .filter(|s| s.accepted && s.correct)
        .filter_map(|s| s.translation_error_m)
        .collect()
}

/// A short human summary of the report.
pub fn summary(report: &LocalizationReport) -> String {
    let opt = |v: Option<f64>, unit: &str| v.map_or("n/a".to_string(), |v| format!("{v:.3}{unit}"));
    let c = &report.counts;
    let mut s = String::new();
    s.push_str(&format!(
        "queries {}  localized {}  correct {}  wrong {}  (correct: ≤ {} m and ≤ {}°)\n",
        c.queries,
        c.accepted,
        c.correct,
        c.wrong,
        report.config.max_translation_m,
        report.config.max_rotation_deg
    ));
    s.push_str(&format!(
        "precision {}  recall {:.3}  recall@full-precision {:.3} (threshold {})\n",
        opt(report.precision, ""),
        report.recall,
        report.recall_at_full_precision,
        opt(report.recall_at_full_precision_threshold, "")
    ));
    let e = &report.translation_error_m;
    let r = &report.rotation_error_deg;
    s.push_str(&format!(
        "translation error mean {} median {} p95 {}  rotation error mean {} median {} p95 {}\n",
        opt(e.mean, " m"),
        opt(e.median, " m"),
        opt(e.p95, " m"),
        opt(r.mean, "°"),
        opt(r.median, "°"),
        opt(r.p95, "°"),
    ));
    let w = &report.wakeup;
    s.push_str(&format!(
        "wake-up: first scan {:.3}  within {} m {:.3}  never {}  wrong pose before correct {}\n",
        w.first_scan_fraction,
        w.within_m,
        w.within_fraction,
        w.never_localized,
        w.wrong_before_correct
    ));
    if let Some(t) = report.latency_ms.get("total") {
        s.push_str(&format!(
            "latency total p50 {:.2} ms  p90 {:.2} ms  p99 {:.2} ms  max {:.2} ms\n",
            t.p50, t.p90, t.p99, t.max
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn straight(n: usize) -> Vec<Isometry3<f64>> {
        (0..n)
            .map(|i| Isometry3::translation(i as f64, 0.0, 0.0))
            .collect()
    }

    fn res(
        frame: u64,
        status: Status,
        pose: Option<Isometry3<f64>>,
        conf: f64,
    ) -> LocalizationResult {
        LocalizationResult {
            frame,
            stamp_s: frame as f64 * 0.1,
            status,
            t_map_sensor: pose,
            confidence: conf,
            stage_ms: None,
            covariance: None,
            fused_segments: None,
            verification: None,
        }
    }

    /// Frames 0–3 not localized, 4 wrong (confidence 0.2), 5–9 correct (0.9).
    fn paper_like() -> (Vec<LocalizationResult>, Vec<Isometry3<f64>>) {
        let gt = straight(10);
        let mut r = Vec::new();
        for f in 0..4 {
            r.push(res(f, Status::NotLocalized, None, 0.0));
        }
        r.push(res(
            4,
            Status::Localized,
            Some(Isometry3::translation(40.0, 0.0, 0.0)),
            0.2,
        ));
        for f in 5..10 {
            r.push(res(f, Status::Localized, Some(gt[f as usize]), 0.9));
        }
        (r, gt)
    }

    #[test]
    fn hand_made_stream() {
        let (mut r, gt) = paper_like();
        // Results order must not matter.
        r.reverse();
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        assert_eq!(rep.counts.queries, 10);
        assert_eq!(rep.counts.accepted, 6);
        assert_eq!(rep.counts.correct, 5);
        assert_eq!(rep.counts.wrong, 1);
        assert_eq!(rep.counts.by_status.get("not_localized"), Some(&4));
        assert_eq!(rep.precision, Some(5.0 / 6.0));
        assert_eq!(rep.recall, 0.5);
        assert_eq!(rep.recall_at_full_precision, 0.5);
        assert_eq!(rep.recall_at_full_precision_threshold, Some(0.9));
        assert_eq!(rep.pr_curve.len(), 2);
        assert_eq!(
            rep.pr_curve[1],
            PrPoint {
                threshold: 0.2,
                precision: 5.0 / 6.0,
                recall: 0.5,
                accepted: 6,
                correct: 5,
                wrong: 1
            }
        );
        assert_eq!(rep.translation_error_m.count, 5);
        assert_eq!(rep.translation_error_m.mean, Some(0.0));

        let scored = score(&r, &gt, &LocalizationEvalConfig::default()).expect("score");
        let wake = wakeup_distances(&scored, &gt).expect("wake");
        let d: Vec<f64> = wake.iter().map(|w| w.0.expect("localized")).collect();
        assert_eq!(d, vec![5.0, 4.0, 3.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let wrong: Vec<bool> = wake.iter().map(|w| w.1).collect();
        assert_eq!(wrong, [[true; 5], [false; 5]].concat());
        assert_eq!(rep.wakeup.wrong_before_correct, 5);
        assert_eq!(rep.wakeup_first_scan_fraction, 0.5);
        assert_eq!(rep.wakeup.first_scan_fraction, 0.5);
        // Within 2.5 m: distances 0,0,0,0,0,1,2.
        assert_eq!(rep.wakeup.within_fraction, 0.7);
        assert_eq!(rep.wakeup.never_localized, 0);
        assert_eq!(rep.wakeup.max_finite_m, Some(5.0));
        // Median of [0,0,0,0,0,1,2,3,4,5] = 0.5.
        assert_eq!(rep.wakeup.median_m, Some(0.5));
        // Curve: P(D > 0) = 0.5, P(D > 0.5) = 0.5, P(D > 1) = 0.4, P(D > 4.5) = 0.1,
        // P(D > 5) = 0; grid up to 10 m in 0.5 m steps.
        let p = |d: f64| {
            rep.wakeup_curve
                .iter()
                .find(|w| w.distance_m == d)
                .map(|w| w.probability)
                .expect("grid point")
        };
        assert_eq!(rep.wakeup_curve.len(), 21);
        assert_eq!(p(0.0), 0.5);
        assert_eq!(p(0.5), 0.5);
        assert_eq!(p(1.0), 0.4);
        assert_eq!(p(4.5), 0.1);
        assert_eq!(p(5.0), 0.0);
        assert_eq!(p(10.0), 0.0);
        assert!(rep.latency_ms.is_empty());
    }

    #[test]
    fn raising_the_threshold_above_a_wrong_pose() {
        // A wrong pose with the highest confidence: no threshold has full precision.
        let gt = straight(4);
        let r = vec![
            res(
                0,
                Status::Localized,
                Some(Isometry3::translation(9.0, 0.0, 0.0)),
                0.95,
            ),
            res(1, Status::Localized, Some(gt[1]), 0.9),
            res(2, Status::NotLocalized, Some(gt[2]), 0.3),
            res(3, Status::Error, None, 0.0),
        ];
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        assert_eq!(rep.recall_at_full_precision, 0.0);
        assert_eq!(rep.recall_at_full_precision_threshold, None);
        assert_eq!(rep.precision, Some(0.5));
        assert_eq!(rep.recall, 0.25);
        // Frame 2 has a correct pose but was not localized: counted in the PR curve only.
        let thresholds: Vec<f64> = rep.pr_curve.iter().map(|p| p.threshold).collect();
        assert_eq!(thresholds, vec![0.95, 0.9, 0.3]);
        assert_eq!(rep.pr_curve[2].recall, 0.5);
        assert_eq!(rep.pr_curve[2].precision, 2.0 / 3.0);
        assert_eq!(rep.counts.correct_with_pose, 2);
        // Wake-up: start 0 meets the wrong pose, then is correct at frame 1 (1 m);
        // starts 2 and 3 are never localized.
        assert_eq!(rep.wakeup.never_localized, 2);
        assert_eq!(rep.wakeup.wrong_before_correct, 1);
        assert_eq!(rep.wakeup_first_scan_fraction, 0.25);
        assert_eq!(rep.wakeup.median_m, None);
        // Censored starts stay above every distance.
        assert_eq!(rep.wakeup_curve.last().map(|w| w.probability), Some(0.5));
    }

    #[test]
    fn ties_in_confidence_are_one_threshold() {
        let gt = straight(3);
        let r = vec![
            res(0, Status::Localized, Some(gt[0]), 0.7),
            res(
                1,
                Status::Localized,
                Some(Isometry3::translation(5.0, 0.0, 0.0)),
                0.7,
            ),
            res(2, Status::Localized, Some(gt[2]), 0.8),
        ];
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        assert_eq!(rep.pr_curve.len(), 2);
        assert_eq!(rep.pr_curve[1].accepted, 3);
        assert_eq!(rep.recall_at_full_precision, 1.0 / 3.0);
        assert_eq!(rep.recall_at_full_precision_threshold, Some(0.8));
    }

    #[test]
    fn errors_of_known_size() {
        let gt = vec![
            Isometry3::from_parts(
                Translation3::new(3.0, -1.0, 0.5),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
            ),
            Isometry3::from_parts(
                Translation3::new(4.0, -1.0, 0.5),
                UnitQuaternion::from_euler_angles(0.1, 0.0, 1.0),
            ),
        ];
        // 0.3 m offset along a diagonal; 3° extra yaw (about the map z axis).
        let off = Vector3::new(0.3, 0.4, 0.0).normalize() * 0.3;
        let e0 = Isometry3::from_parts(
            Translation3::from(gt[0].translation.vector + off),
            gt[0].rotation,
        );
        let e1 = Isometry3::from_parts(
            gt[1].translation,
            UnitQuaternion::from_euler_angles(0.0, 0.0, 3f64.to_radians()) * gt[1].rotation,
        );
        let (dt, dr) = pose_error(&e0, &gt[0]);
        assert!((dt - 0.3).abs() < 1e-12 && dr.abs() < 1e-9, "{dt} {dr}");
        let (dt, dr) = pose_error(&e1, &gt[1]);
        assert!(dt.abs() < 1e-12 && (dr - 3.0).abs() < 1e-9, "{dt} {dr}");

        let r = vec![
            res(0, Status::Localized, Some(e0), 0.9),
            res(1, Status::Localized, Some(e1), 0.9),
        ];
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        let t = &rep.translation_error_m;
        assert!((t.mean.expect("mean") - 0.15).abs() < 1e-12);
        assert!((t.median.expect("median") - 0.15).abs() < 1e-12);
        // p95 of [0, 0.3] interpolates: 0.95 · 0.3.
        assert!((t.p95.expect("p95") - 0.285).abs() < 1e-12);
        let rot = &rep.rotation_error_deg;
        assert!((rot.mean.expect("mean") - 1.5).abs() < 1e-9);
        assert!((rot.max.expect("max") - 3.0).abs() < 1e-9);

        // A stricter rotation threshold makes the 3° result wrong.
        let strict = LocalizationEvalConfig {
            max_rotation_deg: 2.0,
            ..Default::default()
        };
        let rep = evaluate(&r, &gt, &strict).expect("eval");
        assert_eq!(rep.counts.correct, 1);
        assert_eq!(rep.translation_error_m.count, 1);
        assert!((rep.translation_error_m.mean.expect("mean") - 0.3).abs() < 1e-12);
    }

    #[test]
    fn thresholds_are_inclusive() {
        let gt = straight(4);
        let yaw = |deg: f64| UnitQuaternion::from_euler_angles(0.0, 0.0, f64::to_radians(deg));
        let r = vec![
            // Exactly 2.0 m: correct.
            res(
                0,
                Status::Localized,
                Some(Isometry3::translation(2.0, 0.0, 0.0)),
                0.5,
            ),
            // Just above 2 m: wrong.
            res(
                1,
                Status::Localized,
                Some(Isometry3::translation(3.001, 0.0, 0.0)),
                0.5,
            ),
            // Exactly 5°: correct.
            res(
                2,
                Status::Localized,
                Some(Isometry3::from_parts(gt[2].translation, yaw(5.0))),
                0.5,
            ),
            // 5.01°: wrong.
            res(
                3,
                Status::Localized,
                Some(Isometry3::from_parts(gt[3].translation, yaw(5.01))),
                0.5,
            ),
        ];
        let scored = score(&r, &gt, &LocalizationEvalConfig::default()).expect("score");
        let correct: Vec<bool> = scored.iter().map(|s| s.correct).collect();
        assert_eq!(correct, vec![true, false, true, false]);
    }

    #[test]
    fn empty_stream() {
        let rep = evaluate(&[], &straight(3), &LocalizationEvalConfig::default()).expect("eval");
        assert_eq!(rep.counts.queries, 0);
        assert_eq!(rep.precision, None);
        assert_eq!(rep.recall, 0.0);
        assert_eq!(rep.recall_at_full_precision, 0.0);
        assert!(rep.pr_curve.is_empty());
        assert_eq!(rep.translation_error_m.mean, None);
        assert_eq!(rep.wakeup_first_scan_fraction, 0.0);
        assert!(rep.wakeup_curve.iter().all(|w| w.probability == 0.0));
        // The report serialises (nulls where undefined).
        let json = serde_json::to_string(&rep).expect("json");
        assert!(json.contains("\"precision\":null"), "{json}");
    }

    #[test]
    fn missing_ground_truth_and_duplicates() {
        let gt = straight(3);
        let e = evaluate(
            &[res(3, Status::NotLocalized, None, 0.0)],
            &gt,
            &LocalizationEvalConfig::default(),
        )
        .expect_err("frame 3 has no pose");
        assert_eq!(
            e,
            LocalizationEvalError::MissingGroundTruth { frame: 3, poses: 3 }
        );
        assert!(e.to_string().contains("frame 3"));
        let e = evaluate(
            &[
                res(1, Status::NotLocalized, None, 0.0),
                res(1, Status::Error, None, 0.0),
            ],
            &gt,
            &LocalizationEvalConfig::default(),
        )
        .expect_err("duplicate");
        assert_eq!(e, LocalizationEvalError::DuplicateFrame { frame: 1 });
        let bad = LocalizationEvalConfig {
            max_translation_m: -1.0,
            ..Default::default()
        };
        assert!(matches!(
            evaluate(&[], &gt, &bad),
            Err(LocalizationEvalError::Config(_))
        ));
    }

    #[test]
    fn wakeup_uses_the_whole_trajectory_between_frames() {
        // Results every other frame along an L-shaped path: 0→(1,0)→(1,1)→(1,2)→(2,2).
        let gt: Vec<Isometry3<f64>> = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (1.0, 2.0), (2.0, 2.0)]
            .iter()
            .map(|&(x, y)| Isometry3::translation(x, y, 0.0))
            .collect();
        let r = vec![
            res(0, Status::NotLocalized, None, 0.0),
            res(2, Status::NotLocalized, None, 0.0),
            res(4, Status::Localized, Some(gt[4]), 0.9),
        ];
        let scored = score(&r, &gt, &LocalizationEvalConfig::default()).expect("score");
        let d: Vec<Option<f64>> = wakeup_distances(&scored, &gt)
            .expect("wake")
            .iter()
            .map(|w| w.0)
            .collect();
        // Arc length, not straight-line distance (which would be √8 from frame 0).
        assert_eq!(d, vec![Some(4.0), Some(2.0), Some(0.0)]);
    }

    #[test]
    fn latency_percentiles_on_known_values() {
        let gt = straight(100);
        let r: Vec<LocalizationResult> = (0..100u64)
            .map(|f| {
                let mut r = res(f, Status::NotLocalized, None, 0.0);
                let mut st = BTreeMap::new();
                // segment: 1..=100 ms (in a shuffled order), icp: constant 2 ms.
                st.insert("segment".to_string(), ((f * 37) % 100 + 1) as f64);
                st.insert("icp".to_string(), 2.0);
                r.stage_ms = Some(st);
                r
            })
            .collect();
        let lat = latency(&r);
        let seg = &lat["segment"];
        assert_eq!(seg.count, 100);
        // Linear interpolation on 1..=100: p50 = 50.5, p90 = 90.1, p99 = 99.01.
        assert!((seg.p50 - 50.5).abs() < 1e-9, "{seg:?}");
        assert!((seg.p90 - 90.1).abs() < 1e-9, "{seg:?}");
        assert!((seg.p99 - 99.01).abs() < 1e-9, "{seg:?}");
        assert_eq!(seg.max, 100.0);
        assert_eq!(lat["icp"].p99, 2.0);
        // total = segment + icp per result: 3..=102.
        assert!((lat["total"].p50 - 52.5).abs() < 1e-9);
        assert_eq!(lat["total"].max, 102.0);
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        assert_eq!(rep.latency_ms.len(), 3);

        // A result's own "total" is taken as it is.
        let mut one = res(0, Status::NotLocalized, None, 0.0);
        one.stage_ms = Some(BTreeMap::from([
            ("segment".to_string(), 1.0),
            ("total".to_string(), 7.0),
        ]));
        let lat = latency(&[one]);
        assert_eq!(lat["total"].max, 7.0);
        assert_eq!(lat.len(), 2);
    }

    #[test]
    fn percentile_edges() {
        assert_eq!(percentile_sorted(&[], 50.0), None);
        assert_eq!(percentile_sorted(&[4.0], 99.0), Some(4.0));
        assert_eq!(percentile_sorted(&[1.0, 2.0, 3.0], 50.0), Some(2.0));
        assert_eq!(percentile_sorted(&[1.0, 2.0, 3.0, 4.0], 50.0), Some(2.5));
        assert_eq!(percentile_sorted(&[1.0, 2.0], 100.0), Some(2.0));
    }

    #[test]
    fn summary_mentions_the_headline_numbers() {
        let (r, gt) = paper_like();
        let rep = evaluate(&r, &gt, &LocalizationEvalConfig::default()).expect("eval");
        let s = summary(&rep);
        assert!(s.contains("recall@full-precision 0.500"), "{s}");
        assert!(s.contains("precision 0.833"), "{s}");
        assert!(s.contains("first scan 0.500"), "{s}");
    }
}
