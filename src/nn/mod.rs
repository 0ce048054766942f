//! Small neural networks on nalgebra with hand-written backward passes
//! (gradient-checked in tests). Activations are batch-major: a batch is a
//! `Mat` with one sample per row.

pub mod activation;
pub mod adam;
pub mod categorical;
pub mod cnn;
pub mod conv;
pub mod linear;
pub mod loss;
pub mod mlp;
pub mod onehot;
pub mod params;
pub mod precision;
pub mod rng;
pub mod rows;
pub mod xxh64;

pub use adam::Adam;
pub use linear::Linear;
pub use mlp::{Activation, Input, Mlp, MlpCache};
pub use onehot::{Head, NetTimes, OneHotNet, RowsError};
pub use params::{Layout, ParamError, Params, ParamsRef, Shapes};
pub use precision::Precision;
pub use rng::Rng;

/// The scalar of every network.
pub type F = f32;
/// A dense column-major matrix (nalgebra).
pub type Mat = nalgebra::DMatrix<F>;

/// Whether the caller runs on a rayon pool thread, where a join costs a few
/// µs (work stealing); from any other thread it is a cold hand-off that
/// wakes the pool, worth it only for big passes.
pub fn in_pool() -> bool {
    rayon::current_thread_index().is_some()
}

thread_local! {
    static SERIAL: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with the nets' passes on this thread left whole, also inside
/// the pool: an env worker that shares the host with other workers keeps
/// its rollout's few new rows per step on one core (splitting them while
/// the other workers split theirs measured no faster), while it still
/// splits its weights check and import.
pub fn serially<R>(f: impl FnOnce() -> R) -> R {
    let before = SERIAL.with(|s| s.replace(true));
    let r = f();
    SERIAL.with(|s| s.set(before));
    r
}

/// Whether the nets' passes on this thread must not split ([`serially`]).
pub fn serial() -> bool {
    SERIAL.with(|s| s.get())
}

/// A strided read-only view of a matrix (for transposes without copies).
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    data: &'a [F],
    rows: usize,
    cols: usize,
    rs: isize,
    cs: isize,
}

impl<'a> View<'a> {
    pub fn of(m: &'a Mat) -> View<'a> {
        View {
            data: m.as_slice(),
            rows: m.nrows(),
            cols: m.ncols(),
            rs: 1,
            cs: m.nrows() as isize,
        }
    }
    /// The same column-major data read as `rows` × `cols`.
    pub fn reshaped(m: &'a Mat, rows: usize, cols: usize) -> View<'a> {
        assert_eq!(rows * cols, m.len(), "reshape keeps the element count");
        View {
            data: m.as_slice(),
            rows,
            cols,
            rs: 1,
            cs: rows as isize,
        }
    }
    /// The transpose (strides swapped).
    pub fn t(self) -> View<'a> {
        View {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }
}

/// c = α a·b + β c, straight into matrixmultiply (any sizes, any strides;
/// nalgebra's own small-size fallback mishandles strided views).
pub fn gemm(alpha: F, a: View, b: View, beta: F, c: &mut Mat) {
    assert_eq!(a.cols, b.rows, "gemm: inner dimensions");
    if c.shape() != (a.rows, b.cols) {
        assert!(beta == 0.0, "gemm: output shape mismatch with beta != 0");
        *c = Mat::zeros(a.rows, b.cols);
    }
    if a.rows == 0 || b.cols == 0 {
        return;
    }
    if a.cols == 0 {
        c.iter_mut().for_each(|v| *v *= beta);
        return;
    }
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let crs = 1isize;
    let ccs = m as isize;
    // SAFETY: the views cover their slices (constructed from whole matrices)
    // and c has shape m × n with column-major strides.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.data.as_ptr(),
            a.rs,
            a.cs,
            b.data.as_ptr(),
            b.rs,
            b.cs,
            beta,
            c.as_mut_slice().as_mut_ptr(),
            crs,
            ccs,
        );
    }
}

/// Global L2 norm clipping over a set of gradients; returns the norm before.
pub fn clip_grad_norm(grads: &mut [&mut Mat], max_norm: F) -> F {
    let norm = grads
        .iter()
        .map(|g| sum_squares(g.as_slice()))
        .sum::<F>()
        .sqrt();
    if norm > max_norm && norm > 0.0 {
        let s = max_norm / norm;
        for g in grads.iter_mut() {
            g.as_mut_slice().iter_mut().for_each(|x| *x *= s);
        }
    }
    norm
}

/// Global-norm clipping of the gradients, then one optimiser step.
pub fn clip_and_step(params: &mut [(&mut Mat, &mut Mat)], opt: &mut Adam, max_grad_norm: F) {
    let mut grads: Vec<&mut Mat> = params.iter_mut().map(|(_, g)| &mut **g).collect();
    clip_grad_norm(&mut grads, max_grad_norm);
    opt.step(params);
}

/// Σ x², with 8 independent accumulators so that it vectorises.
pub fn sum_squares(x: &[F]) -> F {
    let mut acc = [0.0 as F; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            acc[k] += c[k] * c[k];
        }
    }
    acc.iter().sum::<F>() + rest.iter().map(|v| v * v).sum::<F>()
}
