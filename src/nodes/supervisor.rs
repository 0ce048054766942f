//! The launcher's supervisor as a state machine: events in (a node exited,
//! a node reported a state, a signal, time passed), actions out (start,
//! stop, kill a node; a line for the console). The launcher binary only
//! wires it to processes or threads; the rules live here and are tested
//! here.
//!
//! Rules:
//! * every node starts at once (the learner's readiness wait orders step 0);
//! * a node that exits before the run finished is respawned after its
//!   delay if it is marked `respawn` and has restarts left; otherwise the
//!   run fails fast: every other node is stopped at once, killed after the
//!   grace period, and the supervisor ends with exit code 1 naming the node
//!   and its last error;
//! * once every node reported `finished`, all are stopped (exit code 0);
//! * SIGINT / SIGTERM stop every node (exit code 130 / 143); a second
//!   signal kills them.

use super::runtime::NodeState;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How a node is to be supervised (from the launch file).
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    pub name: String,
    pub respawn: bool,
    pub respawn_delay: Duration,
    /// Restarts allowed before a death fails the run.
    pub max_restarts: u32,
}

/// How a node process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

impl Exit {
    pub fn success(self) -> bool {
        self == Exit::Code(0)
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit code {c}"),
            Exit::Signal(s) => write!(f, "signal {s}"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Exited {
        node: String,
        status: Exit,
    },
    State {
        node: String,
        state: NodeState,
        message: String,
    },
    Signal(i32),
    /// Time passed (respawn delays, the grace period).
    Tick,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    Start(String),
    /// Ask to stop (SIGTERM; threads: the stop flag).
    Stop(String),
    Kill(String),
    Say(String),
}

/// How the run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Finished,
    Failed { node: String, reason: String },
    Interrupted { signal: i32 },
}

impl Outcome {
    pub fn exit_code(&self) -> i32 {
        match self {
            Outcome::Finished => 0,
            Outcome::Failed { .. } => 1,
            Outcome::Interrupted { signal } => 128 + signal,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Proc {
    Running,
    /// Dead, to be started again at this time.
    RespawnAt(Instant),
    Exited,
}

#[derive(Debug, Clone)]
struct Slot {
    spec: Spec,
    proc: Proc,
    state: Option<NodeState>,
    restarts: u32,
    last_error: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Running,
    /// Stopping every node, then ending with this outcome.
    Ending {
        outcome: Outcome,
        since: Instant,
        killed: bool,
    },
    Done(Outcome),
}

#[derive(Debug, Clone)]
pub struct Supervisor {
    slots: BTreeMap<String, Slot>,
    phase: Phase,
    grace: Duration,
}

impl Supervisor {
    /// A supervisor of these nodes, and the actions that start them all.
    pub fn new(specs: Vec<Spec>, grace: Duration) -> (Supervisor, Vec<Action>) {
        let actions = specs
            .iter()
            .map(|s| Action::Start(s.name.clone()))
            .collect();
        let slots = specs
            .into_iter()
            .map(|spec| {
                (
                    spec.name.clone(),
                    Slot {
                        spec,
                        proc: Proc::Running,
                        state: None,
                        restarts: 0,
                        last_error: String::new(),
                    },
                )
            })
            .collect();
        (
            Supervisor {
                slots,
                phase: Phase::Running,
                grace,
            },
            actions,
        )
    }

    /// The outcome, once every node is gone.
    pub fn outcome(&self) -> Option<&Outcome> {
        match &self.phase {
            Phase::Done(o) => Some(o),
            _ => None,
        }
    }

    /// When the next [`Event::Tick`] matters (a respawn, the grace period).
    pub fn next_deadline(&self) -> Option<Instant> {
        match &self.phase {
            Phase::Running => self
                .slots
                .values()
                .filter_map(|s| match s.proc {
                    Proc::RespawnAt(t) => Some(t),
                    _ => None,
                })
                .min(),
            Phase::Ending {
                since,
                killed: false,
                ..
            } => Some(*since + self.grace),
            _ => None,
        }
    }

    /// Restarts so far of a node.
    pub fn restarts(&self, node: &str) -> u32 {
        self.slots.get(node).map_or(0, |s| s.restarts)
    }

    /// The last reported state of a node.
    pub fn state(&self, node: &str) -> Option<NodeState> {
        self.slots.get(node).and_then(|s| s.state)
    }

    fn running(&self) -> impl Iterator<Item = &String> {
        self.slots
            .iter()
            .filter(|(_, s)| s.proc == Proc::Running)
            .map(|(n, _)| n)
    }

    /// Stops every running node and ends with `outcome` once all are gone.
    fn end(&mut self, now: Instant, outcome: Outcome) -> Vec<Action> {
        let mut a: Vec<Action> = self.running().map(|n| Action::Stop(n.clone())).collect();
        // Nodes waiting to be respawned are simply not started again.
        for s in self.slots.values_mut() {
            if matches!(s.proc, Proc::RespawnAt(_)) {
                s.proc = Proc::Exited;
            }
        }
        if let Outcome::Failed { node, reason } = &outcome {
            a.push(Action::Say(format!(
                "node {node} failed: {reason}; stopping the run"
            )));
        }
        self.phase = Phase::Ending {
            outcome,
            since: now,
            killed: false,
        };
        self.check_done();
        a
    }

    fn check_done(&mut self) {
        if let Phase::Ending { outcome, .. } = &self.phase {
            if self.slots.values().all(|s| s.proc == Proc::Exited) {
                self.phase = Phase::Done(outcome.clone());
            }
        }
    }

    pub fn handle(&mut self, now: Instant, ev: Event) -> Vec<Action> {
        match ev {
            Event::State {
                node,
                state,
                message,
            } => self.on_state(now, &node, state, message),
            Event::Exited { node, status } => self.on_exit(now, node, status),
            Event::Signal(sig) => self.on_signal(now, sig),
            Event::Tick => self.on_tick(now),
        }
    }

    /// A node's new state: the run finished once every node has.
    fn on_state(
        &mut self,
        now: Instant,
        node: &str,
        state: NodeState,
        message: String,
    ) -> Vec<Action> {
        let Some(s) = self.slots.get_mut(node) else {
            return Vec::new();
        };
        if state == NodeState::Failed && !message.is_empty() {
            s.last_error = message;
        }
        s.state = Some(state);
        let all_finished = self
            .slots
            .values()
            .all(|s| s.state == Some(NodeState::Finished));
        if self.phase == Phase::Running && all_finished {
            return self.end(now, Outcome::Finished);
        }
        Vec::new()
    }

    /// A node exited: before the run finished it is respawned (while it
    /// has restarts left) or fails the run.
    fn on_exit(&mut self, now: Instant, node: String, status: Exit) -> Vec<Action> {
        let mut out = Vec::new();
        let Some(s) = self.slots.get_mut(&node) else {
            return out;
        };
        s.proc = Proc::Exited;
        let finished = s.state == Some(NodeState::Finished) && status.success();
        if self.phase == Phase::Running && !finished {
            let reason = if s.last_error.is_empty() {
                format!("exited ({status}) before the run finished")
            } else {
                format!("{} ({status})", s.last_error)
            };
            if s.spec.respawn && s.restarts < s.spec.max_restarts {
                s.proc = Proc::RespawnAt(now + s.spec.respawn_delay);
                s.state = None;
                out.push(Action::Say(format!(
                    "node {node}: {reason}; respawning in {:.1} s (restart {} of {})",
                    s.spec.respawn_delay.as_secs_f64(),
                    s.restarts + 1,
                    s.spec.max_restarts
                )));
                s.last_error.clear();
            } else {
                let reason = if s.spec.respawn {
                    format!("{reason}; no restarts left ({})", s.spec.max_restarts)
                } else {
                    reason
                };
                out.extend(self.end(now, Outcome::Failed { node, reason }));
            }
        }
        self.check_done();
        out
    }

    /// The first signal stops every node; a second kills them.
    fn on_signal(&mut self, now: Instant, sig: i32) -> Vec<Action> {
        match &mut self.phase {
            Phase::Running => {
                let mut out = vec![Action::Say(format!(
                    "signal {sig}: stopping every node (the bag is being closed)"
                ))];
                out.extend(self.end(now, Outcome::Interrupted { signal: sig }));
                out
            }
            Phase::Ending { killed, .. } if !*killed => {
                *killed = true;
                self.running().map(|n| Action::Kill(n.clone())).collect()
            }
            _ => Vec::new(),
        }
    }

    /// Respawns that are due; once ending, kills what outlived the grace.
    fn on_tick(&mut self, now: Instant) -> Vec<Action> {
        let mut out = Vec::new();
        match &mut self.phase {
            Phase::Running => {
                for (n, s) in self.slots.iter_mut() {
                    if matches!(s.proc, Proc::RespawnAt(t) if t <= now) {
                        s.proc = Proc::Running;
                        s.restarts += 1;
                        out.push(Action::Start(n.clone()));
                    }
                }
            }
            Phase::Ending { since, killed, .. } => {
                if !*killed && now >= *since + self.grace {
                    *killed = true;
                    let late: Vec<String> = self.running().cloned().collect();
                    if !late.is_empty() {
                        out.push(Action::Say(format!(
                            "killing {} (still running {:.0} s after being asked to stop)",
                            late.join(", "),
                            self.grace.as_secs_f64()
                        )));
                    }
                    out.extend(late.into_iter().map(Action::Kill));
                }
            }
            Phase::Done(_) => {}
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(name: &str, respawn: bool) -> Spec {
        Spec {
            name: name.into(),
            respawn,
            respawn_delay: Duration::from_secs(1),
            max_restarts: 2,
        }
    }

    fn state(node: &str, s: NodeState) -> Event {
        Event::State {
            node: node.into(),
            state: s,
            message: String::new(),
        }
    }

    fn exited(node: &str, code: i32) -> Event {
        Event::Exited {
            node: node.into(),
            status: Exit::Code(code),
        }
    }

    fn stops(a: &[Action]) -> Vec<&str> {
        a.iter()
            .filter_map(|a| match a {
                Action::Stop(n) => Some(n.as_str()),
                _ => None,
            })
            .collect()
    }

    fn two() -> (Supervisor, Vec<Action>) {
        Supervisor::new(
            vec![spec("env_0", true), spec("learner", false)],
            Duration::from_secs(3),
        )
    }

    #[test]
    fn starts_every_node_at_once() {
        let (_, a) = two();
        assert_eq!(
            a,
            vec![
                Action::Start("env_0".into()),
                Action::Start("learner".into())
            ]
        );
    }

    #[test]
    fn all_finished_stops_everyone_and_ends_with_0() {
        let (mut s, _) = two();
        let t = Instant::now();
        for n in ["env_0", "learner"] {
            s.handle(t, state(n, NodeState::Ready));
            s.handle(t, state(n, NodeState::Running));
        }
        assert!(s.handle(t, state("env_0", NodeState::Finished)).is_empty());
        let a = s.handle(t, state("learner", NodeState::Finished));
        assert_eq!(stops(&a), vec!["env_0", "learner"]);
        assert!(s.outcome().is_none(), "not done until they exit");
        s.handle(t, exited("env_0", 0));
        assert!(s.outcome().is_none());
        s.handle(t, exited("learner", 0));
        assert_eq!(s.outcome(), Some(&Outcome::Finished));
        assert_eq!(s.outcome().unwrap().exit_code(), 0);
    }

    #[test]
    fn a_death_without_respawn_fails_fast_naming_the_node_and_error() {
        let (mut s, _) = two();
        let t = Instant::now();
        s.handle(
            t,
            Event::State {
                node: "learner".into(),
                state: NodeState::Failed,
                message: "map nowhere: no such map".into(),
            },
        );
        let a = s.handle(t, exited("learner", 1));
        assert_eq!(stops(&a), vec!["env_0"], "the others are stopped at once");
        assert!(a.iter().any(
            |a| matches!(a, Action::Say(l) if l.contains("learner") && l.contains("no such map"))
        ));
        // Not respawned, even though env_0 could be.
        assert!(!a.iter().any(|a| matches!(a, Action::Start(_))));
        s.handle(t, exited("env_0", 0));
        match s.outcome() {
            Some(o @ Outcome::Failed { node, reason }) => {
                assert_eq!(node, "learner");
                assert!(reason.contains("no such map") && reason.contains("exit code 1"));
                assert_eq!(o.exit_code(), 1);
            }
            o => panic!("{o:?}"),
        }
    }

    #[test]
    fn a_respawnable_node_restarts_after_its_delay_until_its_limit() {
        let (mut s, _) = two();
        let t = Instant::now();
        let a = s.handle(
            t,
            Event::Exited {
                node: "env_0".into(),
                status: Exit::Signal(9),
            },
        );
        assert!(a.iter().any(
            |a| matches!(a, Action::Say(l) if l.contains("respawning") && l.contains("signal 9"))
        ));
        assert!(stops(&a).is_empty(), "the run goes on");
        assert_eq!(s.next_deadline(), Some(t + Duration::from_secs(1)));
        assert!(s
            .handle(t + Duration::from_millis(500), Event::Tick)
            .is_empty());
        let a = s.handle(t + Duration::from_secs(1), Event::Tick);
        assert_eq!(a, vec![Action::Start("env_0".into())]);
        assert_eq!(s.restarts("env_0"), 1);
        // Second death: second (last) restart.
        s.handle(t, exited("env_0", 1));
        let a = s.handle(t + Duration::from_secs(5), Event::Tick);
        assert_eq!(a, vec![Action::Start("env_0".into())]);
        assert_eq!(s.restarts("env_0"), 2);
        // Third death: the limit fails the run.
        let a = s.handle(t, exited("env_0", 1));
        assert_eq!(stops(&a), vec!["learner"]);
        s.handle(t, exited("learner", 0));
        assert!(
            matches!(s.outcome(), Some(Outcome::Failed { node, reason }) if node == "env_0" && reason.contains("no restarts left"))
        );
    }

    #[test]
    fn a_finished_node_that_exits_is_not_a_failure() {
        let (mut s, _) = two();
        let t = Instant::now();
        s.handle(t, state("env_0", NodeState::Finished));
        let a = s.handle(t, exited("env_0", 0));
        assert!(a.is_empty(), "{a:?}");
        assert!(s.outcome().is_none());
    }

    #[test]
    fn signals_stop_then_kill_and_end_with_128_plus_signal() {
        let (mut s, _) = two();
        let t = Instant::now();
        let a = s.handle(t, Event::Signal(15));
        assert_eq!(stops(&a), vec!["env_0", "learner"]);
        s.handle(t, exited("env_0", 0));
        // A second signal kills what is left.
        let a = s.handle(t, Event::Signal(2));
        assert_eq!(a, vec![Action::Kill("learner".into())]);
        s.handle(
            t,
            Event::Exited {
                node: "learner".into(),
                status: Exit::Signal(9),
            },
        );
        assert_eq!(s.outcome(), Some(&Outcome::Interrupted { signal: 15 }));
        assert_eq!(s.outcome().unwrap().exit_code(), 143);
    }

    #[test]
    fn nodes_that_ignore_stop_are_killed_after_the_grace_period() {
        let (mut s, _) = two();
        let t = Instant::now();
        s.handle(t, Event::Signal(2));
        assert_eq!(s.next_deadline(), Some(t + Duration::from_secs(3)));
        assert!(s.handle(t + Duration::from_secs(2), Event::Tick).is_empty());
        let a = s.handle(t + Duration::from_secs(3), Event::Tick);
        assert!(
            a.contains(&Action::Kill("env_0".into()))
                && a.contains(&Action::Kill("learner".into()))
        );
        assert_eq!(s.next_deadline(), None);
        s.handle(t, exited("env_0", 137));
        s.handle(t, exited("learner", 137));
        assert_eq!(s.outcome().unwrap().exit_code(), 130);
    }

    #[test]
    fn a_death_while_ending_does_not_respawn() {
        let (mut s, _) = two();
        let t = Instant::now();
        s.handle(t, Event::Signal(15));
        let a = s.handle(t, exited("env_0", 1));
        assert!(a.is_empty(), "{a:?}");
        assert_eq!(s.next_deadline(), Some(t + Duration::from_secs(3)));
    }

    #[test]
    fn a_pending_respawn_is_dropped_when_the_run_ends() {
        let (mut s, _) = two();
        let t = Instant::now();
        s.handle(t, exited("env_0", 1));
        s.handle(t, Event::Signal(15));
        let a = s.handle(t + Duration::from_secs(5), Event::Tick);
        assert!(!a.iter().any(|a| matches!(a, Action::Start(_))), "{a:?}");
        s.handle(t, exited("learner", 0));
        assert_eq!(s.outcome().unwrap().exit_code(), 143);
    }
}
