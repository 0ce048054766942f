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
#[derive(Debug)]
pub struct Gather<B> {
    version: u64,
    phase: String,
    got: BTreeMap<u32, B>,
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
        worker_timeout: Duration,
        resend: Duration,
        now: Instant,
    ) -> Gather<B> {
        Gather {
            version,
            phase: phase.to_string(),
            got: BTreeMap::new(),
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
    /// worker's repeat replaces its first), else counted stale.
    pub fn offer(&mut self, batch: B, now: Instant) {
        if batch.version() == self.version && batch.phase() == self.phase {
            self.first_at.get_or_insert(now);
            self.got.insert(batch.worker(), batch);
        } else {
            self.stale += 1;
        }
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
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    /// A batch: worker, version, phase, what it holds.
    #[derive(Debug, PartialEq)]
    struct B(u32, u64, &'static str, &'static str);

    impl Answer for B {
        fn worker(&self) -> u32 {
            self.0
        }
        fn version(&self) -> u64 {
            self.1
        }
        fn phase(&self) -> &str {
            self.2
        }
    }

    fn gather(t0: Instant) -> Gather<B> {
        // Workers answer within 50 ms of the first; weights again after 1 s.
        Gather::new(7, "pretrain", 50 * MS, 1000 * MS, t0)
    }

    #[test]
    fn every_live_worker_answers_then_the_update_runs() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        assert_eq!(g.next(t0, 2, false), Next::Wait(t0 + 1000 * MS));
        g.offer(B(1, 7, "pretrain", "b1"), t0 + 3 * MS);
        assert_eq!(g.next(t0 + 3 * MS, 2, false), Next::Wait(t0 + 53 * MS));
        // A worker's repeat replaces its first answer: still one of two.
        g.offer(B(1, 7, "pretrain", "b1'"), t0 + 4 * MS);
        assert_eq!(g.count(), 1);
        g.offer(B(0, 7, "pretrain", "b0"), t0 + 5 * MS);
        assert_eq!(g.next(t0 + 5 * MS, 2, false), Next::Proceed);
        let held: Vec<&str> = g.into_batches().values().map(|b| b.3).collect();
        assert_eq!(held, ["b0", "b1'"]);
    }

    #[test]
    fn stale_batches_are_counted_not_kept() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        g.offer(B(0, 6, "pretrain", "old version"), t0);
        g.offer(B(0, 7, "finetune", "other phase"), t0);
        assert_eq!((g.count(), g.stale), (0, 2));
        assert!(!g.started());
    }

    #[test]
    fn a_lost_batch_costs_the_worker_timeout() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        g.offer(B(0, 7, "pretrain", "b0"), t0 + 10 * MS);
        assert_eq!(g.next(t0 + 59 * MS, 2, false), Next::Wait(t0 + 60 * MS));
        assert_eq!(g.next(t0 + 60 * MS, 2, false), Next::Partial);
    }

    #[test]
    fn a_paused_worker_holds_the_timeout() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        g.offer(B(0, 7, "pretrain", "b0"), t0);
        // Worker 1 is paused past the 50 ms timeout: nothing is given up.
        assert!(matches!(g.next(t0 + 400 * MS, 2, true), Next::Wait(_)));
        assert_eq!(g.next(t0 + 900 * MS, 2, true), Next::Wait(t0 + 1000 * MS));
        // Resumed at 900 ms: its batch gets the timeout from then.
        assert_eq!(g.next(t0 + 901 * MS, 2, false), Next::Wait(t0 + 950 * MS));
        g.offer(B(1, 7, "pretrain", "b1"), t0 + 920 * MS);
        assert_eq!(g.next(t0 + 920 * MS, 2, false), Next::Proceed);
    }

    #[test]
    fn a_dead_worker_is_not_waited_for() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        g.offer(B(0, 7, "pretrain", "b0"), t0);
        // Its peer went silent: one worker is live, and it answered.
        assert_eq!(g.next(t0 + MS, 1, false), Next::Proceed);
    }

    #[test]
    fn lost_weights_are_sent_again_at_doubling_gaps() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        let mut resent = Vec::new();
        let mut t = t0;
        while t < t0 + 8000 * MS {
            if g.next(t, 1, false) == Next::Resend {
                resent.push((t - t0).as_millis());
            }
            t += MS;
        }
        assert_eq!(resent, [1000, 3000, 7000]);
        assert_eq!(g.waited_ms(t0 + 7000 * MS), 7000);
    }

    #[test]
    fn a_reissue_voids_what_came_for_the_old_version() {
        let t0 = Instant::now();
        let mut g = gather(t0);
        g.offer(B(0, 7, "pretrain", "b0"), t0);
        g.reissued(8, t0 + 20 * MS);
        assert_eq!(g.version(), 8);
        assert_eq!(g.count(), 0);
        // The timeout of the old first batch no longer runs, the retry
        // clock starts again from the reissue.
        assert_eq!(g.next(t0 + 100 * MS, 1, false), Next::Wait(t0 + 1020 * MS));
        g.offer(B(0, 7, "pretrain", "late b0 of v7"), t0 + 101 * MS);
        assert_eq!((g.count(), g.stale), (0, 1));
        g.offer(B(0, 8, "pretrain", "b0 of v8"), t0 + 102 * MS);
        assert_eq!(g.next(t0 + 102 * MS, 1, false), Next::Proceed);
    }

    #[test]
    fn an_evaluation_waits_for_its_result_and_every_recorder() {
        let t0 = Instant::now();
        let mut e = EvalWait::new(5, 1000 * MS, t0);
        e.result(4); // an older evaluation's repeat
        assert_eq!(e.next(t0, &[Some(5)]), Next::Wait(t0 + 1000 * MS));
        e.result(5);
        // A recorder behind (or that never recorded one) holds it.
        assert_eq!(e.next(t0, &[Some(5), Some(4)]), Next::Wait(t0 + 1000 * MS));
        assert_eq!(e.next(t0, &[Some(5), None]), Next::Wait(t0 + 1000 * MS));
        assert_eq!(e.next(t0, &[Some(5), Some(6)]), Next::Proceed);
        // A lost recorder is not passed in: nothing holds it.
        assert_eq!(e.next(t0, &[]), Next::Proceed);
    }

    #[test]
    fn a_lost_result_sends_the_weights_again() {
        let t0 = Instant::now();
        let mut e = EvalWait::new(5, 1000 * MS, t0);
        assert_eq!(e.next(t0 + 999 * MS, &[]), Next::Wait(t0 + 1000 * MS));
        assert_eq!(e.next(t0 + 1000 * MS, &[]), Next::Resend);
        assert_eq!(e.next(t0 + 1001 * MS, &[]), Next::Wait(t0 + 3000 * MS));
        e.result(5);
        assert_eq!(e.next(t0 + 1500 * MS, &[]), Next::Proceed);
    }

    #[test]
    fn a_lost_done_is_sent_again_until_every_node_finished() {
        let t0 = Instant::now();
        let mut w = EndWait::new(1000 * MS, t0);
        assert_eq!(w.next(t0, 3), Next::Wait(t0 + 1000 * MS));
        assert_eq!(w.next(t0 + 1000 * MS, 1), Next::Resend);
        assert_eq!(w.next(t0 + 1100 * MS, 0), Next::Proceed);
    }

    #[test]
    fn a_restarted_learner_never_reuses_a_version() {
        // The learner publishes versions 1..=3000 in phase 0, evaluating at
        // 2000, then 3001.. in phase 1; after a kill at any version it
        // resumes above the progress file's reservation.
        let mut p = Progress::default();
        let mut writes = Vec::new();
        for v in 1..=3100u64 {
            let phase = usize::from(v > 3000);
            let evaluated = (v == 2000).then_some(40_000);
            if progress_due(&mut p, v, phase, evaluated) {
                writes.push(v);
            }
            // What a restart after publishing v would resume from.
            assert!(p.version > v, "v{v} is not reserved");
            assert_eq!(p.phase_index, phase);
        }
        assert_eq!(writes, [1, 1025, 2000, 3001]);
        assert_eq!(p.evaluated, None, "a new phase forgets the old one's point");
        let mut q = Progress::default();
        progress_due(&mut q, 1, 0, Some(0));
        assert_eq!(q.evaluated, Some(0));
    }

    #[test]
    fn checkpoints_every_k_updates() {
        let due: Vec<u64> = (0..=10).filter(|&u| checkpoint_due(u, 4)).collect();
        assert_eq!(due, [4, 8]);
        assert!(!(0..100).any(|u| checkpoint_due(u, 0)));
    }
}
