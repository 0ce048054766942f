//! In-process transport: nodes as threads of one process. Each node holds
//! its own handle ([`LocalTransport::handle`]) on a shared bus; publication
//! hands each subscriber a shared reference to the bytes (one copy at
//! receive time) and wakes the subscribing node's handle. Streams are
//! bounded queues (a full one makes the publisher wait, as on the other
//! backends); latched topics keep their last message for late joiners.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError, Waker};
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, Weak};
use std::time::{Duration, Instant};

/// How often a publisher blocked on a full queue looks whether its
/// transport closed or the subscriber went away.
const CLOSE_CHECK: Duration = Duration::from_millis(50);

/// A level-triggered wake-up flag: set by publishers and wakers, consumed
/// by the one thread that waits.
#[derive(Default)]
pub(crate) struct Signal {
    pending: Mutex<bool>,
    cv: Condvar,
}

impl Signal {
    pub(crate) fn raise(&self) {
        if let Ok(mut p) = self.pending.lock() {
            *p = true;
            self.cv.notify_all();
        }
    }

    pub(crate) fn wait(&self, timeout: Duration) {
        let Ok(p) = self.pending.lock() else { return };
        let Ok((mut p, _)) = self.cv.wait_timeout_while(p, timeout, |p| !*p) else {
            return;
        };
        *p = false;
    }
}

/// One subscriber's queue.
struct Queue {
    msgs: Mutex<VecDeque<Arc<Vec<u8>>>>,
    /// Signalled when the subscriber takes a message (room for publishers).
    taken: Condvar,
    /// Signalled when a message arrives (this subscriber's own waits).
    arrived: Condvar,
    depth: usize,
    /// Latched: the newest replaces the oldest instead of waiting.
    keep_last: bool,
    /// The subscribing node's wake-up.
    node: Arc<Signal>,
}

#[derive(Default)]
struct TopicState {
    subscribers: Vec<Weak<Queue>>,
    publishers: usize,
    last: Option<Arc<Vec<u8>>>,
}

#[derive(Default)]
struct Bus {
    topics: Mutex<HashMap<String, TopicState>>,
}

/// A node's handle on a bus shared by every node of the process.
#[derive(Clone)]
pub struct LocalTransport {
    bus: Arc<Bus>,
    signal: Arc<Signal>,
    closing: Arc<AtomicBool>,
}

impl Default for LocalTransport {
    fn default() -> Self {
        LocalTransport::new()
    }
}

impl LocalTransport {
    /// A new bus, and a first handle on it.
    pub fn new() -> LocalTransport {
        LocalTransport {
            bus: Arc::new(Bus::default()),
            signal: Arc::new(Signal::default()),
            closing: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Another node's handle on the same bus (its own wake-ups).
    pub fn handle(&self) -> LocalTransport {
        LocalTransport {
            bus: self.bus.clone(),
            signal: Arc::new(Signal::default()),
            closing: Arc::new(AtomicBool::new(false)),
        }
    }
}

struct LocalPublisher {
    bus: Arc<Bus>,
    topic: Topic,
    closing: Arc<AtomicBool>,
}

impl Drop for LocalPublisher {
    fn drop(&mut self) {
        if let Ok(mut t) = self.bus.topics.lock() {
            if let Some(st) = t.get_mut(&self.topic.name) {
                st.publishers = st.publishers.saturating_sub(1);
            }
        }
    }
}

impl RawPublisher for LocalPublisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic.name, bytes.len())?;
        let msg = Arc::new(bytes.to_vec());
        let queues: Vec<Arc<Queue>> = {
            let mut topics = self.bus.topics.lock().map_err(|_| TransportError::Closed)?;
            let st = topics.entry(self.topic.name.clone()).or_default();
            st.subscribers.retain(|q| q.strong_count() > 0);
            if self.topic.qos.latched {
                st.last = Some(msg.clone());
            }
            st.subscribers.iter().filter_map(Weak::upgrade).collect()
        };
        // Reliable: wait for room in every full queue first, so that closing
        // mid-wait leaves no subscriber with the message. A subscriber that
        // is dropped meanwhile is not waited for.
        for q in &queues {
            let mut m = q.msgs.lock().map_err(|_| TransportError::Closed)?;
            while !q.keep_last && m.len() >= q.depth && Arc::strong_count(q) > 1 {
                if self.closing.load(Ordering::Relaxed) {
                    return Err(TransportError::Closed);
                }
                // Slices: a close or a dropped subscriber does not signal
                // this condition variable.
                m = q
                    .taken
                    .wait_timeout(m, CLOSE_CHECK)
                    .map_err(|_| TransportError::Closed)?
                    .0;
            }
        }
        for q in &queues {
            let mut m = q.msgs.lock().map_err(|_| TransportError::Closed)?;
            if q.keep_last {
                while m.len() >= q.depth {
                    m.pop_front();
                }
            }
            m.push_back(msg.clone());
            drop(m);
            q.arrived.notify_all();
            q.node.raise();
        }
        Ok(())
    }

    fn matched(&mut self) -> usize {
        self.bus
            .topics
            .lock()
            .map(|t| {
                t.get(&self.topic.name).map_or(0, |st| {
                    st.subscribers
                        .iter()
                        .filter(|q| q.strong_count() > 0)
                        .count()
                })
            })
            .unwrap_or(0)
    }
}

