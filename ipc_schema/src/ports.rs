//! The one way every RoDyMan process opens its iceoryx2 node, services and ports.
//!
//! iceoryx2 refuses to connect processes that ask for different service settings (history, buffer
//! sizes, port counts), so the settings must not be chosen at each call site: they are fixed here,
//! once per payload type ([`Message::QOS`]), and every process opens services through
//! [`publisher`] and [`subscriber`]. [`open_node`] first removes what crashed processes left behind
//! in `/dev/shm` and `/tmp/iceoryx2`, so a run after a `SIGKILL` or a power cut starts cleanly
//! without anyone deleting files by hand.
//!
//! Real-time use (DESIGN.md section 3): create the node and every port before the loop starts,
//! then only [`Publisher::loan_uninit`], `send()` and [`Subscriber::receive`] (polled, never
//! waited on) inside it. [`IpcError`] values of the hot-path operations ([`IpcError::Loan`],
//! [`IpcError::Send`], [`IpcError::Receive`]) hold no heap data.
//!
//! Allocation (measured by `ipc_schema/tests/hot_path.rs`): receiving allocates nothing. Every
//! loan allocates one small heap block inside iceoryx2 0.10 (the loaned sample's state lives in an
//! `Rc`), freed on send; `send_copy` loans too. A loop that must not touch the heap at all
//! publishes from a non-RT thread fed by a lock-free queue, as rt_control's 1 kHz loop does
//! (`rt_control::node::run_publisher`). Creating nodes and ports needs more
//! than 256 KiB of stack.
//!
//! # Writing large payloads in place
//!
//! An [`RgbdFrame`] is about 6.1 MB: building one on the stack overflows a default 8 MB thread
//! stack in debug builds and costs a 6 MB copy in any build. Loan the sample in shared memory and
//! initialise it there. A camera image goes in through [`crate::frame::loan_frame`], which writes
//! every byte once with streaming stores (no zeroing first, caches left to the hot path):
//!
//! ```no_run
//! use ipc_schema::frame::{loan_frame, FrameImage};
//! use ipc_schema::{ports, service, RgbdFrame};
//! # fn main() -> Result<(), ipc_schema::ports::IpcError> {
//! let node = ports::open_node("camera")?;
//! let publisher = ports::publisher::<RgbdFrame>(&node, service::RGBD_FRAME)?;
//! let (rgb, depth) = (vec![255u8; 640 * 480 * 3], vec![800u16; 640 * 480]);
//! let image = FrameImage {
//!     width: 640,
//!     height: 480,
//!     intrinsics: [525.0, 525.0, 319.5, 239.5],
//!     rgb: &rgb,
//!     depth_mm: Some(&depth),
//! };
//! let sample = loan_frame(&publisher, &image, 0, ipc_schema::monotonic_ns())?;
//! sample.send().map_err(ports::IpcError::Send)?;
//! # Ok(())
//! # }
//! ```
//!
//! Other payloads: [`loan_default`] zero-initialises the sample in place (placement default, no
//! stack copy) and sets `version`; fill the fields through `payload_mut()` and send. For a frame
//! that zeroing alone writes 6 MB (about 0.3 to 1 ms). Small payloads can use
//! `publisher.send_copy(value)` instead.

use core::fmt;
use core::fmt::Debug;

use iceoryx2::node::{NodeCreationFailure, NodeListFailure, NodeView};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::ServiceDetailsError;

use crate::{
    CanFrameMsg, DoughState, EStop, FaultReport, PlanStatus, RgbdFrame, RobotState, RtCommand,
    RtStats, ToolPath, SCHEMA_VERSION,
};

/// The iceoryx2 node of a RoDyMan process (inter-process shared memory).
pub type IpcNode = Node<ipc::Service>;
/// A publisher of payload `T`.
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
/// A subscriber of payload `T`.
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>;
/// A received sample of `T` (a read-only view into shared memory).
pub type Received<T> = Sample<ipc::Service, T, ()>;
/// A loaned, initialised sample of `T`, ready to be filled and sent.
pub type Loaned<T> = SampleMut<ipc::Service, T, ()>;

