//! The on-policy learner's end: where its time went, `done`, the final
//! counts and checkpoint, and the wait for every node to finish.

use super::Learner;
use crate::nodes::learner::{await_end, publish_done};
use crate::nodes::runtime::Runtime;
use crate::nodes::status::Timings;
use anyhow::Result;
use std::time::Duration;

impl Learner<'_> {
    /// Where the time went, per update, and the training's rate (from the
    /// first phase's start to the end); published in the final status.
    pub(super) fn timings(&self) -> Timings {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / self.st.updates.max(1) as f64;
        let (t, nets) = (&self.times, &self.nets);
        let parts = [
            ("export+publish", t.issue),
            ("export", t.export),
            ("publish", t.publish),
            ("wait for batches", t.wait),
            ("update", t.update),
            ("nets forward", nets.forward),
            ("nets backward", nets.backward),
            ("nets optimiser", nets.optimiser),
        ];
        let trained = self.started.map_or(Duration::ZERO, |s| s.elapsed());
        let (taken, computed) = self.rows.as_ref().map_or((0, 0), |r| (r.taken, r.computed));
        Timings {
            unit: "update".into(),
            units: self.st.updates,
            ms: parts.iter().map(|(k, d)| (k.to_string(), ms(*d))).collect(),
            counts: [
                ("env_steps", self.st.total_steps),
                ("train_us", trained.as_micros() as u64),
                ("rows_taken", taken),
                ("rows_computed", computed),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        }
    }

    /// The run's end: `done`, the final counts and checkpoint, then the
    /// wait for every node to finish.
    pub(super) fn finish(mut self, rt: &mut Runtime) -> Result<()> {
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
        let timings = self.timings();
        ctx.log(timings.describe());
        rt.set(|s| s.timings = Some(timings));
        self.st.version += 1;
        let p = &mut self.ports;
        let done = publish_done(&mut p.weights, self.st.version, self.st.total_steps)?;
        rt.end_stream("stats", &mut p.stats, &[("policy", p.weights.published())]);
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
