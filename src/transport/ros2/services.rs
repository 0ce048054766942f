//! ROS 2 services of the transport's node, answered from a thread of their
//! own so that a busy node still answers: each service a request reader on
//! `rq/<node>/<service>Request` and a reply writer on
//! `rr/<node>/<service>Reply`, as rmw_fastrtps maps them (the "enhanced"
//! mapping of DDS-RPC): plain CDR payloads; a reply carries the request's
//! sample identity (its writer and sequence number) as
//! `related_sample_identity` inline QoS, which is how the client pairs it
//! with its request. A reply is written once the client's reply reader is
//! matched (it is announced with the request writer, but may be discovered
//! a moment later): a reliable, volatile write is not delivered to a reader
//! matched after it. Used by the parameter and the lifecycle services.

use super::{err, qos_reliable, Graph, Matches, RawAdapter, RawCdr};
use crate::msgs::cdr::ENCAPSULATION_LE;
use crate::transport::TransportError;
use mio::{Events, Interest, Poll, Token};
use rustdds::no_key::{DataWriter, SimpleDataReader};
use rustdds::{RTPSEntity, SampleIdentity, TopicKind, WriteOptionsBuilder};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long a reply waits for the client's reply reader to be matched
/// (discovery of a new client takes seconds on a loaded machine); other
/// requests are answered meanwhile.
const MATCH_WAIT: Duration = Duration::from_secs(10);

/// The reply (whole CDR) to a request (whole CDR); `None`: not a request
/// of this service, nothing to answer.
pub(super) type Answer = Box<dyn Fn(&[u8]) -> Option<Vec<u8>> + Send>;

/// One service: its name under the node, its type (`rcl_interfaces::srv::
/// dds_::ListParameters`, without the `_Request_` / `_Response_` suffix)
/// and its answer.
pub(super) struct Service {
    pub name: &'static str,
    pub dds_type: String,
    pub answer: Answer,
}

/// Stops the service thread when dropped (with the transport).
pub(super) struct Server {
    closed: Arc<AtomicBool>,
    waker: Arc<mio::Waker>,
}

impl Drop for Server {
    fn drop(&mut self) {
        self.closed.store(true, Ordering::Relaxed);
        let _ = self.waker.wake();
    }
}

const WAKE: Token = Token(usize::MAX);

type Endpoints = Vec<(
    Service,
    SimpleDataReader<RawCdr, RawAdapter>,
    DataWriter<RawCdr, RawAdapter>,
)>;

/// The DDS endpoints this transport serves on.
pub(super) struct Dds<'a> {
    pub dp: &'a rustdds::DomainParticipant,
    pub publisher: &'a rustdds::Publisher,
    pub subscriber: &'a rustdds::Subscriber,
    pub graph: &'a Graph,
    pub matches: Arc<Matches>,
}

/// Creates `services` of node `fqn` (e.g. `/empower/learner`), announces
/// their endpoints in the graph and answers them until dropped.
pub(super) fn start(
    dds: Dds<'_>,
    fqn: &str,
    services: Vec<Service>,
    thread: &str,
) -> Result<Server, TransportError> {
    let poll = Poll::new().map_err(|e| err(thread, e))?;
    let waker = Arc::new(mio::Waker::new(poll.registry(), WAKE).map_err(|e| err("poll", e))?);
    let qos = qos_reliable(16);
    let mut endpoints: Endpoints = Vec::new();
    for (i, s) in services.into_iter().enumerate() {
        let name = s.name;
        let _watched =
            super::watch::arm(|| format!("creating the DDS endpoints of service {name}"));
        let topic = |dir: &str, suffix: &str, part: &str| {
            dds.dp
                .create_topic(
                    format!("{dir}{fqn}/{name}{suffix}"),
                    format!("{}_{part}_", s.dds_type),
                    &qos,
                    TopicKind::NoKey,
                )
                .map_err(|e| err(name, e))
        };
        let mut reader = dds
            .subscriber
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(
                &topic("rq", "Request", "Request")?,
                Some(qos.clone()),
            )
            .map_err(|e| err(name, e))?;
        let writer = dds
            .publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(
                &topic("rr", "Reply", "Response")?,
                Some(qos.clone()),
            )
            .map_err(|e| err(name, e))?;
        poll.registry()
            .register(&mut reader, Token(i), Interest::READABLE)
            .map_err(|e| err(name, e))?;
        dds.graph.change(reader.guid(), true, true);
        dds.graph.change(writer.guid(), false, true);
        endpoints.push((s, reader, writer));
    }
    let closed = Arc::new(AtomicBool::new(false));
    let stop = closed.clone();
    let matches = dds.matches;
    std::thread::Builder::new()
        .name(thread.into())
        .spawn(move || serve(poll, endpoints, &matches, &stop))
        .map_err(|e| err(thread, e))?;
    Ok(Server { closed, waker })
}

/// A reply whose client's reply reader is not matched yet.
struct Pending {
    endpoint: usize,
    id: SampleIdentity,
    reply: Vec<u8>,
    until: Instant,
}

fn serve(mut poll: Poll, endpoints: Endpoints, matches: &Matches, closed: &AtomicBool) {
    let mut events = Events::with_capacity(16);
    let mut pending: Vec<Pending> = Vec::new();
    while !closed.load(Ordering::Relaxed) {
        // While a reply waits for its match, look again every 20 ms.
        let timeout = (!pending.is_empty()).then(|| Duration::from_millis(20));
        if let Err(e) = poll.poll(&mut events, timeout) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return;
            }
        }
        for (i, (service, reader, _)) in endpoints.iter().enumerate() {
            reader.drain_read_notifications();
            while let Ok(Some(cc)) = reader.try_take_one() {
                let mut request = ENCAPSULATION_LE.to_vec();
                request.extend_from_slice(&cc.sample.0);
                let Some(reply) = (service.answer)(&request) else {
                    continue;
                };
                pending.push(Pending {
                    endpoint: i,
                    id: SampleIdentity {
                        writer_guid: cc.writer_guid,
                        sequence_number: cc.sequence_number,
                    },
                    reply,
                    until: Instant::now() + MATCH_WAIT,
                });
            }
        }
        // Replies go out in the order asked, each once its client can
        // hear it (or unmatched when its wait is over: DDS may still
        // deliver it, and the client's own timeout decides).
        let now = Instant::now();
        pending.retain(|p| {
            let writer = &endpoints[p.endpoint].2;
            if !matches.matched_with(writer.guid(), p.id.writer_guid) && now < p.until {
                return true;
            }
            let options = WriteOptionsBuilder::new()
                .related_sample_identity(p.id)
                .source_timestamp(rustdds::Timestamp::now())
                .build();
            let payload = RawCdr(rustdds::bytes::Bytes::copy_from_slice(&p.reply[4..]));
            let _ = writer.write_with_options(payload, options);
            false
        });
    }
}
