//! `oneshot localize` / `oneshot map build` refuse bad maps with exit code 2 and a clear
//! message.

use std::process::Command;

fn oneshot(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_oneshot"))
        .args(args)
        .output()
        .expect("run oneshot");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_and_corrupt_maps_exit_2_with_their_reason() {
    let dir = tempfile::tempdir().expect("tmp");
    let scan = dir.path().join("scan.bin");
    std::fs::write(&scan, [0u8; 16]).expect("scan");
    let scan = scan.to_str().expect("utf8");
    let missing = dir.path().join("none.map");
    let (code, err) = oneshot(&[
        "localize",
        "--map",
        missing.to_str().expect("utf8"),
        "--scan",
        scan,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("cannot read map") && err.contains("none.map"),
        "{err}"
    );

    let bad = dir.path().join("bad.map");
    std::fs::write(&bad, b"PK\x03\x04 not a map at all, just some bytes.........................................................................").expect("bad");
    let (code, err) = oneshot(&[
        "localize",
        "--map",
        bad.to_str().expect("utf8"),
        "--scan",
        scan,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is not a oneshot map"), "{err}");

    let (code, err) = oneshot(&[
        "localize",
        "--map",
        bad.to_str().expect("utf8"),
        "--scan",
        scan,
        "--model",
        "segmap-cnn",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("unknown descriptor model 'segmap-cnn'"),
        "{err}"
    );
}

/// Without the `rerun` feature, `--rerun` is refused first (before the map is read), with
/// how to build it.
#[cfg(not(feature = "rerun"))]
#[test]
fn rerun_without_the_feature_exits_2_saying_how_to_build() {
    let dir = tempfile::tempdir().expect("tmp");
    let rrd = dir.path().join("x.rrd");
    let (code, err) = oneshot(&[
        "localize",
        "--map",
        "no-such.map",
        "--scan",
        "no-such.bin",
        "--rerun",
        rrd.to_str().expect("utf8"),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--rerun needs oneshot built with the `rerun` feature")
            && err.contains("--features rerun"),
        "{err}"
    );
    assert!(!rrd.exists());
}
