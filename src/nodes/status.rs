//! A node's status on `/diagnostics`, typed: the one place that encodes it
//! to `diagnostic_msgs/DiagnosticStatus` and decodes it back. Nothing else
//! reads or writes a status key.
//!
//! On the wire every field is a key/value pair, readable with `ros2 topic
//! echo /diagnostics`: `run_id`, `namespace`, `node`, `kind`, `state`,
//! `incarnation`, `pid`, `published` and `dropped` (`topic=count;…`),
//! `final`, `lifecycle` (the ROS 2 managed-node state it stands for, as
//! `ros2 lifecycle get` names it), and the keys a node sets only when it has something to say
//! (`recorded_version`, `awaiting_eval`, `awaiting`, `paused`, and at its end where
//! its time went: `timed`, `timed_ms`, `timed_counts`).

use super::NodeKind;
use crate::msgs::{DiagnosticStatus, KeyValue};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A node's lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeState {
    Starting,
    Ready,
    Running,
    Finished,
    Failed,
}

impl NodeState {
    pub const ALL: [NodeState; 5] = [
        NodeState::Starting,
        NodeState::Ready,
        NodeState::Running,
        NodeState::Finished,
        NodeState::Failed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            NodeState::Starting => "starting",
            NodeState::Ready => "ready",
            NodeState::Running => "running",
            NodeState::Finished => "finished",
            NodeState::Failed => "failed",
        }
    }

    pub fn parse(s: &str) -> Option<NodeState> {
        NodeState::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// The ROS 2 managed-node lifecycle state of a node in this state (a
    /// `lifecycle_msgs/msg/State` id): starting is `configuring` (ports
    /// opened, subscribers awaited), ready `inactive`, running `active`,
    /// finished `inactive` again (its work done, it waits to be stopped),
    /// failed `errorprocessing`; a node that ends is `finalized`.
    pub fn lifecycle(self) -> u8 {
        use crate::msgs::lifecycle::state;
        match self {
            NodeState::Starting => state::CONFIGURING,
            NodeState::Ready | NodeState::Finished => state::INACTIVE,
            NodeState::Running => state::ACTIVE,
            NodeState::Failed => state::ERRORPROCESSING,
        }
    }

    /// Ready or later (and not failed).
    pub fn is_up(self) -> bool {
        matches!(
            self,
            NodeState::Ready | NodeState::Running | NodeState::Finished
        )
    }
}

/// What a node waits for from a peer and has not had (a latched message it
/// lost), so that the peer sends it again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Awaiting {
    /// The reward node's empowerment map.
    EmpowermentMap,
}

impl Awaiting {
    fn as_str(self) -> &'static str {
        match self {
            Awaiting::EmpowermentMap => "empowerment_map",
        }
    }
}

/// Messages per relative topic name (e.g. `transitions/raw`).
pub type Counts = BTreeMap<String, u64>;

/// Identity of one run on the wire.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunKey {
    pub run_id: String,
    pub namespace: String,
}

impl RunKey {
    /// Whether a status message belongs to this run (without decoding the
    /// rest of it: other runs' statuses may be of any shape).
    pub fn owns(&self, s: &DiagnosticStatus) -> bool {
        s.get(keys::RUN_ID) == Some(self.run_id.as_str())
            && s.get(keys::NAMESPACE) == Some(self.namespace.as_str())
    }
}

/// Where a node's time went, as numbers (a node sets it as it ends): the
/// units of work it did (the learner's updates, a worker's batches), the
/// milliseconds per unit of each part, and counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// What one unit is (`update`, `batch`) and how many there were.
    pub unit: String,
    pub units: u64,
    /// Milliseconds per unit, by part, in the order the node names them.
    pub ms: Vec<(String, f64)>,
    /// Counts, by name (e.g. the learner's `env_steps` and its training's
    /// wall time in `train_us`).
    pub counts: Counts,
}

