//! REINFORCE (Williams 1992), optionally with a learned state-value
//! baseline, and an entropy bonus. Read top to bottom: config → networks →
//! loss → update.

use super::env::VecEnv;
use super::lag::{truncated_ratios, weighted, RHO_BAR};
use super::nets::{policy_net, value_net};
use super::returns::{discounted_returns, normalize};
use super::rollout::{sample_rollout, Rollout};
use super::Metrics;
use crate::nn::categorical::pg_entropy_grad;
use crate::nn::loss::half_mse;
use crate::nn::{Activation, Adam, Mat, NetTimes, OneHotNet, ParamError, Params, Rng, F};
use serde::{Deserialize, Serialize};

/// REINFORCE settings; defaults are the paper's (SPEC §1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReinforceConfig {
    /// Hidden layer sizes of policy and baseline (paper: 2×256).
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Actor learning rate (paper: 1e-4).
    pub lr: F,
    /// Learn a state-value baseline (REINFORCE with baseline).
    pub baseline: bool,
    /// Baseline learning rate (paper: 3e-4).
    pub baseline_lr: F,
    /// Entropy bonus coefficient (paper: 0.1).
    pub entropy_coef: F,
    /// Discount (paper: 0.99).
    pub gamma: F,
    /// Steps per environment per update. The paper's "batch 32": with 16
    /// envs and 32-step episodes, each update sees one whole episode per env
    /// (512 transitions) — our reading, since full-episode returns need
    /// whole episodes.
    pub steps_per_update: usize,
    /// Normalise advantages within a batch.
    pub normalize_advantages: bool,
    /// Global gradient-norm clip (none in the paper).
    pub max_grad_norm: Option<F>,
}

impl Default for ReinforceConfig {
    fn default() -> Self {
        ReinforceConfig {
            hidden: vec![256, 256],
            activation: Activation::Relu,
            lr: 1e-4,
            baseline: false,
            baseline_lr: 3e-4,
            entropy_coef: 0.1,
            gamma: 0.99,
            steps_per_update: 32,
            normalize_advantages: false,
            max_grad_norm: None,
        }
    }
}

/// The agent: policy network, optional baseline, optimisers, RNG.
#[derive(Debug, Clone)]
pub struct Reinforce {
    pub cfg: ReinforceConfig,
    pub policy: OneHotNet,
    pub baseline: Option<OneHotNet>,
    opt: Adam,
    vopt: Adam,
    rng: Rng,
}

impl Reinforce {
    pub fn new(cfg: ReinforceConfig, n_states: usize, seed: u64) -> Reinforce {
        let mut rng = Rng::new(seed);
        let policy = policy_net(n_states, &cfg.hidden, cfg.activation, &mut rng);
        let baseline = cfg
            .baseline
            .then(|| value_net(n_states, &cfg.hidden, cfg.activation, &mut rng));
        Reinforce {
            opt: Adam::new(cfg.lr),
            vopt: Adam::new(cfg.baseline_lr),
            policy,
            baseline,
            rng,
            cfg,
        }
    }

    /// Collects one update's worth of experience with the current policy.
    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let steps = self.cfg.steps_per_update;
        sample_rollout(
            &mut self.policy,
            self.baseline.as_mut(),
            env,
            steps,
            &mut self.rng,
        )
    }

    /// [`Self::collect`] without the baseline's rows (same actions).
    pub fn act(&mut self, env: &mut VecEnv) -> Rollout {
        let steps = self.cfg.steps_per_update;
        sample_rollout(&mut self.policy, None, env, steps, &mut self.rng)
    }

    /// Loss and update from a rollout of the current policy.
    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let Reinforce {
            cfg,
            policy,
            baseline,
            opt,
            vopt,
            ..
        } = self;
        // Monte-Carlo returns G_t; episodes cut by the rollout end bootstrap
        // from the baseline (or 0 without one).
        let last: Vec<F> = match baseline {
            Some(b) => b.values(&ro.last_obs),
            None => vec![0.0; ro.n_envs],
        };
        let returns = discounted_returns(&ro.rewards, &ro.dones, &last, cfg.gamma, ro.n_envs);
        // Advantages A_t = G_t − b(s_t).
        let mut adv = returns.clone();
        if let Some(b) = baseline.as_mut() {
            for (a, v) in adv.iter_mut().zip(b.values(&ro.obs)) {
                *a -= v;
            }
        }
        if cfg.normalize_advantages {
            normalize(&mut adv);
        }
        // Policy: L(θ) = mean_t[−A_t log π_θ(a_t|s_t)] − β mean_t H(π_θ(·|s_t));
        // from an older policy's actions, A_t weighted by the truncated
        // ratio ρ_t (see `lag`).
        let mut policy_step = || {
            let logp = policy.log_probs_of(&ro.obs);
            let late;
            let adv = match ro.stale {
                false => &adv,
                true => {
                    let rho = truncated_ratios(&logp, &ro.actions, &ro.behaviour_logp, RHO_BAR);
                    late = weighted(&adv, &rho);
                    &late
                }
            };
            let mut dlogits = Mat::zeros(0, 0);
            let (loss, entropy) =
                pg_entropy_grad(&logp, &ro.actions, adv, cfg.entropy_coef, &mut dlogits);
            policy.backward(&ro.obs, &dlogits);
            policy.step(opt, cfg.max_grad_norm);
            (loss, entropy)
        };
        // Baseline: L(φ) = mean_t ½(b_φ(s_t) − G_t)².
        let mut baseline_step = |b: &mut OneHotNet| {
            let (loss, dv) = half_mse(&b.values(&ro.obs), &returns);
            b.backward(&ro.obs, &dv);
            b.step(vopt, cfg.max_grad_norm);
            loss
        };
        // The two are independent given the advantages: one per core.
        let (value_loss, (policy_loss, entropy)) = match baseline {
            None => (0.0, policy_step()),
            Some(b) => rayon::join(|| baseline_step(b), policy_step),
        };
        Metrics {
            policy_loss,
            value_loss,
            entropy,
            transitions: ro.len(),
        }
    }

    pub fn times(&self) -> NetTimes {
        let b = self.baseline.as_ref().map(OneHotNet::times);
        self.policy.times() + b.unwrap_or_default()
    }

    pub fn export_policy(&self) -> Params {
        self.policy.export()
    }

    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.policy.import(p)
    }
}
