//! The ROS 2 managed-node lifecycle services of the transport's node
//! (`lifecycle_msgs`): `get_state`, `get_available_states`,
//! `get_available_transitions`, `get_transition_graph` and `change_state`,
//! the services `ros2 lifecycle` and nav2's lifecycle manager call, and the
//! `transition_event` topic. The state is the node's (the runtime sets it);
//! a run drives its nodes' lifecycle itself, so `change_state` succeeds
//! only for the transitions the node takes from outside (an env worker:
//! `deactivate` pauses it, `activate` resumes it), else `success: false`.

use super::services::{self, Dds, Server, Service};
use super::{err, qos_reliable, RawAdapter, RawCdr};
use crate::msgs::lifecycle::{self as lc, State, Transition};
use crate::msgs::parameters::{decode, encode};
use crate::transport::{LifecycleCell, TransportError};
use rustdds::{RTPSEntity, TopicKind};
use std::sync::Arc;

/// Serves the services of node `fqn`, reading its state from `state` (a
/// `lifecycle_msgs/msg/State` id), until the returned server is dropped.
pub(super) fn start(
    dds: Dds<'_>,
    fqn: &str,
    state: Arc<LifecycleCell>,
) -> Result<Server, TransportError> {
    events(&dds, fqn, &state)?;
    let ty = |t: &str| format!("lifecycle_msgs::srv::dds_::{t}");
    let now = move |s: &Arc<LifecycleCell>| s.get();
    let empty = |req: &[u8]| decode::<lc::EmptyRequest>(req, "lifecycle request").is_ok();
    let (s1, s2, s3) = (state.clone(), state.clone(), state);
    let list: Vec<Service> = vec![
        Service {
            name: "get_state",
            dds_type: ty("GetState"),
            answer: Box::new(move |req| {
                empty(req).then(|| {
                    encode(&lc::GetStateResponse {
                        current_state: State::of(now(&s1)),
                    })
                })
            }),
        },
        Service {
            name: "get_available_states",
            dds_type: ty("GetAvailableStates"),
            answer: Box::new(move |req| {
                empty(req).then(|| {
                    encode(&lc::GetAvailableStatesResponse {
                        available_states: lc::all_states(),
                    })
                })
            }),
        },
        Service {
            name: "get_available_transitions",
            dds_type: ty("GetAvailableTransitions"),
            answer: Box::new(move |req| {
                empty(req).then(|| {
                    encode(&lc::GetAvailableTransitionsResponse {
                        available_transitions: lc::transitions_from(now(&s2)),
                    })
                })
            }),
        },
        Service {
            name: "get_transition_graph",
            dds_type: ty("GetAvailableTransitions"),
            answer: Box::new(move |req| {
                empty(req).then(|| {
                    let all = [
                        lc::state::UNCONFIGURED,
                        lc::state::INACTIVE,
                        lc::state::ACTIVE,
                    ];
                    encode(&lc::GetAvailableTransitionsResponse {
                        available_transitions: all
                            .into_iter()
                            .flat_map(lc::transitions_from)
                            .collect(),
                    })
                })
            }),
        },
        Service {
            name: "change_state",
            dds_type: ty("ChangeState"),
            answer: Box::new(move |req| {
                decode::<lc::ChangeStateRequest>(req, "ChangeState_Request")
                    .ok()
                    .map(|r| {
                        encode(&lc::ChangeStateResponse {
                            success: s3.request(r.transition.id),
                        })
                    })
            }),
        },
    ];
    services::start(dds, fqn, list, "ros-lifecycle")
}

/// The transition that takes a node from `from` to `to` (the primary
/// transition whose goal is `to`).
fn transition(from: u8, to: u8) -> u8 {
    use lc::{state, transition as t};
    match (from, to) {
        (state::ACTIVE, state::INACTIVE) => t::DEACTIVATE,
        (_, state::CONFIGURING | state::INACTIVE) => t::CONFIGURE,
        (_, state::ACTIVE) => t::ACTIVATE,
        (state::ACTIVE, state::FINALIZED) => t::ACTIVE_SHUTDOWN,
        (state::INACTIVE, state::FINALIZED) => t::INACTIVE_SHUTDOWN,
        _ => t::UNCONFIGURED_SHUTDOWN,
    }
}

/// Publishes every change of `state` on `<fqn>/transition_event`.
fn events(dds: &Dds<'_>, fqn: &str, state: &LifecycleCell) -> Result<(), TransportError> {
    let name = format!("{fqn}/transition_event");
    let _watched = super::watch::arm(|| format!("creating a DDS writer of {name}"));
    let topic = dds
        .dp
        .create_topic(
            format!("rt{name}"),
            "lifecycle_msgs::msg::dds_::TransitionEvent_".into(),
            &qos_reliable(10),
            TopicKind::NoKey,
        )
        .map_err(|e| err(&name, e))?;
    let writer = dds
        .publisher
        .create_datawriter_no_key::<RawCdr, RawAdapter>(&topic, Some(qos_reliable(10)))
        .map_err(|e| err(&name, e))?;
    dds.graph.change(writer.guid(), false, true);
    let writer = std::sync::Mutex::new(writer);
    state.on_change(Box::new(move |from, to| {
        let ev = lc::TransitionEvent {
            timestamp: crate::msgs::Time::now().nanos(),
            transition: Transition::of(transition(from, to)),
            start_state: State::of(from),
            goal_state: State::of(to),
        };
        let cdr = encode(&ev);
        if let Ok(w) = writer.lock() {
            let _ = w.write(
                RawCdr(rustdds::bytes::Bytes::copy_from_slice(&cdr[4..])),
                None,
            );
        }
    }));
    Ok(())
}
