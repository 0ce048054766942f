//! Nature-CNN encoder (Mnih et al. 2015: 3 convolutions + a 512-unit fully
//! connected layer) with an MLP head, adapted to the image size.

use super::conv::Conv2d;
use super::{Activation, Input, Mat, Mlp, MlpCache, ParamError, Params, Rng, F};

/// (out channels, kernel, stride) of the three convolutions for an image of
/// `h` × `w` pixels. Nature (8/4, 4/2, 3/1) needs ≥ 36 px (84 px gives
/// 20 → 9 → 7). Smaller images keep the channels and the shrink-then-refine
/// pattern with smaller kernels and strides: (5/2, 3/2, 3/1) from 20 px (the
/// 33-cell paper map at 1 px per cell gives 15 → 7 → 5, 1600 features);
/// (4/2, 3/1, 3/1) from 12 px (13 px gives 5 → 3 → 1); (3/1, 3/1, 3/1)
/// from 7 px. Below 7 px there is no sensible stack.
pub fn nature_layers(h: usize, w: usize) -> Option<[(usize, usize, usize); 3]> {
    let m = h.min(w);
    if m >= 36 {
        Some([(32, 8, 4), (64, 4, 2), (64, 3, 1)])
    } else if m >= 20 {
        Some([(32, 5, 2), (64, 3, 2), (64, 3, 1)])
    } else if m >= 12 {
        Some([(32, 4, 2), (64, 3, 1), (64, 3, 1)])
    } else if m >= 7 {
        Some([(32, 3, 1), (64, 3, 1), (64, 3, 1)])
    } else {
        None
    }
}

#[derive(Debug, Clone)]
pub struct CnnNet {
    pub convs: Vec<Conv2d>,
    /// flatten → hidden (ReLU) → outputs.
    pub head: Mlp,
    acts: Vec<Mat>,
    head_cache: MlpCache,
}

impl CnnNet {
    /// Image (channels, height, width); `layers` as (out channels, kernel,
    /// stride); `hidden` e.g. [512].
    pub fn new(
        (ch, h, w): (usize, usize, usize),
        layers: &[(usize, usize, usize)],
        hidden: &[usize],
        outputs: usize,
        out_gain: F,
        rng: &mut Rng,
    ) -> CnnNet {
        let mut convs = Vec::new();
        let (mut c, mut hh, mut ww) = (ch, h, w);
        for &(oc, k, s) in layers {
            let conv = Conv2d::new(c, hh, ww, oc, k, s, rng);
            (c, hh, ww) = (oc, conv.out_h(), conv.out_w());
            convs.push(conv);
        }
        let mut sizes = vec![c * hh * ww];
        sizes.extend_from_slice(hidden);
        sizes.push(outputs);
        CnnNet {
            convs,
            head: Mlp::new(&sizes, Activation::Relu, out_gain, rng),
            acts: Vec::new(),
            head_cache: MlpCache::default(),
        }
    }

    /// Forward on a batch of CHW images (rows); returns the head's output.
    pub fn forward(&mut self, x: &Mat) -> &Mat {
        self.acts.resize(self.convs.len(), Mat::zeros(0, 0));
        for i in 0..self.convs.len() {
            let (done, rest) = self.acts.split_at_mut(i);
            let input = if i == 0 { x } else { &done[i - 1] };
            self.convs[i].forward(input, &mut rest[0]);
            Activation::Relu.forward(&mut rest[0]);
        }
        let feat = self.acts.last().unwrap_or(x);
        self.head.forward(Input::Dense(feat), &mut self.head_cache)
    }

    /// The last hidden layer's activations (after its ReLU) of the last
    /// `forward`: the features the output layer reads.
    pub fn last_hidden(&self) -> Option<&Mat> {
        let n = self.head_cache.outs.len();
        (n >= 2).then(|| &self.head_cache.outs[n - 2])
    }

    /// Backward after `forward` on the same batch; gradients accumulate.
    pub fn backward(&mut self, x: &Mat, dout: &Mat) {
        let n = self.convs.len();
        // The head's input gradient: its first layer's dx.
        let feat = if n > 0 {
            self.acts[n - 1].clone()
        } else {
            x.clone()
        };
        let mut dfeat =
            head_backward_with_input_grad(&mut self.head, &feat, &mut self.head_cache, dout);
        for i in (0..n).rev() {
            Activation::Relu.backward(&self.acts[i], &mut dfeat);
            // Each convolution kept its own im2col from the forward pass.
            if i > 0 {
                let mut dx = Mat::zeros(0, 0);
                self.convs[i].backward(&dfeat, Some(&mut dx));
                dfeat = dx;
            } else {
                self.convs[i].backward(&dfeat, None);
            }
        }
    }

    pub fn zero_grad(&mut self) {
        self.convs.iter_mut().for_each(Conv2d::zero_grad);
        self.head.zero_grad();
    }

    /// Parameter tensors: convolutions (w, b) first, then the head.
    pub fn tensors(&self) -> Vec<&Mat> {
        let mut v: Vec<&Mat> = self.convs.iter().flat_map(|c| [&c.w, &c.b]).collect();
        v.extend(self.head.tensors());
        v
    }

    pub fn export(&self) -> Params {
        Params::from_tensors(&self.tensors())
    }

    /// Loads weights; the shapes must match exactly.
    pub fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        p.load_into(self.params_mut().into_iter().map(|(w, _)| w).collect())
    }

    /// (value, grad) pairs: convolutions first, then the head.
    pub fn params_mut(&mut self) -> Vec<(&mut Mat, &mut Mat)> {
        let mut v: Vec<(&mut Mat, &mut Mat)> = self
            .convs
            .iter_mut()
            .flat_map(|c| [(&mut c.w, &mut c.gw), (&mut c.b, &mut c.gb)])
            .collect();
        v.extend(self.head.params_mut());
        v
    }
}

/// MLP backward that also returns d(loss)/d(input) of the first layer.
fn head_backward_with_input_grad(head: &mut Mlp, x: &Mat, cache: &mut MlpCache, dout: &Mat) -> Mat {
    // Backward through layers 1.. with the MLP, then layer 0 by hand to
    // get its input gradient.
    let n = head.layers.len();
    let mut grad = dout.clone();
    for i in (1..n).rev() {
        let inp = cache.outs[i - 1].clone();
        let mut dx = Mat::zeros(0, 0);
        head.layers[i].backward(&inp, &grad, Some(&mut dx));
        head.act.backward(&inp, &mut dx);
        grad = dx;
    }
    let mut dx = Mat::zeros(0, 0);
    head.layers[0].backward(x, &grad, Some(&mut dx));
    dx
}
