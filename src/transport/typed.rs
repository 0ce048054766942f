//! Typed publishers and subscribers over any backend: headers (stamp, run
//! id, publisher, gap-free sequence numbers) on the way out, decoding on the
//! way in. A malformed message is logged with its topic and skipped.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError};
use crate::msgs::{Message, Time};
use std::marker::PhantomData;
use std::time::{Duration, Instant};

pub struct Publisher<M: Message> {
    raw: Box<dyn RawPublisher>,
    pub topic: Topic,
    run_id: String,
    node: String,
    seq: u64,
    _m: PhantomData<M>,
}

impl<M: Message> Publisher<M> {
    pub fn new(
        t: &dyn Transport,
        topic: Topic,
        run_id: &str,
        node: &str,
    ) -> Result<Publisher<M>, TransportError> {
        Ok(Publisher {
            raw: t.publisher(&topic)?,
            topic,
            run_id: run_id.to_string(),
            node: node.to_string(),
            seq: 0,
            _m: PhantomData,
        })
    }

    /// Stamps, numbers and publishes; returns the encoded size.
    pub fn publish(&mut self, msg: &mut M) -> Result<usize, TransportError> {
        let h = msg.header_mut();
        h.stamp = Time::now();
        h.run_id.clone_from(&self.run_id);
        h.publisher.clone_from(&self.node);
        h.seq = self.seq;
        let bytes = msg.encode();
        self.raw.publish(&bytes)?;
        self.seq += 1;
        Ok(bytes.len())
    }

    /// Publishes bytes recorded earlier, unchanged (bag play).
    pub fn publish_raw(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.raw.publish(bytes)
    }
}

pub struct Subscriber<M: Message> {
    raw: Box<dyn RawSubscriber>,
    pub topic: Topic,
    /// Messages that failed to decode (each was logged).
    pub rejected: u64,
    _m: PhantomData<M>,
}

impl<M: Message> Subscriber<M> {
    pub fn new(t: &dyn Transport, topic: Topic) -> Result<Subscriber<M>, TransportError> {
        Ok(Subscriber {
            raw: t.subscriber(&topic)?,
            topic,
            rejected: 0,
            _m: PhantomData,
        })
    }

    /// The next well-formed message within `timeout`.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<M>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(bytes) = self.raw.recv_timeout(left)? else {
                return Ok(None);
            };
            match M::decode(&bytes) {
                Ok(m) => return Ok(Some(m)),
                Err(e) => {
                    self.rejected += 1;
                    eprintln!(
                        "warning: {}: dropped a malformed {} of {} bytes: {e}",
                        self.topic.name,
                        M::NAME,
                        bytes.len()
                    );
                    if left.is_zero() {
                        return Ok(None);
                    }
                }
            }
        }
    }

    pub fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        self.recv_timeout(Duration::ZERO)
    }

    /// Everything waiting now.
    pub fn drain(&mut self) -> Result<Vec<M>, TransportError> {
        let mut v = Vec::new();
        while let Some(m) = self.try_recv()? {
            v.push(m);
        }
        Ok(v)
    }
}
