//! Three hosts, as network namespaces on a bridge (addresses only inside
//! those namespaces): host 1 runs the launcher with the learner, reward,
//! evaluator and recorder; hosts 2 and 3 each run an env worker with
//! `empower run`. ros2 with discovery beyond loopback (`localhost_only:
//! false`, multicast on the bridge). The run completes with every
//! evaluation point; then the same run with host 3's link cut for 5 s
//! mid-run: it completes too; during the cut the other worker goes on at
//! 40 % or more of its rate before the cut (each worker reads the weights
//! from a topic of its own, which the learner never waits for: a reliable
//! DDS writer would wait for the cut reader's acknowledgement until its
//! participant's lease, 50 s, ran out), and the cut worker's batches come
//! in again after the link returns. Needs root (`ip netns`); says so and
//! skips without. Prints what it measured (`-- --nocapture`).

mod common;
use common::InTime;

use empower::bag::read_bag;
use empower::msgs::*;
use std::process::Command;

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce
    goal: [11, 11]
    seed: 3
    phases:
      - {name: pretrain, steps: STEPS}
      - {name: finetune, steps: 32768, init: pretrain}
    env: {num_envs: 8, episode_length: 16, use_map_start: true}
    num_workers: 2
    eval_every: 16384
    eval_episodes: 3
learner:
  ros__parameters:
    worker_timeout_ms: 1000
"#;

fn launch_file(dir: &std::path::Path, name: &str, steps: u64) -> std::path::PathBuf {
    std::fs::write(
        dir.join(format!("{name}_p.yaml")),
        PARAMS.replace("STEPS", &steps.to_string()),
    )
    .unwrap();
    let f = dir.join(format!("{name}.yaml"));
    std::fs::write(
        &f,
        format!(
            "run_id: {name}\nruns_dir: {}\ntransport: {{kind: ros2, namespace: /{name}, domain_id: 42, localhost_only: false}}\nparams: {name}_p.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: learner}}\n  - node: {{exec: env, name: env_0, remote: true, param: [{{name: worker_id, value: 0}}]}}\n  - node: {{exec: env, name: env_1, remote: true, param: [{{name: worker_id, value: 1}}]}}\n",
            dir.join("runs").display()
        ),
    )
    .unwrap();
    f
}

