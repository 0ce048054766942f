//! Optimal return on the known MDP by (finite-horizon) value iteration.

use super::{Gridworld, ACTIONS};

/// V_0 for rewards R(s_{t+1}) over an episode of `horizon` steps with
/// discount `gamma`: V_T = 0, V_t(s) = max_a Σ P(s'|s,a)(R(s') + γ V_{t+1}(s')).
pub fn optimal_values(world: &Gridworld, reward: &[f64], horizon: usize, gamma: f64) -> Vec<f64> {
    let n = world.num_states();
    let kernel: Vec<Vec<Vec<(usize, f64)>>> = (0..n)
        .map(|s| ACTIONS.iter().map(|&a| world.kernel(s, a)).collect())
        .collect();
    let mut v = vec![0.0; n];
    for _ in 0..horizon {
        let next: Vec<f64> = (0..n)
            .map(|s| {
                kernel[s]
                    .iter()
                    .map(|row| {
                        row.iter()
                            .map(|&(t, p)| p * (reward[t] + gamma * v[t]))
                            .sum::<f64>()
                    })
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        v = next;
    }
    v
}

/// Optimal expected return averaged over a start distribution.
pub fn optimal_return(
    world: &Gridworld,
    reward: &[f64],
    horizon: usize,
    gamma: f64,
    starts: &[usize],
) -> f64 {
    let v = optimal_values(world, reward, horizon, gamma);
    starts.iter().map(|&s| v[s]).sum::<f64>() / starts.len().max(1) as f64
}
