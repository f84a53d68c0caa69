//! What every driver binary shares: SIGTERM/SIGINT handling, the output (publish through
//! `oneshot_frames::transport`, or `--dump` JSON lines), pacing a replay, periodic
//! counter logs, and the common `[output]` configuration.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use oneshot_frames::transport::{self, FramePublisher, Ipc, ServiceOptions, TransportError};
use oneshot_frames::{
    CAMERA_MAX_BYTES, CameraImageV1, DRIVER_KINDS, DriverState, DriverStatusV1, LidarScanV1,
    service, write_text,
};
use serde::{Deserialize, Serialize};

use crate::counters::Counters;
use crate::frame::ScanFrame;

/// The `[output]` section every driver's configuration has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// Service prefix; the same as the daemon's.
    pub prefix: String,
    /// `sensor_id` (LiDAR) or `camera_id` written into every frame.
    pub sensor_id: u32,
    /// `calibration_id` of camera images.
    pub calibration_id: u32,
    /// Also publish (or dump) rotations that are not whole (the first and last of a
    /// capture, rotations with lost packets). Off: they are counted as dropped.
    pub emit_partial: bool,
    /// Seconds between counter lines in the log (0 = only at exit).
    pub log_every_s: f64,
    /// Seconds between attempts to re-open a service after a publish failed (the daemon
    /// restarted or died).
    pub reopen_interval_s: f64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            prefix: transport::DEFAULT_PREFIX.to_string(),
            sensor_id: 0,
            calibration_id: 0,
            emit_partial: false,
            log_every_s: 10.0,
            reopen_interval_s: 1.0,
        }
    }
}

/// Installs SIGTERM and SIGINT handlers that set the returned flag.
pub fn stop_flag() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop))?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))?;
    Ok(stop)
}

/// True once SIGTERM or SIGINT arrived.
pub fn stopped(stop: &AtomicBool) -> bool {
    stop.load(Ordering::Relaxed)
}

/// Now, nanoseconds since the Unix epoch.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// A publisher that re-opens its service after a failure.
struct Reopening<T: transport::Frame> {
    service: String,
    publisher: Option<FramePublisher<T>>,
    last_attempt: Option<Instant>,
}

impl<T: transport::Frame> Reopening<T> {
    fn new(service: impl Into<String>) -> Self {
        Reopening {
            service: service.into(),
            publisher: None,
            last_attempt: None,
        }
    }
}

/// Where frames go.
pub enum Sink {
    /// One JSON line per frame on stdout.
    Dump,
    /// iceoryx2 services.
    Publish(Box<Publisher>),
}

/// The iceoryx2 side of a driver.
pub struct Publisher {
    node: iceoryx2::node::Node<Ipc>,
    prefix: String,
    opts: ServiceOptions,
    reopen: Duration,
    lidar: Reopening<LidarScanV1>,
    camera: Reopening<CameraImageV1>,
    warned: bool,
    driver: String,
    sensor_id: u32,
    started_ns: u64,
    status: Reopening<DriverStatusV1>,
    status_warned: bool,
    last_status: Option<Instant>,
}

impl Publisher {
    /// Creates the node `node_name` (dead nodes' resources are removed). The driver's
    /// status goes to `drivers/<driver>/status`, `<driver>` being `node_name` without its
    /// `oneshot-` prefix.
    pub fn new(node_name: &str, out: &OutputConfig) -> Result<Publisher, TransportError> {
        let (node, cleaned) = transport::create_node(node_name)?;
        if cleaned.cleanups > 0 {
            eprintln!(
                "{node_name}: removed the resources of {} dead node(s)",
                cleaned.cleanups
            );
        }
        Ok(Publisher {
            node,
            prefix: out.prefix.clone(),
            opts: ServiceOptions::default(),
            reopen: Duration::from_secs_f64(out.reopen_interval_s.clamp(0.01, 3600.0)),
            lidar: Reopening::new(service::LIDAR_POINTS),
            camera: Reopening::new(service::CAMERA_IMAGE),
            warned: false,
            driver: driver_name(node_name).to_string(),
            sensor_id: out.sensor_id,
            started_ns: now_ns(),
            status: Reopening::new(service::driver_status(driver_name(node_name))),
            status_warned: false,
            last_status: None,
        })
    }

