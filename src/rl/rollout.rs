//! A batch of on-policy experience, time-major (index t·N + i).

use super::env::{StepOut, VecEnv};
use crate::gridworld::NUM_ACTIONS;
use crate::nn::onehot::probs_alongside;
use crate::nn::{OneHotNet, Rng, F};

#[derive(Debug, Clone, Default)]
pub struct Rollout {
    pub n_envs: usize,
    pub obs: Vec<usize>,
    /// Goal shown with each observation (and its successor).
    pub goals: Vec<Option<usize>>,
    pub actions: Vec<usize>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    /// The state reached by each transition (before a time-limit reset).
    pub next_obs: Vec<usize>,
    /// States and goals after the last step (for bootstrapping).
    pub last_obs: Vec<usize>,
    pub last_goals: Vec<Option<usize>>,
    /// Returns of the episodes that finished inside this rollout.
    pub episode_returns: Vec<f64>,
    /// log μ(a_t|s_t): the log-probability of each action under the
    /// policy that chose it (the importance weights of a late update).
    pub behaviour_logp: Vec<f32>,
    /// The actions were chosen by older weights than the ones the update
    /// starts from (bounded policy lag): the update corrects for it (see
    /// [`super::lag`]). False: an on-policy update, as the paper's.
    pub stale: bool,
}

impl Rollout {
    pub fn len(&self) -> usize {
        self.obs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }
}

/// Runs `steps` vectorised steps, sampling each action from the
/// distribution `probs(states, goals)` returns for the N envs.
pub fn collect(
    env: &mut VecEnv,
    steps: usize,
    rng: &mut Rng,
    mut probs: impl FnMut(&[usize], &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]>,
) -> Rollout {
    let n = env.num_envs();
    let mut r = Rollout {
        n_envs: n,
        ..Default::default()
    };
    r.obs.reserve(steps * n);
    r.behaviour_logp.reserve(steps * n);
    let mut out = StepOut::default();
    let mut acts = vec![0usize; n];
    for _ in 0..steps {
        let goals = env.goals();
        let p = probs(&env.states, &goals);
        for (a, p) in acts.iter_mut().zip(&p) {
            *a = rng.categorical(p);
            r.behaviour_logp.push(p[*a].ln());
        }
        r.obs.extend_from_slice(&env.states);
        r.goals.extend_from_slice(&goals);
        env.step(&acts, &mut out);
        r.actions.extend_from_slice(&acts);
        r.rewards.extend(out.rewards.iter().map(|&x| x as f32));
        r.dones.extend_from_slice(&out.dones);
        r.next_obs.extend_from_slice(&out.next_states);
        r.episode_returns.extend_from_slice(&out.finished_returns);
    }
    r.last_obs = env.states.clone();
    r.last_goals = env.goals();
    r
}

/// A rollout with a policy network's current action distribution. A
/// `companion` net (a critic or baseline the update will evaluate on the
/// same states) computes its rows of each step's states alongside (see
/// [`probs_alongside`]).
pub fn sample_rollout(
    policy: &mut OneHotNet,
    mut companion: Option<&mut OneHotNet>,
    env: &mut VecEnv,
    steps: usize,
    rng: &mut Rng,
) -> Rollout {
    collect(env, steps, rng, |s, _| {
        probs_alongside(policy, companion.as_deref_mut(), s)
    })
}
