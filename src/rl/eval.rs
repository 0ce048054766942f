//! Evaluation (SPEC §1.3): episodes with given weights; mean return, its
//! fraction of the optimal return (value iteration), success rate, length.

use super::env::VecEnv;
use crate::gridworld::value_iteration::optimal_values;
use crate::gridworld::ACTIONS;
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{Rng, F};
use serde::{Deserialize, Serialize};

/// How evaluation picks actions (SPEC §1.3: the paper does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalPolicy {
    /// The most likely action (ties: the first); the default.
    #[default]
    Greedy,
    /// An action drawn from the policy's distribution.
    Sample,
}

impl EvalPolicy {
    pub fn name(self) -> &'static str {
        match self {
            EvalPolicy::Greedy => "greedy",
            EvalPolicy::Sample => "sample",
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Evaluation {
    /// Environment steps of training when evaluated.
    pub env_steps: u64,
    pub mean_return: f64,
    /// Expected optimal return over the same start distribution.
    pub optimal_return: f64,
    /// mean_return / optimal_return.
    pub fraction_of_optimal: f64,
    /// Episodes that reached the goal (NaN without a goal).
    pub success_rate: f64,
    /// Mean steps to first reach the goal (episode length if never).
    pub episode_length: f64,
}

/// Runs `episodes` episodes (one per start drawn from the env's start
/// distribution) with a per-state action distribution `probs`; greedy
/// (argmax) when `deterministic`.
pub fn evaluate(
    env: &VecEnv,
    probs: &[[F; NUM_ACTIONS]],
    episodes: usize,
    deterministic: bool,
    seed: u64,
    env_steps: u64,
) -> Evaluation {
    evaluate_with(env, episodes, deterministic, seed, env_steps, |s, _| {
        s.iter().map(|&s| probs[s]).collect()
    })
}

/// Evaluation with any policy `policy(states, goals) -> distributions`.
/// The episodes run in lockstep (one batched policy call per time step);
/// each draws its start and, in a multi-task env, its task.
pub fn evaluate_with(
    env: &VecEnv,
    episodes: usize,
    deterministic: bool,
    seed: u64,
    env_steps: u64,
    mut policy: impl FnMut(&[usize], &[Option<usize>]) -> Vec<[F; NUM_ACTIONS]>,
) -> Evaluation {
    let world = &env.world;
    let mut rng = Rng::new(seed);
    let horizon = env.cfg.episode_length;
    let starts = env.starts();
    let episodes = episodes.max(1);
    let mut states = Vec::with_capacity(episodes);
    let mut tasks = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        states.push(starts[rng.below(starts.len())]);
        tasks.push(if env.tasks.len() > 1 {
            rng.below(env.tasks.len())
        } else {
            0
        });
    }
    // Optimal return of each task used, averaged over the start distribution.
    let mut optimal_of: Vec<Option<f64>> = vec![None; env.tasks.len()];
    let mut optimal = 0.0;
    for &k in &tasks {
        let o = *optimal_of[k].get_or_insert_with(|| {
            let v = optimal_values(world, &env.tasks[k].reward, horizon, 1.0);
            starts.iter().map(|&s| v[s]).sum::<f64>() / starts.len() as f64
        });
        optimal += o / episodes as f64;
    }
    let goals: Vec<Option<usize>> = tasks.iter().map(|&k| env.tasks[k].goal).collect();
    let mut reached: Vec<Option<usize>> = vec![None; episodes];
    let mut total = 0.0;
    for t in 0..horizon {
        let p = policy(&states, &goals);
        for e in 0..episodes {
            let a = if deterministic {
                (0..NUM_ACTIONS)
                    .max_by(|&i, &j| p[e][i].total_cmp(&p[e][j]))
                    .unwrap_or(4)
            } else {
                rng.categorical(&p[e])
            };
            let s = world.sample_step(states[e], ACTIONS[a], rng.uniform());
            states[e] = s;
            total += env.tasks[tasks[e]].reward[s];
            if reached[e].is_none() && goals[e] == Some(s) {
                reached[e] = Some(t + 1);
            }
        }
    }
    let mean = total / episodes as f64;
    let has_goal = goals.iter().any(Option::is_some);
    Evaluation {
        env_steps,
        mean_return: mean,
        optimal_return: optimal,
        fraction_of_optimal: if optimal > 0.0 {
            mean / optimal
        } else {
            f64::NAN
        },
        success_rate: if has_goal {
            reached.iter().filter(|r| r.is_some()).count() as f64 / episodes as f64
        } else {
            f64::NAN
        },
        episode_length: reached
            .iter()
            .map(|r| r.unwrap_or(horizon) as f64)
            .sum::<f64>()
            / episodes as f64,
    }
}

/// Evaluation schedule.
#[derive(Debug, Clone, Copy)]
pub struct EvalSpec {
    /// Evaluate every this many environment steps (paper: 25,000).
    pub every: u64,
    /// Episodes per evaluation (paper: 5 for REINFORCE/AC).
    pub episodes: usize,
    /// Greedy actions during evaluation.
    pub deterministic: bool,
    pub seed: u64,
}

impl EvalSpec {
    /// The seed of the evaluation at `steps` of a phase (the evaluator
    /// node seeds its evaluations the same way).
    pub fn seed_at(&self, steps: u64) -> u64 {
        self.seed ^ steps
    }
}

/// When evaluations happen (SPEC §1.3): within a phase, the first
/// weights at or past every multiple of `every` phase steps (step 0
/// included) and the phase's last weights. One per phase; the learner node
/// follows it and marks those weights `evaluate`, and the in-process
/// training loops (`train_on_policy`, `train_dqn`) evaluate by it.
#[derive(Debug, Clone)]
pub struct EvalSchedule {
    next: u64,
    every: u64,
}

impl EvalSchedule {
    pub fn new(every: u64) -> EvalSchedule {
        EvalSchedule {
            next: 0,
            every: every.max(1),
        }
    }

