//! `empower bag <info|plot|compare|visits|export|play|eval|verify|recover|reindex> BAG…`: reads any bag the
//! recorder wrote — a run folder (every `*.mcap` in it, in order), or one
//! file, including one cut short by a killed recorder — as a stream.

use super::bag_files::{files, stream, window};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use empower::bag::stats::BagStats;
use empower::bag::BagReader;
use empower::msgs::*;
use empower::plot::{line_chart, Series};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct BagArgs {
    #[command(subcommand)]
    pub action: BagCommand,
}

#[derive(Subcommand, Debug)]
pub enum BagCommand {
    /// Topics, types, counts, bytes, rates, publishers, sequence numbers
    /// missing (lost, or not recorded by schedule), other runs' messages.
    Info {
        /// Bag files or run folders.
        #[arg(required = true)]
        bags: Vec<PathBuf>,
    },
    /// The learning curves (return / optimal per phase) of one or more bags.
    Plot {
        #[arg(required = true)]
        bags: Vec<PathBuf>,
        /// PNG to write (default: next to the first bag).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Several runs in one figure: mean ± s.e.m. per group (a phase, or a
    /// part of the run id and the phase), and a table of AUC and final
    /// return per group (printed; also `.csv` and `.md` beside the PNG).
    Compare {
        #[arg(required = true)]
        bags: Vec<PathBuf>,
        /// Group runs by the part of their run id this regex matches (its
        /// first capture group if it has one), e.g. `'^(.*)_seed\d+$'`.
        #[arg(long)]
        label: Option<String>,
        /// PNG to write (default: `compare.png`).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Where each phase's agent went: visit heatmaps beside the empowerment
    /// map, the mean empowerment of the visited states over each phase, and
    /// the counts as CSV (`visits.png`, `visits_empowerment.png`,
    /// `visits.csv`, and SVGs).
    Visits {
        #[arg(required = true)]
        bags: Vec<PathBuf>,
        /// PNG to write (default: `visits.png` in the run folder).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// A topic as CSV, one row per message and a column per field (arrays
    /// as JSON); default the evaluations.
    Export {
        bag: PathBuf,
        /// Topic (full name, or its last part: `eval`, `stats`, …).
        #[arg(long, default_value = "eval")]
        topic: String,
        /// Only messages of this phase.
        #[arg(long)]
        phase: Option<String>,
        /// Skip this many seconds of bag time from its first message (as
        /// `bag play`).
        #[arg(long, default_value_t = 0.0)]
        start_offset: f64,
        /// Only this many seconds of bag time after the start offset.
        #[arg(long)]
        duration: Option<f64>,
        /// CSV file (default: standard output).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Re-publish messages, unchanged, at the recorded pace (as `ros2 bag
    /// play`: topics, window, rate, remaps, clock, loop).
    Play(super::bag_play::PlayArgs),
    /// Evaluate every recorded policy version again, on another goal, map
    /// or slip (how a recorded policy transfers): a curve per phase, and
    /// the rows as CSV beside it.
    Eval {
        bag: PathBuf,
        /// Goal cell `ROW,COL` (default: the run's).
        #[arg(long, value_parser = parse_cell)]
        goal: Option<[usize; 2]>,
        /// Map name or file (default: the run's; it must have as many free
        /// cells as the run's, which the policy's input is sized by).
        #[arg(long)]
        map: Option<String>,
        /// Slip probability (default: the run's).
        #[arg(long)]
        slip: Option<f64>,
        /// Episodes per evaluation (default: the run's `eval_episodes`).
        #[arg(long)]
        episodes: Option<usize>,
        /// Only this phase (repeatable).
        #[arg(long)]
        phase: Vec<String>,
        /// The learner's parameters file, instead of those in the bag.
        #[arg(long)]
        params: Option<PathBuf>,
        /// PNG to write (default: `eval.png` in the run folder); the CSV
        /// goes beside it.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Replay the bag's rewarded transitions into a fresh learner with the
    /// run's recorded parameters and check every recorded weights message
    /// bit for bit (on-policy algorithms). Exits 1 unless all reproduce.
    Verify {
        bag: PathBuf,
        /// The learner's parameters file, instead of those in the bag.
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// Make a bag cut short (a killed recorder) or damaged whole again:
    /// every readable message into a new, complete file.
    Recover {
        bag: PathBuf,
        /// Output (default: `<bag>.recovered.mcap`).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Write a run folder's rosbag2 `metadata.yaml` again, listing every
    /// complete bag file in it (as `ros2 bag reindex`; the recorder does
    /// it whenever it closes a bag).
    Reindex {
        /// The run folder.
        folder: PathBuf,
    },
}

/// `ROW,COL`.
fn parse_cell(s: &str) -> Result<[usize; 2], String> {
    let (r, c) = s
        .split_once(',')
        .ok_or_else(|| format!("expected ROW,COL, got {s:?}"))?;
    let n = |x: &str| {
        x.trim()
            .parse::<usize>()
            .map_err(|_| format!("expected ROW,COL of non-negative integers, got {s:?}"))
    };
    Ok([n(r)?, n(c)?])
}

pub fn run(a: BagArgs) -> Result<()> {
    match a.action {
        BagCommand::Info { bags } => info(&bags),
        BagCommand::Plot { bags, out } => plot(&bags, out),
        BagCommand::Visits { bags, out } => super::bag_visits::visits(&bags, out),
        BagCommand::Compare { bags, label, out } => {
            super::bag_compare::compare(&bags, label.as_deref(), out)
        }
        BagCommand::Export {
            bag,
            topic,
            phase,
            start_offset,
            duration,
            out,
        } => {
            let window = window(&files(&bag)?, start_offset, duration)?;
            export(&bag, &topic, phase.as_deref(), window, out)
        }
        BagCommand::Play(a) => super::bag_play::play(&a),
        BagCommand::Recover { bag, out } => {
            let out = out.unwrap_or_else(|| bag.with_extension("recovered.mcap"));
            let r = empower::bag::recover(&bag, &out)?;
            println!(
                "{}: {} messages on {} topics written to {}",
                bag.display(),
                r.messages,
                r.topics,
                out.display()
            );
            match r.stopped {
                Some(why) => println!(
                    "{why}; {} of {} bytes held readable records",
                    r.read_bytes, r.input_bytes
                ),
                None => println!("the input was complete"),
            }
            Ok(())
        }
        BagCommand::Eval {
            bag,
            goal,
            map,
            slip,
            episodes,
            phase,
            params,
            out,
        } => {
            let t = empower::bag::eval::Transfer {
                goal,
                map,
                slip,
                episodes,
                phases: phase,
            };
            super::bag_eval::eval(&bag, params.as_deref(), &t, out)
        }
        BagCommand::Verify { bag, params } => {
            let v = empower::bag::verify::verify(&files(&bag)?, params.as_deref())
                .with_context(|| format!("verifying {}", bag.display()))?;
            println!("{}: {v}", bag.display());
            if v.ok() {
                Ok(())
            } else {
                Err(super::Exit {
                    code: 1,
                    message: format!("{}: the replay does not reproduce the run", bag.display()),
                }
                .into())
            }
        }
        BagCommand::Reindex { folder } => {
            if !folder.is_dir() {
                bail!("{}: not a folder", folder.display());
            }
            let n = empower::bag::folder::write_metadata(&folder)?;
            println!(
                "{}: {n} complete bag files listed",
                folder.join("metadata.yaml").display()
            );
            Ok(())
        }
    }
}

/// A bag's statistics: from each file's `empower_stats` record when every
/// file has one (footer and summary only: constant time and memory), else
/// by streaming every message (as for a bag cut short).
fn bag_stats(bags: &[PathBuf]) -> Result<BagStats> {
    let mut paths = Vec::new();
    for b in bags {
        paths.extend(files(b)?);
    }
    let kept: Option<Vec<BagStats>> = paths.iter().map(|p| empower::bag::stats::read(p)).collect();
    let mut all = BagStats::new();
    match kept {
        Some(v) => {
            // Not MCAP at all is still an error, as when streaming.
            for p in &paths {
                BagReader::open(p)?;
            }
            v.iter().for_each(|s| all.merge(s));
        }
        None => {
            stream(bags, |m| all.add_message(m))?;
        }
    }
    Ok(all)
}

fn info(bags: &[PathBuf]) -> Result<()> {
    let st = bag_stats(bags)?;
    let n = st.messages;
    let dur = if st.last >= st.first && n > 0 {
        (st.last - st.first) as f64 / 1e9
    } else {
        0.0
    };
    // The run: the run id most messages carry.
    let mut all_runs: BTreeMap<String, u64> = BTreeMap::new();
    for s in st.topics.values() {
        for (r, k) in &s.runs {
            *all_runs.entry(r.clone()).or_default() += k;
        }
    }
    let run = all_runs
        .iter()
        .max_by_key(|(_, k)| **k)
        .map(|(r, _)| r.clone())
        .unwrap_or_default();
    let others: u64 = all_runs
        .iter()
        .filter(|(r, _)| **r != run)
        .map(|(_, k)| k)
        .sum();
    for b in bags {
        for f in files(b)? {
            let len = std::fs::metadata(&f).map_or(0, |m| m.len());
            println!("file:       {} ({:.1} MB)", f.display(), len as f64 / 1e6);
        }
    }
    // The offered QoS of each topic, from the channel records (declared
    // before the first message; only the first chunk is read). Every file
    // of a bag declares every channel: its first file is enough.
    let mut qos: BTreeMap<String, String> = BTreeMap::new();
    for b in bags {
        if let Some(f) = files(b)?.first() {
            let mut r = BagReader::open(f)?;
            let _ = r.next_message();
            for c in r.channels() {
                qos.entry(c.topic.clone())
                    .or_insert_with(|| empower::bag::qos_summary(&c.metadata));
            }
        }
    }
    println!("storage:    mcap (profile ros2, zstd chunks), serialization cdr");
    println!("run:        {run}");
    if n > 0 {
        println!("start:      {}", utc(st.first));
        println!("end:        {}", utc(st.last));
    }
    println!("duration:   {dur:.3} s");
    println!("messages:   {n}");
    if others > 0 {
        println!("other runs: {others} messages of other run ids");
    }
    println!(
        "{:<32} {:<38} {:>7} {:>11} {:>8} {:>6} {:>9}  {:<38} publishers",
        "topic", "type", "count", "bytes", "rate/s", "lost", "unrecorded", "offered QoS"
    );
    for (name, s) in &st.topics {
        let missing = s.missing();
        // The recorder keeps the weights that were evaluated (and every
        // `weights_every`-th): the others are missing by schedule.
        let (lost, skipped) = if name.ends_with("/policy") {
            (0, missing)
        } else {
            (missing, 0)
        };
        let span = (s.last.saturating_sub(s.first)) as f64 / 1e9;
        let rate = if span > 0.0 {
            (s.count.saturating_sub(1)) as f64 / span
        } else {
            0.0
        };
        println!(
            "{:<32} {:<38} {:>7} {:>11} {:>8.1} {:>6} {:>9}  {:<38} {}",
            name,
            s.ros_type,
            s.count,
            s.bytes,
            rate,
            lost,
            skipped,
            qos.get(name).map_or("?", String::as_str),
            s.publishers.keys().cloned().collect::<Vec<_>>().join(", ")
        );
    }
    Ok(())
}

/// Nanoseconds since the Unix epoch as `YYYY-MM-DD hh:mm:ss.nnnnnnnnn UTC`.
fn utc(ns: u64) -> String {
    let (secs, frac) = (ns / 1_000_000_000, ns % 1_000_000_000);
    chrono::DateTime::from_timestamp(secs as i64, frac as u32).map_or_else(
        || format!("{ns} ns"),
        |t| t.format("%Y-%m-%d %H:%M:%S%.9f UTC").to_string(),
    )
}

fn evaluations(bags: &[PathBuf]) -> Result<Vec<EvalResult>> {
    let mut v = Vec::new();
    stream(bags, |m| {
        if m.ros_type == EvalResult::ros_type() {
            if let Ok(e) = EvalResult::decode(&m.data) {
                v.push(e);
            }
        }
    })?;
    Ok(v)
}

fn plot(bags: &[PathBuf], out: Option<PathBuf>) -> Result<()> {
    let mut series = Vec::new();
    for b in bags {
        let mut by: BTreeMap<String, BTreeMap<u64, EvalResult>> = BTreeMap::new();
        for e in evaluations(std::slice::from_ref(b))? {
            // One point per evaluation point (the latest result for it).
            by.entry(e.phase.clone())
                .or_default()
                .insert(e.phase_env_steps, e);
        }
        let label = |phase: &str| {
            if bags.len() > 1 {
                format!("{} {phase}", b.display())
            } else {
                phase.to_string()
            }
        };
        for (phase, points) in by {
            series.push(Series {
                name: label(&phase),
                xs: points.keys().map(|&x| x as f64).collect(),
                mean: points.values().map(|e| e.fraction_of_optimal).collect(),
                sem: vec![0.0; points.len()],
            });
        }
    }
    if series.is_empty() {
        bail!("no EvalResult messages in {}", bags[0].display());
    }
    let out = out.unwrap_or_else(|| {
        let b = &bags[0];
        if b.is_dir() {
            b.join("curves_from_bag.png")
        } else {
            b.with_extension("png")
        }
    });
    line_chart(
        "evaluation return / optimal",
        "environment steps of the phase",
        "return / optimal",
        &series,
    )
    .save(&out)?;
    println!("{}", out.display());
    Ok(())
}

/// A decoded message as JSON (its serde form), by ROS type.
fn to_json(ros_type: &str, data: &[u8]) -> Option<serde_json::Value> {
    fn j<M: Message + serde::Serialize>(d: &[u8]) -> Option<serde_json::Value> {
        serde_json::to_value(M::decode(d).ok()?).ok()
    }
    match ros_type.rsplit('/').next()? {
        "EvalResult" => j::<EvalResult>(data),
        "TrainStats" => j::<TrainStats>(data),
        "TransitionBatch" => j::<TransitionBatch>(data),
        "PolicyWeights" => j::<PolicyWeights>(data),
        "GridMap" => j::<GridMap>(data),
        "EmpowermentMap" => j::<EmpowermentMap>(data),
        "DiagnosticArray" => j::<DiagnosticArray>(data),
        _ => None,
    }
}

/// Flattens nested objects into `a.b` columns; arrays stay JSON.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn export(
    bag: &Path,
    topic: &str,
    phase: Option<&str>,
    (from, until): (u64, u64),
    out: Option<PathBuf>,
) -> Result<()> {
    use std::io::Write;
    // Rows go out as they are read: an export of every transition of a
    // long run never sits in memory.
    let sink: Box<dyn Write> = match &out {
        Some(p) => {
            Box::new(std::fs::File::create(p).with_context(|| format!("writing {}", p.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut w = std::io::BufWriter::new(sink);
    let mut columns = 0usize;
    let mut topics_seen = BTreeSet::new();
    let (mut bad, mut rows) = (0u64, 0u64);
    let mut failed: Option<std::io::Error> = None;
    stream(&[bag.to_path_buf()], |m| {
        topics_seen.insert(m.topic.clone());
        let matches = m.topic == topic || m.topic.ends_with(&format!("/{topic}"));
        if !matches || !(from..=until).contains(&m.log_time) || failed.is_some() {
            return;
        }
        let Some(v) = to_json(&m.ros_type, &m.data) else {
            bad += 1;
            return;
        };
        if let Some(p) = phase {
            if v.get("phase").and_then(|x| x.as_str()) != Some(p) {
                return;
            }
        }
        let mut cols = vec![
            ("log_time".to_string(), m.log_time.to_string()),
            ("publish_time".to_string(), m.publish_time.to_string()),
        ];
        flatten("", &v, &mut cols);
        let mut line = String::new();
        if columns == 0 {
            columns = cols.len();
            line = cols
                .iter()
                .map(|(k, _)| k.as_str())
                .collect::<Vec<_>>()
                .join(",");
            line.push('\n');
        }
        line.push_str(
            &cols
                .iter()
                .map(|(_, v)| csv_field(v))
                .collect::<Vec<_>>()
                .join(","),
        );
        line.push('\n');
        rows += 1;
        if let Err(e) = w.write_all(line.as_bytes()) {
            failed = Some(e);
        }
    })?;
    if let Some(e) = failed {
        return Err(e).context("writing the CSV");
    }
    w.flush().context("writing the CSV")?;
    if rows == 0 {
        if let Some(p) = &out {
            let _ = std::fs::remove_file(p);
        }
        bail!(
            "{}: no messages on topic {topic:?}{} in the chosen window; topics: {}",
            bag.display(),
            phase
                .map(|p| format!(" of phase {p:?}"))
                .unwrap_or_default(),
            topics_seen.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    if bad > 0 {
        eprintln!("warning: {bad} messages on {topic} could not be decoded");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_dates_match_the_calendar() {
        // Expected values from Python's datetime.
        for (s, want) in [
            (0u64, "1970-01-01 00:00:00"),
            (951_782_400, "2000-02-29 00:00:00"),
            (1_797_482_957, "2026-12-17 04:49:17"),
            (4_102_444_800, "2100-01-01 00:00:00"),
        ] {
            assert_eq!(
                super::utc(s * 1_000_000_000 + 7),
                format!("{want}.000000007 UTC")
            );
        }
    }
}