    /// The state the status reports while running.
    fn running_state(&self) -> DriverState {
        let failed = |open: bool, tried: bool| !open && tried;
        if failed(
            self.lidar.publisher.is_some(),
            self.lidar.last_attempt.is_some(),
        ) || failed(
            self.camera.publisher.is_some(),
            self.camera.last_attempt.is_some(),
        ) {
            DriverState::Reopening
        } else {
            DriverState::Running
        }
    }

    /// Publishes the driver status now.
    fn publish_status(&mut self, c: &Counters, state: DriverState) -> bool {
        self.last_status = Some(Instant::now());
        let (driver, sensor_id, started_ns) = (&self.driver, self.sensor_id, self.started_ns);
        Publisher::publish(
            &self.node,
            &self.prefix,
            &ServiceOptions::driver_status(),
            self.reopen,
            &mut self.status_warned,
            &mut self.status,
            |s| fill_status(s, driver, sensor_id, started_ns, c, state),
        )
    }

    fn publish<T: transport::Frame>(
        node: &iceoryx2::node::Node<Ipc>,
        prefix: &str,
        opts: &ServiceOptions,
        reopen: Duration,
        warned: &mut bool,
        slot: &mut Reopening<T>,
        fill: impl FnOnce(&mut T),
    ) -> bool {
        if slot.publisher.is_none() {
            if slot.last_attempt.is_some_and(|t| t.elapsed() < reopen) {
                return false;
            }
            slot.last_attempt = Some(Instant::now());
            transport::cleanup_dead_nodes(node);
            match FramePublisher::<T>::new(node, prefix, &slot.service, opts) {
                Ok(p) => {
                    eprintln!("publishing on {}", p.name());
                    *warned = false;
                    slot.publisher = Some(p);
                }
                Err(e) => {
                    if !*warned {
                        eprintln!("warning: cannot open {}: {e}; retrying", slot.service);
                        *warned = true;
                    }
                    return false;
                }
            }
        }
        let Some(p) = slot.publisher.as_ref() else {
            return false;
        };
        match p.publish(fill) {
            Ok(_) => true,
            Err(e) => {
                eprintln!(
                    "warning: publishing on {} failed: {e}; re-opening the service",
                    p.name()
                );
                slot.publisher = None;
                slot.last_attempt = None;
                false
            }
        }
    }
}

/// `oneshot-velodyne` → `velodyne`.
fn driver_name(node_name: &str) -> &str {
    node_name.strip_prefix("oneshot-").unwrap_or(node_name)
}

/// Writes the status of a driver into `s` (every field).
pub fn fill_status(
    s: &mut DriverStatusV1,
    driver: &str,
    sensor_id: u32,
    started_ns: u64,
    c: &Counters,
    state: DriverState,
) {
    s.stamp_ns = now_ns();
    s.started_ns = started_ns;
    s.packets = c.packets;
    s.frames = c.frames;
    s.dropped = c.dropped;
    s.malformed = c.malformed;
    s.skipped = c.skipped;
    s.sensor_id = sensor_id;
    s.state = state as u32;
    write_text(&mut s.driver, driver);
    s.kind_count = 0;
    s.reserved = 0;
    s.kind_counts = [0; DRIVER_KINDS];
    for name in s.kind_names.iter_mut() {
        name.fill(0);
    }
    for (i, (kind, n)) in c.by_kind.iter().take(DRIVER_KINDS).enumerate() {
        s.kind_counts[i] = *n;
        write_text(&mut s.kind_names[i], kind);
        s.kind_count += 1;
    }
    write_text(&mut s.last_warning, &c.last_warning);
}

/// Seconds between status publications while a driver runs.
pub const STATUS_PERIOD: Duration = Duration::from_secs(1);

/// How long a driver stays after its final status (see [`Sink::status_stopped`]).
pub const STATUS_LINGER: Duration = Duration::from_millis(50);

