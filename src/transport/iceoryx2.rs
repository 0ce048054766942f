//! iceoryx2 transport: processes on one host exchange CDR bytes through
//! shared memory, no daemon. Each topic is a publish-subscribe service of
//! dynamically sized byte slices (power-of-two reallocation, so payloads
//! grow to any size) plus an event service of the same name whose
//! notifications wake subscribers.
//!
//! * **Waiting** is poll(2) over the event listeners' file descriptors and
//!   an eventfd for the [`Waker`]: one node thread waits on every input.
//! * **Latched** topics keep a history of 1. iceoryx2 hands the history to
//!   a subscriber when the publisher updates its connections, so a new
//!   subscriber announces itself on the topic's `…/_connect` event service
//!   and a thread of the publisher's (blocked on that listener, not
//!   polling) connects it and wakes it.
//! * **Backpressure**: streams are reliable (a full queue makes the
//!   publisher retry); a subscriber whose process died is detected by
//!   iceoryx2's node liveness, its resources removed, and its share of the
//!   sample discarded, so a killed node never stalls the others. Closing the
//!   transport ends any retry.
//! * Resources of killed processes are removed when a transport is created
//!   or released (so the nodes of a launcher killed with SIGKILL, ending
//!   on its death, remove what it left).
//! * **Private to its user**: every file is under a root path and a prefix
//!   of the user's own (`/tmp/iceoryx2_u<uid>/`, `/dev/shm/iox2_u<uid>_…`),
//!   and the one file iceoryx2 creates world-writable (its global
//!   management segment, a node counter every user may share) is made the
//!   user's own (mode 600), so no other user can open, write or remove a
//!   run's files ([`config`]).

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError, Waker};
use ::iceoryx2::port::listener::Listener;
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher as IoxPublisher;
use ::iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use ::iceoryx2::port::update_connections::UpdateConnections;
use ::iceoryx2::port::{BackpressureAction, BackpressureInfo};
use ::iceoryx2::prelude::*;
use std::os::fd::RawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::{Duration, Instant};

type S = ipc_threadsafe::Service;
type PubSub = ::iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, [u8], ()>;
type Events = ::iceoryx2::service::port_factory::event::PortFactory<S>;
type IoxSub = IoxSubscriber<S, [u8], ()>;
/// A subscriber's wake-up and port, as `wait` holds them.
type Port = (Weak<Listener<S>>, Weak<IoxSub>);

/// Service limits; identical in every process (iceoryx2 requires opening
/// with the settings the creator used). `/diagnostics` is shared by every
/// run on the host, so it admits more ports than a run's own topics.
const MAX_PUBLISHERS: usize = 16;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 64;
const SHARED_MAX_PORTS: usize = 64;
const SHARED_MAX_NODES: usize = 128;
/// Per-subscriber queue cap; a full queue blocks the publisher (reliable),
/// so this bounds memory, not delivery. Every service admits it, so that
/// the first process to open a topic does not limit the others.
const MAX_BUFFER: usize = 64;
/// Latched topics: readers normally keep 1, a recorder may ask for more.
const LATCHED_MAX_BUFFER: usize = 16;
/// How long a publisher retries on a full subscriber before it checks
/// whether that subscriber's process is still alive.
const LIVENESS_CHECK_AFTER: Duration = Duration::from_millis(200);

fn limits(topic: &Topic) -> (usize, usize, usize) {
    if topic.name == super::topics::DIAGNOSTICS {
        (SHARED_MAX_PORTS, SHARED_MAX_PORTS, SHARED_MAX_NODES)
    } else {
        (MAX_PUBLISHERS, MAX_SUBSCRIBERS, MAX_NODES)
    }
}

/// A subscriber's queue for this topic's QoS, within the service limits.
fn queue_len(topic: &Topic) -> usize {
    let max = if topic.qos.latched {
        LATCHED_MAX_BUFFER
    } else {
        MAX_BUFFER
    };
    topic.qos.depth.clamp(1, max)
}

fn err(topic: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Backend {
        backend: "iceoryx2",
        topic: topic.to_string(),
        message: format!("{e:?}"),
    }
}

/// An eventfd: the waker's half of poll(2).
struct EventFd(RawFd);

