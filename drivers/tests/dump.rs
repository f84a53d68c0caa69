//! The driver binaries with `--dump` on real and simulated data: one JSON line per frame
//! with the expected counts (the same counts the decoder tests check against the bytes).

use std::path::{Path, PathBuf};
use std::process::Command;

fn shared(sub: &str) -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(sub);
    if d.exists() {
        Some(d)
    } else {
        eprintln!("skipping: {} is absent", d.display());
        None
    }
}

/// Runs a driver; returns its JSON lines and its stderr.
fn dump(bin: &str, args: &[&str]) -> (Vec<serde_json::Value>, String) {
    let out = Command::new(bin).args(args).output().expect("run driver");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{bin} {args:?} failed: {stderr}");
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    (lines, stderr)
}

fn points(lines: &[serde_json::Value]) -> Vec<u64> {
    lines.iter().filter_map(|l| l["points"].as_u64()).collect()
}

#[test]
fn velodyne_dump_of_the_captures() {
    let Some(d) = shared("pcap") else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_oneshot-velodyne");
    let p = |f: &str| d.join(f).display().to_string();
    let (l, err) = dump(
        bin,
        &["--pcap", &p("hdl32_example.pcap"), "--dump", "--rate", "0"],
    );
    assert_eq!(points(&l), vec![43_908, 44_157, 44_157, 44_596, 44_535]);
    for (i, x) in l.iter().enumerate() {
        assert_eq!(x["frame"], i);
        assert_eq!(
            (x["rings"].as_u64(), x["columns"].as_u64()),
            (Some(32), Some(2170))
        );
        assert!(
            x["stamp_s"]
                .as_f64()
                .is_some_and(|t| (1_355_263_365.0..1_355_263_366.0).contains(&t))
        );
    }
    // 876 data + 100 position packets; the head and tail rotations are partial.
    assert!(
        err.contains("packets=976 frames=5 dropped=2 malformed=0 skipped=100"),
        "{err}"
    );
    let (l, _) = dump(
        bin,
        &[
            "--pcap",
            &p("velodyne_example.pcap"),
            "--dump",
            "--rate",
            "0",
            "--cut-azimuth-deg",
            "240",
        ],
    );
    assert_eq!(points(&l), vec![28_384]);
    let (l, err) = dump(
        bin,
        &[
            "--pcap",
            &p("velodyne_example.pcap"),
            "--dump",
            "--rate",
            "0",
            "--emit-partial",
        ],
    );
    assert_eq!(points(&l), vec![9_895, 21_735]);
    assert!(err.contains("frames=2 dropped=0"), "{err}");
}

#[test]
fn velodyne_config_file_and_environment() {
    let Some(d) = shared("pcap") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let cfg = dir.path().join("velodyne.toml");
    std::fs::write(
        &cfg,
        "[velodyne]\nmodel = \"vlp16\"\ncut_azimuth_deg = 90.0\n[source]\nrate = 0.0\n",
    )
    .expect("write");
    let pcap = d.join("velodyne_vlp16.pcap").display().to_string();
    let bin = env!("CARGO_BIN_EXE_oneshot-velodyne");
    let out = Command::new(bin)
        .args([
            "--config",
            &cfg.display().to_string(),
            "--pcap",
            &pcap,
            "--dump",
        ])
        .env("ONESHOT_VELODYNE__VELODYNE__CUT_AZIMUTH_DEG", "270")
        .output()
        .expect("run");
    assert!(out.status.success());
    let l: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    // The environment's 270° wins over the file's 90°: the one whole rotation.
    assert_eq!(points(&l), vec![17_950]);
    // A bad value names its key; exit code nonzero.
    std::fs::write(&cfg, "[velodyne]\ncut_azimuth_deg = 400.0\n").expect("write");
    let out = Command::new(bin)
        .args([
            "--config",
            &cfg.display().to_string(),
            "--pcap",
            &pcap,
            "--dump",
        ])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cut_azimuth_deg"));
    std::fs::write(&cfg, "[velodyne]\nmodle = \"vlp16\"\n").expect("write");
    let out = Command::new(bin)
        .args([
            "--config",
            &cfg.display().to_string(),
            "--pcap",
            &pcap,
            "--dump",
        ])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("modle"));
}

