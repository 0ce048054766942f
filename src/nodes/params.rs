//! Node parameters in ROS 2 params-file form:
//!
//! ```yaml
//! /**:                 # every node
//!   ros__parameters: {run_id: quickstart, map: four_rooms, ...}
//! env:                 # nodes of this kind (or a node's own name)
//!   ros__parameters: {num_workers: 2}
//! ```
//!
//! Sections are read as rcl reads them (nested namespaces, wildcards, the
//! fully qualified name; see [`super::sections`]) and merged `/**`, other
//! wildcards, kind, name, full name (the last wins). Unknown keys are
//! errors naming the key, the file and the valid keys.

use crate::rl::agent::{Algorithm, Configs, Empowerment, PhaseReward};
use crate::rl::seeds::Seeds;

use super::NodeKind;
use crate::gridworld::rewards::RewardNormalisation;
use crate::rl::actor_critic::ActorCriticConfig;
use crate::rl::dqn::DqnConfig;
use crate::rl::env::EnvConfig;
use crate::rl::eval::EvalPolicy;
use crate::rl::ppo::PpoConfig;
use crate::rl::reinforce::ReinforceConfig;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: node {node}: unknown key `{key}`; valid keys: {valid}")]
    UnknownKey {
        file: String,
        node: String,
        key: String,
        valid: String,
    },
    #[error("{file}: node {node}: {key}: {message}")]
    Invalid {
        file: String,
        node: String,
        key: String,
        message: String,
    },
}

/// How the nodes of a run talk (the launch file's `transport:`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransportParams {
    /// `local` (threads of one process), `iceoryx2` (processes, shared
    /// memory; the default) or `ros2` (DDS).
    pub kind: TransportKind,
    /// Topic namespace, so two runs can share a domain.
    pub namespace: String,
    /// DDS domain id (ros2). Unset: `ROS_DOMAIN_ID`, else 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub domain_id: Option<u16>,
    /// Restrict DDS to 127.0.0.1 (ros2). Unset: ROS 2's environment
    /// (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST|SUBNET`, or
    /// `ROS_LOCALHOST_ONLY=1`), else on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localhost_only: Option<bool>,
}

impl Default for TransportParams {
    fn default() -> Self {
        TransportParams {
            kind: TransportKind::Iceoryx2,
            namespace: "/empower".into(),
            domain_id: None,
            localhost_only: None,
        }
    }
}

/// DDS settings after ROS 2's environment filled in what a file left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DdsSettings {
    pub domain_id: u16,
    pub localhost_only: bool,
}

