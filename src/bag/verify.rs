//! `bag verify`: replays a bag's rewarded transitions into a fresh learner
//! with the run's recorded parameters and checks every recorded weights
//! message against the replay, bit for bit (XXH64 of the weights).
//!
//! The learner's own record says what it did: each `TrainStats` names the
//! policy version whose batches an update used and how many transitions it
//! trained on, and each weights message its phase steps. The replay follows
//! that record in version order (versions only grow, also across a learner
//! restart), so it trains on exactly the batches the learner used — partial
//! updates after a worker timeout and re-issued versions included — and
//! checks each weights message at the phase steps it was published at.
//!
//! A restarted learner resumes from its last checkpoint and repeats the
//! updates after it: the replay sees phase steps go back, and restarts from
//! its own copy of that checkpoint (taken on the learner's schedule,
//! `checkpoint_every` updates, and at every phase start), with the agent the
//! learner makes for a phase ([`crate::nodes::learner::phase_agent`]).
//!
//! Two passes over the bag keep memory bounded: the first reads the small
//! records (statistics, weights headers and checksums), the second streams
//! the batches, holding only those whose update has not come yet.

use super::{BagError, BagReader};
use crate::gridworld::Gridworld;
use crate::msgs::convert::{rollout_from_batches, ValidBatch};
use crate::msgs::{Message, PolicyWeights, TrainStats, TransitionBatch, WeightsView};
use crate::nn::{Layout, Params, Precision};
use crate::nodes::learner::phase_agent;
use crate::nodes::params::RunParams;
use crate::nodes::DONE;
use crate::rl::train::OnPolicy;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Why a bag could not be verified at all (a weights mismatch is a result,
/// not an error: see [`Verification`]).
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error(transparent)]
    Params(#[from] super::params::RecordedParamsError),
    #[error("map {map}: {message}")]
    Map { map: String, message: String },
    #[error("bag verify replays the on-policy learners; this run's algorithm is {0:?}")]
    OffPolicy(crate::rl::agent::Algorithm),
    #[error("{topic}: {message}")]
    Decode { topic: String, message: String },
    #[error("phase {0} of the bag is not a phase of the parameters")]
    UnknownPhase(String),
    #[error("{0}")]
    Replay(String),
}

/// A recorded weights message the replay did not reproduce.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    pub version: u64,
    pub phase: String,
    pub phase_steps: u64,
    pub recorded: u64,
    pub replayed: u64,
}

/// What a verification found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Verification {
    pub run_id: String,
    /// Weights messages with weights in the bag (not `done`).
    pub recorded: usize,
    pub reproduced: usize,
    /// The first few recorded weights that differ from the replay.
    pub mismatches: Vec<Mismatch>,
    /// Weights whose data does not hash to their own checksum (damaged).
    pub damaged: usize,
    pub updates: u64,
    /// Learner restarts the replay followed (phase steps going back).
    pub restarts: usize,
    /// Rewarded batches no update used (stale, or of a re-issued version).
    pub unused_batches: u64,
    /// Why the replay stopped before the end of the record, if it did.
    pub stopped: Option<String>,
}

impl Verification {
    /// Every recorded weights message reproduced, and the record complete.
    pub fn ok(&self) -> bool {
        self.reproduced == self.recorded
            && self.recorded > 0
            && self.damaged == 0
            && self.stopped.is_none()
    }
}

impl std::fmt::Display for Verification {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} recorded weights reproduced ({} updates replayed",
            self.reproduced, self.recorded, self.updates
        )?;
        if self.restarts > 0 {
            let s = if self.restarts == 1 { "" } else { "s" };
            write!(f, ", {} learner restart{s} followed", self.restarts)?;
        }
        write!(f, "; run {})", self.run_id)?;
        for m in &self.mismatches {
            write!(
                f,
                "\n  differs: version {} ({} at {} steps): recorded {:016x}, replayed {:016x}",
                m.version, m.phase, m.phase_steps, m.recorded, m.replayed
            )?;
        }
        if self.damaged > 0 {
            write!(
                f,
                "\n  {} weights messages do not match their own checksum",
                self.damaged
            )?;
        }
        if let Some(s) = &self.stopped {
            write!(f, "\n  the replay stopped: {s}")?;
        }
        Ok(())
    }
}

