//! The on-policy learners (REINFORCE ± baseline, actor-critic, PPO): one
//! batch per live worker for each weights version, then an update.

use super::rows::SharedRows;
use super::rules::{self, Gather, Next};
use super::{
    await_end, await_eval, publish_done, resume_params, CheckpointState, Checkpoints, Peers,
    Progress,
};
use crate::gridworld::Gridworld;
use crate::msgs::convert::{rollout_from_batches, ValidBatch};
use crate::msgs::{PolicyWeights, TrainStats, TransitionBatch};
use crate::nn::{NetTimes, Params, F};
use crate::nodes::params::Phase;
use crate::nodes::runtime::{NodeState, Runtime, FINAL_FLUSH};
use crate::nodes::{EvalSchedule, LearnerPorts, NodeCtx, NodeKind};
use crate::rl::agent;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::OnPolicy;
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// The weights message of one update (kept: it may have to be re-issued).
/// Weights that diverged to NaN or infinity fail the run here, clearly,
/// rather than being rejected by every receiver.
fn weights_msg(
    agent: &dyn OnPolicy,
    run: &crate::nodes::params::RunParams,
    phase: &Phase,
    st: &CheckpointState,
) -> Result<PolicyWeights> {
    let mut w = match export_weights(agent) {
        Ok(w) => w,
        Err((i, x)) => bail!(
            "phase {}: the policy's weights diverged at {} env steps (value {i} is {x})",
            phase.name,
            st.total_steps,
        ),
    };
    w.env_steps = st.total_steps;
    w.phase_env_steps = st.phase_steps;
    w.algorithm = format!("{:?}", run.algorithm);
    w.phase = phase.name.clone();
    Ok(w)
}

/// The policy's weights with their checksum, or the first value that is
/// not finite (its index and value).
pub fn export_weights(agent: &dyn OnPolicy) -> std::result::Result<PolicyWeights, (usize, F)> {
    let p = agent.export_policy();
    // The checksum and the finite check side by side where the join is
    // cheap (a learner process's thread is a pool worker; a learner thread
    // of the local transport is not). A pass without early exit vectorises
    // (~2× faster than `position` on 1 MB); the index is looked up only
    // for the error.
    let finite = || p.data.iter().fold(true, |ok, x| ok & x.is_finite());
    let (checksum, finite) = if crate::nn::in_pool() {
        rayon::join(|| p.checksum(), finite)
    } else {
        (p.checksum(), finite())
    };
    if !finite {
        let i = p.data.iter().position(|x| !x.is_finite()).unwrap_or(0);
        return Err((i, p.data[i]));
    }
    Ok(PolicyWeights::with_checksum(p, checksum))
}

/// The agent of phase `index` as the learner starts it: seeded by its job,
/// with the weights of a checkpoint inside the phase (`resume`), else the
/// final weights of the phase it continues (`init`), else random ones.
/// `bag verify` starts its replay with this very function.
pub fn phase_agent(
    run: &crate::nodes::params::RunParams,
    world: &crate::gridworld::Gridworld,
    index: usize,
    resume: Option<&Params>,
    finals: &HashMap<String, Params>,
) -> Result<Box<dyn OnPolicy + Send>> {
    let phase = &run.phases[index];
    let job = JobKind::of_phase(phase.reward, crate::nodes::goal_state(run, world)?);
    let mut agent = agent::on_policy(
        run.algorithm,
        run.configs(),
        world,
        run.seeds().of(Role::Agent, job.index()),
    )
    .context("on-policy algorithm")?;
    let start = match resume {
        Some(p) => Some(p),
        None if phase.init != "random" => Some(finals.get(&phase.init).with_context(|| {
            format!("phase {}: no final weights of {}", phase.name, phase.init)
        })?),
        None => None,
    };
    if let Some(p) = start {
        agent.import_policy(p).map_err(anyhow::Error::msg)?;
    }
    Ok(agent)
}

/// Where the learner's time goes, summed over its updates: export and
/// publication of the weights (with evaluation waits), the export alone,
/// the publication alone, waiting for the batches, the update itself.
#[derive(Debug, Default, Clone, Copy)]
struct UpdateTimes {
    issue: Duration,
    export: Duration,
    publish: Duration,
    wait: Duration,
    update: Duration,
}

