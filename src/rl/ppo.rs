//! Proximal policy optimisation (Schulman et al. 2017) with GAE, clipping,
//! advantage normalisation, epochs × minibatches, value loss and global
//! gradient-norm clipping. Two network choices behind one trait: separate
//! actor and critic MLPs on one-hot states, or the paper's Nature CNN on
//! RGB (agent, goal) images with shared features and policy + value heads
//! (Stable-Baselines3's CnnPolicy). Config → networks → loss → update.

use super::nets::{policy_net, value_net};
use super::pixels::{CnnConfig, PixelNet};
use super::returns::{gae, normalize};
use super::rollout::{collect, Rollout};
use super::Metrics;
use crate::gridworld::Gridworld;
use crate::gridworld::NUM_ACTIONS;
use crate::nn::categorical::{log_softmax, pg_entropy_grad};
use crate::nn::onehot::update_weights_of;
use crate::nn::{
    clip_and_step, Activation, Adam, Mat, NetTimes, OneHotNet, ParamError, Params, Rng, F,
};
use crate::rl::env::VecEnv;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// PPO settings; defaults are the paper's (SPEC §1.4) where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Hidden sizes of actor and critic for the one-hot MLP variant
    /// (Stable-Baselines3's MlpPolicy default, 64×64).
    pub hidden: Vec<usize>,
    /// The CNN of the RGB variant (the paper's).
    pub cnn: CnnConfig,
    /// Fine-tuning from pre-trained weights loads the critic too (true) or
    /// the policy only with a fresh critic (false); the paper finds both alike.
    pub load_critic: bool,
    pub activation: Activation,
    /// Adam learning rate (paper: 1e-4).
    pub lr: F,
    /// Steps per env between updates (paper: "1024 steps between updates",
    /// SB3/SBX's `n_steps`, counted per env: 4 envs × 1024 = 4,096
    /// transitions a rollout).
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
            cnn: CnnConfig::default(),
            load_critic: true,
            activation: Activation::Relu,
            lr: 1e-4,
            steps_per_update: 1024,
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

/// What PPO needs from its networks.
pub trait PpoNets: Send {
    /// Log-probabilities (B × 5) and values of a batch, without gradients.
    fn infer(&mut self, s: &[usize], g: &[Option<usize>]) -> (Mat, Vec<F>);
    /// The log-probabilities of `infer` alone (an actor's need: separate
    /// nets skip the critic).
    fn infer_policy(&mut self, s: &[usize], g: &[Option<usize>]) -> Mat {
        self.infer(s, g).0
    }
    /// Forward on a minibatch, kept for `backward`: (logits B × 5, values).
    fn forward(&mut self, s: &[usize], g: &[Option<usize>]) -> (Mat, Vec<F>);
    /// Zeroes gradients, then backward from d loss/d logits and d loss/d values.
    fn backward(&mut self, s: &[usize], dlogits: &Mat, dvalues: &[F]);
    /// Clips the gradients' global norm to `max_grad_norm` and takes one
    /// optimiser step over every parameter (in a fixed order).
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F);
    /// Per-state action table, for nets of the state alone (fast evaluation).
    fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>>;
    /// The policy's weights (what actors need).
    fn export_policy(&self) -> Params;
    /// Policy and critic (what a fine-tuning run can start from).
    fn export_all(&self) -> Params;
    /// Loads `export_all` weights (the critic only if `with_critic`) or
    /// `export_policy` weights.
    fn import(&mut self, p: &Params, with_critic: bool) -> Result<(), ParamError>;
    fn times(&self) -> NetTimes;
}

/// Actor and critic MLPs on one-hot states.
#[derive(Debug, Clone)]
pub struct MlpNets {
    pub actor: OneHotNet,
    pub critic: OneHotNet,
    /// Time of the joint steps (the nets count their own passes).
    optimiser: Duration,
}

