//! `empower run <env|reward|learner|evaluator|recorder> --params FILE
//! [--ros-args -p NAME:=VALUE --params-file FILE]`: one node as a process
//! (the launcher starts these).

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
    pub params: Option<PathBuf>,
    /// Node name (selects its params section; default: the kind).
    #[arg(long)]
    pub name: Option<String>,
    /// ROS 2 arguments, as a ROS 2 node takes them: `-p NAME:=VALUE`
    /// (dotted names reach into sections; values are YAML),
    /// `--params-file FILE` (after `--params`, in order), `-r
    /// __node:=NAME`. Everything after `--ros-args`, up to `--`.
    #[arg(long = "ros-args", num_args = 0.., allow_hyphen_values = true, value_name = "ARGS")]
    pub ros_args: Vec<String>,
}

/// What `--ros-args` sets.
#[derive(Debug, Default, PartialEq)]
struct RosArgs {
    params_files: Vec<PathBuf>,
    params: Vec<(String, String)>,
    node_name: Option<String>,
}

fn parse_ros_args(args: &[String]) -> Result<RosArgs> {
    let mut out = RosArgs::default();
    let mut it = args.iter();
    let assignment = |flag: &str, v: Option<&String>| -> Result<(String, String)> {
        let v = v.with_context(|| format!("--ros-args {flag}: expected NAME:=VALUE"))?;
        let (k, val) = v
            .split_once(":=")
            .with_context(|| format!("--ros-args {flag} {v}: expected NAME:=VALUE"))?;
        if k.is_empty() || k.split('.').any(str::is_empty) {
            anyhow::bail!("--ros-args {flag} {v}: {k:?} is not a parameter name");
        }
        Ok((k.to_string(), val.to_string()))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--" => break,
            "-p" | "--param" => out.params.push(assignment(a, it.next())?),
            "--params-file" => out.params_files.push(PathBuf::from(
                it.next()
                    .context("--ros-args --params-file: expected a file")?,
            )),
            "-r" | "--remap" => {
                let (k, v) = assignment(a, it.next())?;
                if k != "__node" {
                    anyhow::bail!(
                        "--ros-args -r {k}:={v}: only __node:=NAME is understood (topic names come from the transport's namespace)"
                    );
                }
                out.node_name = Some(v);
            }
            other => anyhow::bail!(
                "--ros-args {other}: expected -p NAME:=VALUE, --params-file FILE or -r __node:=NAME"
            ),
        }
    }
    Ok(out)
}

pub fn run(a: RunArgs) -> Result<()> {
    let kind = NodeKind::parse(&a.node).with_context(|| {
        format!(
            "unknown node {:?}: expected env, reward, learner, evaluator or recorder",
            a.node
        )
    })?;
    let ros = parse_ros_args(&a.ros_args).map_err(|e| super::refuse(format!("{e:#}")))?;
    let name = ros.node_name.or(a.name).unwrap_or_else(|| a.node.clone());
    let files: Vec<PathBuf> = a.params.into_iter().chain(ros.params_files).collect();
    if files.is_empty() {
        return Err(super::refuse(
            "no parameters: give --params FILE or --ros-args --params-file FILE",
        ));
    }
    let params = NodeParams::load_all(&files, &ros.params, kind.name(), &name)
        .map_err(|e| super::refuse(e.to_string()))?;
    super::init_logging();
    let stop = Arc::new(AtomicBool::new(false));
    if matches!(kind, NodeKind::Learner | NodeKind::Env) {
        // The learner's update and the env's weights check, import and
        // rollout are on the pipeline's critical path: make this thread a
        // pool worker so that their two-core splits are cheap (an env
        // worker among several keeps its rollout on one core,
        // `nn::serially`).
        rayon::ThreadPoolBuilder::new()
            .use_current_thread()
            .build_global()
            .context("starting the thread pool")?;
    }
    {
        let name = name.clone();
        empower::transport::ros2::watch::install(move |what| start_over(&name, what));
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
    // Its ports are dropped: what else the transport holds goes now (the
    // signal handler keeps the transport itself to the process's end).
    ctx.transport.release();
    match &r {
        Ok(()) => ctx.log("exited"),
        Err(e) => ctx.log(format!("error: {e:#}")),
    }
    r
}

/// Restarts of a node stuck in DDS so far (see [`start_over`]).
const RESTARTS: &str = empower::transport::ros2::watch::RESTARTS_VAR;

/// A node stuck in a DDS call (`transport::ros2::watch`: a RustDDS
/// deadlock no thread of it can leave) starts over: the same program and
/// arguments in the same process, so that its PID (which a launcher
/// supervises), its log and its place in the run stay; peers see a
/// restart, as after a respawn. At most 3 times, then it fails.
fn start_over(name: &str, what: &str) {
    use std::os::unix::process::CommandExt;
    let n: u32 = std::env::var(RESTARTS)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let limit = empower::transport::ros2::watch::LIMIT.as_secs();
    eprintln!("{name}: {what} has not returned in {limit} s (a RustDDS deadlock)");
    if n >= 3 {
        eprintln!("{name}: stuck in DDS {} times; giving up", n + 1);
        std::process::exit(1);
    }
    eprintln!("{name}: starting over ({} of 3)", n + 1);
    let mut args = std::env::args_os();
    let argv0 = args.next().unwrap_or_default();
    let exe = std::env::current_exe().map_or(argv0, |p| p.into_os_string());
    let e = std::process::Command::new(exe)
        .args(args)
        .env(RESTARTS, (n + 1).to_string())
        .exec();
    eprintln!("{name}: cannot start over: {e}");
    std::process::exit(1);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_string).collect()
    }

    #[test]
    fn ros_args_as_a_ros_2_node_takes_them() {
        let r = parse_ros_args(&args(
            "-p seed:=5 --params-file a.yaml --param env.num_envs:=8 -r __node:=env_3 -- ignored",
        ))
        .unwrap();
        assert_eq!(r.params_files, vec![PathBuf::from("a.yaml")]);
        assert_eq!(
            r.params,
            vec![
                ("seed".to_string(), "5".to_string()),
                ("env.num_envs".to_string(), "8".to_string())
            ]
        );
        assert_eq!(r.node_name.as_deref(), Some("env_3"));
        for bad in [
            "-p seed=5",
            "-p :=5",
            "-p a..b:=1",
            "-r /x:=/y",
            "--enclave x",
            "-p",
        ] {
            assert!(parse_ros_args(&args(bad)).is_err(), "{bad}");
        }
    }
}
