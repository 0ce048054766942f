//! The keystore on disk, in SROS2's layout:
//!
//! ```text
//! DIR/public/ca.cert.pem            identity_ca.cert.pem, permissions_ca.cert.pem -> ca.cert.pem
//! DIR/private/ca.key.pem            identity_ca.key.pem, permissions_ca.key.pem -> ca.key.pem
//! DIR/enclaves/governance.xml       governance.p7s (signed by the permissions CA)
//! DIR/enclaves/<name>/cert.pem      key.pem, permissions.xml, permissions.p7s,
//!                                   identity_ca.cert.pem, permissions_ca.cert.pem,
//!                                   governance.p7s (links into public/ and enclaves/)
//! ```
//!
//! One CA serves as identity and permissions CA, as SROS2 makes it
//! (`CN=sros2CA`); an enclave's certificate has the subject `CN=<name>`.
//! Keys are EC prime256v1 in PKCS#8 PEM, readable by their owner only;
//! certificates are valid for 10 years; documents are S/MIME signed
//! (detached, text), as DDS Security's builtin plugins read them.

use super::documents::{governance, permissions, Grant};
use super::SecurityError;
use std::io::Write;
use std::os::unix::fs::{symlink, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const CA_NAME: &str = "sros2CA";
const DAYS: u32 = 3650;

/// Whether `dir` holds a keystore (the files SROS2 checks for).
pub fn is_keystore(dir: &Path) -> bool {
    missing(dir).is_none()
}

fn missing(dir: &Path) -> Option<&'static str> {
    [
        "public/permissions_ca.cert.pem",
        "public/identity_ca.cert.pem",
        "private/permissions_ca.key.pem",
        "private/identity_ca.key.pem",
        "enclaves/governance.p7s",
    ]
    .into_iter()
    .find(|f| !dir.join(f).is_file())
}

/// The folder of enclave `name` (`/empower/learner`) in keystore `dir`.
pub fn enclave_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("enclaves").join(name.trim_start_matches('/'))
}

/// Makes a keystore in `dir` (created if needed) for DDS domain
/// `domain_id`; refuses a folder that already holds one.
pub fn create_keystore(dir: &Path, domain_id: u32) -> Result<(), SecurityError> {
    if is_keystore(dir) {
        return Err(file_err(dir, "already a keystore"));
    }
    for sub in ["public", "private", "enclaves"] {
        mkdir(&dir.join(sub))?;
    }
    let (key, cert) = (
        dir.join("private/ca.key.pem"),
        dir.join("public/ca.cert.pem"),
    );
    new_key(&key)?;
    let cnf = Config::write(&dir.join("private"))?;
    openssl(
        "req (the CA's certificate)",
        &[
            "req",
            "-x509",
            "-new",
            "-sha256",
            "-key",
            p(&key),
            "-subj",
            &format!("/CN={CA_NAME}"),
            "-days",
            &DAYS.to_string(),
            "-config",
            p(&cnf.0),
            "-extensions",
            "v3_ca",
            "-out",
            p(&cert),
        ],
    )?;
    for role in ["identity_ca", "permissions_ca"] {
        link("ca.cert.pem", &dir.join(format!("public/{role}.cert.pem")))?;
        link("ca.key.pem", &dir.join(format!("private/{role}.key.pem")))?;
    }
    let gov = dir.join("enclaves/governance.xml");
    write(&gov, governance(domain_id).as_bytes(), 0o644)?;
    sign(dir, &gov, &dir.join("enclaves/governance.p7s"))
}

/// Makes (or renews the permissions of) enclave `name`, an absolute ROS
/// name such as `/empower/learner`, allowed what `grant` says on domain
/// `domain_id`. An existing key and certificate are kept. Returns the
/// enclave's folder.
pub fn create_enclave(
    dir: &Path,
    name: &str,
    domain_id: u32,
    grant: &Grant,
) -> Result<PathBuf, SecurityError> {
    if let Some(f) = missing(dir) {
        return Err(SecurityError::NotKeystore {
            path: dir.display().to_string(),
            missing: f.into(),
        });
    }
    crate::nodes::ros_names::namespace(name).map_err(|message| SecurityError::Name {
        name: name.into(),
        message,
    })?;
    let e = enclave_dir(dir, name);
    mkdir(&e)?;
    let up = "../".repeat(name.trim_matches('/').split('/').count());
    for f in ["identity_ca.cert.pem", "permissions_ca.cert.pem"] {
        link(&format!("{up}../public/{f}"), &e.join(f))?;
    }
    link(&format!("{up}governance.p7s"), &e.join("governance.p7s"))?;
    let (key, cert) = (e.join("key.pem"), e.join("cert.pem"));
    if !key.is_file() || !cert.is_file() {
        new_key(&key)?;
        let cnf = Config::write(&e)?;
        let csr = e.join("cert.csr");
        // In `-subj`, a `/` inside a value is written `\/`.
        let subj = format!("/CN={}", name.replace('/', "\\/"));
        openssl(
            "req (the enclave's request)",
            &[
                "req",
                "-new",
                "-sha256",
                "-key",
                p(&key),
                "-subj",
                &subj,
                "-config",
                p(&cnf.0),
                "-out",
                p(&csr),
            ],
        )?;
        let ca = (
            dir.join("public/identity_ca.cert.pem"),
            dir.join("private/identity_ca.key.pem"),
        );
        let serial = format!("0x{:x}", now_nanos());
        let signed = openssl(
            "x509 (the enclave's certificate)",
            &[
                "x509",
                "-req",
                "-sha256",
                "-in",
                p(&csr),
                "-CA",
                p(&ca.0),
                "-CAkey",
                p(&ca.1),
                "-set_serial",
                &serial,
                "-days",
                &DAYS.to_string(),
                "-extfile",
                p(&cnf.0),
                "-extensions",
                "v3_leaf",
                "-out",
                p(&cert),
            ],
        );
        let _ = std::fs::remove_file(&csr);
        signed?;
    }
    let (from, to) = validity();
    let xml = e.join("permissions.xml");
    write(
        &xml,
        permissions(name, domain_id, grant, &from, &to).as_bytes(),
        0o644,
    )?;
    sign(dir, &xml, &e.join("permissions.p7s"))?;
    Ok(e)
}