impl MlpNets {
    pub fn new(cfg: &PpoConfig, n_states: usize, rng: &mut Rng) -> MlpNets {
        MlpNets {
            actor: policy_net(n_states, &cfg.hidden, cfg.activation, rng),
            critic: value_net(n_states, &cfg.hidden, cfg.activation, rng),
            optimiser: Duration::ZERO,
        }
    }
}

impl PpoNets for MlpNets {
    fn infer(&mut self, s: &[usize], _: &[Option<usize>]) -> (Mat, Vec<F>) {
        (self.actor.log_probs_of(s), self.critic.values(s))
    }
    fn infer_policy(&mut self, s: &[usize], _: &[Option<usize>]) -> Mat {
        self.actor.log_probs_of(s)
    }
    fn forward(&mut self, s: &[usize], _: &[Option<usize>]) -> (Mat, Vec<F>) {
        (self.actor.outputs_of(s), self.critic.values(s))
    }
    fn backward(&mut self, s: &[usize], dlogits: &Mat, dvalues: &[F]) {
        self.actor.backward(s, dlogits);
        self.critic
            .backward(s, &Mat::from_column_slice(dvalues.len(), 1, dvalues));
    }
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F) {
        let t = Instant::now();
        update_weights_of(&mut [&mut self.actor, &mut self.critic], |mut params| {
            clip_and_step(&mut params, opt, max_grad_norm)
        });
        self.optimiser += t.elapsed();
    }
    fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>> {
        Some(self.actor.prob_table())
    }
    fn export_policy(&self) -> Params {
        self.actor.export()
    }
    fn export_all(&self) -> Params {
        self.actor.export().concat(&self.critic.export())
    }
    fn import(&mut self, p: &Params, with_critic: bool) -> Result<(), ParamError> {
        let n = self.actor.num_tensors();
        match p.split_at(n) {
            Some((a, c)) if !c.shapes.0.is_empty() => {
                self.actor.import(&a)?;
                if with_critic {
                    self.critic.import(&c)?;
                }
                Ok(())
            }
            _ => self.actor.import(p),
        }
    }
    fn times(&self) -> NetTimes {
        let step = NetTimes {
            optimiser: self.optimiser,
            ..NetTimes::default()
        };
        self.actor.times() + self.critic.times() + step
    }
}

/// Nature CNN on RGB with shared features; output 0..5 are the policy
/// logits, output 5 the value (one 512 × 6 layer = SB3's action_net and
/// value_net side by side).
#[derive(Debug, Clone)]
pub struct CnnNets {
    pub net: PixelNet,
    /// Fresh value-head weights and bias, restored when fine-tuning loads
    /// the policy only.
    fresh_value: (Vec<F>, F),
    times: NetTimes,
}

impl CnnNets {
    pub fn new(cfg: &PpoConfig, world: &Gridworld, rng: &mut Rng) -> CnnNets {
        let mut net = PixelNet::new(world, &cfg.cnn, 6, 1.0, rng);
        let last = net.net.head.layers.last_mut().expect("head has layers");
        // Policy logits start near uniform (gain 0.01), the value at gain 1.
        for j in 0..NUM_ACTIONS {
            last.w.column_mut(j).scale_mut(0.01);
        }
        let fresh_value = (
            last.w.column(NUM_ACTIONS).iter().copied().collect(),
            last.b[(0, NUM_ACTIONS)],
        );
        CnnNets {
            net,
            fresh_value,
            times: NetTimes::default(),
        }
    }
}

