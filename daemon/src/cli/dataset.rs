//! `oneshot dataset segments`: voxelized segments with object ids for descriptor training.

use anyhow::{Context, bail};
use oneshot::dataset::Sequence;
use oneshot::describe::dataset::{Record, SegmentTable, Source, majority_instance};
use oneshot::describe::overlap::{Footprint, hull_objects};
use oneshot::describe::patch::{CameraModel, PatchConfig, PatchExtractor, PatchFile};
use oneshot::describe::voxel::{DEFAULT_GRID, Voxelizer};
use std::collections::HashMap;
use std::path::PathBuf;

/// The patch extractor of a sequence's camera 2 (P2, `Tr`), sized from its first image.
pub fn extractor_for(seq: &Sequence, cfg: PatchConfig) -> anyhow::Result<PatchExtractor> {
    let calib = seq
        .calib()
        .with_context(|| format!("'{}' has no calib.txt", seq.root().display()))?;
    let first = seq.frames().first().copied().unwrap_or(0);
    let img = seq
        .read_image(first)?
        .with_context(|| format!("no image '{}'", seq.image_path(first).display()))?;
    let cam = CameraModel::new(
        img.width(),
        img.height(),
        &calib.p[2],
        &calib.t_cam0_lidar_matrix,
    );
    Ok(PatchExtractor::new(cam, cfg)?)
}

