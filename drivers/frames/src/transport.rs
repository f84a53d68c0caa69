//! The iceoryx2 plumbing shared by `oneshotd` and every Rust driver.
//!
//! - [`create_node`] makes a node with iceoryx2's own SIGINT/SIGTERM handling disabled
//!   (the process owns its signals, e.g. with `signal-hook`) and removes the stale
//!   shared-memory resources of dead nodes (a killed driver leaves them behind).
//! - [`service_name`] joins the configured prefix and a [`crate::service`] name;
//!   [`event_name`] is its paired event service (`<service>/event`).
//! - [`FramePublisher`] publishes a frame by loaning shared memory and writing it in place
//!   (a 3 MB scan is never built on the stack), then notifies the event service.
//! - [`FrameSubscriber`] receives the newest frame (latest wins: safe overflow drops the
//!   oldest) and exposes its [`Listener`] for a [`WaitSet`] attachment with a deadline;
//!   the deadline is the sensor timeout.
//!
//! Buffer sizes come from [`ServiceOptions`] (the daemon's configuration). They size the
//! shared memory: each publisher reserves
//! `max_subscribers * (subscriber_buffer + subscriber_max_borrowed) + history + max_loaned`
//! payloads. Both sides should use the same options; the first one to open a service
//! creates it with its options, later ones only check that theirs fit.

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::node::CleanupState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::{CameraImageV1, DriverStatusV1, LidarScanV1, PoseV1, StatusV1};

/// The iceoryx2 service flavour used everywhere: inter-process, shared memory;
/// [`crate::pooled::Service`], which is `ipc::Service` (and talks to processes using it)
/// with the per-sample reference counts in a static pool instead of on the heap, so a
/// publish allocates nothing. Ports and samples stay on the thread that made them.
pub type Ipc = crate::pooled::Service;

/// A received frame, borrowed from shared memory until dropped.
pub type FrameSample<T> = Sample<Ipc, T, ()>;

/// Default service prefix.
pub const DEFAULT_PREFIX: &str = "oneshot";

