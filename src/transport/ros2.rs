//! ROS 2 transport over RustDDS, interoperable with ROS 2: topic
//! `rt/<name>`, type `empower_msgs::msg::dds_::<Type>_`, CDR_LE payloads.
//! Endpoints are plain RustDDS data writers/readers with a pass-through
//! serializer, so the bytes on the wire are exactly the message's CDR
//! encoding; a ros2-client node on the same participant announces the
//! process in the ROS 2 graph. Localhost-only is the default: the
//! participant advertises 127.0.0.1 only and discovers same-host peers by
//! unicast, so nothing leaves the machine.

use super::{RawPublisher, RawSubscriber, Topic, Transport, TransportError};
use mio::{Events, Interest, Poll, Token};
use rustdds::no_key::{
    DataWriter, Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter, SimpleDataReader,
};
use rustdds::{
    policy, DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier, TopicKind,
};
use std::convert::Infallible;
use std::net::Ipv4Addr;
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
}

impl Default for Ros2Config {
    fn default() -> Self {
        Ros2Config {
            domain_id: std::env::var("ROS_DOMAIN_ID")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0),
            localhost_only: true,
            node_name: "empower".into(),
            node_namespace: "/".into(),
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

/// Writers and readers live on two participants: RustDDS does not match
/// endpoints within one participant, and nodes of one process (and the
/// launcher watching them) must hear each other.
pub struct Ros2Transport {
    dp: DomainParticipant,
    dp_readers: DomainParticipant,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
    /// Keeps the process visible in the ROS 2 graph.
    _node: Mutex<Option<ros2_client::dds::Node>>,
}

/// Reliable; latched = transient-local keep-last 1 (the writer keeps at
/// most 1 sample so large weights cannot pile up), streams keep-last `depth`.
fn qos(topic: &Topic) -> QosPolicies {
    let reliable = policy::Reliability::Reliable {
        max_blocking_time: rustdds::Duration::from_millis(2000),
    };
    if topic.qos.latched {
        QosPolicyBuilder::new()
            .reliability(reliable)
            .durability(policy::Durability::TransientLocal)
            .history(policy::History::KeepLast {
                depth: topic.qos.depth.max(1) as i32,
            })
            .resource_limits(policy::ResourceLimits {
                max_samples: 1,
                max_instances: 1,
                max_samples_per_instance: 1,
            })
            .build()
    } else {
        // Reliable streams must not evict unacknowledged samples while
        // repairs are pending: keep a deep history on both ends.
        QosPolicyBuilder::new()
            .reliability(reliable)
            .durability(policy::Durability::Volatile)
            .history(policy::History::KeepLast {
                depth: (topic.qos.depth.max(1024)) as i32,
            })
            .build()
    }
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
            b.build().map_err(|e| err("participant", e))
        };
        let dp = participant()?;
        let dp_readers = participant()?;
        let base = QosPolicyBuilder::new().build();
        let publisher = dp
            .create_publisher(&base)
            .map_err(|e| err("publisher", e))?;
        let subscriber = dp_readers
            .create_subscriber(&base)
            .map_err(|e| err("subscriber", e))?;
        // The graph announcement is a courtesy; transport works without it.
        let node = ros2_client::dds::Context::from_domain_participant(dp.clone())
            .ok()
            .and_then(|ctx| {
                let name = ros2_client::NodeName::new(&cfg.node_namespace, &cfg.node_name).ok()?;
                ctx.new_node(
                    name,
                    ros2_client::NodeOptions::new()
                        .enable_rosout(false)
                        .start_parameter_services(false),
                )
                .ok()
            });
        Ok(Ros2Transport {
            dp,
            dp_readers,
            publisher,
            subscriber,
            _node: Mutex::new(node),
        })
    }

    fn dds_topic(&self, topic: &Topic, readers: bool) -> Result<rustdds::Topic, TransportError> {
        let dp = if readers { &self.dp_readers } else { &self.dp };
        dp.create_topic(
            format!("rt{}", topic.name),
            dds_type(&topic.ros_type),
            &qos(topic),
            TopicKind::NoKey,
        )
        .map_err(|e| err(&topic.name, e))
    }
}

