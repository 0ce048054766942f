//! A run folder is also a rosbag2 bag folder: its bag files (`run.mcap`,
//! then `run.1.mcap`, `run.2.mcap`, … after recorder restarts) are listed
//! in a `metadata.yaml` of rosbag2's format (version 9), so `ros2 bag info
//! runs/<run>` and the Python `rosbags` reader open the folder as one bag.
//! rosbag2 ignores the folder's other files (logs, params, checkpoints).

use super::{BagError, BagReader};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The bag files of a folder in recording order (`run.mcap`, `run.1.mcap`,
/// …; other `*.mcap` names after them, by name).
pub fn bag_files(dir: &Path) -> Result<Vec<PathBuf>, BagError> {
    let rd = std::fs::read_dir(dir).map_err(|e| super::io_err(&dir.display().to_string(), e))?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    v.sort_by_key(|p| {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let k: u64 = name
            .trim_end_matches(".mcap")
            .rsplit('.')
            .next()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        (k, name)
    });
    Ok(v)
}

/// One topic of the folder's bags: type, offered QoS (rosbag2 YAML) and
/// message count.
#[derive(Clone)]
struct TopicSum {
    ros_type: String,
    qos_yaml: String,
    count: u64,
}

/// One file of the folder.
#[derive(Clone)]
struct FileSum {
    name: String,
    start: u64,
    end: u64,
    count: u64,
}

/// One complete file's part of the metadata: its summary and, per topic,
/// type, offered QoS and count.
#[derive(Clone)]
struct FilePart {
    file: FileSum,
    topics: Vec<(String, TopicSum)>,
}

/// What [`write_metadata_with`] learnt of complete files (they never
/// change), so that a recorder splitting a long bag does not read its
/// earlier files again at every split.
#[derive(Default)]
pub struct MetadataCache(BTreeMap<(PathBuf, u64), FilePart>);

/// A complete file's part, or `None` if the file is incomplete.
fn file_part(path: &Path) -> Result<Option<FilePart>, BagError> {
    let mut r = BagReader::open(path)?;
    let mut f = FileSum {
        name: path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default(),
        start: u64::MAX,
        end: 0,
        count: 0,
    };
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    for m in r.by_ref() {
        f.start = f.start.min(m.log_time);
        f.end = f.end.max(m.log_time);
        f.count += 1;
        *per_topic.entry(m.topic).or_default() += 1;
    }
    if r.stopped.is_some() {
        return Ok(None);
    }
    let topics = r
        .channels()
        .map(|c| {
            (
                c.topic.clone(),
                TopicSum {
                    ros_type: c.ros_type.clone(),
                    qos_yaml: c
                        .metadata
                        .get("offered_qos_profiles")
                        .cloned()
                        .unwrap_or_default(),
                    count: per_topic.get(&c.topic).copied().unwrap_or(0),
                },
            )
        })
        .collect();
    Ok(Some(FilePart { file: f, topics }))
}

/// Writes `dir/metadata.yaml` for the complete bag files of `dir`
/// (incomplete ones, being written or cut short by a killed recorder, are
/// left out until recovered). Written to a temporary file and renamed, so
/// a reader never sees half of it. Returns the number of files listed.
pub fn write_metadata(dir: &Path) -> Result<usize, BagError> {
    write_metadata_with(dir, &mut MetadataCache::default())
}

/// As [`write_metadata`], reading only files `cache` has not seen.
pub fn write_metadata_with(dir: &Path, cache: &mut MetadataCache) -> Result<usize, BagError> {
    let mut topics: BTreeMap<String, TopicSum> = BTreeMap::new();
    let mut files = Vec::new();
    for path in bag_files(dir)? {
        let len = std::fs::metadata(&path).map_or(0, |m| m.len());
        let key = (path.clone(), len);
        let part = match cache.0.get(&key) {
            Some(p) => p.clone(),
            None => match file_part(&path)? {
                Some(p) => {
                    cache.0.insert(key, p.clone());
                    p
                }
                None => continue,
            },
        };
        for (name, t) in part.topics {
            let e = topics.entry(name).or_insert_with(|| TopicSum {
                count: 0,
                ..t.clone()
            });
            e.count += t.count;
        }
        files.push(part.file);
    }
    let yaml = metadata_yaml(&topics, &files);
    let tmp = dir.join(".metadata.yaml.tmp");
    let p = |p: &Path| p.display().to_string();
    std::fs::write(&tmp, yaml).map_err(|e| super::io_err(&p(&tmp), e))?;
    let out = dir.join("metadata.yaml");
    std::fs::rename(&tmp, &out).map_err(|e| super::io_err(&p(&out), e))?;
    Ok(files.len())
}

/// rosbag2's `metadata.yaml`, version 9 (offered QoS as a list).
fn metadata_yaml(topics: &BTreeMap<String, TopicSum>, files: &[FileSum]) -> String {
    let with_msgs: Vec<&FileSum> = files.iter().filter(|f| f.count > 0).collect();
    let start = with_msgs.iter().map(|f| f.start).min().unwrap_or(0);
    let end = with_msgs.iter().map(|f| f.end).max().unwrap_or(0);
    let total: u64 = files.iter().map(|f| f.count).sum();
    let mut y =
        String::from("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n");
    y += &format!(
        "  duration:\n    nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {start}\n  message_count: {total}\n",
        end.saturating_sub(start)
    );
    y += "  topics_with_message_count:\n";
    for (name, t) in topics {
        y += &format!(
            "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n",
            quote(name),
            quote(&t.ros_type)
        );
        if t.qos_yaml.trim().is_empty() {
            y += "        offered_qos_profiles: []\n";
        } else {
            y += "        offered_qos_profiles:\n";
            for l in t.qos_yaml.lines() {
                y += &format!("          {l}\n");
            }
        }
        y += &format!(
            "        type_description_hash: \"\"\n      message_count: {}\n",
            t.count
        );
    }
    y += "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n";
    for f in files {
        y += &format!("    - {}\n", quote(&f.name));
    }
    if files.is_empty() {
        y.truncate(y.len() - 1);
        y += " []\n";
    }
    y += "  files:\n";
    for f in files {
        let (s, d) = if f.count > 0 {
            (f.start, f.end - f.start)
        } else {
            (0, 0)
        };
        y += &format!(
            "    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {s}\n      duration:\n        nanoseconds: {d}\n      message_count: {}\n",
            quote(&f.name),
            f.count
        );
    }
    if files.is_empty() {
        y.truncate(y.len() - 1);
        y += " []\n";
    }
    y += "  custom_data: {}\n  ros_distro: kilted\n";
    y
}

/// A YAML double-quoted scalar (topic and file names are plain, but a run
/// folder's name is the user's).
fn quote(s: &str) -> String {
    let mut q = String::with_capacity(s.len() + 2);
    q.push('"');
    for c in s.chars() {
        match c {
            '"' => q.push_str("\\\""),
            '\\' => q.push_str("\\\\"),
            c if c.is_control() => q.push_str(&format!("\\u{:04x}", c as u32)),
            c => q.push(c),
        }
    }
    q.push('"');
    q
}
