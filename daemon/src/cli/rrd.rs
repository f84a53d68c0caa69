//! `oneshot localize --rerun FILE.rrd`: records every localized scan for the rerun viewer
//! (the paper's Figure 5 view), written with rerun's own encoder, chunk and archetype
//! crates (`re_log_encoding`, `re_chunk`, `re_sdk_types`; rerun 0.36).
//!
//! Entities (all in the map frame, z up), on the timelines `frame` (sequence) and `stamp`
//! (duration, seconds); every per-scan entity is logged on every scan (empty when there
//! is nothing), so the viewer never shows a stale one:
//! - `world/map/segments` (static): every map segment centroid, grey;
//! - `world/scan/points`: the scan, each point coloured by its segment (ground dark grey,
//!   other points light grey); in the map frame with the estimated pose when there is
//!   one, else in the sensor frame;
//! - `world/scan/centroids`: the query segment centroids, in their segment's colour;
//! - `world/map/matched`: the map segments that are candidate matches, green when they
//!   are in the clique, orange otherwise;
//! - `world/matches/candidates`: one line per candidate, query centroid → map centroid;
//! - `world/matches/clique`: the lines of the clique members, thick and green;
//! - `world/pose`: the estimated pose as x, y, z arrows (red, green, blue; 2 m);
//! - `status`: one text log line per scan (status, confidence, counts, reason);
//! - `plots/confidence`: the confidence as a scalar.

use anyhow::{Context, bail};
use nalgebra::{Isometry3, Point3, Vector3};
use oneshot::cloud::Point;
use oneshot::localizer::{LocalizationOutcome, Localizer, OutcomeStatus};
use oneshot::map::Map;
use oneshot::segment::POINT_GROUND;
use re_chunk::{Chunk, RowId, TimePoint, Timeline};
use re_log_encoding::{CrateVersion, Encoder, EncodingOptions};
use re_log_types::{EntityPath, LogMsg, SetStoreInfo, StoreId, StoreInfo, StoreKind, StoreSource};
use re_sdk_types::AsComponents;
use re_sdk_types::archetypes::{
    Arrows3D, LineStrips3D, Points3D, RecordingInfo, Scalars, TextLog, ViewCoordinates,
};
use re_sdk_types::components::{Color, TextLogLevel, Timestamp};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Entity of the static map segment centroids.
pub const MAP_SEGMENTS: &str = "world/map/segments";
/// Entity of the scan points.
pub const SCAN_POINTS: &str = "world/scan/points";
/// Entity of the query segment centroids.
pub const SCAN_CENTROIDS: &str = "world/scan/centroids";
/// Entity of the matched map segments.
pub const MAP_MATCHED: &str = "world/map/matched";
/// Entity of the candidate match lines.
pub const MATCH_LINES: &str = "world/matches/candidates";
/// Entity of the clique's match lines.
pub const CLIQUE_LINES: &str = "world/matches/clique";
/// Entity of the pose arrows.
pub const POSE: &str = "world/pose";
/// Entity of the status text.
pub const STATUS: &str = "status";
/// Entity of the confidence plot.
pub const CONFIDENCE: &str = "plots/confidence";

/// Colour of ground points.
pub const GROUND_RGB: [u8; 3] = [90, 90, 90];
/// Colour of points in no segment.
pub const NONE_RGB: [u8; 3] = [180, 180, 180];
const MAP_RGB: [u8; 3] = [140, 140, 160];
const CLIQUE_RGB: [u8; 3] = [40, 220, 60];
const CANDIDATE_RGB: [u8; 3] = [255, 150, 30];
const POSE_ARROW_M: f32 = 2.0;

