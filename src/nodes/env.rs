//! env node: N environment copies acting with the newest policy received;
//! exactly one batch per weights version (none for a phase's last weights,
//! which no update trains on), so the learner's on-policy updates see only
//! data of the version they sent; weights that come again are answered
//! with the same batch again (the learner asks again for what it lost).
//! Weights are accepted from the run's learner only, and only of the run's
//! phases (others are dropped and counted); `done` ends the node's work.

use super::params::{RunParams, WirePhase};
use super::runtime::{NodeState, Runtime, FINAL_FLUSH};
use super::{NodeCtx, NodeKind};
use crate::gridworld::Gridworld;
use crate::msgs::convert::batch_from_rollout;
use crate::msgs::{PolicyRows, PolicyWeights, Time, TransitionBatch, WeightsHead, WeightsView};
use crate::nn::ParamsRef;
use crate::rl::agent::{self, PhaseReward};
use crate::rl::dqn::Dqn;
use crate::rl::env::{Task, VecEnv};
use crate::rl::rollout::collect;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::OnPolicy;
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Env)?;
    let r = if ctx.params.run.algorithm.is_dqn() {
        run_dqn(ctx, &mut rt)
    } else {
        run_on_policy(ctx, &mut rt)
    };
    rt.conclude(ctx, r)
}

/// One weights message as an on-policy worker received it.
pub enum Received {
    /// Of the phase the worker is in: checked and imported where it lay;
    /// an `Err` (the line to log) was refused and is never acted on.
    Imported {
        head: WeightsHead,
        outcome: Result<(), String>,
    },
    /// The weights the worker acted on last, again.
    Repeat,
    /// Anything else (a new phase, the end, a phase the run lacks): copied
    /// out, checked by the caller.
    Copied(PolicyWeights),
}

/// Reads one weights message where it lies. Within the worker's phase the
/// check (checksum, finite values) runs beside the import, on the other
/// core, where the thread is a pool worker (the learner waits meanwhile):
/// weights that fail it are never acted on, and the next good ones
/// overwrite the whole import. `checking` sums the time of both.
pub fn receive(
    v: WeightsView<'_>,
    state: &mut Option<(String, Box<dyn OnPolicy + Send>, VecEnv)>,
    last: Option<&(u64, Time)>,
    checking: &mut Duration,
) -> Received {
    // Each weights message is acted on once (versions are never reused by
    // a learner; the stamp guards against a foreign replay).
    if last
        .is_some_and(|(ver, stamp)| *ver == v.head.policy_version && *stamp == v.head.header.stamp)
    {
        return Received::Repeat;
    }
    let agent = match state.as_mut() {
        Some((phase, agent, _)) if *phase == v.head.phase => agent,
        _ => return Received::Copied(v.to_weights()),
    };
    let t = Instant::now();
    let shapes = v.layer_shapes();
    let p = ParamsRef {
        shapes: &shapes,
        data: &v.data,
    };
    let version = v.head.policy_version;
    let checked = || {
        v.check(&shapes)
            .map_err(|e| format!("rejected weights: {e}"))
    };
    let import = |agent: &mut Box<dyn OnPolicy + Send>| {
        agent
            .import_policy_view(p)
            .map_err(|e| format!("rejected weights v{version}: {e}"))
    };
    let outcome = if crate::nn::in_pool() {
        let (c, i) = rayon::join(checked, || import(agent));
        c.and(i)
    } else {
        checked().and_then(|()| import(agent))
    };
    *checking += t.elapsed();
    Received::Imported {
        head: v.head.clone(),
        outcome,
    }
}

/// The newest weights waiting, if any (keep-last: older ones are skipped).
fn newest(policy: &mut Subscriber<PolicyWeights>) -> Result<Option<PolicyWeights>> {
    let mut w = None;
    while let Some(n) = policy.try_recv()? {
        w = Some(n);
    }
    Ok(w)
}

/// Where a worker's time goes, summed over its batches: receiving and
/// decoding weights, checking and importing them, the rollout, encoding
/// and publishing the batch.
#[derive(Debug, Default, Clone, Copy)]
struct BatchTimes {
    receive: Duration,
    check: Duration,
    rollout: Duration,
    publish: Duration,
}

/// A worker's phase: its name, its actor and its environments.
type PhaseState = (String, Box<dyn OnPolicy + Send>, VecEnv);

/// What the newest weights ask of an on-policy worker.
enum Step {
    /// Act on them: (version, stamp, phase steps).
    Act(u64, Time, u64),
    /// Nothing to act on (no weights, a repeat, refused weights).
    Skip,
    /// The run is over.
    Done,
    /// Asked to stop.
    Stopped,
}