/// Errors of the transport; each names the service (or node) it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A node or service name is not valid for iceoryx2.
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    InvalidName {
        /// The name.
        name: String,
        /// Why.
        reason: String,
    },
    /// The node could not be created.
    #[error("creating iceoryx2 node {node:?}")]
    Node {
        /// Node name.
        node: String,
        /// Cause.
        #[source]
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// A publish-subscribe service could not be opened or created (e.g. incompatible
    /// payload type or limits).
    #[error("opening publish-subscribe service {service:?}")]
    OpenService {
        /// Full service name.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    },
    /// The paired event service could not be opened or created.
    #[error("opening event service {service:?}")]
    OpenEvent {
        /// Full service name.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::service::builder::event::EventOpenOrCreateError,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("creating the {port} of {service:?}: {reason}")]
    Port {
        /// Full service name.
        service: String,
        /// Which port.
        port: &'static str,
        /// Cause, as iceoryx2 reports it.
        reason: String,
    },
    /// No sample could be loaned (all in flight).
    #[error("loaning a sample on {service:?}")]
    Loan {
        /// Service, relative to the prefix.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::port::LoanError,
    },
    /// Sending failed.
    #[error("sending on {service:?}")]
    Send {
        /// Service, relative to the prefix.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::port::SendError,
    },
    /// Notifying the event service failed.
    #[error("notifying {service:?}/event")]
    Notify {
        /// Service, relative to the prefix.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::port::notifier::NotifierNotifyError,
    },
    /// Receiving failed.
    #[error("receiving on {service:?}")]
    Receive {
        /// Service, relative to the prefix.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
    /// Waiting on the event listener failed.
    #[error("waiting on {service:?}/event")]
    Wait {
        /// Service, relative to the prefix.
        service: String,
        /// Cause.
        #[source]
        source: iceoryx2::port::listener::ListenerWaitError,
    },
    /// A WaitSet could not be created.
    #[error("creating a WaitSet")]
    WaitSet(#[source] iceoryx2::waitset::WaitSetCreateError),
}

/// A frame type of the contract.
///
/// # Safety
/// The type is `#[repr(C)]`, contains only integers, floats and arrays of them, so every
/// bit pattern is a valid value. [`FramePublisher::publish`] hands out the loaned shared
/// memory (kernel-zeroed when mapped, then holding earlier frames) as `&mut Self`
/// without initialising it first: the writer sets every field it publishes.
pub unsafe trait Frame: Debug + ZeroCopySend + 'static {}

// SAFETY: plain numeric fields and arrays of them only (see lib.rs).
unsafe impl Frame for LidarScanV1 {}
// SAFETY: as above.
unsafe impl Frame for CameraImageV1 {}
// SAFETY: as above.
unsafe impl Frame for PoseV1 {}
// SAFETY: as above.
unsafe impl Frame for StatusV1 {}
// SAFETY: as above.
unsafe impl Frame for DriverStatusV1 {}

/// An all-zero small frame (pose, status), a starting value to fill in. Sound for every
/// [`Frame`]; do not use it for the large scan and image types (they belong in shared
/// memory, see [`FramePublisher::publish`]).
pub fn zeroed_frame<T: Frame + Copy>() -> T {
    // SAFETY: `T: Frame`: the all-zero bit pattern is a valid value.
    unsafe { core::mem::zeroed() }
}

/// Limits of one publish-subscribe service and its ports. They size shared memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceOptions {
    /// Publishers at once (e.g. a new driver while the old one's node is being cleaned).
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Samples queued per subscriber; with safe overflow the oldest is dropped.
    pub subscriber_buffer: usize,
    /// Samples a subscriber may hold at once (the one being processed, and the next).
    pub subscriber_max_borrowed: usize,
    /// Samples delivered to a late subscriber (0: none).
    pub history: usize,
    /// Samples a publisher may loan at once.
    pub max_loaned: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
}

impl Default for ServiceOptions {
    /// Tight limits for sensor frames: latest wins, ~7 frames of shared memory per publisher.
    fn default() -> Self {
        Self {
            max_publishers: 2,
            max_subscribers: 2,
            subscriber_buffer: 1,
            subscriber_max_borrowed: 2,
            history: 0,
            max_loaned: 1,
            max_nodes: 8,
        }
    }
}

impl ServiceOptions {
    /// Options for small daemon outputs (pose, status): more subscribers, a history of one
    /// so that a late subscriber sees the newest value.
    pub fn outputs() -> Self {
        Self {
            max_publishers: 1,
            max_subscribers: 8,
            subscriber_buffer: 4,
            subscriber_max_borrowed: 2,
            history: 1,
            max_loaned: 2,
            max_nodes: 16,
        }
    }

    /// Options for a driver's status service: like [`Self::outputs`], with room for a
    /// few instances of one driver (told apart by `sensor_id`) and a restarted one.
    pub fn driver_status() -> Self {
        Self {
            max_publishers: 4,
            ..Self::outputs()
        }
    }
}

/// `prefix` and `service` joined by one `/` (a trailing `/` of the prefix is ignored):
/// `service_name("oneshot/", service::LIDAR_POINTS) == "oneshot/lidar/points"`.
pub fn service_name(prefix: &str, service: &str) -> String {
    let prefix = prefix.trim_end_matches('/');
    if prefix.is_empty() {
        service.to_string()
    } else {
        format!("{prefix}/{service}")
    }
}

/// The event service paired with a publish-subscribe service.
pub fn event_name(service_name: &str) -> String {
    format!("{service_name}{}", crate::service::EVENT_SUFFIX)
}

fn iox_service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::InvalidName {
        name: name.to_string(),
        reason: e.to_string(),
    })
}

/// Creates an inter-process node named `name` with iceoryx2's signal handling disabled,
/// then removes the stale resources of dead nodes (see [`cleanup_dead_nodes`]).
/// iceoryx2's log level is set from `IOX2_LOG_LEVEL`, default `Error` (its warning about
/// the missing `iceoryx2.toml` is noise: the defaults are what oneshot uses).
pub fn create_node(name: &str) -> Result<(Node<Ipc>, CleanupState), TransportError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| TransportError::InvalidName {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|source| TransportError::Node {
            node: name.to_string(),
            source,
        })?;
    let cleaned = cleanup_dead_nodes(&node);
    Ok((node, cleaned))
}

/// Removes the shared memory and files of nodes whose process died (e.g. a driver
/// killed with SIGKILL) and disconnects them from their services. Nodes of other users
/// are skipped and counted in `failed_cleanups`.
pub fn cleanup_dead_nodes(node: &Node<Ipc>) -> CleanupState {
    node.try_cleanup_dead_nodes()
}

/// A WaitSet with iceoryx2's signal handling disabled.
pub fn waitset() -> Result<WaitSet<Ipc>, TransportError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(TransportError::WaitSet)
}

