//! `empower launch FILE`: starts every node of a launch file (processes,
//! or threads for the `local` transport), shows one progress bar for the
//! run, forwards Ctrl-C, respawns nodes marked `respawn: true`, and ends
//! with a summary table and the learning-curve PNG.

use anyhow::{Context, Result};
use clap::Args;
use empower::launch::{plan, Plan, PlannedNode};
use empower::msgs::{EvalResult, TrainStats};
use empower::nodes::params::TransportKind;
use empower::nodes::{self, make_transport, NodeCtx, NodeKind};
use empower::plot::{line_chart, Series};
use empower::transport::local::LocalTransport;
use empower::transport::topics::Topics;
use empower::transport::{Subscriber, Transport};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct LaunchArgs {
    /// Launch file (YAML).
    pub file: PathBuf,
    /// No progress bar (logs and summary only).
    #[arg(long)]
    pub quiet: bool,
    /// Run folder (default: <runs_dir>/<run_id> from the file).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// Where a node runs.
enum Handle {
    Process(Child),
    Thread(std::thread::JoinHandle<Result<()>>),
    Exited(bool),
}

struct Running {
    node: PlannedNode,
    handle: Handle,
    params_file: PathBuf,
    log: PathBuf,
    restarts: u32,
    died_at: Option<Instant>,
}

pub fn run(a: LaunchArgs) -> Result<()> {
    let plan = plan(&a.file, a.run_dir.as_deref())?;
    let run_dir = plan.run_dir.clone();
    std::fs::create_dir_all(run_dir.join("logs"))?;
    std::fs::create_dir_all(run_dir.join("params"))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))
            .context("installing the Ctrl-C handler")?;
    }
    let kind = plan.file.transport.kind;
    let local = LocalTransport::new();
    let transport: Arc<dyn Transport> =
        make_transport(&plan.file.transport, "launcher", Some(&local))?;
    let topics = Topics::new(&plan.file.transport.namespace);
    let mut stats = Subscriber::<TrainStats>::new(transport.as_ref(), topics.stats())?;
    let mut evals = Subscriber::<EvalResult>::new(transport.as_ref(), topics.eval())?;
    let learner_params = plan
        .nodes
        .iter()
        .find(|n| n.kind == NodeKind::Learner)
        .map(|n| n.params.run.clone())
        .expect("plan has a learner");
    let total: u64 = learner_params.phases.iter().map(|p| p.steps).sum();
    println!(
        "launch {}: run {} over {:?}, {} nodes, {} phases ({} env steps); run folder {}",
        a.file.display(),
        plan.file.run_id,
        kind,
        plan.nodes.len(),
        learner_params.phases.len(),
        total,
        run_dir.display()
    );
    let mut running: Vec<Running> = Vec::new();
    // Recorder and reward first, so nothing is missed; the learner last.
    let mut order: Vec<PlannedNode> = plan.nodes.clone();
    order.sort_by_key(|n| match n.kind {
        NodeKind::Recorder => 0,
        NodeKind::Reward => 1,
        NodeKind::Evaluator => 2,
        NodeKind::Env => 3,
        NodeKind::Learner => 4,
    });
    for n in order {
        let params_file = run_dir.join("params").join(format!("{}.yaml", n.name));
        std::fs::write(&params_file, &n.params_yaml)?;
        let log = run_dir.join("logs").join(format!("{}.log", n.name));
        let handle = start(&n, &params_file, &log, kind, &local, &stop)?;
        running.push(Running {
            node: n,
            handle,
            params_file,
            log,
            restarts: 0,
            died_at: None,
        });
        // The recorder must be subscribed before data flows.
        std::thread::sleep(Duration::from_millis(100));
    }
    let bar = (!a.quiet).then(|| {
        let b = ProgressBar::new(total.max(1));
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} env steps ({per_sec}, ETA {eta}) {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    });
    let mut all_evals: Vec<EvalResult> = Vec::new();
    let mut last_stats: Option<TrainStats> = None;
    let mut learner_done_at: Option<Instant> = None;
    let mut interrupted = false;
    let mut interrupted_at: Option<Instant> = None;
    let mut stragglers_stopped = false;
    let t0 = Instant::now();
    loop {
        while let Some(s) = stats.try_recv()? {
            last_stats = Some(s);
        }
        while let Some(e) = evals.try_recv()? {
            all_evals.push(e);
        }
        if let Some(b) = &bar {
            let steps = last_stats.as_ref().map_or(0, |s| s.env_steps);
            b.set_position(steps);
            let phase = last_stats
                .as_ref()
                .map_or("starting".into(), |s| s.phase.clone());
            let ev = all_evals
                .last()
                .map(|e| {
                    format!(
                        " | eval {}: return {:.2} ({:.0}% of optimal)",
                        e.phase,
                        e.mean_return,
                        e.fraction_of_optimal * 100.0
                    )
                })
                .unwrap_or_default();
            b.set_message(format!("{phase}{ev}"));
        }
        if stop.load(Ordering::Relaxed) && !interrupted && !stragglers_stopped {
            interrupted = true;
            if let Some(b) = &bar {
                b.println("interrupted: stopping every node (the bag is being closed)");
            }
            for r in &mut running {
                terminate(&mut r.handle);
            }
        }
        if stragglers_stopped {
            // Threads watch the shared flag.
            stop.store(true, Ordering::Relaxed);
        }
        // Reap, respawn.
        let mut all_exited = true;
        for r in &mut running {
            let status = poll(&mut r.handle);
            match status {
                None => all_exited = false,
                Some(ok) => {
                    if r.node.kind == NodeKind::Learner && ok && learner_done_at.is_none() {
                        learner_done_at = Some(Instant::now());
                    }
                    let finished = learner_done_at.is_some() || interrupted;
                    if !ok && r.node.respawn && !finished {
                        let died = *r.died_at.get_or_insert_with(Instant::now);
                        all_exited = false;
                        if died.elapsed().as_secs_f64() >= r.node.respawn_delay {
                            r.restarts += 1;
                            let msg = format!(
                                "node {} died; respawning (restart {}), log {}",
                                r.node.name,
                                r.restarts,
                                r.log.display()
                            );
                            match &bar {
                                Some(b) => b.println(msg),
                                None => println!("{msg}"),
                            }
                            r.handle = start(&r.node, &r.params_file, &r.log, kind, &local, &stop)?;
                            r.died_at = None;
                        }
                    } else if !ok && !finished && r.node.kind == NodeKind::Learner {
                        // Without a learner nothing can progress.
                        let msg =
                            format!("learner failed (see {}); stopping the run", r.log.display());
                        match &bar {
                            Some(b) => b.println(msg),
                            None => println!("{msg}"),
                        }
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
        }
        if all_exited {
            break;
        }
        // Stragglers after the learner finished: ask them to stop.
        if let Some(d) = learner_done_at {
            if d.elapsed() > Duration::from_secs(20) && interrupted_at.is_none() {
                interrupted = true;
                interrupted_at = Some(Instant::now());
                stragglers_stopped = true;
                for r in &mut running {
                    terminate(&mut r.handle);
                }
            }
        }
        if interrupted {
            let at = *interrupted_at.get_or_insert_with(Instant::now);
            if at.elapsed() > Duration::from_secs(15) {
                // Last resort after a grace period.
                for r in &mut running {
                    if let Handle::Process(c) = &mut r.handle {
                        let _ = c.kill();
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    while let Some(e) = evals.try_recv()? {
        all_evals.push(e);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let failed: Vec<&str> = running
        .iter()
        .filter(|r| matches!(r.handle, Handle::Exited(false)))
        .map(|r| r.node.name.as_str())
        .collect();
    println!(
        "run {} {} in {:.1} s{}",
        plan.file.run_id,
        if learner_done_at.is_some() {
            "finished"
        } else {
            "stopped"
        },
        t0.elapsed().as_secs_f64(),
        if failed.is_empty() {
            String::new()
        } else {
            format!(
                "; nodes that failed: {} (logs in {})",
                failed.join(", "),
                run_dir.join("logs").display()
            )
        }
    );
    summary(&plan, &all_evals)?;
    if !failed.is_empty() && learner_done_at.is_some() {
        anyhow::bail!("nodes failed: {}", failed.join(", "));
    }
    Ok(())
}

fn start(
    n: &PlannedNode,
    params_file: &Path,
    log: &Path,
    kind: TransportKind,
    local: &LocalTransport,
    stop: &Arc<AtomicBool>,
) -> Result<Handle> {
    if kind == TransportKind::Local {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .with_context(|| format!("opening {}", log.display()))?;
        let ctx = NodeCtx {
            name: n.name.clone(),
            params: n.params.clone(),
            transport: Arc::new(local.clone()),
            stop: stop.clone(),
            started: Instant::now(),
            log_file: Some(Arc::new(Mutex::new(file))),
        };
        let k = n.kind;
        let h = std::thread::Builder::new()
            .name(n.name.clone())
            .spawn(move || {
                let r = nodes::run(k, &ctx);
                if let Err(e) = &r {
                    ctx.log(format!("error: {e:#}"));
                }
                r
            })?;
        return Ok(Handle::Thread(h));
    }
    let out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    let exe = std::env::current_exe().context("locating the empower binary")?;
    let child = Command::new(exe)
        .arg("run")
        .arg(n.kind.name())
        .arg("--params")
        .arg(params_file)
        .arg("--name")
        .arg(&n.name)
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out)
        .spawn()
        .with_context(|| format!("starting node {}", n.name))?;
    Ok(Handle::Process(child))
}

/// Some(success) once the node has exited.
fn poll(h: &mut Handle) -> Option<bool> {
    let done = match h {
        Handle::Exited(ok) => return Some(*ok),
        Handle::Process(c) => match c.try_wait() {
            Ok(Some(s)) => Some(s.success()),
            Ok(None) => None,
            Err(_) => Some(false),
        },
        Handle::Thread(t) => t.is_finished().then_some(true),
    };
    let ok = done?;
    let ok = match std::mem::replace(h, Handle::Exited(ok)) {
        Handle::Thread(t) => matches!(t.join(), Ok(Ok(()))),
        _ => ok,
    };
    *h = Handle::Exited(ok);
    Some(ok)
}

/// Asks a node to stop (SIGTERM; threads watch the shared stop flag).
fn terminate(h: &mut Handle) {
    if let Handle::Process(c) = h {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe {
            libc::kill(c.id() as libc::pid_t, libc::SIGTERM);
        }
    }
}

/// Table per phase and the learning curves.
fn summary(plan: &Plan, evals: &[EvalResult]) -> Result<()> {
    let mut by_phase: BTreeMap<String, Vec<&EvalResult>> = BTreeMap::new();
    for e in evals {
        by_phase.entry(e.phase.clone()).or_default().push(e);
    }
    let phases: Vec<String> = plan
        .nodes
        .iter()
        .find(|n| n.kind == NodeKind::Learner)
        .map(|n| n.params.run.phases.iter().map(|p| p.name.clone()).collect())
        .unwrap_or_default();
    println!(
        "{:<14} {:>6} {:>14} {:>14} {:>16}",
        "phase", "evals", "final return", "final/optimal", "AUC (/optimal)"
    );
    let mut series = Vec::new();
    for name in &phases {
        let Some(v) = by_phase.get_mut(name) else {
            println!("{name:<14} {:>6}", 0);
            continue;
        };
        v.sort_by_key(|e| e.phase_env_steps);
        let last = v.last().expect("non-empty");
        let auc = v.iter().map(|e| e.fraction_of_optimal).sum::<f64>() / v.len() as f64;
        println!(
            "{name:<14} {:>6} {:>14.3} {:>14.3} {:>16.3}",
            v.len(),
            last.mean_return,
            last.fraction_of_optimal,
            auc
        );
        series.push(Series {
            name: if name == "pretrain" {
                "pretrain (intrinsic)".into()
            } else {
                name.clone()
            },
            xs: v.iter().map(|e| e.phase_env_steps as f64).collect(),
            mean: v.iter().map(|e| e.fraction_of_optimal).collect(),
            sem: vec![0.0; v.len()],
        });
    }
    if !series.is_empty() {
        let png = plan.run_dir.join("curves.png");
        line_chart(
            &format!("{}: evaluation return / optimal", plan.file.run_id),
            "environment steps of the phase",
            "return / optimal",
            &series,
        )
        .write_png(&png)?;
        println!("learning curves: {}", png.display());
    }
    let bag = plan.run_dir.join("run.mcap");
    if bag.exists() {
        println!(
            "bag: {} (empower bag info {})",
            bag.display(),
            bag.display()
        );
    }
    Ok(())
}