impl Timings {
    /// `unit: a 0.101 ms, b 2.000 ms` in the parts' order.
    pub fn describe(&self) -> String {
        let parts: Vec<String> = self
            .ms
            .iter()
            .map(|(k, v)| format!("{k} {v:.3} ms"))
            .collect();
        format!("per {} ({}): {}", self.unit, self.units, parts.join(", "))
    }
}

/// What one node says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStatus {
    pub key: RunKey,
    pub node: String,
    pub kind: NodeKind,
    pub state: NodeState,
    /// Why it is in that state (a failure's reason); empty: nothing to add.
    pub reason: String,
    pub hostname: String,
    /// Pid and start time: a respawned node is a new incarnation.
    pub incarnation: String,
    pub pid: u32,
    /// Messages published per topic; `final_counts` once the node will
    /// publish no more data.
    pub published: Counts,
    pub final_counts: bool,
    /// Input dropped, per topic.
    pub dropped: Counts,
    /// The recorder: the newest evaluation point it has recorded (the
    /// weights marked for evaluation and their result).
    pub recorded_version: Option<u64>,
    /// The learner: the version whose evaluation it waits for (or waited
    /// for last), set before those weights go out.
    pub awaiting_eval: Option<u64>,
    pub awaiting: Option<Awaiting>,
    /// Paused by a lifecycle client (`deactivate`; an env worker): it
    /// acts on nothing until `activate`.
    pub paused: bool,
    /// Where its time went (set at its end; empty before).
    pub timings: Option<Timings>,
}

/// A status message that is not a node's status of the expected shape.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum StatusError {
    #[error("status key `{0}` is missing")]
    Missing(&'static str),
    #[error("status key `{key}` is `{value}`; expected {expected}")]
    Bad {
        key: &'static str,
        value: String,
        expected: &'static str,
    },
}

mod keys {
    pub const RUN_ID: &str = "run_id";
    pub const NAMESPACE: &str = "namespace";
    pub const NODE: &str = "node";
    pub const KIND: &str = "kind";
    pub const STATE: &str = "state";
    pub const LIFECYCLE: &str = "lifecycle";
    pub const INCARNATION: &str = "incarnation";
    pub const PID: &str = "pid";
    pub const PUBLISHED: &str = "published";
    pub const FINAL: &str = "final";
    pub const DROPPED: &str = "dropped";
    pub const RECORDED_VERSION: &str = "recorded_version";
    pub const AWAITING_EVAL: &str = "awaiting_eval";
    pub const AWAITING: &str = "awaiting";
    pub const PAUSED: &str = "paused";
    pub const TIMED: &str = "timed";
    pub const TIMED_MS: &str = "timed_ms";
    pub const TIMED_COUNTS: &str = "timed_counts";
}

impl RunStatus {
    /// A node's first status: `starting`, nothing published.
    pub fn starting(key: RunKey, node: &str, kind: NodeKind, incarnation: String) -> RunStatus {
        RunStatus {
            key,
            node: node.to_string(),
            kind,
            state: NodeState::Starting,
            reason: String::new(),
            hostname: String::new(),
            incarnation,
            pid: std::process::id(),
            published: Counts::new(),
            final_counts: false,
            dropped: Counts::new(),
            recorded_version: None,
            awaiting_eval: None,
            awaiting: None,
            paused: false,
            timings: None,
        }
    }

    /// The managed-node lifecycle state the node is in: its state's (see
    /// [`NodeState::lifecycle`]); while paused (or held by `lifecycle:
    /// managed`), `unconfigured` if starting and `inactive` if ready or
    /// running.
    pub fn lifecycle(&self) -> u8 {
        use crate::msgs::lifecycle::state;
        match (self.paused, self.state) {
            (true, NodeState::Starting) => state::UNCONFIGURED,
            (true, NodeState::Ready | NodeState::Running) => state::INACTIVE,
            (_, s) => s.lifecycle(),
        }
    }

