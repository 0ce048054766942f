use empower::nn::{gemm, Mat, View};
use std::time::Instant;
fn main() {
    for (m, k, n) in [
        (835, 256, 256),
        (512, 256, 256),
        (16, 256, 256),
        (256, 835, 256),
    ] {
        let a = Mat::from_fn(m, k, |i, j| ((i * 7 + j) % 13) as f32 * 0.01);
        let b = Mat::from_fn(k, n, |i, j| ((i * 3 + j) % 11) as f32 * 0.01);
        let mut c = Mat::zeros(m, n);
        gemm(1.0, View::of(&a), View::of(&b), 0.0, &mut c);
        let reps = 200;
        let t = Instant::now();
        for _ in 0..reps {
            gemm(1.0, View::of(&a), View::of(&b), 0.0, &mut c);
        }
        let s = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "{m}x{k}x{n}: {:.3} ms, {:.1} GFLOP/s",
            s * 1e3,
            2.0 * (m * k * n) as f64 / s / 1e9
        );
    }
}
