//! DQN (Mnih et al. 2015): replay buffer, target network with Polyak τ at a
//! fixed interval, linearly decaying ε-greedy, seed steps, Huber loss,
//! gradient-norm clipping. The Q-network is an MLP on one-hot states or the
//! paper's Nature CNN on RGB (agent, goal) images, behind one trait.
//! Config → networks → loss → update.

mod torso;

pub use torso::TorsoStats;

use super::env::{StepOut, VecEnv};
use super::eval::{evaluate, evaluate_with, EvalSchedule, EvalSpec, Evaluation};
use super::nets::q_net;
use super::pixels::{CnnConfig, PixelNet};
use crate::gridworld::Gridworld;
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{
    clip_and_step, Activation, Adam, Linear, Mat, OneHotNet, ParamError, Params, Rng, F,
};
use serde::{Deserialize, Serialize};

/// DQN settings; defaults are the paper's (SPEC §1.4) where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Q-network hidden sizes for the one-hot MLP variant (SB3's default 64×64).
    pub hidden: Vec<usize>,
    /// The CNN of the RGB variant (the paper's).
    pub cnn: CnnConfig,
    pub activation: Activation,
    /// Adam learning rate (paper: 1e-4).
    pub lr: F,
    /// Replay capacity (paper: 1M).
    pub buffer_size: usize,
    /// Minibatch (paper: 32).
    pub batch: usize,
    /// Environment steps between updates (paper: 4).
    pub train_every: usize,
    /// Gradient steps per update (paper: "10 epochs per update", read as
    /// 10 gradient steps every `train_every` steps; SBX's default is 1).
    pub gradient_steps: usize,
    /// Steps of uniform-random acting before learning (paper: 100).
    pub seed_steps: usize,
    /// ε from `eps_start` to `eps_end` over `eps_decay_steps` (paper: 1.0 → 0.01 over 100k).
    pub eps_start: f64,
    pub eps_end: f64,
    pub eps_decay_steps: usize,
    /// Target update: target ← τ·online + (1 − τ)·target every
    /// `target_interval` steps (paper: τ 0.95 every 1000).
    pub tau: F,
    pub target_interval: usize,
    /// Discount (paper: 0.99).
    pub gamma: F,
    /// Gradient-norm clip (SB3's DQN default: 10).
    pub max_grad_norm: F,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            hidden: vec![64, 64],
            cnn: CnnConfig::default(),
            activation: Activation::Relu,
            lr: 1e-4,
            buffer_size: 1_000_000,
            batch: 32,
            train_every: 4,
            gradient_steps: 10,
            seed_steps: 100,
            eps_start: 1.0,
            eps_end: 0.01,
            eps_decay_steps: 100_000,
            tau: 0.95,
            target_interval: 1000,
            gamma: 0.99,
            max_grad_norm: 10.0,
        }
    }
}

/// Ring buffer of transitions as (state, goal) indices; images are
/// rendered when sampled.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    s: Vec<u32>,
    /// Goal of the transition, `NO_GOAL` if none.
    g: Vec<u32>,
    a: Vec<u8>,
    r: Vec<f32>,
    s2: Vec<u32>,
    cap: usize,
    next: usize,
}

impl Replay {
    pub fn new(cap: usize) -> Replay {
        Replay {
            cap: cap.max(1),
            ..Default::default()
        }
    }
    pub fn len(&self) -> usize {
        self.s.len()
    }
    pub fn is_empty(&self) -> bool {
        self.s.is_empty()
    }
    pub fn push(&mut self, s: usize, g: Option<usize>, a: usize, r: f32, s2: usize) {
        let g = g.map_or(NO_GOAL, |g| g as u32);
        if self.s.len() < self.cap {
            self.s.push(s as u32);
            self.g.push(g);
            self.a.push(a as u8);
            self.r.push(r);
            self.s2.push(s2 as u32);
        } else {
            let i = self.next;
            self.s[i] = s as u32;
            self.g[i] = g;
            self.a[i] = a as u8;
            self.r[i] = r;
            self.s2[i] = s2 as u32;
        }
        self.next = (self.next + 1) % self.cap;
    }

    fn goal(&self, i: usize) -> Option<usize> {
        (self.g[i] != NO_GOAL).then_some(self.g[i] as usize)
    }
}

const NO_GOAL: u32 = u32::MAX;

