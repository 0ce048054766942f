//! A network over one-hot states, evaluated state by state on demand.
//!
//! With one-hot input the network is a function of the state only, so a
//! state's activations are computed once per weight version, the first time
//! any rollout step or loss asks for them, and cached. The backward pass
//! sums the per-sample output gradients by state first and runs over the
//! distinct states only. Both are exact rewrites of the per-sample
//! computation; the row kernels ([`crate::nn::rows`]) also skip the zeros a
//! ReLU leaves, which a dense gemm cannot.

use crate::gridworld::NUM_ACTIONS;
use crate::nn::categorical::pg_entropy_grad_by;
use crate::nn::rows::{axpy_rows, dot_rows};
use crate::nn::{
    clip_grad_norm, Activation, Adam, Linear, Mat, Mlp, ParamError, Params, Rng, Shapes, F,
};
use std::time::{Duration, Instant};

/// Whether a pass of `work` multiply-adds is worth splitting over the
/// cores. Inside the pool a join is cheap (a few µs), so two 256×256 rows
/// already are; from outside it (node threads) a join wakes the pool and
/// keeps its threads spinning, and only big passes pay for that.
fn worth_splitting(work: usize) -> bool {
    if crate::nn::in_pool() {
        work >= 1 << 17
    } else {
        work >= 1 << 21
    }
}

#[derive(Debug, Clone)]
pub struct StateNet {
    /// The weights, in the layout the row kernels read: the first layer and
    /// the hidden ones hold Wᵀ (so one state's, or one input's, weights are
    /// a contiguous row), the output layer holds W as [`Mlp`] does (one
    /// output's weights contiguous). Gradients share the layout; Adam is
    /// elementwise, so it does not care. [`Self::to_mlp`] converts.
    net: Mlp,
    n_states: usize,
    /// Weight version; a state's cached row is valid when its stamp equals it.
    version: u64,
    stamp: Vec<u64>,
    /// Per state: [h_0 | h_1 | … | outputs | log-softmax | softmax].
    rows: Vec<F>,
    stride: usize,
    /// Full-table matrices for [`Self::log_probs`] (version `tables_at`).
    logp: Mat,
    outs: Mat,
    tables_at: u64,
    /// Whether every gradient is known to be zero (after `apply`).
    grads_clear: bool,
    /// Reused buffer of the rows another thread computes.
    spare: Vec<F>,
    /// Reused per-layer gradient buffers of the backward pass.
    bufs: [Vec<F>; 2],
    /// Time spent in forward / backward passes (for `bench learn`).
    pub forward_time: Duration,
    pub backward_time: Duration,
}

/// The fields after a state's hidden activations, in row order (see
/// [`StateNet::rows`]).
#[derive(Clone, Copy)]
enum Tail {
    Outputs = 0,
    LogProbs = 1,
    Probs = 2,
}

/// Whether layer `l` of `n` is stored transposed (see [`StateNet::net`]).
fn transposed(l: usize, n: usize) -> bool {
    l == 0 || l + 1 < n
}

/// Layer sizes (inputs, outputs), whatever the storage.
fn dims(l: &Linear, transposed: bool) -> (usize, usize) {
    if transposed {
        (l.w.ncols(), l.w.nrows())
    } else {
        (l.w.nrows(), l.w.ncols())
    }
}

/// Offsets of one state's row: hidden layer l at `hid[l]..hid[l]+width`.
/// (`net` in storage layout.)
fn layout(net: &Mlp) -> (Vec<usize>, usize, usize) {
    let n = net.layers.len();
    let mut hid = Vec::new();
    let mut off = 0;
    for (l, lin) in net.layers[..n - 1].iter().enumerate() {
        hid.push(off);
        off += dims(lin, transposed(l, n)).1;
    }
    let out = off;
    (hid, out, out + 3 * out_dim(net))
}