impl Sink {
    /// Publishes the driver status (`drivers/<driver>/status`) when [`STATUS_PERIOD`] has
    /// passed since the last one; with `--dump`, nothing.
    pub fn status_tick(&mut self, c: &Counters) {
        if let Sink::Publish(p) = self
            && p.last_status.is_none_or(|t| t.elapsed() >= STATUS_PERIOD)
        {
            let state = p.running_state();
            p.publish_status(c, state);
        }
    }

    /// Publishes the final status (`Stopped`), then waits [`STATUS_LINGER`]: the samples
    /// of an iceoryx2 publisher are gone once its process exits, so a subscriber woken
    /// by the final status needs a moment to take it.
    pub fn status_stopped(&mut self, c: &Counters) {
        if let Sink::Publish(p) = self
            && p.publish_status(c, DriverState::Stopped)
        {
            std::thread::sleep(STATUS_LINGER);
        }
    }

    /// `--dump` or publishing.
    pub fn new(dump: bool, node_name: &str, out: &OutputConfig) -> Result<Sink, TransportError> {
        if dump {
            Ok(Sink::Dump)
        } else {
            let mut p = Publisher::new(node_name, out)?;
            p.publish_status(&Counters::default(), DriverState::Starting);
            Ok(Sink::Publish(Box::new(p)))
        }
    }

    /// Sends (or dumps) a scan unless it is partial and partial frames are not wanted;
    /// counts it in `frames` or `dropped`. Returns true when it went out.
    pub fn scan(&mut self, f: &ScanFrame, out: &OutputConfig, c: &mut Counters) -> bool {
        if !f.complete && !out.emit_partial {
            c.dropped += 1;
            return false;
        }
        let seq = c.frames;
        let ok = match self {
            Sink::Dump => {
                let mut so = std::io::stdout().lock();
                writeln!(so, "{}", f.dump_line(seq))
                    .and_then(|_| so.flush())
                    .is_ok()
            }
            Sink::Publish(p) => {
                let p = &mut **p;
                Publisher::publish(
                    &p.node,
                    &p.prefix,
                    &p.opts,
                    p.reopen,
                    &mut p.warned,
                    &mut p.lidar,
                    |scan| f.write_into(seq, out.sensor_id, scan),
                )
            }
        };
        if ok {
            c.frames += 1;
        } else {
            c.dropped += 1;
        }
        ok
    }

    /// Sends (or dumps) an RGB8 image; counts it like [`Sink::scan`].
    pub fn image(
        &mut self,
        seq: u64,
        stamp_ns: u64,
        img: &image::RgbImage,
        out: &OutputConfig,
        c: &mut Counters,
    ) -> bool {
        let (w, h) = img.dimensions();
        let bytes = img.as_raw();
        if bytes.len() > CAMERA_MAX_BYTES {
            if c.malformed("image_too_large") {
                c.warn(format!(
                    "warning: image {w}x{h} exceeds {CAMERA_MAX_BYTES} bytes; skipped"
                ));
            }
            return false;
        }
        let ok = match self {
            Sink::Dump => {
                let line = serde_json::json!({
                    "frame": seq, "stamp_s": stamp_ns as f64 * 1e-9, "width": w, "height": h,
                    "bytes": bytes.len(),
                });
                let mut so = std::io::stdout().lock();
                writeln!(so, "{line}").and_then(|_| so.flush()).is_ok()
            }
            Sink::Publish(p) => {
                let p = &mut **p;
                Publisher::publish(
                    &p.node,
                    &p.prefix,
                    &p.opts,
                    p.reopen,
                    &mut p.warned,
                    &mut p.camera,
                    |m| {
                        // `bytes` is w × h × 3 long: `data_bytes` = stride × h.
                        m.set_header(&oneshot_frames::ImageHeader {
                            sequence: seq,
                            stamp_ns,
                            camera_id: out.sensor_id,
                            format: oneshot_frames::pixel_format::RGB8,
                            width: w,
                            height: h,
                            stride_bytes: w * 3,
                            calibration_id: out.calibration_id,
                        });
                        m.pixels[..bytes.len()].copy_from_slice(bytes);
                    },
                )
            }
        };
        if ok {
            c.frames += 1;
        } else {
            c.dropped += 1;
        }
        ok
    }
}

