//! The nodes the learner coordinates: readiness at step 0, restarts, and
//! peers gone silent or failed.

use crate::nodes::runtime::{NodeState, PeerEvent, Runtime};
use crate::nodes::{NodeCtx, NodeKind};
use anyhow::{bail, Result};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The nodes the learner coordinates, and its waits on them.
pub(crate) struct Peers {
    /// Every other node of the run's graph.
    pub required: Vec<String>,
    /// The run has an evaluator to wait for at evaluation points (a graph
    /// without one, e.g. a test, does not).
    pub evaluated: bool,
    peer_timeout: Duration,
    /// Since when each peer has been missing (silent or failed).
    missing_since: BTreeMap<String, Instant>,
    /// Reward nodes that restarted and have not been re-sent the weights.
    restarting: std::collections::BTreeSet<String>,
    /// The graph's reward nodes (empty: any peer of kind reward).
    reward_nodes: Vec<String>,
    /// The graph's recorders: evaluated weights wait for them too.
    pub recorders: Vec<String>,
    /// The first repeat of a message waited on comes after this.
    pub resend: Duration,
    last_log: Instant,
}

impl Peers {
    pub fn new(ctx: &NodeCtx) -> Peers {
        let required = ctx
            .params
            .run
            .nodes
            .keys()
            .filter(|n| **n != ctx.name)
            .cloned()
            .collect();
        let run = &ctx.params.run;
        Peers {
            evaluated: run.nodes.is_empty()
                || run.nodes.values().any(|k| *k == NodeKind::Evaluator),
            required,
            peer_timeout: Duration::from_millis(ctx.params.node.learner.peer_timeout_ms.max(1)),
            missing_since: BTreeMap::new(),
            restarting: Default::default(),
            reward_nodes: ctx.nodes_of(&[NodeKind::Reward]),
            recorders: ctx.nodes_of(&[NodeKind::Recorder]),
            resend: Duration::from_millis(ctx.params.node.learner.resend_ms),
            last_log: Instant::now(),
        }
    }

    /// Step 0: waits until every required node is ready (with the graph
    /// unknown: one reward, one evaluator and `num_workers` env nodes).
    pub fn await_ready(&mut self, ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
        let t0 = Instant::now();
        loop {
            let missing = self.not_ready(ctx, rt);
            if missing.is_empty() {
                if self.required.is_empty() {
                    // Learn the graph from who answered.
                    self.required = rt.peers.keys().cloned().collect();
                }
                ctx.log(format!(
                    "every node is ready after {:.2} s: {}",
                    t0.elapsed().as_secs_f64(),
                    self.required.join(", ")
                ));
                return Ok(());
            }
            if rt.stopped() {
                bail!("stopped while waiting for {}", missing.join(", "));
            }
            self.check_failed(rt)?;
            if self.last_log.elapsed() > Duration::from_secs(10) {
                ctx.log(format!("waiting for {} to be ready", missing.join(", ")));
                self.last_log = Instant::now();
            }
            rt.wait(None)?;
        }
    }

    fn not_ready(&self, ctx: &NodeCtx, rt: &Runtime) -> Vec<String> {
        if !self.required.is_empty() {
            return self
                .required
                .iter()
                .filter(|n| !rt.peer_is(n, NodeState::Ready))
                .cloned()
                .collect();
        }
        let count = |k: NodeKind| {
            rt.peers
                .iter()
                .filter(|(n, p)| p.status.kind == k && rt.peer_is(n, NodeState::Ready))
                .count()
        };
        let mut missing = Vec::new();
        let want = [
            (NodeKind::Reward, 1),
            (NodeKind::Evaluator, 1),
            (NodeKind::Env, ctx.params.run.num_workers),
        ];
        for (k, n) in want {
            if count(k) < n {
                missing.push(format!("{} {} node(s)", n - count(k), k.name()));
            }
        }
        missing
    }

    /// Fails if a required peer has been silent or failed for too long.
    pub fn check_failed(&mut self, rt: &Runtime) -> Result<()> {
        for n in &self.required {
            let gone = rt
                .peers
                .get(n)
                .is_some_and(|p| p.status.state == NodeState::Failed)
                || (rt.peers.contains_key(n) && rt.peer_lost(n));
            if gone {
                let since = *self
                    .missing_since
                    .entry(n.clone())
                    .or_insert_with(Instant::now);
                if since.elapsed() >= self.peer_timeout {
                    let why = rt
                        .peers
                        .get(n)
                        .map(|p| p.status.describe())
                        .unwrap_or_default();
                    bail!(
                        "node {n} has been gone for {} ms ({why})",
                        self.peer_timeout.as_millis()
                    );
                }
            } else {
                self.missing_since.remove(n);
            }
        }
        Ok(())
    }

    /// Notes restarts of reward nodes (events of other peers are ignored).
    pub fn note(&mut self, events: &[PeerEvent]) {
        for e in events {
            if let PeerEvent::Restarted(n) = e {
                if self.reward_nodes.contains(n) || self.reward_nodes.is_empty() {
                    self.restarting.insert(n.clone());
                }
            }
        }
    }

    /// A reward node that restarted and is ready again: a raw batch sent to
    /// it may have died with it, so the current weights must go out again
    /// (as a new version), now that it can forward what they cause. Other
    /// restarts need nothing: a new env or evaluator receives the latched
    /// weights as it starts, and acts on them once.
    pub fn reward_restarted(&mut self, rt: &Runtime, events: &[PeerEvent]) -> Option<String> {
        self.note(events);
        let back = self
            .restarting
            .iter()
            .find(|n| {
                rt.peer_is(n, NodeState::Ready)
                    && rt
                        .peers
                        .get(*n)
                        .is_some_and(|p| p.status.kind == NodeKind::Reward)
            })
            .cloned()?;
        self.restarting.remove(&back);
        Some(back)
    }
}
