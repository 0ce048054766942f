//! A progress bar that only appears when a job runs longer than ~2 s.

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub struct DelayedBar {
    pub counter: Arc<AtomicUsize>,
    done: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl DelayedBar {
    /// `total` units, labelled `what`; hidden entirely when `quiet`.
    pub fn start(total: usize, what: &'static str, quiet: bool) -> DelayedBar {
        let counter = Arc::new(AtomicUsize::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (c, d) = (counter.clone(), done.clone());
        let handle = (!quiet).then(|| {
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while t0.elapsed() < Duration::from_secs(2) {
                    if d.load(Ordering::Relaxed) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                let bar = ProgressBar::new(total as u64);
                bar.set_style(
                    ProgressStyle::with_template(&format!(
                        "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what} ({{per_sec}}, ETA {{eta}})"
                    ))
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
                );
                while !d.load(Ordering::Relaxed) {
                    bar.set_position(c.load(Ordering::Relaxed) as u64);
                    std::thread::sleep(Duration::from_millis(100));
                }
                bar.set_position(c.load(Ordering::Relaxed) as u64);
                bar.finish_and_clear();
            })
        });
        DelayedBar {
            counter,
            done,
            handle,
        }
    }

    pub fn finish(mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
