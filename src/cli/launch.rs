//! `empower launch FILE`: validates the launch file, refuses to reuse a run
//! folder or a namespace that a live run holds, starts every node
//! (processes, or threads for the `local` transport), supervises them
//! (`nodes::supervisor`: respawn, fail fast, signals), shows one progress
//! bar with the nodes' states, and ends with a summary table and the
//! learning-curve PNG.
//!
//! The event loop is tokio's (current-thread): child exits, SIGINT /
//! SIGTERM, timers, and the run's topics (read by a thread that waits on
//! the transport and forwards what arrives).

use anyhow::{Context, Result};
use clap::Args;
use empower::launch::{plan, Plan, PlannedNode};
use empower::msgs::{DiagnosticArray, EvalResult, Message, TrainStats};
use empower::nodes::learner::{resume_params, Checkpoints};
use empower::nodes::params::TransportKind;
use empower::nodes::runtime::{NodeState, RunKey, RunStatus, DRAIN_GRACE};
use empower::nodes::supervisor::{Action, Event, Exit, Outcome, Spec, Supervisor};
use empower::nodes::{self, make_transport, NodeCtx, NodeKind};
use empower::plot::{line_chart, Series};
use empower::rl::agent::PhaseReward;
use empower::transport::local::LocalTransport;
use empower::transport::topics::Topics;
use empower::transport::{Filter, Subscriber, Transport};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::{unbounded_channel, UnboundedSender};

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
    /// Continue the run in an existing run folder from its checkpoint (its
    /// parameters must match the file's).
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Delete an existing run folder (bag, checkpoints, logs) and start over.
    #[arg(long)]
    pub overwrite: bool,
}

/// Grace between asking nodes to stop and killing them.
const GRACE: Duration = Duration::from_secs(3);

pub fn run(a: LaunchArgs) -> Result<()> {
    let plan = plan(&a.file, a.run_dir.as_deref()).map_err(|e| super::refuse(e.to_string()))?;
    let run_dir = plan.run_dir.clone();
    check_run_folder(&plan, &a)?;
    let _lock = NamespaceLock::take(&plan)?;
    std::fs::create_dir_all(run_dir.join("logs"))?;
    std::fs::create_dir_all(run_dir.join("params"))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the launcher's event loop")?;
    let outcome = rt.block_on(supervise(&plan, a.quiet))?;
    match outcome {
        Outcome::Finished => Ok(()),
        Outcome::Failed { node, reason } => Err(super::Exit {
            code: 1,
            message: format!("run {} failed: node {node}: {reason}", plan.file.run_id),
        }
        .into()),
        o @ Outcome::Interrupted { .. } => Err(super::Exit {
            code: o.exit_code(),
            message: format!("run {} interrupted", plan.file.run_id),
        }
        .into()),
    }
}

/// A run folder that holds an earlier run is never reused silently.
fn check_run_folder(plan: &Plan, a: &LaunchArgs) -> Result<()> {
    let dir = &plan.run_dir;
    let used = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some());
    let ck = Checkpoints::of_run(dir);
    if a.resume {
        let learner = plan
            .nodes
            .iter()
            .find(|n| n.kind == NodeKind::Learner)
            .context("plan has a learner")?;
        let Some(st) = ck.state().map_err(|e| super::refuse(format!("{e:#}")))? else {
            return Err(super::refuse(format!(
                "--resume: {} has no checkpoint to resume from",
                ck.dir.display()
            )));
        };
        let want = resume_params(&learner.params.run);
        if st.params != want {
            let diff = differing_keys(&st.params, &want);
            return Err(super::refuse(format!(
                "--resume: the checkpoint in {} was made with other parameters ({}); use --overwrite to start over",
                ck.dir.display(),
                diff.join(", ")
            )));
        }
        if st.run_finished {
            return Err(super::refuse(format!(
                "--resume: run {} in {} has already finished",
                plan.file.run_id,
                dir.display()
            )));
        }
        return Ok(());
    }
    if used {
        if a.overwrite {
            std::fs::remove_dir_all(dir)
                .with_context(|| format!("--overwrite: removing {}", dir.display()))?;
            return Ok(());
        }
        let bags: Vec<String> = std::fs::read_dir(dir)
            .map(|d| {
                d.flatten()
                    .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
                    .map(|e| {
                        let mb = e.metadata().map_or(0, |m| m.len()) as f64 / 1e6;
                        format!("{} ({mb:.1} MB)", e.file_name().to_string_lossy())
                    })
                    .collect()
            })
            .unwrap_or_default();
        return Err(super::refuse(format!(
            "run folder {} already holds a run{}; pass --resume to continue it or --overwrite to replace it",
            dir.display(),
            if bags.is_empty() {
                String::new()
            } else {
                format!(" (bag {})", bags.join(", "))
            }
        )));
    }
    Ok(())
}

fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    match (a.as_object(), b.as_object()) {
        (Some(a), Some(b)) => a
            .keys()
            .chain(b.keys())
            .filter(|k| a.get(*k) != b.get(*k))
            .cloned()
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect(),
        _ => vec!["(all)".into()],
    }
}

/// A host-wide lock per namespace, held for the run: a second launch onto
/// the same namespace is refused naming the run that holds it. (flock:
/// released by the kernel when the launcher dies.)
struct NamespaceLock {
    _file: std::fs::File,
}

impl NamespaceLock {
    fn take(plan: &Plan) -> Result<NamespaceLock> {
        use std::io::{Read, Seek, Write};
        use std::os::fd::AsRawFd;
        let t = &plan.file.transport;
        let dir = std::env::temp_dir().join(format!("empower-{}", unsafe { libc::getuid() }));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let ns: String = Topics::new(&t.namespace)
            .namespace
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        let domain = if t.kind == TransportKind::Ros2 {
            format!("ros2-{}", t.dds().map_or(0, |d| d.domain_id))
        } else {
            "host".into()
        };
        let path = dir.join(format!("{domain}{ns}.lock"));
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        // SAFETY: flock on a descriptor we own.
        let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            let mut holder = String::new();
            let _ = f.read_to_string(&mut holder);
            return Err(super::refuse(format!(
                "namespace {} is in use by a live run ({}); give this run another `transport: {{namespace: …}}`",
                t.namespace,
                holder.trim()
            )));
        }
        let _ = f.set_len(0);
        let _ = f.rewind();
        let _ = write!(
            f,
            "run {} (pid {}, folder {})",
            plan.file.run_id,
            std::process::id(),
            plan.run_dir.display()
        );
        Ok(NamespaceLock { _file: f })
    }
}

/// What the launcher's event loop hears.
enum Input {
    Exited(String, Exit),
    Status(DiagnosticArray),
    Stats(TrainStats),
    Eval(EvalResult),
}

/// A started node.
enum Handle {
    Process(u32),
    Thread {
        stop: Arc<AtomicBool>,
        transport: Arc<dyn Transport>,
    },
}

struct Launcher<'a> {
    plan: &'a Plan,
    kind: TransportKind,
    local: LocalTransport,
    tx: UnboundedSender<Input>,
    handles: BTreeMap<String, Handle>,
    /// How many times each node was started (a log file per incarnation is
    /// not needed: logs append).
    params_files: BTreeMap<String, PathBuf>,
}

