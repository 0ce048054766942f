//! The ROS 2 toolchain from PyPI against our interfaces: the stock rosidl
//! generators (adapter, parser, Python, C, C++) run on `msg/`, and every
//! generated Python module must compile and import (a field named like a
//! Python keyword breaks the whole package for rclpy).
//!
//! Needs the venv that `.ci/venv.sh` makes (`EMPOWER_VENV`, default
//! `<repo>/.venv`); without it the test says so and skips. CI makes it.

mod common;
use common::{venv_python, InTime};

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
"#;

/// A recorded run's bag decodes message for message in the Python readers
/// (mcap with mcap-ros2-support), the lifecycle statuses included.
#[test]
fn python_readers_decode_every_recorded_message() {
    let Some(py) = venv_or_skip() else { return };
    let dir = run_folder(
        "bag",
        "py",
        "{kind: iceoryx2, namespace: /interop_py}",
        "{exec: recorder}",
        PARAMS,
    );
    launch(&dir);
    let bag = dir.join("runs/py/run.mcap");
    let theirs = common::python_bag_counts(&py, &bag);
    let (msgs, truncated) = empower::bag::read_bag(&bag).unwrap();
    assert!(truncated.is_none());
    let mut ours = std::collections::BTreeMap::new();
    for m in &msgs {
        *ours.entry(m.topic.clone()).or_insert(0u64) += 1;
    }
    assert_eq!(theirs, ours, "every message decoded by the Python readers");
    assert!(ours["/diagnostics"] > 0 && ours["/interop_py/eval"] == 8);

    // The run folder is a rosbag2 bag folder: `rosbags` opens it through
    // its metadata.yaml, and reads what the metadata declares.
    let folder = dir.join("runs/py");
    let rosbags = |expect_files: &[&str]| {
        let (read, files) = rosbags_folder(&py, &folder);
        assert_eq!(files, expect_files);
        read
    };
    assert_eq!(rosbags(&["run.mcap"]), ours, "written by the recorder");
    // A second file (as after a recorder restart), listed by reindex.
    std::fs::copy(folder.join("run.mcap"), folder.join("run.1.mcap")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "reindex"])
        .arg(&folder)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let twice: std::collections::BTreeMap<String, u64> =
        ours.iter().map(|(k, v)| (k.clone(), 2 * v)).collect();
    assert_eq!(rosbags(&["run.mcap", "run.1.mcap"]), twice);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Python analysis example (`docs/analysis.py`: `rosbags` and
/// matplotlib, no empower code) prints, from the bag folder alone, the same
/// summary table the launcher printed from the live run, and draws the curve.
#[test]
fn the_python_analysis_example_reprints_the_launchers_table() {
    let Some(py) = venv_or_skip() else { return };
    let dir = run_folder(
        "analysis",
        "analysis",
        "{kind: iceoryx2, namespace: /interop_analysis}",
        "{exec: recorder}",
        PARAMS,
    );
    let launched = launch(&dir);
    let table = |text: &str| -> Vec<String> {
        text.lines()
            .skip_while(|l| !l.starts_with("phase "))
            .take_while(|l| l.split_whitespace().count() >= 5)
            .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
            .collect()
    };
    let launcher = table(&launched);
    assert_eq!(launcher.len(), 3, "header + 2 phases:\n{launched}");
    let png = dir.join("curve.png");
    let o = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/analysis.py"))
        .arg(dir.join("runs/analysis"))
        .arg(&png)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(table(&String::from_utf8_lossy(&o.stdout)), launcher);
    assert!(
        std::fs::metadata(&png).unwrap().len() > 1000,
        "the curve is drawn"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The venv's python; without it (outside CI) the test says so and skips.
fn venv_or_skip() -> Option<PathBuf> {
    let py = venv_python();
    if py.is_none() {
        eprintln!("skipped: no Python venv with the ROS 2 wheels (run `bash .ci/venv.sh`, or set EMPOWER_VENV)");
        assert!(std::env::var_os("CI").is_none(), "CI must provide the venv");
    }
    py
}

/// A fresh folder for one test, with `PARAMS` (edited by `params`) and a
/// launch file `l.yaml` of run `run_id` over `transport` with the five
/// node kinds (`recorder` is the recorder's entry, to give it params).
fn run_folder(tag: &str, run_id: &str, transport: &str, recorder: &str, params: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("empower_interop_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("p.yaml"), params).unwrap();
    std::fs::write(
        dir.join("l.yaml"),
        format!(
            "run_id: {run_id}\nruns_dir: {}\ntransport: {transport}\nparams: p.yaml\nlaunch:\n  - node: {recorder}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0}}\n  - node: {{exec: learner}}\n",
            dir.join("runs").display()
        ),
    )
    .unwrap();
    dir
}

/// What [`beside_rclpy`] saw.
struct Beside {
    /// The rclpy script's JSON.
    client: serde_json::Value,
    /// The output of the run it watched, and of the same run alone.
    launch: String,
    alone: String,
}

impl Beside {
    /// The summary table's rows (lines starting with a phase's name).
    fn table(text: &str) -> Vec<String> {
        text.lines()
            .filter(|l| {
                ["pretrain", "finetune", "scratch"]
                    .iter()
                    .any(|p| l.starts_with(p))
            })
            .map(str::to_string)
            .collect()
    }

    /// The watched run printed `rows` table rows, the same as the run alone.
    fn assert_same_table(&self, rows: usize) {
        let (launch, alone) = (&self.launch, &self.alone);
        assert_eq!(Beside::table(launch).len(), rows, "{launch}");
        assert_eq!(
            Beside::table(launch),
            Beside::table(alone),
            "{launch}\n{alone}"
        );
    }
}

/// In a network namespace of its own (loopback, multicast on; needs root):
/// `empower launch dir/LAUNCH` over ros2 on `domain` with the rclpy
/// (Fast DDS) script `tests/python/SCRIPT ARGS` beside it, then the run of
/// `dir/l.yaml` alone, with no other participant on the domain. Asserts
/// that all three exit 0. `None` (skipped) without the venv or root.
fn beside_rclpy(dir: &Path, launch: &str, domain: u32, script: &str, args: &str) -> Option<Beside> {
    let py = venv_or_skip()?;
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a network namespace (unshare -n)");
        return None;
    }
    let client = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let sh = format!(
        r#"
ip link set lo up multicast on
ip route add 224.0.0.0/4 dev lo
{exe} launch --quiet {d}/{launch} > {d}/launch.out 2>&1 &
L=$!
RMW_IMPLEMENTATION=rmw_fastrtps_cpp ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID={domain} \
  {py} {client} {args} > {d}/client.json 2> {d}/client.err
echo "client_exit=$?"
wait $L
echo "launch_exit=$?"
{exe} launch --quiet {d}/l.yaml --run-dir {d}/alone > {d}/alone.out 2>&1
echo "alone_exit=$?"
"#,
        exe = env!("CARGO_BIN_EXE_empower"),
        d = dir.display(),
        py = py.display(),
        client = client.display(),
    );
    let o = Command::new("unshare")
        .args(["-n", "bash", "-c", &sh])
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
    let (launch, alone) = (read("launch.out"), read("alone.out"));
    assert!(
        out.contains("client_exit=0"),
        "{out}\n{}",
        read("client.err")
    );
    assert!(out.contains("launch_exit=0"), "{out}\n{launch}");
    assert!(out.contains("alone_exit=0"), "{out}\n{alone}");
    let client = serde_json::from_str(&read("client.json")).expect("the script's JSON");
    Some(Beside {
        client,
        launch,
        alone,
    })
}

/// `rosbags` on a run folder (`tests/python/read_folder.py`): the messages
/// it read per topic, which must be what the folder's metadata.yaml
/// declares, and the files that metadata lists.
fn rosbags_folder(
    py: &std::path::Path,
    folder: &std::path::Path,
) -> (std::collections::BTreeMap<String, u64>, Vec<String>) {
    let o = Command::new(py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_folder.py"))
        .arg(folder)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let read: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(v["read"].clone()).unwrap();
    let declared: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(v["declared"].clone()).unwrap();
    assert_eq!(read, declared, "metadata.yaml declares what the files hold");
    assert_eq!(v["total"].as_u64().unwrap(), read.values().sum::<u64>());
    let files: Vec<String> = serde_json::from_value(v["files"].clone()).unwrap();
    (read, files)
}

/// `empower launch --quiet <dir>/l.yaml`, which must succeed; its output.
fn launch(dir: &std::path::Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["launch", "--quiet"])
        .arg(dir.join("l.yaml"))
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn rosidl_generators_accept_every_message() {
    let Some(py) = venv_python() else {
        eprintln!("skipped: no Python venv with the ROS 2 wheels (run `bash .ci/venv.sh`, or set EMPOWER_VENV)");
        if std::env::var_os("CI").is_some() {
            panic!("CI must provide the venv (.ci/run makes it)");
        }
        return;
    };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("empower_rosidl_{}", std::process::id()));
    let o = Command::new(py)
        .arg(root.join("tests/python/rosidl_check.py"))
        .arg(root.join("msg"))
        .arg(&out)
        .output_in_time()
        .unwrap();
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    eprintln!("{text}");
    assert!(o.status.success(), "rosidl check failed:\n{text}");
    // One line per message, each generator ok.
    for m in [
        "EmpowermentMap",
        "EvalResult",
        "GridMap",
        "LayerShape",
        "MsgHeader",
        "PolicyRows",
        "PolicyWeights",
        "TrainStats",
        "TransitionBatch",
    ] {
        assert!(
            text.contains(&format!("{m}: idl ok, py ok, c ok, cpp ok")),
            "{m}:\n{text}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// A ROS 2 tool sees each node's topics and logs: an rclpy node (Fast DDS,
/// from PyPI) asks the graph, as `ros2 node info` does, which topics every
/// node of a running ros2 run publishes and subscribes, and reads every
/// node's log lines on `/rosout`. Runs in a network
/// namespace of its own (needs root, like CI).
#[test]
fn ros2_graph_attaches_topics_to_nodes() {
    // Long enough for the probe to look while the run goes.
    let dir = run_folder(
        "graph",
        "graph",
        "{kind: ros2, namespace: /graph, domain_id: 61, localhost_only: true}",
        "{exec: recorder}",
        &PARAMS.replace("steps: 4096}", "steps: 600000}"),
    );
    // The probe waits until it has seen each of these (or its 30 s are up).
    const EXPECTED: &[(&str, &str, &str)] = &[
        ("learner", "pub", "/graph/policy"),
        ("learner", "pub", "/graph/stats"),
        ("learner", "pub", "/diagnostics"),
        ("learner", "sub", "/graph/transitions/rewarded"),
        ("learner", "sub", "/graph/eval"),
        ("env_0", "pub", "/graph/transitions/raw"),
        ("env_0", "sub", "/graph/policy"),
        ("reward", "pub", "/graph/transitions/rewarded"),
        ("reward", "pub", "/graph/map"),
        ("reward", "sub", "/graph/transitions/raw"),
        ("evaluator", "pub", "/graph/eval"),
        ("recorder", "sub", "/graph/transitions/raw"),
        ("recorder", "sub", "/diagnostics"),
    ];
    let expected: Vec<String> = EXPECTED
        .iter()
        .map(|(n, d, t)| format!("{n}:{d}:{t}"))
        .collect();
    let args = format!(
        "/graph learner,env_0,reward,evaluator,recorder 30 {}",
        expected.join(",")
    );
    let Some(ran) = beside_rclpy(&dir, "l.yaml", 61, "graph_probe.py", &args) else {
        return;
    };
    let seen = &ran.client;
    let has = |node: &str, dir: &str, topic: &str| {
        seen[node][dir]
            .as_array()
            .is_some_and(|a| a.iter().any(|t| t == topic))
    };
    for &(node, dir_, topic) in EXPECTED {
        assert!(has(node, dir_, topic), "{node} {dir_} {topic}: {seen}");
    }
    // `ros2 lifecycle get` on every node while the run goes: each is a
    // managed node, active while it trains, with the transitions rclcpp
    // offers from there; the run drives its own lifecycle, so a change
    // asked from outside is refused.
    let lc = &seen["lifecycle"];
    let lc_s = &seen["lifecycle_s"];
    for n in ["learner", "env_0", "reward", "evaluator", "recorder"] {
        assert_eq!(
            lc[n]["state"],
            serde_json::json!([3, "active"]),
            "{n} (after {lc_s} s): {lc}"
        );
        let want = serde_json::json!(["deactivate", "shutdown"]);
        assert_eq!(lc[n]["transitions"], want, "{n} (after {lc_s} s): {lc}");
        assert_eq!(lc[n]["states"], 11, "{n} (after {lc_s} s): {lc}");
        assert_eq!(
            lc[n]["change_accepted"], false,
            "{n} (after {lc_s} s): {lc}"
        );
    }
    // The learner's transition events as they happened (the probe may join
    // after the first): each goes from the state the last one reached.
    let ev = seen["events"].as_array().expect("events");
    for w in ev.windows(2) {
        assert_eq!(w[0][2], w[1][0], "{ev:?}");
    }
    // The latched empowerment grid, as RViz and Foxglove receive it.
    let grid = &seen["grid"];
    assert_eq!(grid["frame_id"], "map", "{grid}");
    assert_eq!(grid["width"], 13, "{grid}");
    assert_eq!(grid["cells"], 13 * 13, "{grid}");
    assert_eq!(grid["max"], 100, "{grid}");
    // The same run without the rclpy node on the domain: the same table.
    ran.assert_same_table(2);
    // `ros2 param` on the learner: every run and node setting listed and
    // readable, typed as ROS 2 types, read-only.
    let params = &seen["params"];
    let listed = params["list"].as_array().expect("list_parameters answered");
    for n in [
        "seed",
        "algorithm",
        "goal",
        "env.num_envs",
        "phases.name",
        "checkpoint_every",
    ] {
        assert!(listed.iter().any(|x| x == n), "{n} not listed: {params}");
    }
    let get = &params["get"];
    assert_eq!(get["seed"], 3, "{params}");
    assert_eq!(get["algorithm"], "reinforce", "{params}");
    assert_eq!(get["goal"], serde_json::json!([11, 11]), "{params}");
    assert_eq!(get["env.num_envs"], 4, "{params}");
    assert_eq!(
        get["phases.name"],
        serde_json::json!(["pretrain", "finetune"]),
        "{params}"
    );
    assert_eq!(
        get["phases.steps"],
        serde_json::json!([600000, 2048]),
        "{params}"
    );
    assert!(get["no_such_parameter"].is_null(), "{params}");
    // ParameterType: INTEGER 2, STRING 4, INTEGER_ARRAY 7, DOUBLE 3, NOT_SET 0.
    let types = &params["types"];
    assert_eq!(
        [
            &types["seed"],
            &types["algorithm"],
            &types["goal"],
            &types["lambda"],
            &types["no_such_parameter"]
        ],
        [2, 4, 7, 3, 0],
        "{params}"
    );
    assert_eq!(params["read_only"], serde_json::json!([true]), "{params}");
    assert_eq!(params["set"], serde_json::json!([false]), "{params}");
    // Every node's log lines on /rosout, under the logger `graph.<node>`.
    for node in ["learner", "env_0", "reward", "evaluator", "recorder"] {
        let lines = seen["rosout"][format!("graph.{node}")].as_array();
        assert!(
            lines.is_some_and(|l| l.iter().any(|m| m == "started (ros2 transport)")),
            "{node} on /rosout: {}",
            seen["rosout"]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// An rclpy lifecycle client drives the quickstart run over ros2, launched
/// with `lifecycle: managed`: it configures every node, finds them held
/// (inactive, nothing published), activates them; then it pauses the env
/// worker (`deactivate`), holds it 3 s and resumes it (`activate`). Each
/// node reports each state, refuses what it does not take, no timeout
/// fires, and the run's table is, bit for bit, that of the quickstart
/// launched as usual (activating itself, never paused).
#[test]
fn a_managed_run_and_a_paused_env_change_nothing() {
    // In the order a lifecycle manager would bring them up.
    const NODES: [&str; 5] = ["recorder", "reward", "evaluator", "env_0", "learner"];
    let dir = run_folder(
        "pause",
        "pause",
        "{kind: ros2, namespace: /pause, domain_id: 62, localhost_only: true}",
        "{exec: recorder}",
        &std::fs::read_to_string(
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("launch_configs/quickstart_params.yaml"),
        )
        .unwrap(),
    );
    let l = dir.join("l.yaml");
    let managed = std::fs::read_to_string(&l)
        .unwrap()
        .replace("params: p.yaml\n", "params: p.yaml\nlifecycle: managed\n");
    std::fs::write(dir.join("managed.yaml"), managed).unwrap();
    let args = format!("/pause env_0 3 {} 2", NODES.join(","));
    let Some(ran) = beside_rclpy(&dir, "managed.yaml", 62, "lifecycle_pause.py", &args) else {
        return;
    };
    let seen = &ran.client;
    // The bring-up, as nav2's lifecycle manager does it.
    let up = &seen["bringup"];
    let all = |v: serde_json::Value| vec![v; NODES.len()];
    for (k, want) in [
        ("unconfigured", all(true.into())),
        ("configure", all(true.into())),
        ("inactive", all(true.into())),
        ("held", all("inactive".into())),
        ("activate", all(true.into())),
        ("active", all(true.into())),
    ] {
        assert_eq!(up[k], serde_json::Value::from(want), "{k}: {up}");
    }
    // Held: no node sent a message, not even the latched maps, which come
    // once the reward node is active.
    for n in NODES {
        assert_eq!(up["published_while_held"][n], "", "{n}: {up}");
    }
    assert_eq!(up["grids_while_held"], 0, "{up}");
    assert!(up["grids_once_active"].as_u64() >= Some(1), "{up}");
    for (k, want) in [
        ("active_first", true),
        ("deactivate", true),
        ("inactive", true),
        ("second_deactivate", false),
        ("learner_activate", false),
        ("activate", true),
        ("active_again", true),
    ] {
        assert_eq!(seen[k], want, "{k}: {seen}");
    }
    assert_eq!(seen["still_inactive"], "inactive", "{seen}");
    let events = seen["events"].to_string();
    assert!(
        events.contains(r#"["unconfigured","configure","configuring"]"#)
            && events.contains(r#"["active","deactivate","inactive"]"#)
            && events.contains(r#"["inactive","activate","active"]"#),
        "{events}"
    );
    // The learner waited out the pause: no worker timeout, no partial update.
    let learner = std::fs::read_to_string(dir.join("runs/pause/logs/learner.log")).unwrap();
    assert!(!learner.contains("workers answered within"), "{learner}");
    ran.assert_same_table(3);
}

/// A recorder with rosbag2's `max_bag_size` splits the bag into
/// `run.mcap`, `run.1.mcap`, … — each a complete file — and the run folder
/// opens in `rosbags` as one bag holding every message once.
#[test]
fn a_split_bag_is_one_rosbag2_folder() {
    let Some(py) = venv_or_skip() else { return };
    let dir = run_folder(
        "split",
        "split",
        "{kind: iceoryx2, namespace: /interop_split}",
        "{exec: recorder, param: [{name: max_bag_size, value: 20000}]}",
        PARAMS,
    );
    launch(&dir);
    let folder = dir.join("runs/split");
    let files = empower::bag::folder::bag_files(&folder).unwrap();
    assert!(files.len() >= 3, "split into several files: {files:?}");
    let mut ours = std::collections::BTreeMap::new();
    for f in &files {
        assert!(
            empower::bag::is_complete(f).unwrap(),
            "{} is whole",
            f.display()
        );
        for m in empower::bag::BagReader::open(f).unwrap() {
            *ours.entry(m.topic).or_insert(0u64) += 1;
        }
    }
    let (read, listed) = rosbags_folder(&py, &folder);
    assert_eq!(read, ours, "rosbags reads every message of every file");
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    assert_eq!(listed, names, "metadata.yaml lists the files in order");
    assert!(ours["/interop_split/eval"] == 8);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A ParameterValue as the JSON value rclpy prints for it.
fn param_json(v: &empower::msgs::parameters::ParameterValue) -> serde_json::Value {
    use empower::msgs::parameters::kind;
    use serde_json::json;
    match v.kind {
        kind::BOOL => json!(v.bool_value),
        kind::INTEGER => json!(v.integer_value),
        kind::DOUBLE => json!(v.double_value),
        kind::STRING => json!(v.string_value),
        kind::BOOL_ARRAY => json!(v.bool_array_value),
        kind::INTEGER_ARRAY => json!(v.integer_array_value),
        kind::DOUBLE_ARRAY => json!(v.double_array_value),
        kind::STRING_ARRAY => json!(v.string_array_value),
        _ => serde_json::Value::Null,
    }
}

/// rcl (through rclpy, `--ros-args --params-file`) loads the shipped
/// params file and the files the launcher writes for its nodes, and every
/// parameter it reads has the value and type our nodes use (and that
/// `ros2 param get` shows).
#[test]
fn rcl_loads_our_params_files_with_our_values() {
    let Some(py) = venv_or_skip() else { return };
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a network namespace (unshare -n)");
        return;
    }
    use empower::nodes::params::{ros_parameters, NodeParams};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("empower_interop_rcl_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // (file, namespace, node name, kind, parameters it must have)
    let mut cases = vec![(
        root.join("launch_configs/quickstart_params.yaml"),
        "/empower".to_string(),
        "learner".to_string(),
        "learner".to_string(),
        vec![
            "seed",
            "goal",
            "phases.name",
            "phases.init",
            "env.num_envs",
            "checkpoint_every",
        ],
    )];
    let plan = empower::launch::plan(
        &root.join("launch_configs/multi_worker.yaml"),
        Some(&dir.join("run")),
    )
    .unwrap();
    for n in &plan.nodes {
        let f = dir.join(format!("{}.yaml", n.name));
        std::fs::write(&f, &n.params_yaml).unwrap();
        cases.push((
            f,
            n.params.run.transport.namespace.clone(),
            n.name.clone(),
            n.kind.name().to_string(),
            if n.kind.name() == "env" {
                vec!["run_id", "nodes.env_2", "phases.steps", "worker_id"]
            } else {
                vec!["run_id", "nodes.env_2", "transport.kind", "phases.steps"]
            },
        ));
    }
    for (file, ns, name, kind, must) in cases {
        let o = Command::new("unshare")
            .args(["-n"])
            .arg(&py)
            .arg(root.join("tests/python/rcl_params.py"))
            .arg(&file)
            .args([&ns, &name])
            .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
            .output_in_time()
            .unwrap();
        assert!(
            o.status.success(),
            "{}: {}",
            file.display(),
            String::from_utf8_lossy(&o.stderr)
        );
        let rcl: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&o.stdout).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        let ours: std::collections::BTreeMap<String, serde_json::Value> = ros_parameters(
            &NodeParams::parse(&text, &file.display().to_string(), &kind, &name).unwrap(),
        )
        .iter()
        .map(|p| (p.name.clone(), param_json(&p.value)))
        .collect();
        for m in must {
            assert!(
                rcl.contains_key(m),
                "{}: rcl has no {m}: {rcl:?}",
                file.display()
            );
        }
        for (k, v) in &rcl {
            assert_eq!(Some(v), ours.get(k), "{}: {k}", file.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
