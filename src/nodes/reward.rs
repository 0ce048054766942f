//! reward node: computes the empowerment map once (published latched with
//! the grid map), then rewrites each raw batch with the reward of its
//! phase (the intrinsic map or the goal's) at the state each transition
//! reached, and recomputes the finished episodes' returns; a batch of a
//! phase the run does not have is dropped and counted.
//! When the learner announces the end (its status carries final counts:
//! the reward node does not read the 1 MB weights, which would wake it on
//! every update), it forwards what the env workers published before they
//! finished (their final counts say how much), then finishes.

use super::params::WirePhase;
use super::runtime::{
    Awaiting, Drain, DrainGrace, NodeState, Runtime, Shortfall, DRAIN_GRACE, FINAL_FLUSH,
};
use super::{NodeCtx, NodeKind};
use crate::empowerment::{self, Discount, EmpowermentConfig};
use crate::gridworld::rewards::{goal_reward, normalise, GoalReward};
use crate::msgs::convert::ValidBatch;
use crate::msgs::{EmpowermentMap, GridMap, MsgHeader, OccupancyGrid, TransitionBatch};
use crate::rl::agent::{Empowerment, PhaseReward};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

/// The visitation view covers this many recent transitions…
const VISITS_WINDOW: usize = 100_000;
/// …and is refreshed this often.
const VISITS_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Reward)?;
    let r = serve(ctx, &mut rt);
    rt.conclude(ctx, r)
}

fn serve(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let t = ctx.transport.as_ref();
    let topics = ctx.topics();
    let mut grid_pub = Publisher::<GridMap>::new(t, topics.grid_map(), &run.run_id, &ctx.name)?;
    // The standard views RViz and Foxglove draw.
    let mut map_view = Publisher::<OccupancyGrid>::new(t, topics.map(), &run.run_id, &ctx.name)?;
    let mut emp_view =
        Publisher::<OccupancyGrid>::new(t, topics.empowerment_grid(), &run.run_id, &ctx.name)?;
    let mut visits_view =
        Publisher::<OccupancyGrid>::new(t, topics.visits(), &run.run_id, &ctx.name)?;
    let mut emp_pub =
        Publisher::<EmpowermentMap>::new(t, topics.empowerment_map(), &run.run_id, &ctx.name)?;
    let mut raw = Subscriber::<TransitionBatch>::filtered(
        t,
        topics.transitions_raw(),
        ctx.filter(&[NodeKind::Env]),
    )?;
    let mut out = Publisher::<TransitionBatch>::new(
        t,
        topics.transitions_rewarded(),
        &run.run_id,
        &ctx.name,
    )?;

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
            // The reward needs E only, not π*.
            policy: false,
            ..Default::default()
        },
        None,
    )?;
    let values: Vec<f64> = match run.empowerment {
        Empowerment::Discounted => em.discounted_values().unwrap_or_default(),
        Empowerment::Horizon(n) => em.horizon_values(n).unwrap_or_default(),
    };
    let intrinsic = normalise(&values, run.reward_normalisation)?;
    let extrinsic = goal_reward(&world, goal, GoalReward::Dense);
    ctx.log(format!(
        "empowerment map ({:?}, {} cells) in {:.2} s",
        run.empowerment,
        world.num_states(),
        t0.elapsed().as_secs_f64()
    ));
    let map = &world.map;
    // Maps are data in the gridworld's frame (as the OccupancyGrid views).
    let in_map = || MsgHeader {
        frame_id: "map".into(),
        ..Default::default()
    };
    let mut grid = GridMap {
        header: in_map(),
        name: map.name.clone(),
        rows: map.rows as u32,
        cols: map.cols as u32,
        walls: map.walls.iter().map(|&w| w as u8).collect(),
        slip: run.slip,
        start_row: map.start.map_or(-1, |s| s.0 as i32),
        start_col: map.start.map_or(-1, |s| s.1 as i32),
    };
    grid_pub.publish(&mut grid)?;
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
    let mut emp_msg = EmpowermentMap {
        header: in_map(),
        map_name: map.name.clone(),
        slip: run.slip,
        units: "bits".into(),
        kind,
        horizon: horizon as u32,
        discount: run.lambda,
        cell_rows: world.cells.iter().map(|c| c.0 as u32).collect(),
        cell_cols: world.cells.iter().map(|c| c.1 as u32).collect(),
        values: values.clone(),
        lower,
        upper,
        reward: intrinsic.clone(),
    };
    emp_pub.publish(&mut emp_msg)?;
    // The standard views: walls 100, free cells scaled 0–100.
    let view = |free: &dyn Fn(usize) -> f64| -> OccupancyGrid {
        let mut cells = vec![100i8; map.rows * map.cols];
        for (s, &(r, c)) in world.cells.iter().enumerate() {
            cells[r * map.cols + c] = (free(s).clamp(0.0, 1.0) * 100.0).round() as i8;
        }
        OccupancyGrid::from_rows(map.rows, map.cols, &cells)
    };
    map_view.publish(&mut view(&|_| 0.0))?;
    emp_view.publish(&mut view(&|s| intrinsic[s]))?;
    // Visits of the last VISITS_WINDOW transitions, published every second.
    let mut window: std::collections::VecDeque<Vec<u32>> = Default::default();
    let mut in_window = 0usize;
    let mut visits = vec![0u64; world.num_states()];
    // The first view goes out with the first batch.
    let mut next_view = Instant::now() + std::time::Duration::from_secs(3600);

    rt.await_matched(&mut [(
        "transitions/rewarded",
        &mut || out.matched(),
        ctx.consumers(&[NodeKind::Learner, NodeKind::Recorder]),
    )])?;
    rt.set_state(NodeState::Ready, "");

    // Running episode returns per (worker, env), reset with the phase.
    let mut running: HashMap<u32, (String, Vec<f64>)> = HashMap::new();
    // The last sequence number received from each env node: drained once
    // it is the last one the node says it published (counts would not do:
    // after a restart of this node, what died with it was never received).
    let mut from: BTreeMap<String, u64> = BTreeMap::new();
    let mut done = false;
    let mut grace = DrainGrace::default();
    // Batches of a phase the run does not have (dropped, counted).
    let mut unknown = 0u64;
    // Each env node's last batch (sequence number, stamp) and what was
    // sent for it: a batch sent again is answered with the same bytes
    // (its returns must not be counted twice).
    let mut answered: HashMap<String, (u64, u64, TransitionBatch)> = HashMap::new();
    let mut maps_sent = Instant::now();
    loop {
        // A node that waits for the latched maps lost them: again.
        if maps_sent.elapsed() >= MAPS_AGAIN && awaits_maps(rt) {
            ctx.log("a node waits for the empowerment map: sending the maps again");
            grid_pub.resend(&grid)?;
            emp_pub.resend(&emp_msg)?;
            maps_sent = Instant::now();
        }
        if !done {
            done = rt
                .peers
                .values()
                .any(|p| p.status.kind == NodeKind::Learner && p.status.final_counts);
        }
        if done {
            match grace.check(missing(ctx, rt, &from)) {
                Drain::Done => break,
                Drain::GaveUp(m) => {
                    ctx.log(format!(
                        "ending without the last batches of {} (announced, not received within {:?})",
                        m.join(", "),
                        DRAIN_GRACE
                    ));
                    break;
                }
                Drain::Waiting => {}
            }
        }
        if Instant::now() >= next_view {
            let top = visits.iter().copied().max().unwrap_or(0).max(1) as f64;
            visits_view.publish(&mut view(&|s| visits[s] as f64 / top))?;
            next_view = Instant::now() + VISITS_EVERY;
        }
        let Some(b) = raw.try_recv()? else {
            rt.dropped("transitions/raw", raw.rejected() + unknown);
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(Some(next_view))?;
            continue;
        };
        from.insert(b.header.publisher.clone(), b.header.seq + 1);
        let id = (b.header.seq, b.header.stamp.nanos());
        if let Some((_, _, again)) = answered
            .get(&b.header.publisher)
            .filter(|(seq, stamp, _)| (*seq, *stamp) == id)
        {
            out.resend(again)?;
            continue;
        }
        if rt.state() == NodeState::Ready {
            rt.set_state(NodeState::Running, "");
        }
        let (worker, publisher) = (b.worker_id, b.header.publisher.clone());
        let mut b = match ValidBatch::check(b, world.num_states()) {
            Ok(b) => b.into_inner(),
            Err(e) => {
                ctx.log(format!("dropped a batch from worker {worker}: {e}"));
                continue;
            }
        };
        let reward = match ctx.params.run.wire_phase(&b.phase) {
            Some(WirePhase::Train(p)) => p.reward,
            _ => {
                unknown += 1;
                rt.dropped("transitions/raw", raw.rejected() + unknown);
                continue;
            }
        };
        let (map_r, kind) = if reward == PhaseReward::Intrinsic {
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
        for &s in &b.next_states {
            visits[s as usize] += 1;
        }
        in_window += b.next_states.len();
        window.push_back(b.next_states.clone());
        answered.insert(publisher, (id.0, id.1, b));
        if window.len() == 1 {
            next_view = Instant::now();
        }
        while in_window > VISITS_WINDOW {
            let Some(old) = window.pop_front() else { break };
            in_window -= old.len();
            for s in old {
                visits[s as usize] -= 1;
            }
        }
    }
    let top = visits.iter().copied().max().unwrap_or(0).max(1) as f64;
    visits_view.publish(&mut view(&|s| visits[s] as f64 / top))?;
    rt.flushed("transitions/rewarded", out.flush(FINAL_FLUSH));
    rt.published(&[("transitions/rewarded", out.published())], true);
    Ok(())
}

