//! ROS 2 transport over RustDDS, interoperable with ROS 2: topic
//! `rt/<name>`, type `empower_msgs::msg::dds_::<Type>_`, CDR_LE payloads.
//! Endpoints are plain RustDDS data writers/readers with a pass-through
//! serializer, so the bytes on the wire are exactly the message's CDR
//! encoding. The process announces itself in the ROS 2 graph as rmw
//! implementations do: one node (the transport's name and namespace) in
//! `ros_discovery_info`, with every reader and writer it creates, so
//! `ros2 node info` attaches the topics to the node. Localhost-only is the default: the
//! participant advertises 127.0.0.1 only and discovers same-host peers by
//! unicast, so nothing leaves the machine.
//!
//! Every reader of a transport is registered with one mio `Poll` (plus a
//! mio `Waker`), so a node waits on all its inputs at once. RustDDS's
//! reliable writers apply backpressure: a write waits while a matched
//! reader has not acknowledged (a reader whose process died stays matched
//! until its participant's lease, 50 s for RustDDS peers, runs out); such
//! a write is retried, never treated as a failure, until the transport
//! closes. A publisher of a never-waiting topic (`Qos::never_waits`: one
//! env worker's weights) hands its writes to a sender thread instead
//! (`newest`), so that a reader behind a cut link holds back only itself.

mod lifecycle;
mod params;
mod services;
pub mod watch;

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError, Waker};
use mio::{Events, Interest, Poll, Token};
use ros2_client::entities_info::{NodeEntitiesInfo, ParticipantEntitiesInfo};
use ros2_client::gid::Gid;
use rustdds::no_key::{
    DataWriter, Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter, SimpleDataReader,
};
use rustdds::CDRSerializerAdapter;
use rustdds::{
    policy, DomainParticipant, DomainParticipantBuilder, DomainParticipantStatusEvent, QosPolicies,
    QosPolicyBuilder, RTPSEntity, RepresentationIdentifier, StatusEvented, TopicKind, GUID,
};
use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::convert::Infallible;
use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The CDR payload after the 4-byte encapsulation header.
#[derive(Clone)]
pub struct RawCdr(pub rustdds::bytes::Bytes);

impl std::fmt::Debug for RawCdr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RawCdr({} bytes)", self.0.len())
    }
}

/// Writes and reads payload bytes verbatim.
pub struct RawAdapter;

impl SerializerAdapter<RawCdr> for RawAdapter {
    type Error = Infallible;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(v: &RawCdr) -> Result<rustdds::bytes::Bytes, Infallible> {
        Ok(v.0.clone())
    }
}

impl DeserializerAdapter<RawCdr> for RawAdapter {
    type Error = Infallible;
    type Decoded = RawCdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[RepresentationIdentifier::CDR_LE]
    }
    fn transform_decoded(d: RawCdr) -> RawCdr {
        d
    }
}

#[derive(Clone)]
pub struct RawDecoder;

impl<'de> Decode<'de, RawCdr> for RawDecoder {
    type Error = Infallible;
    fn decode_bytes(self, b: &'de [u8], _: RepresentationIdentifier) -> Result<RawCdr, Infallible> {
        Ok(RawCdr(rustdds::bytes::Bytes::copy_from_slice(b)))
    }
}

impl DefaultDecoder<RawCdr> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

/// ros2 backend settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Config {
    /// DDS domain (ROS_DOMAIN_ID).
    pub domain_id: u16,
    /// Restrict DDS to 127.0.0.1 (default on).
    pub localhost_only: bool,
    /// ROS 2 node name and namespace announced in the graph.
    pub node_name: String,
    pub node_namespace: String,
    /// DDS Security on, with this enclave's files (SROS2's names:
    /// `cert.pem`, `key.pem`, `identity_ca.cert.pem`,
    /// `permissions_ca.cert.pem`, `governance.p7s`, `permissions.p7s`).
    pub enclave: Option<std::path::PathBuf>,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Ros2Config {
            domain_id: 0,
            localhost_only: true,
            node_name: "empower".into(),
            node_namespace: "/".into(),
            enclave: None,
        }
    }
}

