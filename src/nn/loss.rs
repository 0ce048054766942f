//! Regression loss of value heads.

use super::{Mat, F};

/// L = mean_i ½(v_i − t_i)² and dL/dv (a column, one row per sample).
pub fn half_mse(v: &[F], targets: &[F]) -> (F, Mat) {
    let n = v.len() as F;
    let mut dv = Mat::zeros(v.len(), 1);
    let mut loss = 0.0;
    for (k, (&v, &t)) in v.iter().zip(targets).enumerate() {
        dv[(k, 0)] = (v - t) / n;
        loss += 0.5 * (v - t).powi(2) / n;
    }
    (loss, dv)
}