impl EventFd {
    fn new() -> Result<EventFd, TransportError> {
        // SAFETY: plain eventfd(2); the descriptor is owned by the struct.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(err("waker", std::io::Error::last_os_error()));
        }
        Ok(EventFd(fd))
    }
    fn raise(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a live u64 to our own descriptor.
        unsafe {
            libc::write(self.0, (&one as *const u64).cast(), 8);
        }
    }
    fn clear(&self) {
        let mut v: u64 = 0;
        // SAFETY: reads 8 bytes into a live u64 (non-blocking descriptor).
        unsafe {
            libc::read(self.0, (&mut v as *mut u64).cast(), 8);
        }
    }
}

impl Drop for EventFd {
    fn drop(&mut self) {
        // SAFETY: closes the descriptor this struct owns.
        unsafe {
            libc::close(self.0);
        }
    }
}

pub struct Iceoryx2Transport {
    /// `None` once released.
    node: Mutex<Option<Node<S>>>,
    /// Every live subscriber's listener (poll set of `wait`) and port (which
    /// `wait` connects to publishers that appeared).
    listeners: Mutex<Vec<Port>>,
    waker: Arc<EventFd>,
    closing: Arc<AtomicBool>,
}

impl Iceoryx2Transport {
    /// A node named `name` (ASCII); cleans up after dead processes first.
    pub fn new(name: &str) -> Result<Iceoryx2Transport, TransportError> {
        set_log_level(LogLevel::Error);
        check_root()?;
        remove_dead_nodes();
        let node_name = NodeName::new(name).map_err(|e| err(name, e))?;
        let node = NodeBuilder::new()
            .config(config())
            .name(&node_name)
            // Signals belong to the application (Ctrl-C must stop nodes).
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| err(name, e))?;
        own_global_segment();
        Ok(Iceoryx2Transport {
            node: Mutex::new(Some(node)),
            listeners: Mutex::new(Vec::new()),
            waker: Arc::new(EventFd::new()?),
            closing: Arc::new(AtomicBool::new(false)),
        })
    }

    fn service_name(name: &str) -> Result<ServiceName, TransportError> {
        ServiceName::new(name).map_err(|e| err(name, e))
    }

    fn pubsub(&self, topic: &Topic) -> Result<PubSub, TransportError> {
        let name = Self::service_name(&topic.name)?;
        let node = self.node.lock().map_err(|_| TransportError::Closed)?;
        let node = node.as_ref().ok_or(TransportError::Closed)?;
        let (pubs, subs, nodes) = limits(topic);
        // The service admits the deepest queue any subscriber may ask for.
        let buffer = if topic.qos.latched {
            LATCHED_MAX_BUFFER
        } else {
            MAX_BUFFER
        };
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .max_publishers(pubs)
            .max_subscribers(subs)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(buffer)
            .history_size(if topic.qos.latched { 1 } else { 0 })
            .subscriber_max_borrowed_samples(1)
            // Stream topics are reliable: a full queue makes the publisher
            // wait; latched and lossy ones overwrite (keep-last).
            .enable_safe_overflow(topic.qos.keep_last())
            .open_or_create()
            .map_err(|e| err(&topic.name, e))
    }

    fn events(&self, topic: &Topic, name: &str) -> Result<Events, TransportError> {
        let sname = Self::service_name(name)?;
        let node = self.node.lock().map_err(|_| TransportError::Closed)?;
        let node = node.as_ref().ok_or(TransportError::Closed)?;
        let (pubs, subs, nodes) = limits(topic);
        node.service_builder(&sname)
            .event()
            .max_notifiers(pubs + subs)
            .max_listeners(pubs + subs)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(|e| err(&topic.name, e))
    }
}

/// The user's own iceoryx2 world: iceoryx2's defaults with a root path
/// and a file prefix of this user's (iceoryx2 makes its directories
/// owner-only and its segments mode 600 but one, see
/// [`own_global_segment`]).
fn config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        let mut c = Config::global_config().clone();
        let root = user_root();
        match iceoryx2_bb_system_types::path::Path::new(root.as_bytes()) {
            Ok(p) => c.global.set_root_path(&p),
            Err(e) => tracing::warn!("iceoryx2 root path {root}: {e:?}; using the default"),
        }
        let prefix = user_prefix();
        match iceoryx2_bb_system_types::file_name::FileName::new(prefix.as_bytes()) {
            Ok(f) => c.global.prefix = f,
            Err(e) => tracing::warn!("iceoryx2 prefix {prefix}: {e:?}; using the default"),
        }
        c
    })
}

