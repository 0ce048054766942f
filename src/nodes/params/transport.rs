//! The launch file's `transport:`: which backend, its namespace and DDS
//! settings.

use super::*;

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
