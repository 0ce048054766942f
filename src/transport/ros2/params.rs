//! Read-only ROS 2 parameter services for the transport's node: the six
//! `rcl_interfaces` services that `ros2 param list/get/describe/dump` and
//! rqt call (`rq/<node>/<service>Request`, `rr/<node>/<service>Reply`),
//! answered from a thread of their own so that a busy node still answers.
//!
//! Request/reply as rmw_fastrtps maps it (the "enhanced" mapping of DDS-RPC):
//! plain CDR payloads; a reply carries the request's sample identity (its
//! writer and sequence number) as `related_sample_identity` inline QoS,
//! which is how the client pairs it with its request. A reply is written
//! once the client's reply reader is matched (it is announced with the
//! request writer, but may be discovered a moment later): a reliable,
//! volatile write is not delivered to a reader matched after it.

use super::{err, qos_reliable, Graph, Matches, RawAdapter, RawCdr};
use crate::msgs::cdr::ENCAPSULATION_LE;
use crate::msgs::parameters::{self as p, Parameter};
use crate::transport::TransportError;
use mio::{Events, Interest, Poll, Token};
use rustdds::no_key::{DataWriter, SimpleDataReader};
use rustdds::{RTPSEntity, SampleIdentity, TopicKind, WriteOptionsBuilder};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long a reply waits for the client's reply reader to be matched.
const MATCH_WAIT: Duration = Duration::from_secs(2);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Service {
    List,
    Get,
    GetTypes,
    Describe,
    Set,
    SetAtomically,
}

impl Service {
    const ALL: [Service; 6] = [
        Service::List,
        Service::Get,
        Service::GetTypes,
        Service::Describe,
        Service::Set,
        Service::SetAtomically,
    ];

    /// The service's name under the node and its `rcl_interfaces` type.
    fn names(self) -> (&'static str, &'static str) {
        match self {
            Service::List => ("list_parameters", "ListParameters"),
            Service::Get => ("get_parameters", "GetParameters"),
            Service::GetTypes => ("get_parameter_types", "GetParameterTypes"),
            Service::Describe => ("describe_parameters", "DescribeParameters"),
            Service::Set => ("set_parameters", "SetParameters"),
            Service::SetAtomically => ("set_parameters_atomically", "SetParametersAtomically"),
        }
    }
}

/// Stops the service thread when dropped (with the transport).
pub(super) struct ParamServer {
    closed: Arc<AtomicBool>,
    waker: Arc<mio::Waker>,
}

impl Drop for ParamServer {
    fn drop(&mut self) {
        self.closed.store(true, Ordering::Relaxed);
        let _ = self.waker.wake();
    }
}

const WAKE: Token = Token(usize::MAX);
const READ_ONLY: &str =
    "empower's parameters are read-only while a node runs: set them in the run's parameters file";

/// The names `list_parameters` returns for `prefixes` and `depth` (0: any
/// depth), and the distinct namespaces (up to their last `.`) among them,
/// as rclcpp answers.
fn list(params: &[Parameter], prefixes: &[String], depth: u64) -> p::ListParametersResponse {
    let dots = |s: &str| s.matches('.').count() as u64;
    let mut out = p::ListParametersResponse::default();
    for q in params {
        let name = q.name.as_str();
        let within = |rest: &str| depth == 0 || dots(rest) < depth;
        let listed = if prefixes.is_empty() {
            within(name)
        } else {
            prefixes.iter().any(|pre| {
                name == pre
                    || name
                        .strip_prefix(pre.as_str())
                        .and_then(|r| r.strip_prefix('.'))
                        .is_some_and(within)
            })
        };
        if !listed {
            continue;
        }
        out.names.push(name.to_string());
        if let Some((ns, _)) = name.rsplit_once('.') {
            if !out.prefixes.iter().any(|x| x == ns) {
                out.prefixes.push(ns.to_string());
            }
        }
    }
    out
}