/// Whether the learner goes on.
enum Flow {
    Continue,
    Stopped,
}

/// One phase in progress: its agent, evaluation points and step rate.
struct PhaseRun {
    agent: Box<dyn OnPolicy + Send>,
    schedule: EvalSchedule,
    window: (Instant, u64),
    rate: f64,
}

/// The on-policy learner node: its ports, its progress through the phases
/// (what a checkpoint holds), and its waits on the other nodes. The rules
/// of each wait are `rules`' machines; this is their adapter.
struct Learner<'a> {
    ctx: &'a NodeCtx,
    world: Gridworld,
    ports: LearnerPorts,
    rows: Option<SharedRows>,
    ck: Checkpoints,
    ck_on: bool,
    st: CheckpointState,
    finals: HashMap<String, Params>,
    /// Weights of a checkpoint inside the phase to resume.
    resume: Option<Params>,
    /// The newest evaluation point passed before a restart.
    evaluated: Option<u64>,
    /// Versions reserved in the progress file.
    reserved: Progress,
    peers: Peers,
    workers: Vec<String>,
    stale: u64,
    log_wait: Instant,
    times: UpdateTimes,
    /// The networks' share of the updates (summed over the phases' agents).
    nets: NetTimes,
}

pub(super) fn train(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let mut l = Learner::open(ctx)?;
    l.start(rt)?;
    while l.st.phase_index < ctx.params.run.phases.len() && !rt.stopped() {
        if let Flow::Stopped = l.run_phase(rt)? {
            return Ok(());
        }
    }
    if rt.stopped() {
        return Ok(());
    }
    l.finish(rt)
}

