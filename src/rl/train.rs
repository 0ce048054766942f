//! Training loops: a function of a config, a seed and an environment that
//! returns its evaluation curve (PureJaxRL style: no global state).

use super::actor_critic::ActorCritic;
use super::env::VecEnv;
use super::eval::{evaluate, EvalResult};
use super::ppo::Ppo;
use super::reinforce::Reinforce;
use super::rollout::Rollout;
use super::{Metrics, Timings};
use crate::nn::{ParamError, Params, F};

/// What a node or a sweep needs from an on-policy learner.
pub trait OnPolicy {
    fn collect(&mut self, env: &mut VecEnv) -> Rollout;
    fn update(&mut self, ro: &Rollout) -> Metrics;
    fn prob_table(&mut self) -> Vec<[F; 5]>;
    fn export_policy(&self) -> Params;
    fn import_policy(&mut self, p: &Params) -> Result<(), ParamError>;
    fn timings(&self) -> Timings;
}

/// Each learner already has these as inherent methods; the trait only
/// forwards to them (`$policy` names its policy network).
macro_rules! on_policy {
    ($ty:ident, $policy:ident) => {
        impl OnPolicy for $ty {
            fn collect(&mut self, env: &mut VecEnv) -> Rollout {
                $ty::collect(self, env)
            }
            fn update(&mut self, ro: &Rollout) -> Metrics {
                $ty::update(self, ro)
            }
            fn prob_table(&mut self) -> Vec<[F; 5]> {
                self.$policy.prob_table()
            }
            fn export_policy(&self) -> Params {
                $ty::export_policy(self)
            }
            fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
                $ty::import_policy(self, p)
            }
            fn timings(&self) -> Timings {
                $ty::timings(self)
            }
        }
    };
}

on_policy!(Reinforce, policy);
on_policy!(ActorCritic, actor);
on_policy!(Ppo, actor);

/// Evaluation schedule.
#[derive(Debug, Clone, Copy)]
pub struct EvalSpec {
    /// Evaluate every this many environment steps (paper: 25,000).
    pub every: u64,
    /// Episodes per evaluation (paper: 5 for REINFORCE/AC).
    pub episodes: usize,
    /// Greedy actions during evaluation.
    pub deterministic: bool,
    pub seed: u64,
}

/// Trains for `total_steps` environment steps, evaluating on `eval_env`
/// (at step 0 and every `spec.every` steps). `on_update` sees each
/// update's metrics and the running step count.
pub fn train_on_policy(
    agent: &mut dyn OnPolicy,
    env: &mut VecEnv,
    eval_env: &VecEnv,
    total_steps: u64,
    spec: &EvalSpec,
    mut on_update: impl FnMut(&Metrics, u64),
) -> Vec<EvalResult> {
    let mut curve = vec![evaluate(
        eval_env,
        &agent.prob_table(),
        spec.episodes,
        spec.deterministic,
        spec.seed,
        0,
    )];
    let mut steps = 0u64;
    let mut next_eval = spec.every;
    while steps < total_steps {
        let ro = agent.collect(env);
        let m = agent.update(&ro);
        steps += ro.len() as u64;
        on_update(&m, steps);
        if steps >= next_eval {
            curve.push(evaluate(
                eval_env,
                &agent.prob_table(),
                spec.episodes,
                spec.deterministic,
                spec.seed ^ steps,
                steps,
            ));
            next_eval += spec.every;
        }
    }
    curve
}
