//! In-process transport: nodes as threads of one process. Publication
//! hands each subscriber a shared reference to the bytes (one copy at
//! receive time); latched topics keep their last message for late joiners.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError};
use std::collections::HashMap;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(Default)]
struct TopicState {
    subscribers: Vec<Sender<Arc<Vec<u8>>>>,
    last: Option<Arc<Vec<u8>>>,
}

/// A bus shared by every node of the process (clone it into each thread).
#[derive(Clone, Default)]
pub struct LocalTransport {
    topics: Arc<Mutex<HashMap<String, TopicState>>>,
}

impl LocalTransport {
    pub fn new() -> LocalTransport {
        LocalTransport::default()
    }
}

struct LocalPublisher {
    bus: LocalTransport,
    topic: Topic,
}

impl RawPublisher for LocalPublisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic.name, bytes)?;
        let msg = Arc::new(bytes.to_vec());
        let mut topics = self.bus.topics.lock().map_err(|_| TransportError::Closed)?;
        let st = topics.entry(self.topic.name.clone()).or_default();
        // Dropped subscribers fail to receive; forget them.
        st.subscribers.retain(|s| s.send(msg.clone()).is_ok());
        if self.topic.qos.latched {
            st.last = Some(msg);
        }
        Ok(())
    }
}

struct LocalSubscriber {
    rx: Receiver<Arc<Vec<u8>>>,
}

impl RawSubscriber for LocalSubscriber {
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let r = if timeout.is_zero() {
            self.rx.try_recv().map_err(|e| match e {
                std::sync::mpsc::TryRecvError::Empty => RecvTimeoutError::Timeout,
                std::sync::mpsc::TryRecvError::Disconnected => RecvTimeoutError::Disconnected,
            })
        } else {
            self.rx.recv_timeout(timeout)
        };
        match r {
            Ok(m) => Ok(Some(m.as_ref().clone())),
            // The bus keeps senders alive for as long as it exists.
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => Ok(None),
        }
    }
}

impl Transport for LocalTransport {
    fn name(&self) -> &'static str {
        "local"
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        Ok(Box::new(LocalPublisher {
            bus: self.clone(),
            topic: topic.clone(),
        }))
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let (tx, rx) = channel();
        let mut topics = self.topics.lock().map_err(|_| TransportError::Closed)?;
        let st = topics.entry(topic.name.clone()).or_default();
        if topic.qos.latched {
            if let Some(last) = &st.last {
                let _ = tx.send(last.clone());
            }
        }
        st.subscribers.push(tx);
        Ok(Box::new(LocalSubscriber { rx }))
    }
}
