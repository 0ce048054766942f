//! The one-hot nets of the gridworld learners, initialised as the paper's
//! code does: a policy's logits start near uniform (output gain 0.01),
//! values and Q-values at gain 1.

use crate::gridworld::NUM_ACTIONS;
use crate::nn::{Activation, Head, OneHotNet, Rng};

/// A policy: one logit per action.
pub fn policy_net(n_states: usize, hidden: &[usize], act: Activation, rng: &mut Rng) -> OneHotNet {
    OneHotNet::new(n_states, hidden, NUM_ACTIONS, Head::Softmax, act, 0.01, rng)
}

/// A state value (a critic or a baseline).
pub fn value_net(n_states: usize, hidden: &[usize], act: Activation, rng: &mut Rng) -> OneHotNet {
    OneHotNet::new(n_states, hidden, 1, Head::Linear, act, 1.0, rng)
}

/// Q-values: one per action.
pub fn q_net(n_states: usize, hidden: &[usize], act: Activation, rng: &mut Rng) -> OneHotNet {
    OneHotNet::new(n_states, hidden, NUM_ACTIONS, Head::Linear, act, 1.0, rng)
}
