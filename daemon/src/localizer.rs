//! The one-shot localizer: one scan in, a verified pose in the map out.
//!
//! [`Localizer::localize`] runs the stages in order, each timed:
//! 1. **segment** the scan ([`Segmenter`]);
//! 2. **describe** the segments ([`SegmentDescriber`], batched);
//! 3. **match**: the `k` nearest map descriptors of each segment ([`Matcher`], with the
//!    [`MatchIndex`] built once per map) become candidate correspondences, the nearest
//!    `max_candidates` of them kept;
//! 4. **verify**: the consistency graph over the candidates with tolerance `epsilon_m`
//!    and its maximum clique ([`CliqueSolver`]); fewer than `min_clique` members →
//!    `not_localized`;
//! 5. **pose**: Kabsch on all clique centroids ([`fit_clique`]); when the centroids are
//!    collinear, the upright fit (heading and position, [`fit_clique_upright`];
//!    `upright_fallback`) unless the row matches itself shifted; still degenerate
//!    (coincident centroids, a vertical line), or tilted more than `max_tilt_deg` →
//!    `not_localized`;
//! 6. **icp**: point-to-plane ICP of the scan against the map's point map from the
//!    Kabsch pose; too few correspondences, a degenerate result, or a jump farther than
//!    `max_icp_shift_m` from the Kabsch pose → `not_localized`;
//! 7. **confidence** and **status**.
//!
//! Confidence, in [0, 1]:
//! `c = (1 − exp(−(|C| − min_clique + 1) / clique_scale)) · min(1, (|C| / n_seg) / inlier_share_full) · f`
//! where |C| is the clique size, n_seg the query segments, f the ICP fitness (share of
//! the used scan points with a map point within `icp.min_correspondence_m` at the final
//! pose). `localized` needs `c ≥ confidence_threshold`. A pose that passed every check
//! but falls below the threshold is reported with its confidence as `not_localized`;
//! every other refusal has confidence 0 and no pose.
//!
//! **Camera fusion** ([`Localizer::set_fused`], [`Localizer::localize_with_camera`]): with
//! a camera image of the scan and a map built with fused descriptors, the segments in the
//! camera's view ([`crate::describe::fused::patches_in_view`]) are described with the
//! fused LiDAR–vision model only and matched against the map's fused descriptors; the
//! others with the LiDAR model against the LiDAR descriptors. Both sets of candidates go
//! into one consistency graph. The two descriptor spaces have different distance scales,
//! so each keeps its own nearest candidates: the LiDAR ones the nearest `max_candidates`
//! (as without a camera), the fused ones (`fused_k` map neighbours per in-view segment)
//! the nearest `max_candidates / 2` beside them (the
//! clique solver is sized for both by [`Localizer::set_fused`]). With
//! [`LocalizerConfig::fused_lidar_in_view`] (the default) the segments in view are also
//! described and matched with the LiDAR model, so the LiDAR candidates are those of the
//! LiDAR-only way and the fused ones come on top. Without a camera image, or with no segment in view,
//! the scan goes exactly the LiDAR-only way of [`Localizer::localize`]. A camera image
//! with a map without fused descriptors falls back to LiDAR only (a warning on stderr,
//! once).
//!
//! Every buffer is allocated in [`Localizer::new`] (and [`Localizer::set_fused`]).

use crate::cloud::Point;
use crate::describe::fused::{CameraFrame, FusedDescriber, Inputs, patches_in_view};
use crate::describe::onnx::OnnxError;
use crate::describe::{DescribeError, SegmentDescriber};
use crate::map::Map;
use crate::matching::{MatchError, MatchIndex, Matcher};
use crate::pose::{
    Degeneracy, Icp, IcpConfig, KabschConfig, PoseError, fit_clique, fit_clique_upright,
};
use crate::segment::{SegmentError, SegmentationConfig, Segmenter};
use crate::sensor::SensorModel;
use crate::verify::{Candidate, CliqueSolver, VerifyError};
use nalgebra::{Isometry3, Matrix6};
use std::time::Instant;

/// Localizer settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizerConfig {
    /// Segmentation.
    pub segmentation: SegmentationConfig,
    /// Map neighbours per query segment.
    pub k: usize,
    /// Most candidate correspondences verified (the nearest in descriptor space first).
    pub max_candidates: usize,
    /// Consistency tolerance ε on pairwise centroid distances, metres.
    pub epsilon_m: f32,
    /// Fewest clique members for a pose.
    pub min_clique: usize,
    /// Branch-and-bound nodes per clique search; past it the largest clique found so far
    /// is used (20,000: the learned describers' dense graphs ran to 200,000, 0.6 s at p90,
    /// for the same poses to 2 mm; README, "Localization").
    pub clique_budget: u64,
    /// Kabsch degeneracy thresholds.
    pub kabsch: KabschConfig,
    /// ICP refinement.
    pub icp: IcpConfig,
    /// An ICP result farther than this from the Kabsch pose is refused, metres.
    pub max_icp_shift_m: f64,
    /// `clique_scale` of the confidence formula.
    pub clique_scale: f64,
    /// `inlier_share_full` of the confidence formula.
    pub inlier_share_full: f64,
    /// Default confidence threshold for `localized`.
    pub confidence_threshold: f64,
    /// A clique pose whose up axis tilts farther than this from the map's is refused
    /// (ground vehicles in gravity-aligned maps), degrees; 180 disables the check.
    pub max_tilt_deg: f64,
    /// When the clique's centroids are collinear, fit an upright pose (heading and position,
    /// [`fit_clique_upright`]) and let ICP refine all six degrees of freedom (ground
    /// vehicles in gravity-aligned maps).
    pub upright_fallback: bool,
    /// Factor on ICP's covariance σ²(JᵀWJ)⁻¹ in the reported covariance (see
    /// [`COVARIANCE_SCALE`]).
    pub covariance_scale: f64,
    /// With a camera: also describe the segments in view with the LiDAR model and match
    /// them against the LiDAR descriptors, beside their fused candidates (`false`: in-view
    /// segments run the fused model only, the fastest).
    pub fused_lidar_in_view: bool,
    /// Map neighbours per query segment in the fused descriptor space (0: `k`). 10 by
    /// default: on the demo drive (urban-loop seed 1) with the LiDAR candidates beside
    /// them, recall at full precision was 0.978 with 60 (= `k`), 0.9855 with 10 and 20,
    /// 0.984 with 5 (LiDAR only: 0.9855); see models/fused.md.
    pub fused_k: usize,
}

