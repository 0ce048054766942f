//! The floor under every fine-tuning AUC: what a policy that never moves
//! scores, as a fraction of the optimal return from the same starts. On the
//! dense goal reward it is far from 0 (standing still earns the start's
//! reward every step), so an AUC is read against it, not against 0.

use super::config::ExperimentConfig;
use super::results::EvalRow;
use crate::gridworld::rewards::goal_reward;
use crate::gridworld::value_iteration::optimal_values;
use crate::gridworld::Gridworld;
use crate::rl::env::start_states;
use std::collections::{BTreeMap, BTreeSet};

/// The never-moving policy's expected return over `starts` (it earns
/// R(s) at each of `horizon` steps) divided by the optimal expected return
/// over the same starts (value iteration, undiscounted, as evaluation).
pub fn floor_fraction(world: &Gridworld, reward: &[f64], horizon: usize, starts: &[usize]) -> f64 {
    let v = optimal_values(world, reward, horizon, 1.0);
    let stay: f64 = starts.iter().map(|&s| horizon as f64 * reward[s]).sum();
    let best: f64 = starts.iter().map(|&s| v[s]).sum();
    if best > 0.0 {
        stay / best
    } else {
        f64::NAN
    }
}

/// The floor per goal cell of `goals` under `cfg`'s goal reward, episode
/// length and starts.
pub fn goal_floors(
    cfg: &ExperimentConfig,
    world: &Gridworld,
    goals: &[usize],
) -> BTreeMap<(usize, usize), f64> {
    let starts = start_states(world, &cfg.env);
    goals
        .iter()
        .map(|&g| {
            let reward = goal_reward(world, g, cfg.goal_reward);
            let f = floor_fraction(world, &reward, cfg.env.episode_length, &starts);
            (world.cells[g], f)
        })
        .collect()
}

/// A run of a table: variant, seed, goal cell.
type RunOf<'a> = (&'a str, u64, Option<(usize, usize)>);

/// The floor of a results table: the mean over its runs of each run's
/// goal's floor (runs whose goal is drawn per episode count the mean over
/// every goal of the plan, `all_goals`). A goal that is not a free cell of
/// the map (a results file of another map) is an error naming it.
pub fn rows_floor(
    cfg: &ExperimentConfig,
    world: &Gridworld,
    all_goals: &[usize],
    rows: &[EvalRow],
) -> Result<f64, String> {
    let runs: BTreeSet<RunOf> = rows
        .iter()
        .map(|r| (r.variant.as_str(), r.seed, r.goal))
        .collect();
    mean_floor(cfg, world, all_goals, runs.iter().map(|r| r.2))
}

/// The mean floor over runs given by their goal cells (`None`: drawn per
/// episode from `all_goals`).
pub fn mean_floor(
    cfg: &ExperimentConfig,
    world: &Gridworld,
    all_goals: &[usize],
    run_goals: impl Iterator<Item = Option<(usize, usize)>>,
) -> Result<f64, String> {
    let run_goals: Vec<Option<(usize, usize)>> = run_goals.collect();
    let mut cells = Vec::new();
    for &(row, col) in run_goals.iter().flatten() {
        let g = world.state_of(row, col).ok_or_else(|| {
            format!(
                "goal [{row}, {col}] is not a free cell of map {}",
                world.map.name
            )
        })?;
        cells.push(g);
    }
    cells.sort_unstable();
    cells.dedup();
    let floors = goal_floors(cfg, world, &cells);
    let mut drawn = None;
    let mut total = 0.0;
    for goal in &run_goals {
        total += match goal {
            Some(cell) => floors[cell],
            None => *drawn.get_or_insert_with(|| {
                let all = goal_floors(cfg, world, all_goals);
                all.values().sum::<f64>() / all.len().max(1) as f64
            }),
        };
    }
    Ok(total / run_goals.len().max(1) as f64)
}
