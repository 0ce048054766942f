//! Fully connected layer y = x W + b (W: in × out), with a one-hot fast
//! path that gathers rows of W instead of multiplying.

use super::{gemm, Mat, Rng, View, F};

#[derive(Debug, Clone)]
pub struct Linear {
    pub w: Mat,
    pub b: Mat,
    pub gw: Mat,
    pub gb: Mat,
}

impl Linear {
    /// Orthogonal-free default: uniform ±sqrt(6/(in+out)) * gain (Glorot)
    /// for the weights, zero bias.
    pub fn new(inputs: usize, outputs: usize, gain: F, rng: &mut Rng) -> Linear {
        let lim = gain * (6.0 / (inputs + outputs) as F).sqrt();
        let w = Mat::from_fn(inputs, outputs, |_, _| {
            ((rng.uniform() * 2.0 - 1.0) as F) * lim
        });
        Linear {
            gw: Mat::zeros(inputs, outputs),
            gb: Mat::zeros(1, outputs),
            w,
            b: Mat::zeros(1, outputs),
        }
    }

    pub fn inputs(&self) -> usize {
        self.w.nrows()
    }
    pub fn outputs(&self) -> usize {
        self.w.ncols()
    }

    pub fn forward(&self, x: &Mat, y: &mut Mat) {
        gemm(1.0, View::of(x), View::of(&self.w), 0.0, y);
        self.add_bias(y);
    }

    /// One-hot input given as indices: y_i = W[idx_i, :] + b.
    pub fn forward_onehot(&self, idx: &[usize], y: &mut Mat) {
        let out = self.outputs();
        if y.shape() != (idx.len(), out) {
            *y = Mat::zeros(idx.len(), out);
        }
        // Every state in order (a whole-table forward): a copy of W.
        if idx.len() == self.inputs() && idx.iter().enumerate().all(|(i, &s)| i == s) {
            y.as_mut_slice().copy_from_slice(self.w.as_slice());
            self.add_bias(y);
            return;
        }
        let (n_in, rows) = (self.inputs(), idx.len());
        if rows == 0 {
            return;
        }
        let w = self.w.as_slice();
        for ((j, ycol), &bj) in y
            .as_mut_slice()
            .chunks_exact_mut(rows)
            .enumerate()
            .zip(self.b.as_slice())
        {
            let col = &w[j * n_in..(j + 1) * n_in];
            for (yi, &i) in ycol.iter_mut().zip(idx) {
                *yi = col[i] + bj;
            }
        }
    }

    fn add_bias(&self, y: &mut Mat) {
        let rows = y.nrows();
        if rows == 0 {
            return;
        }
        for (col, &bj) in y
            .as_mut_slice()
            .chunks_exact_mut(rows)
            .zip(self.b.as_slice())
        {
            col.iter_mut().for_each(|v| *v += bj);
        }
    }

    /// Accumulates gW += xᵀ dy, gb += Σ dy; writes dx = dy Wᵀ if asked.
    pub fn backward(&mut self, x: &Mat, dy: &Mat, dx: Option<&mut Mat>) {
        gemm(1.0, View::of(x).t(), View::of(dy), 1.0, &mut self.gw);
        self.accumulate_bias(dy);
        if let Some(dx) = dx {
            gemm(1.0, View::of(dy), View::of(&self.w).t(), 0.0, dx);
        }
    }

    pub fn backward_onehot(&mut self, idx: &[usize], dy: &Mat) {
        let (n_in, rows) = (self.inputs(), dy.nrows());
        if rows > 0 {
            let gw = self.gw.as_mut_slice();
            for (j, d) in dy.as_slice().chunks_exact(rows).enumerate() {
                let g = &mut gw[j * n_in..(j + 1) * n_in];
                for (&i, &v) in idx.iter().zip(d) {
                    g[i] += v;
                }
            }
        }
        self.accumulate_bias(dy);
    }

    fn accumulate_bias(&mut self, dy: &Mat) {
        let rows = dy.nrows();
        if rows == 0 {
            return;
        }
        for (col, g) in dy.as_slice().chunks_exact(rows).zip(self.gb.as_mut_slice()) {
            *g += col.iter().sum::<F>();
        }
    }

    pub fn zero_grad(&mut self) {
        self.gw.as_mut_slice().fill(0.0);
        self.gb.as_mut_slice().fill(0.0);
    }
}