/// What DQN needs from its Q-network.
pub trait QNet: Send {
    /// Q-values (B × 5) of a batch, without gradients.
    fn q(&mut self, s: &[usize], g: &[Option<usize>]) -> Mat;
    /// Forward on a minibatch, kept for `backward`.
    fn forward(&mut self, s: &[usize], g: &[Option<usize>]) -> Mat;
    /// Zeroes gradients, then backward of d loss/d Q.
    fn backward(&mut self, s: &[usize], dq: &Mat);
    /// Clips the gradients' global norm to `max_grad_norm`, then one
    /// optimiser step.
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F);
    /// Weights and biases, in a fixed order.
    fn tensors(&self) -> Vec<&Mat>;
    /// Polyak update towards `online` (the same net's tensors):
    /// w ← τ·online + (1 − τ)·w.
    fn blend(&mut self, online: &[&Mat], tau: F);
    /// A Q-value of the state alone (one-hot) allows a greedy table.
    fn state_only(&self) -> bool;
    fn boxed_clone(&self) -> Box<dyn QNet>;
    /// The last hidden layer's activations and the Q-values of a batch,
    /// where the net exposes them (the CNN; `None` for the one-hot MLP).
    fn hidden_and_q(&mut self, _s: &[usize], _g: &[Option<usize>]) -> Option<(Mat, Mat)> {
        None
    }
    /// The layer whose outputs (after the ReLU) are those hidden features.
    fn last_hidden_layer(&mut self) -> Option<&mut Linear> {
        None
    }
    fn export(&self) -> Params;
    /// As the learner sends it to env workers: the storage layout where the
    /// net has one (no transpose), else [`Self::export`].
    fn export_wire(&self) -> Params {
        self.export()
    }
    fn import(&mut self, p: &Params) -> Result<(), ParamError>;
}

/// Polyak blend of (value, grad) pairs towards `online`'s values.
fn blend_into(params: Vec<(&mut Mat, &mut Mat)>, online: &[&Mat], tau: F) {
    for ((t, _), o) in params.into_iter().zip(online) {
        for (x, &y) in t.as_mut_slice().iter_mut().zip(o.as_slice()) {
            *x = tau * y + (1.0 - tau) * *x;
        }
    }
}

/// Q-network: the one-hot MLP every learner uses.
#[derive(Debug, Clone)]
pub struct OneHotQ {
    pub net: OneHotNet,
}

impl QNet for OneHotQ {
    fn q(&mut self, s: &[usize], _: &[Option<usize>]) -> Mat {
        self.net.outputs_of(s)
    }
    fn forward(&mut self, s: &[usize], _: &[Option<usize>]) -> Mat {
        self.net.outputs_of(s)
    }
    fn backward(&mut self, s: &[usize], dq: &Mat) {
        self.net.backward(s, dq);
    }
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F) {
        self.net.step(opt, Some(max_grad_norm));
    }
    fn tensors(&self) -> Vec<&Mat> {
        self.net.tensors()
    }
    fn blend(&mut self, online: &[&Mat], tau: F) {
        self.net.update_weights(|p| blend_into(p, online, tau));
    }
    fn state_only(&self) -> bool {
        true
    }
    fn boxed_clone(&self) -> Box<dyn QNet> {
        Box::new(self.clone())
    }
    fn export(&self) -> Params {
        self.net.export()
    }
    fn export_wire(&self) -> Params {
        self.net.export_stored()
    }
    fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        self.net.import(p)
    }
}

/// Nature-CNN Q-network on RGB observations.
#[derive(Debug, Clone)]
pub struct CnnQ {
    pub net: PixelNet,
}

impl QNet for CnnQ {
    fn q(&mut self, s: &[usize], g: &[Option<usize>]) -> Mat {
        self.net.infer(s, g)
    }
    fn forward(&mut self, s: &[usize], g: &[Option<usize>]) -> Mat {
        self.net.forward(s, g).clone()
    }
    fn backward(&mut self, _: &[usize], dq: &Mat) {
        self.net.backward(dq);
    }
    fn step(&mut self, opt: &mut Adam, max_grad_norm: F) {
        clip_and_step(&mut self.net.net.params_mut(), opt, max_grad_norm);
    }
    fn tensors(&self) -> Vec<&Mat> {
        self.net.net.tensors()
    }
    fn blend(&mut self, online: &[&Mat], tau: F) {
        blend_into(self.net.net.params_mut(), online, tau);
    }
    fn state_only(&self) -> bool {
        false
    }
    fn hidden_and_q(&mut self, s: &[usize], g: &[Option<usize>]) -> Option<(Mat, Mat)> {
        Some(self.net.hidden_and_outputs(s, g))
    }
    fn last_hidden_layer(&mut self) -> Option<&mut Linear> {
        let layers = &mut self.net.net.head.layers;
        let n = layers.len();
        (n >= 2).then(|| &mut layers[n - 2])
    }
    fn boxed_clone(&self) -> Box<dyn QNet> {
        Box::new(self.clone())
    }
    fn export(&self) -> Params {
        self.net.net.export()
    }
    fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        self.net.net.import(p)
    }
}

