//! `empower`: empowerment-based policy pre-training (Schneider et al., 2025).
//!
//! The algorithm core ([`gridworld`], [`empowerment`]) knows nothing of any
//! middleware; the binary's subcommands are thin layers over it.

pub mod empowerment;
pub mod experiment;
pub mod gridworld;
pub mod nn;
pub mod plot;
pub mod rl;