/// Default [`LocalizerConfig::covariance_scale`]: ICP's σ²(JᵀWJ)⁻¹ treats the N
/// point-to-plane residuals as independent, but they are not: neighbouring scan points
/// land on the same map surfaces, whose voxelised points and PCA normals carry one shared
/// error, and the map's 0.2 m voxel centroids quantise every residual on a surface alike.
/// With N_eff independent residuals the covariance is (N/N_eff)·σ²(JᵀWJ)⁻¹. N/N_eff was
/// measured as the mean normalised estimation error squared (NEES, δᵀΣ⁻¹δ, 6 for a
/// calibrated 6-D Gaussian) divided by 6: on the demo drive (urban-loop seed 1, 676
/// correct localized scans) the raw covariance gave mean NEES 44.3, i.e. N/N_eff ≈ 7.4;
/// validated out of sample in the README (urban-loop seed 2) and by
/// `tests/localize_covariance.rs`.
pub const COVARIANCE_SCALE: f64 = 7.4;

/// Largest [`LocalizerConfig::max_candidates`]: the clique solver's buffers grow with
/// its square (a colour table of c(c+1)/2 entries of 8 bytes, for c = 1.5 × this with a
/// fused model: 151 MB at 4096; 100,000 candidates would need 40 GB).
pub const MAX_CANDIDATES_LIMIT: usize = 4096;

/// `max_candidates` must be in 1..=[`MAX_CANDIDATES_LIMIT`] ([`LocalizerError::Setting`]).
pub fn check_max_candidates(max_candidates: usize) -> Result<(), LocalizerError> {
    if (1..=MAX_CANDIDATES_LIMIT).contains(&max_candidates) {
        return Ok(());
    }
    Err(LocalizerError::Setting {
        name: "max_candidates",
        value: max_candidates,
        max: MAX_CANDIDATES_LIMIT,
        why: " (the clique solver's memory grows with its square)",
    })
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            segmentation: SegmentationConfig::default(),
            k: 60,
            max_candidates: 1500,
            epsilon_m: 0.6,
            min_clique: 4,
            clique_budget: 20_000,
            kabsch: KabschConfig {
                min_points: 3,
                min_spread_m: 0.5,
                min_axis_ratio: 0.1,
            },
            icp: IcpConfig::default(),
            max_icp_shift_m: 2.0,
            clique_scale: 3.0,
            inlier_share_full: 0.08,
            confidence_threshold: 0.35,
            max_tilt_deg: 30.0,
            upright_fallback: true,
            covariance_scale: COVARIANCE_SCALE,
            fused_lidar_in_view: true,
            fused_k: 10,
        }
    }
}

/// Why a scan was not localized, or that it was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutcomeStatus {
    /// A pose above the confidence threshold.
    Localized,
    /// No pose worth trusting.
    NotLocalized,
    /// The scan had no segments.
    NoSegments,
}

/// Wall time per stage, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimes {
    /// Segmentation.
    pub segment: f64,
    /// Description.
    pub describe: f64,
    /// kNN matching.
    pub matching: f64,
    /// Consistency graph and maximum clique.
    pub verify: f64,
    /// Kabsch.
    pub pose: f64,
    /// ICP.
    pub icp: f64,
    /// The whole call.
    pub total: f64,
    /// Of `describe`: the fused description of the segments in the camera's view
    /// (patches and the fused model); 0 when no camera image was used.
    pub fused: f64,
}

impl StageTimes {
    /// `(name, ms)` pairs, for the results file's `stage_ms`.
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            ("segment", self.segment),
            ("describe", self.describe),
            ("match", self.matching),
            ("verify", self.verify),
            ("pose", self.pose),
            ("icp", self.icp),
            ("total", self.total),
        ]
    }
}

/// Why a scan was not localized: a typed value, so the per-scan path formats nothing;
/// its `Display` gives the text.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// The segmenter found no segment.
    NoSegments,
    /// The largest consistent clique is too small.
    SmallClique {
        /// Members found.
        size: usize,
        /// Members needed (`min_clique`).
        needed: usize,
    },
    /// Kabsch on the clique failed (degenerate centroids).
    CliquePose(crate::pose::PoseError),
    /// The clique pose is tilted beyond `max_tilt_deg`.
    Tilt {
        /// Tilt of the pose's up axis.
        tilt_deg: f64,
        /// The limit.
        limit_deg: f64,
    },
    /// The clique lies along one line and another shift along it is about as well
    /// supported (by at least `min_clique` and all but one of the clique's members: a
    /// row of repeated objects): the position along the row is not determined.
    AmbiguousRow {
        /// The best-supported other shift along the row, metres.
        shift_m: f64,
        /// Clique members with a candidate at that shift.
        support: usize,
    },
    /// ICP failed.
    Icp(crate::pose::PoseError),
    /// ICP gave a non-finite pose.
    NonFiniteIcp,
    /// ICP's geometry is degenerate.
    IcpDegenerate {
        /// Condition ratio of the information matrix.
        condition: f64,
    },
    /// ICP moved too far from the clique pose.
    IcpShift {
        /// The move.
        shift_m: f64,
        /// The limit (`max_icp_shift_m`).
        limit_m: f64,
    },
    /// The pose passed every check but its confidence is below the threshold.
    LowConfidence {
        /// Its confidence.
        confidence: f64,
        /// The threshold.
        threshold: f64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NoSegments => write!(f, "the scan has no segments"),
            Refusal::SmallClique { size, needed } => {
                write!(
                    f,
                    "largest consistent clique has {size} members, {needed} needed"
                )
            }
            Refusal::CliquePose(e) => write!(f, "clique pose: {e}"),
            Refusal::Tilt {
                tilt_deg,
                limit_deg,
            } => {
                write!(
                    f,
                    "clique pose tilts {tilt_deg:.1}° from upright (limit {limit_deg}°)"
                )
            }
            Refusal::AmbiguousRow { shift_m, support } => write!(
                f,
                "the clique lies along one line and a shift of {shift_m:.2} m along it is \
                 supported by {support} members: position along the row undetermined"
            ),
            Refusal::Icp(e) => write!(f, "ICP: {e}"),
            Refusal::NonFiniteIcp => write!(f, "ICP gave a non-finite pose"),
            Refusal::IcpDegenerate { condition } => {
                write!(f, "ICP geometry is degenerate (condition {condition:.2e})")
            }
            Refusal::IcpShift { shift_m, limit_m } => {
                write!(
                    f,
                    "ICP moved {shift_m:.2} m from the clique pose (limit {limit_m} m)"
                )
            }
            Refusal::LowConfidence {
                confidence,
                threshold,
            } => {
                write!(f, "confidence {confidence:.3} below {threshold}")
            }
        }
    }
}

