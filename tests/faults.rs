//! The fault matrix: kill -9 of every node kind, at seeded moments, with
//! `respawn: true` for every node — the run completes with the same
//! evaluation points as a clean run, none evaluated twice, and a bag that
//! `bag verify` replays bit for bit, up to a batch lost with its killed
//! publisher (the recorder, or the reward node over DDS); over iceoryx2
//! and over ros2 (localhost only). The kill moments and the measured
//! outcome are printed (`cargo test --release --test faults -- --nocapture`).

mod common;
use common::{InTime, WaitInTime};

use empower::bag::read_bag;
use empower::msgs::*;
use empower::transport::topics::Topics;
use empower::transport::{Subscriber, Transport};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce
    goal: [11, 11]
    seed: 3
    phases:
      - {name: pretrain, steps: 300000}
      - {name: finetune, steps: 100000, init: pretrain}
    env: {num_envs: 16, episode_length: 32, use_map_start: true}
    eval_every: 25000
    eval_episodes: 5
learner:
  ros__parameters:
    checkpoint_every: 50
"#;

const KINDS: [&str; 5] = ["env_0", "reward", "evaluator", "recorder", "learner"];

fn launch_file(dir: &Path, transport: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("p.yaml"), PARAMS).unwrap();
    let mut nodes = String::new();
    for (exec, name) in [
        ("recorder", "recorder"),
        ("reward", "reward"),
        ("evaluator", "evaluator"),
        ("env", "env_0"),
        ("learner", "learner"),
    ] {
        nodes.push_str(&format!(
            "  - node: {{exec: {exec}, name: {name}, respawn: true, respawn_delay: 0.2}}\n"
        ));
    }
    let f = dir.join("l.yaml");
    std::fs::write(
        &f,
        format!(
            "run_id: fault\nruns_dir: {}\ntransport: {transport}\nparams: p.yaml\nlaunch:\n{nodes}",
            dir.join("runs").display()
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

/// `evals` per phase from the launcher's summary.
fn summary_evals(o: &Output) -> BTreeMap<String, u64> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .skip_while(|l| !l.starts_with("phase "))
        .skip(1)
        .take(2)
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            Some((w.next()?.to_string(), w.next()?.parse().ok()?))
        })
        .collect()
}

/// Evaluation points recorded in every bag file of the run, with counts.
fn recorded_points(run: &Path) -> BTreeMap<(String, u64), u32> {
    let mut points = BTreeMap::new();
    for e in std::fs::read_dir(run).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "mcap") {
            continue;
        }
        let (msgs, _truncated) = read_bag(&p).unwrap();
        for m in msgs.iter().filter(|m| m.topic.ends_with("/eval")) {
            let e = EvalResult::decode(&m.data).unwrap();
            *points.entry((e.phase, e.phase_env_steps)).or_default() += 1;
        }
    }
    points
}

/// A tiny seeded generator (the kill moments).
struct Lcg(u64);
impl Lcg {
    fn below(&mut self, n: u64) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 33) % n
    }
}

/// What a test watches of a run: the nodes' statuses and the learner's
/// stats, subscribed before the run starts, so that discovery (ros2) goes
/// on while the run's own nodes discover each other.
struct Watch<'a> {
    t: &'a dyn Transport,
    ns: String,
    diagnostics: Subscriber<DiagnosticArray>,
    stats: Subscriber<TrainStats>,
}

/// How a kill at a moment went.
enum Kill {
    Done,
    /// The run ended before the watch saw the moment (it saw the run late).
    TooLate,
}

impl<'a> Watch<'a> {
    fn new(t: &'a dyn Transport, ns: &str) -> Watch<'a> {
        Watch {
            t,
            ns: ns.to_string(),
            diagnostics: Subscriber::new(t, Topics::diagnostics()).unwrap(),
            stats: Subscriber::new(t, Topics::new(ns).stats()).unwrap(),
        }
    }

    /// Kills `node` (its pid from its `running` status) once the learner
    /// reported `steps` env steps. Both subscribers are drained all along
    /// (an iceoryx2 stats reader that does not take holds the learner
    /// back) and dropped with the watch.
    fn kill_at(mut self, node: &str, steps: u64) -> Kill {
        let (mut pid, mut seen) = (None, 0);
        let t0 = Instant::now();
        while t0.elapsed() < common::DEADLINE {
            while let Some(a) = self.diagnostics.try_recv().unwrap() {
                for st in a.status {
                    if st.get("namespace") == Some(self.ns.as_str())
                        && st.get("node") == Some(node)
                        && st.get("state") == Some("running")
                    {
                        pid = pid.or(st.get("pid").and_then(|p| p.parse::<u32>().ok()));
                    }
                }
            }
            while let Some(m) = self.stats.try_recv().unwrap() {
                seen = seen.max(m.env_steps);
            }
            if let (Some(pid), true) = (pid, seen >= steps) {
                // SAFETY: kill(2) on a node process this test's launcher started.
                let killed = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) } == 0;
                return if killed { Kill::Done } else { Kill::TooLate };
            }
            self.t.wait(Duration::from_millis(50)).unwrap();
        }
        panic!(
            "{}: {node} not running (pid {pid:?}) or no stats of {steps} steps (saw {seen})",
            self.ns
        );
    }
}