impl Launcher<'_> {
    /// Each node's parameters file (`<run_dir>/params/<node>.yaml`), written
    /// before any node starts.
    fn write_params(&mut self) -> Result<()> {
        for n in &self.plan.nodes {
            let f = self
                .plan
                .run_dir
                .join("params")
                .join(format!("{}.yaml", n.name));
            std::fs::write(&f, &n.params_yaml)
                .with_context(|| format!("writing {}", f.display()))?;
            self.params_files.insert(n.name.clone(), f);
        }
        Ok(())
    }

    /// Does what the supervisor says; a node that cannot be started counts
    /// as exited (its follow-up actions are returned).
    fn act(&mut self, sup: &mut Supervisor, act: Action, say: &dyn Fn(&str)) -> Vec<Action> {
        match act {
            Action::Start(n) => {
                if let Err(e) = self.start(&n) {
                    say(&format!("could not start {n}: {e:#}"));
                    let exit = Event::Exited {
                        node: n,
                        status: Exit::Code(-1),
                    };
                    return sup.handle(Instant::now(), exit);
                }
            }
            Action::Stop(n) => self.signal(&n, libc::SIGTERM),
            Action::Kill(n) => self.signal(&n, libc::SIGKILL),
            Action::Say(s) => say(&s),
        }
        Vec::new()
    }

    fn node(&self, name: &str) -> Option<&PlannedNode> {
        self.plan.nodes.iter().find(|n| n.name == name)
    }

    fn log_path(&self, name: &str) -> PathBuf {
        self.plan.run_dir.join("logs").join(format!("{name}.log"))
    }

    /// Starts a node: a thread over the local transport, else a process
    /// (`empower run`) whose output goes to its log.
    fn start(&mut self, name: &str) -> Result<()> {
        let n = self.node(name).context("unknown node")?.clone();
        let log = self.log_path(name);
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .with_context(|| format!("opening {}", log.display()))?;
        let handle = if self.kind == TransportKind::Local {
            self.start_thread(&n, out)?
        } else {
            self.start_process(&n, out)?
        };
        self.handles.insert(n.name.clone(), handle);
        Ok(())
    }

    fn start_thread(&self, n: &PlannedNode, log: std::fs::File) -> Result<Handle> {
        let stop = Arc::new(AtomicBool::new(false));
        let transport = make_transport(&n.params.run.transport, &n.name, Some(&self.local))?;
        let ctx = NodeCtx {
            name: n.name.clone(),
            params: n.params.clone(),
            transport: transport.clone(),
            stop: stop.clone(),
            started: Instant::now(),
            log_file: Some(Arc::new(Mutex::new(log))),
        };
        let (k, tx, nm) = (n.kind, self.tx.clone(), n.name.clone());
        std::thread::Builder::new()
            .name(n.name.clone())
            .spawn(move || {
                let r = nodes::run(k, &ctx);
                if let Err(e) = &r {
                    ctx.log(format!("error: {e:#}"));
                }
                let code = if r.is_ok() { 0 } else { 1 };
                let _ = tx.send(Input::Exited(nm, Exit::Code(code)));
            })?;
        Ok(Handle::Thread { stop, transport })
    }

    fn start_process(&self, n: &PlannedNode, out: std::fs::File) -> Result<Handle> {
        let exe = std::env::current_exe().context("locating the empower binary")?;
        let mut cmd = tokio::process::Command::new(exe);
        cmd.arg("run")
            .arg(n.kind.name())
            .arg("--params")
            .arg(&self.params_files[&n.name])
            .arg("--name")
            .arg(&n.name)
            .stdin(std::process::Stdio::null())
            .stdout(out.try_clone()?)
            .stderr(out);
        let parent = std::process::id();
        // SAFETY: between fork and exec only async-signal-safe calls: a
        // node must not outlive a launcher killed with SIGKILL.
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                if libc::getppid() as u32 != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting node {}", n.name))?;
        let pid = child.id().unwrap_or(0);
        let (tx, nm) = (self.tx.clone(), n.name.clone());
        tokio::spawn(async move {
            use std::os::unix::process::ExitStatusExt;
            let exit = match child.wait().await {
                Ok(s) => match (s.code(), s.signal()) {
                    (Some(c), _) => Exit::Code(c),
                    (None, Some(sig)) => Exit::Signal(sig),
                    _ => Exit::Code(-1),
                },
                Err(_) => Exit::Code(-1),
            };
            let _ = tx.send(Input::Exited(nm, exit));
        });
        Ok(Handle::Process(pid))
    }

    fn signal(&self, name: &str, sig: i32) {
        match self.handles.get(name) {
            Some(Handle::Process(pid)) if *pid > 0 => {
                // SAFETY: kill(2) on the pid of a child we started.
                unsafe {
                    libc::kill(*pid as libc::pid_t, sig);
                }
            }
            Some(Handle::Thread { stop, transport }) => {
                stop.store(true, Ordering::Relaxed);
                transport.close();
                transport.waker().wake();
            }
            _ => {}
        }
    }
}

/// The last line of a node's log that looks like an error.
fn last_error_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|l| l.contains("error") || l.contains("panicked"))
        .map(|l| l.trim().to_string())
}

/// The file of a run folder with every node's last status.
pub const STATUS_FILE: &str = "status.json";