pub struct Dqn {
    pub cfg: DqnConfig,
    pub q: Box<dyn QNet>,
    pub target: Box<dyn QNet>,
    pub replay: Replay,
    opt: Adam,
    rng: Rng,
    steps: usize,
}

impl Dqn {
    /// DQN with the one-hot MLP.
    pub fn new(cfg: DqnConfig, n_states: usize, seed: u64) -> Dqn {
        let mut rng = Rng::new(seed);
        let net = q_net(n_states, &cfg.hidden, cfg.activation, &mut rng);
        let q = OneHotQ { net };
        Dqn::with_net(cfg, Box::new(q), rng)
    }

    /// DQN with the Nature CNN on RGB observations of `world`.
    pub fn new_cnn(cfg: DqnConfig, world: &Gridworld, seed: u64) -> Dqn {
        let mut rng = Rng::new(seed);
        let q = CnnQ {
            net: PixelNet::new(world, &cfg.cnn, NUM_ACTIONS, 1.0, &mut rng),
        };
        Dqn::with_net(cfg, Box::new(q), rng)
    }

    fn with_net(cfg: DqnConfig, q: Box<dyn QNet>, rng: Rng) -> Dqn {
        Dqn {
            target: q.boxed_clone(),
            q,
            replay: Replay::new(cfg.buffer_size),
            opt: Adam::new(cfg.lr),
            rng,
            steps: 0,
            cfg,
        }
    }

    pub fn epsilon(&self) -> f64 {
        let f = (self.steps as f64 / self.cfg.eps_decay_steps.max(1) as f64).min(1.0);
        self.cfg.eps_start + f * (self.cfg.eps_end - self.cfg.eps_start)
    }

    fn greedy(&mut self, states: &[usize], goals: &[Option<usize>]) -> Vec<usize> {
        let q = self.q.q(states, goals);
        (0..states.len()).map(|i| argmax(&q, i)).collect()
    }

    /// ε-greedy actions for a batch of observations at the current step
    /// count (uniformly random during the seed steps).
    pub fn act(&mut self, states: &[usize], goals: &[Option<usize>]) -> Vec<usize> {
        let eps = self.epsilon();
        let explore = self.steps < self.cfg.seed_steps;
        // Skip the forward pass while every action is random anyway.
        let greedy = if explore || eps >= 1.0 {
            vec![0; states.len()]
        } else {
            self.greedy(states, goals)
        };
        greedy
            .iter()
            .map(|&g| {
                if explore || self.rng.uniform() < eps {
                    self.rng.below(NUM_ACTIONS)
                } else {
                    g
                }
            })
            .collect()
    }

    /// Environment steps seen (drives ε, training and target schedules).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Sets the step count (an actor follows its learner's ε schedule).
    pub fn set_steps(&mut self, steps: usize) {
        self.steps = steps;
    }

    /// Stores transitions (one per env of a vectorised step) and trains and
    /// updates the target on schedule.
    pub fn observe(&mut self, tr: &[(usize, Option<usize>, usize, f32, usize)]) {
        for &(s, g, a, r, s2) in tr {
            // The time limit is not terminal (the state has no clock).
            self.replay.push(s, g, a, r, s2);
        }
        let before = self.steps;
        self.steps += tr.len();
        let now = self.steps;
        // How many multiples of `every` this step passed (N envs advance N).
        let crossed = |every: usize| match (now.checked_div(every), before.checked_div(every)) {
            (Some(a), Some(b)) => a - b,
            _ => 0,
        };
        if self.steps >= self.cfg.seed_steps {
            for _ in 0..crossed(self.cfg.train_every) * self.cfg.gradient_steps {
                self.train_step();
            }
        }
        if crossed(self.cfg.target_interval) > 0 {
            self.target.blend(&self.q.tensors(), self.cfg.tau);
        }
    }

    /// One vectorised environment step: act, step, observe.
    pub fn step(&mut self, env: &mut VecEnv, out: &mut StepOut) {
        let states = env.states.clone();
        let goals = env.goals();
        let actions = self.act(&states, &goals);
        env.step(&actions, out);
        let tr: Vec<_> = (0..states.len())
            .map(|i| {
                (
                    states[i],
                    goals[i],
                    actions[i],
                    out.rewards[i] as f32,
                    out.next_states[i],
                )
            })
            .collect();
        self.observe(&tr);
    }

