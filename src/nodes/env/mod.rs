//! env node: N environment copies acting with the newest policy received;
//! exactly one batch per weights version (none for a phase's last weights,
//! which no update trains on), so the learner's on-policy updates see only
//! data of the version they sent — or, under `max_policy_lag: k`, also
//! batches on the weights it holds while the learner updates, as far as
//! k allows (`ahead`); weights that come again are answered with the same
//! batch again (the learner asks again for what it lost).
//! Weights are accepted from the run's learner only, and only of the run's
//! phases (others are dropped and counted); `done` ends the node's work.

mod ahead;
mod dqn;
mod on_policy;

use super::node::{Node, Stream};
use super::params::{RunParams, WirePhase};
use super::runtime::Runtime;
use super::{NodeCtx, NodeKind};
use crate::gridworld::Gridworld;
use crate::msgs::{PolicyWeights, TransitionBatch};
use crate::rl::agent::PhaseReward;
use crate::rl::env::{Task, VecEnv};
use crate::rl::seeds::{JobKind, Role};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::sync::Arc;

pub fn run(ctx: &NodeCtx) -> Result<()> {
    super::node::run::<Env>(ctx)
}

/// The env node: its worker, on-policy or DQN by the run's algorithm.
struct Env<'a> {
    ctx: &'a NodeCtx,
    w: Worker,
}

impl<'a> Node<'a> for Env<'a> {
    const KIND: NodeKind = NodeKind::Env;

    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        Ok(Env {
            ctx,
            w: Worker::open(ctx)?,
        })
    }

    fn streams(&mut self) -> Vec<Stream> {
        vec![Stream {
            label: "transitions/raw",
            matched: self.w.out.matched(),
            expected: self.ctx.consumers(&[NodeKind::Reward, NodeKind::Recorder]),
        }]
    }

    fn serve(self, rt: &mut Runtime) -> Result<()> {
        rt.pausable();
        if self.ctx.params.run.algorithm.is_dqn() {
            dqn::run(self.ctx, rt, self.w)
        } else {
            on_policy::run(self.ctx, rt, self.w)
        }
    }
}

/// What a worker does with weights of a phase.
enum Phase {
    /// Act on them, for a phase that trains on this reward.
    Act(PhaseReward),
    /// The run is over.
    Done,
    /// Not a phase of this run: dropped.
    Drop,
}

/// Resolves weights' phase against the run's phases; the status counts
/// the refused ones (`refused`, which counts those of unknown phases) with
/// those the subscriber refused.
fn weights_phase(
    ctx: &NodeCtx,
    rt: &Runtime,
    policy: &Subscriber<PolicyWeights>,
    refused: &mut u64,
    phase: &str,
) -> Phase {
    let what = match ctx.params.run.wire_phase(phase) {
        Some(WirePhase::Train(p)) => Phase::Act(p.reward),
        Some(WirePhase::Done) => {
            ctx.log("run done");
            Phase::Done
        }
        None => {
            *refused += 1;
            Phase::Drop
        }
    };
    rt.dropped("policy", policy.rejected() + *refused);
    what
}

/// A fresh env for a phase. Rewards are the reward node's business (raw
/// batches carry 0); the goal is shown only in phases that train on it.
fn phase_env(
    ctx: &NodeCtx,
    world: &Gridworld,
    goal: usize,
    phase: &str,
    reward: PhaseReward,
    seed: u64,
) -> VecEnv {
    let run = &ctx.params.run;
    let task = Task {
        goal: (reward == PhaseReward::Goal).then_some(goal),
        reward: vec![0.0; world.num_states()],
    };
    ctx.log(format!("phase {phase}: {} envs", run.env.num_envs));
    VecEnv::with_tasks(world.clone(), Arc::new(vec![task]), run.env.clone(), seed)
}

/// What both kinds of worker start from.
struct Worker {
    wid: u32,
    world: Gridworld,
    goal: usize,
    policy: Subscriber<PolicyWeights>,
    out: Publisher<TransitionBatch>,
}

/// A worker's (actor, environments) seeds in a phase: its share of the
/// streams of the phase's job ([`JobKind::of_phase`]), so that worker 0 of a
/// run draws what an experiment's in-process loop draws, XOR the phase's
/// steps when the weights it starts the phase with were made: 0 for the
/// phase's first weights (an on-policy worker always gets them, unless it
/// (re)started inside the phase, when it then does not repeat the phase's
/// first draws). The actor's seed is the learner's agent's: its
/// generator, past the initial weights it draws and replaces, samples the
/// actions the learner's own `collect` would.
fn phase_seeds(run: &RunParams, reward: PhaseReward, goal: usize, wid: u32, at: u64) -> (u64, u64) {
    let (seeds, job) = (run.seeds(), JobKind::of_phase(reward, goal).index());
    (
        seeds.of_worker(Role::Agent, job, wid) ^ at,
        seeds.of_worker(Role::Env, job, wid) ^ at,
    )
}

impl Worker {
    /// Opens the endpoints.
    fn open(ctx: &NodeCtx) -> Result<Worker> {
        let run = &ctx.params.run;
        let wid = ctx.params.node.env.worker_id;
        let world = ctx.world()?;
        let goal = ctx.goal(&world)?;
        let (t, topics) = (ctx.transport.as_ref(), ctx.topics());
        let weights = if ctx.own_weights_topics() {
            topics.policy_of(wid)
        } else {
            topics.policy()
        };
        let policy = Subscriber::filtered(t, weights, ctx.filter(&[NodeKind::Learner]))?;
        let out = Publisher::new(t, topics.transitions_raw(), &run.run_id, &ctx.name)?;
        Ok(Worker {
            wid,
            goal,
            world,
            policy,
            out,
        })
    }
}
