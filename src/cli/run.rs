//! `empower run <env|reward|learner|evaluator|recorder> --params FILE`:
//! one node as a process (the launcher starts these).

use anyhow::{Context, Result};
use clap::Args;
use empower::nodes::params::NodeParams;
use empower::nodes::{self, make_transport, NodeCtx, NodeKind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// env, reward, learner, evaluator or recorder.
    pub node: String,
    /// ROS 2 params file (`<node>: ros__parameters: …`, `/**` for all).
    #[arg(long)]
    pub params: PathBuf,
    /// Node name (selects its params section; default: the kind).
    #[arg(long)]
    pub name: Option<String>,
}

pub fn run(a: RunArgs) -> Result<()> {
    let kind = NodeKind::parse(&a.node).with_context(|| {
        format!(
            "unknown node {:?}: expected env, reward, learner, evaluator or recorder",
            a.node
        )
    })?;
    let name = a.name.unwrap_or_else(|| a.node.clone());
    let params = NodeParams::load(&a.params, kind.name(), &name)
        .map_err(|e| super::refuse(e.to_string()))?;
    super::init_logging();
    let stop = Arc::new(AtomicBool::new(false));
    if kind == NodeKind::Learner {
        // The learner's update is on the pipeline's critical path: make this
        // thread a pool worker so that the nets' two-core splits apply.
        rayon::ThreadPoolBuilder::new()
            .use_current_thread()
            .build_global()
            .context("starting the thread pool")?;
    }
    let transport = make_transport(&params.run.transport, &name, None)?;
    // Log lines also on /rosout (ros2), as ROS 2 nodes do.
    nodes::rosout::start(transport.as_ref(), &params.run.transport.namespace, &name)
        .context("/rosout")?;
    {
        // SIGINT and SIGTERM: stop cleanly (the recorder closes its bag);
        // the event loop wakes and blocked publishers give up.
        let (s, t) = (stop.clone(), transport.clone());
        ctrlc::set_handler(move || {
            s.store(true, Ordering::Relaxed);
            t.close();
            t.waker().wake();
        })
        .context("installing the signal handler")?;
    }
    let ctx = NodeCtx {
        name,
        params,
        transport,
        stop,
        started: Instant::now(),
        log_file: None,
    };
    ctx.log(format!("started ({} transport)", ctx.transport.name()));
    let r = nodes::run(kind, &ctx);
    match &r {
        Ok(()) => ctx.log("exited"),
        Err(e) => ctx.log(format!("error: {e:#}")),
    }
    r
}