/// A root folder that another user made (or may write to) could be read
/// by that user: refused, naming it, rather than used.
fn check_root() -> Result<(), TransportError> {
    use std::os::unix::fs::MetadataExt;
    let (root, uid) = (user_root(), uid());
    let Ok(m) = std::fs::symlink_metadata(&root) else {
        return Ok(()); // iceoryx2 makes it, the user's own
    };
    if !m.is_dir() || m.uid() != uid || m.mode() & 0o022 != 0 {
        return Err(TransportError::Setup {
            backend: "iceoryx2",
            message: format!(
                "{root} is not this user's own (uid {}, mode {:o}; expected a folder of uid {uid} that only it may write): refusing to put the run's files there",
                m.uid(),
                m.mode() & 0o7777
            ),
        });
    }
    Ok(())
}

/// This process's user.
fn uid() -> u32 {
    // SAFETY: getuid(2) has no preconditions.
    unsafe { libc::getuid() }
}

/// This user's root folder for iceoryx2's files.
fn user_root() -> String {
    format!("/tmp/iceoryx2_u{}/", uid())
}

/// This user's file prefix: iceoryx2's own (`iox2_`) and the uid.
fn user_prefix() -> String {
    format!("iox2_u{}_", uid())
}

/// The shared-memory folder iceoryx2's segments live in.
const SHM: &str = "/dev/shm";

/// iceoryx2 creates its global management segment readable and writable
/// by everyone (so that every user's processes can count nodes in it);
/// under this user's prefix only this user's processes use it, so it is
/// made the user's own. Owned by another user (who made the file first
/// under our prefix): left alone; iceoryx2's own checks then decide.
fn own_global_segment() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = user_prefix();
    let Ok(entries) = std::fs::read_dir(SHM) else {
        return;
    };
    let uid = uid();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !(name.starts_with(&prefix) && name.ends_with("global_mgmt")) {
            continue;
        }
        let Ok(m) = e.metadata() else { continue };
        if m.uid() == uid && m.mode() & 0o077 != 0 {
            let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600));
        }
    }
}

