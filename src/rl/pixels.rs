//! A Nature-CNN over RGB observations of (agent, goal) pairs: the network
//! PPO and DQN use in the paper (SPEC §1.4). Observations are rendered on
//! demand from the pair, so buffers store two integers, not images.

use crate::gridworld::observation::RgbRenderer;
use crate::gridworld::Gridworld;
use crate::nn::cnn::{nature_layers, CnnNet};
use crate::nn::{Mat, Rng, F};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// CNN settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CnnConfig {
    /// Image pixels per grid cell (1: a 33×33 map is a 33×33 image).
    pub pixels_per_cell: usize,
    /// Convolutions as [out channels, kernel, stride]; empty = the Nature
    /// shapes adapted to the image size (`nn::cnn::nature_layers`).
    pub layers: Vec<[usize; 3]>,
    /// Fully connected layer after the convolutions (Nature CNN: 512).
    pub hidden: usize,
    /// Inference batch limit (bounds the im2col buffers).
    pub chunk: usize,
}

impl Default for CnnConfig {
    fn default() -> Self {
        CnnConfig {
            pixels_per_cell: 1,
            layers: Vec::new(),
            hidden: 512,
            chunk: 256,
        }
    }
}

impl CnnConfig {
    /// The convolution stack for this world, or why there is none.
    pub fn layers_for(&self, world: &Gridworld) -> Result<Vec<(usize, usize, usize)>, String> {
        let (h, w) = (
            world.map.rows * self.pixels_per_cell.max(1),
            world.map.cols * self.pixels_per_cell.max(1),
        );
        if !self.layers.is_empty() {
            let (mut hh, mut ww) = (h, w);
            for &[_, k, s] in &self.layers {
                if k == 0 || s == 0 || k > hh || k > ww {
                    return Err(format!(
                        "cnn.layers: kernel {k} stride {s} does not fit a {hh}×{ww} input"
                    ));
                }
                (hh, ww) = ((hh - k) / s + 1, (ww - k) / s + 1);
            }
            return Ok(self.layers.iter().map(|&[c, k, s]| (c, k, s)).collect());
        }
        nature_layers(h, w).map(|l| l.to_vec()).ok_or_else(|| {
            format!("cnn: a {h}×{w} image is too small for the Nature CNN (needs ≥ 7 px); raise cnn.pixels_per_cell")
        })
    }
}

/// CNN + renderer; `forward` keeps the batch for `backward`.
#[derive(Debug, Clone)]
pub struct PixelNet {
    pub net: CnnNet,
    pub renderer: Arc<RgbRenderer>,
    chunk: usize,
    x: Mat,
}

impl PixelNet {
    /// Panics only on a config `CnnConfig::layers_for` rejects (validated
    /// before any run starts).
    pub fn new(
        world: &Gridworld,
        cfg: &CnnConfig,
        outputs: usize,
        out_gain: F,
        rng: &mut Rng,
    ) -> PixelNet {
        let renderer = Arc::new(RgbRenderer::new(world, cfg.pixels_per_cell));
        let layers = cfg.layers_for(world).expect("validated CNN config");
        let net = CnnNet::new(
            renderer.shape(),
            &layers,
            &[cfg.hidden],
            outputs,
            out_gain,
            rng,
        );
        PixelNet {
            net,
            renderer,
            chunk: cfg.chunk.max(1),
            x: Mat::zeros(0, 0),
        }
    }

    /// Observations as rows of a batch.
    pub fn render(&self, states: &[usize], goals: &[Option<usize>]) -> Mat {
        let d = self.renderer.len();
        let mut buf = vec![0.0; states.len() * d];
        for (i, (&s, &g)) in states.iter().zip(goals).enumerate() {
            self.renderer.fill(s, g, &mut buf[i * d..(i + 1) * d]);
        }
        Mat::from_row_slice(states.len(), d, &buf)
    }

    /// Forward on a training batch (kept for `backward`).
    pub fn forward(&mut self, states: &[usize], goals: &[Option<usize>]) -> &Mat {
        self.x = self.render(states, goals);
        self.net.forward(&self.x)
    }

    /// Zeroes gradients, then backward of `dout` through the last `forward`.
    pub fn backward(&mut self, dout: &Mat) {
        self.net.zero_grad();
        let x = std::mem::replace(&mut self.x, Mat::zeros(0, 0));
        self.net.backward(&x, dout);
        self.x = x;
    }

    /// The last hidden layer's activations and the outputs for any number
    /// of observations, in chunks.
    pub fn hidden_and_outputs(&mut self, states: &[usize], goals: &[Option<usize>]) -> (Mat, Mat) {
        let (mut hidden, mut out) = (Vec::new(), Vec::new());
        for start in (0..states.len()).step_by(self.chunk) {
            let end = (start + self.chunk).min(states.len());
            let x = self.render(&states[start..end], &goals[start..end]);
            out.push(self.net.forward(&x).clone());
            hidden.push(self.net.last_hidden().cloned().unwrap_or_else(|| x.clone()));
        }
        (stack(&hidden), stack(&out))
    }

    /// Outputs for any number of observations, in chunks.
    pub fn infer(&mut self, states: &[usize], goals: &[Option<usize>]) -> Mat {
        let outs = self.net.head.outputs();
        let mut y = Mat::zeros(states.len(), outs);
        for start in (0..states.len()).step_by(self.chunk) {
            let end = (start + self.chunk).min(states.len());
            let x = self.render(&states[start..end], &goals[start..end]);
            let o = self.net.forward(&x);
            for i in 0..end - start {
                for j in 0..outs {
                    y[(start + i, j)] = o[(i, j)];
                }
            }
        }
        y
    }
}

/// Row blocks stacked into one matrix.
fn stack(blocks: &[Mat]) -> Mat {
    let cols = blocks.first().map_or(0, |b| b.ncols());
    let rows = blocks.iter().map(|b| b.nrows()).sum();
    let mut m = Mat::zeros(rows, cols);
    let mut r = 0;
    for b in blocks {
        m.rows_mut(r, b.nrows()).copy_from(b);
        r += b.nrows();
    }
    m
}
