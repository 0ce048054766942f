//! learner node: runs the phases in order and coordinates the run.
//!
//! * Step 0 waits until every node of the run's graph is ready.
//! * Each update publishes weights (version v; `evaluate` set at the
//!   phase's evaluation points), then, at an evaluation point, waits for
//!   the evaluator's result of v, and gathers the batches of v (stale ones
//!   are dropped: on-policy). After the first batch it waits at most
//!   `worker_timeout_ms` for the other live workers.
//! * A node of the graph that restarts while the learner waits for it
//!   (its batch or evaluation may have died with it) gets the current
//!   weights again as a new version. A node silent or failed for
//!   `peer_timeout_ms` fails the run.
//! * The end is announced with `done`; once every node reported
//!   `finished`, so does the learner.
//!
//! Checkpoints every K updates; a restarted learner resumes from the last
//! one without reusing version numbers or repeating evaluation points.

use super::convert::rollout_from_batches;
use super::params::Phase;
use super::runtime::{NodeState, PeerEvent, Runtime};
use super::{EvalSchedule, NodeCtx, NodeKind, DONE};
use crate::experiment::run::on_policy_agent;
use crate::msgs::{EvalResult, Message, PolicyWeights, TrainStats, TransitionBatch};
use crate::nn::Params;
use crate::rl::train::OnPolicy;
use crate::transport::{Publisher, Subscriber};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What a checkpoint records besides weights.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CheckpointState {
    pub phase_index: usize,
    pub phase_steps: u64,
    pub total_steps: u64,
    pub version: u64,
    pub updates: u64,
    /// Phases finished (their final weights are `final_<name>.cdr`).
    pub finished: Vec<String>,
    /// The run's parameters (without where it runs), for `--resume`.
    #[serde(default)]
    pub params: serde_json::Value,
    /// The whole run is over.
    #[serde(default)]
    pub run_finished: bool,
}

/// Written at evaluation points and every [`VERSION_LEASE`] versions: a
/// bound on the versions already used and the evaluation points already
/// passed, so a restarted learner neither reuses a version nor evaluates a
/// point twice (writing it on every publication cost ~0.5 ms an update).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Progress {
    /// No version at or above this has been published.
    pub version: u64,
    pub phase_index: usize,
    /// Phase steps of the newest evaluated weights of that phase.
    pub evaluated: Option<u64>,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

fn read_weights(path: &Path) -> Result<Params> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let w =
        PolicyWeights::decode(&bytes).with_context(|| format!("decoding {}", path.display()))?;
    w.to_params()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("checking {}", path.display()))
}

/// A loaded checkpoint: state, current weights, finished phases' weights.
type Loaded = (CheckpointState, Params, HashMap<String, Params>);

/// The checkpoint folder of a run.
pub struct Checkpoints {
    pub dir: PathBuf,
}

impl Checkpoints {
    pub fn of_run(run_dir: &Path) -> Checkpoints {
        Checkpoints {
            dir: run_dir.join("checkpoints"),
        }
    }

