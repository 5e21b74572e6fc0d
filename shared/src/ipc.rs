//! iceoryx2 plumbing shared by every omm process and bridge: the QoS of
//! `docs/abi.md` in one place, so that whichever side creates a
//! service creates it identically.
//!
//! * Each topic is a publish-subscribe service **plus an event service of
//!   the same name**; the publisher notifies after every send.
//! * QoS: history 1, subscriber buffer 1, safe overflow (newest wins), up to
//!   8 subscribers and 16 nodes; the command service has
//!   `max_publishers = 1` (one controller per robot). `open_or_create`
//!   accepts an existing service with *more* publishers, so [`Channel::open`]
//!   also checks the service's static configuration.
//! * Steady-state allocation (measured on 0.9.3): `send_copy`, `notify`,
//!   the `receive` loop, `try_wait_one` and [`Receiver::wait`] (a `ppoll`
//!   on the listener's file descriptor) allocate nothing. `timed_wait_*`
//!   allocates on every call in 0.9.3 and is never used here. The first send
//!   after a subscriber or listener connects allocates (connection set-up).
//! * Dead nodes (a `kill -9`'d peer) are cleaned when a node is created and
//!   explicitly by [`cleanup_dead_nodes`].
//! * Test isolation: `OMM_IOX_PREFIX` sets iceoryx2's file prefix.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use std::fmt;
use std::time::Duration;

/// The service variant used everywhere (inter-process).
pub type Ipc = ipc::Service;

/// The same inter-process service with thread-safe ports (the same shared
/// memory layout: its ports talk to [`Ipc`] ports), for the one subscriber
/// whose connections a second thread keeps up to date ([`KeptReceiver`]).
pub type IpcThreadsafe = ipc_threadsafe::Service;

/// Creates a node for thread-safe ports ([`IpcThreadsafe`]).
pub fn create_threadsafe_node(name: &str, cfg: &Config) -> Result<Node<IpcThreadsafe>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| other(format!("node name '{name}'"), e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcThreadsafe>()
        .map_err(|e| other(format!("creating node '{name}'"), e))
}

/// The clock of every `*_ns` ABI field; defined in [`crate::rt`] beside
/// [`crate::rt::Pacer`], re-exported here for the ports' users.
pub use crate::rt::monotonic_ns;
/// An iceoryx2 node (re-exported so that users of this module need no
/// direct iceoryx2 dependency).
pub use iceoryx2::prelude::Node;

type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Ipc>;

/// Environment variable selecting iceoryx2's file prefix (test isolation).
pub const PREFIX_ENV: &str = "OMM_IOX_PREFIX";

/// An IPC failure, naming the service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// Another process already publishes on a single-publisher service
    /// (for `omm/<robot>/command`: another controller owns the robot).
    PublisherLimit {
        /// Service name.
        service: String,
    },
    /// The service exists with a configuration incompatible with ABI v1.
    Incompatible {
        /// Service name.
        service: String,
        /// What differs.
        detail: String,
    },
    /// Any other iceoryx2 error.
    Other {
        /// What was being done.
        context: String,
        /// iceoryx2's error.
        detail: String,
    },
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::PublisherLimit { service } => write!(
                f,
                "{service}: another publisher already owns this service (max_publishers reached)"
            ),
            Self::Incompatible { service, detail } => write!(f, "{service}: {detail}"),
            Self::Other { context, detail } => write!(f, "{context}: {detail}"),
        }
    }
}

impl std::error::Error for IpcError {}

fn other(context: impl Into<String>, e: impl fmt::Debug) -> IpcError {
    IpcError::Other {
        context: context.into(),
        detail: format!("{e:?}"),
    }
}

/// Quiets iceoryx2's own logging unless `IOX2_LOG_LEVEL` asks for more.
/// Call once before any other IPC call.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// iceoryx2's configuration type (re-exported for users without a direct
/// iceoryx2 dependency).
pub type IoxConfig = Config;

/// The domain chosen with [`set_domain`] (`--domain NAME`).
static DOMAIN: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Longest domain name accepted by [`set_domain`].
pub const MAX_DOMAIN_LEN: usize = 32;

