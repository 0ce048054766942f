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

mod kinds;
mod phases;
mod ros;
mod transport;
mod validate;

pub use kinds::{foreign_owner, own_keys, EnvKeys, LearnerKeys, NodeSpecific, RecorderKeys};
pub use phases::{phases_as_columns, Phase, WirePhase};
use phases::{phases_either, random};
pub use ros::ros_parameters;
pub use transport::{DdsSettings, TransportKind, TransportParams};

use crate::rl::agent::{Algorithm, Configs, Empowerment, PhaseReward};
use crate::rl::seeds::Seeds;

use super::NodeKind;
use crate::gridworld::rewards::RewardNormalisation;
use crate::nn::Precision;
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
    #[error("{file}: node {node}: `{key}` is a key of {0} nodes, not of {1} nodes; {1} nodes take: {valid}", .owner.name(), .kind.name())]
    ForeignKey {
        file: String,
        node: String,
        key: String,
        owner: NodeKind,
        kind: NodeKind,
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

    /// Whether workers act on exactly the policy the learner updates:
    /// not under a policy lag (a batch may be of older weights) nor in half
    /// precision (they act on the rounded weights). Otherwise every batch
    /// carries its behaviour log-probabilities, and the policy rows a
    /// worker computed are not the learner's, so none are shared.
    pub fn acts_on_learners_policy(&self) -> bool {
        self.max_policy_lag == 0 && self.weights_precision == Precision::F32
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
    /// On-policy learners: how many weights versions a batch may be behind
    /// the learner's. 0 (the paper's strict on-policy protocol): one batch
    /// per version, workers wait for each update. k ≥ 1: workers keep
    /// acting on the newest weights they hold while the learner updates;
    /// the learner corrects batches of older weights (truncated importance
    /// weights, V-trace, PPO's ratio) and drops those more than k behind.
    pub max_policy_lag: u64,
    /// How on-policy learners send their weights: `f32` (the default: the
    /// workers act on exactly the learner's policy) or `f16` (half the
    /// bytes, for slow or lossy links: workers act on the weights rounded
    /// to binary16, and the learner corrects each batch as one of another
    /// policy, as under a lag; the updates stay float32).
    pub weights_precision: Precision,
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
    /// Who moves the nodes through the managed-node lifecycle: `auto`
    /// (the run itself, the default) or `managed` (an outside lifecycle
    /// manager; ros2 only).
    pub lifecycle: LifecycleMode,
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
            max_policy_lag: 0,
            weights_precision: Precision::F32,
            eval_every: 25_000,
            eval_episodes: 5,
            eval_policy: EvalPolicy::Greedy,
            reward_normalisation: RewardNormalisation::Max,
            nodes: BTreeMap::new(),
            supervised: false,
            lifecycle: LifecycleMode::Auto,
            reinforce: ReinforceConfig::default(),
            actor_critic: ActorCriticConfig::default(),
            ppo: PpoConfig::default(),
            dqn: DqnConfig::default(),
        }
    }
}

/// Who moves a node through the managed-node lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LifecycleMode {
    /// The node configures and activates itself (a launched run starts on
    /// its own).
    #[default]
    Auto,
    /// The node waits, `unconfigured`, for a lifecycle client's
    /// `configure`, and then, `inactive`, for its `activate` (as nav2's
    /// lifecycle manager or `ros2 lifecycle set` drive nodes).
    Managed,
}

/// Everything a node reads.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    pub run: RunParams,
    /// The kind of node these are for (whose own keys `node` holds).
    pub kind: NodeKind,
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
        Self::from_merged(merged, file, kind, name)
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
        Self::from_merged(merged, &origin.join(" + "), kind, name)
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
        kind: &str,
        name: &str,
    ) -> Result<NodeParams, ParamsError> {
        let kind = NodeKind::parse(kind).ok_or_else(|| ParamsError::Parse {
            file: file.to_string(),
            message: format!(
                "node {name}: unknown node kind `{kind}`; expected one of env, reward, learner, evaluator, recorder"
            ),
        })?;
        let run_keys = keys::<RunParams>();
        let node_keys = own_keys(kind);
        let valid = || {
            let mut valid: Vec<String> = run_keys.iter().chain(&node_keys).cloned().collect();
            valid.sort();
            valid.join(", ")
        };
        let (mut run_map, mut node_map) =
            (serde_yaml_ng::Mapping::new(), serde_yaml_ng::Mapping::new());
        for (k, v) in merged {
            let ks = k.as_str().unwrap_or_default().to_string();
            if run_keys.contains(&ks) {
                run_map.insert(k, v);
            } else if node_keys.contains(&ks) {
                node_map.insert(k, v);
            } else if let Some(owner) = foreign_owner(kind, &ks) {
                return Err(ParamsError::ForeignKey {
                    file: file.to_string(),
                    node: name.to_string(),
                    key: ks,
                    owner,
                    kind,
                    valid: valid(),
                });
            } else {
                return Err(ParamsError::UnknownKey {
                    file: file.to_string(),
                    node: name.to_string(),
                    key: ks,
                    valid: valid(),
                });
            }
        }
        let p = NodeParams {
            run: from_map(run_map, file)?,
            kind,
            node: NodeSpecific::parse(kind, node_map, file)?,
        };
        p.validate(file, name)?;
        Ok(p)
    }

    fn validate(&self, file: &str, node: &str) -> Result<(), ParamsError> {
        validate::run(&self.run, node).map_err(|(key, message)| ParamsError::Invalid {
            file: file.to_string(),
            node: node.to_string(),
            key,
            message,
        })
    }
}