/// Mismatches listed in full (the count is always in `reproduced`).
const MISMATCHES_SHOWN: usize = 5;
/// Mid-phase checkpoints kept: a learner killed between an update and the
/// checkpoint after it resumes from the one before.
const SNAPSHOTS_KEPT: usize = 3;

/// One thing the learner did, in version order.
#[derive(Debug, Clone)]
enum Event {
    /// Published weights: phase, phase steps, checksum, and the learner
    /// process's sequence number (it starts again when the learner does).
    Weights {
        version: u64,
        phase: String,
        phase_steps: u64,
        checksum: u64,
        layout: Layout,
        precision: Precision,
        seq: u64,
    },
    /// An update on the batches of `version`.
    Update(TrainStats),
}

impl Event {
    /// Weights of a version come before the update on its batches.
    fn key(&self) -> (u64, u8) {
        match self {
            Event::Weights { version, .. } => (*version, 0),
            Event::Update(s) => (s.policy_version, 1),
        }
    }
}

/// A state the learner may resume from.
struct Snapshot {
    phase: usize,
    steps: u64,
    updates: u64,
    /// `None` at a phase start (the phase's own init).
    params: Option<Params>,
}

fn decode<M: Message>(topic: &str, data: &[u8]) -> Result<M, VerifyError> {
    M::decode(data).map_err(|e| VerifyError::Decode {
        topic: topic.to_string(),
        message: e.to_string(),
    })
}

fn is_topic(topic: &str, relative: &str) -> bool {
    topic
        .strip_suffix(relative)
        .is_some_and(|head| head.ends_with('/'))
}

