//! Every random stream of a run, split from its one root seed with the
//! generator's own stream splitting ([`Rng::stream`], xoshiro256**'s
//! jump): one stream per role, and within a role one per index (a phase,
//! a fine-tuning job, a worker). No two uses share a stream, and no
//! constant is mixed into a seed. `empower experiment` and the nodes draw
//! from the same roles.

use crate::nn::Rng;

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An agent's initial weights and its own sampling (index: a phase of
    /// a run, or a job of an experiment).
    Agent = 0,
    /// A training environment's resets and slips (index: a worker, or a
    /// job).
    Env = 1,
    /// The evaluation environment (index: a job; 0 for a run).
    EvalEnv = 2,
    /// Evaluation episodes; an evaluation at step s of its phase uses this
    /// seed XOR s (index as for `EvalEnv`).
    Eval = 3,
    /// Behaviour cloning of π*: index 0 initialises the net, index 1 draws
    /// the (state, action) samples.
    Clone = 4,
    /// An env worker's actor: its action sampling (index: worker id).
    Worker = 5,
    /// A DQN worker's ε-greedy draws (index: worker id).
    Explore = 6,
}

/// The streams of one root seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seeds {
    root: u64,
}

impl Seeds {
    pub fn new(root: u64) -> Seeds {
        Seeds { root }
    }

    /// The seed of stream `index` of `role`: the role's stream of the root
    /// generator seeds a generator whose `index`-th stream gives the seed.
    pub fn of(&self, role: Role, index: u32) -> u64 {
        let role_seed = Rng::new(self.root).stream(role as u32).next_u64();
        Rng::new(role_seed).stream(index).next_u64()
    }
}
