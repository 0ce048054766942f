//! A params file's node sections as rcl reads them, and which of them
//! apply to a node.
//!
//! Every `ros__parameters` mapping is a section; the keys above it spell
//! its node pattern, nested namespaces joined (`/empower: {learner:
//! {ros__parameters: …}}` is `/empower/learner`). A pattern applies to a
//! node, in increasing precedence (a later one wins key by key): `/**`;
//! another wildcard pattern (`*` one name, `**` any number, as rcl);
//! the node's kind (ours: `env` for every worker); its bare name; its fully
//! qualified name `<namespace>/<name>`.
//!
//! A section that applies to every node (`/**`, a pattern ending in a
//! wildcard) may hold keys of other node kinds: a node leaves those out
//! (see [`super::params::foreign_owner`]).

use serde_yaml_ng::{Mapping, Value};

/// The sections of a params file in file order: (pattern, parameters).
/// `Err` names the pattern whose section is not a mapping.
pub fn node_sections(doc: &Value) -> Result<Vec<(String, Mapping)>, String> {
    let top = doc
        .as_mapping()
        .ok_or_else(|| "expected a mapping of node names to sections".to_string())?;
    let mut out = Vec::new();
    collect(top, "", &mut out)?;
    Ok(out)
}

fn collect(m: &Mapping, path: &str, out: &mut Vec<(String, Mapping)>) -> Result<(), String> {
    for (k, v) in m {
        let Some(k) = k.as_str() else {
            return Err(format!("{path}: a section key must be a string"));
        };
        let pattern = if path.is_empty() {
            k.to_string()
        } else {
            format!(
                "{}/{}",
                path.trim_end_matches('/'),
                k.trim_start_matches('/')
            )
        };
        let Some(inner) = v.as_mapping() else {
            let under = if path.is_empty() { "the top" } else { path };
            return Err(format!(
                "`{k}` under {under}: expected a node section (`<node>: {{ros__parameters: {{…}}}}`) or a namespace of them"
            ));
        };
        match inner.get("ros__parameters") {
            Some(p) => {
                if inner.len() != 1 {
                    return Err(format!(
                        "section `{pattern}`: expected exactly one key, `ros__parameters`"
                    ));
                }
                let params = match p {
                    Value::Null => Mapping::new(),
                    Value::Mapping(m) => m.clone(),
                    _ => {
                        return Err(format!(
                            "section `{pattern}`: ros__parameters must be a mapping"
                        ))
                    }
                };
                out.push((pattern, params));
            }
            // A namespace level.
            None => collect(inner, &pattern, out)?,
        }
    }
    Ok(())
}

/// The fully qualified name of node `name` in `namespace`.
pub fn fqn(namespace: &str, name: &str) -> String {
    format!("{}/{name}", namespace.trim_end_matches('/'))
}

/// Whether `pattern` applies to node `name` of kind `kind` (full name
/// `fqn`), and with which precedence (higher wins).
pub fn rank(pattern: &str, kind: &str, name: &str, fqn: &str) -> Option<u8> {
    if pattern == "/**" {
        return Some(0);
    }
    if pattern.contains('*') {
        return glob(pattern, fqn).then_some(1);
    }
    if pattern == kind {
        return Some(2);
    }
    if pattern == name {
        return Some(3);
    }
    (pattern == fqn).then_some(4)
}

/// rcl's node-name wildcards over `/`-separated names: `*` matches one
/// name, `**` any number (none included).
fn glob(pattern: &str, fqn: &str) -> bool {
    fn m(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|i| m(rest, &n[i..])),
            Some((&t, rest)) => n
                .split_first()
                .is_some_and(|(&h, nr)| (t == "*" || t == h) && m(rest, nr)),
        }
    }
    let split = |s: &str| -> Vec<String> {
        s.trim_start_matches('/')
            .split('/')
            .filter(|x| !x.is_empty())
            .map(str::to_string)
            .collect()
    };
    let (p, n) = (split(pattern), split(fqn));
    let p: Vec<&str> = p.iter().map(String::as_str).collect();
    let n: Vec<&str> = n.iter().map(String::as_str).collect();
    m(&p, &n)
}

