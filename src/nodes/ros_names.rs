//! ROS 2's rules for node names and namespaces (as `rmw_validate_node_name`
//! and `rmw_validate_namespace` check them), so that a name ROS 2 tools
//! would refuse is refused before a run starts, whatever the transport.

/// The longest node name ROS 2 accepts.
const MAX_NODE_NAME: usize = 255;
/// The longest namespace ROS 2 accepts (its topic-name limit less room
/// for a topic).
const MAX_NAMESPACE: usize = 244;

/// `Err`: what is wrong with `name` as a ROS 2 node name (letters,
/// digits and `_`, not starting with a digit, at most 255 characters).
pub fn node_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("a node name must not be empty".into());
    }
    if name.len() > MAX_NODE_NAME {
        return Err(format!(
            "a node name has at most {MAX_NODE_NAME} characters, this has {}",
            name.len()
        ));
    }
    token(name).map_err(|e| format!("node name {name:?}: {e}"))
}

/// `Err`: what is wrong with `ns` as a ROS 2 namespace (absolute, names of
/// letters, digits and `_` joined by single `/`, none starting with a
/// digit, no `/` at the end unless it is `/`).
pub fn namespace(ns: &str) -> Result<(), String> {
    let bad = |e: String| Err(format!("namespace {ns:?}: {e}"));
    if !ns.starts_with('/') {
        return bad("must be absolute (start with `/`)".into());
    }
    if ns.len() > MAX_NAMESPACE {
        return bad(format!("has more than {MAX_NAMESPACE} characters"));
    }
    if ns == "/" {
        return Ok(());
    }
    if ns.ends_with('/') {
        return bad("must not end with `/`".into());
    }
    for t in ns[1..].split('/') {
        if t.is_empty() {
            return bad("must not repeat `/`".into());
        }
        if let Err(e) = token(t) {
            return bad(e);
        }
    }
    Ok(())
}

fn token(t: &str) -> Result<(), String> {
    if let Some(c) = t
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(format!(
            "{c:?} is not allowed (letters, digits and `_` only)"
        ));
    }
    if t.starts_with(|c: char| c.is_ascii_digit()) {
        return Err(format!("{t:?} must not start with a digit"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cases `rmw_validate_node_name` and `rmw_validate_namespace`
    /// accept and refuse.
    #[test]
    fn names_as_ros_2_validates_them() {
        for ok in ["learner", "env_0", "_hidden", "Env2"] {
            assert!(node_name(ok).is_ok(), "{ok}");
        }
        for bad in ["", "env 0", "env-0", "0env", "a/b", "ünï", &"a".repeat(256)] {
            assert!(node_name(bad).is_err(), "{bad:?}");
        }
        for ok in ["/", "/empower", "/a/b_2", "/_x"] {
            assert!(namespace(ok).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "empower",
            "/emp ower",
            "/a//b",
            "/a/",
            "/1a",
            "/a-b",
            "/a.b",
        ] {
            assert!(namespace(bad).is_err(), "{bad:?}");
        }
        assert!(namespace("/my run")
            .unwrap_err()
            .contains("' ' is not allowed"));
    }
}
