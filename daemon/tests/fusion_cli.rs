//! `oneshot dataset segments --patches` and `oneshot eval descriptors --fused` on a tiny
//! simulated world with a camera.

use std::path::{Path, PathBuf};

mod common;
use common::oneshot;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn ort_lib() -> Option<PathBuf> {
    let p = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .unwrap_or_else(|| repo().join(".ort/lib/libonnxruntime.so.1.31.1"));
    p.is_file().then_some(p)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

#[test]
fn patches_sidecar_and_fused_evaluation() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("w");
    common::run_ok(common::sim("urban-loop", 1, "0.003", &world).arg("--camera"));
    let s0 = world.join("sequences/00");
    let s1 = world.join("sequences/01");
    let (seg, pat) = (tmp.path().join("t.seg"), tmp.path().join("t.patch"));
    let out = oneshot()
        .args(["dataset", "segments", "--dataset"])
        .args([&s0, &s1])
        .arg("--out")
        .arg(&seg)
        .arg("--patches")
        .arg(&pat)
        .output()
        .expect("run dataset");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // OSPATCH1: one flag and one box per segment of the OSSEGS01 file, a patch per
    // in-view segment.
    let sb = std::fs::read(&seg).expect("seg");
    let sh: serde_json::Value =
        serde_json::from_slice(&sb[12..12 + u32_at(&sb, 8) as usize]).expect("seg header");
    let pb = std::fs::read(&pat).expect("patch");
    assert_eq!(&pb[..8], b"OSPATCH1");
    let hl = u32_at(&pb, 8) as usize;
    let ph: serde_json::Value = serde_json::from_slice(&pb[12..12 + hl]).expect("patch header");
    let n = ph["count"].as_u64().expect("count") as usize;
    let m = ph["in_view"].as_u64().expect("in_view") as usize;
    let size = ph["size"].as_u64().expect("size") as usize;
    assert_eq!(Some(n as u64), sh["count"].as_u64());
    assert_eq!(size, 64);
    assert!(m > 0 && m < n, "{m} of {n} in view");
    let flags = &pb[12 + hl..12 + hl + n];
    assert_eq!(flags.iter().filter(|&&f| f == 1).count(), m);
    assert_eq!(pb.len(), 12 + hl + n + 16 * n + m * size * size * 3);

    if let Some(lib) = ort_lib() {
        let report = tmp.path().join("eval");
        let out = oneshot()
            .args(["eval", "descriptors", "--fused"])
            .arg(repo().join("models/fused.onnx"))
            .arg("--map")
            .arg(&s0)
            .arg("--query")
            .arg(&s1)
            .arg("--ort-library")
            .arg(&lib)
            .arg("--out")
            .arg(&report)
            .output()
            .expect("run eval");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value = serde_json::from_slice(
            &std::fs::read(report.join("report.json")).expect("report.json"),
        )
        .expect("json");
        for k in ["fused", "lidar", "vision"] {
            let auc = r[k]["auc"].as_f64().expect("auc");
            let top10 = r[k]["top10_retrieval"].as_f64().expect("top10");
            assert!(
                (0.0..=1.0).contains(&auc) && (0.0..=1.0).contains(&top10),
                "{k}: {auc} {top10}"
            );
        }
        assert_eq!(r["fused"]["model_id"], "fused-v1");
        let in_view = r["map_segments_in_view"].as_u64().expect("count");
        assert!(in_view > 0 && in_view <= r["map_segments_labelled"].as_u64().expect("count"));

        // map build --camera / localize --camera, and a map without fused descriptors.
        let run = |args: &[&std::ffi::OsStr]| {
            oneshot()
                .env("ORT_DYLIB_PATH", &lib)
                .args(args)
                .output()
                .expect("run oneshot")
        };
        let os = |s: &str| std::ffi::OsString::from(s);
        let (m_cam, m_plain) = (tmp.path().join("cam.map"), tmp.path().join("plain.map"));
        for (map, camera) in [(&m_cam, true), (&m_plain, false)] {
            let mut a = vec![os("map"), os("build"), os("--dataset"), s0.clone().into()];
            if camera {
                a.extend([os("--camera"), os("--fused-model")]);
                a.push(repo().join("models/fused.onnx").into());
            }
            a.extend([os("--out"), map.clone().into()]);
            let a: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
            let out = run(&a);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert_eq!(
                stdout.contains("map segments with a fused descriptor"),
                camera,
                "{stdout}"
            );
        }
        let localize = |map: &Path, extra: &[&str], results: &Path| {
            let mut a = vec![os("localize"), os("--map"), map.into(), os("--dataset")];
            a.extend([
                s1.clone().into(),
                os("--camera"),
                os("--out"),
                results.into(),
            ]);
            if extra.is_empty() {
                a.extend([os("--fused-model"), repo().join("models/fused.onnx").into()]);
            }
            a.extend(extra.iter().map(|s| os(s)));
            let a: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
            run(&a)
        };
        let fused_counts = |results: &Path| -> Vec<u64> {
            std::fs::read_to_string(results)
                .expect("results")
                .lines()
                .map(|l| {
                    let v: serde_json::Value = serde_json::from_str(l).expect("json");
                    v["fused_segments"].as_u64().expect("fused_segments")
                })
                .collect()
        };
        let r1 = tmp.path().join("r1.jsonl");
        let out = localize(&m_cam, &[], &r1);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let counts = fused_counts(&r1);
        assert!(
            !counts.is_empty() && counts.iter().any(|&c| c > 0),
            "{counts:?}"
        );
        let r2 = tmp.path().join("r2.jsonl");
        let out = localize(&m_plain, &[], &r2);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert_eq!(
            stderr.matches("no fused descriptors").count(),
            1,
            "{stderr}"
        );
        assert!(fused_counts(&r2).iter().all(|&c| c == 0));
        // Another model as the fused one: refused with exit code 2.
        let vision = repo().join("models/vision.onnx");
        let out = localize(
            &m_cam,
            &["--fused-model", vision.to_str().expect("utf8")],
            &r2,
        );
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("not a fused"));
    } else {
        eprintln!("skipping the fused evaluation: ONNX Runtime not installed (make ort)");
    }

    // Without images, --patches is an error (exit code 2) that names the missing file.
    std::fs::remove_dir_all(s0.join("image_2")).expect("rm image_2");
    let out = oneshot()
        .args(["dataset", "segments", "--dataset"])
        .arg(&s0)
        .arg("--out")
        .arg(&seg)
        .arg("--patches")
        .arg(&pat)
        .output()
        .expect("run dataset");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("image_2"));
}