/// Checks a domain name: 1..=32 characters of `A-Z a-z 0-9 _ -`.
pub fn validate_domain(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_DOMAIN_LEN {
        return Err(format!(
            "'{name}' must be 1..={MAX_DOMAIN_LEN} characters long"
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(format!(
            "'{name}' contains '{c}': only A-Z, a-z, 0-9, '_' and '-' are allowed"
        ));
    }
    Ok(())
}

/// Selects the iceoryx2 domain of this process (`--domain NAME`): iceoryx2's
/// file prefix becomes `NAME` (as in iceoryx2's `domains` example), so the
/// services of different domains on one machine never meet. Overrides
/// `OMM_IOX_PREFIX`. Call before [`config`]; a second call is refused.
pub fn set_domain(name: &str) -> Result<(), String> {
    validate_domain(name)?;
    DOMAIN
        .set(name.to_string())
        .map_err(|_| "the domain is already set".to_string())
}

/// The domain (the iceoryx2 file prefix) this process uses: the one given
/// to [`set_domain`], else `OMM_IOX_PREFIX`, else None (iceoryx2's default).
pub fn domain() -> Option<String> {
    DOMAIN
        .get()
        .cloned()
        .or_else(|| std::env::var(PREFIX_ENV).ok())
}

/// iceoryx2's configuration: the built-in defaults (no config file is read),
/// with the prefix from [`set_domain`] (`--domain`) or, failing that,
/// `OMM_IOX_PREFIX` when set.
pub fn config() -> Result<Config, IpcError> {
    let mut c = Config::default();
    if let Some(d) = DOMAIN.get() {
        c.global.prefix = FileName::new(d.as_bytes())
            .map_err(|e| other(format!("--domain '{d}' is not a valid file prefix"), e))?;
    } else if let Ok(p) = std::env::var(PREFIX_ENV) {
        c.global.prefix = FileName::new(p.as_bytes())
            .map_err(|e| other(format!("{PREFIX_ENV}='{p}' is not a valid file prefix"), e))?;
    }
    Ok(c)
}

/// The robots that have omm services in this domain now: the `<robot>` of
/// every publish-subscribe service named `omm/<robot>/status` or
/// `omm/<robot>/state`, sorted, without duplicates.
pub fn list_robots(cfg: &Config) -> Result<Vec<String>, IpcError> {
    let mut robots = Vec::new();
    Ipc::list(cfg, |svc| {
        if let MessagingPattern::PublishSubscribe(_) = svc.static_details.messaging_pattern() {
            let name = svc.static_details.name().to_string();
            if let Some(rest) = name.strip_prefix("omm/") {
                for topic in ["/status", "/state"] {
                    if let Some(r) = rest.strip_suffix(topic) {
                        if !r.is_empty() && !r.contains('/') {
                            robots.push(r.to_string());
                        }
                    }
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| other("listing the iceoryx2 services", e))?;
    robots.sort();
    robots.dedup();
    Ok(robots)
}

/// Creates a node named `name` (signal handling stays with the process).
pub fn create_node(name: &str, cfg: &Config) -> Result<Node<Ipc>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| other(format!("node name '{name}'"), e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| other(format!("creating node '{name}'"), e))
}

/// Removes the stale resources of dead nodes (peers killed with `kill -9`).
/// Returns `(dead nodes found, cleaned)`.
pub fn cleanup_dead_nodes(cfg: &Config) -> (usize, usize) {
    let (mut dead, mut cleaned) = (0, 0);
    let _ = Node::<Ipc>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead += 1;
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    (dead, cleaned)
}

/// A topic: the publish-subscribe service and its event service of the same name.
pub struct Channel<T: fmt::Debug + ZeroCopySend + Copy + 'static> {
    name: String,
    ps: std::sync::Arc<PubSubFactory<T>>,
    ev: EventFactory,
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> fmt::Debug for Channel<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Channel").field("name", &self.name).finish()
    }
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> Channel<T> {
    /// Opens or creates `name` with the omm QoS and `max_publishers`.
    pub fn open(node: &Node<Ipc>, name: &str, max_publishers: usize) -> Result<Self, IpcError> {
        use crate::abi::qos;
        Self::open_with(
            node,
            name,
            max_publishers,
            qos::HISTORY_SIZE,
            qos::SUBSCRIBER_BUFFER,
        )
    }

    /// Opens or creates `omm/<robot>/trajectory` with its own QoS
    /// (max_publishers = 1, history 0, subscriber buffer 16).
    pub fn open_trajectory(node: &Node<Ipc>, name: &str) -> Result<Self, IpcError> {
        use crate::abi::qos;
        Self::open_with(
            node,
            name,
            qos::TRAJECTORY_MAX_PUBLISHERS,
            qos::TRAJECTORY_HISTORY_SIZE,
            qos::TRAJECTORY_SUBSCRIBER_BUFFER,
        )
    }

    /// Opens or creates `name` with `max_publishers`, the publishers'
    /// `history` and the subscribers' `buffer` (the other QoS as [`Channel::open`]).
    pub fn open_with(
        node: &Node<Ipc>,
        name: &str,
        max_publishers: usize,
        history: usize,
        buffer: usize,
    ) -> Result<Self, IpcError> {
        use crate::abi::qos;
        let sn = ServiceName::new(name).map_err(|e| other(format!("service name '{name}'"), e))?;
        let ps = node
            .service_builder(&sn)
            .publish_subscribe::<T>()
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(true)
            .max_subscribers(qos::MAX_SUBSCRIBERS)
            .max_publishers(max_publishers)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Incompatible {
                service: name.to_string(),
                detail: format!("cannot open or create the publish-subscribe service ({e:?}); is a peer running a different ABI or QoS?"),
            })?;
        let created = ps.static_config().max_publishers();
        if created != max_publishers {
            return Err(IpcError::Incompatible {
                service: name.to_string(),
                detail: format!(
                    "was created by another process with max_publishers = {created}, expected {max_publishers}"
                ),
            });
        }
        let ev = node
            .service_builder(&sn)
            .event()
            .max_nodes(qos::MAX_NODES)
            .max_notifiers(max_publishers)
            .max_listeners(qos::MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| IpcError::Incompatible {
                service: name.to_string(),
                detail: format!("cannot open or create the event service ({e:?})"),
            })?;
        Ok(Self {
            name: name.to_string(),
            ps: std::sync::Arc::new(ps),
            ev,
        })
    }

    /// Service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Publishers connected to the publish-subscribe service now (all
    /// processes). Real-time safe: reads shared memory, no allocation.
    pub fn number_of_publishers(&self) -> usize {
        self.ps.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected to the publish-subscribe service now.
    /// Real-time safe.
    pub fn number_of_subscribers(&self) -> usize {
        self.ps.dynamic_config().number_of_subscribers()
    }

    /// Listeners connected to the event service of the same name now.
    /// Real-time safe.
    pub fn number_of_listeners(&self) -> usize {
        self.ev.dynamic_config().number_of_listeners()
    }

    /// A publisher + notifier. `PublisherLimit` when the service is full.
    pub fn sender(&self) -> Result<Sender<T>, IpcError> {
        let publisher = match self.ps.publisher_builder().create() {
            Ok(p) => p,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                return Err(IpcError::PublisherLimit {
                    service: self.name.clone(),
                })
            }
            Err(e) => return Err(other(format!("{}: creating publisher", self.name), e)),
        };
        let notifier = self
            .ev
            .notifier_builder()
            .create()
            .map_err(|e| other(format!("{}: creating notifier", self.name), e))?;
        Ok(Sender {
            publisher,
            notifier,
        })
    }

    /// A subscriber + listener.
    pub fn receiver(&self) -> Result<Receiver<T>, IpcError> {
        let subscriber = self
            .ps
            .subscriber_builder()
            .create()
            .map_err(|e| other(format!("{}: creating subscriber", self.name), e))?;
        let listener = self
            .ev
            .listener_builder()
            .create()
            .map_err(|e| other(format!("{}: creating listener", self.name), e))?;
        // SAFETY: the descriptor stays valid as long as `listener`, which the
        // Receiver owns; it is only used for ppoll.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Receiver {
            subscriber,
            listener: Some(listener),
            fd,
            ps: std::sync::Arc::clone(&self.ps),
        })
    }

    /// A subscriber without a listener, for a loop that polls on its own
    /// clock (realtime mode) and never waits on the events: the publisher's
    /// notify then has no one to signal (no system call on either side,
    /// and no event queue to drain). [`Receiver::wait`] only sleeps.
    pub fn polling_receiver(&self) -> Result<Receiver<T>, IpcError> {
        let subscriber = self
            .ps
            .subscriber_builder()
            .create()
            .map_err(|e| other(format!("{}: creating subscriber", self.name), e))?;
        Ok(Receiver {
            subscriber,
            listener: None,
            fd: -1,
            ps: std::sync::Arc::clone(&self.ps),
        })
    }
}

/// A subscriber whose connection set-up runs on another thread.
///
/// In iceoryx2 0.9.3 a subscriber connects to a publisher that appeared
/// (and disconnects from one that left) inside its next `receive()`, which
/// allocates: a second publisher on `omm/<robot>/state` made the loop
/// allocate 70 times (issue 24). Here the subscriber is a thread-safe port
/// shared with a [`ConnectionKeeper`], which a non-real-time thread runs:
/// it calls `update_connections()` every `poll` and then publishes the
/// publisher count it has set up. [`KeptReceiver::newest_gated`] reads the
/// service's publisher count first (an atomic load in shared memory) and,
/// while it differs from the keeper's, receives nothing (counted in
/// [`KeptReceiver::deferred`]): the keeper sets the connection up, then the
/// loop reads again. What is left on the loop thread (`docs/abi.md`,
/// "Connection set-up"): a change that keeps the count (one publisher
/// leaves and another arrives between two keeper polls), and a change that
/// lands between the count check and `receive()`.
pub struct KeptReceiver<T: fmt::Debug + ZeroCopySend + Copy + 'static> {
    subscriber: std::sync::Arc<Subscriber<IpcThreadsafe, T, ()>>,
    ps: std::sync::Arc<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<IpcThreadsafe, T, ()>,
    >,
    listener: Listener<Ipc>,
    fd: i32,
    reconciled: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    deferred: u64,
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> fmt::Debug for KeptReceiver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("KeptReceiver")
            .field("deferred", &self.deferred)
            .finish()
    }
}

