//! The recorder's files: where a bag goes, the writer thread that
//! compresses and writes (rotating files like rosbag2's splits), and the
//! recovery of a bag a killed recorder left without its end.

use crate::bag::{BagWriter, PARAMS_RECORD};
use crate::msgs::all_schemas;
use crate::nodes::NodeCtx;
use crate::transport::topics::Topic;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub(super) fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `dir/run.mcap`, or the first `dir/run.<k>.mcap` that does not exist.
pub fn free_bag_path(dir: &Path) -> PathBuf {
    free_path(&dir.join("run.mcap"))
}

/// `first`, or the first `<stem>.<k>.mcap` beside it that does not exist.
fn free_path(first: &Path) -> PathBuf {
    if !first.exists() {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "run".into());
    let dir = first.parent().unwrap_or(Path::new("."));
    (1..)
        .map(|k| dir.join(format!("{stem}.{k}.mcap")))
        .find(|p| !p.exists())
        .expect("some index is free")
}

/// When the recorder starts the next file (rosbag2's `max_bag_size` and
/// `max_bag_duration`; 0 = never).
#[derive(Clone, Copy)]
struct Split {
    max_bytes: u64,
    max_ns: u64,
}

impl Split {
    fn due(&self, path: &Path, first: Option<u64>, last: u64) -> bool {
        // The file grows a chunk (≤ 4 MB before compression) at a time.
        (self.max_bytes > 0 && std::fs::metadata(path).is_ok_and(|m| m.len() >= self.max_bytes))
            || (self.max_ns > 0 && first.is_some_and(|f| last.saturating_sub(f) >= self.max_ns))
    }
}

/// A bag of this run folder left without its end by a killed recorder is
/// made whole before recording goes on in the next file (see
/// [`crate::bag::mend`]).
pub(super) fn recover_earlier(ctx: &NodeCtx, dir: &Path) {
    let bags = crate::bag::folder::bag_files(dir).unwrap_or_default();
    for m in crate::bag::mend::make_whole(&bags) {
        ctx.log(m.to_string());
    }
}

/// The run's parameters files (`<run_dir>/params/<node>.yaml`, written by
/// the launcher before any node starts), by node name; empty for a node
/// started without a launcher's folder.
fn params_record(run_dir: &Path) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir(run_dir.join("params")) else {
        return m;
    };
    for e in dir.flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "yaml") {
            if let (Some(name), Ok(text)) = (p.file_stem(), std::fs::read_to_string(&p)) {
                m.insert(name.to_string_lossy().into_owned(), text);
            }
        }
    }
    m
}

/// The bag's files as the writer thread leaves them: the files written, in
/// order, and what it learnt of them for the folder's metadata.yaml.
pub(super) type Written = Result<(Vec<PathBuf>, crate::bag::folder::MetadataCache)>;

/// Starts the thread that compresses and writes (so that receiving never
/// falls behind: latched weights would be overwritten), rotating files on
/// `split`. Every file starts with the run's parameters.
pub(super) fn spawn_writer(
    ctx: &NodeCtx,
    path: &Path,
    all: &[Topic],
) -> Result<(Sink, std::thread::JoinHandle<Written>)> {
    let node = &ctx.params.node.recorder;
    let params = params_record(Path::new(&ctx.params.run.run_dir));
    let open_bag = move |path: &Path, topics: &[Topic]| -> Result<BagWriter> {
        let mut bag = BagWriter::create_new(path, topics, &all_schemas())
            .with_context(|| format!("creating bag {}", path.display()))?;
        bag.add_metadata(PARAMS_RECORD, params.clone())?;
        Ok(bag)
    };
    let bag = open_bag(path, all)?;
    let split = Split {
        max_bytes: node.max_bag_size,
        max_ns: node.max_bag_duration.saturating_mul(1_000_000_000),
    };
    let (first_path, topics_all) = (path.to_path_buf(), all.to_vec());
    let (tx, rx) = std::sync::mpsc::channel::<Vec<Record>>();
    let writer = std::thread::spawn(move || -> Written {
        // Compression is background work: the training loop's nodes get
        // the cores first. Only this thread (Linux applies nice per thread).
        #[cfg(target_os = "linux")]
        // SAFETY: setpriority only changes the calling thread's nice value.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, 0, 10);
        }
        let (mut bag, mut path) = (bag, first_path);
        let mut files = vec![path.clone()];
        let (mut first, mut last) = (None, 0u64);
        let mut listed = crate::bag::folder::MetadataCache::default();
        for batch in rx {
            // Rotated when the next messages come, so no file is empty.
            if !batch.is_empty() && split.due(&path, first, last) {
                // The next file of the bag; the folder's metadata.yaml
                // lists the finished ones at once.
                let next = free_path(&path);
                let new = open_bag(&next, &topics_all)?;
                std::mem::replace(&mut bag, new).finish()?;
                if let Some(dir) = path.parent() {
                    let _ = crate::bag::folder::write_metadata_with(dir, &mut listed);
                }
                (path, first) = (next, None);
                files.push(path.clone());
            }
            for (topic, log_time, publish_time, data) in batch {
                bag.write(&topic, log_time, publish_time, &data)?;
                first.get_or_insert(log_time);
                last = last.max(log_time);
            }
        }
        bag.finish()?;
        Ok((files, listed))
    });
    let sink = Sink {
        tx,
        batch: Vec::new(),
    };
    Ok((sink, writer))
}

/// Waits for the writer, then lists the run folder as a rosbag2 bag folder
/// (every complete file so far; the files finished at splits are not read
/// again).
pub(super) fn close(
    ctx: &NodeCtx,
    writer: std::thread::JoinHandle<Written>,
    path: &Path,
) -> Result<()> {
    let (files, mut listed) = writer
        .join()
        .map_err(|_| anyhow::anyhow!("bag writer panicked"))??;
    for f in &files {
        ctx.log(format!("bag closed: {}", f.display()));
    }
    if let Some(dir) = path.parent() {
        match crate::bag::folder::write_metadata_with(dir, &mut listed) {
            Ok(n) => ctx.log(format!(
                "{}: {n} bag files listed",
                dir.join("metadata.yaml").display()
            )),
            Err(e) => ctx.log(format!("metadata.yaml not written: {e}")),
        }
    }
    Ok(())
}

/// The receive loop's end of the writer thread.
type Record = (String, u64, u64, Vec<u8>);

/// Messages for the writer thread, handed over once per round so that the
/// writer wakes once per round, not once per message.
pub(super) struct Sink {
    tx: std::sync::mpsc::Sender<Vec<Record>>,
    batch: Vec<Record>,
}

impl Sink {
    pub fn write(&mut self, topic: &str, log_time: u64, publish_time: u64, data: Vec<u8>) {
        self.batch
            .push((topic.to_string(), log_time, publish_time, data));
    }

    pub fn flush(&mut self) -> Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        self.tx
            .send(std::mem::take(&mut self.batch))
            .map_err(|_| anyhow::anyhow!("bag writer stopped"))
    }
}
