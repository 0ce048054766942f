//! The node pipeline end to end: multi-process launches over iceoryx2 and
//! ros2 (localhost-only) run a tiny pre-train → fine-tune, and the bag
//! holds every topic with the expected counts, no sequence gaps, and
//! messages that decode back into the structs. Plus bad input: unknown
//! keys, and weights that must be rejected while the node keeps running.

mod common;
use common::InTime;
use empower::msgs::convert::ValidBatch;

use empower::bag::{info, read_bag};
use empower::msgs::*;
use std::path::{Path, PathBuf};
use std::process::Command;

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce
    goal: [11, 11]
    seed: 3
    phases:
      - {name: pretrain, steps: 4096}
      - {name: finetune, steps: 2048, init: pretrain}
    env: {num_envs: 4, episode_length: 8, use_map_start: true}
    reinforce: {hidden: [16, 16], steps_per_update: 8}
    eval_every: 1024
    eval_episodes: 3
learner:
  ros__parameters:
    checkpoint_every: 16
"#;

fn launch_file(dir: &Path, transport: &str, params: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("params.yaml"), params).unwrap();
    let text = format!(
        "run_id: tiny\nruns_dir: {}\ntransport: {transport}\nparams: params.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0}}\n  - node: {{exec: learner}}\n",
        dir.join("runs").display()
    );
    let f = dir.join("launch.yaml");
    std::fs::write(&f, text).unwrap();
    f
}

/// `intrinsic`: the phase that trains on the intrinsic reward.
fn check_bag(bag: &Path, ns: &str, intrinsic: &str) {
    let (msgs, truncated) = read_bag(bag).unwrap();
    assert!(truncated.is_none(), "bag complete: {truncated:?}");
    let (topics, _) = info(&msgs);
    let count = |t: &str| {
        let t = t.replacen("/empower", ns, 1);
        topics.iter().find(|i| i.topic == t).map_or(0, |i| i.count)
    };
    let policy = format!("{ns}/policy");
    // 4096 + 2048 steps at 32 per update.
    assert_eq!(count("/empower/stats"), 192);
    // Evaluations at 0, 1024, …, 4096 and 0, 1024, 2048.
    assert_eq!(count("/empower/eval"), 8);
    assert_eq!(count("/empower/grid_map"), 1);
    assert_eq!(count("/empower/empowerment_map"), 1);
    // The standard views: the map and the empowerment map once, the visits
    // at least at the end.
    assert_eq!(count("/empower/map"), 1);
    assert_eq!(count("/empower/empowerment_grid"), 1);
    assert!(count("/empower/visits") >= 1);
    // One batch per weights message; each phase's last weights may or may
    // not be acted on before the next phase's arrive.
    let raw = count("/empower/transitions/raw");
    assert!((192..=194).contains(&raw), "raw batches {raw}");
    assert_eq!(count("/empower/transitions/rewarded"), raw);
    // Every evaluated version's weights, plus the final `done`.
    assert_eq!(count("/empower/policy"), 9);
    for t in &topics {
        if t.topic != policy {
            assert_eq!(t.gaps, 0, "sequence gaps on {}", t.topic);
        }
    }
    // Everything decodes, and carries the run id.
    for m in &msgs {
        let run_id = match m.ros_type.as_str() {
            "empower_msgs/msg/PolicyWeights" => {
                PolicyWeights::decode(&m.data).unwrap().header.run_id
            }
            "empower_msgs/msg/TransitionBatch" => {
                let b = TransitionBatch::decode(&m.data).unwrap();
                ValidBatch::check(b.clone(), usize::MAX).unwrap();
                b.header.run_id
            }
            "empower_msgs/msg/EvalResult" => EvalResult::decode(&m.data).unwrap().header.run_id,
            "empower_msgs/msg/TrainStats" => TrainStats::decode(&m.data).unwrap().header.run_id,
            "empower_msgs/msg/GridMap" => GridMap::decode(&m.data).unwrap().header.run_id,
            "empower_msgs/msg/EmpowermentMap" => {
                EmpowermentMap::decode(&m.data).unwrap().header.run_id
            }
            "nav_msgs/msg/OccupancyGrid" => {
                let g = OccupancyGrid::decode(&m.data).unwrap();
                assert_eq!(g.info.width * g.info.height, g.data.len() as u32);
                assert_eq!(g.header.frame_id, "map");
                assert!(g.data.iter().all(|&v| (0..=100).contains(&v)));
                continue;
            }
            "diagnostic_msgs/msg/DiagnosticArray" => {
                let a = DiagnosticArray::decode(&m.data).unwrap();
                let s = a.status.iter().find(|s| s.get("run_id") == Some("tiny"));
                s.expect("only this run's statuses")
                    .get("run_id")
                    .unwrap()
                    .to_string()
            }
            other => panic!("unexpected type {other}"),
        };
        assert_eq!(run_id, "tiny");
    }
    // The lifecycle is on the wire: every node's statuses, each working
    // node seen running.
    let mut states: std::collections::BTreeMap<String, std::collections::BTreeSet<String>> =
        Default::default();
    for m in msgs.iter().filter(|m| m.topic == "/diagnostics") {
        for st in DiagnosticArray::decode(&m.data).unwrap().status {
            states
                .entry(st.get("node").unwrap().to_string())
                .or_default()
                .insert(st.get("state").unwrap().to_string());
        }
    }
    let names: Vec<&str> = states.keys().map(|s| s.as_str()).collect();
    assert_eq!(
        names,
        ["env_0", "evaluator", "learner", "recorder", "reward"]
    );
    for n in ["env_0", "evaluator", "learner", "reward"] {
        assert!(states[n].contains("running"), "{n}: {:?}", states[n]);
    }
    // Rewarded batches carry the reward kind of their phase.
    let mut of_intrinsic = 0;
    for m in msgs
        .iter()
        .filter(|m| m.topic == format!("{ns}/transitions/rewarded"))
    {
        let b = TransitionBatch::decode(&m.data).unwrap();
        let want = if b.phase == intrinsic {
            of_intrinsic += 1;
            TransitionBatch::REWARD_INTRINSIC
        } else {
            TransitionBatch::REWARD_EXTRINSIC
        };
        assert_eq!(b.reward_kind, want, "phase {}", b.phase);
    }
    assert!(of_intrinsic >= 128, "{of_intrinsic} batches of {intrinsic}");
}