fn err(topic: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Backend {
        backend: "ros2",
        topic: topic.to_string(),
        message: format!("{e:?}"),
    }
}

/// The poll set every reader of a transport is registered with.
struct Reactor {
    poll: Mutex<(Poll, Events)>,
    /// Bumped after every poll, so that threads that could not poll
    /// themselves (another one held the poll set) look again too.
    polls: Mutex<u64>,
    polled: std::sync::Condvar,
    registry: mio::Registry,
    waker: Arc<mio::Waker>,
    next_token: AtomicUsize,
}

const WAKE_TOKEN: Token = Token(usize::MAX);

impl Reactor {
    fn new() -> Result<Reactor, TransportError> {
        let poll = Poll::new().map_err(|e| err("poll", e))?;
        let registry = poll.registry().try_clone().map_err(|e| err("poll", e))?;
        let waker =
            Arc::new(mio::Waker::new(poll.registry(), WAKE_TOKEN).map_err(|e| err("poll", e))?);
        Ok(Reactor {
            poll: Mutex::new((poll, Events::with_capacity(64))),
            polls: Mutex::new(0),
            polled: std::sync::Condvar::new(),
            registry,
            waker,
            next_token: AtomicUsize::new(0),
        })
    }

    fn wait(&self, timeout: Duration) -> Result<(), TransportError> {
        let mut g = match self.poll.try_lock() {
            Ok(g) => g,
            Err(std::sync::TryLockError::WouldBlock) => {
                // Another thread polls: wake when it does.
                let n = self.polls.lock().map_err(|_| TransportError::Closed)?;
                let start = *n;
                let _ = self
                    .polled
                    .wait_timeout_while(n, timeout, |n| *n == start)
                    .map_err(|_| TransportError::Closed)?;
                return Ok(());
            }
            Err(_) => return Err(TransportError::Closed),
        };
        let (poll, events) = &mut *g;
        let r = match poll.poll(events, Some(timeout)) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(()),
            Err(e) => Err(err("poll", e)),
        };
        drop(g);
        if let Ok(mut n) = self.polls.lock() {
            *n += 1;
            self.polled.notify_all();
        }
        r
    }
}

/// Which remote endpoints each local endpoint is matched with, from the
/// participants' status events (per-endpoint status channels hold only 4
/// events and drop the rest).
struct Matches {
    listener: rustdds::DomainParticipantStatusListener,
    by_local: Mutex<BTreeMap<GUID, BTreeSet<GUID>>>,
}

impl Matches {
    fn count(&self, local: GUID) -> usize {
        let Ok(mut m) = self.by_local.lock() else {
            return 0;
        };
        while let Some(ev) = self.listener.try_recv_status() {
            match ev {
                DomainParticipantStatusEvent::RemoteReaderMatched {
                    local_writer: a,
                    remote_reader: b,
                }
                | DomainParticipantStatusEvent::RemoteWriterMatched {
                    local_reader: a,
                    remote_writer: b,
                } => {
                    m.entry(a).or_default().insert(b);
                }
                DomainParticipantStatusEvent::ReaderLost { guid, .. }
                | DomainParticipantStatusEvent::WriterLost { guid, .. } => {
                    for set in m.values_mut() {
                        set.remove(&guid);
                    }
                }
                DomainParticipantStatusEvent::ParticipantLost { id, .. } => {
                    for set in m.values_mut() {
                        set.retain(|g| g.prefix != id);
                    }
                }
                _ => {}
            }
        }
        m.get(&local).map_or(0, |s| s.len())
    }

    /// Whether `local` is matched with an endpoint of the participant that
    /// `remote` belongs to.
    fn matched_with(&self, local: GUID, remote: GUID) -> bool {
        self.count(local);
        self.by_local.lock().is_ok_and(|m| {
            m.get(&local)
                .is_some_and(|s| s.iter().any(|g| g.prefix == remote.prefix))
        })
    }
}

/// Publications of a transport's own publishers, handed to its own
/// subscribers of the same topic in process (DDS does not match endpoints
/// within one participant; the other backends deliver within a process too).
#[derive(Default)]
struct Loopback {
    topics: Mutex<HashMap<String, LoopTopic>>,
}

