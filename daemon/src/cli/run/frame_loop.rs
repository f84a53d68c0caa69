//! The per-frame path of `oneshot run`: one scan frame in shared memory → validated
//! points → localizer → pose and status frames out. Every buffer is allocated in
//! [`FrameLoop::new`] (and [`FrameLoop::set_camera`]); handling a frame allocates nothing
//! here (the allocation test in `daemon/tests/daemon_alloc.rs` includes this file and
//! counts).
//!
//! With a camera ([`FrameLoop::set_camera`]) the newest camera image is held in shared
//! memory (the received sample, no copy) once its header checks out against its
//! calibration ([`FrameLoop::handle_image`]); a bad image is refused with a status error
//! and dropped. A scan whose stamp is within the tolerance of the held image's is
//! localized with it: the pixels are converted into one RGB buffer allocated at start
//! (the library takes an `RgbImage`) and the segments in view use the fused model; every
//! other scan goes the LiDAR-only way.
//!
//! This file uses only the library, `oneshot_frames` and std, so that the daemon's
//! tests and benchmarks can include it (`#[path]`) and drive the real code; each of
//! them uses a part of it.
#![allow(dead_code)]

use oneshot::cloud::Point;
use oneshot::describe::fused::CameraFrame;
use oneshot::describe::patch::CameraModel;
use oneshot::frames::{
    ImageError, MessageBuf, ScanError, check_image, error_code, image_rgb, pose_frame,
    rejected_pose_frame, scan_points,
};
use oneshot::localizer::{LocalizationOutcome, Localizer, LocalizerError, OutcomeStatus};
use oneshot_frames::transport::{FramePublisher, FrameSample, TransportError, zeroed_frame};
use oneshot_frames::{CameraImageV1, DaemonState, LidarScanV1, PoseV1, SensorModelCode, StatusV1};
use std::fmt::Write as _;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Nanoseconds since the Unix epoch.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos().min(u128::from(u64::MAX)) as u64)
}

/// When to localize a scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Schedule {
    /// Every scan.
    EveryScan,
    /// Every scan while searching (at start and after a request) until a confident
    /// pose; then one scan per `period` (none when `None`).
    OnDemand {
        /// Time between localizations after a confident pose.
        period: Option<Duration>,
    },
}

/// What happened to one scan frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameResult {
    /// Localized; the pose status says how it went.
    Localized(OutcomeStatus),
    /// Not localized now (on-demand mode, nothing asked for).
    Skipped,
    /// Refused before localization.
    Rejected(ScanError),
    /// The localizer failed (its error is in the status message).
    Failed,
}

/// What the loop needs of a localizer: [`Localizer`] in the daemon; the allocation
/// test wraps it to count the library's share.
pub trait Localize {
    /// Localizes one scan, with the camera image taken with it when there is one.
    fn localize(
        &mut self,
        points: &[Point],
        camera: Option<&CameraFrame<'_>>,
    ) -> Result<LocalizationOutcome, LocalizerError>;
    /// Segments of the map.
    fn map_segments(&self) -> usize;
}

impl Localize for Localizer {
    fn localize(
        &mut self,
        points: &[Point],
        camera: Option<&CameraFrame<'_>>,
    ) -> Result<LocalizationOutcome, LocalizerError> {
        Localizer::localize_with_camera(self, points, camera)
    }
    fn map_segments(&self) -> usize {
        self.map().segments.len()
    }
}

/// The camera settings of the loop (`[camera]` of the configuration).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSetup {
    /// Largest |image stamp − scan stamp| of an image used with a scan, nanoseconds.
    pub max_offset_ns: u64,
    /// The calibrations, by the `calibration_id` of the images.
    pub calibrations: Vec<(u32, CameraModel)>,
}

impl CameraSetup {
    /// The index and model of calibration `id`.
    fn calibration(&self, id: u32) -> Option<(usize, &CameraModel)> {
        self.calibrations
            .iter()
            .enumerate()
            .find(|(_, (c, _))| *c == id)
            .map(|(i, (_, m))| (i, m))
    }
}

/// The camera state that outlives a re-creation of the services: settings, the RGB
/// buffer (sized for the largest calibration) and counters.
struct CameraState {
    setup: CameraSetup,
    /// The image handed to the library; its pixel buffer is reused for every image.
    rgb: image::RgbImage,
    /// Capacity of the pixel buffer, bytes.
    capacity: usize,
}