/// The other half of a [`KeptReceiver`]: keeps its connections up to date.
/// Runs on a non-real-time thread ([`ConnectionKeeper::run`]).
pub struct ConnectionKeeper<T: fmt::Debug + ZeroCopySend + Copy + 'static> {
    subscriber: std::sync::Arc<Subscriber<IpcThreadsafe, T, ()>>,
    ps: std::sync::Arc<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<IpcThreadsafe, T, ()>,
    >,
    reconciled: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    updates: u64,
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> fmt::Debug for ConnectionKeeper<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ConnectionKeeper")
            .field("updates", &self.updates)
            .finish()
    }
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> ConnectionKeeper<T> {
    /// One poll: sets up the connections to the publishers present now,
    /// then publishes their count. Returns true when the count changed.
    /// Not real-time safe (allocates while it connects).
    pub fn poll(&mut self) -> bool {
        use iceoryx2::port::update_connections::UpdateConnections;
        use std::sync::atomic::Ordering;
        let n = self.ps.dynamic_config().number_of_publishers();
        let _ = self.subscriber.update_connections();
        let before = self.reconciled.swap(n, Ordering::AcqRel);
        if before != n {
            self.updates += 1;
        }
        before != n
    }

    /// Polls every `poll` until `stop()`; returns the number of count changes seen.
    pub fn run(mut self, poll: Duration, stop: impl Fn() -> bool) -> u64 {
        while !stop() {
            self.poll();
            std::thread::sleep(poll);
        }
        self.updates
    }
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> Channel<T> {
    /// A subscriber + listener whose connection set-up runs on another
    /// thread: the [`KeptReceiver`] for the loop and its
    /// [`ConnectionKeeper`]. `node` is a thread-safe node of the same
    /// process; the service must exist (this channel opened it).
    pub fn kept_receiver(
        &self,
        node: &Node<IpcThreadsafe>,
    ) -> Result<(KeptReceiver<T>, ConnectionKeeper<T>), IpcError> {
        let sn = ServiceName::new(&self.name)
            .map_err(|e| other(format!("service name '{}'", self.name), e))?;
        let ps = node
            .service_builder(&sn)
            .publish_subscribe::<T>()
            .open()
            .map_err(|e| {
                other(
                    format!("{}: opening the service (thread-safe ports)", self.name),
                    e,
                )
            })?;
        let subscriber = ps
            .subscriber_builder()
            .create()
            .map_err(|e| other(format!("{}: creating subscriber", self.name), e))?;
        let listener = self
            .ev
            .listener_builder()
            .create()
            .map_err(|e| other(format!("{}: creating listener", self.name), e))?;
        // SAFETY: as in `Channel::receiver`.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        let subscriber = std::sync::Arc::new(subscriber);
        let ps = std::sync::Arc::new(ps);
        let reconciled = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(
            ps.dynamic_config().number_of_publishers(),
        ));
        let mut keeper = ConnectionKeeper {
            subscriber: std::sync::Arc::clone(&subscriber),
            ps: std::sync::Arc::clone(&ps),
            reconciled: std::sync::Arc::clone(&reconciled),
            updates: 0,
        };
        keeper.poll();
        Ok((
            KeptReceiver {
                subscriber,
                ps,
                listener,
                fd,
                reconciled,
                deferred: 0,
            },
            keeper,
        ))
    }
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> KeptReceiver<T> {
    /// Publishers on the service now. Real-time safe.
    pub fn number_of_publishers(&self) -> usize {
        self.ps.dynamic_config().number_of_publishers()
    }

    /// True while the keeper has not yet set up the publishers present now
    /// (then nothing is received). Real-time safe.
    #[inline]
    pub fn connections_pending(&self) -> bool {
        self.number_of_publishers() != self.reconciled.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Calls that received nothing because the keeper had connections to set up.
    pub fn deferred(&self) -> u64 {
        self.deferred
    }

    /// As [`Receiver::newest_gated`]; receives nothing while
    /// [`KeptReceiver::connections_pending`].
    ///
    /// Real-time safe: no allocation (see the type's documentation for
    /// the connection changes that still reach this thread).
    pub fn newest_gated(
        &mut self,
        gate: &mut crate::trust::PeerGate,
        now_ns: u64,
        good: impl Fn(&T) -> bool,
    ) -> Option<T> {
        use crate::trust::Admit;
        if self.connections_pending() {
            self.deferred += 1;
            return None;
        }
        let publishers = self.number_of_publishers();
        let mut last = None;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            let v = *sample.payload();
            let origin = sample.origin().value();
            match gate.admit(origin, publishers, now_ns) {
                Admit::Trusted | Admit::Rearmed => last = Some(v),
                Admit::Foreign => {}
                Admit::Candidate => {
                    if good(&v) {
                        gate.arm(origin);
                    }
                    last = Some(v);
                }
            }
        }
        last
    }

    /// As [`Receiver::wait`]. Real-time safe.
    pub fn wait(&self, timeout: Duration) -> bool {
        wait_fd(self.fd, timeout) && self.drain_events()
    }

    /// As [`Receiver::drain_events`]. Real-time safe.
    pub fn drain_events(&self) -> bool {
        let mut got = false;
        while let Ok(Some(_)) = self.listener.try_wait_one() {
            got = true;
        }
        got
    }
}

/// `ppoll` on one descriptor for `timeout`; true when it is readable.
fn wait_fd(fd: i32, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask.
    let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
    r > 0
}

/// Publishing end: sends a copy of the sample, then notifies.
pub struct Sender<T: fmt::Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> fmt::Debug for Sender<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Sender")
    }
}

