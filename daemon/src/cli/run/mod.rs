//! `oneshot run`: the daemon (oneshotd).
//!
//! Start: configuration ([`config`]), signal handlers (signal-hook: SIGTERM/SIGINT stop,
//! SIGHUP reloads), the iceoryx2 node (its own signal handling off, dead nodes' stale
//! resources removed), the services, then map and model; `READY=1` to systemd.
//! Loop: a WaitSet on the scan listener with the sensor timeout as deadline, the
//! request listener, the camera listener (with `[camera] enabled`) and a tick; each
//! camera image and each scan goes through [`frame_loop::FrameLoop`] (images are taken
//! before the scan of the same wake-up, so an image sent just before its scan is used; with
//! `[camera] wait_ms` a scan whose image may still come is held up to that long). The
//! tick checks the signal flags, sends `WATCHDOG=1` when systemd asked for it and
//! publishes the status periodically. Stop: status `stopping`, `STOPPING=1`, ports and
//! node dropped (their shared memory removed), exit 0.

pub mod config;
pub mod frame_loop;

use anyhow::Context;
use config::{DaemonConfig, Mode};
use frame_loop::{CameraSetup, FrameLoop, FrameResult, Schedule};
use iceoryx2::prelude::*;
use oneshot::localizer::{Localizer, LocalizerConfig};
use oneshot_frames::transport::{self, FramePublisher, FrameSubscriber};
use oneshot_frames::{
    CameraImageV1, DaemonState, LidarScanV1, PoseV1, SensorModelCode, StatusV1, service,
};
use sd_notify::NotifyState;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `oneshot run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (default: /etc/oneshot/oneshot.toml when it exists).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Sends a notification to systemd; a missing or broken socket is logged, not fatal.
fn notify(state: &[NotifyState]) {
    if let Err(e) = sd_notify::notify(state) {
        eprintln!("oneshotd: sd_notify {state:?}: {e} (ignored)");
    }
}

/// The localizer of a configuration: map, descriptor model and parameters.
pub fn build_localizer(cfg: &DaemonConfig) -> anyhow::Result<Localizer> {
    let (table, source, seg_cfg) = crate::cli::map::segmenter_for(&cfg.sensor.model, None)?;
    let describer = oneshot::describe::by_name(&cfg.map.model)
        .with_context(|| format!("config key map.model = {:?}", cfg.map.model))?;
    let map = oneshot::map::load(&cfg.map.path)
        .with_context(|| format!("config key map.path = '{}'", cfg.map.path.display()))?;
    // The map's segmentation, with this daemon's buffer sizes.
    let mut seg_cfg = crate::cli::map::map_segmentation(&map, seg_cfg);
    seg_cfg.max_segments = cfg.localizer.max_segments;
    seg_cfg.max_points_per_frame = seg_cfg.max_points_per_frame.max(cfg.buffers.max_points);
    oneshot::map::format::check_model(
        &map,
        &cfg.map.path,
        describer.model_id(),
        &describer.model_sha256(),
        describer.dim(),
    )?;
    if map.meta.sensor != table.name {
        eprintln!(
            "oneshotd: warning: map '{}' was built with sensor '{}', localizing '{}'",
            cfg.map.path.display(),
            map.meta.sensor,
            table.name
        );
    }
    let d = LocalizerConfig::default();
    let config = LocalizerConfig {
        segmentation: seg_cfg,
        k: cfg.localizer.k,
        max_candidates: cfg.localizer.max_candidates,
        min_clique: cfg.localizer.min_clique,
        epsilon_m: cfg.localizer.epsilon_m,
        clique_budget: cfg.localizer.clique_budget,
        confidence_threshold: cfg.localizer.confidence_threshold,
        fused_lidar_in_view: !cfg.camera.fused_only_in_view,
        fused_k: cfg.camera.fused_k,
        ..d
    };
    let mut loc = Localizer::new(map, describer, &table, source.as_ref(), config)?;
    if cfg.camera.enabled {
        let key = || {
            format!(
                "config key camera.fused_model = '{}'",
                cfg.camera.fused_model.display()
            )
        };
        let fused = crate::cli::map::load_fused(&cfg.camera.fused_model).with_context(key)?;
        let active = loc
            .set_fused(fused)
            .with_context(|| format!("map '{}'", cfg.map.path.display()))
            .with_context(key)?;
        if !active {
            eprintln!(
                "oneshotd: warning: map '{}' has no fused descriptors (built without \
                 --camera): camera images are not used, localizing with LiDAR only",
                cfg.map.path.display()
            );
        }
    }
    Ok(loc)
}

/// The loop's camera settings for `cfg` and a localizer built from it: `None` when the
/// camera is disabled or the map has no fused descriptors (LiDAR only).
pub fn camera_setup(cfg: &DaemonConfig, loc: &Localizer) -> anyhow::Result<Option<CameraSetup>> {
    if !cfg.camera.enabled || !loc.fusion_active() {
        return Ok(None);
    }
    Ok(Some(CameraSetup {
        max_offset_ns: (cfg.camera.max_offset_s * 1e9).round() as u64,
        calibrations: cfg.camera_models()?,
    }))
}

/// [`build_localizer`] on a loader thread, so that SIGTERM/SIGINT while a large map or
/// model loads stops the daemon within one poll (20 ms) instead of after the load: `None`
/// when `stop` was raised first (the loader is abandoned; the process is about to exit).
fn build_localizer_interruptible(
    cfg: &DaemonConfig,
    stop: &AtomicBool,
) -> anyhow::Result<Option<Localizer>> {
    use std::sync::mpsc::RecvTimeoutError;
    let cfg = cfg.clone();
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("oneshotd-load".into())
        .spawn(move || {
            let _ = tx.send(build_localizer(&cfg));
        })
        .context("starting the map loader thread")?;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(built) => return built.map(Some),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                anyhow::bail!("the map loader thread ended without a result (it panicked)")
            }
        }
    }
}

/// The sensor code scans must carry for `cfg.sensor.model`.
fn sensor_code(cfg: &DaemonConfig) -> SensorModelCode {
    oneshot::frames::sensor_code(&cfg.sensor.model).unwrap_or(SensorModelCode::Custom)
}

fn schedule(cfg: &DaemonConfig) -> Schedule {
    match cfg.mode.kind {
        Mode::EveryScan => Schedule::EveryScan,
        Mode::OnDemand => Schedule::OnDemand {
            period: (cfg.mode.rate_hz > 0.0)
                .then(|| Duration::from_secs_f64(1.0 / cfg.mode.rate_hz)),
        },
    }
}

struct Signals {
    stop: Arc<AtomicBool>,
    reload: Arc<AtomicBool>,
}

fn register_signals() -> anyhow::Result<Signals> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let stop = Arc::new(AtomicBool::new(false));
    let reload = Arc::new(AtomicBool::new(false));
    for sig in [SIGTERM, SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .with_context(|| format!("installing the handler of signal {sig}"))?;
    }
    signal_hook::flag::register(SIGHUP, Arc::clone(&reload))
        .context("installing the SIGHUP handler")?;
    Ok(Signals { stop, reload })
}

/// Reloads configuration and map; on failure keeps the running ones and records why.
/// A stop request during the load abandons it (the caller sees `stop` and exits).
/// Returns the new configuration when its `[service]` or `[buffers]` differ: the caller
/// re-creates node and services with it ([`reopen`]); `cfg` keeps the running ones
/// until then.
fn reload(
    args: &Args,
    cfg: &mut DaemonConfig,
    fl: &mut FrameLoop,
    stop: &AtomicBool,
) -> Option<DaemonConfig> {
    if let Ok(now) = NotifyState::monotonic_usec_now() {
        notify(&[NotifyState::Reloading, now]);
    }
    let attempt = config::load(args.config.as_deref(), None).and_then(|new| {
        let Some(loc) = build_localizer_interruptible(&new, stop)? else {
            return Ok(None);
        };
        let camera = camera_setup(&new, &loc)?;
        Ok(Some((new, loc, camera)))
    });
    let mut reopen_with = None;
    match attempt {
        Ok(None) => return None,
        Ok(Some((new, loc, camera))) => {
            let segments = loc.map().segments.len();
            drop(fl.replace_localizer(loc, sensor_code(&new), schedule(&new)));
            log_camera(&new, camera.as_ref());
            fl.set_camera(camera);
            eprintln!(
                "oneshotd: reloaded map '{}' ({segments} segments)",
                new.map.path.display()
            );
            let keep = (cfg.service.clone(), cfg.buffers.clone());
            if new.service != cfg.service
                || new.buffers != cfg.buffers
                || new.camera.enabled != cfg.camera.enabled
            {
                eprintln!(
                    "oneshotd: [service], [buffers] or camera.enabled changed: re-creating the services"
                );
                reopen_with = Some(new.clone());
            }
            *cfg = new;
            (cfg.service, cfg.buffers) = keep;
            fl.clear_error(oneshot::frames::error_code::RELOAD);
            fl.set_state(DaemonState::Ready, "reloaded");
        }
        Err(e) => {
            eprintln!("oneshotd: reload failed, keeping the running map: {e:#}");
            fl.set_error(
                oneshot::frames::error_code::RELOAD,
                format_args!("reload failed, map kept: {e:#}"),
            );
        }
    }
    if let Err(e) = fl.publish_status() {
        eprintln!("oneshotd: publishing status: {e}");
    }
    notify(&[NotifyState::Ready, NotifyState::Status("reloaded")]);
    reopen_with
}

/// Says which camera settings are in use.
fn log_camera(cfg: &DaemonConfig, camera: Option<&CameraSetup>) {
    if let Some(c) = camera {
        eprintln!(
            "oneshotd: camera: fused model '{}', {} calibrations, images within {} s of a scan",
            cfg.camera.fused_model.display(),
            c.calibrations.len(),
            cfg.camera.max_offset_s
        );
    }
}

/// The daemon's iceoryx2 node and input ports (fields drop in this order: ports, then
/// the node, which removes its shared memory).
struct Inputs {
    lidar: FrameSubscriber<LidarScanV1>,
    camera: Option<FrameSubscriber<CameraImageV1>>,
    request: iceoryx2::port::listener::Listener<transport::Ipc>,
    node: Node<transport::Ipc>,
}

/// How long a scan without its image waits for one (`[camera] wait_ms`, 0 when the
/// camera is off).
fn camera_wait(cfg: &DaemonConfig) -> Duration {
    if cfg.camera.enabled {
        Duration::from_millis(cfg.camera.wait_ms)
    } else {
        Duration::ZERO
    }
}

/// Handles one scan and logs what went wrong.
fn handle_scan(fl: &mut FrameLoop, scan: &LidarScanV1) {
    match fl.handle_scan(scan, Instant::now()) {
        Ok(FrameResult::Rejected(e)) => eprintln!("oneshotd: rejected {e}"),
        Ok(FrameResult::Failed) => eprintln!("oneshotd: {}", fl.status().message_str()),
        Ok(_) => {}
        Err(e) => eprintln!("oneshotd: {e}"),
    }
}

/// Takes every queued camera image (oldest first, so the newest is held last); with
/// `drain` (the camera's event woke the WaitSet) its notifications are consumed first. A
/// scan's wake-up alone only looks at the queue (no system call): an image whose
/// notification is still pending wakes the WaitSet again and finds the queue empty.
fn receive_images(camera: &FrameSubscriber<CameraImageV1>, fl: &mut FrameLoop, drain: bool) {
    if drain && let Err(e) = camera.drain_events() {
        eprintln!("oneshotd: {e}");
    }
    loop {
        match camera.receive() {
            Ok(Some(sample)) => match fl.handle_image(sample) {
                Ok(true) => {}
                Ok(false) => {
                    if fl.camera_enabled() {
                        eprintln!("oneshotd: {}", fl.status().message_str());
                    }
                }
                Err(e) => eprintln!("oneshotd: publishing status: {e}"),
            },
            Ok(None) => break,
            Err(e) => {
                fl.set_error(oneshot::frames::error_code::TRANSPORT, format_args!("{e}"));
                eprintln!("oneshotd: {e}");
                break;
            }
        }
    }
}

/// Node and services of `cfg` (`[service]`, `[buffers]`): the inputs and the pose and
/// status publishers.
fn open_ports(
    cfg: &DaemonConfig,
) -> anyhow::Result<(Inputs, FramePublisher<PoseV1>, FramePublisher<StatusV1>)> {
    let (node, cleaned) = transport::create_node(&cfg.service.node_name)?;
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        eprintln!(
            "oneshotd: removed {} dead nodes' resources ({} could not be removed)",
            cleaned.cleanups, cleaned.failed_cleanups
        );
    }
    let prefix = &cfg.service.prefix;
    let outputs = cfg.output_options();
    let status_pub =
        FramePublisher::<StatusV1>::new(&node, prefix, service::LOCALIZATION_STATUS, &outputs)?;
    let pose_pub =
        FramePublisher::<PoseV1>::new(&node, prefix, service::LOCALIZATION_POSE, &outputs)?;
    let lidar = FrameSubscriber::<LidarScanV1>::new(
        &node,
        prefix,
        service::LIDAR_POINTS,
        &cfg.lidar_options(),
    )?;
    let camera = if cfg.camera.enabled {
        Some(FrameSubscriber::<CameraImageV1>::new(
            &node,
            prefix,
            service::CAMERA_IMAGE,
            &cfg.camera_options(),
        )?)
    } else {
        None
    };
    let request_name = transport::service_name(prefix, service::LOCALIZATION_REQUEST);
    let request = node
        .service_builder(&ServiceName::new(&request_name).with_context(|| {
            format!("service name {request_name:?} (config key service.prefix)")
        })?)
        .event()
        .open_or_create()
        .with_context(|| format!("opening event service {request_name:?}"))?
        .listener_builder()
        .create()
        .with_context(|| format!("creating the listener of {request_name:?}"))?;
    Ok((
        Inputs {
            lidar,
            camera,
            request,
            node,
        },
        pose_pub,
        status_pub,
    ))
}

/// Re-creates node and services for `new` (a reload changed `[service]` or
/// `[buffers]`). The old ports go first (a service keeps the limits it was created
/// with while any port is open, and pose and status allow one publisher). If `new`'s
/// cannot be opened (e.g. a driver still holds the scan service with smaller limits),
/// the previous ones are opened again and the status says why; only if that fails too
/// is it an error (exit 2, systemd restarts the daemon).
fn reopen(
    inputs: Inputs,
    fl: FrameLoop,
    cfg: &DaemonConfig,
    new: DaemonConfig,
) -> anyhow::Result<(Inputs, FrameLoop, DaemonConfig)> {
    let suspended = fl.suspend();
    drop(inputs);
    match open_ports(&new) {
        Ok((inputs, pose_pub, status_pub)) => {
            let mut fl = suspended.resume(new.buffers.max_points, pose_pub, status_pub);
            eprintln!(
                "oneshotd: services re-created; listening on {}",
                inputs.lidar.name()
            );
            fl.set_state(DaemonState::Ready, "reloaded, services re-created");
            Ok((inputs, fl, new))
        }
        Err(e) => {
            eprintln!("oneshotd: re-creating the services failed, keeping the old ones: {e:#}");
            let (inputs, pose_pub, status_pub) =
                open_ports(cfg).context("opening the previous services again")?;
            let mut fl = suspended.resume(cfg.buffers.max_points, pose_pub, status_pub);
            fl.set_error(
                oneshot::frames::error_code::RELOAD,
                format_args!("new [service]/[buffers] not applied: {e:#}"),
            );
            Ok((inputs, fl, cfg.clone()))
        }
    }
}

/// Runs the daemon until SIGTERM or SIGINT.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = config::load(args.config.as_deref(), None)?;
    let signals = register_signals()?;
    let (mut inputs, pose_pub, status_pub) = open_ports(&cfg)?;
    let mut starting: StatusV1 = transport::zeroed_frame();
    starting.state = DaemonState::Starting as u32;
    starting.stamp_ns = frame_loop::now_ns();
    starting.set_message("loading map and model");
    status_pub.publish_copy(&starting)?;
    notify(&[NotifyState::Status("loading map and model")]);

    let t_load = Instant::now();
    let Some(localizer) = build_localizer_interruptible(&cfg, &signals.stop)? else {
        eprintln!("oneshotd: stopping (while loading map and model)");
        starting.state = DaemonState::Stopping as u32;
        starting.stamp_ns = frame_loop::now_ns();
        starting.set_message("stopping");
        if let Err(e) = status_pub.publish_copy(&starting) {
            eprintln!("oneshotd: publishing status: {e}");
        }
        notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
        return Ok(());
    };
    let segments = localizer.map().segments.len();
    let camera = camera_setup(&cfg, &localizer)?;
    let mut fl = FrameLoop::new(
        localizer,
        sensor_code(&cfg),
        cfg.buffers.max_points,
        schedule(&cfg),
        pose_pub,
        status_pub,
    );
    log_camera(&cfg, camera.as_ref());
    fl.set_camera(camera);
    eprintln!(
        "oneshotd: map '{}' ({segments} segments, model {}) loaded in {:.0} ms; listening on {}",
        cfg.map.path.display(),
        cfg.map.model,
        t_load.elapsed().as_secs_f64() * 1e3,
        inputs.lidar.name()
    );
    fl.set_state(DaemonState::Ready, "ready, waiting for scans");
    fl.publish_status()?;
    notify(&[NotifyState::Ready, NotifyState::Status("ready")]);

    let watchdog = sd_notify::watchdog_enabled();
    let watchdog_every = watchdog.map(|w| w / 2);
    let tick = Duration::from_millis(100).min(watchdog_every.unwrap_or(Duration::MAX));
    let mut last_watchdog = Instant::now();
    let mut last_status = Instant::now();
    let ws = transport::waitset()?;
    // A reload's new configuration whose services are re-created before re-attaching.
    let mut reopen_with: Option<DaemonConfig> = None;

    'attach: loop {
        if let Some(new) = reopen_with.take() {
            (inputs, fl, cfg) = reopen(inputs, fl, &cfg, new)?;
            if let Err(e) = fl.publish_status() {
                eprintln!("oneshotd: publishing status: {e}");
            }
        }
        let Inputs {
            lidar,
            camera,
            request,
            node,
        } = &inputs;
        let timeout = cfg.sensor_timeout();
        let lidar_guard = ws
            .attach_deadline(lidar.listener(), timeout)
            .context("attaching the scan listener to the WaitSet")?;
        let request_guard = ws
            .attach_notification(request)
            .context("attaching the request listener to the WaitSet")?;
        let camera_guard = match camera {
            Some(c) => Some(
                ws.attach_notification(c.listener())
                    .context("attaching the camera listener to the WaitSet")?,
            ),
            None => None,
        };
        let _tick_guard = ws
            .attach_interval(tick)
            .context("attaching the tick to the WaitSet")?;
        // A scan that waits for its camera image (`[camera] wait_ms`), and until when.
        let mut pending: Option<(transport::FrameSample<LidarScanV1>, Instant)> = None;
        let mut wait = camera_wait(&cfg);
        loop {
            let (mut scan_event, mut missed, mut requested) = (false, false, false);
            let mut image_event = false;
            // A scan waiting for its image wakes the loop at the end of its wait.
            let wake_in = pending
                .as_ref()
                .map_or(Duration::MAX, |(_, until): &(_, Instant)| {
                    until.saturating_duration_since(Instant::now())
                });
            let waited = ws.wait_and_process_once_with_timeout(
                |id| {
                    scan_event |= id.has_event_from(&lidar_guard);
                    missed |= id.has_missed_deadline(&lidar_guard);
                    requested |= id.has_event_from(&request_guard);
                    image_event |= camera_guard.as_ref().is_some_and(|g| id.has_event_from(g));
                    CallbackProgression::Continue
                },
                wake_in,
            );
            if let Err(e) = waited {
                // A signal interrupting the wait is expected; anything else is logged.
                if !signals.stop.load(Ordering::Relaxed) && !signals.reload.load(Ordering::Relaxed)
                {
                    eprintln!("oneshotd: WaitSet: {e:?}");
                }
            }
            if signals.stop.load(Ordering::Relaxed) {
                break 'attach;
            }
            if requested {
                let _ = request.try_wait(|_| {});
                fl.request();
            }
            // Images first: one sent just before its scan is then held when the scan is
            // handled.
            if let Some(c) = camera
                && (image_event || scan_event)
            {
                receive_images(c, &mut fl, image_event);
            }
            // A scan waiting for its image: now with it, or LiDAR only once the wait is
            // over or a newer scan came.
            if let Some((sample, until)) = pending.take() {
                if scan_event
                    || fl.has_image_for(sample.payload().stamp_ns)
                    || Instant::now() >= until
                {
                    handle_scan(&mut fl, sample.payload());
                    last_status = Instant::now();
                } else {
                    pending = Some((sample, until));
                }
            }
            if scan_event {
                if let Err(e) = lidar.drain_events() {
                    eprintln!("oneshotd: {e}");
                }
                match lidar.receive_latest() {
                    Ok(Some((sample, _skipped))) => {
                        if wait > Duration::ZERO && fl.may_get_image_for(sample.payload().stamp_ns)
                        {
                            pending = Some((sample, Instant::now() + wait));
                        } else {
                            handle_scan(&mut fl, sample.payload());
                            last_status = Instant::now();
                        }
                    }
                    Ok(None) => {}
                    Err(e) => {
                        fl.set_error(oneshot::frames::error_code::TRANSPORT, format_args!("{e}"));
                        eprintln!("oneshotd: {e}");
                    }
                }
            } else if missed {
                // No scan within the deadline: say so, and clean up after a driver that
                // may have died (its node's shared memory).
                if let Err(e) = fl.sensor_timeout(timeout) {
                    eprintln!("oneshotd: publishing status: {e}");
                }
                transport::cleanup_dead_nodes(node);
                last_status = Instant::now();
            }
            if let Some(every) = watchdog_every
                && last_watchdog.elapsed() >= every
            {
                notify(&[NotifyState::Watchdog]);
                last_watchdog = Instant::now();
            }
            if last_status.elapsed() >= Duration::from_millis(cfg.status.period_ms) {
                if let Err(e) = fl.publish_status() {
                    eprintln!("oneshotd: publishing status: {e}");
                }
                last_status = Instant::now();
            }
            if signals.reload.swap(false, Ordering::Relaxed) {
                if let Some((sample, _)) = pending.take() {
                    handle_scan(&mut fl, sample.payload());
                }
                reopen_with = reload(&args, &mut cfg, &mut fl, &signals.stop);
                wait = camera_wait(&cfg);
                if signals.stop.load(Ordering::Relaxed) {
                    break 'attach;
                }
                if reopen_with.is_some() || cfg.sensor_timeout() != timeout {
                    continue 'attach;
                }
            }
        }
    }

    eprintln!("oneshotd: stopping");
    fl.set_state(DaemonState::Stopping, "stopping");
    if let Err(e) = fl.publish_status() {
        eprintln!("oneshotd: publishing status: {e}");
    }
    notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    drop(fl);
    drop(ws);
    drop(inputs);
    Ok(())
}
