//! What one kind of node alone reads: a schema per node kind.
//!
//! Env, learner and recorder nodes each have keys of their own; reward
//! and evaluator nodes have none. A node takes the run's keys and its own
//! kind's. Another kind's key in a section that applies to every node
//! (`/**`, a pattern ending in a wildcard) is left to the nodes it is for,
//! as rclcpp ignores an override of a parameter its node does not declare;
//! in a section that names the node (its kind, its name, its full name,
//! a pattern ending in its name) or in `-p`, it is an error naming the
//! kind the key belongs to.

use super::{from_map, keys, ParamsError};
use crate::nodes::NodeKind;
use serde::{Deserialize, Serialize};

/// An env node's own keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvKeys {
    /// This worker's id (seeds and logs differ per worker).
    pub worker_id: u32,
    /// Send the policy rows computed while acting to the learner (local,
    /// iceoryx2; a saving, never a number).
    pub share_rows: bool,
}

impl Default for EnvKeys {
    fn default() -> Self {
        EnvKeys {
            worker_id: 0,
            share_rows: true,
        }
    }
}

/// A learner node's own keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerKeys {
    /// Checkpoint every this many updates (0 = never).
    pub checkpoint_every: u64,
    /// After the first batch of an update, wait at most this long for the
    /// other workers' batches, then train on what arrived.
    pub worker_timeout_ms: u64,
    /// A node of the run's graph that is silent (no status) or failed for
    /// this long fails the run (a launcher normally respawns or stops it
    /// sooner).
    pub peer_timeout_ms: u64,
    /// While it waits for an answer (batches, an evaluation, the nodes'
    /// end), send the weights (or `done`) it waits on again after this
    /// long, then at doubling gaps of at most 8 s: a lost message costs
    /// time, never the run.
    pub resend_ms: u64,
    /// After a worker's batch, wait at most this long for the policy rows
    /// the worker computed while acting (local, iceoryx2), then compute
    /// them here (0: never wait).
    pub rows_wait_ms: u64,
}

impl Default for LearnerKeys {
    fn default() -> Self {
        LearnerKeys {
            checkpoint_every: 100,
            worker_timeout_ms: 2000,
            peer_timeout_ms: 30_000,
            resend_ms: 1000,
            rows_wait_ms: 0,
        }
    }
}

/// A recorder node's own keys.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderKeys {
    /// Also record every n-th weights message (0 = only those an
    /// evaluation used).
    pub weights_every: u64,
    /// Bag file (default `<run_dir>/run.mcap`).
    pub bag: String,
    /// Start the next bag file (`run.<k>.mcap`) once the current one has
    /// this many bytes on disk, as rosbag2's `max_bag_size` (0 = never;
    /// checked as chunks are written, so a file may pass it by up to one
    /// chunk).
    pub max_bag_size: u64,
    /// Start the next bag file once the current one spans this many
    /// seconds, as rosbag2's `max_bag_duration` (0 = never).
    pub max_bag_duration: u64,
}

/// Every kind's own keys. A node's parameters fill in its own kind's
/// part; the others stay at their defaults, and no node reads them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeSpecific {
    pub env: EnvKeys,
    pub learner: LearnerKeys,
    pub recorder: RecorderKeys,
}

/// The keys nodes of `kind` alone take.
pub fn own_keys(kind: NodeKind) -> Vec<String> {
    match kind {
        NodeKind::Env => keys::<EnvKeys>(),
        NodeKind::Learner => keys::<LearnerKeys>(),
        NodeKind::Recorder => keys::<RecorderKeys>(),
        NodeKind::Reward | NodeKind::Evaluator => Vec::new(),
    }
}

/// The kind `key` belongs to when that is not `kind` (`None`: the key is
/// `kind`'s own, the run's, or no node's).
pub fn foreign_owner(kind: NodeKind, key: &str) -> Option<NodeKind> {
    NodeKind::ALL
        .into_iter()
        .filter(|k| *k != kind)
        .find(|k| own_keys(*k).iter().any(|o| o == key))
        .filter(|_| !own_keys(kind).iter().any(|o| o == key))
}

impl NodeSpecific {
    /// Nodes of `kind`'s own keys from `map` (only those keys).
    pub(super) fn parse(
        kind: NodeKind,
        map: serde_yaml_ng::Mapping,
        file: &str,
    ) -> Result<NodeSpecific, ParamsError> {
        let mut out = NodeSpecific::default();
        match kind {
            NodeKind::Env => out.env = from_map(map, file)?,
            NodeKind::Learner => out.learner = from_map(map, file)?,
            NodeKind::Recorder => out.recorder = from_map(map, file)?,
            NodeKind::Reward | NodeKind::Evaluator => {}
        }
        Ok(out)
    }

    /// Nodes of `kind`'s own keys as YAML (what `ros2 param list` shows
    /// besides the run's).
    pub fn to_value(&self, kind: NodeKind) -> Option<serde_yaml_ng::Value> {
        match kind {
            NodeKind::Env => serde_yaml_ng::to_value(&self.env).ok(),
            NodeKind::Learner => serde_yaml_ng::to_value(&self.learner).ok(),
            NodeKind::Recorder => serde_yaml_ng::to_value(&self.recorder).ok(),
            NodeKind::Reward | NodeKind::Evaluator => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_key_has_one_owner() {
        for a in NodeKind::ALL {
            for b in NodeKind::ALL.into_iter().filter(|b| *b != a) {
                for k in own_keys(a) {
                    assert!(!own_keys(b).contains(&k), "{k} is {a:?}'s and {b:?}'s");
                    assert_eq!(foreign_owner(b, &k), Some(a));
                }
            }
            for k in own_keys(a) {
                assert_eq!(foreign_owner(a, &k), None);
            }
        }
        assert_eq!(foreign_owner(NodeKind::Env, "seed"), None);
        assert_eq!(own_keys(NodeKind::Recorder).len(), 4);
    }
}