/// What the launcher has heard of the run.
struct Heard {
    key: RunKey,
    evals: Vec<EvalResult>,
    /// Per evaluator: the evaluations its final status says it published,
    /// and the sequence numbers received from its current instance.
    evals_final: BTreeMap<String, u64>,
    evals_seen: BTreeMap<String, BTreeSet<u64>>,
    last_stats: Option<TrainStats>,
    states: BTreeMap<String, NodeState>,
    /// Every node's last status, kept in the run folder (`status.json`).
    last_status: BTreeMap<String, RunStatus>,
}

impl Heard {
    fn new(plan: &Plan) -> Heard {
        Heard::of(RunKey {
            run_id: plan.file.run_id.clone(),
            namespace: Topics::new(&plan.file.transport.namespace).namespace,
        })
    }

    fn of(key: RunKey) -> Heard {
        Heard {
            key,
            evals: Vec::new(),
            evals_final: BTreeMap::new(),
            evals_seen: BTreeMap::new(),
            last_stats: None,
            states: BTreeMap::new(),
            last_status: BTreeMap::new(),
        }
    }

    /// Takes a status array; returns the state changes, for the supervisor.
    fn statuses(&mut self, a: &DiagnosticArray, say: &dyn Fn(&str)) -> Vec<Event> {
        let mut evs = Vec::new();
        let ours = a.status.iter().filter(|s| self.key.owns(s));
        for s in ours.filter_map(|s| RunStatus::from_msg(s).ok()) {
            if s.kind == NodeKind::Evaluator && s.final_counts {
                let n = s.published.get("eval").copied().unwrap_or(0);
                self.evals_final.insert(s.node.clone(), n);
            }
            if self.states.insert(s.node.clone(), s.state) != Some(s.state) {
                if s.state == NodeState::Failed {
                    say(&format!("node {} {}", s.node, s.describe()));
                }
                evs.push(Event::State {
                    node: s.node.clone(),
                    state: s.state,
                    message: s.reason.clone(),
                });
            }
            self.last_status.insert(s.node.clone(), s);
        }
        evs
    }

    /// Keeps an evaluation for the summary, noting how far its evaluator got.
    fn eval(&mut self, e: EvalResult) {
        note_seq(&mut self.evals_seen, &e);
        self.evals.push(e);
    }

    /// Takes the evaluations of `topic` in the bag at `path` that this
    /// run's evaluators published (a bag it cannot read adds nothing).
    fn evals_from_bag(&mut self, path: &Path, topic: &str) {
        let Ok(reader) = empower::bag::reader::BagReader::open(path) else {
            return;
        };
        let mut in_bag = BTreeMap::new();
        for m in reader.filter(|m| m.topic == topic) {
            let Ok(e) = EvalResult::decode(&m.data) else {
                continue;
            };
            let ours = e.header.run_id == self.key.run_id;
            if !ours || !self.evals_final.contains_key(&e.header.publisher) {
                continue;
            }
            note_seq(&mut in_bag, &e);
            // A message is its header (publisher, number, stamp): one the
            // launcher has is not taken twice.
            if !self.evals.iter().any(|h| h.header == e.header) {
                self.evals.push(e);
            }
        }
        // The final statuses are the last instances': both the bag's and
        // the launcher's last instance of an evaluator are that one.
        for (n, seqs) in in_bag {
            self.evals_seen.entry(n).or_default().extend(seqs);
        }
    }

    /// Whether an evaluator's last announced evaluation has not arrived
    /// (it may still be on its way). DDS delivers a publisher's messages in
    /// order, so a gap before the last one received is not: it was lost.
    fn evals_pending(&self) -> bool {
        let next = |n: &String| {
            self.evals_seen
                .get(n)
                .and_then(|s| s.last())
                .map_or(0, |l| l + 1)
        };
        self.evals_final.iter().any(|(n, want)| next(n) < *want)
    }

    /// How many evaluations the evaluators' final statuses announced that
    /// have not arrived (a gap anywhere, not only at the end).
    fn evals_missing(&self) -> u64 {
        let got = |n: &String| self.evals_seen.get(n).map_or(0, |s| s.len() as u64);
        let short = self
            .evals_final
            .iter()
            .map(|(n, want)| want.saturating_sub(got(n)));
        short.sum()
    }

