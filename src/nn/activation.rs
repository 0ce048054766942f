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
        match self {
            Activation::Relu => dy.iter_mut().zip(y.iter()).for_each(|(d, &v)| {
                if v <= 0.0 {
                    *d = 0.0
                }
            }),
            Activation::Tanh => dy
                .iter_mut()
                .zip(y.iter())
                .for_each(|(d, &v)| *d *= 1.0 - v * v),
        }
    }
}
