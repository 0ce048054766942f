//! The project's seeded random stream: rand_xoshiro's xoshiro256**, seeded
//! from a u64 through SplitMix64 (`SeedableRng::seed_from_u64`), so every
//! run is a function of its seed. The samplers on top (uniform, below,
//! Box–Muller normal, categorical) are ours and fixed: changing any of them
//! would change every recorded result (`tests/nn.rs` pins the stream).

use rand::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256StarStar;

#[derive(Debug, Clone)]
pub struct Rng(Xoshiro256StarStar);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(Xoshiro256StarStar::seed_from_u64(seed))
    }

    /// The `k`-th of 2^128 non-overlapping streams of this generator's
    /// sequence (`k` jumps of 2^128 steps each), e.g. one per worker.
    pub fn stream(&self, k: u32) -> Rng {
        let mut r = self.clone();
        for _ in 0..k {
            r.0.jump();
        }
        r
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// Samples an index from probabilities (need not be normalised exactly).
    pub fn categorical(&mut self, probs: &[f32]) -> usize {
        let total: f32 = probs.iter().sum();
        let mut u = self.uniform() as f32 * total;
        for (i, &p) in probs.iter().enumerate() {
            if u < p {
                return i;
            }
            u -= p;
        }
        probs.len() - 1
    }
}
