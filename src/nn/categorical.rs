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

/// Entropy of each row of a log-probability matrix.
pub fn entropy(logp: &Mat, i: usize) -> F {
    (0..logp.ncols())
        .map(|j| -logp[(i, j)].exp() * logp[(i, j)])
        .sum()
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
    // Each row's probabilities, exponentiated once for the entropy and the
    // gradient both (the same values `entropy` computes).
    let mut p = vec![0.0; k];
    for i in 0..b {
        for (j, p) in p.iter_mut().enumerate() {
            *p = logp[(i, j)].exp();
        }
        let h: F = (0..k).map(|j| -p[j] * logp[(i, j)]).sum();
        ent += h;
        loss -= weights[i] * logp[(i, actions[i])];
        for (j, &p) in p.iter().enumerate() {
            let ind = if j == actions[i] { 1.0 } else { 0.0 };
            dlogits[(i, j)] = inv * (-weights[i] * (ind - p) + beta * p * (logp[(i, j)] + h));
        }
    }
    (loss * inv, ent * inv)
}
