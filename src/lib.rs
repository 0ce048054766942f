//! `empower`: empowerment-based policy pre-training (Schneider et al., 2025).
//!
//! The algorithm core ([`gridworld`], [`empowerment`]) knows nothing of any
//! middleware; the binary's subcommands are thin layers over it.

pub mod bag;
pub mod empowerment;
pub mod experiment;
pub mod gridworld;
pub mod launch;
pub mod msgs;
pub mod nn;
pub mod nodes;
pub mod plot;
pub mod rl;
pub mod security;
pub mod transport;