/// Removes what processes that died without cleaning up left behind.
fn remove_dead_nodes() {
    let _ = Node::<S>::list(config(), |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// Whether the node owning subscriber port `receiver` of `ps` is alive
/// (removing its resources if it is dead).
fn receiver_alive(ps: &PubSub, receiver: u128) -> bool {
    let mut node_id = None;
    ps.dynamic_config().list_subscribers(|d| {
        if d.subscriber_id.value() == receiver {
            node_id = Some(d.node_id);
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    let Some(id) = node_id else {
        return false;
    };
    match Node::<S>::state_of(config(), id) {
        Ok(Some(NodeState::Dead(view))) => {
            let _ = view.try_remove_stale_resources();
            false
        }
        Ok(None) => false,
        _ => true,
    }
}

struct Ice2Publisher {
    publisher: Arc<Mutex<IoxPublisher<S, [u8], ()>>>,
    notifier: Notifier<S>,
    ps: PubSub,
    topic: String,
    /// Latched: the thread that connects announced subscribers.
    connector: Option<Connector>,
}

/// Wakes and joins a latched publisher's connector thread.
struct Connector {
    stop: Arc<AtomicBool>,
    poke: Notifier<S>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Ice2Publisher {
    fn drop(&mut self) {
        if let Some(c) = &mut self.connector {
            c.stop.store(true, Ordering::Relaxed);
            let _ = c.poke.notify();
            if let Some(t) = c.thread.take() {
                let _ = t.join();
            }
        }
    }
}

impl RawPublisher for Ice2Publisher {
    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [std::mem::MaybeUninit<u8>]),
    ) -> Result<(), TransportError> {
        super::check_size(&self.topic, len)?;
        {
            let p = self.publisher.lock().map_err(|_| TransportError::Closed)?;
            // Subscribers that joined since the last call get connected.
            p.update_connections().map_err(|e| err(&self.topic, e))?;
            let mut sample = p.loan_slice_uninit(len).map_err(|e| err(&self.topic, e))?;
            fill(sample.payload_mut());
            // SAFETY: `fill` wrote every byte (the trait's contract).
            let sample = unsafe { sample.assume_init() };
            sample.send().map_err(|e| err(&self.topic, e))?;
        }
        self.notifier.notify().map_err(|e| err(&self.topic, e))?;
        Ok(())
    }

    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic, bytes.len())?;
        {
            let p = self.publisher.lock().map_err(|_| TransportError::Closed)?;
            p.update_connections().map_err(|e| err(&self.topic, e))?;
            let sample = p
                .loan_slice_uninit(bytes.len())
                .map_err(|e| err(&self.topic, e))?;
            let sample = sample.write_from_slice(bytes);
            sample.send().map_err(|e| err(&self.topic, e))?;
        }
        self.notifier.notify().map_err(|e| err(&self.topic, e))?;
        Ok(())
    }

    fn matched(&mut self) -> usize {
        if let Ok(p) = self.publisher.lock() {
            let _ = p.update_connections();
        }
        self.ps.dynamic_config().number_of_subscribers()
    }
}

struct Ice2Subscriber {
    subscriber: Arc<IoxSub>,
    listener: Arc<Listener<S>>,
    ps: PubSub,
    topic: String,
}

impl RawSubscriber for Ice2Subscriber {
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        match self.subscriber.receive().map_err(|e| err(&self.topic, e))? {
            Some(sample) => Ok(Some(sample.payload().to_vec())),
            None => Ok(None),
        }
    }

    fn try_recv_with(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        match self.subscriber.receive().map_err(|e| err(&self.topic, e))? {
            Some(sample) => {
                f(sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Whole milliseconds: iceoryx2 0.10's listener never returns
            // from a wait shorter than about a microsecond.
            let ms = super::timeout_ms(left) as u64;
            self.listener
                .timed_wait(|_| {}, Duration::from_millis(ms))
                .map_err(|e| err(&self.topic, e))?;
        }
    }

    /// Connects to publishers that appeared since the last call (as every
    /// receive does), then counts them.
    fn matched(&mut self) -> usize {
        let _ = self.subscriber.update_connections();
        self.ps.dynamic_config().number_of_publishers()
    }
}

impl Transport for Iceoryx2Transport {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }
    fn one_host(&self) -> bool {
        true
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        let ps = self.pubsub(topic)?;
        let ev = self.events(topic, &topic.name)?;
        let closing = self.closing.clone();
        let handler_ps = self.pubsub(topic)?;
        let last_check = Mutex::new(Instant::now() - LIVENESS_CHECK_AFTER);
        let publisher = ps
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .backpressure_strategy(if topic.qos.keep_last() {
                BackpressureStrategy::DiscardData
            } else {
                BackpressureStrategy::RetryUntilDelivered
            })
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                if closing.load(Ordering::Relaxed) {
                    return BackpressureAction::DiscardData;
                }
                if info.elapsed_time < LIVENESS_CHECK_AFTER {
                    return BackpressureAction::Retry;
                }
                // A full queue for a while: is its reader still alive?
                // (Checked at most every LIVENESS_CHECK_AFTER.)
                let Ok(mut last) = last_check.lock() else {
                    return BackpressureAction::Retry;
                };
                if last.elapsed() < LIVENESS_CHECK_AFTER {
                    std::thread::yield_now();
                    return BackpressureAction::Retry;
                }
                *last = Instant::now();
                if receiver_alive(&handler_ps, info.receiver_port_id) {
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardData
                }
            })
            .create()
            .map_err(|e| err(&topic.name, e))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| err(&topic.name, e))?;
        publisher
            .update_connections()
            .map_err(|e| err(&topic.name, e))?;
        // Wake the subscribers so that they connect to this publisher: a
        // sample sent to one that has not connected yet is dropped once its
        // queue is full (iceoryx2 does not wait for an absent receiver).
        let _ = notifier.notify();
        let publisher = Arc::new(Mutex::new(publisher));
        let connector = if topic.qos.latched {
            let cev = self.events(topic, &format!("{}/_connect", topic.name))?;
            let listener = cev
                .listener_builder()
                .create()
                .map_err(|e| err(&topic.name, e))?;
            let poke = cev
                .notifier_builder()
                .create()
                .map_err(|e| err(&topic.name, e))?;
            let wake = ev
                .notifier_builder()
                .create()
                .map_err(|e| err(&topic.name, e))?;
            let stop = Arc::new(AtomicBool::new(false));
            let (p, s) = (publisher.clone(), stop.clone());
            let thread = std::thread::Builder::new()
                .name("iox2-connect".into())
                .spawn(move || {
                    // Blocks until a subscriber announces itself (or the
                    // publisher goes); the timeout only bounds each wait.
                    while !s.load(Ordering::Relaxed) {
                        match listener.timed_wait(|_| {}, Duration::from_secs(5)) {
                            Ok(0) => continue,
                            Ok(_) => {}
                            Err(_) => break,
                        }
                        if let Ok(p) = p.lock() {
                            let _ = p.update_connections();
                        }
                        let _ = wake.notify();
                    }
                })
                .map_err(|e| err(&topic.name, e))?;
            Some(Connector {
                stop,
                poke,
                thread: Some(thread),
            })
        } else {
            None
        };
        Ok(Box::new(Ice2Publisher {
            publisher,
            notifier,
            ps,
            topic: topic.name.clone(),
            connector,
        }))
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let ps = self.pubsub(topic)?;
        let ev = self.events(topic, &topic.name)?;
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(queue_len(topic))
            .history_request(if topic.qos.latched { 1 } else { 0 })
            .create()
            .map_err(|e| err(&topic.name, e))?;
        let listener = Arc::new(
            ev.listener_builder()
                .create()
                .map_err(|e| err(&topic.name, e))?,
        );
        subscriber
            .update_connections()
            .map_err(|e| err(&topic.name, e))?;
        if topic.qos.latched {
            // Ask the publishers to connect us (and hand us the history).
            let cev = self.events(topic, &format!("{}/_connect", topic.name))?;
            let n = cev
                .notifier_builder()
                .create()
                .map_err(|e| err(&topic.name, e))?;
            let _ = n.notify();
        }
        let subscriber = Arc::new(subscriber);
        if let Ok(mut l) = self.listeners.lock() {
            l.retain(|(w, _)| w.strong_count() > 0);
            l.push((Arc::downgrade(&listener), Arc::downgrade(&subscriber)));
        }
        Ok(Box::new(Ice2Subscriber {
            subscriber,
            listener,
            ps,
            topic: topic.name.clone(),
        }))
    }

    fn wait(&self, timeout: Duration) -> Result<(), TransportError> {
        let ports: Vec<(Arc<Listener<S>>, Arc<IoxSub>)> = self
            .listeners
            .lock()
            .map_err(|_| TransportError::Closed)?
            .iter()
            .filter_map(|(l, s)| Some((l.upgrade()?, s.upgrade()?)))
            .collect();
        let listeners: Vec<&Arc<Listener<S>>> = ports.iter().map(|(l, _)| l).collect();
        let mut fds: Vec<libc::pollfd> = Vec::with_capacity(listeners.len() + 1);
        fds.push(libc::pollfd {
            fd: self.waker.0,
            events: libc::POLLIN,
            revents: 0,
        });
        for l in &listeners {
            fds.push(libc::pollfd {
                // SAFETY: the listener outlives this call (held above).
                fd: unsafe { l.file_descriptor().native_handle() },
                events: libc::POLLIN,
                revents: 0,
            });
        }
        // SAFETY: poll(2) over a live, correctly sized array.
        let r = unsafe {
            libc::poll(
                fds.as_mut_ptr(),
                fds.len() as libc::nfds_t,
                super::timeout_ms(timeout),
            )
        };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(err("wait", e));
            }
        }
        // Consume what woke us; the caller then looks at every subscriber.
        if fds[0].revents != 0 {
            self.waker.clear();
        }
        for ((l, s), p) in ports.iter().zip(&fds[1..]) {
            if p.revents != 0 {
                let _ = l.try_wait(|_| {});
                // A new publisher notifies once: connect to it now, so that
                // what it sends is not dropped while this node is busy.
                let _ = s.update_connections();
            }
        }
        Ok(())
    }

    fn waker(&self) -> Waker {
        let w = self.waker.clone();
        Waker::new(move || w.raise())
    }

    fn close(&self) {
        self.closing.store(true, Ordering::Relaxed);
        self.waker.raise();
    }

    fn release(&self) {
        // The node's own files go with it (its ports are gone already);
        // then what dead processes left (a launcher killed outright, whose
        // nodes end on its death) goes too, instead of waiting for the
        // next run.
        if let Ok(mut n) = self.node.lock() {
            drop(n.take());
        }
        remove_dead_nodes();
    }
}