/// Settings of one service. Every process opening the service must use the same values, which is
/// why they are attached to the payload type ([`Message::QOS`]) and not chosen by callers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber receives on connection (0: only new ones).
    pub history_size: usize,
    /// Samples a subscriber queues before the oldest is overwritten (or delivery fails).
    pub subscriber_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Publishers the service admits at once.
    pub max_publishers: usize,
    /// Subscribers the service admits at once.
    pub max_subscribers: usize,
    /// Nodes (processes) that may have the service open at once.
    pub max_nodes: usize,
    /// A full subscriber buffer drops its oldest sample (true) instead of refusing the new one.
    pub safe_overflow: bool,
    /// Samples a publisher may have loaned at once.
    pub publisher_max_loans: usize,
}

/// A payload that travels on a RoDyMan service, with the settings of that service.
pub trait Message: Debug + ZeroCopySend + PlacementDefault + 'static {
    /// Service settings shared by all processes.
    const QOS: Qos;
    /// Writes [`SCHEMA_VERSION`] into the payload's `version` field (no-op for unversioned
    /// payloads such as [`CanFrameMsg`]).
    fn stamp_version(&mut self);
}

macro_rules! versioned_message {
    ($($t:ty => $qos:expr;)+) => {$(
        impl Message for $t {
            const QOS: Qos = $qos;
            fn stamp_version(&mut self) {
                self.version = SCHEMA_VERSION;
            }
        }
    )+};
}

