//! `empower security`: keystores and enclaves for DDS Security, in the
//! layout `ros2 security` makes (for when it is not at hand).

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use empower::security::{create_enclave, create_keystore, Grant};
use std::path::PathBuf;

#[derive(Args, Debug, Clone)]
pub struct SecurityArgs {
    #[command(subcommand)]
    pub command: SecurityCommand,
}

#[derive(Subcommand, Debug, Clone)]
pub enum SecurityCommand {
    /// Make a keystore: one CA (identity and permissions), and the
    /// domain's signed governance (authenticated discovery, encrypted topics).
    CreateKeystore {
        dir: PathBuf,
        /// The DDS domain the governance covers (default: ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        domain_id: Option<u32>,
    },
    /// Make an enclave (`/empower/learner`): key, certificate `CN=<name>`,
    /// and signed permissions (every topic unless limited).
    CreateEnclave {
        dir: PathBuf,
        name: String,
        /// The DDS domain of the permissions (default: ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        domain_id: Option<u32>,
        /// DDS topics it may publish (`rt/empower/eval`, wildcards allowed; default all).
        #[arg(long, value_delimiter = ',')]
        publish: Option<Vec<String>>,
        /// DDS topics it may subscribe to (default all).
        #[arg(long, value_delimiter = ',')]
        subscribe: Option<Vec<String>>,
    },
}

pub fn run(a: SecurityArgs) -> Result<()> {
    let domain = |d: Option<u32>| -> Result<u32> {
        match (d, std::env::var("ROS_DOMAIN_ID")) {
            (Some(d), _) => Ok(d),
            (None, Ok(v)) if !v.trim().is_empty() => v
                .trim()
                .parse()
                .with_context(|| format!("ROS_DOMAIN_ID `{v}`: expected a number")),
            _ => Ok(0),
        }
    };
    match a.command {
        SecurityCommand::CreateKeystore { dir, domain_id } => {
            create_keystore(&dir, domain(domain_id)?)?;
            println!("keystore: {}", dir.display());
        }
        SecurityCommand::CreateEnclave {
            dir,
            name,
            domain_id,
            publish,
            subscribe,
        } => {
            let all = Grant::everything();
            let grant = Grant {
                publish: publish.unwrap_or(all.publish),
                subscribe: subscribe.unwrap_or(all.subscribe),
            };
            let e = create_enclave(&dir, &name, domain(domain_id)?, &grant)?;
            println!("enclave {name}: {}", e.display());
        }
    }
    Ok(())
}
