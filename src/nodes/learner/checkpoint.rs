//! The learner's checkpoints: state, current weights and every finished
//! phase's final weights, written atomically; and the progress file that
//! keeps a restarted learner from reusing versions or evaluation points.

use crate::msgs::{Message, PolicyWeights};
use crate::nn::Params;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What a checkpoint records besides weights.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CheckpointState {
    pub phase_index: usize,
    pub phase_steps: u64,
    pub total_steps: u64,
    pub version: u64,
    pub updates: u64,
    /// Phases finished (their final weights are `final_<name>.cdr`).
    pub finished: Vec<String>,
    /// The run's parameters (without where it runs), for `--resume`.
    #[serde(default)]
    pub params: serde_json::Value,
    /// The whole run is over.
    #[serde(default)]
    pub run_finished: bool,
}

/// Written at evaluation points and every [`VERSION_LEASE`] versions: a
/// bound on the versions already used and the evaluation points already
/// passed, so a restarted learner neither reuses a version nor evaluates a
/// point twice (writing it on every publication cost ~0.5 ms an update).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Progress {
    /// No version at or above this has been published.
    pub version: u64,
    pub phase_index: usize,
    /// Phase steps of the newest evaluated weights of that phase.
    pub evaluated: Option<u64>,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

fn read_weights(path: &Path) -> Result<Params> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let w =
        PolicyWeights::decode(&bytes).with_context(|| format!("decoding {}", path.display()))?;
    w.to_params()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("checking {}", path.display()))
}

/// A loaded checkpoint: state, current weights, finished phases' weights.
pub(super) type Loaded = (CheckpointState, Params, HashMap<String, Params>);

/// The checkpoint folder of a run.
pub struct Checkpoints {
    pub dir: PathBuf,
}

impl Checkpoints {
    pub fn of_run(run_dir: &Path) -> Checkpoints {
        Checkpoints {
            dir: run_dir.join("checkpoints"),
        }
    }

    pub(super) fn save(&self, st: &CheckpointState, current: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join("current.cdr"),
            &PolicyWeights::from_params(current).encode(),
        )?;
        write_atomic(
            &self.dir.join("state.json"),
            serde_json::to_string_pretty(st)?.as_bytes(),
        )
    }

    pub(super) fn save_final(&self, phase: &str, p: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join(format!("final_{phase}.cdr")),
            &PolicyWeights::from_params(p).encode(),
        )
    }

    pub(super) fn save_progress(&self, p: &Progress) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join("progress.json"),
            serde_json::to_string(p)?.as_bytes(),
        )
    }

    /// The progress file, if there is one.
    pub fn progress(&self) -> Option<Progress> {
        let text = std::fs::read_to_string(self.dir.join("progress.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// The checkpoint state alone (for `launch --resume`).
    pub fn state(&self) -> Result<Option<CheckpointState>> {
        let state = self.dir.join("state.json");
        if !state.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&state)
            .with_context(|| format!("reading {}", state.display()))?;
        Ok(Some(
            serde_json::from_str(&text).with_context(|| format!("parsing {}", state.display()))?,
        ))
    }

    pub(super) fn load(&self) -> Result<Option<Loaded>> {
        let Some(st) = self.state()? else {
            return Ok(None);
        };
        let current = read_weights(&self.dir.join("current.cdr"))?;
        let mut finals = HashMap::new();
        for name in &st.finished {
            finals.insert(
                name.clone(),
                read_weights(&self.dir.join(format!("final_{name}.cdr")))?,
            );
        }
        Ok(Some((st, current, finals)))
    }
}

/// The parameters a resumed run must share with its checkpoint: all of the
/// run's, except where it runs and who supervises it.
pub fn resume_params(run: &crate::nodes::params::RunParams) -> serde_json::Value {
    let mut v = serde_json::to_value(run).unwrap_or_default();
    if let Some(m) = v.as_object_mut() {
        for k in ["run_dir", "transport", "supervised", "nodes"] {
            m.remove(k);
        }
    }
    v
}
