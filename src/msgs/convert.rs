//! Every conversion between the wire's messages and the core's types, and
//! the checks a received message passes before the core sees it. One error
//! type, [`WireError`], names the message, the field and what was expected.

use super::{LayerShape, PolicyWeights, TransitionBatch, WeightsView};
use crate::gridworld::NUM_ACTIONS;
use crate::nn::{Layout, Params, Precision, Shapes};
use crate::rl::rollout::Rollout;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum WireError {
    #[error("TransitionBatch.{field}: {len} entries, {expected_what} = {expected}")]
    Length {
        field: &'static str,
        len: usize,
        expected_what: &'static str,
        expected: usize,
    },
    #[error("TransitionBatch.actions: action {0} is not in 0..{NUM_ACTIONS}")]
    Action(u8),
    #[error("TransitionBatch.behaviour_log_probs: {0} is not a log-probability (expected ≤ 0)")]
    LogProb(f32),
    #[error("worker {worker}: state {state} is not below the map's {n_states} states")]
    State {
        worker: u32,
        state: u32,
        n_states: usize,
    },
    #[error("worker {worker} sent {steps} steps per env, worker {first} sent {first_steps}")]
    Steps {
        worker: u32,
        steps: u32,
        first: u32,
        first_steps: u32,
    },
    #[error("no batches")]
    NoBatches,
    #[error("worker {worker}: a batch of weights v{version} (the update's: v{update}; older, or sent in half precision) without behaviour_log_probs (nothing to correct it by)")]
    NoBehaviour {
        worker: u32,
        version: u64,
        update: u64,
    },
    #[error("PolicyWeights v{version}: shapes {shapes} need {need} values, data has {have}")]
    WeightsLength {
        version: u64,
        shapes: Shapes,
        need: usize,
        have: usize,
    },
    #[error("PolicyWeights v{version}: checksum {stated:#018x} does not match the data ({actual:#018x})")]
    Checksum {
        version: u64,
        stated: u64,
        actual: u64,
    },
    #[error("PolicyWeights v{version}: {count} values are not finite (NaN or ±inf)")]
    NotFinite { version: u64, count: usize },
    #[error("PolicyWeights v{version}: data ({data} values) and data_f16 ({half}) both carry values (expected one of them)")]
    TwoPrecisions {
        version: u64,
        data: usize,
        half: usize,
    },
    #[error("PolicyWeights v{version}: layout {found:?} is none of \"mlp-v1\", \"rows-v1\"")]
    Layout { version: u64, found: String },
}

/// A transition batch whose arrays agree with its `num_envs × steps`,
/// whose actions are actions and whose states lie on the map: what a
/// learner can turn into a rollout without further checks. The only way
/// to one is [`ValidBatch::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidBatch(TransitionBatch);

impl ValidBatch {
    /// Checks `b` against a map of `n_states` states.
    pub fn check(b: TransitionBatch, n_states: usize) -> Result<ValidBatch, WireError> {
        let n = b.num_envs as usize * b.steps as usize;
        let per_step = [
            ("states", b.states.len()),
            ("goals", b.goals.len()),
            ("actions", b.actions.len()),
            ("rewards", b.rewards.len()),
            ("dones", b.dones.len()),
            ("next_states", b.next_states.len()),
        ];
        if !b.behaviour_log_probs.is_empty() && b.behaviour_log_probs.len() != n {
            return Err(WireError::Length {
                field: "behaviour_log_probs",
                len: b.behaviour_log_probs.len(),
                expected_what: "0 or num_envs × steps",
                expected: n,
            });
        }
        let per_env = [
            ("last_states", b.last_states.len()),
            ("last_goals", b.last_goals.len()),
        ];
        let lengths = per_step
            .iter()
            .map(|&(f, l)| (f, l, "num_envs × steps", n))
            .chain(
                per_env
                    .iter()
                    .map(|&(f, l)| (f, l, "num_envs", b.num_envs as usize)),
            );
        for (field, len, expected_what, expected) in lengths {
            if len != expected {
                return Err(WireError::Length {
                    field,
                    len,
                    expected_what,
                    expected,
                });
            }
        }
        if let Some(&a) = b.actions.iter().find(|&&a| a as usize >= NUM_ACTIONS) {
            return Err(WireError::Action(a));
        }
        if let Some(&x) = b
            .behaviour_log_probs
            .iter()
            .find(|&&x| x.is_nan() || x > 0.0)
        {
            return Err(WireError::LogProb(x));
        }
        let all = b.states.iter().chain(&b.next_states).chain(&b.last_states);
        if let Some(&state) = all.clone().find(|&&s| s as usize >= n_states) {
            return Err(WireError::State {
                worker: b.worker_id,
                state,
                n_states,
            });
        }
        Ok(ValidBatch(b))
    }