fn run_launch(transport: &str, ns: &str, tag: &str) {
    run_launch_with(transport, ns, tag, PARAMS, "pretrain");
}

fn run_launch_with(transport: &str, ns: &str, tag: &str, params: &str, intrinsic: &str) {
    let dir = std::env::temp_dir().join(format!("empower_pipeline_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let f = launch_file(&dir, transport, params);
    let out = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["launch", "--quiet"])
        .arg(&f)
        .output_in_time()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let logs: String = std::fs::read_dir(dir.join("runs/tiny/logs"))
        .map(|d| {
            d.flatten()
                .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        out.status.success(),
        "launch failed:\n{stdout}\n{}\n{logs}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("finished"), "{stdout}");
    check_bag(&dir.join("runs/tiny/run.mcap"), ns, intrinsic);
    // The launcher drew the learning curves.
    assert!(dir.join("runs/tiny/curves.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn multi_process_launch_over_iceoryx2() {
    run_launch("{kind: iceoryx2, namespace: /tiny_iox}", "/tiny_iox", "iox");
}

#[test]
fn multi_process_launch_over_ros2_localhost() {
    run_launch(
        "{kind: ros2, namespace: /tiny_ros2, domain_id: 91, localhost_only: true}",
        "/tiny_ros2",
        "ros2",
    );
}

/// Also: a phase's `reward` decides what it trains on, not its name (here
/// the phase named `pretrain` is the goal phase).
#[test]
fn in_process_launch_over_local_threads() {
    let params = PARAMS.replace(
        "      - {name: pretrain, steps: 4096}\n      - {name: finetune, steps: 2048, init: pretrain}",
        "      - {name: warmup, steps: 4096, reward: intrinsic}\n      - {name: pretrain, steps: 2048, init: warmup, reward: goal}",
    );
    assert_ne!(params, PARAMS);
    run_launch_with(
        "{kind: local, namespace: /tiny_local}",
        "/tiny_local",
        "local",
        &params,
        "warmup",
    );
}

#[test]
fn unknown_keys_are_named() {
    use empower::nodes::params::NodeParams;
    let e = NodeParams::parse(
        "/**:\n  ros__parameters: {map: small, colour: red}\n",
        "p.yaml",
        "env",
        "env_0",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`colour`") && e.contains("p.yaml") && e.contains("valid keys"),
        "{e}"
    );
    assert!(e.contains("num_workers"), "lists the valid keys: {e}");
    // A node section without ros__parameters.
    let e = NodeParams::parse("env: {map: small}\n", "p.yaml", "env", "env")
        .unwrap_err()
        .to_string();
    assert!(e.contains("ros__parameters"), "{e}");
    // Launch files.
    let dir = std::env::temp_dir().join(format!("empower_keys_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("params.yaml"), PARAMS).unwrap();
    let e = empower::launch::plan_text(
        "run_id: x\nparams: params.yaml\nlaunch:\n  - node: {exec: learner, respwan: true}\n",
        "l.yaml",
        &dir,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("respwan") && e.contains("l.yaml"), "{e}");
    let e = empower::launch::plan_text("run_id: x\nlanuch: []\n", "l.yaml", &dir, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("lanuch"), "{e}");
    let e = empower::launch::plan_text(
        "run_id: x\nparams: params.yaml\nlaunch:\n  - node: {exec: learner, param: [{name: gaol, value: [1, 1]}]}\n",
        "l.yaml",
        &dir,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`gaol`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Weights of the architecture `params` ask for, from a fresh agent like
/// an env worker's own.
fn good_weights(params: &empower::nodes::params::NodeParams) -> PolicyWeights {
    let world = empower::gridworld::Gridworld::new(
        empower::gridworld::Map::load("four_rooms").unwrap(),
        0.0,
    )
    .unwrap();
    let agent =
        empower::rl::agent::on_policy(params.run.algorithm, params.run.configs(), &world, 1)
            .unwrap();
    PolicyWeights::from_params(&agent.export_policy())
}

/// An env node `env_0` on the local bus `bus`, with `params` (its thread
/// is the test's to start).
fn local_env(
    bus: &empower::transport::local::LocalTransport,
    params: &empower::nodes::params::NodeParams,
) -> empower::nodes::NodeCtx {
    let mut p = params.clone();
    p.run.transport.kind = empower::nodes::params::TransportKind::Local;
    empower::nodes::NodeCtx {
        name: "env_0".into(),
        params: p,
        transport: std::sync::Arc::new(bus.handle()),
        stop: std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
        started: std::time::Instant::now(),
        log_file: None,
    }
}

/// Waits until env_0's status on `diag` counts `n` dropped weights
/// messages: the node has read (and refused) each one sent so far.
fn await_dropped(diag: &mut empower::transport::Subscriber<DiagnosticArray>, n: u64) {
    let t0 = std::time::Instant::now();
    loop {
        assert!(
            t0.elapsed() < common::DEADLINE,
            "env_0 reports {n} dropped weights"
        );
        let Some(a) = diag
            .recv_timeout(std::time::Duration::from_millis(100))
            .unwrap()
        else {
            continue;
        };
        let statuses = a
            .status
            .iter()
            .map(|s| empower::nodes::status::RunStatus::from_msg(s).unwrap());
        for s in statuses.filter(|s| s.node == "env_0") {
            let got = s.dropped.get("policy").copied().unwrap_or(0);
            assert!(got <= n, "env_0 dropped {got} weights, expected {n}");
            if got == n {
                return;
            }
        }
    }
}

#[test]
fn env_node_rejects_bad_weights_and_keeps_running() {
    use empower::nodes::env;
    use empower::nodes::params::NodeParams;
    use empower::transport::local::LocalTransport;
    use empower::transport::topics::Topics;
    use empower::transport::{Publisher, Subscriber, Transport};
    use std::time::Duration;
    let bus = LocalTransport::new();
    let params = NodeParams::parse(PARAMS, "p.yaml", "env", "env_0").unwrap();
    let ctx = local_env(&bus, &params);
    let topics = Topics::default();
    let mut batches = Subscriber::<TransitionBatch>::new(&bus, topics.transitions_raw()).unwrap();
    let run_id = params.run.run_id.clone();
    let mut weights =
        Publisher::<PolicyWeights>::new(&bus, topics.policy(), &run_id, "learner").unwrap();
    let mut foreign =
        Publisher::<PolicyWeights>::new(&bus, topics.policy(), "another_run", "learner").unwrap();
    let mut raw = bus.publisher(&topics.policy()).unwrap();
    let mut diag = Subscriber::<DiagnosticArray>::new(&bus, Topics::diagnostics()).unwrap();
    let stop = ctx.stop.clone();
    let h = std::thread::spawn(move || env::run(&ctx));
    let good = good_weights(&params);
    // The topic keeps the newest only: each bad message is sent once the
    // node has counted the one before as dropped.
    let mut dropped = 0;
    let mut refused = |diag: &mut Subscriber<DiagnosticArray>| {
        dropped += 1;
        await_dropped(diag, dropped);
    };
    let send = |w: &PolicyWeights, v: u64, p: &mut Publisher<PolicyWeights>| {
        let mut w = w.clone();
        w.policy_version = v;
        w.phase = "pretrain".into();
        p.publish(&mut w).unwrap();
    };
    // Wrong checksum, wrong shapes, non-finite values (with a checksum that
    // matches them), truncated bytes, garbage.
    let mut bad = good.clone();
    bad.checksum ^= 1;
    send(&bad, 1, &mut weights);
    refused(&mut diag);
    for v in [f32::NAN, f32::INFINITY] {
        let mut bad = good.clone();
        bad.data[7] = v;
        bad.checksum = empower::nn::Params::checksum_of(&bad.data);
        send(&bad, 1, &mut weights);
        refused(&mut diag);
    }
    let mut bad = good.clone();
    bad.shapes[0].rows += 1;
    send(&bad, 2, &mut weights);
    refused(&mut diag);
    let mut shapes_bad = PolicyWeights::from_params(&empower::nn::Params {
        shapes: empower::nn::Shapes(vec![(3, 3)]),
        data: vec![0.0; 9],
        layout: empower::nn::Layout::Mlp,
    });
    shapes_bad.phase = "pretrain".into();
    send(&shapes_bad, 3, &mut weights);
    refused(&mut diag);
    let bytes = good.encode();
    raw.publish(&bytes[..bytes.len() - 100]).unwrap();
    refused(&mut diag);
    raw.publish(b"\x00\x01\x00\x00garbage").unwrap();
    refused(&mut diag);
    // Good weights of the run's learner, of a phase the run does not have.
    let mut unknown = good.clone();
    unknown.policy_version = 6;
    unknown.phase = "warmup".into();
    weights.publish(&mut unknown).unwrap();
    refused(&mut diag);
    // Good weights of another run, and a `done` of another run.
    send(&good, 5, &mut foreign);
    refused(&mut diag);
    let mut done = PolicyWeights {
        phase: "done".into(),
        ..Default::default()
    };
    foreign.publish(&mut done).unwrap();
    refused(&mut diag);
    assert!(
        batches.try_recv().unwrap().is_none(),
        "no batch from bad, foreign or unknown-phase weights"
    );
    // The node is alive: good weights give exactly one batch of that version.
    send(&good, 4, &mut weights);
    let b = batches
        .recv_timeout(Duration::from_secs(5))
        .unwrap()
        .expect("a batch");
    assert_eq!(b.policy_version, 4);
    assert_eq!(b.len(), 4 * 8);
    assert!(batches
        .recv_timeout(Duration::from_millis(200))
        .unwrap()
        .is_none());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    h.join().unwrap().unwrap();
}

/// An env worker whose thread is a pool worker (as in its own process)
/// checks weights beside importing them within a phase: weights that fail
/// the check (a wrong checksum; a NaN under a matching checksum) arriving
/// mid-phase give no batch and leave no trace, the worker's batches of the
/// good weights around them equal those of a worker that never saw them.
#[test]
fn a_pooled_env_worker_leaves_no_trace_of_bad_weights() {
    use empower::nodes::env;
    use empower::nodes::params::NodeParams;
    use empower::transport::local::LocalTransport;
    use empower::transport::topics::Topics;
    use empower::transport::{Publisher, Subscriber};
    use std::sync::atomic::Ordering;
    use std::time::Duration;
    let params = NodeParams::parse(PARAMS, "p.yaml", "env", "env_0").unwrap();
    let good = good_weights(&params);
    let mut bad_sum = good.clone();
    bad_sum.checksum ^= 1;
    let mut nan = good.clone();
    nan.data[7] = f32::NAN;
    nan.checksum = empower::nn::Params::checksum_of(&nan.data);
    // (weights, whether a batch must follow), in order, versions 1, 2, ...
    let run = |seq: &[(&PolicyWeights, bool)]| -> Vec<TransitionBatch> {
        let bus = LocalTransport::new();
        let ctx = local_env(&bus, &params);
        let p = ctx.params.clone();
        let topics = Topics::default();
        let mut batches =
            Subscriber::<TransitionBatch>::new(&bus, topics.transitions_raw()).unwrap();
        let mut weights =
            Publisher::<PolicyWeights>::new(&bus, topics.policy(), &p.run.run_id, "learner")
                .unwrap();
        let mut diag = Subscriber::<DiagnosticArray>::new(&bus, Topics::diagnostics()).unwrap();
        let mut dropped = 0;
        let stop = ctx.stop.clone();
        let h = std::thread::spawn(move || {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap();
            pool.install(|| env::run(&ctx))
        });
        let mut got = Vec::new();
        for (i, (w, acted)) in seq.iter().enumerate() {
            let mut w = (*w).clone();
            w.policy_version = i as u64 + 1;
            w.phase = "pretrain".into();
            weights.publish(&mut w).unwrap();
            if *acted {
                let b = batches
                    .recv_timeout(Duration::from_secs(5))
                    .unwrap()
                    .expect("a batch");
                assert_eq!(b.policy_version, i as u64 + 1);
                got.push(b);
            } else {
                // Taken and refused before the next is sent (the topic
                // keeps the newest only), and no batch of them.
                dropped += 1;
                await_dropped(&mut diag, dropped);
                assert!(batches.try_recv().unwrap().is_none());
            }
        }
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap().unwrap();
        got
    };
    let with_bad = run(&[
        (&good, true),
        (&bad_sum, false),
        (&nan, false),
        (&good, true),
    ]);
    let clean = run(&[(&good, true), (&good, true)]);
    let body = |b: &TransitionBatch| (b.states.clone(), b.actions.clone(), b.next_states.clone());
    assert_eq!(with_bad.len(), 2);
    assert_eq!(body(&with_bad[0]), body(&clean[0]));
    assert_eq!(body(&with_bad[1]), body(&clean[1]));
}

#[test]
fn a_restarted_learner_resumes_from_its_checkpoint() {
    use empower::nodes::params::{NodeParams, TransportKind};
    use empower::nodes::{env, learner, reward, NodeCtx, NodeKind};
    use empower::transport::local::LocalTransport;
    use empower::transport::topics::Topics;
    use empower::transport::Subscriber;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};
    let dir = std::env::temp_dir().join(format!("empower_resume_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let bus = LocalTransport::new();
    let ctx = |kind: &str, name: &str, stop: &Arc<AtomicBool>| {
        let mut p = NodeParams::parse(PARAMS, "p.yaml", kind, name).unwrap();
        p.run.transport.kind = TransportKind::Local;
        p.run.run_dir = dir.display().to_string();
        // No evaluator in this run's graph: the learner does not wait for one.
        p.run.nodes = [
            ("reward", NodeKind::Reward),
            ("env_0", NodeKind::Env),
            ("learner", NodeKind::Learner),
        ]
        .into_iter()
        .map(|(n, k)| (n.to_string(), k))
        .collect();
        NodeCtx {
            name: name.into(),
            params: p,
            transport: Arc::new(bus.handle()),
            stop: stop.clone(),
            started: Instant::now(),
            log_file: None,
        }
    };
    // A queue of one, reliable: the learner cannot publish the next stats
    // before this test took the last, so the test, not the scheduler,
    // decides where the first learner stops.
    let mut topic = Topics::default().stats();
    topic.qos.depth = 1;
    let mut stats = Subscriber::<TrainStats>::new(&bus, topic).unwrap();
    let others = Arc::new(AtomicBool::new(false));
    let (r, e) = (
        ctx("reward", "reward", &others),
        ctx("env", "env_0", &others),
    );
    let hr = std::thread::spawn(move || reward::run(&r));
    let he = std::thread::spawn(move || env::run(&e));
    let stop1 = Arc::new(AtomicBool::new(false));
    let l1 = ctx("learner", "learner", &stop1);
    let h1 = std::thread::spawn(move || learner::run(&l1));
    let next = |stats: &mut Subscriber<TrainStats>| {
        stats
            .recv_timeout(common::DEADLINE)
            .unwrap()
            .expect("stats")
    };
    // Let it pass 2048 steps, then stop it (a crash, as far as the run is
    // concerned: no `done` is published). It publishes at most one more
    // update's stats, taken here, before it sees the stop.
    while next(&mut stats).env_steps < 2048 {}
    stop1.store(true, Ordering::Relaxed);
    let mut stopped_at = 0;
    while !h1.is_finished() {
        if let Some(s) = stats.recv_timeout(Duration::from_millis(20)).unwrap() {
            stopped_at = s.env_steps;
        }
    }
    h1.join().unwrap().unwrap();
    assert!(stopped_at <= 2048 + 2 * 32, "stopped at {stopped_at}");
    while stats.try_recv().unwrap().is_some() {}
    let stop2 = Arc::new(AtomicBool::new(false));
    let l2 = ctx("learner", "learner", &stop2);
    let h2 = std::thread::spawn(move || learner::run(&l2));
    let first = next(&mut stats);
    // Checkpoints every 16 updates of 32 steps: resumed at a multiple of 512.
    assert!(
        first.env_steps > 512,
        "resumed, not restarted: {}",
        first.env_steps
    );
    assert_eq!(first.env_steps % 512, 32, "one update after a checkpoint");
    // Every stats message until the learner is done.
    let mut last = first;
    while !h2.is_finished() {
        if let Some(s) = stats.recv_timeout(Duration::from_millis(20)).unwrap() {
            last = s;
        }
    }
    while let Some(s) = stats.try_recv().unwrap() {
        last = s;
    }
    assert_eq!(last.env_steps, 4096 + 2048, "the run completes");
    assert_eq!(last.phase, "finetune");
    h2.join().unwrap().unwrap();
    he.join().unwrap().unwrap();
    hr.join().unwrap().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dqn_workers_stream_into_the_learners_replay() {
    let dir = std::env::temp_dir().join(format!("empower_pipeline_dqn_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let params = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: dqn_mlp
    goal: [11, 11]
    phases:
      - {name: pretrain, steps: 2048}
      - {name: finetune, steps: 1024, init: pretrain}
    env: {num_envs: 2, episode_length: 8}
    dqn: {hidden: [16], seed_steps: 64, eps_decay_steps: 1000}
    num_workers: 2
    eval_every: 512
    eval_episodes: 3
"#;
    std::fs::write(dir.join("params.yaml"), params).unwrap();
    let text = format!(
        "run_id: tiny\nruns_dir: {}\ntransport: {{kind: iceoryx2, namespace: /tiny_dqn}}\nparams: params.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0, param: [{{name: worker_id, value: 0}}]}}\n  - node: {{exec: env, name: env_1, param: [{{name: worker_id, value: 1}}]}}\n  - node: {{exec: learner}}\n",
        dir.join("runs").display()
    );
    let f = dir.join("launch.yaml");
    std::fs::write(&f, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["launch", "--quiet"])
        .arg(&f)
        .output_in_time()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (msgs, _) = read_bag(&dir.join("runs/tiny/run.mcap")).unwrap();
    let (topics, _) = info(&msgs);
    let count = |t: &str| topics.iter().find(|i| i.topic == t).map_or(0, |i| i.count);
    // 16 transitions per batch: the learner used exactly its budget.
    assert_eq!(count("/tiny_dqn/stats"), (2048 + 1024) / 16);
    assert_eq!(count("/tiny_dqn/eval"), 5 + 3);
    // Both workers contributed (off-policy: any version, this phase).
    let workers: std::collections::BTreeSet<u32> = msgs
        .iter()
        .filter(|m| m.topic == "/tiny_dqn/transitions/rewarded")
        .map(|m| TransitionBatch::decode(&m.data).unwrap().worker_id)
        .collect();
    assert_eq!(workers.len(), 2, "{workers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