versioned_message! {
    // Frames are big: few in flight. A late perception waits for the next frame (33 ms) rather
    // than reading an old one from history. One camera per service.
    RgbdFrame => Qos { history_size: 0, subscriber_buffer_size: 2, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 4, max_nodes: 8, safe_overflow: true, publisher_max_loans: 2 };
    // The last state is what the planner needs when it (re)starts; it checks the timestamp.
    DoughState => Qos { history_size: 1, subscriber_buffer_size: 4, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 8, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    // Deep enough for the planner's look-ahead (16 chunks = 4 s at 1 kHz). No history: a restarted
    // rt_control must never track a chunk of an old path. An overflow drops the oldest chunk, which
    // rt_control sees as a gap (stale ToolPath fault) rather than blocking the planner.
    ToolPath => Qos { history_size: 0, subscriber_buffer_size: 16, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 4, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    PlanStatus => Qos { history_size: 1, subscriber_buffer_size: 8, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 8, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    // 1 kHz, latest wins: a small buffer whose oldest entry is overwritten, drained with
    // `receive_latest`. History 1 gives a late subscriber the current state at once.
    RobotState => Qos { history_size: 1, subscriber_buffer_size: 2, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 8, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    RtStats => Qos { history_size: 1, subscriber_buffer_size: 8, subscriber_max_borrowed_samples: 2,
        max_publishers: 1, max_subscribers: 8, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    // Faults must not be lost to a slow reader: a deep buffer, and the last ones for late joiners.
    FaultReport => Qos { history_size: 4, subscriber_buffer_size: 32, subscriber_max_borrowed_samples: 2,
        max_publishers: 2, max_subscribers: 8, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    // Anyone may stop the robot; an e-stop of an earlier run must not stop this one (no history).
    EStop => Qos { history_size: 0, subscriber_buffer_size: 8, subscriber_max_borrowed_samples: 2,
        max_publishers: 8, max_subscribers: 4, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
    RtCommand => Qos { history_size: 0, subscriber_buffer_size: 8, subscriber_max_borrowed_samples: 2,
        max_publishers: 4, max_subscribers: 4, max_nodes: 16, safe_overflow: true, publisher_max_loans: 2 };
}

impl Message for CanFrameMsg {
    // A bus has several senders (the master and each drive endpoint) and each reader drains it
    // once per 1 ms cycle: 128 frames cover several CSP axes with their SYNC, PDOs and EMCYs.
    const QOS: Qos = Qos {
        history_size: 0,
        subscriber_buffer_size: 128,
        subscriber_max_borrowed_samples: 4,
        max_publishers: 16,
        max_subscribers: 16,
        max_nodes: 16,
        safe_overflow: true,
        publisher_max_loans: 4,
    };
    fn stamp_version(&mut self) {}
}

/// Service name of the shared-memory CAN stand-in bus `bus` (e.g. `can0`).
pub fn can_bus_service(bus: &str) -> String {
    format!("{}{bus}", crate::service::CAN_BUS_PREFIX)
}

/// What went wrong while talking to iceoryx2.
#[derive(Debug)]
pub enum IpcError {
    /// The node name is not a valid iceoryx2 node name (too long or bad characters).
    InvalidNodeName(String),
    /// The service name is not a valid iceoryx2 service name (empty, too long, bad characters).
    InvalidServiceName(String),
    /// The node could not be created (shared memory or `/tmp/iceoryx2` not writable, ...).
    NodeCreation(NodeCreationFailure),
    /// Nodes could not be listed while looking for dead ones.
    NodeList(NodeListFailure),
    /// The service could not be opened or created: different payload type or settings (a
    /// process built from another schema), too many nodes, or no permission.
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        cause: PublishSubscribeOpenOrCreateError,
    },
    /// The publisher could not be created (e.g. the service's publisher slots are taken).
    Publisher {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        cause: PublisherCreateError,
    },
    /// The subscriber could not be created (e.g. the service's subscriber slots are taken).
    Subscriber {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        cause: SubscriberCreateError,
    },
    /// The service's files could not be read while checking whether it exists.
    ServiceQuery {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        cause: ServiceDetailsError,
    },
    /// No sample could be loaned (all loaned or the data segment is full).
    Loan(LoanError),
    /// A sample could not be delivered.
    Send(SendError),
    /// Receiving failed (too many samples borrowed, broken connection).
    Receive(ReceiveError),
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::InvalidNodeName(n) => write!(f, "invalid iceoryx2 node name `{n}`"),
            IpcError::InvalidServiceName(n) => write!(f, "invalid iceoryx2 service name `{n}`"),
            IpcError::NodeCreation(e) => write!(f, "cannot create iceoryx2 node: {e:?}"),
            IpcError::NodeList(e) => write!(f, "cannot list iceoryx2 nodes: {e:?}"),
            IpcError::Service { service, cause } => {
                write!(f, "cannot open service `{service}`: {cause:?}")
            }
            IpcError::Publisher { service, cause } => {
                write!(f, "cannot create a publisher on `{service}`: {cause:?}")
            }
            IpcError::Subscriber { service, cause } => {
                write!(f, "cannot create a subscriber on `{service}`: {cause:?}")
            }
            IpcError::ServiceQuery { service, cause } => {
                write!(f, "cannot look up service `{service}`: {cause:?}")
            }
            IpcError::Loan(e) => write!(f, "cannot loan a sample: {e:?}"),
            IpcError::Send(e) => write!(f, "cannot send a sample: {e:?}"),
            IpcError::Receive(e) => write!(f, "cannot receive a sample: {e:?}"),
        }
    }
}

impl std::error::Error for IpcError {}

/// What [`cleanup_dead_nodes`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed: u64,
    /// Dead nodes that could not be removed (no permission, or another process is removing them).
    pub failed: u64,
}

/// Removes the stale resources (node files, ports, shared memory) of every node whose process is
/// gone, in every service. Called by [`open_node`]; safe to call while other processes run: only
/// nodes whose owner is dead are touched.
pub fn cleanup_dead_nodes() -> Result<CleanupReport, IpcError> {
    quiet_logging();
    let mut report = CleanupReport::default();
    IpcNode::list(Config::global_config(), |state| {
        if let NodeState::Dead(dead) = state {
            match dead.try_remove_stale_resources() {
                Ok(()) => report.removed += 1,
                Err(_) => report.failed += 1,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(IpcError::NodeList)?;
    Ok(report)
}

/// Process ids of the nodes whose process died without cleaning up (for diagnostics and tests).
pub fn dead_node_pids() -> Result<Vec<i32>, IpcError> {
    quiet_logging();
    let mut pids = Vec::new();
    IpcNode::list(Config::global_config(), |state| {
        if let NodeState::Dead(dead) = &state {
            if let Some(details) = dead.details() {
                pids.push(details.process_id().value());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(IpcError::NodeList)?;
    Ok(pids)
}

/// Opens the iceoryx2 node of this process after removing the resources of dead nodes.
///
/// Signals are left alone ([`SignalHandlingMode::Disabled`]): Ctrl-C and `SIGTERM` keep their
/// usual meaning, and whatever a killed process leaves behind is removed by the next
/// `open_node`. Use [`open_node_with`] to let iceoryx2 catch termination requests instead.
pub fn open_node(name: &str) -> Result<IpcNode, IpcError> {
    open_node_with(name, SignalHandlingMode::Disabled)
}

/// iceoryx2 warns on every start that no config file exists (the defaults are what RoDyMan
/// uses) and logs each stale-resource removal: keep stderr for errors unless `IOX2_LOG_LEVEL` asks
/// for more.
fn quiet_logging() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

/// [`open_node`] with a chosen signal handling mode.
pub fn open_node_with(name: &str, signals: SignalHandlingMode) -> Result<IpcNode, IpcError> {
    let node_name = NodeName::new(name).map_err(|_| IpcError::InvalidNodeName(name.to_owned()))?;
    cleanup_dead_nodes()?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(IpcError::NodeCreation)
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|_| IpcError::InvalidServiceName(name.to_owned()))
}

fn open_service<T: Debug + ZeroCopySend + 'static>(
    node: &IpcNode,
    name: &str,
    qos: &Qos,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    IpcError,
> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(qos.history_size)
        .subscriber_max_buffer_size(qos.subscriber_buffer_size)
        .subscriber_max_borrowed_samples(qos.subscriber_max_borrowed_samples)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .enable_safe_overflow(qos.safe_overflow)
        .open_or_create()
        .map_err(|cause| IpcError::Service {
            service: name.to_owned(),
            cause,
        })
}

/// A publisher of `T` on `service` with the settings of `T` ([`Message::QOS`]).
pub fn publisher<T: Message>(node: &IpcNode, service: &str) -> Result<Publisher<T>, IpcError> {
    publisher_with::<T>(node, service, &T::QOS)
}

/// A subscriber of `T` on `service` with the settings of `T` ([`Message::QOS`]).
pub fn subscriber<T: Message>(node: &IpcNode, service: &str) -> Result<Subscriber<T>, IpcError> {
    subscriber_with::<T>(node, service, &T::QOS)
}

/// A publisher of any zero-copy type with explicit settings (benchmarks, tests, acknowledgements).
/// RoDyMan payloads go through [`publisher`] so that all processes agree.
pub fn publisher_with<T: Debug + ZeroCopySend + 'static>(
    node: &IpcNode,
    service: &str,
    qos: &Qos,
) -> Result<Publisher<T>, IpcError> {
    open_service::<T>(node, service, qos)?
        .publisher_builder()
        .max_loaned_samples(qos.publisher_max_loans)
        .create()
        .map_err(|cause| IpcError::Publisher {
            service: service.to_owned(),
            cause,
        })
}

/// A subscriber of any zero-copy type with explicit settings; see [`publisher_with`].
pub fn subscriber_with<T: Debug + ZeroCopySend + 'static>(
    node: &IpcNode,
    service: &str,
    qos: &Qos,
) -> Result<Subscriber<T>, IpcError> {
    open_service::<T>(node, service, qos)?
        .subscriber_builder()
        .buffer_size(qos.subscriber_buffer_size)
        .create()
        .map_err(|cause| IpcError::Subscriber {
            service: service.to_owned(),
            cause,
        })
}

/// Loans a sample in shared memory and initialises it there: every field zero (placement
/// default, no stack copy whatever the payload size) and `version` set to [`SCHEMA_VERSION`].
pub fn loan_default<T: Message>(publisher: &Publisher<T>) -> Result<Loaned<T>, IpcError> {
    let mut sample = publisher.loan_uninit().map_err(IpcError::Loan)?;
    // SAFETY: `payload_mut()` points to memory of the data segment that is aligned and sized for
    // `T` and not yet initialised; `placement_default` writes every field of `T` through that
    // pointer without reading it.
    unsafe { T::placement_default(sample.payload_mut().as_mut_ptr()) };
    // SAFETY: every field was initialised just above.
    let mut sample = unsafe { sample.assume_init() };
    sample.payload_mut().stamp_version();
    Ok(sample)
}

/// Drains `subscriber` and returns the newest sample, if any arrived since the last call
/// (latest-wins reading of state streams such as [`RobotState`]). Allocation-free.
pub fn receive_latest<T: Debug + ZeroCopySend>(
    subscriber: &Subscriber<T>,
) -> Result<Option<Received<T>>, IpcError> {
    let mut latest = None;
    // Each older sample is released (dropped) as soon as a newer one is in hand, so at most two
    // are borrowed at once.
    while let Some(sample) = subscriber.receive().map_err(IpcError::Receive)? {
        latest = Some(sample);
    }
    Ok(latest)
}

/// Whether a publish-subscribe service of that name exists (any payload type). A bad name is an
/// error, not `false`.
pub fn service_exists(service: &str) -> Result<bool, IpcError> {
    let name = service_name(service)?;
    quiet_logging();
    ipc::Service::does_exist(
        &name,
        Config::global_config(),
        MessagingPattern::PublishSubscribe,
    )
    .map_err(|cause| IpcError::ServiceQuery {
        service: service.to_owned(),
        cause,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique(tag: &str) -> String {
        format!("rodyman/unit/{}/{tag}", std::process::id())
    }

    #[test]
    fn a_bad_node_name_is_refused_with_the_name() {
        let long = "n".repeat(10_000);
        let err = open_node(&long).unwrap_err();
        assert!(matches!(err, IpcError::InvalidNodeName(_)), "{err}");
        assert!(err.to_string().contains("invalid iceoryx2 node name"));
    }

    #[test]
    fn a_bad_service_name_is_refused_with_the_name() {
        let node = open_node("unit_bad_service").unwrap();
        let err = publisher::<RobotState>(&node, "").unwrap_err();
        assert!(matches!(err, IpcError::InvalidServiceName(_)), "{err}");
        let long = "s".repeat(10_000);
        assert!(matches!(
            subscriber::<RobotState>(&node, &long).unwrap_err(),
            IpcError::InvalidServiceName(_)
        ));
        assert!(service_exists("").is_err());
    }

    #[test]
    fn a_service_opened_with_another_payload_type_is_refused_naming_the_service() {
        let node = open_node("unit_type_mismatch").unwrap();
        let name = unique("type_mismatch");
        let _state = publisher::<RobotState>(&node, &name).unwrap();
        let err = subscriber::<RtStats>(&node, &name).unwrap_err();
        assert!(matches!(err, IpcError::Service { .. }), "{err}");
        assert!(err.to_string().contains(&name), "{err}");
    }

    #[test]
    fn a_second_publisher_beyond_the_service_limit_is_refused() {
        let node = open_node("unit_two_publishers").unwrap();
        let name = unique("two_publishers");
        let _first = publisher::<RobotState>(&node, &name).unwrap();
        let err = publisher::<RobotState>(&node, &name).unwrap_err();
        assert!(matches!(err, IpcError::Publisher { .. }), "{err}");
    }

    #[test]
    fn loaned_frames_are_zeroed_and_versioned_and_arrive_in_order() {
        let node = open_node("unit_loan_default").unwrap();
        let name = unique("loan_default");
        let subscriber = subscriber::<RgbdFrame>(&node, &name).unwrap();
        let publisher = publisher::<RgbdFrame>(&node, &name).unwrap();
        for seq in 1..=3u64 {
            let mut sample = loan_default(&publisher).unwrap();
            let frame = sample.payload_mut();
            assert_eq!(frame.version, SCHEMA_VERSION);
            assert!(frame.rgb.iter().all(|&b| b == 0) && frame.depth_mm.iter().all(|&d| d == 0));
            frame.seq = seq;
            frame.rgb[frame.rgb.len() - 1] = seq as u8;
            sample.send().unwrap();
            let got = subscriber.receive().unwrap().expect("a frame was sent");
            assert_eq!(got.payload().seq, seq);
            assert_eq!(got.payload().rgb[got.payload().rgb.len() - 1], seq as u8);
        }
        assert!(service_exists(&name).unwrap());
        drop((subscriber, publisher));
        assert!(
            !service_exists(&name).unwrap(),
            "the last port closing removes the service"
        );
    }

    #[test]
    fn receive_latest_returns_only_the_newest_state() {
        let node = open_node("unit_latest").unwrap();
        let name = unique("latest");
        let subscriber = subscriber::<RobotState>(&node, &name).unwrap();
        let publisher = publisher::<RobotState>(&node, &name).unwrap();
        assert!(receive_latest(&subscriber).unwrap().is_none());
        for cycle in 0..5u64 {
            let mut sample = loan_default(&publisher).unwrap();
            sample.payload_mut().cycle = cycle;
            sample.send().unwrap();
        }
        let latest = receive_latest(&subscriber)
            .unwrap()
            .expect("states were sent");
        assert_eq!(latest.payload().cycle, 4);
        drop(latest);
        assert!(receive_latest(&subscriber).unwrap().is_none());
    }

    #[test]
    fn can_bus_services_share_the_prefix() {
        assert_eq!(can_bus_service("can1"), "rodyman/canbus/can1");
    }
}
