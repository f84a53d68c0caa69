//! Segmentation quality against SemanticKITTI instance labels.
//!
//! Labels: one `u32` per point, lower 16 bits the class, upper 16 bits the instance.
//!
//! **Objects** (what completeness is measured on) are the `(class, instance)` pairs with
//! instance ≠ 0 and a class that is not unlabelled/outlier (0, 1) nor ground
//! (road 40, parking 44, sidewalk 48, other-ground 49, lane-marking 60, terrain 72).
//! In SemanticKITTI these are the "thing" classes (vehicles, persons, riders);
//! stuff classes (building, vegetation, pole, ...) carry instance 0 there and cannot be
//! told apart, so they are objects only where a dataset gives them an instance id.
//! Only objects with at least `min_object_points` points among the points the
//! segmenter placed in its range image count (at 16 of 64 beams, the kept rings).
//!
//! **Completeness** of an object: the share of its points that lie in the one segment
//! holding most of them (points labelled ground or left out of all segments count
//! against it).
//!
//! **Purity** of a segment: the share of its labelled points that belong to its main
//! label, where a label is an object or, for points without an instance, the class as a
//! whole (so a segment that is all building is pure; a car merged into a wall is not).
//! Unlabelled and outlier points (class 0 and 1) are ignored; a segment with no labelled
//! points is not scored. Both measures are averaged over all objects, respectively
//! segments, of all scans.

use serde::Serialize;
use std::collections::HashMap;

/// Ground classes of SemanticKITTI.
pub const GROUND_CLASSES: [u16; 6] = [40, 44, 48, 49, 60, 72];

/// Label value of a point in no segment, for [`score_scan`].
pub const NO_SEGMENT: u32 = u32::MAX;

/// True for labels that count as an object (see the module documentation).
pub fn is_object(label: u32) -> bool {
    let class = (label & 0xFFFF) as u16;
    let instance = label >> 16;
    instance != 0 && class > 1 && !GROUND_CLASSES.contains(&class)
}

/// The label a purity count uses: the full label for objects, the class alone otherwise;
/// `None` for unlabelled and outlier points.
fn purity_key(label: u32) -> Option<u32> {
    let class = label & 0xFFFF;
    if class <= 1 {
        None
    } else if is_object(label) {
        Some(label)
    } else {
        Some(class)
    }
}

/// Sums over scans.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Scores {
    /// Scans scored.
    pub scans: usize,
    /// Segments found in all.
    pub segments: usize,
    /// Segments with labelled points (scored for purity).
    pub segments_scored: usize,
    /// Sum of purities.
    pub purity_sum: f64,
    /// Objects scored.
    pub objects: usize,
    /// Sum of completenesses.
    pub completeness_sum: f64,
}

/// The summary written to `report.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Mean purity over scored segments.
    pub purity_mean: f64,
    /// Mean completeness over objects.
    pub completeness_mean: f64,
    /// Segments per scan.
    pub segments_per_scan: f64,
    /// Objects scored.
    pub objects: usize,
    /// Segments scored for purity.
    pub segments_scored: usize,
    /// Scans.
    pub scans: usize,
}

impl Scores {
    /// Means.
    pub fn summary(&self) -> Summary {
        let div = |a: f64, b: usize| if b == 0 { 0.0 } else { a / b as f64 };
        Summary {
            purity_mean: div(self.purity_sum, self.segments_scored),
            completeness_mean: div(self.completeness_sum, self.objects),
            segments_per_scan: div(self.segments as f64, self.scans),
            objects: self.objects,
            segments_scored: self.segments_scored,
            scans: self.scans,
        }
    }
}

