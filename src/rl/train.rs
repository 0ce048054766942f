//! Training loops: a function of an agent, its environments and a step
//! budget that returns the evaluation curve (no state outside its
//! arguments).

use super::actor_critic::ActorCritic;
use super::env::VecEnv;
pub use super::eval::EvalSpec;
use super::eval::{evaluate, evaluate_with, EvalSchedule, Evaluation};
use super::ppo::Ppo;
use super::reinforce::Reinforce;
use super::rollout::Rollout;
use super::Metrics;
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{NetTimes, ParamError, Params, ParamsRef, RowsError, F};
use std::collections::VecDeque;

/// What a node or a sweep needs from an on-policy learner.
pub trait OnPolicy {
    fn collect(&mut self, env: &mut VecEnv) -> Rollout;
    /// Collects as [`Self::collect`] does (the same actions from the same
    /// draws) with the policy alone: what an env worker runs, whose critic
    /// or baseline never receives weights, so computing it would be waste.
    fn act(&mut self, env: &mut VecEnv) -> Rollout {
        self.collect(env)
    }
    fn update(&mut self, ro: &Rollout) -> Metrics;
    /// Per-state action table, for policies of the state alone.
    fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>>;
    /// Action distributions for a batch of (state, goal) observations.
    fn probs(&mut self, states: &[usize], goals: &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]>;
    fn export_policy(&self) -> Params;
    /// The policy as it travels to env workers: in the net's own storage
    /// layout where it has one ([`crate::nn::Layout::Rows`] for one-hot
    /// policies, no transpose), else as [`Self::export_policy`].
    fn export_policy_wire(&self) -> Params {
        self.export_policy()
    }
    /// Everything a fine-tuning run may start from (policy, maybe critic).
    fn export_all(&self) -> Params {
        self.export_policy()
    }
    fn import_policy(&mut self, p: &Params) -> Result<(), ParamError>;
    /// Puts back what [`Self::export_all`] gave, critic included (PPO's
    /// policy import may start its critic afresh; this never does).
    fn import_all(&mut self, p: &Params) -> Result<(), ParamError> {
        self.import_policy(p)
    }
    /// As [`Self::import_policy`], from weights where they lie (an env
    /// worker imports straight from the received message); one-hot
    /// policies read them in place, others copy them first.
    fn import_policy_view(&mut self, p: ParamsRef<'_>) -> Result<(), ParamError> {
        self.import_policy(&p.to_params())
    }
    /// The networks' time so far (for `empower bench learn`).
    fn times(&self) -> NetTimes;
    /// The policy's per-state rows of `states` as acting left them cached
    /// for the current weights (one-hot policies; `None` otherwise, or if
    /// one is not cached): what a learner holding the same weights takes
    /// with [`Self::adopt_policy_rows`] instead of computing them again.
    fn policy_rows(&self, _states: &[usize]) -> Option<Vec<F>> {
        None
    }
    /// Floats in one of [`Self::policy_rows`]' rows.
    fn policy_row_len(&self) -> Option<usize> {
        None
    }
    /// Takes rows [`Self::policy_rows`] gave on an actor of these very
    /// weights; the row of `states[check]` is recomputed and must match
    /// bit for bit (see [`crate::nn::OneHotNet::adopt_rows`]).
    fn adopt_policy_rows(
        &mut self,
        _states: &[usize],
        _rows: &[F],
        _check: usize,
    ) -> Result<usize, RowsError> {
        Err(RowsError::Unsupported)
    }
}

/// Each learner already has these as inherent methods; the trait only
/// forwards to them (`$policy` names its policy network).
macro_rules! on_policy {
    ($ty:ident, $policy:ident) => {
        impl OnPolicy for $ty {
            fn collect(&mut self, env: &mut VecEnv) -> Rollout {
                $ty::collect(self, env)
            }
            fn act(&mut self, env: &mut VecEnv) -> Rollout {
                $ty::act(self, env)
            }
            fn update(&mut self, ro: &Rollout) -> Metrics {
                $ty::update(self, ro)
            }
            fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>> {
                Some(self.$policy.prob_table())
            }
            fn probs(&mut self, states: &[usize], _: &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]> {
                let t = self.$policy.prob_table();
                states.iter().map(|&s| t[s]).collect()
            }
            fn export_policy(&self) -> Params {
                $ty::export_policy(self)
            }
            fn export_policy_wire(&self) -> Params {
                self.$policy.export_stored()
            }
            fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
                $ty::import_policy(self, p)
            }
            fn import_policy_view(&mut self, p: ParamsRef<'_>) -> Result<(), ParamError> {
                self.$policy.import_view(p)
            }
            fn times(&self) -> NetTimes {
                $ty::times(self)
            }
            fn policy_rows(&self, states: &[usize]) -> Option<Vec<F>> {
                self.$policy.cached_rows(states)
            }
            fn policy_row_len(&self) -> Option<usize> {
                Some(self.$policy.row_len())
            }
            fn adopt_policy_rows(
                &mut self,
                states: &[usize],
                rows: &[F],
                check: usize,
            ) -> Result<usize, RowsError> {
                self.$policy.adopt_rows(states, rows, check)
            }
        }
    };
}

