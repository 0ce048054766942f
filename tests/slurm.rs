//! The Slurm job array (`slurm/submit.sh`) on a one-node Slurm cluster
//! started by the test (`tests/slurm/local_cluster.sh`, Debian's
//! slurm-wlm, in a fresh network and PID namespace): its merged results
//! equal an unsharded run's, row for row.
//!
//! Needs root and slurm-wlm; without them the test says so and skips
//! (CI installs slurm-wlm, and there a missing one fails the test).

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

const EXPERIMENT: &str = "name: slurm_tiny
map: small
algorithm: reinforce
seeds: [0, 1]
goals: 2
goal_seed: 3
pretrain_steps: 2048
finetune_steps: 2048
eval_every: 1024
reinforce: {hidden: [16, 16]}
bc: {steps: 20}
variants:
  - {name: scratch, pretrain: none}
  - {name: maximising-E2, pretrain: maximising, empowerment: 2}
  - {name: achieving-E2, pretrain: achieving, empowerment: 2}
";

fn sorted_lines(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines.sort();
    lines
}

#[test]
fn a_slurm_job_array_merges_to_the_unsharded_results() {
    let have_slurm = Command::new("slurmctld").arg("-V").output().is_ok();
    if unsafe { libc::geteuid() } != 0 || !have_slurm {
        eprintln!("skipped: needs root and slurm-wlm (apt-get install slurm-wlm)");
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must provide root and slurm-wlm"
        );
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let exe = env!("CARGO_BIN_EXE_empower");
    let dir = std::env::temp_dir().join(format!("empower_slurm_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("slurm_tiny.yaml");
    std::fs::write(&file, EXPERIMENT).unwrap();
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, EXPERIMENT.replace("map: small", "map: no_such_map")).unwrap();

    let whole = common::output(
        Command::new(exe)
            .arg("experiment")
            .arg(&file)
            .arg("--out")
            .arg(dir.join("unsharded"))
            .arg("--quiet"),
    );
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );

    // --kill-child and the PID namespace end every
    // daemon with the script, even if the deadline kills it. Two sweeps
    // through a cluster's daemons on a loaded 2-core machine: a limit of
    // its own, well past the minutes it takes.
    let results = dir.join("results");
    let o = common::output_within(
        Command::new("unshare")
            .args(["-n", "-p", "-f", "--mount-proc", "--kill-child"])
            .arg(root.join("tests/slurm/local_cluster.sh"))
            .arg(dir.join("cluster"))
            // The good sweep in 3 shards, then one whose every shard fails
            // (no such map): its merge is cancelled and submit says so.
            .args([
                "bash",
                "-c",
                r#""$0" "$1" 3 "$2" --wait && { "$0" "$3" 2 "$4" --wait; test $? = 1; }"#,
            ])
            .arg(root.join("slurm/submit.sh"))
            .arg(&file)
            .arg(&results)
            .arg(&bad)
            .arg(dir.join("bad_results"))
            .env("EMPOWER", exe),
        Duration::from_secs(600),
    );
    let logs = || {
        let mut s = String::new();
        for e in std::fs::read_dir(&results).into_iter().flatten().flatten() {
            if e.path().extension().is_some_and(|x| x == "out") {
                s += &format!(
                    "--- {}\n{}",
                    e.path().display(),
                    std::fs::read_to_string(e.path()).unwrap_or_default()
                );
            }
        }
        s
    };
    assert!(
        o.status.success(),
        "submit failed:\n{}\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
        logs()
    );
    // Every shard ran a strict part of the sweep, as its own array task.
    let total = sorted_lines(&dir.join("unsharded/evals.csv")).len() - 1;
    assert_eq!(total, 12 * 3, "12 runs × 3 evaluations");
    let mut sum = 0;
    for i in 0..3 {
        let rows = sorted_lines(&results.join(format!("shard-{i}-of-3/evals.csv"))).len() - 1;
        assert!(rows > 0 && rows < total, "shard {i}: {rows} rows");
        sum += rows;
    }
    assert_eq!(sum, total);
    let task_logs = std::fs::read_dir(&results)
        .unwrap()
        .flatten()
        .filter(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with("slurm-") && !n.starts_with("slurm-merge") && n.ends_with(".out")
        })
        .count();
    assert_eq!(task_logs, 3, "one log per array task:\n{}", logs());
    // The merge equals the unsharded run: every evaluation, and the summary.
    let merged = results.join("merged");
    assert_eq!(
        sorted_lines(&merged.join("evals.csv")),
        sorted_lines(&dir.join("unsharded/evals.csv"))
    );
    assert_eq!(
        std::fs::read_to_string(merged.join("summary.csv")).unwrap(),
        std::fs::read_to_string(dir.join("unsharded/summary.csv")).unwrap()
    );
    assert!(merged.join("curves.png").exists());
    // The training metrics too, but for charts/SPS (wall time).
    let no_sps = |p: &Path| -> Vec<String> {
        sorted_lines(p)
            .into_iter()
            .map(|l| l.rsplit_once(',').map_or(l.clone(), |(a, _)| a.to_string()))
            .collect()
    };
    assert_eq!(
        no_sps(&merged.join("train.csv")),
        no_sps(&dir.join("unsharded/train.csv"))
    );
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(
        said.contains("ended CANCELLED") && !dir.join("bad_results/merged").exists(),
        "the failed sweep is reported and not merged:\n{said}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