/// Paces a replay: frame or packet times (ns) are mapped onto the wall clock at `rate`
/// (1 = real time, 2 = twice as fast, 0 = as fast as possible).
pub struct Pacer {
    rate: f64,
    origin: Option<(u64, Instant)>,
}

impl Pacer {
    /// A pacer at `rate`.
    pub fn new(rate: f64) -> Pacer {
        Pacer { rate, origin: None }
    }

    /// Restarts the mapping (a looped replay starts over).
    pub fn reset(&mut self) {
        self.origin = None;
    }

    /// Sleeps until `t_ns` is due, in steps of at most 50 ms so that a stop request is
    /// seen; returns false when stopped.
    pub fn wait(&mut self, t_ns: u64, stop: &AtomicBool) -> bool {
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return !stopped(stop);
        }
        let (t0, start) = *self.origin.get_or_insert((t_ns, Instant::now()));
        let due = Duration::from_secs_f64(t_ns.saturating_sub(t0) as f64 * 1e-9 / self.rate);
        loop {
            if stopped(stop) {
                return false;
            }
            let el = start.elapsed();
            if el >= due {
                return true;
            }
            std::thread::sleep((due - el).min(Duration::from_millis(50)));
        }
    }
}

/// Logs the counters every `every_s` seconds.
pub struct CounterLog {
    name: &'static str,
    every: Option<Duration>,
    last: Instant,
}

impl CounterLog {
    /// For driver `name`.
    pub fn new(name: &'static str, every_s: f64) -> CounterLog {
        CounterLog {
            name,
            every: (every_s.is_finite() && every_s > 0.0).then(|| Duration::from_secs_f64(every_s)),
            last: Instant::now(),
        }
    }

    /// Logs when due, and publishes the driver status when due (about 1 Hz).
    pub fn tick(&mut self, c: &Counters, sink: &mut Sink) {
        sink.status_tick(c);
        if let Some(e) = self.every
            && self.last.elapsed() >= e
        {
            self.last = Instant::now();
            eprintln!("{}: {}", self.name, c.line());
        }
    }

    /// The final line, and the final (`Stopped`) status.
    pub fn last(&self, c: &Counters, sink: &mut Sink) {
        eprintln!("{}: stopped: {}", self.name, c.line());
        sink.status_stopped(c);
    }
}

/// Logs a warning the first time a kind of bad input is counted.
pub fn count_bad(c: &mut Counters, kind: &'static str, what: &dyn std::fmt::Display) {
    if c.malformed(kind) {
        c.warn(format!(
            "warning: {what} (kind {kind}: counted and skipped; further ones are only counted)"
        ));
    }
}

/// What a packet decoder did with one datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoded {
    /// Sensor data.
    Data,
    /// Recognised and skipped (position, IMU).
    Skipped,
}

