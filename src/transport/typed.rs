//! Typed publishers and subscribers over any backend: headers (stamp, run
//! id, publisher, gap-free sequence numbers) on the way out; on the way in,
//! decoding and the run's isolation check. A malformed message, or one of
//! another run or from a publisher that may not publish on the topic, is
//! dropped and counted (and logged once per kind and topic), never acted on.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError};
use crate::msgs::{Cdr, CdrReader, Message, MsgHeader, PolicyWeights, Time, WeightsView};
use std::collections::BTreeSet;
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
        let mut raw = t.publisher(&topic)?;
        if let Some(d) = super::delay::delay_of(node, &topic.name) {
            raw = Box::new(super::delay::Delayed::new(raw, d, &topic.name));
        }
        Ok(Publisher {
            raw,
            topic,
            run_id: run_id.to_string(),
            node: node.to_string(),
            seq: 0,
            _m: PhantomData,
        })
    }

    /// Stamps, numbers and publishes; returns the encoded size.
    pub fn publish(&mut self, msg: &mut M) -> Result<usize, TransportError> {
        msg.set_stamp(Time::now());
        if let Some(h) = msg.header_mut() {
            h.run_id.clone_from(&self.run_id);
            h.publisher.clone_from(&self.node);
            h.seq = self.seq;
        }
        let len = if super::faults::drops(&self.node, &self.topic.name, self.seq) {
            tracing::warn!(
                "{}: {}: message {} dropped ({})",
                self.node,
                self.topic.name,
                self.seq + 1,
                super::faults::VAR
            );
            msg.encoded_len()
        } else {
            self.send(msg)?
        };
        self.seq += 1;
        Ok(len)
    }

    /// Publishes `msg` again exactly as it went out (its stamp and sequence
    /// number unchanged), so that receivers can tell the copy from a new
    /// message: the answer to a peer that asked again for what it lost.
    pub fn resend(&mut self, msg: &M) -> Result<usize, TransportError> {
        self.send(msg)
    }

    fn send(&mut self, msg: &M) -> Result<usize, TransportError> {
        // Sized first, then written straight into the transport's memory.
        let len = msg.encoded_len();
        self.raw.publish_with(len, &mut |buf| {
            msg.encode_into(buf);
        })?;
        Ok(len)
    }

    /// Messages published so far (the next sequence number).
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// Waits until every matched subscriber holds what was published so
    /// far, at most `timeout` (see [`RawPublisher::flush`]).
    pub fn flush(&mut self, timeout: std::time::Duration) -> Result<bool, TransportError> {
        self.raw.flush(timeout)
    }

    /// Subscribers a message published now would reach.
    pub fn matched(&mut self) -> usize {
        self.raw.matched()
    }

    /// How long the oldest message not yet sent has waited (see
    /// [`super::RawPublisher::blocked_for`]).
    pub fn blocked_for(&self) -> Option<std::time::Duration> {
        self.raw.blocked_for()
    }
}

/// Which messages a subscriber accepts: those of one run, and optionally
/// only from some publishers (node names).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Filter {
    /// Accept only this run's messages (`None`: any run).
    pub run_id: Option<String>,
    /// Accept only these publishers (`None`: any).
    pub publishers: Option<BTreeSet<String>>,
}

impl Filter {
    /// Everything (tools, bag play).
    pub fn any() -> Filter {
        Filter::default()
    }

    /// This run's messages, from any publisher.
    pub fn run(run_id: &str) -> Filter {
        Filter {
            run_id: Some(run_id.to_string()),
            publishers: None,
        }
    }

    /// This run's messages from these publishers only.
    pub fn from(run_id: &str, publishers: impl IntoIterator<Item = String>) -> Filter {
        Filter {
            run_id: Some(run_id.to_string()),
            publishers: Some(publishers.into_iter().collect()),
        }
    }

    /// Why a message with this header is not accepted, if it is not.
    pub fn reject(&self, h: &MsgHeader) -> Option<Dropped> {
        if self.run_id.as_ref().is_some_and(|r| *r != h.run_id) {
            return Some(Dropped::OtherRun);
        }
        if self
            .publishers
            .as_ref()
            .is_some_and(|p| !p.contains(&h.publisher))
        {
            return Some(Dropped::Publisher);
        }
        None
    }
}

/// Why a received message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    Malformed,
    OtherRun,
    Publisher,
}

/// Messages a subscriber dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounts {
    pub malformed: u64,
    pub other_run: u64,
    pub publisher: u64,
}

impl DropCounts {
    pub fn total(&self) -> u64 {
        self.malformed + self.other_run + self.publisher
    }
    pub fn add(&mut self, o: &DropCounts) {
        self.malformed += o.malformed;
        self.other_run += o.other_run;
        self.publisher += o.publisher;
    }
}

/// The run header at the start of a message, read without decoding the rest.
pub fn peek_header(bytes: &[u8]) -> Option<MsgHeader> {
    let mut r = CdrReader::new(bytes, "message").ok()?;
    MsgHeader::read(&mut r).ok()
}

pub struct Subscriber<M: Message> {
    raw: Box<dyn RawSubscriber>,
    pub topic: Topic,
    pub filter: Filter,
    /// Dropped messages by reason (each kind logged once).
    pub dropped: DropCounts,
    /// Messages accepted.
    pub received: u64,
    _m: PhantomData<M>,
}

