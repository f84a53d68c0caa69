//! Single-scan segmentation on the range image (depth clustering, Bogoslavskyi &
//! Stachniss), allocation-free per frame.
//!
//! A [`Segmenter`] is built once from a [`SensorModel`] and a [`SegmentationConfig`] and
//! owns every buffer: the range image (`rings × columns` cells), cell labels, the cluster
//! queue, per-point bookkeeping for up to `max_points_per_frame` points and the segment
//! arena (`max_segments` segments, `max_segment_points` points in all). A frame that would
//! exceed them is truncated and counted in [`FrameCounters`], never reallocated.
//!
//! Per frame: (1) each point goes to a cell — its ring from the driver's
//! [`RingColumn`] or, for an unordered cloud, from its elevation with the beam table
//! ([`SensorModel::nearest_ring`], tabulated; optionally seen from a raised origin with
//! a recovery table, see [`KITTI_HDL64_RING_ORIGIN_Z_M`]; never by counting azimuth
//! wrap-arounds); its column from its azimuth; when two points share a cell the nearer
//! is kept. (2) Ground cells are removed (module `ground`: Savitzky–Golay-smoothed
//! column angles). (3) Remaining cells are labelled as the connected components of
//! their 4-neighbourhood, wrapping in azimuth (one scan with union-find; the clusters a
//! breadth-first search finds); neighbours with ranges d₁ ≥ d₂ separated by the beam angle α join when
//! β = atan2(d₂ sin α, d₁ − d₂ cos α) > θ. (4) Clusters outside the point-count and
//! extent limits are dropped; every input point whose cell belongs to a kept cluster
//! (and whose range is within `cell_join_m` of the cell's return) becomes a point of
//! that segment.
//!
//! Two additions to the published method, both in [`SegmentationConfig`]: neighbours
//! farther apart than `max(max_join_distance_m, join_distance_spacings · d₂ · α)`
//! (defaults 0.7 m and 1.5 return spacings) never join, and holes of up to
//! `max_gap_cells` / `max_gap_rows` empty cells are bridged (unordered clouds leave
//! holes). The defaults were chosen on SemanticKITTI 00 and 05, frames 0–9 (the only
//! labelled frames here), at `hdl64-16`: without the cap mean purity is 0.87 / 0.84
//! and completeness 0.74 / 0.68 (00 / 05), with it 0.93 / 0.93 and 0.55 / 0.51, the
//! Euclidean baseline's 0.925 / 0.923 and 0.46 / 0.47; see `oneshot eval segmentation`.
//!
//! A third addition: **fragment merging** (`merge_*` keys), after the labelling and
//! before the size filters, joins clusters whose cells are near in the image and in 3D
//! (union-find over cluster labels), in two passes limited by `merge_max_cells` so that
//! only fragments gather; without the limit, in one pass over the runs of one cluster's
//! cells along the rows (`MergeCtx::by_runs`: the merged sets do not depend on the order
//! the pairs are tested in, so only where two clusters meet is looked at). It is off by
//! default (`merge_distance_m` 0): at 0.5 m it
//! raised completeness on real KITTI at 16 beams only a little (0.551 → 0.568 on 00)
//! and cost the localizer the KITTI 05 revisit. Porous
//! objects (the simulator's tree crowns) need more: `daemon/assets/segmentation/
//! merge-porous.json` (1.0 m or 1 return spacing, 4 columns, no size limit,
//! `max_extent_m` 200, `min_points` 15), tuned on the simulated urban-loop mapping drive
//! (seed 1, `sequences/00` frames 0–199: purity 0.959, completeness 0.885), measured on
//! the query drive `sequences/01` (all 692 scans: 0.958 / 0.875) and on seed 2's query
//! drive (0.959 / 0.894), gathers them but costs purity on real KITTI (0.907 / 0.902 at
//! `hdl64-16` for 00 / 05, below the baseline), so it is not the default.
//!
//! A **height gate** (`merge_min_height_m`, `merge_min_mean_height_m`) lets two clusters
//! merge only when both lie off the ground (near it, different things touch), and a
//! **foot trim** (`GroundConfig::trim_m`) takes the returns just above the ground as
//! ground. Both are off by default; `daemon/assets/segmentation/merge-above-ground.json`
//! turns them on with porous merging: simulated urban-loop query drive 0.960 / 0.867,
//! real KITTI at `hdl64-16` 0.944 / 0.648 (00) and 0.934 / 0.537 (05) against the
//! baseline's 0.931 / 0.436 and 0.933 / 0.480 (README, issue #3).
//!
//! Extents are axis-aligned boxes in the sensor frame. `min_points`/`max_points`
//! count range-image cells (a segment's points can be more: returns that lost their
//! cell to a nearer one join it).

pub mod euclidean;
pub mod features;
pub(crate) mod ground;
mod lanes;
pub mod synth;

use crate::cloud::Point;
use crate::sensor::SensorModel;
pub use features::EigenFeatures;
use lanes::Lanes;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Ring recovery for KITTI's HDL-64E `.bin` clouds: elevations are taken from a virtual
/// origin this far above the LiDAR frame's origin. The HDL-64E's lasers sit in two
/// blocks above and below the frame origin, so the elevation seen from the origin drifts
/// with range (by +1.2° at 3 m); from 0.2 m up it does far less. Chosen on
/// `05/000000–000009` (storage order gives the true rings there): 0.15 m → 76 %,
/// 0.2 m → 82 %, 0.25 m → 72 % of points on their true ring (fit on even, tested on odd
/// frames), against 50 % for the plain `hdl64` table from the origin.
pub const KITTI_HDL64_RING_ORIGIN_Z_M: f32 = 0.2;

/// The beam elevations seen from [`KITTI_HDL64_RING_ORIGIN_Z_M`]: median per true ring
/// over the returns beyond 3 m (horizontal) of `05/000000–000009`; top ring first, ring
/// `k` is ring `k` of `hdl64`.
pub const KITTI_HDL64_RECOVERY_ELEVATIONS_DEG: [f32; 64] = [
    1.953, 1.590, 1.320, 0.885, 0.592, 0.193, -0.077, -0.441, -0.794, -1.193, -1.487, -1.827,
    -2.202, -2.541, -2.869, -3.233, -3.538, -3.936, -4.217, -4.591, -4.918, -5.256, -5.617, -5.967,
    -6.339, -6.687, -7.012, -7.302, -7.696, -8.077, -8.331, -8.734, -9.398, -9.969, -10.482,
    -10.910, -11.420, -12.097, -12.635, -13.103, -13.608, -14.069, -14.666, -15.240, -15.848,
    -16.341, -16.885, -17.281, -17.945, -18.497, -19.126, -19.614, -20.156, -20.589, -21.090,
    -21.682, -22.205, -22.865, -23.380, -23.818, -24.293, -24.956, -25.476, -25.992,
];

/// A point's place in the range image, as a driver reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RingColumn {
    /// Row, 0 = highest beam.
    pub ring: u16,
    /// Azimuth column, 0 at azimuth +180°, clockwise seen from above.
    pub column: u16,
}

/// Ground-removal parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// Remove ground at all.
    pub enabled: bool,
    /// Savitzky–Golay window over a column's angles (1, 5, 7, 9 or 11 rows).
    pub savgol_window: usize,
    /// A return is ground when its smoothed inclination is below this.
    pub max_angle_deg: f32,
    /// The lowest return of a column starts a ground chain only below this height
    /// (sensor frame).
    pub max_start_z_m: f32,
    /// A return continues a ground chain when within this height of the last ground one.
    pub max_step_m: f32,
    /// A return whose smoothed angle is steep but whose own angle to the return below is
    /// flat is still ground when within this height of the last ground return (0 = off).
    pub raw_rescue_m: f32,
    /// Foot trim: a return off the ground less than this above the last ground return
    /// below it in its column (or below that return) is ground too: the residue the
    /// angle test leaves at kerbs, on raised verges and at objects' feet, which joins
    /// what stands there into one cluster. 0 = off (the default).
    pub trim_m: f32,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            savgol_window: 5,
            max_angle_deg: 10.0,
            max_start_z_m: -1.0,
            max_step_m: 0.3,
            raw_rescue_m: 0.1,
            trim_m: 0.0,
        }
    }
}

/// Segmentation parameters; every buffer is sized from these and the sensor table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentationConfig {
    /// Depth-clustering threshold θ: neighbours join when β exceeds it.
    pub theta_deg: f32,
    /// Tolerance beyond the outermost beams for ring recovery from elevation.
    pub ring_tolerance_deg: f32,
    /// Unordered clouds: elevations are measured from `(0, 0, ring_origin_z_m)`
    /// ([`KITTI_HDL64_RING_ORIGIN_Z_M`] for KITTI; 0 for ideal sensors).
    pub ring_origin_z_m: f32,
    /// Unordered clouds: the beam elevations seen from that origin, when they differ
    /// from the table's ([`KITTI_HDL64_RECOVERY_ELEVATIONS_DEG`] for KITTI); one per ring
    /// of the table the cloud was recorded with, descending.
    pub ring_recovery_elevations_deg: Option<Vec<f32>>,
    /// At the first frame, more than this share of valid points outside the beam table
    /// is an error (the cloud does not fit the table); later frames count them.
    pub max_outside_table_share: f32,
    /// Ground removal.
    pub ground: GroundConfig,
    /// A point that lost its cell to a nearer return joins that cell's segment when
    /// its range is within this of the cell's.
    pub cell_join_m: f32,
    /// Look this many empty cells further along a row or column for a neighbour (0 =
    /// strict 4-neighbourhood). Unordered clouds leave holes in the image.
    pub max_gap_cells: usize,
    /// The same along a column (across rings).
    pub max_gap_rows: usize,
    /// Neighbours farther apart than this (3D) never join; 0 = no limit.
    pub max_join_distance_m: f32,
    /// The cap grows with range: it is at least this many times the nearer range times
    /// the beam angle between the two (the spacing of returns on a surface facing the
    /// sensor); 0 = a fixed cap.
    pub join_distance_spacings: f32,
    /// Fragment merging (after the labelling, before the size filters):
    /// two clusters merge when a cell of one and a cell of the other lie within
    /// `merge_rows` rows and `merge_cols` columns of each other in the range image and
    /// their returns are closer (3D) than `max(merge_distance_m, merge_spacings · d₂ ·
    /// α)` (d₂ the nearer range, α the beam angle between the two cells). This joins
    /// what the β test splits: porous tree crowns (returns scattered in depth),
    /// facades broken at recesses and occlusion shadows. 0 = off, the default: with
    /// 0.5 m it raised completeness on real KITTI at 16 beams a little (0.551 → 0.568)
    /// but cost the localizer the KITTI 05 revisit (`tests/localize_kitti.rs`); the
    /// porous preset (`daemon/assets/segmentation/merge-porous.json`) turns it on.
    pub merge_distance_m: f32,
    /// See `merge_distance_m`: the growth with range, in return spacings (0 = fixed).
    pub merge_spacings: f32,
    /// See `merge_distance_m`: rows looked at below each cell (0 = same row only).
    pub merge_rows: usize,
    /// See `merge_distance_m`: columns looked at on each side of each cell.
    pub merge_cols: usize,
    /// See `merge_distance_m`: the size (cells) below which a cluster of the β test is
    /// a fragment. Merging runs twice: first only fragments merge with fragments (the
    /// scattered returns of a tree crown gather into one crown), then what is still
    /// smaller than this (as merged) joins its neighbours. Two clusters that are both
    /// this large never merge, so established objects that touch (a crown and a
    /// facade, a trunk and its crown, a car and a pole) stay apart; 0 = no limit
    /// (one pass, anything merges).
    pub merge_max_cells: usize,
    /// Fragment merging by footprint: two clusters whose cells are within the merge
    /// window (as for `merge_distance_m`, with the same passes and size limit) also
    /// merge when their horizontal (x, y) boxes, grown by this, overlap, however far
    /// apart the two cells are in 3D: the pieces of a porous crown stacked over one
    /// footprint. 0 = off (the default).
    pub merge_footprint_m: f32,
    /// Height gate of fragment merging (with `merge_distance_m` or `merge_footprint_m`):
    /// when set, two clusters of the β test merge only when both lie off the ground,
    /// their lowest returns at least this high (m) above the ground under them, or
    /// both their mean heights at least `merge_min_mean_height_m`. Near the ground,
    /// different things touch (a hedge and a fence, a bush and a kerb, a car and the
    /// ground left by ground removal); higher up, what touches is mostly one object (a
    /// tree crown, a facade). The ground under a cell is the last ground return below
    /// it in its column (in a column without one, the frame's mean ground height; in a
    /// frame without ground returns, no pair passes the gate). `None` (the default):
    /// no gate.
    pub merge_min_height_m: Option<f32>,
    /// See `merge_min_height_m`: the mean height (m) over the ground above which two
    /// clusters pass the gate whatever their lowest returns; `None`: this test is off.
    pub merge_min_mean_height_m: Option<f32>,
    /// Clusters with fewer range-image cells are dropped.
    pub min_points: usize,
    /// Clusters with more range-image cells are dropped.
    pub max_points: usize,
    /// Clusters whose largest axis-aligned extent is below this are dropped.
    pub min_extent_m: f32,
    /// Clusters whose largest horizontal extent is above this are dropped.
    pub max_extent_m: f32,
    /// Segments kept per frame at most.
    pub max_segments: usize,
    /// Points in all segments of a frame at most (the arena).
    pub max_segment_points: usize,
    /// Input points handled per frame at most.
    pub max_points_per_frame: usize,
}

impl Default for SegmentationConfig {
    fn default() -> Self {
        Self {
            theta_deg: 10.0,
            ring_tolerance_deg: 1.0,
            ring_origin_z_m: 0.0,
            ring_recovery_elevations_deg: None,
            max_outside_table_share: 0.05,
            ground: GroundConfig::default(),
            cell_join_m: 0.5,
            max_gap_cells: 1,
            max_gap_rows: 1,
            max_join_distance_m: 0.7,
            join_distance_spacings: 1.5,
            merge_distance_m: 0.0,
            merge_spacings: 0.0,
            merge_rows: 1,
            merge_cols: 2,
            merge_max_cells: 15,
            merge_footprint_m: 0.0,
            merge_min_height_m: None,
            merge_min_mean_height_m: None,
            min_points: 30,
            max_points: 50_000,
            min_extent_m: 0.2,
            max_extent_m: 30.0,
            max_segments: 1024,
            max_segment_points: 200_000,
            max_points_per_frame: 200_000,
        }
    }
}

