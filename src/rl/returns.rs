//! Discounted returns and GAE, in one place (time-major: index t·N + i).

/// Discounted returns G_t = r_t + γ G_{t+1}, cut at `dones` (done at t means
/// the episode ended after step t), bootstrapped with `last_values` for the
/// episodes still running after the last step.
pub fn discounted_returns(
    rewards: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f32,
    n_envs: usize,
) -> Vec<f32> {
    let t_len = rewards.len() / n_envs;
    let mut out = vec![0.0; rewards.len()];
    let mut next: Vec<f32> = last_values.to_vec();
    for t in (0..t_len).rev() {
        for (i, nx) in next.iter_mut().enumerate() {
            let k = t * n_envs + i;
            let g = rewards[k] + if dones[k] { 0.0 } else { gamma * *nx };
            out[k] = g;
            *nx = g;
        }
    }
    out
}

/// Generalised advantage estimation (Schulman et al. 2016). Returns
/// (advantages, value targets = advantages + values).
pub fn gae(
    rewards: &[f32],
    dones: &[bool],
    values: &[f32],
    last_values: &[f32],
    gamma: f32,
    lambda: f32,
    n_envs: usize,
) -> (Vec<f32>, Vec<f32>) {
    let t_len = rewards.len() / n_envs;
    let mut adv = vec![0.0; rewards.len()];
    let mut next_adv = vec![0.0f32; n_envs];
    for t in (0..t_len).rev() {
        for i in 0..n_envs {
            let k = t * n_envs + i;
            let next_v = if t + 1 < t_len {
                values[k + n_envs]
            } else {
                last_values[i]
            };
            let nonterminal = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * next_v * nonterminal - values[k];
            let a = delta + gamma * lambda * nonterminal * next_adv[i];
            adv[k] = a;
            next_adv[i] = a;
        }
    }
    let targets = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, targets)
}
