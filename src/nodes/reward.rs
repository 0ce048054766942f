//! reward node: computes the empowerment map once (published latched with
//! the grid map), then rewrites each raw batch with the reward of its
//! phase (the intrinsic map or the goal's) at the state each transition
//! reached, and recomputes the finished episodes' returns; a batch of a
//! phase the run does not have is dropped and counted.
//! When the learner announces the end (its status carries final counts:
//! the reward node does not read the 1 MB weights, which would wake it on
//! every update), it forwards what the env workers published before they
//! finished (their final counts say how much), then finishes.

use super::params::{RunParams, WirePhase};
use super::runtime::{
    Awaiting, Drain, DrainGrace, NodeState, Runtime, Shortfall, DRAIN_GRACE, FINAL_FLUSH,
};
use super::{NodeCtx, NodeKind};
use crate::empowerment::{self, Discount, EmpowermentConfig, Interval};
use crate::gridworld::rewards::{goal_reward, normalise, GoalReward};
use crate::gridworld::Gridworld;
use crate::msgs::convert::ValidBatch;
use crate::msgs::{EmpowermentMap, GridMap, MsgHeader, OccupancyGrid, TransitionBatch};
use crate::rl::agent::{Empowerment, PhaseReward};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::{Duration, Instant};

/// The visitation view covers this many recent transitions…
const VISITS_WINDOW: usize = 100_000;
/// …and is refreshed this often.
const VISITS_EVERY: Duration = Duration::from_secs(1);

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Reward)?;
    let r = serve(ctx, &mut rt);
    rt.conclude(ctx, r)
}

/// What the reward node publishes.
struct Ports {
    grid: Publisher<GridMap>,
    empowerment: Publisher<EmpowermentMap>,
    /// The standard views RViz and Foxglove draw.
    map_view: Publisher<OccupancyGrid>,
    empowerment_view: Publisher<OccupancyGrid>,
    visits_view: Publisher<OccupancyGrid>,
    rewarded: Publisher<TransitionBatch>,
}

impl Ports {
    fn open(ctx: &NodeCtx) -> Result<Ports> {
        let (t, topics, id) = (ctx.transport.as_ref(), ctx.topics(), &ctx.params.run.run_id);
        Ok(Ports {
            grid: Publisher::new(t, topics.grid_map(), id, &ctx.name)?,
            empowerment: Publisher::new(t, topics.empowerment_map(), id, &ctx.name)?,
            map_view: Publisher::new(t, topics.map(), id, &ctx.name)?,
            empowerment_view: Publisher::new(t, topics.empowerment_grid(), id, &ctx.name)?,
            visits_view: Publisher::new(t, topics.visits(), id, &ctx.name)?,
            rewarded: Publisher::new(t, topics.transitions_rewarded(), id, &ctx.name)?,
        })
    }
}

/// The run's maps: the reward of each phase kind per state, and the
/// messages that carry them (kept: they are sent again on request).
struct Maps {
    intrinsic: Vec<f64>,
    extrinsic: Vec<f64>,
    grid: GridMap,
    empowerment: EmpowermentMap,
}

impl Maps {
    fn compute(ctx: &NodeCtx, world: &Gridworld, goal: usize) -> Result<Maps> {
        let run = &ctx.params.run;
        let t0 = Instant::now();
        let (horizons, discounted) = match run.empowerment {
            Empowerment::Discounted => (
                vec![],
                Some(Discount {
                    lambda: run.lambda,
                    h: run.h,
                }),
            ),
            Empowerment::Horizon(n) => (vec![n], None),
        };
        let cfg = EmpowermentConfig {
            slip: run.slip,
            horizons,
            discounted,
            // The reward needs E only, not π*.
            policy: false,
            ..Default::default()
        };
        let em = empowerment::compute(world, &cfg, None)?;
        let intervals: Vec<Option<Interval>> = em
            .states
            .iter()
            .map(|s| match run.empowerment {
                Empowerment::Discounted => s.discounted,
                Empowerment::Horizon(n) => s.horizons.get(&n).copied(),
            })
            .collect();
        let values: Vec<f64> = match run.empowerment {
            Empowerment::Discounted => em.discounted_values().unwrap_or_default(),
            Empowerment::Horizon(n) => em.horizon_values(n).unwrap_or_default(),
        };
        let intrinsic = normalise(&values, run.reward_normalisation)?;
        ctx.log(format!(
            "empowerment map ({:?}, {} cells) in {:.2} s",
            run.empowerment,
            world.num_states(),
            t0.elapsed().as_secs_f64()
        ));
        Ok(Maps {
            extrinsic: goal_reward(world, goal, GoalReward::Dense),
            grid: grid_msg(run, world),
            empowerment: empowerment_msg(run, world, values, &intervals, intrinsic.clone()),
            intrinsic,
        })
    }