type LoopQueue = Arc<Mutex<VecDeque<Vec<u8>>>>;

#[derive(Default)]
struct LoopTopic {
    queues: Vec<std::sync::Weak<Mutex<VecDeque<Vec<u8>>>>>,
    publishers: usize,
    /// Latched topics: the newest, for a subscriber that comes later.
    last: Option<Vec<u8>>,
}

impl Loopback {
    fn deliver(&self, topic: &Topic, bytes: &[u8]) -> bool {
        let Ok(mut t) = self.topics.lock() else {
            return false;
        };
        let Some(st) = t.get_mut(&topic.name) else {
            return false;
        };
        if topic.qos.latched {
            st.last = Some(bytes.to_vec());
        }
        st.queues.retain(|q| q.strong_count() > 0);
        let mut any = false;
        for q in st.queues.iter().filter_map(|q| q.upgrade()) {
            if let Ok(mut q) = q.lock() {
                if topic.qos.keep_last() {
                    while q.len() >= topic.qos.depth.max(1) {
                        q.pop_front();
                    }
                }
                q.push_back(bytes.to_vec());
                any = true;
            }
        }
        any
    }

    fn subscribe(&self, topic: &Topic) -> LoopQueue {
        let q: LoopQueue = Arc::default();
        if let Ok(mut t) = self.topics.lock() {
            let st = t.entry(topic.name.clone()).or_default();
            if let (true, Some(last), Ok(mut g)) = (topic.qos.latched, &st.last, q.lock()) {
                g.push_back(last.clone());
            }
            st.queues.push(Arc::downgrade(&q));
        }
        q
    }

    fn subscribers(&self, topic: &str) -> usize {
        self.topics.lock().map_or(0, |t| {
            t.get(topic).map_or(0, |st| {
                st.queues.iter().filter(|q| q.strong_count() > 0).count()
            })
        })
    }

    fn publishers(&self, topic: &str) -> usize {
        self.topics
            .lock()
            .map_or(0, |t| t.get(topic).map_or(0, |st| st.publishers))
    }

    fn add_publisher(&self, topic: &str, delta: isize) {
        if let Ok(mut t) = self.topics.lock() {
            let st = t.entry(topic.to_string()).or_default();
            st.publishers = st.publishers.saturating_add_signed(delta);
        }
    }
}

/// This process's entry in the ROS 2 graph: the `ros_discovery_info`
/// message (`rmw_dds_common/msg/ParticipantEntitiesInfo`, transient local)
/// that maps DDS endpoints to ROS nodes, republished whenever an endpoint
/// comes or goes. A thread of its own writes the newest state, retrying
/// while a reader has not acknowledged the previous one (a keep-last-1
/// RustDDS writer does not overwrite an unacknowledged sample), so creating
/// an endpoint never waits on a graph reader.
struct Graph {
    state: Arc<(Mutex<GraphState>, std::sync::Condvar)>,
}

#[derive(Default)]
struct GraphState {
    readers: Vec<Gid>,
    writers: Vec<Gid>,
    /// Changed since last written.
    dirty: bool,
    closed: bool,
}

/// A ROS node name from a node's name: characters ROS does not allow
/// become `_`, and a leading digit gets an `n` before it.
fn ros_node_name(namespace: &str, name: &str) -> ros2_client::NodeName {
    let mut base: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if base.is_empty() || base.starts_with(|c: char| c.is_ascii_digit()) {
        base.insert(0, 'n');
    }
    ros2_client::NodeName::new(namespace, &base)
        .or_else(|_| ros2_client::NodeName::new("/", &base))
        .or_else(|_| ros2_client::NodeName::new("/", "empower"))
        .expect("a plain name is valid")
}

