//! N copies of the gridworld stepped in lockstep (SPEC §1.1): episodes of
//! fixed length, rewards R(s_{t+1}) from a reward map. A task is a goal and
//! its reward map; with several tasks each episode draws one uniformly (the
//! PPO/DQN fine-tuning protocol, where the goal is drawn in the image).

use crate::gridworld::rewards::{goal_reward, GoalReward};
use crate::gridworld::{Gridworld, ACTIONS};
use crate::nn::Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A reward map and the goal it rewards (none for intrinsic rewards).
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub goal: Option<usize>,
    pub reward: Vec<f64>,
}

impl Task {
    /// One task per goal cell, with that goal's reward.
    pub fn goals(world: &Gridworld, goals: &[usize], kind: GoalReward) -> Vec<Task> {
        goals
            .iter()
            .map(|&g| Task {
                goal: Some(g),
                reward: goal_reward(world, g, kind),
            })
            .collect()
    }
}

/// The states an episode starts from, uniformly: the map's `S` when the
/// config asks for it and the map has one, else every free cell.
pub fn start_states(world: &Gridworld, cfg: &EnvConfig) -> Vec<usize> {
    match (cfg.use_map_start, world.map.start) {
        (true, Some((r, c))) => vec![world.state_of(r, c).expect("S is free")],
        _ => (0..world.num_states()).collect(),
    }
}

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

/// Vectorised environment over one world and one or more tasks.
#[derive(Debug, Clone)]
pub struct VecEnv {
    pub world: Gridworld,
    /// Tasks; each episode draws one uniformly (always task 0 if only one).
    pub tasks: Arc<Vec<Task>>,
    pub cfg: EnvConfig,
    pub states: Vec<usize>,
    /// Task index of each env's running episode.
    pub task: Vec<usize>,
    pub t: Vec<usize>,
    /// Sum of rewards of the running episode, per env.
    pub running_return: Vec<f64>,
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
    /// The goal of each env's transition (before any reset).
    pub goals: Vec<Option<usize>>,
}

impl VecEnv {
    /// One fixed task.
    pub fn new(
        world: Gridworld,
        reward: Vec<f64>,
        goal: Option<usize>,
        cfg: EnvConfig,
        seed: u64,
    ) -> VecEnv {
        VecEnv::with_tasks(world, Arc::new(vec![Task { goal, reward }]), cfg, seed)
    }

    /// A task drawn uniformly per episode (`tasks` must not be empty).
    pub fn with_tasks(
        world: Gridworld,
        tasks: Arc<Vec<Task>>,
        cfg: EnvConfig,
        seed: u64,
    ) -> VecEnv {
        assert!(!tasks.is_empty(), "VecEnv needs at least one task");
        let starts = start_states(&world, &cfg);
        let mut rng = Rng::new(seed);
        let mut states = Vec::with_capacity(cfg.num_envs);
        let mut task = Vec::with_capacity(cfg.num_envs);
        for _ in 0..cfg.num_envs {
            states.push(starts[rng.below(starts.len())]);
            task.push(draw_task(&mut rng, tasks.len()));
        }
        VecEnv {
            tasks,
            states,
            task,
            t: vec![0; cfg.num_envs],
            running_return: vec![0.0; cfg.num_envs],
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

    /// The goal each env currently shows.
    pub fn goals(&self) -> Vec<Option<usize>> {
        self.task.iter().map(|&k| self.tasks[k].goal).collect()
    }

    /// The reward map of a single-task env (task 0 otherwise).
    pub fn reward(&self) -> &[f64] {
        &self.tasks[0].reward
    }

    /// Steps every copy; episodes that hit the time limit are reset.
    pub fn step(&mut self, actions: &[usize], out: &mut StepOut) {
        out.rewards.clear();
        out.dones.clear();
        out.finished_returns.clear();
        out.next_states.clear();
        out.goals.clear();
        for i in 0..self.cfg.num_envs {
            let s = self
                .world
                .sample_step(self.states[i], ACTIONS[actions[i]], self.rng.uniform());
            let task = &self.tasks[self.task[i]];
            let r = task.reward[s];
            out.goals.push(task.goal);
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
                self.task[i] = draw_task(&mut self.rng, self.tasks.len());
            }
        }
    }
}

/// Single-task envs draw nothing, so their random stream is unchanged.
fn draw_task(rng: &mut Rng, n: usize) -> usize {
    if n > 1 {
        rng.below(n)
    } else {
        0
    }
}
