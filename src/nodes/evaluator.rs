//! evaluator node: on weights the learner marked `evaluate` (step 0, every
//! `eval_every` steps, the phase's last weights) runs the evaluation
//! episodes (SPEC §1.3) and publishes the result, once per version.
//! Each phase is evaluated on its own reward (the intrinsic map or the
//! goal's); weights of a phase the run does not have are dropped and
//! counted.

use super::params::WirePhase;
use super::runtime::{Awaiting, NodeState, Runtime, FINAL_FLUSH};
use super::{NodeCtx, NodeKind};
use crate::gridworld::rewards::{goal_reward, GoalReward};
use crate::gridworld::Gridworld;
use crate::msgs::{EmpowermentMap, EvalResult, Message, PolicyWeights, Time, WeightsHead};
use crate::nn::{ParamError, Params};
use crate::nodes::params::RunParams;
use crate::rl::agent::{Agent, PhaseReward};
use crate::rl::env::{Task, VecEnv};
use crate::rl::eval::EvalPolicy;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::{evaluate_agent, EvalSpec};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::sync::Arc;

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Evaluator)?;
    let r = serve(ctx, &mut rt);
    rt.conclude(ctx, r)
}

fn serve(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let t = ctx.transport.as_ref();
    let topics = ctx.topics();
    // Weights are decoded only at evaluation points.
    let mut policy = t.subscriber(&topics.policy())?;
    let learners = ctx.filter(&[NodeKind::Learner]);
    let mut emp = Subscriber::<EmpowermentMap>::filtered(
        t,
        topics.empowerment_map(),
        ctx.filter(&[NodeKind::Reward]),
    )?;
    let mut out = Publisher::<EvalResult>::new(t, topics.eval(), &run.run_id, &ctx.name)?;
    rt.await_matched(&mut [(
        "eval",
        &mut || out.matched(),
        ctx.consumers(&[NodeKind::Learner, NodeKind::Recorder]),
    )])?;
    rt.set_state(NodeState::Ready, "");
    let mut intrinsic: Option<Vec<f64>> = None;
    let extrinsic = goal_reward(&world, goal, GoalReward::Dense);
    let mut state: Option<(String, Agent, VecEnv, JobKind)> = None;
    let mut last: Option<(u64, Time)> = None;
    // The result published for `last`: the answer when those weights come
    // again (the learner lacks the result).
    let mut answer: Option<EvalResult> = None;
    // A request waiting for the empowerment map.
    let mut held: Option<Vec<u8>> = None;
    let mut foreign = 0u64;
    let mut stale = 0u64;
    loop {
        if let Some(m) = emp.try_recv()? {
            if intrinsic.is_none() {
                rt.set(|s| s.awaiting = None);
            }
            intrinsic = Some(m.reward);
        }
        // Looked at in place: only weights to evaluate (and the end) are
        // copied out; the others (all but a few) are 1 MB each.
        let mut newest = None;
        while policy.try_recv_with(&mut |b| match WeightsHead::peek(b) {
            Some(h) if learners.reject(&h.header).is_none() => {
                let train = matches!(run.wire_phase(&h.phase), Some(WirePhase::Train(_)));
                newest = (h.evaluate || !train).then(|| b.to_vec());
            }
            _ => foreign += 1,
        })? {}
        rt.dropped("policy", foreign);
        let Some(bytes) = newest.or_else(|| held.take()) else {
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
            continue;
        };
        let Some(w) = WeightsHead::peek(&bytes) else {
            continue;
        };
        let phase = match run.wire_phase(&w.phase) {
            Some(WirePhase::Done) => break,
            Some(WirePhase::Train(p)) => p,
            None => {
                foreign += 1;
                rt.dropped("policy", foreign);
                continue;
            }
        };
        let key = (w.policy_version, w.header.stamp.clone());
        if !w.evaluate {
            continue;
        }
        if last.as_ref() == Some(&key) {
            if let Some(r) = answer.as_ref().filter(|r| r.policy_version == key.0) {
                out.resend(r)?;
            }
            continue;
        }
        // Older than what the learner waits for: a replay (a DDS late
        // joiner may be sent a writer's history), evaluated long ago.
        let awaited = rt
            .peers
            .values()
            .filter(|p| p.status.kind == NodeKind::Learner)
            .find_map(|p| p.status.awaiting_eval);
        if awaited.is_none() && !ctx.nodes_of(&[NodeKind::Learner]).is_empty() {
            // Not heard from the learner yet (this evaluator just started):
            // hold the weights until its status says which it waits for.
            held = Some(bytes);
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
            continue;
        }
        if awaited.is_some_and(|a| w.policy_version < a) {
            last = Some(key);
            stale += 1;
            rt.dropped("policy (stale)", stale);
            continue;
        }
        if phase.reward == PhaseReward::Intrinsic && intrinsic.is_none() {
            // The reward node publishes the map once, latched: wait for it
            // (and say so: if it was lost, the reward node sends it again).
            rt.set(|s| s.awaiting = Some(Awaiting::EmpowermentMap));
            held = Some(bytes);
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
            continue;
        }
        last = Some(key);
        if rt.state() == NodeState::Ready {
            rt.set_state(NodeState::Running, "");
        }
        if state.as_ref().map(|s| s.0.as_str()) != Some(w.phase.as_str()) {
            let reward = if phase.reward == PhaseReward::Intrinsic {
                intrinsic.clone().unwrap_or_default()
            } else {
                extrinsic.clone()
            };
            if reward.len() != world.num_states() {
                ctx.log("empowerment map does not match the world; skipping".to_string());
                continue;
            }
            let task = Task {
                goal: (phase.reward == PhaseReward::Goal).then_some(goal),
                reward,
            };
            let job = JobKind::of_phase(phase.reward, goal);
            let env = eval_env(run, &world, task, job);
            let agent = Agent::new(run.algorithm, run.configs(), &world, run.seed);
            state = Some((w.phase.clone(), agent, env, job));
        }
        let (_, agent, env, job) = state.as_mut().expect("set above");
        let params = match PolicyWeights::decode(&bytes)
            .map_err(|e| e.to_string())
            .and_then(|mut full| full.take_params().map_err(|e| e.to_string()))
        {
            Ok(p) => p,
            Err(e) => {
                ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                continue;
            }
        };
        let r = match evaluate_params(agent, env, run, &params, w.phase_env_steps, *job) {
            Ok(r) => r,
            Err(e) => {
                ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                continue;
            }
        };
        let mut result = EvalResult {
            policy_version: w.policy_version,
            env_steps: w.env_steps,
            phase_env_steps: w.phase_env_steps,
            phase: w.phase.clone(),
            episodes: run.eval_episodes as u32,
            mean_return: r.mean_return,
            optimal_return: r.optimal_return,
            fraction_of_optimal: r.fraction_of_optimal,
            success_rate: r.success_rate,
            episode_length: r.episode_length,
            ..Default::default()
        };
        out.publish(&mut result)?;
        answer = Some(result);
    }
    rt.flushed("eval", out.flush(FINAL_FLUSH));
    rt.published(&[("eval", out.published())], true);
    Ok(())
}