impl Graph {
    fn new(
        dp: &DomainParticipant,
        publisher: &rustdds::Publisher,
        cfg: &Ros2Config,
    ) -> Result<Graph, TransportError> {
        use ros2_client::builtin_topics::ros_discovery;
        let name = ros_node_name(&cfg.node_namespace, &cfg.node_name);
        let _watched = watch::arm(|| "creating the DDS writer of ros_discovery_info".into());
        let topic = dp
            .create_topic(
                ros_discovery::TOPIC_NAME.to_string(),
                ros_discovery::TYPE_NAME.to_string(),
                &ros_discovery::QOS_PUB,
                TopicKind::NoKey,
            )
            .map_err(|e| err("ros_discovery_info", e))?;
        let writer: DataWriter<
            ParticipantEntitiesInfo,
            CDRSerializerAdapter<ParticipantEntitiesInfo>,
        > = publisher
            .create_datawriter_no_key(&topic, None)
            .map_err(|e| err("ros_discovery_info", e))?;
        let participant = Gid::from(dp.guid());
        let state = Arc::new((
            Mutex::new(GraphState {
                // The announcement's own writer belongs to the node too.
                writers: vec![Gid::from(writer.guid())],
                dirty: true,
                ..Default::default()
            }),
            std::sync::Condvar::new(),
        ));
        let st = state.clone();
        std::thread::Builder::new()
            .name("ros-graph".into())
            .spawn(move || {
                let (lock, cv) = &*st;
                let Ok(mut g) = lock.lock() else { return };
                loop {
                    while !g.dirty && !g.closed {
                        let Ok(n) = cv.wait(g) else { return };
                        g = n;
                    }
                    if g.closed {
                        return;
                    }
                    let mut node = NodeEntitiesInfo::new(name.clone());
                    g.readers.iter().for_each(|r| node.add_reader(*r));
                    g.writers.iter().for_each(|w| node.add_writer(*w));
                    g.dirty = false;
                    drop(g);
                    let info = ParticipantEntitiesInfo::new(participant, vec![node]);
                    let written = writer.write(info, None).is_ok();
                    let Ok(n) = lock.lock() else { return };
                    g = n;
                    if !written {
                        // Not acknowledged yet: try again shortly, or at
                        // the next change.
                        g.dirty = true;
                        let Ok((n, _)) = cv.wait_timeout(g, Duration::from_millis(50)) else {
                            return;
                        };
                        g = n;
                    }
                }
            })
            .map_err(|e| err("ros_discovery_info", e))?;
        Ok(Graph { state })
    }

    fn change(&self, guid: GUID, reader: bool, add: bool) {
        let (lock, cv) = &*self.state;
        if let Ok(mut g) = lock.lock() {
            let gid = Gid::from(guid);
            let list = if reader {
                &mut g.readers
            } else {
                &mut g.writers
            };
            list.retain(|x| *x != gid);
            if add {
                list.push(gid);
            }
            g.dirty = true;
            cv.notify_all();
        }
    }
}

impl Drop for Graph {
    fn drop(&mut self) {
        let (lock, cv) = &*self.state;
        if let Ok(mut g) = lock.lock() {
            g.closed = true;
            cv.notify_all();
        }
    }
}

/// One DDS participant per transport (per node process). RustDDS does not
/// match endpoints within one participant, so a transport does not hear its
/// own publications (no node needs to). One participant, not two: with
/// `localhost_only`, same-host discovery probes 12 well-known participant
/// slots per domain, so every participant counts (a run of 5 nodes and a
/// launcher takes 6).
pub struct Ros2Transport {
    dp: DomainParticipant,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
    reactor: Arc<Reactor>,
    closing: Arc<AtomicBool>,
    matches: Arc<Matches>,
    loopback: Arc<Loopback>,
    graph: Arc<Graph>,
    retired: Retired,
    /// The node's fully qualified ROS name (`/empower/learner`).
    node: String,
    /// DDS Security on: payloads are padded to a multiple of 4 bytes.
    secure: bool,
    parameters: Mutex<Option<services::Server>>,
    lifecycle: Mutex<Option<services::Server>>,
}