impl<'a> Learner<'a> {
    fn open(ctx: &'a NodeCtx) -> Result<Learner<'a>> {
        let run = &ctx.params.run;
        let mut l = Learner {
            ctx,
            world: ctx.world()?,
            ports: LearnerPorts::open(ctx)?,
            rows: SharedRows::open(ctx)?,
            ck: Checkpoints::of_run(Path::new(&run.run_dir)),
            ck_on: ctx.params.node.checkpoint_every > 0,
            st: CheckpointState {
                params: resume_params(run),
                ..Default::default()
            },
            finals: HashMap::new(),
            resume: None,
            evaluated: None,
            reserved: Progress::default(),
            peers: Peers::new(ctx),
            workers: ctx.nodes_of(&[NodeKind::Env]),
            stale: 0,
            log_wait: Instant::now(),
            times: UpdateTimes::default(),
            nets: NetTimes::default(),
        };
        if l.ck_on {
            l.resume()?;
        }
        Ok(l)
    }

    /// Picks up from the run's checkpoint and progress file, if any.
    fn resume(&mut self) -> Result<()> {
        if let Some((s, current, f)) = self.ck.load()? {
            if s.params != self.st.params {
                bail!(
                    "checkpoint {} was made with other parameters; refusing to resume from it",
                    self.ck.dir.display()
                );
            }
            self.ctx.log(format!(
                "resuming from checkpoint: phase {} at {} steps, version {}",
                s.phase_index, s.phase_steps, s.version
            ));
            // At a phase boundary the next phase starts from its init.
            self.resume = (s.phase_steps > 0).then_some(current);
            self.st = s;
            self.finals = f;
        }
        // Versions published after the checkpoint are never reused, nor
        // evaluation points passed after it repeated; also when the learner
        // died before its first checkpoint (it starts over, but what it
        // published and had evaluated is in the bag already).
        if let Some(p) = self.ck.progress() {
            self.st.version = self.st.version.max(p.version);
            if p.phase_index == self.st.phase_index {
                self.evaluated = p.evaluated;
            }
            // The next publication reserves versions anew.
            self.reserved = Progress {
                version: self.st.version,
                ..p
            };
        }
        Ok(())
    }

    /// Step 0: ready once the stats reach the recorder, running once
    /// every node is ready.
    fn start(&mut self, rt: &mut Runtime) -> Result<()> {
        let stats = &mut self.ports.stats;
        rt.await_matched(&mut [(
            "stats",
            &mut || stats.matched(),
            self.ctx.consumers(&[NodeKind::Recorder]),
        )])?;
        rt.set_state(NodeState::Ready, "");
        self.peers.await_ready(self.ctx, rt)?;
        rt.set_state(NodeState::Running, "");
        Ok(())
    }

    fn run_phase(&mut self, rt: &mut Runtime) -> Result<Flow> {
        let run = &self.ctx.params.run;
        let phase = &run.phases[self.st.phase_index];
        let resumed = self.resume.take();
        if resumed.is_none() {
            self.st.phase_steps = 0;
        }
        let agent = phase_agent(
            run,
            &self.world,
            self.st.phase_index,
            resumed.as_ref(),
            &self.finals,
        )?;
        self.ctx.log(format!(
            "phase {} ({} steps, init {})",
            phase.name, phase.steps, phase.init
        ));
        let mut schedule = EvalSchedule::new(run.eval_every);
        if let Some(e) = self.evaluated.take() {
            // The points up to `e` were evaluated before the restart.
            schedule.resume(e);
        }
        let mut ph = PhaseRun {
            agent,
            schedule,
            window: (Instant::now(), 0),
            rate: 0.0,
        };
        loop {
            let t_issue = Instant::now();
            let Some(mut w) = self.publish(rt, &mut ph, phase)? else {
                return Ok(Flow::Stopped);
            };
            if self.st.phase_steps >= phase.steps || rt.stopped() {
                break;
            }
            self.times.issue += t_issue.elapsed();
            let t_wait = Instant::now();
            let Some(got) = self.gather(rt, &mut w, phase)? else {
                return Ok(Flow::Stopped);
            };
            self.update(rt, &mut ph, phase, got, t_wait)?;
        }
        self.nets = self.nets + ph.agent.times();
        if rt.stopped() {
            return Ok(Flow::Stopped);
        }
        self.end_phase(ph.agent.export_all())?;
        Ok(Flow::Continue)
    }

    /// The agent's weights as the next version, and at an evaluation point
    /// the wait for its evaluation; `None` if stopped during that wait.
    fn publish(
        &mut self,
        rt: &mut Runtime,
        ph: &mut PhaseRun,
        phase: &Phase,
    ) -> Result<Option<PolicyWeights>> {
        let t = Instant::now();
        let mut w = weights_msg(ph.agent.as_ref(), &self.ctx.params.run, phase, &self.st)?;
        self.times.export += t.elapsed();
        w.evaluate = ph.schedule.take(self.st.phase_steps, phase.steps);
        let at = w.evaluate.then_some(self.st.phase_steps);
        if w.evaluate {
            // Announced first, so that an evaluator can tell these
            // weights from older ones a DDS late joiner is replayed.
            let next = self.st.version + 1;
            rt.set(|s| s.awaiting_eval = Some(next));
        }
        let t = Instant::now();
        let version = self.issue(&mut w, at)?;
        self.times.publish += t.elapsed();
        if !(w.evaluate && self.peers.evaluated) {
            return Ok(Some(w));
        }
        let (ctx, weights) = (self.ctx, &mut self.ports.weights);
        let done = await_eval(
            rt,
            &mut self.peers,
            &mut self.ports.evals,
            version,
            &mut |waited| {
                ctx.log(format!(
                    "evaluation of v{version}: no result after {waited} ms; sending v{version} again"
                ));
                weights.resend(&w)?;
                Ok(())
            },
        )?;
        Ok(done.then_some(w))
    }

    /// Publishes `w` as a new version, first recording progress where the
    /// rules say so (see [`rules::progress_due`]).
    fn issue(&mut self, w: &mut PolicyWeights, evaluated: Option<u64>) -> Result<u64> {
        self.st.version += 1;
        w.policy_version = self.st.version;
        if self.ck_on
            && rules::progress_due(
                &mut self.reserved,
                self.st.version,
                self.st.phase_index,
                evaluated,
            )
        {
            self.ck.save_progress(&self.reserved)?;
        }
        self.ports.weights.publish(w)?;
        Ok(self.st.version)
    }

    /// Workers the current version waits for: the graph's env nodes not
    /// gone silent (at least one), or `num_workers` with the graph unknown.
    fn live_workers(&self, rt: &Runtime) -> usize {
        let n = self.ctx.params.run.num_workers;
        if self.workers.is_empty() {
            return n;
        }
        let live = self.workers.iter().filter(|w| !rt.peer_lost(w)).count();
        live.max(1).min(n)
    }

    /// The batches of `w`'s version (see [`rules::Gather`]); `None` if
    /// stopped first. A reward node that restarted gets the same weights
    /// again as a new version.
    fn gather(
        &mut self,
        rt: &mut Runtime,
        w: &mut PolicyWeights,
        phase: &Phase,
    ) -> Result<Option<Gather<TransitionBatch>>> {
        let node = &self.ctx.params.node;
        let timeout = Duration::from_millis(node.worker_timeout_ms.max(1));
        let resend = Duration::from_millis(node.resend_ms);
        let mut g = Gather::new(
            w.policy_version,
            &phase.name,
            timeout,
            resend,
            Instant::now(),
        );
        loop {
            while let Some(b) = self.ports.batches.try_recv()? {
                g.offer(b, Instant::now());
            }
            if let Some(r) = self.rows.as_mut() {
                r.poll()?;
            }
            let (now, want) = (Instant::now(), self.live_workers(rt));
            let until = match g.next(now, want) {
                Next::Proceed => break,
                Next::Partial => {
                    self.ctx.log(format!(
                        "update v{}: {} of {} workers answered within {} ms; training on those",
                        g.version(),
                        g.count(),
                        self.ctx.params.run.num_workers,
                        timeout.as_millis()
                    ));
                    break;
                }
                Next::Resend => {
                    self.ctx.log(format!(
                        "update v{v}: {} of {want} batches after {} ms; sending v{v} again",
                        g.count(),
                        g.waited_ms(now),
                        v = g.version(),
                    ));
                    self.ports.weights.resend(w)?;
                    continue;
                }
                Next::Wait(until) => until,
            };
            if rt.stopped() {
                return Ok(None);
            }
            let ev = rt.wait(Some(until))?;
            if let Some(n) = self.peers.reward_restarted(rt, &ev) {
                // A batch it held may have died with it. The evaluation
                // of these weights is done: the copy asks for none.
                self.ctx.log(format!(
                    "{n} restarted and is ready: re-issuing v{} as v{}",
                    g.version(),
                    self.st.version + 1
                ));
                w.evaluate = false;
                let v = self.issue(w, None)?;
                g.reissued(v, Instant::now());
            }
            self.peers.check_failed(rt)?;
            if !g.started() && self.log_wait.elapsed() > Duration::from_secs(10) {
                self.ctx.log(format!(
                    "update v{}: no batch for 10 s, still waiting",
                    g.version()
                ));
                self.log_wait = Instant::now();
            }
        }
        self.stale += g.stale;
        rt.dropped("transitions/rewarded", self.ports.batches.rejected());
        Ok(Some(g))
    }

    /// Trains on the gathered batches (after adopting the workers' policy
    /// rows), then publishes the statistics and checkpoints on schedule.
    fn update(
        &mut self,
        rt: &mut Runtime,
        ph: &mut PhaseRun,
        phase: &Phase,
        g: Gather<TransitionBatch>,
        t_wait: Instant,
    ) -> Result<()> {
        let version = g.version();
        let got = g.into_batches();
        let from: Vec<u32> = got.keys().copied().collect();
        let n_states = self.world.num_states();
        let list: Result<Vec<ValidBatch>, _> = got
            .into_values()
            .map(|b| ValidBatch::check(b, n_states))
            .collect();
        let ro = match list.and_then(|l| rollout_from_batches(&l)) {
            Ok(r) => r,
            Err(e) => {
                self.ctx
                    .log(format!("update v{version}: rejected batches: {e}"));
                return Ok(());
            }
        };
        let t_update = Instant::now();
        self.times.wait += t_update - t_wait;
        if let Some(r) = self.rows.as_mut() {
            let rows_wait = Duration::from_millis(self.ctx.params.node.rows_wait_ms);
            r.await_rows(rt, version, &phase.name, &from, rows_wait)?;
            let agent = ph.agent.as_mut();
            r.adopt(self.ctx, rt, agent, version, &phase.name, from.into_iter())?;
        }
        let m = ph.agent.update(&ro);
        self.times.update += t_update.elapsed();
        let n = ro.len() as u64;
        self.st.phase_steps += n;
        self.st.total_steps += n;
        self.st.updates += 1;
        ph.window.1 += n;
        if ph.window.0.elapsed() > Duration::from_secs(1) {
            ph.rate = ph.window.1 as f64 / ph.window.0.elapsed().as_secs_f64();
            ph.window = (Instant::now(), 0);
        }
        let returns = &ro.episode_returns;
        self.ports.stats.publish(&mut TrainStats {
            policy_version: version,
            env_steps: self.st.total_steps,
            phase_env_steps: self.st.phase_steps,
            phase: phase.name.clone(),
            transitions: m.transitions as u32,
            policy_loss: m.policy_loss,
            value_loss: m.value_loss,
            entropy: m.entropy,
            sps: ph.rate,
            episodic_return: if returns.is_empty() {
                f64::NAN
            } else {
                returns.iter().sum::<f64>() / returns.len() as f64
            },
            ..Default::default()
        })?;
        if self.ck_on
            && rules::checkpoint_due(self.st.updates, self.ctx.params.node.checkpoint_every)
        {
            self.ck.save(&self.st, &ph.agent.export_all())?;
        }
        Ok(())
    }

    /// A phase's end: its final weights are kept (and checkpointed).
    fn end_phase(&mut self, fin: Params) -> Result<()> {
        let run = &self.ctx.params.run;
        let name = run.phases[self.st.phase_index].name.clone();
        if self.ck_on {
            self.ck.save_final(&name, &fin)?;
        }
        self.finals.insert(name.clone(), fin);
        self.st.finished.push(name.clone());
        self.st.phase_index += 1;
        self.st.phase_steps = 0;
        if self.ck_on && self.st.phase_index < run.phases.len() {
            self.ck.save(&self.st, &self.finals[&name])?;
        }
        Ok(())
    }

    /// Where the time went, per update.
    fn log_times(&self) {
        if self.st.updates == 0 {
            return;
        }
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / self.st.updates as f64;
        let (t, nets) = (&self.times, &self.nets);
        self.ctx.log(format!(
            "per update: export+publish weights {:.3} ms (export {:.3}, publish {:.3}), wait for batches {:.3} ms, update {:.3} ms (nets: forward {:.3}, backward {:.3}, optimiser {:.3})",
            ms(t.issue),
            ms(t.export),
            ms(t.publish),
            ms(t.wait),
            ms(t.update),
            ms(nets.forward),
            ms(nets.backward),
            ms(nets.optimiser)
        ));
    }

    /// The run's end: `done`, the final counts and checkpoint, then the
    /// wait for every node to finish.
    fn finish(mut self, rt: &mut Runtime) -> Result<()> {
        let ctx = self.ctx;
        if self.stale > 0 {
            let stale = self.stale;
            ctx.log(format!(
                "dropped {stale} stale batches (other policy versions)"
            ));
        }
        ctx.log(format!(
            "done: {} updates, {} env steps",
            self.st.updates, self.st.total_steps
        ));
        self.log_times();
        if let Some(r) = self.rows.as_ref().filter(|r| r.taken + r.computed > 0) {
            ctx.log(format!(
                "policy rows: {} taken from the workers, {} batches' rows computed here",
                r.taken, r.computed
            ));
        }
        self.st.version += 1;
        let p = &mut self.ports;
        let done = publish_done(&mut p.weights, self.st.version, self.st.total_steps)?;
        rt.flushed("stats", p.stats.flush(FINAL_FLUSH));
        rt.published(
            &[
                ("policy", p.weights.published()),
                ("stats", p.stats.published()),
            ],
            true,
        );
        if self.ck_on {
            self.st.run_finished = true;
            let last = ctx.params.run.phases.last();
            if let Some(w) = last.and_then(|l| self.finals.get(&l.name)) {
                self.ck.save(&self.st, w)?;
            }
        }
        let (batches, evals) = (&mut p.batches, &mut p.evals);
        await_end(ctx, rt, &mut self.peers, &mut p.weights, &done, &mut || {
            while batches.try_recv()?.is_some() {}
            while evals.try_recv()?.is_some() {}
            Ok(())
        })
    }
}
