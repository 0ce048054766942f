//! Weights in half precision on the wire (`weights_precision: f16`): the
//! learner sends each weights version as binary16 (half the bytes), the
//! workers act on the rounded weights and send their behaviour
//! log-probabilities, the learner corrects for the difference, and the
//! record still replays: `bag verify` reproduces every recorded weight
//! (the replayed float32 weights, rounded as the learner rounded them) and
//! `bag eval` the recorded evaluations. An independent reader (Python's
//! mcap-ros2-support with CPython's binary16 codec) widens the recorded
//! halves to the same float32 bytes our receivers act on, and the Python
//! analysis example (rosbags, NumPy) reads them. Over iceoryx2 and over
//! ros2 (loopback only).

mod common;

use common::venv_python;
use empower::bag::read_bag;
use empower::msgs::*;
use std::path::{Path, PathBuf};
use std::process::Command;

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce_baseline
    goal: [11, 11]
    seed: 9
    num_workers: 2
    weights_precision: f16
    phases:
      - {name: pretrain, steps: 32768}
      - {name: finetune, steps: 16384, init: pretrain}
    env: {num_envs: 8, episode_length: 16, use_map_start: true}
    eval_every: 8192
    eval_episodes: 3
recorder:
  ros__parameters:
    weights_every: 4
"#;

fn launch(base: &Path, run_id: &str, transport: &str, params: &str) -> (bool, String, PathBuf) {
    std::fs::create_dir_all(base).unwrap();
    std::fs::write(base.join(format!("{run_id}.p.yaml")), params).unwrap();
    let f = base.join(format!("{run_id}.yaml"));
    let mut nodes = String::new();
    for n in ["recorder", "reward", "evaluator", "learner"] {
        nodes.push_str(&format!("  - node: {{exec: {n}}}\n"));
    }
    for w in 0..2 {
        nodes.push_str(&format!(
            "  - node: {{exec: env, name: env_{w}, param: [{{name: worker_id, value: {w}}}]}}\n"
        ));
    }
    std::fs::write(
        &f,
        format!(
            "run_id: {run_id}\nruns_dir: {}\ntransport: {transport}\nparams: {run_id}.p.yaml\nlaunch:\n{nodes}",
            base.join("runs").display()
        ),
    )
    .unwrap();
    let o = common::output(
        Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["launch", "--quiet", "--overwrite"])
            .arg(&f),
    );
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text, base.join("runs").join(run_id))
}

fn bag(args: &[&str], run: &Path) -> String {
    let o = common::output(
        Command::new(env!("CARGO_BIN_EXE_empower"))
            .arg("bag")
            .args(&args[..1])
            .arg(run)
            .args(&args[1..]),
    );
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "bag {args:?}: {text}");
    text
}