/// Reliable everywhere. Latched = transient-local keep-last 1 (a late
/// joiner gets the newest sample); streams keep a deep history on both
/// ends, so that unacknowledged samples are not evicted while repairs are
/// pending (the writer's history depth is also RustDDS's send window).
fn qos(topic: &Topic) -> QosPolicies {
    let reliable = policy::Reliability::Reliable {
        // Short: a write that cannot be admitted returns, and is retried
        // by us while the transport is open.
        max_blocking_time: rustdds::Duration::from_millis(100),
    };
    if topic.qos.latched {
        QosPolicyBuilder::new()
            .reliability(reliable)
            .durability(policy::Durability::TransientLocal)
            .history(policy::History::KeepLast {
                depth: topic.qos.depth.max(1) as i32,
            })
            .build()
    } else {
        // Lossy topics too: RustDDS's reliable writers never overwrite an
        // unacknowledged sample, so the deep window only has to outlast a
        // dead reader's lease for a 1 Hz status stream.
        QosPolicyBuilder::new()
            .reliability(reliable)
            .durability(policy::Durability::Volatile)
            .history(policy::History::KeepLast {
                depth: (topic.qos.depth.max(1024)) as i32,
            })
            .build()
    }
}

/// The Deadline a writer offers, which sets RustDDS's repair pacing (a
/// fifth of it between repair rounds to a reader, at least 1 ms; 10 ms
/// without one): nothing promises or checks a sample this often.
const REPAIR_DEADLINE_MS: i64 = 5;
/// The liveliness lease a writer offers (manual by topic), which sets
/// RustDDS's heartbeat period (a third of it; 1 s without, 100 ms while a
/// reader is behind): a reader learns of a lost last sample within 20 ms.
/// RustDDS readers do not expire a writer by it; a ROS 2 reader of the
/// default QoS (automatic, infinite) matches it.
const HEARTBEAT_LEASE_MS: i64 = 60;

/// Repair that keeps up with a lossy link: at 5 % random UDP loss the ros2
/// quickstart ran at ≈ 1.4 % of its clean rate with RustDDS's default
/// pacing, at ≈ 21 % with this (`docs/performance.md`, `tests/lossy.rs`).
fn fast_repair() -> QosPolicies {
    QosPolicyBuilder::new()
        .deadline(policy::Deadline(rustdds::Duration::from_millis(
            REPAIR_DEADLINE_MS,
        )))
        .liveliness(policy::Liveliness::ManualByTopic {
            lease_duration: rustdds::Duration::from_millis(HEARTBEAT_LEASE_MS),
        })
        .build()
}

/// A writer's QoS: the topic's with [`fast_repair`]; for a never-waiting topic also a send
/// window of one sample (RustDDS's default lets 8192 go out
/// unacknowledged), so that a reader that acknowledges nothing shows at
/// the next write: it cannot be admitted, and the sender thread's
/// message waits (`blocked_for`).
fn qos_writer(topic: &Topic) -> QosPolicies {
    let q = qos(topic).modify_by(&fast_repair());
    if !topic.qos.never_waits {
        return q;
    }
    let one = QosPolicyBuilder::new()
        .resource_limits(policy::ResourceLimits {
            max_samples: 1,
            max_instances: 1,
            max_samples_per_instance: 1,
        })
        .build();
    q.modify_by(&one)
}

/// Reliable, volatile, keep-last `depth` (ROS 2's services profile).
fn qos_reliable(depth: i32) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(100),
        })
        .durability(policy::Durability::Volatile)
        .history(policy::History::KeepLast { depth })
        .build()
}

/// `empower_msgs/msg/X` → `empower_msgs::msg::dds_::X_`.
fn dds_type(ros_type: &str) -> String {
    let parts: Vec<&str> = ros_type.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] => format!("{pkg}::{kind}::dds_::{name}_"),
        _ => ros_type.to_string(),
    }
}