/// The outcome of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizationOutcome {
    /// Status.
    pub status: OutcomeStatus,
    /// `T_map_sensor` when a finite pose was estimated (also for refused ones).
    pub t_map_sensor: Option<Isometry3<f64>>,
    /// Confidence in [0, 1].
    pub confidence: f64,
    /// 6×6 covariance of the pose: ICP's ([`crate::pose::IcpResult::covariance`]: the
    /// right-perturbation twist in the sensor frame) times `covariance_scale`.
    pub covariance: Option<Matrix6<f64>>,
    /// Query segments.
    pub segments: usize,
    /// Query segments described with the fused model (in the camera's view).
    pub fused_segments: usize,
    /// Candidate correspondences.
    pub candidates: usize,
    /// Clique size.
    pub clique: usize,
    /// The clique search proved its clique the largest; false when it stopped at
    /// `clique_budget` with the largest found so far (or did not run).
    pub clique_proven: bool,
    /// ICP fitness (0 when ICP did not run).
    pub icp_fitness: f64,
    /// Why it was refused, when it was.
    pub reason: Option<Refusal>,
    /// Per-stage timings.
    pub stage_ms: StageTimes,
}

impl LocalizationOutcome {
    /// The status name as in the results schema.
    pub fn status_str(&self) -> &'static str {
        match self.status {
            OutcomeStatus::Localized => "localized",
            OutcomeStatus::NotLocalized => "not_localized",
            OutcomeStatus::NoSegments => "no_segments",
        }
    }
}

/// Errors that stop the localizer (bad configuration or input, not a failed scan).
#[derive(Debug, thiserror::Error)]
pub enum LocalizerError {
    /// Segmentation failed.
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// Description failed.
    #[error(transparent)]
    Describe(#[from] DescribeError),
    /// Matching failed.
    #[error(transparent)]
    Match(#[from] MatchError),
    /// Verification failed.
    #[error(transparent)]
    Verify(#[from] VerifyError),
    /// The fused describer or a camera image failed.
    #[error(transparent)]
    Fused(#[from] OnnxError),
    /// The fused describer does not fit the map's fused descriptors.
    #[error(
        "fused model '{model}' (sha256 {sha}, dim {dim}) does not match the map's fused \
         descriptors of '{map_model}' (sha256 {map_sha}, dim {map_dim}): rebuild the map with \
         this fused model or localize with the map's"
    )]
    FusedModelMismatch {
        /// Describer model.
        model: String,
        /// Its SHA-256, hex.
        sha: String,
        /// Its dimension.
        dim: usize,
        /// The map's fused model.
        map_model: String,
        /// Its SHA-256, hex.
        map_sha: String,
        /// The map's fused dimension.
        map_dim: usize,
    },
    /// The model given as fused model does not take LiDAR and image inputs.
    #[error("model '{model}' is not a fused LiDAR–vision model (inputs {inputs:?})")]
    NotFused {
        /// The model.
        model: String,
        /// Its inputs.
        inputs: Inputs,
    },
    /// A setting out of its range.
    #[error("localizer setting {name} = {value} is outside 1..={max}{why}")]
    Setting {
        /// The setting (`LocalizerConfig` field).
        name: &'static str,
        /// Its value.
        value: usize,
        /// Its largest allowed value.
        max: usize,
        /// Why the limit exists.
        why: &'static str,
    },
    /// The describer does not fit the map.
    #[error(
        "descriptor model '{model}' (sha256 {sha}, dim {dim}) does not match the map's \
         '{map_model}' (sha256 {map_sha}, dim {map_dim}): rebuild the map with this model or \
         localize with the map's{map_model_hint}"
    )]
    ModelMismatch {
        /// Describer model.
        model: String,
        /// Its SHA-256, hex.
        sha: Box<str>,
        /// Describer dimension.
        dim: usize,
        /// Map model.
        map_model: String,
        /// Its SHA-256, hex.
        map_sha: Box<str>,
        /// Map dimension.
        map_dim: usize,
        /// How to name the map's model, where this build makes it without a file:
        /// ` (--model eigen, config map.model = "eigen")`; empty otherwise.
        map_model_hint: Box<str>,
    },
}

/// The localizer: a map, a describer and every buffer of the pipeline.
pub struct Localizer {
    map: Map,
    describer: Box<dyn SegmentDescriber>,
    config: LocalizerConfig,
    segmenter: Segmenter,
    matcher: Matcher,
    index: MatchIndex,
    solver: CliqueSolver,
    icp: Icp,
    descriptors: Vec<f32>,
    centroids: Vec<[f32; 3]>,
    candidates: Vec<Candidate>,
    order: Vec<(f32, u32, u32)>,
    shifts: Vec<(f32, u32)>,
    member_counts: Vec<u32>,
    fused: FusedState,
}

/// The fused path's model, index and buffers.
struct FusedPath {
    describer: FusedDescriber,
    index: MatchIndex,
    matcher: Matcher,
    /// Fused descriptors of the segments in view (in `in_view` order).
    descriptors: Vec<f32>,
    /// LiDAR descriptors of the other segments, contiguous (in `others` order).
    lidar_queries: Vec<f32>,
    patches: Vec<u8>,
    in_view: Vec<u32>,
    others: Vec<u32>,
    skip: Vec<bool>,
}

enum FusedState {
    /// No fused model set.
    Off,
    /// A fused model was set but the map has no fused descriptors (`warned`: the
    /// fall-back was reported).
    MapHasNone {
        warned: bool,
    },
    Ready(Box<FusedPath>),
}

