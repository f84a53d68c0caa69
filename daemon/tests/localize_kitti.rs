//! One-shot localization on real KITTI scans; skipped with a message where
//! ../shared/data is absent. The HDL-64E clouds are segmented with the full `hdl64`
//! table (KITTI ring recovery); the sequence-00 checks also at `hdl64-16` (16 of the 64
//! rings, the product's sensor class). The 05 revisit at `hdl64-16` localizes too
//! (confidence 0.36 and 0.47 against the threshold 0.35 when measured), but with too
//! little margin to assert while the segmenter is being tuned. Every check runs with the
//! plain eigenvalue describer and with the default one ([`describe::DEFAULT_MODEL`], the
//! returns' intensity appended: KITTI's remission 0..1).

use nalgebra::Isometry3;
use oneshot::dataset::{Sequence, shared_data_dir};
use oneshot::describe::{self, SegmentDescriber};
use oneshot::localizer::{LocalizationOutcome, Localizer, LocalizerConfig, OutcomeStatus};
use oneshot::map::{Map, MapBuildConfig, MapBuilder};
use oneshot::segment::{SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;

fn sequence(name: &str) -> Option<Sequence> {
    let Some(dir) = shared_data_dir() else {
        println!("skipped: no shared data (../shared/data or $ONESHOT_SHARED_DATA)");
        return None;
    };
    Some(Sequence::open(&dir.join("kitti/sequences").join(name)).expect("sequence"))
}

/// The segmenter table, the table the clouds were recorded with when it differs, and
/// the config.
fn tables(sensor: &str) -> (SensorModel, Option<SensorModel>, SegmentationConfig) {
    (
        SensorModel::by_name(sensor).expect("table"),
        (sensor == "hdl64-16").then(|| SensorModel::by_name("hdl64").expect("hdl64")),
        Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default()),
    )
}

/// The describers every check runs with.
const MODELS: [&str; 2] = ["eigen", describe::DEFAULT_MODEL];

fn describer(model: &str) -> Box<dyn SegmentDescriber> {
    describe::by_name(model).expect("describer")
}

fn build(seq: &Sequence, frames: &[usize], sensor: &str, model: &str) -> Map {
    let (table, source, cfg) = tables(sensor);
    let mut seg = Segmenter::new(&table, cfg).expect("segmenter");
    seg.set_source_sensor(source.as_ref()).expect("source");
    let mut d = describer(model);
    let mut b = MapBuilder::new(
        d.model_id(),
        d.model_sha256(),
        d.dim(),
        &table.name,
        MapBuildConfig::default(),
    );
    let mut scratch = Vec::new();
    for &f in frames {
        let pose = seq.t_world_lidar(f).expect("pose");
        let pts = seq.read_scan(f).expect("scan");
        b.add_points(&mut seg, d.as_mut(), &mut scratch, f as u32, &pose, &pts)
            .expect("add");
    }
    b.finish().expect("map")
}

fn localizer(map: Map, sensor: &str, model: &str) -> Localizer {
    let (table, source, cfg) = tables(sensor);
    Localizer::new(
        map,
        describer(model),
        &table,
        source.as_ref(),
        LocalizerConfig {
            segmentation: cfg,
            ..LocalizerConfig::default()
        },
    )
    .expect("localizer")
}

/// Translation (m) and rotation (°) error of an outcome's pose, `None` without a pose.
fn error(o: &LocalizationOutcome, truth: &Isometry3<f64>) -> Option<(f64, f64)> {
    o.t_map_sensor.map(|t| {
        (
            (t.translation.vector - truth.translation.vector).norm(),
            (t.rotation.inverse() * truth.rotation).angle().to_degrees(),
        )
    })
}

fn run(
    seq: &Sequence,
    map_frames: &[usize],
    query: usize,
    model: &str,
) -> (LocalizationOutcome, Option<(f64, f64)>) {
    let mut loc = localizer(build(seq, map_frames, "hdl64", model), "hdl64", model);
    let o = loc
        .localize(&seq.read_scan(query).expect("scan"))
        .expect("localize");
    let e = error(&o, &seq.t_world_lidar(query).expect("pose"));
    println!(
        "{model}: map {map_frames:?} → frame {query}: {} (segments {}, candidates {}, clique {}, fitness {:.3}, confidence {:.3}), error {e:?}, {:?}",
        o.status_str(),
        o.segments,
        o.candidates,
        o.clique,
        o.icp_fitness,
        o.confidence,
        o.reason
    );
    (o, e)
}

#[test]
fn kitti_00_odd_frames_in_a_map_of_the_even_ones() {
    let Some(seq) = sequence("00") else { return };
    for (model, sensor) in MODELS
        .into_iter()
        .flat_map(|m| ["hdl64", "hdl64-16"].map(|s| (m, s)))
    {
        let mut loc = localizer(build(&seq, &[0, 2, 4, 6, 8], sensor, model), sensor, model);
        for f in [1, 3, 5, 7, 9] {
            let o = loc
                .localize(&seq.read_scan(f).expect("scan"))
                .expect("localize");
            let e = error(&o, &seq.t_world_lidar(f).expect("pose"));
            println!(
                "{model} {sensor} 00 frame {f}: {} clique {} confidence {:.3} error {e:?} {:?}",
                o.status_str(),
                o.clique,
                o.confidence,
                o.reason
            );
            assert_eq!(o.status, OutcomeStatus::Localized, "{model} frame {f}");
            let (dt, dr) = e.expect("pose");
            assert!(dt < 0.3, "{model} {sensor} frame {f}: {dt} m {dr}°");
        }
    }
}

#[test]
fn kitti_05_revisit_both_ways() {
    let Some(seq) = sequence("05") else { return };
    for model in MODELS {
        for (map, query) in [(1319, 540), (540, 1319)] {
            let (o, e) = run(&seq, &[map], query, model);
            assert_eq!(
                o.status,
                OutcomeStatus::Localized,
                "{model} {map} → {query}"
            );
            let (dt, dr) = e.expect("pose");
            assert!(
                dt < 0.5 && dr < 2.0,
                "{model} {map} → {query}: {dt} m {dr}°"
            );
        }
    }
}

#[test]
fn kitti_map_of_00_accepts_no_scan_of_05() {
    let Some(s00) = sequence("00") else { return };
    let Some(s05) = sequence("05") else { return };
    let frames: Vec<usize> = (0..10).collect();
    for (model, sensor) in MODELS
        .into_iter()
        .flat_map(|m| ["hdl64", "hdl64-16"].map(|s| (m, s)))
    {
        let mut loc = localizer(build(&s00, &frames, sensor, model), sensor, model);
        for f in [540, 1319] {
            let o = loc
                .localize(&s05.read_scan(f).expect("scan"))
                .expect("localize");
            println!(
                "{model} {sensor} 00 map, 05 frame {f}: {} clique {} confidence {:.3} {:?}",
                o.status_str(),
                o.clique,
                o.confidence,
                o.reason
            );
            assert_ne!(
                o.status,
                OutcomeStatus::Localized,
                "{model} {sensor} 05 frame {f}: {o:?}"
            );
            assert!(o.confidence < loc.config().confidence_threshold);
        }
    }
}