    /// The progress bar's message: phase, last evaluation, node states.
    fn progress(&self, plan: &Plan, b: &ProgressBar) {
        let stats = self.last_stats.as_ref();
        b.set_position(stats.map_or(0, |s| s.env_steps));
        let phase = stats.map_or("starting".into(), |s| s.phase.clone());
        let ev = self
            .evals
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
        b.set_message(format!(
            "{phase}{ev} | {}",
            node_summary(plan, &self.states)
        ));
    }
}

/// The thread that reads the run's topics (stats, evaluations, statuses)
/// and forwards them to the event loop; it stops once `stop` is set, after
/// one more read of stats and evaluations (what arrived last counts).
fn spawn_reader(
    plan: &Plan,
    transport: Arc<dyn Transport>,
    learner: &str,
    tx: UnboundedSender<Input>,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<Result<()>>> {
    let (t, run_id) = (transport, &plan.file.run_id);
    let topics = Topics::new(&plan.file.transport.namespace);
    let mut stats = Subscriber::<TrainStats>::filtered(
        t.as_ref(),
        topics.stats(),
        Filter::from(run_id, [learner.to_string()]),
    )?;
    let evaluators = plan
        .nodes
        .iter()
        .filter(|n| n.kind == NodeKind::Evaluator)
        .map(|n| n.name.clone());
    let mut evals = Subscriber::<EvalResult>::filtered(
        t.as_ref(),
        topics.eval(),
        Filter::from(run_id, evaluators),
    )?;
    let mut diag = Subscriber::<DiagnosticArray>::new(t.as_ref(), Topics::diagnostics())?;
    Ok(std::thread::Builder::new()
        .name("launcher-topics".into())
        .spawn(move || -> Result<()> {
            loop {
                let stopping = stop.load(Ordering::Relaxed);
                let mut any = false;
                while let Some(m) = stats.try_recv()? {
                    any = true;
                    let _ = tx.send(Input::Stats(m));
                }
                while let Some(m) = evals.try_recv()? {
                    any = true;
                    let _ = tx.send(Input::Eval(m));
                }
                if stopping {
                    break;
                }
                while let Some(m) = diag.try_recv()? {
                    any = true;
                    let _ = tx.send(Input::Status(m));
                }
                if !any {
                    t.wait(Duration::from_secs(1))?;
                }
            }
            Ok(())
        })?)
}

/// The progress bar (none with `--quiet`).
fn progress_bar(total: u64, quiet: bool) -> Option<ProgressBar> {
    (!quiet).then(|| {
        let b = ProgressBar::new(total.max(1));
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} env steps ({per_sec}, ETA {eta}) {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    })
}

/// The supervisor's nodes: those this launcher starts (remote ones are
/// started elsewhere).
fn specs(plan: &Plan) -> Vec<Spec> {
    plan.nodes
        .iter()
        .filter(|n| !n.remote)
        .map(|n| Spec {
            name: n.name.clone(),
            respawn: n.respawn,
            respawn_delay: Duration::from_secs_f64(n.respawn_delay),
            max_restarts: n.respawn_max,
        })
        .collect()
}

async fn supervise(plan: &Plan, quiet: bool) -> Result<Outcome> {
    let kind = plan.file.transport.kind;
    let learner = plan
        .nodes
        .iter()
        .find(|n| n.kind == NodeKind::Learner)
        .context("plan has a learner")?;
    let phases = &learner.params.run.phases;
    let total: u64 = phases.iter().map(|p| p.steps).sum();
    println!(
        "launch: run {} over {kind:?}, {} nodes, {} phases ({total} env steps); run folder {}",
        plan.file.run_id,
        plan.nodes.len(),
        phases.len(),
        plan.run_dir.display()
    );
    let local = LocalTransport::new();
    let transport: Arc<dyn Transport> =
        make_transport(&plan.file.transport, "launcher", Some(&local))?;
    let (tx, mut rx) = unbounded_channel::<Input>();
    let reader_stop = Arc::new(AtomicBool::new(false));
    let reader = spawn_reader(
        plan,
        transport.clone(),
        &learner.name,
        tx.clone(),
        reader_stop.clone(),
    )?;
    let mut l = Launcher {
        plan,
        kind,
        local,
        tx,
        handles: BTreeMap::new(),
        params_files: BTreeMap::new(),
    };
    l.write_params()?;
    let (mut sup, first) = Supervisor::new(specs(plan), GRACE);
    let bar = progress_bar(total, quiet);
    let say = |line: &str| match &bar {
        Some(b) => b.println(line),
        None => println!("{line}"),
    };
    let mut heard = Heard::new(plan);
    let t0 = Instant::now();
    run_loop(&mut l, &mut sup, first, &mut rx, &mut heard, &bar, &say).await?;
    // A finished run's summary has every evaluation the evaluators say they
    // published (the last may still be on its way); bounded by the drain
    // grace, as the nodes' own drains are.
    if matches!(sup.outcome(), Some(Outcome::Finished)) {
        let until = tokio::time::Instant::now() + DRAIN_GRACE;
        while heard.evals_pending() {
            match tokio::time::timeout_at(until, rx.recv()).await {
                Ok(Some(i)) => take_input(&mut heard, i, &say),
                _ => break,
            }
        }
    }
    reader_stop.store(true, Ordering::Relaxed);
    transport.waker().wake();
    let _ = reader.join();
    // What arrived with the last messages.
    while let Ok(i) = rx.try_recv() {
        take_input(&mut heard, i, &say);
    }
    write_status(plan, &heard.last_status)?;
    mend_bags(plan, &say);
    if heard.evals_missing() > 0 {
        evals_from_bags(plan, &mut heard, &say);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = sup.outcome().cloned().unwrap_or(Outcome::Finished);
    report(&l, &outcome, t0)?;
    summary(plan, &heard.evals)?;
    Ok(outcome)
}

/// Notes an evaluation's sequence number among its publisher's. A
/// respawned evaluator numbers from 0 again and its final status counts
/// only its own, so a number not above the last starts a new instance.
fn note_seq(seen: &mut BTreeMap<String, BTreeSet<u64>>, e: &EvalResult) {
    let s = seen.entry(e.header.publisher.clone()).or_default();
    if s.last().is_some_and(|&l| e.header.seq <= l) {
        s.clear();
    }
    s.insert(e.header.seq);
}

/// The bag files of each recorder this launcher started, and whether the
/// recorder writes the run folder's own (not a `bag:` of its own).
fn local_bags(plan: &Plan) -> Vec<(Vec<PathBuf>, bool)> {
    let recorders = plan
        .nodes
        .iter()
        .filter(|n| n.kind == NodeKind::Recorder && !n.remote);
    let bags = recorders.map(|n| match n.params.node.recorder.bag.as_str() {
        "" => (
            empower::bag::folder::bag_files(&plan.run_dir).unwrap_or_default(),
            true,
        ),
        bag => (vec![PathBuf::from(bag)], false),
    });
    bags.collect()
}

/// Every node of this launcher has ended: a bag its recorder left without
/// an end (killed, not respawned) is made whole, and the folder's rosbag2
/// metadata lists it, so stock readers need no `bag recover`.
fn mend_bags(plan: &Plan, say: &dyn Fn(&str)) {
    for (bags, in_folder) in local_bags(plan) {
        let mended = empower::bag::mend::make_whole(&bags);
        for m in &mended {
            say(&format!("launch: {m}"));
        }
        if !mended.is_empty() && in_folder {
            if let Err(e) = empower::bag::folder::write_metadata(&plan.run_dir) {
                say(&format!("launch: the bag folder's metadata.yaml: {e}"));
            }
        }
    }
}

/// The evaluations the launcher's own subscription missed, read from the
/// run's bags. Its reader is a reliable DDS reader like the recorder's, yet
/// over a lossy link it has been seen to miss a few (3 of 67 at 1 % UDP
/// loss) that the recorder got; the table and the curves would then differ
/// from a clean run's. Reads whole bags, so only when something is missing.
fn evals_from_bags(plan: &Plan, heard: &mut Heard, say: &dyn Fn(&str)) {
    let before = heard.evals_missing();
    let topic = Topics::new(&plan.file.transport.namespace).eval().name;
    for path in local_bags(plan).into_iter().flat_map(|(bags, _)| bags) {
        heard.evals_from_bag(&path, &topic);
    }
    let after = heard.evals_missing();
    if after < before {
        say(&format!(
            "launch: {} evaluations the launcher did not receive were read from the bag",
            before - after
        ));
    }
    if after > 0 {
        say(&format!(
            "launch: {after} evaluations the evaluators published are missing from the table"
        ));
    }
}

/// An input that is not the supervisor's business (after the loop).
fn take_input(heard: &mut Heard, i: Input, say: &dyn Fn(&str)) {
    match i {
        Input::Eval(e) => heard.eval(e),
        Input::Status(a) => {
            heard.statuses(&a, say);
        }
        Input::Stats(s) => heard.last_stats = Some(s),
        Input::Exited(..) => {}
    }
}

/// The event loop: the supervisor's actions, then the next input (a child
/// exit, a status, stats, an evaluation), a signal or the supervisor's
/// timer, until the supervisor has an outcome.
async fn run_loop(
    l: &mut Launcher<'_>,
    sup: &mut Supervisor,
    first: Vec<Action>,
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<Input>,
    heard: &mut Heard,
    bar: &Option<ProgressBar>,
    say: &dyn Fn(&str),
) -> Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut pending = first;
    loop {
        for act in std::mem::take(&mut pending) {
            pending.extend(l.act(sup, act, say));
        }
        if sup.outcome().is_some() {
            return Ok(());
        }
        if let Some(b) = bar {
            heard.progress(l.plan, b);
        }
        let deadline = sup.next_deadline();
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(tokio::time::Instant::from_std(d)).await,
                None => std::future::pending::<()>().await,
            }
        };
        let ev = tokio::select! {
            Some(i) = rx.recv() => match i {
                Input::Exited(node, status) => Some(Event::Exited { node, status }),
                Input::Status(a) => {
                    for e in heard.statuses(&a, say) {
                        pending.extend(sup.handle(Instant::now(), e));
                    }
                    None
                }
                other => {
                    take_input(heard, other, say);
                    None
                }
            },
            _ = sigint.recv() => Some(Event::Signal(libc::SIGINT)),
            _ = sigterm.recv() => Some(Event::Signal(libc::SIGTERM)),
            _ = sleep => Some(Event::Tick),
        };
        if let Some(ev) = ev {
            if let Event::Exited { node, .. } = &ev {
                heard.states.remove(node);
            }
            pending.extend(sup.handle(Instant::now(), ev));
        }
    }
}