impl PpoNets for CnnNets {
    fn infer(&mut self, s: &[usize], g: &[Option<usize>]) -> (Mat, Vec<F>) {
        let t = Instant::now();
        let out = self.net.infer(s, g);
        let mut logp = Mat::zeros(0, 0);
        log_softmax(&out.columns(0, NUM_ACTIONS).into_owned(), &mut logp);
        let v = out.column(NUM_ACTIONS).iter().copied().collect();
        self.times.forward += t.elapsed();
        (logp, v)
    }
    /// Counted under `backward` (it keeps what the backward pass reads).
    fn forward(&mut self, s: &[usize], g: &[Option<usize>]) -> (Mat, Vec<F>) {
        let t = Instant::now();
        let out = self.net.forward(s, g);
        let r = (
            out.columns(0, NUM_ACTIONS).into_owned(),
            out.column(NUM_ACTIONS).iter().copied().collect(),
        );
        self.times.backward += t.elapsed();
        r
    }
    fn backward(&mut self, _: &[usize], dlogits: &Mat, dvalues: &[F]) {
        let t = Instant::now();
        let dout = Mat::from_fn(dlogits.nrows(), 6, |i, j| {
            if j < NUM_ACTIONS {
                dlogits[(i, j)]
            } else {
                dvalues[i]
            }
        });
        self.net.backward(&dout);
        self.times.backward += t.elapsed();
    }
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F) {
        let t = Instant::now();
        clip_and_step(&mut self.net.net.params_mut(), opt, max_grad_norm);
        self.times.optimiser += t.elapsed();
    }
    fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>> {
        None
    }
    fn export_policy(&self) -> Params {
        self.net.net.export()
    }
    fn export_all(&self) -> Params {
        self.net.net.export()
    }
    fn import(&mut self, p: &Params, with_critic: bool) -> Result<(), ParamError> {
        self.net.net.import(p)?;
        if !with_critic {
            let last = self
                .net
                .net
                .head
                .layers
                .last_mut()
                .expect("head has layers");
            for (i, &w) in self.fresh_value.0.iter().enumerate() {
                last.w[(i, NUM_ACTIONS)] = w;
            }
            last.b[(0, NUM_ACTIONS)] = self.fresh_value.1;
        }
        Ok(())
    }
    fn times(&self) -> NetTimes {
        self.times
    }
}

pub struct Ppo {
    pub cfg: PpoConfig,
    pub nets: Box<dyn PpoNets>,
    opt: Adam,
    rng: Rng,
}

impl Ppo {
    /// PPO with the one-hot MLPs.
    pub fn new(cfg: PpoConfig, n_states: usize, seed: u64) -> Ppo {
        let mut rng = Rng::new(seed);
        let nets = Box::new(MlpNets::new(&cfg, n_states, &mut rng));
        Ppo::with_nets(cfg, nets, rng)
    }

    /// PPO with the Nature CNN on RGB observations of `world`.
    pub fn new_cnn(cfg: PpoConfig, world: &Gridworld, seed: u64) -> Ppo {
        let mut rng = Rng::new(seed);
        let nets = Box::new(CnnNets::new(&cfg, world, &mut rng));
        Ppo::with_nets(cfg, nets, rng)
    }

    fn with_nets(cfg: PpoConfig, nets: Box<dyn PpoNets>, rng: Rng) -> Ppo {
        Ppo {
            opt: Adam::new(cfg.lr),
            nets,
            rng,
            cfg,
        }
    }

    pub fn collect(&mut self, env: &mut VecEnv) -> Rollout {
        let nets = &mut self.nets;
        collect(env, self.cfg.steps_per_update, &mut self.rng, |s, g| {
            probs_of(&nets.infer(s, g).0)
        })
    }

    /// [`Self::collect`] without the critic where the nets allow it (same
    /// actions).
    pub fn act(&mut self, env: &mut VecEnv) -> Rollout {
        let nets = &mut self.nets;
        collect(env, self.cfg.steps_per_update, &mut self.rng, |s, g| {
            probs_of(&nets.infer_policy(s, g))
        })
    }

    /// Action probabilities of a batch.
    pub fn probs(&mut self, s: &[usize], g: &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]> {
        probs_of(&self.nets.infer_policy(s, g))
    }