/// Number of outputs of a storage-layout net.
fn out_dim(net: &Mlp) -> usize {
    let n = net.layers.len();
    dims(&net.layers[n - 1], transposed(n - 1, n)).1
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
        let net = convert(&Mlp::new(&sizes, act, out_gain, rng));
        let (_, _, stride) = layout(&net);
        StateNet {
            net,
            n_states,
            version: 1,
            stamp: vec![0; n_states],
            rows: vec![0.0; n_states * stride],
            stride,
            logp: Mat::zeros(0, 0),
            outs: Mat::zeros(0, 0),
            tables_at: 0,
            grads_clear: true,
            spare: Vec::new(),
            bufs: [Vec::new(), Vec::new()],
            forward_time: Duration::ZERO,
            backward_time: Duration::ZERO,
        }
    }

    fn n_out(&self) -> usize {
        out_dim(&self.net)
    }

    /// The network in [`Mlp`]'s layout (weights and gradients).
    pub fn to_mlp(&self) -> Mlp {
        convert(&self.net)
    }

    /// Takes the weights of `mlp` (same sizes); stale rows are dropped.
    pub fn load_mlp(&mut self, mlp: &Mlp) -> Result<(), ParamError> {
        self.import(&mlp.export())
    }

    /// Shapes in [`Mlp`]'s layout and tensor order (the wire format).
    fn wire_shapes(&self) -> Shapes {
        let n = self.net.layers.len();
        let mut v = Vec::new();
        for (l, lin) in self.net.layers.iter().enumerate() {
            v.push(dims(lin, transposed(l, n)));
            v.push(lin.b.shape());
        }
        Shapes(v)
    }

    /// Weights in [`Mlp`]'s layout and tensor order (the wire format).
    pub fn export(&self) -> Params {
        let n = self.net.layers.len();
        let shapes = self.wire_shapes();
        let mut data = vec![0.0; shapes.len()];
        let mut off = 0;
        for (l, lin) in self.net.layers.iter().enumerate() {
            let (w, b) = (lin.w.as_slice(), lin.b.as_slice());
            let dst = &mut data[off..off + w.len()];
            if transposed(l, n) {
                // Stored out × in; the wire holds in × out (column-major).
                transpose_into(w, lin.w.nrows(), lin.w.ncols(), dst);
            } else {
                dst.copy_from_slice(w);
            }
            off += w.len();
            data[off..off + b.len()].copy_from_slice(b);
            off += b.len();
        }
        Params { shapes, data }
    }

    /// Loads [`Self::export`]-layout weights; the shapes must match exactly.
    pub fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        p.check_shapes(&self.wire_shapes())?;
        let n = self.net.layers.len();
        let mut off = 0;
        for (l, lin) in self.net.layers.iter_mut().enumerate() {
            let (r, c) = lin.w.shape();
            let src = &p.data[off..off + r * c];
            if transposed(l, n) {
                // The wire's in × out is c × r here.
                transpose_into(src, c, r, lin.w.as_mut_slice());
            } else {
                lin.w.as_mut_slice().copy_from_slice(src);
            }
            off += r * c;
            let nb = lin.b.len();
            lin.b.as_mut_slice().copy_from_slice(&p.data[off..off + nb]);
            off += nb;
        }
        self.invalidate();
        Ok(())
    }

    /// Number of weight and bias tensors.
    pub fn num_tensors(&self) -> usize {
        2 * self.net.layers.len()
    }

    /// (value, grad) pairs in the storage layout, for an optimiser.
    pub fn params_mut(&mut self) -> Vec<(&mut Mat, &mut Mat)> {
        self.grads_clear = false;
        self.net.params_mut()
    }

    /// Marks every cached row stale after the weights changed.
    pub fn invalidate(&mut self) {
        self.version += 1;
    }

    /// Computes (and caches) the rows of `states` ahead of their use.
    pub fn prefetch(&mut self, states: &[usize]) {
        self.ensure(states);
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
        let stride = self.stride;
        let mlp = &self.net;
        let row_work: usize = mlp.layers[1..].iter().map(|l| l.w.len()).sum();
        if missing.len() < 2 || !worth_splitting(missing.len() * row_work) {
            let mut scratch = Scratch::new(mlp);
            for &s in &missing {
                let row = &mut self.rows[s * stride..(s + 1) * stride];
                forward_row(mlp, s, row, &mut scratch);
            }
        } else {
            // This thread fills the first half in place, another the second
            // into a buffer copied in after.
            let (mine, theirs) = missing.split_at(missing.len() / 2);
            let rows = &mut self.rows;
            let mut buf = std::mem::take(&mut self.spare);
            buf.resize(theirs.len() * stride, 0.0);
            rayon::join(
                || {
                    let mut scratch = Scratch::new(mlp);
                    for &s in mine {
                        let row = &mut rows[s * stride..(s + 1) * stride];
                        forward_row(mlp, s, row, &mut scratch);
                    }
                },
                || {
                    let mut scratch = Scratch::new(mlp);
                    for (&s, row) in theirs.iter().zip(buf.chunks_exact_mut(stride)) {
                        forward_row(mlp, s, row, &mut scratch);
                    }
                },
            );
            for (&s, row) in theirs.iter().zip(buf.chunks_exact(stride)) {
                self.rows[s * stride..(s + 1) * stride].copy_from_slice(row);
            }
            self.spare = buf;
        }
        self.forward_time += t.elapsed();
    }

    fn row(&self, s: usize) -> &[F] {
        &self.rows[s * self.stride..(s + 1) * self.stride]
    }

    /// One field of state `s`'s cached row tail (the row must be cached).
    fn tail(&self, s: usize, field: Tail) -> &[F] {
        let n = self.n_out();
        let at = self.stride - (3 - field as usize) * n;
        &self.row(s)[at..at + n]
    }

    /// Action probabilities of each of `states` (policy nets).
    pub fn probs(&mut self, states: &[usize]) -> Vec<[F; NUM_ACTIONS]> {
        self.ensure(states);
        states
            .iter()
            .map(|&s| {
                let p = self.tail(s, Tail::Probs);
                std::array::from_fn(|a| p[a])
            })
            .collect()
    }

    /// Log-probabilities of each of `states` (rows of a matrix).
    pub fn log_probs_of(&mut self, states: &[usize]) -> Mat {
        self.ensure(states);
        let n = self.n_out();
        Mat::from_fn(states.len(), n, |i, j| {
            self.tail(states[i], Tail::LogProbs)[j]
        })
    }

    /// Action probabilities for every state (policy nets).
    pub fn prob_table(&mut self) -> Vec<[F; NUM_ACTIONS]> {
        let all: Vec<usize> = (0..self.n_states).collect();
        self.probs(&all)
    }

    /// Raw network outputs of each of `states` (rows of a matrix).
    pub fn outputs_of(&mut self, states: &[usize]) -> Mat {
        self.ensure(states);
        let n = self.n_out();
        Mat::from_fn(states.len(), n, |i, j| {
            self.tail(states[i], Tail::Outputs)[j]
        })
    }

    /// Scalar outputs (value nets) of each of `states`.
    pub fn values(&mut self, states: &[usize]) -> Vec<F> {
        self.ensure(states);
        states
            .iter()
            .map(|&s| self.tail(s, Tail::Outputs)[0])
            .collect()
    }

    fn tables(&mut self) {
        if self.tables_at == self.version {
            return;
        }
        let all: Vec<usize> = (0..self.n_states).collect();
        self.ensure(&all);
        let n = self.n_out();
        self.outs = Mat::from_fn(self.n_states, n, |s, j| self.tail(s, Tail::Outputs)[j]);
        self.logp = Mat::from_fn(self.n_states, n, |s, j| self.tail(s, Tail::LogProbs)[j]);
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
        let g = &mut self.bufs[0];
        g.clear();
        g.resize(uniq.len() * n_out, 0.0);
        for (i, &s) in states.iter().enumerate() {
            let at = slot[s] as usize * n_out;
            for j in 0..n_out {
                g[at + j] += dout[(i, j)];
            }
        }
        if !self.grads_clear {
            self.net.zero_grad();
        }
        self.grads_clear = false;
        backward_rows(
            &mut self.net,
            &self.rows,
            self.stride,
            &uniq,
            &mut self.bufs,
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
        // Straight from each state's cached log-softmax and softmax.
        self.ensure(obs);
        let mut dlogits = Mat::zeros(0, 0);
        let out = pg_entropy_grad_by(
            obs.len(),
            self.n_out(),
            actions,
            weights,
            beta,
            &mut dlogits,
            |i, lp, p| {
                lp.copy_from_slice(self.tail(obs[i], Tail::LogProbs));
                p.copy_from_slice(self.tail(obs[i], Tail::Probs));
            },
        );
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
                self.net.params_mut().into_iter().map(|(_, g)| g).collect();
            clip_grad_norm(&mut grads, c);
        }
        let t = Instant::now();
        opt.step_and_clear(&mut self.net.params_mut());
        self.grads_clear = true;
        self.invalidate();
        t.elapsed()
    }
}

