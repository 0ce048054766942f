//! `lifecycle_msgs`: the managed-node lifecycle's states and transitions,
//! the transition event, and the requests and responses of the services
//! `ros2 lifecycle` and nav2's lifecycle manager call, field for field as
//! the stock `.msg` / `.srv` files (an empty request is the IDL's one
//! placeholder byte).

use super::{Cdr, CdrError, CdrReader, CdrWriter, Message, Time};
use serde::{Deserialize, Serialize};

/// `lifecycle_msgs/msg/State` ids: the primary states, then the
/// transition states.
pub mod state {
    pub const UNKNOWN: u8 = 0;
    pub const UNCONFIGURED: u8 = 1;
    pub const INACTIVE: u8 = 2;
    pub const ACTIVE: u8 = 3;
    pub const FINALIZED: u8 = 4;
    pub const CONFIGURING: u8 = 10;
    pub const CLEANINGUP: u8 = 11;
    pub const SHUTTINGDOWN: u8 = 12;
    pub const ACTIVATING: u8 = 13;
    pub const DEACTIVATING: u8 = 14;
    pub const ERRORPROCESSING: u8 = 15;

    /// The label rclcpp gives a state (`ros2 lifecycle get` prints it).
    pub fn label(id: u8) -> &'static str {
        match id {
            UNCONFIGURED => "unconfigured",
            INACTIVE => "inactive",
            ACTIVE => "active",
            FINALIZED => "finalized",
            CONFIGURING => "configuring",
            CLEANINGUP => "cleaningup",
            SHUTTINGDOWN => "shuttingdown",
            ACTIVATING => "activating",
            DEACTIVATING => "deactivating",
            ERRORPROCESSING => "errorprocessing",
            _ => "unknown",
        }
    }
}

/// `lifecycle_msgs/msg/Transition` ids of the primary transitions.
pub mod transition {
    pub const CONFIGURE: u8 = 1;
    pub const CLEANUP: u8 = 2;
    pub const ACTIVATE: u8 = 3;
    pub const DEACTIVATE: u8 = 4;
    pub const UNCONFIGURED_SHUTDOWN: u8 = 5;
    pub const INACTIVE_SHUTDOWN: u8 = 6;
    pub const ACTIVE_SHUTDOWN: u8 = 7;

    /// The label rclcpp gives a transition.
    pub fn label(id: u8) -> &'static str {
        match id {
            CONFIGURE => "configure",
            CLEANUP => "cleanup",
            ACTIVATE => "activate",
            DEACTIVATE => "deactivate",
            UNCONFIGURED_SHUTDOWN | INACTIVE_SHUTDOWN | ACTIVE_SHUTDOWN => "shutdown",
            _ => "unknown",
        }
    }
}

cdr_struct!(
    /// `lifecycle_msgs/msg/State`.
    State { id: u8, label: String }
);

impl State {
    pub fn of(id: u8) -> State {
        State {
            id,
            label: state::label(id).into(),
        }
    }
}

cdr_struct!(
    /// `lifecycle_msgs/msg/Transition`.
    Transition { id: u8, label: String }
);

impl Transition {
    pub fn of(id: u8) -> Transition {
        Transition {
            id,
            label: transition::label(id).into(),
        }
    }
}

cdr_struct!(
    /// `lifecycle_msgs/msg/TransitionDescription`.
    TransitionDescription { transition: Transition, start_state: State, goal_state: State }
);

cdr_struct!(
    /// `lifecycle_msgs/msg/TransitionEvent`, published on
    /// `<node>/transition_event` at every change of state.
    TransitionEvent { timestamp: u64, transition: Transition, start_state: State, goal_state: State }
);

cdr_struct!(
    /// The request of `GetState`, `GetAvailableStates` and
    /// `GetAvailableTransitions` (no fields).
    EmptyRequest { structure_needs_at_least_one_member: u8 }
);

cdr_struct!(
    /// `lifecycle_msgs/srv/GetState` response.
    GetStateResponse { current_state: State }
);

cdr_struct!(
    /// `lifecycle_msgs/srv/ChangeState` request.
    ChangeStateRequest { transition: Transition }
);

cdr_struct!(
    /// `lifecycle_msgs/srv/ChangeState` response.
    ChangeStateResponse { success: bool }
);

