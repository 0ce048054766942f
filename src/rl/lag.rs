//! Learning from rollouts of an older policy (bounded policy lag): the
//! actions were drawn from the behaviour policy μ (weights some versions
//! old), the update is of the current π. Each step's importance weight is
//! truncated, as IMPALA does (Espeholt et al. 2018, "IMPALA", §4.1):
//!
//! ρ_t = min(ρ̄, π(a_t|s_t) / μ(a_t|s_t)),
//!
//! with ρ̄ = [`RHO_BAR`] = 1, the paper's choice. REINFORCE (± baseline)
//! weights each step's policy-gradient term by ρ_t (the per-step
//! truncated estimator, not the product over the episode: it is biased
//! toward μ's values, bounded in variance, and exact when π = μ).
//! Actor-critic uses V-trace (IMPALA eq. 1) with n = 1, the horizon of
//! its one-step critic: the critic's target is
//! v_s = V(x_s) + ρ_s (r_s + γ V(x_{s+1}) − V(x_s)) (c̄ plays no part at
//! n = 1). The actor's advantage is ρ_s (r_s + γ V(x_{s+1}) − V(x_s)):
//! IMPALA's has the target v_{s+1} where this has V(x_{s+1}), which keeps
//! the one-step TD advantage of the on-policy update when π = μ.
//! A fresh rollout (π = μ) takes neither: its update is the on-policy one,
//! bit for bit.

use crate::nn::{Mat, F};

/// The truncation level ρ̄ of the importance weights (IMPALA's 1).
pub const RHO_BAR: F = 1.0;

/// ρ_t = min(ρ̄, exp(log π(a_t|s_t) − log μ(a_t|s_t))) for every step:
/// `logp` the current policy's log-probabilities (one row per step),
/// `behaviour` log μ of each step's action.
pub fn truncated_ratios(logp: &Mat, actions: &[usize], behaviour: &[F], rho_bar: F) -> Vec<F> {
    actions
        .iter()
        .zip(behaviour)
        .enumerate()
        .map(|(i, (&a, &mu))| (logp[(i, a)] - mu).exp().min(rho_bar))
        .collect()
}

/// Multiplies each step's weight by its ratio.
pub fn weighted(weights: &[F], ratios: &[F]) -> Vec<F> {
    weights.iter().zip(ratios).map(|(w, r)| w * r).collect()
}
