//! Segmentation quality against SemanticKITTI instance labels.
//!
//! Labels: one `u32` per point, lower 16 bits the class, upper 16 bits the instance.
//!
//! **Objects** (what completeness is measured on) are the instance ids ≠ 0 whose class is
//! not unlabelled/outlier (0, 1) nor ground (road 40, parking 44, sidewalk 48,
//! other-ground 49, lane-marking 60, terrain 72). An instance id names one physical
//! object, so all its points form one object even where they carry several classes (the
//! simulator labels a tree's trunk 71 and crown 70 with one id); the object takes the
//! class most of its points have (lowest class id on a tie). In SemanticKITTI every
//! instance has a single class, so there this is the same as `(class, instance)` pairs.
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
//!
//! **Per class** ([`ClassSummary`], `per_class` in the report, keyed by SemanticKITTI
//! class id): the objects of the class, their mean completeness and where the rest of
//! their points went (taken as ground, in no segment, in segments other than their
//! largest; the four shares add up to 1 per object), and the segments whose main label
//! has the class, their mean purity and their foreign points by class.

use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

/// Ground classes of SemanticKITTI.
pub const GROUND_CLASSES: [u16; 6] = [40, 44, 48, 49, 60, 72];

/// Label value of a point in no segment, for [`score_scan`].
pub const NO_SEGMENT: u32 = u32::MAX;

/// Label value of a point the segmenter took as ground, for [`score_scan`] (in no
/// segment, like [`NO_SEGMENT`]; told apart only in the per-class breakdown).
pub const GROUND_SEGMENT: u32 = u32::MAX - 1;

/// A segmenter's output as [`score_scan`] reads it: per point whether the segmenter used
/// it, and its segment id ([`NO_SEGMENT`] or [`GROUND_SEGMENT`] outside segments).
pub fn view_ids(view: &crate::segment::SegmentsView<'_>) -> (Vec<bool>, Vec<u32>) {
    use crate::segment::{POINT_GROUND, POINT_NONE};
    let ids = view
        .point_segments()
        .iter()
        .map(|&s| match s {
            POINT_NONE => NO_SEGMENT,
            POINT_GROUND => GROUND_SEGMENT,
            s => s,
        })
        .collect();
    let used = (0..view.point_segments().len())
        .map(|i| view.point_used(i))
        .collect();
    (used, ids)
}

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
    /// Per SemanticKITTI class id of the objects (respectively of segments' main labels).
    pub per_class: BTreeMap<u16, ClassScores>,
}

/// Sums over the objects of one class, and over the segments whose main label has it.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassScores {
    /// Objects scored.
    pub objects: usize,
    /// Sum of their completenesses (share in the largest segment).
    pub completeness_sum: f64,
    /// Sum of the shares of their points taken as ground.
    pub ground_share_sum: f64,
    /// Sum of the shares of their points in no segment (and not ground).
    pub none_share_sum: f64,
    /// Sum of the shares of their points in segments other than the largest.
    pub other_segments_share_sum: f64,
    /// Segments whose main label has this class.
    pub segments: usize,
    /// Sum of those segments' purities.
    pub purity_sum: f64,
    /// Points of those segments not from their main label, by their class (the same
    /// class for a merge of two objects of it).
    pub impure_points_by_class: BTreeMap<u16, usize>,
}

/// Per-class means, see [`ClassScores`]; for each object the four shares
/// (completeness, ground, none, other segments) add up to 1.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassSummary {
    /// Objects of the class scored.
    pub objects: usize,
    /// Mean completeness of those objects.
    pub completeness_mean: f64,
    /// Mean share of their points taken as ground.
    pub ground_share_mean: f64,
    /// Mean share of their points in no segment (dropped clusters, unjoined returns).
    pub none_share_mean: f64,
    /// Mean share of their points in segments other than their largest (splits).
    pub other_segments_share_mean: f64,
    /// Segments whose main label has the class.
    pub segments: usize,
    /// Mean purity of those segments.
    pub purity_mean: f64,
    /// Points of those segments not from their main label, by their class.
    pub impure_points_by_class: BTreeMap<u16, usize>,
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
    /// Per SemanticKITTI class id.
    pub per_class: BTreeMap<u16, ClassSummary>,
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
            per_class: self
                .per_class
                .iter()
                .map(|(&k, c)| {
                    (
                        k,
                        ClassSummary {
                            objects: c.objects,
                            completeness_mean: div(c.completeness_sum, c.objects),
                            ground_share_mean: div(c.ground_share_sum, c.objects),
                            none_share_mean: div(c.none_share_sum, c.objects),
                            other_segments_share_mean: div(c.other_segments_share_sum, c.objects),
                            segments: c.segments,
                            purity_mean: div(c.purity_sum, c.segments),
                            impure_points_by_class: c.impure_points_by_class.clone(),
                        },
                    )
                })
                .collect(),
        }
    }
}

