//! The per-state row cache of a one-hot net. With one-hot input the net is
//! a function of the state only, so a state's row (activations, outputs,
//! log-softmax, softmax) is computed once per weight version, the first
//! time anything asks for it. The version is private to the net: every
//! method that changes weights bumps it, so a stale row cannot be read.

use super::kernels::{first_layer, forward_row, worth_splitting, Scratch};
use super::layout::RowLayout;
use crate::nn::{Mat, Mlp, F};

#[derive(Debug, Clone)]
pub struct RowCache {
    pub layout: RowLayout,
    /// Weight version; a state's row is valid when its stamp equals it.
    version: u64,
    stamp: Vec<u64>,
    /// One row per state, `layout.stride` long.
    rows: Vec<F>,
    /// Full-table matrices (outputs, log-softmax) of version `tables_at`.
    outs: Mat,
    logp: Mat,
    tables_at: u64,
    /// Reused buffer of the rows another thread computes.
    spare: Vec<F>,
}

/// The fields after a state's hidden activations, in row order.
#[derive(Clone, Copy)]
pub enum Tail {
    Outputs = 0,
    LogProbs = 1,
    Probs = 2,
}

impl RowCache {
    pub fn new(net: &Mlp, n_states: usize, softmax: bool) -> RowCache {
        let layout = RowLayout::of(net, softmax);
        RowCache {
            version: 1,
            stamp: vec![0; n_states],
            rows: vec![0.0; n_states * layout.stride],
            layout,
            outs: Mat::zeros(0, 0),
            logp: Mat::zeros(0, 0),
            tables_at: 0,
            spare: Vec::new(),
        }
    }

    pub fn n_states(&self) -> usize {
        self.stamp.len()
    }

    /// Every row is stale (the weights changed).
    pub fn invalidate(&mut self) {
        self.version += 1;
    }

    /// Computes the rows of `states` not cached for this version; returns
    /// whether it computed any.
    pub fn ensure(&mut self, net: &Mlp, states: &[usize]) -> bool {
        let mut missing = Vec::new();
        for &s in states {
            if self.stamp[s] != self.version {
                self.stamp[s] = self.version;
                missing.push(s);
            }
        }
        if missing.is_empty() {
            return false;
        }
        let (lay, stride) = (&self.layout, self.layout.stride);
        let row_work: usize = net.layers[1..].iter().map(|l| l.w.len()).sum();
        if missing.len() < 2 || !worth_splitting(missing.len() * row_work) {
            let mut scratch = Scratch::default();
            for &s in &missing {
                let row = &mut self.rows[s * stride..(s + 1) * stride];
                forward_row(net, lay, s, row, &mut scratch);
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
                    let mut scratch = Scratch::default();
                    for &s in mine {
                        let row = &mut rows[s * stride..(s + 1) * stride];
                        forward_row(net, lay, s, row, &mut scratch);
                    }
                },
                || {
                    let mut scratch = Scratch::default();
                    for (&s, row) in theirs.iter().zip(buf.chunks_exact_mut(stride)) {
                        forward_row(net, lay, s, row, &mut scratch);
                    }
                },
            );
            for (&s, row) in theirs.iter().zip(buf.chunks_exact(stride)) {
                self.rows[s * stride..(s + 1) * stride].copy_from_slice(row);
            }
            self.spare = buf;
        }
        true
    }

    /// State `s`'s row, if it is cached for this weight version.
    pub fn row(&self, s: usize) -> Option<&[F]> {
        let stride = self.layout.stride;
        (self.stamp[s] == self.version).then(|| &self.rows[s * stride..(s + 1) * stride])
    }

    /// Takes `part` as the shared part of state `s`'s row for this weight
    /// version (computed elsewhere from the same weights), and computes
    /// the rest (the first layer's lookup).
    pub fn put(&mut self, net: &Mlp, s: usize, part: &[F]) {
        let (stride, from) = (self.layout.stride, self.layout.shared_from());
        let row = &mut self.rows[s * stride..(s + 1) * stride];
        first_layer(net, &self.layout, s, row);
        row[from..].copy_from_slice(part);
        self.stamp[s] = self.version;
    }

    /// Every row (valid for the states `ensure` was given).
    pub fn rows(&self) -> &[F] {
        &self.rows
    }

    /// One field of state `s`'s row tail (the row must be cached; only
    /// the outputs without a softmax head).
    pub fn tail(&self, s: usize, field: Tail) -> &[F] {
        let lay = &self.layout;
        assert!(
            lay.softmax || matches!(field, Tail::Outputs),
            "log-probabilities of a net without a softmax head"
        );
        let at = s * lay.stride + lay.outputs + field as usize * lay.n_out;
        &self.rows[at..at + lay.n_out]
    }

    /// The full tables (outputs, log-softmax) for every state (a softmax
    /// head).
    pub fn tables(&mut self, net: &Mlp) -> (&Mat, &Mat) {
        if self.tables_at != self.version {
            let all: Vec<usize> = (0..self.n_states()).collect();
            self.ensure(net, &all);
            let (ns, n) = (self.n_states(), self.layout.n_out);
            self.outs = Mat::from_fn(ns, n, |s, j| self.tail(s, Tail::Outputs)[j]);
            self.logp = Mat::from_fn(ns, n, |s, j| self.tail(s, Tail::LogProbs)[j]);
            self.tables_at = self.version;
        }
        (&self.outs, &self.logp)
    }
}