fn check(kind: &str, transport: &str) {
    let base = std::env::temp_dir().join(format!("empower_f16_{kind}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (ok, text, run) = launch(&base, "f16", transport, PARAMS);
    assert!(ok, "{kind}: {text}");
    let (msgs, truncated) = read_bag(&run.join("run.mcap")).unwrap();
    assert!(truncated.is_none());

    // Every weights version went out in half precision: half the bytes.
    let mut views = Vec::new();
    for m in msgs.iter().filter(|m| m.topic.ends_with("/policy")) {
        let w = PolicyWeights::decode(&m.data).unwrap();
        if w.phase == "done" {
            continue;
        }
        let n: usize = w.shapes.iter().map(|s| (s.rows * s.cols) as usize).sum();
        assert!(
            w.data.is_empty() && w.data_f16.len() == n,
            "{kind}: v{}",
            w.policy_version
        );
        assert!(
            m.data.len() < 2 * n + 1024,
            "{kind}: {} bytes for {n} values",
            m.data.len()
        );
        views.push((w.policy_version, w.header.seq, m.data.clone()));
    }
    assert!(views.len() >= 8, "{kind}: {} weights recorded", views.len());
    // Every batch carries what the learner corrects by.
    let batches: Vec<TransitionBatch> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/transitions/rewarded"))
        .map(|m| TransitionBatch::decode(&m.data).unwrap())
        .collect();
    assert!(!batches.is_empty());
    for b in &batches {
        assert_eq!(
            b.behaviour_log_probs.len(),
            b.states.len(),
            "{kind}: batch of v{}",
            b.policy_version
        );
    }

    let v = bag(&["verify"], &run);
    let recorded = views.len();
    assert!(
        v.contains(&format!(
            "{recorded} of {recorded} recorded weights reproduced"
        )),
        "{kind}: {v}"
    );
    check_eval(kind, &base, &run, &msgs);
    if let Some(py) = venv_python() {
        check_python(kind, &py, &base, &run, &views);
    } else {
        eprintln!("{kind}: no venv (EMPOWER_VENV): the Python reader is not run");
    }
    eprintln!("{kind}: {v}");
    let _ = std::fs::remove_dir_all(&base);
}

/// `bag eval` (the struct decoder's widening) gives the evaluator's
/// recorded results (the view decoder's) exactly.
fn check_eval(kind: &str, base: &Path, run: &Path, msgs: &[empower::bag::BagMessage]) {
    let csv = base.join("e.csv");
    bag(
        &["eval", "--out", base.join("e.png").to_str().unwrap()],
        run,
    );
    let recorded: std::collections::BTreeMap<u64, f64> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/eval"))
        .map(|m| EvalResult::decode(&m.data).unwrap())
        .filter(|e| e.phase != "pretrain")
        .map(|e| (e.policy_version, e.fraction_of_optimal))
        .collect();
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (v, f) = (col("policy_version"), col("fraction_of_optimal"));
    let mut matched = 0;
    for l in lines {
        let r: Vec<&str> = l.split(',').collect();
        if let Some(want) = recorded.get(&r[v].parse::<u64>().unwrap()) {
            assert_eq!(r[f].parse::<f64>().unwrap(), *want, "{kind}: {l}");
            matched += 1;
        }
    }
    assert!(
        matched >= 2 && matched == recorded.len(),
        "{kind}: {matched} of {recorded:?}"
    );
}

/// CPython's binary16 codec widens the recorded halves to the very float32
/// bytes our decoder hands the receivers (and hashes to the checksum).
fn check_python(kind: &str, py: &Path, base: &Path, run: &Path, views: &[(u64, u64, Vec<u8>)]) {
    let out = base.join("py");
    let o = common::output(
        Command::new(py)
            .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_weights.py"))
            .arg(run.join("run.mcap"))
            .arg(&out),
    );
    assert!(
        o.status.success(),
        "{kind}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let said: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        said["files"].as_u64(),
        Some(views.len() as u64),
        "{kind}: {said}"
    );
    // The analysis example (rosbags, NumPy) reads them too.
    let o = common::output(
        Command::new(py)
            .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/analysis.py"))
            .arg(run)
            .arg(base.join("curve.png")),
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{kind}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let n = WeightsView::parse(&views[0].2).unwrap().data.len();
    let line = format!(
        "{} weights messages recorded, {n} float32 values each",
        views.len()
    );
    assert!(text.contains(&line), "{kind}: {text}");
    for (version, seq, bytes) in views {
        let w = WeightsView::parse(bytes).unwrap();
        let ours: Vec<u8> = w.data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let theirs = std::fs::read(out.join(format!("v{version}_{seq}.f32"))).unwrap();
        assert!(
            ours == theirs,
            "{kind}: v{version}: the widened values differ"
        );
        assert_eq!(empower::nn::Params::checksum_of(&w.data), w.checksum);
    }
}

#[test]
fn half_precision_weights_train_replay_and_decode_over_iceoryx2() {
    check(
        "iceoryx2",
        &format!("{{kind: iceoryx2, namespace: /f16_{}}}", std::process::id()),
    );
}

#[test]
fn half_precision_weights_train_replay_and_decode_over_ros2() {
    check(
        "ros2",
        &format!(
            "{{kind: ros2, namespace: /f16_{}, domain_id: 77, localhost_only: true}}",
            std::process::id()
        ),
    );
}

/// DQN sends its Q-network in float32 only: asking for half precision is
/// refused before anything starts, naming the key.
#[test]
fn half_precision_is_refused_for_dqn() {
    let base = std::env::temp_dir().join(format!("empower_f16_dqn_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let params = PARAMS.replace("reinforce_baseline", "dqn");
    let transport = format!(
        "{{kind: local, namespace: /f16_dqn_{}}}",
        std::process::id()
    );
    let (ok, text, _) = launch(&base, "dqn", &transport, &params);
    assert!(!ok, "{text}");
    assert!(
        text.contains("weights_precision") && text.contains("expected f32"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&base);
}
