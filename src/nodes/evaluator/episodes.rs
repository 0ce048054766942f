//! The evaluation as the evaluator runs it, seeded by the job and the
//! phase steps; `bag eval` and `bag verify` re-evaluate recorded weights
//! with it.

use crate::gridworld::Gridworld;
use crate::nn::{ParamError, Params};
use crate::nodes::params::RunParams;
use crate::rl::agent::Agent;
use crate::rl::env::{Task, VecEnv};
use crate::rl::eval::EvalPolicy;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::{evaluate_agent, EvalSpec};
use std::sync::Arc;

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