/// The reply to one request (whole CDR), or why the request is not one.
fn answer(
    service: Service,
    params: &[Parameter],
    request: &[u8],
) -> Result<Vec<u8>, crate::msgs::CdrError> {
    let find = |n: &str| params.iter().find(|q| q.name == n);
    Ok(match service {
        Service::List => {
            let r: p::ListParametersRequest = p::decode(request, "ListParameters_Request")?;
            p::encode(&list(params, &r.prefixes, r.depth))
        }
        Service::Get => {
            let r: p::NamesRequest = p::decode(request, "GetParameters_Request")?;
            p::encode(&p::GetParametersResponse {
                values: r
                    .names
                    .iter()
                    .map(|n| find(n).map(|q| q.value.clone()).unwrap_or_default())
                    .collect(),
            })
        }
        Service::GetTypes => {
            let r: p::NamesRequest = p::decode(request, "GetParameterTypes_Request")?;
            p::encode(&p::GetParameterTypesResponse {
                types: r
                    .names
                    .iter()
                    .map(|n| find(n).map_or(p::kind::NOT_SET, |q| q.value.kind))
                    .collect(),
            })
        }
        Service::Describe => {
            let r: p::NamesRequest = p::decode(request, "DescribeParameters_Request")?;
            p::encode(&p::DescribeParametersResponse {
                descriptors: r
                    .names
                    .iter()
                    .map(|n| p::ParameterDescriptor {
                        name: n.clone(),
                        kind: find(n).map_or(p::kind::NOT_SET, |q| q.value.kind),
                        description: "from the run's parameters file".into(),
                        read_only: true,
                        ..Default::default()
                    })
                    .collect(),
            })
        }
        Service::Set | Service::SetAtomically => {
            let r: p::SetParametersRequest = p::decode(request, "SetParameters_Request")?;
            let refused = p::SetParametersResult {
                successful: false,
                reason: READ_ONLY.into(),
            };
            if service == Service::Set {
                p::encode(&p::SetParametersResponse {
                    results: vec![refused; r.parameters.len()],
                })
            } else {
                p::encode(&p::SetParametersAtomicallyResponse { result: refused })
            }
        }
    })
}

type Endpoints = Vec<(
    Service,
    SimpleDataReader<RawCdr, RawAdapter>,
    DataWriter<RawCdr, RawAdapter>,
)>;

/// Creates the six services of node `fqn` (e.g. `/empower/learner`),
/// announces their endpoints in the graph and answers them until dropped.
pub(super) fn start(
    dp: &rustdds::DomainParticipant,
    publisher: &rustdds::Publisher,
    subscriber: &rustdds::Subscriber,
    graph: &Graph,
    matches: Arc<Matches>,
    fqn: &str,
    params: Vec<Parameter>,
) -> Result<ParamServer, TransportError> {
    let poll = Poll::new().map_err(|e| err("parameter services", e))?;
    let waker = Arc::new(mio::Waker::new(poll.registry(), WAKE).map_err(|e| err("poll", e))?);
    let qos = qos_reliable(16);
    let mut endpoints: Endpoints = Vec::new();
    for (i, s) in Service::ALL.into_iter().enumerate() {
        let (name, ty) = s.names();
        let topic = |dir: &str, suffix: &str, part: &str| {
            dp.create_topic(
                format!("{dir}{fqn}/{name}{suffix}"),
                format!("rcl_interfaces::srv::dds_::{ty}_{part}_"),
                &qos,
                TopicKind::NoKey,
            )
            .map_err(|e| err(name, e))
        };
        let mut reader = subscriber
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(
                &topic("rq", "Request", "Request")?,
                Some(qos.clone()),
            )
            .map_err(|e| err(name, e))?;
        let writer = publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(
                &topic("rr", "Reply", "Response")?,
                Some(qos.clone()),
            )
            .map_err(|e| err(name, e))?;
        poll.registry()
            .register(&mut reader, Token(i), Interest::READABLE)
            .map_err(|e| err(name, e))?;
        graph.change(reader.guid(), true, true);
        graph.change(writer.guid(), false, true);
        endpoints.push((s, reader, writer));
    }
    let closed = Arc::new(AtomicBool::new(false));
    let stop = closed.clone();
    std::thread::Builder::new()
        .name("ros-params".into())
        .spawn(move || serve(poll, endpoints, &matches, &params, &stop))
        .map_err(|e| err("parameter services", e))?;
    Ok(ParamServer { closed, waker })
}

