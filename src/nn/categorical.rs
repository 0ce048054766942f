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
    if dlogits.shape() != (b, k) {
        *dlogits = Mat::zeros(b, k);
    }
    let inv = 1.0 / b as F;
    let (mut loss, mut ent) = (0.0, 0.0);
    let (mut lp, mut p, mut d) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
    for i in 0..b {
        for j in 0..k {
            lp[j] = logp[(i, j)];
            p[j] = lp[j].exp();
        }
        let (l, h) = pg_entropy_row(&lp, &p, actions[i], weights[i], beta, inv, &mut d);
        loss += l;
        ent += h;
        for (j, &d) in d.iter().enumerate() {
            dlogits[(i, j)] = d;
        }
    }
    (loss * inv, ent * inv)
}

/// One row of [`pg_entropy_grad`], from the row's log-probabilities and
/// probabilities (callers that keep both skip the exponentials): writes
/// dL/dlogits into `d`, returns (−w log π(a), H).
pub fn pg_entropy_row(
    logp: &[F],
    p: &[F],
    action: usize,
    weight: F,
    beta: F,
    inv: F,
    d: &mut [F],
) -> (F, F) {
    let h: F = p.iter().zip(logp).map(|(&p, &l)| -p * l).sum();
    for (j, ((d, &p), &l)) in d.iter_mut().zip(p).zip(logp).enumerate() {
        let ind = if j == action { 1.0 } else { 0.0 };
        *d = inv * (-weight * (ind - p) + beta * p * (l + h));
    }
    (-weight * logp[action], h)
}
