//! What a crash leaves behind: kill -9 of the launcher takes every node
//! down within seconds (parent-death signal), and iceoryx2 files left by
//! processes killed outright are removed when the next run starts.
//!
//! Runs in a private mount namespace with fresh tmpfs mounts on `/dev/shm`
//! and `/tmp/iceoryx2` (where iceoryx2 keeps its files), so the count is
//! of this test's files only (iceoryx2's one host-wide management segment
//! aside, which is meant to stay). Needs root (`unshare -m`); says so and skips
//! without.

mod common;
use common::InTime;

use std::path::Path;
use std::process::Command;

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce
    goal: [11, 11]
    seed: 3
    phases:
      - {name: pretrain, steps: PRETRAIN}
    env: {num_envs: 4, episode_length: 8, use_map_start: true}
    reinforce: {hidden: [16, 16], steps_per_update: 8}
    eval_every: 1024
    eval_episodes: 3
"#;

fn write_run(dir: &Path, name: &str, steps: u64) {
    std::fs::write(
        dir.join(format!("{name}_p.yaml")),
        PARAMS.replace("PRETRAIN", &steps.to_string()),
    )
    .unwrap();
    std::fs::write(
        dir.join(format!("{name}.yaml")),
        format!(
            "run_id: {name}\nruns_dir: {}\ntransport: {{kind: iceoryx2, namespace: /{name}}}\nparams: {name}_p.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0}}\n  - node: {{exec: learner}}\n",
            dir.join("runs").display()
        ),
    )
    .unwrap();
}

#[test]
fn a_killed_launcher_takes_its_nodes_and_leaves_no_iceoryx2_files() {
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a private mount namespace (unshare -m)");
        return;
    }
    let dir = std::env::temp_dir().join(format!("empower_cleanup_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    write_run(&dir, "long", 40_000_000);
    write_run(&dir, "next", 2048);
    let exe = env!("CARGO_BIN_EXE_empower");
    let d = dir.display();
    // Everything below happens inside the namespace; the script prints
    // `key=value` lines the test checks.
    let script = format!(
        r#"set -u
mkdir -p /tmp/iceoryx2
mount -t tmpfs tmpfs /dev/shm
mount -t tmpfs tmpfs /tmp/iceoryx2
# iceoryx2's host-wide management segment (one per host, by design) aside.
count() {{ echo $(( $(find /dev/shm /tmp/iceoryx2 -type f ! -name '*global_mgmt' | wc -l) )); }}
echo "before=$(count)"
{exe} launch --quiet {d}/long.yaml > {d}/long.out 2>&1 &
L=$!
# until every node runs (its log says so)
for i in $(seq 1 300); do
  n=$(grep -l "phase pretrain\|recording\|empowerment map" {d}/runs/long/logs/*.log 2>/dev/null | wc -l)
  [ "$n" -ge 4 ] && break
  sleep 0.05
done
nodes=$(pgrep -f "^{exe} run [a-z]+ --params {d}/runs/long/params" | tr '\n' ' ')
echo "nodes=$nodes"
echo "during=$(count)"
kill -9 $L
t0=$(date +%s.%N)
for i in $(seq 1 200); do
  alive=0
  for p in $nodes; do kill -0 $p 2>/dev/null && alive=$((alive+1)); done
  [ $alive -eq 0 ] && break
  sleep 0.05
done
t1=$(date +%s.%N)
echo "alive_after=$alive"
echo "exit_seconds=$(echo "$t1 - $t0" | bc)"
# A crash: kill -9 whatever is left, files stay behind.
for p in $nodes; do kill -9 $p 2>/dev/null; done
sleep 0.2
echo "after_kill=$(count)"
{exe} launch --quiet {d}/next.yaml > {d}/next.out 2>&1
echo "next_exit=$?"
echo "after_next=$(count)"
echo "left=$(find /dev/shm /tmp/iceoryx2 -type f | tr '\n' ' ')"
"#
    );
    let o = Command::new("unshare")
        .args(["-m", "--propagation", "private", "bash", "-c", &script])
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let get = |k: &str| -> String {
        out.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    eprintln!("{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(!get("nodes").is_empty(), "the nodes ran:\n{out}");
    assert!(
        get("during").parse::<u32>().unwrap() > 0,
        "a run has iceoryx2 files"
    );
    assert_eq!(
        get("alive_after"),
        "0",
        "every node exited after the launcher was killed"
    );
    let secs: f64 = get("exit_seconds").parse().unwrap();
    assert!(secs < 10.0, "within seconds: {secs}");
    assert_eq!(get("next_exit"), "0", "the next run completes");
    assert_eq!(get("after_next"), "0", "no iceoryx2 files remain:\n{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
