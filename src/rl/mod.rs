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
pub mod lag;
pub mod nets;
pub mod pixels;
pub mod ppo;
pub mod reinforce;
pub mod returns;
pub mod rollout;
pub mod seeds;
pub mod train;

pub use env::{EnvConfig, VecEnv};

/// What one update reports (`experiment` writes them to `train.csv` under
/// CleanRL's names: `losses/policy_loss`, `losses/value_loss`,
/// `losses/entropy`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Metrics {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub transitions: usize,
}