/// Scores one scan. `labels[i]` is point i's label, `used[i]` whether the segmenter saw
/// it, `segment[i]` its segment id (`0..segments`) or [`NO_SEGMENT`].
pub fn score_scan(
    labels: &[u32],
    used: &[bool],
    segment: &[u32],
    segments: usize,
    min_object_points: usize,
    scores: &mut Scores,
) {
    let n = labels.len().min(used.len()).min(segment.len());
    scores.scans += 1;
    scores.segments += segments;
    // Per object: total used points, and per segment counts.
    let mut object_total: HashMap<u32, usize> = HashMap::new();
    let mut object_in_segment: HashMap<(u32, u32), usize> = HashMap::new();
    let mut segment_keys: HashMap<(u32, u32), usize> = HashMap::new();
    let mut segment_labelled = vec![0usize; segments];
    for i in 0..n {
        if !used[i] {
            continue;
        }
        let l = labels[i];
        let s = segment[i];
        if is_object(l) {
            *object_total.entry(l).or_default() += 1;
            if s != NO_SEGMENT {
                *object_in_segment.entry((l, s)).or_default() += 1;
            }
        }
        if (s as usize) < segments
            && let Some(k) = purity_key(l)
        {
            *segment_keys.entry((s, k)).or_default() += 1;
            segment_labelled[s as usize] += 1;
        }
    }
    let mut object_best: HashMap<u32, usize> = HashMap::new();
    for (&(l, _), &c) in &object_in_segment {
        let b = object_best.entry(l).or_default();
        *b = (*b).max(c);
    }
    for (&l, &total) in &object_total {
        if total >= min_object_points {
            scores.objects += 1;
            scores.completeness_sum +=
                object_best.get(&l).copied().unwrap_or(0) as f64 / total as f64;
        }
    }
    let mut segment_main = vec![0usize; segments];
    for (&(s, _), &c) in &segment_keys {
        let m = &mut segment_main[s as usize];
        *m = (*m).max(c);
    }
    for s in 0..segments {
        if segment_labelled[s] > 0 {
            scores.segments_scored += 1;
            scores.purity_sum += segment_main[s] as f64 / segment_labelled[s] as f64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab(class: u32, inst: u32) -> u32 {
        class | (inst << 16)
    }

    #[test]
    fn purity_and_completeness_by_hand() {
        // Car 1: 40 points, 30 in segment 0 and 10 in segment 1.
        // Segment 1 also has 10 building points; segment 2 only unlabelled points.
        // Person 2: 20 points (below 30: not scored). Road points on no segment.
        let mut labels = Vec::new();
        let mut seg = Vec::new();
        for i in 0..40 {
            labels.push(lab(10, 1));
            seg.push(if i < 30 { 0 } else { 1 });
        }
        for _ in 0..10 {
            labels.push(lab(50, 0));
            seg.push(1);
        }
        for _ in 0..5 {
            labels.push(0);
            seg.push(2);
        }
        for _ in 0..20 {
            labels.push(lab(30, 2));
            seg.push(0);
        }
        for _ in 0..100 {
            labels.push(lab(40, 0));
            seg.push(NO_SEGMENT);
        }
        let used = vec![true; labels.len()];
        let mut s = Scores::default();
        score_scan(&labels, &used, &seg, 3, 30, &mut s);
        let m = s.summary();
        assert_eq!(m.objects, 1);
        assert!((m.completeness_mean - 0.75).abs() < 1e-12);
        // Segment 0: 30 car + 20 person → 0.6; segment 1: 10 car + 10 building → 0.5.
        assert_eq!(m.segments_scored, 2);
        assert!((m.purity_mean - 0.55).abs() < 1e-12);
        assert!((m.segments_per_scan - 3.0).abs() < 1e-12);
        // Unused points do not count: hiding the 10 car points of segment 1 makes the
        // car complete (30 of 30) and segment 1 pure.
        let mut used2 = used.clone();
        used2[30..40].fill(false);
        let mut s2 = Scores::default();
        score_scan(&labels, &used2, &seg, 3, 30, &mut s2);
        assert!((s2.summary().completeness_mean - 1.0).abs() < 1e-12);
        assert!((s2.summary().purity_mean - 0.8).abs() < 1e-12);
    }

    #[test]
    fn objects_are_instances_of_non_ground_classes() {
        assert!(is_object(lab(10, 3)));
        assert!(is_object(lab(80, 3)));
        assert!(!is_object(lab(10, 0)));
        assert!(!is_object(lab(40, 3)));
        assert!(!is_object(lab(1, 3)));
    }
}
