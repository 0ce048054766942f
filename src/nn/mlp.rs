//! Multi-layer perceptron: Linear → act → … → Linear (no output activation).

pub use super::activation::Activation;
use super::{Linear, Mat, ParamError, Params, Rng, Shapes, F};

/// Network input: a dense batch, or one-hot indices (a row gather).
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    Dense(&'a Mat),
    OneHot(&'a [usize]),
}

impl Input<'_> {
    pub fn batch(&self) -> usize {
        match self {
            Input::Dense(m) => m.nrows(),
            Input::OneHot(i) => i.len(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Mlp {
    pub layers: Vec<Linear>,
    pub act: Activation,
}

/// Per-layer outputs from a forward pass, reused by backward.
#[derive(Debug, Clone, Default)]
pub struct MlpCache {
    pub outs: Vec<Mat>,
    grad: Mat,
    grad_next: Mat,
}

impl Mlp {
    /// `sizes` = [in, hidden…, out]; the last layer's init is scaled by
    /// `out_gain` (small for policy heads, as is common practice).
    pub fn new(sizes: &[usize], act: Activation, out_gain: F, rng: &mut Rng) -> Mlp {
        let n = sizes.len() - 1;
        let gain = match act {
            Activation::Relu => 2f32.sqrt(),
            Activation::Tanh => 1.0,
        };
        let layers = (0..n)
            .map(|i| {
                Linear::new(
                    sizes[i],
                    sizes[i + 1],
                    if i + 1 == n { out_gain } else { gain },
                    rng,
                )
            })
            .collect();
        Mlp { layers, act }
    }

    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs())
    }

    /// Forward pass; returns the output (also `cache.outs.last()`).
    pub fn forward<'c>(&self, input: Input, cache: &'c mut MlpCache) -> &'c Mat {
        let n = self.layers.len();
        cache.outs.resize(n, Mat::zeros(0, 0));
        for i in 0..n {
            let (done, rest) = cache.outs.split_at_mut(i);
            let y = &mut rest[0];
            match (i, input) {
                (0, Input::OneHot(idx)) => self.layers[0].forward_onehot(idx, y),
                (0, Input::Dense(x)) => self.layers[0].forward(x, y),
                _ => self.layers[i].forward(&done[i - 1], y),
            }
            if i + 1 < n {
                self.act.forward(y);
            }
        }
        &cache.outs[n - 1]
    }

    /// Accumulates parameter gradients for d(loss)/d(output) = `dout`.
    pub fn backward(&mut self, input: Input, cache: &mut MlpCache, dout: &Mat) {
        let n = self.layers.len();
        cache.grad.clone_from(dout);
        for i in (0..n).rev() {
            if i > 0 {
                let x = &cache.outs[i - 1];
                self.layers[i].backward(x, &cache.grad, Some(&mut cache.grad_next));
                self.act.backward(x, &mut cache.grad_next);
                std::mem::swap(&mut cache.grad, &mut cache.grad_next);
            } else {
                match input {
                    Input::OneHot(idx) => self.layers[0].backward_onehot(idx, &cache.grad),
                    Input::Dense(x) => self.layers[0].backward(x, &cache.grad, None),
                }
            }
        }
    }

    pub fn zero_grad(&mut self) {
        self.layers.iter_mut().for_each(Linear::zero_grad);
    }

    /// (value, grad) pairs in a fixed order: w0, b0, w1, b1, …
    pub fn params_mut(&mut self) -> Vec<(&mut Mat, &mut Mat)> {
        self.layers
            .iter_mut()
            .flat_map(|l| [(&mut l.w, &mut l.gw), (&mut l.b, &mut l.gb)])
            .collect()
    }

    pub fn shapes(&self) -> Shapes {
        Shapes(
            self.layers
                .iter()
                .flat_map(|l| [l.w.shape(), l.b.shape()])
                .collect(),
        )
    }

    /// Weights and biases in layer order.
    pub fn tensors(&self) -> Vec<&Mat> {
        self.layers.iter().flat_map(|l| [&l.w, &l.b]).collect()
    }

    pub fn export(&self) -> Params {
        Params::from_tensors(&self.tensors())
    }

    /// Loads weights; the shapes must match exactly.
    pub fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        p.load_into(
            self.layers
                .iter_mut()
                .flat_map(|l| [&mut l.w, &mut l.b])
                .collect(),
        )
    }
}