    /// The reward map of a phase kind, and the batch's reward kind.
    fn of(&self, reward: PhaseReward) -> (&[f64], u8) {
        if reward == PhaseReward::Intrinsic {
            (&self.intrinsic, TransitionBatch::REWARD_INTRINSIC)
        } else {
            (&self.extrinsic, TransitionBatch::REWARD_EXTRINSIC)
        }
    }
}

/// Maps are data in the gridworld's frame (as the OccupancyGrid views).
fn in_map() -> MsgHeader {
    MsgHeader {
        frame_id: "map".into(),
        ..Default::default()
    }
}

fn grid_msg(run: &RunParams, world: &Gridworld) -> GridMap {
    let map = &world.map;
    GridMap {
        header: in_map(),
        name: map.name.clone(),
        rows: map.rows as u32,
        cols: map.cols as u32,
        walls: map.walls.iter().map(|&w| w as u8).collect(),
        slip: run.slip,
        start_row: map.start.map_or(-1, |s| s.0 as i32),
        start_col: map.start.map_or(-1, |s| s.1 as i32),
    }
}

fn empowerment_msg(
    run: &RunParams,
    world: &Gridworld,
    values: Vec<f64>,
    intervals: &[Option<Interval>],
    reward: Vec<f64>,
) -> EmpowermentMap {
    let bound = |f: fn(&Interval) -> f64| -> Vec<f64> {
        intervals
            .iter()
            .map(|i| i.as_ref().map_or(f64::NAN, f))
            .collect()
    };
    let (kind, horizon) = match run.empowerment {
        Empowerment::Discounted => (EmpowermentMap::KIND_DISCOUNTED, run.h),
        Empowerment::Horizon(n) => (EmpowermentMap::KIND_N_STEP, n),
    };
    EmpowermentMap {
        header: in_map(),
        map_name: world.map.name.clone(),
        slip: run.slip,
        units: "bits".into(),
        kind,
        horizon: horizon as u32,
        discount: run.lambda,
        cell_rows: world.cells.iter().map(|c| c.0 as u32).collect(),
        cell_cols: world.cells.iter().map(|c| c.1 as u32).collect(),
        values,
        lower: bound(|i| i.lower),
        upper: bound(|i| i.upper),
        reward,
    }
}

/// An OccupancyGrid view of a per-state value: walls 100, free cells
/// scaled 0–100.
fn view(world: &Gridworld, free: &dyn Fn(usize) -> f64) -> OccupancyGrid {
    let map = &world.map;
    let mut cells = vec![100i8; map.rows * map.cols];
    for (s, &(r, c)) in world.cells.iter().enumerate() {
        cells[r * map.cols + c] = (free(s).clamp(0.0, 1.0) * 100.0).round() as i8;
    }
    OccupancyGrid::from_rows(map.rows, map.cols, &cells)
}

/// Visits of the last [`VISITS_WINDOW`] transitions, published every
/// [`VISITS_EVERY`] (the first view with the first batch).
struct Visits {
    window: VecDeque<Vec<u32>>,
    in_window: usize,
    counts: Vec<u64>,
    next_view: Instant,
}

impl Visits {
    fn new(n_states: usize) -> Visits {
        Visits {
            window: VecDeque::new(),
            in_window: 0,
            counts: vec![0; n_states],
            next_view: Instant::now() + Duration::from_secs(3600),
        }
    }

    fn add(&mut self, states: &[u32]) {
        for &s in states {
            self.counts[s as usize] += 1;
        }
        self.in_window += states.len();
        self.window.push_back(states.to_vec());
        if self.window.len() == 1 {
            self.next_view = Instant::now();
        }
        while self.in_window > VISITS_WINDOW {
            let Some(old) = self.window.pop_front() else {
                break;
            };
            self.in_window -= old.len();
            for s in old {
                self.counts[s as usize] -= 1;
            }
        }
    }

    /// Publishes the view if it is due (`force`: now).
    fn publish(
        &mut self,
        world: &Gridworld,
        out: &mut Publisher<OccupancyGrid>,
        force: bool,
    ) -> Result<()> {
        if force || Instant::now() >= self.next_view {
            let top = self.counts.iter().copied().max().unwrap_or(0).max(1) as f64;
            out.publish(&mut view(world, &|s| self.counts[s] as f64 / top))?;
            self.next_view = Instant::now() + VISITS_EVERY;
        }
        Ok(())
    }
}