    /// One gradient step on a uniform minibatch: Huber(Q(s,a) − y),
    /// y = r + γ max_a' Q_target(s', a').
    pub fn train_step(&mut self) {
        let n = self.replay.len();
        if n == 0 {
            return;
        }
        let b = self.cfg.batch;
        let idx: Vec<usize> = (0..b).map(|_| self.rng.below(n)).collect();
        let s: Vec<usize> = idx.iter().map(|&i| self.replay.s[i] as usize).collect();
        let s2: Vec<usize> = idx.iter().map(|&i| self.replay.s2[i] as usize).collect();
        let g: Vec<Option<usize>> = idx.iter().map(|&i| self.replay.goal(i)).collect();
        let qt = self.target.q(&s2, &g);
        let y: Vec<F> = (0..b)
            .map(|k| {
                let m = (0..NUM_ACTIONS)
                    .map(|a| qt[(k, a)])
                    .fold(F::NEG_INFINITY, F::max);
                self.replay.r[idx[k]] + self.cfg.gamma * m
            })
            .collect();
        let q = self.q.forward(&s, &g);
        let mut dq = Mat::zeros(b, NUM_ACTIONS);
        for k in 0..b {
            let a = self.replay.a[idx[k]] as usize;
            dq[(k, a)] = (q[(k, a)] - y[k]).clamp(-1.0, 1.0) / b as F;
        }
        self.q.backward(&s, &dq);
        self.q.step(&mut self.opt, self.cfg.max_grad_norm);
    }

    /// Greedy action distributions (one-hot) for a batch.
    pub fn greedy_probs(
        &mut self,
        states: &[usize],
        goals: &[Option<usize>],
    ) -> Vec<[F; NUM_ACTIONS]> {
        self.greedy(states, goals)
            .into_iter()
            .map(one_hot)
            .collect()
    }

    /// Greedy evaluation (through a per-state table when the net allows).
    pub fn evaluate(&mut self, env: &VecEnv, episodes: usize, seed: u64, steps: u64) -> Evaluation {
        if self.q.state_only() {
            let all: Vec<usize> = (0..env.world.num_states()).collect();
            let table = self.greedy_probs(&all, &vec![None; all.len()]);
            evaluate(env, &table, episodes, true, seed, steps)
        } else {
            evaluate_with(env, episodes, true, seed, steps, |s, g| {
                self.greedy_probs(s, g)
            })
        }
    }

    pub fn export_q(&self) -> Params {
        self.q.export()
    }

    /// The Q-network as it travels to env workers ([`QNet::export_wire`]).
    pub fn export_q_wire(&self) -> Params {
        self.q.export_wire()
    }

    /// Loads a (pre-trained) Q-network into both online and target nets.
    pub fn import_q(&mut self, p: &Params) -> Result<(), ParamError> {
        self.q.import(p)?;
        self.target = self.q.boxed_clone();
        Ok(())
    }
}

fn argmax(q: &Mat, row: usize) -> usize {
    (0..NUM_ACTIONS)
        .max_by(|&a, &b| q[(row, a)].total_cmp(&q[(row, b)]))
        .unwrap_or(4)
}

fn one_hot(a: usize) -> [F; NUM_ACTIONS] {
    let mut p = [0.0; NUM_ACTIONS];
    p[a] = 1.0;
    p
}

/// Trains for `total_steps` env steps, evaluating greedily by the phase's
/// [`EvalSchedule`]; `on_step` sees the environment steps of every step
/// (for progress).
pub fn train_dqn(
    agent: &mut Dqn,
    env: &mut VecEnv,
    eval_env: &VecEnv,
    total_steps: u64,
    spec: &EvalSpec,
    mut on_step: impl FnMut(u64),
) -> Vec<Evaluation> {
    let mut schedule = EvalSchedule::new(spec.every);
    schedule.done(0);
    let mut curve = vec![agent.evaluate(eval_env, spec.episodes, spec.seed_at(0), 0)];
    let mut out = StepOut::default();
    let mut steps = 0u64;
    while steps < total_steps {
        agent.step(env, &mut out);
        steps += env.num_envs() as u64;
        on_step(env.num_envs() as u64);
        if schedule.take(steps, total_steps) {
            curve.push(agent.evaluate(eval_env, spec.episodes, spec.seed_at(steps), steps));
        }
    }
    curve
}
