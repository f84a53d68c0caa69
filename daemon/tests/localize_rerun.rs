//! `oneshot localize --rerun FILE.rrd` (feature `rerun`): records a small simulated drive
//! and a scan without segments, reads the `.rrd` files back with rerun's own decoder and
//! checks every logged entity against the library's localizer run on the same scans.

use nalgebra::{Isometry3, Point3};
use oneshot::cloud::Point;
use oneshot::dataset::Sequence;
use oneshot::localizer::{Localizer, LocalizerConfig, OutcomeStatus};
use oneshot::segment::{POINT_GROUND, POINT_NONE, SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use re_chunk::Chunk;
use re_log_encoding::DecoderApp;
use re_log_types::LogMsg;
use re_sdk_types::archetypes::{Arrows3D, LineStrips3D, Points3D, TextLog};
use re_sdk_types::components::{Color, LineStrip3D, Position3D, Text, Vector3D};
use std::collections::BTreeMap;
use std::path::Path;

mod common;
use common::{oneshot, run_ok};

/// One decoded row: entity path, `frame` (None when static) and the chunk.
struct Row {
    entity: String,
    frame: Option<i64>,
    chunk: Chunk,
}

/// Every message of an `.rrd` file, decoded by rerun; asserts the store info comes first.
fn decode(path: &Path) -> Vec<Row> {
    let file = std::fs::File::open(path).expect("open rrd");
    let msgs: Vec<LogMsg> = DecoderApp::decode_eager(std::io::BufReader::new(file))
        .expect("an rrd stream")
        .collect::<Result<_, _>>()
        .expect("decode");
    assert!(
        matches!(msgs.first(), Some(LogMsg::SetStoreInfo(_))),
        "the store info comes first"
    );
    let mut rows = Vec::new();
    for m in &msgs[1..] {
        let LogMsg::ArrowMsg(_, arrow) = m else {
            panic!("unexpected message {m:?}");
        };
        let chunk = Chunk::from_arrow_msg(arrow).expect("chunk");
        assert_eq!(chunk.num_rows(), 1, "one row per chunk");
        let frame = chunk
            .timelines()
            .iter()
            .find(|(name, _)| name.as_str() == "frame")
            .map(|(_, col)| col.times_raw()[0]);
        assert_eq!(frame.is_none(), chunk.is_static());
        rows.push(Row {
            entity: chunk
                .entity_path()
                .to_string()
                .trim_start_matches('/')
                .to_string(),
            frame,
            chunk,
        });
    }
    rows
}

/// The single row of `entity` at `frame`.
fn row<'a>(rows: &'a [Row], entity: &str, frame: Option<i64>) -> &'a Chunk {
    let found: Vec<&Row> = rows
        .iter()
        .filter(|r| r.entity == entity && r.frame == frame)
        .collect();
    assert_eq!(
        found.len(),
        1,
        "{entity} at {frame:?} among {:?}",
        rows.iter()
            .map(|r| (&r.entity, r.frame))
            .collect::<Vec<_>>()
    );
    &found[0].chunk
}

fn positions(c: &Chunk) -> Vec<[f32; 3]> {
    c.iter_component::<Position3D>(Points3D::descriptor_positions().component)
        .flat_map(|r| r.iter().map(|p| p.0.0).collect::<Vec<_>>())
        .collect()
}

fn colors(c: &Chunk, descr: re_sdk_types::ComponentDescriptor) -> Vec<u32> {
    c.iter_component::<Color>(descr.component)
        .flat_map(|r| r.iter().map(|c| c.0.0).collect::<Vec<_>>())
        .collect()
}

