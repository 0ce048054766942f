//! Element-wise activations and their derivatives (in terms of the output).

use super::Mat;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Relu,
    Tanh,
}

impl Activation {
    pub fn forward(self, x: &mut Mat) {
        match self {
            Activation::Relu => x.as_mut_slice().iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Tanh => x.as_mut_slice().iter_mut().for_each(|v| *v = v.tanh()),
        }
    }

    /// dx = dy ⊙ f'(x), with f'(x) written through y = f(x).
    pub fn backward(self, y: &Mat, dy: &mut Mat) {
        let (d, y) = (dy.as_mut_slice(), y.as_slice());
        match self {
            Activation::Relu => d
                .iter_mut()
                .zip(y)
                .for_each(|(d, &v)| *d = if v > 0.0 { *d } else { 0.0 }),
            Activation::Tanh => d.iter_mut().zip(y).for_each(|(d, &v)| *d *= 1.0 - v * v),
        }
    }
}