fn matrix(kind: &str, probe: &dyn Transport, transport: &str, ns: &str, moments: usize) {
    let base = std::env::temp_dir().join(format!("empower_faults_{kind}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    // The clean run.
    let clean_dir = base.join("clean");
    let f = launch_file(&clean_dir, transport);
    let o = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["launch", "--quiet"])
        .arg(&f)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "clean run: {}", text(&o));
    let want = summary_evals(&o);
    let want_points: Vec<(String, u64)> = recorded_points(&clean_dir.join("runs/fault"))
        .into_keys()
        .collect();
    assert_eq!(want.values().sum::<u64>() as usize, want_points.len());
    let mut rng = Lcg(0xFA17 + kind.len() as u64);
    for node in KINDS {
        for k in 0..moments {
            // A moment of the run's progress (of its 400k steps), not of
            // the clock: the same on a loaded machine as on an idle one.
            let at = 10_000 + rng.below(340_000);
            let dir = base.join(format!("{node}_{k}"));
            let f = launch_file(&dir, transport);
            // A watch that saw the run too late to kill at the moment (a
            // ros2 discovery slower than the whole run) tries a new run.
            let mut tries = 0;
            let (child, t0) = loop {
                tries += 1;
                let watch = Watch::new(probe, ns);
                let child = Command::new(env!("CARGO_BIN_EXE_empower"))
                    .args(["launch", "--quiet", "--overwrite"])
                    .arg(&f)
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap();
                match watch.kill_at(node, at) {
                    Kill::Done => break (child, Instant::now()),
                    Kill::TooLate => {
                        let o = child.wait_in_time().unwrap();
                        assert!(
                            tries < 3,
                            "{kind}: {node} never alive at {at} steps: {}",
                            text(&o)
                        );
                    }
                }
            };
            let o = child.wait_in_time().unwrap();
            let out = text(&o);
            assert!(
                o.status.success(),
                "{kind}: kill -9 {node} at {at} steps: {out}"
            );
            assert!(
                out.contains(&format!("node {node}: exited (signal 9)")),
                "{out}"
            );
            assert_eq!(
                summary_evals(&o),
                want,
                "{kind}: kill -9 {node}: evaluations\n{out}"
            );
            let points = recorded_points(&dir.join("runs/fault"));
            let twice: Vec<_> = points.iter().filter(|(_, n)| **n > 1).collect();
            if node != "recorder" {
                // A killed recorder may lose its last unflushed chunk (≤ 2 s).
                assert_eq!(
                    points.keys().cloned().collect::<Vec<_>>(),
                    want_points,
                    "{kind}: kill -9 {node}"
                );
            }
            assert!(
                twice.is_empty(),
                "{kind}: kill -9 {node}: evaluated twice: {twice:?}"
            );
            // Every bag file is whole: a killed recorder's file was
            // recovered by its successor (the original kept beside it).
            for e in std::fs::read_dir(dir.join("runs/fault")).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "mcap") {
                    assert!(
                        empower::bag::is_complete(&p).unwrap(),
                        "{kind}: kill -9 {node}: {} is incomplete",
                        p.display()
                    );
                }
            }
            let ended = t0.elapsed();
            // The bag is a complete record: the learner's every recorded
            // weights come out of a replay of its recorded batches, also
            // across its own restarts, re-issued versions and partial
            // updates. A killed recorder may have lost batches; so may a
            // killed reward node over DDS: its last batch can reach the
            // learner and not the recorder (a reliable writer that dies
            // repairs nothing). Then the replay must stop at exactly that
            // update, having reproduced every weights message before it.
            let v = Command::new(env!("CARGO_BIN_EXE_empower"))
                .args(["bag", "verify"])
                .arg(dir.join("runs/fault"))
                .output_in_time()
                .unwrap();
            let report = text(&v);
            assert!(
                !report.contains("differs:"),
                "{kind}: kill -9 {node}: bag verify: {report}"
            );
            let lost_batch = report.contains("has no such batches in the bag");
            assert!(
                v.status.success()
                    || node == "recorder"
                    || (node == "reward" && kind == "ros2" && lost_batch),
                "{kind}: kill -9 {node}: bag verify: {report}"
            );
            let verified = report.lines().next().unwrap_or("").to_string();
            eprintln!(
                "{kind}: kill -9 {node} at {at} env steps: held ({} evaluation points, run ended {:.1} s after the kill; {verified})",
                points.len(),
                ended.as_secs_f64()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn kill_9_of_every_node_over_iceoryx2() {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    let ns = format!("/faults_iox_{}", std::process::id());
    let probe = Iceoryx2Transport::new(&format!("fault_probe_{}", std::process::id())).unwrap();
    matrix(
        "iceoryx2",
        &probe,
        &format!("{{kind: iceoryx2, namespace: {ns}}}"),
        &ns,
        3,
    );
}

#[test]
fn kill_9_of_every_node_over_ros2() {
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    let ns = format!("/faults_ros2_{}", std::process::id());
    let probe = Ros2Transport::new(&Ros2Config {
        domain_id: 94,
        localhost_only: true,
        node_name: "fault_probe".into(),
        node_namespace: "/".into(),
        ..Default::default()
    })
    .unwrap();
    matrix(
        "ros2",
        &probe,
        &format!("{{kind: ros2, namespace: {ns}, domain_id: 94, localhost_only: true}}"),
        &ns,
        1,
    );
}
