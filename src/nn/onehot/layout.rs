//! How a one-hot net stores its weights ([`crate::nn::Layout::Rows`], as
//! they also travel), and the conversions to [`Mlp`]'s layout.
//!
//! The row kernels want one state's weights, and one hidden input's, as a
//! contiguous row: the first and the hidden layers hold Wᵀ. The output
//! layer holds W as [`Mlp`] does (one output's weights contiguous).
//! Gradients share the layout; Adam is elementwise, so it does not care.

use super::transpose::transpose_into;
use crate::nn::{Layout, Linear, Mlp, ParamError, Params, ParamsRef, Shapes};

/// Whether layer `l` of `n` is stored transposed (the rule of
/// [`Layout::Rows`]).
pub fn transposed(l: usize, n: usize) -> bool {
    Layout::Rows.is_transposed(2 * l, 2 * n)
}

/// Layer sizes (inputs, outputs), whatever the storage.
pub fn dims(l: &Linear, transposed: bool) -> (usize, usize) {
    if transposed {
        (l.w.ncols(), l.w.nrows())
    } else {
        (l.w.nrows(), l.w.ncols())
    }
}

/// Number of outputs of a storage-layout net.
pub fn out_dim(net: &Mlp) -> usize {
    let n = net.layers.len();
    dims(&net.layers[n - 1], transposed(n - 1, n)).1
}

/// Where each part of a state's cached row lies:
/// `[h_0 | h_1 | … | outputs | log-softmax | softmax]`, the last two only
/// for a softmax head.
#[derive(Debug, Clone)]
pub struct RowLayout {
    /// Hidden layer l's activations start at `hidden[l]`.
    pub hidden: Vec<usize>,
    /// The outputs start here; log-softmax and softmax follow.
    pub outputs: usize,
    pub n_out: usize,
    /// Whether the outputs are a policy's logits (log-softmax and softmax
    /// kept) or plain values (Q-values, a state value).
    pub softmax: bool,
    /// The whole row's length.
    pub stride: usize,
}

impl RowLayout {
    pub fn of(net: &Mlp, softmax: bool) -> RowLayout {
        let n = net.layers.len();
        let mut hidden = Vec::new();
        let mut off = 0;
        for (l, lin) in net.layers[..n - 1].iter().enumerate() {
            hidden.push(off);
            off += dims(lin, transposed(l, n)).1;
        }
        let n_out = out_dim(net);
        RowLayout {
            hidden,
            outputs: off,
            n_out,
            softmax,
            stride: off + if softmax { 3 } else { 1 } * n_out,
        }
    }
}

impl RowLayout {
    /// Where the part of a row worth sending to another net starts: after
    /// the first layer's activations, which are a lookup
    /// ([`super::kernels::first_layer`]) and half the row of a 2×256 net.
    pub fn shared_from(&self) -> usize {
        match self.hidden.len() {
            0 => 0,
            _ => self.hidden.get(1).copied().unwrap_or(self.outputs),
        }
    }
}

/// Transposes the weights (and gradients) of the layers stored transposed:
/// Mlp layout ↔ storage layout (the map is its own inverse).
pub fn convert(mlp: &Mlp) -> Mlp {
    let n = mlp.layers.len();
    let mut out = mlp.clone();
    for (l, lin) in out.layers.iter_mut().enumerate() {
        if transposed(l, n) {
            lin.w = lin.w.transpose();
            lin.gw = lin.gw.transpose();
        }
    }
    out
}

/// Shapes in [`Mlp`]'s layout and tensor order ([`Layout::Mlp`]).
pub fn mlp_shapes(net: &Mlp) -> Shapes {
    let n = net.layers.len();
    let mut v = Vec::new();
    for (l, lin) in net.layers.iter().enumerate() {
        v.push(dims(lin, transposed(l, n)));
        v.push(lin.b.shape());
    }
    Shapes(v)
}

/// A storage-layout net's weights in [`Layout::Mlp`].
pub fn to_mlp_params(net: &Mlp) -> Params {
    let n = net.layers.len();
    let shapes = mlp_shapes(net);
    let mut data = vec![0.0; shapes.len()];
    let mut off = 0;
    for (l, lin) in net.layers.iter().enumerate() {
        let (w, b) = (lin.w.as_slice(), lin.b.as_slice());
        let dst = &mut data[off..off + w.len()];
        if transposed(l, n) {
            // Stored out × in; the Mlp layout holds in × out (column-major).
            transpose_into(w, lin.w.nrows(), lin.w.ncols(), dst);
        } else {
            dst.copy_from_slice(w);
        }
        off += w.len();
        data[off..off + b.len()].copy_from_slice(b);
        off += b.len();
    }
    Params {
        shapes,
        data,
        layout: Layout::Mlp,
    }
}

/// Loads [`Layout::Mlp`] weights into a storage-layout net; the shapes must
/// match exactly (nothing is written otherwise).
pub fn from_mlp_params(net: &mut Mlp, p: ParamsRef<'_>) -> Result<(), ParamError> {
    p.check_shapes(&mlp_shapes(net))?;
    let n = net.layers.len();
    let mut off = 0;
    for (l, lin) in net.layers.iter_mut().enumerate() {
        let (r, c) = lin.w.shape();
        let src = &p.data[off..off + r * c];
        if transposed(l, n) {
            // The Mlp layout's in × out is c × r here.
            transpose_into(src, c, r, lin.w.as_mut_slice());
        } else {
            lin.w.as_mut_slice().copy_from_slice(src);
        }
        off += r * c;
        let nb = lin.b.len();
        lin.b.as_mut_slice().copy_from_slice(&p.data[off..off + nb]);
        off += nb;
    }
    Ok(())
}
