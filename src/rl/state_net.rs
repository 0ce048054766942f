//! A network over one-hot states, evaluated for *every* state at once.
//!
//! With one-hot input the network is a function of the state only, so one
//! forward pass over all states (a large, efficient gemm) serves every
//! action choice of a rollout, and the backward pass aggregates per-sample
//! output gradients by state first and runs over the distinct states only.
//! Both are exact rewrites of the per-sample computation.

use crate::nn::categorical::{log_softmax, pg_entropy_grad};
use crate::nn::{clip_grad_norm, Activation, Adam, Input, Mat, Mlp, MlpCache, Rng, F};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct StateNet {
    pub mlp: Mlp,
    cache: MlpCache,
    all: Vec<usize>,
    /// Row-wise log-softmax of the outputs (for policy nets).
    pub logp: Mat,
    fresh: bool,
    /// Time spent in forward / backward passes (for `bench learn`).
    pub forward_time: Duration,
    pub backward_time: Duration,
}

impl StateNet {
    pub fn new(
        n_states: usize,
        hidden: &[usize],
        outputs: usize,
        act: Activation,
        out_gain: F,
        rng: &mut Rng,
    ) -> StateNet {
        let mut sizes = vec![n_states];
        sizes.extend_from_slice(hidden);
        sizes.push(outputs);
        StateNet {
            mlp: Mlp::new(&sizes, act, out_gain, rng),
            cache: MlpCache::default(),
            all: (0..n_states).collect(),
            logp: Mat::zeros(0, 0),
            fresh: false,
            forward_time: Duration::ZERO,
            backward_time: Duration::ZERO,
        }
    }

    /// Recomputes outputs for every state (after a weight change).
    pub fn refresh(&mut self) {
        let t = Instant::now();
        self.mlp.forward(Input::OneHot(&self.all), &mut self.cache);
        if self.mlp.outputs() > 1 {
            let out = self.cache.outs.last().expect("forward ran");
            log_softmax(out, &mut self.logp);
        }
        self.fresh = true;
        self.forward_time += t.elapsed();
    }

    fn ensure(&mut self) {
        if !self.fresh {
            self.refresh();
        }
    }

    /// Network outputs for all states (n_states × outputs).
    pub fn outputs(&mut self) -> &Mat {
        self.ensure();
        self.cache.outs.last().expect("forward ran")
    }

    /// Log-probabilities for all states.
    pub fn log_probs(&mut self) -> &Mat {
        self.ensure();
        &self.logp
    }

    /// Action probabilities for every state (policy nets).
    pub fn prob_table(&mut self) -> Vec<[F; 5]> {
        let lp = self.log_probs();
        (0..lp.nrows())
            .map(|s| {
                let mut p = [0.0; 5];
                for (a, v) in p.iter_mut().enumerate() {
                    *v = lp[(s, a)].exp();
                }
                p
            })
            .collect()
    }

    /// Scalar output (value nets) of one state.
    pub fn value(&mut self, s: usize) -> F {
        self.outputs()[(s, 0)]
    }

    /// Backward for per-sample output gradients `dout` (rows match
    /// `states`), aggregated by state; zeroes gradients first.
    pub fn backward(&mut self, states: &[usize], dout: &Mat) {
        self.ensure();
        let t = Instant::now();
        let n = self.all.len();
        let mut slot = vec![usize::MAX; n];
        let mut uniq = Vec::new();
        for &s in states {
            if slot[s] == usize::MAX {
                slot[s] = uniq.len();
                uniq.push(s);
            }
        }
        let mut agg = Mat::zeros(uniq.len(), dout.ncols());
        for (i, &s) in states.iter().enumerate() {
            for j in 0..dout.ncols() {
                agg[(slot[s], j)] += dout[(i, j)];
            }
        }
        let mut sub = Mlp::gather_cache(&self.cache, &uniq);
        self.mlp.zero_grad();
        self.mlp.backward(Input::OneHot(&uniq), &mut sub, &agg);
        self.backward_time += t.elapsed();
    }

    /// Policy-gradient backward for L = mean[−w·log π(a|s) − β H(π(·|s))];
    /// returns (policy loss, mean entropy).
    pub fn policy_gradient(
        &mut self,
        obs: &[usize],
        actions: &[usize],
        weights: &[F],
        beta: F,
    ) -> (F, F) {
        let lp = self.log_probs();
        let logp = Mat::from_fn(obs.len(), 5, |i, j| lp[(obs[i], j)]);
        let mut dlogits = Mat::zeros(obs.len(), 5);
        let out = pg_entropy_grad(&logp, actions, weights, beta, &mut dlogits);
        self.backward(obs, &dlogits);
        out
    }

    /// Value-regression backward for L = mean ½(V(s) − target)²; returns L.
    pub fn value_regression(&mut self, obs: &[usize], targets: &[F]) -> F {
        let n = obs.len() as F;
        let mut dv = Mat::zeros(obs.len(), 1);
        let mut loss = 0.0;
        for (k, (&s, &t)) in obs.iter().zip(targets).enumerate() {
            let v = self.value(s);
            dv[(k, 0)] = (v - t) / n;
            loss += 0.5 * (v - t).powi(2) / n;
        }
        self.backward(obs, &dv);
        loss
    }

    /// Clips (optionally) and applies the gradients; returns the optimiser time.
    pub fn apply(&mut self, opt: &mut Adam, max_grad_norm: Option<F>) -> Duration {
        if let Some(c) = max_grad_norm {
            let mut grads: Vec<&mut Mat> =
                self.mlp.params_mut().into_iter().map(|(_, g)| g).collect();
            clip_grad_norm(&mut grads, c);
        }
        let t = Instant::now();
        opt.step(&mut self.mlp.params_mut());
        self.invalidate();
        t.elapsed()
    }

    /// Marks outputs stale after the weights changed.
    pub fn invalidate(&mut self) {
        self.fresh = false;
    }
}