    /// Whether weights at `steps` of the phase's `total` are due.
    pub fn due(&self, steps: u64, total: u64) -> bool {
        steps >= self.next || steps >= total
    }

    /// Continues a phase whose points up to `steps` were evaluated
    /// already (a restarted learner).
    pub fn resume(&mut self, steps: u64) {
        self.done(steps);
    }

    /// Marks the evaluation at `steps` done.
    pub fn done(&mut self, steps: u64) {
        while self.next <= steps {
            self.next += self.every;
        }
    }

    /// [`Self::due`], and if so [`Self::done`].
    pub fn take(&mut self, steps: u64, total: u64) -> bool {
        let due = self.due(steps, total);
        if due {
            self.done(steps);
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::EvalSchedule;

    /// Updates of 96 steps over a 1000-step phase, evaluating every 250:
    /// the first weights at or past 0, 250, 500, 750 and the last (1056 is
    /// past the end); with `every` 300 the last weights (1056) are due
    /// although no multiple of 300 falls between 960 and them.
    #[test]
    fn eval_schedule_picks_the_first_weights_past_each_point() {
        let mut s = EvalSchedule::new(250);
        let due: Vec<u64> = (0..12)
            .map(|k| k * 96)
            .filter(|&t| s.take(t, 1000))
            .collect();
        assert_eq!(due, vec![0, 288, 576, 768, 1056]);
        let mut s = EvalSchedule::new(300);
        let due: Vec<u64> = (0..12)
            .map(|k| k * 96)
            .filter(|&t| s.take(t, 1000))
            .collect();
        assert_eq!(due, vec![0, 384, 672, 960, 1056]);
        // A restart that had evaluated through 288 continues at 576.
        let mut r = EvalSchedule::new(250);
        r.resume(288);
        let due: Vec<u64> = (2..12)
            .map(|k| k * 96)
            .filter(|&t| r.take(t, 1000))
            .collect();
        assert_eq!(due, vec![576, 768, 1056]);
    }
}