/// A packet decoder with rotation/frame assembly (Velodyne, Ouster).
pub trait PacketDecoder {
    /// Decodes one UDP payload; closed frames go to `out`. A rejection gives its counter
    /// kind and a description.
    fn push(
        &mut self,
        payload: &[u8],
        host_ns: u64,
        out: &mut Vec<ScanFrame>,
    ) -> Result<Decoded, (&'static str, String)>;
    /// Closes the frame in progress.
    fn finish(&mut self) -> Option<ScanFrame>;
}

impl PacketDecoder for crate::velodyne::VelodyneAssembler {
    fn push(
        &mut self,
        payload: &[u8],
        host_ns: u64,
        out: &mut Vec<ScanFrame>,
    ) -> Result<Decoded, (&'static str, String)> {
        match crate::velodyne::VelodyneAssembler::push(self, payload, host_ns, out) {
            Ok(crate::velodyne::Pushed::Data(_)) => Ok(Decoded::Data),
            Ok(crate::velodyne::Pushed::Position) => Ok(Decoded::Skipped),
            Err(e) => Err((e.kind(), e.to_string())),
        }
    }
    fn finish(&mut self) -> Option<ScanFrame> {
        crate::velodyne::VelodyneAssembler::finish(self)
    }
}

impl PacketDecoder for crate::ouster::OusterAssembler {
    fn push(
        &mut self,
        payload: &[u8],
        host_ns: u64,
        out: &mut Vec<ScanFrame>,
    ) -> Result<Decoded, (&'static str, String)> {
        match crate::ouster::OusterAssembler::push(self, payload, host_ns, out) {
            Ok(crate::ouster::OusterPushed::Lidar { .. }) => Ok(Decoded::Data),
            Ok(crate::ouster::OusterPushed::Imu) => Ok(Decoded::Skipped),
            Err(e) => Err((e.kind(), e.to_string())),
        }
    }
    fn finish(&mut self) -> Option<ScanFrame> {
        crate::ouster::OusterAssembler::finish(self)
    }
}

/// Where packets come from (the `[source]` section of the packet drivers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PacketSourceConfig {
    /// UDP address to listen on when no pcap is given (empty: the driver's default,
    /// `0.0.0.0:2368` Velodyne, `0.0.0.0:7502` Ouster).
    pub udp_bind: String,
    /// Only datagrams to this destination port are decoded from a pcap (0 = all).
    pub pcap_port: u16,
    /// Replay rate of a pcap: 1 = real time, 0 = as fast as possible.
    pub rate: f64,
    /// Replay the pcap again and again.
    pub r#loop: bool,
    /// Kernel receive buffer of the UDP socket, bytes (0 = the system default). The
    /// kernel caps it at `net.core.rmem_max`; the effective size is logged.
    pub receive_buffer_bytes: usize,
}

impl Default for PacketSourceConfig {
    fn default() -> Self {
        PacketSourceConfig {
            udp_bind: String::new(),
            pcap_port: 0,
            rate: 1.0,
            r#loop: false,
            receive_buffer_bytes: 8 << 20,
        }
    }
}

impl PacketSourceConfig {
    /// Applies a packet driver's command-line overrides (`--rate`, `--loop`) and its
    /// default UDP address when the config leaves it empty.
    pub fn apply_cli(&mut self, rate: Option<f64>, looped: bool, default_udp_bind: &str) {
        if let Some(r) = rate {
            self.rate = r;
        }
        self.r#loop |= looped;
        if self.udp_bind.is_empty() {
            self.udp_bind = default_udp_bind.to_string();
        }
    }
}

/// Errors of the packet loop.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The UDP socket cannot be bound.
    #[error("cannot listen on UDP {addr}")]
    Bind {
        /// Address.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// Receiving failed.
    #[error("receiving on UDP {addr}")]
    Recv {
        /// Address.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// The pcap cannot be opened.
    #[error(transparent)]
    Pcap(#[from] crate::net::PcapError),
}

/// A UDP socket bound to `addr` with a receive buffer of `buffer_bytes` (0 = the system
/// default): a sensor sends 0.7–1.8k packets per second, and a larger buffer rides out
/// the moments the process is not scheduled without losing datagrams.
fn bind_udp(addr: &str, buffer_bytes: usize) -> Result<std::net::UdpSocket, SourceError> {
    let bind_err = |source| SourceError::Bind {
        addr: addr.to_string(),
        source,
    };
    let sa: std::net::SocketAddr = std::net::ToSocketAddrs::to_socket_addrs(addr)
        .map_err(bind_err)?
        .next()
        .ok_or_else(|| {
            bind_err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the address resolves to nothing",
            ))
        })?;
    let sock = socket2::Socket::new(
        socket2::Domain::for_address(sa),
        socket2::Type::DGRAM,
        Some(socket2::Protocol::UDP),
    )
    .map_err(bind_err)?;
    if buffer_bytes > 0 {
        // Capped by the kernel at net.core.rmem_max: not an error, the size is logged.
        let _ = sock.set_recv_buffer_size(buffer_bytes);
    }
    sock.bind(&sa.into()).map_err(bind_err)?;
    Ok(sock.into())
}

