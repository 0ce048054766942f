//! Bounded policy lag through the nodes (`max_policy_lag: 1`): workers act
//! ahead of the learner, the learner trains on batches of the weights one
//! version old and corrects for them, the record names what each update
//! trained on, and `bag verify` reproduces every weights version from it.
//! Over iceoryx2 and over ros2 (loopback only). At lag 0 (the default) no
//! batch is behind and none carries log-probabilities.

mod common;

use empower::bag::read_bag;
use empower::msgs::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn params(lag: u64, workers: usize) -> String {
    format!(
        r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: actor_critic
    goal: [11, 11]
    seed: 3
    max_policy_lag: {lag}
    num_workers: {workers}
    phases:
      - {{name: pretrain, steps: 8192}}
      - {{name: finetune, steps: 4096, init: pretrain}}
    env: {{num_envs: 4, episode_length: 8, use_map_start: true}}
    actor_critic: {{hidden: [16, 16], steps_per_update: 8}}
    eval_every: 2048
    eval_episodes: 3
"#
    )
}

fn launch_file(d: &Path, run_id: &str, transport: &str, lag: u64, workers: usize) -> PathBuf {
    std::fs::create_dir_all(d).unwrap();
    let p = format!("p{lag}_{workers}.yaml");
    std::fs::write(d.join(&p), params(lag, workers)).unwrap();
    let f = d.join(format!("{run_id}.yaml"));
    let mut nodes =
        "  - node: {exec: recorder}\n  - node: {exec: reward}\n  - node: {exec: evaluator}\n  - node: {exec: learner}\n"
            .to_string();
    for w in 0..workers {
        nodes.push_str(&format!(
            "  - node: {{exec: env, name: env_{w}, param: [{{name: worker_id, value: {w}}}]}}\n"
        ));
    }
    std::fs::write(
        &f,
        format!(
            "run_id: {run_id}\nruns_dir: {}\ntransport: {transport}\nparams: {p}\nlaunch:\n{nodes}",
            d.join("runs").display()
        ),
    )
    .unwrap();
    f
}

fn run(base: &Path, run_id: &str, transport: &str, lag: u64) -> PathBuf {
    run_with(base, run_id, transport, lag, 2, None)
}

/// A run of `workers` env nodes; `drop`: an `EMPOWER_DROP` rule.
fn run_with(
    base: &Path,
    run_id: &str,
    transport: &str,
    lag: u64,
    workers: usize,
    drop: Option<&str>,
) -> PathBuf {
    let f = launch_file(base, run_id, transport, lag, workers);
    let mut c = Command::new(env!("CARGO_BIN_EXE_empower"));
    c.args(["launch", "--quiet", "--overwrite"]).arg(&f);
    match drop {
        Some(d) => c.env("EMPOWER_DROP", d),
        None => c.env_remove("EMPOWER_DROP"),
    };
    let o = common::output(&mut c);
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{run_id}: {text}");
    base.join("runs").join(run_id)
}

/// How far behind each update's batches were, counted; and whether every
/// recorded batch carries log-probabilities (one per transition).
fn lags(run: &Path) -> (Vec<u64>, bool, usize) {
    let (msgs, truncated) = read_bag(&run.join("run.mcap")).unwrap();
    assert!(truncated.is_none());
    let mut count = vec![0u64; 4];
    let (mut all_logp, mut batches) = (true, 0);
    for m in &msgs {
        if m.topic.ends_with("/stats") {
            let s = TrainStats::decode(&m.data).unwrap();
            assert_eq!(s.batch_workers.len(), s.batch_versions.len());
            assert_eq!(s.batch_env_steps.len(), s.batch_versions.len());
            for v in &s.batch_versions {
                count[(s.policy_version - v).min(3) as usize] += 1;
            }
        } else if m.topic.ends_with("/transitions/rewarded") {
            let b = TransitionBatch::decode(&m.data).unwrap();
            batches += 1;
            all_logp &= b.behaviour_log_probs.len() == b.states.len();
            assert!(b.behaviour_log_probs.iter().all(|&x| x <= 0.0));
        }
    }
    (count, all_logp, batches)
}

fn verify(run: &Path) -> String {
    let o = common::output(
        Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["bag", "verify"])
            .arg(run),
    );
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "bag verify {}: {text}", run.display());
    text
}

fn check(kind: &str, transport: &str) {
    let base = std::env::temp_dir().join(format!("empower_lag_{kind}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let lag1 = run(&base, "lag1", transport, 1);
    let (count, logp, batches) = lags(&lag1);
    assert!(logp && batches > 0, "{kind}: lag 1 batches carry log mu");
    assert_eq!(
        count[2] + count[3],
        0,
        "{kind}: no batch more than 1 behind: {count:?}"
    );
    assert!(count[1] > 0, "{kind}: workers acted ahead: {count:?}");
    let v = verify(&lag1);
    assert!(v.contains("reproduced"), "{kind}: {v}");
    let lag0 = run(&base, "lag0", transport, 0);
    let (count0, _, _) = lags(&lag0);
    assert_eq!(count0[1..], [0, 0, 0], "{kind}: lag 0 is lock-step");
    let (msgs, _) = read_bag(&lag0.join("run.mcap")).unwrap();
    assert!(msgs
        .iter()
        .filter(|m| m.topic.ends_with("/transitions/rewarded"))
        .all(|m| TransitionBatch::decode(&m.data)
            .unwrap()
            .behaviour_log_probs
            .is_empty()));
    verify(&lag0);
    eprintln!("{kind}: lag 1 updates by batches' lag: {count:?}; {v}");
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn a_run_with_policy_lag_trains_on_older_batches_and_replays_over_iceoryx2() {
    check(
        "iceoryx2",
        &format!("{{kind: iceoryx2, namespace: /lag_{}}}", std::process::id()),
    );
}

#[test]
fn a_run_with_policy_lag_trains_on_older_batches_and_replays_over_ros2() {
    check(
        "ros2",
        &format!(
            "{{kind: ros2, namespace: /lag_{}, domain_id: 73, localhost_only: true}}",
            std::process::id()
        ),
    );
}

/// Under a lag a lost batch, rewarded batch or weights message costs no
/// run: a lone worker's next batch answers the update (or the weights go
/// out again), and the record still replays.
#[test]
fn a_lost_message_under_policy_lag_costs_no_run() {
    let base = std::env::temp_dir().join(format!("empower_lag_lost_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let transport = format!(
        "{{kind: iceoryx2, namespace: /lag_lost_{}}}",
        std::process::id()
    );
    for (i, drop) in ["transitions/raw:5", "transitions/rewarded:7", "policy:3"]
        .iter()
        .enumerate()
    {
        let run = run_with(&base, &format!("drop{i}"), &transport, 1, 1, Some(drop));
        let mut logs = String::new();
        for e in std::fs::read_dir(run.join("logs")).unwrap() {
            logs.push_str(&std::fs::read_to_string(e.unwrap().path()).unwrap_or_default());
        }
        assert!(logs.contains("dropped (EMPOWER_DROP)"), "{drop}: {logs}");
        let v = verify(&run);
        assert!(v.contains("reproduced"), "{drop}: {v}");
    }
    let _ = std::fs::remove_dir_all(&base);
}
