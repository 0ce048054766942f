//! Bags: what the recorder writes is readable, and a recorder killed
//! mid-run leaves a file readable up to its last flushed chunk.

mod common;
use common::{InTime, WaitInTime};

use empower::bag::{info, read_bag, BagWriter};
use empower::msgs::{all_schemas, EvalResult, Message, MsgHeader};
use empower::transport::topics::Topics;

fn eval(seq: u64) -> Vec<u8> {
    EvalResult {
        header: MsgHeader {
            publisher: "evaluator".into(),
            seq,
            ..Default::default()
        },
        mean_return: seq as f64,
        ..Default::default()
    }
    .encode()
}

#[test]
fn a_finished_bag_round_trips() {
    let path = std::env::temp_dir().join(format!("empower_bag_ok_{}.mcap", std::process::id()));
    let topics = Topics::default();
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    for i in 0..100 {
        w.write(&topics.eval().name, 1000 + i, 1000 + i, &eval(i))
            .unwrap();
    }
    w.finish().unwrap();
    let (msgs, truncated) = read_bag(&path).unwrap();
    assert!(truncated.is_none());
    assert_eq!(msgs.len(), 100);
    assert_eq!(msgs[0].ros_type, "empower_msgs/msg/EvalResult");
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(EvalResult::decode(&m.data).unwrap().mean_return, i as f64);
    }
    let (topics_info, dur) = info(&msgs);
    assert_eq!(topics_info.len(), 1);
    assert_eq!(topics_info[0].gaps, 0);
    assert!((dur - 99e-9).abs() < 1e-12);
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_killed_recorder_leaves_a_readable_bag() {
    let path = std::env::temp_dir().join(format!("empower_bag_kill_{}.mcap", std::process::id()));
    let topics = Topics::default();
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    for i in 0..50 {
        w.write(&topics.eval().name, i, i, &eval(i)).unwrap();
    }
    w.flush().unwrap();
    for i in 50..80 {
        w.write(&topics.eval().name, i, i, &eval(i)).unwrap();
    }
    // No finish, no destructor: what a SIGKILL leaves behind.
    std::mem::forget(w);
    let (msgs, truncated) = read_bag(&path).unwrap();
    assert!(truncated.is_some(), "the reader says the file ends early");
    assert!(
        msgs.len() >= 50,
        "everything up to the last flush: {}",
        msgs.len()
    );
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(EvalResult::decode(&m.data).unwrap().header.seq, i as u64);
    }
    let _ = std::fs::remove_file(&path);
}

#[test]
fn bag_play_republishes_every_message_in_order() {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::topics::Topics;
    use empower::transport::{Subscriber, Transport};
    use std::time::Duration;
    let ns = format!("/play_{}", std::process::id());
    let topics = Topics::new(&ns);
    let path = std::env::temp_dir().join(format!("empower_bag_play_{}.mcap", std::process::id()));
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    for i in 0..20 {
        w.write(&topics.eval().name, i * 1000, i * 1000, &eval(i))
            .unwrap();
    }
    w.finish().unwrap();
    let t = Iceoryx2Transport::new("bag_play_test").unwrap();
    let mut sub = Subscriber::<EvalResult>::new(&t as &dyn Transport, topics.eval()).unwrap();
    let _ = sub.recv_timeout(Duration::from_millis(10)).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "play"])
        .arg(&path)
        .args(["--rate", "0.5", "--linger", "2"])
        .spawn()
        .unwrap();
    let mut got = Vec::new();
    while got.len() < 20 {
        match sub.recv_timeout(Duration::from_secs(10)).unwrap() {
            Some(m) => got.push(m.header.seq),
            None => break,
        }
    }
    let out = child.wait_in_time().unwrap();
    assert!(out.status.success());
    assert_eq!(
        got,
        (0..20).collect::<Vec<u64>>(),
        "every message, in order, unchanged"
    );
    let _ = std::fs::remove_file(&path);
}

