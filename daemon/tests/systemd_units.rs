//! Every unit in `systemd/`: `systemd-analyze verify` accepts it (where the tool exists;
//! skipped with a message otherwise), it runs as the static user and group `oneshot`, and
//! it sets none of the options that cut it off from the shared memory of the others.
//! The example drop-in is verified appended to `oneshotd.service`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn units() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("systemd/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
        .collect();
    v.sort();
    v
}

/// The unit with its ExecStart binaries pointed at this build (`/usr/bin/oneshot` → the
/// built `oneshot`; other binaries → the target folder's, else `/bin/true`).
fn runnable(text: &str) -> String {
    let oneshot = env!("CARGO_BIN_EXE_oneshot");
    let target = Path::new(oneshot).parent().expect("target dir");
    text.lines()
        .map(|l| {
            let Some(cmd) = l.strip_prefix("ExecStart=") else {
                return l.to_string();
            };
            let (bin, rest) = cmd.split_once(' ').unwrap_or((cmd, ""));
            let name = Path::new(bin)
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("");
            let local = target.join(name);
            let bin = if local.exists() {
                local.to_string_lossy().into_owned()
            } else {
                println!("{bin} not built here: verifying with /bin/true");
                "/bin/true".to_string()
            };
            format!("ExecStart={bin} {rest}")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn verify(name: &str, text: &str) -> Option<String> {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join(name);
    std::fs::write(&path, text).expect("write unit");
    let out = match Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            println!("skipping systemd-analyze verify of {name}: {e}");
            return None;
        }
    };
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    // Only what concerns this unit (the host's own units may warn too).
    let ours: Vec<&str> = stderr.lines().filter(|l| l.contains(name)).collect();
    assert!(
        out.status.success() && ours.is_empty(),
        "systemd-analyze verify {name}: {}\n{stderr}",
        out.status
    );
    Some(stderr)
}

fn keys(text: &str) -> Vec<(String, String)> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect()
}

#[test]
fn units_verify_and_share_the_static_user() {
    let units = units();
    assert!(
        units.iter().any(|p| p.ends_with("oneshotd.service")),
        "{units:?}"
    );
    for unit in &units {
        let name = unit.file_name().and_then(|n| n.to_str()).expect("name");
        let text = std::fs::read_to_string(unit).expect("read");
        let k = keys(&text);
        let get = |key: &str| k.iter().find(|(a, _)| a == key).map(|(_, v)| v.as_str());
        assert_eq!(get("User"), Some("oneshot"), "{name}: User=");
        assert_eq!(get("Group"), Some("oneshot"), "{name}: Group=");
        for forbidden in ["DynamicUser", "PrivateTmp", "RemoveIPC", "PrivateIPC"] {
            assert!(
                get(forbidden).is_none_or(|v| matches!(v, "no" | "false" | "0")),
                "{name}: {forbidden}= separates it from the drivers' shared memory"
            );
        }
        verify(name, &runnable(&text));
    }
    let daemon = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/oneshotd.service"),
    )
    .expect("oneshotd.service");
    let k = keys(&daemon);
    for (key, want) in [
        ("Type", "notify"),
        ("Restart", "on-failure"),
        ("ProtectSystem", "strict"),
        ("ProtectHome", "yes"),
        ("NoNewPrivileges", "yes"),
    ] {
        assert!(
            k.iter().any(|(a, v)| a == key && v == want),
            "oneshotd.service: {key}={want}"
        );
    }
    for key in [
        "WatchdogSec",
        "StartLimitIntervalSec",
        "StartLimitBurst",
        "ReadWritePaths",
    ] {
        assert!(k.iter().any(|(a, _)| a == key), "oneshotd.service: {key}=");
    }
    assert!(k.iter().any(|(a, v)| a == "ReadWritePaths"
        && v.contains("/dev/shm")
        && v.contains("/tmp/iceoryx2")));

    // The example drop-in, appended: every key must be one systemd knows.
    let dropin = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/examples/oneshotd-site.conf"),
    )
    .expect("drop-in");
    let body: String = dropin
        .lines()
        .filter(|l| !l.starts_with('[') && !l.starts_with('#'))
        .collect::<Vec<_>>()
        .join("\n");
    let combined = runnable(&daemon).replacen("[Service]\n", &format!("[Service]\n{body}\n"), 1);
    verify("oneshotd-with-dropin.service", &combined);
}
