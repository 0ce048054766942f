//! A node's parameters as ROS 2 parameters (`ros2 param list/get`).

use super::*;

/// A node's parameters as ROS 2 parameters (what `ros2 param list/get`
/// shows): the run's and the node's kind's own settings, nested sections as dotted
/// names (`env.num_envs`), lists as arrays, and the phases as the parallel
/// arrays rcl can represent (`phases.name`, `phases.steps`,
/// `phases.init`, as [`phases_as_columns`] writes them). Unset values are
/// left out.
pub fn ros_parameters(p: &NodeParams) -> Vec<crate::msgs::parameters::Parameter> {
    let mut out = Vec::new();
    for mut v in [
        serde_yaml_ng::to_value(&p.run).ok(),
        p.node.to_value(p.kind),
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
    use crate::msgs::parameters::Parameter;
    use serde_yaml_ng::Value as Y;
    let name = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Y::Mapping(m) => {
            for (k, v) in m {
                if let Some(k) = k.as_str() {
                    flatten_into(&name(k), v, out);
                }
            }
        }
        Y::Sequence(items) => out.push(Parameter {
            name: prefix.to_string(),
            value: array(items),
        }),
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

/// A YAML scalar as a parameter value (`None`: not a scalar, or null).
fn scalar(v: &serde_yaml_ng::Value) -> Option<crate::msgs::parameters::ParameterValue> {
    use crate::msgs::parameters::{kind, ParameterValue};
    use serde_yaml_ng::Value as Y;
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
}

/// A YAML list as an array parameter: of its scalars' one kind (integers
/// with doubles: doubles); strings, mixed lists and the empty list as
/// strings.
fn array(items: &[serde_yaml_ng::Value]) -> crate::msgs::parameters::ParameterValue {
    use crate::msgs::parameters::{kind, ParameterValue};
    use serde_yaml_ng::Value as Y;
    let vals: Vec<Option<ParameterValue>> = items.iter().map(scalar).collect();
    let kinds: std::collections::BTreeSet<u8> = vals.iter().flatten().map(|p| p.kind).collect();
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
    p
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
        // The learner's own keys, no other kind's.
        assert!(!ps.iter().any(|q| q.name == "bag" || q.name == "worker_id"));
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
        assert_eq!(run.wire_phase(crate::nodes::DONE), Some(WirePhase::Done));
        assert_eq!(
            run.wire_phase("finetune"),
            Some(WirePhase::Train(&run.phases[1]))
        );
        assert_eq!(run.wire_phase("Finetune"), None);
        assert_eq!(run.wire_phase(""), None);
    }
}
