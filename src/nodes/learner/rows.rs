//! The policy rows env workers send beside their batches (`PolicyRows`,
//! over one host's memory only): the learner takes them into its policy
//! instead of computing them again for the update. They change no number:
//! an env worker computes them with the same code from the very weights
//! the learner exported, so they are the rows the learner would compute.
//! That is checked, not assumed: one row of each message is recomputed
//! and compared bit for bit, and a worker whose row differs (another
//! build, another CPU) is not listened to again. Rows that are late,
//! stale or missing cost only the time to compute them.

use crate::msgs::PolicyRows;
use crate::nn::RowsError;
use crate::nodes::handoff::take_rows;
use crate::nodes::runtime::Runtime;
use crate::nodes::{NodeCtx, NodeKind};
use crate::rl::train::OnPolicy;
use crate::transport::Subscriber;
use anyhow::Result;
use std::collections::{BTreeMap, BTreeSet};

pub(super) struct SharedRows {
    sub: Subscriber<PolicyRows>,
    /// The newest rows of each worker (by worker id).
    held: BTreeMap<u32, PolicyRows>,
    /// Workers whose checked row differed from the learner's.
    distrusted: BTreeSet<u32>,
    /// Messages refused (malformed rows, mismatches).
    refused: u64,
    /// Rows taken, and batches whose rows the learner computed itself.
    pub taken: u64,
    pub computed: u64,
}

impl SharedRows {
    /// Listens for rows where workers send them (transports of one host).
    pub fn open(ctx: &NodeCtx) -> Result<Option<SharedRows>> {
        if !ctx.transport.one_host() {
            return Ok(None);
        }
        let sub = Subscriber::filtered(
            ctx.transport.as_ref(),
            ctx.topics().policy_rows(),
            ctx.filter(&[NodeKind::Env]),
        )?;
        Ok(Some(SharedRows {
            sub,
            held: BTreeMap::new(),
            distrusted: BTreeSet::new(),
            refused: 0,
            taken: 0,
            computed: 0,
        }))
    }

    /// Moves what has arrived into `held` (the newest per worker).
    pub fn poll(&mut self) -> Result<()> {
        while let Some(r) = self.sub.try_recv()? {
            self.held.insert(r.worker_id, r);
        }
        Ok(())
    }

    /// Waits at most `limit` until the rows of `workers`' batches of
    /// `version` in `phase` are held (those of distrusted workers are not
    /// waited for). With a zero limit nothing is waited for: late rows are
    /// computed here.
    pub fn await_rows(
        &mut self,
        rt: &mut Runtime,
        version: u64,
        phase: &str,
        workers: &[u32],
        limit: std::time::Duration,
    ) -> Result<()> {
        let until = std::time::Instant::now() + limit;
        loop {
            self.poll()?;
            let have = |w: &u32| {
                self.distrusted.contains(w)
                    || self
                        .held
                        .get(w)
                        .is_some_and(|r| r.policy_version == version && r.phase == phase)
            };
            if workers.iter().all(have) || std::time::Instant::now() >= until || rt.stopped() {
                return Ok(());
            }
            rt.wait(Some(until))?;
        }
    }

    /// Takes into `agent` the rows of `workers`' batches of `version` in
    /// `phase` (the weights `agent` holds now), where they have arrived.
    pub fn adopt(
        &mut self,
        ctx: &NodeCtx,
        rt: &Runtime,
        agent: &mut dyn OnPolicy,
        version: u64,
        phase: &str,
        workers: impl Iterator<Item = u32>,
    ) -> Result<()> {
        self.poll()?;
        let Some(len) = agent.policy_row_len() else {
            // PPO: its workers send none.
            return Ok(());
        };
        for wid in workers {
            let r = match self.held.remove(&wid) {
                Some(r) if r.policy_version == version && r.phase == phase => r,
                _ => {
                    self.computed += 1;
                    continue;
                }
            };
            if self.distrusted.contains(&wid) {
                self.computed += 1;
                continue;
            }
            match take_rows(agent, len, &r, version) {
                Ok(n) => self.taken += n as u64,
                Err(e) => {
                    self.refused += 1;
                    self.computed += 1;
                    if matches!(e, RowsError::Mismatch { .. }) {
                        self.distrusted.insert(wid);
                        ctx.log(format!(
                            "rows of worker {wid} v{version}: {e}; computing that worker's rows here from now on"
                        ));
                    } else if self.refused == 1 {
                        ctx.log(format!("rows of worker {wid} v{version} refused: {e}"));
                    }
                }
            }
        }
        rt.dropped("policy_rows", self.sub.rejected() + self.refused);
        Ok(())
    }
}