/// The run's outcome line (and a failed node's last error line).
fn report(l: &Launcher, outcome: &Outcome, t0: Instant) -> Result<()> {
    let plan = l.plan;
    println!(
        "run {} {} in {:.1} s",
        plan.file.run_id,
        match outcome {
            Outcome::Finished => "finished".to_string(),
            Outcome::Failed { node, .. } => format!("FAILED (node {node})"),
            Outcome::Interrupted { signal } => format!("interrupted (signal {signal})"),
        },
        t0.elapsed().as_secs_f64()
    );
    if let Outcome::Failed { node, .. } = outcome {
        if let Some(line) = last_error_line(&l.log_path(node)) {
            println!("{node}: {line}");
        }
        println!("logs: {}", plan.run_dir.join("logs").display());
    }
    Ok(())
}

/// Every node's last status as `<run_dir>/status.json` (what it published,
/// dropped, and where its time went), for tools that read numbers.
fn write_status(plan: &Plan, last: &BTreeMap<String, RunStatus>) -> Result<()> {
    let f = plan.run_dir.join(STATUS_FILE);
    let text = serde_json::to_string_pretty(last)?;
    std::fs::write(&f, text).with_context(|| format!("writing {}", f.display()))
}

/// `6 running` / `4 running, 1 starting, 1 failed`.
fn node_summary(plan: &Plan, states: &BTreeMap<String, NodeState>) -> String {
    let mut by: BTreeMap<&str, usize> = BTreeMap::new();
    for n in &plan.nodes {
        let s = states.get(&n.name).map_or("starting", |s| s.as_str());
        *by.entry(s).or_default() += 1;
    }
    let parts: Vec<String> = by.iter().map(|(s, n)| format!("{n} {s}")).collect();
    format!("nodes: {}", parts.join(", "))
}

