//! `oneshot eval descriptors --model eigen` on a tiny simulated world: the baseline is the
//! localizer's `eigen-v1` describer, and the per-query breakdown has known answers when
//! the query frames are the map frames.

use std::path::Path;

mod common;
use common::oneshot;

fn eval(map: &Path, query: &Path, out: &Path) -> serde_json::Value {
    eval_with(map, query, out, &[])
}

fn eval_with(map: &Path, query: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    eval_model("eigen", map, query, out, extra)
}

fn eval_model(
    model: &str,
    map: &Path,
    query: &Path,
    out: &Path,
    extra: &[&str],
) -> serde_json::Value {
    let o = oneshot()
        .args(["eval", "descriptors", "--model", model])
        .args(extra)
        .arg("--map")
        .arg(map)
        .arg("--query")
        .arg(query)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run eval");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report")).expect("json")
}

#[test]
fn eigen_baseline_is_the_localizers_describer_with_a_breakdown() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("w");
    common::run_ok(&mut common::sim("urban-loop", 3, "0.003", &world));
    let (s0, s1) = (world.join("sequences/00"), world.join("sequences/01"));

    // Query = map: every query finds itself at distance 0, in the same place.
    let r = eval(&s0, &s0, &tmp.path().join("self"));
    assert_eq!(r["model_id"], oneshot::describe::eigen::MODEL_ID);
    assert_eq!(
        r["model_sha256"].as_str(),
        Some(oneshot::describe::hex(&oneshot::describe::eigen::MODEL_SHA256).as_str())
    );
    let n = r["retrieval"]["query_segments"].as_u64().expect("count");
    assert!(n > 10, "{n} segments");
    assert_eq!(r["retrieval"]["queries_with_match"].as_u64(), Some(n));
    assert_eq!(r["top10_retrieval"].as_f64(), Some(1.0));
    let sp = &r["breakdown"]["same_place"];
    assert_eq!(sp["queries_with_near_match"].as_u64(), Some(n));
    assert_eq!(sp["top10_same_place"].as_f64(), Some(1.0));
    assert_eq!(sp["nearest_true_match_m_p90"].as_f64(), Some(0.0));
    let by_class: u64 = r["breakdown"]["by_class"]
        .as_object()
        .expect("by_class")
        .values()
        .map(|t| t["queries"].as_u64().expect("queries"))
        .sum();
    assert_eq!(by_class, n);

    // With the scan context (`+ctx`): the same segments, the context describer's id and
    // SHA-256, and still every query finds itself first.
    let c = eval_model("eigen+ctx", &s0, &s0, &tmp.path().join("ctx-self"), &[]);
    assert_eq!(c["model_id"], "eigen-v1+ctx-v2");
    let sha = oneshot::describe::context::sha256_of(&oneshot::describe::eigen::MODEL_SHA256);
    assert_eq!(
        c["model_sha256"].as_str(),
        Some(oneshot::describe::hex(&sha).as_str())
    );
    assert_eq!(c["retrieval"]["query_segments"].as_u64(), Some(n));
    assert_eq!(c["retrieval"]["queries_with_match"].as_u64(), Some(n));
    assert_eq!(c["top1_retrieval"].as_f64(), Some(1.0));

    // The other drive: fewer matchable queries, each breakdown adds up to them.
    let r = eval(&s0, &s1, &tmp.path().join("other"));
    let m = r["retrieval"]["queries_with_match"]
        .as_u64()
        .expect("count");
    assert!(m > 0);
    for k in ["by_class", "by_points", "by_map_views_of_object"] {
        let sum: u64 = r["breakdown"][k]
            .as_object()
            .expect(k)
            .values()
            .map(|t| t["queries"].as_u64().expect("queries"))
            .sum();
        assert_eq!(sum, m, "{k}");
    }
    let t10 = r["top10_retrieval"].as_f64().expect("top10");
    assert!((0.0..=1.0).contains(&t10));

    // SegMap's criterion instead of the labels: with query = map every segment overlaps
    // its own copy completely (intersection over union 1), so every query is matchable
    // and finds that copy at distance 0 first.
    let hull = ["--truth", "hull"];
    let r = eval_with(&s0, &s0, &tmp.path().join("hull-self"), &hull);
    assert_eq!(r["truth"], "hull");
    let n = r["retrieval"]["query_segments"].as_u64().expect("count");
    assert!(n > 10, "{n} segments");
    assert_eq!(r["retrieval"]["queries_with_match"].as_u64(), Some(n));
    assert_eq!(r["top1_retrieval"].as_f64(), Some(1.0));
    // The other drive (the same world frame): some queries overlap a map segment, and
    // a stricter overlap leaves no more of them.
    let r = eval_with(&s0, &s1, &tmp.path().join("hull-other"), &hull);
    let m = r["retrieval"]["queries_with_match"]
        .as_u64()
        .expect("count");
    assert!(m > 0);
    let strict = ["--truth", "hull", "--hull-min-iou", "0.8"];
    let r = eval_with(&s0, &s1, &tmp.path().join("hull-strict"), &strict);
    let m_strict = r["retrieval"]["queries_with_match"]
        .as_u64()
        .expect("count");
    assert!(m_strict <= m, "{m_strict} > {m}");
}
