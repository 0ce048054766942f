//! The on-policy learners (REINFORCE ± baseline, actor-critic, PPO): one
//! batch per live worker for each weights version, then an update.

mod carry;
mod end;
mod version;

use super::rows::SharedRows;
use super::{resume_params, CheckpointState, Checkpoints, Peers, Progress, StepRate};
use crate::gridworld::Gridworld;
use crate::msgs::TransitionBatch;
use crate::nn::{NetTimes, Params};
use crate::nodes::node::{Node, Stream};
use crate::nodes::runtime::Runtime;
use crate::nodes::{EvalSchedule, LearnerPorts, NodeCtx, NodeKind};
use crate::rl::agent;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::OnPolicy;
use anyhow::{bail, Context, Result};
use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::time::{Duration, Instant};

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
    rate: StepRate,
}

/// The on-policy learner node: its ports, its progress through the phases
/// (what a checkpoint holds), and its waits on the other nodes. The rules
/// of each wait are `rules`' machines; this is their adapter.
pub(super) struct Learner<'a> {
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
    /// Batches that came during a gather for later versions (policy lag).
    carry: Vec<TransitionBatch>,
    /// (worker, env steps) of the batches the last updates trained on
    /// (policy lag only; see `note_trained`).
    trained: VecDeque<(u32, u64)>,
    log_wait: Instant,
    times: UpdateTimes,
    /// The networks' share of the updates (summed over the phases' agents).
    nets: NetTimes,
    /// When the first phase started.
    started: Option<Instant>,
}

impl<'a> Node<'a> for Learner<'a> {
    const KIND: NodeKind = NodeKind::Learner;

    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        Learner::open(ctx)
    }

    fn streams(&mut self) -> Vec<Stream> {
        super::streams(self.ctx, &mut self.ports)
    }

    /// Step 0 once every node is ready; then the phases, then the end.
    fn serve(mut self, rt: &mut Runtime) -> Result<()> {
        super::step_zero(self.ctx, rt, &mut self.peers)?;
        while self.st.phase_index < self.ctx.params.run.phases.len() && !rt.stopped() {
            if let Flow::Stopped = self.run_phase(rt)? {
                return Ok(());
            }
        }
        if rt.stopped() {
            return Ok(());
        }
        self.finish(rt)
    }
}

impl<'a> Learner<'a> {
    fn open(ctx: &'a NodeCtx) -> Result<Learner<'a>> {
        let run = &ctx.params.run;
        let mut l = Learner {
            ctx,
            world: ctx.world()?,
            ports: LearnerPorts::open(ctx)?,
            // A worker's rows are of use only if it acted on this policy.
            rows: match run.acts_on_learners_policy() {
                true => SharedRows::open(ctx)?,
                false => None,
            },
            ck: Checkpoints::of_run(Path::new(&run.run_dir)),
            ck_on: ctx.params.node.learner.checkpoint_every > 0,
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
            carry: Vec::new(),
            trained: VecDeque::new(),
            log_wait: Instant::now(),
            times: UpdateTimes::default(),
            nets: NetTimes::default(),
            started: None,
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

    fn run_phase(&mut self, rt: &mut Runtime) -> Result<Flow> {
        let run = &self.ctx.params.run;
        let phase = &run.phases[self.st.phase_index];
        self.started.get_or_insert_with(Instant::now);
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
            rate: StepRate::new(),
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
}