fn serve(
    mut poll: Poll,
    endpoints: Endpoints,
    matches: &Matches,
    params: &[Parameter],
    closed: &AtomicBool,
) {
    let mut events = Events::with_capacity(16);
    while !closed.load(Ordering::Relaxed) {
        if let Err(e) = poll.poll(&mut events, None) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return;
            }
        }
        for (service, reader, writer) in &endpoints {
            reader.drain_read_notifications();
            while let Ok(Some(cc)) = reader.try_take_one() {
                let mut request = ENCAPSULATION_LE.to_vec();
                request.extend_from_slice(&cc.sample.0);
                // Not a request of this service: nothing to answer.
                let Ok(reply) = answer(*service, params, &request) else {
                    continue;
                };
                let client = cc.writer_guid;
                let deadline = Instant::now() + MATCH_WAIT;
                while !matches.matched_with(writer.guid(), client) && Instant::now() < deadline {
                    // Wakes for new requests and for the end too.
                    let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
                    if closed.load(Ordering::Relaxed) {
                        return;
                    }
                }
                let id = SampleIdentity {
                    writer_guid: cc.writer_guid,
                    sequence_number: cc.sequence_number,
                };
                let options = WriteOptionsBuilder::new()
                    .related_sample_identity(id)
                    .source_timestamp(rustdds::Timestamp::now())
                    .build();
                let payload = RawCdr(rustdds::bytes::Bytes::copy_from_slice(&reply[4..]));
                let _ = writer.write_with_options(payload, options);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn param(name: &str) -> Parameter {
        Parameter {
            name: name.into(),
            ..Default::default()
        }
    }

    #[test]
    fn list_filters_by_prefix_and_depth_as_rclcpp() {
        let ps: Vec<Parameter> = [
            "seed",
            "env.num_envs",
            "env.episode_length",
            "ppo.net.hidden",
        ]
        .into_iter()
        .map(param)
        .collect();
        let all = list(&ps, &[], 0);
        assert_eq!(all.names.len(), 4);
        assert_eq!(all.prefixes, vec!["env", "ppo.net"]);
        assert_eq!(list(&ps, &[], 1).names, vec!["seed"]);
        assert_eq!(
            list(&ps, &["env".into()], 0).names,
            vec!["env.num_envs", "env.episode_length"]
        );
        assert!(list(&ps, &["ppo".into()], 1).names.is_empty());
        assert_eq!(list(&ps, &["ppo".into()], 2).names, vec!["ppo.net.hidden"]);
    }

    #[test]
    fn set_is_refused_and_unknown_names_are_not_set() {
        let mut ps = vec![param("seed")];
        ps[0].value.kind = p::kind::INTEGER;
        ps[0].value.integer_value = 3;
        let req = p::encode(&p::NamesRequest {
            names: vec!["seed".into(), "nope".into()],
        });
        let r: p::GetParametersResponse =
            p::decode(&answer(Service::Get, &ps, &req).unwrap(), "x").unwrap();
        assert_eq!(r.values[0].integer_value, 3);
        assert_eq!(r.values[1].kind, p::kind::NOT_SET);
        let req = p::encode(&p::SetParametersRequest {
            parameters: vec![ps[0].clone()],
        });
        let r: p::SetParametersResponse =
            p::decode(&answer(Service::Set, &ps, &req).unwrap(), "x").unwrap();
        assert!(!r.results[0].successful);
        assert!(answer(Service::Get, &ps, &[0, 1, 0, 0, 7]).is_err());
    }
}