impl TransportParams {
    /// Precedence: the file, then ROS 2's environment variables, then the
    /// defaults (domain 0, loopback only). An environment this DDS cannot
    /// honour is an error naming the variable.
    pub fn dds(&self) -> Result<DdsSettings, String> {
        let env = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let domain_id = match (self.domain_id, env("ROS_DOMAIN_ID")) {
            (Some(d), _) => d,
            (None, Some(v)) => v
                .parse()
                .map_err(|_| format!("ROS_DOMAIN_ID={v:?}: expected a domain id (0-232)"))?,
            (None, None) => 0,
        };
        if domain_id > 232 {
            return Err(format!("domain_id {domain_id}: expected 0-232"));
        }
        if env("ROS_STATIC_PEERS").is_some() && self.localhost_only.is_none() {
            return Err(
                "ROS_STATIC_PEERS is set, but RustDDS (the ros2 transport's DDS) has no static peers; \
                 unset it, or set transport.localhost_only in the launch file"
                    .into(),
            );
        }
        let localhost_only = match self.localhost_only {
            Some(l) => l,
            None => match env("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref() {
                Some("LOCALHOST") => true,
                Some("SUBNET") => false,
                Some("OFF") => {
                    return Err("ROS_AUTOMATIC_DISCOVERY_RANGE=OFF: discovery only through \
                                static peers, which RustDDS does not have"
                        .into())
                }
                Some(other) => {
                    return Err(format!(
                        "ROS_AUTOMATIC_DISCOVERY_RANGE={other:?}: expected LOCALHOST, SUBNET or OFF"
                    ))
                }
                None => !matches!(env("ROS_LOCALHOST_ONLY").as_deref(), Some("0")),
            },
        };
        Ok(DdsSettings {
            domain_id,
            localhost_only,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TransportKind {
    Local,
    Iceoryx2,
    Ros2,
}

/// One training phase of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Phase {
    /// Label in messages, tables and plots (the `phase` field of every
    /// message); `done` is reserved for the end of the run.
    pub name: String,
    /// Environment steps of this phase.
    pub steps: u64,
    /// Initial weights: `random`, or the final weights of a named phase.
    pub init: String,
    /// What the phase trains and is evaluated on: `intrinsic` (the
    /// empowerment map) or `goal`. Left out: `intrinsic` for a phase named
    /// `pretrain`, `goal` for every other.
    pub reward: PhaseReward,
}

/// What a message's `phase` field names, resolved against the run's
/// phases (see [`RunParams::wire_phase`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WirePhase<'a> {
    /// One of the run's `phases`.
    Train(&'a Phase),
    /// The learner's end-of-run announcement ([`super::DONE`]).
    Done,
}

fn random() -> String {
    "random".into()
}

/// A phase's reward when the file leaves it out.
fn default_reward(name: &str) -> PhaseReward {
    if name == "pretrain" {
        PhaseReward::Intrinsic
    } else {
        PhaseReward::Goal
    }
}

/// One phase as a list entry of the file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PhaseEntry {
    name: String,
    steps: u64,
    #[serde(default = "random")]
    init: String,
    #[serde(default)]
    reward: Option<PhaseReward>,
}

/// Phases as parallel arrays (the form rcl can load).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PhaseColumns {
    name: Vec<String>,
    steps: Vec<u64>,
    #[serde(default)]
    init: Vec<String>,
    #[serde(default)]
    reward: Vec<PhaseReward>,
}

fn phases_either<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<Phase>, D::Error> {
    use serde::de::Error;
    let v = serde_yaml_ng::Value::deserialize(d)?;
    if v.is_sequence() {
        let list: Vec<PhaseEntry> = serde_yaml_ng::from_value(v).map_err(D::Error::custom)?;
        return Ok(list
            .into_iter()
            .map(|e| Phase {
                reward: e.reward.unwrap_or_else(|| default_reward(&e.name)),
                name: e.name,
                steps: e.steps,
                init: e.init,
            })
            .collect());
    }
    let c: PhaseColumns = serde_yaml_ng::from_value(v).map_err(|e| {
        D::Error::custom(format!(
            "expected a list of {{name, steps, init, reward}} or parallel arrays {{name, steps, init, reward}}: {e}"
        ))
    })?;
    let n = c.name.len();
    let optional = |len: usize| len == 0 || len == n;
    if c.steps.len() != n || !optional(c.init.len()) || !optional(c.reward.len()) {
        return Err(D::Error::custom(format!(
            "phases: name has {n} entries, steps {}, init {}, reward {}: the arrays must be equally long (init and reward may be left out)",
            c.steps.len(),
            c.init.len(),
            c.reward.len()
        )));
    }
    Ok((0..n)
        .map(|i| Phase {
            name: c.name[i].clone(),
            steps: c.steps[i],
            init: c.init.get(i).cloned().unwrap_or_else(random),
            reward: c
                .reward
                .get(i)
                .copied()
                .unwrap_or_else(|| default_reward(&c.name[i])),
        })
        .collect())
}

/// `phases` in the form rcl can load: a list of sections becomes parallel
/// arrays (`init` and `reward` filled in). Other values are left as they
/// are.
pub fn phases_as_columns(params: &mut serde_yaml_ng::Mapping) {
    use serde_yaml_ng::Value;
    let Some(Value::Sequence(list)) = params.get("phases") else {
        return;
    };
    if !list.iter().all(Value::is_mapping) {
        return;
    }
    let col = |k: &str, default: Option<Value>| -> Value {
        Value::Sequence(
            list.iter()
                .map(|p| {
                    p.get(k)
                        .cloned()
                        .or_else(|| default.clone())
                        .unwrap_or(Value::Null)
                })
                .collect(),
        )
    };
    let mut m = serde_yaml_ng::Mapping::new();
    m.insert("name".into(), col("name", None));
    m.insert("steps".into(), col("steps", None));
    m.insert("init".into(), col("init", Some(random().into())));
    let reward = list
        .iter()
        .map(|p| {
            p.get("reward").cloned().unwrap_or_else(|| {
                let name = p.get("name").and_then(Value::as_str).unwrap_or_default();
                serde_yaml_ng::to_value(default_reward(name)).unwrap_or(Value::Null)
            })
        })
        .collect();
    m.insert("reward".into(), Value::Sequence(reward));
    params.insert("phases".into(), Value::Mapping(m));
}

impl RunParams {
    /// What a received message's `phase` names: one of the run's phases,
    /// the end of the run, or (`None`) nothing this run knows, which a
    /// node drops.
    pub fn wire_phase(&self, name: &str) -> Option<WirePhase<'_>> {
        if name == super::DONE {
            return Some(WirePhase::Done);
        }
        self.phases
            .iter()
            .find(|p| p.name == name)
            .map(WirePhase::Train)
    }

