//! The run's parameters as a bag records them ([`PARAMS_RECORD`]: every
//! node's parameters file, by node name), for the commands that replay or
//! re-evaluate the learner's weights.

use super::{BagError, BagReader, PARAMS_RECORD};
use crate::nodes::params::{NodeParams, ParamsError};
use crate::nodes::NodeKind;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordedParamsError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("{0}: no `{PARAMS_RECORD}` record with the learner's parameters (a bag from before they were recorded, or a recorder started without a launcher); pass the learner's parameters file with --params")]
    Missing(String),
    #[error(transparent)]
    Params(#[from] ParamsError),
}

/// The learner's parameters from a bag's params record (or `params`, a
/// parameters file given instead).
pub fn learner_params(
    files: &[PathBuf],
    params: Option<&Path>,
) -> Result<NodeParams, RecordedParamsError> {
    if let Some(p) = params {
        let text = std::fs::read_to_string(p).map_err(|e| BagError::Io {
            path: p.display().to_string(),
            message: e.to_string(),
        })?;
        let origin = p.display().to_string();
        // A launcher's per-node file has one section, keyed by the node's
        // full name (`/empower/learner`): the node is its last part.
        let name = serde_yaml_ng::from_str::<serde_yaml_ng::Mapping>(&text)
            .ok()
            .and_then(|m| m.keys().find_map(|k| k.as_str().map(str::to_string)))
            .filter(|n| !n.contains('*'))
            .and_then(|n| n.rsplit('/').next().map(str::to_string))
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| "learner".into());
        return Ok(NodeParams::parse(&text, &origin, "learner", &name)?);
    }
    // Read as a learner's, another node's file may fail (an env node's
    // `worker_id` is no learner key): that error counts only if no
    // learner's file is found.
    let mut refused = None;
    for f in files {
        let mut r = BagReader::open(f)?;
        // The record comes first, before any message.
        let _ = r.next_message();
        let Some(rec) = r.metadata.get(PARAMS_RECORD) else {
            continue;
        };
        for (name, text) in rec {
            let origin = format!("{}: {PARAMS_RECORD} {name}", f.display());
            let p = match NodeParams::parse(text, &origin, "learner", name) {
                Ok(p) => p,
                Err(e) => {
                    refused.get_or_insert(e);
                    continue;
                }
            };
            let kind = p.run.nodes.get(name);
            if kind == Some(&NodeKind::Learner) || (kind.is_none() && name == "learner") {
                return Ok(p);
            }
        }
    }
    if let Some(e) = refused {
        return Err(e.into());
    }
    Err(RecordedParamsError::Missing(
        files
            .first()
            .map(|f| f.display().to_string())
            .unwrap_or_default(),
    ))
}
