//! What must hold of a node's parameters before it starts, whoever starts
//! it (the launcher or `empower run`): a value that fails is refused with
//! its key and what was expected. What needs the map (a goal on a free
//! cell) and the whole launch (one `worker_id` per env node) the launcher
//! checks on top.

use super::{LifecycleMode, RunParams, TransportKind};
use crate::nodes::ros_names;
use crate::nodes::DONE;
use crate::rl::agent::Empowerment;

/// The key that fails and why.
type Bad = (String, String);

fn bad(key: &str, message: impl Into<String>) -> Result<(), Bad> {
    Err((key.to_string(), message.into()))
}

/// Every check, in the order a reader of the file meets the keys.
pub(super) fn run(r: &RunParams, node: &str) -> Result<(), Bad> {
    names(r, node)?;
    phases(r)?;
    values(r)?;
    Ok(())
}

/// Names ROS 2 tools would refuse, on every transport (a run's names are
/// the same on all three).
fn names(r: &RunParams, node: &str) -> Result<(), Bad> {
    ros_names::node_name(node).or_else(|m| bad("name", m))?;
    ros_names::namespace(&r.transport.namespace).or_else(|m| bad("transport.namespace", m))
}

/// Phases: at least one; names unique, not empty, not `done`; each starts
/// from `random` or an earlier phase, and runs at least one step.
fn phases(r: &RunParams) -> Result<(), Bad> {
    if r.phases.is_empty() {
        return bad("phases", "needs at least one phase");
    }
    for (i, p) in r.phases.iter().enumerate() {
        let key = |k: &str| format!("phases[{i}].{k}");
        if p.name == DONE {
            return bad(&key("name"), "`done` is reserved");
        }
        if r.phases[..i].iter().any(|q| q.name == p.name) {
            let m = format!(
                "`{}` names an earlier phase too (names must be unique)",
                p.name
            );
            return bad(&key("name"), m);
        }
        if p.name.is_empty() {
            return bad(&key("name"), "must not be empty");
        }
        if p.init != "random" && !r.phases[..i].iter().any(|q| q.name == p.init) {
            let m = format!("`{}` is neither `random` nor an earlier phase", p.init);
            return bad(&key("init"), m);
        }
        if p.steps == 0 {
            return bad(&key("steps"), "expected ≥ 1");
        }
    }
    Ok(())
}

/// Numbers in their ranges, and a lifecycle the transport can serve.
fn values(r: &RunParams) -> Result<(), Bad> {
    if !(0.0..=1.0).contains(&r.slip) {
        return bad(
            "slip",
            format!("expected a probability in [0, 1], got {}", r.slip),
        );
    }
    if !(r.lambda > 0.0 && r.lambda <= 1.0) {
        return bad(
            "lambda",
            format!("expected a value in (0, 1], got {}", r.lambda),
        );
    }
    if r.h == 0 {
        return bad("H", "expected a horizon ≥ 1");
    }
    if r.empowerment == Empowerment::Horizon(0) {
        return bad("empowerment", "expected `discounted` or a horizon ≥ 1");
    }
    if r.eval_every == 0 || r.eval_episodes == 0 {
        return bad("eval_every", "eval_every and eval_episodes must be ≥ 1");
    }
    if r.num_workers == 0 {
        return bad("num_workers", "must be ≥ 1");
    }
    let refused = r
        .algorithm
        .refuses(r.eval_policy, r.max_policy_lag, r.weights_precision);
    if let Some((key, why)) = refused {
        return bad(key, why);
    }
    if r.env.num_envs == 0 || r.env.episode_length == 0 {
        return bad("env", "num_envs and episode_length must be ≥ 1");
    }
    if r.lifecycle == LifecycleMode::Managed && r.transport.kind != TransportKind::Ros2 {
        let kind = format!("{:?}", r.transport.kind).to_lowercase();
        return bad(
            "lifecycle",
            format!("`managed` needs transport kind `ros2` (only ros2 serves the lifecycle services a manager drives; this run's is `{kind}`)"),
        );
    }
    Ok(())
}
