//! Launch files (SPEC §2.7), in the spirit of ROS 2 YAML launch:
//!
//! ```yaml
//! run_id: quickstart
//! transport: {kind: iceoryx2}
//! params: quickstart_params.yaml        # `<node>: ros__parameters:` file
//! launch:
//!   - node: {exec: reward}
//!   - node: {exec: env, name: env_0, param: [{name: worker_id, value: 0}]}
//!   - node: {exec: learner, respawn: true}
//! ```
//!
//! Each node's parameters are the params file's sections for it, then the
//! node's `param:` entries (`{name, value}` or `{from: file}`); the
//! launcher writes the merged file into the run folder and validates it
//! before anything starts.

use crate::nodes::params::{LifecycleMode, NodeParams, ParamsError, TransportParams};
use crate::nodes::sections::{self, node_sections};
use crate::nodes::NodeKind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: launch[{index}]: {message}")]
    Node {
        file: String,
        index: usize,
        message: String,
    },
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// A well-formed file that cannot run (checked before anything starts).
    #[error("{file}: {key}: {message}")]
    Invalid {
        file: String,
        key: String,
        message: String,
    },
}

/// A `param:` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum ParamEntry {
    Value {
        name: String,
        value: serde_yaml_ng::Value,
    },
    From {
        from: String,
    },
}

/// A `node:` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeEntry {
    /// Package (must be `empower` if given).
    #[serde(default)]
    pub pkg: Option<String>,
    /// env | reward | learner | evaluator | recorder.
    pub exec: String,
    /// Unique node name (default: exec).
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub param: Vec<ParamEntry>,
    /// Restart the node if it dies.
    #[serde(default)]
    pub respawn: bool,
    /// Seconds before a respawn.
    #[serde(default = "one")]
    pub respawn_delay: f64,
    /// Respawns allowed before the node's death fails the run.
    #[serde(default = "five")]
    pub respawn_max: u32,
    /// Started elsewhere (another host, `empower run`): part of the run's
    /// graph — the others wait for it and accept its messages — but not
    /// started or supervised by this launcher. Its params file is written
    /// to `<run>/params/` as for the others.
    #[serde(default)]
    pub remote: bool,
}

fn one() -> f64 {
    1.0
}

fn five() -> u32 {
    5
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchItem {
    pub node: NodeEntry,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// Identifies the run (message headers, run folder name).
    pub run_id: String,
    /// Folder under which `<run_id>/` is created.
    #[serde(default = "runs")]
    pub runs_dir: String,
    #[serde(default)]
    pub transport: TransportParams,
    /// Params file for every node (relative to the launch file).
    #[serde(default)]
    pub params: Option<String>,
    /// `auto` (default): the nodes configure and activate themselves;
    /// `managed`: they wait for an outside lifecycle manager's `configure`
    /// and `activate` (ros2 only). `managed` is given to every node (a
    /// params file may also set `lifecycle` per node).
    #[serde(default)]
    pub lifecycle: LifecycleMode,
    pub launch: Vec<LaunchItem>,
}

fn runs() -> String {
    "runs".into()
}

/// A node ready to start.
#[derive(Debug, Clone)]
pub struct PlannedNode {
    pub kind: NodeKind,
    pub name: String,
    pub params: NodeParams,
    /// The merged params file to write (ROS 2 params-file YAML).
    pub params_yaml: String,
    pub respawn: bool,
    pub respawn_delay: f64,
    pub respawn_max: u32,
    /// Not started here (see [`NodeEntry::remote`]).
    pub remote: bool,
}

#[derive(Debug, Clone)]
pub struct Plan {
    pub file: LaunchFile,
    pub run_dir: PathBuf,
    pub nodes: Vec<PlannedNode>,
}

/// Parses and validates a launch file; every node's parameters are
/// checked (unknown keys are errors naming them). `run_dir` overrides the
/// file's `<runs_dir>/<run_id>`.
pub fn plan(path: &Path, run_dir: Option<&Path>) -> Result<Plan, LaunchError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| LaunchError::Parse {
        file: file.clone(),
        message: e.to_string(),
    })?;
    plan_text(
        &text,
        &file,
        path.parent().unwrap_or(Path::new(".")),
        run_dir,
    )
}

