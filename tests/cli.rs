//! The `empower` binary: outputs and error messages.

mod common;
use common::InTime;

use std::process::Command;

fn empower(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(args)
        .output_in_time()
        .expect("run empower");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("empower-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn map_writes_json_and_png() {
    let json = tmp("four.json");
    let png = tmp("four.png");
    let (ok, stdout, stderr) = empower(&[
        "map",
        "--map",
        "four_rooms",
        "--discounted",
        "--H",
        "8",
        "--json",
        json.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("E_32") && stdout.contains("mean"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["units"], "bits");
    assert_eq!(v["H"], 8);
    let states = v["states"].as_array().unwrap();
    assert_eq!(states.len(), 104);
    let s0 = &states[0];
    assert_eq!(s0["cell"], serde_json::json!([1, 1]));
    // Corner (1,1) of four rooms: 3 cells within 1 move.
    let e1 = s0["horizons"]["1"]["value"].as_f64().unwrap();
    assert!((e1 - 3f64.log2()).abs() < 1e-12);
    assert_eq!(s0["horizons"]["1"]["lower"], s0["horizons"]["1"]["value"]);
    assert!(s0["discounted"]["value"].as_f64().unwrap() > 0.0);
    let p: f64 = s0["policy"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .sum();
    assert!((p - 1.0).abs() < 1e-9);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

/// The paper's map as `empower map` reports it: 167 free cells and an E_32
/// that is nearly flat (spread under 5 % of its max), its min and max those
/// of log2 |cells within 32 moves| by BFS; `large` keeps the 835 cells.
#[test]
fn map_paper_has_167_cells_and_a_nearly_flat_e32() {
    use empower::gridworld::{Gridworld, Map};
    let (ok, stdout, stderr) = empower(&["map", "--map", "paper", "--horizons", "1,32", "--quiet"]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("167 free cells"), "{stdout}");
    let row = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("E_32 "))
        .unwrap_or_else(|| panic!("no E_32 row: {stdout}"));
    let f: Vec<&str> = row.split_whitespace().collect();
    let (min, max): (f64, f64) = (f[1].parse().unwrap(), f[2].parse().unwrap());
    let spread: f64 = f[4].parse().unwrap();
    assert!(
        spread < 5.0 && (spread - 100.0 * (max - min) / max).abs() < 0.01,
        "{row}"
    );
    let w = Gridworld::new(Map::load("paper").unwrap(), 0.0).unwrap();
    let balls: Vec<f64> = (0..w.num_states())
        .map(|s| (w.distances(s).iter().filter(|&&d| d <= 32).count() as f64).log2())
        .collect();
    let bmin = balls.iter().copied().fold(f64::INFINITY, f64::min);
    let bmax = balls.iter().copied().fold(0.0, f64::max);
    assert!(
        (min - bmin).abs() < 1e-4 && (max - bmax).abs() < 1e-4,
        "{row} vs BFS {bmin} {bmax}"
    );
    assert!(stdout.contains("π* at horizon 32: ba"), "{stdout}");
    let (ok, stdout, stderr) = empower(&["map", "--map", "large", "--horizons", "1", "--quiet"]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("835 free cells"), "{stdout}");
}

#[test]
fn nats_are_bits_times_ln2() {
    // `map` on the small slippery map, 2 steps, plus `extra`; its JSON.
    let run = |name: &str, extra: &[&str]| -> serde_json::Value {
        let path = tmp(name);
        let mut args = vec![
            "map",
            "--map",
            "small",
            "--slip",
            "0.2",
            "--horizons",
            "2",
            "--json",
            path.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        assert!(empower(&args).0, "{args:?}");
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    let b = run("b.json", &[]);
    let n = run("n.json", &["--units", "nats"]);
    assert_eq!(n["units"], "nats");
    for (sb, sn) in b["states"]
        .as_array()
        .unwrap()
        .iter()
        .zip(n["states"].as_array().unwrap())
    {
        let vb = sb["horizons"]["2"]["value"].as_f64().unwrap();
        let vn = sn["horizons"]["2"]["value"].as_f64().unwrap();
        assert!((vb * std::f64::consts::LN_2 - vn).abs() < 1e-12);
    }
}

#[test]
fn bad_inputs_give_clear_errors() {
    let bad_map = tmp("bad.txt");
    std::fs::write(&bad_map, "; x\n#..#\n#.?#\n").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "map".into(),
                "--map".into(),
                bad_map.to_str().unwrap().into(),
            ],
            "line 3, column 3",
        ),
        (
            vec!["map".into(), "--map".into(), "nope".into()],
            "unknown map",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--slip".into(),
                "1.5".into(),
            ],
            "--slip",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--horizons".into(),
                "0".into(),
            ],
            "--horizons",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--horizons".into(),
                "x".into(),
            ],
            "--horizons",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--units".into(),
                "furlongs".into(),
            ],
            "--units",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--discounted".into(),
                "--lambda".into(),
                "0".into(),
            ],
            "--lambda",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--tol=-1".into(),
            ],
            "--tol",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--goal".into(),
                "0,0".into(),
            ],
            "wall",
        ),
        (
            vec![
                "map".into(),
                "--map".into(),
                "small".into(),
                "--goal".into(),
                "1".into(),
            ],
            "ROW,COL",
        ),
        (vec!["bench".into(), "warp".into()], "unknown bench"),
    ];
    for (args, needle) in cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, _, stderr) = empower(&a);
        assert!(!ok, "{args:?} should fail");
        assert!(
            stderr.contains(needle),
            "{args:?}: {stderr:?} lacks {needle:?}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

/// Params files and `--ros-args -p` overrides merge as rcl merges them:
/// later files win key by key (into sections too), `-p` last; both phase
/// forms load; sections by full name and nested namespaces apply.
#[test]
fn params_files_and_overrides_merge_as_rcl() {
    use empower::nodes::params::NodeParams;
    let a = tmp("pa.yaml");
    let b = tmp("pb.yaml");
    std::fs::write(
        &a,
        "/**:\n  ros__parameters:\n    seed: 1\n    env: {num_envs: 4, episode_length: 16}\n    phases:\n      - {name: pretrain, steps: 100}\n      - {name: finetune, steps: 50, init: pretrain}\n",
    )
    .unwrap();
    std::fs::write(
        &b,
        "/empower:\n  learner:\n    ros__parameters:\n      env: {num_envs: 8}\n      phases: {name: [pretrain, finetune], steps: [10, 20], init: [random, pretrain]}\n",
    )
    .unwrap();
    let p = NodeParams::load_all(
        &[a.clone(), b.clone()],
        &[
            ("seed".into(), "7".into()),
            ("phases.steps".into(), "[30, 40]".into()),
        ],
        "learner",
        "learner",
    )
    .unwrap();
    assert_eq!(p.run.seed, 7);
    assert_eq!(p.run.env.num_envs, 8);
    assert_eq!(p.run.env.episode_length, 16, "kept from the first file");
    let phases: Vec<(String, u64, String)> = p
        .run
        .phases
        .iter()
        .map(|q| (q.name.clone(), q.steps, q.init.clone()))
        .collect();
    assert_eq!(
        phases,
        [
            ("pretrain".to_string(), 30, "random".to_string()),
            ("finetune".to_string(), 40, "pretrain".to_string())
        ]
    );
    // The second file's section is for /empower/learner only.
    let e = NodeParams::load_all(&[a.clone(), b.clone()], &[], "env", "env_0").unwrap();
    assert_eq!(e.run.env.num_envs, 4);
    // Unequal phase arrays, and an override of an unknown key: errors
    // naming them.
    let err = NodeParams::load_all(
        std::slice::from_ref(&a),
        &[("phases.steps".into(), "[1]".into())],
        "learner",
        "learner",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("name has 2 entries, steps 1"), "{err}");
    let err = NodeParams::load_all(
        std::slice::from_ref(&a),
        &[("sede".into(), "1".into())],
        "learner",
        "learner",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("unknown key `sede`") && err.contains("-p sede"),
        "{err}"
    );
}

/// A node started alone (`empower run`) refuses the values a launch
/// refuses: out of range, a phase of no steps, a name ROS 2 refuses.
#[test]
fn a_node_alone_refuses_what_a_launch_refuses() {
    use empower::nodes::params::NodeParams;
    let f = tmp("pv.yaml");
    std::fs::write(
        &f,
        "/**:\n  ros__parameters: {seed: 1, phases: {name: [pretrain], steps: [5]}}\n",
    )
    .unwrap();
    let refuse = |k: &str, v: &str, name: &str| {
        NodeParams::load_all(
            std::slice::from_ref(&f),
            &[(k.into(), v.into())],
            "env",
            name,
        )
        .unwrap_err()
        .to_string()
    };
    let e = refuse("slip", "1.5", "env_0");
    assert!(
        e.contains("slip: expected a probability in [0, 1], got 1.5"),
        "{e}"
    );
    let e = refuse("phases.steps", "[0]", "env_0");
    assert!(e.contains("phases[0].steps: expected ≥ 1"), "{e}");
    let e = refuse("lambda", "0", "env_0");
    assert!(e.contains("lambda: expected a value in (0, 1]"), "{e}");
    let e = refuse("transport.namespace", "/a b", "env_0");
    assert!(e.contains("transport.namespace: namespace \"/a b\""), "{e}");
    let e = refuse("seed", "2", "env-0");
    assert!(e.contains("name: node name \"env-0\""), "{e}");
}

/// Each node kind takes its own keys: another kind's key in a section
/// for every node is left to that kind, in the node's own section or
/// `-p` it is an error naming the kind it belongs to.
#[test]
fn each_node_kind_takes_its_own_keys() {
    use empower::nodes::params::NodeParams;
    let f = tmp("pk.yaml");
    std::fs::write(
        &f,
        "/**:\n  ros__parameters: {seed: 1, worker_id: 3, checkpoint_every: 7, bag: b.mcap}\nenv:\n  ros__parameters: {share_rows: false}\n",
    )
    .unwrap();
    let files = std::slice::from_ref(&f);
    let e = NodeParams::load_all(files, &[], "env", "env_1").unwrap();
    assert_eq!((e.node.env.worker_id, e.node.env.share_rows), (3, false));
    let l = NodeParams::load_all(files, &[], "learner", "learner").unwrap();
    assert_eq!(l.node.learner.checkpoint_every, 7);
    let r = NodeParams::load_all(files, &[], "recorder", "recorder").unwrap();
    assert_eq!(r.node.recorder.bag, "b.mcap");
    // Not what the env reads: its parts of other kinds stay at defaults.
    assert_eq!(e.node.learner.checkpoint_every, 100);
    assert!(e.node.recorder.bag.is_empty());
    let err = NodeParams::load_all(files, &[("bag".into(), "x".into())], "env", "env_1")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("`bag` is a key of recorder nodes, not of env nodes")
            && err.contains("worker_id")
            && !err.contains("checkpoint_every"),
        "{err}"
    );
    let err = NodeParams::parse(
        "learner:\n  ros__parameters: {share_rows: true}\n",
        "pl.yaml",
        "learner",
        "learner",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.starts_with("pl.yaml: node learner: `share_rows` is a key of env nodes"),
        "{err}"
    );
}