    /// The batch with its rewards replaced (same length: still valid).
    pub fn with_rewards(mut self, rewards: Vec<f32>, reward_kind: u8) -> ValidBatch {
        assert_eq!(rewards.len(), self.0.rewards.len(), "one reward per step");
        self.0.rewards = rewards;
        self.0.reward_kind = reward_kind;
        self
    }

    pub fn into_inner(self) -> TransitionBatch {
        self.0
    }
}

impl std::ops::Deref for ValidBatch {
    type Target = TransitionBatch;
    fn deref(&self) -> &TransitionBatch {
        &self.0
    }
}

fn goal_i32(g: Option<usize>) -> i32 {
    g.map_or(-1, |g| g as i32)
}

fn goal_opt(g: i32) -> Option<usize> {
    (g >= 0).then_some(g as usize)
}

/// A worker's rollout as a raw batch (rewards as collected).
pub fn batch_from_rollout(ro: &Rollout, worker_id: u32) -> TransitionBatch {
    let n = ro.n_envs.max(1);
    TransitionBatch {
        worker_id,
        num_envs: ro.n_envs as u32,
        steps: (ro.len() / n) as u32,
        reward_kind: TransitionBatch::REWARD_RAW,
        states: ro.obs.iter().map(|&s| s as u32).collect(),
        goals: ro.goals.iter().map(|&g| goal_i32(g)).collect(),
        actions: ro.actions.iter().map(|&a| a as u8).collect(),
        rewards: ro.rewards.clone(),
        dones: ro.dones.clone(),
        next_states: ro.next_obs.iter().map(|&s| s as u32).collect(),
        last_states: ro.last_obs.iter().map(|&s| s as u32).collect(),
        last_goals: ro.last_goals.iter().map(|&g| goal_i32(g)).collect(),
        episode_returns: ro.episode_returns.clone(),
        ..Default::default()
    }
}