impl CameraState {
    fn new(setup: CameraSetup) -> Self {
        let capacity = setup
            .calibrations
            .iter()
            .map(|(_, m)| m.width as usize * m.height as usize * 3)
            .max()
            .unwrap_or(0);
        let rgb = image::RgbImage::from_raw(0, 0, Vec::with_capacity(capacity)).unwrap_or_default();
        Self {
            setup,
            rgb,
            capacity,
        }
    }

    /// Converts `image` into the RGB buffer (no allocation: the buffer keeps its
    /// capacity); returns the index of its calibration.
    fn convert(&mut self, image: &CameraImageV1) -> Result<usize, ImageError> {
        let Some((index, model)) = self.setup.calibration(image.calibration_id) else {
            return Err(ImageError::UnknownCalibration {
                sequence: image.sequence,
                id: image.calibration_id,
            });
        };
        check_image(image, Some((model.width, model.height)))?;
        let mut raw = std::mem::take(&mut self.rgb).into_raw();
        let converted = image_rgb(image, &mut raw);
        let (w, h) = if converted.is_ok() {
            (image.width, image.height)
        } else {
            raw.clear();
            (0, 0)
        };
        self.rgb = match image::RgbImage::from_raw(w, h, raw) {
            Some(img) => img,
            // Not reached: the length is w × h × 3 (or 0 × 0). Start over with a new buffer.
            None => image::RgbImage::from_raw(0, 0, Vec::with_capacity(self.capacity))
                .unwrap_or_default(),
        };
        converted.map(|()| index)
    }
}

/// The daemon's state between frames: localizer, buffers, counters, output publishers.
pub struct FrameLoop<L: Localize = Localizer> {
    /// Everything that outlives a re-creation of the services.
    core: Suspended<L>,
    points: Vec<Point>,
    /// The newest camera image whose header checked out (held in shared memory).
    image: Option<FrameSample<CameraImageV1>>,
    pose_pub: FramePublisher<PoseV1>,
    status_pub: FramePublisher<StatusV1>,
}

/// A [`FrameLoop`] without its publishers and point buffer (see [`FrameLoop::suspend`]).
pub struct Suspended<L: Localize = Localizer> {
    localizer: L,
    sensor: SensorModelCode,
    pose: PoseV1,
    status: StatusV1,
    error: MessageBuf,
    last_sequence: Option<u64>,
    schedule: Schedule,
    searching: bool,
    last_localization: Option<Instant>,
    /// The camera, when enabled and the map has fused descriptors.
    camera: Option<CameraState>,
    /// The status note of a localized scan (with the count of fused segments).
    note: MessageBuf,
}

impl<L: Localize> Suspended<L> {
    /// The loop again, with new publishers and a point buffer for `max_points` points.
    pub fn resume(
        self,
        max_points: usize,
        pose_pub: FramePublisher<PoseV1>,
        status_pub: FramePublisher<StatusV1>,
    ) -> FrameLoop<L> {
        FrameLoop {
            core: self,
            points: Vec::with_capacity(max_points),
            image: None,
            pose_pub,
            status_pub,
        }
    }
}

impl<L: Localize> FrameLoop<L> {
    /// A loop around `localizer` for scans of `sensor`, accepting at most `max_points`
    /// points per scan, publishing on `pose_pub` and `status_pub`.
    pub fn new(
        localizer: L,
        sensor: SensorModelCode,
        max_points: usize,
        schedule: Schedule,
        pose_pub: FramePublisher<PoseV1>,
        status_pub: FramePublisher<StatusV1>,
    ) -> Self {
        let mut status: StatusV1 = zeroed_frame();
        status.state = DaemonState::Ready as u32;
        status.map_segments = localizer.map_segments() as u64;
        Self {
            core: Suspended {
                localizer,
                sensor,
                pose: zeroed_frame(),
                status,
                error: MessageBuf::default(),
                last_sequence: None,
                schedule,
                searching: true,
                last_localization: None,
                camera: None,
                note: MessageBuf::default(),
            },
            points: Vec::with_capacity(max_points),
            image: None,
            pose_pub,
            status_pub,
        }
    }

    /// Uses camera images with `setup` (`None`: LiDAR only, images are dropped). The RGB
    /// buffer for the largest calibration is allocated here; a held image is dropped.
    pub fn set_camera(&mut self, setup: Option<CameraSetup>) {
        self.image = None;
        self.core.camera = setup.map(CameraState::new);
    }

    /// True when camera images are used.
    pub fn camera_enabled(&self) -> bool {
        self.core.camera.is_some()
    }

