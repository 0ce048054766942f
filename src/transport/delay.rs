//! A slow link on purpose: `EMPOWER_DELAY` holds chosen publishers'
//! messages back for a fixed time before they are sent, as a link of that
//! one-way latency would, for measurements on kernels without `tc netem`
//! (a test flag, like `EMPOWER_DROP`; see [`super::faults`]).
//!
//! `EMPOWER_DELAY=RULE[,RULE…]`, each rule `[NODE@]TOPIC:MS`: every
//! message a publisher of relative topic TOPIC (`*`: any topic; a name
//! ending in `/*`: any topic under it) publishes leaves MS milliseconds
//! after it was published; with `NODE@`, only that node's publishers.
//! Order is kept; the publisher does not wait (a backpressure wait happens
//! in the delaying thread, after the delay). What DDS itself sends (
//! discovery, acknowledgements, repairs) is not delayed: the figures are a
//! lower bound for a link of that latency. Unset: nothing is delayed. A
//! launcher refuses a malformed value before anything starts.

use super::{RawPublisher, TransportError};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The variable's name.
pub const VAR: &str = "EMPOWER_DELAY";

/// One rule of `EMPOWER_DELAY`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DelayRule {
    /// Only this node's publishers (`None`: every node's).
    pub node: Option<String>,
    /// The topic's name relative to the run's namespace, `*`, or `NAME/*`.
    pub topic: String,
    pub delay: Duration,
}

impl DelayRule {
    fn matches(&self, node: &str, name: &str) -> bool {
        let topic_ok = match self.topic.as_str() {
            "*" => true,
            t => match t.strip_suffix("/*") {
                Some(under) => name.contains(&format!("/{under}/")),
                None => super::faults::is_topic(name, t),
            },
        };
        topic_ok && self.node.as_deref().is_none_or(|n| n == node)
    }
}

/// Parses a value of `EMPOWER_DELAY`.
pub fn parse(value: &str) -> Result<Vec<DelayRule>, String> {
    super::faults::parse_rules(
        VAR,
        "[NODE@]TOPIC:MS with MS ≥ 0",
        value,
        |node, topic, v| {
            let delay = Duration::from_millis(v.parse().ok()?);
            Some(DelayRule { node, topic, delay })
        },
    )
}

/// The rules of this process's environment.
pub fn from_env() -> Result<Vec<DelayRule>, String> {
    super::faults::env_rules(VAR, parse)
}

fn rules() -> &'static [DelayRule] {
    static RULES: OnceLock<Vec<DelayRule>> = OnceLock::new();
    RULES.get_or_init(|| {
        from_env().unwrap_or_else(|e| {
            tracing::error!("{e}; delaying nothing");
            Vec::new()
        })
    })
}

/// The delay of `node`'s publisher of `name` (full name): the first rule
/// that matches.
pub fn delay_of(node: &str, name: &str) -> Option<Duration> {
    rules()
        .iter()
        .find(|r| r.matches(node, name))
        .map(|r| r.delay)
        .filter(|d| !d.is_zero())
}

/// Messages waiting for their time, and whether the publisher is gone.
#[derive(Default)]
struct Queue {
    due: VecDeque<(Instant, Vec<u8>)>,
    closed: bool,
    /// A message is being sent (taken off the queue, not yet out).
    sending: bool,
}

struct Shared {
    queue: Mutex<Queue>,
    changed: Condvar,
    inner: Mutex<Box<dyn RawPublisher>>,
}