/// A failed send (reported as a count by the loops, never fatal there).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendError;

impl fmt::Display for SendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("iceoryx2 send or notify failed")
    }
}

impl std::error::Error for SendError {}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// Publishes `value` and notifies the listeners.
    ///
    /// Real-time safe in steady state: no allocation (the first send after a
    /// peer connects sets the connection up and allocates).
    pub fn send(&self, value: &T) -> Result<(), SendError> {
        self.publisher.send_copy(*value).map_err(|_| SendError)?;
        self.notifier.notify().map_err(|_| SendError)?;
        Ok(())
    }
}

/// Subscribing end.
pub struct Receiver<T: fmt::Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    /// None: a polling receiver ([`Channel::polling_receiver`]).
    listener: Option<Listener<Ipc>>,
    fd: i32,
    /// The service, for its publisher count (the gate's successor rule).
    ps: std::sync::Arc<PubSubFactory<T>>,
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> fmt::Debug for Receiver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Receiver")
    }
}

impl<T: fmt::Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// The newest sample received since the last call, if any (older ones
    /// are discarded: newest wins).
    ///
    /// Real-time safe: no allocation.
    pub fn newest(&self) -> Option<T> {
        let mut last = None;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            last = Some(*sample.payload());
        }
        last
    }

    /// Publishers on the service now. Real-time safe.
    pub fn number_of_publishers(&self) -> usize {
        self.ps.dynamic_config().number_of_publishers()
    }

    /// The newest sample of the publisher `gate` trusts, received since the
    /// last call (older ones are discarded: newest wins). Samples of any
    /// other publisher are dropped and counted by the gate
    /// ([`crate::trust`]). Before the gate is armed, the first sample for
    /// which `good` holds arms it on its publisher; samples before that are
    /// returned unarmed (the caller's checks hold on them).
    ///
    /// Real-time safe: no allocation (a publisher that connected since the
    /// last call makes iceoryx2 set up the connection here, which does
    /// allocate: `docs/abi.md`, "Connection set-up").
    pub fn newest_gated(
        &self,
        gate: &mut crate::trust::PeerGate,
        now_ns: u64,
        good: impl Fn(&T) -> bool,
    ) -> Option<T> {
        let mut last = None;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            let v = *sample.payload();
            if self.admit(gate, sample.origin().value(), now_ns, &v, &good) {
                last = Some(v);
            }
        }
        last
    }

    /// The oldest sample of the trusted publisher not yet received (in
    /// order), dropping and counting foreign ones on the way; as
    /// [`Receiver::newest_gated`] otherwise.
    pub fn next_gated(
        &self,
        gate: &mut crate::trust::PeerGate,
        now_ns: u64,
        good: impl Fn(&T) -> bool,
    ) -> Option<T> {
        while let Ok(Some(sample)) = self.subscriber.receive() {
            let v = *sample.payload();
            if self.admit(gate, sample.origin().value(), now_ns, &v, &good) {
                return Some(v);
            }
        }
        None
    }

    #[inline]
    fn admit(
        &self,
        gate: &mut crate::trust::PeerGate,
        origin: u128,
        now_ns: u64,
        v: &T,
        good: &impl Fn(&T) -> bool,
    ) -> bool {
        use crate::trust::Admit;
        match gate.admit(origin, self.number_of_publishers(), now_ns) {
            Admit::Trusted | Admit::Rearmed => true,
            Admit::Foreign => false,
            Admit::Candidate => {
                if good(v) {
                    gate.arm(origin);
                }
                true
            }
        }
    }

    /// The oldest sample not yet received, if any (in order; for services
    /// where every sample counts, such as the trajectory).
    ///
    /// Real-time safe: no allocation.
    pub fn next(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Some(*sample.payload()),
            _ => None,
        }
    }

    /// Waits until the publisher notifies or `timeout` elapses; drains the
    /// pending events. Returns whether an event arrived. Uses `ppoll` on the
    /// listener's descriptor (hrtimer-precise, no allocation), not
    /// `timed_wait_*` (allocates on 0.9.3, ~8 ms granularity).
    ///
    /// Real-time safe: no allocation.
    pub fn wait(&self, timeout: Duration) -> bool {
        if self.listener.is_none() {
            std::thread::sleep(timeout);
            return false;
        }
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        r > 0 && self.drain_events()
    }

    /// Consumes pending events without waiting; true if there was one.
    ///
    /// Real-time safe: no allocation.
    pub fn drain_events(&self) -> bool {
        let Some(l) = &self.listener else {
            return false;
        };
        let mut got = false;
        while let Ok(Some(_)) = l.try_wait_one() {
            got = true;
        }
        got
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abi::{command_service, qos, state_service, Command, PlantState};

    fn unique(tag: &str) -> String {
        format!("t{}{}", std::process::id(), tag)
    }

    #[test]
    fn state_round_trip_newest_wins_and_events_wake() {
        init_logging();
        let cfg = config().unwrap();
        let node = create_node("omm-ipc-test", &cfg).unwrap();
        let robot = unique("a");
        let ch = Channel::<PlantState>::open(&node, &state_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
        let tx = ch.sender().unwrap();
        let rx = ch.receiver().unwrap();
        assert!(rx.newest().is_none());
        assert!(!rx.wait(Duration::from_millis(1)));
        for seq in 1..=5 {
            let mut s = PlantState::zeroed();
            s.seq = seq;
            s.q[3] = seq as f64 * 0.5;
            tx.send(&s).unwrap();
        }
        assert!(rx.wait(Duration::from_millis(100)));
        let got = rx.newest().unwrap();
        assert_eq!(got.seq, 5, "newest wins");
        assert_eq!(got.q[3], 2.5);
        assert!(rx.newest().is_none());
    }

    #[test]
    fn command_service_has_a_single_publisher() {
        init_logging();
        let cfg = config().unwrap();
        let node = create_node("omm-ipc-test2", &cfg).unwrap();
        let robot = unique("b");
        let ch =
            Channel::<Command>::open(&node, &command_service(&robot), qos::COMMAND_MAX_PUBLISHERS)
                .unwrap();
        let _first = ch.sender().unwrap();
        let second = ch.sender().unwrap_err();
        assert!(
            matches!(second, IpcError::PublisherLimit { .. }),
            "{second}"
        );
        // A peer asking for more publishers on the same service is refused.
        let err = Channel::<Command>::open(&node, &command_service(&robot), 2).unwrap_err();
        assert!(matches!(err, IpcError::Incompatible { .. }), "{err}");
    }
}