fn open_pubsub<T: Frame>(
    node: &Node<Ipc>,
    name: &str,
    opts: &ServiceOptions,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    TransportError,
> {
    node.service_builder(&iox_service_name(name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .max_publishers(opts.max_publishers)
        .max_subscribers(opts.max_subscribers)
        .subscriber_max_buffer_size(opts.subscriber_buffer)
        .subscriber_max_borrowed_samples(opts.subscriber_max_borrowed)
        .history_size(opts.history)
        .max_nodes(opts.max_nodes)
        .open_or_create()
        .map_err(|source| TransportError::OpenService {
            service: name.to_string(),
            source,
        })
}

fn open_event(
    node: &Node<Ipc>,
    name: &str,
    opts: &ServiceOptions,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, TransportError> {
    let event = event_name(name);
    node.service_builder(&iox_service_name(&event)?)
        .event()
        .max_notifiers(opts.max_publishers.max(2))
        .max_listeners(opts.max_subscribers.max(2))
        .max_nodes(opts.max_nodes)
        .open_or_create()
        .map_err(|source| TransportError::OpenEvent {
            service: event,
            source,
        })
}

fn port_error(service: &str, port: &'static str, e: impl Debug) -> TransportError {
    TransportError::Port {
        service: service.to_string(),
        port,
        reason: format!("{e:?}"),
    }
}

/// Publishes frames of type `T` on `{prefix}/{service}` and notifies `{...}/event` after
/// each send.
pub struct FramePublisher<T: Frame> {
    service: String,
    name: String,
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
}

impl<T: Frame> Debug for FramePublisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("FramePublisher")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Frame> FramePublisher<T> {
    /// Opens (or creates) `{prefix}/{service}` and its event service and makes a publisher
    /// and a notifier. `service` is one of [`crate::service`] (or
    /// [`crate::service::driver_status`]).
    pub fn new(
        node: &Node<Ipc>,
        prefix: &str,
        service: &str,
        opts: &ServiceOptions,
    ) -> Result<Self, TransportError> {
        let name = service_name(prefix, service);
        let pubsub = open_pubsub::<T>(node, &name, opts)?;
        let publisher = pubsub
            .publisher_builder()
            .max_loaned_samples(opts.max_loaned)
            .create()
            .map_err(|e| port_error(&name, "publisher", e))?;
        let notifier = open_event(node, &name, opts)?
            .notifier_builder()
            .create()
            .map_err(|e| port_error(&name, "notifier", e))?;
        Ok(Self {
            service: service.to_string(),
            name,
            publisher,
            notifier,
        })
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Loans a sample, lets `fill` write the frame in place, sends it and notifies.
    /// `fill` sees the loaned memory as it is (an earlier frame or zeros): it must set
    /// every field that readers use. Returns the number of subscribers reached.
    pub fn publish<F: FnOnce(&mut T)>(&self, fill: F) -> Result<usize, TransportError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|source| TransportError::Loan {
                service: self.service.clone(),
                source,
            })?;
        // SAFETY: `T: Frame`: every bit pattern of the shared memory is a valid `T`.
        let mut sample = unsafe { sample.assume_init() };
        fill(sample.payload_mut());
        let reached = sample.send().map_err(|source| TransportError::Send {
            service: self.service.clone(),
            source,
        })?;
        self.notifier
            .notify()
            .map_err(|source| TransportError::Notify {
                service: self.service.clone(),
                source,
            })?;
        Ok(reached)
    }

    /// Publishes a copy of a small frame (pose, status).
    pub fn publish_copy(&self, value: &T) -> Result<usize, TransportError>
    where
        T: Copy,
    {
        self.publish(|slot| *slot = *value)
    }
}

/// Receives frames of type `T` from `{prefix}/{service}` and listens on its event service.
pub struct FrameSubscriber<T: Frame> {
    service: String,
    name: String,
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
}

impl<T: Frame> Debug for FrameSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("FrameSubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Frame> FrameSubscriber<T> {
    /// Opens (or creates) `{prefix}/{service}` and its event service and makes a
    /// subscriber (buffer `opts.subscriber_buffer`) and a listener.
    pub fn new(
        node: &Node<Ipc>,
        prefix: &str,
        service: &str,
        opts: &ServiceOptions,
    ) -> Result<Self, TransportError> {
        let name = service_name(prefix, service);
        let pubsub = open_pubsub::<T>(node, &name, opts)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(opts.subscriber_buffer)
            .create()
            .map_err(|e| port_error(&name, "subscriber", e))?;
        let listener = open_event(node, &name, opts)?
            .listener_builder()
            .create()
            .map_err(|e| port_error(&name, "listener", e))?;
        Ok(Self {
            service: service.to_string(),
            name,
            subscriber,
            listener,
        })
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The listener of the paired event service, to attach to a [`WaitSet`]
    /// (`attach_deadline(sub.listener(), sensor_timeout)`). After a wake-up call
    /// [`Self::drain_events`] so that the WaitSet does not wake again at once.
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// Consumes pending notifications without blocking; returns how many there were.
    pub fn drain_events(&self) -> Result<u64, TransportError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|source| TransportError::Wait {
                service: self.service.clone(),
                source,
            })
    }

    /// Blocks until a notification arrives or `timeout` passes (for clients without a
    /// WaitSet); consumes the notifications. Returns whether any arrived.
    pub fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map(|n| n > 0)
            .map_err(|source| TransportError::Wait {
                service: self.service.clone(),
                source,
            })
    }

    /// The oldest queued frame (in order, nothing dropped); `None` if nothing is queued.
    pub fn receive(&self) -> Result<Option<FrameSample<T>>, TransportError> {
        self.subscriber
            .receive()
            .map_err(|source| TransportError::Receive {
                service: self.service.clone(),
                source,
            })
    }

    /// The newest queued frame, dropping older ones (latest wins), with the number of
    /// frames skipped; `None` if nothing is queued.
    pub fn receive_latest(&self) -> Result<Option<(FrameSample<T>, u32)>, TransportError> {
        let mut latest: Option<FrameSample<T>> = None;
        let mut skipped = 0u32;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    if latest.replace(sample).is_some() {
                        skipped += 1;
                    }
                }
                Ok(None) => break,
                Err(source) => {
                    if latest.is_some() {
                        break;
                    }
                    return Err(TransportError::Receive {
                        service: self.service.clone(),
                        source,
                    });
                }
            }
        }
        Ok(latest.map(|s| (s, skipped)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LidarPointV1, SensorModelCode, layout, service};

    fn unique_prefix(tag: &str) -> String {
        format!("oneshot-test-{tag}-{}", std::process::id())
    }

    #[test]
    fn names_join_prefix_and_service() {
        assert_eq!(
            service_name("oneshot/", service::LIDAR_POINTS),
            "oneshot/lidar/points"
        );
        assert_eq!(
            service_name("robot7/oneshot", service::LOCALIZATION_POSE),
            "robot7/oneshot/localization/pose"
        );
        assert_eq!(
            event_name("oneshot/lidar/points"),
            "oneshot/lidar/points/event"
        );
    }

    #[test]
    fn publishes_and_receives_a_scan_in_process() {
        let prefix = unique_prefix("scan");
        let (node, _) = create_node("transport-test").expect("node");
        let opts = ServiceOptions::default();
        let sub = FrameSubscriber::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
            .expect("subscriber");
        let publ = FramePublisher::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
            .expect("publisher");
        assert_eq!(publ.name(), format!("{prefix}/lidar/points"));
        assert!(sub.receive_latest().expect("receive").is_none());

        for seq in [7u64, 8, 9] {
            let reached = publ
                .publish(|scan| {
                    scan.sequence = seq;
                    scan.stamp_ns = 1_000 + seq;
                    scan.sensor_id = 3;
                    scan.sensor_model = SensorModelCode::Vlp16 as u32;
                    scan.point_count = 2;
                    scan.rings = 16;
                    scan.columns = 1800;
                    scan.layout = layout::RING_COLUMN;
                    scan.reserved = 0;
                    scan.points[0] = LidarPointV1 {
                        x: 1.5,
                        y: -2.0,
                        z: 0.25,
                        intensity: seq as f32,
                        ring: 4,
                        column: 100,
                        time_offset_ns: 0,
                    };
                    scan.points[1] = LidarPointV1 {
                        x: 10.0,
                        ..Default::default()
                    };
                })
                .expect("publish");
            assert_eq!(reached, 1);
        }
        // The event arrived, and latest wins: only sequence 9 is delivered.
        assert!(sub.wait(Duration::from_millis(500)).expect("wait"));
        let (sample, _skipped) = sub.receive_latest().expect("receive").expect("a scan");
        let scan = sample.payload();
        assert_eq!(scan.sequence, 9);
        assert_eq!(scan.stamp_ns, 1_009);
        assert_eq!(scan.point_count, 2);
        assert_eq!(scan.points[0].x, 1.5);
        assert_eq!(scan.points[0].intensity, 9.0);
        assert_eq!(scan.points[0].ring, 4);
        assert_eq!(scan.points[1].x, 10.0);
        drop(sample);
        assert!(sub.receive_latest().expect("receive").is_none());
        assert!(!sub.wait(Duration::from_millis(10)).expect("wait"));
    }

    #[test]
    fn talks_to_plain_ipc_service_processes_both_ways() {
        // A node of iceoryx2's own ipc::Service (what C, C++ and Python drivers use)
        // opens the same services and exchanges frames with ours.
        let prefix = unique_prefix("interop");
        let (node, _) = create_node("transport-interop").expect("node");
        let plain = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("ipc node");
        let opts = ServiceOptions::outputs();
        let name = service_name(&prefix, service::LOCALIZATION_POSE);
        let plain_service = plain
            .service_builder(&iox_service_name(&name).expect("name"))
            .publish_subscribe::<PoseV1>()
            .enable_safe_overflow(true)
            .max_publishers(opts.max_publishers + 1)
            .max_subscribers(opts.max_subscribers)
            .subscriber_max_buffer_size(opts.subscriber_buffer)
            .subscriber_max_borrowed_samples(opts.subscriber_max_borrowed)
            .history_size(opts.history)
            .max_nodes(opts.max_nodes)
            .open_or_create()
            .expect("ipc service");
        let plain_sub = plain_service
            .subscriber_builder()
            .buffer_size(opts.subscriber_buffer)
            .create()
            .expect("ipc subscriber");
        let plain_pub = plain_service
            .publisher_builder()
            .create()
            .expect("ipc publisher");
        let ours = FramePublisher::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &opts)
            .expect("our publisher");
        let our_sub =
            FrameSubscriber::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &opts)
                .expect("our subscriber");

        let mut pose: PoseV1 = zeroed_frame();
        pose.source_sequence = 1234;
        pose.confidence = 0.75;
        assert_eq!(ours.publish_copy(&pose).expect("publish"), 2);
        let got = plain_sub.receive().expect("receive").expect("a pose");
        assert_eq!(got.payload().source_sequence, 1234);
        assert_eq!(got.payload().confidence, 0.75);
        drop(got);
        assert!(our_sub.receive().expect("receive").is_some());

        pose.source_sequence = 5678;
        assert_eq!(plain_pub.send_copy(pose).expect("send"), 2);
        let got = our_sub.receive().expect("receive").expect("a pose");
        assert_eq!(got.payload().source_sequence, 5678);
    }

    #[test]
    fn waitset_deadline_fires_without_frames_and_wakes_on_publish() {
        use iceoryx2::prelude::CallbackProgression;
        let prefix = unique_prefix("ws");
        let (node, _) = create_node("transport-ws-test").expect("node");
        let opts = ServiceOptions::outputs();
        let sub = FrameSubscriber::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &opts)
            .expect("subscriber");
        let publ = FramePublisher::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &opts)
            .expect("publisher");
        let ws = waitset().expect("waitset");
        let guard = ws
            .attach_deadline(sub.listener(), Duration::from_millis(30))
            .expect("attach");
        let mut missed = 0;
        let mut events = 0;
        ws.wait_and_process_once(|id| {
            if id.has_missed_deadline(&guard) {
                missed += 1;
            }
            if id.has_event_from(&guard) {
                events += 1;
            }
            CallbackProgression::Continue
        })
        .expect("wait");
        assert_eq!((missed, events), (1, 0));

        let mut pose: PoseV1 = zeroed_frame();
        pose.source_sequence = 42;
        publ.publish_copy(&pose).expect("publish");
        ws.wait_and_process_once(|id| {
            if id.has_missed_deadline(&guard) {
                missed += 1;
            }
            if id.has_event_from(&guard) {
                events += 1;
            }
            CallbackProgression::Continue
        })
        .expect("wait");
        assert_eq!((missed, events), (1, 1));
        assert_eq!(sub.drain_events().expect("drain"), 1);
        let (sample, _) = sub.receive_latest().expect("receive").expect("pose");
        assert_eq!(sample.payload().source_sequence, 42);
    }
}
