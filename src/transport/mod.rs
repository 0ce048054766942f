//! One transport trait, three backends (SPEC §2.5): `local` (threads in one
//! process), `iceoryx2` (processes on one host, shared memory) and `ros2`
//! (ros2-client over RustDDS). Every backend carries the same CDR bytes;
//! typed publishers and subscribers on top fill in headers, number
//! messages, decode, and drop (counting) what is malformed or not of this
//! run.
//!
//! # The contract every backend keeps (tested by `tests/transport.rs`)
//!
//! * **Per publisher, in order.** A subscriber sees one publisher's
//!   messages in publication order.
//! * **Streams** ([`Qos::STREAM`], [`Qos::MONITOR`]): reliable. A
//!   subscriber queues up to `depth` messages; when it is full the
//!   publisher waits for it (backpressure), except that a subscriber whose
//!   process is dead is dropped instead of waited for (iceoryx2 at once,
//!   from its node liveness; ros2 when DDS discovery drops the reader's
//!   participant). [`Transport::close`] ends such a wait.
//! * **Latched** ([`Qos::LATCHED`]): keep-last 1 on both ends. A late
//!   joiner receives the newest message; a reader that falls behind sees
//!   the newest only (a recorder may ask for a deeper queue).
//! * **Matching.** [`RawPublisher::matched`] counts the subscribers of the
//!   topic the publisher knows of; [`RawSubscriber::matched`] the
//!   publishers the subscriber is connected to (calling it connects to new
//!   ones; so does every receive). A message is delivered once both sides
//!   are matched (on `local` at once, on `iceoryx2` when the subscriber
//!   connected, on `ros2` once discovery paired them); sent earlier, it
//!   may be lost.
//! * **Waiting.** [`Transport::wait`] blocks until any subscriber created by
//!   this transport may have a message, the [`Waker`] fires, or the timeout
//!   passes; a node's event loop waits on all its inputs at once with it.
//! * **Size.** Messages above [`MAX_MESSAGE_BYTES`] are refused with
//!   [`TransportError::TooLarge`] on every backend.

pub mod delay;
pub mod faults;
pub mod iceoryx2;
pub mod local;
pub mod newest;
pub mod ros2;
pub mod topics;
pub mod typed;

use std::sync::Arc;
use std::time::{Duration, Instant};

pub use topics::{Qos, Topic};
pub use typed::{Filter, Publisher, Subscriber};

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("transport {backend}: topic {topic}: {message}")]
    Backend {
        backend: &'static str,
        topic: String,
        message: String,
    },
    /// The backend cannot start here (before any topic).
    #[error("transport {backend}: {message}")]
    Setup {
        backend: &'static str,
        message: String,
    },
    #[error("topic {topic}: message of {size} bytes exceeds the {max}-byte limit")]
    TooLarge {
        topic: String,
        size: usize,
        max: usize,
    },
    #[error("transport closed")]
    Closed,
}

/// Largest message any backend accepts (weights of a paper-scale CNN are
/// ~17 MB; the limit guards receivers against absurd allocations).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Interrupts a [`Transport::wait`] from any thread (a signal handler's
/// thread, a heartbeat, a test).
#[derive(Clone)]
pub struct Waker(Arc<dyn Fn() + Send + Sync>);

impl Waker {
    pub fn new(f: impl Fn() + Send + Sync + 'static) -> Waker {
        Waker(Arc::new(f))
    }
    pub fn wake(&self) {
        (self.0)()
    }
}

impl std::fmt::Debug for Waker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Waker")
    }
}

/// Publishes raw bytes on one topic: a CDR message, i.e. the 4-byte
/// encapsulation header and the body (DDS may pad the body to a multiple
/// of 4 bytes; decoders accept up to 3 trailing bytes).
pub trait RawPublisher: Send {
    /// Sends one message. On a full reliable subscriber it waits for room
    /// while that subscriber's process lives (a dead one is dropped); it
    /// gives up with [`TransportError::Closed`] once the transport closes.
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError>;