/// `bag play` as `ros2 bag play`: it waits for a subscriber before the
/// first message, plays only the chosen topics (`--exclude`) inside the
/// window (`--start-offset`, `--duration`) under a new name (`--remap`), as
/// fast as the subscriber takes them (`--rate 0`), and publishes the bag's
/// time on `/clock`.
#[test]
fn bag_play_selects_a_window_remaps_and_clocks() {
    use empower::msgs::TrainStats;
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::topics::Topic;
    use empower::transport::{Qos, Subscriber, Transport};
    use std::time::{Duration, Instant};
    let ns = format!("/playw_{}", std::process::id());
    let topics = Topics::new(&ns);
    let path = std::env::temp_dir().join(format!("empower_bag_playw_{}.mcap", std::process::id()));
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    let t0 = 1_000_000_000_000u64;
    for i in 0..300u64 {
        // One message per millisecond of bag time on each topic.
        let at = t0 + i * 1_000_000;
        w.write(&topics.eval().name, at, at, &eval(i)).unwrap();
        w.write(
            &topics.stats().name,
            at,
            at,
            &TrainStats::default().encode(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let replay = format!("{ns}/eval_replay");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "play"])
        .arg(&path)
        .args([
            "--rate",
            "0",
            "--linger",
            "2",
            "--wait-for-subscribers",
            "1",
        ])
        .args(["--exclude", ".*/stats$"])
        .args(["--start-offset", "0.1", "--duration", "0.1"])
        .arg("--remap")
        .arg(format!("{}:={replay}", topics.eval().name))
        .args(["--clock", "1000"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Nobody subscribes yet: the player waits (at rate 0 it would
    // otherwise be done within its 2 s linger, which leaves this test the
    // time to take every message even on a loaded machine).
    std::thread::sleep(Duration::from_millis(1000));
    assert!(
        child.try_wait().unwrap().is_none(),
        "waits for a subscriber"
    );
    let t = Iceoryx2Transport::new("bag_playw_test").unwrap();
    let clock_topic = Topic {
        name: "/clock".into(),
        ros_type: "rosgraph_msgs/msg/Clock".into(),
        qos: Qos {
            latched: false,
            lossy: true,
            depth: 1,
            never_waits: false,
        },
    };
    let mut clock = t.subscriber(&clock_topic).unwrap();
    let mut eval_topic = topics.eval();
    eval_topic.name = replay.clone();
    let mut sub = Subscriber::<EvalResult>::new(&t as &dyn Transport, eval_topic).unwrap();
    let mut got = Vec::new();
    let mut last_clock = None;
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        while let Some(m) = sub.try_recv().unwrap() {
            got.push(m.header.seq);
        }
        while let Some(c) = clock.try_recv().unwrap() {
            assert_eq!(c.len(), 12, "CDR of rosgraph_msgs/Clock");
            let sec = i32::from_le_bytes(c[4..8].try_into().unwrap()) as u64;
            let nsec = u32::from_le_bytes(c[8..12].try_into().unwrap()) as u64;
            last_clock = Some(sec * 1_000_000_000 + nsec);
        }
        if got.len() >= 101 && last_clock == Some(t0 + 200_000_000) {
            break;
        }
        t.wait(Duration::from_millis(20)).unwrap();
    }
    let out = child.wait_in_time().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("played 101 messages on 1 topics"));
    assert_eq!(
        got,
        (100..=200).collect::<Vec<u64>>(),
        "the window's messages, in order, under the new name"
    );
    assert_eq!(
        last_clock,
        Some(t0 + 200_000_000),
        "the clock ends at the last message"
    );
    let _ = std::fs::remove_file(&path);
}

/// `bag info` reads a complete bag's statistics from its summary (the
/// footer, the summary section and one metadata record) and prints exactly
/// what streaming every message prints: the same bag with its summary cut
/// off (all messages still there) takes the streaming path.
#[test]
fn bag_info_from_the_summary_equals_the_streamed_scan() {
    let dir = std::env::temp_dir().join(format!("empower_bag_info_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let full = dir.join("full.mcap");
    let topics = Topics::default();
    let mut w = BagWriter::create(&full, &topics.all(), &all_schemas()).unwrap();
    let mut t = 1_000u64;
    // 100 evaluations with seq 5 and 17 lost; weights recorded every 3rd.
    for i in (0..100u64).filter(|i| *i != 5 && *i != 17) {
        t += 1000;
        w.write(&topics.eval().name, t, t, &eval(i)).unwrap();
    }
    for i in (0..60u64).step_by(3) {
        t += 1000;
        let mut p = empower::msgs::PolicyWeights::default();
        p.header.publisher = "learner".into();
        p.header.seq = i;
        w.write(&topics.policy().name, t, t, &p.encode()).unwrap();
    }
    w.finish().unwrap();
    assert!(
        empower::bag::stats::read(&full).is_some(),
        "the summary holds the statistics"
    );
    // The same messages without the summary: cut where it starts (the
    // footer's summary start, 29 + 8 bytes before the end).
    let bytes = std::fs::read(&full).unwrap();
    let n = bytes.len();
    let start = u64::from_le_bytes(bytes[n - 37 + 9..n - 37 + 17].try_into().unwrap()) as usize;
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..start]).unwrap();
    assert!(empower::bag::stats::read(&cut).is_none());
    let info = |p: &std::path::Path| -> Vec<String> {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["bag", "info"])
            .arg(p)
            .output_in_time()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| !l.starts_with("file:"))
            .map(String::from)
            .collect()
    };
    let (fast, streamed) = (info(&full), info(&cut));
    assert_eq!(fast, streamed);
    let row = |name: &str| -> Vec<String> {
        fast.iter()
            .find(|l| l.starts_with(name))
            .unwrap()
            .split_whitespace()
            .map(String::from)
            .collect()
    };
    // topic, type, count, bytes, rate, lost, unrecorded, QoS, publishers
    let e = row(&topics.eval().name);
    assert_eq!(
        (e[2].as_str(), e[5].as_str(), e[6].as_str()),
        ("98", "2", "0")
    );
    let depth = topics.eval().qos.depth;
    assert_eq!(e[7], format!("reliable/volatile/keep_last:{depth}"));
    let p = row(&topics.policy().name);
    assert_eq!(
        (p[2].as_str(), p[5].as_str(), p[6].as_str(), p[7].as_str()),
        ("20", "0", "38", "reliable/transient_local/keep_last:1")
    );
    // Start and end: the first message at 2 µs, the last at 119 µs.
    assert!(
        fast.contains(&"start:      1970-01-01 00:00:00.000002000 UTC".to_string()),
        "{fast:?}"
    );
    assert!(
        fast.contains(&"end:        1970-01-01 00:00:00.000119000 UTC".to_string()),
        "{fast:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bag recover` makes a truncated bag whole: cut a bag of four flushed
/// chunks at many points; each recovery is a complete file holding exactly
/// the messages the truncated one still had, every one decoding, and the
/// independent Python reader (when the venv is there) reads them all.
#[test]
fn recover_makes_truncated_bags_whole() {
    use empower::bag::{is_complete, recover};
    let dir = std::env::temp_dir().join(format!("empower_bag_recover_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let full = dir.join("full.mcap");
    let topics = Topics::default();
    let mut w = BagWriter::create(&full, &topics.all(), &all_schemas()).unwrap();
    for i in 0..400u64 {
        w.write(&topics.eval().name, i, i, &eval(i)).unwrap();
        if i % 100 == 99 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&full).unwrap();
    let py = common::venv_python();
    let mut cuts = 0;
    for k in 1..24 {
        let cut = bytes.len() * k / 24;
        let t = dir.join(format!("cut_{k}.mcap"));
        std::fs::write(&t, &bytes[..cut]).unwrap();
        let (before, stopped) = read_bag(&t).unwrap();
        assert!(stopped.is_some(), "a cut file is incomplete");
        let out = dir.join(format!("cut_{k}.recovered.mcap"));
        let r = recover(&t, &out).unwrap();
        assert!(
            is_complete(&out).unwrap(),
            "the recovered file ends properly"
        );
        let (after, stopped) = read_bag(&out).unwrap();
        assert!(stopped.is_none());
        assert_eq!(after.len(), before.len());
        assert_eq!(r.messages as usize, before.len());
        for (i, m) in after.iter().enumerate() {
            assert_eq!(EvalResult::decode(&m.data).unwrap().header.seq, i as u64);
        }
        if let Some(py) = &py {
            let counts = common::python_bag_counts(py, &out);
            assert_eq!(counts.values().sum::<u64>(), before.len() as u64, "cut {k}");
        }
        cuts += 1;
    }
    assert_eq!(cuts, 23);
    // Nothing recoverable from a file cut inside its header.
    let t = dir.join("tiny.mcap");
    std::fs::write(&t, &bytes[..4]).unwrap();
    assert!(recover(&t, &dir.join("tiny.out.mcap")).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bag_visits_counts_each_phase_once_and_only_its_run() {
    use empower::msgs::{EmpowermentMap, GridMap, TransitionBatch};
    let dir = std::env::temp_dir().join(format!("empower_bag_visits_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let topics = Topics::default();
    let header = |run: &str| MsgHeader {
        run_id: run.into(),
        publisher: "x".into(),
        ..Default::default()
    };
    // 2 x 3 cells, (0,1) a wall: free cells (0,0) (0,2) (1,0) (1,1) (1,2)
    // are states 0..5.
    let map = GridMap {
        header: header("r"),
        name: "tiny".into(),
        rows: 2,
        cols: 3,
        walls: vec![0, 1, 0, 0, 0, 0],
        ..Default::default()
    };
    let emp = EmpowermentMap {
        header: header("r"),
        units: "bits".into(),
        kind: EmpowermentMap::KIND_N_STEP,
        horizon: 1,
        values: vec![1.0, 2.0, 3.0, 4.0, 5.0],
        ..Default::default()
    };
    let batch = |run: &str, phase: &str, states: Vec<u32>| {
        TransitionBatch {
            header: header(run),
            phase: phase.into(),
            num_envs: 1,
            steps: states.len() as u32,
            states,
            ..Default::default()
        }
        .encode()
    };
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    let raw = topics.transitions_raw().name;
    let mut t = 0;
    let mut put = |w: &mut BagWriter, topic: &str, data: Vec<u8>| {
        t += 1;
        w.write(topic, t, t, &data).unwrap();
    };
    put(&mut w, &topics.grid_map().name, map.encode());
    put(&mut w, &topics.empowerment_map().name, emp.encode());
    put(&mut w, &raw, batch("r", "pretrain", vec![0, 0, 4, 4, 4]));
    put(&mut w, &raw, batch("r", "finetune", vec![1, 2]));
    put(&mut w, &raw, batch("r", "pretrain", vec![3]));
    // Not counted: another run's batch, and the rewarded copy of a batch.
    put(&mut w, &raw, batch("other", "pretrain", vec![1, 1, 1]));
    put(
        &mut w,
        &topics.transitions_rewarded().name,
        batch("r", "pretrain", vec![0, 0, 4, 4, 4]),
    );
    w.finish().unwrap();
    let png = dir.join("v.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "visits"])
        .arg(&path)
        .arg("--out")
        .arg(&png)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.join("v.csv")).unwrap();
    let mut rows: Vec<&str> = csv.lines().skip(1).collect();
    rows.sort();
    assert_eq!(
        rows,
        [
            "finetune,0,0,0,1",
            "finetune,0,2,1,2",
            "finetune,1,0,1,3",
            "finetune,1,1,0,4",
            "finetune,1,2,0,5",
            "pretrain,0,0,2,1",
            "pretrain,0,2,0,2",
            "pretrain,1,0,0,3",
            "pretrain,1,1,1,4",
            "pretrain,1,2,3,5",
        ]
    );
    // Mean empowerment of the visits: pretrain (2·1 + 4 + 3·5) / 6 = 3.5,
    // finetune (2 + 3) / 2 = 2.5.
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("3.500") && said.contains("2.500"), "{said}");
    assert!(png.exists() && dir.join("v.svg").exists() && dir.join("v_empowerment.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bag_compare_groups_runs_by_label_and_phase() {
    let dir = std::env::temp_dir().join(format!("empower_bag_compare_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let topics = Topics::default();
    let ev = |run: &str, phase: &str, steps: u64, f: f64| {
        EvalResult {
            header: MsgHeader {
                run_id: run.into(),
                publisher: "evaluator".into(),
                ..Default::default()
            },
            phase: phase.into(),
            phase_env_steps: steps,
            fraction_of_optimal: f,
            ..Default::default()
        }
        .encode()
    };
    // (bag, [(run id, phase, phase steps, return / optimal)]).
    type Evals<'a> = Vec<(&'a str, &'a str, u64, f64)>;
    let bags: [(&str, Evals); 3] = [
        (
            "cfgA_seed0",
            vec![
                ("cfgA_seed0", "finetune", 0, 0.2),
                ("cfgA_seed0", "finetune", 10, 0.4),
                ("cfgA_seed0", "pretrain", 0, 0.5),
            ],
        ),
        (
            "cfgA_seed1",
            vec![
                ("cfgA_seed1", "finetune", 0, 0.4),
                ("cfgA_seed1", "finetune", 10, 0.8),
            ],
        ),
        (
            "cfgB_seed0",
            vec![
                ("cfgB_seed0", "finetune", 0, 0.1),
                // Another run's message in this bag is not counted.
                ("other", "finetune", 0, 0.99),
                ("cfgB_seed0", "finetune", 10, 0.3),
            ],
        ),
    ];
    let mut paths = Vec::new();
    for (name, evals) in &bags {
        let p = dir.join(format!("{name}.mcap"));
        let mut w = BagWriter::create(&p, &topics.all(), &all_schemas()).unwrap();
        for (t, (run, phase, steps, f)) in evals.iter().enumerate() {
            let t = 1 + t as u64;
            w.write(&topics.eval().name, t, t, &ev(run, phase, *steps, *f))
                .unwrap();
        }
        w.finish().unwrap();
        paths.push(p);
    }
    let out = dir.join("cmp.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "compare"])
        .args(&paths)
        .args(["--label", r"^(.*)_seed\d+$", "--out"])
        .arg(&out)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // cfgA finetune: AUCs 0.3 and 0.6 (mean 0.45, s.e.m. 0.15), finals 0.4
    // and 0.8 (0.6 ± 0.2); one run each for the others.
    let md = std::fs::read_to_string(dir.join("cmp.md")).unwrap();
    let rows: Vec<&str> = md.lines().skip(2).collect();
    assert_eq!(
        rows,
        [
            "| cfgA finetune | 2 | 0.450 ± 0.150 | 0.600 ± 0.200 |",
            "| cfgA pretrain | 1 | 0.500 ± 0.000 | 0.500 ± 0.000 |",
            "| cfgB finetune | 1 | 0.200 ± 0.000 | 0.300 ± 0.000 |",
        ]
    );
    assert!(dir.join("cmp.csv").exists() && dir.join("cmp.svg").exists() && out.exists());
    // A run id the label does not match is an error naming it.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "compare"])
        .arg(&paths[0])
        .args(["--label", "^zzz"])
        .arg("--out")
        .arg(&out)
        .output_in_time()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cfgA_seed0"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bag_play_namespace_prefixes_every_topic() {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    use empower::transport::{Subscriber, Transport};
    use std::time::{Duration, Instant};
    let ns = format!("/playns_{}", std::process::id());
    let topics = Topics::new(&ns);
    let path = std::env::temp_dir().join(format!("empower_bag_playns_{}.mcap", std::process::id()));
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    for i in 0..5u64 {
        w.write(&topics.eval().name, 1000 + i, 1000 + i, &eval(i))
            .unwrap();
    }
    w.finish().unwrap();
    let play = |namespace: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
            .args(["bag", "play"])
            .arg(&path)
            .args([
                "--rate",
                "0",
                "--linger",
                "2",
                "--wait-for-subscribers",
                "1",
            ])
            .args(["--namespace", namespace])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    // Not an absolute ROS name: refused, naming the option.
    let bad = play("replay/9x").wait_in_time().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--namespace"));
    let child = play("/replay/");
    let t = Iceoryx2Transport::new("bag_playns_test").unwrap();
    let mut topic = topics.eval();
    topic.name = format!("/replay{}", topics.eval().name);
    let mut sub = Subscriber::<EvalResult>::new(&t as &dyn Transport, topic).unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < 5 && Instant::now() < deadline {
        while let Some(m) = sub.try_recv().unwrap() {
            got.push(m.header.seq);
        }
        t.wait(Duration::from_millis(20)).unwrap();
    }
    let out = child.wait_in_time().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(got, [0, 1, 2, 3, 4], "every message, under the namespace");
    let _ = std::fs::remove_file(&path);
}

/// A small local run (REINFORCE with baseline: pre-training, fine-tuning,
/// scratch) on namespace `ns` (one per test: tests run in parallel and a
/// live run's namespace is refused to others), recorded with every 10th
/// weights message besides the evaluated ones; returns the test's folder
/// (the run is `runs/verify`).
fn recorded_run(tag: &str, ns: &str) -> std::path::PathBuf {
    use std::process::Command;
    let dir = std::env::temp_dir().join(format!("empower_bag_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("p.yaml"),
        "/**:\n  ros__parameters:\n    map: four_rooms\n    algorithm: reinforce_baseline\n    goal: [11, 11]\n    seed: 5\n    phases:\n      - {name: pretrain, steps: 100000}\n      - {name: finetune, steps: 50000, init: pretrain}\n      - {name: scratch, steps: 50000, init: random}\n    env: {num_envs: 16, episode_length: 32, use_map_start: true}\n    eval_every: 25000\n    eval_episodes: 2\nrecorder:\n  ros__parameters:\n    weights_every: 10\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("l.yaml"),
        format!(
            "run_id: verify\nruns_dir: {}\ntransport: {{kind: local, namespace: {ns}}}\nparams: p.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0}}\n  - node: {{exec: learner}}\n",
            dir.join("runs").display()
        ),
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["launch", "--quiet"])
        .arg(dir.join("l.yaml"))
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    dir
}

/// `empower bag ARGS…`: exit code and output.
fn bag_cmd(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .arg("bag")
        .args(args)
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    (o.status.code(), out)
}

/// `bag verify` on a real run: every recorded weights message reproduced;
/// after one rewarded batch is changed, exactly the weights that do not
/// depend on it are (those published before its update, and the whole
/// phase that starts from random weights).
#[test]
fn bag_verify_reproduces_a_run_and_pins_a_changed_batch() {
    use empower::bag::{BagReader, PARAMS_RECORD};
    use empower::msgs::{TransitionBatch, WeightsView};
    let dir = recorded_run("verify", "/rec_verify");
    let bag = dir.join("runs/verify/run.mcap");
    // The recorded weights (phase, version), read independently.
    let (msgs, _) = read_bag(&bag).unwrap();
    let weights: Vec<(String, u64)> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/policy"))
        .map(|m| WeightsView::parse(&m.data).unwrap().head)
        .filter(|h| h.phase != "done")
        .map(|h| (h.phase, h.policy_version))
        .collect();
    assert!(weights.len() > 25, "{weights:?}");
    let verify = |bag: &std::path::Path, extra: &[&str]| {
        let mut args = vec![std::ffi::OsStr::new("verify"), bag.as_os_str()];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        bag_cmd(&args)
    };
    let (code, out) = verify(&dir.join("runs/verify"), &[]);
    let n = weights.len();
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains(&format!(" {n} of {n} recorded weights reproduced")),
        "{out}"
    );

    // The 60th rewarded batch (pre-training) gets one reward changed; the
    // copy has no parameters record, so it needs --params.
    let changed = dir.join("changed.mcap");
    let mut r = BagReader::open(&bag).unwrap();
    let first = r.next_message().unwrap();
    assert!(r.metadata.contains_key(PARAMS_RECORD));
    let topics: Vec<_> = r
        .channels()
        .map(|c| empower::transport::topics::Topic {
            name: c.topic.clone(),
            ros_type: c.ros_type.clone(),
            qos: empower::bag::qos_of(&c.metadata),
        })
        .collect();
    let schemas: Vec<_> = r
        .schemas()
        .map(|s| (s.name.clone(), s.text.clone()))
        .collect();
    let mut w = BagWriter::create(&changed, &topics, &schemas).unwrap();
    let (mut k, mut tampered) = (0, None);
    for m in std::iter::once(first).chain(r) {
        let mut data = m.data.clone();
        if m.topic.ends_with("/transitions/rewarded") {
            k += 1;
            if k == 60 {
                let mut b = TransitionBatch::decode(&data).unwrap();
                assert_eq!(b.phase, "pretrain");
                b.rewards[3] += 0.5;
                tampered = Some(b.policy_version);
                data = b.encode();
            }
        }
        w.write(&m.topic, m.log_time, m.publish_time, &data)
            .unwrap();
    }
    w.finish().unwrap();
    let v = tampered.unwrap();
    let (code, out) = verify(&changed, &[]);
    assert_ne!(code, Some(0), "{out}");
    assert!(out.contains("--params"), "{out}");
    let learner = dir.join("runs/verify/params/learner.yaml");
    let (code, out) = verify(&changed, &["--params", learner.to_str().unwrap()]);
    let same = weights
        .iter()
        .filter(|(p, ver)| (p == "pretrain" && *ver <= v) || p == "scratch")
        .count();
    assert!(same > 0 && same < n);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains(&format!(" {same} of {n} recorded weights reproduced")),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bag eval` with the run's own goal, map and slip gives the fine-tuning
/// phases' recorded evaluations exactly (same function, same seeds), and
/// evaluates every recorded weights message; a goal on a wall and a map
/// the policy's input does not fit are errors naming them.
#[test]
fn bag_eval_reproduces_the_recorded_evaluations_and_names_bad_settings() {
    use empower::msgs::{EvalResult, WeightsView};
    use std::ffi::OsStr;
    let dir = recorded_run("eval", "/rec_eval");
    let run = dir.join("runs/verify");
    let (msgs, _) = read_bag(&run.join("run.mcap")).unwrap();
    let weights = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/policy"))
        .filter(|m| WeightsView::parse(&m.data).unwrap().head.phase != "done")
        .count();
    let recorded: std::collections::BTreeMap<u64, EvalResult> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/eval"))
        .map(|m| EvalResult::decode(&m.data).unwrap())
        .filter(|e| e.phase != "pretrain")
        .map(|e| (e.policy_version, e))
        .collect();
    assert!(recorded.len() >= 6, "{recorded:?}");
    let out_png = dir.join("e.png");
    let (code, out) = bag_cmd(&[
        OsStr::new("eval"),
        run.as_os_str(),
        OsStr::new("--out"),
        out_png.as_os_str(),
    ]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out_png.exists() && dir.join("e.svg").exists());
    let csv = std::fs::read_to_string(dir.join("e.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (v, f) = (col("policy_version"), col("fraction_of_optimal"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), weights);
    let mut matched = 0;
    for r in &rows {
        if let Some(e) = recorded.get(&r[v].parse::<u64>().unwrap()) {
            assert_eq!(r[f].parse::<f64>().unwrap(), e.fraction_of_optimal, "{r:?}");
            matched += 1;
        }
    }
    assert_eq!(matched, recorded.len());
    let (code, out) = bag_cmd(&[
        OsStr::new("eval"),
        run.as_os_str(),
        OsStr::new("--goal"),
        OsStr::new("0,0"),
    ]);
    assert_ne!(code, Some(0));
    assert!(
        out.contains("goal [0, 0] is not a free cell of map four_rooms"),
        "{out}"
    );
    let (code, out) = bag_cmd(&[
        OsStr::new("eval"),
        run.as_os_str(),
        OsStr::new("--map"),
        OsStr::new("large"),
        OsStr::new("--goal"),
        OsStr::new("1,1"),
    ]);
    assert_ne!(code, Some(0));
    assert!(out.contains("do not fit map large (835 states)"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bag play --rate 0` over ros2 (RustDDS, localhost only) to subscribers
/// already running: every played message arrives, in order (reliable
/// topics wait for room; the player stays until they are acknowledged),
/// as long as a subscriber's history holds what it has not taken yet.
/// Prints received / played.
#[test]
fn bag_play_at_rate_0_over_ros2_delivers_every_message() {
    use empower::msgs::TrainStats;
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    use empower::transport::{Subscriber, Transport};
    use std::time::{Duration, Instant};
    let ns = format!("/playr_{}", std::process::id());
    let topics = Topics::new(&ns);
    let path = std::env::temp_dir().join(format!("empower_bag_playr_{}.mcap", std::process::id()));
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    // Per topic within what a subscriber's history holds (our streams keep
    // the last 1024): DDS's keep-last readers overwrite what an
    // application has not taken yet once that many are waiting.
    const N: u64 = 1000;
    for i in 0..N {
        let at = 1_000_000_000_000 + i * 1_000_000;
        w.write(&topics.eval().name, at, at, &eval(i)).unwrap();
        let s = TrainStats {
            header: MsgHeader {
                publisher: "learner".into(),
                seq: i,
                ..Default::default()
            },
            ..Default::default()
        };
        w.write(&topics.stats().name, at, at, &s.encode()).unwrap();
    }
    w.finish().unwrap();
    let domain = 90 + (std::process::id() % 10) as u16;
    let t = Ros2Transport::new(&Ros2Config {
        domain_id: domain,
        localhost_only: true,
        node_name: "play_rate0_test".into(),
        node_namespace: "/".into(),
        ..Default::default()
    })
    .unwrap();
    let mut evals = Subscriber::<EvalResult>::new(&t as &dyn Transport, topics.eval()).unwrap();
    let mut stats = Subscriber::<TrainStats>::new(&t as &dyn Transport, topics.stats()).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "play"])
        .arg(&path)
        .args(["--rate", "0", "--wait-for-subscribers", "1"])
        .args(["--transport", "ros2", "--localhost-only", "true"])
        .args(["--domain-id", &domain.to_string()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (mut got_e, mut got_s) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline && (got_e.len() < N as usize || got_s.len() < N as usize) {
        while let Some(m) = evals.try_recv().unwrap() {
            got_e.push(m.header.seq);
        }
        while let Some(m) = stats.try_recv().unwrap() {
            got_s.push(m.header.seq);
        }
        t.wait(Duration::from_millis(5)).unwrap();
    }
    let out = child.wait_in_time().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!(
        "ros2 --rate 0: received {} / played {} (eval {}, stats {}); {}",
        got_e.len() + got_s.len(),
        2 * N,
        got_e.len(),
        got_s.len(),
        stdout.trim()
    );
    assert!(
        stdout.contains(&format!("played {} messages on 2 topics", 2 * N)),
        "{stdout}"
    );
    assert_eq!(got_e, (0..N).collect::<Vec<_>>());
    assert_eq!(got_s, (0..N).collect::<Vec<_>>());
    let _ = std::fs::remove_file(&path);
}

/// `bag export`: a topic as CSV, one row per message of the chosen phase
/// and time window (bounds included, as `bag play`), every field a column.
#[test]
fn bag_export_selects_topic_phase_and_window() {
    let path = std::env::temp_dir().join(format!("empower_bag_export_{}.mcap", std::process::id()));
    let topics = Topics::default();
    let mut w = BagWriter::create(&path, &topics.all(), &all_schemas()).unwrap();
    let t0 = 5_000_000_000u64;
    for i in 0..300u64 {
        let at = t0 + i * 1_000_000;
        let e = EvalResult {
            header: MsgHeader {
                seq: i,
                ..Default::default()
            },
            phase: if i % 2 == 0 { "pretrain" } else { "finetune" }.into(),
            mean_return: i as f64 * 0.5,
            ..Default::default()
        };
        w.write(&topics.eval().name, at, at, &e.encode()).unwrap();
        w.write(
            &topics.stats().name,
            at,
            at,
            &empower::msgs::TrainStats::default().encode(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let out = path.with_extension("csv");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "export"])
        .arg(&path)
        .args(["--topic", "eval", "--phase", "finetune"])
        .args(["--start-offset", "0.1", "--duration", "0.05", "--out"])
        .arg(&out)
        .output_in_time()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (seq, ret, lt) = (col("header.seq"), col("mean_return"), col("log_time"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let want: Vec<u64> = (100..=150).filter(|i| i % 2 == 1).collect();
    let got: Vec<u64> = rows.iter().map(|r| r[seq].parse().unwrap()).collect();
    assert_eq!(got, want);
    for r in &rows {
        let i: u64 = r[seq].parse().unwrap();
        assert_eq!(r[ret].parse::<f64>().unwrap(), i as f64 * 0.5);
        assert_eq!(r[lt].parse::<u64>().unwrap(), t0 + i * 1_000_000);
    }
    // An empty window is an error naming the topic, and leaves no file.
    let _ = std::fs::remove_file(&out);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(["bag", "export"])
        .arg(&path)
        .args(["--topic", "eval", "--start-offset", "10", "--out"])
        .arg(&out)
        .output_in_time()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no messages on topic \"eval\""));
    assert!(!out.exists());
    let _ = std::fs::remove_file(&path);
}

/// The Foxglove layout shipped in `docs/` opens a recorded bag: every
/// panel it places is configured, every topic it shows is in the bag
/// (but `/rosout`, which its log panel reads live), and every plotted
/// field is a field of that topic's recorded schema.
#[test]
fn foxglove_layout_names_recorded_topics_and_fields() {
    use empower::bag::BagReader;
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/docs/foxglove_layout.json"
        ))
        .unwrap(),
    )
    .unwrap();
    let dir = recorded_run("fox", "/empower");
    let mut r = BagReader::open(&dir.join("runs/verify/run.mcap")).unwrap();
    for _ in r.by_ref() {}
    let schema_of: std::collections::BTreeMap<String, String> = r
        .channels()
        .map(|c| {
            let text = r
                .schemas()
                .find(|s| s.name == c.ros_type)
                .map(|s| s.text.clone())
                .unwrap_or_default();
            (c.topic.clone(), text)
        })
        .collect();
    // The panels the layout tree places, and those configured.
    fn leaves(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Object(m) => {
                for k in ["first", "second"] {
                    leaves(&m[k], out);
                }
            }
            _ => panic!("layout node {v}"),
        }
    }
    let mut placed = Vec::new();
    leaves(&layout["layout"], &mut placed);
    let mut configured: Vec<String> = layout["configById"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    placed.sort();
    configured.sort();
    assert_eq!(placed, configured);
    let mut topics = Vec::new();
    let mut fields = Vec::new();
    for (id, cfg) in layout["configById"].as_object().unwrap() {
        if let Some(t) = cfg.get("topics").and_then(|t| t.as_object()) {
            topics.extend(t.keys().cloned());
        }
        if let Some(t) = cfg.get("topicToRender").and_then(|t| t.as_str()) {
            topics.push(t.to_string());
        }
        let paths = cfg["paths"].as_array().cloned().unwrap_or_default();
        for p in paths.iter().chain(cfg.get("xAxisPath")) {
            let (topic, field) = p["value"].as_str().unwrap().split_once('.').unwrap();
            fields.push((id.clone(), topic.to_string(), field.to_string()));
        }
        if id.starts_with("RosOut!") {
            assert!(
                !schema_of.contains_key("/rosout"),
                "recorded now: test the log panel"
            );
        }
    }
    assert!(
        topics.len() >= 4 && fields.len() >= 6,
        "{topics:?} {fields:?}"
    );
    for t in &topics {
        assert!(
            schema_of.contains_key(t),
            "{t} is not in the bag: {:?}",
            schema_of.keys()
        );
    }
    for (id, topic, field) in &fields {
        let schema = schema_of
            .get(topic)
            .unwrap_or_else(|| panic!("{id}: {topic} is not in the bag"));
        // The top-level fields of the message (before its first `===`).
        let own = schema.split("\n===").next().unwrap();
        let has = own.lines().any(|l| {
            let l = l.split('#').next().unwrap().trim();
            l.split_whitespace().nth(1) == Some(field.as_str()) && !l.contains('=')
        });
        assert!(has, "{id}: {topic} has no field {field}:\n{own}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
