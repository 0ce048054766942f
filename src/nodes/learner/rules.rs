//! The learner's rules as machines: inputs in, what to do next out. They
//! hold no transport and read no clock (the time is an input), so their
//! tests drive every fault the fault suite causes — lost weights, a lost
//! batch, a dead worker, a restarted reward node, a lost evaluation, a
//! recorder behind, a lost `done`, a restart mid-run — in microseconds.
//! The learner node (`on_policy`, `off_policy`, `mod`) is their adapter:
//! it feeds them what arrives and does what they say.

use super::Progress;
use crate::nodes::retry::Retry;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// A worker's answer to a weights version.
pub trait Answer {
    fn worker(&self) -> u32;
    fn version(&self) -> u64;
    fn phase(&self) -> &str;
    /// The answer's identity within its worker's (a repeat has the same).
    fn serial(&self) -> u64;
}

impl Answer for crate::msgs::TransitionBatch {
    fn worker(&self) -> u32 {
        self.worker_id
    }
    fn version(&self) -> u64 {
        self.policy_version
    }
    fn phase(&self) -> &str {
        &self.phase
    }
    fn serial(&self) -> u64 {
        self.env_steps
    }
}

/// What a wait does next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Next {
    /// What it waited for is complete.
    Proceed,
    /// Part of it came, and the rest is given up on (a worker's timeout):
    /// go on with what came.
    Partial,
    /// Nothing complete yet and a repeat is due: send the message waited
    /// on (weights or `done`) again.
    Resend,
    /// Wait for input until then.
    Wait(Instant),
}

/// Nothing complete: a repeat if one is due, else a wait until the next.
fn resend_or_wait(retry: &mut Retry, now: Instant) -> Next {
    if retry.due_at(now) {
        Next::Resend
    } else {
        Next::Wait(retry.deadline())
    }
}

/// The batches of one weights version: one per live worker. Once the first
/// has come, the others get `worker_timeout`; until one comes, the weights
/// are sent again on the retry clock (they, a batch or a rewarded batch
/// was lost, and every node answers a repeat with what it sent before).
/// With a policy lag k, a batch of any of the versions `version − k ..=
/// version` answers, the oldest of a worker's first; its later ones wait
/// for the next versions ([`Gather::take_ahead`]).
#[derive(Debug)]
pub struct Gather<B> {
    version: u64,
    phase: String,
    lag: u64,
    got: BTreeMap<u32, B>,
    /// Batches of workers already answered, for the next versions.
    ahead: Vec<B>,
    first_at: Option<Instant>,
    worker_timeout: Duration,
    retry: Retry,
    /// Batches of other versions or phases, dropped.
    pub stale: u64,
}

impl<B: Answer> Gather<B> {
    pub fn new(
        version: u64,
        phase: &str,
        lag: u64,
        worker_timeout: Duration,
        resend: Duration,
        now: Instant,
    ) -> Gather<B> {
        Gather {
            version,
            phase: phase.to_string(),
            lag,
            got: BTreeMap::new(),
            ahead: Vec::new(),
            first_at: None,
            worker_timeout,
            retry: Retry::starting(resend, now),
            stale: 0,
        }
    }

    /// The version whose batches are gathered.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// A batch arrived: kept if it answers this version in this phase (a
    /// worker's repeat replaces its first; without a lag, so does any
    /// other batch of the worker), else counted stale.
    pub fn offer(&mut self, batch: B, now: Instant) {
        let v = batch.version();
        if batch.phase() != self.phase || v > self.version || v + self.lag < self.version {
            self.stale += 1;
            return;
        }
        let same = |a: &B, b: &B| a.worker() == b.worker() && a.serial() == b.serial();
        match self.got.get(&batch.worker()) {
            Some(held) if self.lag > 0 && !same(held, &batch) => {
                if !self.ahead.iter().any(|a| same(a, &batch)) {
                    self.ahead.push(batch);
                }
            }
            _ => {
                self.first_at.get_or_insert(now);
                self.got.insert(batch.worker(), batch);
            }
        }
    }

    /// The later batches of workers that answered, in arrival order: for
    /// the next version's gather to be offered first.
    pub fn take_ahead(&mut self) -> Vec<B> {
        std::mem::take(&mut self.ahead)
    }