/// A publisher whose messages a thread of its own sends `delay` after
/// they were published.
pub struct Delayed {
    shared: Arc<Shared>,
    delay: Duration,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Delayed {
    pub fn new(inner: Box<dyn RawPublisher>, delay: Duration, topic: &str) -> Delayed {
        let shared = Arc::new(Shared {
            queue: Mutex::new(Queue::default()),
            changed: Condvar::new(),
            inner: Mutex::new(inner),
        });
        let s = shared.clone();
        let topic = topic.to_string();
        let thread = std::thread::spawn(move || send_when_due(&s, &topic));
        Delayed {
            shared,
            delay,
            thread: Some(thread),
        }
    }

    /// Waits until every held message has gone out, at most until
    /// `end`; whether they all did. (The sending thread signals each send.)
    fn drained_by(&self, end: Instant) -> bool {
        let mut q = self.shared.queue.lock().unwrap();
        while !q.due.is_empty() || q.sending {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            q = self.shared.changed.wait_timeout(q, left).unwrap().0;
        }
        true
    }
}

/// The delaying thread: each message at its time, in order; after the
/// publisher is dropped, what is left still goes out.
fn send_when_due(s: &Shared, topic: &str) {
    let mut q = s.queue.lock().unwrap();
    loop {
        let Some(&(at, _)) = q.due.front() else {
            if q.closed {
                return;
            }
            q = s.changed.wait(q).unwrap();
            continue;
        };
        let now = Instant::now();
        if at > now {
            q = s.changed.wait_timeout(q, at - now).unwrap().0;
            continue;
        }
        let (_, bytes) = q.due.pop_front().expect("a message");
        q.sending = true;
        drop(q);
        if let Err(e) = s.inner.lock().unwrap().publish(&bytes) {
            tracing::warn!("{topic}: a delayed message was not sent: {e}");
        }
        q = s.queue.lock().unwrap();
        q.sending = false;
        s.changed.notify_all();
    }
}

impl RawPublisher for Delayed {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut q = self.shared.queue.lock().unwrap();
        q.due
            .push_back((Instant::now() + self.delay, bytes.to_vec()));
        self.shared.changed.notify_all();
        Ok(())
    }

    fn try_publish(&mut self, bytes: &[u8]) -> Result<bool, TransportError> {
        self.publish(bytes).map(|()| true)
    }

    fn blocked_for(&self) -> Option<Duration> {
        self.shared.inner.lock().unwrap().blocked_for()
    }

    fn matched(&mut self) -> usize {
        self.shared.inner.lock().unwrap().matched()
    }

    /// Waits for the held messages to go out, then for the transport's own
    /// flush, within `timeout` in all.
    fn flush(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let end = Instant::now() + timeout;
        if !self.drained_by(end) {
            return Ok(false);
        }
        let left = end.saturating_duration_since(Instant::now());
        self.shared.inner.lock().unwrap().flush(left)
    }
}

impl Drop for Delayed {
    /// What is held still goes out; a send that cannot (a reader that never
    /// takes it) is left to its thread after 5 s, so that no exit hangs.
    fn drop(&mut self) {
        self.shared.queue.lock().unwrap().closed = true;
        self.shared.changed.notify_all();
        let done = self.drained_by(Instant::now() + Duration::from_secs(5));
        if let (true, Some(t)) = (done, self.thread.take()) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_parse_match_and_refuse() {
        let r = parse("env_0@*:10, policy/*:2,transitions/raw:0").unwrap();
        assert_eq!(r.len(), 3);
        assert!(r[0].matches("env_0", "/run/empower/diagnostics"));
        assert!(!r[0].matches("env_1", "/run/empower/diagnostics"));
        assert!(r[1].matches("learner", "/run/empower/policy/worker_1"));
        assert!(!r[1].matches("learner", "/run/empower/policy"));
        assert!(r[2].matches("env_1", "/run/empower/transitions/raw"));
        assert!(!r[2].matches("env_1", "/run/empower/transitions/rawx"));
        assert_eq!(r[0].delay, Duration::from_millis(10));
        for bad in ["policy", "policy:-1", "policy:x", "@policy:1", ":2", "a@:1"] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }

    /// Over the in-process bus: nothing arrives before its delay, order is
    /// kept, and what is held when the publisher goes still goes out.
    #[test]
    fn messages_leave_after_their_delay_in_order() {
        use crate::transport::{local::LocalTransport, Qos, Topic, Transport};
        let bus = LocalTransport::new();
        let (a, b) = (bus.handle(), bus.handle());
        let topic = Topic {
            name: "/t/x".into(),
            ros_type: "empower_msgs/msg/X".into(),
            qos: Qos::STREAM,
        };
        let mut sub = b.subscriber(&topic).unwrap();
        let delay = Duration::from_millis(30);
        let mut p = Delayed::new(a.publisher(&topic).unwrap(), delay, "/t/x");
        let mut sent = Vec::new();
        for i in 0..5u8 {
            sent.push(Instant::now());
            p.publish(&[i; 8]).unwrap();
        }
        let first = sub.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
        assert!(
            sent[0].elapsed() >= delay,
            "the first came before its delay"
        );
        assert_eq!(first, vec![0u8; 8]);
        drop(p);
        for i in 1..5u8 {
            let m = sub.recv_timeout(Duration::from_secs(5)).unwrap();
            assert_eq!(m, Some(vec![i; 8]), "message {i} in order, after the drop");
        }
    }
}
