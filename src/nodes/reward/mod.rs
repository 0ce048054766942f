//! reward node: computes the empowerment map once (published latched with
//! the grid map), then rewrites each raw batch with the reward of its
//! phase (the intrinsic map or the goal's) at the state each transition
//! reached, and recomputes the finished episodes' returns; a batch of a
//! phase the run does not have is dropped and counted.
//! When the learner announces the end (its status carries final counts:
//! the reward node does not read the 1 MB weights, which would wake it on
//! every update), it forwards what the env workers published before they
//! finished (their final counts say how much), then finishes.

mod maps;
mod rewarder;

use super::node::{Node, Stream};
use super::params::WirePhase;
use super::runtime::{Awaiting, Drain, DrainGrace, NodeState, Runtime, Shortfall, DRAIN_GRACE};
use super::{NodeCtx, NodeKind};
use crate::gridworld::Gridworld;
use crate::msgs::convert::ValidBatch;
use crate::msgs::{EmpowermentMap, GridMap, OccupancyGrid, TransitionBatch};
use crate::transport::{Publisher, Subscriber};
use anyhow::Result;
use maps::{view, Maps, Visits};
use rewarder::Rewarder;
use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    super::node::run::<Serve>(ctx)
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
    raw: Subscriber<TransitionBatch>,
}

impl<'a> Node<'a> for Serve<'a> {
    const KIND: NodeKind = NodeKind::Reward;

    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        let world = ctx.world()?;
        let goal = ctx.goal(&world)?;
        Ok(Serve {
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
            raw: Subscriber::filtered(
                ctx.transport.as_ref(),
                ctx.topics().transitions_raw(),
                ctx.filter(&[NodeKind::Env]),
            )?,
        })
    }

    fn streams(&mut self) -> Vec<Stream> {
        vec![Stream {
            label: "transitions/rewarded",
            matched: self.ports.rewarded.matched(),
            expected: self.ctx.consumers(&[NodeKind::Learner, NodeKind::Recorder]),
        }]
    }

    fn serve(self, rt: &mut Runtime) -> Result<()> {
        serve(self, rt)
    }
}

fn serve(mut s: Serve, rt: &mut Runtime) -> Result<()> {
    // Latched, so whoever comes later has them; sent once active (a
    // managed node held inactive sends nothing).
    s.publish_maps()?;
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
        let Some(b) = s.raw.try_recv()? else {
            rt.dropped("transitions/raw", s.raw.rejected() + s.unknown);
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
    rt.end_stream("transitions/rewarded", &mut p.rewarded, &[]);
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