/// An on-policy worker: one batch per weights version.
struct OnPolicyWorker<'a> {
    ctx: &'a NodeCtx,
    w: Worker,
    /// The policy rows a rollout computed, for the learner (one host only).
    rows_out: Option<Publisher<PolicyRows>>,
    state: Option<PhaseState>,
    /// The weights acted on last.
    last: Option<(u64, Time)>,
    /// The batch sent for `last`: the answer to those weights sent again.
    sent: Option<TransitionBatch>,
    steps: u64,
    /// The run's only worker splits each rollout step's new rows over both
    /// cores, as the in-process loop does; several workers would contend
    /// for the cores, so each keeps its rollout on one.
    alone: bool,
    times: BatchTimes,
    batches: u32,
    /// Weights refused: of a phase the run does not have, or failing their
    /// check (dropped, counted in the status with those the subscriber
    /// refused).
    refused: u64,
}

fn run_on_policy(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let w = Worker::open(ctx, rt)?;
    // Over one host's memory the rows the policy computed while acting go
    // to the learner, which then need not compute them again (a copy
    // against the work of computing them); over DDS workers may be on
    // other hosts, so nothing is sent. Not waited for: a learner that
    // misses them computes them.
    let rows_out = match ctx.transport.one_host() && ctx.params.node.share_rows {
        true => Some(Publisher::<PolicyRows>::new(
            ctx.transport.as_ref(),
            ctx.topics().policy_rows(),
            &run.run_id,
            &ctx.name,
        )?),
        false => None,
    };
    ctx.log(format!(
        "worker {}: waiting for weights on {}",
        w.wid,
        ctx.topics().policy().name
    ));
    let mut worker = OnPolicyWorker {
        ctx,
        w,
        rows_out,
        state: None,
        last: None,
        sent: None,
        steps: 0,
        alone: run.num_workers == 1,
        times: BatchTimes::default(),
        batches: 0,
        refused: 0,
    };
    loop {
        match worker.receive(rt)? {
            Step::Act(version, stamp, at) => worker.act(rt, version, stamp, at)?,
            Step::Skip => {}
            Step::Done => break,
            Step::Stopped => return Ok(()),
        }
    }
    worker.log_times();
    let out = &mut worker.w.out;
    rt.flushed("transitions/raw", out.flush(FINAL_FLUSH));
    rt.published(&[("transitions/raw", out.published())], true);
    Ok(())
}

