//! What a crash leaves behind: kill -9 of the launcher takes every node
//! down within seconds (parent-death signal), and the nodes, ending,
//! remove the files the launcher left; iceoryx2 files left by processes
//! killed outright are removed when the next run starts.
//!
//! And another user can neither open nor change a live run's files.
//!
//! Runs in a private mount namespace with fresh tmpfs mounts on `/dev/shm`
//! and the user's iceoryx2 folder (`/tmp/iceoryx2_u<uid>`, where iceoryx2
//! keeps its files), so the count is of this test's files only (the user's
//! iceoryx2 management segment aside, which is meant to stay). Needs root
//! (`unshare -m`, `setpriv`); says so and skips without.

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

/// Root's iceoryx2 folder (the tests that use it run as root).
const ICEORYX2_ROOT: &str = "/tmp/iceoryx2_u0";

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

/// An empty folder for test `tag`; `None` (the test says what it needs
/// and skips) without root.
fn fresh_dir(tag: &str, needs: &str) -> Option<std::path::PathBuf> {
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for {needs}");
        return None;
    }
    let dir = std::env::temp_dir().join(format!("empower_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Some(dir)
}

/// Shell lines that wait until every node of run `run` in `dir` runs (its
/// log says so).
fn await_nodes(dir: &Path, run: &str) -> String {
    format!(
        r#"for i in $(seq 1 300); do
  n=$(grep -l "phase pretrain\|recording\|empowerment map" {}/runs/{run}/logs/*.log 2>/dev/null | wc -l)
  [ "$n" -ge 4 ] && break
  sleep 0.05
done"#,
        dir.display()
    )
}

#[test]
fn a_killed_launcher_takes_its_nodes_and_leaves_no_iceoryx2_files() {
    let Some(dir) = fresh_dir("cleanup", "a private mount namespace (unshare -m)") else {
        return;
    };
    write_run(&dir, "long", 40_000_000);
    write_run(&dir, "next", 2048);
    let exe = env!("CARGO_BIN_EXE_empower");
    let d = dir.display();
    let (iox, wait) = (ICEORYX2_ROOT, await_nodes(&dir, "long"));
    // Everything below happens inside the namespace; the script prints
    // `key=value` lines the test checks.
    let script = format!(
        r#"set -u
mkdir -p {iox}
mount -t tmpfs tmpfs /dev/shm
mount -t tmpfs -o mode=0750 tmpfs {iox}
# iceoryx2's management segment (one per user, by design) aside.
count() {{ echo $(( $(find /dev/shm {iox} \( -type f -o -type s \) ! -name '*global_mgmt' | wc -l) )); }}
echo "before=$(count)"
{exe} launch --quiet {d}/long.yaml > {d}/long.out 2>&1 &
L=$!
{wait}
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
# What the killed launcher left, once its nodes ended on its death.
echo "after_exit=$(count)"
# A crash: kill -9 whatever is left, files stay behind.
for p in $nodes; do kill -9 $p 2>/dev/null; done
sleep 0.2
echo "after_kill=$(count)"
{exe} launch --quiet {d}/next.yaml > {d}/next.out 2>&1
echo "next_exit=$?"
echo "after_next=$(count)"
echo "left=$(find /dev/shm {iox} -type f | tr '\n' ' ')"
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
    assert_eq!(
        get("after_exit"),
        "0",
        "the nodes removed what the killed launcher left:\n{out}"
    );
    let secs: f64 = get("exit_seconds").parse().unwrap();
    assert!(secs < 10.0, "within seconds: {secs}");
    assert_eq!(get("next_exit"), "0", "the next run completes");
    assert_eq!(get("after_next"), "0", "no iceoryx2 files remain:\n{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Another user (a uid of no one on this machine, given to a shell with
/// `setpriv`) tries every file of a live run: it opens none for reading
/// or writing, lists none of the run's folders, removes none, and the run
/// finishes as if it had not been there. No file of the run is writable
/// by group or others (event sockets included). A folder for the run's
/// files that another user could write to is refused.
#[test]
fn another_user_can_neither_open_nor_change_a_live_run() {
    let Some(dir) = fresh_dir("private", "a private mount namespace and a second user") else {
        return;
    };
    write_run(&dir, "private", 600_000);
    let exe = env!("CARGO_BIN_EXE_empower");
    let d = dir.display();
    let (iox, wait) = (ICEORYX2_ROOT, await_nodes(&dir, "private"));
    let intruder = r#"
tried=0; opened=0; listed=0; removed=0
for f in $(cat "$1"); do
  tried=$((tried+1))
  (exec 3<"$f") 2>/dev/null && opened=$((opened+1))
  (exec 3>>"$f") 2>/dev/null && opened=$((opened+1))
  rm "$f" 2>/dev/null && removed=$((removed+1))
done
for x in $(cat "$2"); do ls "$x" >/dev/null 2>&1 && listed=$((listed+1)); done
echo "tried=$tried opened=$opened listed=$listed removed=$removed""#;
    std::fs::write(dir.join("intruder.sh"), intruder).unwrap();
    let script = format!(
        r#"set -u
# A fresh /dev/shm; the user's iceoryx2 folder as iceoryx2 made it.
mount -t tmpfs tmpfs /dev/shm
{exe} launch --quiet {d}/private.yaml > {d}/private.out 2>&1 &
L=$!
{wait}
find /dev/shm {iox} -type f > {d}/files.txt
find {iox} -type d > {d}/dirs.txt
chmod 755 {d}; chmod 644 {d}/files.txt {d}/dirs.txt {d}/intruder.sh
echo "files=$(wc -l < {d}/files.txt)"
echo "loose=$(find /dev/shm {iox} \( -type f -o -type s \) -perm /022 | wc -l)"
echo "sockets=$(find {iox} -type s | wc -l)"
echo "intruder: $(setpriv --reuid 54321 --regid 54321 --clear-groups bash {d}/intruder.sh {d}/files.txt {d}/dirs.txt)"
wait $L
echo "exit=$?"
# A folder another user could write to, planted where the run's files go:
# refused, not used.
mount -t tmpfs -o mode=1777 tmpfs {iox}
{exe} launch --quiet --overwrite {d}/private.yaml > {d}/planted.out 2>&1
echo "planted_exit=$?"
"#
    );
    let o = Command::new("unshare")
        .args(["-m", "--propagation", "private", "bash", "-c", &script])
        .output_in_time()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    eprintln!("{out}{}", String::from_utf8_lossy(&o.stderr));
    let get = |k: &str| -> u64 {
        out.split_whitespace()
            .find_map(|w| w.strip_prefix(&format!("{k}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{k} missing:\n{out}"))
    };
    assert!(get("files") > 10, "a live run has iceoryx2 files:\n{out}");
    assert_eq!(
        get("loose"),
        0,
        "no file writable by group or others:\n{out}"
    );
    assert_eq!(
        get("tried"),
        get("files"),
        "the intruder saw every file:\n{out}"
    );
    assert_eq!(get("opened"), 0, "the intruder opened none:\n{out}");
    assert_eq!(get("listed"), 0, "nor listed a folder:\n{out}");
    assert_eq!(get("removed"), 0, "nor removed a file:\n{out}");
    let run = std::fs::read_to_string(dir.join("private.out")).unwrap();
    assert_eq!(get("exit"), 0, "the run finished:\n{run}");
    assert!(run.contains("finished"), "{run}");
    let planted = std::fs::read_to_string(dir.join("planted.out")).unwrap();
    assert_eq!(get("planted_exit"), 1, "{planted}");
    assert!(
        planted.contains(&format!("{iox}/ is not this user's own")),
        "{planted}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
