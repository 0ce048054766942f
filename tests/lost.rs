//! A lost message never stops a run. `EMPOWER_DROP=TOPIC:N` makes the
//! publishers of one topic skip their N-th message, as a network that
//! loses it for good would; for every topic of the run's protocol (the
//! weights at an evaluation point and between, `done`, a batch on either
//! hop, an evaluation result, a status, the latched maps, the stats, the
//! policy rows, the last batch of the run) the run ends with the clean
//! run's table, its bag replays bit for bit (but for a lost stats message,
//! which `bag verify` names), and the node that noticed says what it asked
//! for again or what it ended without. Over iceoryx2
//! and over ros2 (loopback only). Without the recovery each of these runs
//! hangs until the test's deadline. Also here: a node stuck for good in a
//! DDS call starts over, and the run still ends with the clean table.

mod common;

use empower::bag::read_bag;
use empower::msgs::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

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
"#;

const NODES: &str = "  - node: {exec: recorder}\n  - node: {exec: reward}\n  - node: {exec: evaluator}\n  - node: {exec: env, name: env_0}\n  - node: {exec: learner}\n";

/// A recovered run takes a resend delay (1 s) longer than a clean one; an
/// unrecovered one would hang past this.
const LIMIT: Duration = Duration::from_secs(60);

fn launch_file(d: &Path, run_id: &str, transport: &str) -> PathBuf {
    std::fs::create_dir_all(d).unwrap();
    std::fs::write(d.join("p.yaml"), PARAMS).unwrap();
    let f = d.join(format!("{run_id}.yaml"));
    std::fs::write(
        &f,
        format!(
            "run_id: {run_id}\nruns_dir: {}\ntransport: {transport}\nparams: p.yaml\nlaunch:\n{NODES}",
            d.join("runs").display()
        ),
    )
    .unwrap();
    f
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The summary table's lines.
fn summary(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .skip_while(|l| !l.starts_with("phase "))
        .take(3)
        .map(str::to_string)
        .collect()
}

/// Every node's log of a run, one text.
fn logs(run: &Path) -> String {
    let mut all = String::new();
    for e in std::fs::read_dir(run.join("logs")).unwrap() {
        all.push_str(&std::fs::read_to_string(e.unwrap().path()).unwrap_or_default());
    }
    all
}

fn launch(f: &Path, drop: Option<&str>) -> Output {
    match drop {
        Some(d) => launch_with(f, &[("EMPOWER_DROP", d)]),
        None => launch_with(f, &[]),
    }
}

/// A launch with these test flags set (and no other).
fn launch_with(f: &Path, flags: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_empower"));
    c.args(["launch", "--quiet", "--overwrite"]).arg(f);
    for v in ["EMPOWER_DROP", "EMPOWER_STALL", "EMPOWER_DDS_RESTARTS"] {
        c.env_remove(v);
    }
    for (k, v) in flags {
        c.env(k, v);
    }
    let run_id = f.file_stem().unwrap();
    let run = f.parent().unwrap().join("runs").join(run_id);
    common::wait_for_run(
        c.stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
        LIMIT,
        Some(&run),
    )
}

/// `bag verify` of a run folder: every recorded weights message reproduced.
fn verify(run: &Path) -> String {
    let o = common::output(
        Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["bag", "verify"])
            .arg(run),
    );
    assert!(
        o.status.success(),
        "bag verify {}: {}",
        run.display(),
        text(&o)
    );
    text(&o)
}

/// `bag verify` of a run folder whose record has a hole: its output.
fn verify_fails(run: &Path) -> String {
    let o = common::output(
        Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["bag", "verify"])
            .arg(run),
    );
    assert!(
        !o.status.success(),
        "bag verify {}: {}",
        run.display(),
        text(&o)
    );
    text(&o)
}

/// Sequence numbers + 1 of the last `done` and the env's last raw batch in
/// a clean run's bag: the indices of those messages for `EMPOWER_DROP`.
fn last_indices(run: &Path) -> (u64, u64) {
    let (msgs, truncated) = read_bag(&run.join("run.mcap")).unwrap();
    assert!(truncated.is_none());
    let mut done = 0;
    let mut raw = 0;
    for m in &msgs {
        if m.topic.ends_with("/policy") {
            let w = PolicyWeights::decode(&m.data).unwrap();
            if w.phase == "done" {
                done = w.header.seq + 1;
            }
        } else if m.topic.ends_with("/transitions/raw") {
            raw = raw.max(TransitionBatch::decode(&m.data).unwrap().header.seq + 1);
        }
    }
    assert!(done > 0 && raw > 0, "the clean bag has done and batches");
    (done, raw)
}

