//! What the `bag` commands share: the files a path stands for, a time
//! window of a bag, and every message of some bags in order.

use anyhow::{bail, Result};
use empower::bag::{BagMessage, BagReader};
use std::path::{Path, PathBuf};

/// The bag files a path stands for: a file, or every `*.mcap` of a folder.
pub(super) fn files(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_dir() {
        // run.mcap, run.1.mcap, run.2.mcap, …: in recording order.
        let v = empower::bag::folder::bag_files(path)?;
        if v.is_empty() {
            bail!("{}: no .mcap files in this folder", path.display());
        }
        return Ok(v);
    }
    Ok(vec![path.to_path_buf()])
}

/// The log times `[from, until]` of `start_offset` seconds after the bag's
/// first message and `duration` seconds on (`bag play`, `bag export`).
pub(super) fn window(
    files: &[PathBuf],
    start_offset: f64,
    duration: Option<f64>,
) -> Result<(u64, u64)> {
    if !(start_offset >= 0.0 && start_offset.is_finite()) {
        bail!("--start-offset {start_offset}: expected seconds ≥ 0");
    }
    if let Some(d) = duration {
        if !(d > 0.0 && d.is_finite()) {
            bail!("--duration {d}: expected seconds > 0");
        }
    }
    // The bag's start: its earliest first message.
    let mut first_time = u64::MAX;
    for f in files {
        if let Some(m) = BagReader::open(f)?.next_message() {
            first_time = first_time.min(m.log_time);
        }
    }
    let from = first_time.saturating_add((start_offset * 1e9) as u64);
    let until = duration.map_or(u64::MAX, |d| from.saturating_add((d * 1e9) as u64));
    Ok((from, until))
}

/// Every message of `paths`, in order, with a warning for each file that
/// ends early.
pub(super) fn stream(paths: &[PathBuf], mut f: impl FnMut(&BagMessage)) -> Result<u64> {
    let mut n = 0;
    for p in paths {
        for file in files(p)? {
            let mut r = BagReader::open(&file)?;
            for m in r.by_ref() {
                f(&m);
                n += 1;
            }
            if let Some(why) = &r.stopped {
                eprintln!("warning: {why}; the messages before are read");
            }
        }
    }
    Ok(n)
}
