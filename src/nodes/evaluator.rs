//! evaluator node: on weights at an evaluation point of their phase (step
//! 0, every `eval_every` steps, the phase's last weights) runs the
//! evaluation episodes (SPEC §1.3) and publishes the result. Pre-training
//! is evaluated on the intrinsic reward, every other phase on the goal.

use super::{EvalSchedule, NodeCtx, DONE};
use crate::experiment::run::on_policy_agent;
use crate::gridworld::rewards::{goal_reward, GoalReward};
use crate::msgs::{EmpowermentMap, EvalResult, Message, PolicyWeights, Time, WeightsHead};
use crate::rl::env::{Task, VecEnv};
use crate::rl::train::{evaluate_agent, EvalSpec, OnPolicy};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::sync::Arc;
use std::time::Duration;

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let run = &ctx.params.run;
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let t = ctx.transport.as_ref();
    let topics = ctx.topics();
    // Weights are decoded only at evaluation points.
    let mut policy = t.subscriber(&topics.policy())?;
    let mut emp = Subscriber::<EmpowermentMap>::new(t, topics.empowerment_map())?;
    let mut out = Publisher::<EvalResult>::new(t, topics.eval(), &run.run_id, &ctx.name)?;
    let mut intrinsic: Option<Vec<f64>> = None;
    let extrinsic = goal_reward(&world, goal, GoalReward::Dense);
    let mut state: Option<(String, Agent, VecEnv)> = None;
    let mut schedule = EvalSchedule::new(run.eval_every);
    let mut last: Option<(u64, Time)> = None;
    let every = run.eval_every.max(1);
    while !ctx.stopped() {
        let Some(mut bytes) = policy.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        while let Some(newer) = policy.try_recv()? {
            bytes = newer;
        }
        let Some(w) = WeightsHead::peek(&bytes) else {
            ctx.log(format!(
                "dropped a malformed weights message of {} bytes",
                bytes.len()
            ));
            continue;
        };
        if w.phase == DONE {
            break;
        }
        let key = (w.policy_version, w.header.stamp.clone());
        if last.as_ref() == Some(&key) {
            continue;
        }
        last = Some(key);
        let Some(phase) = run.phases.iter().find(|p| p.name == w.phase) else {
            ctx.log(format!("weights of unknown phase {:?} ignored", w.phase));
            continue;
        };
        if !schedule.due(&w.phase, w.phase_env_steps, phase.steps) {
            continue;
        }
        if state.as_ref().map(|s| s.0.as_str()) != Some(w.phase.as_str()) {
            let reward = if phase.intrinsic() {
                // The reward node publishes the map once, latched.
                while intrinsic.is_none() && !ctx.stopped() {
                    if let Some(m) = emp.recv_timeout(Duration::from_millis(200))? {
                        intrinsic = Some(m.reward);
                    }
                }
                intrinsic.clone().unwrap_or_default()
            } else {
                extrinsic.clone()
            };
            if reward.len() != world.num_states() {
                ctx.log("empowerment map does not match the world; skipping".to_string());
                continue;
            }
            let task = Task {
                goal: (!phase.intrinsic()).then_some(goal),
                reward,
            };
            let env = VecEnv::with_tasks(
                world.clone(),
                Arc::new(vec![task]),
                run.env.clone(),
                run.seed ^ 0xE7A1,
            );
            let agent = if run.algorithm.is_dqn() {
                Agent::Dqn(Box::new(super::make_dqn(run, &world, run.seed)))
            } else {
                Agent::OnPolicy(
                    on_policy_agent(
                        run.algorithm,
                        &run.reinforce,
                        &run.actor_critic,
                        &run.ppo,
                        &world,
                        run.seed,
                    )
                    .ok_or_else(|| anyhow::anyhow!("no on-policy agent for {:?}", run.algorithm))?,
                )
            };
            state = Some((w.phase.clone(), agent, env));
        }
        let (_, agent, env) = state.as_mut().expect("set above");
        let params = match PolicyWeights::decode(&bytes)
            .map_err(|e| e.to_string())
            .and_then(|mut full| full.take_params())
        {
            Ok(p) => p,
            Err(e) => {
                ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                continue;
            }
        };
        let imported = match agent {
            Agent::OnPolicy(a) => a.import_policy(&params),
            Agent::Dqn(d) => d.import_q(&params),
        };
        if let Err(e) = imported {
            ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
            continue;
        }
        let spec = EvalSpec {
            every,
            episodes: run.eval_episodes,
            deterministic: run.eval_deterministic,
            seed: run.seed ^ w.phase_env_steps,
        };
        let r = match agent {
            Agent::OnPolicy(a) => {
                evaluate_agent(a.as_mut(), env, &spec, spec.seed, w.phase_env_steps)
            }
            // DQN is evaluated greedily (SPEC §1.3).
            Agent::Dqn(d) => d.evaluate(env, spec.episodes, spec.seed, w.phase_env_steps),
        };
        schedule.done(w.phase_env_steps);
        out.publish(&mut EvalResult {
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
        })?;
    }
    Ok(())
}

/// What the evaluator runs: an on-policy policy or a greedy Q-network.
enum Agent {
    OnPolicy(Box<dyn OnPolicy + Send>),
    Dqn(Box<crate::rl::dqn::Dqn>),
}