impl Ros2Transport {
    pub fn new(cfg: &Ros2Config) -> Result<Ros2Transport, TransportError> {
        let participant = || {
            // Large socket buffers: a 1 MB sample is ~4000 DDS fragments,
            // and a dropped burst costs 200 ms NACK rounds (the kernel caps
            // these at net.core.{r,w}mem_max; .ci/run raises them).
            let mut b = DomainParticipantBuilder::new(cfg.domain_id)
                .socket_send_buffer_size(32 << 20)
                .socket_receive_buffer_size(32 << 20);
            if cfg.localhost_only {
                b = b.with_only_networks([Ipv4Addr::LOCALHOST]);
            }
            if let Some(dir) = &cfg.enclave {
                b = b.builtin_security(
                    rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                        dir,
                        String::new(),
                    ),
                );
            }
            b.build().map_err(|e| match &cfg.enclave {
                Some(dir) => TransportError::Setup {
                    backend: "ros2",
                    message: format!("DDS Security with enclave {}: {e:?}", dir.display()),
                },
                None => err("participant", e),
            })
        };
        let dp = participant()?;
        let base = QosPolicyBuilder::new().build();
        let publisher = dp
            .create_publisher(&base)
            .map_err(|e| err("publisher", e))?;
        let subscriber = dp
            .create_subscriber(&base)
            .map_err(|e| err("subscriber", e))?;
        let graph = Arc::new(Graph::new(&dp, &publisher, cfg)?);
        let matches = Arc::new(Matches {
            listener: dp.status_listener(),
            by_local: Mutex::new(BTreeMap::new()),
        });
        Ok(Ros2Transport {
            matches,
            loopback: Arc::default(),
            secure: cfg.enclave.is_some(),
            dp,
            publisher,
            subscriber,
            reactor: Arc::new(Reactor::new()?),
            closing: Arc::new(AtomicBool::new(false)),
            graph,
            retired: Arc::default(),
            node: ros_node_name(&cfg.node_namespace, &cfg.node_name).fully_qualified_name(),
            parameters: Mutex::new(None),
            lifecycle: Mutex::new(None),
        })
    }

    fn dds_topic(&self, topic: &Topic) -> Result<rustdds::Topic, TransportError> {
        self.dp
            .create_topic(
                format!("rt{}", topic.name),
                dds_type(&topic.ros_type),
                &qos(topic),
                TopicKind::NoKey,
            )
            .map_err(|e| err(&topic.name, e))
    }
}

struct Ros2Publisher {
    writer: Option<DataWriter<RawCdr, RawAdapter>>,
    retired: Retired,
    graph: Arc<Graph>,
    topic: String,
    spec: Topic,
    matches: Arc<Matches>,
    closing: Arc<AtomicBool>,
    loopback: Arc<Loopback>,
    waker: Arc<mio::Waker>,
    /// Pad payloads to a multiple of 4 bytes (secure runs; see `payload`).
    pad: bool,
}

/// Writers whose publisher was dropped, kept in the participant until the
/// transport goes: a RustDDS 0.15 reader forgets the samples of a deleted
/// writer that it has received and acknowledged but not yet handed out
/// (`remove_writer_proxy` drops the writer's reliable marker), so the last
/// messages of a node that ends would be lost to a busy subscriber. Kept,
/// the writer also goes on repairing what a reader lost.
type Retired = Arc<Mutex<Vec<DataWriter<RawCdr, RawAdapter>>>>;

impl Drop for Ros2Publisher {
    fn drop(&mut self) {
        self.loopback.add_publisher(&self.topic, -1);
        self.graph.change(self.writer().guid(), false, false);
        if let (Some(w), Ok(mut r)) = (self.writer.take(), self.retired.lock()) {
            r.push(w);
        }
    }
}

impl Ros2Publisher {
    fn writer(&self) -> &DataWriter<RawCdr, RawAdapter> {
        self.writer.as_ref().expect("taken only on drop")
    }

    /// The DDS payload of a CDR message (its body, after the 4-byte
    /// header). Secure runs pad it with zeros to a multiple of 4 bytes:
    /// RustDDS 0.15.1 pads a DATA submessage's payload to 4 bytes and its
    /// AES-GCM decoding then reads the footer from the padded end, so an
    /// encrypted payload of another length never decrypts. CDR readers
    /// ignore trailing bytes (ours take up to 3).
    fn payload(&self, bytes: &[u8]) -> RawCdr {
        let body = &bytes[4..];
        let pad = if self.pad {
            (4 - body.len() % 4) % 4
        } else {
            0
        };
        let mut v = rustdds::bytes::BytesMut::with_capacity(body.len() + pad);
        v.extend_from_slice(body);
        v.resize(body.len() + pad, 0);
        RawCdr(v.freeze())
    }