/// Table per phase and the learning curves.
fn summary(plan: &Plan, evals: &[EvalResult]) -> Result<()> {
    let mut by_phase: BTreeMap<String, Vec<&EvalResult>> = BTreeMap::new();
    for e in evals {
        by_phase.entry(e.phase.clone()).or_default().push(e);
    }
    let phases: Vec<(String, PhaseReward)> = plan
        .nodes
        .iter()
        .find(|n| n.kind == NodeKind::Learner)
        .map(|n| {
            let phases = n.params.run.phases.iter();
            phases.map(|p| (p.name.clone(), p.reward)).collect()
        })
        .unwrap_or_default();
    println!(
        "{:<14} {:>6} {:>14} {:>14} {:>16}",
        "phase", "evals", "final return", "final/optimal", "AUC (/optimal)"
    );
    let mut series = Vec::new();
    for (name, reward) in &phases {
        let Some(v) = by_phase.get_mut(name) else {
            println!("{name:<14} {:>6}", 0);
            continue;
        };
        // One result per evaluation point (a re-issued version is evaluated
        // at the same point).
        v.sort_by_key(|e| (e.phase_env_steps, e.policy_version));
        v.dedup_by_key(|e| e.phase_env_steps);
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
            name: if *reward == PhaseReward::Intrinsic {
                format!("{name} (intrinsic)")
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
        .save(&png)?;
        println!("learning curves: {}", png.display());
    }
    let mut bags: Vec<PathBuf> = std::fs::read_dir(&plan.run_dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    bags.sort();
    for bag in bags {
        println!(
            "bag: {} (empower bag info {})",
            bag.display(),
            bag.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use empower::bag::BagWriter;
    use empower::msgs::{all_schemas, MsgHeader};

    fn eval(run: &str, publisher: &str, seq: u64) -> EvalResult {
        EvalResult {
            header: MsgHeader {
                run_id: run.into(),
                publisher: publisher.into(),
                seq,
                ..Default::default()
            },
            phase: "pretrain".into(),
            phase_env_steps: 1000 * (seq + 1),
            ..Default::default()
        }
    }

    /// A gap anywhere in an evaluator's sequence is missing, and the bag
    /// fills it: once each, only this run's, only announced evaluators'.
    #[test]
    fn evaluations_the_launcher_missed_are_read_from_the_bag() {
        let dir = std::env::temp_dir().join(format!("empower-heard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bag = dir.join("run.mcap");
        let topics = Topics::new("/t");
        let topic = topics.eval();
        let mut w = BagWriter::create(&bag, std::slice::from_ref(&topic), &all_schemas()).unwrap();
        // A first instance of the evaluator (killed after two), then its
        // respawn, which numbers from 0 again.
        let mut first = [eval("r", "evaluator", 0), eval("r", "evaluator", 1)];
        for e in first.iter_mut() {
            e.header.stamp.sec = 1;
        }
        let recorded = [
            first[0].clone(),
            first[1].clone(),
            eval("r", "evaluator", 0),
            eval("r", "evaluator", 1),
            eval("r", "evaluator", 2),
            eval("other", "evaluator", 1),
            eval("r", "intruder", 7),
        ];
        for (i, e) in recorded.iter().enumerate() {
            w.write(&topic.name, i as u64, i as u64, &e.encode())
                .unwrap();
        }
        w.finish().unwrap();
        let mut h = Heard::of(RunKey {
            run_id: "r".into(),
            namespace: "/t".into(),
        });
        h.evals_final.insert("evaluator".into(), 3);
        h.eval(first[0].clone());
        h.eval(first[1].clone());
        h.eval(eval("r", "evaluator", 0));
        h.eval(eval("r", "evaluator", 2));
        assert_eq!(h.evals_missing(), 1, "the middle one is missing");
        assert!(
            !h.evals_pending(),
            "the last one arrived: nothing to wait for"
        );
        h.evals_from_bag(&bag, &topic.name);
        assert_eq!(h.evals_missing(), 0);
        let got: Vec<(String, u64)> = h
            .evals
            .iter()
            .map(|e| (e.header.publisher.clone(), e.header.seq))
            .collect();
        let want = [
            ("evaluator", 0),
            ("evaluator", 1),
            ("evaluator", 0),
            ("evaluator", 2),
            ("evaluator", 1),
        ];
        let want: Vec<(String, u64)> = want.iter().map(|(p, s)| (p.to_string(), *s)).collect();
        assert_eq!(got, want);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