impl OnPolicyWorker<'_> {
    /// Reads the newest weights where they lie: within the worker's phase
    /// each message is checked and imported from the transport's buffer
    /// (`receive`); waits if there are none.
    fn receive(&mut self, rt: &mut Runtime) -> Result<Step> {
        let t0 = Instant::now();
        let mut checking = Duration::ZERO;
        let mut newest = None;
        let (state, last) = (&mut self.state, self.last.as_ref());
        while let Some(r) = self
            .w
            .policy
            .try_recv_view(|v| receive(v, state, last, &mut checking))?
        {
            newest = Some(r);
        }
        let Some(got) = newest else {
            // What the subscriber refused shows at once, too.
            self.count_refused(rt, 0);
            if rt.stopped() {
                return Ok(Step::Stopped);
            }
            rt.wait(None)?;
            return Ok(Step::Skip);
        };
        self.times.receive += t0.elapsed().saturating_sub(checking);
        self.times.check += checking;
        match got {
            Received::Repeat => {
                // The learner lacks this batch (lost here or at the reward
                // node): the same bytes again, not a new rollout.
                if let Some(b) = self.sent.as_ref() {
                    self.w.out.resend(b)?;
                }
                Ok(Step::Skip)
            }
            Received::Imported { head, outcome } => {
                if let Err(e) = outcome {
                    self.ctx.log(e);
                    self.count_refused(rt, 1);
                    return Ok(Step::Skip);
                }
                self.count_refused(rt, 0);
                let (v, stamp, at) = (head.policy_version, head.header.stamp, head.phase_env_steps);
                Ok(Step::Act(v, stamp, at))
            }
            Received::Copied(w) => self.enter_phase(rt, w),
        }
    }

    /// Counts `n` more refused weights in the status.
    fn count_refused(&mut self, rt: &Runtime, n: u64) {
        self.refused += n;
        rt.dropped("policy", self.w.policy.rejected() + self.refused);
    }

    /// Weights of another phase (or the end): a new phase's actor and
    /// environments, made only from weights that passed the check.
    fn enter_phase(&mut self, rt: &Runtime, mut w: PolicyWeights) -> Result<Step> {
        let (ctx, run) = (self.ctx, &self.ctx.params.run);
        let reward = match weights_phase(ctx, rt, &self.w.policy, &mut self.refused, &w.phase) {
            Phase::Act(reward) => reward,
            Phase::Done => return Ok(Step::Done),
            Phase::Drop => return Ok(Step::Skip),
        };
        let t1 = Instant::now();
        let params = match w.take_params() {
            Ok(p) => p,
            Err(e) => {
                ctx.log(format!("rejected weights: {e}"));
                self.count_refused(rt, 1);
                return Ok(Step::Skip);
            }
        };
        // Seeded by the phase, not by this worker's history: a batch of
        // the old phase that the learner drops as stale (it arrives or not,
        // by timing) must not change the new phase.
        let (world, goal, wid) = (&self.w.world, self.w.goal, self.w.wid);
        let (actor_seed, env_seed) = phase_seeds(run, reward, goal, wid, w.phase_env_steps);
        let Some(mut agent) = agent::on_policy(run.algorithm, run.configs(), world, actor_seed)
        else {
            anyhow::bail!("algorithm {:?} has no on-policy actor", run.algorithm);
        };
        if let Err(e) = agent.import_policy(&params) {
            ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
            self.count_refused(rt, 1);
            return Ok(Step::Skip);
        }
        let env = phase_env(ctx, world, goal, &w.phase, reward, env_seed);
        self.state = Some((w.phase.clone(), agent, env));
        self.times.check += t1.elapsed();
        Ok(Step::Act(
            w.policy_version,
            w.header.stamp,
            w.phase_env_steps,
        ))
    }

    /// One rollout with the weights of `version`, published as its batch
    /// (none for a phase's last weights: evaluated, never trained on, so
    /// every batch a worker sends is one an update waits for).
    fn act(&mut self, rt: &Runtime, version: u64, stamp: Time, at: u64) -> Result<()> {
        let run = &self.ctx.params.run;
        let (phase, agent, env) = self.state.as_mut().expect("a phase to act in");
        self.last = Some((version, stamp));
        if matches!(run.wire_phase(phase), Some(WirePhase::Train(p)) if at >= p.steps) {
            self.sent = None;
            return Ok(());
        }
        if rt.state() != NodeState::Running {
            rt.set_state(NodeState::Running, "");
        }
        let t2 = Instant::now();
        let ro = match self.alone {
            true => agent.act(env),
            false => crate::nn::serially(|| agent.act(env)),
        };
        let t3 = Instant::now();
        self.steps += ro.len() as u64;
        // Published before the batch, so that they are there when the
        // batch reaches the learner (through the reward node).
        if let Some(pub_) = self.rows_out.as_mut() {
            if let Some(mut r) = policy_rows(agent.as_ref(), &ro.obs) {
                r.worker_id = self.w.wid;
                r.policy_version = version;
                r.phase = phase.clone();
                // Only a saving: a failure (rows above the message size
                // limit, say) stops them, not the worker.
                if let Err(e) = pub_.publish(&mut r) {
                    self.ctx
                        .log(format!("policy rows not sent from now on: {e}"));
                    self.rows_out = None;
                }
            }
        }
        let mut b = batch_from_rollout(&ro, self.w.wid);
        b.policy_version = version;
        b.env_steps = self.steps;
        b.phase = phase.clone();
        self.w.out.publish(&mut b)?;
        self.times.rollout += t3 - t2;
        self.times.publish += t3.elapsed();
        self.batches += 1;
        self.sent = Some(b);
        Ok(())
    }

    fn log_times(&self) {
        if self.batches == 0 {
            return;
        }
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / self.batches as f64;
        let t = &self.times;
        self.ctx.log(format!(
            "per batch ({}): receive+decode weights {:.3} ms, check (checksum, finite) + import {:.3} ms, rollout {:.3} ms, encode+publish {:.3} ms",
            self.batches,
            ms(t.receive),
            ms(t.check),
            ms(t.rollout),
            ms(t.publish)
        ));
    }
}

/// The rows of the distinct states of `obs` (in first-visit order) that
/// acting left in the policy's cache, if it keeps such rows.
pub fn policy_rows(agent: &dyn OnPolicy, obs: &[usize]) -> Option<PolicyRows> {
    let row_len = agent.policy_row_len()?;
    let mut seen = vec![false; obs.iter().max().map_or(0, |&m| m + 1)];
    let states: Vec<usize> = obs
        .iter()
        .filter(|&&s| !std::mem::replace(&mut seen[s], true))
        .copied()
        .collect();
    let rows = agent.policy_rows(&states)?;
    Some(PolicyRows {
        row_len: row_len as u32,
        states: states.iter().map(|&s| s as u32).collect(),
        rows,
        ..Default::default()
    })
}