/// What to build.
#[derive(clap::Subcommand, Debug)]
pub enum DatasetCommand {
    /// Segments of every scan with object ids from instance labels, or for unlabelled
    /// sequences from SegMap's criterion (`--truth hull`) (format: see
    /// `describe::dataset`).
    Segments(SegmentsArgs),
}

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct SegmentsArgs {
    /// Sequence folders (KITTI layout with labels/).
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Sensor table of the segmenter.
    #[arg(long, default_value = "vlp16")]
    pub sensor: String,
    /// Table the clouds were recorded with, when it differs (default: hdl64 for hdl64-16).
    #[arg(long)]
    pub source_sensor: Option<String>,
    /// Use every N-th frame.
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Minimum share of a segment's points on its majority instance.
    #[arg(long, default_value_t = 0.8)]
    pub min_purity: f32,
    /// Ground truth.
    #[command(flatten)]
    pub truth: TruthArgs,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write camera patches of the segments (sidecar, format OSPATCH1; see
    /// `describe::patch::PatchFile`). Needs image_2/ and calib.txt.
    #[arg(long)]
    pub patches: Option<PathBuf>,
    /// Side of the patches, pixels.
    #[arg(long, default_value_t = 64)]
    pub patch_size: usize,
}

/// `--truth hull`: object ids from the footprints, world by world (`hull_objects`), numbered
/// from 0 over the file.
fn hull_ids(
    table: &mut SegmentTable,
    pending: &[(String, usize, Option<Footprint>)],
    min_iou: f64,
) -> anyhow::Result<()> {
    let mut worlds: Vec<&str> = pending.iter().map(|p| p.0.as_str()).collect();
    worlds.sort_unstable();
    worlds.dedup();
    let mut next = 0u32;
    for w in worlds {
        let at: Vec<usize> = (0..pending.len()).filter(|&i| pending[i].0 == w).collect();
        let scans: Vec<usize> = at.iter().map(|&i| pending[i].1).collect();
        let footprints: Vec<Option<&Footprint>> =
            at.iter().map(|&i| pending[i].2.as_ref()).collect();
        let ids = hull_objects(&scans, &footprints, min_iou);
        let most = ids.iter().copied().max().unwrap_or(0);
        for (k, (&i, &id)) in at.iter().zip(&ids).enumerate() {
            // Id 0: no footprint (no finite point); such a segment is its own object.
            let object = if id == 0 {
                next + most + u32::try_from(k)?
            } else {
                next + id - 1
            };
            table.records[i].object = object;
        }
        next = next
            .checked_add(most + u32::try_from(at.len())?)
            .context("too many objects")?;
    }
    Ok(())
}

/// Where object ids come from (`oneshot dataset segments`, `oneshot eval descriptors`).
#[derive(clap::Args, Debug, Clone)]
pub struct TruthArgs {
    /// Object ids from `labels` (instance labels, labels/) or `hull` (SegMap's criterion,
    /// `describe::overlap`: segments of different scans whose grown convex hulls in the
    /// world frame overlap by `--hull-min-iou` of their union are one object; needs
    /// poses, not labels; the scans must share one world frame: one sequence, or drives
    /// of one world).
    #[arg(long = "truth", default_value = "labels", value_parser = ["labels", "hull"])]
    pub truth: String,
    /// `--truth hull`: growth of each hull (metres; range noise and pose error).
    #[arg(long, default_value_t = oneshot::describe::overlap::DEFAULT_MARGIN_M)]
    pub hull_margin_m: f64,
    /// `--truth hull`: overlap (intersection over union of the grown prisms) that makes two
    /// segments one object.
    #[arg(long, default_value_t = oneshot::describe::overlap::DEFAULT_MIN_IOU)]
    pub hull_min_iou: f64,
}

impl TruthArgs {
    /// The hulls' margin with `--truth hull`, else `None` (labels).
    pub fn hull_margin_m(&self) -> Option<f64> {
        (self.truth == "hull").then_some(self.hull_margin_m)
    }

    /// A frame's pose, which `--truth hull` needs (an error naming the frame without it).
    pub fn pose(
        &self,
        seq: &Sequence,
        frame: usize,
    ) -> anyhow::Result<Option<nalgebra::Isometry3<f64>>> {
        let t = seq.t_world_lidar(frame);
        if self.truth == "hull" && t.is_none() {
            bail!(
                "--truth hull needs the pose of frame {frame} in '{}' (poses.txt, calib.txt)",
                seq.root().display()
            );
        }
        Ok(t)
    }
}

/// Runs the subcommand.
pub fn run(cmd: DatasetCommand) -> anyhow::Result<()> {
    let DatasetCommand::Segments(args) = cmd;
    if args.every == 0 {
        bail!("--every must be >= 1");
    }
    let mut seg = super::map::build_segmenter(&args.sensor, args.source_sensor.as_deref())?;
    let vox = Voxelizer::new(DEFAULT_GRID)?;
    let mut table = SegmentTable::new(DEFAULT_GRID);
    let mut ids: HashMap<(String, u16), u32> = HashMap::new();
    let mut grid = vec![0.0f32; DEFAULT_GRID.cells()];
    let mut scratch = Vec::new();
    let (mut seen, mut impure) = (0usize, 0usize);
    let patch_cfg = PatchConfig {
        size: args.patch_size,
        ..PatchConfig::default()
    };
    let mut patches = args
        .patches
        .as_ref()
        .map(|_| PatchFile::new(patch_cfg.size));
    let mut patch = vec![0u8; patch_cfg.size * patch_cfg.size * 3];
    let hull_margin_m = args.truth.hull_margin_m();
    let hull = hull_margin_m.is_some();
    // `--truth hull`: per record, its world, its scan (source, frame) and its footprint.
    let mut pending: Vec<(String, usize, Option<Footprint>)> = Vec::new();
    for dir in &args.dataset {
        let seq = Sequence::open(dir)?;
        let extractor = match &patches {
            Some(_) => Some(extractor_for(&seq, patch_cfg)?),
            None => None,
        };
        let canon = std::fs::canonicalize(dir)
            .with_context(|| format!("cannot resolve '{}'", dir.display()))?;
        let world = canon
            .parent()
            .filter(|p| p.file_name().is_some_and(|n| n == "sequences"))
            .and_then(|p| p.parent())
            .unwrap_or(&canon)
            .display()
            .to_string();
        let src = u32::try_from(table.sources.len())?;
        table.sources.push(Source {
            dataset: canon.display().to_string(),
            world: world.clone(),
        });
        for &frame in seq.frames().iter().step_by(args.every) {
            // One label per point, checked by the reader.
            let fr = seq.read_frame(frame)?;
            let labels = match (fr.labels, hull) {
                (Some(l), false) => Some(l),
                (None, false) => continue,
                (_, true) => None,
            };
            let t_world_lidar = args.truth.pose(&seq, frame)?;
            let points = fr.points;
            let image = match &extractor {
                Some(_) => Some(seq.read_image(frame)?.with_context(|| {
                    format!("--patches: no image '{}'", seq.image_path(frame).display())
                })?),
                None => None,
            };
            let view = seg
                .segment(&points, None)
                .with_context(|| format!("segmenting '{}'", seq.scan_path(frame).display()))?;
            for s in view.iter() {
                seen += 1;
                let (object, class, purity) = match (&labels, t_world_lidar) {
                    (Some(labels), _) => {
                        let Some((inst, class, purity)) =
                            majority_instance(labels, s.indices, &mut scratch)
                        else {
                            continue;
                        };
                        if purity < args.min_purity {
                            impure += 1;
                            continue;
                        }
                        let next = u32::try_from(ids.len())?;
                        (
                            *ids.entry((world.clone(), inst)).or_insert(next),
                            class,
                            purity,
                        )
                    }
                    // The object id is set below, once every scan's footprints are in.
                    (None, Some(_)) => (0, 0, f32::NAN),
                    (None, None) => continue,
                };
                let mut scale = [0.0; 3];
                let Ok(aligned) = vox.voxelize_into(s.points, 0, &mut grid, &mut scale) else {
                    continue;
                };
                if let (Some(margin_m), Some(t)) = (hull_margin_m, t_world_lidar) {
                    let scan = (src as usize) << 32 | frame;
                    let footprint = Footprint::of_segment(&t, s.points, margin_m);
                    pending.push((world.clone(), scan, footprint));
                }
                if let (Some(file), Some(ex), Some(img)) = (&mut patches, &extractor, &image) {
                    let b = ex.extract(img, s.points, &mut patch)?;
                    file.push(b.as_ref(), &patch);
                }
                table.push(
                    &grid,
                    scale,
                    aligned.z_range_m,
                    Record {
                        object,
                        source: src,
                        frame: u32::try_from(frame)?,
                        points: u32::try_from(s.points.len())?,
                        purity,
                        class: class as u32,
                    },
                )?;
            }
        }
        eprintln!(
            "{}: {} segments kept so far, {} objects",
            dir.display(),
            table.records.len(),
            table.objects()
        );
    }
    if hull {
        hull_ids(&mut table, &pending, args.truth.hull_min_iou)?;
    }
    let bytes = table.encode()?;
    oneshot::io::write_atomic(&args.out, &bytes)?;
    if let (Some(file), Some(path)) = (&patches, &args.patches) {
        oneshot::io::write_atomic(path, &file.encode()?)?;
        println!(
            "{} of {} segments in the camera's view -> {}",
            file.in_view(),
            file.len(),
            path.display()
        );
    }
    println!(
        "{} segments of {} looked at ({} below purity {}), {} objects -> {}",
        table.records.len(),
        seen,
        impure,
        args.min_purity,
        table.objects(),
        args.out.display()
    );
    Ok(())
}