fn strips(c: &Chunk) -> Vec<Vec<[f32; 3]>> {
    c.iter_component::<LineStrip3D>(LineStrips3D::descriptor_strips().component)
        .flat_map(|r| {
            r.iter()
                .map(|s| s.0.iter().map(|v| v.0).collect())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn vectors(c: &Chunk) -> Vec<[f32; 3]> {
    c.iter_component::<Vector3D>(Arrows3D::descriptor_vectors().component)
        .flat_map(|r| r.iter().map(|v| v.0.0).collect::<Vec<_>>())
        .collect()
}

fn origins(c: &Chunk) -> Vec<[f32; 3]> {
    c.iter_component::<Position3D>(Arrows3D::descriptor_origins().component)
        .flat_map(|r| r.iter().map(|p| p.0.0).collect::<Vec<_>>())
        .collect()
}

fn rgba(rgb: [u8; 3]) -> u32 {
    u32::from_be_bytes([rgb[0], rgb[1], rgb[2], 255])
}

fn to_map(t: &Isometry3<f64>, p: [f32; 3]) -> [f32; 3] {
    let q = t * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    [q.x as f32, q.y as f32, q.z as f32]
}

fn close(a: [f32; 3], b: [f32; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= 1e-3 * (1.0 + b[i].abs()))
}

#[test]
fn records_scans_segments_matches_and_poses_of_a_simulated_drive() {
    let tmp = tempfile::tempdir().expect("tmp");
    let world = tmp.path().join("w");
    run_ok(&mut common::sim("urban-loop", 1, "0.02", &world));
    let map_path = tmp.path().join("m.map");
    run_ok(
        oneshot()
            .args(["map", "build", "--dataset"])
            .arg(world.join("sequences/00"))
            .arg("--out")
            .arg(&map_path),
    );
    let query = world.join("sequences/01");
    let rrd = tmp.path().join("drive.rrd");
    let stderr = run_ok(
        oneshot()
            .args(["localize", "--map"])
            .arg(&map_path)
            .arg("--dataset")
            .arg(&query)
            .args(["--frames", "0..5", "--out"])
            .arg(tmp.path().join("r.jsonl"))
            .arg("--rerun")
            .arg(&rrd),
    );
    assert!(stderr.contains("drive.rrd"), "{stderr}");
    assert!(!tmp.path().join("drive.rrd.tmp").exists());
    let rows = decode(&rrd);

    // The same localizer as the CLI's defaults (vlp16, describe::DEFAULT_MODEL), and its
    // segmenter.
    let map = oneshot::map::load(&map_path).expect("map");
    let map_centroids = map.segments.centroids.clone();
    let sensor = SensorModel::by_name("vlp16").expect("vlp16");
    let mut loc = Localizer::new(
        map,
        oneshot::describe::by_name(oneshot::describe::DEFAULT_MODEL).expect("default model"),
        &sensor,
        None,
        LocalizerConfig::default(),
    )
    .expect("localizer");
    let mut seg = Segmenter::new(&sensor, SegmentationConfig::default()).expect("segmenter");

    // The map's segments, once, static.
    let logged = positions(row(&rows, "world/map/segments", None));
    assert_eq!(logged, map_centroids);
    assert!(!logged.is_empty());

    let seq = Sequence::open(&query).expect("sequence");
    let mut points: Vec<Point> = Vec::new();
    let mut localized = 0;
    for frame in 0..=5usize {
        seq.read_scan_into(frame, &mut points).expect("scan");
        let o = loc.localize(&points).expect("localize");
        let f = Some(frame as i64);
        let pose = o.t_map_sensor.unwrap_or_else(Isometry3::identity);
        localized += usize::from(o.status == OutcomeStatus::Localized);

        // Every point, in the map frame with the pose.
        let scan = row(&rows, "world/scan/points", f);
        let logged = positions(scan);
        assert_eq!(logged.len(), points.len(), "frame {frame}");
        for (l, p) in logged.iter().zip(&points) {
            assert!(close(*l, to_map(&pose, [p.x, p.y, p.z])), "{l:?} {p:?}");
        }
        // Coloured by segment: ground and unsegmented points in their greys, every
        // segment in one colour of its own (neighbouring indices differ).
        let cols = colors(scan, Points3D::descriptor_colors());
        assert_eq!(cols.len(), points.len());
        let view = seg.segment(&points, None).expect("segment");
        assert_eq!(view.len(), o.segments);
        let mut seg_color: BTreeMap<u32, u32> = BTreeMap::new();
        for (i, &label) in view.point_segments().iter().enumerate() {
            match label {
                POINT_GROUND => assert_eq!(cols[i], rgba([90, 90, 90])),
                POINT_NONE => assert_eq!(cols[i], rgba([180, 180, 180])),
                s => {
                    assert_eq!(
                        *seg_color.entry(s).or_insert(cols[i]),
                        cols[i],
                        "segment {s}"
                    );
                    assert_ne!(cols[i], rgba([90, 90, 90]));
                }
            }
        }
        assert_eq!(seg_color.len(), o.segments, "frame {frame}");
        for (s, c) in &seg_color {
            if let Some(next) = seg_color.get(&(s + 1)) {
                assert_ne!(c, next, "segments {s} and {}", s + 1);
            }
        }
        let centroids = positions(row(&rows, "world/scan/centroids", f));
        assert_eq!(centroids.len(), o.segments);
        for (c, s) in centroids.iter().zip(view.iter()) {
            assert!(close(*c, to_map(&pose, s.info.centroid)));
        }

        // Matches: one line per candidate, query centroid (map frame) → map centroid;
        // the clique's lines apart.
        let candidates = loc.last_candidates();
        let clique = loc.last_clique();
        assert_eq!(candidates.len(), o.candidates);
        assert_eq!(clique.len(), o.clique);
        let lines = strips(row(&rows, "world/matches/candidates", f));
        assert_eq!(lines.len(), candidates.len(), "frame {frame}");
        for (l, c) in lines.iter().zip(candidates) {
            assert_eq!(l.len(), 2);
            assert!(close(l[0], to_map(&pose, c.query_centroid)));
            assert_eq!(l[1], c.map_centroid);
        }
        let lines = strips(row(&rows, "world/matches/clique", f));
        assert_eq!(lines.len(), o.clique);
        for (l, &k) in lines.iter().zip(clique) {
            assert_eq!(l[1], candidates[k as usize].map_centroid);
        }
        let mut maps: Vec<u32> = candidates.iter().map(|c| c.map).collect();
        maps.sort_unstable();
        maps.dedup();
        let matched = row(&rows, "world/map/matched", f);
        assert_eq!(positions(matched).len(), maps.len());
        let green = rgba([40, 220, 60]);
        let mut clique_maps: Vec<u32> =
            clique.iter().map(|&k| candidates[k as usize].map).collect();
        clique_maps.sort_unstable();
        clique_maps.dedup();
        let greens = colors(matched, Points3D::descriptor_colors())
            .iter()
            .filter(|&&c| c == green)
            .count();
        assert_eq!(greens, clique_maps.len());

        // The pose: three arrows from its origin, 2 m long.
        let arrows = row(&rows, "world/pose", f);
        let origins = origins(arrows);
        let vecs = vectors(arrows);
        match o.t_map_sensor {
            Some(t) => {
                assert_eq!(origins.len(), 3);
                let o3 = t.translation.vector;
                assert!(close(origins[0], [o3.x as f32, o3.y as f32, o3.z as f32]));
                for v in &vecs {
                    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    assert!((n - 2.0).abs() < 1e-4, "{n}");
                }
            }
            None => assert!(origins.is_empty() && vecs.is_empty()),
        }
        let text: Vec<String> = row(&rows, "status", f)
            .iter_component::<Text>(TextLog::descriptor_text().component)
            .flat_map(|r| r.iter().map(|t| t.0.0.to_string()).collect::<Vec<_>>())
            .collect();
        assert_eq!(text.len(), 1);
        assert!(
            text[0].starts_with(&format!("frame {frame}: {}, ", o.status_str())),
            "{}",
            text[0]
        );
        assert!(
            rows.iter()
                .any(|r| r.entity == "plots/confidence" && r.frame == f)
        );
    }
    assert!(localized >= 4, "{localized} of 6 localized");
    // Nothing else was logged per frame: 8 entities × 6 frames, and 3 static rows
    // (recording properties, view coordinates, map segments).
    assert_eq!(rows.iter().filter(|r| r.frame.is_some()).count(), 8 * 6);
    assert_eq!(rows.iter().filter(|r| r.frame.is_none()).count(), 3);

    // --scan of a scan without segments: the points stay in the sensor frame, no
    // matches, no pose.
    let scan = tmp.path().join("three.bin");
    let three: [[f32; 4]; 3] = [
        [5.0, 1.0, -1.0, 0.1],
        [6.0, -2.0, -0.8, 0.2],
        [-7.0, 0.5, 0.5, 0.3],
    ];
    std::fs::write(
        &scan,
        three
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .expect("scan");
    let rrd = tmp.path().join("scan.rrd");
    let out = oneshot()
        .args(["localize", "--map"])
        .arg(&map_path)
        .arg("--scan")
        .arg(&scan)
        .arg("--rerun")
        .arg(&rrd)
        .output()
        .expect("run oneshot");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("\"status\":\"no_segments\""),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let rows = decode(&rrd);
    let logged = positions(row(&rows, "world/scan/points", Some(0)));
    let want: Vec<[f32; 3]> = three.iter().map(|p| [p[0], p[1], p[2]]).collect();
    assert_eq!(logged, want);
    assert!(strips(row(&rows, "world/matches/candidates", Some(0))).is_empty());
    assert!(origins(row(&rows, "world/pose", Some(0))).is_empty());
    assert!(positions(row(&rows, "world/scan/centroids", Some(0))).is_empty());
}