/// Colour of segment `i`: hues a golden angle apart, so neighbouring indices differ.
pub fn segment_rgb(i: u32) -> [u8; 3] {
    let h = (f64::from(i) * 0.618_033_988_749_895).fract() * 6.0;
    let (s, v) = (0.8, 0.95);
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let q = |u: f64| ((u + m) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

fn color(rgb: [u8; 3]) -> Color {
    Color::from_rgb(rgb[0], rgb[1], rgb[2])
}

/// An `.rrd` file being written (to `FILE.rrd.tmp`, renamed to `FILE.rrd` by
/// [`Recorder::finish`]).
pub struct Recorder {
    encoder: Encoder<BufWriter<File>>,
    store_id: StoreId,
    path: PathBuf,
    tmp: PathBuf,
    frame: Timeline,
    stamp: Timeline,
    positions: Vec<[f32; 3]>,
    colors: Vec<Color>,
    lines: Vec<[[f32; 3]; 2]>,
    matched: Vec<(u32, bool, [f32; 3])>,
}

impl Recorder {
    /// Starts a recording at `path`.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let file = File::create(&tmp)
            .with_context(|| format!("cannot create rerun recording '{}'", tmp.display()))?;
        let encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_COMPRESSED,
            BufWriter::new(file),
        )
        .with_context(|| format!("'{}'", tmp.display()))?;
        let store_id = StoreId::random(StoreKind::Recording, "oneshot");
        let mut rec = Recorder {
            encoder,
            store_id: store_id.clone(),
            path: path.to_path_buf(),
            tmp,
            frame: Timeline::new_sequence("frame"),
            stamp: Timeline::new_duration("stamp"),
            positions: Vec::new(),
            colors: Vec::new(),
            lines: Vec::new(),
            matched: Vec::new(),
        };
        let info = StoreInfo::new(
            store_id,
            StoreSource::Other(format!("oneshot {}", env!("CARGO_PKG_VERSION"))),
        );
        rec.append(LogMsg::SetStoreInfo(SetStoreInfo {
            row_id: *RowId::new(),
            info,
        }))?;
        let name = format!(
            "oneshot localize {}",
            path.file_stem().unwrap_or_default().to_string_lossy()
        );
        rec.log(
            EntityPath::properties(),
            TimePoint::default(),
            &RecordingInfo::new()
                .with_name(name)
                .with_start_time(Timestamp::now()),
        )?;
        rec.log(
            "world".into(),
            TimePoint::default(),
            &ViewCoordinates::RIGHT_HAND_Z_UP(),
        )?;
        Ok(rec)
    }

    fn append(&mut self, msg: LogMsg) -> anyhow::Result<()> {
        self.encoder
            .append(&msg)
            .with_context(|| format!("cannot write rerun recording '{}'", self.tmp.display()))?;
        Ok(())
    }

    fn log(
        &mut self,
        entity: EntityPath,
        time: TimePoint,
        archetype: &dyn AsComponents,
    ) -> anyhow::Result<()> {
        let chunk = Chunk::builder(entity)
            .with_archetype(RowId::new(), time, archetype)
            .build()?;
        let msg = LogMsg::ArrowMsg(self.store_id.clone(), chunk.to_arrow_msg()?);
        self.append(msg)
    }

    /// Logs the map's segment centroids once (static).
    pub fn log_map(&mut self, map: &Map) -> anyhow::Result<()> {
        let points = Points3D::new(map.segments.centroids.iter().copied())
            .with_colors([color(MAP_RGB)])
            .with_radii([0.15f32]);
        self.log(MAP_SEGMENTS.into(), TimePoint::default(), &points)
    }

    /// Logs one scan and what `loc` made of it in its last call (`outcome`): its
    /// segmentation ([`Localizer::last_segments`]), candidates and clique.
    pub fn log_scan(
        &mut self,
        frame: u64,
        stamp_s: f64,
        points: &[Point],
        outcome: &LocalizationOutcome,
        loc: &Localizer,
    ) -> anyhow::Result<()> {
        let (candidates, clique) = (loc.last_candidates(), loc.last_clique());
        let frame_i = i64::try_from(frame).context("frame number out of range")?;
        let time = TimePoint::default().with(self.frame, frame_i).with(
            self.stamp,
            re_log_types::TimeInt::from_secs(if stamp_s.is_finite() { stamp_s } else { 0.0 }),
        );
        // The estimated pose when there is one (also a pose refused only for its low
        // confidence), else the sensor frame.
        let pose = outcome.t_map_sensor.unwrap_or_else(Isometry3::identity);
        let to_map = |p: [f32; 3]| -> [f32; 3] {
            let q = pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            [q.x as f32, q.y as f32, q.z as f32]
        };

        // Points by segment: the localizer's own segmentation of this scan.
        let view = loc.last_segments().with_context(|| {
            format!("rerun recording, frame {frame}: the localizer kept no segmentation")
        })?;
        if view.len() != outcome.segments {
            bail!(
                "rerun recording, frame {frame}: {} segments, the localizer found {}",
                view.len(),
                outcome.segments
            );
        }
        let labels = view.point_segments();
        let mut seg_centroids = Vec::with_capacity(view.len());
        seg_centroids.extend(view.iter().map(|s| s.info.centroid));
        self.positions.clear();
        self.colors.clear();
        for (i, p) in points.iter().enumerate() {
            self.positions.push(to_map([p.x, p.y, p.z]));
            let rgb = match labels.get(i).copied() {
                Some(POINT_GROUND) => GROUND_RGB,
                Some(s) if (s as usize) < seg_centroids.len() => segment_rgb(s),
                _ => NONE_RGB,
            };
            self.colors.push(color(rgb));
        }
        let scan = Points3D::new(self.positions.iter().copied())
            .with_colors(self.colors.iter().copied())
            .with_radii([0.04f32]);
        self.log(SCAN_POINTS.into(), time.clone(), &scan)?;

        let centroids = Points3D::new(seg_centroids.iter().map(|c| to_map(*c)))
            .with_colors((0..seg_centroids.len() as u32).map(|i| color(segment_rgb(i))))
            .with_radii([0.2f32]);
        self.log(SCAN_CENTROIDS.into(), time.clone(), &centroids)?;

        // Matched map segments (clique members marked) and the match lines.
        self.matched.clear();
        self.matched
            .extend(candidates.iter().map(|c| (c.map, false, c.map_centroid)));
        for &k in clique {
            if let Some(c) = candidates.get(k as usize) {
                self.matched.push((c.map, true, c.map_centroid));
            }
        }
        // One entry per map segment, a clique member when any of its entries is.
        self.matched
            .sort_unstable_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(&a.1)));
        self.matched.dedup_by_key(|m| m.0);
        let matched = Points3D::new(self.matched.iter().map(|m| m.2))
            .with_colors(
                self.matched
                    .iter()
                    .map(|m| color(if m.1 { CLIQUE_RGB } else { CANDIDATE_RGB })),
            )
            .with_radii([0.25f32]);
        self.log(MAP_MATCHED.into(), time.clone(), &matched)?;

        self.lines.clear();
        self.lines.extend(
            candidates
                .iter()
                .map(|c| [to_map(c.query_centroid), c.map_centroid]),
        );
        let lines = LineStrips3D::new(self.lines.iter().copied())
            .with_colors([Color::from_unmultiplied_rgba(200, 200, 200, 90)])
            .with_radii([0.01f32]);
        self.log(MATCH_LINES.into(), time.clone(), &lines)?;

        self.lines.clear();
        self.lines.extend(
            clique
                .iter()
                .filter_map(|&k| candidates.get(k as usize))
                .map(|c| [to_map(c.query_centroid), c.map_centroid]),
        );
        let lines = LineStrips3D::new(self.lines.iter().copied())
            .with_colors([color(CLIQUE_RGB)])
            .with_radii([0.05f32]);
        self.log(CLIQUE_LINES.into(), time.clone(), &lines)?;

        // The pose as three arrows (none without a pose).
        let (origins, vectors): (Vec<[f32; 3]>, Vec<[f32; 3]>) = match outcome.t_map_sensor {
            Some(t) => {
                let o = t.translation.vector;
                let origin = [o.x as f32, o.y as f32, o.z as f32];
                [Vector3::x(), Vector3::y(), Vector3::z()]
                    .iter()
                    .map(|a| {
                        let v = t.rotation * a * f64::from(POSE_ARROW_M);
                        (origin, [v.x as f32, v.y as f32, v.z as f32])
                    })
                    .unzip()
            }
            None => (Vec::new(), Vec::new()),
        };
        let arrows = Arrows3D::from_vectors(vectors)
            .with_origins(origins)
            .with_colors([
                color([230, 40, 40]),
                color([40, 200, 40]),
                color([40, 80, 230]),
            ])
            .with_radii([0.06f32]);
        self.log(POSE.into(), time.clone(), &arrows)?;

        let mut text = format!(
            "frame {frame}: {}, confidence {:.3}, {} segments, {} candidates, clique {}, ICP fitness {:.3}",
            outcome.status_str(),
            outcome.confidence,
            outcome.segments,
            outcome.candidates,
            outcome.clique,
            outcome.icp_fitness
        );
        if let Some(r) = &outcome.reason {
            text.push_str(&format!(" ({r})"));
        }
        let level = if outcome.status == OutcomeStatus::Localized {
            TextLogLevel::INFO
        } else {
            TextLogLevel::WARN
        };
        self.log(
            STATUS.into(),
            time.clone(),
            &TextLog::new(text).with_level(level),
        )?;
        self.log(CONFIDENCE.into(), time, &Scalars::new([outcome.confidence]))
    }

    /// Writes the end of the stream and renames the file into place; returns its path.
    pub fn finish(mut self) -> anyhow::Result<PathBuf> {
        let tmp = self.tmp.clone();
        let what = || format!("cannot finish rerun recording '{}'", tmp.display());
        self.encoder.finish().with_context(what)?;
        self.encoder.flush_blocking().with_context(what)?;
        let file = self
            .encoder
            .into_inner()
            .with_context(what)?
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        file.sync_all().with_context(what)?;
        std::fs::rename(&self.tmp, &self.path).with_context(|| {
            format!(
                "cannot rename '{}' to '{}'",
                self.tmp.display(),
                self.path.display()
            )
        })?;
        Ok(self.path)
    }
}
