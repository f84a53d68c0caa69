//! The Python driver (`drivers/python/publish_scan.py`, PyPI `iceoryx2==0.10.0` and the
//! documented layout only) publishes a simulated scan; the daemon localizes it where the
//! ground truth says. Skipped with a message when the venv (`make driver-env`) is missing.

use oneshot::dataset::Sequence;
use oneshot_e2e::{Client, Daemon, drive, prefix};
use oneshot_frames::PoseStatus;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn the_daemon_localizes_a_scan_from_the_python_driver() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = root.join(".venv-iox/bin/python");
    let usable = python.exists()
        && Command::new(&python)
            .args(["-c", "import iceoryx2"])
            .status()
            .is_ok_and(|s| s.success());
    if !usable {
        println!(
            "skipping: no {} with iceoryx2 (make driver-env)",
            python.display()
        );
        return;
    }
    let d = drive();
    let prefix = prefix("python");
    let client = Client::new(&prefix);
    let _daemon = Daemon::start(&prefix, &d.map, "", &[]);
    client.wait_ready(Duration::from_secs(20));

    let seq = Sequence::open(&d.queries).expect("queries");
    let frame = 40;
    let out = Command::new(&python)
        .arg(root.join("drivers/python/publish_scan.py"))
        .args([
            "--prefix",
            &prefix,
            "--count",
            "3",
            "--rate-hz",
            "5",
            "--first-sequence",
            "100",
        ])
        .arg(seq.scan_path(frame))
        .output()
        .expect("python driver");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("published 102"));

    let mut localized = 0;
    let mut seen = Vec::new();
    for sequence in 100..103u64 {
        let Some(p) = client.pose_of(sequence, Duration::from_secs(10)) else {
            continue;
        };
        seen.push((sequence, p.status, p.segments, p.clique_size));
        assert!(p.source_stamp_ns > 0);
        if p.status == PoseStatus::Localized as u32 {
            localized += 1;
            let truth = seq.poses()[frame];
            let m = &p.t_map_sensor;
            let t = nalgebra::Vector3::new(m[3], m[7], m[11]);
            let err = (t - truth.translation.vector).norm();
            assert!(err < 0.3, "scan {sequence}: {err:.3} m from ground truth");
        }
    }
    let status = client.status_where(Duration::from_secs(2), |_| true);
    assert!(
        localized >= 1,
        "no pose of the Python driver's scans was localized: poses {seen:?}, status {:?}",
        status.map(|s| (
            s.scans_received,
            s.scans_rejected,
            s.message_str().to_string()
        ))
    );
}