/// The parameters of every section that applies, merged by precedence
/// (file order within one precedence; key by key, into sections too, as
/// rcl's flat parameter names merge); and whether any applied. Other
/// kinds' keys are left out of the sections that apply to every node.
pub fn merge(sections: &[(String, Mapping)], kind: &str, name: &str, fqn: &str) -> (Mapping, bool) {
    let mut ranked: Vec<(u8, &String, &Mapping)> = sections
        .iter()
        .filter_map(|(p, m)| rank(p, kind, name, fqn).map(|r| (r, p, m)))
        .collect();
    ranked.sort_by_key(|(r, _, _)| *r);
    let kind_of = super::NodeKind::parse(kind);
    let mut out = Mapping::new();
    for (_, pattern, m) in &ranked {
        let mut m = (*m).clone();
        if let Some(kind) = kind_of.filter(|_| applies_to_all(pattern)) {
            m.retain(|k, _| {
                k.as_str()
                    .is_none_or(|k| super::params::foreign_owner(kind, k).is_none())
            });
        }
        deep_merge(&mut out, m);
    }
    (out, !ranked.is_empty())
}

/// Whether a pattern applies to every node (of a namespace): `/**`, or a
/// pattern whose last name is a wildcard (`/empower/*`), not one that ends
/// in a node's name (`/**/learner`).
fn applies_to_all(pattern: &str) -> bool {
    pattern
        .rsplit('/')
        .find(|s| !s.is_empty())
        .is_none_or(|last| last.contains('*'))
}

/// `over` into `base`, key by key; sections (mappings) merge recursively.
pub fn deep_merge(base: &mut Mapping, over: Mapping) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(Value::Mapping(b)), Value::Mapping(o)) => deep_merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_apply_as_rcl_matches_them() {
        let f = "/empower/learner";
        assert_eq!(rank("/**", "learner", "learner", f), Some(0));
        assert_eq!(rank("/**/learner", "learner", "learner", f), Some(1));
        assert_eq!(rank("/empower/*", "learner", "learner", f), Some(1));
        assert_eq!(rank("/*", "learner", "learner", f), None);
        assert_eq!(rank("/**/env_0", "learner", "learner", f), None);
        assert_eq!(rank("env", "env", "env_1", "/empower/env_1"), Some(2));
        assert_eq!(rank("env_1", "env", "env_1", "/empower/env_1"), Some(3));
        assert_eq!(rank("/empower/learner", "learner", "learner", f), Some(4));
        assert_eq!(rank("/other/learner", "learner", "learner", f), None);
    }

    #[test]
    fn nested_namespaces_join_and_the_full_name_wins() {
        let doc: Value = serde_yaml_ng::from_str(
            "/**:\n  ros__parameters: {seed: 1, map: a}\n/empower:\n  learner:\n    ros__parameters: {seed: 3}\nlearner:\n  ros__parameters: {seed: 2, map: b}\n",
        )
        .unwrap();
        let s = node_sections(&doc).unwrap();
        let patterns: Vec<&str> = s.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(patterns, ["/**", "/empower/learner", "learner"]);
        let (m, any) = merge(&s, "learner", "learner", "/empower/learner");
        assert!(any);
        assert_eq!(m.get("seed").and_then(Value::as_u64), Some(3));
        assert_eq!(m.get("map").and_then(Value::as_str), Some("b"));
        let (_, any) = merge(&s[1..2], "env", "env_0", "/empower/env_0");
        assert!(!any);
    }

    /// Another kind's key: left to its nodes from a section for every
    /// node, kept (for the node to reject) from one that names the node.
    #[test]
    fn other_kinds_keys_stay_in_sections_for_every_node() {
        let doc: Value = serde_yaml_ng::from_str(
            "/**:\n  ros__parameters: {seed: 1, bag: a.mcap}\n/empower/*:\n  ros__parameters: {worker_id: 2}\n/**/learner:\n  ros__parameters: {weights_every: 3}\n",
        )
        .unwrap();
        let s = node_sections(&doc).unwrap();
        let (m, _) = merge(&s, "learner", "learner", "/empower/learner");
        let keys: Vec<&str> = m.keys().filter_map(Value::as_str).collect();
        assert_eq!(keys, ["seed", "weights_every"]);
        let (m, _) = merge(&s, "recorder", "recorder", "/empower/recorder");
        let keys: Vec<&str> = m.keys().filter_map(Value::as_str).collect();
        assert_eq!(keys, ["seed", "bag"]);
        assert!(applies_to_all("/**") && applies_to_all("/empower/*"));
        assert!(!applies_to_all("/**/learner") && !applies_to_all("learner"));
    }
}
