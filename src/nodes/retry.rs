//! Asking again. A message of the run's protocol can be lost (a DDS
//! repair that never comes, a publisher killed mid-send); the node that
//! waits for its answer repeats its request on a timer, and every node
//! answers a repeated message by repeating its own answer, byte for byte
//! (`Publisher::resend`), never by computing it again. So a loss costs
//! time, not a number: the run's table is the clean run's.
//!
//! The learner drives it: while it waits for batches, an evaluation or the
//! nodes' end, it sends the weights (or `done`) it is waiting on again,
//! first after `resend_ms`, then at doubling gaps of at most [`MAX_GAP`].
//! A spurious repeat (the answer was on its way) costs a duplicate that
//! receivers recognise by its unchanged stamp and sequence number.

use std::time::{Duration, Instant};

/// The longest gap between two repeats.
pub const MAX_GAP: Duration = Duration::from_secs(8);

/// The clock of one wait's repeats.
#[derive(Debug, Clone)]
pub struct Retry {
    first: Duration,
    gap: Duration,
    next: Instant,
    since: Instant,
    /// Repeats since the wait began.
    pub repeats: u32,
}

impl Retry {
    /// The first repeat of a wait comes `first` after its start.
    pub fn new(first: Duration) -> Retry {
        Retry::starting(first, Instant::now())
    }

    /// A wait that began at `now`.
    pub fn starting(first: Duration, now: Instant) -> Retry {
        let first = first.max(Duration::from_millis(1));
        Retry {
            first,
            gap: first,
            next: now + first,
            since: now,
            repeats: 0,
        }
    }

    /// A new wait begins now.
    pub fn restart(&mut self) {
        self.restart_at(Instant::now());
    }

    /// A new wait began at `now`.
    pub fn restart_at(&mut self, now: Instant) {
        self.gap = self.first;
        self.since = now;
        self.next = self.since + self.first;
        self.repeats = 0;
    }

    /// When the next repeat is due.
    pub fn deadline(&self) -> Instant {
        self.next
    }

    /// Whether a repeat is due now; if so, the next one is set twice as
    /// far off (at most [`MAX_GAP`]).
    pub fn due(&mut self) -> bool {
        self.due_at(Instant::now())
    }

    /// [`Retry::due`] at `now`.
    pub fn due_at(&mut self, now: Instant) -> bool {
        if now < self.next {
            return false;
        }
        self.repeats += 1;
        self.gap = (self.gap * 2).min(MAX_GAP.max(self.first));
        self.next = now + self.gap;
        true
    }

    /// How long this wait has lasted, for log lines.
    pub fn waited_ms(&self) -> u128 {
        self.waited_ms_at(Instant::now())
    }

    /// How long this wait had lasted at `now`.
    pub fn waited_ms_at(&self, now: Instant) -> u128 {
        now.saturating_duration_since(self.since).as_millis()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_back_off_to_the_cap() {
        let mut r = Retry::new(Duration::from_secs(1));
        let t0 = r.since;
        let s = Duration::from_secs;
        assert!(!r.due_at(t0 + Duration::from_millis(999)));
        // Due at 1 s, then 2, 4, 8, 8 s apart.
        let mut at = t0;
        for gap in [1, 2, 4, 8, 8] {
            at += s(gap);
            assert!(
                !r.due_at(at - Duration::from_millis(1)),
                "not before {gap} s"
            );
            assert!(r.due_at(at), "due after {gap} s");
        }
        assert_eq!(r.repeats, 5);
        r.restart();
        assert_eq!(r.repeats, 0);
        assert!(r.deadline() >= r.since + s(1));
    }
}
