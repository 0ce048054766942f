//! Behaviour cloning of the capacity-achieving policy π* (the paper's
//! "capacity-achieving" pre-training): states drawn uniformly, actions
//! sampled from π*(·|s), cross-entropy on the sampled actions.

use crate::gridworld::NUM_ACTIONS;
use crate::nn::categorical::pg_entropy_grad;
use crate::nn::{Adam, Mat, OneHotNet, Rng, F};
use serde::{Deserialize, Serialize};

/// Behaviour-cloning settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Gradient steps.
    pub steps: usize,
    /// (state, action) samples per step.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: F,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            steps: 2000,
            batch: 512,
            lr: 1e-3,
        }
    }
}

/// Fits `net` (a 5-output policy) to `target[s]` = π*(·|s); returns the
/// final mean KL(π* ‖ π) over states, in nats.
pub fn clone_policy(
    net: &mut OneHotNet,
    target: &[[f64; NUM_ACTIONS]],
    cfg: &BcConfig,
    seed: u64,
) -> f64 {
    let mut rng = Rng::new(seed);
    let mut opt = Adam::new(cfg.lr);
    let n = target.len();
    let probs: Vec<[F; NUM_ACTIONS]> = target.iter().map(|p| p.map(|x| x as F)).collect();
    let ones = vec![1.0; cfg.batch];
    let mut dlogits = Mat::zeros(cfg.batch, NUM_ACTIONS);
    for _ in 0..cfg.steps {
        let states: Vec<usize> = (0..cfg.batch).map(|_| rng.below(n)).collect();
        let actions: Vec<usize> = states.iter().map(|&s| rng.categorical(&probs[s])).collect();
        // Cross-entropy on the sampled actions: L = mean_i −log π(a_i|s_i).
        let logp = net.log_probs_of(&states);
        pg_entropy_grad(&logp, &actions, &ones, 0.0, &mut dlogits);
        net.backward(&states, &dlogits);
        net.update_weights(|mut params| opt.step(&mut params));
    }
    mean_kl(net, target)
}

/// Mean over states of KL(target ‖ net) in nats.
pub fn mean_kl(net: &mut OneHotNet, target: &[[f64; NUM_ACTIONS]]) -> f64 {
    let lp = net.log_prob_table();
    let mut kl = 0.0;
    for (s, p) in target.iter().enumerate() {
        for a in 0..NUM_ACTIONS {
            if p[a] > 0.0 {
                kl += p[a] * (p[a].ln() - lp[(s, a)] as f64);
            }
        }
    }
    kl / target.len() as f64
}
