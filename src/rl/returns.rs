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

/// Generalised advantage estimation (Schulman et al. 2016) with explicit
/// successor values: δ_t = r_t + γ V(s'_t) − V(s_t), and
/// A_t = δ_t + γλ A_{t+1} within an episode (the recursion stops at `dones`
/// and at the end of the rollout). Passing V(s'_t) = 0 where an episode
/// truly terminates gives the textbook form; we bootstrap time limits.
/// Returns (advantages, value targets = advantages + values).
pub fn gae(
    rewards: &[f32],
    dones: &[bool],
    values: &[f32],
    next_values: &[f32],
    gamma: f32,
    lambda: f32,
    n_envs: usize,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut next_adv = vec![0.0f32; n_envs];
    for k in (0..n).rev() {
        let i = k % n_envs;
        let delta = rewards[k] + gamma * next_values[k] - values[k];
        let carry = if dones[k] || k + n_envs >= n {
            0.0
        } else {
            next_adv[i]
        };
        adv[k] = delta + gamma * lambda * carry;
        next_adv[i] = adv[k];
    }
    let targets = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, targets)
}

/// Standardises to mean 0, standard deviation 1 (advantage normalisation).
pub fn normalize(x: &mut [f32]) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n;
    let sd = var.sqrt().max(1e-8);
    x.iter_mut().for_each(|v| *v = (*v - mean) / sd);
}