/// `empower run` refuses bad `--ros-args` and a file with no section for
/// the node before it starts (exit 2), naming what is wrong.
#[test]
fn run_refuses_bad_ros_args_before_starting() {
    let f = tmp("pr.yaml");
    std::fs::write(&f, "env_0:\n  ros__parameters: {seed: 1}\n").unwrap();
    let fs = f.to_str().unwrap();
    for (args, want) in [
        (
            vec!["run", "env", "--params", fs, "--name", "env_1"],
            "no section applies to node env_1",
        ),
        (
            vec![
                "run",
                "env",
                "--params",
                fs,
                "--name",
                "env_0",
                "--ros-args",
                "-p",
                "seed=2",
            ],
            "expected NAME:=VALUE",
        ),
        (
            vec![
                "run",
                "env",
                "--params",
                fs,
                "--ros-args",
                "-r",
                "__node:=env_0",
                "-p",
                "num_envs:=2",
            ],
            "unknown key `num_envs`",
        ),
        (
            vec!["run", "env", "--ros-args", "-r", "/a:=/b"],
            "only __node:=NAME",
        ),
        (vec!["run", "env"], "no parameters"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(&args)
            .output_in_time()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

/// The DDS stack's own log reaches the node's log (stderr), at the level
/// `RUST_LOG` gives it (`rustdds=debug` here), tagged `[dds]`; by default
/// only its errors do (none in a healthy start).
#[test]
fn dds_library_logs_reach_the_node_log() {
    let f = tmp("pdds.yaml");
    std::fs::write(
        &f,
        "/**:\n  ros__parameters:\n    transport: {kind: ros2, namespace: /ddslog, domain_id: 96, localhost_only: true}\n",
    )
    .unwrap();
    // Reads the node's stderr until a line passes `until` (or the deadline
    // passes), then stops the node: what it printed up to then.
    let run = |rust_log: Option<&str>, until: &dyn Fn(&str) -> bool| {
        use std::io::BufRead;
        let mut c = Command::new(env!("CARGO_BIN_EXE_empower"));
        c.args(["run", "reward", "--params", f.to_str().unwrap()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        match rust_log {
            Some(l) => c.env("RUST_LOG", l),
            None => c.env_remove("RUST_LOG"),
        };
        let mut child = c.spawn().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let err = child.stderr.take().unwrap();
        let reader = std::thread::spawn(move || {
            for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let deadline = std::time::Instant::now() + common::DEADLINE;
        let mut seen = String::new();
        while let Ok(l) =
            rx.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
        {
            seen.push_str(&l);
            seen.push('\n');
            if until(&l) {
                break;
            }
        }
        child.kill().unwrap();
        child.wait().unwrap();
        drop(rx);
        let _ = reader.join();
        seen
    };
    let loud = run(Some("info,rustdds=debug"), &|l| {
        l.starts_with("[dds] DEBUG rustdds")
    });
    assert!(
        loud.lines().any(|l| l.starts_with("[dds] DEBUG rustdds")),
        "{loud}"
    );
    // By the map the participant is up and has discovered for a while.
    let quiet = run(None, &|l| l.contains("empowerment map ("));
    assert!(quiet.contains("empowerment map ("), "{quiet}");
    assert!(!quiet.contains("[dds]"), "{quiet}");
}
