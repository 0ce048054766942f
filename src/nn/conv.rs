//! 2-D convolution (valid padding, square kernel, stride) by im2col + one
//! gemm per batch, with a hand-written backward (col2im). Activations are
//! per-sample CHW, samples as rows of a `Mat` (B × C·H·W), like the MLP.

use super::{gemm, Mat, Rng, View, F};

#[derive(Debug, Clone)]
pub struct Conv2d {
    pub in_ch: usize,
    pub out_ch: usize,
    pub kernel: usize,
    pub stride: usize,
    pub in_h: usize,
    pub in_w: usize,
    /// Weights as a (C·k·k) × OC matrix (im2col column order c, ky, kx).
    pub w: Mat,
    pub b: Mat,
    pub gw: Mat,
    pub gb: Mat,
    cols: Mat,
    dcols: Mat,
}

impl Conv2d {
    pub fn new(
        in_ch: usize,
        in_h: usize,
        in_w: usize,
        out_ch: usize,
        kernel: usize,
        stride: usize,
        rng: &mut Rng,
    ) -> Conv2d {
        assert!(
            kernel <= in_h && kernel <= in_w && stride >= 1,
            "conv: kernel larger than input"
        );
        let k = in_ch * kernel * kernel;
        let lim = (6.0 / (k + out_ch) as F).sqrt() * 2f32.sqrt();
        Conv2d {
            in_ch,
            out_ch,
            kernel,
            stride,
            in_h,
            in_w,
            w: Mat::from_fn(k, out_ch, |_, _| ((rng.uniform() * 2.0 - 1.0) as F) * lim),
            b: Mat::zeros(1, out_ch),
            gw: Mat::zeros(k, out_ch),
            gb: Mat::zeros(1, out_ch),
            cols: Mat::zeros(0, 0),
            dcols: Mat::zeros(0, 0),
        }
    }

    pub fn out_h(&self) -> usize {
        (self.in_h - self.kernel) / self.stride + 1
    }
    pub fn out_w(&self) -> usize {
        (self.in_w - self.kernel) / self.stride + 1
    }
    pub fn out_features(&self) -> usize {
        self.out_ch * self.out_h() * self.out_w()
    }

    /// Fills `cols` (P·B × C·k·k, row = position·B + sample) from x
    /// (B × C·H·W). With this row order every copy is a contiguous run of
    /// B floats, and the gemm's output is already laid out as `out`.
    fn im2col(&mut self, x: &Mat) {
        let (b, p, k) = (
            x.nrows(),
            self.out_h() * self.out_w(),
            self.in_ch * self.kernel * self.kernel,
        );
        if self.cols.shape() != (b * p, k) {
            self.cols = Mat::zeros(b * p, k);
        }
        let mut cols = std::mem::take(&mut self.cols);
        let (data, xs) = (cols.as_mut_slice(), x.as_slice());
        self.for_each_tap(b, |ci, xi| {
            data[ci..ci + b].copy_from_slice(&xs[xi..xi + b])
        });
        self.cols = cols;
    }

    /// Visits every (im2col offset, input offset) pair of a batch of `b`,
    /// each the start of a run of `b` samples: im2col gathers along it,
    /// col2im scatters back along it.
    fn for_each_tap(&self, b: usize, mut f: impl FnMut(usize, usize)) {
        let (p, ow, ks, st) = (
            self.out_h() * self.out_w(),
            self.out_w(),
            self.kernel,
            self.stride,
        );
        let rows = b * p;
        for c in 0..self.in_ch {
            for ky in 0..ks {
                for kx in 0..ks {
                    let col = (c * ks + ky) * ks + kx;
                    for pi in 0..p {
                        let (iy, ix) = ((pi / ow) * st + ky, (pi % ow) * st + kx);
                        f(
                            col * rows + pi * b,
                            ((c * self.in_h + iy) * self.in_w + ix) * b,
                        );
                    }
                }
            }
        }
    }

    /// y (B × OC·P, channel-major per sample) = conv(x) + b.
    pub fn forward(&mut self, x: &Mat, out: &mut Mat) {
        let (b, p) = (x.nrows(), self.out_h() * self.out_w());
        self.im2col(x);
        // (P·B × OC) column-major is (B × OC·P) column-major: the same buffer.
        let mut y = std::mem::replace(out, Mat::zeros(0, 0));
        if y.shape() != (b * p, self.out_ch) {
            y = Mat::zeros(b * p, self.out_ch);
        }
        gemm(1.0, View::of(&self.cols), View::of(&self.w), 0.0, &mut y);
        for (oc, col) in y
            .as_mut_slice()
            .chunks_exact_mut((b * p).max(1))
            .enumerate()
        {
            let bias = self.b[(0, oc)];
            col.iter_mut().for_each(|v| *v += bias);
        }
        *out = y.reshape_generic(nalgebra::Dyn(b), nalgebra::Dyn(self.out_ch * p));
    }

    /// Accumulates gW, gb from d(out); writes d(x) if asked. Must follow
    /// `forward` on the same x (im2col is reused).
    pub fn backward(&mut self, dout: &Mat, dx: Option<&mut Mat>) {
        let (b, p) = (dout.nrows(), self.out_h() * self.out_w());
        let rows = b * p;
        let dy = View::reshaped(dout, rows, self.out_ch);
        gemm(1.0, View::of(&self.cols).t(), dy, 1.0, &mut self.gw);
        for (oc, col) in dout.as_slice().chunks_exact(rows.max(1)).enumerate() {
            self.gb[(0, oc)] += col.iter().sum::<F>();
        }
        if let Some(dx) = dx {
            let mut dcols = std::mem::take(&mut self.dcols);
            gemm(1.0, dy, View::of(&self.w).t(), 0.0, &mut dcols);
            let feat = self.in_ch * self.in_h * self.in_w;
            if dx.shape() != (b, feat) {
                *dx = Mat::zeros(b, feat);
            } else {
                dx.as_mut_slice().fill(0.0);
            }
            let (dc, d) = (dcols.as_slice(), dx.as_mut_slice());
            self.for_each_tap(b, |ci, xi| {
                for (t, &v) in d[xi..xi + b].iter_mut().zip(&dc[ci..ci + b]) {
                    *t += v;
                }
            });
            // Keep the buffer for the next backward.
            self.dcols = dcols;
        }
    }

    pub fn zero_grad(&mut self) {
        self.gw.as_mut_slice().fill(0.0);
        self.gb.as_mut_slice().fill(0.0);
    }
}