/// Joins batches of equal length into one time-major rollout over all
/// their envs (worker after worker within each time step), for the update
/// that starts from weights `version`, which went out in `precision`:
/// batches of older weights, and every batch of weights that went out
/// rounded to half precision, were acted on by another policy than the
/// learner's; they make the rollout stale (corrected for by the update,
/// `rl::lag`), and need their behaviour log-probabilities.
pub fn rollout_from_batches(
    batches: &[ValidBatch],
    version: u64,
    precision: Precision,
) -> Result<Rollout, WireError> {
    let Some(first) = batches.first() else {
        return Err(WireError::NoBatches);
    };
    let rounded = precision == Precision::F16;
    let older = |b: &&ValidBatch| rounded || b.policy_version < version;
    if let Some(b) = batches
        .iter()
        .filter(older)
        .find(|b| b.behaviour_log_probs.is_empty())
    {
        return Err(WireError::NoBehaviour {
            worker: b.worker_id,
            version: b.policy_version,
            update: version,
        });
    }
    if let Some(b) = batches.iter().find(|b| b.steps != first.steps) {
        return Err(WireError::Steps {
            worker: b.worker_id,
            steps: b.steps,
            first: first.worker_id,
            first_steps: first.steps,
        });
    }
    let n_envs: usize = batches.iter().map(|b| b.num_envs as usize).sum();
    let mut ro = Rollout {
        n_envs,
        stale: batches.iter().any(|b| older(&b)),
        ..Default::default()
    };
    // Behaviour log-probabilities only if every batch has them.
    let logp = batches.iter().all(|b| !b.behaviour_log_probs.is_empty());
    for t in 0..first.steps as usize {
        for b in batches {
            let e = b.num_envs as usize;
            let r = t * e..(t + 1) * e;
            ro.obs
                .extend(b.states[r.clone()].iter().map(|&s| s as usize));
            ro.goals
                .extend(b.goals[r.clone()].iter().map(|&g| goal_opt(g)));
            ro.actions
                .extend(b.actions[r.clone()].iter().map(|&a| a as usize));
            ro.rewards.extend_from_slice(&b.rewards[r.clone()]);
            ro.dones.extend_from_slice(&b.dones[r.clone()]);
            ro.next_obs
                .extend(b.next_states[r.clone()].iter().map(|&s| s as usize));
            if logp {
                ro.behaviour_logp
                    .extend_from_slice(&b.behaviour_log_probs[r]);
            }
        }
    }
    for b in batches {
        ro.last_obs
            .extend(b.last_states.iter().map(|&s| s as usize));
        ro.last_goals
            .extend(b.last_goals.iter().map(|&g| goal_opt(g)));
        ro.episode_returns.extend_from_slice(&b.episode_returns);
    }
    Ok(ro)
}

impl PolicyWeights {
    /// Builds the message from network parameters (checksum computed).
    pub fn from_params(p: &Params) -> PolicyWeights {
        PolicyWeights::from_owned_params(p.clone())
    }

    /// As [`Self::from_params`], moving the data instead of copying it (a
    /// weights message is ~1 MB and on every policy update's critical path).
    pub fn from_owned_params(p: Params) -> PolicyWeights {
        let checksum = p.checksum();
        PolicyWeights::with_checksum(p, checksum)
    }

    /// As [`Self::from_owned_params`] with the checksum of `p` computed
    /// by the caller (the learner computes it beside its finite check).
    pub fn with_checksum(p: Params, checksum: u64) -> PolicyWeights {
        PolicyWeights {
            layout: p.layout.name().to_string(),
            shapes: p
                .shapes
                .0
                .iter()
                .map(|&(r, c)| LayerShape {
                    rows: r as u32,
                    cols: c as u32,
                })
                .collect(),
            checksum,
            data: p.data,
            ..Default::default()
        }
    }

    /// As [`Self::with_checksum`], the values in half precision
    /// (`data_f16`; `data` empty): each of `p`'s rounded to binary16;
    /// the checksum is of the rounded values as a receiver widens them.
    /// `Err` names the first value that is not finite once rounded (beyond
    /// ±65504 a value becomes ±inf).
    pub fn half_precision(p: Params) -> Result<PolicyWeights, (usize, f32)> {
        let bits = crate::nn::precision::to_f16_bits(&p.data);
        let wide = crate::nn::precision::widen(&bits);
        if let Some(i) = wide.iter().position(|x| !x.is_finite()) {
            return Err((i, p.data[i]));
        }
        let checksum = Params::checksum_of(&wide);
        let mut w = PolicyWeights::with_checksum(
            Params {
                data: Vec::new(),
                ..p
            },
            checksum,
        );
        w.data_f16 = bits;
        Ok(w)
    }

