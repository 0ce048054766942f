//! evaluator node: on weights the learner marked `evaluate` (step 0, every
//! `eval_every` steps, the phase's last weights) runs the evaluation
//! episodes (SPEC §1.3) and publishes the result, once per version.
//! Each phase is evaluated on its own reward (the intrinsic map or the
//! goal's); weights of a phase the run does not have are dropped and
//! counted.

mod episodes;

pub use episodes::{eval_env, evaluate_params};

use super::node::{Node, Stream};
use super::params::WirePhase;
use super::runtime::{Awaiting, NodeState, Runtime};
use super::{NodeCtx, NodeKind};
use crate::gridworld::rewards::{goal_reward, GoalReward};
use crate::gridworld::Gridworld;
use crate::msgs::{EmpowermentMap, EvalResult, Message, PolicyWeights, Time, WeightsHead};
use crate::rl::agent::{Agent, PhaseReward};
use crate::rl::env::{Task, VecEnv};
use crate::rl::seeds::JobKind;
use crate::transport::{Publisher, RawSubscriber, Subscriber};
use anyhow::Result;

pub fn run(ctx: &NodeCtx) -> Result<()> {
    super::node::run::<EvalNode>(ctx)
}

/// What the evaluator does with one request.
enum Handled {
    /// Evaluated, answered again, or dropped.
    Next,
    /// To be looked at again once something changed (the learner's status
    /// or the empowerment map came).
    Hold(Vec<u8>),
    /// The run is over.
    Done,
}

/// The evaluator's state: its phase's agent and environments, and what it
/// answered last.
struct Evaluator<'a> {
    ctx: &'a NodeCtx,
    world: Gridworld,
    goal: usize,
    out: Publisher<EvalResult>,
    intrinsic: Option<Vec<f64>>,
    extrinsic: Vec<f64>,
    state: Option<(String, Agent, VecEnv, JobKind)>,
    last: Option<(u64, Time)>,
    /// The result published for `last`: the answer when those weights
    /// come again (the learner lacks the result).
    answer: Option<EvalResult>,
    /// Weights of another run, publisher or phase: dropped, counted.
    foreign: u64,
    stale: u64,
}

/// The evaluator node: the evaluator and what it reads.
struct EvalNode<'a> {
    e: Evaluator<'a>,
    /// Weights, decoded only at evaluation points.
    policy: Box<dyn RawSubscriber>,
    emp: Subscriber<EmpowermentMap>,
}

impl<'a> Node<'a> for EvalNode<'a> {
    const KIND: NodeKind = NodeKind::Evaluator;

    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        let world = ctx.world()?;
        let goal = ctx.goal(&world)?;
        let t = ctx.transport.as_ref();
        let topics = ctx.topics();
        Ok(EvalNode {
            policy: t.subscriber(&topics.policy())?,
            emp: Subscriber::filtered(
                t,
                topics.empowerment_map(),
                ctx.filter(&[NodeKind::Reward]),
            )?,
            e: Evaluator {
                ctx,
                out: Publisher::new(t, topics.eval(), &ctx.params.run.run_id, &ctx.name)?,
                intrinsic: None,
                extrinsic: goal_reward(&world, goal, GoalReward::Dense),
                world,
                goal,
                state: None,
                last: None,
                answer: None,
                foreign: 0,
                stale: 0,
            },
        })
    }

    fn streams(&mut self) -> Vec<Stream> {
        vec![Stream {
            label: "eval",
            matched: self.e.out.matched(),
            expected: self
                .e
                .ctx
                .consumers(&[NodeKind::Learner, NodeKind::Recorder]),
        }]
    }

    fn serve(self, rt: &mut Runtime) -> Result<()> {
        serve(self, rt)
    }
}

fn serve(n: EvalNode, rt: &mut Runtime) -> Result<()> {
    let EvalNode {
        mut e,
        mut policy,
        mut emp,
    } = n;
    // A request waiting for the learner's status or the empowerment map.
    let mut held: Option<Vec<u8>> = None;
    loop {
        if let Some(m) = emp.try_recv()? {
            if e.intrinsic.is_none() {
                rt.set(|s| s.awaiting = None);
            }
            e.intrinsic = Some(m.reward);
        }
        let newest = e.newest(rt, policy.as_mut())?;
        let Some(bytes) = newest.or_else(|| held.take()) else {
            if rt.stopped() {
                return Ok(());
            }
            rt.wait(None)?;
            continue;
        };
        match e.handle(rt, bytes)? {
            Handled::Next => {}
            Handled::Hold(bytes) => {
                held = Some(bytes);
                if rt.stopped() {
                    return Ok(());
                }
                rt.wait(None)?;
            }
            Handled::Done => break,
        }
    }
    rt.end_stream("eval", &mut e.out, &[]);
    Ok(())
}

