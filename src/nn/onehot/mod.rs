//! The one-hot MLP every gridworld learner uses: a network over one-hot
//! states, evaluated state by state on demand.
//!
//! With one-hot input the network is a function of the state only, so a
//! state's activations are computed once per weight version ([`cache`]),
//! the first time a rollout step or a loss asks for them. The backward
//! pass sums the per-sample output gradients by state first and runs over
//! the distinct states only ([`kernels`]). Both are exact rewrites of the
//! per-sample computation ([`crate::nn::Mlp`] on one-hot input, checked
//! against finite differences, is the reference the tests compare with);
//! the row kernels also skip the zeros a ReLU leaves, which a dense gemm
//! cannot. Weights are stored in the kernels' layout ([`layout`]), which
//! is also how they travel to env workers ([`crate::nn::Layout::Rows`]);
//! checkpoints and experiments take them in [`Mlp`]'s.
//!
//! No method hands out the weights mutably without marking the cache
//! stale: [`OneHotNet::step`], [`OneHotNet::import`] and
//! [`OneHotNet::update_weights`] all do.
//!
//! Threads: a pass big enough is split over two cores with `rayon::join`.
//! Called from inside the rayon pool a split pays from 1.5·10⁵ multiply-adds;
//! from any other thread (a node's own thread) only from ~2·10⁶, since
//! there a join wakes the pool; inside [`crate::nn::serially`] (an env
//! worker's rollout) never. Results are bit-identical either way.

pub mod cache;
pub mod kernels;
pub mod layout;
pub mod transpose;

use crate::nn::{
    clip_grad_norm, Activation, Adam, Layout, Mat, Mlp, ParamError, Params, ParamsRef, Rng, F,
};
use cache::{RowCache, Tail};
use kernels::{backward_rows, forward_row, Scratch};
use layout::{convert, from_mlp_params, to_mlp_params, RowLayout};
use std::time::{Duration, Instant};

/// Where a net's time went (for `empower bench learn`); phases split over
/// two cores count once, as wall time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NetTimes {
    pub forward: Duration,
    pub backward: Duration,
    pub optimiser: Duration,
}

impl std::ops::Add for NetTimes {
    type Output = NetTimes;
    fn add(self, o: NetTimes) -> NetTimes {
        NetTimes {
            forward: self.forward + o.forward,
            backward: self.backward + o.backward,
            optimiser: self.optimiser + o.optimiser,
        }
    }
}

/// Why rows from another net were not taken ([`OneHotNet::adopt_rows`]).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RowsError {
    #[error("{got} row values, expected {expected}")]
    Length { expected: usize, got: usize },
    #[error("state {state} of a net over {n} states")]
    State { state: usize, n: usize },
    #[error("the row of state {state} differs from the one computed here")]
    Mismatch { state: usize },
    #[error("this policy keeps no per-state rows")]
    Unsupported,
}

/// How a net's outputs are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Head {
    /// A policy's logits: their log-softmax and softmax are cached with
    /// the rows.
    Softmax,
    /// Plain values (a state value, Q-values).
    Linear,
}

#[derive(Debug, Clone)]
pub struct OneHotNet {
    /// Weights and gradients in the storage layout ([`layout`]).
    net: Mlp,
    cache: RowCache,
    /// Whether every gradient is known to be zero (after `step`).
    grads_clear: bool,
    /// Reused per-layer gradient buffers of the backward pass.
    bufs: [Vec<F>; 2],
    times: NetTimes,
}

impl OneHotNet {
    /// `hidden` layers of activation `act` between `n_states` one-hot
    /// inputs and `outputs` outputs read as `head` says; the output
    /// layer's init is scaled by `out_gain` (small for policy heads). Same
    /// draws from `rng` as [`Mlp::new`].
    pub fn new(
        n_states: usize,
        hidden: &[usize],
        outputs: usize,
        head: Head,
        act: Activation,
        out_gain: F,
        rng: &mut Rng,
    ) -> OneHotNet {
        let mut sizes = vec![n_states];
        sizes.extend_from_slice(hidden);
        sizes.push(outputs);
        let net = convert(&Mlp::new(&sizes, act, out_gain, rng));
        OneHotNet {
            cache: RowCache::new(&net, n_states, head == Head::Softmax),
            net,
            grads_clear: true,
            bufs: [Vec::new(), Vec::new()],
            times: NetTimes::default(),
        }
    }

    fn layout(&self) -> &RowLayout {
        &self.cache.layout
    }

    /// The network in [`Mlp`]'s layout (weights and gradients).
    pub fn to_mlp(&self) -> Mlp {
        convert(&self.net)
    }

