//! DDS Security as ROS 2 sets it up (SROS2): a keystore with an identity
//! CA and a permissions CA, and one enclave per node holding its
//! certificate, key, and the signed governance and permissions documents.
//! The files are laid out and named as `ros2 security create_keystore` /
//! `create_enclave` lay them out, so keystores made by either tool work
//! with both. The PKI is done by the `openssl` command-line tool (EC
//! prime256v1 keys, SHA-256, S/MIME signatures), never by hand-written
//! crypto.

pub mod documents;
pub mod keystore;

pub use documents::Grant;
pub use keystore::{create_enclave, create_keystore, enclave_dir, is_keystore};

#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("openssl {what}: {message}")]
    Openssl { what: String, message: String },
    #[error("enclave name `{name}`: {message}")]
    Name { name: String, message: String },
    #[error(
        "{path}: not a keystore (no {missing}); make one with `empower security create-keystore`"
    )]
    NotKeystore { path: String, missing: String },
}