impl SegmentationConfig {
    /// The above-ground preset, `daemon/assets/segmentation/merge-above-ground.json`
    /// (embedded): fragment merging gated by height over the ground, with the foot trim
    /// (issue #3; for 16-beam sensors, see the README).
    pub fn above_ground() -> Self {
        serde_json::from_str(include_str!(
            "../../assets/segmentation/merge-above-ground.json"
        ))
        .expect("the embedded merge-above-ground.json parses (segment::tests)")
    }
}

/// Errors from segmentation.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// The configuration is unusable.
    #[error("invalid segmentation config: {0}")]
    Config(String),
    /// The layout slice does not match the points.
    #[error("layout has {layout} entries for {points} points")]
    LayoutLength {
        /// Entries in the layout.
        layout: usize,
        /// Points given.
        points: usize,
    },
    /// The cloud does not fit the beam table (first frame only).
    #[error(
        "cloud does not fit sensor table '{sensor}': {outside} of {valid} valid points \
         have elevations outside {lo_deg:.2}..{hi_deg:.2} deg (first outside: point {first} \
         at {first_deg:.2} deg)"
    )]
    OutsideTable {
        /// Sensor table name.
        sensor: String,
        /// Points outside.
        outside: usize,
        /// Valid points.
        valid: usize,
        /// Lowest accepted elevation.
        lo_deg: f32,
        /// Highest accepted elevation.
        hi_deg: f32,
        /// Index of the first point outside.
        first: usize,
        /// Its elevation.
        first_deg: f32,
    },
}

/// What happened to the points of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FrameCounters {
    /// Points given.
    pub input_points: usize,
    /// Skipped: a coordinate NaN or infinite.
    pub skipped_non_finite: usize,
    /// Skipped: range zero (or below 1 mm).
    pub skipped_zero_range: usize,
    /// Skipped: elevation outside the beam table, or ring/column outside the image.
    pub skipped_outside_table: usize,
    /// Skipped: on a ring the sensor table drops (e.g. `hdl64-16` from 64 beams).
    pub skipped_dropped_ring: usize,
    /// Points that lost their cell to a nearer return.
    pub cell_collisions: usize,
    /// Cells labelled ground.
    pub ground_cells: usize,
    /// Clusters found before filtering.
    pub clusters: usize,
    /// Points beyond `max_points_per_frame`, ignored.
    pub truncated_points: usize,
    /// Segments beyond `max_segments`, dropped.
    pub truncated_segments: usize,
    /// Segment points beyond the arena, dropped.
    pub truncated_segment_points: usize,
}

/// One segment, borrowed from the segmenter.
#[derive(Debug, Clone, Copy)]
pub struct Segment<'a> {
    /// Its points.
    pub points: &'a [Point],
    /// Their indices into the input slice.
    pub indices: &'a [u32],
    /// Summary.
    pub info: &'a SegmentInfo,
}

/// Per-segment summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SegmentInfo {
    /// Mean of its points, sensor frame.
    pub centroid: [f32; 3],
    /// Axis-aligned (sensor frame) bounding box minimum.
    pub min: [f32; 3],
    /// Axis-aligned (sensor frame) bounding box maximum.
    pub max: [f32; 3],
    /// Eigenvalue features of its covariance.
    pub features: EigenFeatures,
    /// Range-image cells of the cluster.
    pub cells: u32,
    offset: u32,
    len: u32,
}

impl SegmentInfo {
    /// Axis-aligned extent (max − min) in x, y, z.
    pub fn extent_m(&self) -> [f32; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
}

/// The segments of one frame, borrowed from the [`Segmenter`].
#[derive(Debug, Clone, Copy)]
pub struct SegmentsView<'a> {
    infos: &'a [SegmentInfo],
    points: &'a [Point],
    indices: &'a [u32],
    point_segment: &'a [u32],
    point_cell: &'a [u32],
    cols: usize,
    /// Counters of the frame.
    pub counters: FrameCounters,
}

impl<'a> SegmentsView<'a> {
    /// Number of segments.
    pub fn len(&self) -> usize {
        self.infos.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.infos.is_empty()
    }

    /// Segment `i`.
    pub fn get(&self, i: usize) -> Option<Segment<'a>> {
        let info = self.infos.get(i)?;
        let r = info.offset as usize..(info.offset + info.len) as usize;
        Some(Segment {
            points: self.points.get(r.clone())?,
            indices: self.indices.get(r)?,
            info,
        })
    }

    /// All segments.
    pub fn iter(&self) -> impl Iterator<Item = Segment<'a>> + '_ {
        (0..self.infos.len()).filter_map(|i| self.get(i))
    }

    /// Per input point: its segment index, [`POINT_GROUND`], or [`POINT_NONE`].
    pub fn point_segments(&self) -> &'a [u32] {
        self.point_segment
    }

    /// Per input point: true when it was placed in the range image (not skipped as
    /// invalid, outside the table, on a dropped ring or beyond the point limit).
    pub fn point_used(&self, i: usize) -> bool {
        self.point_cell.get(i).is_some_and(|&c| c != EMPTY)
    }

    /// Per input point: the range-image cell it was placed in, as the ring and column a
    /// driver would report (`None` where [`Self::point_used`] is false). Giving these as
    /// the layout of the same points gives the same segments.
    pub fn point_ring_column(&self, i: usize) -> Option<RingColumn> {
        let cell = *self.point_cell.get(i).filter(|&&c| c != EMPTY)? as usize;
        Some(RingColumn {
            ring: u16::try_from(cell / self.cols).ok()?,
            column: u16::try_from(cell % self.cols).ok()?,
        })
    }
}

/// Label of a point in no segment.
pub const POINT_NONE: u32 = u32::MAX;
/// Label of a point on ground.
pub const POINT_GROUND: u32 = u32::MAX - 1;

const EMPTY: u32 = u32::MAX;
const LABEL_NONE: u32 = 0;
const LABEL_GROUND: u32 = u32::MAX;
/// Label of a cell without a return (so that the labelling reads one array per
/// neighbour); cluster labels count up from 1 and stay below it.
const LABEL_EMPTY: u32 = u32::MAX - 1;

/// The range-image segmenter; see the module documentation.
pub struct Segmenter {
    sensor: SensorModel,
    cfg: SegmentationConfig,
    rows: usize,
    cols: usize,
    /// sin/cos of the vertical angle between row r and row r+k (k = 1..=gap+1).
    row_sin: Vec<f32>,
    row_cos: Vec<f32>,
    col_sin: Vec<f32>,
    col_cos: Vec<f32>,
    tan_theta: f32,
    /// The table the cloud was recorded with, when it differs from ours (e.g. `hdl64`
    /// for an `hdl64-16` segmenter), and the map from its rings to our rows.
    source: Option<(SensorModel, Vec<Option<u16>>)>,
    /// x, y, z and range of each cell's return (one record, so that the labelling's
    /// joining test reads one cache line per neighbour).
    cell_xyzr: Vec<[f32; 4]>,
    /// Ring lookup for unordered clouds: `sin(elevation)` bins → our row,
    /// [`LUT_DROPPED`] or [`LUT_OUTSIDE`]; see [`RingLut`].
    lut: RingLut,
    /// Column search for unordered clouds; see [`ColumnEdges`].
    col_edges: ColumnEdges,
    cell_label: Vec<u32>,
    /// Labelling: union-find parent per provisional label, and its final label.
    prov_parent: Vec<u32>,
    prov_final: Vec<u32>,
    queue: Vec<u32>,
    /// The cells the labelling gave a label and their provisional labels, in row-major
    /// order (the gathering walks these instead of testing every cell of the image
    /// again, and reads the labels in order rather than from the image).
    labelled: Vec<[u32; 2]>,
    /// Labelling: per column, the row and label of its last return so far.
    up_scratch: Vec<[u32; 2]>,
    cluster_start: Vec<u32>,
    cluster_keep: Vec<u32>,
    /// Union-find parent per cluster label (fragment merging), and per root its cell
    /// count (then segment id) and box (`root_box`).
    parent: Vec<u32>,
    root_cells: Vec<u32>,
    /// Cells of each cluster of the β test.
    cluster_cells: Vec<u32>,
    /// Per root its box, min and max: with fragment merging of x, y and z (the fourth
    /// entry unused); without, per cluster of the cells' whole x, y, z and range records
    /// (one SIMD operation each; the range is not used). One buffer for both.
    root_box: Vec<[[f32; 4]; 2]>,
    /// Per cluster of the β test, its horizontal box (min x, min y, max x, max y),
    /// for merging by footprint.
    cluster_xy: Vec<[f32; 4]>,
    /// With the height gate (`merge_min_height_m`): per cell the height of the ground
    /// under it (NaN: none below in its column), per column the last ground height
    /// seen, and per cluster of the β test its lowest and mean height over the ground.
    /// Empty without the gate.
    cell_ground_z: Vec<f32>,
    column_ground_z: Vec<f32>,
    cluster_height: Vec<[f32; 2]>,
    /// Diagnostics only ([`Self::set_merge_allowed`]).
    merge_allowed: Option<std::collections::HashSet<(u32, u32)>>,
    /// Diagnostics only: fill the queue (`cluster_start`, `queue`, `queue_end`) when
    /// merging by runs too, which does not need it.
    queue_for_diagnostics: bool,
    /// The end of the last cluster's cells in `queue` (with merging; diagnostics).
    queue_end: usize,
    /// Fragment merging without a size limit: the runs of cells of one cluster along
    /// each row (first and last column, packed as `first | last << 16`, and the label),
    /// row by row; where each row's runs start (one more entry than rows); and per row
    /// looked at below, the first run that can still touch the next run's window. Empty
    /// otherwise.
    merge_runs: Vec<[u32; 2]>,
    merge_row_runs: Vec<u32>,
    merge_cursor: Vec<u32>,
    /// sin of the vertical angle between row r and row r+k (k = 0..=merge_rows).
    merge_row_sin: Vec<f32>,
    merge_col_sin: Vec<f32>,
    /// Returns that fell in each cell this frame (read only for cells with one).
    cell_points: Vec<u32>,
    /// Per cluster (root, after merging) the returns of its cells: at least the points
    /// of its segment, so the arena can be laid out before the points are assigned.
    root_points: Vec<u32>,
    point_cell: Vec<u32>,
    point_range: Vec<f32>,
    point_segment: Vec<u32>,
    /// Per segment: its points (or, laying out by bounds, its `root_points`).
    seg_count: Vec<u32>,
    infos: Vec<SegmentInfo>,
    arena_points: Vec<Point>,
    arena_indices: Vec<u32>,
    ground_scratch: ground::GroundScratch,
    frames: u64,
    stage_s: StageTimes,
    /// Input points, arena length and counters of the last frame that succeeded (`None`
    /// before the first and after a failed one): what [`Segmenter::last_view`] returns.
    last: Option<(usize, usize, FrameCounters)>,
}

/// Wall-clock seconds of the stages of the last frame (for benchmarks and profiling).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Clearing buffers and placing points in the range image.
    pub projection_s: f64,
    /// Ground removal.
    pub ground_s: f64,
    /// Breadth-first labelling (without fragment merging, with the clusters' boxes).
    pub labelling_s: f64,
    /// Fragment merging (with the boxes of its roots) and the size/extent filters.
    pub merge_filter_s: f64,
    /// Points to segments, and per-segment centroid, box and features.
    pub segments_s: f64,
}

impl Segmenter {
    /// The KITTI HDL-64E ring-recovery model ([`KITTI_HDL64_RING_ORIGIN_Z_M`],
    /// [`KITTI_HDL64_RECOVERY_ELEVATIONS_DEG`]) set in `cfg`.
    pub fn with_kitti_hdl64_rings(mut cfg: SegmentationConfig) -> SegmentationConfig {
        cfg.ring_origin_z_m = KITTI_HDL64_RING_ORIGIN_Z_M;
        cfg.ring_recovery_elevations_deg = Some(KITTI_HDL64_RECOVERY_ELEVATIONS_DEG.to_vec());
        cfg
    }

