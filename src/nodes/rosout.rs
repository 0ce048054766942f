//! A node's log lines on `/rosout` (`rcl_interfaces/msg/Log`), as every
//! ROS 2 node publishes them, so `ros2 topic echo /rosout`, rqt_console and
//! Foxglove's log panel show them. Only on the ros2 transport.
//!
//! Lines come from two places: the node's own log (`NodeCtx::log`) and
//! `tracing` events (a [`RosoutLayer`] in the process's subscriber). Both
//! hand a record to a bounded queue that one thread publishes from, so
//! logging never waits on the network (a full queue drops the line; the
//! log file has it anyway), and a log line about publishing cannot loop.

use crate::msgs::{Log, Time};
use crate::transport::topics::Topic;
use crate::transport::{Publisher, Qos, Transport};
use std::cell::Cell;
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::OnceLock;

/// `/rosout`, as rcl offers it: reliable, transient local, keep last 1000.
pub fn topic() -> Topic {
    Topic {
        name: "/rosout".into(),
        ros_type: "rcl_interfaces/msg/Log".into(),
        qos: Qos {
            latched: true,
            lossy: true,
            depth: 1000,
            never_waits: false,
        },
    }
}

/// Lines waiting for the publishing thread.
const QUEUE: usize = 1024;

struct Sink {
    tx: SyncSender<Log>,
    /// The logger name (`namespace.node`, as rcl names a node's logger).
    name: String,
}

static SINK: OnceLock<Sink> = OnceLock::new();

thread_local! {
    /// Set on the publishing thread: its own events are not published.
    static PUBLISHING: Cell<bool> = const { Cell::new(false) };
}

/// Starts publishing this process's log lines on `/rosout` (ros2 only; a
/// second call does nothing).
pub fn start(t: &dyn Transport, namespace: &str, node: &str) -> anyhow::Result<()> {
    if t.name() != "ros2" || SINK.get().is_some() {
        return Ok(());
    }
    let mut publisher = Publisher::<Log>::new(t, topic(), "", node)?;
    let (tx, rx) = sync_channel::<Log>(QUEUE);
    let ns = namespace.trim_matches('/').replace('/', ".");
    let name = if ns.is_empty() {
        node.to_string()
    } else {
        format!("{ns}.{node}")
    };
    if SINK.set(Sink { tx, name }).is_err() {
        return Ok(());
    }
    std::thread::Builder::new()
        .name("rosout".into())
        .spawn(move || {
            PUBLISHING.with(|p| p.set(true));
            // Ends when the process does (the sender is static).
            // (`publish` stamps the line again, microseconds later.)
            while let Ok(mut line) = rx.recv() {
                let _ = publisher.publish(&mut line);
            }
        })?;
    Ok(())
}

/// Queues one line (dropped if `/rosout` is not on or the queue is full;
/// formatted only if it is on).
pub fn send(level: u8, msg: impl std::fmt::Display, file: &str, line: u32) {
    let Some(s) = SINK.get() else { return };
    if PUBLISHING.with(|p| p.get()) {
        return;
    }
    let record = Log {
        stamp: Time::now(),
        level,
        name: s.name.clone(),
        msg: msg.to_string(),
        file: file.to_string(),
        function: String::new(),
        line,
    };
    // A full queue drops the line (the log file has it).
    let _: Result<(), TrySendError<Log>> = s.tx.try_send(record);
}

/// `tracing` events → `/rosout` (at the level the subscriber's filter let
/// through; `RUST_LOG` decides).
pub struct RosoutLayer;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RosoutLayer {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        if SINK.get().is_none() {
            return;
        }
        let meta = event.metadata();
        let level = match *meta.level() {
            tracing::Level::ERROR => Log::ERROR,
            tracing::Level::WARN => Log::WARN,
            tracing::Level::INFO => Log::INFO,
            _ => Log::DEBUG,
        };
        let mut text = Message(String::new());
        event.record(&mut text);
        send(
            level,
            text.0,
            meta.file().unwrap_or_default(),
            meta.line().unwrap_or(0),
        );
    }
}

/// The event's fields as one line: the message, then `key=value`s.
struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        use std::fmt::Write;
        if !self.0.is_empty() {
            self.0.push(' ');
        }
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, "{}={value:?}", field.name());
        }
    }
}
