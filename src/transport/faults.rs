//! Lost messages on purpose: `EMPOWER_DROP` makes publishers skip chosen
//! messages, so that tests can cause the loss a real network causes rarely
//! and prove that the run's protocol recovers from it.
//!
//! `EMPOWER_DROP=RULE[,RULE…]`, each rule `[NODE@]TOPIC:N`: the N-th
//! message (1-based, i.e. sequence number N − 1) that a publisher of
//! relative topic TOPIC (`policy`, `transitions/raw`, `diagnostics`, …)
//! publishes is never sent; with `NODE@`, only that node's publisher skips
//! it. The message is numbered as if it had been sent, so receivers see a
//! gap, as after a real loss. A re-send of an earlier message
//! ([`super::Publisher::resend`]) is never dropped. Unset: nothing is
//! dropped. A launcher refuses a malformed value before anything starts.

use std::sync::OnceLock;

/// The variable's name.
pub const VAR: &str = "EMPOWER_DROP";

/// One rule of `EMPOWER_DROP`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DropRule {
    /// Only this node's publisher (`None`: every node's).
    pub node: Option<String>,
    /// The topic's name relative to the run's namespace.
    pub topic: String,
    /// The message's 1-based index among the publisher's messages.
    pub nth: u64,
}

/// Parses a value of `EMPOWER_DROP`.
pub fn parse(value: &str) -> Result<Vec<DropRule>, String> {
    parse_rules(
        VAR,
        "[NODE@]TOPIC:N with N ≥ 1",
        value,
        |node, topic, v| {
            let nth = v.parse().ok().filter(|&n| n >= 1)?;
            Some(DropRule { node, topic, nth })
        },
    )
}

/// The rules of a test flag's value (`EMPOWER_DROP`, `EMPOWER_DELAY`):
/// comma-separated `[NODE@]TOPIC:VALUE`, each made by `make(node, topic,
/// value)`; one it refuses (`None`) or of another form is an error naming
/// the rule and `form`.
pub(super) fn parse_rules<T>(
    var: &str,
    form: &str,
    value: &str,
    make: impl Fn(Option<String>, String, &str) -> Option<T>,
) -> Result<Vec<T>, String> {
    value
        .split(',')
        .map(str::trim)
        .filter(|r| !r.is_empty())
        .map(|r| {
            let bad = || format!("{var}: rule {r:?} is not {form}");
            let (who, v) = r.rsplit_once(':').ok_or_else(bad)?;
            let (node, topic) = match who.split_once('@') {
                Some((n, t)) => (Some(n.to_string()), t),
                None => (None, who),
            };
            let topic = topic.trim_matches('/');
            if topic.is_empty() || node.as_deref() == Some("") {
                return Err(bad());
            }
            make(node, topic.to_string(), v).ok_or_else(bad)
        })
        .collect()
}

/// A test flag's rules in this process's environment (none if unset).
pub(super) fn env_rules<T>(
    var: &str,
    parse: fn(&str) -> Result<Vec<T>, String>,
) -> Result<Vec<T>, String> {
    std::env::var(var).map_or(Ok(Vec::new()), |v| parse(&v))
}

/// The rules of this process's environment (read once; a malformed value
/// is an error here and drops nothing in a node).
pub fn from_env() -> Result<Vec<DropRule>, String> {
    env_rules(VAR, parse)
}

fn rules() -> &'static [DropRule] {
    static RULES: OnceLock<Vec<DropRule>> = OnceLock::new();
    RULES.get_or_init(|| {
        from_env().unwrap_or_else(|e| {
            tracing::error!("{e}; dropping nothing");
            Vec::new()
        })
    })
}

/// Whether `node`'s message `seq` on topic `name` (full name) is dropped.
pub fn drops(node: &str, name: &str, seq: u64) -> bool {
    rules().iter().any(|r| {
        r.nth == seq + 1 && r.node.as_deref().is_none_or(|n| n == node) && is_topic(name, &r.topic)
    })
}

/// Whether full topic name `name` is relative topic `rel` (`/run/policy`
/// is `policy`, `/run/policy/worker_0` is not): how the test flags name
/// topics.
pub(crate) fn is_topic(name: &str, rel: &str) -> bool {
    name.strip_suffix(rel.trim_matches('/'))
        .is_some_and(|head| head.ends_with('/'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_parse_and_refuse() {
        let r = parse("policy:3, env_0@transitions/raw:1,").unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].node, None);
        assert_eq!((r[0].topic.as_str(), r[0].nth), ("policy", 3));
        assert_eq!(r[1].node.as_deref(), Some("env_0"));
        assert_eq!(r[1].topic, "transitions/raw");
        for bad in ["policy", "policy:0", "policy:x", "@policy:1", ":2", "a@:1"] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }
}
