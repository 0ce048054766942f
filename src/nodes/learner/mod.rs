//! learner node: runs the phases in order and coordinates the run; the
//! on-policy algorithms (`on_policy`) and DQN (`off_policy`) are its two
//! modules, sharing readiness, restarts, evaluation waits and the end of
//! the run (here) and checkpoints (`checkpoint`).
//!
//! * Step 0 waits until every node of the run's graph is ready.
//! * Each update publishes weights (version v; `evaluate` set at the
//!   phase's evaluation points), then, at an evaluation point, waits for
//!   the evaluator's result of v, and gathers the batches of v (stale ones
//!   are dropped: on-policy). After the first batch it waits at most
//!   `worker_timeout_ms` for the other live workers.
//! * A node of the graph that restarts while the learner waits for it
//!   (its batch or evaluation may have died with it) gets the current
//!   weights again as a new version. A node silent or failed for
//!   `peer_timeout_ms` fails the run.
//! * The end is announced with `done`; once every node reported
//!   `finished`, so does the learner.
//!
//! Checkpoints every K updates; a restarted learner resumes from the last
//! one without reusing version numbers or repeating evaluation points.

mod checkpoint;
mod off_policy;
mod on_policy;
mod rows;
pub mod rules;

pub use checkpoint::{resume_params, CheckpointState, Checkpoints, Progress};
pub use on_policy::{export_weights, phase_agent};
pub use rows::take as take_rows;

use super::runtime::{NodeState, PeerEvent, Runtime};
use super::{NodeCtx, NodeKind, DONE};
use crate::msgs::{EvalResult, PolicyWeights};
use crate::nn::Params;
use crate::transport::{Publisher, Subscriber};
use anyhow::{bail, Result};
use rules::Next;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    if ctx.params.run.algorithm.is_dqn() {
        return off_policy::run(ctx);
    }
    let mut rt = Runtime::start(ctx, NodeKind::Learner)?;
    let r = on_policy::train(ctx, &mut rt);
    rt.conclude(ctx, r)
}

/// The nodes the learner coordinates, and its waits on them.
pub(crate) struct Peers {
    /// Every other node of the run's graph.
    pub required: Vec<String>,
    /// The run has an evaluator to wait for at evaluation points (a graph
    /// without one, e.g. a test, does not).
    pub evaluated: bool,
    peer_timeout: Duration,
    /// Since when each peer has been missing (silent or failed).
    missing_since: BTreeMap<String, Instant>,
    /// Reward nodes that restarted and have not been re-sent the weights.
    restarting: std::collections::BTreeSet<String>,
    /// The graph's reward nodes (empty: any peer of kind reward).
    reward_nodes: Vec<String>,
    /// The graph's recorders: evaluated weights wait for them too.
    recorders: Vec<String>,
    /// The first repeat of a message waited on comes after this.
    pub resend: Duration,
    last_log: Instant,
}

impl Peers {
    pub fn new(ctx: &NodeCtx) -> Peers {
        let required = ctx
            .params
            .run
            .nodes
            .keys()
            .filter(|n| **n != ctx.name)
            .cloned()
            .collect();
        let run = &ctx.params.run;
        Peers {
            evaluated: run.nodes.is_empty()
                || run.nodes.values().any(|k| *k == NodeKind::Evaluator),
            required,
            peer_timeout: Duration::from_millis(ctx.params.node.peer_timeout_ms.max(1)),
            missing_since: BTreeMap::new(),
            restarting: Default::default(),
            reward_nodes: ctx.nodes_of(&[NodeKind::Reward]),
            recorders: ctx.nodes_of(&[NodeKind::Recorder]),
            resend: Duration::from_millis(ctx.params.node.resend_ms),
            last_log: Instant::now(),
        }
    }

    /// Step 0: waits until every required node is ready (with the graph
    /// unknown: one reward, one evaluator and `num_workers` env nodes).
    pub fn await_ready(&mut self, ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
        let t0 = Instant::now();
        loop {
            let missing = self.not_ready(ctx, rt);
            if missing.is_empty() {
                if self.required.is_empty() {
                    // Learn the graph from who answered.
                    self.required = rt.peers.keys().cloned().collect();
                }
                ctx.log(format!(
                    "every node is ready after {:.2} s: {}",
                    t0.elapsed().as_secs_f64(),
                    self.required.join(", ")
                ));
                return Ok(());
            }
            if rt.stopped() {
                bail!("stopped while waiting for {}", missing.join(", "));
            }
            self.check_failed(rt)?;
            if self.last_log.elapsed() > Duration::from_secs(10) {
                ctx.log(format!("waiting for {} to be ready", missing.join(", ")));
                self.last_log = Instant::now();
            }
            rt.wait(None)?;
        }
    }

    fn not_ready(&self, ctx: &NodeCtx, rt: &Runtime) -> Vec<String> {
        if !self.required.is_empty() {
            return self
                .required
                .iter()
                .filter(|n| !rt.peer_is(n, NodeState::Ready))
                .cloned()
                .collect();
        }
        let count = |k: NodeKind| {
            rt.peers
                .iter()
                .filter(|(n, p)| p.status.kind == k && rt.peer_is(n, NodeState::Ready))
                .count()
        };
        let mut missing = Vec::new();
        let want = [
            (NodeKind::Reward, 1),
            (NodeKind::Evaluator, 1),
            (NodeKind::Env, ctx.params.run.num_workers),
        ];
        for (k, n) in want {
            if count(k) < n {
                missing.push(format!("{} {} node(s)", n - count(k), k.name()));
            }
        }
        missing
    }

