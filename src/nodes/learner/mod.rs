//! learner node: runs the phases in order and coordinates the run; the
//! on-policy algorithms (`on_policy`) and DQN (`off_policy`) are its two
//! modules, sharing readiness, restarts, evaluation waits and the end of
//! the run (here) and checkpoints (`checkpoint`).
//!
//! * Step 0 waits until every node of the run's graph is ready.
//! * Each update publishes weights (version v; `evaluate` set at the
//!   phase's evaluation points), then, at an evaluation point, waits for
//!   the evaluator's result of v, and gathers the batches of v (stale ones
//!   are dropped: on-policy; under `max_policy_lag: k` batches of v − k
//!   .. v answer, corrected for by the update). After the first batch it
//!   waits at most `worker_timeout_ms` for the other live workers.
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
mod peers;
mod rows;
pub mod rules;
mod weights_out;

pub use checkpoint::{resume_params, CheckpointState, Checkpoints, Progress};
pub use on_policy::phase_agent;
pub(crate) use peers::Peers;
pub use weights_out::WeightsOut;

use super::node::Stream;
use super::runtime::{NodeState, Runtime};
use super::{LearnerPorts, NodeCtx, NodeKind, DONE};
use crate::msgs::PolicyWeights;
use crate::nn::Params;
use anyhow::Result;
use rules::Next;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    if ctx.params.run.algorithm.is_dqn() {
        super::node::run::<off_policy::Learner>(ctx)
    } else {
        super::node::run::<on_policy::Learner>(ctx)
    }
}

/// Both learners' stream: their statistics must reach the recorder.
fn streams(ctx: &NodeCtx, ports: &mut LearnerPorts) -> Vec<Stream> {
    vec![Stream {
        label: "stats",
        matched: ports.stats.matched(),
        expected: ctx.consumers(&[NodeKind::Recorder]),
    }]
}

/// Step 0: once every node of the run is ready.
fn step_zero(ctx: &NodeCtx, rt: &mut Runtime, peers: &mut Peers) -> Result<()> {
    peers.await_ready(ctx, rt)?;
    rt.set_state(NodeState::Running, "");
    Ok(())
}

/// Env steps per second, measured over windows of at least a second (the
/// `sps` of the learner's statistics); one per phase.
pub(crate) struct StepRate {
    since: Instant,
    steps: u64,
    rate: f64,
}

impl StepRate {
    pub fn new() -> StepRate {
        StepRate {
            since: Instant::now(),
            steps: 0,
            rate: 0.0,
        }
    }

    /// Counts `n` more steps; the rate of the last full window.
    pub fn add(&mut self, n: u64) -> f64 {
        self.steps += n;
        if self.since.elapsed() > Duration::from_secs(1) {
            self.rate = self.steps as f64 / self.since.elapsed().as_secs_f64();
            (self.since, self.steps) = (Instant::now(), 0);
        }
        self.rate
    }
}

/// The mean of the episode returns an update saw (NaN for none).
pub(crate) fn mean_return(returns: &[f64]) -> f64 {
    if returns.is_empty() {
        f64::NAN
    } else {
        returns.iter().sum::<f64>() / returns.len() as f64
    }
}

/// Announces the end: an empty weights message of phase `done` (latched,
/// so a node that starts late still sees it); returned as sent, to be sent
/// again while some node has not finished.
pub(crate) fn publish_done(
    weights: &mut WeightsOut,
    version: u64,
    env_steps: u64,
) -> Result<PolicyWeights> {
    let mut done = PolicyWeights::from_params(&Params {
        shapes: crate::nn::Shapes(vec![]),
        data: vec![],
        layout: crate::nn::Layout::Mlp,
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
    weights: &mut WeightsOut,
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

/// Waits for the evaluation of the weights `w` just published (see
/// [`rules::EvalWait`]): the evaluator's result, and each live recorder of
/// the graph having recorded those weights and their result (its status's
/// `recorded_version`); lost weights or a lost result: `w` goes out again
/// (and the evaluator answers with the same result again).
/// A restarted evaluator needs nothing re-sent: the weights are latched,
/// so it receives them (with `evaluate` set) as it starts. Returns `false`
/// if stopped first.
pub(crate) fn await_eval(
    ctx: &NodeCtx,
    rt: &mut Runtime,
    peers: &mut Peers,
    ports: &mut LearnerPorts,
    w: &PolicyWeights,
) -> Result<bool> {
    let version = w.policy_version;
    let mut wait = rules::EvalWait::new(version, peers.resend, Instant::now());
    loop {
        while let Some(e) = ports.evals.try_recv()? {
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
            Next::Resend => {
                ctx.log(format!(
                    "evaluation of v{version}: no result after {} ms; sending v{version} again",
                    wait.waited_ms(now)
                ));
                ports.weights.resend(w)?;
            }
            Next::Wait(until) => {
                rt.dropped("eval", ports.evals.rejected());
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
