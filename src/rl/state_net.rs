//! A network over one-hot states, evaluated state by state on demand.
//!
//! With one-hot input the network is a function of the state only, so a
//! state's activations are computed once per weight version, the first time
//! any rollout step or loss asks for them, and cached. The backward pass
//! sums the per-sample output gradients by state first and runs over the
//! distinct states only. Both are exact rewrites of the per-sample
//! computation; the row kernels ([`crate::nn::rows`]) also skip the zeros a
//! ReLU leaves, which a dense gemm cannot.

use crate::nn::categorical::pg_entropy_grad;
use crate::nn::rows::{axpy_rows, dot_rows};
use crate::nn::{clip_grad_norm, Activation, Adam, Mat, Mlp, Rng, F};
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Work (multiply-adds) below which a pass stays on the calling thread:
/// handing small nets' passes to the pool costs more than it saves, and
/// keeps every node process's pool threads spinning.
const PARALLEL_WORK: usize = 1 << 21;

#[derive(Debug, Clone)]
pub struct StateNet {
    pub mlp: Mlp,
    n_states: usize,
    /// Weight version; a state's cached row is valid when its stamp equals it.
    version: u64,
    stamp: Vec<u64>,
    /// Per state: [h_0 | h_1 | … | outputs | log-softmax of outputs].
    rows: Vec<F>,
    stride: usize,
    /// Row-major copies of the hidden→hidden weights (version `wrows_at`).
    wrows: Vec<Vec<F>>,
    wrows_at: u64,
    /// Full-table matrices for [`Self::log_probs`] (version `tables_at`).
    logp: Mat,
    outs: Mat,
    tables_at: u64,
    /// Time spent in forward / backward passes (for `bench learn`).
    pub forward_time: Duration,
    pub backward_time: Duration,
}