    /// Input dropped on every topic.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }

    /// The state and its reason, as the status's message says them
    /// (`failed: phase x: …`).
    pub fn describe(&self) -> String {
        if self.reason.is_empty() {
            self.state.as_str().to_string()
        } else {
            format!("{}: {}", self.state.as_str(), self.reason)
        }
    }

    /// The message on the wire: `name` is `namespace/node`, `message` the
    /// state and its reason, and every field a key/value pair.
    pub fn to_msg(&self) -> DiagnosticStatus {
        let level = match self.state {
            NodeState::Failed => DiagnosticStatus::ERROR,
            _ => DiagnosticStatus::OK,
        };
        let message = self.describe();
        let kv = |k: &str, v: String| KeyValue {
            key: k.to_string(),
            value: v,
        };
        let mut values = vec![
            kv(keys::RUN_ID, self.key.run_id.clone()),
            kv(keys::NAMESPACE, self.key.namespace.clone()),
            kv(keys::NODE, self.node.clone()),
            kv(keys::KIND, self.kind.name().to_string()),
            kv(keys::STATE, self.state.as_str().to_string()),
            kv(
                keys::LIFECYCLE,
                crate::msgs::lifecycle::state::label(self.lifecycle()).into(),
            ),
            kv(keys::INCARNATION, self.incarnation.clone()),
            kv(keys::PID, self.pid.to_string()),
            kv(keys::PUBLISHED, format_counts(&self.published)),
            kv(keys::FINAL, self.final_counts.to_string()),
            kv(keys::DROPPED, format_counts(&self.dropped)),
        ];
        if let Some(v) = self.recorded_version {
            values.push(kv(keys::RECORDED_VERSION, v.to_string()));
        }
        if let Some(v) = self.awaiting_eval {
            values.push(kv(keys::AWAITING_EVAL, v.to_string()));
        }
        if let Some(a) = self.awaiting {
            values.push(kv(keys::AWAITING, a.as_str().to_string()));
        }
        if self.paused {
            values.push(kv(keys::PAUSED, "true".into()));
        }
        if let Some(t) = &self.timings {
            values.push(kv(keys::TIMED, format!("{}={}", t.unit, t.units)));
            let ms: Vec<String> = t.ms.iter().map(|(k, v)| format!("{k}={v}")).collect();
            values.push(kv(keys::TIMED_MS, ms.join(";")));
            values.push(kv(keys::TIMED_COUNTS, format_counts(&t.counts)));
        }
        DiagnosticStatus {
            level,
            name: format!("{}/{}", self.key.namespace.trim_end_matches('/'), self.node),
            message,
            hardware_id: self.hostname.clone(),
            values,
        }
    }