/// `doc` signed by the permissions CA into `out`.
fn sign(dir: &Path, doc: &Path, out: &Path) -> Result<(), SecurityError> {
    let (cert, key) = (
        dir.join("public/permissions_ca.cert.pem"),
        dir.join("private/permissions_ca.key.pem"),
    );
    openssl(
        "smime (signing a document)",
        &[
            "smime",
            "-sign",
            "-text",
            "-md",
            "sha256",
            "-in",
            p(doc),
            "-out",
            p(out),
            "-signer",
            p(&cert),
            "-inkey",
            p(&key),
        ],
    )
}

/// A new EC prime256v1 key (PKCS#8 PEM), written readable by its owner only.
fn new_key(path: &Path) -> Result<(), SecurityError> {
    let out = run(
        "genpkey (a key)",
        &[
            "genpkey",
            "-algorithm",
            "EC",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
        ],
    )?;
    write(path, &out, 0o600)
}

/// The extensions of the CA's and the enclaves' certificates, in a file
/// removed when dropped.
struct Config(PathBuf);

impl Config {
    fn write(dir: &Path) -> Result<Config, SecurityError> {
        let path = dir.join(".openssl.cnf");
        let text = "[req]\ndistinguished_name = dn\n[dn]\n\
                    [v3_ca]\nbasicConstraints = critical, CA:TRUE, pathlen:1\n\
                    subjectKeyIdentifier = hash\n\
                    [v3_leaf]\nbasicConstraints = CA:FALSE\n";
        write(&path, text.as_bytes(), 0o600)?;
        Ok(Config(path))
    }
}

impl Drop for Config {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn openssl(what: &str, args: &[&str]) -> Result<(), SecurityError> {
    run(what, args).map(|_| ())
}

/// Runs `openssl ARGS`; its standard output, or an error with its own words.
fn run(what: &str, args: &[&str]) -> Result<Vec<u8>, SecurityError> {
    let err = |message: String| SecurityError::Openssl {
        what: what.into(),
        message,
    };
    let o = Command::new("openssl")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            err(format!(
                "cannot run `openssl` ({e}); install it (Debian: apt-get install openssl)"
            ))
        })?;
    if !o.status.success() {
        let msg = String::from_utf8_lossy(&o.stderr);
        return Err(err(msg
            .trim()
            .lines()
            .take(3)
            .collect::<Vec<_>>()
            .join("; ")));
    }
    Ok(o.stdout)
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap_or_default()
}

fn file_err(path: &Path, message: impl std::fmt::Display) -> SecurityError {
    SecurityError::File {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

fn mkdir(path: &Path) -> Result<(), SecurityError> {
    std::fs::create_dir_all(path).map_err(|e| file_err(path, e))
}

/// Writes `bytes` to a new file of `mode` (replacing what was there).
fn write(path: &Path, bytes: &[u8], mode: u32) -> Result<(), SecurityError> {
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|e| file_err(path, e))?;
    f.write_all(bytes).map_err(|e| file_err(path, e))
}

/// A relative symbolic link `at` -> `target` (replacing what was there).
fn link(target: &str, at: &Path) -> Result<(), SecurityError> {
    let _ = std::fs::remove_file(at);
    symlink(target, at).map_err(|e| file_err(at, e))
}

fn now_nanos() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos())
}

/// Permissions valid from now for the certificates' 10 years, in the
/// documents' `YYYY-MM-DDThh:mm:ss` (UTC).
fn validity() -> (String, String) {
    let now = (now_nanos() / 1_000_000_000) as i64;
    let at = |s: i64| {
        chrono::DateTime::from_timestamp(s, 0)
            .map(|t| t.format("%Y-%m-%dT%H:%M:%S").to_string())
            .unwrap_or_default()
    };
    (at(now), at(now + i64::from(DAYS) * 86_400))
}