    /// A message DDS can carry: within the size limit, with its CDR header.
    fn check(&self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic, bytes.len())?;
        if bytes.len() < 4 {
            return Err(err(&self.topic, "message shorter than its CDR header"));
        }
        Ok(())
    }

    /// To this process's own subscribers of the topic.
    fn deliver_here(&self, bytes: &[u8]) {
        if self.loopback.deliver(&self.spec, bytes) {
            let _ = self.waker.wake();
        }
    }
}

impl RawPublisher for Ros2Publisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.check(bytes)?;
        self.deliver_here(bytes);
        let mut payload = self.payload(bytes);
        loop {
            match self.writer().write(payload, None) {
                Ok(()) => return Ok(()),
                // Backpressure (a reader has not acknowledged yet): retry.
                Err(rustdds::dds::WriteError::WouldBlock { data }) => {
                    // A lossy stream (statuses, repeated every second)
                    // never makes its publisher wait on a stuck reader:
                    // this one is dropped, the next one carries the news.
                    if self.spec.qos.lossy && !self.spec.qos.latched {
                        return Ok(());
                    }
                    if self.closing.load(Ordering::Relaxed) {
                        return Err(TransportError::Closed);
                    }
                    payload = data;
                }
                Err(e) => return Err(err(&self.topic, e)),
            }
        }
    }

    /// One write, waiting at most the QoS's blocking time for room; this
    /// process's own subscribers get the message once DDS took it.
    fn try_publish(&mut self, bytes: &[u8]) -> Result<bool, TransportError> {
        self.check(bytes)?;
        if self.closing.load(Ordering::Relaxed) {
            return Err(TransportError::Closed);
        }
        let payload = self.payload(bytes);
        match self.writer().write(payload, None) {
            Ok(()) => {
                self.deliver_here(bytes);
                Ok(true)
            }
            Err(rustdds::dds::WriteError::WouldBlock { .. }) => Ok(false),
            Err(e) => Err(err(&self.topic, e)),
        }
    }

    fn matched(&mut self) -> usize {
        self.matches.count(self.writer().guid()) + self.loopback.subscribers(&self.topic)
    }

    fn flush(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        self.writer()
            .wait_for_acknowledgments(timeout)
            .map_err(|e| err(&self.topic, e))
    }
}

struct Ros2Subscriber {
    reader: SimpleDataReader<RawCdr, RawAdapter>,
    graph: Arc<Graph>,
    reactor: Arc<Reactor>,
    topic: String,
    /// Keep-last 1: of what is waiting, only the newest is returned.
    latched: bool,
    matches: Arc<Matches>,
    loopback: Arc<Loopback>,
    /// This process's own publications on the topic.
    local: LoopQueue,
}

impl Ros2Subscriber {
    fn take(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        match self.reader.try_take_one() {
            Ok(Some(cc)) => {
                let payload = cc.sample.0;
                let mut v = Vec::with_capacity(payload.len() + 4);
                v.extend_from_slice(&crate::msgs::cdr::ENCAPSULATION_LE);
                v.extend_from_slice(&payload);
                Ok(Some(v))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(err(&self.topic, e)),
        }
    }
}

impl Drop for Ros2Subscriber {
    fn drop(&mut self) {
        let _ = self.reactor.registry.deregister(&mut self.reader);
        self.graph.change(self.reader.guid(), true, false);
    }
}

impl RawSubscriber for Ros2Subscriber {
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        if let Some(m) = self.local.lock().ok().and_then(|mut q| q.pop_front()) {
            return Ok(Some(m));
        }
        self.reader.drain_read_notifications();
        let Some(mut m) = self.take()? else {
            return Ok(None);
        };
        if self.latched {
            while let Some(n) = self.take()? {
                m = n;
            }
        }
        Ok(Some(m))
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.reactor.wait(left)?;
        }
    }

    fn matched(&mut self) -> usize {
        self.matches.count(self.reader.guid()) + self.loopback.publishers(&self.topic)
    }
}