    /// With `want` live workers: train, resend or wait. `held`: a worker
    /// is paused (by a lifecycle client), so no timeout runs: the others'
    /// starts again from when it resumes, and a pause changes no update.
    pub fn next(&mut self, now: Instant, want: usize, held: bool) -> Next {
        if self.got.len() >= want.max(1) {
            return Next::Proceed;
        }
        if held {
            if self.first_at.is_some() {
                self.first_at = Some(now);
            }
            return resend_or_wait(&mut self.retry, now);
        }
        if let Some(f) = self.first_at {
            if now >= f + self.worker_timeout {
                return Next::Partial;
            }
        }
        if self.retry.due_at(now) {
            return Next::Resend;
        }
        let until = self.first_at.map_or(self.retry.deadline(), |f| {
            (f + self.worker_timeout).min(self.retry.deadline())
        });
        Next::Wait(until)
    }

    /// The same weights went out again as `version` (a reward node
    /// restarted: a batch it held may have died with it): what came for
    /// the old version is void, and the wait begins anew.
    pub fn reissued(&mut self, version: u64, now: Instant) {
        self.version = version;
        self.got.clear();
        self.first_at = None;
        self.retry.restart_at(now);
    }

    /// Batches kept so far.
    pub fn count(&self) -> usize {
        self.got.len()
    }

    /// Whether any batch has come (the learner logs a long silence).
    pub fn started(&self) -> bool {
        self.first_at.is_some()
    }

    /// How long the wait has lasted (log lines).
    pub fn waited_ms(&self, now: Instant) -> u128 {
        self.retry.waited_ms_at(now)
    }

    /// The batches, by worker.
    pub fn into_batches(self) -> BTreeMap<u32, B> {
        self.got
    }
}

/// An evaluation point: the evaluator's result of `version`, and every
/// live recorder having recorded those weights (the policy topic keeps only
/// the newest few, so moving on could overwrite them before a busy recorder
/// took them). A lost result or lost weights: the weights go out again.
#[derive(Debug)]
pub struct EvalWait {
    version: u64,
    evaluated: bool,
    retry: Retry,
}

impl EvalWait {
    pub fn new(version: u64, resend: Duration, now: Instant) -> EvalWait {
        EvalWait {
            version,
            evaluated: false,
            retry: Retry::starting(resend, now),
        }
    }

    /// An evaluation result arrived (of any version: a repeat of an older
    /// one changes nothing).
    pub fn result(&mut self, version: u64) {
        self.evaluated |= version == self.version;
    }

    /// `recorded`: each live recorder's newest recorded evaluated version.
    pub fn next(&mut self, now: Instant, recorded: &[Option<u64>]) -> Next {
        let all = recorded
            .iter()
            .all(|v| v.is_some_and(|v| v >= self.version));
        if self.evaluated && all {
            return Next::Proceed;
        }
        resend_or_wait(&mut self.retry, now)
    }

    pub fn waited_ms(&self, now: Instant) -> u128 {
        self.retry.waited_ms_at(now)
    }
}

/// After `done`: every other node reports `finished` (or is gone); until
/// then `done` goes out again on the retry clock, since a node that lost it
/// would never end.
#[derive(Debug)]
pub struct EndWait {
    retry: Retry,
}

impl EndWait {
    pub fn new(resend: Duration, now: Instant) -> EndWait {
        EndWait {
            retry: Retry::starting(resend, now),
        }
    }

    /// `open`: nodes neither finished nor gone.
    pub fn next(&mut self, now: Instant, open: usize) -> Next {
        if open == 0 {
            return Next::Proceed;
        }
        resend_or_wait(&mut self.retry, now)
    }

    pub fn waited_ms(&self, now: Instant) -> u128 {
        self.retry.waited_ms_at(now)
    }
}

/// Versions reserved by one write of the progress file.
pub const VERSION_LEASE: u64 = 1024;

/// Before version `version` of phase `phase_index` goes out (`evaluated`:
/// its phase steps, at an evaluation point): whether the progress file
/// must be written first, and `p` as it must then read. It is written in a
/// new phase, at an evaluation point, and when the reserved versions run
/// out, so that a learner restarted at any moment neither reuses a version
/// nor evaluates a point twice.
pub fn progress_due(
    p: &mut Progress,
    version: u64,
    phase_index: usize,
    evaluated: Option<u64>,
) -> bool {
    let mut write = version >= p.version;
    if p.phase_index != phase_index {
        p.phase_index = phase_index;
        p.evaluated = None;
        write = true;
    }
    if evaluated.is_some() {
        p.evaluated = evaluated;
        write = true;
    }
    if write {
        p.version = version + VERSION_LEASE;
    }
    write
}

/// A checkpoint after every `every` updates (0: none).
pub fn checkpoint_due(updates: u64, every: u64) -> bool {
    every > 0 && updates > 0 && updates.is_multiple_of(every)
}

#[cfg(test)]
#[path = "rules_tests.rs"]
mod tests;