    fn save(&self, st: &CheckpointState, current: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join("current.cdr"),
            &PolicyWeights::from_params(current).encode(),
        )?;
        write_atomic(
            &self.dir.join("state.json"),
            serde_json::to_string_pretty(st)?.as_bytes(),
        )
    }

    fn save_final(&self, phase: &str, p: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join(format!("final_{phase}.cdr")),
            &PolicyWeights::from_params(p).encode(),
        )
    }

    fn save_progress(&self, p: &Progress) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join("progress.json"),
            serde_json::to_string(p)?.as_bytes(),
        )
    }

    /// The progress file, if there is one.
    pub fn progress(&self) -> Option<Progress> {
        let text = std::fs::read_to_string(self.dir.join("progress.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// The checkpoint state alone (for `launch --resume`).
    pub fn state(&self) -> Result<Option<CheckpointState>> {
        let state = self.dir.join("state.json");
        if !state.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&state)
            .with_context(|| format!("reading {}", state.display()))?;
        Ok(Some(
            serde_json::from_str(&text).with_context(|| format!("parsing {}", state.display()))?,
        ))
    }

    fn load(&self) -> Result<Option<Loaded>> {
        let Some(st) = self.state()? else {
            return Ok(None);
        };
        let current = read_weights(&self.dir.join("current.cdr"))?;
        let mut finals = HashMap::new();
        for name in &st.finished {
            finals.insert(
                name.clone(),
                read_weights(&self.dir.join(format!("final_{name}.cdr")))?,
            );
        }
        Ok(Some((st, current, finals)))
    }
}

/// The parameters a resumed run must share with its checkpoint: all of the
/// run's, except where it runs and who supervises it.
pub fn resume_params(run: &super::params::RunParams) -> serde_json::Value {
    let mut v = serde_json::to_value(run).unwrap_or_default();
    if let Some(m) = v.as_object_mut() {
        for k in ["run_dir", "transport", "supervised", "nodes"] {
            m.remove(k);
        }
    }
    v
}

pub fn run(ctx: &NodeCtx) -> Result<()> {
    if ctx.params.run.algorithm.is_dqn() {
        return super::learner_dqn::run(ctx);
    }
    let mut rt = Runtime::start(ctx, NodeKind::Learner)?;
    let r = train(ctx, &mut rt);
    rt.conclude(ctx, r)
}

/// The nodes the learner coordinates, and its waits on them.
pub(super) struct Peers {
    /// Every other node of the run's graph.
    pub required: Vec<String>,
    /// The run has an evaluator to wait for at evaluation points (a graph
    /// without one, e.g. a test, does not).
    pub evaluated: bool,
    peer_timeout: Duration,
    /// Since when each peer has been missing (silent or failed).
    missing_since: BTreeMap<String, Instant>,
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
            peer_timeout: Duration::from_millis(ctx.params.node.peer_timeout_ms.max(1)),
            missing_since: BTreeMap::new(),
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
                .filter(|(n, p)| p.kind == Some(k) && rt.peer_is(n, NodeState::Ready))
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
                .is_some_and(|p| p.state == NodeState::Failed)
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
                        .map(|p| p.message.clone())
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

    /// Whether an event means a required peer restarted.
    pub fn restarted(&self, events: &[PeerEvent]) -> Option<String> {
        events.iter().find_map(|e| match e {
            PeerEvent::Restarted(n) if self.required.contains(n) => Some(n.clone()),
            _ => None,
        })
    }

    /// After `done`: waits until every required node finished (or is
    /// gone), draining with `drain` meanwhile.
    pub fn await_finished(
        &mut self,
        ctx: &NodeCtx,
        rt: &mut Runtime,
        drain: &mut dyn FnMut() -> Result<()>,
    ) -> Result<()> {
        loop {
            drain()?;
            let open: Vec<&String> = self
                .required
                .iter()
                .filter(|n| !rt.peer_is(n, NodeState::Finished) && !rt.peer_lost(n))
                .collect();
            if open.is_empty() {
                let lost: Vec<&String> = self.required.iter().filter(|n| rt.peer_lost(n)).collect();
                if !lost.is_empty() {
                    ctx.log(format!(
                        "ending without a final status from {}",
                        lost.iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                }
                return Ok(());
            }
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
        }
    }
}

/// The weights message of one update (kept: it may have to be re-issued).
fn weights_msg(
    agent: &dyn OnPolicy,
    run: &super::params::RunParams,
    phase: &Phase,
    st: &CheckpointState,
) -> PolicyWeights {
    let mut w = PolicyWeights::from_owned_params(agent.export_policy());
    w.env_steps = st.total_steps;
    w.phase_env_steps = st.phase_steps;
    w.algorithm = format!("{:?}", run.algorithm);
    w.phase = phase.name.clone();
    w
}

/// Publishes `w` as a new version.
/// Versions reserved by one write of the progress file.
const VERSION_LEASE: u64 = 1024;

/// Publishes `w` as a new version (recording progress where needed).
fn issue(
    pub_: &mut Publisher<PolicyWeights>,
    w: &mut PolicyWeights,
    st: &mut CheckpointState,
    ck: Option<(&Checkpoints, &mut u64)>,
    evaluated: Option<u64>,
) -> Result<u64> {
    st.version += 1;
    w.policy_version = st.version;
    if let Some((ck, reserved)) = ck {
        if evaluated.is_some() || st.version >= *reserved {
            *reserved = st.version + VERSION_LEASE;
            ck.save_progress(&Progress {
                version: *reserved,
                phase_index: st.phase_index,
                evaluated,
            })?;
        }
    }
    pub_.publish(w)?;
    Ok(st.version)
}

fn train(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let node = &ctx.params.node;
    let world = ctx.world()?;
    let n_states = world.num_states();
    let super::LearnerPorts {
        weights: mut weights_pub,
        stats: mut stats_pub,
        mut batches,
        mut evals,
    } = super::LearnerPorts::open(ctx)?;
    let ck = Checkpoints::of_run(Path::new(&run.run_dir));
    let ck_on = node.checkpoint_every > 0;
    let mut st = CheckpointState {
        params: resume_params(run),
        ..Default::default()
    };
    let mut finals: HashMap<String, Params> = HashMap::new();
    let mut resume: Option<Params> = None;
    let mut evaluated: Option<u64> = None;
    let mut reserved = 0u64;
    if ck_on {
        if let Some((s, current, f)) = ck.load()? {
            if s.params != st.params {
                bail!(
                    "checkpoint {} was made with other parameters; refusing to resume from it",
                    ck.dir.display()
                );
            }
            ctx.log(format!(
                "resuming from checkpoint: phase {} at {} steps, version {}",
                s.phase_index, s.phase_steps, s.version
            ));
            // At a phase boundary the next phase starts from its init.
            resume = (s.phase_steps > 0).then_some(current);
            st = s;
            finals = f;
            // Versions published after the checkpoint are never reused, nor
            // evaluation points passed after it repeated.
            if let Some(p) = ck.progress() {
                st.version = st.version.max(p.version);
                reserved = st.version;
                if p.phase_index == st.phase_index {
                    evaluated = p.evaluated;
                }
            }
        }
    }
    rt.await_matched(&mut [(
        "stats",
        &mut || stats_pub.matched(),
        ctx.consumers(&[NodeKind::Recorder]),
    )])?;
    rt.set_state(NodeState::Ready, "");
    let mut peers = Peers::new(ctx);
    peers.await_ready(ctx, rt)?;
    rt.set_state(NodeState::Running, "");
    let worker_timeout = Duration::from_millis(node.worker_timeout_ms.max(1));
    let workers = ctx.nodes_of(&[NodeKind::Env]);
    let mut stale = 0u64;
    let mut log_wait = Instant::now();
    // Where the learner's time goes per update: export + publish, waiting
    // for the batches, the update itself (logged at the end).
    let mut split = [Duration::ZERO; 4];
    while st.phase_index < run.phases.len() && !rt.stopped() {
        let phase: &Phase = &run.phases[st.phase_index];
        let mut agent: Box<dyn OnPolicy + Send> = on_policy_agent(
            run.algorithm,
            &run.reinforce,
            &run.actor_critic,
            &run.ppo,
            &world,
            run.seed.wrapping_add(st.phase_index as u64 * 1_000_003),
        )
        .context("on-policy algorithm")?;
        if let Some(p) = resume.take() {
            agent.import_policy(&p).map_err(anyhow::Error::msg)?;
        } else if phase.init != "random" {
            let p = finals.get(&phase.init).with_context(|| {
                format!("phase {}: no final weights of {}", phase.name, phase.init)
            })?;
            agent.import_policy(p).map_err(anyhow::Error::msg)?;
            st.phase_steps = 0;
        }
        ctx.log(format!(
            "phase {} ({} steps, init {})",
            phase.name, phase.steps, phase.init
        ));
        let mut schedule = EvalSchedule::new(run.eval_every);
        if let Some(e) = evaluated.take() {
            schedule.done(e);
        }
        let mut window = (Instant::now(), 0u64);
        let mut rate = 0.0;
        loop {
            let t_pub = Instant::now();
            let mut w = weights_msg(agent.as_ref(), run, phase, &st);
            split[3] += t_pub.elapsed();
            w.evaluate = schedule.take(&phase.name, st.phase_steps, phase.steps);
            let at = w.evaluate.then_some(st.phase_steps);
            let mut version = issue(
                &mut weights_pub,
                &mut w,
                &mut st,
                ck_on.then_some((&ck, &mut reserved)),
                at,
            )?;
            // At an evaluation point: the evaluator's result of this version.
            if w.evaluate && peers.evaluated {
                let reissue = || {
                    issue(
                        &mut weights_pub,
                        &mut w,
                        &mut st,
                        ck_on.then_some((&ck, &mut reserved)),
                        at,
                    )
                };
                match await_eval(ctx, rt, &mut peers, &mut evals, reissue, version)? {
                    Some(v) => version = v,
                    None => return Ok(()),
                }
            }
            if st.phase_steps >= phase.steps || rt.stopped() {
                break;
            }
            split[0] += t_pub.elapsed();
            let t_wait = Instant::now();
            // This version's batches: one per live worker.
            let mut got: BTreeMap<u32, TransitionBatch> = BTreeMap::new();
            let mut first_at: Option<Instant> = None;
            loop {
                while let Some(b) = batches.try_recv()? {
                    if b.policy_version == version && b.phase == phase.name {
                        first_at.get_or_insert_with(Instant::now);
                        got.insert(b.worker_id, b);
                    } else {
                        stale += 1;
                    }
                }
                let live = if workers.is_empty() {
                    run.num_workers
                } else {
                    workers.iter().filter(|n| !rt.peer_lost(n)).count().max(1)
                };
                if got.len() >= live.min(run.num_workers) {
                    break;
                }
                if first_at.is_some_and(|f| f.elapsed() >= worker_timeout) {
                    ctx.log(format!(
                        "update v{version}: {} of {} workers answered within {} ms; training on those",
                        got.len(),
                        run.num_workers,
                        worker_timeout.as_millis()
                    ));
                    break;
                }
                if rt.stopped() {
                    return Ok(());
                }
                let ev = rt.wait(first_at.map(|f| f + worker_timeout))?;
                if let Some(n) = peers.restarted(&ev) {
                    // Its batch (or the reward node's copy) may be lost.
                    ctx.log(format!(
                        "{n} restarted: re-issuing v{version} as v{}",
                        st.version + 1
                    ));
                    version = issue(
                        &mut weights_pub,
                        &mut w,
                        &mut st,
                        ck_on.then_some((&ck, &mut reserved)),
                        at,
                    )?;
                    got.clear();
                    first_at = None;
                }
                peers.check_failed(rt)?;
                if first_at.is_none() && log_wait.elapsed() > Duration::from_secs(10) {
                    ctx.log(format!(
                        "update v{version}: no batch for 10 s, still waiting"
                    ));
                    log_wait = Instant::now();
                }
            }
            rt.dropped("transitions/rewarded", batches.rejected());
            let list: Vec<TransitionBatch> = got.into_values().collect();
            let ro = match rollout_from_batches(&list, n_states) {
                Ok(r) => r,
                Err(e) => {
                    ctx.log(format!("update v{version}: rejected batches: {e}"));
                    continue;
                }
            };
            let t_update = Instant::now();
            split[1] += t_update - t_wait;
            let m = agent.update(&ro);
            split[2] += t_update.elapsed();
            st.phase_steps += ro.len() as u64;
            st.total_steps += ro.len() as u64;
            st.updates += 1;
            window.1 += ro.len() as u64;
            if window.0.elapsed() > Duration::from_secs(1) {
                rate = window.1 as f64 / window.0.elapsed().as_secs_f64();
                window = (Instant::now(), 0);
            }
            let mean_ret = if ro.episode_returns.is_empty() {
                f64::NAN
            } else {
                ro.episode_returns.iter().sum::<f64>() / ro.episode_returns.len() as f64
            };
            stats_pub.publish(&mut TrainStats {
                policy_version: version,
                env_steps: st.total_steps,
                phase_env_steps: st.phase_steps,
                phase: phase.name.clone(),
                transitions: m.transitions as u32,
                policy_loss: m.policy_loss,
                value_loss: m.value_loss,
                entropy: m.entropy,
                env_steps_per_sec: rate,
                mean_episode_return: mean_ret,
                ..Default::default()
            })?;
            if ck_on && st.updates.is_multiple_of(node.checkpoint_every) {
                ck.save(&st, &agent.export_all())?;
            }
        }
        if rt.stopped() {
            break;
        }
        let fin = agent.export_all();
        if ck_on {
            ck.save_final(&phase.name, &fin)?;
        }
        finals.insert(phase.name.clone(), fin);
        st.finished.push(phase.name.clone());
        st.phase_index += 1;
        st.phase_steps = 0;
        if ck_on && st.phase_index < run.phases.len() {
            ck.save(&st, &finals[&phase.name])?;
        }
    }
    if stale > 0 {
        ctx.log(format!(
            "dropped {stale} stale batches (other policy versions)"
        ));
    }
    if rt.stopped() {
        return Ok(());
    }
    ctx.log(format!(
        "done: {} updates, {} env steps",
        st.updates, st.total_steps
    ));
    if st.updates > 0 {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / st.updates as f64;
        ctx.log(format!(
            "per update: export+publish weights {:.3} ms (export {:.3}), wait for batches {:.3} ms, update {:.3} ms",
            ms(split[0]),
            ms(split[3]),
            ms(split[1]),
            ms(split[2])
        ));
    }
    st.version += 1;
    publish_done(&mut weights_pub, st.version, st.total_steps)?;
    rt.published(
        &[
            ("policy", weights_pub.published()),
            ("stats", stats_pub.published()),
        ],
        true,
    );
    if ck_on {
        st.run_finished = true;
        if let Some(last) = run.phases.last() {
            if let Some(p) = finals.get(&last.name) {
                ck.save(&st, p)?;
            }
        }
    }
    peers.await_finished(ctx, rt, &mut || {
        while batches.try_recv()?.is_some() {}
        while evals.try_recv()?.is_some() {}
        Ok(())
    })?;
    Ok(())
}

/// Announces the end: an empty weights message of phase `done` (latched,
/// so a node that starts late still sees it).
pub(super) fn publish_done(
    weights: &mut Publisher<PolicyWeights>,
    version: u64,
    env_steps: u64,
) -> Result<()> {
    let mut done = PolicyWeights::from_params(&Params {
        shapes: crate::nn::Shapes(vec![]),
        data: vec![],
    });
    done.policy_version = version;
    done.env_steps = env_steps;
    done.phase = DONE.into();
    weights.publish(&mut done)?;
    Ok(())
}

/// Waits for the evaluator's result of `version`, re-issuing `w` when a
/// required node restarts meanwhile. Returns the version finally evaluated.
pub(super) fn await_eval(
    ctx: &NodeCtx,
    rt: &mut Runtime,
    peers: &mut Peers,
    evals: &mut Subscriber<EvalResult>,
    mut reissue: impl FnMut() -> Result<u64>,
    mut version: u64,
) -> Result<Option<u64>> {
    loop {
        while let Some(e) = evals.try_recv()? {
            if e.policy_version == version {
                return Ok(Some(version));
            }
        }
        rt.dropped("eval", evals.rejected());
        if rt.stopped() {
            return Ok(None);
        }
        let ev = rt.wait(None)?;
        if let Some(n) = peers.restarted(&ev) {
            let v = reissue()?;
            ctx.log(format!("{n} restarted: re-issued v{version} as v{v}"));
            version = v;
        }
        peers.check_failed(rt)?;
    }
}
