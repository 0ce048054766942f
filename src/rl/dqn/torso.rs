//! Diagnostics of a Q-network's torso (its last hidden layer), and the two
//! repairs tried on a pre-trained one: recycling dead units (ReDo) and
//! rescaling the features.

use super::{Dqn, QNet};
use crate::nn::{Mat, F};

/// The Q-network's last hidden layer and outputs over a set of
/// observations: dead units (lost plasticity), the features' scale, how
/// much they see the goal, their effective rank, and the Q-values' scale:
/// the candidates for a torso that fine-tunes badly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorsoStats {
    /// Share of the hidden units that are 0 on every observation (a ReLU
    /// unit that never fires gets no gradient).
    pub dead: f64,
    /// Mean share of the units that fire on one observation.
    pub active: f64,
    /// Mean L2 norm of an observation's feature vector.
    pub feature_norm: f64,
    /// Share of the features' variance over the observations that the goal
    /// makes: the mean squared distance of a feature vector from the mean
    /// of its state's (over the goals), over that from the mean of all.
    /// 0: the features do not see the goal.
    pub goal_share: f64,
    /// Effective rank (srank, Kumar et al. 2021): how many of the feature
    /// matrix's singular values make up 99 % of their sum. A collapsed
    /// representation has few.
    pub srank: usize,
    /// Mean |Q| over observations and actions.
    pub q_abs: f64,
    /// Mean over observations of max Q − min Q (how much the head already
    /// prefers one action).
    pub q_spread: f64,
}

impl TorsoStats {
    /// From hidden activations and Q-values (rows: observations) and each
    /// observation's state.
    pub fn of(h: &Mat, q: &Mat, states: &[usize]) -> TorsoStats {
        let (n, units) = (h.nrows().max(1) as f64, h.ncols().max(1) as f64);
        let dead = dead_units(h).len() as f64 / units;
        let active = h.iter().filter(|&&x| x > 0.0).count() as f64 / (n * units);
        let q_abs = q.iter().map(|&x| x.abs() as f64).sum::<f64>() / (n * q.ncols().max(1) as f64);
        let q_spread = q
            .row_iter()
            .map(|r| (r.max() - r.min()) as f64)
            .sum::<f64>()
            / n;
        TorsoStats {
            dead,
            active,
            feature_norm: feature_norm(h),
            goal_share: goal_share(h, states),
            srank: srank(h, 0.01),
            q_abs,
            q_spread,
        }
    }
}

/// Mean L2 norm of the rows of `h` (see [`TorsoStats::feature_norm`]).
fn feature_norm(h: &Mat) -> f64 {
    h.row_iter().map(|r| r.norm() as f64).sum::<f64>() / h.nrows().max(1) as f64
}

/// The fewest singular values of `h` whose sum reaches 1 − `delta` of
/// all of theirs (from the eigenvalues of hᵀh, a units × units matrix).
fn srank(h: &Mat, delta: f64) -> usize {
    let hd = h.map(f64::from);
    let gram = hd.transpose() * &hd;
    let mut sv: Vec<f64> = gram
        .symmetric_eigenvalues()
        .iter()
        .map(|&e| e.max(0.0).sqrt())
        .collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    let total: f64 = sv.iter().sum();
    if total <= 0.0 {
        return 0;
    }
    let mut acc = 0.0;
    for (k, x) in sv.iter().enumerate() {
        acc += x;
        if acc >= (1.0 - delta) * total {
            return k + 1;
        }
    }
    sv.len()
}

/// Within-state over total variance of the rows of `h` (see
/// [`TorsoStats::goal_share`]).
fn goal_share(h: &Mat, states: &[usize]) -> f64 {
    let mut sums: std::collections::BTreeMap<usize, (nalgebra::RowDVector<f64>, f64)> =
        Default::default();
    let mut all = nalgebra::RowDVector::<f64>::zeros(h.ncols());
    for (r, &s) in h.row_iter().zip(states) {
        let r = r.map(f64::from);
        let e = sums
            .entry(s)
            .or_insert_with(|| (nalgebra::RowDVector::zeros(h.ncols()), 0.0));
        e.0 += &r;
        e.1 += 1.0;
        all += &r;
    }
    all /= h.nrows().max(1) as f64;
    let (mut within, mut total) = (0.0, 0.0);
    for (r, s) in h.row_iter().zip(states) {
        let r = r.map(f64::from);
        let (sum, count) = &sums[s];
        within += (&r - sum / *count).norm_squared();
        total += (&r - &all).norm_squared();
    }
    if total > 0.0 {
        within / total
    } else {
        0.0
    }
}

/// The hidden units (columns of `h`, one row per observation) that fire
/// on no observation.
fn dead_units(h: &Mat) -> Vec<usize> {
    (0..h.ncols())
        .filter(|&j| h.column(j).iter().all(|&x| x <= 0.0))
        .collect()
}

impl Dqn {
    /// What the online Q-network's features look like on `states` ×
    /// `goals` (pairs): how a fine-tuning run's torso starts out.
    pub fn torso_stats(&mut self, states: &[usize], goals: &[Option<usize>]) -> Option<TorsoStats> {
        let (h, q) = self.q.hidden_and_q(states, goals)?;
        Some(TorsoStats::of(&h, &q, states))
    }

    /// Gives every hidden unit that is dead on the observations `states` ×
    /// `goals` the incoming weights and bias of the same unit of `fresh`
    /// (a freshly initialised Q-network of the same shape), as ReDo
    /// (Sokar et al., 2023) recycles dormant units; the target network
    /// follows. Returns how many units were recycled (`None`: the net has
    /// no hidden features to look at).
    pub fn recycle_dead_units(
        &mut self,
        fresh: &mut dyn QNet,
        states: &[usize],
        goals: &[Option<usize>],
    ) -> Option<usize> {
        let (h, _) = self.q.hidden_and_q(states, goals)?;
        let dead = dead_units(&h);
        let from = fresh.last_hidden_layer()?.clone();
        let to = self.q.last_hidden_layer()?;
        for &j in &dead {
            to.w.column_mut(j).copy_from(&from.w.column(j));
            to.b[(0, j)] = from.b[(0, j)];
        }
        self.target = self.q.boxed_clone();
        Some(dead.len())
    }

    /// Scales the last hidden layer's weights and bias by one factor so
    /// that the mean feature norm on `states` × `goals` equals `fresh`'s
    /// there: a ReLU layer is positively homogeneous, so the features
    /// scale exactly and which units fire stays the same. The target
    /// network follows. Returns the factor.
    pub fn rescale_features(
        &mut self,
        fresh: &mut dyn QNet,
        states: &[usize],
        goals: &[Option<usize>],
    ) -> Option<f64> {
        // Only the norms are needed: the whole TorsoStats (an eigen-
        // decomposition for the rank) would be computed for nothing.
        let now = feature_norm(&self.q.hidden_and_q(states, goals)?.0);
        let want = feature_norm(&fresh.hidden_and_q(states, goals)?.0);
        if !(now > 0.0 && want > 0.0) {
            return Some(1.0);
        }
        let c = want / now;
        let layer = self.q.last_hidden_layer()?;
        layer.w.scale_mut(c as F);
        layer.b.scale_mut(c as F);
        self.target = self.q.boxed_clone();
        Some(c)
    }
}