    /// Sends one message of `len` bytes written by `fill` straight into the
    /// transport's memory (iceoryx2: the loaned shared-memory sample, so a
    /// 1 MB message is written once and never copied). `fill` must write
    /// every byte of the (uninitialised) buffer it is given.
    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [std::mem::MaybeUninit<u8>]),
    ) -> Result<(), TransportError> {
        check_size("(publish_with)", len)?;
        self.publish(&filled(len, fill))
    }

    /// One attempt at sending: `Ok(false)` if the transport could not take
    /// the message now (a reliable subscriber has no room; the attempt
    /// may wait a moment first). What a never-waiting publisher
    /// ([`Qos::never_waits`]) calls until the message, or a newer one, goes.
    fn try_publish(&mut self, bytes: &[u8]) -> Result<bool, TransportError> {
        self.publish(bytes).map(|()| true)
    }

    /// How long the oldest message not yet handed to the transport has
    /// waited (`None`: nothing is waiting). Only a never-waiting publisher
    /// holds messages back; the others return from `publish` when sent.
    fn blocked_for(&self) -> Option<Duration> {
        None
    }

    /// Subscribers a message published now would reach.
    fn matched(&mut self) -> usize;

    /// Waits, at most `timeout`, until every matched subscriber holds what
    /// was published so far; `Ok(false)`: some did not in time (a dead or
    /// unreachable reader). A node calls it before announcing its final
    /// counts, so that what they count has reached every live subscriber.
    /// Backends that deliver into the subscriber's queue at publish time
    /// have nothing to wait for.
    fn flush(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let _ = timeout;
        Ok(true)
    }
}

/// Receives raw bytes from one topic, in publication order per publisher.
pub trait RawSubscriber: Send {
    /// The next message if one is waiting.
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, TransportError>;

    /// The next message if one is waiting, handed to `f` in place (no copy
    /// on iceoryx2). `Ok(false)`: nothing was waiting.
    fn try_recv_with(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        Ok(match self.try_recv()? {
            Some(m) => {
                f(&m);
                true
            }
            None => false,
        })
    }

    /// The next message, waiting at most `timeout` (this subscriber only;
    /// an event loop over several inputs uses [`Transport::wait`]).
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;

    /// Publishers this subscriber hears.
    fn matched(&mut self) -> usize;
}

/// A way for nodes to talk: creates publishers and subscribers by topic.
/// One instance belongs to one node (its subscribers wake its `wait`).
pub trait Transport: Send + Sync {
    /// Backend name (`local`, `iceoryx2`, `ros2`).
    fn name(&self) -> &'static str;
    /// Whether every node of a run shares this host's memory (local,
    /// iceoryx2): then a bulk message costs a copy, and sending what a peer
    /// could compute pays.
    fn one_host(&self) -> bool {
        false
    }
    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError>;
    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError>;
    /// Blocks until a subscriber of this transport may have a message, the
    /// waker fires, or `timeout` passes (spurious returns are allowed: the
    /// caller looks at its subscribers after every return).
    fn wait(&self, timeout: Duration) -> Result<(), TransportError>;
    /// Interrupts `wait` from another thread.
    fn waker(&self) -> Waker;
    /// Ends every wait for room of this transport's publishers (the node
    /// is stopping): they return [`TransportError::Closed`].
    fn close(&self);
    /// The node has ended and dropped its ports: the backend lets go of
    /// what the process holds beyond them (iceoryx2: its node, whose files
    /// would otherwise outlive a process that exits without dropping the
    /// transport). Nothing may be opened after it.
    fn release(&self) {}
    /// Offers the node's parameters, read-only, where the backend has
    /// parameter services (ros2: `ros2 param list/get` on the transport's
    /// node); the other backends have none and ignore them.
    fn serve_parameters(
        &self,
        _parameters: Vec<crate::msgs::parameters::Parameter>,
    ) -> Result<(), TransportError> {
        Ok(())
    }

    /// Offers the node's ROS 2 managed-node lifecycle services where the
    /// backend has services (ros2: `ros2 lifecycle get` on the transport's
    /// node), reading the state from `state` (a `lifecycle_msgs/msg/State`
    /// id the node's runtime keeps current); the other backends show the
    /// state in the run status only.
    fn serve_lifecycle(&self, _state: std::sync::Arc<LifecycleCell>) -> Result<(), TransportError> {
        Ok(())
    }
}