impl std::fmt::Debug for Localizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Localizer")
            .field("map_segments", &self.map.segments.len())
            .field("model", &self.describer.model_id())
            .field("config", &self.config)
            .finish()
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Localizer {
    /// A localizer for `map` with `describer` (which must be the map's model), scans
    /// from `sensor` (and `source_sensor` when the clouds were recorded with another
    /// table, e.g. `hdl64` clouds at `hdl64-16`).
    pub fn new(
        map: Map,
        describer: Box<dyn SegmentDescriber>,
        sensor: &SensorModel,
        source_sensor: Option<&SensorModel>,
        config: LocalizerConfig,
    ) -> Result<Self, LocalizerError> {
        if describer.model_id() != map.meta.model_id
            || describer.model_sha256() != map.meta.model_sha256
            || describer.dim() != map.meta.dim
        {
            return Err(LocalizerError::ModelMismatch {
                model: describer.model_id().to_string(),
                sha: crate::describe::hex(&describer.model_sha256()).into(),
                dim: describer.dim(),
                map_model: map.meta.model_id.clone(),
                map_sha: crate::describe::hex(&map.meta.model_sha256).into(),
                map_dim: map.meta.dim,
                map_model_hint: crate::describe::model_name_hint(
                    &map.meta.model_id,
                    &map.meta.model_sha256,
                ),
            });
        }
        check_max_candidates(config.max_candidates)?;
        let mut segmenter = Segmenter::new(sensor, config.segmentation.clone())?;
        segmenter.set_source_sensor(source_sensor)?;
        let max_seg = config.segmentation.max_segments;
        let dim = describer.dim();
        let k = config.k.max(1);
        Ok(Localizer {
            matcher: Matcher::new(k, dim, max_seg),
            index: MatchIndex::build(&map.segments.descriptors, dim),
            solver: CliqueSolver::new(config.max_candidates, config.clique_budget),
            icp: Icp::new(config.icp),
            descriptors: vec![0.0; max_seg * dim],
            centroids: Vec::with_capacity(max_seg),
            candidates: Vec::with_capacity(max_seg * k),
            order: Vec::with_capacity(max_seg * k),
            shifts: Vec::with_capacity(config.max_candidates),
            member_counts: Vec::with_capacity(config.max_candidates),
            fused: FusedState::Off,
            segmenter,
            map,
            describer,
            config,
        })
    }

    /// Uses `describer` (a fused LiDAR–vision model, [`Inputs::Fused`]) for the segments
    /// in a camera's view in [`Localizer::localize_with_camera`]. Returns whether fusion
    /// is active: `false` when the map has no fused descriptors (queries with a camera then
    /// go the LiDAR-only way). A map whose fused descriptors come from another model (id,
    /// SHA-256 or dimension) is an error, as is a model that is not fused.
    pub fn set_fused(&mut self, describer: FusedDescriber) -> Result<bool, LocalizerError> {
        if describer.inputs() != Inputs::Fused {
            return Err(LocalizerError::NotFused {
                model: describer.model_id().to_string(),
                inputs: describer.inputs(),
            });
        }
        let Some(mf) = &self.map.fused else {
            self.fused = FusedState::MapHasNone { warned: false };
            return Ok(false);
        };
        let m = &mf.meta;
        if m.model_id != describer.model_id()
            || crate::describe::hex(&m.model_sha256) != describer.model_sha256()
            || m.dim != describer.dim()
        {
            return Err(LocalizerError::FusedModelMismatch {
                model: describer.model_id().to_string(),
                sha: describer.model_sha256().to_string(),
                dim: describer.dim(),
                map_model: m.model_id.clone(),
                map_sha: crate::describe::hex(&m.model_sha256),
                map_dim: m.dim,
            });
        }
        let max_seg = self.config.segmentation.max_segments;
        let fdim = describer.dim();
        let plen = 3 * describer.patch_size() * describer.patch_size();
        let dim = self.describer.dim();
        // Room for the fused candidates beside the LiDAR ones.
        let k = self.config.k.max(1);
        let cap = self.config.max_candidates + self.config.max_candidates / 2;
        self.solver = CliqueSolver::new(cap, self.config.clique_budget);
        self.order
            .reserve((2 * max_seg * k).saturating_sub(self.order.len()));
        self.candidates
            .reserve((2 * max_seg * k).saturating_sub(self.candidates.len()));
        self.shifts.reserve(cap.saturating_sub(self.shifts.len()));
        self.member_counts
            .reserve(cap.saturating_sub(self.member_counts.len()));
        self.fused = FusedState::Ready(Box::new(FusedPath {
            index: MatchIndex::build(&mf.descriptors, fdim),
            matcher: Matcher::new(
                if self.config.fused_k == 0 {
                    k
                } else {
                    self.config.fused_k
                },
                fdim,
                max_seg,
            ),
            descriptors: vec![0.0; max_seg * fdim],
            lidar_queries: vec![0.0; max_seg * dim],
            patches: vec![0; max_seg * plen],
            in_view: Vec::with_capacity(max_seg),
            others: Vec::with_capacity(max_seg),
            skip: vec![false; max_seg],
            describer,
        }));
        Ok(true)
    }

    /// True when scans with a camera image use the fused model.
    pub fn fusion_active(&self) -> bool {
        matches!(self.fused, FusedState::Ready(_))
    }

    /// The map.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The configuration.
    pub fn config(&self) -> &LocalizerConfig {
        &self.config
    }

    /// The candidate correspondences of the last [`Localizer::localize`] call (query and
    /// map segment indices and centroids); empty when that scan had no segments.
    pub fn last_candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// The segmentation of the scan of the last [`Localizer::localize`] call (`None`
    /// before the first and when segmenting it failed).
    pub fn last_segments(&self) -> Option<crate::segment::SegmentsView<'_>> {
        self.segmenter.last_view()
    }

    /// The maximum clique of the last [`Localizer::localize`] call: indices into
    /// [`Localizer::last_candidates`]; empty when there were no candidates.
    pub fn last_clique(&self) -> &[u32] {
        if self.candidates.is_empty() {
            &[]
        } else {
            self.solver.clique()
        }
    }

    /// For a clique along one line with the pose `t`: the best-supported shift along
    /// the line (map frame) other than zero, and how many clique members have a
    /// candidate map segment at it (within `epsilon_m` of the member moved by the shift).
    /// A row of repeated objects matches itself shifted by its spacing, so the clique
    /// then fixes the position along the row no better than that shifted alternative.
    fn row_ambiguity(&mut self, t: &Isometry3<f64>) -> Option<(f64, usize)> {
        let clique = self.solver.clique();
        let eps = f64::from(self.config.epsilon_m);
        // The line: principal axis of the clique's map centroids.
        let v =
            |a: [f32; 3]| nalgebra::Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
        let n = clique.len() as f64;
        let mut mu = nalgebra::Vector3::zeros();
        for &c in clique {
            mu += v(self.candidates.get(c as usize)?.map_centroid);
        }
        mu /= n;
        let mut scatter = nalgebra::Matrix3::zeros();
        for &c in clique {
            let d = v(self.candidates[c as usize].map_centroid) - mu;
            scatter += d * d.transpose();
        }
        let eig = scatter.symmetric_eigen();
        let (imax, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        let u = eig.eigenvectors.column(imax).into_owned();
        self.shifts.clear();
        for (member, &c) in clique.iter().enumerate() {
            let me = &self.candidates[c as usize];
            let p = t * nalgebra::Point3::from(v(me.query_centroid));
            for other in &self.candidates {
                if other.query != me.query || other.map == me.map {
                    continue;
                }
                let d = v(other.map_centroid) - p.coords;
                let along = d.dot(&u);
                if along.abs() <= 2.0 * eps || (d - along * u).norm() > eps {
                    continue;
                }
                if self.shifts.len() < self.shifts.capacity() {
                    self.shifts.push((along as f32, member as u32));
                }
            }
        }
        self.shifts.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        // Most distinct members within a window of 2ε of shifts (sliding window with a
        // count per member).
        self.member_counts.clear();
        self.member_counts.resize(clique.len(), 0);
        let mut distinct = 0usize;
        let mut best: Option<(f64, usize)> = None;
        let mut lo = 0;
        for hi in 0..self.shifts.len() {
            let m = self.shifts[hi].1 as usize;
            if self.member_counts[m] == 0 {
                distinct += 1;
            }
            self.member_counts[m] += 1;
            while f64::from(self.shifts[hi].0 - self.shifts[lo].0) > 2.0 * eps {
                let m = self.shifts[lo].1 as usize;
                self.member_counts[m] -= 1;
                if self.member_counts[m] == 0 {
                    distinct -= 1;
                }
                lo += 1;
            }
            if best.is_none_or(|(_, s)| distinct > s) {
                best = Some((f64::from(self.shifts[hi].0), distinct));
            }
        }
        best
    }

    /// Localizes one scan (sensor frame).
    pub fn localize(&mut self, points: &[Point]) -> Result<LocalizationOutcome, LocalizerError> {
        self.localize_with_camera(points, None)
    }

    /// Localizes one scan (sensor frame) with, when given, the camera image taken with it
    /// (see the module documentation; `None` is [`Localizer::localize`]).
    pub fn localize_with_camera(
        &mut self,
        points: &[Point],
        camera: Option<&CameraFrame<'_>>,
    ) -> Result<LocalizationOutcome, LocalizerError> {
        let t_all = Instant::now();
        let mut out = LocalizationOutcome {
            status: OutcomeStatus::NotLocalized,
            t_map_sensor: None,
            confidence: 0.0,
            covariance: None,
            segments: 0,
            fused_segments: 0,
            candidates: 0,
            clique: 0,
            clique_proven: false,
            icp_fitness: 0.0,
            reason: None,
            stage_ms: StageTimes::default(),
        };
        let dim = self.describer.dim();

        // 1. Segment.
        let t = Instant::now();
        let view = self.segmenter.segment(points, None)?;
        out.segments = view.len();
        out.stage_ms.segment = ms(t);
        if view.is_empty() {
            self.candidates.clear();
            out.status = OutcomeStatus::NoSegments;
            out.reason = Some(Refusal::NoSegments);
            out.stage_ms.total = ms(t_all);
            return Ok(out);
        }
        self.centroids.clear();
        self.centroids.extend(view.iter().map(|s| s.info.centroid));

        let n = view.len();
        if camera.is_some()
            && let FusedState::MapHasNone { warned } = &mut self.fused
            && !*warned
        {
            *warned = true;
            eprintln!(
                "warning: the map has no fused descriptors (built without --camera): \
                 localizing with LiDAR descriptors only"
            );
        }
        // Segments in the camera's view, with their patches.
        let t = Instant::now();
        let mut fused_path = None;
        let mut patches_ms = 0.0;
        if let (Some(cam), FusedState::Ready(f)) = (camera, &mut self.fused) {
            let size = f.describer.patch_size();
            patches_in_view(size, cam, &view, &mut f.in_view, &mut f.patches)?;
            patches_ms = ms(t);
            if !f.in_view.is_empty() {
                fused_path = Some(f);
            }
        }

        let t = if let Some(f) = fused_path {
            // 2. Describe: in view with the fused model, the others with the LiDAR one.
            let nv = f.in_view.len();
            out.fused_segments = nv;
            let fdim = f.describer.dim();
            f.skip[..n].fill(false);
            if !self.config.fused_lidar_in_view {
                for &i in &f.in_view {
                    f.skip[i as usize] = true;
                }
            }
            self.describer.describe_except(
                &view,
                &f.skip[..n],
                &mut self.descriptors[..n * dim],
            )?;
            let plen = 3 * f.describer.patch_size() * f.describer.patch_size();
            let t_view = Instant::now();
            f.describer.describe_view(
                &view,
                &f.in_view,
                &f.patches[..nv * plen],
                &mut f.descriptors[..nv * fdim],
            )?;
            out.stage_ms.fused = patches_ms + ms(t_view);
            f.others.clear();
            for i in 0..n {
                if !f.skip[i] {
                    let k = f.others.len();
                    f.others.push(i as u32);
                    f.lidar_queries[k * dim..(k + 1) * dim]
                        .copy_from_slice(&self.descriptors[i * dim..(i + 1) * dim]);
                }
            }
            out.stage_ms.describe = ms(t);

            // 3. Match each set in its own space.
            let t = Instant::now();
            let no = f.others.len();
            self.order.clear();
            if no > 0 {
                self.matcher.knn_indexed(
                    &self.index,
                    &self.map.segments.descriptors,
                    &f.lidar_queries[..no * dim],
                )?;
                for (q, &seg) in f.others.iter().enumerate() {
                    for nb in self.matcher.neighbours(q) {
                        self.order.push((nb.distance_sq, seg, nb.map));
                    }
                }
            }
            if self.order.len() > self.config.max_candidates {
                self.order
                    .select_nth_unstable_by(self.config.max_candidates, |a, b| a.0.total_cmp(&b.0));
                self.order.truncate(self.config.max_candidates);
            }
            let n_lidar = self.order.len();
            if let Some(mf) = &self.map.fused {
                f.matcher
                    .knn_indexed(&f.index, &mf.descriptors, &f.descriptors[..nv * fdim])?;
                for (q, &seg) in f.in_view.iter().enumerate() {
                    for nb in f.matcher.neighbours(q) {
                        let Some(&m) = mf.segments.get(nb.map as usize) else {
                            continue;
                        };
                        self.order.push((nb.distance_sq, seg, m));
                    }
                }
            }
            // The fused candidates: the nearest `max_candidates / 2` of them, beside the
            // LiDAR ones (truncated on their own, as in the LiDAR-only way).
            let budget = self.config.max_candidates / 2;
            let fused_part = &mut self.order[n_lidar..];
            if fused_part.len() > budget {
                fused_part.select_nth_unstable_by(budget, |a, b| a.0.total_cmp(&b.0));
                self.order.truncate(n_lidar + budget);
            }
            t
        } else {
            // 2. Describe.
            self.describer
                .describe(&view, &mut self.descriptors[..n * dim])?;
            out.stage_ms.describe = ms(t);

            // 3. Match.
            let t = Instant::now();
            self.matcher.knn_indexed(
                &self.index,
                &self.map.segments.descriptors,
                &self.descriptors[..n * dim],
            )?;
            self.order.clear();
            for q in 0..n {
                for nb in self.matcher.neighbours(q) {
                    self.order.push((nb.distance_sq, q as u32, nb.map));
                }
            }
            if self.order.len() > self.config.max_candidates {
                self.order
                    .select_nth_unstable_by(self.config.max_candidates, |a, b| a.0.total_cmp(&b.0));
                self.order.truncate(self.config.max_candidates);
            }
            t
        };
        self.candidates.clear();
        for &(_, q, m) in &self.order {
            self.candidates.push(Candidate {
                query: q,
                map: m,
                query_centroid: self.centroids[q as usize],
                map_centroid: self.map.segments.centroids[m as usize],
            });
        }
        out.candidates = self.candidates.len();
        out.stage_ms.matching = ms(t);

        // 4. Verify.
        let t = Instant::now();
        self.solver
            .build_graph(&self.candidates, self.config.epsilon_m)?;
        let stats = self.solver.solve();
        out.clique = stats.size;
        out.clique_proven = stats.proven_maximum;
        out.stage_ms.verify = ms(t);
        if stats.size < self.config.min_clique.max(3) {
            out.reason = Some(Refusal::SmallClique {
                size: stats.size,
                needed: self.config.min_clique,
            });
            out.stage_ms.total = ms(t_all);
            return Ok(out);
        }

        // 5. Pose from all clique correspondences.
        let t = Instant::now();
        let full = fit_clique(&self.candidates, self.solver.clique(), &self.config.kabsch);
        let tilt = |f: &crate::pose::RigidFit| {
            let up = f.t_map_sensor.rotation * nalgebra::Vector3::z();
            up.z.clamp(-1.0, 1.0).acos().to_degrees()
        };
        // A clique along one line leaves the rotation about the line free: for an upright
        // vehicle, fit heading and position only. (A well-conditioned full fit that tilts
        // contradicts the upright vehicle itself and is refused below.)
        let mut upright = false;
        let fit = match full {
            Err(PoseError::Degenerate(Degeneracy::Collinear { .. }))
                if self.config.upright_fallback =>
            {
                upright = true;
                fit_clique_upright(&self.candidates, self.solver.clique(), &self.config.kabsch)
            }
            other => other,
        };
        if upright
            && let Ok(f) = &fit
            && let Some((shift_m, support)) = self.row_ambiguity(&f.t_map_sensor)
            && support >= self.config.min_clique.max(stats.size.saturating_sub(1))
        {
            out.stage_ms.pose = ms(t);
            out.reason = Some(Refusal::AmbiguousRow { shift_m, support });
            out.stage_ms.total = ms(t_all);
            return Ok(out);
        }
        out.stage_ms.pose = ms(t);
        let fit = match fit {
            Ok(f) => f,
            Err(e) => {
                out.reason = Some(Refusal::CliquePose(e));
                out.stage_ms.total = ms(t_all);
                return Ok(out);
            }
        };

        let tilt_deg = tilt(&fit);
        if tilt_deg > self.config.max_tilt_deg {
            out.reason = Some(Refusal::Tilt {
                tilt_deg,
                limit_deg: self.config.max_tilt_deg,
            });
            out.stage_ms.total = ms(t_all);
            return Ok(out);
        }

        // 6. ICP.
        let t = Instant::now();
        let icp = self
            .icp
            .refine(&self.map.point_map, points, &fit.t_map_sensor);
        out.stage_ms.icp = ms(t);
        let icp = match icp {
            Ok(r) => r,
            Err(e) => {
                out.reason = Some(Refusal::Icp(e));
                out.stage_ms.total = ms(t_all);
                return Ok(out);
            }
        };
        let finite = icp
            .t_map_sensor
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
            && icp
                .t_map_sensor
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite())
            && icp.covariance.iter().all(|v| v.is_finite());
        if !finite {
            out.reason = Some(Refusal::NonFiniteIcp);
            out.stage_ms.total = ms(t_all);
            return Ok(out);
        }
        out.icp_fitness = icp.fitness;

        // 7. Confidence and status.
        let c = &self.config;
        let size = stats.size as f64;
        let s_clique = 1.0 - (-(size - c.min_clique as f64 + 1.0) / c.clique_scale).exp();
        let s_inlier = ((size / n as f64) / c.inlier_share_full).min(1.0);
        let confidence = (s_clique * s_inlier * icp.fitness).clamp(0.0, 1.0);
        let shift =
            (icp.t_map_sensor.translation.vector - fit.t_map_sensor.translation.vector).norm();
        out.stage_ms.total = ms(t_all);
        if icp.degenerate {
            out.reason = Some(Refusal::IcpDegenerate {
                condition: icp.condition_ratio,
            });
            return Ok(out);
        }
        if shift > c.max_icp_shift_m {
            out.reason = Some(Refusal::IcpShift {
                shift_m: shift,
                limit_m: c.max_icp_shift_m,
            });
            return Ok(out);
        }
        // Only a pose that passed every check is reported (with its confidence).
        out.t_map_sensor = Some(icp.t_map_sensor);
        out.covariance = Some(icp.covariance * c.covariance_scale);
        out.confidence = confidence;
        if confidence >= c.confidence_threshold {
            out.status = OutcomeStatus::Localized;
        } else {
            out.reason = Some(Refusal::LowConfidence {
                confidence,
                threshold: c.confidence_threshold,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::describe::EigenDescriber;
    use crate::map::{MapBuildConfig, MapBuilder};
    use crate::segment::synth::{Aabb, scan};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const GROUND_Z: f32 = -1.7;

    /// A street of boxes of random sizes on both sides (world frame).
    fn street(seed: u64) -> Vec<Aabb> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut boxes = Vec::new();
        let mut x = -20.0f32;
        while x < 90.0 {
            for side in [-1.0f32, 1.0] {
                let w = rng.random_range(0.3..3.0);
                let d = rng.random_range(0.3..3.0);
                let h = rng.random_range(0.8..4.0);
                let y0 = side * rng.random_range(5.0..12.0);
                let x0 = x + rng.random_range(0.0..3.0);
                boxes.push(Aabb {
                    min: [x0, y0 - d / 2.0, GROUND_Z],
                    max: [x0 + w, y0 + d / 2.0, GROUND_Z + h],
                });
            }
            x += rng.random_range(5.0..8.0);
        }
        boxes
    }

    /// The boxes in the frame of a sensor at `t` with yaw a multiple of 90°
    /// (`quarter_turns`), and the pose `T_world_sensor`.
    fn view(boxes: &[Aabb], t: [f32; 3], quarter_turns: i32) -> (Vec<Aabb>, Isometry3<f64>) {
        let yaw = quarter_turns as f64 * std::f64::consts::FRAC_PI_2;
        let pose = Isometry3::from_parts(
            Translation3::new(f64::from(t[0]), f64::from(t[1]), f64::from(t[2])),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        let inv = pose.inverse();
        let local = boxes
            .iter()
            .map(|b| {
                let p = |x: f32, y: f32, z: f32| {
                    let q = inv * nalgebra::Point3::new(f64::from(x), f64::from(y), f64::from(z));
                    [q.x as f32, q.y as f32, q.z as f32]
                };
                let a = p(b.min[0], b.min[1], b.min[2]);
                let c = p(b.max[0], b.max[1], b.max[2]);
                Aabb {
                    min: [a[0].min(c[0]), a[1].min(c[1]), a[2].min(c[2])],
                    max: [a[0].max(c[0]), a[1].max(c[1]), a[2].max(c[2])],
                }
            })
            .collect();
        (local, pose)
    }

    fn sensor() -> SensorModel {
        SensorModel::by_name("vlp16").expect("vlp16")
    }

    fn build_map(boxes: &[Aabb], positions: &[[f32; 3]]) -> Map {
        let s = sensor();
        let mut seg = Segmenter::new(&s, SegmentationConfig::default()).expect("segmenter");
        let mut d = EigenDescriber::new();
        let mut b = MapBuilder::new(
            d.model_id(),
            d.model_sha256(),
            d.dim(),
            "vlp16",
            MapBuildConfig::default(),
        );
        let mut scratch = Vec::new();
        for (i, p) in positions.iter().enumerate() {
            let (local, pose) = view(boxes, *p, 0);
            let (pts, _) = scan(&s, Some(GROUND_Z - p[2]), &local);
            b.add_points(&mut seg, &mut d, &mut scratch, i as u32, &pose, &pts)
                .expect("add");
        }
        b.finish().expect("map")
    }

    fn try_localizer(map: Map) -> Result<Localizer, LocalizerError> {
        Localizer::new(
            map,
            Box::new(EigenDescriber::new()),
            &sensor(),
            None,
            LocalizerConfig::default(),
        )
    }

    fn localizer(map: Map) -> Localizer {
        try_localizer(map).expect("localizer")
    }

    #[test]
    fn localizes_in_a_map_of_the_same_street_with_known_poses() {
        let boxes = street(3);
        let positions: Vec<[f32; 3]> = (0..30).map(|i| [i as f32 * 2.5, 0.0, 0.0]).collect();
        let map = build_map(&boxes, &positions);
        // Merging: 30 scans see each box many times; the map holds far fewer segments
        // than observations.
        let observations: u32 = map.segments.observations.iter().sum();
        assert!(
            (map.segments.len() as f64) < 0.5 * f64::from(observations),
            "{} segments from {observations} observations",
            map.segments.len()
        );
        let mut loc = localizer(map);
        for (t, turns) in [
            ([13.3f32, 0.6, 0.0], 0),
            ([41.0, -0.8, 0.0], 1),
            ([60.2, 0.3, 0.0], 2),
        ] {
            let (local, truth) = view(&boxes, t, turns);
            let (pts, _) = scan(&sensor(), Some(GROUND_Z), &local);
            let o = loc.localize(&pts).expect("localize");
            assert_eq!(o.status, OutcomeStatus::Localized, "{t:?}: {o:?}");
            let est = o.t_map_sensor.expect("pose");
            let dt = (est.translation.vector - truth.translation.vector).norm();
            let dr = (est.rotation.inverse() * truth.rotation)
                .angle()
                .to_degrees();
            assert!(dt < 0.1 && dr < 0.5, "{t:?} yaw {turns}×90°: {dt} m {dr}°");
            assert!(o.confidence >= loc.config().confidence_threshold && o.confidence <= 1.0);
            assert!(o.covariance.expect("cov").iter().all(|v| v.is_finite()));
            assert!(o.clique >= loc.config().min_clique);
        }
        // A place the map has never seen (another street) is not accepted.
        let other = street(99);
        let (local, _) = view(&other, [20.0, 0.0, 0.0], 0);
        let (pts, _) = scan(&sensor(), Some(GROUND_Z), &local);
        let o = loc.localize(&pts).expect("localize");
        assert_ne!(o.status, OutcomeStatus::Localized, "{o:?}");
    }

    #[test]
    fn a_clique_search_cut_by_its_budget_says_so() {
        let boxes = street(3);
        let positions: Vec<[f32; 3]> = (0..30).map(|i| [i as f32 * 2.5, 0.0, 0.0]).collect();
        let (local, _) = view(&boxes, [13.3, 0.6, 0.0], 0);
        let (pts, _) = scan(&sensor(), Some(GROUND_Z), &local);
        let run = |clique_budget: u64| {
            let config = LocalizerConfig {
                clique_budget,
                ..LocalizerConfig::default()
            };
            let map = build_map(&boxes, &positions);
            let mut loc = Localizer::new(
                map,
                Box::new(EigenDescriber::new()),
                &sensor(),
                None,
                config,
            )
            .expect("localizer");
            loc.localize(&pts).expect("localize")
        };
        let full = run(LocalizerConfig::default().clique_budget);
        assert!(full.clique_proven, "{full:?}");
        assert_eq!(full.status, OutcomeStatus::Localized, "{full:?}");
        // One expansion cannot prove a clique of several members the largest.
        let cut = run(1);
        assert!(!cut.clique_proven, "{cut:?}");
        assert!(
            cut.clique <= full.clique,
            "{} > {}",
            cut.clique,
            full.clique
        );
    }

    #[test]
    fn max_candidates_outside_its_range_is_refused_by_name() {
        let boxes = street(3);
        let with = |max_candidates: usize| {
            let config = LocalizerConfig {
                max_candidates,
                ..LocalizerConfig::default()
            };
            let map = build_map(&boxes, &[[0.0, 0.0, 0.0]]);
            Localizer::new(
                map,
                Box::new(EigenDescriber::new()),
                &sensor(),
                None,
                config,
            )
        };
        for value in [0, MAX_CANDIDATES_LIMIT + 1, 100_000] {
            let err = with(value).expect_err("out of range");
            assert!(
                matches!(err, LocalizerError::Setting { name: "max_candidates", value: v, max: MAX_CANDIDATES_LIMIT, .. } if v == value),
                "{err}"
            );
            assert!(err.to_string().contains("max_candidates"), "{err}");
        }
        let loc = with(MAX_CANDIDATES_LIMIT);
        assert!(loc.is_ok(), "{:?}", loc.err());
    }

    #[test]
    fn a_scan_of_bare_ground_has_no_segments() {
        let boxes = street(3);
        let map = build_map(&boxes, &[[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]);
        let mut loc = localizer(map);
        let (pts, _) = scan(&sensor(), Some(GROUND_Z), &[]);
        assert!(pts.len() > 1000);
        let o = loc.localize(&pts).expect("localize");
        assert_eq!(o.status, OutcomeStatus::NoSegments);
        assert!(o.t_map_sensor.is_none() && o.confidence == 0.0);
        let o = loc.localize(&[]).expect("empty scan");
        assert_eq!(o.status, OutcomeStatus::NoSegments);
    }

    #[test]
    fn identical_posts_in_a_row_are_not_localized() {
        // Equal posts every 4 m along one line: every shift along the row explains the
        // matches, the clique centroids are collinear.
        let boxes: Vec<Aabb> = (0..25)
            .map(|i| {
                let x = i as f32 * 4.0;
                Aabb {
                    min: [x, 6.0, GROUND_Z],
                    max: [x + 0.4, 6.4, GROUND_Z + 2.5],
                }
            })
            .collect();
        let positions: Vec<[f32; 3]> = (0..20).map(|i| [i as f32 * 2.0, 0.0, 0.0]).collect();
        let mut loc = localizer(build_map(&boxes, &positions));
        let (local, _) = view(&boxes, [30.0, 0.0, 0.0], 0);
        let (pts, _) = scan(&sensor(), Some(GROUND_Z), &local);
        let o = loc.localize(&pts).expect("localize");
        assert_eq!(o.status, OutcomeStatus::NotLocalized, "{o:?}");
        if let Some(t) = o.t_map_sensor {
            assert!(t.translation.vector.iter().all(|v| v.is_finite()));
        }
        // The full fit finds the centroids collinear; the upright fit finds the row
        // matching itself shifted by a multiple of the post spacing (4 m).
        assert!(
            matches!(
                o.reason,
                Some(Refusal::AmbiguousRow { shift_m, support })
                    if shift_m.abs() > 3.0
                        && (shift_m / 4.0 - (shift_m / 4.0).round()).abs() < 0.2
                        && support >= 4
            ),
            "{:?}",
            o.reason
        );
    }

    #[test]
    fn a_row_of_different_objects_localizes_with_the_upright_fit() {
        // Boxes of random sizes at irregular spacing along one side of the road only: the
        // clique centroids are collinear, the full fit is degenerate, the upright fit
        // (and no shifted copy of the row) fixes the pose.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut boxes = Vec::new();
        let mut x = -20.0f32;
        while x < 90.0 {
            let w = rng.random_range(0.4..3.0);
            let d = rng.random_range(0.4..2.0);
            let h = rng.random_range(0.8..3.5);
            boxes.push(Aabb {
                min: [x, 7.0 - d / 2.0, GROUND_Z],
                max: [x + w, 7.0 + d / 2.0, GROUND_Z + h],
            });
            x += w + rng.random_range(2.0..7.0);
        }
        let positions: Vec<[f32; 3]> = (0..30).map(|i| [i as f32 * 2.5, 0.0, 0.0]).collect();
        let (local, truth) = view(&boxes, [33.4, 0.4, 0.0], 0);
        let (pts, _) = scan(&sensor(), Some(GROUND_Z), &local);
        let mut loc = localizer(build_map(&boxes, &positions));
        let o = loc.localize(&pts).expect("localize");
        assert_eq!(o.status, OutcomeStatus::Localized, "{o:?}");
        let est = o.t_map_sensor.expect("pose");
        let dt = (est.translation.vector - truth.translation.vector).norm();
        assert!(dt < 0.1, "{dt} m");
        // Without the upright fit the same clique is refused as collinear.
        let mut strict = Localizer::new(
            build_map(&boxes, &positions),
            Box::new(EigenDescriber::new()),
            &sensor(),
            None,
            LocalizerConfig {
                upright_fallback: false,
                ..LocalizerConfig::default()
            },
        )
        .expect("localizer");
        let o = strict.localize(&pts).expect("localize");
        assert!(
            matches!(
                o.reason,
                Some(Refusal::CliquePose(PoseError::Degenerate(
                    Degeneracy::Collinear { .. }
                )))
            ),
            "{:?}",
            o.reason
        );
    }

    #[test]
    fn a_describer_of_another_model_is_refused() {
        let boxes = street(3);
        let refusal = |map: Map| try_localizer(map).expect_err("mismatch").to_string();
        let mut map = build_map(&boxes, &[[0.0, 0.0, 0.0]]);
        map.meta.model_id = "onnx-test".to_string();
        let msg = refusal(map);
        assert!(msg.contains("onnx-test"), "{msg}");
        // Same id and dimension, another file (e.g. the model re-exported): refused, and the
        // message tells the two apart by their SHA-256.
        let mut map = build_map(&boxes, &[[0.0, 0.0, 0.0]]);
        let ours = crate::describe::hex(&map.meta.model_sha256);
        map.meta.model_sha256[0] ^= 0xff;
        let theirs = crate::describe::hex(&map.meta.model_sha256);
        let msg = refusal(map);
        assert!(msg.contains(&ours) && msg.contains(&theirs), "{msg}");
        assert!(msg.contains("rebuild the map"), "{msg}");
        // Neither map's model is one this build makes: no `--model` is offered for them.
        assert!(!msg.contains("--model"), "{msg}");
        // An eigen map and the default describer (eigen+int): the message names the
        // `--model` and the config value that fit the map.
        let e = Localizer::new(
            build_map(&boxes, &[[0.0, 0.0, 0.0]]),
            crate::describe::by_name(crate::describe::DEFAULT_MODEL).expect("default"),
            &sensor(),
            None,
            LocalizerConfig::default(),
        )
        .expect_err("an eigen map refuses eigen+int");
        let msg = e.to_string();
        assert!(
            msg.contains("'eigen-v1+int-v1'")
                && msg.contains("the map's 'eigen-v1'")
                && msg.contains("(--model eigen, config map.model = \"eigen\")"),
            "{msg}"
        );
    }
}
