//! `empower launch` as a user meets it beyond the happy path: files that
//! cannot run are refused before anything starts (exit code 2, naming the
//! file and key); a second run on a namespace in use is refused; runs on
//! different namespaces keep their data apart; a foreign ROS 2 participant
//! on the domain changes nothing; a node that dies fails the run fast, or
//! is respawned and the run completes; a re-run never destroys a bag.

mod common;
use common::{InTime, WaitInTime};

use empower::bag::read_bag;
use empower::msgs::*;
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
      - {name: pretrain, steps: 4096}
      - {name: finetune, steps: 2048, init: pretrain}
    env: {num_envs: 4, episode_length: 8, use_map_start: true}
    reinforce: {hidden: [16, 16], steps_per_update: 8}
    eval_every: 1024
    eval_episodes: 3
"#;

const NODES: &str = "  - node: {exec: recorder}\n  - node: {exec: reward}\n  - node: {exec: evaluator}\n  - node: {exec: env, name: env_0}\n  - node: {exec: learner}\n";

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("empower_launch_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A launch file in `d` with these params, transport and nodes.
fn launch_file(d: &Path, run_id: &str, params: &str, transport: &str, nodes: &str) -> PathBuf {
    std::fs::write(d.join(format!("{run_id}_params.yaml")), params).unwrap();
    let text = format!(
        "run_id: {run_id}\nruns_dir: {}\ntransport: {transport}\nparams: {run_id}_params.yaml\nlaunch:\n{nodes}",
        d.join("runs").display()
    );
    let f = d.join(format!("{run_id}.yaml"));
    std::fs::write(&f, text).unwrap();
    f
}

fn empower() -> Command {
    Command::new(env!("CARGO_BIN_EXE_empower"))
}

fn launch(f: &Path, extra: &[&str]) -> Output {
    empower()
        .args(["launch", "--quiet"])
        .args(extra)
        .arg(f)
        .output_in_time()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every semantic error is refused with exit code 2 before any process
/// starts (no run folder is made), the message naming the key.
#[test]
fn bad_files_are_refused_before_anything_starts() {
    let d = dir("refused");
    let iox = "{kind: iceoryx2, namespace: /refused}";
    let with =
        |k: &str, v: &str| PARAMS.replace("    seed: 3\n", &format!("    seed: 3\n    {k}: {v}\n"));
    let cases: Vec<(&str, String, String, &str)> = vec![
        (
            "goal_wall",
            PARAMS.replace("goal: [11, 11]", "goal: [0, 0]"),
            NODES.into(),
            "goal",
        ),
        (
            "goal_off",
            PARAMS.replace("goal: [11, 11]", "goal: [40, 3]"),
            NODES.into(),
            "goal",
        ),
        (
            "map",
            PARAMS.replace("map: four_rooms", "map: nowhere"),
            NODES.into(),
            "map",
        ),
        ("slip_high", with("slip", "1.5"), NODES.into(), "slip"),
        ("slip_neg", with("slip", "-0.5"), NODES.into(), "slip"),
        ("lambda", with("lambda", "2"), NODES.into(), "lambda"),
        (
            "horizon",
            with("empowerment", "0"),
            NODES.into(),
            "empowerment",
        ),
        (
            "no_env",
            PARAMS.into(),
            NODES.replace("  - node: {exec: env, name: env_0}\n", ""),
            "env node",
        ),
        (
            "no_reward",
            PARAMS.into(),
            NODES.replace("  - node: {exec: reward}\n", ""),
            "reward node",
        ),
        (
            "no_evaluator",
            PARAMS.into(),
            NODES.replace("  - node: {exec: evaluator}\n", ""),
            "evaluator node",
        ),
        (
            "workers",
            with("num_workers", "2"),
            NODES.into(),
            "num_workers",
        ),
        (
            "worker_ids",
            with("num_workers", "2"),
            format!("{NODES}  - node: {{exec: env, name: env_1}}\n"),
            "worker_id",
        ),
        (
            "steps",
            PARAMS.replace("steps: 2048", "steps: 0"),
            NODES.into(),
            "steps",
        ),
        (
            "phase_names",
            PARAMS.replace("name: finetune", "name: pretrain"),
            NODES.into(),
            "phases[1].name",
        ),
        (
            "phase_reward",
            PARAMS.replace("init: pretrain}", "init: pretrain, reward: empowerment}"),
            NODES.into(),
            "reward",
        ),
        (
            "eval_every",
            with("eval_every", "0"),
            NODES.into(),
            "eval_every",
        ),
        // A policy lag is for on-policy learners; DQN is off-policy already.
        (
            "dqn_lag",
            with("max_policy_lag", "1").replace("algorithm: reinforce", "algorithm: dqn_mlp"),
            NODES.into(),
            "max_policy_lag: applies to on-policy learners",
        ),
        (
            "dqn_sample",
            with("eval_policy", "sample").replace("algorithm: reinforce", "algorithm: dqn_mlp"),
            NODES.into(),
            "nothing to sample",
        ),
        // ROS 2's name rules, and delays that are delays.
        (
            "node_name",
            PARAMS.into(),
            NODES.replace("name: env_0", "name: \"env 0\""),
            "node name \"env 0\": ' ' is not allowed",
        ),
        (
            "respawn_delay",
            PARAMS.into(),
            NODES.replace(
                "{exec: learner}",
                "{exec: learner, respawn: true, respawn_delay: -5}",
            ),
            "respawn_delay: -5 is not a delay",
        ),
        (
            "foreign",
            format!("{PARAMS}env:\n  ros__parameters: {{checkpoint_every: 5}}\n"),
            NODES.into(),
            "`checkpoint_every` is a key of learner nodes, not of env nodes",
        ),
        (
            "section",
            format!("{PARAMS}/refused/lerner:\n  ros__parameters: {{seed: 4}}\n"),
            NODES.into(),
            "/refused/lerner",
        ),
        // No one could configure or activate the nodes: only ros2 serves
        // the lifecycle services.
        (
            "managed_iox",
            with("lifecycle", "managed"),
            NODES.into(),
            "lifecycle: `managed` needs transport kind `ros2`",
        ),
        (
            "lifecycle",
            with("lifecycle", "manual"),
            NODES.into(),
            "manual",
        ),
    ];
    for (tag, params, nodes, key) in cases {
        let f = launch_file(&d, tag, &params, iox, &nodes);
        let t0 = Instant::now();
        let o = launch(&f, &[]);
        let out = text(&o);
        assert_eq!(o.status.code(), Some(2), "{tag}: exit code\n{out}");
        assert!(out.contains(key), "{tag}: names `{key}`:\n{out}");
        assert!(
            out.contains(&format!("{tag}.yaml")) || out.contains(&format!("{tag}_params.yaml")),
            "{tag}: names the file:\n{out}"
        );
        assert!(!d.join("runs").join(tag).exists(), "{tag}: nothing started");
        assert!(t0.elapsed() < Duration::from_secs(20), "{tag}: no hang");
    }
    // A namespace ROS 2 would refuse.
    let f = launch_file(
        &d,
        "namespace",
        PARAMS,
        "{kind: iceoryx2, namespace: /my run}",
        NODES,
    );
    let o = launch(&f, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("transport.namespace: namespace \"/my run\": ' ' is not allowed"),
        "{}",
        text(&o)
    );
    // The same from the launch file's own `lifecycle: managed`.
    let managed = format!("{iox}\nlifecycle: managed");
    let f = launch_file(&d, "managed_launch", PARAMS, &managed, NODES);
    let o = launch(&f, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("lifecycle: `managed` needs transport kind `ros2`"),
        "{}",
        text(&o)
    );
    assert!(text(&o).contains("managed_launch.yaml"), "{}", text(&o));
    // Sections as rcl reads them: `/**/<node>` and the fully qualified
    // `<namespace>/<node>` apply to that node only (and win); a learner's
    // key for every node is the learner's alone.
    let p = format!(
        "{PARAMS}/refused/*:\n  ros__parameters: {{worker_timeout_ms: 5}}\n/**/env_0:\n  ros__parameters: {{share_rows: false}}\n/refused/learner:\n  ros__parameters: {{checkpoint_every: 7}}\nlearner:\n  ros__parameters: {{checkpoint_every: 9}}\n"
    );
    let f = launch_file(&d, "full_names", &p, iox, NODES);
    let plan = empower::launch::plan(&f, None).unwrap();
    let node = |n: &str| &plan.nodes.iter().find(|x| x.name == n).unwrap().params;
    assert_eq!(node("learner").node.learner.checkpoint_every, 7);
    assert_eq!(node("learner").node.learner.worker_timeout_ms, 5);
    assert!(!node("env_0").node.env.share_rows);
    let env_file = &plan
        .nodes
        .iter()
        .find(|x| x.name == "env_0")
        .unwrap()
        .params_yaml;
    assert!(
        env_file.contains("share_rows") && !env_file.contains("worker_timeout_ms"),
        "{env_file}"
    );
    // A run id that would escape the runs folder.
    let f = launch_file(&d, "escape", PARAMS, iox, NODES);
    let t = std::fs::read_to_string(&f)
        .unwrap()
        .replace("run_id: escape", "run_id: ../escaped");
    std::fs::write(&f, t).unwrap();
    let o = launch(&f, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("run_id"), "{}", text(&o));
    assert!(!d.join("escaped").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// The summary table's lines (phase, evals, final return, …).
fn summary(o: &Output) -> Vec<String> {
    let s = String::from_utf8_lossy(&o.stdout).to_string();
    s.lines()
        .skip_while(|l| !l.starts_with("phase "))
        .take(3)
        .map(str::to_string)
        .collect()
}

/// What a bag holds: (topic, run ids seen).
fn bag_runs(bag: &Path) -> std::collections::BTreeSet<String> {
    let (msgs, truncated) = read_bag(bag).unwrap();
    assert!(truncated.is_none());
    let mut runs: std::collections::BTreeSet<String> = msgs
        .iter()
        .filter(|m| m.topic != "/diagnostics")
        .filter_map(|m| empower::bag::peek_header(&m.data).map(|h| h.run_id))
        .collect();
    for m in msgs.iter().filter(|m| m.topic == "/diagnostics") {
        for s in DiagnosticArray::decode(&m.data).unwrap().status {
            runs.insert(s.get("run_id").unwrap_or_default().to_string());
        }
    }
    runs
}

/// Two runs at once: on one namespace the second is refused naming the
/// first; on two namespaces both complete, each bag holding its own run.
#[test]
fn concurrent_runs_are_isolated() {
    let d = dir("concurrent");
    // Long enough to outlive the others: it is stopped once they ended.
    let long = PARAMS.replace("steps: 4096", "steps: 40000000");
    let a = launch_file(
        &d,
        "run_a",
        &long,
        "{kind: iceoryx2, namespace: /shared_ns}",
        NODES,
    );
    let b = launch_file(
        &d,
        "run_b",
        PARAMS,
        "{kind: iceoryx2, namespace: /shared_ns}",
        NODES,
    );
    let first = empower()
        .args(["launch", "--quiet"])
        .arg(&a)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The lock is taken before anything starts; wait until the run folder
    // shows the first run is underway.
    let t0 = Instant::now();
    while !d.join("runs/run_a/params").exists() {
        assert!(t0.elapsed() < Duration::from_secs(20));
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = launch(&b, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("run_a"),
        "names the live run: {}",
        text(&o)
    );
    assert!(!d.join("runs/run_b").exists());
    // Another namespace: runs alongside and completes.
    let c = launch_file(
        &d,
        "run_c",
        PARAMS,
        "{kind: iceoryx2, namespace: /other_ns}",
        NODES,
    );
    let o = launch(&c, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let mut first = first;
    assert!(
        first.try_wait().unwrap().is_none(),
        "run_a was live all along"
    );
    // SAFETY: kill(2) on the launcher this test started.
    unsafe {
        libc::kill(first.id() as libc::pid_t, libc::SIGTERM);
    }
    let first = first.wait_in_time().unwrap();
    assert_eq!(first.status.code(), Some(143), "{}", text(&first));
    assert_eq!(
        bag_runs(&d.join("runs/run_a/run.mcap")),
        ["run_a".to_string()].into()
    );
    assert_eq!(
        bag_runs(&d.join("runs/run_c/run.mcap")),
        ["run_c".to_string()].into()
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Two runs with the same run id on different namespaces (one run folder
/// each): statuses are matched by run id and namespace, so neither waits
/// for, nor records, the other.
#[test]
fn same_run_id_on_two_namespaces() {
    let d = dir("same_id");
    let d1 = d.join("one");
    let d2 = d.join("two");
    std::fs::create_dir_all(&d1).unwrap();
    std::fs::create_dir_all(&d2).unwrap();
    let a = launch_file(
        &d1,
        "twin",
        PARAMS,
        "{kind: iceoryx2, namespace: /twin_a}",
        NODES,
    );
    let b = launch_file(
        &d2,
        "twin",
        PARAMS,
        "{kind: iceoryx2, namespace: /twin_b}",
        NODES,
    );
    let ha = empower()
        .args(["launch", "--quiet"])
        .arg(&a)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let ob = launch(&b, &[]);
    let oa = ha.wait_in_time().unwrap();
    assert!(oa.status.success(), "{}", text(&oa));
    assert!(ob.status.success(), "{}", text(&ob));
    assert_eq!(summary(&oa), summary(&ob), "same seed, same results");
    for (dd, ns) in [(&d1, "/twin_a"), (&d2, "/twin_b")] {
        let (msgs, _) = read_bag(&dd.join("runs/twin/run.mcap")).unwrap();
        assert!(msgs
            .iter()
            .filter(|m| m.topic != "/diagnostics")
            .all(|m| m.topic.starts_with(ns)));
        for m in msgs.iter().filter(|m| m.topic == "/diagnostics") {
            let a = DiagnosticArray::decode(&m.data).unwrap();
            assert!(a.status.iter().all(|s| s.get("namespace") == Some(ns)));
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// A ROS 2 participant already on the domain (an idle node, and one that
/// listens to the run's topics) changes neither the run nor its results.
#[test]
fn a_foreign_ros2_participant_changes_nothing() {
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    use empower::transport::topics::Topics;
    use empower::transport::{Subscriber, Transport};
    let d = dir("foreign");
    let tr = "{kind: ros2, namespace: /foreign, domain_id: 93, localhost_only: true}";
    let clean = launch_file(&d, "clean", PARAMS, tr, NODES);
    let o_clean = launch(&clean, &[]);
    assert!(o_clean.status.success(), "{}", text(&o_clean));
    let watcher = Ros2Transport::new(&Ros2Config {
        domain_id: 93,
        localhost_only: true,
        node_name: "watcher".into(),
        node_namespace: "/".into(),
        ..Default::default()
    })
    .unwrap();
    let _idle = Ros2Transport::new(&Ros2Config {
        domain_id: 93,
        localhost_only: true,
        node_name: "idle".into(),
        node_namespace: "/".into(),
        ..Default::default()
    })
    .unwrap();
    let topics = Topics::new("/foreign");
    let mut w = Subscriber::<PolicyWeights>::new(&watcher, topics.policy()).unwrap();
    let mut e = Subscriber::<EvalResult>::new(&watcher, topics.eval()).unwrap();
    let mut s = Subscriber::<DiagnosticArray>::new(&watcher, Topics::diagnostics()).unwrap();
    // The watcher reads while the run goes (DDS drops what a reader had not
    // taken from a writer that is gone).
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let st = stop.clone();
    let h = std::thread::spawn(move || {
        let (mut evals, mut statuses) = (0, 0);
        while !st.load(std::sync::atomic::Ordering::Relaxed) {
            while e.try_recv().unwrap().is_some() {
                evals += 1;
            }
            while s.try_recv().unwrap().is_some() {
                statuses += 1;
            }
            while w.try_recv().unwrap().is_some() {}
            watcher.wait(Duration::from_millis(100)).unwrap();
        }
        (evals, statuses)
    });
    let busy = launch_file(&d, "busy", PARAMS, tr, NODES);
    let o_busy = launch(&busy, &[]);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (evals, statuses) = h.join().unwrap();
    assert!(o_busy.status.success(), "{}", text(&o_busy));
    assert_eq!(summary(&o_clean), summary(&o_busy));
    assert_eq!(summary(&o_busy).len(), 3);
    // The watcher did see the run.
    assert!(
        evals > 0 && statuses > 0,
        "the watcher heard the run: {evals} evaluations, {statuses} statuses"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// The pid of a node of a run, from its status on /diagnostics.
fn pid_of(ns: &str, node: &str) -> u32 {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::topics::Topics;
    use empower::transport::{Subscriber, Transport};
    let t = Iceoryx2Transport::new(&format!("probe_{}", std::process::id())).unwrap();
    let mut s = Subscriber::<DiagnosticArray>::new(&t, Topics::diagnostics()).unwrap();
    let t0 = Instant::now();
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{node} reports running"
        );
        while let Some(a) = s.try_recv().unwrap() {
            for st in a.status {
                if st.get("namespace") == Some(ns)
                    && st.get("node") == Some(node)
                    && st.get("state") == Some("running")
                {
                    return st.get("pid").unwrap().parse().unwrap();
                }
            }
        }
        t.wait(Duration::from_millis(200)).unwrap();
    }
}

/// Waits until the learner of a run on `ns` (iceoryx2) has published
/// stats of at least `steps` env steps: a moment of the run's progress, not
/// of the clock. The subscriber goes with the call, so it never holds the
/// learner back afterwards.
fn await_steps(ns: &str, steps: u64) {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::topics::Topics;
    use empower::transport::{Subscriber, Transport};
    let t = Iceoryx2Transport::new(&format!("steps_{}", std::process::id())).unwrap();
    let mut s = Subscriber::<TrainStats>::new(&t, Topics::new(ns).stats()).unwrap();
    let t0 = Instant::now();
    loop {
        assert!(
            t0.elapsed() < common::DEADLINE,
            "{ns}: no stats of {steps} steps"
        );
        while let Some(m) = s.try_recv().unwrap() {
            if m.env_steps >= steps {
                return;
            }
        }
        t.wait(Duration::from_millis(100)).unwrap();
    }
}

/// kill -9 of a node that is not respawned fails the run fast: every other
/// node is stopped, the launcher names the node and exits non-zero.
#[test]
fn a_killed_node_fails_the_run_fast() {
    let d = dir("killed");
    let long = PARAMS.replace("steps: 4096", "steps: 4000000");
    for node in ["env_0", "reward", "evaluator", "recorder"] {
        let ns = format!("/killed_{node}");
        let f = launch_file(
            &d,
            node,
            &long,
            &format!("{{kind: iceoryx2, namespace: {ns}}}"),
            NODES,
        );
        let child = empower()
            .args(["launch", "--quiet"])
            .arg(&f)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = pid_of(&ns, node);
        if node == "recorder" {
            // Whole chunks (4 MB before compression) on disk first.
            await_steps(&ns, 400_000);
        }
        let t0 = Instant::now();
        // SAFETY: kill(2) on a node process this test's launcher started.
        unsafe {
            libc::kill(pid as libc::pid_t, libc::SIGKILL);
        }
        let o = child.wait_in_time().unwrap();
        let took = t0.elapsed();
        if node == "recorder" {
            whole_after_a_kill(&d.join("runs").join(node), &o);
        }
        assert_eq!(o.status.code(), Some(1), "{node}: {}", text(&o));
        assert!(
            text(&o).contains(&format!("node {node}")),
            "{node}: {}",
            text(&o)
        );
        assert!(
            took < Duration::from_secs(15),
            "{node}: failed within {took:?}"
        );
        eprintln!(
            "kill -9 {node}: launcher exited 1 after {:.2} s",
            took.as_secs_f64()
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// The bag of a recorder killed for good: made whole by the launcher, with
/// every message the killed file held, read by the independent Python
/// reader too (when the venv is there); the killed file kept beside it.
fn whole_after_a_kill(run: &Path, o: &Output) {
    let (bag, kept) = (run.join("run.mcap"), run.join("run.mcap.truncated"));
    let (held, stopped) = read_bag(&kept).unwrap();
    assert!(stopped.is_some(), "the killed file has no end");
    assert!(!held.is_empty(), "the killed file held messages");
    assert!(empower::bag::is_complete(&bag).unwrap(), "{}", text(o));
    assert_eq!(read_bag(&bag).unwrap().0.len(), held.len());
    assert!(text(o).contains("launch: recovered"), "{}", text(o));
    let listed = std::fs::read_to_string(run.join("metadata.yaml")).unwrap();
    assert!(listed.contains("run.mcap"), "{listed}");
    if let Some(py) = common::venv_python() {
        let counts = common::python_bag_counts(&py, &bag);
        assert_eq!(counts.values().sum::<u64>(), held.len() as u64);
    }
    eprintln!("kill -9 recorder: {} messages made whole", held.len());
}

/// kill -9 of a respawned env worker: it restarts, rejoins, and the run
/// completes with every evaluation point.
#[test]
fn a_killed_env_worker_is_respawned_and_the_run_completes() {
    let d = dir("respawn");
    let long = PARAMS
        .replace("steps: 4096", "steps: 200000")
        .replace("eval_every: 1024", "eval_every: 25000");
    let ns = "/respawn_env";
    let nodes = NODES.replace(
        "{exec: env, name: env_0}",
        "{exec: env, name: env_0, respawn: true, respawn_delay: 0.2}",
    );
    let f = launch_file(
        &d,
        "respawn",
        &long,
        &format!("{{kind: iceoryx2, namespace: {ns}}}"),
        &nodes,
    );
    let child = empower()
        .args(["launch", "--quiet"])
        .arg(&f)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = pid_of(ns, "env_0");
    // Killed mid-phase: 30k of pretrain's 200k steps.
    await_steps(ns, 30_000);
    // SAFETY: kill(2) on a node process this test's launcher started.
    let killed = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    assert_eq!(killed, 0, "env_0 (pid {pid}) was alive to be killed");
    let o = child.wait_in_time().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("respawning"), "{}", text(&o));
    let s = summary(&o);
    // Evaluations at 0, 25k, …, 200k (9) and at 0 and 2048 (2), each once.
    assert!(s[1].split_whitespace().nth(1) == Some("9"), "{s:?}");
    assert!(s[2].split_whitespace().nth(1) == Some("2"), "{s:?}");
    let _ = std::fs::remove_dir_all(&d);
}

/// A re-run in the same folder is refused and leaves the bag untouched;
/// `--resume` of a finished run is refused; `--overwrite` starts over.
#[test]
fn a_rerun_never_destroys_a_bag() {
    let d = dir("rerun");
    let f = launch_file(
        &d,
        "again",
        PARAMS,
        "{kind: local, namespace: /again}",
        NODES,
    );
    let o = launch(&f, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let bag = d.join("runs/again/run.mcap");
    let before = std::fs::read(&bag).unwrap();
    let o = launch(&f, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--resume") && text(&o).contains("--overwrite"));
    let o = launch(&f, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("already finished"), "{}", text(&o));
    // A changed map cannot resume either.
    let changed = PARAMS
        .replace("four_rooms", "open")
        .replace("goal: [11, 11]", "goal: [5, 5]");
    std::fs::write(d.join("changed_params.yaml"), changed).unwrap();
    let g = d.join("changed.yaml");
    std::fs::write(
        &g,
        std::fs::read_to_string(&f)
            .unwrap()
            .replace("again_params.yaml", "changed_params.yaml"),
    )
    .unwrap();
    let o = launch(&g, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("map"), "names what differs: {}", text(&o));
    assert_eq!(std::fs::read(&bag).unwrap(), before, "the bag is untouched");
    let o = launch(&f, &["--overwrite"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(bag.exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// SIGTERM to the launcher: nodes stop, the bag is closed and readable,
/// exit code 143.
#[test]
fn sigterm_stops_the_run_with_143_and_a_readable_bag() {
    let d = dir("sigterm");
    let long = PARAMS.replace("steps: 4096", "steps: 4000000");
    let ns = "/sigterm_run";
    let f = launch_file(
        &d,
        "term",
        &long,
        &format!("{{kind: iceoryx2, namespace: {ns}}}"),
        NODES,
    );
    let child = empower()
        .args(["launch", "--quiet"])
        .arg(&f)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Past the second evaluation point (eval_every 1024): the learner
    // moved on only after the recorder recorded those weights, and the
    // recorder took them in a pass over its queues that also took every
    // earlier statistics message (the first one seen here could still be
    // in the recorder's queue when it stops).
    await_steps(ns, 1025);
    // SAFETY: kill(2) on the launcher this test started.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let o = child.wait_in_time().unwrap();
    assert_eq!(o.status.code(), Some(143), "{}", text(&o));
    let (msgs, truncated) = read_bag(&d.join("runs/term/run.mcap")).unwrap();
    assert!(truncated.is_none(), "closed properly: {truncated:?}");
    assert!(msgs.iter().any(|m| m.topic.ends_with("/stats")));
    let _ = std::fs::remove_dir_all(&d);
}

/// ROS 2's environment fills in what the launch file leaves out
/// (`ROS_DOMAIN_ID`), and settings our DDS cannot honour are refused
/// before start, naming the variable.
#[test]
fn ros2_environment_is_honoured() {
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    use empower::transport::topics::Topics;
    use empower::transport::{Subscriber, Transport};
    let d = dir("rosenv");
    // A run long enough to be heard however late discovery is; it is
    // ended (SIGTERM) once all its nodes were heard on domain 57.
    let long = PARAMS.replace("steps: 4096", "steps: 40000000");
    let f = launch_file(
        &d,
        "envrun",
        &long,
        "{kind: ros2, namespace: /envrun}",
        NODES,
    );
    let probe = Ros2Transport::new(&Ros2Config {
        domain_id: 57,
        localhost_only: true,
        node_name: "env_probe".into(),
        node_namespace: "/".into(),
        ..Default::default()
    })
    .unwrap();
    let mut s = Subscriber::<DiagnosticArray>::new(&probe, Topics::diagnostics()).unwrap();
    let child = empower()
        .args(["launch", "--quiet"])
        .arg(&f)
        .env("ROS_DOMAIN_ID", "57")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut heard = std::collections::BTreeSet::new();
    let t0 = Instant::now();
    while heard.len() < 5 && t0.elapsed() < Duration::from_secs(60) {
        while let Some(a) = s.try_recv().unwrap() {
            for x in a.status {
                if x.get("namespace") == Some("/envrun") {
                    heard.insert(x.get("node").unwrap().to_string());
                }
            }
        }
        probe.wait(Duration::from_millis(100)).unwrap();
    }
    // SAFETY: kill(2) on the launcher this test started.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let o = child.wait_in_time().unwrap();
    assert_eq!(o.status.code(), Some(143), "{}", text(&o));
    assert_eq!(heard.len(), 5, "the run was on domain 57: {heard:?}");
    for (var, value) in [
        ("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF"),
        ("ROS_AUTOMATIC_DISCOVERY_RANGE", "NEARBY"),
        ("ROS_STATIC_PEERS", "10.0.0.7"),
        ("ROS_DOMAIN_ID", "abc"),
    ] {
        let o = empower()
            .args(["launch", "--quiet", "--overwrite"])
            .arg(&f)
            .env(var, value)
            .output_in_time()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{var}={value}: {}", text(&o));
        assert!(text(&o).contains(var), "{var}: {}", text(&o));
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Every launch file shipped in `launch_configs/` passes the checks made
/// before start (a shipped file the launcher refuses is a bug).
#[test]
fn shipped_launch_files_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_configs");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        if p.extension().is_some_and(|x| x == "yaml") && text.contains("\nlaunch:") {
            let plan = empower::launch::plan(&p, Some(&std::env::temp_dir().join("x")));
            assert!(plan.is_ok(), "{}: {}", p.display(), plan.err().unwrap());
            n += 1;
        }
    }
    assert!(n >= 4, "{n} launch files");
}

/// A run and an experiment of one setting train on the same numbers: the
/// run's phases draw the streams of the experiment's jobs of their kind
/// (its one env worker the in-process loop's), so each fine-tuning and
/// scratch evaluation of the run equals the experiment's, bit for bit
/// (REINFORCE ± baseline and actor-critic; the two are independent code
/// paths: nodes over the local transport against one in-process loop).
/// Over iceoryx2 too, with the paper's 2×256 net: there the env worker is
/// a process of its own that imports the weights from shared memory and
/// splits its rollout's rows over both cores.
#[test]
fn a_run_equals_the_experiment_of_its_setting() {
    for (algorithm, key, hidden, envs, kind) in [
        ("reinforce", "reinforce", 16, 4, "local"),
        ("reinforce_baseline", "reinforce", 16, 4, "local"),
        ("actor_critic", "actor_critic", 16, 4, "local"),
        // Enough new rows per step (16 envs) for the split to pay.
        ("reinforce", "reinforce", 256, 16, "iceoryx2"),
    ] {
        let d = dir(&format!("equal_{algorithm}_{kind}"));
        let net = format!("{key}: {{hidden: [{hidden}, {hidden}], steps_per_update: 8}}");
        let params = format!(
            "/**:\n  ros__parameters:\n    map: four_rooms\n    algorithm: {algorithm}\n    empowerment: discounted\n    lambda: 0.9\n    goal: [11, 11]\n    seed: 4\n    phases:\n      - {{name: pretrain, steps: 8192}}\n      - {{name: finetune, steps: 4096, init: pretrain}}\n      - {{name: scratch, steps: 4096}}\n    env: {{num_envs: {envs}, episode_length: 8, use_map_start: true}}\n    {net}\n    eval_every: 1024\n    eval_episodes: 5\n"
        );
        let transport = format!(
            "{{kind: {kind}, namespace: /eq_{kind}_{}}}",
            std::process::id()
        );
        let f = launch_file(&d, "eq", &params, &transport, NODES);
        let o = launch(&f, &[]);
        assert!(o.status.success(), "{}", text(&o));
        let exp = d.join("exp.yaml");
        std::fs::write(
            &exp,
            format!(
                "name: eq\nmap: four_rooms\nalgorithm: {algorithm}\nlambda: 0.9\nseeds: [4]\ngoals: [[11, 11]]\npretrain_steps: 8192\nfinetune_steps: 4096\neval_every: 1024\neval_episodes: 5\nenv: {{num_envs: {envs}, episode_length: 8, use_map_start: true}}\n{net}\nvariants:\n  - {{name: finetune, pretrain: maximising, empowerment: discounted}}\n  - {{name: scratch, pretrain: none}}\n"
            ),
        )
        .unwrap();
        let out = d.join("results");
        let o = empower()
            .arg("experiment")
            .arg(&exp)
            .arg("--out")
            .arg(&out)
            .output_in_time()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        // The experiment's rows: (variant, steps, mean return).
        let csv = std::fs::read_to_string(out.join("evals.csv")).unwrap();
        let head = csv.lines().next().unwrap().split(',');
        let col = |name: &str| head.clone().position(|c| c == name).unwrap();
        let (v, s, r) = (col("variant"), col("env_steps"), col("mean_return"));
        let expected: Vec<(String, u64, f64)> = csv
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (
                    f[v].to_string(),
                    f[s].parse().unwrap(),
                    f[r].parse().unwrap(),
                )
            })
            .collect();
        // The run's evaluations of its goal phases, from its bag.
        let (msgs, _) = read_bag(&d.join("runs/eq/run.mcap")).unwrap();
        let got: Vec<(String, u64, f64)> = msgs
            .iter()
            .filter(|m| m.topic.ends_with("/eval"))
            .map(|m| EvalResult::decode(&m.data).unwrap())
            .filter(|e| e.phase != "pretrain")
            .map(|e| (e.phase, e.phase_env_steps, e.mean_return))
            .collect();
        assert_eq!(
            expected.len(),
            2 * 5,
            "{algorithm}: 5 evaluations per variant"
        );
        assert_eq!(got, expected, "{algorithm} over {kind}: run vs experiment");
        // The learner trained on rows its env worker computed (so the
        // equality covers them too): its last status says how many.
        let status = std::fs::read_to_string(d.join("runs/eq/status.json")).unwrap();
        let nodes: serde_json::Value = serde_json::from_str(&status).unwrap();
        let taken = nodes["learner"]["timings"]["counts"]["rows_taken"]
            .as_u64()
            .unwrap_or_else(|| panic!("{algorithm}: no rows count in\n{status}"));
        assert!(
            taken > 0,
            "{algorithm} over {kind}: no rows taken\n{status}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// Weights that diverge (a learning rate of 1e38 overflows within a few
/// updates) fail the run at the learner, naming the phase, the step count
/// and the first bad value; no receiver is ever sent them.
#[test]
fn diverged_weights_fail_the_run_naming_the_value() {
    let d = dir("diverged");
    let params = PARAMS.replace(
        "reinforce: {hidden: [16, 16], steps_per_update: 8}",
        "reinforce: {hidden: [16, 16], steps_per_update: 8, lr: 1.0e38}",
    );
    assert_ne!(params, PARAMS);
    let f = launch_file(&d, "dv", &params, "{kind: local, namespace: /dv}", NODES);
    let o = launch(&f, &[]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("FAILED (node learner)"), "{t}");
    let line = t
        .lines()
        .find(|l| l.contains("the policy's weights diverged at"))
        .unwrap_or_else(|| panic!("names the divergence: {t}"));
    assert!(line.contains("phase pretrain"), "{line}");
    assert!(
        line.contains(" is NaN") || line.contains(" is inf") || line.contains(" is -inf"),
        "{line}"
    );
    let (msgs, _) = read_bag(&d.join("runs/dv/run.mcap")).unwrap();
    let weights: Vec<PolicyWeights> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/policy"))
        .map(|m| PolicyWeights::decode(&m.data).unwrap())
        .collect();
    assert!(!weights.is_empty());
    assert!(weights.iter().all(|w| w.data.iter().all(|x| x.is_finite())));
    let _ = std::fs::remove_dir_all(&d);
}

/// Policy rows forged in the env worker's name (this run, the version and
/// phase the learner waits for, wrong values) change nothing: the learner
/// recomputes one row of each message, catches them, stops taking that
/// worker's rows and computes them itself. The summary equals a clean
/// run's; the learner says what it caught. Deterministic: the worker sends
/// no rows of its own (`share_rows: false`), the forger answers each new
/// weights version with rows of it, and the learner waits for a worker's
/// rows before its update (`rows_wait_ms`), so the first update takes the
/// forger's.
#[test]
fn forged_policy_rows_change_nothing() {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::topics::Topics;
    use empower::transport::{Publisher, Subscriber, Transport};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let d = dir("forged");
    let clean = launch_file(
        &d,
        "clean",
        PARAMS,
        "{kind: iceoryx2, namespace: /forged_clean}",
        NODES,
    );
    let o_clean = launch(&clean, &[]);
    assert!(o_clean.status.success(), "{}", text(&o_clean));
    let ns = format!("/forged_{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let (st, ns2) = (stop.clone(), ns.clone());
    let forger = std::thread::spawn(move || {
        let t = Iceoryx2Transport::new(&format!("forger_{}", std::process::id())).unwrap();
        let topics = Topics::new(&ns2);
        let mut w = Subscriber::<PolicyWeights>::new(&t, topics.policy()).unwrap();
        let mut out =
            Publisher::<PolicyRows>::new(&t, topics.policy_rows(), "forged", "env_0").unwrap();
        let (mut answered, mut sent) = (0u64, 0u64);
        while !st.load(Ordering::Relaxed) {
            while let Some(m) = w.try_recv().unwrap() {
                if m.policy_version <= answered || m.phase == "done" {
                    continue;
                }
                answered = m.policy_version;
                // hidden [16, 16]: 16 + 3 × 5 floats after the first layer.
                out.publish(&mut PolicyRows {
                    worker_id: 0,
                    policy_version: m.policy_version,
                    phase: m.phase.clone(),
                    row_len: 31,
                    states: (0..8).collect(),
                    rows: vec![0.5; 8 * 31],
                    ..Default::default()
                })
                .unwrap();
                sent += 1;
            }
            t.wait(Duration::from_millis(100)).unwrap();
        }
        sent
    });
    let held = format!(
        "{PARAMS}env_0:\n  ros__parameters:\n    share_rows: false\nlearner:\n  ros__parameters:\n    rows_wait_ms: 60000\n"
    );
    let f = launch_file(
        &d,
        "forged",
        &held,
        &format!("{{kind: iceoryx2, namespace: {ns}}}"),
        NODES,
    );
    let o = launch(&f, &[]);
    stop.store(true, Ordering::Relaxed);
    let sent = forger.join().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(sent > 0, "the forger heard the run");
    assert_eq!(summary(&o_clean), summary(&o));
    assert_eq!(summary(&o).len(), 3);
    let log = std::fs::read_to_string(d.join("runs/forged/logs/learner.log")).unwrap();
    assert!(
        log.contains("rows of worker 0 v1:") && log.contains("differs from the one computed here"),
        "{log}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
