//! `oneshot run` as a process, fed by drivers over iceoryx2 shared memory.
//! Each test has its own service prefix, so they run in parallel.

use oneshot::dataset::Sequence;
use oneshot::frames::error_code;
use oneshot_e2e::{
    Client, Daemon, drive, pose_error, prefix, query, services_with_prefix, target_dir,
};
use oneshot_frames::{DaemonState, LIDAR_MAX_POINTS, PoseStatus};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(20);

#[test]
fn poses_of_a_simulated_drive_match_ground_truth() {
    let d = drive();
    let prefix = prefix("drive");
    let client = Client::new(&prefix);
    let _daemon = Daemon::start(&prefix, &d.map, "", &[]);
    client.wait_ready(WAIT);
    let seq = Sequence::open(&d.queries).expect("queries");
    let frames: Vec<usize> = seq.frames().iter().copied().step_by(10).collect();
    let mut localized = 0;
    for (i, &frame) in frames.iter().enumerate() {
        let (points, truth) = query(&seq, frame);
        client.publish(i as u64, &points, |_| {});
        let pose = client.pose_of(i as u64, WAIT).expect("a pose per scan");
        if pose.status == PoseStatus::Localized as u32 {
            localized += 1;
            let (dt, dr) = pose_error(&pose, &truth);
            assert!(dt < 0.3 && dr < 1.0, "frame {frame}: {dt:.3} m, {dr:.2}°");
            assert!(pose.confidence > 0.0 && pose.clique_size >= 4);
            assert!(pose.stage_us[6] > 0, "total time recorded");
        }
    }
    assert!(
        localized * 10 >= frames.len() * 9,
        "{localized}/{} localized",
        frames.len()
    );
    let s = client
        .status_where(WAIT, |s| s.scans_received == frames.len() as u64)
        .expect("status counts every scan");
    assert_eq!(s.scans_localized, localized as u64);
    assert_eq!(s.scans_rejected, 0);
    assert_eq!(s.state, DaemonState::Localizing as u32);
}

#[test]
fn bad_frames_are_rejected_and_the_daemon_continues() {
    let d = drive();
    let prefix = prefix("bad");
    let client = Client::new(&prefix);
    let _daemon = Daemon::start(&prefix, &d.map, "", &[]);
    client.wait_ready(WAIT);
    let seq = Sequence::open(&d.queries).expect("queries");
    let (points, _) = query(&seq, 20);

    client.publish(1, &points, |s| s.points[100].y = f32::NAN);
    let p = client.pose_of(1, WAIT).expect("pose of the NaN frame");
    assert_eq!(p.status, PoseStatus::Rejected as u32);
    let s = client
        .status_where(WAIT, |s| s.scans_rejected == 1)
        .expect("rejection in the status");
    assert_eq!(s.last_error_code, error_code::NON_FINITE);
    assert!(s.message_str().contains("point 100"), "{}", s.message_str());

    client.publish(2, &points, |s| s.point_count = LIDAR_MAX_POINTS as u32 + 7);
    assert_eq!(
        client.pose_of(2, WAIT).expect("pose").status,
        PoseStatus::Rejected as u32
    );
    let s = client
        .status_where(WAIT, |s| s.scans_rejected == 2)
        .expect("second rejection");
    assert_eq!(s.last_error_code, error_code::TOO_MANY_POINTS);
    assert!(s.message_str().contains("131079"), "{}", s.message_str());

    // The daemon goes on localizing.
    client.publish(3, &points, |_| {});
    let p = client.pose_of(3, WAIT).expect("pose of a good frame");
    assert_eq!(p.status, PoseStatus::Localized as u32);
    let s = client
        .status_where(WAIT, |s| s.scans_received == 3)
        .expect("status");
    assert_eq!((s.scans_rejected, s.scans_localized), (2, 1));
}

