//! `empower security`: a keystore and an enclave in SROS2's layout, checked
//! with the `openssl` tool (chain, subject, S/MIME signatures of both
//! documents against the permissions CA), and what it refuses.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn empower(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(args)
        .env_remove("ROS_DOMAIN_ID")
        .output()
        .unwrap()
}

fn openssl(args: &[&str]) -> Output {
    Command::new("openssl").args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("empower_security_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The document a detached S/MIME signature covers, verified against `ca`
/// (line ends as signed: S/MIME text is CRLF).
fn signed_text(p7s: &Path, ca: &Path) -> String {
    let o = openssl(&["smime", "-verify", "-text", "-in", p(p7s), "-CAfile", p(ca)]);
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8_lossy(&o.stdout).replace("\r\n", "\n")
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Whether the `openssl` tool is here (it says so when not: skipped).
fn have_openssl() -> bool {
    let ok = Command::new("openssl").arg("version").output().is_ok();
    if !ok {
        eprintln!("skipped: no openssl");
    }
    ok
}

fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn a_keystore_and_an_enclave_check_out_with_openssl() {
    if !have_openssl() {
        return;
    }
    let ks = fresh("ks");
    let o = empower(&["security", "create-keystore", p(&ks), "--domain-id", "7"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = empower(&[
        "security",
        "create-enclave",
        p(&ks),
        "/empower/evaluator",
        "--domain-id",
        "7",
        "--publish",
        "rt/empower/eval",
        "--subscribe",
        "rt/empower/policy,rt/empower/grid_map",
    ]);
    assert!(o.status.success(), "{}", text(&o));

    // SROS2's file names, the shared files linked where it links them.
    let e = ks.join("enclaves/empower/evaluator");
    for f in [
        "public/ca.cert.pem",
        "public/identity_ca.cert.pem",
        "public/permissions_ca.cert.pem",
        "private/ca.key.pem",
        "private/identity_ca.key.pem",
        "private/permissions_ca.key.pem",
        "enclaves/governance.xml",
        "enclaves/governance.p7s",
    ] {
        assert!(ks.join(f).is_file(), "{f}");
    }
    for f in [
        "cert.pem",
        "key.pem",
        "permissions.xml",
        "permissions.p7s",
        "governance.p7s",
        "identity_ca.cert.pem",
        "permissions_ca.cert.pem",
    ] {
        assert!(e.join(f).is_file(), "enclave file {f}");
    }
    assert_eq!(mode(&ks.join("private/ca.key.pem")), 0o600);
    assert_eq!(mode(&e.join("key.pem")), 0o600);

    // The enclave's certificate: issued by the CA, subject its name.
    let ca = ks.join("public/ca.cert.pem");
    let o = openssl(&["verify", "-CAfile", p(&ca), p(&e.join("cert.pem"))]);
    assert!(o.status.success(), "{}", text(&o));
    let o = openssl(&["x509", "-noout", "-subject", "-in", p(&e.join("cert.pem"))]);
    assert!(text(&o).contains("CN = /empower/evaluator"), "{}", text(&o));
    let o = openssl(&["pkey", "-noout", "-text", "-in", p(&e.join("key.pem"))]);
    assert!(text(&o).contains("prime256v1"), "{}", text(&o));

    // Both documents signed by the permissions CA, and saying what was asked.
    let perm_ca = e.join("permissions_ca.cert.pem");
    let gov = signed_text(&e.join("governance.p7s"), &perm_ca);
    assert_eq!(
        gov,
        std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap()
    );
    assert!(gov.contains("<id>7</id>"));
    assert!(gov.contains("<allow_unauthenticated_participants>false"));
    assert!(gov.contains("<data_protection_kind>ENCRYPT"));
    let perm = signed_text(&e.join("permissions.p7s"), &perm_ca);
    assert_eq!(
        perm,
        std::fs::read_to_string(e.join("permissions.xml")).unwrap()
    );
    assert!(perm.contains("<subject_name>CN=/empower/evaluator</subject_name>"));
    let publish = perm
        .split("<publish>")
        .nth(1)
        .unwrap()
        .split("</publish>")
        .next()
        .unwrap();
    assert!(publish.contains("<topic>rt/empower/eval</topic>"));
    assert!(!publish.contains("policy"), "{publish}");
    let subscribe = perm.split("<subscribe>").nth(1).unwrap();
    assert!(subscribe.contains("<topic>rt/empower/policy</topic>"));
    assert!(perm.contains("<default>DENY</default>"));

    // A signature by another CA does not verify against this one.
    let other = fresh("other");
    assert!(empower(&["security", "create-keystore", p(&other)])
        .status
        .success());
    let o = openssl(&[
        "smime",
        "-verify",
        "-text",
        "-in",
        p(&e.join("permissions.p7s")),
        "-CAfile",
        p(&other.join("public/ca.cert.pem")),
    ]);
    assert!(!o.status.success(), "verified against another CA");

    // Refused: a second keystore in the same folder, an enclave outside a
    // keystore, names ROS 2 refuses.
    let o = empower(&["security", "create-keystore", p(&ks)]);
    assert!(
        !o.status.success() && text(&o).contains("already a keystore"),
        "{}",
        text(&o)
    );
    let o = empower(&["security", "create-enclave", p(&ks.join("public")), "/a"]);
    assert!(
        !o.status.success() && text(&o).contains("not a keystore"),
        "{}",
        text(&o)
    );
    for bad in ["relative", "/a b", "/a//b"] {
        let o = empower(&["security", "create-enclave", p(&ks), bad]);
        assert!(!o.status.success(), "{bad}: {}", text(&o));
        assert!(text(&o).contains("enclave name"), "{bad}: {}", text(&o));
    }
    let _ = std::fs::remove_dir_all(&ks);
    let _ = std::fs::remove_dir_all(&other);
}

/// DDS Security over the ros2 transport: enclaves of one keystore talk
/// (payload lengths that are and are not a multiple of 4), an
/// unauthenticated participant on the same domain hears nothing and is
/// not heard.
mod dds {
    use super::*;
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    use empower::transport::topics::{Qos, Topic};
    use empower::transport::Transport;
    use std::time::{Duration, Instant};

    fn transport(domain: u16, name: &str, enclave: Option<PathBuf>) -> Ros2Transport {
        Ros2Transport::new(&Ros2Config {
            domain_id: domain,
            localhost_only: true,
            node_name: name.into(),
            node_namespace: "/".into(),
            enclave,
        })
        .unwrap()
    }

    /// A CDR message whose body is `14 + 4 + extra` bytes.
    fn msg(i: u32, extra: usize) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(b"PLAINTEXT-MARK");
        v.extend_from_slice(&i.to_le_bytes());
        v.extend(std::iter::repeat_n(7u8, extra));
        v
    }

    /// Messages `sub` took within `wait` while `publ` published.
    fn heard(publ: &dyn Transport, sub: &dyn Transport, topic: &Topic, wait: Duration) -> usize {
        let mut s = sub.subscriber(topic).unwrap();
        let mut p = publ.publisher(topic).unwrap();
        let (t0, mut n, mut i) = (Instant::now(), 0, 0u32);
        while t0.elapsed() < wait {
            p.publish(&msg(i, i as usize % 4)).unwrap();
            i += 1;
            while let Some(m) = s.recv_timeout(Duration::from_millis(50)).unwrap() {
                assert!(m.windows(14).any(|w| w == b"PLAINTEXT-MARK"));
                n += 1;
            }
        }
        n
    }

    fn topic(name: &str) -> Topic {
        Topic {
            name: name.into(),
            ros_type: "std_msgs/msg/String".into(),
            qos: Qos::MONITOR,
        }
    }

    #[test]
    fn only_enclaves_of_the_keystore_talk() {
        if !have_openssl() {
            return;
        }
        let ks = fresh("dds");
        let domain = 61;
        let o = empower(&["security", "create-keystore", p(&ks), "--domain-id", "61"]);
        assert!(o.status.success(), "{}", text(&o));
        for e in ["/sec/a", "/sec/b"] {
            let o = empower(&["security", "create-enclave", p(&ks), e, "--domain-id", "61"]);
            assert!(o.status.success(), "{}", text(&o));
        }
        let enclave = |n: &str| Some(empower::security::enclave_dir(&ks, n));
        let a = transport(domain, "a", enclave("/sec/a"));
        let b = transport(domain, "b", enclave("/sec/b"));
        let ab = heard(&a, &b, &topic("/sec/x"), Duration::from_secs(6));
        let plain = transport(domain, "plain", None);
        let a_plain = heard(&a, &plain, &topic("/sec/y"), Duration::from_secs(3));
        let plain_b = heard(&plain, &b, &topic("/sec/z"), Duration::from_secs(3));
        eprintln!(
            "secure a -> secure b: {ab}; a -> unauthenticated: {a_plain}; unauthenticated -> b: {plain_b}"
        );
        assert!(ab > 10, "two enclaves of one keystore talk: {ab}");
        assert_eq!(
            a_plain, 0,
            "an unauthenticated participant read a secure topic"
        );
        assert_eq!(
            plain_b, 0,
            "a secure reader took an unauthenticated writer's message"
        );
        let _ = std::fs::remove_dir_all(&ks);
    }
}