/// Rewrites each batch with its phase's reward at the state each
/// transition reached, and recomputes the finished episodes' returns from
/// returns run per (worker, env), reset with the phase.
#[derive(Default)]
struct Rewarder {
    running: HashMap<u32, (String, Vec<f64>)>,
}

impl Rewarder {
    fn reward(&mut self, b: &mut TransitionBatch, map: &[f64], kind: u8) {
        let n_envs = b.num_envs as usize;
        let entry = self
            .running
            .entry(b.worker_id)
            .or_insert_with(|| (b.phase.clone(), vec![0.0; n_envs]));
        if entry.0 != b.phase || entry.1.len() != n_envs {
            *entry = (b.phase.clone(), vec![0.0; n_envs]);
        }
        b.episode_returns.clear();
        for (k, &s) in b.next_states.iter().enumerate() {
            let r = map[s as usize];
            b.rewards[k] = r as f32;
            let i = k % n_envs;
            entry.1[i] += r;
            if b.dones[k] {
                b.episode_returns.push(entry.1[i]);
                entry.1[i] = 0.0;
            }
        }
        b.reward_kind = kind;
    }
}

/// The serving state: what came from each env node and what was sent for it.
struct Serve<'a> {
    ctx: &'a NodeCtx,
    world: Gridworld,
    ports: Ports,
    maps: Maps,
    visits: Visits,
    rewarder: Rewarder,
    /// The last sequence number + 1 received from each env node: drained
    /// once it is the last one the node says it published (counts would
    /// not do: after a restart of this node, what died with it was never
    /// received).
    from: BTreeMap<String, u64>,
    /// Each env node's last batch (sequence number, stamp) and what was
    /// sent for it: a batch sent again is answered with the same bytes
    /// (its returns must not be counted twice).
    answered: HashMap<String, (u64, u64, TransitionBatch)>,
    /// Batches of a phase the run does not have (dropped, counted).
    unknown: u64,
    maps_sent: Instant,
}

fn serve(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let mut raw = Subscriber::<TransitionBatch>::filtered(
        ctx.transport.as_ref(),
        ctx.topics().transitions_raw(),
        ctx.filter(&[NodeKind::Env]),
    )?;
    let mut s = Serve {
        ctx,
        ports: Ports::open(ctx)?,
        maps: Maps::compute(ctx, &world, goal)?,
        visits: Visits::new(world.num_states()),
        world,
        rewarder: Rewarder::default(),
        from: BTreeMap::new(),
        answered: HashMap::new(),
        unknown: 0,
        maps_sent: Instant::now(),
    };
    s.publish_maps()?;
    let out = &mut s.ports.rewarded;
    rt.await_matched(&mut [(
        "transitions/rewarded",
        &mut || out.matched(),
        ctx.consumers(&[NodeKind::Learner, NodeKind::Recorder]),
    )])?;
    rt.set_state(NodeState::Ready, "");
    let (mut done, mut grace) = (false, DrainGrace::default());
    loop {
        s.maps_again(rt)?;
        // The learner announced the end (its final counts).
        done = done
            || rt
                .peers
                .values()
                .any(|p| p.status.kind == NodeKind::Learner && p.status.final_counts);
        if done && s.drained(rt, &mut grace) {
            break;
        }
        s.visits
            .publish(&s.world, &mut s.ports.visits_view, false)?;
        let Some(b) = raw.try_recv()? else {
            rt.dropped("transitions/raw", raw.rejected() + s.unknown);
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(Some(s.visits.next_view))?;
            continue;
        };
        s.answer(rt, b)?;
    }
    let p = &mut s.ports;
    s.visits.publish(&s.world, &mut p.visits_view, true)?;
    rt.flushed("transitions/rewarded", p.rewarded.flush(FINAL_FLUSH));
    rt.published(&[("transitions/rewarded", p.rewarded.published())], true);
    Ok(())
}