#[test]
fn killed_driver_gives_sensor_timeout_and_a_new_driver_resumes() {
    let d = drive();
    let prefix = prefix("kill");
    let client = Client::new(&prefix);
    let deadline_ms = 500u64;
    let _daemon = Daemon::start(
        &prefix,
        &d.map,
        &format!("[sensor]\ntimeout_ms = {deadline_ms}\n"),
        &[],
    );
    client.wait_ready(WAIT);
    let publisher = || {
        Command::new(target_dir().join("oneshot-test-publisher"))
            .arg(&prefix)
            .arg(&d.queries)
            .arg("10")
            .stdout(Stdio::null())
            .spawn()
            .expect("spawn publisher")
    };
    let mut driver = publisher();
    let s = client
        .status_where(WAIT, |s| s.scans_received >= 3)
        .expect("scans from the driver");
    assert_eq!(s.state, DaemonState::Localizing as u32);

    driver.kill().expect("kill -9");
    driver.wait().expect("reap");
    let killed = Instant::now();
    let s = client
        .status_where(WAIT, |s| s.state == DaemonState::SensorTimeout as u32)
        .expect("sensor-timeout status");
    let after = killed.elapsed();
    assert!(
        after <= Duration::from_millis(2 * deadline_ms),
        "sensor timeout after {after:?}"
    );
    assert_eq!(s.last_error_code, error_code::SENSOR_TIMEOUT);
    let received = s.scans_received;

    let mut driver = publisher();
    let s = client
        .status_where(WAIT, |s| {
            s.state == DaemonState::Localizing as u32 && s.scans_received >= received + 3
        })
        .expect("resumes with a new driver");
    assert!(s.scans_localized >= 1);
    driver.kill().expect("kill");
    driver.wait().expect("reap");
}

#[test]
fn sighup_with_a_corrupt_map_keeps_the_running_map() {
    let d = drive();
    let prefix = prefix("hup");
    let dir = tempfile::tempdir().expect("tmp");
    let map = dir.path().join("site.map");
    std::fs::copy(&d.map, &map).expect("copy map");
    let client = Client::new(&prefix);
    let daemon = Daemon::start(&prefix, &map, "", &[]);
    let ready = client.wait_ready(WAIT);
    let seq = Sequence::open(&d.queries).expect("queries");
    let (points, _) = query(&seq, 30);
    client.publish(1, &points, |_| {});
    assert_eq!(
        client.pose_of(1, WAIT).expect("pose").status,
        PoseStatus::Localized as u32
    );

    std::fs::write(&map, b"this is not a map").expect("corrupt");
    daemon.signal("HUP");
    let s = client
        .status_where(WAIT, |s| s.last_error_code == error_code::RELOAD)
        .expect("reload failure in the status");
    assert!(
        s.message_str().contains("reload failed"),
        "{}",
        s.message_str()
    );
    assert!(s.message_str().contains("site.map"), "{}", s.message_str());
    assert_eq!(s.map_segments, ready.map_segments);

    client.publish(2, &points, |_| {});
    assert_eq!(
        client
            .pose_of(2, WAIT)
            .expect("pose with the old map")
            .status,
        PoseStatus::Localized as u32
    );

    // A good map again: reload succeeds.
    std::fs::copy(&d.map, &map).expect("restore");
    daemon.signal("HUP");
    let s = client
        .status_where(WAIT, |s| s.last_error_code == error_code::NONE)
        .expect("a successful reload clears the reload error");
    assert_eq!(s.message_str(), "reloaded");
    client.publish(3, &points, |_| {});
    assert_eq!(
        client.pose_of(3, WAIT).expect("pose").status,
        PoseStatus::Localized as u32
    );
}

