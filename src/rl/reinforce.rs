//! REINFORCE (Williams 1992), optionally with a learned state-value
//! baseline, and an entropy bonus. Read top to bottom: config → networks →
//! loss → update.

use super::env::VecEnv;
use super::returns::{discounted_returns, normalize};
use super::rollout::{sample_rollout, Rollout};
use super::state_net::StateNet;
use super::{Metrics, Timings};
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{Activation, Adam, ParamError, Params, Rng, F};
use serde::{Deserialize, Serialize};
use std::time::Duration;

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
    pub policy: StateNet,
    pub baseline: Option<StateNet>,
    opt: Adam,
    vopt: Adam,
    rng: Rng,
    rollout_time: Duration,
    optimiser_time: Duration,
}

impl Reinforce {
    pub fn new(cfg: ReinforceConfig, n_states: usize, seed: u64) -> Reinforce {
        let mut rng = Rng::new(seed);
        let policy = StateNet::new(
            n_states,
            &cfg.hidden,
            NUM_ACTIONS,
            cfg.activation,
            0.01,
            &mut rng,
        );
        let baseline = cfg
            .baseline
            .then(|| StateNet::new(n_states, &cfg.hidden, 1, cfg.activation, 1.0, &mut rng));
        Reinforce {
            opt: Adam::new(cfg.lr),
            vopt: Adam::new(cfg.baseline_lr),
            policy,
            baseline,
            rng,
            cfg,
            rollout_time: Duration::ZERO,
            optimiser_time: Duration::ZERO,
        }
    }

    /// Collects one update's worth of experience with the current policy.
    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let (ro, t) = sample_rollout(
            &mut self.policy,
            self.baseline.as_mut(),
            env,
            self.cfg.steps_per_update,
            &mut self.rng,
        );
        self.rollout_time += t;
        ro
    }

    /// Loss and update from a rollout of the current policy.
    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let n = ro.len();
        // Monte-Carlo returns; episodes cut by the rollout end bootstrap from
        // the baseline (or 0 without one).
        let last: Vec<F> = match &mut self.baseline {
            Some(b) => b.values(&ro.last_obs),
            None => vec![0.0; ro.n_envs],
        };
        let returns = discounted_returns(&ro.rewards, &ro.dones, &last, self.cfg.gamma, ro.n_envs);
        let mut adv = returns.clone();
        if let Some(b) = &mut self.baseline {
            for (a, v) in adv.iter_mut().zip(b.values(&ro.obs)) {
                *a -= v;
            }
        }
        if self.cfg.normalize_advantages {
            normalize(&mut adv);
        }
        // Baseline and policy updates are independent given the
        // advantages: one per core.
        let clip = self.cfg.max_grad_norm;
        let beta = self.cfg.entropy_coef;
        let (policy, opt, vopt) = (&mut self.policy, &mut self.opt, &mut self.vopt);
        let mut policy_step = || {
            let l = policy.policy_gradient(&ro.obs, &ro.actions, &adv, beta);
            (l, policy.apply(opt, clip))
        };
        let (value, ((policy_loss, entropy), pt)) = match self.baseline.as_mut() {
            None => (None, policy_step()),
            Some(b) => rayon::join(
                || {
                    let l = b.value_regression(&ro.obs, &returns);
                    Some((l, b.apply(vopt, clip)))
                },
                policy_step,
            ),
        };
        let (value_loss, vt) = value.unwrap_or((0.0, Duration::ZERO));
        self.optimiser_time += pt + vt;
        Metrics {
            policy_loss,
            value_loss,
            entropy,
            transitions: n,
        }
    }

    pub fn timings(&self) -> Timings {
        let (mut f, mut b) = (self.policy.forward_time, self.policy.backward_time);
        if let Some(v) = &self.baseline {
            f += v.forward_time;
            b += v.backward_time;
        }
        Timings {
            rollout: self.rollout_time,
            forward: f,
            backward: b,
            optimiser: self.optimiser_time,
        }
    }

    pub fn export_policy(&self) -> Params {
        self.policy.export()
    }

    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.policy.import(p)
    }
}
