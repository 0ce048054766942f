//! N copies of the gridworld stepped in lockstep (SPEC §1.1): episodes of
//! fixed length, rewards R(s_{t+1}) from a reward map, one-hot observations.

use crate::gridworld::{Gridworld, ACTIONS};
use crate::nn::Rng;
use serde::{Deserialize, Serialize};

/// Environment settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Number of environment copies.
    pub num_envs: usize,
    /// Steps per episode (paper: 32).
    pub episode_length: usize,
    /// Start at the map's `S` if it has one (else uniform over free cells).
    pub use_map_start: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            num_envs: 16,
            episode_length: 32,
            use_map_start: true,
        }
    }
}

/// Vectorised environment over one world and one reward map.
#[derive(Debug, Clone)]
pub struct VecEnv {
    pub world: Gridworld,
    pub reward: Vec<f64>,
    pub cfg: EnvConfig,
    pub states: Vec<usize>,
    pub t: Vec<usize>,
    /// Sum of rewards of the running episode, per env.
    pub running_return: Vec<f64>,
    /// Goal cell (for success rates and RGB observations), if any.
    pub goal: Option<usize>,
    starts: Vec<usize>,
    rng: Rng,
}

/// What one vectorised step returns.
#[derive(Debug, Clone, Default)]
pub struct StepOut {
    pub rewards: Vec<f64>,
    /// Episode ended after this step (time limit); the env was reset.
    pub dones: Vec<bool>,
    /// Returns of episodes that ended at this step.
    pub finished_returns: Vec<f64>,
    /// The state each env reached, before any reset.
    pub next_states: Vec<usize>,
}

impl VecEnv {
    pub fn new(
        world: Gridworld,
        reward: Vec<f64>,
        goal: Option<usize>,
        cfg: EnvConfig,
        seed: u64,
    ) -> VecEnv {
        let starts = match (cfg.use_map_start, world.map.start) {
            (true, Some((r, c))) => vec![world.state_of(r, c).expect("S is free")],
            _ => (0..world.num_states()).collect(),
        };
        let mut rng = Rng::new(seed);
        let states = (0..cfg.num_envs)
            .map(|_| starts[rng.below(starts.len())])
            .collect();
        VecEnv {
            reward,
            states,
            t: vec![0; cfg.num_envs],
            running_return: vec![0.0; cfg.num_envs],
            goal,
            starts,
            rng,
            world,
            cfg,
        }
    }

    pub fn num_envs(&self) -> usize {
        self.cfg.num_envs
    }

    /// The start distribution's support.
    pub fn starts(&self) -> &[usize] {
        &self.starts
    }

    /// Steps every copy; episodes that hit the time limit are reset.
    pub fn step(&mut self, actions: &[usize], out: &mut StepOut) {
        out.rewards.clear();
        out.dones.clear();
        out.finished_returns.clear();
        out.next_states.clear();
        for i in 0..self.cfg.num_envs {
            let s = self
                .world
                .sample_step(self.states[i], ACTIONS[actions[i]], self.rng.uniform());
            let r = self.reward[s];
            self.states[i] = s;
            self.t[i] += 1;
            self.running_return[i] += r;
            out.rewards.push(r);
            out.next_states.push(s);
            let done = self.t[i] >= self.cfg.episode_length;
            out.dones.push(done);
            if done {
                out.finished_returns.push(self.running_return[i]);
                self.running_return[i] = 0.0;
                self.t[i] = 0;
                self.states[i] = self.starts[self.rng.below(self.starts.len())];
            }
        }
    }
}
