//! Shared by the integration tests that start processes: every process a
//! test waits for has a deadline, so a run that stalls fails the test with
//! its output instead of hanging the suite (CI has one budget for all).

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Long enough for the slowest run a test starts (a ros2 run on a loaded
/// 2-core machine takes ~15 s), short enough to leave CI its budget.
pub const DEADLINE: Duration = Duration::from_secs(180);

/// Runs `cmd` to its end, like `Command::output`, within `DEADLINE`.
pub fn output(cmd: &mut Command) -> Output {
    output_within(cmd, DEADLINE)
}

/// `output` with a limit of its own (a job that takes minutes by design).
pub fn output_within(cmd: &mut Command, limit: Duration) -> Output {
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the command starts");
    wait_for(child, limit)
}

/// Waits for a child started with piped stdout and stderr, like
/// `Child::wait_with_output`, within `DEADLINE`: past it the child is
/// killed (a launcher's nodes die with it) and the test fails with what the
/// child printed.
pub fn wait(child: Child) -> Output {
    wait_for(child, DEADLINE)
}

pub fn wait_for(child: Child, limit: Duration) -> Output {
    wait_for_run(child, limit, None)
}

/// The last lines of every node log in `run`'s `logs/` folder: what a
/// stalled run's nodes were doing when it was killed.
fn log_tails(run: &Path) -> String {
    let Ok(dir) = std::fs::read_dir(run.join("logs")) else {
        return format!("(no logs in {})", run.display());
    };
    let mut files: Vec<PathBuf> = dir.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.sort();
    let mut out = String::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        out.push_str(&format!("--- {} (last 30 lines)\n", f.display()));
        for l in &lines[lines.len().saturating_sub(30)..] {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

/// The processes below `root` (children, theirs, …), from `/proc`.
fn descendants(root: u32) -> Vec<u32> {
    let mut parent = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        // `pid (comm) state ppid …`: the name may hold spaces, not `)`.
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let ppid = stat.rsplit_once(')').and_then(|(_, rest)| {
            rest.split_whitespace()
                .nth(1)
                .and_then(|p| p.parse::<u32>().ok())
        });
        if let Some(pp) = ppid {
            parent.push((pid, pp));
        }
    }
    let mut out = vec![];
    let mut todo = vec![root];
    while let Some(p) = todo.pop() {
        for &(c, _) in parent.iter().filter(|&&(_, pp)| pp == p) {
            out.push(c);
            todo.push(c);
        }
    }
    out
}

/// Where every thread of the processes below `root` waits, by gdb (if
/// installed; `.ci/run` installs it): what a stalled run was stuck in.
fn stacks(root: u32) -> String {
    let mut out = String::new();
    for pid in descendants(root) {
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if !cmd.contains("empower") {
            continue;
        }
        let bt = Command::new("timeout")
            .args(["30", "gdb", "-p", &pid.to_string(), "-batch", "-nx"])
            .args(["-ex", "thread apply all bt 14"])
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .output();
        let Ok(bt) = bt else {
            return "(no gdb: no stacks)".into();
        };
        out.push_str(&format!("=== {pid} {}\n", &cmd[..cmd.len().min(100)]));
        let text = String::from_utf8_lossy(&bt.stdout);
        let frames = text
            .lines()
            .filter(|l| l.starts_with("Thread") || l.starts_with('#'))
            .take(300);
        for l in frames {
            // `#3  0x… in name (args…) at file:line`: the name and place.
            let l = match l.split_once(" in ") {
                Some((n, rest)) => {
                    let name = rest.split(" (").next().unwrap_or(rest);
                    let at = rest.rsplit_once(" at ").map_or("", |(_, a)| a);
                    format!("{} {name} {at}", n.split_whitespace().next().unwrap_or(""))
                }
                None => l.to_string(),
            };
            out.push_str(&l[..l.len().min(160)]);
            out.push('\n');
        }
    }
    out
}

/// `wait_for` of a launcher whose run folder is `run`: a stalled run's
/// failure also shows its nodes' logs (CI keeps nothing else).
pub fn wait_for_run(mut child: Child, limit: Duration, run: Option<&Path>) -> Output {
    use std::sync::{Arc, Mutex};
    // Read into shared buffers: after a kill, a grandchild may still hold
    // a pipe open, and what was read so far is what the failure shows.
    let pipe = |p: Option<Box<dyn Read + Send>>| {
        let buf = Arc::new(Mutex::new(Vec::new()));
        let b = buf.clone();
        let h = std::thread::spawn(move || {
            if let Some(mut p) = p {
                let mut chunk = [0u8; 8192];
                while let Ok(n @ 1..) = p.read(&mut chunk) {
                    b.lock().unwrap().extend_from_slice(&chunk[..n]);
                }
            }
        });
        (buf, h)
    };
    let (out, ho) = pipe(child.stdout.take().map(|p| Box::new(p) as _));
    let (err, he) = pipe(child.stderr.take().map(|p| Box::new(p) as _));
    let t0 = Instant::now();
    let mut stuck = String::new();
    let status = loop {
        if let Some(s) = child.try_wait().expect("the child can be waited for") {
            break Some(s);
        }
        if t0.elapsed() > limit {
            // Where it hangs, then an end to it: the child and, by PID,
            // what it started (a grandchild may not die with it).
            stuck = stacks(child.id());
            let below = descendants(child.id());
            let _ = child.kill();
            for p in below {
                unsafe { libc::kill(p as i32, libc::SIGKILL) };
            }
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let take = |b: &Arc<Mutex<Vec<u8>>>| std::mem::take(&mut *b.lock().unwrap());
    match status {
        Some(status) => {
            let _ = (ho.join(), he.join());
            Output {
                status,
                stdout: take(&out),
                stderr: take(&err),
            }
        }
        None => panic!(
            "still running after {limit:?}, killed:\n{}\n{}\n{}\n{stuck}",
            String::from_utf8_lossy(&take(&out)),
            String::from_utf8_lossy(&take(&err)),
            run.map(log_tails).unwrap_or_default()
        ),
    }
}

/// `Command::output` and `Child::wait_with_output` with the deadline.
pub trait InTime {
    fn output_in_time(&mut self) -> std::io::Result<Output>;
}

impl InTime for Command {
    fn output_in_time(&mut self) -> std::io::Result<Output> {
        Ok(output(self))
    }
}

pub trait WaitInTime {
    fn wait_in_time(self) -> std::io::Result<Output>;
}

impl WaitInTime for Child {
    fn wait_in_time(self) -> std::io::Result<Output> {
        Ok(wait(self))
    }
}

/// The test venv's python (`EMPOWER_VENV`, else the checkout's `.venv`),
/// if the venv exists.
pub fn venv_python() -> Option<PathBuf> {
    let venv = std::env::var_os("EMPOWER_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv"));
    let py = venv.join("bin/python");
    py.exists().then_some(py)
}

/// Every message of `bag` decoded by the independent Python readers
/// (`tests/python/read_bag.py`: mcap + mcap-ros2-support), counted by
/// topic; panics with the reader's error if it fails.
pub fn python_bag_counts(py: &Path, bag: &Path) -> BTreeMap<String, u64> {
    let o = output(
        Command::new(py)
            .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_bag.py"))
            .arg(bag),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}