pub fn plan_text(
    text: &str,
    file: &str,
    base: &Path,
    run_dir: Option<&Path>,
) -> Result<Plan, LaunchError> {
    let mut lf: LaunchFile = serde_yaml_ng::from_str(text).map_err(|e| LaunchError::Parse {
        file: file.to_string(),
        message: e.to_string(),
    })?;
    if lf.transport.kind == crate::nodes::params::TransportKind::Ros2 {
        // The launcher's environment fills in what the file leaves out;
        // every node (also one started on another host) gets the result.
        let dds = lf.transport.dds().map_err(|message| LaunchError::Invalid {
            file: file.to_string(),
            key: "transport".into(),
            message,
        })?;
        lf.transport.domain_id = Some(dds.domain_id);
        lf.transport.localhost_only = Some(dds.localhost_only);
    }
    let read_yaml = |rel: &str| -> Result<(serde_yaml_ng::Value, String), LaunchError> {
        let p = base.join(rel);
        let name = p.display().to_string();
        let t = std::fs::read_to_string(&p).map_err(|e| LaunchError::Parse {
            file: name.clone(),
            message: e.to_string(),
        })?;
        let v = serde_yaml_ng::from_str(&t).map_err(|e| LaunchError::Parse {
            file: name.clone(),
            message: e.to_string(),
        })?;
        Ok((v, name))
    };
    let base_params = match &lf.params {
        Some(p) => Some(read_yaml(p)?),
        None => None,
    };
    let ns = lf.transport.namespace.trim_end_matches('/').to_string();
    // A params file's sections, as rcl reads them (nested namespaces,
    // wildcards, kinds, names, full names). A section that applies to no
    // node of this launch is an error, not silently ignored.
    let sections_of = |v: &serde_yaml_ng::Value, f: &str| {
        node_sections(v).map_err(|message| LaunchError::Parse {
            file: f.to_string(),
            message,
        })
    };
    let base_sections = match &base_params {
        Some((v, pfile)) => sections_of(v, pfile)?,
        None => Vec::new(),
    };
    if let Some((_, pfile)) = &base_params {
        for (pattern, _) in &base_sections {
            let applies = lf.launch.iter().any(|item| {
                let n = &item.node;
                let name = n.name.clone().unwrap_or_else(|| n.exec.clone());
                sections::rank(pattern, &n.exec, &name, &sections::fqn(&ns, &name)).is_some()
            });
            if !applies {
                return Err(LaunchError::Invalid {
                    file: pfile.clone(),
                    key: pattern.clone(),
                    message: format!(
                        "section for no node of this launch (expected `/**`, a node kind, a node name, a wildcard such as `/**/<node>`, or `{ns}/<node>`)"
                    ),
                });
            }
        }
    }
    let run_dir = run_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new(&lf.runs_dir).join(&lf.run_id));
    // The run's graph (name → kind), given to every node.
    let mut graph = serde_yaml_ng::Mapping::new();
    for (i, item) in lf.launch.iter().enumerate() {
        let n = &item.node;
        if let Some(kind) = NodeKind::parse(&n.exec) {
            let name = n.name.clone().unwrap_or_else(|| n.exec.clone());
            if graph
                .insert(name.as_str().into(), kind.name().into())
                .is_some()
            {
                return Err(LaunchError::Node {
                    file: file.to_string(),
                    index: i,
                    message: format!("node name {name:?} is used twice"),
                });
            }
        }
    }
    let mut nodes = Vec::new();
    let mut names = std::collections::BTreeSet::new();
    for (i, item) in lf.launch.iter().enumerate() {
        let n = &item.node;
        let node_err = |message: String| LaunchError::Node {
            file: file.to_string(),
            index: i,
            message,
        };
        if !(n.respawn_delay >= 0.0 && n.respawn_delay.is_finite()) {
            return Err(node_err(format!(
                "respawn_delay: {} is not a delay (expected seconds ≥ 0)",
                n.respawn_delay
            )));
        }
        if let Some(pkg) = &n.pkg {
            if pkg != "empower" {
                return Err(node_err(format!(
                    "pkg {pkg:?}: only `empower` nodes can be launched"
                )));
            }
        }
        let kind = NodeKind::parse(&n.exec).ok_or_else(|| {
            node_err(format!(
                "exec {:?}: expected one of env, reward, learner, evaluator, recorder",
                n.exec
            ))
        })?;
        let name = n.name.clone().unwrap_or_else(|| n.exec.clone());
        if !names.insert(name.clone()) {
            return Err(node_err(format!("node name {name:?} is used twice")));
        }
        // Merge: the params file's sections for this node, by precedence;
        // then this entry's own params.
        let mut all = serde_yaml_ng::Mapping::new();
        let mut own = serde_yaml_ng::Mapping::new();
        let fqn = sections::fqn(&ns, &name);
        for (k, val) in sections::merge(&base_sections, &n.exec, &name, &fqn).0 {
            all.insert(k, val);
        }
        for p in &n.param {
            match p {
                ParamEntry::Value { name, value } => {
                    own.insert(name.as_str().into(), value.clone());
                }
                ParamEntry::From { from } => {
                    let (v, f) = read_yaml(from)?;
                    let secs = sections_of(&v, &f)?;
                    for (k, val) in sections::merge(&secs, &n.exec, &name, &fqn).0 {
                        own.insert(k, val);
                    }
                }
            }
        }
        for (k, v) in own {
            all.insert(k, v);
        }
        all.insert("run_id".into(), lf.run_id.clone().into());
        all.insert("run_dir".into(), run_dir.display().to_string().into());
        all.insert("nodes".into(), serde_yaml_ng::Value::Mapping(graph.clone()));
        all.insert("supervised".into(), (!n.remote).into());
        if lf.lifecycle == LifecycleMode::Managed {
            // (`auto` leaves a params file's own `lifecycle` as it is.)
            all.insert("lifecycle".into(), "managed".into());
        }
        all.insert(
            "transport".into(),
            serde_yaml_ng::to_value(&lf.transport).map_err(|e| node_err(e.to_string()))?,
        );
        // The node's file, as rcl loads it: keyed by its full name, phases
        // as parallel arrays.
        crate::nodes::params::phases_as_columns(&mut all);
        let mut doc = serde_yaml_ng::Mapping::new();
        let mut sec = serde_yaml_ng::Mapping::new();
        sec.insert("ros__parameters".into(), serde_yaml_ng::Value::Mapping(all));
        doc.insert(fqn.as_str().into(), serde_yaml_ng::Value::Mapping(sec));
        let params_yaml = serde_yaml_ng::to_string(&serde_yaml_ng::Value::Mapping(doc))
            .map_err(|e| node_err(e.to_string()))?;
        let origin = match &base_params {
            Some((_, f)) => format!("{f} + {file} (node {name})"),
            None => format!("{file} (node {name})"),
        };
        let params = NodeParams::parse(&params_yaml, &origin, &n.exec, &name)?;
        nodes.push(PlannedNode {
            kind,
            name,
            params,
            params_yaml,
            respawn: n.respawn,
            respawn_delay: n.respawn_delay,
            respawn_max: n.respawn_max,
            remote: n.remote,
        });
    }
    let plan = Plan {
        file: lf,
        run_dir,
        nodes,
    };
    validate(&plan, file)?;
    Ok(plan)
}