    /// GAE over the rollout. Episodes end only at the time limit, which the
    /// state does not show, so each step bootstraps from its true successor
    /// V(s') while the advantage recursion stops at episode boundaries.
    fn advantages(&mut self, ro: &Rollout) -> (Vec<F>, Vec<F>, Vec<F>) {
        let (logp, v) = self.nets.infer(&ro.obs, &ro.goals);
        let (_, next_v) = self.nets.infer(&ro.next_obs, &ro.goals);
        // The ratio's denominator is the policy that acted: the current one,
        // or for a rollout of older weights (policy lag) the recorded μ.
        let old_logp = match ro.stale {
            false => (0..ro.len()).map(|k| logp[(k, ro.actions[k])]).collect(),
            true => ro.behaviour_logp.clone(),
        };
        let (adv, ret) = gae(
            &ro.rewards,
            &ro.dones,
            &v,
            &next_v,
            self.cfg.gamma,
            self.cfg.gae_lambda,
            ro.n_envs,
        );
        (adv, ret, old_logp)
    }

    pub fn update(&mut self, ro: &Rollout) -> Metrics {
        let n = ro.len();
        let (adv_all, returns, old_logp) = self.advantages(ro);
        let mut order: Vec<usize> = (0..n).collect();
        let (mut logp, mut dlogits) = (Mat::zeros(0, 0), Mat::zeros(0, 0));
        let (mut pl, mut vl, mut ent, mut count) = (0.0, 0.0, 0.0, 0);
        for _ in 0..self.cfg.epochs {
            for i in (1..n).rev() {
                order.swap(i, self.rng.below(i + 1));
            }
            for mb in order.chunks(self.cfg.minibatch) {
                let states: Vec<usize> = mb.iter().map(|&k| ro.obs[k]).collect();
                let goals: Vec<Option<usize>> = mb.iter().map(|&k| ro.goals[k]).collect();
                let actions: Vec<usize> = mb.iter().map(|&k| ro.actions[k]).collect();
                let mut adv: Vec<F> = mb.iter().map(|&k| adv_all[k]).collect();
                if self.cfg.normalize_advantages && adv.len() > 1 {
                    normalize(&mut adv);
                }
                let (logits, v) = self.nets.forward(&states, &goals);
                // Actor: clipped surrogate. d(−min(rA, clip(r)A))/d log π is
                // −rA where the unclipped term is the minimum, else 0.
                log_softmax(&logits, &mut logp);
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
                // Critic: vf_coef · mean (V − R)².
                let m = mb.len() as F;
                let dv: Vec<F> = mb
                    .iter()
                    .enumerate()
                    .map(|(i, &k)| 2.0 * self.cfg.vf_coef * (v[i] - returns[k]) / m)
                    .collect();
                vl += mb
                    .iter()
                    .enumerate()
                    .map(|(i, &k)| (v[i] - returns[k]).powi(2))
                    .sum::<F>()
                    / m;
                self.nets.backward(&states, &dlogits, &dv);
                self.nets.step(&mut self.opt, self.cfg.max_grad_norm);
                count += 1;
            }
        }
        let c = count.max(1) as F;
        Metrics {
            policy_loss: pl / c,
            value_loss: vl / c,
            entropy: ent / c,
            transitions: n,
        }
    }

    pub fn times(&self) -> NetTimes {
        self.nets.times()
    }

    pub fn prob_table(&mut self) -> Option<Vec<[F; NUM_ACTIONS]>> {
        self.nets.prob_table()
    }

    pub fn export_policy(&self) -> Params {
        self.nets.export_policy()
    }

    pub fn export_all(&self) -> Params {
        self.nets.export_all()
    }

    /// Loads pre-trained weights (the critic too if `load_critic`).
    pub fn import_policy(&mut self, p: &Params) -> Result<(), ParamError> {
        self.nets.import(p, self.cfg.load_critic)
    }

    /// Loads what [`Self::export_all`] gave, critic included.
    pub fn import_all(&mut self, p: &Params) -> Result<(), ParamError> {
        self.nets.import(p, true)
    }
}

fn probs_of(logp: &Mat) -> Vec<[F; NUM_ACTIONS]> {
    (0..logp.nrows())
        .map(|i| std::array::from_fn(|a| logp[(i, a)].exp()))
        .collect()
}
