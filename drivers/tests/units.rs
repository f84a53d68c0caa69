//! The driver units in systemd/: the shared static user, no option that would cut a
//! driver off from the daemon's shared memory, hardening, restart policy; and
//! `systemd-analyze verify` where it exists. The config files in drivers/config/ load.

use std::path::{Path, PathBuf};
use std::process::Command;

const DRIVERS: [&str; 5] = ["velodyne", "ouster", "kitti-replay", "sim", "camera-replay"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn bin(name: &str) -> &'static str {
    match name {
        "velodyne" => env!("CARGO_BIN_EXE_oneshot-velodyne"),
        "ouster" => env!("CARGO_BIN_EXE_oneshot-ouster"),
        "kitti-replay" => env!("CARGO_BIN_EXE_oneshot-kitti-replay"),
        "sim" => env!("CARGO_BIN_EXE_oneshot-sim"),
        _ => env!("CARGO_BIN_EXE_oneshot-camera-replay"),
    }
}

#[test]
fn units_share_the_user_and_keep_shared_memory_reachable() {
    for d in DRIVERS {
        let path = root().join(format!("systemd/oneshot-{d}.service"));
        let text = std::fs::read_to_string(&path).expect("unit");
        let keys: Vec<&str> = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.starts_with('#') && l.contains('='))
            .collect();
        let has = |k: &str| keys.contains(&k);
        for k in [
            "User=oneshot",
            "Group=oneshot",
            "Restart=on-failure",
            "Type=simple",
            "NoNewPrivileges=yes",
            "ProtectSystem=strict",
            "ProtectHome=yes",
            "KillSignal=SIGTERM",
        ] {
            assert!(has(k), "{d}: {k} missing");
        }
        assert!(
            keys.iter()
                .any(|l| l.starts_with("After=") && l.contains("oneshotd.service")),
            "{d}"
        );
        assert!(
            keys.iter().any(|l| l.starts_with("ExecStart=")
                && l.contains(&format!("oneshot-{d} --config /etc/oneshot/{d}.toml"))),
            "{d}"
        );
        for bad in [
            "DynamicUser=",
            "PrivateTmp=",
            "RemoveIPC=",
            "PrivateIPC=",
            "PartOf=",
        ] {
            assert!(
                !keys.iter().any(|l| l.starts_with(bad)),
                "{d}: {bad} must not be set"
            );
        }
    }
}

#[test]
fn systemd_analyze_verify_accepts_the_units() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("skipping: systemd-analyze is absent");
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    for d in DRIVERS {
        let text = std::fs::read_to_string(root().join(format!("systemd/oneshot-{d}.service")))
            .expect("unit");
        // Point ExecStart at the built binary so that verify can check it.
        let text = text.replace(&format!("/usr/bin/oneshot-{d}"), bin(d));
        let unit = dir.path().join(format!("oneshot-{d}.service"));
        std::fs::write(&unit, text).expect("write");
        let out = Command::new("systemd-analyze")
            .arg("verify")
            .arg(&unit)
            .output()
            .expect("verify");
        let msg = String::from_utf8_lossy(&out.stderr);
        // oneshotd.service lives on the daemon's side and is not installed here.
        let problems: Vec<&str> = msg
            .lines()
            .filter(|l| !l.contains("oneshotd.service") && !l.trim().is_empty())
            .filter(|l| !l.contains("bus") && !l.contains("Failed to prepare filename"))
            .collect();
        assert!(problems.is_empty(), "{d}: {problems:?}");
    }
}

#[test]
fn shipped_config_files_load() {
    let pcap = root().join("../shared/data/pcap");
    for d in DRIVERS {
        let cfg = root().join(format!("drivers/config/{d}.toml"));
        let mut args: Vec<String> = vec![
            "--config".into(),
            cfg.display().to_string(),
            "--dump".into(),
        ];
        let extra: Vec<String> = match d {
            "velodyne" if pcap.is_dir() => vec![
                "--pcap".into(),
                pcap.join("velodyne_example.pcap").display().to_string(),
                "--rate".into(),
                "0".into(),
                "--emit-partial".into(),
            ],
            "ouster" if pcap.is_dir() => vec![
                "--pcap".into(),
                pcap.join("ouster_example.pcap").display().to_string(),
                "--metadata".into(),
                pcap.join("ouster_example.json").display().to_string(),
                "--rate".into(),
                "0".into(),
            ],
            "sim" => vec![
                "--frames".into(),
                "1".into(),
                "--fast".into(),
                "--scale".into(),
                "0.003".into(),
            ],
            "camera-replay" => {
                let dir = std::env::temp_dir().join(format!("oneshot-cam-{}", std::process::id()));
                std::fs::create_dir_all(&dir).expect("dir");
                image::RgbImage::new(4, 4)
                    .save(dir.join("a.png"))
                    .expect("png");
                vec![
                    "--folder".into(),
                    dir.display().to_string(),
                    "--fast".into(),
                ]
            }
            _ => {
                // The file alone must load; without data the driver stops at the missing
                // input with an error that is not about the configuration. (A packet
                // driver without `--pcap` would listen on its UDP port for ever: give it
                // a capture that does not exist.)
                if d == "velodyne" || d == "ouster" {
                    let missing = std::env::temp_dir().join("oneshot-no-such-capture");
                    args.extend([
                        "--pcap".into(),
                        missing.join("a.pcap").display().to_string(),
                        "--metadata".into(),
                        missing.join("a.json").display().to_string(),
                    ]);
                    if d == "velodyne" {
                        args.truncate(args.len() - 2);
                    }
                }
                let out = Command::new(bin(d)).args(&args).output().expect("run");
                let err = String::from_utf8_lossy(&out.stderr);
                assert!(!err.contains("configuration"), "{d}: {err}");
                continue;
            }
        };
        args.extend(extra);
        let out = Command::new(bin(d)).args(&args).output().expect("run");
        assert!(
            out.status.success(),
            "{d}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!out.stdout.is_empty(), "{d}: no frame");
    }
}