    /// Decodes a node's status; an error names the key that is missing or
    /// malformed.
    pub fn from_msg(s: &DiagnosticStatus) -> Result<RunStatus, StatusError> {
        let get = |k: &'static str| s.get(k).ok_or(StatusError::Missing(k));
        let bad = |key: &'static str, value: &str, expected: &'static str| StatusError::Bad {
            key,
            value: value.to_string(),
            expected,
        };
        let parse_u64 = |k: &'static str| -> Result<Option<u64>, StatusError> {
            s.get(k)
                .map(|v| v.parse().map_err(|_| bad(k, v, "an unsigned integer")))
                .transpose()
        };
        let kind = get(keys::KIND)?;
        let kind = NodeKind::parse(kind).ok_or_else(|| bad(keys::KIND, kind, "a node kind"))?;
        let state = get(keys::STATE)?;
        let state =
            NodeState::parse(state).ok_or_else(|| bad(keys::STATE, state, "a node state"))?;
        let pid = get(keys::PID)?;
        let awaiting = match s.get(keys::AWAITING) {
            None | Some("") => None,
            Some(v) if v == Awaiting::EmpowermentMap.as_str() => Some(Awaiting::EmpowermentMap),
            Some(v) => return Err(bad(keys::AWAITING, v, "`empowerment_map` or nothing")),
        };
        let final_counts = match get(keys::FINAL)? {
            "true" => true,
            "false" => false,
            v => return Err(bad(keys::FINAL, v, "true or false")),
        };
        let reason = s
            .message
            .strip_prefix(state.as_str())
            .map_or(s.message.as_str(), |r| r.strip_prefix(": ").unwrap_or(r));
        Ok(RunStatus {
            key: RunKey {
                run_id: get(keys::RUN_ID)?.to_string(),
                namespace: get(keys::NAMESPACE)?.to_string(),
            },
            node: get(keys::NODE)?.to_string(),
            kind,
            state,
            reason: reason.to_string(),
            hostname: s.hardware_id.clone(),
            incarnation: get(keys::INCARNATION)?.to_string(),
            pid: pid
                .parse()
                .map_err(|_| bad(keys::PID, pid, "a process id"))?,
            published: parse_counts(keys::PUBLISHED, get(keys::PUBLISHED)?)?,
            final_counts,
            dropped: parse_counts(keys::DROPPED, get(keys::DROPPED)?)?,
            recorded_version: parse_u64(keys::RECORDED_VERSION)?,
            awaiting_eval: parse_u64(keys::AWAITING_EVAL)?,
            awaiting,
            paused: match s.get(keys::PAUSED) {
                None | Some("false") => false,
                Some("true") => true,
                Some(v) => return Err(bad(keys::PAUSED, v, "true or false")),
            },
            timings: parse_timings(s)?,
        })
    }
}

