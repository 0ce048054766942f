//! Proximal policy optimisation (Schulman et al. 2017) with GAE, clipping,
//! advantage normalisation, epochs × minibatches, value loss and global
//! gradient-norm clipping; separate actor and critic MLPs on one-hot
//! states. Config → networks → loss → update.

use super::returns::{gae, normalize};
use super::rollout::{sample_rollout, Rollout};
use super::state_net::StateNet;
use super::{Metrics, Timings};
use crate::nn::categorical::{log_softmax, pg_entropy_grad};
use crate::nn::{
    clip_grad_norm, Activation, Adam, Input, Mat, MlpCache, ParamError, Params, Rng, F,
};
use crate::rl::env::VecEnv;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// PPO settings; defaults are the paper's (SPEC §1.4) where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Hidden sizes of actor and critic for the one-hot MLP variant
    /// (Stable-Baselines3's MlpPolicy default, 64×64; the paper's PPO uses
    /// the Nature CNN on RGB, not implemented yet).
    pub hidden: Vec<usize>,
    pub activation: Activation,
    /// Adam learning rate (paper: 1e-4).
    pub lr: F,
    /// Steps per env between updates. Paper: "1024 steps between updates";
    /// we read it as 1024 transitions per update = 256 steps × 4 envs.
    pub steps_per_update: usize,
    /// Minibatch size (paper: 64).
    pub minibatch: usize,
    /// Passes over each batch (paper: 10).
    pub epochs: usize,
    /// Discount (paper: 0.99).
    pub gamma: F,
    /// GAE λ (paper: 0.95).
    pub gae_lambda: F,
    /// Ratio clip ε (paper: 0.2).
    pub clip: F,
    /// Entropy bonus (paper: 0.01).
    pub entropy_coef: F,
    /// Value-loss weight (paper: 0.5).
    pub vf_coef: F,
    /// Global gradient-norm clip over actor and critic (paper: 0.5).
    pub max_grad_norm: F,
    /// Normalise advantages per minibatch (paper: yes).
    pub normalize_advantages: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            hidden: vec![64, 64],
            activation: Activation::Relu,
            lr: 1e-4,
            steps_per_update: 256,
            minibatch: 64,
            epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            entropy_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantages: true,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Ppo {
    pub cfg: PpoConfig,
    pub actor: StateNet,
    pub critic: StateNet,
    aopt: Adam,
    copt: Adam,
    rng: Rng,
    rollout_time: Duration,
    optimiser_time: Duration,
    minibatch_time: Duration,
}