struct LocalSubscriber {
    queue: Arc<Queue>,
    bus: Arc<Bus>,
    topic: String,
}

impl LocalSubscriber {
    fn pop(&self) -> Result<Option<Arc<Vec<u8>>>, TransportError> {
        let mut m = self.queue.msgs.lock().map_err(|_| TransportError::Closed)?;
        let v = m.pop_front();
        if v.is_some() {
            self.queue.taken.notify_all();
        }
        Ok(v)
    }
}

impl RawSubscriber for LocalSubscriber {
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        Ok(self.pop()?.map(|m| m.as_ref().clone()))
    }

    fn try_recv_with(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        Ok(match self.pop()? {
            Some(m) => {
                f(&m);
                true
            }
            None => false,
        })
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        let mut m = self.queue.msgs.lock().map_err(|_| TransportError::Closed)?;
        loop {
            if let Some(v) = m.pop_front() {
                self.queue.taken.notify_all();
                return Ok(Some(v.as_ref().clone()));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            m = self
                .queue
                .arrived
                .wait_timeout(m, left)
                .map_err(|_| TransportError::Closed)?
                .0;
        }
    }

    fn matched(&mut self) -> usize {
        self.bus
            .topics
            .lock()
            .map(|t| t.get(&self.topic).map_or(0, |st| st.publishers))
            .unwrap_or(0)
    }
}

impl Transport for LocalTransport {
    fn name(&self) -> &'static str {
        "local"
    }
    fn one_host(&self) -> bool {
        true
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        let mut topics = self.bus.topics.lock().map_err(|_| TransportError::Closed)?;
        topics.entry(topic.name.clone()).or_default().publishers += 1;
        Ok(Box::new(LocalPublisher {
            bus: self.bus.clone(),
            topic: topic.clone(),
            closing: self.closing.clone(),
        }))
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let queue = Arc::new(Queue {
            msgs: Mutex::new(VecDeque::new()),
            taken: Condvar::new(),
            arrived: Condvar::new(),
            depth: topic.qos.depth.max(1),
            keep_last: topic.qos.keep_last(),
            node: self.signal.clone(),
        });
        let mut topics = self.bus.topics.lock().map_err(|_| TransportError::Closed)?;
        let st = topics.entry(topic.name.clone()).or_default();
        if topic.qos.latched {
            if let Some(last) = &st.last {
                if let Ok(mut m) = queue.msgs.lock() {
                    m.push_back(last.clone());
                }
                self.signal.raise();
            }
        }
        st.subscribers.push(Arc::downgrade(&queue));
        Ok(Box::new(LocalSubscriber {
            queue,
            bus: self.bus.clone(),
            topic: topic.name.clone(),
        }))
    }

    fn wait(&self, timeout: Duration) -> Result<(), TransportError> {
        self.signal.wait(timeout);
        Ok(())
    }

    fn waker(&self) -> Waker {
        let s = self.signal.clone();
        Waker::new(move || s.raise())
    }

    fn close(&self) {
        self.closing.store(true, Ordering::Relaxed);
        self.signal.raise();
    }
}
