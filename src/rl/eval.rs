//! Evaluation (SPEC §1.3): episodes with given weights; mean return, its
//! fraction of the optimal return (value iteration), success rate, length.

use super::env::VecEnv;
use crate::gridworld::value_iteration::optimal_values;
use crate::gridworld::ACTIONS;
use crate::nn::{Rng, F};
use serde::Serialize;

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct EvalResult {
    /// Environment steps of training when evaluated.
    pub env_steps: u64,
    pub mean_return: f64,
    /// Expected optimal return over the same start distribution.
    pub optimal_return: f64,
    /// mean_return / optimal_return.
    pub fraction_of_optimal: f64,
    /// Episodes that reached the goal (NaN without a goal).
    pub success_rate: f64,
    /// Mean steps to first reach the goal (episode length if never).
    pub episode_length: f64,
}

/// Runs `episodes` episodes (one per start drawn from the env's start
/// distribution) with a per-state action distribution `probs`; greedy
/// (argmax) when `deterministic`.
pub fn evaluate(
    env: &VecEnv,
    probs: &[[F; 5]],
    episodes: usize,
    deterministic: bool,
    seed: u64,
    env_steps: u64,
) -> EvalResult {
    let world = &env.world;
    let mut rng = Rng::new(seed);
    let horizon = env.cfg.episode_length;
    let v = optimal_values(world, &env.reward, horizon, 1.0);
    let starts = env.starts();
    let optimal = starts.iter().map(|&s| v[s]).sum::<f64>() / starts.len() as f64;
    let (mut total, mut successes, mut lengths) = (0.0, 0usize, 0.0);
    for _ in 0..episodes {
        let mut s = starts[rng.below(starts.len())];
        let mut reached = None;
        let mut ret = 0.0;
        for t in 0..horizon {
            let p = &probs[s];
            let a = if deterministic {
                (0..5).max_by(|&i, &j| p[i].total_cmp(&p[j])).unwrap_or(4)
            } else {
                rng.categorical(p)
            };
            s = world.sample_step(s, ACTIONS[a], rng.uniform());
            ret += env.reward[s];
            if reached.is_none() && Some(s) == env.goal {
                reached = Some(t + 1);
            }
        }
        total += ret;
        if reached.is_some() {
            successes += 1;
        }
        lengths += reached.unwrap_or(horizon) as f64;
    }
    let mean = total / episodes.max(1) as f64;
    EvalResult {
        env_steps,
        mean_return: mean,
        optimal_return: optimal,
        fraction_of_optimal: if optimal > 0.0 {
            mean / optimal
        } else {
            f64::NAN
        },
        success_rate: if env.goal.is_some() {
            successes as f64 / episodes.max(1) as f64
        } else {
            f64::NAN
        },
        episode_length: lengths / episodes.max(1) as f64,
    }
}
