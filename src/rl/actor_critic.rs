//! Advantage actor-critic with a one-step TD critic and an entropy bonus.
//! Config → networks → loss → update.

use super::env::VecEnv;
use super::rollout::{sample_rollout, Rollout};
use super::state_net::StateNet;
use super::{Metrics, Timings};
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{Activation, Adam, ParamError, Params, Rng, F};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Actor-critic settings; defaults are the paper's (SPEC §1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorCriticConfig {
    /// Hidden layer sizes of actor and critic (paper: 2×256).
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Actor learning rate (paper: 1e-4).
    pub actor_lr: F,
    /// Critic learning rate (paper: 1e-4).
    pub critic_lr: F,
    /// Entropy bonus coefficient (paper: 0.1).
    pub entropy_coef: F,
    /// Discount (paper: 0.99).
    pub gamma: F,
    /// Steps per environment per update (see REINFORCE's note on "batch 32").
    pub steps_per_update: usize,
    /// Global gradient-norm clip (none in the paper).
    pub max_grad_norm: Option<F>,
}

impl Default for ActorCriticConfig {
    fn default() -> Self {
        ActorCriticConfig {
            hidden: vec![256, 256],
            activation: Activation::Relu,
            actor_lr: 1e-4,
            critic_lr: 1e-4,
            entropy_coef: 0.1,
            gamma: 0.99,
            steps_per_update: 32,
            max_grad_norm: None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct ActorCritic {
    pub cfg: ActorCriticConfig,
    pub actor: StateNet,
    pub critic: StateNet,
    aopt: Adam,
    copt: Adam,
    rng: Rng,
    rollout_time: Duration,
    optimiser_time: Duration,
}

impl ActorCritic {
    pub fn new(cfg: ActorCriticConfig, n_states: usize, seed: u64) -> ActorCritic {
        let mut rng = Rng::new(seed);
        let actor = StateNet::new(
            n_states,
            &cfg.hidden,
            NUM_ACTIONS,
            cfg.activation,
            0.01,
            &mut rng,
        );
        let critic = StateNet::new(n_states, &cfg.hidden, 1, cfg.activation, 1.0, &mut rng);
        ActorCritic {
            aopt: Adam::new(cfg.actor_lr),
            copt: Adam::new(cfg.critic_lr),
            actor,
            critic,
            rng,
            cfg,
            rollout_time: Duration::ZERO,
            optimiser_time: Duration::ZERO,
        }
    }

    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let (ro, t) = sample_rollout(
            &mut self.actor,
            Some(&mut self.critic),
            env,
            self.cfg.steps_per_update,
            &mut self.rng,
        );
        self.rollout_time += t;
        ro
    }

    /// TD(0): δ = r + γ V(s') − V(s). Episodes end only by the time limit,
    /// which is not part of the state, so s' is bootstrapped also at the
    /// limit (partial-episode bootstrapping, Pardo et al. 2018).
    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let n = ro.len();
        let v = self.critic.values(&ro.obs);
        let v_next = self.critic.values(&ro.next_obs);
        let targets: Vec<F> = (0..n)
            .map(|k| ro.rewards[k] + self.cfg.gamma * v_next[k])
            .collect();
        let adv: Vec<F> = targets.iter().zip(&v).map(|(t, v)| t - v).collect();
        // Critic and actor updates are independent given the advantages:
        // one per core.
        let clip = self.cfg.max_grad_norm;
        let (critic, copt, actor, aopt) = (
            &mut self.critic,
            &mut self.copt,
            &mut self.actor,
            &mut self.aopt,
        );
        let beta = self.cfg.entropy_coef;
        let ((value_loss, ct), ((policy_loss, entropy), at)) = rayon::join(
            || {
                let l = critic.value_regression(&ro.obs, &targets);
                (l, critic.apply(copt, clip))
            },
            || {
                let l = actor.policy_gradient(&ro.obs, &ro.actions, &adv, beta);
                (l, actor.apply(aopt, clip))
            },
        );
        self.optimiser_time += ct + at;
        Metrics {
            policy_loss,
            value_loss,
            entropy,
            transitions: n,
        }
    }

    pub fn timings(&self) -> Timings {
        Timings {
            rollout: self.rollout_time,
            forward: self.actor.forward_time + self.critic.forward_time,
            backward: self.actor.backward_time + self.critic.backward_time,
            optimiser: self.optimiser_time,
        }
    }

    pub fn export_policy(&self) -> Params {
        self.actor.export()
    }

    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.actor.import(p)
    }
}