/// Scores one scan. `labels[i]` is point i's label, `used[i]` whether the segmenter saw
/// it, `segment[i]` its segment id (`0..segments`), [`GROUND_SEGMENT`] or [`NO_SEGMENT`]
/// (any other value counts as no segment).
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
    // One object per instance id, with its majority class (see the module docs).
    let mut instance_classes: HashMap<(u32, u32), usize> = HashMap::new();
    for i in 0..n {
        if used[i] && is_object(labels[i]) {
            *instance_classes
                .entry((labels[i] >> 16, labels[i] & 0xFFFF))
                .or_default() += 1;
        }
    }
    let mut majority: HashMap<u32, (u32, usize)> = HashMap::new();
    for (&(instance, class), &count) in &instance_classes {
        let e = majority.entry(instance).or_insert((class, count));
        if count > e.1 || (count == e.1 && class < e.0) {
            *e = (class, count);
        }
    }
    let canonical = |l: u32| -> u32 {
        if is_object(l) {
            let instance = l >> 16;
            majority
                .get(&instance)
                .map_or(l, |&(class, _)| (instance << 16) | class)
        } else {
            l
        }
    };
    // Per object: total used points, and per segment counts.
    let mut object_total: HashMap<u32, usize> = HashMap::new();
    let mut object_ground: HashMap<u32, usize> = HashMap::new();
    let mut object_in_segment: HashMap<(u32, u32), usize> = HashMap::new();
    let mut segment_keys: HashMap<(u32, u32), usize> = HashMap::new();
    let mut segment_labelled = vec![0usize; segments];
    for i in 0..n {
        if !used[i] {
            continue;
        }
        let l = canonical(labels[i]);
        let s = segment[i];
        if is_object(l) {
            *object_total.entry(l).or_default() += 1;
            if (s as usize) < segments {
                *object_in_segment.entry((l, s)).or_default() += 1;
            } else if s == GROUND_SEGMENT {
                *object_ground.entry(l).or_default() += 1;
            }
        }
        if (s as usize) < segments
            && let Some(k) = purity_key(l)
        {
            *segment_keys.entry((s, k)).or_default() += 1;
            segment_labelled[s as usize] += 1;
        }
    }
    // Per object: (largest segment count, all segment counts).
    let mut object_best: HashMap<u32, (usize, usize)> = HashMap::new();
    for (&(l, _), &c) in &object_in_segment {
        let b = object_best.entry(l).or_default();
        b.0 = b.0.max(c);
        b.1 += c;
    }
    for (&l, &total) in &object_total {
        if total >= min_object_points {
            let (best, in_segments) = object_best.get(&l).copied().unwrap_or((0, 0));
            let ground = object_ground.get(&l).copied().unwrap_or(0);
            let t = total as f64;
            let completeness = best as f64 / t;
            scores.objects += 1;
            scores.completeness_sum += completeness;
            let c = scores.per_class.entry((l & 0xFFFF) as u16).or_default();
            c.objects += 1;
            c.completeness_sum += completeness;
            c.ground_share_sum += ground as f64 / t;
            c.none_share_sum += (total - in_segments - ground) as f64 / t;
            c.other_segments_share_sum += (in_segments - best) as f64 / t;
        }
    }
    // Per segment: (main count, main key); ties go to the smaller key.
    let mut segment_main = vec![(0usize, 0u32); segments];
    for (&(s, k), &c) in &segment_keys {
        let m = &mut segment_main[s as usize];
        if c > m.0 || (c == m.0 && k < m.1) {
            *m = (c, k);
        }
    }
    for s in 0..segments {
        if segment_labelled[s] > 0 {
            let (main, key) = segment_main[s];
            let purity = main as f64 / segment_labelled[s] as f64;
            scores.segments_scored += 1;
            scores.purity_sum += purity;
            let c = scores.per_class.entry((key & 0xFFFF) as u16).or_default();
            c.segments += 1;
            c.purity_sum += purity;
        }
    }
    for (&(s, k), &n) in &segment_keys {
        let (_, key) = segment_main[s as usize];
        if k != key {
            let c = scores.per_class.entry((key & 0xFFFF) as u16).or_default();
            *c.impure_points_by_class
                .entry((k & 0xFFFF) as u16)
                .or_default() += n;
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
        // Per class: the car (10) is 0.75 complete with 0.25 in another segment; car
        // is the main label of segment 0 (0.6) and of segment 1 (10 car vs 10
        // building: the tie goes to the smaller key, building 50 → segment 1 is class 50).
        let car = &m.per_class[&10];
        assert_eq!(car.objects, 1);
        assert!((car.completeness_mean - 0.75).abs() < 1e-12);
        assert!((car.other_segments_share_mean - 0.25).abs() < 1e-12);
        assert!(car.ground_share_mean.abs() < 1e-12 && car.none_share_mean.abs() < 1e-12);
        assert_eq!(car.segments, 1);
        assert!((car.purity_mean - 0.6).abs() < 1e-12);
        assert_eq!(car.impure_points_by_class[&30], 20);
        assert_eq!(m.per_class[&50].segments, 1);
        assert_eq!(m.per_class[&50].impure_points_by_class[&10], 10);
        assert!((m.per_class[&50].purity_mean - 0.5).abs() < 1e-12);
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
    fn one_instance_with_two_classes_is_one_object() {
        // A tree: 10 trunk (71) and 30 crown (70) points, one instance id, one segment;
        // a second tree split trunk / crown over two segments.
        let mut labels = vec![lab(71, 5); 10];
        labels.extend(vec![lab(70, 5); 30]);
        let mut seg = vec![0u32; 40];
        labels.extend(vec![lab(71, 6); 12]);
        seg.extend(vec![1u32; 12]);
        labels.extend(vec![lab(70, 6); 28]);
        seg.extend(vec![2u32; 28]);
        let used = vec![true; labels.len()];
        let mut s = Scores::default();
        score_scan(&labels, &used, &seg, 3, 30, &mut s);
        let m = s.summary();
        assert_eq!(m.objects, 2, "one object per instance");
        // Tree 5 complete (40/40), tree 6 28/40; all three segments pure.
        assert!((m.completeness_mean - (1.0 + 0.7) / 2.0).abs() < 1e-12);
        assert!((m.purity_mean - 1.0).abs() < 1e-12);
        // Both trees take their majority class, vegetation.
        assert_eq!(m.per_class[&70].objects, 2);
        assert!(!m.per_class.contains_key(&71) || m.per_class[&71].objects == 0);
    }

    #[test]
    fn per_class_shares_split_ground_none_and_other_segments() {
        // Pole 7 (class 80): 40 points; 20 in segment 0, 8 in segment 1, 8 ground, 4 none.
        let mut labels = vec![lab(80, 7); 40];
        let mut seg = vec![0u32; 20];
        seg.extend([1; 8]);
        seg.extend([GROUND_SEGMENT; 8]);
        seg.extend([NO_SEGMENT; 4]);
        // Segment 1 also holds 12 terrain points: its main label is terrain.
        labels.extend([lab(72, 0); 12]);
        seg.extend([1; 12]);
        let used = vec![true; labels.len()];
        let mut s = Scores::default();
        score_scan(&labels, &used, &seg, 2, 30, &mut s);
        let m = s.summary();
        let pole = &m.per_class[&80];
        assert_eq!(pole.objects, 1);
        assert!((pole.completeness_mean - 0.5).abs() < 1e-12);
        assert!((pole.other_segments_share_mean - 0.2).abs() < 1e-12);
        assert!((pole.ground_share_mean - 0.2).abs() < 1e-12);
        assert!((pole.none_share_mean - 0.1).abs() < 1e-12);
        assert_eq!(pole.segments, 1);
        assert!((pole.purity_mean - 1.0).abs() < 1e-12);
        let terrain = &m.per_class[&72];
        assert_eq!(terrain.objects, 0);
        assert_eq!(terrain.segments, 1);
        assert!((terrain.purity_mean - 0.6).abs() < 1e-12);
        // The overall completeness ignores the ground/none split.
        assert!((m.completeness_mean - 0.5).abs() < 1e-12);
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