/// Replays `files` (one bag's files, in recording order) and checks its
/// weights; `params` overrides the recorded learner parameters.
pub fn verify(files: &[PathBuf], params: Option<&Path>) -> Result<Verification, VerifyError> {
    let p = super::params::learner_params(files, params)?;
    let run = p.run;
    if run.algorithm.is_dqn() {
        return Err(VerifyError::OffPolicy(run.algorithm));
    }
    let world = Gridworld::load(&run.map, run.slip).map_err(|e| VerifyError::Map {
        map: run.map.clone(),
        message: e.to_string(),
    })?;
    let ours = |data: &[u8]| super::peek_header(data).is_some_and(|h| h.run_id == run.run_id);

    // Pass 1: what the learner published.
    let mut out = Verification {
        run_id: run.run_id.clone(),
        ..Default::default()
    };
    let mut events = Vec::new();
    for f in files {
        for m in BagReader::open(f)? {
            if !ours(&m.data) {
                continue;
            }
            if is_topic(&m.topic, "stats") {
                events.push(Event::Update(decode::<TrainStats>(&m.topic, &m.data)?));
            } else if is_topic(&m.topic, "policy") {
                let w = WeightsView::parse(&m.data).map_err(|e| VerifyError::Decode {
                    topic: m.topic.clone(),
                    message: e.to_string(),
                })?;
                if w.head.phase == DONE {
                    continue;
                }
                out.recorded += 1;
                let layout = w.layout().map_err(|e| VerifyError::Decode {
                    topic: m.topic.clone(),
                    message: e.to_string(),
                })?;
                if Params::checksum_of(&w.data) != w.checksum {
                    out.damaged += 1;
                    continue;
                }
                events.push(Event::Weights {
                    version: w.head.policy_version,
                    phase: w.head.phase.clone(),
                    phase_steps: w.head.phase_env_steps,
                    checksum: w.checksum,
                    layout,
                    precision: w.precision,
                    seq: w.head.header.seq,
                });
            }
        }
    }
    events.sort_by_key(Event::key);

    // Pass 2: the batches, streamed; the replay follows the events.
    let mut replay = Replay::new(&run, &world, p.node.learner.checkpoint_every)?;
    let mut next = 0usize;
    let mut pending: BTreeMap<(u64, String), Vec<TransitionBatch>> = BTreeMap::new();
    let mut stream = files
        .iter()
        .map(|f| BagReader::open(f))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten();
    let mut streamed_all = false;
    // The learner's publishers number their messages per process: a
    // sequence number that does not grow is a restarted learner. The
    // weights show it where their first message after the restart was
    // recorded; the statistics (every update is recorded) in any case.
    let (mut last_seq, mut last_stats_seq): (Option<u64>, Option<u64>) = (None, None);
    while next < events.len() {
        match &events[next] {
            Event::Weights {
                version,
                phase,
                phase_steps,
                checksum,
                layout,
                precision,
                seq,
            } => {
                // A restarted learner resumes from its checkpoint with a
                // fresh optimiser, also where its record shows no step back
                // (killed right after a checkpoint).
                let restarted = last_seq.is_some_and(|l| *seq <= l);
                last_seq = Some(*seq);
                if restarted {
                    // Seen here: its first update must not restart again.
                    last_stats_seq = None;
                }
                if let Err(e) = replay.goto(phase, *phase_steps, restarted, &mut out) {
                    out.stopped = Some(stop_reason(e)?);
                    break;
                }
                let replayed = replay.checksum(*layout, *precision);
                if replayed == *checksum {
                    out.reproduced += 1;
                } else if out.mismatches.len() < MISMATCHES_SHOWN {
                    out.mismatches.push(Mismatch {
                        version: *version,
                        phase: phase.clone(),
                        phase_steps: *phase_steps,
                        recorded: *checksum,
                        replayed,
                    });
                }
            }
            Event::Update(s) => {
                let (w, e, v) = (
                    s.batch_workers.len(),
                    s.batch_env_steps.len(),
                    s.batch_versions.len(),
                );
                if w != e || w != v {
                    out.stopped = Some(format!(
                        "the update on the batches of version {} names {w} workers, {e} env steps and {v} versions (expected as many of each)",
                        s.policy_version
                    ));
                    break;
                }
                let chosen = choose(&pending, s);
                let Some(batches) = chosen else {
                    if streamed_all {
                        out.stopped = Some(format!(
                            "the update on the batches of version {} ({}, {} transitions) has no such batches in the bag",
                            s.policy_version, s.phase, s.transitions
                        ));
                        break;
                    }
                    // Read on until they come.
                    match stream.next() {
                        Some(m) => {
                            if is_topic(&m.topic, "transitions/rewarded") && ours(&m.data) {
                                let b: TransitionBatch = decode(&m.topic, &m.data)?;
                                pending
                                    .entry((b.policy_version, b.phase.clone()))
                                    .or_default()
                                    .push(b);
                            }
                        }
                        None => streamed_all = true,
                    }
                    continue;
                };
                // A batch is trained on once; batches older than this
                // update's window are never used after it.
                for b in &batches {
                    if let Some(list) = pending.get_mut(&(b.policy_version, b.phase.clone())) {
                        list.retain(|p| (p.worker_id, p.env_steps) != (b.worker_id, b.env_steps));
                    }
                }
                let floor = s.policy_version.saturating_sub(run.max_policy_lag);
                let kept = pending.split_off(&(floor, String::new()));
                out.unused_batches += pending.values().map(|v| v.len() as u64).sum::<u64>();
                pending = kept;
                let restarted = last_stats_seq.is_some_and(|l| s.header.seq <= l);
                last_stats_seq = Some(s.header.seq);
                if restarted {
                    // Seen here: the restarted learner's first recorded
                    // weights must not restart again.
                    last_seq = None;
                }
                if let Err(e) = replay.update(s, &batches, restarted, &mut out) {
                    out.stopped = Some(stop_reason(e)?);
                    break;
                }
            }
        }
        next += 1;
    }
    out.unused_batches += pending.values().map(|v| v.len() as u64).sum::<u64>();
    out.updates = replay.updates_replayed;
    Ok(out)
}