/// The shell script that builds the hosts, runs `name`, optionally cuts
/// host 3's link, and removes the namespaces.
fn script(dir: &std::path::Path, name: &str, cut: bool) -> String {
    let exe = env!("CARGO_BIN_EXE_empower");
    let d = dir.display();
    let tag = format!(
        "e{}{}",
        std::process::id() % 100000,
        if cut { "c" } else { "n" }
    );
    format!(
        r#"set -u
T={tag}
cleanup() {{ for p in $(jobs -p); do kill $p 2>/dev/null; done; for h in h1 h2 h3 br; do ip netns del ${{T}}$h 2>/dev/null; done; }}
trap cleanup EXIT
for h in h1 h2 h3 br; do ip netns add ${{T}}$h; done
ip netns exec ${{T}}br ip link add br0 type bridge
ip netns exec ${{T}}br ip link set br0 up
for i in 1 2 3; do
  ip link add ${{T}}v$i type veth peer name ${{T}}p$i
  ip link set ${{T}}v$i netns ${{T}}h$i
  ip link set ${{T}}p$i netns ${{T}}br
  ip netns exec ${{T}}br ip link set ${{T}}p$i master br0
  ip netns exec ${{T}}br ip link set ${{T}}p$i up
  H="ip netns exec ${{T}}h$i"
  $H sysctl -qw net.ipv6.conf.all.disable_ipv6=1 net.ipv6.conf.default.disable_ipv6=1
  $H sysctl -qw net.core.rmem_max=33554432 net.core.wmem_max=33554432 2>/dev/null || true
  $H ip link set lo up
  $H ip addr add 10.77.0.$i/24 dev ${{T}}v$i
  $H ip link set ${{T}}v$i up
  $H ip route add 224.0.0.0/4 dev ${{T}}v$i
done
ip netns exec ${{T}}h1 {exe} launch --quiet {d}/{name}.yaml > {d}/{name}.out 2>&1 &
L=$!
P={d}/runs/{name}/params
for i in $(seq 1 200); do [ -f $P/env_1.yaml ] && break; sleep 0.05; done
ip netns exec ${{T}}h2 {exe} run env --params $P/env_0.yaml --name env_0 > {d}/{name}_env0.log 2>&1 &
E0=$!
ip netns exec ${{T}}h3 {exe} run env --params $P/env_1.yaml --name env_1 > {d}/{name}_env1.log 2>&1 &
E1=$!
if [ {cut} = true ]; then
  for i in $(seq 1 600); do grep -q "phase pretrain" {d}/{name}_env1.log 2>/dev/null && break; sleep 0.05; done
  sleep 2
  echo "cut_at=$(date +%s.%N)"
  ip netns exec ${{T}}br ip link set ${{T}}p3 down
  sleep 5
  ip netns exec ${{T}}br ip link set ${{T}}p3 up
  echo "back_at=$(date +%s.%N)"
fi
# A stalled run is shown, not just killed: every log's tail, then the
# clean-up ends the processes (the test's own deadline would leave them).
for i in $(seq 1 1200); do kill -0 $L 2>/dev/null || break; sleep 0.1; done
if kill -0 $L 2>/dev/null; then
  echo "stalled: still running after 120 s"
  for f in {d}/{name}.out {d}/{name}_env0.log {d}/{name}_env1.log {d}/runs/{name}/logs/*; do
    echo "--- $f"; tail -n 40 $f 2>/dev/null
  done
  # Where each process waits (gdb where installed: .ci/run installs it).
  for h in h1 h2 h3; do for p in $(ip netns pids ${{T}}$h 2>/dev/null); do
    echo "=== $p $(tr '\0' ' ' < /proc/$p/cmdline | cut -c1-100)"
    timeout 30 gdb -p $p -batch -nx -ex 'thread apply all bt 14' 2>/dev/null | grep -E '^Thread|^#' | sed -E 's/ 0x[0-9a-f]+ in / /; s/ \(.*\) at / at /' | cut -c1-160 | head -n 300
  done; done
  kill $L $E0 $E1 2>/dev/null
fi
wait $L; echo "launch_exit=$?"
wait $E0; echo "env0_exit=$?"
wait $E1; echo "env1_exit=$?"
"#
    )
}

fn run(dir: &std::path::Path, name: &str, steps: u64, cut: bool) -> (String, String) {
    launch_file(dir, name, steps);
    let o = Command::new("bash")
        .arg("-c")
        .arg(script(dir, name, cut))
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let launch = std::fs::read_to_string(dir.join(format!("{name}.out"))).unwrap_or_default();
    (out, launch)
}

fn get(out: &str, k: &str) -> String {
    out.lines()
        .find_map(|l| l.strip_prefix(&format!("{k}=")))
        .unwrap_or_default()
        .trim()
        .to_string()
}

/// Evaluation points and, per worker, the log times of its batches.
fn bag_facts(
    dir: &std::path::Path,
    name: &str,
) -> (usize, std::collections::BTreeMap<u32, Vec<u64>>) {
    let (msgs, _) = read_bag(&dir.join(format!("runs/{name}/run.mcap"))).unwrap();
    let mut points = std::collections::BTreeSet::new();
    let mut batches: std::collections::BTreeMap<u32, Vec<u64>> = Default::default();
    for m in &msgs {
        if m.topic.ends_with("/eval") {
            let e = EvalResult::decode(&m.data).unwrap();
            points.insert((e.phase, e.phase_env_steps));
        } else if m.topic.ends_with("/transitions/rewarded") {
            let b = TransitionBatch::decode(&m.data).unwrap();
            batches.entry(b.worker_id).or_default().push(m.log_time);
        }
    }
    (points.len(), batches)
}

#[test]
fn three_hosts_complete_a_run_and_survive_a_link_cut() {
    if unsafe { libc::geteuid() } != 0 || Command::new("ip").arg("-V").output().is_err() {
        eprintln!("skipped: needs root and iproute2 for network namespaces (ip netns)");
        return;
    }
    let dir = std::env::temp_dir().join(format!("empower_multihost_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();

    let (out, launch) = run(&dir, "hosts", 65536, false);
    eprintln!("{out}{launch}");
    assert_eq!(get(&out, "launch_exit"), "0", "{launch}");
    assert_eq!(get(&out, "env0_exit"), "0");
    assert_eq!(get(&out, "env1_exit"), "0");
    let (points, batches) = bag_facts(&dir, "hosts");
    // 0, 16384, …, 65536 and 0, 16384, 32768.
    assert_eq!(points, 5 + 3);
    assert_eq!(
        batches.len(),
        2,
        "both workers delivered: {:?}",
        batches.keys()
    );

    let (out, launch) = run(&dir, "cut", 262_144, true);
    eprintln!("{out}{launch}");
    assert_eq!(get(&out, "launch_exit"), "0", "{launch}");
    assert_eq!(get(&out, "env1_exit"), "0", "the cut worker finished too");
    let (points, batches) = bag_facts(&dir, "cut");
    // 0, 16384, …, 262144 and 0, 16384, 32768.
    assert_eq!(points, 17 + 3, "every evaluation point");
    let back: f64 = get(&out, "back_at").parse().unwrap();
    let cut_at: f64 = get(&out, "cut_at").parse().unwrap();
    let after = batches
        .get(&1)
        .map_or(0, |t| t.iter().filter(|&&t| t as f64 / 1e9 > back).count());
    let of0 = |from: f64, to: f64| {
        batches.get(&0).map_or(0, |t| {
            t.iter()
                .filter(|&&t| (t as f64 / 1e9) > from && (t as f64 / 1e9) < to)
                .count()
        })
    };
    // Worker 0's batches a second: in the 2 s before the cut, and during it.
    let before = of0(cut_at - 2.0, cut_at) as f64 / 2.0;
    let during = of0(cut_at, back) as f64 / (back - cut_at);
    eprintln!(
        "link cut {:.1} s: worker 0 delivered {before:.1} batches/s before the cut, {during:.1}/s during it ({:.0} %); worker 1 delivered {after} after the link returned",
        back - cut_at,
        100.0 * during / before
    );
    assert!(before > 0.0, "worker 0 delivered before the cut");
    assert!(
        during >= 0.4 * before,
        "worker 0 went on during the cut: {during:.1}/s against {before:.1}/s before"
    );
    assert!(after > 0, "the cut worker rejoined");
    let _ = std::fs::remove_dir_all(&dir);
}