    /// Builds a segmenter, allocating every buffer.
    pub fn new(sensor: &SensorModel, cfg: SegmentationConfig) -> Result<Self, SegmentError> {
        let bad = |s: &str| Err(SegmentError::Config(s.to_string()));
        let rows = sensor.rings();
        let cols = sensor.columns;
        if rows == 0 || cols == 0 || rows > u16::MAX as usize || cols > u16::MAX as usize {
            return bad("sensor table must have 1..65535 rings and columns");
        }
        if !(cfg.theta_deg > 0.0 && cfg.theta_deg < 90.0) {
            return bad("theta_deg must be in (0, 90)");
        }
        if !(cfg.ground.trim_m >= 0.0 && cfg.ground.trim_m.is_finite()) {
            return bad("ground.trim_m must be finite and >= 0");
        }
        if ground::savgol_weights(cfg.ground.savgol_window).is_none() {
            return bad("ground.savgol_window must be 1, 5, 7, 9 or 11");
        }
        if cfg.max_segments == 0 || cfg.max_points_per_frame == 0 {
            return bad("max_segments and max_points_per_frame must be > 0");
        }
        if cfg.min_points > cfg.max_points {
            return bad("min_points must be <= max_points");
        }
        // (The cell's own return then passes the test below by its range alone.)
        if cfg.cell_join_m < 0.0 {
            return bad("cell_join_m must be >= 0");
        }
        if [cfg.merge_min_height_m, cfg.merge_min_mean_height_m]
            .iter()
            .any(|h| h.is_some_and(|h| !h.is_finite()))
        {
            return bad("merge_min_height_m and merge_min_mean_height_m must be finite");
        }
        let gated = cfg.merge_min_height_m.is_some() || cfg.merge_min_mean_height_m.is_some();
        if cfg.max_points_per_frame >= u32::MAX as usize - 2 || rows * cols >= u32::MAX as usize - 2
        {
            return bad("too many points or cells");
        }
        let g = cfg.max_gap_rows + 1;
        let mut row_sin = vec![0.0; rows * g];
        let mut row_cos = vec![1.0; rows * g];
        for r in 0..rows {
            for k in 1..=g {
                if r + k < rows {
                    let a = (sensor.elevations_deg[r] - sensor.elevations_deg[r + k])
                        .abs()
                        .to_radians();
                    row_sin[r * g + k - 1] = a.sin();
                    row_cos[r * g + k - 1] = a.cos();
                }
            }
        }
        let step = sensor.azimuth_step_rad();
        let gc = cfg.max_gap_cells + 1;
        let col_sin = (1..=gc).map(|k| (step * k as f32).sin()).collect();
        let col_cos = (1..=gc).map(|k| (step * k as f32).cos()).collect();
        let mr = cfg.merge_rows + 1;
        let mut merge_row_sin = vec![0.0; rows * mr];
        for r in 0..rows {
            for k in 0..mr {
                if r + k < rows {
                    merge_row_sin[r * mr + k] = (sensor.elevations_deg[r]
                        - sensor.elevations_deg[r + k])
                        .abs()
                        .to_radians()
                        .sin();
                }
            }
        }
        let merge_col_sin = (0..=cfg.merge_cols)
            .map(|k| (step * k as f32).sin())
            .collect();
        let cells = rows * cols;
        let by_runs =
            (cfg.merge_distance_m > 0.0 || cfg.merge_footprint_m > 0.0) && cfg.merge_max_cells == 0;
        Ok(Self {
            sensor: sensor.clone(),
            rows,
            cols,
            row_sin,
            row_cos,
            col_sin,
            col_cos,
            tan_theta: cfg.theta_deg.to_radians().tan(),
            col_edges: ColumnEdges::new(cols, 1.0 / step),
            source: None,
            cell_xyzr: vec![[0.0; 4]; cells],
            // Recovery elevations for another table (e.g. 64 for an `hdl64-16` segmenter)
            // wait for `set_source_sensor`; until then unordered clouds are an error.
            lut: if cfg
                .ring_recovery_elevations_deg
                .as_ref()
                .is_none_or(|e| e.len() == rows)
            {
                RingLut::build(sensor, None, &cfg)?
            } else {
                RingLut::unset()
            },
            cell_label: vec![LABEL_EMPTY; cells],
            prov_parent: vec![0; cells + 1],
            prov_final: vec![0; cells + 1],
            queue: vec![0; cells],
            labelled: vec![[0; 2]; cells],
            up_scratch: vec![[0; 2]; cols],
            cluster_start: Vec::with_capacity(cells + 1),
            cluster_keep: Vec::with_capacity(cells + 2),
            parent: vec![0; cells + 1],
            root_cells: vec![0; cells + 1],
            cluster_cells: vec![0; cells + 1],
            root_box: vec![[[0.0; 4]; 2]; cells + 1],
            cluster_xy: vec![[0.0; 4]; cells + 1],
            cell_ground_z: vec![0.0; if gated { cells } else { 0 }],
            column_ground_z: vec![0.0; if gated { cols } else { 0 }],
            cluster_height: vec![[0.0; 2]; if gated { cells + 1 } else { 0 }],
            merge_allowed: None,
            queue_for_diagnostics: false,
            queue_end: 0,
            merge_runs: vec![[0; 2]; if by_runs { cells } else { 0 }],
            merge_row_runs: vec![0; if by_runs { rows + 1 } else { 0 }],
            merge_cursor: vec![0; if by_runs { cfg.merge_rows + 1 } else { 0 }],
            merge_row_sin,
            merge_col_sin,
            cell_points: vec![0; cells],
            root_points: vec![0; cells + 1],
            point_cell: vec![EMPTY; cfg.max_points_per_frame],
            point_range: vec![0.0; cfg.max_points_per_frame],
            point_segment: vec![POINT_NONE; cfg.max_points_per_frame],
            seg_count: vec![0; cfg.max_segments],
            infos: Vec::with_capacity(cfg.max_segments),
            arena_points: vec![Point::default(); cfg.max_segment_points],
            arena_indices: vec![0; cfg.max_segment_points],
            ground_scratch: ground::GroundScratch::new(rows),
            frames: 0,
            stage_s: StageTimes::default(),
            last: None,
            cfg,
        })
    }

    /// The segments of the last [`Segmenter::segment`] call, again (`None` before the first
    /// call and when the last one failed): for whoever needs the segmentation that another
    /// owner of the segmenter (the localizer) made, without segmenting twice.
    pub fn last_view(&self) -> Option<SegmentsView<'_>> {
        let (n, offset, counters) = self.last?;
        Some(SegmentsView {
            infos: &self.infos,
            points: &self.arena_points[..offset],
            indices: &self.arena_indices[..offset],
            point_segment: &self.point_segment[..n],
            point_cell: &self.point_cell[..n],
            cols: self.cols,
            counters,
        })
    }

    /// Stage times of the last frame.
    pub fn stage_times(&self) -> StageTimes {
        self.stage_s
    }

    /// The sensor table.
    pub fn sensor(&self) -> &SensorModel {
        &self.sensor
    }

    /// The configuration.
    pub fn config(&self) -> &SegmentationConfig {
        &self.cfg
    }

    /// Declares the table the clouds come from when it differs from the segmenter's
    /// (e.g. 64-beam `hdl64` clouds for an `hdl64-16` segmenter): rings are recovered
    /// on (or, with a layout, numbered by) `source`, and points on rings that our table
    /// lacks ([`SensorModel::ring_map_to`]) are discarded and counted. Errors when no ring
    /// of `source` is in our table.
    pub fn set_source_sensor(&mut self, source: Option<&SensorModel>) -> Result<(), SegmentError> {
        self.source = match source {
            None => None,
            Some(src) => {
                let map: Vec<Option<u16>> = src
                    .ring_map_to(&self.sensor)
                    .into_iter()
                    .map(|r| r.and_then(|r| u16::try_from(r).ok()))
                    .collect();
                if map.iter().all(Option::is_none) {
                    return Err(SegmentError::Config(format!(
                        "no ring of source table '{}' is in table '{}'",
                        src.name, self.sensor.name
                    )));
                }
                Some((src.clone(), map))
            }
        };
        self.lut = RingLut::build(
            self.source.as_ref().map_or(&self.sensor, |s| &s.0),
            self.source.as_ref().map(|s| &s.1[..]),
            &self.cfg,
        )?;
        self.frames = 0;
        Ok(())
    }

    /// The row an unordered cloud's point goes to (its ring from elevation, mapped to
    /// this table), or `None` when it is invalid, outside the table or on a dropped ring.
    pub fn ring_of(&self, p: &Point) -> Option<usize> {
        let r = p.range_m();
        if !p.is_finite() || r.is_nan() || r <= 1e-3 || self.lut.is_unset() {
            return None;
        }
        let z = p.z - self.cfg.ring_origin_z_m;
        let w = p.x * p.x + p.y * p.y + z * z;
        if w <= 0.0 {
            return None;
        }
        let region = self.lut.region(z, w, self.lut.bin_guess(z / w.sqrt()));
        match self.lut.region_row.get(region).copied() {
            None | Some(LUT_OUTSIDE | LUT_DROPPED) => None,
            Some(row) => Some(row as usize),
        }
    }

    /// Diagnostics: whether to fill the clusters' queue when merging by runs too.
    #[cfg(test)]
    pub(crate) fn set_queue_for_diagnostics(&mut self, on: bool) {
        self.queue_for_diagnostics = on;
    }

    /// Diagnostics: with `pairs` (of cluster labels of the β test, smaller first, for the
    /// next frame), fragment merging joins two clusters only when their pair is listed:
    /// a judge of objects computed outside the segmenter (the labels, or a learned one;
    /// `segment::breakdown`).
    #[cfg(test)]
    pub(crate) fn set_merge_allowed(
        &mut self,
        pairs: Option<std::collections::HashSet<(u32, u32)>>,
    ) {
        self.merge_allowed = pairs;
    }

    /// Segments one scan. `layout`, when given, holds each point's ring and column.
    pub fn segment(
        &mut self,
        points: &[Point],
        layout: Option<&[RingColumn]>,
    ) -> Result<SegmentsView<'_>, SegmentError> {
        self.last = None;
        if let Some(l) = layout
            && l.len() != points.len()
        {
            return Err(SegmentError::LayoutLength {
                layout: l.len(),
                points: points.len(),
            });
        }
        if layout.is_none() && self.lut.is_unset() {
            return Err(SegmentError::Config(format!(
                "ring_recovery_elevations_deg does not match table '{}': set the source \
                 sensor it belongs to",
                self.sensor.name
            )));
        }
        let t_start = std::time::Instant::now();
        let mut c = FrameCounters {
            input_points: points.len(),
            ..Default::default()
        };
        let n = points.len().min(self.cfg.max_points_per_frame);
        c.truncated_points = points.len() - n;
        let points = &points[..n];
        // `cell_label` says which cells are empty (`LABEL_EMPTY`), so `cell_point` needs
        // no clearing: it is read only for cells that got a return this frame.
        self.cell_label.fill(LABEL_EMPTY);
        self.infos.clear();

        // (1) Projection.
        let table = self.source.as_ref().map_or(&self.sensor, |s| &s.0);
        let e = &table.elevations_deg;
        let lo_deg = e[e.len() - 1]
            - if e.len() > 1 {
                (e[e.len() - 2] - e[e.len() - 1]) * 0.5
            } else {
                1.0
            }
            - self.cfg.ring_tolerance_deg;
        let hi_deg =
            e[0] + if e.len() > 1 {
                (e[0] - e[1]) * 0.5
            } else {
                1.0
            } + self.cfg.ring_tolerance_deg;
        let mut first_outside: Option<(usize, f32)> = None;
        let origin_z = self.cfg.ring_origin_z_m;
        let lut = &self.lut;
        let col_edges = &self.col_edges;
        // The previous point's ring region and column interval: where the searches start.
        let (mut region, mut col_state) = (0usize, (0usize, 0usize));
        let (rows, cols) = (self.rows, self.cols);
        let point_cell = &mut self.point_cell[..n];
        let point_range = &mut self.point_range[..n];
        let cell_label = &mut self.cell_label[..rows * cols];
        let cell_xyzr = &mut self.cell_xyzr[..rows * cols];
        let cell_points = &mut self.cell_points[..rows * cols];
        // Unordered clouds: most points' cells are found in lanes, a block at a time
        // (`cells_by_lanes`); the searches below place the rest, as they place every
        // point where the CPU has no lanes.
        let lanes_on = layout.is_none() && lanes::has_lanes();
        // A point the projection skips keeps `EMPTY`: written here, or by the lanes,
        // which write every point's entry.
        if !lanes_on {
            point_cell.fill(EMPTY);
        }
        let lane_ctx = LaneProjection {
            lut,
            columns: col_edges,
            origin_z,
            rows,
        };
        let mut lane_region = 0usize;
        for start in (0..n).step_by(PROJECTION_BLOCK) {
            let end = (start + PROJECTION_BLOCK).min(n);
            if lanes_on {
                // SAFETY: the CPU has the lanes (checked above).
                unsafe {
                    cells_with_lanes(
                        &lane_ctx,
                        &points[start..end],
                        &mut lane_region,
                        &mut point_cell[start..end],
                        &mut point_range[start..end],
                    )
                };
            }
            for i in start..end {
                let p = &points[i];
                let (cell, r) = if point_cell[i] < LANES_DROPPED {
                    (point_cell[i] as usize, point_range[i])
                } else if point_cell[i] == LANES_DROPPED {
                    point_cell[i] = EMPTY;
                    c.skipped_dropped_ring += 1;
                    continue;
                } else {
                    let r = p.range_m();
                    // A finite range above 1 mm implies finite coordinates (a NaN or infinite
                    // one makes the range NaN or infinite), so valid points take one test.
                    if !(r > 1e-3 && r < f32::INFINITY) {
                        if !p.is_finite() {
                            c.skipped_non_finite += 1;
                        } else {
                            c.skipped_zero_range += 1;
                        }
                        continue;
                    }
                    let (row, col) = match layout {
                        Some(l) => {
                            let src_ring = l[i].ring as usize;
                            let row = match &self.source {
                                Some((_, map)) => match map.get(src_ring) {
                                    Some(Some(r)) => *r as usize,
                                    Some(None) => {
                                        c.skipped_dropped_ring += 1;
                                        continue;
                                    }
                                    None => usize::MAX,
                                },
                                None => src_ring,
                            };
                            (row, l[i].column as usize)
                        }
                        None => match lut.row_searched(p, origin_z, &mut region) {
                            LUT_OUTSIDE => {
                                c.skipped_outside_table += 1;
                                if first_outside.is_none() {
                                    first_outside =
                                        Some((i, (p.z / r).clamp(-1.0, 1.0).asin().to_degrees()));
                                }
                                continue;
                            }
                            LUT_DROPPED => {
                                c.skipped_dropped_ring += 1;
                                continue;
                            }
                            row => {
                                let (col, state) = col_edges.column(p.x, p.y, col_state);
                                col_state = state;
                                (row as usize, col)
                            }
                        },
                    };
                    if row >= rows || col >= cols {
                        c.skipped_outside_table += 1;
                        continue;
                    }
                    let cell = row * cols + col;
                    point_cell[i] = cell as u32;
                    point_range[i] = r;
                    (cell, r)
                };
                let empty = cell_label[cell] == LABEL_EMPTY;
                if !empty {
                    c.cell_collisions += 1;
                }
                cell_points[cell] = if empty { 1 } else { cell_points[cell] + 1 };
                if empty || r < cell_xyzr[cell][3] {
                    cell_label[cell] = LABEL_NONE;
                    cell_xyzr[cell] = [p.x, p.y, p.z, r];
                }
            }
        }
        let valid = n - c.skipped_non_finite - c.skipped_zero_range;
        if self.frames == 0
            && let Some((first, first_deg)) = first_outside
            && c.skipped_outside_table as f32 > self.cfg.max_outside_table_share * valid as f32
        {
            return Err(SegmentError::OutsideTable {
                sensor: table.name.clone(),
                outside: c.skipped_outside_table,
                valid,
                lo_deg,
                hi_deg,
                first,
                first_deg,
            });
        }
        if valid > 0 {
            // The fit check applies to the first frame with valid points.
            self.frames += 1;
        }

        let t_projected = std::time::Instant::now();
        // (2) Ground.
        c.ground_cells = ground::mark_ground(
            &self.cfg.ground,
            self.rows,
            self.cols,
            &self.cell_xyzr,
            &mut self.ground_scratch,
            &mut self.cell_label,
            LABEL_EMPTY,
            LABEL_GROUND,
        );

        let t_ground = std::time::Instant::now();
        // (3) Labelling: connected components of the joining rule, found in one scan of
        // the image (each cell tests its left and upper neighbour; union-find over
        // provisional labels), then numbered by their first cell in row-major order
        // and gathered, cluster after cluster, into the queue (row-major within each):
        // the clusters and labels a breadth-first search from each cell in turn finds.
        let (rows, cols) = (self.rows, self.cols);
        let join = Join {
            tan_theta: self.tan_theta,
            max_d2: if self.cfg.max_join_distance_m > 0.0 {
                self.cfg.max_join_distance_m * self.cfg.max_join_distance_m
            } else {
                f32::INFINITY
            },
            spacings: self.cfg.join_distance_spacings,
            cell_xyzr: &self.cell_xyzr,
            row_sin: &self.row_sin,
            row_cos: &self.row_cos,
            col_sin: &self.col_sin,
            col_cos: &self.col_cos,
            gr: self.cfg.max_gap_rows + 1,
            gc: (self.cfg.max_gap_cells + 1).min(cols - 1),
        };
        let (nprov, nlabelled) = join.provisional_labels(
            rows,
            cols,
            &mut self.cell_label,
            &mut self.prov_parent,
            &mut self.labelled,
            &mut self.up_scratch,
        );
        self.cluster_start.clear();
        // Fragment merging with a size limit reads the clusters' cells from the queue;
        // without merging, or merging by runs (no limit), the clusters' cell counts and
        // boxes are what the filter needs, and they are gathered in the same pass that
        // numbers the clusters.
        let merging = self.cfg.merge_distance_m > 0.0 || self.cfg.merge_footprint_m > 0.0;
        let queued = merging && self.cfg.merge_max_cells > 0;
        let (nclusters, clusters_end) = if queued {
            let tail = gather_clusters(
                &mut self.cell_label[..rows * cols],
                &mut self.prov_parent[..nprov + 1],
                &mut self.prov_final[..nprov + 1],
                &mut self.root_cells,
                &mut self.cluster_start,
                &mut self.queue,
                &self.labelled[..nlabelled],
            );
            (self.cluster_start.len(), tail)
        } else {
            let nclusters = gather_cluster_boxes(
                &mut self.cell_label[..rows * cols],
                &mut self.prov_parent[..nprov + 1],
                &mut self.prov_final[..nprov + 1],
                &mut self.root_cells,
                &mut self.root_box,
                &mut self.root_points,
                &self.cell_xyzr,
                &self.cell_points,
                &self.labelled[..nlabelled],
            );
            (nclusters, 0)
        };
        c.clusters = nclusters;
        self.queue_end = clusters_end;

        let t_labelled = std::time::Instant::now();
        // (3b) Merge fragments (union-find over cluster labels; see `merge_distance_m`).
        for l in 0..nclusters + 1 {
            self.parent[l] = l as u32;
        }
        if queued {
            self.merge_and_box(nclusters, nlabelled, clusters_end);
        } else if merging {
            self.merge_by_runs(nclusters, nlabelled);
        }
        // (4) Filter clusters (merged) by cell count and extent; assign segment ids.
        // Roots get their segment id in `root_cells` (u32::MAX = dropped).
        for l in 1..nclusters + 1 {
            if self.parent[l] as usize != l {
                continue;
            }
            let cells = self.root_cells[l] as usize;
            let [lo, hi] = &self.root_box[l];
            let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
            let largest = ext[0].max(ext[1]).max(ext[2]);
            let horizontal = ext[0].max(ext[1]);
            let mut keep = cells >= self.cfg.min_points
                && cells <= self.cfg.max_points
                && largest >= self.cfg.min_extent_m
                && horizontal <= self.cfg.max_extent_m;
            if keep && self.infos.len() >= self.cfg.max_segments {
                c.truncated_segments += 1;
                keep = false;
            }
            if keep {
                self.seg_count[self.infos.len()] = self.root_points[l];
                self.root_cells[l] = self.infos.len() as u32;
                self.infos.push(SegmentInfo {
                    cells: cells as u32,
                    ..Default::default()
                });
            } else {
                self.root_cells[l] = u32::MAX;
            }
        }
        self.cluster_keep.clear();
        // See `PointAssign::cluster_keep`.
        self.cluster_keep.extend([POINT_GROUND, POINT_NONE]);
        for l in 1..nclusters + 1 {
            let root = find(&mut self.parent, l as u32) as usize;
            self.cluster_keep.push(self.root_cells[root]);
        }

        let t_filtered = std::time::Instant::now();
        // (5) Points → segments. `seg_count` holds each segment's `root_points`, the
        // most points it can get.
        let nseg = self.infos.len();
        let cap = self.arena_points.len();
        let bound: usize = self.seg_count[..nseg].iter().map(|&b| b as usize).sum();
        let assign = PointAssign {
            cell_join_m: self.cfg.cell_join_m,
            cell_label: &self.cell_label,
            cell_xyzr: &self.cell_xyzr,
            cluster_keep: &self.cluster_keep,
        };
        let (infos, seg_count) = (&mut self.infos[..nseg], &mut self.seg_count[..nseg]);
        let (arena_points, arena_indices) =
            (&mut self.arena_points[..], &mut self.arena_indices[..]);
        // Every point's entry is written here (no clearing beforehand).
        let (point_segment, point_cell, point_range) = (
            &mut self.point_segment[..n],
            &self.point_cell[..n],
            &self.point_range[..n],
        );
        let mut offset = 0usize;
        if bound <= cap {
            // One pass: each segment has room for its bound in the arena, so every point
            // goes straight to its place (in input order; room a segment does not use
            // stays a gap between it and the next).
            for (info, &b) in infos.iter_mut().zip(seg_count.iter()) {
                info.offset = offset as u32;
                info.len = 0;
                offset += b as usize;
            }
            scatter_points(
                &assign,
                infos,
                arena_points,
                arena_indices,
                point_segment,
                point_cell,
                point_range,
                points,
            );
        } else {
            // The bounds do not fit: count exactly, then truncate (counting sort).
            seg_count.fill(0);
            for ((out, &cell), &range) in point_segment.iter_mut().zip(point_cell).zip(point_range)
            {
                let seg = assign.segment(cell, range);
                *out = seg;
                if seg < POINT_GROUND {
                    seg_count[seg as usize] += 1;
                }
            }
            for (info, count) in infos.iter_mut().zip(seg_count.iter_mut()) {
                let want = *count as usize;
                let got = want.min(cap - offset);
                c.truncated_segment_points += want - got;
                info.offset = offset as u32;
                info.len = 0;
                *count = got as u32;
                offset += got;
            }
            for (i, (seg, p)) in point_segment.iter_mut().zip(points).enumerate() {
                if *seg >= POINT_GROUND {
                    continue;
                }
                let s = *seg as usize;
                let info = &mut infos[s];
                if info.len < seg_count[s] {
                    let at = (info.offset + info.len) as usize;
                    arena_points[at] = *p;
                    arena_indices[at] = i as u32;
                    info.len += 1;
                } else {
                    *seg = POINT_NONE;
                }
            }
        }
        // (6) Centroid, box and features.
        for info in self.infos.iter_mut() {
            let pts = &self.arena_points[info.offset as usize..(info.offset + info.len) as usize];
            summarise(pts, info);
        }
        let t_end = std::time::Instant::now();
        self.stage_s = StageTimes {
            projection_s: (t_projected - t_start).as_secs_f64(),
            ground_s: (t_ground - t_projected).as_secs_f64(),
            labelling_s: (t_labelled - t_ground).as_secs_f64(),
            merge_filter_s: (t_filtered - t_labelled).as_secs_f64(),
            segments_s: (t_end - t_filtered).as_secs_f64(),
        };
        self.last = Some((n, offset, c));
        Ok(SegmentsView {
            infos: &self.infos,
            points: &self.arena_points[..offset],
            indices: &self.arena_indices[..offset],
            point_segment: &self.point_segment[..n],
            point_cell: &self.point_cell[..n],
            cols: self.cols,
            counters: c,
        })
    }
}

