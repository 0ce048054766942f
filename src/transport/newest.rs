//! A publisher that never waits ([`super::Qos::never_waits`]): `publish`
//! hands the message to a sender thread and returns; the thread sends it
//! when the transport has room. A message still unsent when a newer one
//! comes is replaced by it. So a subscriber that can take nothing (behind
//! a cut link, its reliable writer's window full) delays only what is
//! meant for it, never the publisher. For latched topics, whose
//! subscribers want the newest message only.

use super::{RawPublisher, TransportError};
use std::mem::MaybeUninit;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How long a dropped publisher goes on trying to send its last message.
const LINGER: Duration = Duration::from_secs(2);
/// The pause after an attempt that failed at once, so that a backend
/// whose `try_publish` does not wait is not spun on.
const PAUSE: Duration = Duration::from_millis(10);

#[derive(Default)]
struct Slot {
    /// The newest message not yet handed to the transport, and when it
    /// was published.
    next: Option<(Vec<u8>, Instant)>,
    /// Since when the oldest message not yet sent (queued, being sent, or
    /// replaced unsent by a newer one) has waited; `None` once everything
    /// published went out.
    since: Option<Instant>,
    /// When the publisher was dropped: what is left is tried for
    /// [`LINGER`], then the thread ends.
    dropped: Option<Instant>,
    /// The transport closed (or the thread ended): publishing fails.
    closed: bool,
}

#[derive(Default)]
struct Shared {
    slot: Mutex<Slot>,
    /// Signalled on a new message, a drop, and when all went out.
    changed: Condvar,
}

impl Shared {
    fn slot(&self) -> Result<MutexGuard<'_, Slot>, TransportError> {
        self.slot.lock().map_err(|_| TransportError::Closed)
    }
}

type Inner = Arc<Mutex<Box<dyn RawPublisher>>>;

/// See the module documentation.
pub struct NewestPublisher {
    shared: Arc<Shared>,
    inner: Inner,
}

impl NewestPublisher {
    /// Wraps `inner`, whose [`RawPublisher::try_publish`] the sender
    /// thread calls.
    pub fn new(inner: Box<dyn RawPublisher>, topic: &str) -> Result<Self, TransportError> {
        let shared = Arc::<Shared>::default();
        let inner: Inner = Arc::new(Mutex::new(inner));
        let (s, i) = (shared.clone(), inner.clone());
        std::thread::Builder::new()
            .name("newest-sender".into())
            .spawn(move || {
                send_loop(&s, &i);
                if let Ok(mut g) = s.slot.lock() {
                    g.closed = true;
                    s.changed.notify_all();
                }
            })
            .map_err(|e| TransportError::Backend {
                backend: "newest",
                topic: topic.to_string(),
                message: format!("cannot start its sender thread: {e}"),
            })?;
        Ok(NewestPublisher { shared, inner })
    }

    fn queue(&self, msg: Vec<u8>) -> Result<(), TransportError> {
        let mut s = self.shared.slot()?;
        if s.closed {
            return Err(TransportError::Closed);
        }
        let now = Instant::now();
        s.next = Some((msg, now));
        s.since.get_or_insert(now);
        self.shared.changed.notify_all();
        Ok(())
    }
}

/// Sends the newest queued message until it goes (or a newer one replaces
/// it); ends when the transport closes, or when dropped and done.
fn send_loop(shared: &Shared, inner: &Mutex<Box<dyn RawPublisher>>) {
    loop {
        let msg = {
            let Ok(mut s) = shared.slot.lock() else {
                return;
            };
            loop {
                if let Some(m) = s.next.take() {
                    break m;
                }
                if s.dropped.is_some() {
                    return;
                }
                s = match shared.changed.wait(s) {
                    Ok(g) => g,
                    Err(_) => return,
                };
            }
        };
        let (msg, queued) = msg;
        let t = Instant::now();
        let sent = match inner.lock() {
            Ok(mut p) => p.try_publish(&msg),
            Err(_) => return,
        };
        let Ok(mut s) = shared.slot.lock() else {
            return;
        };
        match sent {
            // What waits now is what came during the attempt.
            Ok(true) => s.since = s.next.as_ref().map(|n| n.1),
            Ok(false) => {
                if s.dropped.is_some_and(|d| d.elapsed() > LINGER) {
                    return;
                }
                // Unless a newer one came meanwhile, this one is tried again.
                s.next.get_or_insert((msg, queued));
                if t.elapsed() < PAUSE {
                    drop(s);
                    std::thread::sleep(PAUSE);
                    continue;
                }
            }
            Err(TransportError::Closed) => return,
            Err(e) => {
                tracing::warn!("{e}: message dropped");
                s.since = s.next.as_ref().map(|n| n.1);
            }
        }
        if s.since.is_none() {
            shared.changed.notify_all();
        }
    }
}

impl Drop for NewestPublisher {
    fn drop(&mut self) {
        if let Ok(mut s) = self.shared.slot.lock() {
            s.dropped = Some(Instant::now());
            self.shared.changed.notify_all();
        }
    }
}

impl RawPublisher for NewestPublisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size("(newest)", bytes.len())?;
        self.queue(bytes.to_vec())
    }

    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [MaybeUninit<u8>]),
    ) -> Result<(), TransportError> {
        super::check_size("(newest)", len)?;
        self.queue(super::filled(len, fill))
    }

    fn blocked_for(&self) -> Option<Duration> {
        self.shared.slot.lock().ok()?.since.map(|t| t.elapsed())
    }

    fn matched(&mut self) -> usize {
        self.inner.lock().map_or(0, |mut p| p.matched())
    }

    /// Until everything published went out, then the backend's flush.
    fn flush(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.shared.slot()?;
        while s.since.is_some() && !s.closed {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            s = self
                .shared
                .changed
                .wait_timeout(s, left)
                .map_err(|_| TransportError::Closed)?
                .0;
        }
        drop(s);
        let left = deadline.saturating_duration_since(Instant::now());
        let mut p = self.inner.lock().map_err(|_| TransportError::Closed)?;
        p.flush(left)
    }
}