/// The `timed*` keys, if the status has them.
fn parse_timings(s: &DiagnosticStatus) -> Result<Option<Timings>, StatusError> {
    let Some(timed) = s.get(keys::TIMED) else {
        return Ok(None);
    };
    let bad = |key: &'static str, value: &str, expected: &'static str| StatusError::Bad {
        key,
        value: value.to_string(),
        expected,
    };
    let (unit, units) = timed
        .split_once('=')
        .and_then(|(u, n)| Some((u.to_string(), n.parse().ok()?)))
        .ok_or_else(|| bad(keys::TIMED, timed, "unit=count"))?;
    let ms_text = s.get(keys::TIMED_MS).unwrap_or_default();
    let ms = ms_text
        .split(';')
        .filter(|kv| !kv.is_empty())
        .map(|kv| {
            kv.split_once('=')
                .and_then(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
                .ok_or_else(|| bad(keys::TIMED_MS, ms_text, "part=milliseconds pairs"))
        })
        .collect::<Result<_, _>>()?;
    Ok(Some(Timings {
        unit,
        units,
        ms,
        counts: parse_counts(
            keys::TIMED_COUNTS,
            s.get(keys::TIMED_COUNTS).unwrap_or_default(),
        )?,
    }))
}

/// `a=1;b=2` (empty: no topic).
fn parse_counts(key: &'static str, s: &str) -> Result<Counts, StatusError> {
    s.split(';')
        .filter(|kv| !kv.is_empty())
        .map(|kv| {
            let (k, v) = kv.split_once('=').ok_or_else(|| StatusError::Bad {
                key,
                value: s.to_string(),
                expected: "topic=count pairs separated by `;`",
            })?;
            let n = v.parse().map_err(|_| StatusError::Bad {
                key,
                value: s.to_string(),
                expected: "topic=count pairs separated by `;`",
            })?;
            Ok((k.to_string(), n))
        })
        .collect()
}

fn format_counts(m: &Counts) -> String {
    m.iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(";")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RunStatus {
        let mut s = RunStatus::starting(
            RunKey {
                run_id: "r1".into(),
                namespace: "/empower".into(),
            },
            "learner",
            NodeKind::Learner,
            "12-34".into(),
        );
        s.state = NodeState::Failed;
        s.reason = "phase x: weights diverged".into();
        s.hostname = "h".into();
        s.published = [("policy".to_string(), 7), ("stats".to_string(), 3)].into();
        s.dropped = [("eval".to_string(), 2)].into();
        s.final_counts = true;
        s.awaiting_eval = Some(5);
        s.recorded_version = Some(4);
        s.awaiting = Some(Awaiting::EmpowermentMap);
        s.paused = true;
        s.timings = Some(Timings {
            unit: "update".into(),
            units: 12,
            // Values that need every digit to come back the same.
            ms: vec![
                ("wait".to_string(), 0.1 + 0.2),
                ("update".to_string(), 1.0 / 3.0),
            ],
            counts: [("env_steps".to_string(), 98_304)].into(),
        });
        s
    }

    #[test]
    fn a_status_decodes_to_what_was_encoded() {
        let s = sample();
        let m = s.to_msg();
        assert_eq!(m.name, "/empower/learner");
        assert_eq!(m.message, "failed: phase x: weights diverged");
        assert_eq!(m.level, DiagnosticStatus::ERROR);
        assert_eq!(m.get("published"), Some("policy=7;stats=3"));
        assert_eq!(m.get("lifecycle"), Some("errorprocessing"));
        assert_eq!(RunStatus::from_msg(&m), Ok(s.clone()));
        let mut plain = s;
        plain.state = NodeState::Running;
        plain.reason.clear();
        plain.published.clear();
        plain.awaiting = None;
        plain.awaiting_eval = None;
        plain.timings = None;
        plain.paused = false;
        let m = plain.to_msg();
        assert_eq!(m.message, "running");
        assert_eq!(m.get("lifecycle"), Some("active"));
        assert_eq!(m.get("published"), Some(""));
        assert_eq!(m.get("awaiting_eval"), None);
        assert_eq!(RunStatus::from_msg(&m), Ok(plain));
    }

    /// rclcpp's states for each of ours: a managed node held on its way up
    /// is `unconfigured`, then `inactive`; a paused one `inactive`.
    #[test]
    fn each_state_is_a_managed_node_state() {
        use crate::msgs::lifecycle::state::*;
        let mut s = sample();
        for (node, paused, want) in [
            (NodeState::Starting, false, CONFIGURING),
            (NodeState::Starting, true, UNCONFIGURED),
            (NodeState::Ready, false, INACTIVE),
            (NodeState::Ready, true, INACTIVE),
            (NodeState::Running, false, ACTIVE),
            (NodeState::Running, true, INACTIVE),
            (NodeState::Finished, false, INACTIVE),
            (NodeState::Failed, true, ERRORPROCESSING),
        ] {
            (s.state, s.paused) = (node, paused);
            assert_eq!(
                label(s.lifecycle()),
                label(want),
                "{node:?} paused {paused}"
            );
            let m = s.to_msg();
            assert_eq!(m.get("lifecycle"), Some(label(want)));
            assert_eq!(RunStatus::from_msg(&m).map(|d| d.lifecycle()), Ok(want));
        }
    }

    #[test]
    fn a_malformed_status_names_its_key() {
        let m = sample().to_msg();
        let with = |key: &str, value: &str| {
            let mut m = m.clone();
            m.values.iter_mut().find(|kv| kv.key == key).unwrap().value = value.into();
            RunStatus::from_msg(&m).unwrap_err().to_string()
        };
        assert!(with("state", "sleeping").contains("`state` is `sleeping`"));
        assert!(with("published", "policy:7").contains("`published`"));
        assert!(with("awaiting_eval", "-1").contains("`awaiting_eval`"));
        assert!(with("final", "yes").contains("`final`"));
        assert!(with("timed_ms", "wait=fast").contains("`timed_ms`"));
        let mut gone = m.clone();
        gone.values.retain(|kv| kv.key != "kind");
        assert_eq!(
            RunStatus::from_msg(&gone),
            Err(StatusError::Missing("kind"))
        );
    }
}