    /// Takes the weights of `mlp` (same sizes).
    pub fn load_mlp(&mut self, mlp: &Mlp) -> Result<(), ParamError> {
        self.import(&mlp.export())
    }

    /// Weights in [`Mlp`]'s layout and tensor order ([`Layout::Mlp`]).
    pub fn export(&self) -> Params {
        to_mlp_params(&self.net)
    }

    /// Weights as this net stores them ([`Layout::Rows`]): a copy, no
    /// transpose; what the learner sends its env workers.
    pub fn export_stored(&self) -> Params {
        Params {
            layout: Layout::Rows,
            ..Params::from_tensors(&self.net.tensors())
        }
    }

    /// Loads weights of [`Self::export`] or [`Self::export_stored`]; the
    /// shapes must match exactly.
    pub fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        self.import_view(p.view())
    }

    /// As [`Self::import`], from weights where they lie (a received
    /// message's buffer). Nothing is written unless the shapes match.
    pub fn import_view(&mut self, p: ParamsRef<'_>) -> Result<(), ParamError> {
        match p.layout {
            Layout::Mlp => from_mlp_params(&mut self.net, p)?,
            Layout::Rows => p.copy_into(
                self.net
                    .layers
                    .iter_mut()
                    .flat_map(|l| [&mut l.w, &mut l.b])
                    .collect(),
            )?,
        }
        self.cache.invalidate();
        Ok(())
    }

    /// Number of weight and bias tensors.
    pub fn num_tensors(&self) -> usize {
        2 * self.net.layers.len()
    }

    /// Weights and biases in the storage layout (two nets of one shape
    /// share it, so elementwise blends between them are layout-free).
    pub fn tensors(&self) -> Vec<&Mat> {
        self.net.tensors()
    }

    /// Lets `f` change the (value, gradient) pairs, in the storage layout,
    /// then marks every cached row stale.
    pub fn update_weights<R>(&mut self, f: impl FnOnce(Vec<(&mut Mat, &mut Mat)>) -> R) -> R {
        update_weights_of(&mut [self], f)
    }

    pub fn times(&self) -> NetTimes {
        self.times
    }

    /// Floats in the shared part of one state's row: all but the first
    /// layer's activations ([`layout::RowLayout::shared_from`]).
    pub fn row_len(&self) -> usize {
        self.layout().stride - self.layout().shared_from()
    }

    /// The shared parts of the rows of `states` as cached for the current
    /// weights, one after the other; `None` if one is not cached.
    pub fn cached_rows(&self, states: &[usize]) -> Option<Vec<F>> {
        let from = self.layout().shared_from();
        let mut out = Vec::with_capacity(states.len() * self.row_len());
        for &s in states {
            if s >= self.cache.n_states() {
                return None;
            }
            out.extend_from_slice(&self.cache.row(s)?[from..]);
        }
        Some(out)
    }

    /// Takes the rows of `states` that another net computed from these
    /// very weights (an env worker acting on the weights this net
    /// exported), for the states not cached yet, instead of computing them:
    /// their shared parts ([`Self::cached_rows`]), the first layer looked
    /// up here. The row of `states[check]` is computed here first and must
    /// equal the given one bit for bit (a worker of another build, or on
    /// another CPU, may round differently); otherwise nothing is taken.
    /// Returns the rows taken.
    pub fn adopt_rows(
        &mut self,
        states: &[usize],
        rows: &[F],
        check: usize,
    ) -> Result<usize, RowsError> {
        let (len, n) = (self.row_len(), self.cache.n_states());
        if rows.len() != states.len() * len {
            return Err(RowsError::Length {
                expected: states.len() * len,
                got: rows.len(),
            });
        }
        if let Some(&s) = states.iter().find(|&&s| s >= n) {
            return Err(RowsError::State { state: s, n });
        }
        let Some(&s) = states.get(check) else {
            return Ok(0);
        };
        let t = Instant::now();
        let mut mine = vec![0.0; self.layout().stride];
        forward_row(
            &self.net,
            self.layout(),
            s,
            &mut mine,
            &mut Scratch::default(),
        );
        let from = self.layout().shared_from();
        let theirs = &rows[check * len..(check + 1) * len];
        if mine[from..]
            .iter()
            .zip(theirs)
            .any(|(a, b)| a.to_bits() != b.to_bits())
        {
            return Err(RowsError::Mismatch { state: s });
        }
        let mut taken = 0;
        for (&s, part) in states.iter().zip(rows.chunks_exact(len)) {
            if self.cache.row(s).is_none() {
                self.cache.put(&self.net, s, part);
                taken += 1;
            }
        }
        self.times.forward += t.elapsed();
        Ok(taken)
    }

    /// Computes the rows of `states` not cached for this weight version.
    pub fn prefetch(&mut self, states: &[usize]) {
        let t = Instant::now();
        if self.cache.ensure(&self.net, states) {
            self.times.forward += t.elapsed();
        }
    }

    /// Action probabilities of each of `states` (a `K`-output policy net).
    pub fn probs<const K: usize>(&mut self, states: &[usize]) -> Vec<[F; K]> {
        assert_eq!(K, self.layout().n_out, "probs: output count");
        self.prefetch(states);
        states
            .iter()
            .map(|&s| {
                let p = self.cache.tail(s, Tail::Probs);
                std::array::from_fn(|a| p[a])
            })
            .collect()
    }

    /// Action probabilities for every state.
    pub fn prob_table<const K: usize>(&mut self) -> Vec<[F; K]> {
        let all: Vec<usize> = (0..self.cache.n_states()).collect();
        self.probs(&all)
    }

    fn field_of(&mut self, states: &[usize], field: Tail) -> Mat {
        self.prefetch(states);
        let n = self.layout().n_out;
        Mat::from_fn(states.len(), n, |i, j| self.cache.tail(states[i], field)[j])
    }

    /// Log-probabilities of each of `states` (rows of a matrix).
    pub fn log_probs_of(&mut self, states: &[usize]) -> Mat {
        self.field_of(states, Tail::LogProbs)
    }

    /// Raw outputs (logits, Q-values) of each of `states`.
    pub fn outputs_of(&mut self, states: &[usize]) -> Mat {
        self.field_of(states, Tail::Outputs)
    }

    /// Scalar outputs (value nets) of each of `states`.
    pub fn values(&mut self, states: &[usize]) -> Vec<F> {
        self.prefetch(states);
        states
            .iter()
            .map(|&s| self.cache.tail(s, Tail::Outputs)[0])
            .collect()
    }

    /// Log-probabilities for every state (n_states × outputs).
    pub fn log_prob_table(&mut self) -> &Mat {
        let t = Instant::now();
        let (_, logp) = self.cache.tables(&self.net);
        self.times.forward += t.elapsed();
        logp
    }

    /// Zeroes the gradients, then accumulates those of per-sample output
    /// gradients `dout` (rows match `states`), summed by state.
    pub fn backward(&mut self, states: &[usize], dout: &Mat) {
        self.prefetch(states);
        let t = Instant::now();
        let n_out = self.layout().n_out;
        let mut slot = vec![u32::MAX; self.cache.n_states()];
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
        let lay = &self.cache.layout;
        backward_rows(&mut self.net, lay, self.cache.rows(), &uniq, &mut self.bufs);
        self.times.backward += t.elapsed();
    }

    /// Clips the gradients' global norm (if `max_grad_norm`), takes one
    /// optimiser step and clears the gradients.
    pub fn step(&mut self, opt: &mut Adam, max_grad_norm: Option<F>) {
        let t = Instant::now();
        if let Some(c) = max_grad_norm {
            let mut grads: Vec<&mut Mat> =
                self.net.params_mut().into_iter().map(|(_, g)| g).collect();
            clip_grad_norm(&mut grads, c);
        }
        opt.step_and_clear(&mut self.net.params_mut());
        self.grads_clear = true;
        self.cache.invalidate();
        self.times.optimiser += t.elapsed();
    }
}

/// [`OneHotNet::update_weights`] over several nets at once: `f` sees their
/// (value, gradient) pairs one net after the other (one optimiser over
/// them all).
pub fn update_weights_of<R>(
    nets: &mut [&mut OneHotNet],
    f: impl FnOnce(Vec<(&mut Mat, &mut Mat)>) -> R,
) -> R {
    let mut params = Vec::new();
    for n in nets.iter_mut() {
        n.grads_clear = false;
        n.cache.invalidate();
        params.extend(n.net.params_mut());
    }
    f(params)
}

/// `policy`'s action probabilities of `states`, with `companion`'s rows
/// of the same states (a critic the update will read) computed on the
/// other core meanwhile. Only inside the rayon pool, where a join is
/// cheap; from other threads the companion computes its rows when asked.
pub fn probs_alongside<const K: usize>(
    policy: &mut OneHotNet,
    companion: Option<&mut OneHotNet>,
    states: &[usize],
) -> Vec<[F; K]> {
    match companion {
        Some(c) if crate::nn::in_pool() => {
            rayon::join(|| policy.probs(states), || c.prefetch(states)).0
        }
        _ => policy.probs(states),
    }
}
