//! Categorical policy head: log-softmax, entropy, and the gradient of the
//! policy-gradient loss with an entropy bonus.

use super::{Mat, F};

/// Row-wise log-softmax of `logits` into `out`.
pub fn log_softmax(logits: &Mat, out: &mut Mat) {
    if out.shape() != logits.shape() {
        *out = Mat::zeros(logits.nrows(), logits.ncols());
    }
    for i in 0..logits.nrows() {
        let row = logits.row(i);
        let m = row.max();
        let lse = row.iter().map(|v| (v - m).exp()).sum::<F>().ln() + m;
        for j in 0..logits.ncols() {
            out[(i, j)] = logits[(i, j)] - lse;
        }
    }
}

/// Gradient w.r.t. logits of
/// L = (1/B) Σ_i [ −w_i log π(a_i|s_i) − β H(π(·|s_i)) ].
/// Returns (policy loss, mean entropy).
pub fn pg_entropy_grad(
    logp: &Mat,
    actions: &[usize],
    weights: &[F],
    beta: F,
    dlogits: &mut Mat,
) -> (F, F) {
    let (b, k) = logp.shape();
    pg_entropy_grad_by(b, k, actions, weights, beta, dlogits, |i, lp, p| {
        for j in 0..k {
            lp[j] = logp[(i, j)];
            p[j] = lp[j].exp();
        }
    })
}

/// [`pg_entropy_grad`] for `b` samples of `k` actions whose rows
/// `row(i, logp, p)` fills with log-probabilities and probabilities (callers
/// that keep both skip the exponentials).
pub fn pg_entropy_grad_by(
    b: usize,
    k: usize,
    actions: &[usize],
    weights: &[F],
    beta: F,
    dlogits: &mut Mat,
    mut row: impl FnMut(usize, &mut [F], &mut [F]),
) -> (F, F) {
    if dlogits.shape() != (b, k) {
        *dlogits = Mat::zeros(b, k);
    }
    let inv = 1.0 / b as F;
    let (mut loss, mut ent) = (0.0, 0.0);
    let (mut lp, mut p) = (vec![0.0; k], vec![0.0; k]);
    for i in 0..b {
        row(i, &mut lp, &mut p);
        let h: F = p.iter().zip(&lp).map(|(&p, &l)| -p * l).sum();
        ent += h;
        loss -= weights[i] * lp[actions[i]];
        for (j, (&p, &l)) in p.iter().zip(&lp).enumerate() {
            let ind = if j == actions[i] { 1.0 } else { 0.0 };
            dlogits[(i, j)] = inv * (-weights[i] * (ind - p) + beta * p * (l + h));
        }
    }
    (loss * inv, ent * inv)
}