    /// True when the held image is within the tolerance of a scan stamped `stamp_ns`.
    pub fn has_image_for(&self, stamp_ns: u64) -> bool {
        match (&self.core.camera, &self.image) {
            (Some(cam), Some(s)) => {
                s.payload().stamp_ns.abs_diff(stamp_ns) <= cam.setup.max_offset_ns
            }
            _ => false,
        }
    }

    /// True when an image for a scan stamped `stamp_ns` may still come: camera images
    /// are used, and none is held or the held one is older than the scan and beyond the
    /// tolerance (a newer image than the scan means its own has passed).
    pub fn may_get_image_for(&self, stamp_ns: u64) -> bool {
        self.core.camera.is_some()
            && !self.has_image_for(stamp_ns)
            && self
                .image
                .as_ref()
                .is_none_or(|s| s.payload().stamp_ns < stamp_ns)
    }

    /// A camera image arrived: with a camera set and a header that fits its calibration
    /// (size, format, stride, data size) it is held for the next scans (`Ok(true)`),
    /// replacing the older one; a bad image is dropped with a status error naming what
    /// and the image's sequence (published) and the held one is dropped too, so that
    /// the next scans go LiDAR only. Without a camera set the image is dropped.
    pub fn handle_image(
        &mut self,
        sample: FrameSample<CameraImageV1>,
    ) -> Result<bool, TransportError> {
        let Some(cam) = &self.core.camera else {
            return Ok(false);
        };
        let image = sample.payload();
        let size = cam
            .setup
            .calibration(image.calibration_id)
            .map(|(_, m)| (m.width, m.height));
        match check_image(image, size) {
            Ok(()) => {
                // The older sample is released after the new one is in place.
                self.image = Some(sample);
                Ok(true)
            }
            Err(e) => {
                drop(sample);
                self.image = None;
                self.set_error(e.code(), format_args!("rejected {e}"));
                self.publish_status()?;
                Ok(false)
            }
        }
    }

    /// Takes the loop apart for new output services (a reload that changed `[service]`
    /// or `[buffers]`): its publishers and point buffer are dropped, everything else
    /// (localizer, counters, last pose, error, schedule state) is kept for
    /// [`Suspended::resume`].
    pub fn suspend(self) -> Suspended<L> {
        // The held camera image goes with the ports (its subscriber is re-created).
        drop(self.image);
        self.core
    }

    /// The localizer.
    pub fn localizer(&self) -> &L {
        &self.core.localizer
    }

    /// Publishes the last pose frame again.
    pub fn republish_pose(&mut self) -> Result<usize, TransportError> {
        self.pose_pub.publish_copy(&self.core.pose)
    }

    /// The last pose frame.
    pub fn pose(&self) -> &PoseV1 {
        &self.core.pose
    }

    /// The current status frame (counters, state, message).
    pub fn status(&self) -> &StatusV1 {
        &self.core.status
    }

    /// Replaces the localizer (a reloaded map), the sensor and the schedule; returns the
    /// old localizer. The next scans search again (as at boot).
    pub fn replace_localizer(
        &mut self,
        localizer: L,
        sensor: SensorModelCode,
        schedule: Schedule,
    ) -> L {
        self.core.status.map_segments = localizer.map_segments() as u64;
        self.core.sensor = sensor;
        self.core.schedule = schedule;
        self.core.searching = true;
        std::mem::replace(&mut self.core.localizer, localizer)
    }

    /// A localization request: search again until a confident pose.
    pub fn request(&mut self) {
        self.core.searching = true;
    }

    fn wants_localization(&self, now: Instant) -> bool {
        match self.core.schedule {
            Schedule::EveryScan => true,
            Schedule::OnDemand { period } => {
                self.core.searching
                    || period.is_some_and(|p| {
                        self.core
                            .last_localization
                            .is_none_or(|t| now.duration_since(t) >= p)
                    })
            }
        }
    }

    /// Records an error: code and message (formatted into a fixed buffer) stay in the
    /// status until the next error.
    pub fn set_error(&mut self, code: u32, message: std::fmt::Arguments<'_>) {
        self.core.status.last_error_code = code;
        self.core.error.clear();
        let _ = self.core.error.write_fmt(message);
        self.core.status.set_message(self.core.error.as_str());
    }

    /// Forgets the recorded error if it is of kind `code` (e.g. a reload that now worked).
    pub fn clear_error(&mut self, code: u32) {
        if self.core.status.last_error_code == code {
            self.core.status.last_error_code = error_code::NONE;
            self.core.error.clear();
        }
    }

