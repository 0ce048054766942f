//! env node: N environment copies acting with the newest policy received;
//! exactly one batch per weights message, so the learner's on-policy
//! updates see only data of the version they sent.

use super::convert::batch_from_rollout;
use super::{NodeCtx, DONE};
use crate::experiment::run::on_policy_agent;
use crate::gridworld::Gridworld;
use crate::msgs::{PolicyWeights, Time, TransitionBatch};
use crate::rl::env::{Task, VecEnv};
use crate::rl::rollout::collect;
use crate::rl::train::OnPolicy;
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::sync::Arc;
use std::time::Duration;

pub fn run(ctx: &NodeCtx) -> Result<()> {
    if ctx.params.run.algorithm.is_dqn() {
        return run_dqn(ctx);
    }
    let run = &ctx.params.run;
    let Worker {
        wid,
        world,
        goal,
        mut policy,
        mut out,
        seed,
    } = Worker::open(ctx)?;
    let mut state: Option<(String, Box<dyn OnPolicy + Send>, VecEnv)> = None;
    let mut last: Option<(u64, Time)> = None;
    let mut steps = 0u64;
    ctx.log(format!(
        "worker {wid}: waiting for weights on {}",
        ctx.topics().policy().name
    ));
    while !ctx.stopped() {
        let Some(mut w) = policy.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        // Keep-last semantics everywhere: act on the newest only.
        while let Some(newer) = policy.try_recv()? {
            w = newer;
        }
        if w.phase == DONE {
            ctx.log("run done");
            break;
        }
        // Each weights message is acted on once (a restarted learner may
        // reuse version numbers, never stamps).
        let key = (w.policy_version, w.header.stamp.clone());
        if last.as_ref() == Some(&key) {
            continue;
        }
        let params = match w.take_params() {
            Ok(p) => p,
            Err(e) => {
                ctx.log(format!("rejected weights: {e}"));
                continue;
            }
        };
        if state.as_ref().map(|s| s.0.as_str()) != Some(w.phase.as_str()) {
            let Some(agent) = on_policy_agent(
                run.algorithm,
                &run.reinforce,
                &run.actor_critic,
                &run.ppo,
                &world,
                seed,
            ) else {
                anyhow::bail!("algorithm {:?} has no on-policy actor", run.algorithm);
            };
            let env = phase_env(ctx, &world, goal, &w.phase, seed ^ steps);
            state = Some((w.phase.clone(), agent, env));
        }
        let (phase, agent, env) = state.as_mut().expect("set above");
        if let Err(e) = agent.import_policy(&params) {
            ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
            continue;
        }
        let ro = agent.collect(env);
        steps += ro.len() as u64;
        let mut b = batch_from_rollout(&ro, wid);
        b.policy_version = w.policy_version;
        b.env_steps = steps;
        b.phase = phase.clone();
        out.publish(&mut b)?;
        last = Some(key);
    }
    Ok(())
}

/// DQN workers act ε-greedily with the newest Q-network they have and keep
/// streaming batches (one episode length per batch) without waiting for new
/// weights; a full learner queue slows them down (reliable stream).
fn run_dqn(ctx: &NodeCtx) -> Result<()> {
    let run = &ctx.params.run;
    let Worker {
        wid,
        world,
        goal,
        mut policy,
        mut out,
        seed,
    } = Worker::open(ctx)?;
    let mut dqn = super::make_dqn(run, &world, seed);
    let mut rng = crate::nn::Rng::new(seed ^ 0xD0);
    let mut current: Option<(String, u64, VecEnv)> = None;
    let mut last: Option<(u64, Time)> = None;
    let mut steps = 0u64;
    while !ctx.stopped() {
        // Block for the first weights; afterwards only look for newer ones.
        let wait = if current.is_some() {
            Duration::ZERO
        } else {
            Duration::from_millis(100)
        };
        let mut newest = policy.recv_timeout(wait)?;
        while let Some(w) = policy.try_recv()? {
            newest = Some(w);
        }
        if let Some(w) = newest {
            if w.phase == DONE {
                ctx.log("run done");
                break;
            }
            let key = (w.policy_version, w.header.stamp.clone());
            if last.as_ref() != Some(&key) {
                last = Some(key);
                match w
                    .to_params()
                    .and_then(|p| dqn.import_q(&p).map_err(|e| e.to_string()))
                {
                    Ok(()) => {
                        dqn.set_steps(w.phase_env_steps as usize);
                        if current.as_ref().map(|c| c.0.as_str()) != Some(w.phase.as_str()) {
                            let env = phase_env(ctx, &world, goal, &w.phase, seed ^ steps);
                            current = Some((w.phase.clone(), w.policy_version, env));
                        } else if let Some(c) = current.as_mut() {
                            c.1 = w.policy_version;
                        }
                    }
                    Err(e) => ctx.log(format!("rejected weights v{}: {e}", w.policy_version)),
                }
            }
        }
        let Some((phase, version, env)) = current.as_mut() else {
            continue;
        };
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
    Ok(())
}

/// A fresh env for a phase. Rewards are the reward node's business (raw
/// batches carry 0); the goal is shown only after pre-training.
fn phase_env(ctx: &NodeCtx, world: &Gridworld, goal: usize, phase: &str, seed: u64) -> VecEnv {
    let run = &ctx.params.run;
    let task = Task {
        goal: (phase != "pretrain").then_some(goal),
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
    seed: u64,
}

impl Worker {
    fn open(ctx: &NodeCtx) -> Result<Worker> {
        let run = &ctx.params.run;
        let wid = ctx.params.node.worker_id;
        let world = ctx.world()?;
        let goal = ctx.goal(&world)?;
        let (t, topics) = (ctx.transport.as_ref(), ctx.topics());
        Ok(Worker {
            wid,
            goal,
            world,
            policy: Subscriber::new(t, topics.policy())?,
            out: Publisher::new(t, topics.transitions_raw(), &run.run_id, &ctx.name)?,
            seed: run.seed ^ (0x5EED_0000 + wid as u64 * 7919),
        })
    }
}
