//! Advantage actor-critic with a one-step TD critic and an entropy bonus.
//! Config → networks → loss → update.

use super::env::VecEnv;
use super::lag::{truncated_ratios, weighted, RHO_BAR};
use super::nets::{policy_net, value_net};
use super::rollout::{sample_rollout, Rollout};
use super::Metrics;
use crate::nn::categorical::pg_entropy_grad;
use crate::nn::loss::half_mse;
use crate::nn::{Activation, Adam, Mat, NetTimes, OneHotNet, ParamError, Params, Rng, F};
use serde::{Deserialize, Serialize};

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
    pub actor: OneHotNet,
    pub critic: OneHotNet,
    aopt: Adam,
    copt: Adam,
    rng: Rng,
}

impl ActorCritic {
    pub fn new(cfg: ActorCriticConfig, n_states: usize, seed: u64) -> ActorCritic {
        let mut rng = Rng::new(seed);
        let actor = policy_net(n_states, &cfg.hidden, cfg.activation, &mut rng);
        let critic = value_net(n_states, &cfg.hidden, cfg.activation, &mut rng);
        ActorCritic {
            aopt: Adam::new(cfg.actor_lr),
            copt: Adam::new(cfg.critic_lr),
            actor,
            critic,
            rng,
            cfg,
        }
    }

    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let steps = self.cfg.steps_per_update;
        sample_rollout(
            &mut self.actor,
            Some(&mut self.critic),
            env,
            steps,
            &mut self.rng,
        )
    }

    /// [`Self::collect`] without the critic's rows (same actions).
    pub fn act(&mut self, env: &mut VecEnv) -> Rollout {
        let steps = self.cfg.steps_per_update;
        sample_rollout(&mut self.actor, None, env, steps, &mut self.rng)
    }

    /// TD(0): δ = r + γ V(s') − V(s) (V-trace's ρ-weighted δ for a
    /// rollout of older weights). Episodes end only by the time limit,
    /// which is not part of the state, so s' is bootstrapped also at the
    /// limit (partial-episode bootstrapping, Pardo et al. 2018).
    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let ActorCritic {
            cfg,
            actor,
            critic,
            aopt,
            copt,
            ..
        } = self;
        let v = critic.values(&ro.obs);
        let v_next = critic.values(&ro.next_obs);
        let mut targets: Vec<F> = (0..ro.len())
            .map(|k| ro.rewards[k] + cfg.gamma * v_next[k])
            .collect();
        let mut adv: Vec<F> = targets.iter().zip(&v).map(|(t, v)| t - v).collect();
        // From an older policy's actions: V-trace with n = 1 (see `lag`),
        // v_s = V(s) + ρ_s δ_s for the critic, ρ_s δ_s for the actor.
        let mut logp = None;
        if ro.stale {
            let lp = actor.log_probs_of(&ro.obs);
            let rho = truncated_ratios(&lp, &ro.actions, &ro.behaviour_logp, RHO_BAR);
            adv = weighted(&adv, &rho);
            targets = v.iter().zip(&adv).map(|(v, a)| v + a).collect();
            logp = Some(lp);
        }
        // Critic: L(φ) = mean_t ½(V_φ(s_t) − (r_t + γ V(s_t+1)))² (its
        // V-trace target for a rollout of older weights).
        let critic_step = || {
            let (loss, dv) = half_mse(&v, &targets);
            critic.backward(&ro.obs, &dv);
            critic.step(copt, cfg.max_grad_norm);
            loss
        };
        // Actor: L(θ) = mean_t[−δ_t log π_θ(a_t|s_t)] − β mean_t H(π_θ(·|s_t)).
        let actor_step = || {
            let logp = logp.unwrap_or_else(|| actor.log_probs_of(&ro.obs));
            let mut dlogits = Mat::zeros(0, 0);
            let (loss, entropy) =
                pg_entropy_grad(&logp, &ro.actions, &adv, cfg.entropy_coef, &mut dlogits);
            actor.backward(&ro.obs, &dlogits);
            actor.step(aopt, cfg.max_grad_norm);
            (loss, entropy)
        };
        // The two are independent given the advantages: one per core.
        let (value_loss, (policy_loss, entropy)) = rayon::join(critic_step, actor_step);
        Metrics {
            policy_loss,
            value_loss,
            entropy,
            transitions: ro.len(),
        }
    }

    pub fn times(&self) -> NetTimes {
        self.actor.times() + self.critic.times()
    }

    pub fn export_policy(&self) -> Params {
        self.actor.export()
    }

    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.actor.import(p)
    }
}