struct Ros2Publisher {
    writer: DataWriter<RawCdr, RawAdapter>,
    topic: String,
    last_write: Option<Instant>,
}

impl RawPublisher for Ros2Publisher {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        super::check_size(&self.topic, bytes)?;
        if bytes.len() < 4 {
            return Err(err(&self.topic, "message shorter than its CDR header"));
        }
        let payload = rustdds::bytes::Bytes::copy_from_slice(&bytes[4..]);
        self.last_write = Some(Instant::now());
        self.writer
            .write(RawCdr(payload), None)
            .map_err(|e| err(&self.topic, e))
    }
}

impl Drop for Ros2Publisher {
    /// A node that exits right after its last publish would take samples
    /// with it: once a writer is gone, readers drop what they have not yet
    /// taken from it (the last evaluation of a run went missing from the
    /// bag now and then). Keep the writer for a second after its last
    /// sample, and until its readers acknowledged (bounded).
    fn drop(&mut self) {
        let _ = self
            .writer
            .wait_for_acknowledgments(std::time::Duration::from_millis(2000));
        if let Some(t) = self.last_write {
            let linger = Duration::from_millis(1000);
            std::thread::sleep(linger.saturating_sub(t.elapsed()));
        }
    }
}

struct Ros2Subscriber {
    reader: SimpleDataReader<RawCdr, RawAdapter>,
    poll: Poll,
    events: Events,
    topic: String,
    /// RustDDS replays a transient-local writer's whole history to a late
    /// joiner; keep-last 1 is enforced here by returning the newest.
    latched: bool,
    /// Nothing received yet: the first sample of a latched topic may be the
    /// head of such a replay, so only then is the rest of the burst awaited.
    first: bool,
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

impl Ros2Subscriber {
    /// After one sample of a latched topic: whatever else is already there
    /// (and, for the first sample, whatever else arrives in the same
    /// replay burst), returning the newest.
    fn newest(&mut self, mut m: Vec<u8>) -> Result<Vec<u8>, TransportError> {
        let wait = std::mem::replace(&mut self.first, false);
        loop {
            let mut more = false;
            self.reader.drain_read_notifications();
            while let Some(n) = self.take()? {
                m = n;
                more = true;
            }
            if !more {
                if !wait {
                    return Ok(m);
                }
                self.poll
                    .poll(&mut self.events, Some(Duration::from_millis(20)))
                    .map_err(|e| err(&self.topic, e))?;
                self.reader.drain_read_notifications();
                match self.take()? {
                    Some(n) => m = n,
                    None => return Ok(m),
                }
            }
        }
    }
}

impl RawSubscriber for Ros2Subscriber {
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.reader.drain_read_notifications();
            if let Some(m) = self.take()? {
                if self.latched {
                    return self.newest(m).map(Some);
                }
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Edge-triggered readiness: bounded waits re-check regardless.
            self.poll
                .poll(&mut self.events, Some(left.min(Duration::from_millis(20))))
                .map_err(|e| err(&self.topic, e))?;
        }
    }
}

impl Transport for Ros2Transport {
    fn name(&self) -> &'static str {
        "ros2"
    }

    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError> {
        let t = self.dds_topic(topic, false)?;
        let writer = self
            .publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(&t, Some(qos(topic)))
            .map_err(|e| err(&topic.name, e))?;
        Ok(Box::new(Ros2Publisher {
            writer,
            topic: topic.name.clone(),
            last_write: None,
        }))
    }

    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError> {
        let t = self.dds_topic(topic, true)?;
        let reader = self
            .subscriber
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(&t, Some(qos(topic)))
            .map_err(|e| err(&topic.name, e))?;
        let mut reader = reader;
        let poll = Poll::new().map_err(|e| err(&topic.name, e))?;
        poll.registry()
            .register(&mut reader, Token(0), Interest::READABLE)
            .map_err(|e| err(&topic.name, e))?;
        Ok(Box::new(Ros2Subscriber {
            reader,
            poll,
            events: Events::with_capacity(8),
            topic: topic.name.clone(),
            latched: topic.qos.latched && topic.qos.depth <= 1,
            first: true,
        }))
    }
}
