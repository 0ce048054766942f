//! The two XML documents of DDS Security's builtin access control (OMG
//! DDS Security 1.1, §9.4): the domain's governance (what is protected and
//! how) and an enclave's permissions (what its subject may publish and
//! subscribe). Both are signed by the permissions CA (`keystore`).

/// What an enclave may publish and subscribe: DDS topic names (`rt/...`
/// for ROS 2 topics, `rq/...Request` and `rr/...Reply` for services),
/// with the spec's fnmatch wildcards (`*`, `?`, `[...]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grant {
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
}

impl Grant {
    /// Every topic, as `ros2 security create_enclave`'s default policy.
    pub fn everything() -> Grant {
        Grant {
            publish: vec!["*".into()],
            subscribe: vec!["*".into()],
        }
    }
}

/// Governance for `domain_id`: only authenticated participants join;
/// discovery, liveliness and every topic's data encrypted, RTPS messages
/// signed, read and write access controlled (SROS2's defaults).
pub fn governance(domain_id: u32) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id>{domain_id}</id>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    )
}

/// Permissions of the subject `CN=<enclave>` on `domain_id`: `grant`
/// allowed for `days` from `not_before` (`YYYY-MM-DDThh:mm:ss`, UTC),
/// everything else denied.
pub fn permissions(
    enclave: &str,
    domain_id: u32,
    grant: &Grant,
    not_before: &str,
    not_after: &str,
) -> String {
    let topics = |names: &[String]| -> String {
        names
            .iter()
            .map(|t| format!("            <topic>{}</topic>\n", escape(t)))
            .collect()
    };
    let name = escape(enclave);
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>CN={name}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id>{domain_id}</id>
        </domains>
        <publish>
          <topics>
{pubs}          </topics>
        </publish>
        <subscribe>
          <topics>
{subs}          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
        pubs = topics(&grant.publish),
        subs = topics(&grant.subscribe),
    )
}

/// XML text escaping (names come from users' launch files).
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permissions_name_the_subject_and_each_topic_once() {
        let g = Grant {
            publish: vec!["rt/empower/eval".into()],
            subscribe: vec!["rt/empower/policy".into(), "rt/a<b".into()],
        };
        let x = permissions(
            "/empower/evaluator",
            3,
            &g,
            "2026-01-01T00:00:00",
            "2036-01-01T00:00:00",
        );
        assert!(x.contains("<subject_name>CN=/empower/evaluator</subject_name>"));
        assert!(x.contains("<id>3</id>"));
        assert_eq!(x.matches("<topic>rt/empower/eval</topic>").count(), 1);
        assert!(x.contains("<topic>rt/a&lt;b</topic>"));
        assert!(x.contains("<default>DENY</default>"));
        assert!(governance(7).contains("<id>7</id>"));
    }
}