/// Whether `s` is a plain name: letters, digits, `_`, `-`, `.`, not `.`
/// or `..` (run ids name folders).
pub fn plain_name(s: &str) -> bool {
    !s.is_empty()
        && s != "."
        && s != ".."
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

/// What must hold before any node starts: a file that fails here is
/// refused with the key and what was expected.
pub fn validate(plan: &Plan, file: &str) -> Result<(), LaunchError> {
    let bad = |key: &str, message: String| LaunchError::Invalid {
        file: file.to_string(),
        key: key.to_string(),
        message,
    };
    // Fault injection for tests: a value no node could follow is refused.
    crate::transport::faults::from_env()
        .map_err(|m| bad(crate::transport::faults::VAR, format!("(environment) {m}")))?;
    crate::transport::delay::from_env()
        .map_err(|m| bad(crate::transport::delay::VAR, format!("(environment) {m}")))?;
    if !plain_name(&plan.file.run_id) {
        return Err(bad(
            "run_id",
            format!(
                "{:?} must be a plain name (letters, digits, `_`, `-`, `.`; no `/`, not `..`)",
                plan.file.run_id
            ),
        ));
    }
    for kind in [
        NodeKind::Learner,
        NodeKind::Env,
        NodeKind::Reward,
        NodeKind::Evaluator,
    ] {
        let n = plan.nodes.iter().filter(|n| n.kind == kind).count();
        if n == 0 {
            return Err(bad(
                "launch",
                format!("a run needs a {} node (exec: {})", kind.name(), kind.name()),
            ));
        }
        if n > 1 && kind != NodeKind::Env {
            return Err(bad(
                "launch",
                format!(
                    "a run has exactly one {} node, this file has {n}",
                    kind.name()
                ),
            ));
        }
    }
    // Every node must see the same run.
    let first = &plan.nodes[0];
    let same = |a: &crate::nodes::params::RunParams, b: &crate::nodes::params::RunParams| {
        // Who supervises a node is not part of the run.
        let (mut a, mut b) = (a.clone(), b.clone());
        a.supervised = false;
        b.supervised = false;
        a == b
    };
    for n in &plan.nodes[1..] {
        if !same(&n.params.run, &first.params.run) {
            let a = serde_json::to_value(&first.params.run).unwrap_or_default();
            let b = serde_json::to_value(&n.params.run).unwrap_or_default();
            let key = match (a.as_object(), b.as_object()) {
                (Some(a), Some(b)) => a
                    .iter()
                    .find(|(k, v)| b.get(*k) != Some(v))
                    .map(|(k, _)| k.clone())
                    .unwrap_or_default(),
                _ => String::new(),
            };
            return Err(bad(
                &key,
                format!(
                    "node {} has a different value than node {}: run parameters must be the same for every node (set them in `/**`)",
                    n.name, first.name
                ),
            ));
        }
    }
    let run = &first.params.run;
    let map = crate::gridworld::Map::load(&run.map).map_err(|e| bad("map", e.to_string()))?;
    let world =
        crate::gridworld::Gridworld::new(map, run.slip).map_err(|e| bad("slip", e.to_string()))?;
    let [r, c] = run.goal;
    if world.state_of(r, c).is_none() {
        return Err(bad(
            "goal",
            format!(
                "[{r}, {c}] is not a free cell of map {} ({} rows × {} columns)",
                run.map, world.map.rows, world.map.cols
            ),
        ));
    }
    // The run's own values (ranges, phases, names) were checked as each
    // node's parameters were read (`nodes::params`).
    let envs: Vec<&PlannedNode> = plan
        .nodes
        .iter()
        .filter(|n| n.kind == NodeKind::Env)
        .collect();
    if envs.len() != run.num_workers {
        return Err(bad(
            "num_workers",
            format!(
                "is {} but the file launches {} env node(s) ({})",
                run.num_workers,
                envs.len(),
                envs.iter()
                    .map(|n| n.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    let mut ids = std::collections::BTreeMap::new();
    for n in &envs {
        let id = n.params.node.env.worker_id;
        if let Some(other) = ids.insert(id, n.name.clone()) {
            return Err(bad(
                "worker_id",
                format!(
                    "{id} is used by both {other} and {} (each env node needs its own)",
                    n.name
                ),
            ));
        }
    }
    if let Some(cnn) = run.configs().cnn(run.algorithm) {
        cnn.layers_for(&world).map_err(|e| bad("cnn", e))?;
    }
    Ok(())
}