    /// The values a receiver acts on: `data`, or `data_f16` widened.
    fn values(&self) -> Result<std::borrow::Cow<'_, [f32]>, WireError> {
        let data = std::borrow::Cow::Borrowed(self.data.as_slice());
        super::acted_values(data, &self.data_f16)
            .map(|(values, _)| values)
            .map_err(|(data, half)| WireError::TwoPrecisions {
                version: self.policy_version,
                data,
                half,
            })
    }

    /// The parameters, if the checksum and the data length agree with the
    /// shapes; the error says which check failed.
    pub fn to_params(&self) -> Result<Params, WireError> {
        let shapes = shape_list(&self.shapes);
        let layout = layout_of(self.policy_version, &self.layout)?;
        let data = self.values()?;
        check_weights(self.policy_version, &shapes, &data, self.checksum)?;
        Ok(Params {
            shapes,
            data: data.into_owned(),
            layout,
        })
    }

    /// As [`Self::to_params`], moving the data out (left empty).
    pub fn take_params(&mut self) -> Result<Params, WireError> {
        if !self.data_f16.is_empty() {
            return self.to_params();
        }
        let shapes = shape_list(&self.shapes);
        let layout = layout_of(self.policy_version, &self.layout)?;
        check_weights(self.policy_version, &shapes, &self.data, self.checksum)?;
        Ok(Params {
            shapes,
            data: std::mem::take(&mut self.data),
            layout,
        })
    }
}

impl WeightsView<'_> {
    /// Copies the parameters out, if the checksum and shapes agree.
    pub fn to_params(&self) -> Result<Params, WireError> {
        let shapes = shape_list(&self.shapes);
        let layout = self.layout()?;
        check_weights(self.head.policy_version, &shapes, &self.data, self.checksum)?;
        Ok(Params {
            shapes,
            data: self.data.to_vec(),
            layout,
        })
    }

    /// The layout the data is in, if it is one this build knows.
    pub fn layout(&self) -> Result<Layout, WireError> {
        layout_of(self.head.policy_version, &self.head.layout)
    }

    /// The layer shapes, as a network states them.
    pub fn layer_shapes(&self) -> Shapes {
        shape_list(&self.shapes)
    }

    /// The checks of [`PolicyWeights::take_params`] (`shapes` is
    /// [`Self::layer_shapes`]), on the data where it lies.
    pub fn check(&self, shapes: &Shapes) -> Result<(), WireError> {
        self.layout()?;
        check_weights(self.head.policy_version, shapes, &self.data, self.checksum)
    }

    /// The whole message, copied out. Half-precision values arrive
    /// widened in `data`, and the checksum is of those: the copy carries
    /// them as float32.
    pub fn to_weights(&self) -> PolicyWeights {
        let (shapes, data) = (self.shapes.clone(), self.data.to_vec());
        PolicyWeights::from_head(self.head.clone(), shapes, data, self.checksum)
    }
}

fn layout_of(version: u64, name: &str) -> Result<Layout, WireError> {
    Layout::parse(name).ok_or_else(|| WireError::Layout {
        version,
        found: name.to_string(),
    })
}

fn shape_list(shapes: &[LayerShape]) -> Shapes {
    Shapes(
        shapes
            .iter()
            .map(|s| (s.rows as usize, s.cols as usize))
            .collect(),
    )
}

/// What a receiver checks before it acts on weights: the data fits the
/// layer shapes, matches its checksum, and every value is finite.
fn check_weights(
    version: u64,
    shapes: &Shapes,
    data: &[f32],
    checksum: u64,
) -> Result<(), WireError> {
    if shapes.len() != data.len() {
        return Err(WireError::WeightsLength {
            version,
            shapes: shapes.clone(),
            need: shapes.len(),
            have: data.len(),
        });
    }
    let actual = Params::checksum_of(data);
    if actual != checksum {
        return Err(WireError::Checksum {
            version,
            stated: checksum,
            actual,
        });
    }
    let count = data.iter().filter(|x| !x.is_finite()).count();
    if count > 0 {
        return Err(WireError::NotFinite { version, count });
    }
    Ok(())
}