    /// The seeds of `run.seed`.
    pub fn seeds(&self) -> Seeds {
        Seeds::new(self.seed)
    }

    /// The algorithms' settings, for the agent factory.
    pub fn configs(&self) -> Configs<'_> {
        Configs {
            reinforce: &self.reinforce,
            actor_critic: &self.actor_critic,
            ppo: &self.ppo,
            dqn: &self.dqn,
        }
    }
}

/// What every node of a run shares (the `/**` section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunParams {
    /// Identifies the run in every message header.
    pub run_id: String,
    /// Folder for logs, checkpoints and the bag (the launcher sets it).
    pub run_dir: String,
    pub transport: TransportParams,
    /// Map name or file.
    pub map: String,
    pub slip: f64,
    pub algorithm: Algorithm,
    /// Fine-tuning goal [row, col].
    pub goal: [usize; 2],
    /// Pre-training reward: `discounted` or a horizon.
    pub empowerment: Empowerment,
    /// Discounted-empowerment λ and H.
    pub lambda: f64,
    #[serde(rename = "H")]
    pub h: usize,
    /// The phases in order: a list of `{name, steps, init, reward}`, or
    /// (the form rcl can load) parallel arrays `{name: [...], steps: [...],
    /// init: [...], reward: [...]}` (`init` optional: `random`; `reward`
    /// optional, see [`Phase::reward`]).
    #[serde(deserialize_with = "phases_either")]
    pub phases: Vec<Phase>,
    /// Seed of the learner (workers add their id).
    pub seed: u64,
    /// Env copies per worker, episode length, start cell.
    pub env: EnvConfig,
    /// Number of env worker processes the learner expects per update.
    pub num_workers: usize,
    pub eval_every: u64,
    pub eval_episodes: usize,
    /// Evaluation actions: `greedy` or `sample`.
    pub eval_policy: EvalPolicy,
    /// Intrinsic reward from E: `max` (E / max E) or `minmax`.
    pub reward_normalisation: RewardNormalisation,
    /// The run's nodes by name (the launcher fills it in): who must be
    /// ready before step 0, who may publish on which topic, who must
    /// finish before the run ends. Empty: nodes of any name are accepted
    /// and the learner waits for one reward, one evaluator and
    /// `num_workers` env nodes.
    pub nodes: BTreeMap<String, NodeKind>,
    /// Started by a launcher: after finishing, a node waits to be stopped
    /// (so the launcher reads everything first) instead of exiting when
    /// the learner finished.
    pub supervised: bool,
    pub reinforce: ReinforceConfig,
    pub actor_critic: ActorCriticConfig,
    pub ppo: PpoConfig,
    pub dqn: DqnConfig,
}