impl Serve<'_> {
    /// The latched maps and their views, once.
    fn publish_maps(&mut self) -> Result<()> {
        let (p, world) = (&mut self.ports, &self.world);
        p.grid.publish(&mut self.maps.grid)?;
        p.empowerment.publish(&mut self.maps.empowerment)?;
        p.map_view.publish(&mut view(world, &|_| 0.0))?;
        let intrinsic = &self.maps.intrinsic;
        p.empowerment_view
            .publish(&mut view(world, &|s| intrinsic[s]))?;
        self.maps_sent = Instant::now();
        Ok(())
    }

    /// A node that waits for the latched maps lost them: again.
    fn maps_again(&mut self, rt: &Runtime) -> Result<()> {
        if self.maps_sent.elapsed() >= MAPS_AGAIN && awaits_maps(rt) {
            self.ctx
                .log("a node waits for the empowerment map: sending the maps again");
            self.ports.grid.resend(&self.maps.grid)?;
            self.ports.empowerment.resend(&self.maps.empowerment)?;
            self.maps_sent = Instant::now();
        }
        Ok(())
    }

    /// After `done`: whether everything the env nodes announced came (or
    /// the grace ran out).
    fn drained(&self, rt: &Runtime, grace: &mut DrainGrace) -> bool {
        match grace.check(missing(self.ctx, rt, &self.from)) {
            Drain::Done => true,
            Drain::GaveUp(m) => {
                self.ctx.log(format!(
                    "ending without the last batches of {} (announced, not received within {:?})",
                    m.join(", "),
                    DRAIN_GRACE
                ));
                true
            }
            Drain::Waiting => false,
        }
    }

    /// A raw batch: answered with its phase's reward (a repeat with what
    /// was sent for it before), or dropped.
    fn answer(&mut self, rt: &Runtime, b: TransitionBatch) -> Result<()> {
        let publisher = b.header.publisher.clone();
        let id = (b.header.seq, b.header.stamp.nanos());
        self.from.insert(publisher.clone(), id.0 + 1);
        if let Some((_, _, again)) = self
            .answered
            .get(&publisher)
            .filter(|(seq, stamp, _)| (*seq, *stamp) == id)
        {
            self.ports.rewarded.resend(again)?;
            return Ok(());
        }
        if rt.state() == NodeState::Ready {
            rt.set_state(NodeState::Running, "");
        }
        let worker = b.worker_id;
        let mut b = match ValidBatch::check(b, self.world.num_states()) {
            Ok(b) => b.into_inner(),
            Err(e) => {
                self.ctx
                    .log(format!("dropped a batch from worker {worker}: {e}"));
                return Ok(());
            }
        };
        let Some(WirePhase::Train(phase)) = self.ctx.params.run.wire_phase(&b.phase) else {
            self.unknown += 1;
            return Ok(());
        };
        let (map, kind) = self.maps.of(phase.reward);
        self.rewarder.reward(&mut b, map, kind);
        self.ports.rewarded.publish(&mut b)?;
        self.visits.add(&b.next_states);
        self.answered.insert(publisher, (id.0, id.1, b));
        Ok(())
    }
}

/// How often at most the maps are sent again to a node that waits for them.
const MAPS_AGAIN: Duration = Duration::from_secs(1);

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Two envs, three steps (time-major): env 0 ends an episode at step 1,
    /// env 1 at step 2; rewards are the map's at the state reached.
    fn batch(phase: &str) -> TransitionBatch {
        TransitionBatch {
            worker_id: 3,
            phase: phase.into(),
            num_envs: 2,
            steps: 3,
            next_states: vec![0, 1, 2, 0, 1, 2],
            dones: vec![false, false, true, false, false, true],
            rewards: vec![9.0; 6],
            episode_returns: vec![99.0],
            ..Default::default()
        }
    }

    #[test]
    fn rewards_and_returns_are_the_maps_at_the_states_reached() {
        let map = [0.25, 0.5, 1.0];
        let mut r = Rewarder::default();
        let mut b = batch("pretrain");
        r.reward(&mut b, &map, TransitionBatch::REWARD_INTRINSIC);
        assert_eq!(b.rewards, [0.25, 0.5, 1.0, 0.25, 0.5, 1.0]);
        // env 0: 0.25 + 1.0 (ends at step 1); env 1: 0.5 + 0.25 + 1.0.
        assert_eq!(b.episode_returns, [1.25, 1.75]);
        assert_eq!(b.reward_kind, TransitionBatch::REWARD_INTRINSIC);
        // env 0's new episode runs on into the next batch (0.5 so far)…
        let mut next = batch("pretrain");
        next.dones = vec![true, false, false, false, false, false];
        r.reward(&mut next, &map, TransitionBatch::REWARD_INTRINSIC);
        assert_eq!(next.episode_returns, [0.5 + 0.25]);
        // …but not into a new phase.
        let mut other = batch("finetune");
        other.dones = vec![true, false, false, false, false, false];
        r.reward(&mut other, &map, TransitionBatch::REWARD_EXTRINSIC);
        assert_eq!(other.episode_returns, [0.25]);
    }
}