cdr_struct!(
    /// `lifecycle_msgs/srv/GetAvailableStates` response.
    GetAvailableStatesResponse { available_states: Vec<State> }
);

cdr_struct!(
    /// `lifecycle_msgs/srv/GetAvailableTransitions` response.
    GetAvailableTransitionsResponse { available_transitions: Vec<TransitionDescription> }
);

const STATE_MSG: &str = "uint8 PRIMARY_STATE_UNKNOWN = 0\nuint8 PRIMARY_STATE_UNCONFIGURED = 1\nuint8 PRIMARY_STATE_INACTIVE = 2\nuint8 PRIMARY_STATE_ACTIVE = 3\nuint8 PRIMARY_STATE_FINALIZED = 4\nuint8 TRANSITION_STATE_CONFIGURING = 10\nuint8 TRANSITION_STATE_CLEANINGUP = 11\nuint8 TRANSITION_STATE_SHUTTINGDOWN = 12\nuint8 TRANSITION_STATE_ACTIVATING = 13\nuint8 TRANSITION_STATE_DEACTIVATING = 14\nuint8 TRANSITION_STATE_ERRORPROCESSING = 15\nuint8 id\nstring label\n";
const TRANSITION_MSG: &str = "uint8 TRANSITION_CREATE = 0\nuint8 TRANSITION_CONFIGURE = 1\nuint8 TRANSITION_CLEANUP = 2\nuint8 TRANSITION_ACTIVATE = 3\nuint8 TRANSITION_DEACTIVATE = 4\nuint8 TRANSITION_UNCONFIGURED_SHUTDOWN = 5\nuint8 TRANSITION_INACTIVE_SHUTDOWN = 6\nuint8 TRANSITION_ACTIVE_SHUTDOWN = 7\nuint8 TRANSITION_DESTROY = 8\nuint8 id\nstring label\n";
const EVENT_MSG: &str =
    "uint64 timestamp\nTransition transition\nState start_state\nState goal_state\n";

impl Message for TransitionEvent {
    const NAME: &'static str = "TransitionEvent";
    const PACKAGE: &'static str = "lifecycle_msgs";
    const MSG_TEXT: &'static str = EVENT_MSG;
    const DEPS: &'static [(&'static str, &'static str)] = &[
        ("lifecycle_msgs/Transition", TRANSITION_MSG),
        ("lifecycle_msgs/State", STATE_MSG),
    ];
    fn set_stamp(&mut self, stamp: Time) {
        self.timestamp = stamp.nanos();
    }
}

/// A node's lifecycle state for the state of its run (see
/// `nodes::status::NodeState::lifecycle`), and what a lifecycle client may
/// ask of it: the transitions out of `id`, as rclcpp lists them.
pub fn transitions_from(id: u8) -> Vec<TransitionDescription> {
    let t = |tr: u8, to: u8| TransitionDescription {
        transition: Transition::of(tr),
        start_state: State::of(id),
        goal_state: State::of(to),
    };
    match id {
        state::UNCONFIGURED => vec![
            t(transition::CONFIGURE, state::CONFIGURING),
            t(transition::UNCONFIGURED_SHUTDOWN, state::SHUTTINGDOWN),
        ],
        state::INACTIVE => vec![
            t(transition::CLEANUP, state::CLEANINGUP),
            t(transition::ACTIVATE, state::ACTIVATING),
            t(transition::INACTIVE_SHUTDOWN, state::SHUTTINGDOWN),
        ],
        state::ACTIVE => vec![
            t(transition::DEACTIVATE, state::DEACTIVATING),
            t(transition::ACTIVE_SHUTDOWN, state::SHUTTINGDOWN),
        ],
        _ => vec![],
    }
}

/// Every state a lifecycle node has (`GetAvailableStates`).
pub fn all_states() -> Vec<State> {
    use state::*;
    [
        UNKNOWN,
        UNCONFIGURED,
        INACTIVE,
        ACTIVE,
        FINALIZED,
        CONFIGURING,
        CLEANINGUP,
        SHUTTINGDOWN,
        ACTIVATING,
        DEACTIVATING,
        ERRORPROCESSING,
    ]
    .into_iter()
    .map(State::of)
    .collect()
}
