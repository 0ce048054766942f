//! The DDS stack's own log (RustDDS and ros2-client log through the `log`
//! crate) into the node's log, so its errors are not discarded.
//!
//! Level per library from `RUST_LOG` directives `rustdds=LEVEL` and
//! `ros2_client=LEVEL` (default `error`: RustDDS 0.15 warns once per
//! datagram over ~48 kB, tens of thousands of lines a run). Records are
//! handed to a writer thread through a bounded queue with `try_send`, so a
//! DDS thread never waits on the log (a full queue drops and counts), and
//! repeats of one line are collapsed into a count.

use log::{LevelFilter, Log, Metadata, Record};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};

/// The libraries bridged, as `log` targets start.
const LIBRARIES: [&str; 2] = ["rustdds", "ros2_client"];
const QUEUE: usize = 4096;

struct Bridge {
    levels: [LevelFilter; 2],
    tx: SyncSender<String>,
    dropped: AtomicU64,
}

fn library(target: &str) -> Option<usize> {
    LIBRARIES
        .iter()
        .position(|l| target == *l || target.starts_with(&format!("{l}::")))
}

impl Log for Bridge {
    fn enabled(&self, m: &Metadata) -> bool {
        library(m.target()).is_some_and(|i| m.level() <= self.levels[i])
    }

    fn log(&self, r: &Record) {
        if !self.enabled(r.metadata()) {
            return;
        }
        let line = format!("[dds] {} {}: {}", r.level(), r.target(), r.args());
        match self.tx.try_send(line) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn flush(&self) {}
}

/// The level `RUST_LOG` gives `lib` (`lib=LEVEL` directives; default error).
pub fn level_for(rust_log: &str, lib: &str) -> LevelFilter {
    rust_log
        .split(',')
        .filter_map(|d| d.trim().split_once('='))
        .filter(|(t, _)| *t == lib)
        .filter_map(|(_, l)| l.trim().parse::<LevelFilter>().ok())
        .next_back()
        .unwrap_or(LevelFilter::Error)
}

/// Installs the bridge (once per process; later calls do nothing):
/// lines go to `write` on a thread of their own.
pub fn install(write: impl Fn(&str) + Send + 'static) {
    let rust_log = std::env::var("RUST_LOG").unwrap_or_default();
    let levels = LIBRARIES.map(|l| level_for(&rust_log, l));
    let (tx, rx) = sync_channel::<String>(QUEUE);
    let bridge = Box::new(Bridge {
        levels,
        tx,
        dropped: AtomicU64::new(0),
    });
    let max = levels.into_iter().max().unwrap_or(LevelFilter::Error);
    if log::set_boxed_logger(bridge).is_err() {
        return;
    }
    log::set_max_level(max);
    let _ = std::thread::Builder::new()
        .name("dds-log".into())
        .spawn(move || {
            let mut last: Option<String> = None;
            let mut repeats = 0u64;
            for line in rx {
                if last.as_deref() == Some(line.as_str()) {
                    repeats += 1;
                    // A count now and then, not one line per repeat.
                    if repeats.is_power_of_two() && repeats >= 16 {
                        write(&format!("[dds] (the line above, {repeats} times so far)"));
                    }
                    continue;
                }
                if repeats > 0 {
                    write(&format!(
                        "[dds] (the line above, {} times in all)",
                        repeats + 1
                    ));
                }
                write(&line);
                last = Some(line);
                repeats = 0;
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use log::Level;

    /// Whether `level` of `lib` is bridged under `rust_log`.
    fn bridged(rust_log: &str, lib: &str, level: Level) -> bool {
        level <= level_for(rust_log, lib)
    }

    #[test]
    fn rust_log_directives_set_each_library_level() {
        assert!(bridged("", "rustdds", Level::Error));
        assert!(!bridged("", "rustdds", Level::Warn));
        assert!(bridged("info,rustdds=debug", "rustdds", Level::Debug));
        assert!(!bridged("info,rustdds=debug", "ros2_client", Level::Warn));
        assert!(bridged("ros2_client=warn", "ros2_client", Level::Warn));
        assert!(!bridged("rustdds=off", "rustdds", Level::Error));
        assert_eq!(library("rustdds::rtps::writer"), Some(0));
        assert_eq!(library("rustdds_extra"), None);
        assert_eq!(library("ros2_client::node"), Some(1));
    }
}
