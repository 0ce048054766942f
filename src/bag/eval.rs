//! `bag eval`: every recorded policy version evaluated again, on another
//! goal, map or slip: how a recorded (pre-trained) policy transfers.
//!
//! Each weights message of the run (streamed, one at a time) is loaded into
//! the run's algorithm and evaluated on the goal task of the chosen world
//! with the evaluator's own function and seeds
//! ([`crate::nodes::evaluator::evaluate_params`]), so on the run's own goal
//! and map the fine-tuning phases' results equal the recorded evaluations.

use super::params::{learner_params, RecordedParamsError};
use super::{BagError, BagReader};
use crate::gridworld::rewards::{goal_reward, GoalReward};
use crate::gridworld::Gridworld;
use crate::msgs::{Message, PolicyWeights};
use crate::nodes::evaluator::{eval_env, evaluate_params};
use crate::nodes::DONE;
use crate::rl::agent::Agent;
use crate::rl::env::Task;
use crate::rl::seeds::JobKind;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error(transparent)]
    Params(#[from] RecordedParamsError),
    #[error("map {map}: {message}")]
    Map { map: String, message: String },
    #[error("goal [{0}, {1}] is not a free cell of map {2}")]
    Goal(usize, usize, String),
    #[error("the recorded weights of version {version} do not fit map {map} ({states} states): {message}")]
    Weights {
        version: u64,
        map: String,
        states: usize,
        message: String,
    },
    #[error("{topic}: {message}")]
    Decode { topic: String, message: String },
}

/// What to evaluate on (`None`: the run's own).
#[derive(Debug, Clone, Default)]
pub struct Transfer {
    pub goal: Option<[usize; 2]>,
    pub map: Option<String>,
    pub slip: Option<f64>,
    pub episodes: Option<usize>,
    /// Only these phases (empty: all).
    pub phases: Vec<String>,
}

/// One re-evaluated weights message.
#[derive(Debug, Clone)]
pub struct EvalRow {
    pub phase: String,
    pub policy_version: u64,
    pub env_steps: u64,
    pub phase_env_steps: u64,
    pub result: crate::rl::eval::Evaluation,
}

/// The world and goal evaluated on.
#[derive(Debug, Clone)]
pub struct Setting {
    pub map: String,
    pub slip: f64,
    pub goal: [usize; 2],
    pub episodes: usize,
}

/// Re-evaluates every recorded weights message of `files` (one bag's
/// files, in order) under `t`; `params` overrides the recorded learner
/// parameters. `progress` sees each row as it is made.
pub fn reevaluate(
    files: &[PathBuf],
    params: Option<&Path>,
    t: &Transfer,
    mut progress: impl FnMut(&EvalRow),
) -> Result<(Setting, Vec<EvalRow>), EvalError> {
    let mut run = learner_params(files, params)?.run;
    if let Some(m) = &t.map {
        run.map = m.clone();
    }
    if let Some(s) = t.slip {
        run.slip = s;
    }
    if let Some(e) = t.episodes {
        run.eval_episodes = e;
    }
    let goal = t.goal.unwrap_or(run.goal);
    let world = Gridworld::load(&run.map, run.slip).map_err(|e| EvalError::Map {
        map: run.map.clone(),
        message: e.to_string(),
    })?;
    let g = world
        .state_of(goal[0], goal[1])
        .ok_or_else(|| EvalError::Goal(goal[0], goal[1], run.map.clone()))?;
    let task = Task {
        goal: Some(g),
        reward: goal_reward(&world, g, GoalReward::Dense),
    };
    // Seeded as the evaluator seeds a phase on this goal.
    let job = JobKind::Goal(g);
    let env = eval_env(&run, &world, task, job);
    let mut agent = Agent::new(run.algorithm, run.configs(), &world, run.seed);
    let mut rows = Vec::new();
    let mut seen = BTreeSet::new();
    for f in files {
        for m in BagReader::open(f)? {
            let ours = super::peek_header(&m.data).is_some_and(|h| h.run_id == run.run_id);
            if !(ours && m.topic.ends_with("/policy")) {
                continue;
            }
            let mut w = PolicyWeights::decode(&m.data).map_err(|e| EvalError::Decode {
                topic: m.topic.clone(),
                message: e.to_string(),
            })?;
            if w.phase == DONE
                || !(t.phases.is_empty() || t.phases.contains(&w.phase))
                || !seen.insert(w.policy_version)
            {
                continue;
            }
            let version = w.policy_version;
            let weights_err = |message: String| EvalError::Weights {
                version,
                map: run.map.clone(),
                states: world.num_states(),
                message,
            };
            let p = w.take_params().map_err(|e| weights_err(e.to_string()))?;
            let result = evaluate_params(&mut agent, &env, &run, &p, w.phase_env_steps, job)
                .map_err(|e| weights_err(e.to_string()))?;
            let row = EvalRow {
                phase: w.phase.clone(),
                policy_version: w.policy_version,
                env_steps: w.env_steps,
                phase_env_steps: w.phase_env_steps,
                result,
            };
            progress(&row);
            rows.push(row);
        }
    }
    Ok((
        Setting {
            map: run.map,
            slip: run.slip,
            goal,
            episodes: run.eval_episodes,
        },
        rows,
    ))
}
