//! Every random stream of a run, split from its one root seed with the
//! generator's own stream splitting ([`Rng::stream`], xoshiro256**'s
//! jump): one stream per role, and within a role one per index (a job,
//! [`JobKind`]; a worker id; a cloning step), split once more per env
//! worker. No constant is mixed into a seed. `empower experiment` and the
//! nodes draw from the same roles and indices: a run's phase uses the
//! streams of the experiment job of its kind, so a run and an experiment
//! of one setting train on the same numbers. Streams are shared on
//! purpose only: by phases (or variants) of one kind, whose comparison is
//! then paired, and by env worker 0's actor with the learner's agent.

use crate::nn::Rng;
use crate::rl::agent::PhaseReward;

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An agent's initial weights and its own sampling (index: a [`JobKind`]);
    /// an env worker's actor draws its actions from its share of it.
    Agent = 0,
    /// A training environment's resets and slips (index: a [`JobKind`], split
    /// per worker).
    Env = 1,
    /// The evaluation environment (index: a [`JobKind`]).
    EvalEnv = 2,
    /// Evaluation episodes; an evaluation at step s of its phase uses this
    /// seed XOR s (index: a [`JobKind`]).
    Eval = 3,
    /// Behaviour cloning of π*: index 0 initialises the net, index 1 draws
    /// the (state, action) samples.
    Clone = 4,
    /// A DQN worker's ε-greedy draws (index: worker id). (5 was the
    /// actors' own role before they shared the agent's stream.)
    Explore = 6,
}

/// The stream index of an experiment's job, which a run's phase of the
/// same kind shares: a phase that trains on the intrinsic reward is the
/// pre-training, one that trains on the goal is fine-tuning on that goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    Pretrain,
    /// Fine-tuning on every goal at once (a task per goal).
    AllGoals,
    /// Fine-tuning on this goal state alone.
    Goal(usize),
}

impl JobKind {
    /// The job whose streams a run's phase draws (the run's goal is state
    /// `goal`). Two phases of one kind share streams, as an experiment's
    /// variants of one seed and goal do (their comparison is paired).
    pub fn of_phase(reward: PhaseReward, goal: usize) -> JobKind {
        match reward {
            PhaseReward::Intrinsic => JobKind::Pretrain,
            PhaseReward::Goal => JobKind::Goal(goal),
        }
    }

    pub fn index(self) -> u32 {
        match self {
            JobKind::Pretrain => 0,
            JobKind::AllGoals => 1,
            JobKind::Goal(g) => 2 + g as u32,
        }
    }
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

    /// Worker `w`'s share of stream `index` of `role`: worker 0 draws the
    /// stream itself (what the in-process loop of an experiment draws, so
    /// a run with one worker equals it), worker w > 0 its w-th split.
    pub fn of_worker(&self, role: Role, index: u32, w: u32) -> u64 {
        let seed = self.of(role, index);
        if w == 0 {
            seed
        } else {
            Rng::new(seed).stream(w).next_u64()
        }
    }
}