/// Column of an azimuth (radians, atan2(y, x)) in the sensor convention: column `c`
/// covers `(π − (c + 1)·step, π − c·step]`. For unordered clouds the azimuth is
/// [`ground::fast_atan2`]'s (as [`ColumnEdges`] reproduces it).
#[inline]
fn column_of(azimuth: f32, inv_azimuth_step: f32, cols: usize) -> usize {
    wrap_column(
        ((std::f32::consts::PI - azimuth) * inv_azimuth_step) as isize,
        cols,
    )
}

/// A column index one turn out of `0..cols` (at most) brought back into it.
#[inline]
fn wrap_column(c: isize, cols: usize) -> usize {
    let n = cols as isize;
    (if c >= n {
        c - n
    } else if c < 0 {
        c + n
    } else {
        c
    }) as usize
}

/// An empty box of (x, y, z, range) records, min then max, that any record grows.
const EMPTY_BOX: [[f32; 4]; 2] = [[f32::INFINITY; 4], [f32::NEG_INFINITY; 4]];

/// Division of `u32`s by a fixed divisor as a multiplication: `⌊n / d⌋ = (M·n) >> 64`
/// with `M = ⌈2⁶⁴ / d⌉`, exact for every 32-bit `n` and `d` (Lemire, Kaser & Kurz 2019);
/// a cell's row without a hardware division per cell.
#[derive(Debug, Clone, Copy)]
struct DivU32 {
    m: u64,
}

impl DivU32 {
    /// `d` ≥ 1 (for 1, which would need `M = 2⁶⁴`, `m` is 0 and the division the
    /// identity).
    fn new(d: u32) -> Self {
        Self {
            m: if d <= 1 {
                0
            } else {
                (u64::MAX / u64::from(d)) + 1
            },
        }
    }

    #[inline(always)]
    fn div(self, n: u32) -> u32 {
        if self.m == 0 {
            return n;
        }
        ((u128::from(self.m) * u128::from(n)) >> 64) as u32
    }
}

/// Union-find root of `l`, halving paths.
#[inline]
fn find(parent: &mut [u32], mut l: u32) -> u32 {
    while parent[l as usize] != l {
        let g = parent[parent[l as usize] as usize];
        parent[l as usize] = g;
        l = g;
    }
    l
}

impl Segmenter {
    /// Fragment merging (see `merge_distance_m`) over the clusters in the queue, then
    /// each root's box (min xyz, max xyz) and returns (`root_points`), for the roots
    /// within the cell-count limits
    /// (`root_cells` holds each root's cell count; the merge keeps it).
    fn merge_and_box(&mut self, nclusters: usize, nlabelled: usize, clusters_end: usize) {
        for k in 0..nclusters {
            self.root_cells[k + 1] =
                cluster_span(&self.cluster_start, k, clusters_end).len() as u32;
            self.cluster_cells[k + 1] = self.root_cells[k + 1];
        }
        if self.cfg.merge_footprint_m > 0.0 {
            for k in 0..nclusters {
                let span = cluster_span(&self.cluster_start, k, clusters_end);
                let mut b = [
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                ];
                for &cell in &self.queue[span] {
                    let p = &self.cell_xyzr[cell as usize];
                    b = [
                        b[0].min(p[0]),
                        b[1].min(p[1]),
                        b[2].max(p[0]),
                        b[3].max(p[1]),
                    ];
                }
                self.cluster_xy[k + 1] = b;
            }
        }
        if !self.cluster_height.is_empty() {
            self.cluster_heights(nclusters, nlabelled);
        }
        self.merge_fragments(true, clusters_end);
        self.merge_fragments(false, clusters_end);
        for l in 1..nclusters + 1 {
            self.root_box[l] = EMPTY_BOX;
            self.root_points[l] = 0;
        }
        for k in 0..nclusters {
            let root = find(&mut self.parent, k as u32 + 1) as usize;
            let cells = self.root_cells[root] as usize;
            if cells < self.cfg.min_points || cells > self.cfg.max_points {
                continue;
            }
            let span = cluster_span(&self.cluster_start, k, clusters_end);
            let [lo, hi] = &mut self.root_box[root];
            for &cell in &self.queue[span] {
                let p = &self.cell_xyzr[cell as usize];
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
                self.root_points[root] += self.cell_points[cell as usize];
            }
        }
    }

    /// Fragment merging without a size limit ([`MergeCtx::by_runs`]), then each root's
    /// box and returns: `root_cells`, `root_box` and `root_points` hold each cluster's
    /// ([`gather_cluster_boxes`]) and become each root's. With diagnostics
    /// ([`Self::queue_for_diagnostics`]), the queue is filled as the size-limited merge
    /// fills it.
    fn merge_by_runs(&mut self, nclusters: usize, nlabelled: usize) {
        let n = nclusters + 1;
        self.cluster_cells[..n].copy_from_slice(&self.root_cells[..n]);
        if self.cfg.merge_footprint_m > 0.0 {
            for (xy, [lo, hi]) in self.cluster_xy[..n].iter_mut().zip(&self.root_box[..n]) {
                *xy = [lo[0], lo[1], hi[0], hi[1]];
            }
        }
        if !self.cluster_height.is_empty() {
            self.cluster_heights(nclusters, nlabelled);
        }
        let nruns = cluster_runs(
            &self.labelled[..nlabelled],
            &self.cell_label,
            DivU32::new(self.cols as u32),
            self.cols,
            &mut self.merge_runs,
            &mut self.merge_row_runs,
        );
        // The buffers merging writes, out of `self` while it reads the rest (no
        // allocation: an empty `Vec` takes their place).
        let mut parent = std::mem::take(&mut self.parent);
        let mut size = std::mem::take(&mut self.root_cells);
        let mut cursor = std::mem::take(&mut self.merge_cursor);
        self.merge_ctx(false).by_runs(
            &self.merge_runs[..nruns],
            &self.merge_row_runs,
            &mut cursor,
            &mut parent,
            &mut size,
        );
        (self.parent, self.root_cells, self.merge_cursor) = (parent, size, cursor);
        // A root is its set's smallest label, so it comes before its children.
        for l in 1..n {
            let root = find(&mut self.parent, l as u32) as usize;
            if root != l {
                let [lo, hi] = self.root_box[l];
                let [rlo, rhi] = &mut self.root_box[root];
                grow_box(rlo, rhi, &lo);
                grow_box(rlo, rhi, &hi);
                self.root_points[root] += self.root_points[l];
            }
        }
        if self.queue_for_diagnostics {
            let counts = &mut self.prov_final[..n];
            counts.copy_from_slice(&self.cluster_cells[..n]);
            self.queue_end = queue_clusters(
                &self.cell_label,
                counts,
                &mut self.cluster_start,
                &mut self.queue,
                &self.labelled[..nlabelled],
            );
        }
    }

    /// For the height gate (`merge_min_height_m`): the ground under every cell, then
    /// each cluster's lowest and mean height over it (`cluster_height`).
    fn cluster_heights(&mut self, nclusters: usize, nlabelled: usize) {
        let mean = ground_under_cells(
            self.rows,
            &self.cell_label,
            &self.cell_xyzr,
            &mut self.column_ground_z,
            &mut self.cell_ground_z,
        );
        heights_over_ground(
            &self.labelled[..nlabelled],
            &self.cell_label,
            &self.cell_xyzr,
            &self.cell_ground_z,
            mean,
            &self.cluster_cells[..nclusters + 1],
            &mut self.cluster_height[..nclusters + 1],
        );
    }

