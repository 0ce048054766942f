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

fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn a_keystore_and_an_enclave_check_out_with_openssl() {
    if Command::new("openssl").arg("version").output().is_err() {
        eprintln!("skipped: no openssl");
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
