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

fn run_on_policy(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let Worker {
        wid,
        world,
        goal,
        mut policy,
        mut out,
    } = Worker::open(ctx, rt)?;
    // Over one host's memory the rows the policy computed while acting go
    // to the learner, which then need not compute them again (a copy of
    // ~0.2 MB against ~0.5 ms of work); over DDS workers may be on other
    // hosts, so nothing is sent. Not waited for: a learner that misses
    // them computes them.
    let mut rows_out = match ctx.transport.one_host() && ctx.params.node.share_rows {
        true => Some(Publisher::<PolicyRows>::new(
            ctx.transport.as_ref(),
            ctx.topics().policy_rows(),
            &run.run_id,
            &ctx.name,
        )?),
        false => None,
    };
    let mut state: Option<(String, Box<dyn OnPolicy + Send>, VecEnv)> = None;
    let mut last: Option<(u64, Time)> = None;
    // The batch sent for `last`: the answer to those weights sent again.
    let mut sent: Option<TransitionBatch> = None;
    let mut steps = 0u64;
    // The run's only worker splits each rollout step's new rows over both
    // cores, as the in-process loop does (measured 1.14× the pipeline's
    // rate, median of six launches); several workers would contend for the
    // cores (measured no faster), so each keeps its rollout on one.
    let alone = run.num_workers == 1;
    ctx.log(format!(
        "worker {wid}: waiting for weights on {}",
        ctx.topics().policy().name
    ));
    // Where a worker's time goes, per batch (logged at the end).
    let mut split = [Duration::ZERO; 4];
    let mut batches = 0u32;
    // Weights refused: of a phase the run does not have, or failing their
    // check (dropped, counted in the status with those the subscriber
    // refused).
    let mut refused = 0u64;
    loop {
        let t0 = Instant::now();
        // Read where they lie: within the worker's phase each message is
        // checked and imported from the transport's buffer (`receive`).
        let mut checking = Duration::ZERO;
        let mut newest = None;
        while let Some(r) =
            policy.try_recv_view(|v| receive(v, &mut state, last.as_ref(), &mut checking))?
        {
            newest = Some(r);
        }
        let Some(got) = newest else {
            // What the subscriber refused shows at once, too.
            rt.dropped("policy", policy.rejected() + refused);
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
            continue;
        };
        split[0] += t0.elapsed().saturating_sub(checking);
        split[1] += checking;
        let (version, stamp, at) = match got {
            Received::Repeat => {
                // The learner lacks this batch (lost here or at the reward
                // node): the same bytes again, not a new rollout.
                if let Some(b) = sent.as_ref() {
                    out.resend(b)?;
                }
                continue;
            }
            Received::Imported { head, outcome } => {
                let failed = outcome.is_err();
                if let Err(e) = outcome {
                    ctx.log(e);
                    refused += 1;
                }
                rt.dropped("policy", policy.rejected() + refused);
                if failed {
                    continue;
                }
                (head.policy_version, head.header.stamp, head.phase_env_steps)
            }
            Received::Copied(mut w) => {
                let reward = match weights_phase(ctx, rt, &policy, &mut refused, &w.phase) {
                    Phase::Act(reward) => reward,
                    Phase::Done => break,
                    Phase::Drop => continue,
                };
                let t1 = Instant::now();
                let params = match w.take_params() {
                    Ok(p) => p,
                    Err(e) => {
                        ctx.log(format!("rejected weights: {e}"));
                        refused += 1;
                        rt.dropped("policy", policy.rejected() + refused);
                        continue;
                    }
                };
                // A new phase's state is made only from weights that passed
                // the check. Seeded by the phase, not by this worker's
                // history: a batch of the old phase that the learner drops
                // as stale (it arrives or not, by timing) must not change
                // the new phase.
                let (actor_seed, env_seed) = phase_seeds(run, reward, goal, wid, w.phase_env_steps);
                let Some(mut agent) =
                    agent::on_policy(run.algorithm, run.configs(), &world, actor_seed)
                else {
                    anyhow::bail!("algorithm {:?} has no on-policy actor", run.algorithm);
                };
                if let Err(e) = agent.import_policy(&params) {
                    ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                    refused += 1;
                    rt.dropped("policy", policy.rejected() + refused);
                    continue;
                }
                let env = phase_env(ctx, &world, goal, &w.phase, reward, env_seed);
                state = Some((w.phase.clone(), agent, env));
                split[1] += t1.elapsed();
                (w.policy_version, w.header.stamp, w.phase_env_steps)
            }
        };
        let key = (version, stamp);
        let (phase, agent, env) = state.as_mut().expect("set above");
        // A phase's last weights (evaluated, never trained on): no batch,
        // so every batch a worker sends is one an update waits for.
        if matches!(run.wire_phase(phase), Some(WirePhase::Train(p)) if at >= p.steps) {
            last = Some(key);
            sent = None;
            continue;
        }
        if rt.state() != NodeState::Running {
            rt.set_state(NodeState::Running, "");
        }
        let t2 = Instant::now();
        let ro = match alone {
            true => agent.act(env),
            false => crate::nn::serially(|| agent.act(env)),
        };
        let t3 = Instant::now();
        steps += ro.len() as u64;
        // Published before the batch, so that they are there when the
        // batch reaches the learner (through the reward node).
        if let Some(pub_) = rows_out.as_mut() {
            if let Some(mut r) = policy_rows(agent.as_ref(), &ro.obs) {
                r.worker_id = wid;
                r.policy_version = version;
                r.phase = phase.clone();
                // Only a saving: a failure (rows above the message size
                // limit, say) stops them, not the worker.
                if let Err(e) = pub_.publish(&mut r) {
                    ctx.log(format!("policy rows not sent from now on: {e}"));
                    rows_out = None;
                }
            }
        }
        let mut b = batch_from_rollout(&ro, wid);
        b.policy_version = version;
        b.env_steps = steps;
        b.phase = phase.clone();
        out.publish(&mut b)?;
        split[2] += t3 - t2;
        split[3] += t3.elapsed();
        batches += 1;
        last = Some(key);
        sent = Some(b);
    }
    if batches > 0 {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / batches as f64;
        ctx.log(format!(
            "per batch ({batches}): receive+decode weights {:.3} ms, check (checksum, finite) + import {:.3} ms, rollout {:.3} ms, encode+publish {:.3} ms",
            ms(split[0]),
            ms(split[1]),
            ms(split[2]),
            ms(split[3])
        ));
    }
    rt.flushed("transitions/raw", out.flush(FINAL_FLUSH));
    rt.published(&[("transitions/raw", out.published())], true);
    Ok(())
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
            let reward = match weights_phase(ctx, rt, &policy, &mut refused, &w.phase) {
                Phase::Act(reward) => reward,
                Phase::Done => break,
                Phase::Drop => continue,
            };
            let key = (w.policy_version, w.header.stamp.clone());
            if last.as_ref() != Some(&key) {
                last = Some(key);
                match w
                    .to_params()
                    .map_err(|e| e.to_string())
                    .and_then(|p| dqn.import_q(&p).map_err(|e| e.to_string()))
                {
                    Ok(()) => {
                        dqn.set_steps(w.phase_env_steps as usize);
                        if current.as_ref().map(|c| c.0.as_str()) != Some(w.phase.as_str()) {
                            let (_, seed) = phase_seeds(run, reward, goal, wid, w.phase_env_steps);
                            let env = phase_env(ctx, &world, goal, &w.phase, reward, seed);
                            current = Some((w.phase.clone(), w.policy_version, env));
                        } else if let Some(c) = current.as_mut() {
                            c.1 = w.policy_version;
                        }
                    }
                    Err(e) => {
                        ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                        refused += 1;
                        rt.dropped("policy", policy.rejected() + refused);
                    }
                }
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