    /// Sets the state; with no error recorded, `note` becomes the message.
    pub fn set_state(&mut self, state: DaemonState, note: &str) {
        self.core.status.state = state as u32;
        if self.core.status.last_error_code == error_code::NONE {
            self.core.status.set_message(note);
        }
    }

    /// Publishes the status frame (stamped now).
    pub fn publish_status(&mut self) -> Result<usize, TransportError> {
        self.core.status.stamp_ns = now_ns();
        self.status_pub.publish_copy(&self.core.status)
    }

    /// Handles one scan frame: validates it, localizes it when the schedule says so,
    /// publishes the pose (a `Rejected` pose for a refused scan) and the status.
    pub fn handle_scan(
        &mut self,
        scan: &LidarScanV1,
        now: Instant,
    ) -> Result<FrameResult, TransportError> {
        self.core.status.scans_received += 1;
        if let Some(last) = self.core.last_sequence
            && scan.sequence > last + 1
        {
            self.core.status.scans_dropped += scan.sequence - last - 1;
        }
        self.core.last_sequence = Some(scan.sequence);
        self.core.status.state = DaemonState::Localizing as u32;

        let wanted = self.wants_localization(now);
        let points = match scan_points(scan, self.core.sensor, &mut self.points) {
            Ok(p) => p,
            Err(e) => {
                self.core.status.scans_rejected += 1;
                self.set_error(e.code(), format_args!("rejected {e}"));
                rejected_pose_frame(scan.sequence, scan.stamp_ns, now_ns(), &mut self.core.pose);
                self.pose_pub.publish_copy(&self.core.pose)?;
                self.publish_status()?;
                return Ok(FrameResult::Rejected(e));
            }
        };
        if !wanted {
            if self.core.status.last_error_code == error_code::NONE {
                self.core
                    .status
                    .set_message("waiting for a localization request");
            }
            self.core.status.state = DaemonState::Ready as u32;
            self.publish_status()?;
            return Ok(FrameResult::Skipped);
        }
        // The held camera image, when its stamp is within the tolerance of the scan's.
        let mut image_error = None;
        let calibration = match (&mut self.core.camera, &self.image) {
            (Some(cam), Some(sample))
                if sample.payload().stamp_ns.abs_diff(scan.stamp_ns) <= cam.setup.max_offset_ns =>
            {
                match cam.convert(sample.payload()) {
                    Ok(i) => Some(i),
                    Err(e) => {
                        image_error = Some(e);
                        None
                    }
                }
            }
            _ => None,
        };
        let frame = match (calibration, &self.core.camera) {
            (Some(i), Some(cam)) => Some(CameraFrame {
                image: &cam.rgb,
                camera: &cam.setup.calibrations[i].1,
            }),
            _ => None,
        };
        let localized = self.core.localizer.localize(points, frame.as_ref());
        if let Some(e) = image_error {
            self.image = None;
            self.set_error(e.code(), format_args!("rejected {e}"));
        }
        let result = match localized {
            Ok(outcome) => {
                self.core.last_localization = Some(now);
                if outcome.status == OutcomeStatus::Localized {
                    self.core.status.scans_localized += 1;
                    self.core.searching = false;
                }
                pose_frame(
                    &outcome,
                    scan.sequence,
                    scan.stamp_ns,
                    now_ns(),
                    &mut self.core.pose,
                );
                self.pose_pub.publish_copy(&self.core.pose)?;
                if self.core.status.last_error_code == error_code::NONE {
                    if outcome.fused_segments > 0 {
                        self.core.note.clear();
                        let _ = write!(
                            self.core.note,
                            "{}, fused {} of {} segments",
                            outcome.status_str(),
                            outcome.fused_segments,
                            outcome.segments
                        );
                        self.core.status.set_message(self.core.note.as_str());
                    } else {
                        self.core.status.set_message(outcome.status_str());
                    }
                }
                FrameResult::Localized(outcome.status)
            }
            Err(e) => {
                self.set_error(
                    error_code::LOCALIZER,
                    format_args!("scan {}: localizer: {e}", scan.sequence),
                );
                FrameResult::Failed
            }
        };
        self.publish_status()?;
        Ok(result)
    }

    /// No scan within the sensor timeout: state and status say so.
    pub fn sensor_timeout(&mut self, timeout: Duration) -> Result<usize, TransportError> {
        self.core.status.state = DaemonState::SensorTimeout as u32;
        self.set_error(
            error_code::SENSOR_TIMEOUT,
            format_args!("sensor timeout: no scan for {} ms", timeout.as_millis()),
        );
        self.publish_status()
    }
}