impl Default for RunParams {
    fn default() -> Self {
        RunParams {
            run_id: "run".into(),
            run_dir: "runs/run".into(),
            transport: TransportParams::default(),
            map: "four_rooms".into(),
            slip: 0.0,
            algorithm: Algorithm::Reinforce,
            goal: [1, 1],
            empowerment: Empowerment::Discounted,
            lambda: 0.95,
            h: 32,
            phases: vec![
                Phase {
                    name: "pretrain".into(),
                    steps: 1_000_000,
                    init: random(),
                    reward: PhaseReward::Intrinsic,
                },
                Phase {
                    name: "finetune".into(),
                    steps: 400_000,
                    init: "pretrain".into(),
                    reward: PhaseReward::Goal,
                },
                Phase {
                    name: "scratch".into(),
                    steps: 400_000,
                    init: random(),
                    reward: PhaseReward::Goal,
                },
            ],
            seed: 0,
            env: EnvConfig::default(),
            num_workers: 1,
            eval_every: 25_000,
            eval_episodes: 5,
            eval_policy: EvalPolicy::Greedy,
            reward_normalisation: RewardNormalisation::Max,
            nodes: BTreeMap::new(),
            supervised: false,
            reinforce: ReinforceConfig::default(),
            actor_critic: ActorCriticConfig::default(),
            ppo: PpoConfig::default(),
            dqn: DqnConfig::default(),
        }
    }
}

/// Per-kind settings (each kind's own section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeSpecific {
    /// env: this worker's id (seeds and logs differ per worker).
    pub worker_id: u32,
    /// learner: checkpoint every this many updates (0 = never).
    pub checkpoint_every: u64,
    /// learner: after the first batch of an update, wait at most this long
    /// for the other workers' batches, then train on what arrived.
    pub worker_timeout_ms: u64,
    /// learner: a node of the run's graph that is silent (no status) or
    /// failed for this long fails the run (a launcher normally respawns or
    /// stops it sooner).
    pub peer_timeout_ms: u64,
    /// learner: while it waits for an answer (batches, an evaluation, the
    /// nodes' end), send the weights (or `done`) it waits on again after
    /// this long, then at doubling gaps of at most 8 s: a lost message
    /// costs time, never the run.
    pub resend_ms: u64,
    /// learner: after a worker's batch, wait at most this long for the
    /// policy rows the worker computed while acting (local, iceoryx2),
    /// then compute them here (0: never wait).
    pub rows_wait_ms: u64,
    /// env: send the policy rows computed while acting to the learner
    /// (local, iceoryx2; a saving, never a number).
    pub share_rows: bool,
    /// recorder: also record every n-th weights message (0 = only those an
    /// evaluation used).
    pub weights_every: u64,
    /// recorder: bag file (default `<run_dir>/run.mcap`).
    pub bag: String,
    /// recorder: start the next bag file (`run.<k>.mcap`) once the current
    /// one has this many bytes on disk, as rosbag2's `max_bag_size`
    /// (0 = never; checked as chunks are written, so a file may pass it by
    /// up to one chunk).
    pub max_bag_size: u64,
    /// recorder: start the next bag file once the current one spans this
    /// many seconds, as rosbag2's `max_bag_duration` (0 = never).
    pub max_bag_duration: u64,
}

impl Default for NodeSpecific {
    fn default() -> Self {
        NodeSpecific {
            worker_id: 0,
            checkpoint_every: 100,
            worker_timeout_ms: 2000,
            peer_timeout_ms: 30_000,
            resend_ms: 1000,
            rows_wait_ms: 0,
            share_rows: true,
            weights_every: 0,
            bag: String::new(),
            max_bag_size: 0,
            max_bag_duration: 0,
        }
    }
}

/// Everything a node reads.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    pub run: RunParams,
    pub node: NodeSpecific,
}

fn keys<T: Serialize + Default>() -> Vec<String> {
    match serde_yaml_ng::to_value(T::default()) {
        Ok(serde_yaml_ng::Value::Mapping(m)) => m
            .keys()
            .filter_map(|k| k.as_str().map(str::to_string))
            .collect(),
        _ => Vec::new(),
    }
}