/// How often at most the maps are sent again to a node that waits for them.
const MAPS_AGAIN: std::time::Duration = std::time::Duration::from_secs(1);

/// Whether a peer's status says it waits for the empowerment map.
fn awaits_maps(rt: &Runtime) -> bool {
    rt.peers
        .values()
        .any(|p| p.status.awaiting == Some(Awaiting::EmpowermentMap))
}

/// After `done`, what the drain still waits for: whether every env node
/// (of the graph, or heard of) has finished with its final counts (or is
/// gone), and the env nodes whose last message has not been received
/// (`from`: last sequence number + 1).
fn missing(ctx: &NodeCtx, rt: &Runtime, from: &BTreeMap<String, u64>) -> Shortfall {
    let mut envs = ctx.nodes_of(&[NodeKind::Env]);
    if envs.is_empty() {
        envs = rt
            .peers
            .iter()
            .filter(|(_, p)| p.status.kind == NodeKind::Env)
            .map(|(n, _)| n.clone())
            .collect();
    }
    let mut out = Shortfall {
        all_final: true,
        missing: Vec::new(),
    };
    for n in &envs {
        if rt.peer_lost(n) {
            continue;
        }
        let Some(p) = rt.peers.get(n) else {
            continue;
        };
        if !(p.status.state == NodeState::Finished && p.status.final_counts) {
            out.all_final = false;
            continue;
        }
        let have = from.get(n).copied().unwrap_or(0);
        let want = p
            .status
            .published
            .get("transitions/raw")
            .copied()
            .unwrap_or(0);
        if have < want {
            out.missing.push(format!("{n} ({have} of {want})"));
        }
    }
    out
}