/// Offsets of one state's row: hidden layer l at `hid[l]..hid[l]+width`.
fn layout(mlp: &Mlp) -> (Vec<usize>, usize, usize) {
    let mut hid = Vec::new();
    let mut off = 0;
    for l in &mlp.layers[..mlp.layers.len() - 1] {
        hid.push(off);
        off += l.outputs();
    }
    let out = off;
    (hid, out, out + 2 * mlp.outputs())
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
        let mlp = Mlp::new(&sizes, act, out_gain, rng);
        let (_, _, stride) = layout(&mlp);
        StateNet {
            mlp,
            n_states,
            version: 1,
            stamp: vec![0; n_states],
            rows: vec![0.0; n_states * stride],
            stride,
            wrows: Vec::new(),
            wrows_at: 0,
            logp: Mat::zeros(0, 0),
            outs: Mat::zeros(0, 0),
            tables_at: 0,
            forward_time: Duration::ZERO,
            backward_time: Duration::ZERO,
        }
    }

    fn n_out(&self) -> usize {
        self.mlp.outputs()
    }

    /// Marks every cached row stale after the weights changed.
    pub fn invalidate(&mut self) {
        self.version += 1;
    }

    fn refresh_wrows(&mut self) {
        if self.wrows_at == self.version {
            return;
        }
        let layers = &self.mlp.layers;
        self.wrows
            .resize(layers.len().saturating_sub(2), Vec::new());
        for (l, dst) in self.wrows.iter_mut().enumerate() {
            let lin = &layers[l + 1];
            let (wi, wo) = (lin.inputs(), lin.outputs());
            let src = lin.w.as_slice();
            dst.resize(wi * wo, 0.0);
            for (k, row) in dst.chunks_exact_mut(wo).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = src[k + j * wi];
                }
            }
        }
        self.wrows_at = self.version;
    }

    /// Computes the rows of `states` not cached for this version.
    fn ensure(&mut self, states: &[usize]) {
        let mut missing = Vec::new();
        for &s in states {
            if self.stamp[s] != self.version {
                self.stamp[s] = self.version;
                missing.push(s);
            }
        }
        if missing.is_empty() {
            return;
        }
        let t = Instant::now();
        self.refresh_wrows();
        let stride = self.stride;
        let (mlp, wrows) = (&self.mlp, &self.wrows);
        let row_work: usize = mlp.layers[1..]
            .iter()
            .map(|l| l.inputs() * l.outputs())
            .sum();
        if missing.len() < 8 || missing.len() * row_work < PARALLEL_WORK {
            let mut scratch = Scratch::new(mlp);
            for &s in &missing {
                let row = &mut self.rows[s * stride..(s + 1) * stride];
                forward_row(mlp, wrows, s, row, &mut scratch);
            }
        } else {
            let chunk = missing
                .len()
                .div_ceil(rayon::current_num_threads().clamp(1, 8));
            let done: Vec<Vec<F>> = missing
                .par_chunks(chunk)
                .map(|part| {
                    let mut scratch = Scratch::new(mlp);
                    let mut out = vec![0.0; part.len() * stride];
                    for (&s, row) in part.iter().zip(out.chunks_exact_mut(stride)) {
                        forward_row(mlp, wrows, s, row, &mut scratch);
                    }
                    out
                })
                .collect();
            for (part, out) in missing.chunks(chunk).zip(&done) {
                for (&s, row) in part.iter().zip(out.chunks_exact(stride)) {
                    self.rows[s * stride..(s + 1) * stride].copy_from_slice(row);
                }
            }
        }
        self.forward_time += t.elapsed();
    }

    fn row(&self, s: usize) -> &[F] {
        &self.rows[s * self.stride..(s + 1) * self.stride]
    }

    /// Log-probabilities of state `s` (policy nets; the row must be cached).
    fn logp_row(&self, s: usize) -> &[F] {
        let n = self.n_out();
        &self.row(s)[self.stride - n..]
    }

    /// Action probabilities of each of `states` (policy nets).
    pub fn probs(&mut self, states: &[usize]) -> Vec<[F; 5]> {
        self.ensure(states);
        states
            .iter()
            .map(|&s| {
                let lp = self.logp_row(s);
                std::array::from_fn(|a| lp[a].exp())
            })
            .collect()
    }

    /// Log-probabilities of each of `states` (rows of a matrix).
    pub fn log_probs_of(&mut self, states: &[usize]) -> Mat {
        self.ensure(states);
        let n = self.n_out();
        Mat::from_fn(states.len(), n, |i, j| self.logp_row(states[i])[j])
    }

    /// Action probabilities for every state (policy nets).
    pub fn prob_table(&mut self) -> Vec<[F; 5]> {
        let all: Vec<usize> = (0..self.n_states).collect();
        self.probs(&all)
    }

    /// Scalar outputs (value nets) of each of `states`.
    pub fn values(&mut self, states: &[usize]) -> Vec<F> {
        self.ensure(states);
        let n = self.n_out();
        let at = self.stride - 2 * n;
        states.iter().map(|&s| self.row(s)[at]).collect()
    }

    /// Scalar output (value nets) of one state.
    pub fn value(&mut self, s: usize) -> F {
        self.values(&[s])[0]
    }

    fn tables(&mut self) {
        if self.tables_at == self.version {
            return;
        }
        let all: Vec<usize> = (0..self.n_states).collect();
        self.ensure(&all);
        let n = self.n_out();
        let (at, lp_at) = (self.stride - 2 * n, self.stride - n);
        self.outs = Mat::from_fn(self.n_states, n, |s, j| self.row(s)[at + j]);
        self.logp = Mat::from_fn(self.n_states, n, |s, j| self.row(s)[lp_at + j]);
        self.tables_at = self.version;
    }

    /// Network outputs for all states (n_states × outputs).
    pub fn outputs(&mut self) -> &Mat {
        self.tables();
        &self.outs
    }

    /// Log-probabilities for all states (policy nets).
    pub fn log_probs(&mut self) -> &Mat {
        self.tables();
        &self.logp
    }

    /// Backward for per-sample output gradients `dout` (rows match
    /// `states`), summed by state; zeroes the gradients first.
    pub fn backward(&mut self, states: &[usize], dout: &Mat) {
        self.ensure(states);
        self.refresh_wrows();
        let t = Instant::now();
        let n_out = self.n_out();
        let mut slot = vec![u32::MAX; self.n_states];
        let mut uniq = Vec::new();
        for &s in states {
            if slot[s] == u32::MAX {
                slot[s] = uniq.len() as u32;
                uniq.push(s);
            }
        }
        // Row-major per distinct state.
        let mut g = vec![0.0; uniq.len() * n_out];
        for (i, &s) in states.iter().enumerate() {
            let at = slot[s] as usize * n_out;
            for j in 0..n_out {
                g[at + j] += dout[(i, j)];
            }
        }
        self.mlp.zero_grad();
        backward_rows(
            &mut self.mlp,
            &self.wrows,
            &self.rows,
            self.stride,
            &uniq,
            g,
        );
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
        let logp = self.log_probs_of(obs);
        let mut dlogits = Mat::zeros(obs.len(), 5);
        let out = pg_entropy_grad(&logp, actions, weights, beta, &mut dlogits);
        self.backward(obs, &dlogits);
        out
    }

    /// Value-regression backward for L = mean ½(V(s) − target)²; returns L.
    pub fn value_regression(&mut self, obs: &[usize], targets: &[F]) -> F {
        let n = obs.len() as F;
        let v = self.values(obs);
        let mut dv = Mat::zeros(obs.len(), 1);
        let mut loss = 0.0;
        for (k, (&v, &t)) in v.iter().zip(targets).enumerate() {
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
}

/// Reused buffers of one pass's forward rows, and the row layout
/// (hidden-layer offsets, output offset), computed once per pass.
struct Scratch {
    idx: Vec<u32>,
    val: Vec<F>,
    layout: (Vec<usize>, usize),
}

impl Scratch {
    fn new(mlp: &Mlp) -> Scratch {
        let (hid, out_at, _) = layout(mlp);
        Scratch {
            idx: Vec::new(),
            val: Vec::new(),
            layout: (hid, out_at),
        }
    }
}

fn activate(act: Activation, h: &mut [F]) {
    match act {
        Activation::Relu => h.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::Tanh => h.iter_mut().for_each(|v| *v = v.tanh()),
    }
}

/// The nonzero entries of `h` (the only inputs that contribute). Branch
/// free: whether a ReLU output is zero is a coin flip to the predictor.
fn nonzeros(h: &[F], idx: &mut Vec<u32>, val: &mut Vec<F>) {
    idx.resize(h.len(), 0);
    val.resize(h.len(), 0.0);
    let mut n = 0;
    for (k, &v) in h.iter().enumerate() {
        idx[n] = k as u32;
        val[n] = v;
        n += usize::from(v != 0.0);
    }
    idx.truncate(n);
    val.truncate(n);
}

/// One state's activations, outputs and log-softmax into `row`.
fn forward_row(mlp: &Mlp, wrows: &[Vec<F>], s: usize, row: &mut [F], sc: &mut Scratch) {
    let (hid, out_at) = (&sc.layout.0, sc.layout.1);
    let layers = &mlp.layers;
    let last = layers.len() - 1;
    let n_out = mlp.outputs();
    // Layer 0: a gather of the state's row of W0 (column-major, strided).
    let first = &layers[0];
    let n_in = first.inputs();
    let (w0, b0) = (first.w.as_slice(), first.b.as_slice());
    let width0 = first.outputs();
    let dst0 = if last == 0 { out_at } else { hid[0] };
    for (k, v) in row[dst0..dst0 + width0].iter_mut().enumerate() {
        *v = w0[s + k * n_in] + b0[k];
    }
    if last > 0 {
        activate(mlp.act, &mut row[dst0..dst0 + width0]);
    }
    // Hidden → hidden: z = b + Σ_{h_k ≠ 0} h_k W[k, :].
    for l in 1..last {
        let lin = &layers[l];
        let (wi, wo) = (lin.inputs(), lin.outputs());
        let (prev, cur) = row.split_at_mut(hid[l]);
        let h = &prev[hid[l - 1]..hid[l - 1] + wi];
        nonzeros(h, &mut sc.idx, &mut sc.val);
        let z = &mut cur[..wo];
        z.copy_from_slice(lin.b.as_slice());
        axpy_rows(&sc.idx, &sc.val, &wrows[l - 1], wo, z);
        activate(mlp.act, z);
    }
    // Output layer: one dot product per (few) output.
    if last > 0 {
        let lin = &layers[last];
        let wi = lin.inputs();
        let (prev, cur) = row.split_at_mut(out_at);
        let h = &prev[hid[last - 1]..hid[last - 1] + wi];
        // Column j of the column-major W is row j of Wᵀ.
        sc.idx.clear();
        sc.idx.extend(0..n_out as u32);
        dot_rows(&sc.idx, lin.w.as_slice(), wi, h, &mut cur[..n_out]);
        for (o, &b) in cur[..n_out].iter_mut().zip(lin.b.as_slice()) {
            *o += b;
        }
    }
    let (outs, logp) = row[out_at..].split_at_mut(n_out);
    if n_out > 1 {
        let m = outs.iter().copied().fold(F::NEG_INFINITY, F::max);
        let lse = outs.iter().map(|v| (v - m).exp()).sum::<F>().ln() + m;
        for (l, &o) in logp.iter_mut().zip(outs.iter()) {
            *l = o - lse;
        }
    } else {
        logp.copy_from_slice(outs);
    }
}

/// f'(z) written through h = f(z).
fn act_grad(act: Activation, h: F) -> F {
    match act {
        Activation::Relu => {
            if h > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        Activation::Tanh => 1.0 - h * h,
    }
}

/// Accumulates parameter gradients for output gradients `g` (row-major,
/// one row per state of `uniq`), reading the cached activations.
fn backward_rows(
    mlp: &mut Mlp,
    wrows: &[Vec<F>],
    rows: &[F],
    stride: usize,
    uniq: &[usize],
    g: Vec<F>,
) {
    let (hid, _, _) = layout(mlp);
    let act = mlp.act;
    let last = mlp.layers.len() - 1;
    let m = uniq.len();
    let row: Vec<&[F]> = uniq
        .iter()
        .map(|&s| &rows[s * stride..(s + 1) * stride])
        .collect();
    let n_out = mlp.outputs();
    // dz: gradient w.r.t. the pre-activation of the layer being processed.
    let mut dz = g;
    let mut width = n_out;
    for l in (0..=last).rev() {
        let lin = &mut mlp.layers[l];
        let (wi, wo) = (lin.inputs(), lin.outputs());
        debug_assert_eq!(wo, width);
        for d in dz.chunks_exact(wo) {
            for (gb, &v) in lin.gb.as_mut_slice().iter_mut().zip(d) {
                *gb += v;
            }
        }
        if l == 0 {
            // One-hot input: gW0[s, :] += dz_s. Column by column, so the
            // column written and the dz lines read both stay in L1.
            let gw = lin.gw.as_mut_slice();
            for (k, col) in gw.chunks_exact_mut(wi).enumerate() {
                for (i, &s) in uniq.iter().enumerate() {
                    col[s] += dz[i * wo + k];
                }
            }
            break;
        }
        let h_at = hid[l - 1];
        let hs: Vec<&[F]> = row.iter().map(|r| &r[h_at..h_at + wi]).collect();
        let h = |i: usize| hs[i];
        if l == last {
            // Few outputs: plain loops.
            let gw = lin.gw.as_mut_slice();
            for i in 0..m {
                let (hi, d) = (h(i), &dz[i * wo..(i + 1) * wo]);
                for (j, &dj) in d.iter().enumerate() {
                    if dj != 0.0 {
                        for (g, &x) in gw[j * wi..(j + 1) * wi].iter_mut().zip(hi) {
                            *g += dj * x;
                        }
                    }
                }
            }
            let w = lin.w.as_slice();
            let mut next = vec![0.0; m * wi];
            for i in 0..m {
                let (hi, d) = (h(i), &dz[i * wo..(i + 1) * wo]);
                let dst = &mut next[i * wi..(i + 1) * wi];
                for (j, &dj) in d.iter().enumerate() {
                    for (o, &x) in dst.iter_mut().zip(&w[j * wi..(j + 1) * wi]) {
                        *o += dj * x;
                    }
                }
                for (o, &x) in dst.iter_mut().zip(hi) {
                    *o *= act_grad(act, x);
                }
            }
            dz = next;
            width = wi;
            continue;
        }
        // Hidden → hidden, both halves on the pool.
        let wr = &wrows[l - 1];
        let dzr = &dz;
        let gw = lin.gw.as_mut_slice();
        let next = if m * wi * wo >= PARALLEL_WORK {
            rayon::join(
                || weight_grad(wi, wo, &hs, dzr, gw, true),
                || input_grad(wi, wo, act, &hs, wr, dzr, true),
            )
            .1
        } else {
            weight_grad(wi, wo, &hs, dzr, gw, false);
            input_grad(wi, wo, act, &hs, wr, dzr, false)
        };
        dz = next;
        width = wi;
    }
}

/// gW[:, j] += Σ_i dz_i[j] h_i over the samples with dz_i[j] ≠ 0, straight
/// into the column-major gradient (`gw`, wi × wo): each output column is
/// one contiguous accumulator.
fn weight_grad(wi: usize, wo: usize, hs: &[&[F]], dz: &[F], gw: &mut [F], parallel: bool) {
    let m = hs.len();
    let mut h = Vec::with_capacity(m * wi);
    for r in hs {
        h.extend_from_slice(r);
    }
    // Columns of dz as (sample, value) lists, built branch free: each
    // column has one spare slot that absorbs the writes of zero entries.
    let mut start = vec![0usize; wo + 1];
    for d in dz.chunks_exact(wo) {
        for (c, &v) in start[1..].iter_mut().zip(d) {
            *c += usize::from(v != 0.0);
        }
    }
    for j in 0..wo {
        start[j + 1] += start[j] + 1;
    }
    let mut fill = start.clone();
    let mut who = vec![0u32; start[wo]];
    let mut val = vec![0.0; start[wo]];
    for (i, d) in dz.chunks_exact(wo).enumerate() {
        for (f, &v) in fill[..wo].iter_mut().zip(d) {
            who[*f] = i as u32;
            val[*f] = v;
            *f += usize::from(v != 0.0);
        }
    }
    let per = wo.div_ceil(8).max(1);
    let block = |(c, block): (usize, &mut [F])| {
        for (dj, acc) in block.chunks_exact_mut(wi).enumerate() {
            let j = c * per + dj;
            let (a, b) = (start[j], fill[j]);
            axpy_rows(&who[a..b], &val[a..b], &h, wi, acc);
        }
    };
    if parallel {
        gw.par_chunks_mut(wi * per).enumerate().for_each(block);
    } else {
        gw.chunks_mut(wi * per).enumerate().for_each(block);
    }
}

/// dz_prev_i[k] = f'(h_i[k]) · (W[k, :] · dz_i), only where f' ≠ 0.
fn input_grad(
    wi: usize,
    wo: usize,
    act: Activation,
    hs: &[&[F]],
    wr: &[F],
    dz: &[F],
    parallel: bool,
) -> Vec<F> {
    let m = hs.len();
    let mut next = vec![0.0; m * wi];
    let per = m.div_ceil(8).max(1);
    let block = |(c, block): (usize, &mut [F])| {
        let mut ks = vec![0u32; wi];
        let mut d = vec![0.0; wi];
        for (di, dst) in block.chunks_exact_mut(wi).enumerate() {
            let i = c * per + di;
            let hi = hs[i];
            let mut n = 0;
            for (k, &h) in hi.iter().enumerate() {
                ks[n] = k as u32;
                n += usize::from(act_grad(act, h) != 0.0);
            }
            dot_rows(&ks[..n], wr, wo, &dz[i * wo..(i + 1) * wo], &mut d[..n]);
            for (&k, &v) in ks[..n].iter().zip(&d[..n]) {
                dst[k as usize] = v * act_grad(act, hi[k as usize]);
            }
        }
    };
    if parallel {
        next.par_chunks_mut(per * wi).enumerate().for_each(block);
    } else {
        next.chunks_mut(per * wi).enumerate().for_each(block);
    }
    next
}
