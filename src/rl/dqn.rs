//! DQN (Mnih et al. 2015): replay buffer, target network with Polyak τ at a
//! fixed interval, linearly decaying ε-greedy, seed steps, Huber loss,
//! gradient-norm clipping; Q-network MLP on one-hot states.
//! Config → networks → loss → update.

use super::env::{StepOut, VecEnv};
use super::eval::{evaluate, EvalResult};
use super::train::EvalSpec;
use crate::nn::{
    clip_grad_norm, Activation, Adam, Input, Mat, Mlp, MlpCache, ParamError, Params, Rng, F,
};
use serde::{Deserialize, Serialize};

/// DQN settings; defaults are the paper's (SPEC §1.4) where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Q-network hidden sizes for the one-hot MLP variant (SB3's default
    /// 64×64; the paper's DQN uses the Nature CNN on RGB, not yet here).
    pub hidden: Vec<usize>,
    pub activation: Activation,
    /// Adam learning rate (paper: 1e-4).
    pub lr: F,
    /// Replay capacity (paper: 1M).
    pub buffer_size: usize,
    /// Minibatch (paper: 32).
    pub batch: usize,
    /// Environment steps between updates (paper: 4).
    pub train_every: usize,
    /// Gradient steps per update (SBX default 1; the paper's table lists 10).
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
            activation: Activation::Relu,
            lr: 1e-4,
            buffer_size: 1_000_000,
            batch: 32,
            train_every: 4,
            gradient_steps: 1,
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

/// Ring buffer of one-hot transitions.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    s: Vec<u32>,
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
    pub fn push(&mut self, s: usize, a: usize, r: f32, s2: usize) {
        if self.s.len() < self.cap {
            self.s.push(s as u32);
            self.a.push(a as u8);
            self.r.push(r);
            self.s2.push(s2 as u32);
        } else {
            let i = self.next;
            self.s[i] = s as u32;
            self.a[i] = a as u8;
            self.r[i] = r;
            self.s2[i] = s2 as u32;
        }
        self.next = (self.next + 1) % self.cap;
    }
}

#[derive(Debug, Clone)]
pub struct Dqn {
    pub cfg: DqnConfig,
    pub q: Mlp,
    pub target: Mlp,
    pub replay: Replay,
    opt: Adam,
    rng: Rng,
    steps: usize,
    cache: MlpCache,
    tcache: MlpCache,
}

impl Dqn {
    pub fn new(cfg: DqnConfig, n_states: usize, seed: u64) -> Dqn {
        let mut rng = Rng::new(seed);
        let mut sizes = vec![n_states];
        sizes.extend_from_slice(&cfg.hidden);
        sizes.push(5);
        let q = Mlp::new(&sizes, cfg.activation, 1.0, &mut rng);
        Dqn {
            target: q.clone(),
            q,
            replay: Replay::new(cfg.buffer_size),
            opt: Adam::new(cfg.lr),
            rng,
            steps: 0,
            cache: MlpCache::default(),
            tcache: MlpCache::default(),
            cfg,
        }
    }

    pub fn epsilon(&self) -> f64 {
        let f = (self.steps as f64 / self.cfg.eps_decay_steps.max(1) as f64).min(1.0);
        self.cfg.eps_start + f * (self.cfg.eps_end - self.cfg.eps_start)
    }

    fn greedy(&mut self, states: &[usize]) -> Vec<usize> {
        let q = self.q.forward(Input::OneHot(states), &mut self.cache);
        (0..states.len())
            .map(|i| {
                (0..5)
                    .max_by(|&a, &b| q[(i, a)].total_cmp(&q[(i, b)]))
                    .unwrap_or(4)
            })
            .collect()
    }

    /// One vectorised environment step (ε-greedy), stored in the replay
    /// buffer, with training and target updates on schedule.
    pub fn step(&mut self, env: &mut VecEnv, out: &mut StepOut) {
        let states = env.states.clone();
        let eps = self.epsilon();
        let greedy = self.greedy(&states);
        let actions: Vec<usize> = greedy
            .iter()
            .map(|&g| {
                if self.steps < self.cfg.seed_steps || self.rng.uniform() < eps {
                    self.rng.below(5)
                } else {
                    g
                }
            })
            .collect();
        env.step(&actions, out);
        for i in 0..states.len() {
            // The time limit is not terminal (the state has no clock).
            self.replay.push(
                states[i],
                actions[i],
                out.rewards[i] as f32,
                out.next_states[i],
            );
        }
        let before = self.steps;
        self.steps += states.len();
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
            let tau = self.cfg.tau;
            for (t, o) in self.target.layers.iter_mut().zip(&self.q.layers) {
                for (tm, om) in [(&mut t.w, &o.w), (&mut t.b, &o.b)] {
                    for (x, &y) in tm.as_mut_slice().iter_mut().zip(om.as_slice()) {
                        *x = tau * y + (1.0 - tau) * *x;
                    }
                }
            }
        }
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
        let qt = self.target.forward(Input::OneHot(&s2), &mut self.tcache);
        let y: Vec<F> = (0..b)
            .map(|k| {
                let m = (0..5).map(|a| qt[(k, a)]).fold(F::NEG_INFINITY, F::max);
                self.replay.r[idx[k]] + self.cfg.gamma * m
            })
            .collect();
        let q = self.q.forward(Input::OneHot(&s), &mut self.cache);
        let mut dq = Mat::zeros(b, 5);
        for k in 0..b {
            let a = self.replay.a[idx[k]] as usize;
            dq[(k, a)] = (q[(k, a)] - y[k]).clamp(-1.0, 1.0) / b as F;
        }
        self.q.zero_grad();
        self.q.backward(Input::OneHot(&s), &mut self.cache, &dq);
        {
            let mut grads: Vec<&mut Mat> =
                self.q.params_mut().into_iter().map(|(_, g)| g).collect();
            clip_grad_norm(&mut grads, self.cfg.max_grad_norm);
        }
        self.opt.step(&mut self.q.params_mut());
    }

    /// Greedy policy as a one-hot probability table (for evaluation).
    pub fn greedy_table(&mut self, n_states: usize) -> Vec<[F; 5]> {
        let all: Vec<usize> = (0..n_states).collect();
        self.greedy(&all)
            .into_iter()
            .map(|a| {
                let mut p = [0.0; 5];
                p[a] = 1.0;
                p
            })
            .collect()
    }

    pub fn export_q(&self) -> Params {
        self.q.export()
    }

    /// Loads a (pre-trained) Q-network into both online and target nets.
    pub fn import_q(&mut self, p: &Params) -> Result<(), ParamError> {
        self.q.import(p)?;
        self.target = self.q.clone();
        Ok(())
    }
}

/// Trains for `total_steps` env steps, evaluating greedily on schedule.
pub fn train_dqn(
    agent: &mut Dqn,
    env: &mut VecEnv,
    eval_env: &VecEnv,
    total_steps: u64,
    spec: &EvalSpec,
) -> Vec<EvalResult> {
    let n = env.world.num_states();
    let mut curve = vec![evaluate(
        eval_env,
        &agent.greedy_table(n),
        spec.episodes,
        true,
        spec.seed,
        0,
    )];
    let mut out = StepOut::default();
    let mut steps = 0u64;
    let mut next_eval = spec.every;
    while steps < total_steps {
        agent.step(env, &mut out);
        steps += env.num_envs() as u64;
        if steps >= next_eval {
            curve.push(evaluate(
                eval_env,
                &agent.greedy_table(n),
                spec.episodes,
                true,
                spec.seed ^ steps,
                steps,
            ));
            next_eval += spec.every;
        }
    }
    curve
}
