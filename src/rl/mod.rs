//! Reinforcement learning on the gridworld: vectorised environments,
//! returns/advantages, one file per algorithm, evaluation, training loops.
//! Nothing here knows about any middleware: a node drives these step by
//! step (collect a rollout with given weights; update from a batch;
//! evaluate given weights).

pub mod actor_critic;
pub mod agent;
pub mod bc;
pub mod dqn;
pub mod env;
pub mod eval;
pub mod pixels;
pub mod ppo;
pub mod reinforce;
pub mod returns;
pub mod rollout;
pub mod state_net;
pub mod train;

pub use env::{EnvConfig, VecEnv};

/// What one update reports (CleanRL-style names in logs: losses/…).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Metrics {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub transitions: usize,
}

/// Where the time of training went (for `empower bench learn`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Timings {
    pub rollout: std::time::Duration,
    pub forward: std::time::Duration,
    pub backward: std::time::Duration,
    pub optimiser: std::time::Duration,
}