impl Evaluator<'_> {
    /// The newest weights to evaluate (or the end), looked at in place:
    /// only those are copied out; the others (all but a few) are 1 MB each.
    fn newest(&mut self, rt: &Runtime, policy: &mut dyn RawSubscriber) -> Result<Option<Vec<u8>>> {
        let run = &self.ctx.params.run;
        let learners = self.ctx.filter(&[NodeKind::Learner]);
        let mut newest = None;
        let foreign = &mut self.foreign;
        while policy.try_recv_with(&mut |b| match WeightsHead::peek(b) {
            Some(h) if learners.reject(&h.header).is_none() => {
                let train = matches!(run.wire_phase(&h.phase), Some(WirePhase::Train(_)));
                newest = (h.evaluate || !train).then(|| b.to_vec());
            }
            _ => *foreign += 1,
        })? {}
        rt.dropped("policy", self.foreign);
        Ok(newest)
    }

    /// Weights to evaluate: evaluated once per version (a repeat is
    /// answered with the same result), unless older than what the learner
    /// waits for (a replay: a DDS late joiner may be sent a writer's
    /// history, evaluated long ago).
    fn handle(&mut self, rt: &Runtime, bytes: Vec<u8>) -> Result<Handled> {
        let (ctx, run) = (self.ctx, &self.ctx.params.run);
        let Some(w) = WeightsHead::peek(&bytes) else {
            return Ok(Handled::Next);
        };
        let phase = match run.wire_phase(&w.phase) {
            Some(WirePhase::Done) => return Ok(Handled::Done),
            Some(WirePhase::Train(p)) => p,
            None => {
                self.foreign += 1;
                rt.dropped("policy", self.foreign);
                return Ok(Handled::Next);
            }
        };
        let key = (w.policy_version, w.header.stamp.clone());
        if !w.evaluate {
            return Ok(Handled::Next);
        }
        if self.last.as_ref() == Some(&key) {
            if let Some(r) = self.answer.as_ref().filter(|r| r.policy_version == key.0) {
                self.out.resend(r)?;
            }
            return Ok(Handled::Next);
        }
        let awaited = rt
            .peers
            .values()
            .filter(|p| p.status.kind == NodeKind::Learner)
            .find_map(|p| p.status.awaiting_eval);
        if awaited.is_none() && !ctx.nodes_of(&[NodeKind::Learner]).is_empty() {
            // Not heard from the learner yet (this evaluator just started):
            // hold the weights until its status says which it waits for.
            return Ok(Handled::Hold(bytes));
        }
        if awaited.is_some_and(|a| w.policy_version < a) {
            self.last = Some(key);
            self.stale += 1;
            rt.dropped("policy (stale)", self.stale);
            return Ok(Handled::Next);
        }
        if phase.reward == PhaseReward::Intrinsic && self.intrinsic.is_none() {
            // The reward node publishes the map once, latched: wait for it
            // (and say so: if it was lost, the reward node sends it again).
            rt.set(|s| s.awaiting = Some(Awaiting::EmpowermentMap));
            return Ok(Handled::Hold(bytes));
        }
        self.last = Some(key);
        if rt.state() == NodeState::Ready {
            rt.set_state(NodeState::Running, "");
        }
        if self.enter_phase(&w.phase, phase.reward) {
            self.evaluate(&bytes, &w)?;
        }
        Ok(Handled::Next)
    }

    /// The phase's agent and environments (kept while the phase lasts);
    /// `false` if its reward map does not fit the world.
    fn enter_phase(&mut self, name: &str, reward: PhaseReward) -> bool {
        if self.state.as_ref().is_some_and(|s| s.0 == name) {
            return true;
        }
        let run = &self.ctx.params.run;
        let map = if reward == PhaseReward::Intrinsic {
            self.intrinsic.clone().unwrap_or_default()
        } else {
            self.extrinsic.clone()
        };
        if map.len() != self.world.num_states() {
            self.ctx
                .log("empowerment map does not match the world; skipping".to_string());
            return false;
        }
        let task = Task {
            goal: (reward == PhaseReward::Goal).then_some(self.goal),
            reward: map,
        };
        let job = JobKind::of_phase(reward, self.goal);
        let env = eval_env(run, &self.world, task, job);
        let agent = Agent::new(run.algorithm, run.configs(), &self.world, run.seed);
        self.state = Some((name.to_string(), agent, env, job));
        true
    }

    /// Decodes the weights, runs the evaluation episodes, publishes the
    /// result (refused weights are logged, not answered).
    fn evaluate(&mut self, bytes: &[u8], w: &WeightsHead) -> Result<()> {
        let run = &self.ctx.params.run;
        let (_, agent, env, job) = self.state.as_mut().expect("a phase to evaluate in");
        let r = PolicyWeights::decode(bytes)
            .map_err(|e| e.to_string())
            .and_then(|mut full| full.take_params().map_err(|e| e.to_string()))
            .and_then(|p| {
                evaluate_params(agent, env, run, &p, w.phase_env_steps, *job)
                    .map_err(|e| e.to_string())
            });
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                self.ctx
                    .log(format!("rejected weights v{}: {e}", w.policy_version));
                return Ok(());
            }
        };
        let mut result = EvalResult {
            policy_version: w.policy_version,
            env_steps: w.env_steps,
            phase_env_steps: w.phase_env_steps,
            phase: w.phase.clone(),
            episodes: run.eval_episodes as u32,
            mean_return: r.mean_return,
            optimal_return: r.optimal_return,
            fraction_of_optimal: r.fraction_of_optimal,
            success_rate: r.success_rate,
            episode_length: r.episode_length,
            ..Default::default()
        };
        self.out.publish(&mut result)?;
        self.answer = Some(result);
        Ok(())
    }
}