    /// Fragment merging over the labelled image (see `merge_distance_m`) with a size
    /// limit: only the cells of fragments (clusters of the β test below
    /// `merge_max_cells`) look around them, at `merge_rows` rows up and down and
    /// `merge_cols` columns on each side (in the first pass, fragments with fragments,
    /// only below and to the right), since two large clusters never merge.
    /// `clusters_end`: the end of the last cluster in the queue.
    fn merge_fragments(&mut self, fragments_only: bool, clusters_end: usize) {
        // See `merge_by_runs`.
        let mut parent = std::mem::take(&mut self.parent);
        let mut size = std::mem::take(&mut self.root_cells);
        self.merge_fragments_with(fragments_only, clusters_end, &mut parent, &mut size);
        (self.parent, self.root_cells) = (parent, size);
    }

    fn merge_fragments_with(
        &self,
        fragments_only: bool,
        clusters_end: usize,
        parent: &mut [u32],
        size: &mut [u32],
    ) {
        let m = self.merge_ctx(fragments_only);
        let max_cells = m.max_cells;
        let nclusters = self.cluster_start.len();
        for k in 0..nclusters {
            if self.cluster_cells[k + 1] >= max_cells {
                continue;
            }
            let span = cluster_span(&self.cluster_start, k, clusters_end);
            // Second pass: a fragment already inside a large cluster has nothing to
            // add (its small neighbours look at it themselves).
            if !fragments_only && size[find(parent, k as u32 + 1) as usize] >= max_cells {
                continue;
            }
            // First pass: both cells are fragments, both visited, so half the
            // window tests each pair once.
            for &cell in &self.queue[span] {
                m.cell(cell as usize, fragments_only, parent, size);
            }
        }
    }

    /// What fragment merging reads (`fragments_only`: the first pass of the size-limited
    /// merge).
    fn merge_ctx(&self, fragments_only: bool) -> MergeCtx<'_> {
        let (rows, cols) = (self.rows, self.cols);
        let mr = self.cfg.merge_rows;
        let mc = self.cfg.merge_cols.min(cols / 2);
        let fixed2 = self.cfg.merge_distance_m * self.cfg.merge_distance_m;
        let sp2 = self.cfg.merge_spacings * self.cfg.merge_spacings;
        let max_cells = if self.cfg.merge_max_cells > 0 {
            self.cfg.merge_max_cells as u32
        } else {
            u32::MAX
        };
        MergeCtx {
            cols,
            rows,
            mr,
            mc,
            fixed2,
            sp2,
            max_cells,
            fragments_only,
            div_cols: DivU32::new(cols as u32),
            labels: &self.cell_label,
            xyzr: &self.cell_xyzr,
            row_sin: &self.merge_row_sin,
            col_sin: &self.merge_col_sin,
            own: &self.cluster_cells,
            footprint_m: self.cfg.merge_footprint_m,
            xy: &self.cluster_xy,
            height: (!self.cluster_height.is_empty()).then(|| HeightGate {
                cluster: &self.cluster_height,
                min_m: self.cfg.merge_min_height_m.unwrap_or(f32::INFINITY),
                min_mean_m: self.cfg.merge_min_mean_height_m.unwrap_or(f32::INFINITY),
            }),
            allowed: self.merge_allowed.as_ref(),
        }
    }
}

/// The runs of `labelled` (cells of clusters, row-major, with their final labels in
/// `labels`): maximal sequences of consecutive cells of one cluster along a row, each as
/// `[first | last << 16, label]` (columns) in `runs`, row by row; `row_runs[r]` is where
/// row `r`'s runs start (`row_runs[rows]`: their end). Returns the number of runs.
fn cluster_runs(
    labelled: &[[u32; 2]],
    labels: &[u32],
    div_cols: DivU32,
    cols: usize,
    runs: &mut [[u32; 2]],
    row_runs: &mut [u32],
) -> usize {
    let rows = row_runs.len() - 1;
    let (mut n, mut row) = (0usize, 0usize);
    row_runs[0] = 0;
    // The current run's label and last cell (`u32::MAX`: none yet).
    let (mut cur, mut last) = (LABEL_EMPTY, u32::MAX);
    for &[cell, _] in labelled {
        let l = labels[cell as usize];
        let r = div_cols.div(cell) as usize;
        if l == cur && cell == last.wrapping_add(1) && r == row {
            runs[n - 1][0] += 1 << 16;
            last = cell;
            continue;
        }
        while row < r {
            row += 1;
            row_runs[row] = n as u32;
        }
        let col = cell - (r * cols) as u32;
        runs[n] = [col | col << 16, l];
        n += 1;
        (cur, last) = (l, cell);
    }
    while row < rows {
        row += 1;
        row_runs[row] = n as u32;
    }
    n
}

/// The ground under each cell (`out`, row-major as the image): the height of the last
/// ground return below it in its column (the last row is the lowest beam), NaN where
/// there is none. `column` (one per column) is scratch. Returns the mean height of the
/// frame's ground returns (NaN without any).
fn ground_under_cells(
    rows: usize,
    labels: &[u32],
    xyzr: &[[f32; 4]],
    column: &mut [f32],
    out: &mut [f32],
) -> f32 {
    let cols = column.len();
    column.fill(f32::NAN);
    let (mut sum, mut n) = (0.0f64, 0usize);
    // Bottom-up, row by row through memory: first the ground under each cell (a select,
    // no branch), then the row's ground returns into the sum (in the same order as one
    // loop would add them).
    for row in (0..rows).rev() {
        let cells = row * cols..(row + 1) * cols;
        let (labels, xyzr) = (&labels[cells.clone()], &xyzr[cells.clone()]);
        for ((g, o), (&l, p)) in column
            .iter_mut()
            .zip(&mut out[cells])
            .zip(labels.iter().zip(xyzr))
        {
            *g = if l == LABEL_GROUND { p[2] } else { *g };
            *o = *g;
        }
        for (&l, p) in labels.iter().zip(xyzr) {
            if l == LABEL_GROUND {
                sum += f64::from(p[2]);
                n += 1;
            }
        }
    }
    if n > 0 {
        (sum / n as f64) as f32
    } else {
        f32::NAN
    }
}

/// Per cluster (`out`, index = label), the lowest and mean height of its cells over the
/// ground under them ([`ground_under_cells`]; `mean_ground` where a column has none),
/// summed over its cells in row-major order (`labelled`, with the clusters in `labels`;
/// `cells`: each cluster's count). NaN when the frame has no ground at all (which fails
/// every test of the height gate).
fn heights_over_ground(
    labelled: &[[u32; 2]],
    labels: &[u32],
    xyzr: &[[f32; 4]],
    ground: &[f32],
    mean_ground: f32,
    cells: &[u32],
    out: &mut [[f32; 2]],
) {
    out.fill([f32::INFINITY, 0.0]);
    // The current run's cluster (consecutive cells mostly share one) is summed in
    // registers and written back when the run ends (each cluster's sum in the same order).
    let (mut cur, mut acc) = (0usize, [f32::INFINITY, 0.0]);
    for &[cell, _] in labelled {
        let l = labels[cell as usize] as usize;
        if l != cur {
            if let Some(o) = out.get_mut(cur) {
                *o = acc;
            }
            acc = out[l];
            cur = l;
        }
        let g = ground[cell as usize];
        let h = xyzr[cell as usize][2] - if g.is_nan() { mean_ground } else { g };
        acc = [acc[0].min(h), acc[1] + h];
    }
    if let Some(o) = out.get_mut(cur) {
        *o = acc;
    }
    for (o, &n) in out.iter_mut().zip(cells).skip(1) {
        let [low, total] = *o;
        *o = if low.is_nan() || total.is_nan() {
            [f32::NAN; 2]
        } else {
            [low, total / n.max(1) as f32]
        };
    }
}

/// What fragment merging reads.
struct MergeCtx<'a> {
    cols: usize,
    rows: usize,
    mr: usize,
    mc: usize,
    fixed2: f32,
    sp2: f32,
    max_cells: u32,
    fragments_only: bool,
    div_cols: DivU32,
    labels: &'a [u32],
    /// x, y, z and range per cell.
    xyzr: &'a [[f32; 4]],
    /// sin of the vertical angle between row r and r+k, at `r * (mr + 1) + k`.
    row_sin: &'a [f32],
    col_sin: &'a [f32],
    own: &'a [u32],
    footprint_m: f32,
    xy: &'a [[f32; 4]],
    /// The height gate (`merge_min_height_m`), when set.
    height: Option<HeightGate<'a>>,
    /// Diagnostics: the cluster pairs that may merge (see `Segmenter::set_merge_allowed`).
    allowed: Option<&'a std::collections::HashSet<(u32, u32)>>,
}

/// The height gate of fragment merging (see `merge_min_height_m`).
struct HeightGate<'a> {
    /// Per cluster of the β test, its lowest and mean height over the ground.
    cluster: &'a [[f32; 2]],
    min_m: f32,
    min_mean_m: f32,
}

impl HeightGate<'_> {
    /// Whether cluster `a` lies high enough over the ground for some cluster to pass
    /// the gate with it.
    #[inline]
    fn may_pass(&self, a: u32) -> bool {
        let p = self.cluster[a as usize];
        p[0] >= self.min_m || p[1] >= self.min_mean_m
    }

    /// Whether clusters `a` and `b` both lie high enough over the ground to merge.
    #[inline]
    fn passes(&self, a: u32, b: u32) -> bool {
        let (p, q) = (self.cluster[a as usize], self.cluster[b as usize]);
        (p[0] >= self.min_m && q[0] >= self.min_m)
            || (p[1] >= self.min_mean_m && q[1] >= self.min_mean_m)
    }
}

