//! Adam (Kingma & Ba 2015) with the default betas.

use super::{Mat, F};

#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: F,
    pub beta1: F,
    pub beta2: F,
    pub eps: F,
    t: i32,
    m: Vec<Mat>,
    v: Vec<Mat>,
}

impl Adam {
    pub fn new(lr: F) -> Adam {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: Vec::new(),
            v: Vec::new(),
        }
    }

    /// One update of every (value, grad) pair, in a fixed order.
    pub fn step(&mut self, params: &mut [(&mut Mat, &mut Mat)]) {
        self.update(params, false);
    }

    /// [`Self::step`], and zeroes the gradients on the way (saving the
    /// caller a separate pass over them before the next backward).
    pub fn step_and_clear(&mut self, params: &mut [(&mut Mat, &mut Mat)]) {
        self.update(params, true);
    }

    fn update(&mut self, params: &mut [(&mut Mat, &mut Mat)], clear: bool) {
        if self.m.is_empty() {
            self.m = params
                .iter()
                .map(|(p, _)| Mat::zeros(p.nrows(), p.ncols()))
                .collect();
            self.v = self.m.clone();
        }
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t);
        let bc2 = 1.0 - self.beta2.powi(self.t);
        let step = self.lr * bc2.sqrt() / bc1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps * bc2.sqrt());
        // Nets of 64k+ parameters, called inside the pool (where a join is
        // cheap): both cores, each streaming its own chunks. Elementwise,
        // so the result is the same either way.
        const CHUNK: usize = 1 << 15;
        let mut parts = Vec::new();
        for ((p, g), (m, v)) in params
            .iter_mut()
            .zip(self.m.iter_mut().zip(self.v.iter_mut()))
        {
            let (p, g) = (p.as_mut_slice(), g.as_mut_slice());
            let (m, v) = (m.as_mut_slice(), v.as_mut_slice());
            let chunks = p.chunks_mut(CHUNK).zip(g.chunks_mut(CHUNK));
            let moments = m.chunks_mut(CHUNK).zip(v.chunks_mut(CHUNK));
            parts.extend(
                chunks
                    .zip(moments)
                    .map(|((p, g), (m, v))| Part { p, g, m, v }),
            );
        }
        let one = |q: Part| {
            adam_update(q.p, q.g, q.m, q.v, step, b1, b2, eps);
            if clear {
                q.g.fill(0.0);
            }
        };
        let total: usize = parts.iter().map(|q| q.p.len()).sum();
        if total >= 1 << 16 && super::in_pool() {
            use rayon::prelude::*;
            parts.into_par_iter().for_each(one);
        } else {
            parts.into_iter().for_each(one);
        }
    }
}

/// A slice of one tensor with its gradient and moments.
struct Part<'a> {
    p: &'a mut [F],
    g: &'a mut [F],
    m: &'a mut [F],
    v: &'a mut [F],
}

/// One Adam step of a slice; `step` and `eps` carry the bias corrections.
#[allow(clippy::too_many_arguments)]
fn adam_update(p: &mut [F], g: &[F], m: &mut [F], v: &mut [F], step: F, b1: F, b2: F, eps: F) {
    let n = p.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    // Plain indexed loop over equal-length slices: auto-vectorises.
    for i in 0..n {
        let gi = g[i];
        let mi = b1 * m[i] + (1.0 - b1) * gi;
        let vi = b2 * v[i] + (1.0 - b2) * gi * gi;
        // Moments of rarely-touched rows (one-hot inputs) decay
        // geometrically into subnormals, which are ~100× slower on
        // x86; flush them to zero (|m| < 1e-30 moves p by < 1e-26).
        let mi = if mi.abs() < 1e-30 { 0.0 } else { mi };
        let vi = if vi < 1e-35 { 0.0 } else { vi };
        m[i] = mi;
        v[i] = vi;
        p[i] -= step * mi / (vi.sqrt() + eps);
    }
}