    /// Fails if a required peer has been silent or failed for too long.
    pub fn check_failed(&mut self, rt: &Runtime) -> Result<()> {
        for n in &self.required {
            let gone = rt
                .peers
                .get(n)
                .is_some_and(|p| p.status.state == NodeState::Failed)
                || (rt.peers.contains_key(n) && rt.peer_lost(n));
            if gone {
                let since = *self
                    .missing_since
                    .entry(n.clone())
                    .or_insert_with(Instant::now);
                if since.elapsed() >= self.peer_timeout {
                    let why = rt
                        .peers
                        .get(n)
                        .map(|p| p.status.describe())
                        .unwrap_or_default();
                    bail!(
                        "node {n} has been gone for {} ms ({why})",
                        self.peer_timeout.as_millis()
                    );
                }
            } else {
                self.missing_since.remove(n);
            }
        }
        Ok(())
    }

    /// Notes restarts of reward nodes (events of other peers are ignored).
    pub fn note(&mut self, events: &[PeerEvent]) {
        for e in events {
            if let PeerEvent::Restarted(n) = e {
                if self.reward_nodes.contains(n) || self.reward_nodes.is_empty() {
                    self.restarting.insert(n.clone());
                }
            }
        }
    }

    /// A reward node that restarted and is ready again: a raw batch sent to
    /// it may have died with it, so the current weights must go out again
    /// (as a new version), now that it can forward what they cause. Other
    /// restarts need nothing: a new env or evaluator receives the latched
    /// weights as it starts, and acts on them once.
    pub fn reward_restarted(&mut self, rt: &Runtime, events: &[PeerEvent]) -> Option<String> {
        self.note(events);
        let back = self
            .restarting
            .iter()
            .find(|n| {
                rt.peer_is(n, NodeState::Ready)
                    && rt
                        .peers
                        .get(*n)
                        .is_some_and(|p| p.status.kind == NodeKind::Reward)
            })
            .cloned()?;
        self.restarting.remove(&back);
        Some(back)
    }
}

/// Announces the end: an empty weights message of phase `done` (latched,
/// so a node that starts late still sees it); returned as sent, to be sent
/// again while some node has not finished.
pub(crate) fn publish_done(
    weights: &mut Publisher<PolicyWeights>,
    version: u64,
    env_steps: u64,
) -> Result<PolicyWeights> {
    let mut done = PolicyWeights::from_params(&Params {
        shapes: crate::nn::Shapes(vec![]),
        data: vec![],
    });
    done.policy_version = version;
    done.env_steps = env_steps;
    done.phase = DONE.into();
    weights.publish(&mut done)?;
    Ok(done)
}

/// After `done`: waits until every node finished (or is gone; see
/// [`rules::EndWait`]), draining `drain` meanwhile and sending `done` again
/// on the retry clock.
pub(crate) fn await_end(
    ctx: &NodeCtx,
    rt: &mut Runtime,
    peers: &mut Peers,
    weights: &mut Publisher<PolicyWeights>,
    done: &PolicyWeights,
    drain: &mut dyn FnMut() -> Result<()>,
) -> Result<()> {
    let mut end = rules::EndWait::new(peers.resend, Instant::now());
    loop {
        drain()?;
        let open = peers
            .required
            .iter()
            .filter(|n| !rt.peer_is(n, NodeState::Finished) && !rt.peer_lost(n))
            .count();
        let now = Instant::now();
        match end.next(now, open) {
            Next::Proceed | Next::Partial => break,
            Next::Resend => {
                ctx.log(format!(
                    "not every node finished {} ms after done: sending done again",
                    end.waited_ms(now)
                ));
                weights.resend(done)?;
            }
            Next::Wait(until) => {
                if rt.stopped() {
                    return Ok(());
                }
                rt.wait(Some(until))?;
            }
        }
    }
    let lost: Vec<&str> = peers
        .required
        .iter()
        .filter(|n| rt.peer_lost(n))
        .map(String::as_str)
        .collect();
    if !lost.is_empty() {
        ctx.log(format!(
            "ending without a final status from {}",
            lost.join(", ")
        ));
    }
    Ok(())
}

/// Waits for the evaluation of `version` (see [`rules::EvalWait`]):
/// the evaluator's result, and each live recorder of the graph having
/// recorded those weights (its status's `recorded_version`). A restarted
/// evaluator needs nothing re-sent: the weights are latched, so it receives
/// them (with `evaluate` set) as it starts. Returns `false` if stopped
/// first. `again(waited_ms)` sends the weights once more.
pub(crate) fn await_eval(
    rt: &mut Runtime,
    peers: &mut Peers,
    evals: &mut Subscriber<EvalResult>,
    version: u64,
    again: &mut dyn FnMut(u128) -> Result<()>,
) -> Result<bool> {
    let mut wait = rules::EvalWait::new(version, peers.resend, Instant::now());
    loop {
        while let Some(e) = evals.try_recv()? {
            wait.result(e.policy_version);
        }
        let recorded: Vec<Option<u64>> = peers
            .recorders
            .iter()
            .filter(|n| !rt.peer_lost(n))
            .map(|n| rt.peers.get(n).and_then(|p| p.status.recorded_version))
            .collect();
        let now = Instant::now();
        match wait.next(now, &recorded) {
            Next::Proceed | Next::Partial => return Ok(true),
            Next::Resend => again(wait.waited_ms(now))?,
            Next::Wait(until) => {
                rt.dropped("eval", evals.rejected());
                if rt.stopped() {
                    return Ok(false);
                }
                let ev = rt.wait(Some(until))?;
                // Restarts are noted (a reward node's matters to the next update).
                peers.note(&ev);
                peers.check_failed(rt)?;
            }
        }
    }
}