/// The batches the update `s` trained on, as its record names them
/// (worker, env steps, version), if all are in `pending`; in the learner's
/// order (by worker).
fn choose(
    pending: &BTreeMap<(u64, String), Vec<TransitionBatch>>,
    s: &TrainStats,
) -> Option<Vec<TransitionBatch>> {
    let ids = s
        .batch_workers
        .iter()
        .zip(&s.batch_env_steps)
        .zip(&s.batch_versions);
    let mut chosen = Vec::new();
    for ((&worker, &steps), &version) in ids {
        let list = pending.get(&(version, s.phase.clone()))?;
        let b = list
            .iter()
            .find(|b| b.worker_id == worker && b.env_steps == steps)?;
        chosen.push(b.clone());
    }
    chosen.sort_by_key(|b| b.worker_id);
    let n: u64 = chosen
        .iter()
        .map(|b| b.num_envs as u64 * b.steps as u64)
        .sum();
    (n == s.transitions as u64 && n > 0).then_some(chosen)
}

/// Where the record stops being replayable: a reason to report (the
/// replay so far stands); other errors stay errors.
fn stop_reason(e: VerifyError) -> Result<String, VerifyError> {
    match e {
        VerifyError::Replay(why) => Ok(why),
        other => Err(other),
    }
}

/// The learner, replayed.
struct Replay<'a> {
    run: &'a RunParams,
    world: &'a Gridworld,
    agent: Box<dyn OnPolicy + Send>,
    phase: usize,
    steps: u64,
    /// The learner's update count (its checkpoint schedule counts these).
    updates: u64,
    updates_replayed: u64,
    finals: HashMap<String, Params>,
    /// Phase starts, and the last few mid-phase checkpoints.
    starts: Vec<Snapshot>,
    recent: Vec<Snapshot>,
    checkpoint_every: u64,
}

fn replay_err(e: anyhow::Error) -> VerifyError {
    VerifyError::Replay(format!("{e:#}"))
}

