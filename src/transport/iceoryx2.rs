//! iceoryx2 transport: processes on one host exchange CDR bytes through
//! shared memory, no daemon. Each topic is a publish-subscribe service of
//! dynamically sized byte slices (power-of-two reallocation, so payloads
//! grow to any size) plus an event service of the same name for wake-ups.
//! Latched topics keep a history of 1; publishers refresh their
//! connections from a background thread so a late joiner gets the latched
//! sample without waiting for the next publication. Resources of killed
//! processes are removed when a transport is created.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError};
use ::iceoryx2::port::listener::Listener;
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher as IoxPublisher;
use ::iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use ::iceoryx2::port::update_connections::UpdateConnections;
use ::iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

type S = ipc_threadsafe::Service;
type PubSub = ::iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, [u8], ()>;
type Events = ::iceoryx2::service::port_factory::event::PortFactory<S>;

/// Service limits; identical in every process (iceoryx2 requires opening
/// with the settings the creator used).
const MAX_PUBLISHERS: usize = 16;
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 32;
/// Per-subscriber queue cap; a full queue blocks the publisher (reliable),
/// so this bounds memory, not delivery.
const MAX_BUFFER: usize = 256;
/// Latched topics: readers normally keep 1, a recorder may ask for more.
const LATCHED_MAX_BUFFER: usize = 16;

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

pub struct Iceoryx2Transport {
    node: Mutex<Node<S>>,
}

impl Iceoryx2Transport {
    /// A node named `name` (ASCII); cleans up after dead processes first.
    pub fn new(name: &str) -> Result<Iceoryx2Transport, TransportError> {
        set_log_level(LogLevel::Error);
        let cfg = Config::global_config();
        // Best effort: a killed process leaves its shared memory behind.
        let _ = Node::<S>::list(cfg, |state| {
            if let NodeState::Dead(view) = state {
                let _ = view.try_remove_stale_resources();
            }
            CallbackProgression::Continue
        });
        let node_name = NodeName::new(name).map_err(|e| err(name, e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            // Signals belong to the application (Ctrl-C must stop nodes).
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| err(name, e))?;
        Ok(Iceoryx2Transport {
            node: Mutex::new(node),
        })
    }

    fn services(&self, topic: &Topic) -> Result<(PubSub, Events), TransportError> {
        let name = ServiceName::new(&topic.name).map_err(|e| err(&topic.name, e))?;
        let node = self.node.lock().map_err(|_| TransportError::Closed)?;
        // The service admits the deepest queue any subscriber may ask for.
        let buffer = if topic.qos.latched {
            LATCHED_MAX_BUFFER
        } else {
            queue_len(topic)
        };
        let ps = node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(buffer)
            .history_size(if topic.qos.latched { 1 } else { 0 })
            .subscriber_max_borrowed_samples(1)
            // Stream topics are reliable: a full queue makes the publisher
            // wait; latched ones overwrite (keep-last 1).
            .enable_safe_overflow(topic.qos.latched)
            .open_or_create()
            .map_err(|e| err(&topic.name, e))?;
        let ev = node
            .service_builder(&name)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(&topic.name, e))?;
        Ok((ps, ev))
    }
}

struct Shared {
    publisher: Mutex<IoxPublisher<S, [u8], ()>>,
    stop: AtomicBool,
}

struct Ice2Publisher {
    shared: Arc<Shared>,
    notifier: Notifier<S>,
    topic: String,
    last_write: Option<Instant>,
}

impl RawPublisher for Ice2Publisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic, bytes)?;
        {
            let p = self
                .shared
                .publisher
                .lock()
                .map_err(|_| TransportError::Closed)?;
            // Subscribers that joined since the last call get connected.
            p.update_connections().map_err(|e| err(&self.topic, e))?;
            let sample = p
                .loan_slice_uninit(bytes.len())
                .map_err(|e| err(&self.topic, e))?;
            let sample = sample.write_from_slice(bytes);
            sample.send().map_err(|e| err(&self.topic, e))?;
        }
        self.last_write = Some(Instant::now());
        self.notifier.notify().map_err(|e| err(&self.topic, e))?;
        Ok(())
    }
}

impl Drop for Ice2Publisher {
    /// Samples a subscriber has not yet taken go with their publisher, so
    /// a node that exits right after its last publish (a short run's final
    /// evaluations) could leave slower readers, such as the launcher's
    /// summary, without them: keep the publisher for a second after its
    /// last sample.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.last_write {
            std::thread::sleep(Duration::from_millis(1000).saturating_sub(t.elapsed()));
        }
    }
}

struct Ice2Subscriber {
    subscriber: IoxSubscriber<S, [u8], ()>,
    listener: Listener<S>,
    topic: String,
}

impl Ice2Subscriber {
    fn take(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        match self.subscriber.receive().map_err(|e| err(&self.topic, e))? {
            Some(sample) => Ok(Some(sample.payload().to_vec())),
            None => Ok(None),
        }
    }
}

impl RawSubscriber for Ice2Subscriber {
    fn try_recv_if(
        &mut self,
        want: &mut dyn FnMut(&[u8]) -> bool,
    ) -> Result<Option<Option<Vec<u8>>>, TransportError> {
        match self.subscriber.receive().map_err(|e| err(&self.topic, e))? {
            Some(sample) => {
                let bytes = sample.payload();
                Ok(Some(want(bytes).then(|| bytes.to_vec())))
            }
            None => Ok(None),
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.take()? {
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Wake on a notification, or re-check now and then (a latched
            // sample delivered by a connection update sends no event).
            self.listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(20)))
                .map_err(|e| err(&self.topic, e))?;
        }
    }
}

impl Transport for Iceoryx2Transport {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        let (ps, ev) = self.services(topic)?;
        let publisher = ps
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .backpressure_strategy(if topic.qos.latched {
                BackpressureStrategy::DiscardData
            } else {
                BackpressureStrategy::RetryUntilDelivered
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
        let shared = Arc::new(Shared {
            publisher: Mutex::new(publisher),
            stop: AtomicBool::new(false),
        });
        // iceoryx2 has no background threads: connect late joiners (and
        // deliver the latched history) from ours.
        let bg = shared.clone();
        std::thread::Builder::new()
            .name("iox2-connect".into())
            .spawn(move || {
                while !bg.stop.load(Ordering::Relaxed) {
                    if let Ok(p) = bg.publisher.lock() {
                        let _ = p.update_connections();
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            })
            .map_err(|e| err(&topic.name, e))?;
        Ok(Box::new(Ice2Publisher {
            shared,
            notifier,
            topic: topic.name.clone(),
            last_write: None,
        }))
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let (ps, ev) = self.services(topic)?;
        let buffer = queue_len(topic);
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(buffer)
            .history_request(if topic.qos.latched { 1 } else { 0 })
            .create()
            .map_err(|e| err(&topic.name, e))?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| err(&topic.name, e))?;
        subscriber
            .update_connections()
            .map_err(|e| err(&topic.name, e))?;
        Ok(Box::new(Ice2Subscriber {
            subscriber,
            listener,
            topic: topic.name.clone(),
        }))
    }
}
