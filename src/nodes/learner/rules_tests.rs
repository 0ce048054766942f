//! The learner's rules driven through the faults the fault suite causes.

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
    fn serial(&self) -> u64 {
        0
    }
}

fn gather(t0: Instant) -> Gather<B> {
    // Workers answer within 50 ms of the first; weights again after 1 s.
    Gather::new(7, "pretrain", 0, 50 * MS, 1000 * MS, t0)
}

/// A batch under a policy lag: worker, version, serial (its env steps).
#[derive(Debug, PartialEq)]
struct L(u32, u64, u64);

impl Answer for L {
    fn worker(&self) -> u32 {
        self.0
    }
    fn version(&self) -> u64 {
        self.1
    }
    fn phase(&self) -> &str {
        "pretrain"
    }
    fn serial(&self) -> u64 {
        self.2
    }
}

#[test]
fn under_a_lag_older_batches_answer_and_later_ones_wait_their_turn() {
    let t0 = Instant::now();
    // Version 7 with a lag of 1: batches of 6 and 7 answer.
    let mut g = Gather::new(7, "pretrain", 1, 50 * MS, 1000 * MS, t0);
    g.offer(L(0, 5, 100), t0);
    assert_eq!((g.count(), g.stale), (0, 1), "two versions behind: dropped");
    g.offer(L(0, 6, 200), t0);
    // The same worker's next batch (on 7) is the next version's.
    g.offer(L(0, 7, 300), t0);
    // A repeat of either is not a second answer.
    g.offer(L(0, 6, 200), t0);
    g.offer(L(0, 7, 300), t0);
    assert_eq!(g.count(), 1);
    g.offer(L(1, 7, 250), t0);
    assert_eq!(g.next(t0, 2, false), Next::Proceed);
    let ahead = g.take_ahead();
    assert_eq!(ahead, [L(0, 7, 300)]);
    let held: Vec<u64> = g.into_batches().values().map(|b| b.2).collect();
    assert_eq!(held, [200, 250]);
    // Offered to version 8 first: worker 0 has answered already.
    let mut next = Gather::new(8, "pretrain", 1, 50 * MS, 1000 * MS, t0);
    for b in ahead {
        next.offer(b, t0);
    }
    assert_eq!(next.next(t0, 2, false), Next::Wait(t0 + 50 * MS));
    next.offer(L(1, 9, 1), t0);
    assert_eq!(next.stale, 1, "a version the learner has not published");
}

#[test]
fn without_a_lag_a_workers_later_batch_replaces_its_first() {
    let t0 = Instant::now();
    let mut g = Gather::new(7, "pretrain", 0, 50 * MS, 1000 * MS, t0);
    g.offer(L(0, 7, 100), t0);
    g.offer(L(0, 7, 5), t0);
    g.offer(L(0, 6, 1), t0);
    assert_eq!((g.count(), g.stale), (1, 1));
    assert!(g.take_ahead().is_empty());
    assert_eq!(g.into_batches()[&0], L(0, 7, 5));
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