fn from_map<T: DeserializeOwned>(m: serde_yaml_ng::Mapping, file: &str) -> Result<T, ParamsError> {
    serde_yaml_ng::from_value(serde_yaml_ng::Value::Mapping(m)).map_err(|e| ParamsError::Parse {
        file: file.to_string(),
        message: e.to_string(),
    })
}

impl NodeParams {
    pub fn load(path: &Path, kind: &str, name: &str) -> Result<NodeParams, ParamsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ParamsError::Parse {
            file: file.clone(),
            message: e.to_string(),
        })?;
        NodeParams::parse(&text, &file, kind, name)
    }

    /// Merges the sections for node `name` of kind `kind` and validates.
    pub fn parse(
        text: &str,
        file: &str,
        kind: &str,
        name: &str,
    ) -> Result<NodeParams, ParamsError> {
        let merged = Self::sections(text, file, kind, name)??;
        Self::from_merged(merged, file, name)
    }

    /// Several params files (later ones win key by key), then `-p
    /// name:=value` overrides (dotted names reach into sections: `env.
    /// num_envs:=8`, `phases.steps:=[10, 20]`; values are YAML), as
    /// `--ros-args` gives them.
    pub fn load_all(
        files: &[std::path::PathBuf],
        overrides: &[(String, String)],
        kind: &str,
        name: &str,
    ) -> Result<NodeParams, ParamsError> {
        let mut merged = serde_yaml_ng::Mapping::new();
        let mut origin = Vec::new();
        // A file with no section for the node is fine (a shared file), as
        // long as one has.
        let mut none_applies = None;
        for f in files {
            let file = f.display().to_string();
            let text = std::fs::read_to_string(f).map_err(|e| ParamsError::Parse {
                file: file.clone(),
                message: e.to_string(),
            })?;
            let mut m = match Self::sections(&text, &file, kind, name)? {
                Ok(m) => m,
                Err(e) => {
                    none_applies.get_or_insert(e);
                    continue;
                }
            };
            // Both forms of phases merge key by key as the arrays.
            phases_as_columns(&mut m);
            super::sections::deep_merge(&mut merged, m);
            origin.push(file);
        }
        if origin.is_empty() {
            if let Some(e) = none_applies {
                return Err(e);
            }
        }
        for (k, v) in overrides {
            let value: serde_yaml_ng::Value =
                serde_yaml_ng::from_str(v).map_err(|e| ParamsError::Parse {
                    file: "--ros-args".into(),
                    message: format!("-p {k}:={v}: {e}"),
                })?;
            let mut at = &mut merged;
            let parts: Vec<&str> = k.split('.').collect();
            for part in &parts[..parts.len() - 1] {
                let slot = at
                    .entry((*part).into())
                    .or_insert_with(|| serde_yaml_ng::Value::Mapping(Default::default()));
                if !slot.is_mapping() {
                    *slot = serde_yaml_ng::Value::Mapping(Default::default());
                }
                at = slot.as_mapping_mut().expect("made a mapping");
            }
            at.insert(parts[parts.len() - 1].into(), value);
            origin.push(format!("-p {k}"));
        }
        Self::from_merged(merged, &origin.join(" + "), name)
    }

    /// The `ros__parameters` of every section of `text` that applies to
    /// the node, merged; the inner error if none applies.
    fn sections(
        text: &str,
        file: &str,
        kind: &str,
        name: &str,
    ) -> Result<Result<serde_yaml_ng::Mapping, ParamsError>, ParamsError> {
        let parse_err = |message: String| ParamsError::Parse {
            file: file.to_string(),
            message,
        };
        let doc: serde_yaml_ng::Value =
            serde_yaml_ng::from_str(text).map_err(|e| parse_err(e.to_string()))?;
        let sections = super::sections::node_sections(&doc).map_err(parse_err)?;
        // The node's full name needs its namespace, which the sections
        // that do not depend on it may set.
        let (first, _) = super::sections::merge(&sections, kind, name, "");
        // Else the namespace of a section keyed `<namespace>/<name>`.
        let suffix = format!("/{name}");
        let ns = first
            .get("transport")
            .and_then(|t| t.get("namespace"))
            .and_then(|n| n.as_str())
            .map(str::to_string)
            .or_else(|| {
                sections.iter().find_map(|(p, _)| {
                    let ns = p.strip_suffix(&suffix)?;
                    (p.starts_with('/') && !ns.contains('*'))
                        .then(|| if ns.is_empty() { "/" } else { ns }.to_string())
                })
            })
            .unwrap_or_else(|| TransportParams::default().namespace);
        let fqn = super::sections::fqn(&ns, name);
        let (merged, any) = super::sections::merge(&sections, kind, name, &fqn);
        if !any {
            let patterns: Vec<&str> = sections.iter().map(|(p, _)| p.as_str()).collect();
            return Ok(Err(parse_err(format!(
                "no section applies to node {name} (kind {kind}, {fqn}); sections: {}",
                patterns.join(", ")
            ))));
        }
        Ok(Ok(merged))
    }

    fn from_merged(
        merged: serde_yaml_ng::Mapping,
        file: &str,
        name: &str,
    ) -> Result<NodeParams, ParamsError> {
        let run_keys = keys::<RunParams>();
        let node_keys = keys::<NodeSpecific>();
        let (mut run_map, mut node_map) =
            (serde_yaml_ng::Mapping::new(), serde_yaml_ng::Mapping::new());
        for (k, v) in merged {
            let ks = k.as_str().unwrap_or_default().to_string();
            if run_keys.contains(&ks) {
                run_map.insert(k, v);
            } else if node_keys.contains(&ks) {
                node_map.insert(k, v);
            } else {
                let mut valid: Vec<String> = run_keys.iter().chain(&node_keys).cloned().collect();
                valid.sort();
                return Err(ParamsError::UnknownKey {
                    file: file.to_string(),
                    node: name.to_string(),
                    key: ks,
                    valid: valid.join(", "),
                });
            }
        }
        let p = NodeParams {
            run: from_map(run_map, file)?,
            node: from_map(node_map, file)?,
        };
        p.validate(file, name)?;
        Ok(p)
    }

    fn validate(&self, file: &str, node: &str) -> Result<(), ParamsError> {
        let bad = |key: &str, message: String| {
            Err(ParamsError::Invalid {
                file: file.to_string(),
                node: node.to_string(),
                key: key.to_string(),
                message,
            })
        };
        let r = &self.run;
        if r.phases.is_empty() {
            return bad("phases", "needs at least one phase".into());
        }
        for (i, p) in r.phases.iter().enumerate() {
            if p.name == super::DONE {
                return bad(&format!("phases[{i}].name"), "`done` is reserved".into());
            }
            if r.phases[..i].iter().any(|q| q.name == p.name) {
                return bad(
                    &format!("phases[{i}].name"),
                    format!(
                        "`{}` names an earlier phase too (names must be unique)",
                        p.name
                    ),
                );
            }
            if p.name.is_empty() {
                return bad(&format!("phases[{i}].name"), "must not be empty".into());
            }
            if p.init != "random" && !r.phases[..i].iter().any(|q| q.name == p.init) {
                return bad(
                    &format!("phases[{i}].init"),
                    format!("`{}` is neither `random` nor an earlier phase", p.init),
                );
            }
        }
        if r.num_workers == 0 {
            return bad("num_workers", "must be ≥ 1".into());
        }
        if r.env.num_envs == 0 || r.env.episode_length == 0 {
            return bad("env", "num_envs and episode_length must be ≥ 1".into());
        }
        Ok(())
    }
}