/// A node's lifecycle state (a `lifecycle_msgs/msg/State` id), set by the
/// node's runtime and read by a transport that serves it; a change calls
/// what the transport installed (ros2: the `transition_event` topic). A
/// lifecycle client's `change_state` is queued here for the runtime, which
/// says which transitions it takes (`accepts`).
#[derive(Default)]
pub struct LifecycleCell {
    id: std::sync::atomic::AtomicU8,
    #[allow(clippy::type_complexity)]
    on_change: std::sync::Mutex<Option<Box<dyn Fn(u8, u8) + Send>>>,
    /// Transition ids the node takes from outside, from which state each.
    accepts: std::sync::Mutex<Vec<(u8, u8)>>,
    requests: std::sync::Mutex<Vec<u8>>,
    waker: std::sync::Mutex<Option<Waker>>,
}

impl LifecycleCell {
    pub fn get(&self) -> u8 {
        self.id.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Sets the state; a change calls `on_change(from, to)`.
    pub fn set(&self, id: u8) {
        let old = self.id.swap(id, std::sync::atomic::Ordering::Relaxed);
        if old != id {
            if let Ok(f) = self.on_change.lock() {
                if let Some(f) = f.as_ref() {
                    f(old, id);
                }
            }
        }
    }

    /// What a change of state calls (replacing what was there).
    pub fn on_change(&self, f: Box<dyn Fn(u8, u8) + Send>) {
        if let Ok(mut g) = self.on_change.lock() {
            *g = Some(f);
        }
    }

    /// The transitions (id, from state) the node takes from outside, and
    /// what wakes it when one is asked for.
    pub fn accept(&self, transitions: Vec<(u8, u8)>, waker: Waker) {
        if let Ok(mut a) = self.accepts.lock() {
            *a = transitions;
        }
        if let Ok(mut w) = self.waker.lock() {
            *w = Some(waker);
        }
    }

    /// A lifecycle client asks for `transition`: queued (and the node
    /// woken) if the node takes it from its current state.
    pub fn request(&self, transition: u8) -> bool {
        let now = self.get();
        let ok = self
            .accepts
            .lock()
            .is_ok_and(|a| a.contains(&(transition, now)));
        if ok {
            if let Ok(mut r) = self.requests.lock() {
                r.push(transition);
            }
            if let Ok(w) = self.waker.lock() {
                if let Some(w) = w.as_ref() {
                    w.wake();
                }
            }
        }
        ok
    }

    /// The transitions asked for since the last call.
    pub fn take_requests(&self) -> Vec<u8> {
        self.requests
            .lock()
            .map(|mut r| std::mem::take(&mut *r))
            .unwrap_or_default()
    }
}

/// A buffer of `len` bytes written by `fill` (the contract of
/// [`RawPublisher::publish_with`]: `fill` writes every byte).
pub(crate) fn filled(
    len: usize,
    fill: &mut dyn FnMut(&mut [std::mem::MaybeUninit<u8>]),
) -> Vec<u8> {
    let mut buf: Vec<u8> = Vec::with_capacity(len);
    fill(&mut buf.spare_capacity_mut()[..len]);
    // SAFETY: `fill` initialised all `len` bytes (the contract above).
    unsafe { buf.set_len(len) };
    buf
}

/// Refuses messages above [`MAX_MESSAGE_BYTES`] (every backend calls this).
pub fn check_size(topic: &str, bytes: usize) -> Result<(), TransportError> {
    if bytes > MAX_MESSAGE_BYTES {
        return Err(TransportError::TooLarge {
            topic: topic.to_string(),
            size: bytes,
            max: MAX_MESSAGE_BYTES,
        });
    }
    Ok(())
}

/// A `wait` timeout as a poll(2)-style millisecond count, rounded up so that
/// a positive leftover never becomes a busy `0` (nor, on iceoryx2, a
/// sub-microsecond wait, which its listener never returns from).
pub fn timeout_ms(timeout: Duration) -> i32 {
    if timeout.is_zero() {
        return 0;
    }
    let ms = timeout.as_nanos().div_ceil(1_000_000);
    ms.min(i32::MAX as u128) as i32
}

/// Waits on one subscriber alone until `deadline` (tests, tools).
pub fn recv_until(
    sub: &mut dyn RawSubscriber,
    deadline: Instant,
) -> Result<Option<Vec<u8>>, TransportError> {
    sub.recv_timeout(deadline.saturating_duration_since(Instant::now()))
}