#[test]
fn sighup_with_new_service_settings_re_creates_the_services() {
    let d = drive();
    let old = prefix("hupsvc");
    let new = prefix("hupmoved");
    let seq = Sequence::open(&d.queries).expect("queries");
    let (points, _) = query(&seq, 30);
    let mut daemon = Daemon::start(&old, &d.map, "", &[]);
    let base = std::fs::read_to_string(&daemon.config).expect("config");
    {
        let client = Client::new(&old);
        client.wait_ready(WAIT);

        // A larger scan queue on the same prefix while this client holds the scan service
        // (created with the old limits): not applicable; the old services are opened
        // again, the status says why, and scans are still localized.
        std::fs::write(
            &daemon.config,
            format!("{base}[buffers]\nlidar_queue = 3\n"),
        )
        .expect("config");
        daemon.signal("HUP");
        let s = client
            .status_where(WAIT, |s| s.last_error_code == error_code::RELOAD)
            .expect("the refused service change in the status");
        assert!(
            s.message_str().contains("not applied"),
            "{}",
            s.message_str()
        );
        client.publish(1, &points, |_| {});
        assert_eq!(
            client.pose_of(1, WAIT).expect("pose").status,
            PoseStatus::Localized as u32
        );
    }

    // A new prefix (and output queue): the services move there.
    let moved = base.replace(
        &format!("prefix = \"{old}\""),
        &format!("prefix = \"{new}\""),
    );
    assert_ne!(moved, base);
    std::fs::write(
        &daemon.config,
        format!("{moved}[buffers]\noutput_queue = 6\n"),
    )
    .expect("config");
    daemon.signal("HUP");
    let t = Instant::now();
    let status = format!("{new}/localization/status");
    while t.elapsed() < WAIT && !services_with_prefix(&new).contains(&status) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(services_with_prefix(&new).contains(&status), "no {status}");
    let client = Client::new(&new);
    let s = client.wait_ready(WAIT);
    assert!(
        s.scans_received >= 1,
        "counters carried over: {}",
        s.scans_received
    );
    client.publish(2, &points, |_| {});
    assert_eq!(
        client
            .pose_of(2, WAIT)
            .expect("pose on the new services")
            .status,
        PoseStatus::Localized as u32
    );
    // Nothing is left under the old prefix.
    let t = Instant::now();
    while t.elapsed() < WAIT && !services_with_prefix(&old).is_empty() {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(services_with_prefix(&old), Vec::<String>::new());
    daemon.signal("TERM");
    assert_eq!(daemon.wait_exit(WAIT), Some(0));
}

#[test]
fn sigterm_exits_0_notifies_systemd_and_removes_shared_memory() {
    use std::os::unix::net::UnixDatagram;
    let d = drive();
    let prefix = prefix("term");
    let dir = tempfile::tempdir().expect("tmp");
    let sock_path = dir.path().join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).expect("notify socket");
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let sock_str = sock_path.to_str().expect("utf8").to_string();
    let mut daemon = Daemon::start(
        &prefix,
        &d.map,
        "",
        &[("NOTIFY_SOCKET", &sock_str), ("WATCHDOG_USEC", "400000")],
    );
    let mut messages = String::new();
    let recv = |messages: &mut String, until: &str| {
        let t = Instant::now();
        let mut buf = [0u8; 4096];
        while t.elapsed() < WAIT && !messages.contains(until) {
            if let Ok(n) = sock.recv(&mut buf) {
                messages.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
    };
    recv(&mut messages, "READY=1");
    assert!(messages.contains("READY=1"), "{messages}");
    recv(&mut messages, "WATCHDOG=1");
    assert!(messages.contains("WATCHDOG=1"), "{messages}");
    {
        let client = Client::new(&prefix);
        client.wait_ready(WAIT);
        let live = services_with_prefix(&prefix);
        assert!(
            live.contains(&format!("{prefix}/localization/status")),
            "{live:?}"
        );
        daemon.signal("TERM");
        let code = daemon.wait_exit(WAIT);
        assert_eq!(code, Some(0));
        recv(&mut messages, "STOPPING=1");
        assert!(messages.contains("STOPPING=1"), "{messages}");
        let s = client.status_where(WAIT, |s| s.state == DaemonState::Stopping as u32);
        assert!(s.is_some(), "stopping status");
    }
    // With the client gone too, nothing of the daemon's services is left.
    assert_eq!(services_with_prefix(&prefix), Vec::<String>::new());
}

#[test]
fn a_map_of_another_model_fails_the_start_naming_the_map_model_that_fits() {
    // The drive's map is built with the default describer (eigen+int); a config that
    // says "eigen" (an older default) is refused at the start with exit code 2, and the
    // message says which map.model the map needs.
    let d = drive();
    let dir = tempfile::tempdir().expect("tmp");
    let config = dir.path().join("oneshot.toml");
    let prefix = prefix("othermodel");
    std::fs::write(
        &config,
        format!(
            "[service]\nprefix = \"{prefix}\"\nnode_name = \"oneshotd-{prefix}\"\n[map]\npath = \"{}\"\nmodel = \"eigen\"\n",
            d.map.display()
        ),
    )
    .expect("config");
    let mut child = Command::new(oneshot_e2e::oneshot_bin())
        .arg("run")
        .arg("--config")
        .arg(&config)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .spawn()
        .expect("spawn oneshot run");
    let t = Instant::now();
    let code = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status.code();
        }
        if t.elapsed() > WAIT {
            let _ = child.kill();
            panic!("the daemon kept running with a map of another model");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().expect("stderr"), &mut stderr)
        .expect("stderr");
    assert_eq!(code, Some(2), "{stderr}");
    let want = format!(
        "(--model {m}, config map.model = \"{m}\")",
        m = oneshot::describe::DEFAULT_MODEL
    );
    assert!(
        stderr.contains("'eigen-v1+int-v1'") && stderr.contains(&want),
        "{stderr}"
    );
}

#[test]
fn sigterm_while_the_map_loads_stops_without_waiting_for_the_load() {
    // A map that never finishes loading: a FIFO that nobody writes (opening it blocks),
    // standing in for a large map or model on slow storage.
    let dir = tempfile::tempdir().expect("tmp");
    let fifo = dir.path().join("never.map");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    let prefix = prefix("termload");
    // The client first, so that the one status published while loading reaches it.
    let client = Client::new(&prefix);
    let mut daemon = Daemon::start(&prefix, &fifo, "", &[]);
    let loading = client.status_where(WAIT, |s| s.state == DaemonState::Starting as u32);
    assert!(loading.is_some(), "a starting status while loading");
    daemon.signal("TERM");
    // Without the loader thread the daemon would block in open(2) for ever.
    assert_eq!(daemon.wait_exit(WAIT), Some(0));
    let s = client.status_where(WAIT, |s| s.state == DaemonState::Stopping as u32);
    assert!(s.is_some(), "stopping status");
}

#[test]
fn a_missing_notify_socket_is_not_fatal() {
    let d = drive();
    let prefix = prefix("nosock");
    let client = Client::new(&prefix);
    let mut daemon = Daemon::start(
        &prefix,
        &d.map,
        "",
        &[("NOTIFY_SOCKET", "/nonexistent/notify.sock")],
    );
    let s = client.wait_ready(WAIT);
    assert_eq!(s.state, DaemonState::Ready as u32);
    daemon.signal("INT");
    assert_eq!(daemon.wait_exit(WAIT), Some(0));
}

#[test]
fn a_bad_configuration_names_the_key_and_exits_2() {
    let out = Command::new(oneshot_e2e::oneshot_bin())
        .args(["run", "--config", "/nonexistent/oneshot.toml"])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/oneshot.toml"));
    let out = Command::new(oneshot_e2e::oneshot_bin())
        .arg("run")
        .env("ONESHOT_SENSOR__TIMEOUT_MS", "1")
        .env("ONESHOT_MAP__PATH", "/nonexistent/x.map")
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sensor.timeout_ms"), "{err}");
}

#[test]
fn on_demand_mode_localizes_until_confident_then_on_request() {
    use iceoryx2::prelude::*;
    let d = drive();
    let prefix = prefix("demand");
    let client = Client::new(&prefix);
    let request_name = format!("{prefix}/localization/request");
    let notifier = client
        .node
        .service_builder(&ServiceName::new(&request_name).expect("name"))
        .event()
        .open_or_create()
        .expect("request service")
        .notifier_builder()
        .create()
        .expect("notifier");
    let _daemon = Daemon::start(
        &prefix,
        &d.map,
        "[mode]\nkind = \"on_demand\"\nrate_hz = 0.0\n",
        &[],
    );
    client.wait_ready(WAIT);
    let seq = Sequence::open(&d.queries).expect("queries");
    let (points, _) = query(&seq, 50);

    // At boot: localize until the first confident pose.
    client.publish(1, &points, |_| {});
    let p = client.pose_of(1, WAIT).expect("boot localization");
    assert_eq!(p.status, PoseStatus::Localized as u32);
    // Then nothing without a request (rate 0); bad frames are still rejected.
    client.publish(2, &points, |_| {});
    let s = client
        .status_where(WAIT, |s| s.scans_received == 2)
        .expect("status");
    assert_eq!(s.state, DaemonState::Ready as u32);
    assert_eq!(s.scans_localized, 1);
    assert!(client.pose_of(2, Duration::from_millis(300)).is_none());
    // A request: the next scan is localized.
    notifier.notify().expect("request");
    std::thread::sleep(Duration::from_millis(200));
    client.publish(3, &points, |_| {});
    let p = client.pose_of(3, WAIT).expect("localized on request");
    assert_eq!(p.status, PoseStatus::Localized as u32);
}