on_policy!(Reinforce, policy);
on_policy!(ActorCritic, actor);

impl OnPolicy for Ppo {
    fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        Ppo::collect(self, env)
    }
    fn act(&mut self, env: &mut VecEnv) -> Rollout {
        Ppo::act(self, env)
    }
    fn update(&mut self, ro: &Rollout) -> Metrics {
        Ppo::update(self, ro)
    }
    fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>> {
        Ppo::prob_table(self)
    }
    fn probs(&mut self, states: &[usize], goals: &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]> {
        Ppo::probs(self, states, goals)
    }
    fn export_policy(&self) -> Params {
        Ppo::export_policy(self)
    }
    fn export_all(&self) -> Params {
        Ppo::export_all(self)
    }
    fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        Ppo::import_policy(self, p)
    }
    fn import_all(&mut self, p: &Params) -> Result<(), ParamError> {
        Ppo::import_all(self, p)
    }
    fn times(&self) -> NetTimes {
        Ppo::times(self)
    }
}

/// Evaluates an on-policy agent (through its table when it has one).
pub fn evaluate_agent(
    agent: &mut dyn OnPolicy,
    eval_env: &VecEnv,
    spec: &EvalSpec,
    seed: u64,
    steps: u64,
) -> Evaluation {
    match agent.prob_table() {
        Some(t) => evaluate(eval_env, &t, spec.episodes, spec.deterministic, seed, steps),
        None => evaluate_with(
            eval_env,
            spec.episodes,
            spec.deterministic,
            seed,
            steps,
            |s, g| agent.probs(s, g),
        ),
    }
}

/// Trains for `total_steps` environment steps, evaluating on `eval_env` by
/// the phase's [`EvalSchedule`] (step 0, every `spec.every` steps, the
/// last update). `on_update` sees each update's metrics and the running
/// step count. `lag` > 0: each rollout acts on the weights `lag` updates
/// older than the ones the update starts from (the first updates on the
/// oldest there are), the worst a distributed run with `max_policy_lag:
/// lag` allows; 0 is the paper's on-policy loop.
pub fn train_on_policy(
    agent: &mut dyn OnPolicy,
    env: &mut VecEnv,
    eval_env: &VecEnv,
    total_steps: u64,
    spec: &EvalSpec,
    lag: usize,
    mut on_update: impl FnMut(&Metrics, &Rollout, u64),
) -> Vec<Evaluation> {
    let mut schedule = EvalSchedule::new(spec.every);
    schedule.done(0);
    let mut curve = vec![evaluate_agent(agent, eval_env, spec, spec.seed_at(0), 0)];
    let mut steps = 0u64;
    let mut past = VecDeque::new();
    while steps < total_steps {
        let ro = match lag {
            0 => agent.collect(env),
            _ => collect_behind(agent, env, &mut past, lag),
        };
        let m = agent.update(&ro);
        steps += ro.len() as u64;
        on_update(&m, &ro, steps);
        if schedule.take(steps, total_steps) {
            curve.push(evaluate_agent(
                agent,
                eval_env,
                spec,
                spec.seed_at(steps),
                steps,
            ));
        }
    }
    curve
}

/// A rollout of the oldest of the last `lag + 1` weights versions (`past`
/// keeps them), marked stale unless that is the current one.
fn collect_behind(
    agent: &mut dyn OnPolicy,
    env: &mut VecEnv,
    past: &mut VecDeque<Params>,
    lag: usize,
) -> Rollout {
    past.push_back(agent.export_policy());
    if past.len() > lag + 1 {
        past.pop_front();
    }
    if past.len() == 1 {
        return agent.collect(env);
    }
    // The agent's own weights, exported a moment ago: they fit. All of it
    // is put back (a shared torso, a critic), not only the policy.
    let fit = "an agent takes its own exported weights";
    let now = agent.export_all();
    agent.import_policy(&past[0]).expect(fit);
    let mut ro = agent.collect(env);
    agent.import_all(&now).expect(fit);
    ro.stale = true;
    ro
}
