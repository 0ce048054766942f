//! Read-only ROS 2 parameter services for the transport's node: the six
//! `rcl_interfaces` services that `ros2 param list/get/describe/dump` and
//! rqt call (served by `services`).

use super::services::{self, Dds, Server, Service as Served};
use crate::msgs::parameters::{self as p, Parameter};
use crate::transport::TransportError;
use std::sync::Arc;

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

/// Serves the six services of node `fqn` (e.g. `/empower/learner`) until
/// the returned server is dropped.
pub(super) fn start(
    dds: Dds<'_>,
    fqn: &str,
    params: Vec<Parameter>,
) -> Result<Server, TransportError> {
    let params = Arc::new(params);
    let served = Service::ALL
        .into_iter()
        .map(|s| {
            let (name, ty) = s.names();
            let params = params.clone();
            Served {
                name,
                dds_type: format!("rcl_interfaces::srv::dds_::{ty}"),
                // Not a request of this service: nothing to answer.
                answer: Box::new(move |req: &[u8]| answer(s, &params, req).ok()),
            }
        })
        .collect();
    services::start(dds, fqn, served, "ros-params")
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