/// `dst` (cols × rows, column-major) = transpose of `src` (rows × cols,
/// column-major), in blocks that keep both sides' lines in cache.
fn transpose_into(src: &[F], rows: usize, cols: usize, dst: &mut [F]) {
    // 32 × 32 blocks, each destination row written contiguously; measured
    // 1.9× (835 × 256) to 2.2× (256 × 256) faster than 16 × 16 blocks with
    // checked indexing, which cost ~0.15 ms of every pipeline update.
    const B: usize = 32;
    assert!(src.len() == rows * cols && dst.len() == rows * cols);
    for c0 in (0..cols).step_by(B) {
        let ce = (c0 + B).min(cols);
        for r0 in (0..rows).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                let row = &mut dst[r * cols + c0..r * cols + ce];
                for (k, d) in row.iter_mut().enumerate() {
                    // SAFETY: r < rows and c0 + k < cols, so the index is
                    // below rows · cols = src.len() (asserted above).
                    *d = unsafe { *src.get_unchecked(r + (c0 + k) * rows) };
                }
            }
        }
    }
}

/// Transposes the weights (and gradients) of the layers stored transposed:
/// Mlp layout ↔ storage layout (the map is its own inverse).
fn convert(mlp: &Mlp) -> Mlp {
    let n = mlp.layers.len();
    let mut out = mlp.clone();
    for (l, lin) in out.layers.iter_mut().enumerate() {
        if transposed(l, n) {
            lin.w = lin.w.transpose();
            lin.gw = lin.gw.transpose();
        }
    }
    out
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
fn forward_row(mlp: &Mlp, s: usize, row: &mut [F], sc: &mut Scratch) {
    let (hid, out_at) = (&sc.layout.0, sc.layout.1);
    let layers = &mlp.layers;
    let last = layers.len() - 1;
    let n_out = out_dim(mlp);
    // Layer 0: the state's (contiguous) row of W0, plus the bias.
    let first = &layers[0];
    let (_, width0) = dims(first, true);
    let (w0, b0) = (first.w.as_slice(), first.b.as_slice());
    let dst0 = if last == 0 { out_at } else { hid[0] };
    let w0s = &w0[s * width0..(s + 1) * width0];
    for ((v, &w), &b) in row[dst0..dst0 + width0].iter_mut().zip(w0s).zip(b0) {
        *v = w + b;
    }
    if last > 0 {
        activate(mlp.act, &mut row[dst0..dst0 + width0]);
    }
    // Hidden → hidden: z = b + Σ_{h_k ≠ 0} h_k W[k, :].
    for l in 1..last {
        let lin = &layers[l];
        let (wi, wo) = dims(lin, true);
        let (prev, cur) = row.split_at_mut(hid[l]);
        let h = &prev[hid[l - 1]..hid[l - 1] + wi];
        nonzeros(h, &mut sc.idx, &mut sc.val);
        let z = &mut cur[..wo];
        z.copy_from_slice(lin.b.as_slice());
        axpy_rows(&sc.idx, &sc.val, lin.w.as_slice(), wo, z);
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
    let (outs, rest) = row[out_at..].split_at_mut(n_out);
    let (logp, probs) = rest.split_at_mut(n_out);
    if n_out > 1 {
        let m = outs.iter().copied().fold(F::NEG_INFINITY, F::max);
        let lse = outs.iter().map(|v| (v - m).exp()).sum::<F>().ln() + m;
        for (l, &o) in logp.iter_mut().zip(outs.iter()) {
            *l = o - lse;
        }
        // Once per state here, not once per env step in the rollout.
        for (p, &l) in probs.iter_mut().zip(logp.iter()) {
            *p = l.exp();
        }
    } else {
        logp.copy_from_slice(outs);
        probs.copy_from_slice(outs);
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

/// Accumulates parameter gradients for output gradients `bufs[0]`
/// (row-major, one row per state of `uniq`), reading the cached
/// activations; `bufs` are the layers' gradient buffers, reused (every
/// consumer overwrites what it reads).
fn backward_rows(net: &mut Mlp, rows: &[F], stride: usize, uniq: &[usize], bufs: &mut [Vec<F>; 2]) {
    let (hid, _, _) = layout(net);
    let act = net.act;
    let n = net.layers.len();
    let last = n - 1;
    let m = uniq.len();
    let row: Vec<&[F]> = uniq
        .iter()
        .map(|&s| &rows[s * stride..(s + 1) * stride])
        .collect();
    let every: Vec<u32> = (0..m as u32).collect();
    let ones = vec![1.0; m];
    for l in (0..=last).rev() {
        // dz: gradient w.r.t. the pre-activation of the layer being
        // processed; next: the layer below's, filled here.
        let (cur, below) = bufs.split_at_mut(1);
        let (dz, next) = (&cur[0], &mut below[0]);
        let lin = &mut net.layers[l];
        let (wi, wo) = dims(lin, transposed(l, n));
        debug_assert_eq!(dz.len(), m * wo);
        // gb += Σ_i dz_i (in sample order, as a plain sum would).
        axpy_rows(&every, &ones, dz, wo, lin.gb.as_mut_slice());
        if l == 0 {
            // One-hot input: gW0[s, :] += dz_s, a contiguous row.
            let gw = lin.gw.as_mut_slice();
            for (&s, d) in uniq.iter().zip(dz.chunks_exact(wo)) {
                for (g, &v) in gw[s * wo..(s + 1) * wo].iter_mut().zip(d) {
                    *g += v;
                }
            }
            break;
        }
        let h_at = hid[l - 1];
        let hs: Vec<&[F]> = row.iter().map(|r| &r[h_at..h_at + wi]).collect();
        if l == last {
            // Few outputs, W stored as in Mlp (output j's weights
            // contiguous): the weight and the input gradient, one core each,
            // both on the row kernels.
            let (w, gw) = (lin.w.as_slice(), lin.gw.as_mut_slice());
            next.resize(m * wi, 0.0);
            let dzr = dz;
            // gW[j, :] += Σ_i dz_ij h_i, reading each h_i in the row cache
            // (a strided view: state s's h at s·stride + h_at).
            let mut weights = || {
                let (mut idx, mut val) = (Vec::with_capacity(m), Vec::with_capacity(m));
                for (j, acc) in gw.chunks_exact_mut(wi).enumerate() {
                    idx.clear();
                    val.clear();
                    for (&s, d) in uniq.iter().zip(dzr.chunks_exact(wo)) {
                        if d[j] != 0.0 {
                            idx.push(s as u32);
                            val.push(d[j]);
                        }
                    }
                    axpy_rows(&idx, &val, &rows[h_at..], stride, acc);
                }
            };
            // dz_prev_i = f'(h_i) ⊙ Σ_j dz_ij W[j, :].
            let mut inputs = || {
                let outs: Vec<u32> = (0..wo as u32).collect();
                let samples = hs.iter().zip(dzr.chunks_exact(wo));
                for ((hi, d), dst) in samples.zip(next.chunks_exact_mut(wi)) {
                    dst.fill(0.0);
                    axpy_rows(&outs, d, w, wi, dst);
                    for (o, &x) in dst.iter_mut().zip(*hi) {
                        *o *= act_grad(act, x);
                    }
                }
            };
            if worth_splitting(2 * m * wi * wo) {
                rayon::join(&mut weights, &mut inputs);
            } else {
                weights();
                inputs();
            }
            bufs.swap(0, 1);
            continue;
        }
        // Hidden → hidden (Wᵀ stored: input k's weights contiguous). Four
        // quarters: the weight gradient's rows k and the input gradient's
        // samples, each in halves, so both cores get equal work.
        let (w, gw) = (lin.w.as_slice(), lin.gw.as_mut_slice());
        next.resize(m * wi, 0.0);
        if worth_splitting(m * wi * wo) {
            let (kh, ih) = (wi / 2, m / 2);
            let (gw_lo, gw_hi) = gw.split_at_mut(kh * wo);
            let (n_lo, n_hi) = next.split_at_mut(ih * wi);
            let (dz_lo, dz_hi) = dz.split_at(ih * wo);
            let (h_lo, h_hi) = hs.split_at(ih);
            rayon::join(
                || {
                    rayon::join(
                        || weight_grad(0, wo, &hs, dz, gw_lo),
                        || input_grad(wo, act, h_lo, w, dz_lo, n_lo),
                    )
                },
                || {
                    rayon::join(
                        || weight_grad(kh, wo, &hs, dz, gw_hi),
                        || input_grad(wo, act, h_hi, w, dz_hi, n_hi),
                    )
                },
            );
        } else {
            weight_grad(0, wo, &hs, dz, gw);
            input_grad(wo, act, &hs, w, dz, next);
        }
        bufs.swap(0, 1);
    }
}

/// gWᵀ[k, :] += Σ_i h_i[k] dz_i over the samples with h_i[k] ≠ 0, for the
/// rows k0.. of `gw` (input k's row contiguous), straight into the stored
/// gradient: each row is one accumulator.
fn weight_grad(k0: usize, wo: usize, hs: &[&[F]], dz: &[F], gw: &mut [F]) {
    let nk = gw.len() / wo;
    // Inputs' (sample, value) lists, built branch free: each list has one
    // spare slot that absorbs the writes of zero entries.
    let mut start = vec![0usize; nk + 1];
    for h in hs {
        for (c, &v) in start[1..].iter_mut().zip(&h[k0..k0 + nk]) {
            *c += usize::from(v != 0.0);
        }
    }
    for k in 0..nk {
        start[k + 1] += start[k] + 1;
    }
    let mut fill = start.clone();
    let mut who = vec![0u32; start[nk]];
    let mut val = vec![0.0; start[nk]];
    for (i, h) in hs.iter().enumerate() {
        for (f, &v) in fill[..nk].iter_mut().zip(&h[k0..k0 + nk]) {
            who[*f] = i as u32;
            val[*f] = v;
            *f += usize::from(v != 0.0);
        }
    }
    for (k, acc) in gw.chunks_exact_mut(wo).enumerate() {
        let (a, b) = (start[k], fill[k]);
        axpy_rows(&who[a..b], &val[a..b], dz, wo, acc);
    }
}

/// dz_prev_i[k] = f'(h_i[k]) · (W[k, :] · dz_i), only where f' ≠ 0 (`w`:
/// input k's weights contiguous), into `next` (a row per sample, all of it
/// written).
fn input_grad(wo: usize, act: Activation, hs: &[&[F]], w: &[F], dz: &[F], next: &mut [F]) {
    let wi = hs.first().map_or(0, |h| h.len());
    let mut ks = vec![0u32; wi];
    let mut d = vec![0.0; wi];
    for ((hi, dst), dzi) in hs
        .iter()
        .zip(next.chunks_exact_mut(wi.max(1)))
        .zip(dz.chunks_exact(wo))
    {
        let mut n = 0;
        for (k, &h) in hi.iter().enumerate() {
            ks[n] = k as u32;
            n += usize::from(act_grad(act, h) != 0.0);
        }
        dot_rows(&ks[..n], w, wo, dzi, &mut d[..n]);
        dst.fill(0.0);
        for (&k, &v) in ks[..n].iter().zip(&d[..n]) {
            dst[k as usize] = v * act_grad(act, hi[k as usize]);
        }
    }
}