impl MergeCtx<'_> {
    /// Tests `cell` against its window (`half`: only rows below and columns to the
    /// right on its own row) and merges.
    #[inline]
    fn cell(&self, cell: usize, half: bool, parent: &mut [u32], size: &mut [u32]) {
        let l = self.labels[cell];
        if l == LABEL_NONE || l >= LABEL_EMPTY {
            return;
        }
        // A cluster too low for the height gate merges with nothing.
        if let Some(g) = &self.height
            && !g.may_pass(l)
        {
            return;
        }
        let cols = self.cols;
        let row = self.div_cols.div(cell as u32) as usize;
        let col = cell - row * cols;
        let r_lo = if half {
            row
        } else {
            row.saturating_sub(self.mr)
        };
        let r_hi = (row + self.mr).min(self.rows - 1);
        for r2 in r_lo..r_hi + 1 {
            let sv = if r2 >= row {
                self.row_sin[row * (self.mr + 1) + (r2 - row)]
            } else {
                self.row_sin[r2 * (self.mr + 1) + (row - r2)]
            };
            let c_from: isize = if half && r2 == row {
                1
            } else {
                -(self.mc as isize)
            };
            let base = r2 * cols;
            let (lo, hi) = (col as isize + c_from, col + self.mc);
            if lo >= 0 && hi < cols {
                // No wrap-around: the window's labels are one slice, most of them this
                // cluster's or no cluster's (a quick test each).
                let lo = lo as usize;
                for (k, &ln) in self.labels[base + lo..base + hi + 1].iter().enumerate() {
                    if ln != l && ln != LABEL_NONE && ln < LABEL_EMPTY {
                        let c2 = lo + k;
                        let dc = c2 as isize - col as isize;
                        self.pair([cell, base + c2], [l, ln], dc, sv, parent, size);
                    }
                }
                continue;
            }
            for dc in c_from..self.mc as isize + 1 {
                let c2 = col as isize + dc;
                let c2 = if c2 < 0 {
                    c2 + cols as isize
                } else if c2 >= cols as isize {
                    c2 - cols as isize
                } else {
                    c2
                } as usize;
                let nb = base + c2;
                let ln = self.labels[nb];
                if ln == l || ln == LABEL_NONE || ln >= LABEL_EMPTY {
                    continue;
                }
                self.pair([cell, nb], [l, ln], dc, sv, parent, size);
            }
        }
    }

    /// Without a size limit: every pair of cells of two clusters within the window,
    /// found from the runs of [`cluster_runs`] (`row_runs`: where each row's start;
    /// `cursor`: scratch, one per row of the window). Each pair is owned by the cell
    /// whose half window (see [`Self::cell`]) holds the other. The cells of a run whose
    /// windows wrap around in azimuth (within `mc` columns of the image's edge) look
    /// one by one ([`Self::cell`]); the rest of the run looks at the runs of the rows
    /// below that overlap its window and at those that start within `mc` columns after
    /// it in its own row. Two clusters already in one set are not tested, and two stop being
    /// tested once they merge: neither changes the sets.
    fn by_runs(
        &self,
        runs: &[[u32; 2]],
        row_runs: &[u32],
        cursor: &mut [u32],
        parent: &mut [u32],
        size: &mut [u32],
    ) {
        let (cols, mc) = (self.cols, self.mc);
        let span = |run: [u32; 2]| ((run[0] & 0xffff) as usize, (run[0] >> 16) as usize);
        for row in 0..self.rows {
            let r_hi = (row + self.mr).min(self.rows - 1);
            for (dr, c) in cursor[..r_hi - row + 1].iter_mut().enumerate() {
                *c = row_runs[row + dr];
            }
            let own = row_runs[row] as usize..row_runs[row + 1] as usize;
            for i in own.clone() {
                let [_, l] = runs[i];
                let (a0, a1) = span(runs[i]);
                if let Some(g) = &self.height
                    && !g.may_pass(l)
                {
                    continue;
                }
                // The cells whose windows wrap look one by one; the rest of the run
                // (`a0..=a1` from here on) by runs.
                let (a0, a1) = (a0.max(mc), a1.min(cols - 1 - mc));
                for col in (span(runs[i]).0..a0).chain(a1 + 1..span(runs[i]).1 + 1) {
                    self.cell(row * cols + col, true, parent, size);
                }
                if a0 > a1 {
                    continue;
                }
                for r2 in row..r_hi + 1 {
                    let dr = r2 - row;
                    let sv = self.row_sin[row * (self.mr + 1) + dr];
                    // The runs that can hold a cell within `mc` columns of this run's:
                    // on its own row, those after it (the ones before own the pairs);
                    // below, from the first that does not end before the window.
                    let (mut j, end) = if dr == 0 {
                        (i + 1, own.end)
                    } else {
                        let end = row_runs[r2 + 1] as usize;
                        let mut j = cursor[dr] as usize;
                        while j < end && span(runs[j]).1 + mc < a0 {
                            j += 1;
                        }
                        cursor[dr] = j as u32;
                        (j, end)
                    };
                    while j < end {
                        let [_, ln] = runs[j];
                        let (b0, b1) = span(runs[j]);
                        j += 1;
                        if b0 > a1 + mc {
                            break;
                        }
                        if ln == l || find(parent, l) == find(parent, ln) {
                            continue;
                        }
                        if let Some(g) = &self.height
                            && !g.passes(l, ln)
                        {
                            continue;
                        }
                        'pairs: for col in a0.max(b0.saturating_sub(mc))..a1.min(b1 + mc) + 1 {
                            let cell = row * cols + col;
                            for c2 in b0.max(col.saturating_sub(mc))..b1.min(col + mc) + 1 {
                                let dc = c2 as isize - col as isize;
                                if self.pair([cell, r2 * cols + c2], [l, ln], dc, sv, parent, size)
                                {
                                    break 'pairs;
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// Cells `cell` and `nb` of two clusters `l` and `ln` (both labelled, different), `dc`
    /// columns apart, their rows' vertical angle `sv` (sine): merges the two clusters when
    /// they pass the merge's tests. Returns whether the two are in one set now.
    #[inline]
    fn pair(
        &self,
        [cell, nb]: [usize; 2],
        [l, ln]: [u32; 2],
        dc: isize,
        sv: f32,
        parent: &mut [u32],
        size: &mut [u32],
    ) -> bool {
        let a = &self.xyzr[cell];
        let da = a[3];
        // First pass: fragments with fragments. Second pass (with a limit):
        // fragments with large clusters only, as every fragment pair was tested
        // in the first (the distance is the same; roots only grow).
        let fragment = self.own[ln as usize] < self.max_cells;
        if self.fragments_only != fragment && self.max_cells != u32::MAX {
            return false;
        }
        if let Some(g) = &self.height
            && !g.passes(l, ln)
        {
            return false;
        }
        if let Some(a) = self.allowed
            && !a.contains(&(l.min(ln), l.max(ln)))
        {
            return false;
        }
        let b = &self.xyzr[nb];
        let dist2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
        if dist2 > self.fixed2 {
            let d2 = da.min(b[3]);
            let sh = self.col_sin[dc.unsigned_abs()];
            if dist2 > self.sp2 * d2 * d2 * (sv * sv + sh * sh) {
                let (p, q) = (&self.xy[l as usize], &self.xy[ln as usize]);
                let g = self.footprint_m;
                let overlap = g > 0.0
                    && p[0] <= q[2] + g
                    && q[0] <= p[2] + g
                    && p[1] <= q[3] + g
                    && q[1] <= p[3] + g;
                if !overlap {
                    return false;
                }
            }
        }
        let (ra, rb) = (find(parent, l), find(parent, ln));
        if ra == rb {
            return true;
        }
        if size[ra as usize] >= self.max_cells && size[rb as usize] >= self.max_cells {
            return false;
        }
        // The smaller label becomes the root (deterministic).
        let (root, child) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[child as usize] = root;
        size[root as usize] += size[child as usize];
        true
    }
}

/// The one-pass arena fill (each segment has room for its bound): every point's segment
/// to `point_segment`, and each segment point to its segment's next place in the arena
/// (`infos` hold the offsets; their lengths count up from 0). On its own (not inlined
/// into the segmenter's one large function), so that its loop keeps its pointers in
/// registers.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn scatter_points(
    assign: &PointAssign<'_>,
    infos: &mut [SegmentInfo],
    arena_points: &mut [Point],
    arena_indices: &mut [u32],
    point_segment: &mut [u32],
    point_cell: &[u32],
    point_range: &[f32],
    points: &[Point],
) {
    // The write position of the current run's segment (consecutive points mostly
    // share one) is kept in a register and written back when the run ends, so
    // that it does not go through memory point after point.
    let (mut cur, mut at) = (POINT_NONE, 0u32);
    for (i, (((out, &cell), &range), p)) in point_segment
        .iter_mut()
        .zip(point_cell)
        .zip(point_range)
        .zip(points)
        .enumerate()
    {
        let seg = assign.segment(cell, range);
        *out = seg;
        if seg < POINT_GROUND {
            if seg != cur {
                if let Some(info) = infos.get_mut(cur as usize) {
                    info.len = at - info.offset;
                }
                let info = &infos[seg as usize];
                (cur, at) = (seg, info.offset + info.len);
            }
            arena_points[at as usize] = *p;
            arena_indices[at as usize] = i as u32;
            at += 1;
        }
    }
    if let Some(info) = infos.get_mut(cur as usize) {
        info.len = at - info.offset;
    }
}

/// What decides an input point's segment, after the filter.
struct PointAssign<'a> {
    cell_join_m: f32,
    cell_label: &'a [u32],
    cell_xyzr: &'a [[f32; 4]],
    /// Per cell label + 1 (wrapping: [`LABEL_GROUND`] at 0, [`LABEL_NONE`] at 1, cluster
    /// `l` at `l + 1`), the segment of its points: [`POINT_GROUND`], [`POINT_NONE`], or the
    /// cluster's segment or `u32::MAX` (= [`POINT_NONE`]).
    cluster_keep: &'a [u32],
}

impl PointAssign<'_> {
    /// The segment of a point in `cell` ([`EMPTY`]: none) at `range`, or
    /// [`POINT_GROUND`] or [`POINT_NONE`].
    #[inline(always)]
    fn segment(&self, cell: u32, range: f32) -> u32 {
        if cell == EMPTY {
            return POINT_NONE;
        }
        let cell = cell as usize;
        // Ground, unlabelled and cluster cells by one lookup (no branch on the
        // near-random pattern of ground and object points along a ring); an empty cell's
        // label is past the table.
        let Some(&seg) = self
            .cluster_keep
            .get(self.cell_label[cell].wrapping_add(1) as usize)
        else {
            return POINT_NONE;
        };
        // The cell's own return has the cell's range exactly, so it passes (no need to
        // know which point it was). Ground points take no range test.
        let far = (range - self.cell_xyzr[cell][3]).abs() > self.cell_join_m;
        if far & (seg < POINT_GROUND) {
            POINT_NONE
        } else {
            seg
        }
    }
}

/// The joining rule of the labelling.
struct Join<'a> {
    tan_theta: f32,
    max_d2: f32,
    spacings: f32,
    cell_xyzr: &'a [[f32; 4]],
    /// sin/cos of the vertical angle between row r and r+k at `r * gr + k - 1`.
    row_sin: &'a [f32],
    row_cos: &'a [f32],
    /// sin/cos of k columns at `k - 1`.
    col_sin: &'a [f32],
    col_cos: &'a [f32],
    /// Rows and columns looked along for the first return (1 + the gaps); `gc` is at
    /// most `cols - 1`.
    gr: usize,
    gc: usize,
}

impl Join<'_> {
    /// True when the returns of cells `a` and `b` (beam angle α given by its sine and
    /// cosine) join: with d₁ ≥ d₂ their ranges, β = atan2(d₂ sin α, d₁ − d₂ cos α) > θ,
    /// and they are within the distance cap. Symmetric in `a` and `b`.
    #[inline(always)]
    fn joins(&self, a: usize, b: usize, sin_a: f32, cos_a: f32) -> bool {
        let (a, b) = (&self.cell_xyzr[a], &self.cell_xyzr[b]);
        let (d, dn) = (a[3], b[3]);
        let (d1, d2) = if d > dn { (d, dn) } else { (dn, d) };
        // β = atan2(d₂ sin α, d₁ − d₂ cos α) > θ  ⇔  d₂ sin α > tan θ · (d₁ − d₂ cos α)
        // (or d₁ − d₂ cos α ≤ 0, β ≥ 90°).
        let lhs = d2 * sin_a;
        let rhs = d1 - d2 * cos_a;
        let beta_ok = lhs > self.tan_theta * rhs || (rhs <= 0.0 && lhs > 0.0);
        if !beta_ok {
            return false;
        }
        if self.max_d2 != f32::INFINITY {
            let dist2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
            let spacing = self.spacings * d2 * sin_a;
            if dist2 > self.max_d2 && dist2 > spacing * spacing {
                return false;
            }
        }
        true
    }

    /// The first pass of the labelling: every cell with a return off the ground
    /// (`LABEL_NONE`) gets a provisional label (from 1), joined (union-find in
    /// `parent`) with its neighbours. A cell's neighbour in a direction is the first
    /// cell with a return within `gr` rows or `gc` columns (across empty cells; a ground
    /// cell ends the look), wrapping in azimuth; it joins by [`Self::joins`]. Each pair
    /// is tested once, from its lower or right cell (from its left cell across the
    /// wrap). Returns the number of provisional labels and of labelled cells, whose
    /// indices go to `labelled` in row-major order, each with its provisional label.
    fn provisional_labels(
        &self,
        rows: usize,
        cols: usize,
        labels: &mut [u32],
        parent: &mut [u32],
        labelled: &mut [[u32; 2]],
        up: &mut [[u32; 2]],
    ) -> (usize, usize) {
        let mut next = 0u32;
        let mut nl = 0usize;
        let labels = &mut labels[..rows * cols];
        // Per column, the row of its last return above the current row and its label
        // (`LABEL_EMPTY`: none yet): the upper neighbour without reading the cells again.
        let up = &mut up[..cols];
        up.fill([u32::MAX, LABEL_EMPTY]);
        for row in 0..rows {
            let base = row * cols;
            // The last cell of this row with a return (ground or labelled) left of
            // `col`, and its label: the left neighbour without reading the cells again.
            let (mut last_col, mut last_label) = (usize::MAX, LABEL_EMPTY);
            // Indexed: the iterator form (zipping `up` with the row's labels) measured
            // slower (HDL-64 labelling 1.04 -> 1.10 ms).
            #[allow(clippy::needless_range_loop)]
            for col in 0..cols {
                let cell = base + col;
                match labels[cell] {
                    LABEL_NONE => {}
                    LABEL_EMPTY => continue,
                    _ => {
                        // Ground (before the labelling, a cell is empty, ground or
                        // unlabelled).
                        (last_col, last_label) = (col, LABEL_GROUND);
                        up[col] = [row as u32, LABEL_GROUND];
                        continue;
                    }
                }
                let mut l = LABEL_NONE;
                // Left, not across the wrap: the first return within `gc` columns (a
                // ground one ends the look; `LABEL_EMPTY`: none yet in this row).
                let k = col.wrapping_sub(last_col);
                if k <= self.gc && last_label < LABEL_EMPTY {
                    let nb = cell - k;
                    if self.joins(cell, nb, self.col_sin[k - 1], self.col_cos[k - 1]) {
                        l = last_label;
                    }
                }
                // Up: the first return within `gr` rows (as for the left one).
                let [up_row, ln] = up[col];
                let k = row.wrapping_sub(up_row as usize);
                if k <= self.gr && ln < LABEL_EMPTY {
                    let nb = cell - k * cols;
                    let g = (row - k) * self.gr + k - 1;
                    if ln != l && self.joins(cell, nb, self.row_sin[g], self.row_cos[g]) {
                        l = if l == LABEL_NONE {
                            ln
                        } else {
                            union(parent, l, ln)
                        };
                    }
                }
                if l == LABEL_NONE {
                    next += 1;
                    parent[next as usize] = next;
                    l = next;
                }
                labels[cell] = l;
                (last_col, last_label) = (col, l);
                up[col] = [row as u32, l];
                labelled[nl] = [cell as u32, l];
                nl += 1;
            }
            // Across the wrap: the last columns look right into the first ones.
            for col in cols - self.gc..cols {
                let cell = base + col;
                let l = labels[cell];
                if l == LABEL_EMPTY || l == LABEL_GROUND {
                    continue;
                }
                for k in 1..self.gc + 1 {
                    if col + k < cols {
                        // The first return to the right is in this row's span: a pair
                        // tested above (or none).
                        match labels[cell + k] {
                            LABEL_EMPTY => continue,
                            _ => break,
                        }
                    }
                    let nb = base + col + k - cols;
                    match labels[nb] {
                        LABEL_EMPTY => continue,
                        LABEL_GROUND => break,
                        ln => {
                            if self.joins(cell, nb, self.col_sin[k - 1], self.col_cos[k - 1]) {
                                union(parent, l, ln);
                            }
                            break;
                        }
                    }
                }
            }
        }
        (next as usize, nl)
    }
}

/// The span in the queue of cluster `k`'s cells (clusters numbered from 0 here; their
/// labels from 1): from its start to the next one's, or to `end` for the last.
#[inline]
fn cluster_span(cluster_start: &[u32], k: usize, end: usize) -> std::ops::Range<usize> {
    cluster_start[k] as usize..cluster_start.get(k + 1).map_or(end, |&v| v as usize)
}

/// Joins the sets of provisional labels `a` and `b`; returns the root.
#[inline]
fn union(parent: &mut [u32], a: u32, b: u32) -> u32 {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra == rb {
        return ra;
    }
    let (root, child) = if ra < rb { (ra, rb) } else { (rb, ra) };
    parent[child as usize] = root;
    root
}

/// The second pass of the labelling: each provisional set becomes a cluster, numbered
/// from 1 by its first cell in row-major order (written to `labels`); `cluster_start`
/// gets each cluster's start in `queue`, which gets their cells (row-major within each).
/// `counts` is scratch (cells + 1); `labelled` the labelled cells (and their provisional
/// labels) in row-major order.
/// Returns the number of cells in clusters.
fn gather_clusters(
    labels: &mut [u32],
    parent: &mut [u32],
    final_of: &mut [u32],
    counts: &mut [u32],
    cluster_start: &mut Vec<u32>,
    queue: &mut [u32],
    labelled: &[[u32; 2]],
) -> usize {
    let nclusters = number_clusters(labels, parent, final_of, labelled, |_, f, new| {
        if new {
            counts[f as usize] = 0;
        }
        counts[f as usize] += 1;
    });
    queue_clusters(
        labels,
        &mut counts[..nclusters as usize + 1],
        cluster_start,
        queue,
        labelled,
    )
}

/// The queue of [`gather_clusters`] from the numbered clusters (`labels`) and their cell
/// counts (`counts`, index = label; they become scratch): each cluster's start in
/// `cluster_start` and its cells, row-major, in `queue`. Returns the number of cells in
/// clusters.
fn queue_clusters(
    labels: &[u32],
    counts: &mut [u32],
    cluster_start: &mut Vec<u32>,
    queue: &mut [u32],
    labelled: &[[u32; 2]],
) -> usize {
    // Starts, then the cells (counts become each cluster's write position).
    cluster_start.clear();
    let mut at = 0u32;
    for c in &mut counts[1..] {
        cluster_start.push(at);
        let n = *c;
        *c = at;
        at += n;
    }
    for &[cell, _] in labelled {
        let pos = &mut counts[labels[cell as usize] as usize];
        queue[*pos as usize] = cell;
        *pos += 1;
    }
    at as usize
}

/// [`gather_clusters`] without the queue (for the filter when no fragments merge): the
/// same cluster numbers in `labels`, and per cluster its cell count in `counts`, the
/// returns in its cells (`cell_points`) in `points` and its
/// box (min xyz, max xyz of `cell_xyzr`) in `boxes`, grown over its cells in row-major
/// order (the order the queue holds them in, so the same box). Returns the number of
/// clusters.
#[allow(clippy::too_many_arguments)]
fn gather_cluster_boxes(
    labels: &mut [u32],
    parent: &mut [u32],
    final_of: &mut [u32],
    counts: &mut [u32],
    boxes: &mut [[[f32; 4]; 2]],
    points: &mut [u32],
    cell_xyzr: &[[f32; 4]],
    cell_points: &[u32],
    labelled: &[[u32; 2]],
) -> usize {
    // The cluster of the current run of cells (consecutive labelled cells mostly belong
    // to one) is grown in registers and written back when the run ends, so that its box
    // and counts do not go through memory cell after cell.
    let (mut cur, mut cur_count, mut cur_points) = (0usize, 0u32, 0u32);
    let mut cur_box = EMPTY_BOX;
    let nclusters = number_clusters(labels, parent, final_of, labelled, |cell, f, new| {
        let f = f as usize;
        if f != cur {
            if cur != 0 {
                (counts[cur], points[cur], boxes[cur]) = (cur_count, cur_points, cur_box);
            }
            (cur_count, cur_points, cur_box) = if new {
                (0, 0, EMPTY_BOX)
            } else {
                (counts[f], points[f], boxes[f])
            };
            cur = f;
        }
        cur_count += 1;
        cur_points += cell_points[cell as usize];
        // Cells hold finite returns; only extents (max − min) are used from these boxes.
        let [lo, hi] = &mut cur_box;
        grow_box(lo, hi, &cell_xyzr[cell as usize]);
    });
    if cur != 0 {
        (counts[cur], points[cur], boxes[cur]) = (cur_count, cur_points, cur_box);
    }
    nclusters as usize
}

/// Grows the box `lo`, `hi` of whole 4-lane records by `p` (one SIMD min and max). For
/// finite values only: plain comparisons, without `f32::min`/`max`'s NaN handling; a tie
/// keeps the running value (so of +0 and −0 the earlier one).
#[inline(always)]
fn grow_box(lo: &mut [f32; 4], hi: &mut [f32; 4], p: &[f32; 4]) {
    for a in 0..4 {
        lo[a] = if p[a] < lo[a] { p[a] } else { lo[a] };
        hi[a] = if p[a] > hi[a] { p[a] } else { hi[a] };
    }
}

/// Numbers the provisional sets as clusters from 1, by their first cell in row-major
/// order (`labelled`), writing each cell's cluster into `labels`, and calls
/// `visit(cell, cluster, first cell of the cluster)` for every labelled cell in order.
/// Returns the number of clusters.
#[inline(always)]
fn number_clusters(
    labels: &mut [u32],
    parent: &mut [u32],
    final_of: &mut [u32],
    labelled: &[[u32; 2]],
    mut visit: impl FnMut(u32, u32, bool),
) -> u32 {
    final_of.fill(LABEL_NONE);
    // A root is the smallest label of its set (`union`), so every parent is smaller than
    // its child and one pass in label order points every label at its root.
    for l in 1..parent.len() {
        let p = parent[l] as usize;
        parent[l] = parent[p];
    }
    let mut nclusters = 0u32;
    for &[cell, l] in labelled {
        let root = parent[l as usize] as usize;
        let new = final_of[root] == LABEL_NONE;
        if new {
            nclusters += 1;
            final_of[root] = nclusters;
        }
        let f = final_of[root];
        labels[cell as usize] = f;
        visit(cell, f, new);
    }
    nclusters
}

/// Lookup value: the elevation is outside the table.
const LUT_OUTSIDE: u32 = u16::MAX as u32;
/// Lookup value: the nearest beam is one our table drops.
const LUT_DROPPED: u32 = u16::MAX as u32 - 1;
/// [`cells_by_lanes`]' entry for a point on a ring our table drops (above every cell).
const LANES_DROPPED: u32 = EMPTY - 1;
const LUT_BINS: usize = 16_384;
/// Points per block of the projection: their cells found in lanes, then placed (the
/// block's cells and ranges still in the first-level cache).
const PROJECTION_BLOCK: usize = 512;
/// Steps a ring or column search takes from its starting guess before it falls back to
/// the lookup (ring) or the polynomial azimuth (column).
const MAX_WALK: usize = 3;

/// From interval `k` of an octant's `([lower, upper) edge of a / b, column)` list, at most
/// [`MAX_WALK`] steps to the interval holding `a / b` (compared as `a` against
/// `edge · b`): its column and index, or `None` when the walk leaves the list or runs out.
/// Interval `k` is tested against both its edges, then the walk goes the way `a` lies,
/// each step testing only the edge it has not crossed (the one it crossed is the
/// previous interval's other edge, the same value).
#[inline(always)]
fn walk_to_interval(
    intervals: &[([f32; 2], u16)],
    a: f32,
    b: f32,
    mut k: usize,
) -> Option<(usize, usize)> {
    let (e, col) = intervals.get(k)?;
    if a < e[0] * b {
        for _ in 0..MAX_WALK {
            k = k.checked_sub(1)?;
            let (e, col) = intervals.get(k)?;
            if a >= e[0] * b {
                return Some((*col as usize, k));
            }
        }
        None
    } else if a >= e[1] * b {
        for _ in 0..MAX_WALK {
            k += 1;
            let (e, col) = intervals.get(k)?;
            if a < e[1] * b {
                return Some((*col as usize, k));
            }
        }
        None
    } else {
        Some((*col as usize, k))
    }
}

/// `SensorModel::nearest_ring` tabulated over `sin(elevation) = z / range`: 16,384 bins
/// between the table's accepted limits (for `hdl64`, 0.002° per bin), merged into
/// *regions*, runs of bins with the same row. A point's region is found without a square
/// root or a division: `z / r ≥ e` ⇔ `z·|z| ≥ e·|e| · r²`, tested against the edges of
/// the previous point's region (clouds come ring by ring, so it mostly holds) and a
/// few regions on; only when that fails, the bin of `z / r` gives the start.
#[derive(Debug, Clone)]
struct RingLut {
    lo: f32,
    inv_step: f32,
    /// Per bin, its region.
    bin_region: Vec<u32>,
    /// Per region, its lower and upper edge `e` as `e·|e|` (`sin` of the elevation,
    /// squared with its sign). The first region's lower and the last one's upper edge
    /// are ±4 (beyond any `z·|z| / r²`), so every point is inside one.
    edges: Vec<[f32; 2]>,
    /// Per region: our row, [`LUT_DROPPED`] or [`LUT_OUTSIDE`].
    region_row: Vec<u32>,
}

impl RingLut {
    fn build(
        table: &SensorModel,
        map: Option<&[Option<u16>]>,
        cfg: &SegmentationConfig,
    ) -> Result<Self, SegmentError> {
        let tolerance_deg = cfg.ring_tolerance_deg;
        let recovery;
        let table = match &cfg.ring_recovery_elevations_deg {
            None => table,
            Some(e) => {
                if e.len() != table.rings() || e.windows(2).any(|w| w[0].is_nan() || w[0] <= w[1]) {
                    return Err(SegmentError::Config(format!(
                        "ring_recovery_elevations_deg: {} values for the {} rings of '{}', \
                         or not strictly descending",
                        e.len(),
                        table.rings(),
                        table.name
                    )));
                }
                recovery = SensorModel {
                    elevations_deg: e.clone(),
                    ..table.clone()
                };
                &recovery
            }
        };
        let e = &table.elevations_deg;
        let n = e.len();
        let (top_gap, bottom_gap) = if n > 1 {
            ((e[0] - e[1]) * 0.5, (e[n - 2] - e[n - 1]) * 0.5)
        } else {
            (1.0, 1.0)
        };
        let hi = (e[0] + top_gap + tolerance_deg)
            .min(90.0)
            .to_radians()
            .sin();
        let lo = (e[n - 1] - bottom_gap - tolerance_deg)
            .max(-90.0)
            .to_radians()
            .sin();
        let step = (hi - lo) / LUT_BINS as f32;
        let bin_row = |b: usize| {
            let s = lo + (b as f32 + 0.5) * step;
            let elev = s.clamp(-1.0, 1.0).asin().to_degrees();
            match table.nearest_ring(elev, tolerance_deg) {
                None => LUT_OUTSIDE,
                Some(r) => match map {
                    None => r as u32,
                    Some(m) => m.get(r).copied().flatten().map_or(LUT_DROPPED, u32::from),
                },
            }
        };
        // Region 0: below `lo`; the bins; then above the last bin.
        let mut edge2 = vec![-4.0f32];
        let mut region_row = vec![LUT_OUTSIDE];
        let mut bin_region = Vec::with_capacity(LUT_BINS);
        let push_edge = |at: f32, row: u32, edge2: &mut Vec<f32>, region_row: &mut Vec<u32>| {
            if region_row.last() != Some(&row) {
                edge2.push(at * at.abs());
                region_row.push(row);
            }
        };
        for b in 0..LUT_BINS {
            push_edge(
                lo + b as f32 * step,
                bin_row(b),
                &mut edge2,
                &mut region_row,
            );
            bin_region.push((region_row.len() - 1) as u32);
        }
        push_edge(
            lo + LUT_BINS as f32 * step,
            LUT_OUTSIDE,
            &mut edge2,
            &mut region_row,
        );
        edge2.push(4.0);
        Ok(Self {
            lo,
            inv_step: if step > 0.0 { 1.0 / step } else { 0.0 },
            bin_region,
            edges: edge2.windows(2).map(|w| [w[0], w[1]]).collect(),
            region_row,
        })
    }

    /// A lookup that is not usable yet (see [`Segmenter::set_source_sensor`]).
    fn unset() -> Self {
        Self {
            lo: 0.0,
            inv_step: 0.0,
            bin_region: Vec::new(),
            edges: Vec::new(),
            region_row: Vec::new(),
        }
    }

    fn is_unset(&self) -> bool {
        self.region_row.is_empty()
    }

    /// The row (or [`LUT_OUTSIDE`], [`LUT_DROPPED`]) of a point, seen from
    /// `(0, 0, origin_z)`, searched from `region` (the previous point's; updated).
    #[inline(always)]
    fn row_searched(&self, p: &Point, origin_z: f32, region: &mut usize) -> u32 {
        let z = p.z - origin_z;
        let w = p.x * p.x + p.y * p.y + z * z;
        // `w` is 0 only at the origin itself (NaN is excluded by the caller).
        if w <= 0.0 {
            return LUT_OUTSIDE;
        }
        *region = self.region(z, w, *region);
        self.region_row.get(*region).copied().unwrap_or(LUT_OUTSIDE)
    }

    /// The region of the bin of `sin_elev = z / range` (a starting guess).
    #[inline]
    fn bin_guess(&self, sin_elev: f32) -> usize {
        let b = (sin_elev - self.lo) * self.inv_step;
        if b.is_nan() || b < 0.0 {
            return 0;
        }
        self.bin_region
            .get(b as usize)
            .map_or(self.region_row.len() - 1, |&r| r as usize)
    }

    /// The region holding a point with `q = z·|z|` and `w = r² > 0` (z and r from the
    /// ring origin), searched from region `start` at most [`MAX_WALK`] steps away.
    #[inline(always)]
    fn walk(&self, q: f32, w: f32, start: usize) -> Option<usize> {
        let mut j = start;
        for _ in 0..MAX_WALK + 1 {
            let e = self.edges.get(j)?;
            if q < e[0] * w {
                j = j.checked_sub(1)?;
            } else if q >= e[1] * w {
                j += 1;
            } else {
                return Some(j);
            }
        }
        None
    }

    /// The region of a point with `z` and `w = r²` (from the ring origin; `w > 0`),
    /// starting at the guess `start`.
    #[inline(always)]
    fn region(&self, z: f32, w: f32, start: usize) -> usize {
        let q = z * z.abs();
        match self.walk(q, w, start) {
            Some(j) => j,
            None => self.region_from_bin(q, z, w),
        }
    }

    /// [`Self::region`] when the search from the previous point's region failed.
    #[cold]
    #[inline(never)]
    fn region_from_bin(&self, q: f32, z: f32, w: f32) -> usize {
        let guess = self.bin_guess(z / w.sqrt());
        self.walk(q, w, guess).unwrap_or(guess)
    }
}

/// The column of an unordered cloud's point, `column_of(fast_atan2(y, x))`, without the
/// division and polynomial per point. Within an octant of the plane (the signs of x and
/// y, and which of |x| and |y| is larger), that column is a step function of
/// `t = min(|x|, |y|) / max(|x|, |y|)`; its steps are found once, exactly, by bisection
/// over the `f32` values of `t` (`t_k`). A point's column is then the interval with
/// `t_k · max ≤ min < t_(k+1) · max` (the same up to the rounding of the division, for
/// points within an ulp of a step), searched from the previous point's interval (clouds
/// sweep in azimuth, so it is mostly the same or the next one).
#[derive(Debug, Clone)]
struct ColumnEdges {
    /// Per octant (x < 0, y < 0, |y| > |x| as bits 2, 1, 0), its intervals: the lower
    /// and upper `t`, and the column.
    octants: [Vec<([f32; 2], u16)>; 8],
    /// The same intervals by octant and column (at `octant · cols + column`): the lower
    /// and upper `t` of the column's interval, or `[∞, −∞]` where the octant has none.
    /// For [`cells_by_lanes`], which checks a column found from the azimuth.
    by_column: Vec<[f32; 2]>,
    inv_step: f32,
    cols: usize,
}

impl ColumnEdges {
    fn new(cols: usize, inv_azimuth_step: f32) -> Self {
        let octants = std::array::from_fn(|o| {
            let (x_neg, y_neg, swap) = (o & 4 != 0, o & 2 != 0, o & 1 != 0);
            // The column before its wrap-around (monotone in `t`), as `column_of` has it.
            let unwrapped = |bits: u32| -> isize {
                let a = ground::quadrant(
                    ground::atan_reduced(f32::from_bits(bits), swap),
                    x_neg,
                    y_neg,
                );
                ((std::f32::consts::PI - a) * inv_azimuth_step) as isize
            };
            let wrap = |c: isize| -> u16 { wrap_column(c, cols) as u16 };
            let end = 1.0f32.to_bits();
            let last = unwrapped(end);
            let mut at = 0u32;
            let mut lower = -1.0f32;
            let mut out = Vec::new();
            loop {
                let v = unwrapped(at);
                if v == last {
                    out.push(([lower, 2.0], wrap(v)));
                    break;
                }
                // The first `t` after `at` whose column is past `v`.
                let past = |bits: u32| (unwrapped(bits) - v) * (last - v).signum() > 0;
                let (mut lo, mut hi) = (at, end);
                while hi - lo > 1 {
                    let mid = lo + (hi - lo) / 2;
                    if past(mid) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                let t = f32::from_bits(hi);
                out.push(([lower, t], wrap(v)));
                lower = t;
                at = hi;
            }
            out
        });
        let mut by_column = vec![[f32::INFINITY, f32::NEG_INFINITY]; 8 * cols];
        for (o, intervals) in octants.iter().enumerate() {
            for &(e, col) in intervals {
                by_column[o * cols + col as usize] = e;
            }
        }
        Self {
            octants,
            by_column,
            inv_step: inv_azimuth_step,
            cols,
        }
    }

    /// Column of (x, y), searched from interval `start` of the previous point's octant
    /// (updated to this point's).
    #[inline(always)]
    fn column(&self, x: f32, y: f32, state: (usize, usize)) -> (usize, (usize, usize)) {
        let (ax, ay) = (x.abs(), y.abs());
        let swap = ay > ax;
        let (a, b) = if swap { (ax, ay) } else { (ay, ax) };
        let o = (usize::from(x < 0.0) << 2) | (usize::from(y < 0.0) << 1) | usize::from(swap);
        let intervals = &self.octants[o];
        if b > 0.0
            && o == state.0
            && let Some((col, k)) = walk_to_interval(intervals, a, b, state.1)
        {
            return (col, (o, k));
        }
        self.column_from_division(x, y, a, b, o)
    }

    /// [`Self::column`] when the search from the previous point's interval failed.
    #[cold]
    #[inline(never)]
    fn column_from_division(
        &self,
        x: f32,
        y: f32,
        a: f32,
        b: f32,
        o: usize,
    ) -> (usize, (usize, usize)) {
        let fallback = (
            column_of(ground::fast_atan2(y, x), self.inv_step, self.cols),
            (o, 0),
        );
        // `b` (the larger of |x| and |y|) is finite: 0 only on the z axis.
        if b <= 0.0 {
            return fallback;
        }
        let intervals = &self.octants[o];
        // The interval whose upper edge is the first above t, then checked as above.
        let t = a / b;
        let k = intervals
            .partition_point(|(e, _)| e[1] <= t)
            .min(intervals.len() - 1);
        walk_to_interval(intervals, a, b, k).map_or(fallback, |(col, k)| (col, (o, k)))
    }
}

/// Points as records of x, y, z and intensity (the layout [`lanes::Lanes::load_xyz`]
/// reads).
fn point_records(points: &[Point]) -> &[[f32; 4]] {
    const _: () = assert!(
        std::mem::size_of::<Point>() == std::mem::size_of::<[f32; 4]>()
            && std::mem::align_of::<Point>() == std::mem::align_of::<[f32; 4]>()
    );
    // SAFETY: `Point` is `repr(C)` of four `f32` (size and alignment checked above), the
    // layout of `[f32; 4]`; the records borrow the points.
    unsafe { std::slice::from_raw_parts(points.as_ptr().cast(), points.len()) }
}

/// What [`cells_by_lanes`] reads: the ring lookup and column search of unordered clouds.
struct LaneProjection<'a> {
    lut: &'a RingLut,
    columns: &'a ColumnEdges,
    origin_z: f32,
    rows: usize,
}

/// The cells of an unordered cloud's points found [`Lanes::N`] at a time, for the
/// projection's loop to place: each point's cell and range to `cell_out` and
/// `range_out`; [`LANES_DROPPED`] for a point on a ring our table drops (the searches
/// give [`LUT_DROPPED`]); or [`EMPTY`] where the lanes did not settle it (the scalar
/// searches then do, from the start, as for every point before).
///
/// A point is settled when its range is valid (above 1 mm, finite), a ring region
/// passes [`RingLut::walk`]'s edge tests for it, and the column found from its azimuth
/// ([`ground::fast_atan2`] and [`column_of`], in lanes) passes the interval tests of
/// [`ColumnEdges::column`]: the scalar searches' exact tests of the same edges, so it
/// gets the cell they give it. The region tried first is `region`, carried from chunk to
/// chunk (the last point's): a cloud that comes ring by ring stays in it for most
/// chunks. Where a chunk's points are not all in it (a new ring, or a cloud in firing
/// order, across the rings), each point's region is looked up from the bin of z / r
/// ([`RingLut::bin_guess`]). The azimuth's column fails its test only within rounding
/// of a column's edge. Points after the last whole chunk get [`EMPTY`].
///
/// # Safety
/// The CPU has `L`'s lanes ([`lanes::has_lanes`]).
#[inline(always)]
unsafe fn cells_by_lanes<L: Lanes>(
    ctx: &LaneProjection<'_>,
    points: &[[f32; 4]],
    region: &mut usize,
    cell_out: &mut [u32],
    range_out: &mut [f32],
) {
    let (lut, columns, n) = (ctx.lut, ctx.columns, L::N);
    let cols = columns.cols as u32;
    // SAFETY: the caller guarantees the lanes.
    unsafe {
        let zero = L::splat(0.0);
        let (min_range, inf) = (L::splat(1e-3), L::splat(f32::INFINITY));
        let origin_z = L::splat(ctx.origin_z);
        let (pi, half_pi) = (
            L::splat(std::f32::consts::PI),
            L::splat(std::f32::consts::FRAC_PI_2),
        );
        let inv_step = L::splat(columns.inv_step);
        let c = ground::ATAN_COEFFICIENTS.map(|v| L::splat(v));
        let (cols_u, minus_cols, none) = (
            L::splat_u(cols),
            L::splat_u(cols.wrapping_neg()),
            L::splat_u(0),
        );
        // Offsets of the octant's bits in `by_column` (x < 0, y < 0, |y| > |x|).
        let (x_at, y_at) = (L::splat_u(4 * cols), L::splat_u(2 * cols));
        let empty = L::splat_u(EMPTY);
        let (bin_lo, bin_step) = (L::splat(lut.lo), L::splat(lut.inv_step));
        let rows_u = L::splat_u(ctx.rows as u32);
        let (dropped_u, lanes_dropped) = (L::splat_u(LUT_DROPPED), L::splat_u(LANES_DROPPED));
        let all = (1u32 << n) - 1;
        for ((p, cell_out), range_out) in points
            .chunks_exact(n)
            .zip(cell_out.chunks_exact_mut(n))
            .zip(range_out.chunks_exact_mut(n))
        {
            let (x, y, z) = L::load_xyz(p);
            let (xx, yy) = (L::mul(x, x), L::mul(y, y));
            // `Point::range_m`.
            let r = L::sqrt(L::add(L::add(xx, yy), L::mul(z, z)));
            let valid = L::and(L::gt(r, min_range), L::lt(r, inf));
            // The ring: `RingLut::row_searched` in `region`.
            let region_row = lut.region_row.get(*region).map_or(LUT_OUTSIDE, |&r| r);
            let [lo, hi] = lut
                .edges
                .get(*region)
                .map_or([f32::INFINITY, f32::NEG_INFINITY], |&e| e);
            let zo = L::sub(z, origin_z);
            let w = L::add(L::add(xx, yy), L::mul(zo, zo));
            let q = L::mul(zo, L::abs(zo));
            // False where `w` is 0 (then `q` is 0 too and `hi · w` not above it) or
            // NaN, as `row_searched` has it.
            let inside =
                |lo: L::F, hi: L::F| L::and(L::le(L::mul(lo, w), q), L::lt(q, L::mul(hi, w)));
            let carried = inside(L::splat(lo), L::splat(hi));
            let (ring, row) = if L::bits(carried) == all {
                (carried, L::splat_u(region_row))
            } else {
                // Not all in `region` (the cloud changed rings, or fires across them):
                // each point's region from the bin of z / r (`RingLut::bin_guess`).
                let bin = L::trunc_u(L::mul(L::sub(L::div(zo, L::sqrt(w)), bin_lo), bin_step));
                let guess = L::gather_u(&lut.bin_region, bin);
                let (lo, hi) = L::gather2(&lut.edges, guess);
                let guess_row = L::gather_u(&lut.region_row, guess);
                (
                    L::or(carried, inside(lo, hi)),
                    L::select_u(carried, L::splat_u(region_row), guess_row),
                )
            };
            // The column: `ground::fast_atan2`, then `column_of`.
            let (ax, ay) = (L::abs(x), L::abs(y));
            let swap = L::gt(ay, ax);
            let (a, b) = (L::select(swap, ax, ay), L::select(swap, ay, ax));
            // Where `b` is 0 (on the z axis), `t` is NaN: the column's test below fails
            // there (`a < upper · b` is `0 < 0`), as `ColumnEdges::column` needs b > 0.
            let t = L::div(a, b);
            let t2 = L::mul(t, t);
            let mut poly = L::add(c[3], L::mul(t2, c[4]));
            for &ck in c[..3].iter().rev() {
                poly = L::add(ck, L::mul(t2, poly));
            }
            let poly = L::mul(t, poly);
            let (x_neg, y_neg) = (L::lt(x, zero), L::lt(y, zero));
            let az = L::select(swap, L::sub(half_pi, poly), poly);
            let az = L::select(x_neg, L::sub(pi, az), az);
            let az = L::select(y_neg, L::sub(zero, az), az);
            let col = L::trunc_u(L::mul(L::sub(pi, az), inv_step));
            let col = L::select_u(L::lt_u(col, cols_u), col, L::add_u(col, minus_cols));
            // Checked as `walk_to_interval` does, against its octant's interval.
            let at = L::add_u(
                L::add_u(col, L::select_u(x_neg, x_at, none)),
                L::add_u(
                    L::select_u(y_neg, y_at, none),
                    L::select_u(swap, cols_u, none),
                ),
            );
            let (e0, e1) = L::gather2(&columns.by_column, at);
            let column = L::and(L::le(L::mul(e0, b), a), L::lt(a, L::mul(e1, b)));
            // A row of ours, or one our table drops (its points are skipped).
            let (ours, dropped) = (L::lt_u(row, rows_u), L::eq_u(row, dropped_u));
            let known = L::and(valid, ring);
            let cells = L::select_u(
                L::and(known, L::and(ours, column)),
                L::add_u(L::mul_u(row, cols_u), col),
                L::select_u(L::and(known, dropped), lanes_dropped, empty),
            );
            cell_out.copy_from_slice(&L::u32s(cells)[..n]);
            range_out.copy_from_slice(&L::f32s(r)[..n]);
            // Follow the ring: the last point's region, where it is not `region` (its
            // row is not needed; an invalid point leaves `region` as it is or in range).
            if L::bits(carried) >> (n - 1) == 0 {
                let [x, y, z, intensity] = p[n - 1];
                let last = Point { x, y, z, intensity };
                lut.row_searched(&last, ctx.origin_z, region);
            }
        }
    }
    let whole = points.len() / n * n;
    cell_out[whole..].fill(EMPTY);
}

/// [`cells_by_lanes`] with AVX2 (eight lanes).
///
/// # Safety
/// The CPU must support AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn cells_by_avx2(
    ctx: &LaneProjection<'_>,
    points: &[[f32; 4]],
    region: &mut usize,
    cell_out: &mut [u32],
    range_out: &mut [f32],
) {
    // SAFETY: this function enables AVX2 and POPCNT, and its caller guarantees them.
    unsafe { cells_by_lanes::<lanes::Avx2>(ctx, points, region, cell_out, range_out) }
}