/// DQN workers act ε-greedily with the newest Q-network they have and keep
/// streaming batches (one episode length per batch) without waiting for new
/// weights; a full learner queue slows them down (reliable stream).
fn run_dqn(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let Worker {
        wid,
        world,
        goal,
        mut policy,
        mut out,
    } = Worker::open(ctx, rt)?;
    // Its weights are always the learner's; only ε-greedy draws are its own.
    let explore = run.seeds().of(Role::Explore, wid);
    let mut dqn = agent::off_policy(run.algorithm, &run.dqn, &world, explore);
    let mut rng = crate::nn::Rng::new(explore);
    let mut current: Option<(String, u64, VecEnv)> = None;
    let mut last: Option<(u64, Time)> = None;
    let mut steps = 0u64;
    // Refused weights, as in `run_on_policy`.
    let mut refused = 0u64;
    loop {
        if rt.stopped() {
            return Ok(());
        }
        // Wait for the first weights; afterwards only look for newer ones.
        let newest = newest(&mut policy)?;
        if newest.is_none() && current.is_none() {
            rt.wait(None)?;
            continue;
        }
        if let Some(w) = newest {
            match weights_phase(ctx, rt, &policy, &mut refused, &w.phase) {
                Phase::Act(reward) => {
                    let q = DqnWorker {
                        ctx,
                        wid,
                        world: &world,
                        goal,
                    };
                    if let Err(e) = q.adopt(&mut dqn, &mut current, &mut last, &w, reward) {
                        ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                        refused += 1;
                        rt.dropped("policy", policy.rejected() + refused);
                    }
                }
                Phase::Done => break,
                Phase::Drop => continue,
            }
        }
        let Some((phase, version, env)) = current.as_mut() else {
            continue;
        };
        if rt.state() != NodeState::Running {
            rt.set_state(NodeState::Running, "");
        }
        // Statuses of peers are read between batches (no wait: DQN
        // workers stream).
        rt.poll_peers()?;
        // ε-greedy choices as one-hot distributions: the shared rollout
        // collector then records exactly those actions.
        let ro = collect(env, run.env.episode_length, &mut rng, |states, goals| {
            let actions = dqn.act(states, goals);
            dqn.set_steps(dqn.steps() + states.len());
            actions
                .into_iter()
                .map(|a| std::array::from_fn(|k| if k == a { 1.0 } else { 0.0 }))
                .collect()
        });
        steps += ro.len() as u64;
        let mut b = batch_from_rollout(&ro, wid);
        b.policy_version = *version;
        b.env_steps = steps;
        b.phase = phase.clone();
        out.publish(&mut b)?;
    }
    rt.flushed("transitions/raw", out.flush(FINAL_FLUSH));
    rt.published(&[("transitions/raw", out.published())], true);
    Ok(())
}

/// What a DQN worker's weights adoption needs to know.
struct DqnWorker<'a> {
    ctx: &'a NodeCtx,
    wid: u32,
    world: &'a Gridworld,
    goal: usize,
}

impl DqnWorker<'_> {
    /// Adopts weights not acted on yet: the Q-network and ε's step count,
    /// and in a new phase fresh environments; an error names what was
    /// wrong with them.
    fn adopt(
        &self,
        dqn: &mut Dqn,
        current: &mut Option<(String, u64, VecEnv)>,
        last: &mut Option<(u64, Time)>,
        w: &PolicyWeights,
        reward: PhaseReward,
    ) -> Result<(), String> {
        let key = (w.policy_version, w.header.stamp.clone());
        if last.as_ref() == Some(&key) {
            return Ok(());
        }
        *last = Some(key);
        let p = w.to_params().map_err(|e| e.to_string())?;
        dqn.import_q(&p).map_err(|e| e.to_string())?;
        dqn.set_steps(w.phase_env_steps as usize);
        match current.as_mut() {
            Some(c) if c.0 == w.phase => c.1 = w.policy_version,
            _ => {
                let run = &self.ctx.params.run;
                let (_, seed) = phase_seeds(run, reward, self.goal, self.wid, w.phase_env_steps);
                let env = phase_env(self.ctx, self.world, self.goal, &w.phase, reward, seed);
                *current = Some((w.phase.clone(), w.policy_version, env));
            }
        }
        Ok(())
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
    /// Opens the endpoints and reports `ready` once the raw stream reaches
    /// the reward node (and recorder).
    fn open(ctx: &NodeCtx, rt: &mut Runtime) -> Result<Worker> {
        let run = &ctx.params.run;
        let wid = ctx.params.node.worker_id;
        let world = ctx.world()?;
        let goal = ctx.goal(&world)?;
        let (t, topics) = (ctx.transport.as_ref(), ctx.topics());
        let policy = Subscriber::filtered(t, topics.policy(), ctx.filter(&[NodeKind::Learner]))?;
        let mut out = Publisher::new(t, topics.transitions_raw(), &run.run_id, &ctx.name)?;
        rt.await_matched(&mut [(
            "transitions/raw",
            &mut || out.matched(),
            ctx.consumers(&[NodeKind::Reward, NodeKind::Recorder]),
        )])?;
        rt.set_state(NodeState::Ready, "");
        Ok(Worker {
            wid,
            goal,
            world,
            policy,
            out,
        })
    }
}
