//! A run's phases: their schema, the two forms a params file may give them
//! in (a list of maps, or parallel arrays as rcl can represent them), and
//! what a received message's phase names.

use super::*;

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

pub(super) fn random() -> String {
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

pub(super) fn phases_either<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Vec<Phase>, D::Error> {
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