impl<M: Message> Subscriber<M> {
    /// A subscriber that accepts every well-formed message.
    pub fn new(t: &dyn Transport, topic: Topic) -> Result<Subscriber<M>, TransportError> {
        Subscriber::filtered(t, topic, Filter::any())
    }

    pub fn filtered(
        t: &dyn Transport,
        topic: Topic,
        filter: Filter,
    ) -> Result<Subscriber<M>, TransportError> {
        Ok(Subscriber {
            raw: t.subscriber(&topic)?,
            topic,
            filter,
            dropped: DropCounts::default(),
            received: 0,
            _m: PhantomData,
        })
    }

    /// Messages dropped so far (malformed, other runs, other publishers).
    pub fn rejected(&self) -> u64 {
        self.dropped.total()
    }

    /// The next acceptable message if one is waiting (dropping the others);
    /// decoded in place where the backend allows it (iceoryx2).
    pub fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        self.next_accepted(accept::<M>)
    }

    /// What `take` makes of the first waiting message it accepts (it
    /// drops and counts the others), reading each where it lies.
    fn next_accepted<R>(
        &mut self,
        mut take: impl FnMut(&[u8], &Filter, &mut DropCounts, &str) -> Option<R>,
    ) -> Result<Option<R>, TransportError> {
        loop {
            let mut out = None;
            let (filter, dropped, name) = (&self.filter, &mut self.dropped, &self.topic.name);
            let got = self
                .raw
                .try_recv_with(&mut |b| out = take(b, filter, dropped, name))?;
            if !got {
                return Ok(None);
            }
            if out.is_some() {
                self.received += 1;
                return Ok(out);
            }
        }
    }

    /// The next acceptable message within `timeout`.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<M>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.raw.recv_timeout(left)? {
                Some(b) => {
                    if let Some(m) =
                        accept::<M>(&b, &self.filter, &mut self.dropped, &self.topic.name)
                    {
                        self.received += 1;
                        return Ok(Some(m));
                    }
                }
                None => return Ok(None),
            }
        }
    }

    /// Raw access for peeking without decoding (recorder, evaluator).
    pub fn raw(&mut self) -> &mut dyn RawSubscriber {
        self.raw.as_mut()
    }

    /// Publishers this subscriber hears.
    pub fn matched(&mut self) -> usize {
        self.raw.matched()
    }
}

impl Subscriber<PolicyWeights> {
    /// The next acceptable weights message if one is waiting (dropping the
    /// others), handed to `f` where it lies: in the shared-memory sample on
    /// iceoryx2, so a receiver that imports from it copies the 1 MB once.
    pub fn try_recv_view<R>(
        &mut self,
        mut f: impl FnMut(WeightsView<'_>) -> R,
    ) -> Result<Option<R>, TransportError> {
        self.next_accepted(|b, filter, dropped, name| {
            if !admit::<PolicyWeights>(b, filter, dropped, name) {
                return None;
            }
            match WeightsView::parse(b) {
                Ok(v) => Some(f(v)),
                Err(e) => {
                    let d = format!("{} bytes: {e}", b.len());
                    note::<PolicyWeights>(dropped, name, Dropped::Malformed, d);
                    None
                }
            }
        })
    }
}

/// Counts a dropped message (logging the first of each kind per topic).
fn note<M: Message>(dropped: &mut DropCounts, topic: &str, why: Dropped, detail: String) {
    let (n, what) = match why {
        Dropped::Malformed => (&mut dropped.malformed, "malformed"),
        Dropped::OtherRun => (&mut dropped.other_run, "of another run"),
        Dropped::Publisher => (&mut dropped.publisher, "from an unexpected publisher"),
    };
    *n += 1;
    if *n == 1 {
        tracing::warn!(
            "{topic}: dropped a {} {what} ({detail}); further ones are only counted",
            M::NAME
        );
    }
}

/// The run's isolation check on one message's header, before a (possibly
/// 1 MB) body is decoded: false if it is dropped (and counted).
fn admit<M: Message>(bytes: &[u8], filter: &Filter, dropped: &mut DropCounts, topic: &str) -> bool {
    if !M::HAS_HEADER || *filter == Filter::any() {
        return true;
    }
    match peek_header(bytes) {
        Some(h) => match filter.reject(&h) {
            Some(why) => {
                let d = format!("run {:?}, publisher {:?}", h.run_id, h.publisher);
                note::<M>(dropped, topic, why, d);
                false
            }
            None => true,
        },
        None => {
            let d = format!("{} bytes, no header", bytes.len());
            note::<M>(dropped, topic, Dropped::Malformed, d);
            false
        }
    }
}

/// Decodes and checks one message's bytes.
fn accept<M: Message>(
    bytes: &[u8],
    filter: &Filter,
    dropped: &mut DropCounts,
    topic: &str,
) -> Option<M> {
    if !admit::<M>(bytes, filter, dropped, topic) {
        return None;
    }
    match M::decode(bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            note::<M>(
                dropped,
                topic,
                Dropped::Malformed,
                format!("{} bytes: {e}", bytes.len()),
            );
            None
        }
    }
}
