//! reward node: computes the empowerment map once (published latched with
//! the grid map), then rewrites each raw batch with the intrinsic reward
//! (phase `pretrain`) or the goal reward (every other phase) of the state
//! each transition reached, and recomputes the finished episodes' returns.

use super::{NodeCtx, DONE};
use crate::empowerment::{self, Discount, EmpowermentConfig};
use crate::experiment::config::Empowerment;
use crate::gridworld::rewards::{goal_reward, normalised, GoalReward};
use crate::msgs::{EmpowermentMap, GridMap, TransitionBatch, WeightsHead};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::collections::HashMap;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let run = &ctx.params.run;
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let t = ctx.transport.as_ref();
    let topics = ctx.topics();
    let mut grid_pub = Publisher::<GridMap>::new(t, topics.grid_map(), &run.run_id, &ctx.name)?;
    let mut emp_pub =
        Publisher::<EmpowermentMap>::new(t, topics.empowerment_map(), &run.run_id, &ctx.name)?;
    let mut raw = Subscriber::<TransitionBatch>::new(t, topics.transitions_raw())?;
    let mut out = Publisher::<TransitionBatch>::new(
        t,
        topics.transitions_rewarded(),
        &run.run_id,
        &ctx.name,
    )?;
    // Only the phase matters here: peek, do not decode the weights.
    let mut policy = t.subscriber(&topics.policy())?;

    let t0 = Instant::now();
    let (horizons, discounted, kind, horizon) = match run.empowerment {
        Empowerment::Discounted => (
            vec![],
            Some(Discount {
                lambda: run.lambda,
                h: run.h,
            }),
            EmpowermentMap::KIND_DISCOUNTED,
            run.h,
        ),
        Empowerment::Horizon(n) => (vec![n], None, EmpowermentMap::KIND_N_STEP, n),
    };
    let em = empowerment::compute(
        &world,
        &EmpowermentConfig {
            slip: run.slip,
            horizons,
            discounted,
            ..Default::default()
        },
        None,
    )?;
    let values: Vec<f64> = match run.empowerment {
        Empowerment::Discounted => em.discounted_values().unwrap_or_default(),
        Empowerment::Horizon(n) => em.horizon_values(n).unwrap_or_default(),
    };
    let intrinsic = normalised(&values);
    let extrinsic = goal_reward(&world, goal, GoalReward::Dense);
    ctx.log(format!(
        "empowerment map ({:?}, {} cells) in {:.2} s",
        run.empowerment,
        world.num_states(),
        t0.elapsed().as_secs_f64()
    ));
    let map = &world.map;
    grid_pub.publish(&mut GridMap {
        name: map.name.clone(),
        rows: map.rows as u32,
        cols: map.cols as u32,
        walls: map.walls.iter().map(|&w| w as u8).collect(),
        slip: run.slip,
        start_row: map.start.map_or(-1, |s| s.0 as i32),
        start_col: map.start.map_or(-1, |s| s.1 as i32),
        ..Default::default()
    })?;
    let intervals: Vec<Option<crate::empowerment::Interval>> = em
        .states
        .iter()
        .map(|s| match run.empowerment {
            Empowerment::Discounted => s.discounted,
            Empowerment::Horizon(n) => s.horizons.get(&n).copied(),
        })
        .collect();
    let lower = intervals
        .iter()
        .map(|i| i.as_ref().map_or(f64::NAN, |i| i.lower))
        .collect();
    let upper = intervals
        .iter()
        .map(|i| i.as_ref().map_or(f64::NAN, |i| i.upper))
        .collect();
    emp_pub.publish(&mut EmpowermentMap {
        map_name: map.name.clone(),
        slip: run.slip,
        units: "bits".into(),
        kind,
        horizon: horizon as u32,
        lambda: run.lambda,
        cell_rows: world.cells.iter().map(|c| c.0 as u32).collect(),
        cell_cols: world.cells.iter().map(|c| c.1 as u32).collect(),
        values: values.clone(),
        lower,
        upper,
        reward: intrinsic.clone(),
        ..Default::default()
    })?;

    // Running episode returns per (worker, env), reset with the phase.
    let mut running: HashMap<u32, (String, Vec<f64>)> = HashMap::new();
    let mut done_since: Option<Instant> = None;
    while !ctx.stopped() {
        while let Some(bytes) = policy.try_recv()? {
            if WeightsHead::peek(&bytes).is_some_and(|h| h.phase == DONE) {
                done_since.get_or_insert_with(Instant::now);
            }
        }
        let Some(mut b) = raw.recv_timeout(Duration::from_millis(50))? else {
            // Forward stragglers for a moment after the run ends.
            if done_since.is_some_and(|d| d.elapsed() > Duration::from_millis(500)) {
                break;
            }
            continue;
        };
        if let Err(e) = b.validate() {
            ctx.log(format!("dropped a batch from worker {}: {e}", b.worker_id));
            continue;
        }
        if let Some(&s) = b
            .next_states
            .iter()
            .find(|&&s| s as usize >= world.num_states())
        {
            ctx.log(format!(
                "dropped a batch from worker {}: state {s} is not on the map",
                b.worker_id
            ));
            continue;
        }
        let (map_r, kind) = if b.phase == "pretrain" {
            (&intrinsic, TransitionBatch::REWARD_INTRINSIC)
        } else {
            (&extrinsic, TransitionBatch::REWARD_EXTRINSIC)
        };
        let n_envs = b.num_envs as usize;
        let entry = running
            .entry(b.worker_id)
            .or_insert_with(|| (b.phase.clone(), vec![0.0; n_envs]));
        if entry.0 != b.phase || entry.1.len() != n_envs {
            *entry = (b.phase.clone(), vec![0.0; n_envs]);
        }
        b.episode_returns.clear();
        for (k, &s) in b.next_states.iter().enumerate() {
            let r = map_r[s as usize];
            b.rewards[k] = r as f32;
            let i = k % n_envs;
            entry.1[i] += r;
            if b.dones[k] {
                b.episode_returns.push(entry.1[i]);
                entry.1[i] = 0.0;
            }
        }
        b.reward_kind = kind;
        out.publish(&mut b)?;
    }
    Ok(())
}