fn handle_payload(
    dec: &mut dyn PacketDecoder,
    payload: &[u8],
    host_ns: u64,
    frames: &mut Vec<ScanFrame>,
    sink: &mut Sink,
    out: &OutputConfig,
    c: &mut Counters,
) {
    c.packets += 1;
    match dec.push(payload, host_ns, frames) {
        Ok(Decoded::Data) => {}
        Ok(Decoded::Skipped) => c.skipped += 1,
        Err((kind, why)) => count_bad(c, kind, &why),
    }
    for f in frames.drain(..) {
        note_overflow(&f, c);
        sink.scan(&f, out, c);
    }
}

fn note_overflow(f: &ScanFrame, c: &mut Counters) {
    if f.overflow_points > 0 && c.malformed("points_over_capacity") {
        c.warn(format!(
            "warning: a frame had {} returns over the {} capacity; they were dropped",
            f.overflow_points,
            oneshot_frames::LIDAR_MAX_POINTS
        ));
    }
}

/// Runs a packet driver until the capture ends (without `loop`) or a stop signal:
/// packets from `pcap` (paced by their capture times) or from the UDP socket.
pub fn run_packets(
    name: &'static str,
    dec: &mut dyn PacketDecoder,
    pcap: Option<&std::path::Path>,
    src: &PacketSourceConfig,
    sink: &mut Sink,
    out: &OutputConfig,
    stop: &AtomicBool,
) -> Result<Counters, SourceError> {
    let mut c = Counters::default();
    let mut log = CounterLog::new(name, out.log_every_s);
    let mut frames = Vec::new();
    match pcap {
        Some(path) => {
            let mut pacer = Pacer::new(src.rate);
            'replay: loop {
                let mut pc = crate::net::PcapSource::open(path)?;
                while let Some(p) = pc.next_packet() {
                    let p = match p {
                        Ok(p) => p,
                        Err(e) => {
                            count_bad(&mut c, "corrupt_pcap", &e);
                            break;
                        }
                    };
                    if !pacer.wait(p.stamp_ns, stop) {
                        break 'replay;
                    }
                    match crate::net::udp_payload(pc.linktype(), &p.data) {
                        Ok(u) if src.pcap_port == 0 || u.dst_port == src.pcap_port => {
                            handle_payload(
                                dec,
                                u.payload,
                                p.stamp_ns,
                                &mut frames,
                                sink,
                                out,
                                &mut c,
                            )
                        }
                        Ok(_) => c.skipped += 1,
                        Err(crate::net::NetError::NotUdp) => c.skipped += 1,
                        Err(e) => {
                            c.packets += 1;
                            count_bad(&mut c, "bad_frame", &e);
                        }
                    }
                    log.tick(&c, sink);
                }
                if let Some(f) = dec.finish() {
                    note_overflow(&f, &mut c);
                    sink.scan(&f, out, &mut c);
                }
                if !src.r#loop || stopped(stop) {
                    break;
                }
                pacer.reset();
            }
        }
        None => {
            let sock = bind_udp(&src.udp_bind, src.receive_buffer_bytes)?;
            sock.set_read_timeout(Some(Duration::from_millis(100)))
                .map_err(|source| SourceError::Bind {
                    addr: src.udp_bind.clone(),
                    source,
                })?;
            let rcvbuf = socket2::SockRef::from(&sock)
                .recv_buffer_size()
                .unwrap_or(0);
            eprintln!(
                "{name}: listening on UDP {} (receive buffer {rcvbuf} bytes)",
                src.udp_bind
            );
            let mut buf = vec![0u8; 65_536];
            while !stopped(stop) {
                match sock.recv(&mut buf) {
                    Ok(n) => {
                        handle_payload(dec, &buf[..n], now_ns(), &mut frames, sink, out, &mut c)
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock
                                | std::io::ErrorKind::TimedOut
                                | std::io::ErrorKind::Interrupted
                        ) => {}
                    Err(source) => {
                        return Err(SourceError::Recv {
                            addr: src.udp_bind.clone(),
                            source,
                        });
                    }
                }
                log.tick(&c, sink);
            }
        }
    }
    log.last(&c, sink);
    Ok(c)
}
