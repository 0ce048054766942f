//! "Loopback means loopback": with `localhost_only: true` (the default) a
//! ros2 run sends nothing on any interface but `lo`. In a network
//! namespace the test makes (`unshare -n`), a veth interface carries an
//! address and the multicast route; its transmit counter must not move
//! during a run — and, as the control that shows the check can fail, it
//! does move for the same run with `localhost_only: false`. Needs root;
//! says so and skips without.

mod common;
use common::InTime;

use std::process::Command;

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: four_rooms
    algorithm: reinforce
    goal: [11, 11]
    seed: 3
    phases:
      - {name: pretrain, steps: 2048}
    env: {num_envs: 4, episode_length: 8, use_map_start: true}
    reinforce: {hidden: [16, 16], steps_per_update: 8}
    eval_every: 1024
    eval_episodes: 3
"#;

#[test]
fn localhost_only_sends_nothing_off_loopback() {
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a network namespace (unshare -n)");
        return;
    }
    let dir = std::env::temp_dir().join(format!("empower_loopback_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("p.yaml"), PARAMS).unwrap();
    for (name, lo) in [("lo_only", true), ("open", false)] {
        std::fs::write(
            dir.join(format!("{name}.yaml")),
            format!(
                "run_id: {name}\nruns_dir: {}\ntransport: {{kind: ros2, namespace: /{name}, domain_id: 17, localhost_only: {lo}}}\nparams: p.yaml\nlaunch:\n  - node: {{exec: recorder}}\n  - node: {{exec: reward}}\n  - node: {{exec: evaluator}}\n  - node: {{exec: env, name: env_0}}\n  - node: {{exec: learner}}\n",
                dir.join("runs").display()
            ),
        )
        .unwrap();
    }
    let exe = env!("CARGO_BIN_EXE_empower");
    let d = dir.display();
    let script = format!(
        r#"set -e
ip link set lo up
sysctl -qw net.ipv6.conf.all.disable_ipv6=1 net.ipv6.conf.default.disable_ipv6=1
ip link add veth0 type veth peer name veth1
ip addr add 10.99.0.1/24 dev veth0
ip link set veth0 up
ip link set veth1 up
ip route add 224.0.0.0/4 dev veth0
sleep 0.2
# /proc/net/dev is this namespace's (sysfs still shows the host's).
tx() {{ awk -F'[: ]+' '/veth0:/ {{ print $12 }}' /proc/net/dev; }}
a=$(tx)
{exe} launch --quiet {d}/lo_only.yaml > {d}/lo_only.out 2>&1
echo "lo_only_exit=$?"
b=$(tx)
echo "lo_only_tx=$((b - a))"
{exe} launch --quiet {d}/open.yaml > {d}/open.out 2>&1 || true
c=$(tx)
echo "open_tx=$((c - b))"
"#
    );
    let o = Command::new("unshare")
        .args(["-n", "bash", "-c", &script])
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    eprintln!("{out}{}", String::from_utf8_lossy(&o.stderr));
    let get = |k: &str| -> i64 {
        out.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(-1)
    };
    assert_eq!(get("lo_only_exit"), 0, "the loopback-only run completes");
    assert_eq!(
        get("lo_only_tx"),
        0,
        "nothing sent on veth0 with localhost_only"
    );
    assert!(get("open_tx") > 0, "the control run does send on veth0");
    let _ = std::fs::remove_dir_all(&dir);
}