fn matrix(kind: &str, transport: &str) {
    let base = std::env::temp_dir().join(format!("empower_lost_{kind}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let clean = launch_file(&base, "clean", transport);
    let o = launch(&clean, None);
    assert!(o.status.success(), "clean: {}", text(&o));
    let table = summary(&o);
    assert_eq!(table.len(), 3, "{}", text(&o));
    let (done, raw_last) = last_indices(&base.join("runs/clean"));
    // (what is dropped, what a node says about it; None: nothing waits
    // for it, the run goes on as if nothing happened).
    let mut cases: Vec<(String, Option<&str>)> = vec![
        // The first weights: the step-0 evaluation waits for them.
        ("policy:1".into(), Some("evaluation of v1: no result")),
        // Weights between evaluation points: the update waits.
        ("policy:3".into(), Some("update v3: 0 of 1 batches")),
        // The end.
        (format!("policy:{done}"), Some("sending done again")),
        // A batch on the way to the reward node, and on to the learner.
        (
            "transitions/raw:2".into(),
            Some("update v2: 0 of 1 batches"),
        ),
        (
            "transitions/rewarded:2".into(),
            Some("update v2: 0 of 1 batches"),
        ),
        // Evaluation results: at step 0 and later.
        ("eval:1".into(), Some("evaluation of v1: no result")),
        ("eval:3".into(), Some("no result after")),
        // The latched maps (the evaluator waits for the empowerment map).
        ("empowerment_map:1".into(), Some("sending the maps again")),
        ("grid_map:1".into(), None),
        // Statuses are repeated every second; stats wait for nobody.
        ("diagnostics:2".into(), None),
        ("stats:2".into(), None),
        // The run's last batch (workers send none for a phase's last
        // weights, so it is the last update's).
        (
            format!("transitions/raw:{raw_last}"),
            Some("of 1 batches after"),
        ),
    ];
    if kind == "iceoryx2" {
        // Sent on one host only; a saving the learner can do without.
        cases.push(("policy_rows:2".into(), None));
    }
    let mut report = Vec::new();
    for (i, (drop, says)) in cases.iter().enumerate() {
        let f = launch_file(&base, &format!("drop{i}"), transport);
        let t0 = Instant::now();
        let o = launch(&f, Some(drop));
        let took = t0.elapsed().as_secs_f64();
        assert!(o.status.success(), "{kind}, {drop}: {}", text(&o));
        assert_eq!(summary(&o), table, "{kind}, {drop}: the clean run's table");
        let run = base.join(format!("runs/drop{i}"));
        let log = logs(&run);
        assert!(
            log.contains("dropped (EMPOWER_DROP)"),
            "{kind}, {drop}: a message was dropped\n{log}"
        );
        if let Some(s) = says {
            assert!(log.contains(s), "{kind}, {drop}: says {s:?}\n{log}");
        }
        // A lost stats message is a hole in the record that no one
        // repairs (nothing waits for stats): `bag verify` names it.
        let v = if drop.starts_with("stats:") {
            let v = verify_fails(&run);
            assert!(v.contains("statistics lost"), "{kind}, {drop}: {v}");
            v
        } else {
            verify(&run)
        };
        report.push(format!(
            "{kind:<9} {drop:<26} {took:5.1} s  {}",
            v.lines().find(|l| l.contains("reproduced")).unwrap_or("")
        ));
    }
    eprintln!("{}", report.join("\n"));
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn a_lost_message_of_any_topic_costs_time_not_the_run_over_iceoryx2() {
    matrix(
        "iceoryx2",
        &format!(
            "{{kind: iceoryx2, namespace: /lost_{}}}",
            std::process::id()
        ),
    );
}

#[test]
fn a_lost_message_of_any_topic_costs_time_not_the_run_over_ros2() {
    matrix(
        "ros2",
        &format!(
            "{{kind: ros2, namespace: /lost_{}, domain_id: 71, localhost_only: true}}",
            std::process::id()
        ),
    );
}

/// A node stuck for good in a DDS call — RustDDS 0.15.1's discovery
/// deadlock (`transport::ros2::watch`), caused here by `EMPOWER_STALL`:
/// the reward node's reader of the raw batches is never made — starts over
/// in the same process after 10 s, and the run ends with the clean run's
/// table and a bag that replays. Without the watch the run hangs.
#[test]
fn a_node_stuck_in_dds_starts_over_and_the_run_completes() {
    let pid = std::process::id();
    let base = std::env::temp_dir().join(format!("empower_stuck_{pid}"));
    let _ = std::fs::remove_dir_all(&base);
    let transport =
        format!("{{kind: ros2, namespace: /stuck_{pid}, domain_id: 74, localhost_only: true}}");
    let o = launch(&launch_file(&base, "clean", &transport), None);
    assert!(o.status.success(), "clean: {}", text(&o));
    let table = summary(&o);
    assert_eq!(table.len(), 3, "{}", text(&o));
    let f = launch_file(&base, "stuck", &transport);
    let o = launch_with(&f, &[("EMPOWER_STALL", "reward@transitions/raw")]);
    assert!(o.status.success(), "stuck: {}", text(&o));
    assert_eq!(summary(&o), table, "the clean run's table");
    let run = base.join("runs/stuck");
    let log = std::fs::read_to_string(run.join("logs/reward.log")).unwrap();
    for says in [
        "stalled on purpose",
        "has not returned in 10 s",
        "starting over (1 of 3)",
    ] {
        assert!(log.contains(says), "the reward node says {says:?}:\n{log}");
    }
    verify(&run);
    let _ = std::fs::remove_dir_all(&base);
}