impl Ppo {
    pub fn new(cfg: PpoConfig, n_states: usize, seed: u64) -> Ppo {
        let mut rng = Rng::new(seed);
        let actor = StateNet::new(n_states, &cfg.hidden, 5, cfg.activation, 0.01, &mut rng);
        let critic = StateNet::new(n_states, &cfg.hidden, 1, cfg.activation, 1.0, &mut rng);
        Ppo {
            aopt: Adam::new(cfg.lr),
            copt: Adam::new(cfg.lr),
            actor,
            critic,
            rng,
            cfg,
            rollout_time: Duration::ZERO,
            optimiser_time: Duration::ZERO,
            minibatch_time: Duration::ZERO,
        }
    }

    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let (ro, t) = sample_rollout(
            &mut self.actor,
            env,
            self.cfg.steps_per_update,
            &mut self.rng,
        );
        self.rollout_time += t;
        ro
    }

    /// GAE over the rollout. Episodes end only at the time limit, which the
    /// state does not show, so each step bootstraps from its true successor
    /// V(s') while the advantage recursion stops at episode boundaries.
    fn advantages(&mut self, ro: &Rollout) -> (Vec<F>, Vec<F>) {
        let v: Vec<F> = ro.obs.iter().map(|&s| self.critic.value(s)).collect();
        let next_v: Vec<F> = ro.next_obs.iter().map(|&s| self.critic.value(s)).collect();
        gae(
            &ro.rewards,
            &ro.dones,
            &v,
            &next_v,
            self.cfg.gamma,
            self.cfg.gae_lambda,
            ro.n_envs,
        )
    }

    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let n = ro.len();
        let (adv_all, returns) = self.advantages(ro);
        let old_logp: Vec<F> = {
            let lp = self.actor.log_probs();
            (0..n).map(|k| lp[(ro.obs[k], ro.actions[k])]).collect()
        };
        let mut order: Vec<usize> = (0..n).collect();
        let (mut acache, mut ccache) = (MlpCache::default(), MlpCache::default());
        let (mut logp, mut dlogits) = (Mat::zeros(0, 0), Mat::zeros(0, 0));
        let (mut pl, mut vl, mut ent, mut count) = (0.0, 0.0, 0.0, 0);
        let t0 = Instant::now();
        for _ in 0..self.cfg.epochs {
            for i in (1..n).rev() {
                order.swap(i, self.rng.below(i + 1));
            }
            for mb in order.chunks(self.cfg.minibatch) {
                let states: Vec<usize> = mb.iter().map(|&k| ro.obs[k]).collect();
                let actions: Vec<usize> = mb.iter().map(|&k| ro.actions[k]).collect();
                let mut adv: Vec<F> = mb.iter().map(|&k| adv_all[k]).collect();
                if self.cfg.normalize_advantages && adv.len() > 1 {
                    normalize(&mut adv);
                }
                // Actor: clipped surrogate. d(−min(rA, clip(r)A))/d log π is
                // −rA where the unclipped term is the minimum, else 0.
                let logits = self.actor.mlp.forward(Input::OneHot(&states), &mut acache);
                log_softmax(logits, &mut logp);
                let mut w = vec![0.0; mb.len()];
                for (i, &k) in mb.iter().enumerate() {
                    let ratio = (logp[(i, actions[i])] - old_logp[k]).exp();
                    let (s1, s2) = (
                        ratio * adv[i],
                        ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip) * adv[i],
                    );
                    pl -= s1.min(s2) / mb.len() as F;
                    if s1 <= s2 {
                        w[i] = ratio * adv[i];
                    }
                }
                let (_, h) =
                    pg_entropy_grad(&logp, &actions, &w, self.cfg.entropy_coef, &mut dlogits);
                ent += h;
                self.actor.mlp.zero_grad();
                self.actor
                    .mlp
                    .backward(Input::OneHot(&states), &mut acache, &dlogits);
                // Critic: vf_coef · mean (V − R)².
                let v = self.critic.mlp.forward(Input::OneHot(&states), &mut ccache);
                let dv = Mat::from_fn(mb.len(), 1, |i, _| {
                    2.0 * self.cfg.vf_coef * (v[(i, 0)] - returns[mb[i]]) / mb.len() as F
                });
                vl += mb
                    .iter()
                    .enumerate()
                    .map(|(i, &k)| (v[(i, 0)] - returns[k]).powi(2))
                    .sum::<F>()
                    / mb.len() as F;
                self.critic.mlp.zero_grad();
                self.critic
                    .mlp
                    .backward(Input::OneHot(&states), &mut ccache, &dv);
                let t = Instant::now();
                {
                    let mut grads: Vec<&mut Mat> = self
                        .actor
                        .mlp
                        .params_mut()
                        .into_iter()
                        .map(|(_, g)| g)
                        .collect();
                    grads.extend(self.critic.mlp.params_mut().into_iter().map(|(_, g)| g));
                    clip_grad_norm(&mut grads, self.cfg.max_grad_norm);
                }
                self.aopt.step(&mut self.actor.mlp.params_mut());
                self.copt.step(&mut self.critic.mlp.params_mut());
                self.optimiser_time += t.elapsed();
                count += 1;
            }
        }
        self.minibatch_time += t0.elapsed();
        self.actor.invalidate();
        self.critic.invalidate();
        let c = count.max(1) as F;
        Metrics {
            policy_loss: pl / c,
            value_loss: vl / c,
            entropy: ent / c,
            transitions: n,
        }
    }

    /// Minibatch forward+backward time is reported under `backward`.
    pub fn timings(&self) -> Timings {
        Timings {
            rollout: self.rollout_time,
            forward: self.actor.forward_time + self.critic.forward_time,
            backward: self.minibatch_time.saturating_sub(self.optimiser_time),
            optimiser: self.optimiser_time,
        }
    }

    pub fn export_policy(&self) -> Params {
        self.actor.mlp.export()
    }

    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.actor.mlp.import(p)?;
        self.actor.invalidate();
        Ok(())
    }
}