#[test]
fn velodyne_corrupt_and_foreign_pcaps() {
    let Some(d) = shared("pcap") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let bytes = std::fs::read(d.join("hdl32_example.pcap")).expect("read");
    // Cut in the middle of a packet record: everything before it still decodes.
    let cut = dir.path().join("cut.pcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2 + 7]).expect("write");
    let bin = env!("CARGO_BIN_EXE_oneshot-velodyne");
    let (l, err) = dump(
        bin,
        &[
            "--pcap",
            &cut.display().to_string(),
            "--dump",
            "--rate",
            "0",
        ],
    );
    assert_eq!(points(&l), vec![43_908, 44_157]);
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    assert!(err.contains("corrupt_pcap=1"), "{err}");
    // Bytes flipped inside data packets: flags and azimuths break, one warning per kind.
    let mut bad = bytes.clone();
    let mut i = 24 + 16 + 42;
    let mut k = 0;
    while i + 1206 < bad.len() && k < 200 {
        bad[i + 100 * (k % 12)] ^= 0x55;
        i += 16 + 1248 * 3;
        k += 1;
    }
    let badp = dir.path().join("bad.pcap");
    std::fs::write(&badp, &bad).expect("write");
    let out = Command::new(bin)
        .args([
            "--pcap",
            &badp.display().to_string(),
            "--dump",
            "--rate",
            "0",
        ])
        .output()
        .expect("run");
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad_block_flag="), "{err}");
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    // The Ouster capture through the Velodyne driver: every packet rejected, no frame.
    let (l, err) = dump(
        bin,
        &[
            "--pcap",
            &d.join("ouster_example.pcap").display().to_string(),
            "--dump",
            "--rate",
            "0",
        ],
    );
    assert!(l.is_empty());
    assert!(
        err.contains("malformed=100") && err.contains("bad_size=100"),
        "{err}"
    );
}

#[test]
fn ouster_dump_and_mismatched_metadata() {
    let Some(d) = shared("pcap") else {
        return;
    };
    let p = |f: &str| d.join(f).display().to_string();
    let bin = env!("CARGO_BIN_EXE_oneshot-ouster");
    let (l, err) = dump(
        bin,
        &[
            "--pcap",
            &p("ouster_example.pcap"),
            "--metadata",
            &p("ouster_example.json"),
            "--dump",
            "--rate",
            "0",
        ],
    );
    assert_eq!(points(&l), vec![58_797]);
    assert_eq!(
        (
            l[0]["rings"].as_u64(),
            l[0]["columns"].as_u64(),
            l[0]["rings_seen"].as_u64()
        ),
        (Some(64), Some(1024), Some(64))
    );
    assert!(
        err.contains("packets=100 frames=1 dropped=2 malformed=0"),
        "{err}"
    );
    let (l, _) = dump(
        bin,
        &[
            "--pcap",
            &p("OS-0-32-U1_v2.2.0_1024x10.pcap"),
            "--metadata",
            &p("OS-0-32-U1_v2.2.0_1024x10.json"),
            "--dump",
            "--rate",
            "0",
        ],
    );
    assert_eq!(points(&l), vec![21_631]);
    let (l, err) = dump(
        bin,
        &[
            "--pcap",
            &p("OS-0-32-U1_v2.2.0_1024x10.pcap"),
            "--metadata",
            &p("ouster_example.json"),
            "--dump",
            "--rate",
            "0",
        ],
    );
    assert!(l.is_empty());
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    assert!(
        err.contains("malformed=64 skipped=10 size_mismatch=64"),
        "{err}"
    );
}

#[test]
fn kitti_replay_dump_with_images() {
    let Some(d) = shared("kitti/sequences/00") else {
        return;
    };
    let seq = d.display().to_string();
    let bin = env!("CARGO_BIN_EXE_oneshot-kitti-replay");
    let (l, err) = dump(
        bin,
        &[
            "--sequence",
            &seq,
            "--dump",
            "--fast",
            "--sensor",
            "hdl64-16",
        ],
    );
    let scans: Vec<&serde_json::Value> = l.iter().filter(|x| x.get("points").is_some()).collect();
    let images: Vec<&serde_json::Value> = l.iter().filter(|x| x.get("width").is_some()).collect();
    assert_eq!((scans.len(), images.len()), (10, 10));
    for (i, (s, im)) in scans.iter().zip(&images).enumerate() {
        assert_eq!(
            (s["frame"].as_u64(), im["frame"].as_u64()),
            (Some(i as u64), Some(i as u64))
        );
        assert_eq!(
            (
                s["rings"].as_u64(),
                s["rings_seen"].as_u64(),
                s["columns"].as_u64()
            ),
            (Some(16), Some(16), Some(2083))
        );
        assert_eq!(
            (im["width"].as_u64(), im["height"].as_u64()),
            (Some(1241), Some(376))
        );
        assert_eq!(s["stamp_s"], im["stamp_s"]);
        // Every 4th of 64 rings: about a quarter of the scan's points.
        let all = std::fs::metadata(d.join(format!("velodyne/{i:06}.bin")))
            .expect("bin")
            .len()
            / 16;
        let n = s["points"].as_u64().unwrap_or(0);
        assert!(n * 5 > all && n * 3 < all, "{n} of {all}");
    }
    assert!(err.contains("frames=10"), "{err}");
    // All 64 rings, log stamps, no images, looped twice at 100 Hz (0.2 s).
    let out = Command::new(bin)
        .args([
            "--sequence",
            &seq,
            "--dump",
            "--no-images",
            "--rate-hz",
            "100",
        ])
        .env("ONESHOT_KITTI__REPLAY__STAMPS", "log")
        .output()
        .expect("run");
    assert!(out.status.success());
    let l: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(l.len(), 10);
    assert!((l[9]["stamp_s"].as_f64().unwrap_or(0.0) - 0.09).abs() < 1e-9);
    for (i, s) in l.iter().enumerate() {
        let all = std::fs::metadata(d.join(format!("velodyne/{i:06}.bin")))
            .expect("bin")
            .len()
            / 16;
        let n = s["points"].as_u64().unwrap_or(0);
        assert_eq!(s["rings_seen"].as_u64(), Some(64));
        // Ring recovery keeps nearly every return (those within the table's span).
        assert!(n <= all && n * 100 > all * 99, "{n} of {all}");
    }
}

#[test]
fn sim_and_camera_replay_dumps() {
    let bin = env!("CARGO_BIN_EXE_oneshot-sim");
    let (l, err) = dump(
        bin,
        &[
            "--dump", "--fast", "--frames", "3", "--scale", "0.003", "--seed", "5",
        ],
    );
    assert_eq!(l.len(), 3);
    for (i, s) in l.iter().enumerate() {
        assert_eq!(s["frame"].as_u64(), Some(i as u64));
        assert_eq!(
            (
                s["rings"].as_u64(),
                s["rings_seen"].as_u64(),
                s["columns"].as_u64()
            ),
            (Some(16), Some(16), Some(1800))
        );
        // A VLP-16 in a street: most of its 28,800 rays hit something.
        let n = s["points"].as_u64().unwrap_or(0);
        assert!((15_000..=28_800).contains(&n), "{n}");
    }
    assert!(err.contains("frames=3"), "{err}");
    // The same seed gives the same scans.
    let (again, _) = dump(
        bin,
        &[
            "--dump", "--fast", "--frames", "3", "--scale", "0.003", "--seed", "5",
        ],
    );
    assert_eq!(points(&l), points(&again));

    let dir = tempfile::tempdir().expect("tmp");
    for (i, (w, h)) in [(8u32, 4u32), (8, 4), (16, 2)].iter().enumerate() {
        image::RgbImage::from_pixel(*w, *h, image::Rgb([i as u8, 2, 3]))
            .save(dir.path().join(format!("{i:06}.png")))
            .expect("png");
    }
    std::fs::write(dir.path().join("not-an-image.png"), b"junk").expect("write");
    std::fs::write(dir.path().join("times.txt"), "100.0\n100.1\n100.2\n100.3\n").expect("write");
    let bin = env!("CARGO_BIN_EXE_oneshot-camera-replay");
    let (l, err) = dump(
        bin,
        &[
            "--folder",
            &dir.path().display().to_string(),
            "--dump",
            "--fast",
        ],
    );
    assert_eq!(l.len(), 3);
    assert_eq!(l[2]["width"].as_u64(), Some(16));
    assert_eq!(l[2]["bytes"].as_u64(), Some(16 * 2 * 3));
    assert!((l[1]["stamp_s"].as_f64().unwrap_or(0.0) - 100.1).abs() < 1e-9);
    assert!(
        err.contains("malformed=1") && err.contains("bad_image=1"),
        "{err}"
    );
}

/// Replays a capture's UDP payloads over loopback to `bin` (listening through
/// `env_key`), stops it with SIGTERM, returns its dump lines and stderr.
fn over_udp(
    bin: &str,
    pcap: &Path,
    env_key: &str,
    extra: &[&str],
) -> (Vec<serde_json::Value>, String) {
    let mut src = oneshot_drivers::net::PcapSource::open(pcap).expect("pcap");
    let mut payloads = Vec::new();
    while let Some(Ok(p)) = src.next_packet() {
        let u = oneshot_drivers::net::udp_payload(src.linktype(), &p.data).expect("udp");
        payloads.push((p.stamp_ns, u.payload.to_vec()));
    }
    let port = {
        let probe = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        probe.local_addr().expect("addr").port()
    };
    let mut child = Command::new(bin)
        .arg("--dump")
        .args(extra)
        .env(env_key, format!("127.0.0.1:{port}"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    // Wait until the driver listens: datagrams sent before are lost.
    std::thread::sleep(std::time::Duration::from_millis(300));
    // At the capture's own pace, as the sensor sent them.
    let t0 = std::time::Instant::now();
    let stamp0 = payloads.first().map_or(0, |p| p.0);
    for (stamp_ns, p) in &payloads {
        let due = std::time::Duration::from_nanos(stamp_ns.saturating_sub(stamp0));
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
        tx.send_to(p, ("127.0.0.1", port)).expect("send");
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
    let status = child.wait().expect("wait");
    assert!(status.success());
    let mut stdout = String::new();
    let mut stderr = String::new();
    use std::io::Read;
    child
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut stdout)
        .expect("read");
    child
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut stderr)
        .expect("read");
    let l = stdout
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    (l, stderr)
}

#[test]
fn velodyne_and_ouster_from_a_udp_socket() {
    let Some(d) = shared("pcap") else {
        return;
    };
    let (l, stderr) = over_udp(
        env!("CARGO_BIN_EXE_oneshot-velodyne"),
        &d.join("hdl32_example.pcap"),
        "ONESHOT_VELODYNE__SOURCE__UDP_BIND",
        &[],
    );
    // Loopback at the sensor's pace into an 8 MB receive buffer loses no datagram: the
    // same five whole rotations.
    assert_eq!(
        points(&l),
        vec![43_908, 44_157, 44_157, 44_596, 44_535],
        "{stderr}"
    );
    assert!(stderr.contains("packets=976 frames=5"), "{stderr}");
    let meta = d.join("ouster_example.json").display().to_string();
    let (l, stderr) = over_udp(
        env!("CARGO_BIN_EXE_oneshot-ouster"),
        &d.join("ouster_example.pcap"),
        "ONESHOT_OUSTER__SOURCE__UDP_BIND",
        &["--metadata", &meta],
    );
    assert_eq!(points(&l), vec![58_797], "{stderr}");
    assert!(stderr.contains("packets=100 frames=1"), "{stderr}");
}