/// A node's parameters as ROS 2 parameters (what `ros2 param list/get`
/// shows): the run's and the node's settings, nested sections as dotted
/// names (`env.num_envs`), lists as arrays, and the phases as the parallel
/// arrays rcl can represent (`phases.name`, `phases.steps`,
/// `phases.init`, as [`phases_as_columns`] writes them). Unset values are
/// left out.
pub fn ros_parameters(p: &NodeParams) -> Vec<crate::msgs::parameters::Parameter> {
    let mut out = Vec::new();
    for mut v in [
        serde_yaml_ng::to_value(&p.run),
        serde_yaml_ng::to_value(&p.node),
    ]
    .into_iter()
    .flatten()
    {
        if let Some(m) = v.as_mapping_mut() {
            phases_as_columns(m);
        }
        flatten_into("", &v, &mut out);
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out.dedup_by(|a, b| a.name == b.name);
    out
}

fn flatten_into(
    prefix: &str,
    v: &serde_yaml_ng::Value,
    out: &mut Vec<crate::msgs::parameters::Parameter>,
) {
    use crate::msgs::parameters::{kind, Parameter, ParameterValue};
    use serde_yaml_ng::Value as Y;
    let name = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    let scalar = |v: &Y| -> Option<ParameterValue> {
        let mut p = ParameterValue::default();
        match v {
            Y::Bool(b) => (p.kind, p.bool_value) = (kind::BOOL, *b),
            Y::Number(n) if n.is_i64() || n.is_u64() => {
                (p.kind, p.integer_value) = (kind::INTEGER, n.as_i64().unwrap_or(i64::MAX))
            }
            Y::Number(n) => (p.kind, p.double_value) = (kind::DOUBLE, n.as_f64()?),
            Y::String(s) => (p.kind, p.string_value) = (kind::STRING, s.clone()),
            _ => return None,
        }
        Some(p)
    };
    match v {
        Y::Mapping(m) => {
            for (k, v) in m {
                if let Some(k) = k.as_str() {
                    flatten_into(&name(k), v, out);
                }
            }
        }
        Y::Sequence(items) => {
            let vals: Vec<Option<ParameterValue>> = items.iter().map(scalar).collect();
            let kinds: std::collections::BTreeSet<u8> =
                vals.iter().flatten().map(|p| p.kind).collect();
            let mut p = ParameterValue::default();
            let get = |i: usize| vals[i].clone().unwrap_or_default();
            match kinds.iter().copied().collect::<Vec<_>>().as_slice() {
                [kind::BOOL] => {
                    p.kind = kind::BOOL_ARRAY;
                    p.bool_array_value = (0..vals.len()).map(|i| get(i).bool_value).collect();
                }
                [kind::INTEGER] => {
                    p.kind = kind::INTEGER_ARRAY;
                    p.integer_array_value = (0..vals.len()).map(|i| get(i).integer_value).collect();
                }
                [kind::DOUBLE] | [kind::INTEGER, kind::DOUBLE] => {
                    p.kind = kind::DOUBLE_ARRAY;
                    p.double_array_value = (0..vals.len())
                        .map(|i| {
                            let v = get(i);
                            if v.kind == kind::INTEGER {
                                v.integer_value as f64
                            } else {
                                v.double_value
                            }
                        })
                        .collect();
                }
                // Strings, mixed lists and the empty list: as strings.
                _ => {
                    p.kind = kind::STRING_ARRAY;
                    p.string_array_value = items
                        .iter()
                        .map(|i| match i {
                            Y::String(s) => s.clone(),
                            Y::Null => String::new(),
                            other => serde_yaml_ng::to_string(other)
                                .unwrap_or_default()
                                .trim()
                                .to_string(),
                        })
                        .collect();
                }
            }
            out.push(Parameter {
                name: prefix.to_string(),
                value: p,
            });
        }
        other => {
            if let Some(value) = scalar(other) {
                out.push(Parameter {
                    name: prefix.to_string(),
                    value,
                });
            }
        }
    }
}

#[cfg(test)]
mod ros_parameter_tests {
    use super::*;
    use crate::msgs::parameters::kind;

    #[test]
    fn sections_become_dotted_names_and_lists_of_sections_parallel_arrays() {
        let text = "/**:\n  ros__parameters:\n    map: four_rooms\n    goal: [2, 3]\n    lambda: 0.9\n    phases:\n      - {name: pretrain, steps: 10}\n      - {name: finetune, steps: 20, init: pretrain}\n    env: {num_envs: 4}\n";
        let p = NodeParams::parse(text, "t.yaml", "learner", "learner").unwrap();
        let ps = ros_parameters(&p);
        let get = |n: &str| {
            ps.iter()
                .find(|q| q.name == n)
                .unwrap_or_else(|| panic!("{n} missing"))
                .value
                .clone()
        };
        assert_eq!(get("map").string_value, "four_rooms");
        let goal = get("goal");
        assert_eq!(
            (goal.kind, goal.integer_array_value),
            (kind::INTEGER_ARRAY, vec![2, 3])
        );
        assert_eq!(
            (get("lambda").kind, get("lambda").double_value),
            (kind::DOUBLE, 0.9)
        );
        assert_eq!(get("env.num_envs").integer_value, 4);
        assert_eq!(
            get("phases.name").string_array_value,
            vec!["pretrain", "finetune"]
        );
        assert_eq!(get("phases.steps").integer_array_value, vec![10, 20]);
        // Defaults filled in, as the node uses them.
        assert_eq!(
            get("phases.init").string_array_value,
            vec!["random", "pretrain"]
        );
        assert_eq!(
            get("phases.reward").string_array_value,
            vec!["intrinsic", "goal"]
        );
        assert_eq!(get("checkpoint_every").kind, kind::INTEGER);
        // Sorted, each name once.
        assert!(ps.windows(2).all(|w| w[0].name < w[1].name));
    }

    /// A phase's reward: given in either form, else `intrinsic` for
    /// `pretrain` only; a message's phase resolves to the run's phase, the
    /// end, or nothing.
    #[test]
    fn phase_rewards_and_wire_phases() {
        let parse = |phases: &str| {
            let text = format!("/**:\n  ros__parameters:\n    phases: {phases}\n");
            NodeParams::parse(&text, "t.yaml", "learner", "learner").map(|p| p.run.phases)
        };
        let rewards = |phases: &str| -> Vec<PhaseReward> {
            parse(phases).unwrap().iter().map(|p| p.reward).collect()
        };
        use PhaseReward::{Goal, Intrinsic};
        assert_eq!(
            rewards("[{name: pretrain, steps: 1}, {name: warmup, steps: 1}]"),
            [Intrinsic, Goal]
        );
        assert_eq!(
            rewards("[{name: warmup, steps: 1, reward: intrinsic}, {name: pretrain, steps: 1, reward: goal}]"),
            [Intrinsic, Goal]
        );
        assert_eq!(
            rewards("{name: [a, pretrain], steps: [1, 1]}"),
            [Goal, Intrinsic]
        );
        assert_eq!(
            rewards("{name: [a, b], steps: [1, 1], reward: [intrinsic, goal]}"),
            [Intrinsic, Goal]
        );
        let e = parse("{name: [a, b], steps: [1, 1], reward: [goal]}").unwrap_err();
        assert!(e.to_string().contains("reward 1"), "{e}");
        let e = parse("[{name: a, steps: 1, reward: maybe}]").unwrap_err();
        assert!(e.to_string().contains("intrinsic"), "{e}");
        // The rcl form of a list round-trips, rewards included.
        let mut m: serde_yaml_ng::Mapping = serde_yaml_ng::from_str(
            "phases: [{name: warmup, steps: 1, reward: intrinsic}, {name: b, steps: 2}]",
        )
        .unwrap();
        phases_as_columns(&mut m);
        let cols = &m["phases"];
        assert!(cols["name"].is_sequence(), "{cols:?}");
        let back = phases_either(cols.clone()).unwrap();
        let back: Vec<PhaseReward> = back.iter().map(|p| p.reward).collect();
        assert_eq!(back, [Intrinsic, Goal], "{cols:?}");

        let run = RunParams::default();
        assert_eq!(run.wire_phase(super::super::DONE), Some(WirePhase::Done));
        assert_eq!(
            run.wire_phase("finetune"),
            Some(WirePhase::Train(&run.phases[1]))
        );
        assert_eq!(run.wire_phase("Finetune"), None);
        assert_eq!(run.wire_phase(""), None);
    }
}