impl Ros2Transport {
    /// The endpoints the node's services are served on.
    fn dds(&self) -> services::Dds<'_> {
        services::Dds {
            dp: &self.dp,
            publisher: &self.publisher,
            subscriber: &self.subscriber,
            graph: &self.graph,
            matches: self.matches.clone(),
        }
    }
}

impl Transport for Ros2Transport {
    fn name(&self) -> &'static str {
        "ros2"
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        let _watched = watch::arm(|| format!("creating a DDS writer of {}", topic.name));
        let t = self.dds_topic(topic)?;
        let writer = self
            .publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(&t, Some(qos_writer(topic)))
            .map_err(|e| err(&topic.name, e))?;
        self.loopback.add_publisher(&topic.name, 1);
        self.graph.change(writer.guid(), false, true);
        let p = Box::new(Ros2Publisher {
            graph: self.graph.clone(),
            writer: Some(writer),
            retired: self.retired.clone(),
            topic: topic.name.clone(),
            spec: topic.clone(),
            matches: self.matches.clone(),
            closing: self.closing.clone(),
            loopback: self.loopback.clone(),
            waker: self.reactor.waker.clone(),
            pad: self.secure,
        });
        if topic.qos.never_waits && topic.qos.latched {
            return Ok(Box::new(super::newest::NewestPublisher::new(
                p,
                &topic.name,
            )?));
        }
        Ok(p)
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let _watched = watch::arm(|| format!("creating a DDS reader of {}", topic.name));
        watch::injected_stall(&self.node, &topic.name);
        let t = self.dds_topic(topic)?;
        let mut reader = self
            .subscriber
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(&t, Some(qos(topic)))
            .map_err(|e| err(&topic.name, e))?;
        let token = Token(self.reactor.next_token.fetch_add(1, Ordering::Relaxed));
        self.reactor
            .registry
            .register(&mut reader, token, Interest::READABLE)
            .map_err(|e| err(&topic.name, e))?;
        self.graph.change(reader.guid(), true, true);
        let mut sub = Ros2Subscriber {
            graph: self.graph.clone(),
            reader,
            reactor: self.reactor.clone(),
            topic: topic.name.clone(),
            latched: topic.qos.latched && topic.qos.depth <= 1,
            matches: self.matches.clone(),
            loopback: self.loopback.clone(),
            local: self.loopback.subscribe(topic),
        };
        // RustDDS keeps one sample cache per topic and participant, and a
        // new reader starts reading it from the beginning: a subscriber
        // made after an earlier one of the same topic would get what that
        // one received (a finished run's statuses). Volatile means from
        // now on: skip what is already there. (Latched topics keep it: a
        // late joiner gets the newest sample anyway.)
        if !topic.qos.latched {
            while sub.take()?.is_some() {}
        }
        Ok(Box::new(sub))
    }

    fn wait(&self, timeout: Duration) -> Result<(), TransportError> {
        self.reactor.wait(timeout)
    }

    fn waker(&self) -> Waker {
        let w = self.reactor.waker.clone();
        Waker::new(move || {
            let _ = w.wake();
        })
    }

    fn close(&self) {
        self.closing.store(true, Ordering::Relaxed);
        let _ = self.reactor.waker.wake();
    }

    fn serve_parameters(
        &self,
        parameters: Vec<crate::msgs::parameters::Parameter>,
    ) -> Result<(), TransportError> {
        let server = params::start(self.dds(), &self.node, parameters)?;
        // A second call replaces the first set (its thread ends).
        if let Ok(mut p) = self.parameters.lock() {
            *p = Some(server);
        }
        Ok(())
    }

    fn serve_lifecycle(
        &self,
        state: Arc<crate::transport::LifecycleCell>,
    ) -> Result<(), TransportError> {
        let server = lifecycle::start(self.dds(), &self.node, state)?;
        if let Ok(mut l) = self.lifecycle.lock() {
            *l = Some(server);
        }
        Ok(())
    }
}
