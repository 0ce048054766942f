//! A ros2 run over a lossy link: in a network namespace of its own whose
//! loopback drops a share of UDP packets at random (an nftables rule,
//! `meta l4proto udp numgen random mod 100 < P drop`, as a robot's radio
//! link would), a short quickstart-like run completes with exactly the
//! evaluation table of the same run without loss, at 1 % and at 5 %. DDS's
//! reliable delivery repairs every loss; the strict on-policy protocol
//! makes the result independent of timing. The table the launcher prints
//! counts every evaluation the bag has (its own reader once missed some
//! over loss; it then reads them from the bag). Prints each run's rate
//! (`-- --nocapture`). Needs root and `nft` (`.ci/run` installs nftables);
//! says so and skips without.

mod common;

use empower::bag::read_bag;
use empower::msgs::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: paper
    algorithm: reinforce
    empowerment: discounted
    goal: [16, 13]
    seed: 1
    phases:
      - {name: pretrain, steps: 65536}
      - {name: finetune, steps: 32768, init: pretrain}
    env: {num_envs: 16, episode_length: 32, use_map_start: true}
    num_workers: 1
    eval_every: 16384
    eval_episodes: 5
"#;

/// Runs the file's run in a fresh network namespace whose loopback drops
/// `loss` % of UDP packets; returns its wall time and evaluation table
/// (phase, phase steps, and the bits of each figure), after checking that
/// the table the launcher printed has as many evaluations per phase.
fn run(dir: &Path, name: &str, loss: u32) -> (Duration, Vec<(String, u64, [u64; 3])>) {
    std::fs::write(dir.join(format!("{name}_p.yaml")), PARAMS).unwrap();
    let file = dir.join(format!("{name}.yaml"));
    std::fs::write(
        &file,
        format!(
            "run_id: {name}\nruns_dir: {}\ntransport: {{kind: ros2, namespace: /{name}, domain_id: 17}}\nparams: {name}_p.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0, param: [{{name: worker_id, value: 0}}]}}\n  - node: {{exec: learner}}\n",
            dir.join("runs").display()
        ),
    )
    .unwrap();
    let rule = if loss > 0 {
        format!(
            "nft add table inet loss && nft add chain inet loss out '{{ type filter hook output priority 0; }}' && nft add rule inet loss out meta l4proto udp numgen random mod 100 '<' {loss} drop && "
        )
    } else {
        String::new()
    };
    let script = format!(
        "set -e; ip link set lo up multicast on; ip route add 224.0.0.0/4 dev lo; {rule}exec {} launch --quiet {}",
        env!("CARGO_BIN_EXE_empower"),
        file.display()
    );
    let t0 = Instant::now();
    let o = common::output_within(
        Command::new("unshare").args(["-n", "bash", "-c", &script]),
        Duration::from_secs(300),
    );
    let took = t0.elapsed();
    assert!(
        o.status.success(),
        "{name} ({loss} % loss): {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let (msgs, _) = read_bag(&dir.join(format!("runs/{name}/run.mcap"))).unwrap();
    let table: Vec<(String, u64, [u64; 3])> = msgs
        .iter()
        .filter(|m| m.topic.ends_with("/eval"))
        .map(|m| {
            let e = EvalResult::decode(&m.data).unwrap();
            let bits = [
                e.mean_return.to_bits(),
                e.fraction_of_optimal.to_bits(),
                e.success_rate.to_bits(),
            ];
            (e.phase, e.phase_env_steps, bits)
        })
        .collect();
    let printed = String::from_utf8_lossy(&o.stdout);
    for phase in ["pretrain", "finetune"] {
        // One per evaluation point, as the launcher counts them.
        let points: std::collections::BTreeSet<u64> = table
            .iter()
            .filter(|(p, ..)| p == phase)
            .map(|t| t.1)
            .collect();
        let in_bag = points.len();
        let row = printed
            .lines()
            .find(|l| l.split_whitespace().next() == Some(phase));
        let evals = row.and_then(|l| l.split_whitespace().nth(1));
        assert_eq!(
            evals,
            Some(in_bag.to_string().as_str()),
            "{name} ({loss} % loss): the printed table's {phase} row against {in_bag} evaluations in the bag:\n{printed}"
        );
    }
    (took, table)
}

fn can_drop_packets() -> bool {
    let ok = unsafe { libc::geteuid() } == 0
        && Command::new("unshare")
            .args([
                "-n",
                "sh",
                "-c",
                "nft add table inet probe && nft add chain inet probe out '{ type filter hook output priority 0; }'",
            ])
            .output()
            .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("skipped: needs root, network namespaces (unshare -n) and nftables (nft)");
    }
    ok
}

#[test]
fn a_run_over_a_lossy_link_has_the_clean_table() {
    if !can_drop_packets() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("empower-lossy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let steps = (65536 + 32768) as f64;
    let (clean_time, clean) = run(&dir, "clean", 0);
    // Every evaluation point, at both phases' ends included.
    assert_eq!(clean.len(), 4 + 1 + 2 + 1, "{clean:?}");
    for loss in [1, 5] {
        let (time, table) = run(&dir, &format!("loss{loss}"), loss);
        eprintln!(
            "{loss} % UDP loss: {:.1} s, {:.0} env-steps/s ({:.0} % of the clean run's {:.0}, {:.1} s)",
            time.as_secs_f64(),
            steps / time.as_secs_f64(),
            100.0 * clean_time.as_secs_f64() / time.as_secs_f64(),
            steps / clean_time.as_secs_f64(),
            clean_time.as_secs_f64()
        );
        assert_eq!(table, clean, "{loss} % loss changed the table");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
