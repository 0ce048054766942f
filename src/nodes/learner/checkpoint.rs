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
    /// The file of the weights this state goes with (written before the
    /// state, under a name of its own, so that a kill between the two
    /// writes leaves the old pair whole).
    #[serde(default = "current_default")]
    pub current: String,
}

fn current_default() -> String {
    "current.cdr".into()
}

/// Written at evaluation points and every
/// [`VERSION_LEASE`](super::rules::VERSION_LEASE) versions (see
/// [`super::rules::progress_due`]): a bound on the versions already used
/// and the evaluation points already passed, so a restarted learner
/// neither reuses a version nor evaluates a point twice (not on every
/// publication: a file write per update would slow every update).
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

    /// Saves the state and its weights as one: the weights go to a file
    /// named by the update count, then the state naming that file replaces
    /// the old state (the commit), then older weights files go. A learner
    /// killed anywhere in between resumes from a matching pair.
    pub(super) fn save(&self, st: &CheckpointState, current: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let name = format!("current_{}_{}.cdr", st.phase_index, st.updates);
        write_atomic(
            &self.dir.join(&name),
            &PolicyWeights::from_params(current).encode(),
        )?;
        let st = CheckpointState {
            current: name.clone(),
            ..st.clone()
        };
        write_atomic(
            &self.dir.join("state.json"),
            serde_json::to_string_pretty(&st)?.as_bytes(),
        )?;
        for e in std::fs::read_dir(&self.dir)?.flatten() {
            let f = e.file_name().to_string_lossy().into_owned();
            if f.starts_with("current") && f.ends_with(".cdr") && f != name {
                let _ = std::fs::remove_file(e.path());
            }
        }
        Ok(())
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
        let current = read_weights(&self.dir.join(&st.current))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::params::Shapes;

    fn weights(v: f32) -> Params {
        Params {
            shapes: Shapes(vec![(1, 2)]),
            data: vec![v, v],
            layout: crate::nn::Layout::Mlp,
        }
    }

    /// A learner killed after writing a checkpoint's weights but before its
    /// state resumes from the previous checkpoint whole, never from the new
    /// weights under the old state (which the old single `current.cdr`
    /// gave, and `bag verify` caught).
    #[test]
    fn a_kill_between_weights_and_state_leaves_the_old_pair() {
        let dir = std::env::temp_dir().join(format!("empower_ck_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let ck = Checkpoints::of_run(&dir);
        let a = CheckpointState {
            phase_steps: 512,
            updates: 50,
            ..Default::default()
        };
        ck.save(&a, &weights(1.0)).unwrap();
        // What the next save writes first, and a kill stops there.
        let b = CheckpointState {
            updates: 100,
            ..a.clone()
        };
        write_atomic(
            &dir.join("checkpoints")
                .join(format!("current_0_{}.cdr", b.updates)),
            &PolicyWeights::from_params(&weights(2.0)).encode(),
        )
        .unwrap();
        let (st, current, _) = ck.load().unwrap().unwrap();
        assert_eq!((st.updates, current.data), (50, vec![1.0, 1.0]));
        // A completed save commits both and leaves one weights file.
        ck.save(&b, &weights(2.0)).unwrap();
        let (st, current, _) = ck.load().unwrap().unwrap();
        assert_eq!((st.updates, current.data), (100, vec![2.0, 2.0]));
        let files: Vec<String> = std::fs::read_dir(dir.join("checkpoints"))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|f| f.starts_with("current"))
            .collect();
        assert_eq!(files, vec!["current_0_100.cdr"]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
