//! Acting ahead of the learner under a policy lag (`max_policy_lag`): how
//! far an on-policy worker may go on the weights it holds.

/// Where a worker stands in its phase, for acting ahead of the learner
/// under a policy lag k: batch j of the phase (from 0) is the one update
/// `base + j` trains on, so it may be acted on with any version ≥ base + j
/// − k (the learner drops what is older).
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Ahead {
    /// The version of the phase's first weights.
    pub base: u64,
    /// Batches sent in the phase.
    pub sent: u64,
    /// The phase's env steps at the newest weights, and the learner's per
    /// update (all workers' batches; known after the first rollout).
    pub at: u64,
    pub per_update: u64,
    /// The net holds weights that failed their check (imported beside
    /// it): nothing more is acted on until good ones come.
    pub spoiled: bool,
}

impl Ahead {
    /// Batches sent beyond those of the weights held (`version`): how many
    /// updates the next batch's lies past the one these weights start.
    fn beyond(&self, version: u64) -> u64 {
        self.sent.saturating_sub(version.saturating_sub(self.base))
    }

    /// Whether the next batch may act on `version` under a lag of `lag`
    /// (never at lag 0: one batch per version; never on refused weights).
    pub fn allows(&self, version: u64, lag: u64) -> bool {
        lag > 0 && !self.spoiled && self.beyond(version) <= lag
    }

    /// The phase's env steps when the next batch would be trained on.
    pub fn due_at(&self, version: u64) -> u64 {
        self.at + self.beyond(version) * self.per_update
    }
}

#[cfg(test)]
mod tests {
    use super::Ahead;

    #[test]
    fn batch_j_may_act_on_versions_from_base_plus_j_minus_k() {
        // The phase started at version 10; three batches sent (j = 3 next).
        let a = Ahead {
            base: 10,
            sent: 3,
            at: 0,
            per_update: 64,
            spoiled: false,
        };
        assert!(!a.allows(12, 0), "lag 0: one batch per version");
        assert!(a.allows(12, 1), "13 - 1 = 12");
        assert!(!a.allows(11, 1));
        assert!(a.allows(11, 2));
        // Holding version 12 (phase steps 128 there), the next batch is
        // the update one past it: 192 steps.
        let b = Ahead { at: 128, ..a };
        assert_eq!(b.due_at(12), 192);
        assert_eq!(b.due_at(13), 128, "weights that caught up: no lead");
        let spoiled = Ahead { spoiled: true, ..a };
        assert!(!spoiled.allows(12, 1));
    }
}