impl<'a> Replay<'a> {
    fn new(
        run: &'a RunParams,
        world: &'a Gridworld,
        checkpoint_every: u64,
    ) -> Result<Replay<'a>, VerifyError> {
        if run.phases.is_empty() {
            return Err(VerifyError::Replay("the parameters have no phases".into()));
        }
        let finals = HashMap::new();
        let agent = phase_agent(run, world, 0, None, &finals).map_err(replay_err)?;
        Ok(Replay {
            run,
            world,
            agent,
            phase: 0,
            steps: 0,
            updates: 0,
            updates_replayed: 0,
            finals,
            starts: vec![Snapshot {
                phase: 0,
                steps: 0,
                updates: 0,
                params: None,
            }],
            recent: Vec::new(),
            checkpoint_every,
        })
    }

    /// The checksum of the replayed policy in the layout and precision the
    /// learner sent.
    fn checksum(&self, layout: Layout, precision: Precision) -> u64 {
        let p = match layout {
            Layout::Rows => self.agent.export_policy_wire(),
            Layout::Mlp => self.agent.export_policy(),
        };
        match precision {
            Precision::F32 => PolicyWeights::from_owned_params(p).checksum,
            Precision::F16 => Params::checksum_of(&crate::nn::precision::rounded(&p.data)),
        }
    }

    fn index_of(&self, phase: &str) -> Result<usize, VerifyError> {
        self.run
            .phases
            .iter()
            .position(|p| p.name == phase)
            .ok_or_else(|| VerifyError::UnknownPhase(phase.to_string()))
    }

    /// The checkpoint (or phase start) the replay kept at `steps` of phase
    /// `index`.
    fn snapshot(&self, index: usize, steps: u64) -> Option<&Snapshot> {
        self.recent
            .iter()
            .chain(&self.starts)
            .find(|s| (s.phase, s.steps) == (index, steps))
    }

    /// Brings the replay to `steps` of `phase`: on into later phases, or
    /// back to a checkpoint the learner restarted from (also to the one it
    /// is at, if the learner `restarted`).
    fn goto(
        &mut self,
        phase: &str,
        steps: u64,
        restarted: bool,
        out: &mut Verification,
    ) -> Result<(), VerifyError> {
        let index = self.index_of(phase)?;
        while self.phase < index {
            let name = self.run.phases[self.phase].name.clone();
            self.finals.insert(name, self.agent.export_all());
            self.phase += 1;
            self.steps = 0;
            self.agent = phase_agent(self.run, self.world, self.phase, None, &self.finals)
                .map_err(replay_err)?;
            self.recent.clear();
            self.starts.push(Snapshot {
                phase: self.phase,
                steps: 0,
                updates: self.updates,
                params: None,
            });
        }
        if (index, steps) == (self.phase, self.steps) {
            // Where the learner is at a checkpoint of its own, a restart
            // resumes from it with a fresh optimiser; anywhere else the
            // record goes on.
            if !(restarted && self.snapshot(index, steps).is_some()) {
                return Ok(());
            }
        }
        let here = self.run.phases[self.phase].name.clone();
        if (index, steps) > (self.phase, self.steps) {
            return Err(VerifyError::Replay(format!(
                "the record lacks the updates from {} steps of {here} to {steps} steps of {phase} (statistics lost, e.g. with a killed recorder)",
                self.steps
            )));
        }
        // The learner restarted from a checkpoint at (index, steps).
        let snap = self.snapshot(index, steps).ok_or_else(|| {
                VerifyError::Replay(format!(
                    "the record goes back from {} steps of {here} to {steps} steps of {phase}, which is no checkpoint the learner made",
                    self.steps
                ))
            })?;
        let (p, s, u) = (snap.phase, snap.steps, snap.updates);
        let params = snap.params.clone();
        self.agent = phase_agent(self.run, self.world, p, params.as_ref(), &self.finals)
            .map_err(replay_err)?;
        (self.phase, self.steps, self.updates) = (p, s, u);
        self.recent.retain(|r| (r.phase, r.steps) <= (p, s));
        out.restarts += 1;
        Ok(())
    }

    /// Replays the update `s` on `batches`; `restarted`: the first update
    /// of a restarted learner.
    fn update(
        &mut self,
        s: &TrainStats,
        batches: &[TransitionBatch],
        restarted: bool,
        out: &mut Verification,
    ) -> Result<(), VerifyError> {
        let before = s.phase_env_steps.saturating_sub(s.transitions as u64);
        self.goto(&s.phase, before, restarted, out)?;
        let n = self.world.num_states();
        let valid: Result<Vec<ValidBatch>, _> = batches
            .iter()
            .map(|b| ValidBatch::check(b.clone(), n))
            .collect();
        let ro = valid
            .and_then(|v| rollout_from_batches(&v, s.policy_version, self.run.weights_precision))
            .map_err(|e| {
                VerifyError::Replay(format!("the batches of version {}: {e}", s.policy_version))
            })?;
        self.agent.update(&ro);
        self.steps += ro.len() as u64;
        self.updates += 1;
        self.updates_replayed += 1;
        if self.checkpoint_every > 0 && self.updates.is_multiple_of(self.checkpoint_every) {
            self.recent.push(Snapshot {
                phase: self.phase,
                steps: self.steps,
                updates: self.updates,
                params: Some(self.agent.export_all()),
            });
            if self.recent.len() > SNAPSHOTS_KEPT {
                self.recent.remove(0);
            }
        }
        Ok(())
    }
}
