//! The nodes of a run (SPEC §2.6): env → reward → learner → env/evaluator,
//! and a recorder of every topic. A node is a function of its parameters,
//! its own transport and a stop flag, so the same code runs as a process
//! (`empower run <kind>`) or as a thread (the `local` transport). Each is
//! one event loop over [`runtime::Runtime`], which also carries the run's
//! lifecycle on `/diagnostics`.

pub mod dds_log;
pub mod env;
pub mod evaluator;
pub mod handoff;
pub mod learner;
pub mod node;
pub mod params;
pub mod recorder;
pub mod retry;
pub mod reward;
pub mod ros_names;
pub mod rosout;
pub mod runtime;
pub mod sections;
pub mod status;
pub mod supervisor;

use crate::gridworld::Gridworld;
use crate::transport::local::LocalTransport;
use crate::transport::topics::Topics;
use crate::transport::{Filter, Transport};
use anyhow::{Context, Result};
use params::{NodeParams, TransportKind, TransportParams};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// What kind of node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeKind {
    Env,
    Reward,
    Learner,
    Evaluator,
    Recorder,
}

impl NodeKind {
    pub const ALL: [NodeKind; 5] = [
        NodeKind::Env,
        NodeKind::Reward,
        NodeKind::Learner,
        NodeKind::Evaluator,
        NodeKind::Recorder,
    ];

    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Env => "env",
            NodeKind::Reward => "reward",
            NodeKind::Learner => "learner",
            NodeKind::Evaluator => "evaluator",
            NodeKind::Recorder => "recorder",
        }
    }

    pub fn parse(s: &str) -> Option<NodeKind> {
        NodeKind::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// A running node's world.
pub struct NodeCtx {
    /// Node name (e.g. `env_0`).
    pub name: String,
    pub params: NodeParams,
    /// This node's own transport (its subscribers wake its event loop).
    pub transport: Arc<dyn Transport>,
    pub stop: Arc<AtomicBool>,
    pub started: Instant,
    /// Log lines go here if set (threads of the local transport), else stderr.
    pub log_file: Option<Arc<std::sync::Mutex<std::fs::File>>>,
}

impl NodeCtx {
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Asks the node to stop: its event loop wakes, its blocked publishers
    /// give up.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
        self.transport.close();
        self.transport.waker().wake();
    }

    pub fn topics(&self) -> Topics {
        Topics::new(&self.params.run.transport.namespace)
    }

    /// Whether each env worker reads the weights from a topic of its own
    /// (`policy/worker_<id>`): in ros2 runs of several workers, so that a
    /// worker behind a cut link holds back none of the others (see
    /// `learner::weights_out`). On one host's memory nothing is cut.
    pub fn own_weights_topics(&self) -> bool {
        let run = &self.params.run;
        run.transport.kind == TransportKind::Ros2 && run.num_workers > 1
    }

    /// One log line on stderr (the launcher sends it to the node's file).
    pub fn log(&self, msg: impl std::fmt::Display) {
        let line = format!(
            "[{:9.3}] {}: {msg}",
            self.started.elapsed().as_secs_f64(),
            self.name
        );
        rosout::send(crate::msgs::Log::INFO, &msg, "", 0);
        match &self.log_file {
            Some(f) => {
                if let Ok(mut f) = f.lock() {
                    use std::io::Write;
                    let _ = writeln!(f, "{line}");
                }
            }
            None => eprintln!("{line}"),
        }
    }

    pub fn world(&self) -> Result<Gridworld> {
        let run = &self.params.run;
        Gridworld::load(&run.map, run.slip).with_context(|| format!("map {}", run.map))
    }

    /// The goal state, or an error naming the cell.
    pub fn goal(&self, world: &Gridworld) -> Result<usize> {
        goal_state(&self.params.run, world)
    }

    /// The run graph's nodes of these kinds.
    pub fn nodes_of(&self, kinds: &[NodeKind]) -> Vec<String> {
        self.params
            .run
            .nodes
            .iter()
            .filter(|(_, k)| kinds.contains(k))
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// What a subscriber accepts: this run's messages, from nodes of these
    /// kinds (any name if the run graph is not given).
    pub fn filter(&self, from: &[NodeKind]) -> Filter {
        let run_id = &self.params.run.run_id;
        if self.params.run.nodes.is_empty() {
            Filter::run(run_id)
        } else {
            Filter::from(run_id, self.nodes_of(from))
        }
    }

    /// How many subscribers a stream publisher must reach before this node
    /// is ready: the graph's nodes of the consuming kinds (0 without one).
    pub fn consumers(&self, kinds: &[NodeKind]) -> usize {
        self.nodes_of(kinds).len()
    }
}

/// The transport a node process uses (`local` is for threads: pass the bus).
pub fn make_transport(
    p: &TransportParams,
    node_name: &str,
    local: Option<&LocalTransport>,
) -> Result<Arc<dyn Transport>> {
    Ok(match p.kind {
        TransportKind::Local => Arc::new(
            local
                .context(
                    "the local transport runs nodes as threads of one process (use `empower launch`)",
                )?
                .handle(),
        ),
        TransportKind::Iceoryx2 => Arc::new(
            crate::transport::iceoryx2::Iceoryx2Transport::new(node_name)
                .context("iceoryx2 transport")?,
        ),
        TransportKind::Ros2 => {
            let dds = p.dds().map_err(anyhow::Error::msg)?;
            let cfg = crate::transport::ros2::Ros2Config {
                domain_id: dds.domain_id,
                localhost_only: dds.localhost_only,
                node_name: node_name.to_string(),
                node_namespace: p.namespace.clone(),
                enclave: None,
            };
            Arc::new(crate::transport::ros2::Ros2Transport::new(&cfg).context("ros2 transport")?)
        }
    })
}

/// Runs a node to completion (or until `ctx.stop`).
pub fn run(kind: NodeKind, ctx: &NodeCtx) -> Result<()> {
    match kind {
        NodeKind::Env => env::run(ctx),
        NodeKind::Reward => reward::run(ctx),
        NodeKind::Learner => learner::run(ctx),
        NodeKind::Evaluator => evaluator::run(ctx),
        NodeKind::Recorder => recorder::run(ctx),
    }
}

/// Weights messages with this phase end the run.
pub const DONE: &str = "done";

pub use crate::rl::eval::EvalSchedule;

/// What a learner publishes and reads.
pub struct LearnerPorts {
    pub weights: learner::WeightsOut,
    pub stats: crate::transport::Publisher<crate::msgs::TrainStats>,
    pub batches: crate::transport::Subscriber<crate::msgs::TransitionBatch>,
    pub evals: crate::transport::Subscriber<crate::msgs::EvalResult>,
}

impl LearnerPorts {
    pub fn open(ctx: &NodeCtx) -> Result<LearnerPorts> {
        use crate::transport::{Publisher, Subscriber};
        let (t, topics, run) = (ctx.transport.as_ref(), ctx.topics(), &ctx.params.run);
        Ok(LearnerPorts {
            weights: learner::WeightsOut::open(ctx)?,
            stats: Publisher::new(t, topics.stats(), &run.run_id, &ctx.name)?,
            batches: Subscriber::filtered(
                t,
                topics.transitions_rewarded(),
                ctx.filter(&[NodeKind::Reward]),
            )?,
            evals: Subscriber::filtered(t, topics.eval(), ctx.filter(&[NodeKind::Evaluator]))?,
        })
    }
}

/// The state of the run's goal in `world`.
pub fn goal_state(run: &params::RunParams, world: &Gridworld) -> Result<usize> {
    let [r, c] = run.goal;
    world.state_of(r, c).with_context(|| {
        format!(
            "goal [{r}, {c}] is not a free cell of map {}",
            world.map.name
        )
    })
}
