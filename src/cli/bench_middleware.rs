//! `empower bench transport` and `empower bench pipeline`.

use anyhow::{bail, Context, Result};
use empower::msgs::{Message, PolicyWeights, TransitionBatch, WeightsView};
use empower::nodes::make_transport;
use empower::nodes::params::{TransportKind, TransportParams};
use empower::nodes::status::RunStatus;
use empower::transport::local::LocalTransport;
use empower::transport::topics::Topics;
use empower::transport::{Publisher, Subscriber, Transport};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn transport(
    kind: TransportKind,
    name: &str,
    local: &LocalTransport,
    domain: u16,
) -> Result<Arc<dyn Transport>> {
    let p = TransportParams {
        kind,
        namespace: format!("/bench_{}", std::process::id()),
        domain_id: Some(domain),
        localhost_only: Some(true),
    };
    make_transport(&p, name, Some(local))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Each backend: TransitionBatch throughput to one subscriber, and the
/// latency of a 1 MB PolicyWeights broadcast to two subscribers (from the
/// publish call until both have decoded it). Subscribers run on their own
/// threads with their own transport instance (iceoryx2 node, DDS
/// participants), so data crosses shared memory or UDP loopback as it
/// would between processes.
pub fn bench_transport() -> Result<()> {
    println!("== bench transport: subscribers on their own threads and transport instances; ros2 localhost-only");
    for (i, kind) in [
        TransportKind::Local,
        TransportKind::Iceoryx2,
        TransportKind::Ros2,
    ]
    .into_iter()
    .enumerate()
    {
        let local = LocalTransport::new();
        let domain = 60 + i as u16;
        let tp = transport(kind, "bench_pub", &local, domain)?;
        let topics = Topics::new(&format!("/bench_{}", std::process::id()));
        let settle = || {
            std::thread::sleep(Duration::from_millis(if kind == TransportKind::Ros2 {
                2000
            } else {
                100
            }))
        };
        // Throughput: paper-sized batches (16 envs × 32 steps).
        let n = 512usize;
        let batch = TransitionBatch {
            num_envs: 16,
            steps: 32,
            states: vec![7; n],
            goals: vec![-1; n],
            actions: vec![1; n],
            rewards: vec![0.5; n],
            dones: vec![false; n],
            next_states: vec![8; n],
            last_states: vec![1; 16],
            last_goals: vec![-1; 16],
            phase: "pretrain".into(),
            ..Default::default()
        };
        let size = batch.encode().len();
        let count = if kind == TransportKind::Ros2 {
            500
        } else {
            5000
        };
        let sub_t = transport(kind, "bench_sub", &local, domain)?;
        let mut sub = Subscriber::<TransitionBatch>::new(sub_t.as_ref(), topics.transitions_raw())?;
        let mut publ = Publisher::<TransitionBatch>::new(
            tp.as_ref(),
            topics.transitions_raw(),
            "bench",
            "bench",
        )?;
        let _ = sub.recv_timeout(Duration::from_millis(10))?;
        settle();
        let reader = std::thread::spawn(move || -> Result<(usize, Instant)> {
            let mut got = 0;
            while got < count {
                match sub.recv_timeout(Duration::from_secs(10))? {
                    Some(_) => got += 1,
                    None => break,
                }
            }
            Ok((got, Instant::now()))
        });
        let t0 = Instant::now();
        for _ in 0..count {
            publ.publish(&mut batch.clone())?;
        }
        let (got, end) = reader
            .join()
            .map_err(|_| anyhow::anyhow!("reader panicked"))??;
        let secs = (end - t0).as_secs_f64();
        let lost = count - got;
        // Latency: 1 MB weights to two subscribers.
        let weights = PolicyWeights::from_params(&empower::nn::Params {
            shapes: empower::nn::Shapes(vec![(512, 512)]),
            data: (0..512 * 512).map(|i| i as f32).collect(),
            layout: empower::nn::Layout::Mlp,
        });
        let mut subs = Vec::new();
        for k in 0..2 {
            let t = transport(kind, &format!("bench_w{k}"), &local, domain)?;
            let mut s = t.subscriber(&topics.policy())?;
            let _ = s.try_recv()?;
            subs.push((t, s));
        }
        let mut wpub =
            Publisher::<PolicyWeights>::new(tp.as_ref(), topics.policy(), "bench", "bench")?;
        settle();
        for (_, s) in subs.iter_mut() {
            let _ = s.matched();
        }
        let rounds = if kind == TransportKind::Ros2 {
            30
        } else {
            1000
        };
        let (tx, rx) = std::sync::mpsc::channel::<(usize, u64, Instant)>();
        let mut handles = Vec::new();
        for (k, (t, mut s)) in subs.into_iter().enumerate() {
            let tx = tx.clone();
            handles.push(std::thread::spawn(move || {
                // Each message decoded in place (the data borrowed from the
                // transport's buffer), as a node reads weights.
                let deadline = Instant::now() + Duration::from_secs(30);
                let mut last = None;
                while Instant::now() < deadline && last.is_none_or(|v| v + 1 < rounds as u64) {
                    let mut seen = None;
                    let got = s.try_recv_with(&mut |b| {
                        if let Ok(v) = WeightsView::parse(b) {
                            seen = Some((v.head.policy_version, v.data.len()));
                        }
                    });
                    match (got, seen) {
                        (Ok(true), Some((v, _))) => {
                            let _ = tx.send((k, v, Instant::now()));
                            last = Some(v);
                        }
                        (Ok(true), None) => {}
                        (Ok(false), _) => {
                            let _ = t.wait(Duration::from_millis(100));
                        }
                        (Err(_), _) => break,
                    }
                }
            }));
        }
        drop(tx);
        let mut lat = Vec::new();
        let mut pub_times = Vec::new();
        for v in 0..rounds as u64 {
            let mut w = weights.clone();
            w.policy_version = v;
            let start = Instant::now();
            wpub.publish(&mut w)?;
            pub_times.push(start.elapsed().as_secs_f64() * 1e3);
            // Both subscribers must have it before the next round.
            let mut done = [false; 2];
            let deadline = start + Duration::from_secs(10);
            while !(done[0] && done[1]) {
                let left = deadline.saturating_duration_since(Instant::now());
                match rx.recv_timeout(left) {
                    Ok((k, ver, at)) if ver == v => {
                        done[k] = true;
                        if done[0] && done[1] {
                            lat.push((at - start).as_secs_f64() * 1e3);
                        }
                    }
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
            if !(done[0] && done[1]) {
                break;
            }
        }
        for h in handles {
            let _ = h.join();
        }
        let lat_txt = if lat.is_empty() {
            "no round completed".to_string()
        } else {
            let mut sorted = lat.clone();
            sorted.sort_by(f64::total_cmp);
            format!(
                "median {:.3} ms, p90 {:.3} ms over {} rounds (the publish call alone: median {:.3} ms)",
                median(lat.clone()),
                sorted[sorted.len() * 9 / 10],
                lat.len(),
                median(pub_times.clone())
            )
        };
        println!(
            "{:<9} TransitionBatch ({size} B): {:>8.0} msg/s = {:>7.1} MB/s{} | 1 MB PolicyWeights to 2 subscribers: {lat_txt}",
            tp.name(),
            got as f64 / secs,
            got as f64 * size as f64 / secs / 1e6,
            if lost > 0 {
                format!(" ({lost} of {count} not received)")
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

/// REINFORCE at the paper's settings (map `large`, 16 envs, MLP 2×256) as
/// the node pipeline: in-process threads (local), processes over iceoryx2
/// without and with the recorder. Rate = env steps / learner wall time.
pub fn bench_pipeline(steps: u64) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("empower_bench_pipeline_{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let params = format!(
        "/**:\n  ros__parameters:\n    map: large\n    algorithm: reinforce\n    goal: [1, 1]\n    phases: [{{name: pretrain, steps: {steps}}}]\n    eval_every: {steps}\n"
    );
    std::fs::write(dir.join("params.yaml"), &params)?;
    // The same run with a policy lag of 1 (workers act ahead of the learner).
    std::fs::write(
        dir.join("params_lag1.yaml"),
        format!("{params}    max_policy_lag: 1\n"),
    )?;
    println!("== bench pipeline: REINFORCE, map large (835 cells), 16 envs, MLP 2x256, {steps} pre-training steps; rate = env steps / learner wall time");
    // The in-process training loop of `bench learn` before, between and
    // after the pipelines: the host's speed drifts within minutes, so each
    // pipeline is held against the mean of the two loop runs beside it.
    let mut loops = Vec::new();
    let run_loop = |loops: &mut Vec<f64>| -> Result<()> {
        let (r, split) = super::bench_loops::reinforce_loop_rate("large", steps)?;
        println!("{:<34} {r:>9.0} env-steps/s", "in-process training loop");
        println!("    {split}");
        loops.push(r);
        Ok(())
    };
    run_loop(&mut loops)?;
    let mut rates = Vec::new();
    // The pipeline's work in one process, without the transport: the bound
    // the pipelines below are held to.
    let label = "the same work, one process";
    let (rate, split) = super::bench_loops::reinforce_handoff_rate("large", steps)?;
    println!("{label:<34} {rate:>9.0} env-steps/s  (export, check and import of every weights version, rows taken; no transport)");
    println!("    {split}");
    rates.push((label, rate));
    run_loop(&mut loops)?;
    for (label, kind, recorder, lag) in [
        ("nodes as threads (local)", "local", true, 0),
        ("iceoryx2 processes, no recorder", "iceoryx2", false, 0),
        ("iceoryx2 processes + recorder", "iceoryx2", true, 0),
        ("iceoryx2 + recorder, policy lag 1", "iceoryx2", true, 1),
    ] {
        let mut nodes = String::new();
        if recorder {
            nodes.push_str("  - node: {exec: recorder}\n");
        }
        nodes.push_str("  - node: {exec: reward}\n  - node: {exec: evaluator}\n  - node: {exec: env, name: env_0}\n  - node: {exec: learner}\n");
        let run_id = format!("bench_{kind}_{recorder}_{lag}");
        let params = if lag > 0 {
            "params_lag1.yaml"
        } else {
            "params.yaml"
        };
        let text = format!(
            "run_id: {run_id}\nruns_dir: {}\ntransport: {{kind: {kind}, namespace: /bench_pipeline_{}}}\nparams: {params}\nlaunch:\n{nodes}",
            dir.join("runs").display(),
            std::process::id()
        );
        let f = dir.join(format!("{run_id}.yaml"));
        std::fs::write(&f, text)?;
        let out = Command::new(std::env::current_exe()?)
            .args(["launch", "--quiet"])
            .arg(&f)
            .output()
            .context("running the launcher")?;
        if !out.status.success() {
            bail!(
                "{label}: launch failed: {}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
        let status = dir
            .join("runs")
            .join(&run_id)
            .join(super::launch::STATUS_FILE);
        let nodes = read_status(&status)?;
        let rate = learner_rate(&nodes).with_context(|| format!("in {}", status.display()))?;
        println!("{label:<34} {rate:>9.0} env-steps/s");
        // Where the time goes: the learner's and the env's own split of
        // each update (their final statuses).
        for node in ["learner", "env_0"] {
            if let Some(t) = nodes.get(node).and_then(|s| s.timings.as_ref()) {
                println!("    {node}: {}", t.describe());
                let counts: Vec<String> =
                    t.counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
                println!("    {node}: {}", counts.join(", "));
            }
        }
        rates.push((label, rate));
        run_loop(&mut loops)?;
    }
    for (i, (label, rate)) in rates.into_iter().enumerate() {
        let (a, b) = (loops[i], loops[i + 1]);
        println!(
            "{label:<34} {:>8.0} % of the in-process training loop (its runs beside it: {a:.0}, {b:.0})",
            100.0 * rate / ((a + b) / 2.0)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A run folder's `status.json`: every node's last status.
fn read_status(f: &Path) -> Result<BTreeMap<String, RunStatus>> {
    let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", f.display()))
}

/// Env steps per second of the learner's training (its final status: the
/// steps, and the wall time from its first phase's start to the end).
fn learner_rate(nodes: &BTreeMap<String, RunStatus>) -> Result<f64> {
    let t = nodes
        .get("learner")
        .and_then(|s| s.timings.as_ref())
        .context("no timings in the learner's last status")?;
    let count = |k: &str| {
        t.counts
            .get(k)
            .copied()
            .with_context(|| format!("no `{k}` count"))
    };
    let (steps, us) = (count("env_steps")?, count("train_us")?);
    Ok(steps as f64 / (us as f64 * 1e-6).max(1e-9))
}