/// The evaluation environment of `task` in a phase of `job`, seeded as
/// the evaluator seeds it (and as an experiment seeds its job's).
pub fn eval_env(run: &RunParams, world: &Gridworld, task: Task, job: JobKind) -> VecEnv {
    VecEnv::with_tasks(
        world.clone(),
        Arc::new(vec![task]),
        run.env.clone(),
        run.seeds().of(Role::EvalEnv, job.index()),
    )
}

/// Evaluates `params` (weights made at `phase_env_steps` of their phase,
/// of `job`) with `agent` on `env` as the evaluator does: `eval_episodes`
/// episodes, seeded by the job and the phase steps (`bag eval`
/// re-evaluates recorded weights with it).
pub fn evaluate_params(
    agent: &mut Agent,
    env: &VecEnv,
    run: &RunParams,
    params: &Params,
    phase_env_steps: u64,
    job: JobKind,
) -> Result<crate::rl::eval::Evaluation, ParamError> {
    match agent {
        Agent::OnPolicy(a) => a.import_policy(params)?,
        Agent::OffPolicy(d) => d.import_q(params)?,
    }
    let spec = EvalSpec {
        every: run.eval_every.max(1),
        episodes: run.eval_episodes,
        deterministic: run.eval_policy == EvalPolicy::Greedy,
        seed: run.seeds().of(Role::Eval, job.index()),
    };
    let seed = spec.seed_at(phase_env_steps);
    Ok(match agent {
        Agent::OnPolicy(a) => evaluate_agent(a.as_mut(), env, &spec, seed, phase_env_steps),
        // DQN is evaluated greedily (SPEC §1.3).
        Agent::OffPolicy(d) => d.evaluate(env, spec.episodes, seed, phase_env_steps),
    })
}