/// [`cells_by_lanes`] with this CPU's lanes.
///
/// # Safety
/// The CPU has the lanes ([`lanes::has_lanes`]).
unsafe fn cells_with_lanes(
    ctx: &LaneProjection<'_>,
    points: &[Point],
    region: &mut usize,
    cell_out: &mut [u32],
    range_out: &mut [f32],
) {
    let points = point_records(points);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the caller guarantees AVX2 and POPCNT.
    unsafe {
        cells_by_avx2(ctx, points, region, cell_out, range_out)
    };
    #[cfg(target_arch = "aarch64")]
    // SAFETY: NEON is part of the aarch64 baseline.
    unsafe {
        cells_by_lanes::<lanes::Neon>(ctx, points, region, cell_out, range_out)
    };
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let _ = (ctx, points, region, cell_out, range_out);
}

/// Centroid, axis-aligned box and eigen features of `pts`. One pass: sums of the
/// offsets from the first point and of their products, in f64 (the shift keeps the
/// covariance free of cancellation at ranges of tens of metres).
fn summarise(pts: &[Point], info: &mut SegmentInfo) {
    let Some(p0) = pts.first() else {
        return;
    };
    let o = [p0.x as f64, p0.y as f64, p0.z as f64];
    let (mut sx, mut sy, mut sz) = (0f64, 0f64, 0f64);
    let (mut sxx, mut sxy, mut sxz, mut syy, mut syz, mut szz) =
        (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
    // The box over whole records (one SIMD min and max per point; the intensity lane is
    // not used). Segment points are finite, so plain comparisons give the box that
    // `f32::min` and `max` gave on x86-64 (as compiled there, minps/maxps with the
    // running value kept on a tie, as here) without their NaN handling. (Elsewhere a tie
    // of +0 and −0 may keep the other zero than `f32::min` would: equal values.)
    let mut lo = [p0.x, p0.y, p0.z, p0.intensity];
    let mut hi = lo;
    for p in pts {
        grow_box(&mut lo, &mut hi, &[p.x, p.y, p.z, p.intensity]);
        let (x, y, z) = (p.x as f64 - o[0], p.y as f64 - o[1], p.z as f64 - o[2]);
        sx += x;
        sy += y;
        sz += z;
        sxx += x * x;
        sxy += x * y;
        sxz += x * z;
        syy += y * y;
        syz += y * z;
        szz += z * z;
    }
    let nf = pts.len() as f64;
    let (mx, my, mz) = (sx / nf, sy / nf, sz / nf);
    let cxx = sxx / nf - mx * mx;
    let cxy = sxy / nf - mx * my;
    let cxz = sxz / nf - mx * mz;
    let cyy = syy / nf - my * my;
    let cyz = syz / nf - my * mz;
    let czz = szz / nf - mz * mz;
    let cov = Matrix3::new(cxx, cxy, cxz, cxy, cyy, cyz, cxz, cyz, czz);
    info.centroid = [(mx + o[0]) as f32, (my + o[1]) as f32, (mz + o[2]) as f32];
    // Whole records through `black_box`: otherwise the vectoriser groups the three lanes
    // of the minimum with the first of the maximum (their places in `SegmentInfo`) and
    // the loop above becomes compares and shuffles instead of one `minps` and `maxps`.
    let (lo, hi) = (std::hint::black_box(lo), std::hint::black_box(hi));
    info.min = [lo[0], lo[1], lo[2]];
    info.max = [hi[0], hi[1], hi[2]];
    info.features = EigenFeatures::from_covariance(&cov);
}

#[cfg(test)]
mod breakdown;
#[cfg(test)]
mod tests;
