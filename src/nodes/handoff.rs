//! The handoff of weights and policy rows between the learner and its env
//! workers, both sides of the wire: the learner exports its policy (with
//! the checksum) and takes the rows a worker computed; a worker checks and
//! imports weights where they lie and hands back the rows it computed
//! while acting. One place, used by the env and learner nodes and by
//! `empower bench`, which measures the handoff without a transport.

use crate::msgs::{PolicyRows, PolicyWeights, Time, WeightsHead, WeightsView};
use crate::nn::{ParamsRef, Precision, RowsError, F};
use crate::rl::env::VecEnv;
use crate::rl::train::OnPolicy;
use std::time::{Duration, Instant};

/// The policy's weights with their checksum, in `precision`, or the first
/// value that is not finite (its index and value).
pub fn export_weights(
    agent: &dyn OnPolicy,
    precision: Precision,
) -> std::result::Result<PolicyWeights, (usize, F)> {
    let p = agent.export_policy_wire();
    if precision == Precision::F16 {
        return PolicyWeights::half_precision(p);
    }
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

/// One weights message as an on-policy worker received it.
pub enum Received {
    /// Of the phase the worker is in: checked and imported where it lay;
    /// an `Err` (the line to log) was refused and is never acted on.
    Imported {
        head: WeightsHead,
        outcome: Result<(), String>,
    },
    /// The weights the worker acted on last, again.
    Repeat,
    /// Anything else (a new phase, the end, a phase the run lacks): copied
    /// out, checked by the caller.
    Copied(PolicyWeights),
}

/// Reads one weights message where it lies. Within the worker's phase the
/// check (checksum, finite values) runs beside the import, on the other
/// core, where the thread is a pool worker (the learner waits meanwhile):
/// weights that fail it are never acted on, and the next good ones
/// overwrite the whole import. `checking` sums the time of both.
pub fn receive(
    v: WeightsView<'_>,
    state: &mut Option<(String, Box<dyn OnPolicy + Send>, VecEnv)>,
    last: Option<&(u64, Time)>,
    checking: &mut Duration,
) -> Received {
    // Each weights message is acted on once (versions are never reused by
    // a learner; the stamp guards against a foreign replay).
    if last
        .is_some_and(|(ver, stamp)| *ver == v.head.policy_version && *stamp == v.head.header.stamp)
    {
        return Received::Repeat;
    }
    let agent = match state.as_mut() {
        Some((phase, agent, _)) if *phase == v.head.phase => agent,
        _ => return Received::Copied(v.to_weights()),
    };
    let t = Instant::now();
    let layout = match v.layout() {
        Ok(layout) => layout,
        Err(e) => {
            return Received::Imported {
                head: v.head.clone(),
                outcome: Err(format!("rejected weights: {e}")),
            }
        }
    };
    let shapes = v.layer_shapes();
    let p = ParamsRef {
        shapes: &shapes,
        data: &v.data,
        layout,
    };
    let version = v.head.policy_version;
    let checked = || {
        v.check(&shapes)
            .map_err(|e| format!("rejected weights: {e}"))
    };
    let import = |agent: &mut Box<dyn OnPolicy + Send>| {
        agent
            .import_policy_view(p)
            .map_err(|e| format!("rejected weights v{version}: {e}"))
    };
    let outcome = if crate::nn::in_pool() {
        let (c, i) = rayon::join(checked, || import(agent));
        c.and(i)
    } else {
        checked().and_then(|()| import(agent))
    };
    *checking += t.elapsed();
    Received::Imported {
        head: v.head.clone(),
        outcome,
    }
}

/// The rows of the distinct states of `obs` (in first-visit order) that
/// acting left in the policy's cache, if it keeps such rows.
pub fn policy_rows(agent: &dyn OnPolicy, obs: &[usize]) -> Option<PolicyRows> {
    let row_len = agent.policy_row_len()?;
    let mut seen = vec![false; obs.iter().max().map_or(0, |&m| m + 1)];
    let states: Vec<usize> = obs
        .iter()
        .filter(|&&s| !std::mem::replace(&mut seen[s], true))
        .copied()
        .collect();
    let rows = agent.policy_rows(&states)?;
    Some(PolicyRows {
        row_len: row_len as u32,
        states: states.iter().map(|&s| s as u32).collect(),
        rows,
        ..Default::default()
    })
}

/// Checks the row of one state (which, by `version`, so that over a run
/// every position is checked) and takes the others (`len`: the agent's
/// row length).
pub fn take_rows(
    agent: &mut dyn OnPolicy,
    len: usize,
    r: &PolicyRows,
    version: u64,
) -> Result<usize, RowsError> {
    if r.row_len as usize != len {
        return Err(RowsError::Length {
            expected: len,
            got: r.row_len as usize,
        });
    }
    if r.states.is_empty() {
        return Ok(0);
    }
    let states: Vec<usize> = r.states.iter().map(|&s| s as usize).collect();
    let check = (version % states.len() as u64) as usize;
    agent.adopt_policy_rows(&states, &r.rows, check)
}
