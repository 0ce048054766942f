//! `empower bag play`: re-publishes a bag's messages, unchanged, as
//! `ros2 bag play` does — a choice of topics, a window of the bag, a speed,
//! renamed topics, a simulated clock, a loop, and a wait for subscribers.

use anyhow::{bail, Context, Result};
use clap::Args;
use empower::bag::{BagMessage, BagReader};
use empower::nodes::make_transport;
use empower::nodes::params::{TransportKind, TransportParams};
use empower::transport::topics::Topic;
use empower::transport::{Qos, RawPublisher, Transport};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct PlayArgs {
    /// A bag file or a run folder (its files in recording order).
    pub bag: PathBuf,
    /// Speed relative to the recording (2 = twice as fast; 0 = as fast as
    /// the subscribers take it: reliable topics wait for room, nothing is
    /// dropped).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Only these topics (full names).
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Leave out the topics matching this regular expression.
    #[arg(long)]
    pub exclude: Option<String>,
    /// Start this many seconds after the bag's first message.
    #[arg(long, default_value_t = 0.0)]
    pub start_offset: f64,
    /// Play at most this many seconds of the bag (from the start offset).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Play the bag again from the start offset once it ends, until
    /// interrupted (Ctrl-C).
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Publish a topic under another name: `FROM:=TO` (repeatable; wins
    /// over --namespace).
    #[arg(long, num_args = 1..)]
    pub remap: Vec<String>,
    /// Publish every topic under this namespace (`/replay`:
    /// `/empower/eval` plays as `/replay/empower/eval`), e.g. beside a live
    /// run on the same names. `/clock` stays global.
    #[arg(long)]
    pub namespace: Option<String>,
    /// Publish the bag's time on `/clock` (`rosgraph_msgs/msg/Clock`) at
    /// this many Hz of wall time, for nodes with `use_sim_time`.
    #[arg(long)]
    pub clock: Option<f64>,
    /// Before the first message, wait until every played topic has at
    /// least this many subscribers (DDS delivers nothing to a reader that
    /// has not matched yet).
    #[arg(long, default_value_t = 0)]
    pub wait_for_subscribers: usize,
    /// Give up waiting for subscribers after this many seconds.
    #[arg(long, default_value_t = 30.0)]
    pub wait_timeout: f64,
    /// Transport to publish on (iceoryx2 or ros2).
    #[arg(long, default_value = "iceoryx2")]
    pub transport: String,
    /// DDS domain (ros2). Default: `ROS_DOMAIN_ID`, else 0.
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Restrict DDS to 127.0.0.1 (ros2). Default: ROS 2's environment
    /// (`ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY`), else on.
    #[arg(long)]
    pub localhost_only: Option<bool>,
    /// Seconds the publishers stay after the last message (after every
    /// reliable subscriber acknowledged it, on ros2). A subscriber loses
    /// what it has not taken when its publisher goes.
    #[arg(long, default_value_t = 1.0)]
    pub linger: f64,
}

/// Which topics are played, under which names.
struct Selection {
    only: Vec<String>,
    exclude: Option<regex::Regex>,
    remap: BTreeMap<String, String>,
    namespace: Option<String>,
}

impl Selection {
    fn new(a: &PlayArgs) -> Result<Selection> {
        let exclude = a
            .exclude
            .as_deref()
            .map(regex::Regex::new)
            .transpose()
            .context("--exclude: not a regular expression")?;
        let mut remap = BTreeMap::new();
        for r in &a.remap {
            let Some((from, to)) = r.split_once(":=") else {
                bail!("--remap {r:?}: expected FROM:=TO");
            };
            if !from.starts_with('/') || !to.starts_with('/') {
                bail!("--remap {r:?}: topic names are absolute (start with /)");
            }
            remap.insert(from.to_string(), to.to_string());
        }
        let namespace = match a.namespace.as_deref() {
            None => None,
            Some(ns) => {
                let ns = ns.trim_end_matches('/');
                let valid = ns.starts_with('/')
                    && ns.len() > 1
                    && ns[1..].split('/').all(|part| {
                        !part.is_empty()
                            && !part.starts_with(|c: char| c.is_ascii_digit())
                            && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    });
                if !valid {
                    bail!(
                        "--namespace {ns:?}: expected an absolute ROS name such as /replay \
                         (parts of letters, digits and _, not starting with a digit)"
                    );
                }
                Some(ns.to_string())
            }
        };
        Ok(Selection {
            only: a.topics.clone(),
            exclude,
            remap,
            namespace,
        })
    }

    /// The name a recorded topic is played under, if it is played.
    fn target(&self, topic: &str) -> Option<String> {
        if !self.only.is_empty() && !self.only.iter().any(|t| t == topic) {
            return None;
        }
        if self.exclude.as_ref().is_some_and(|r| r.is_match(topic)) {
            return None;
        }
        if let Some(to) = self.remap.get(topic) {
            return Some(to.clone());
        }
        Some(match &self.namespace {
            Some(ns) => format!("{ns}{topic}"),
            None => topic.to_string(),
        })
    }
}

/// `rosgraph_msgs/msg/Clock` in CDR: the encapsulation and a
/// `builtin_interfaces/Time`.
fn clock_message(ns: u64) -> Vec<u8> {
    let mut v = empower::msgs::cdr::ENCAPSULATION_LE.to_vec();
    v.extend_from_slice(&((ns / 1_000_000_000) as i32).to_le_bytes());
    v.extend_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    v
}

const CLOCK: &str = "/clock";

pub fn play(a: &PlayArgs) -> Result<()> {
    let kind = match a.transport.as_str() {
        "iceoryx2" => TransportKind::Iceoryx2,
        "ros2" => TransportKind::Ros2,
        other => bail!("--transport {other:?}: expected iceoryx2 or ros2"),
    };
    if !(a.rate >= 0.0 && a.rate.is_finite()) {
        bail!("--rate {}: expected a speed ≥ 0", a.rate);
    }
    if let Some(hz) = a.clock {
        if !(hz > 0.0 && hz.is_finite()) {
            bail!("--clock {hz}: expected a frequency > 0 (Hz)");
        }
    }
    let sel = Selection::new(a)?;
    let files = super::bag_files::files(&a.bag)?;
    let (from, until) = super::bag_files::window(&files, a.start_offset, a.duration)?;
    let t = make_transport(
        &TransportParams {
            kind,
            domain_id: a.domain_id,
            localhost_only: a.localhost_only,
            ..Default::default()
        },
        "bag_player",
        None,
    )?;
    // Every topic with a message to play gets its publisher first, with the
    // recorded QoS, so that subscribers can match before anything is sent.
    let mut wanted: BTreeMap<String, Topic> = BTreeMap::new();
    for f in &files {
        let mut r = BagReader::open(f)?;
        let mut seen = std::collections::BTreeSet::new();
        for m in r.by_ref() {
            if (from..=until).contains(&m.log_time) && !wanted.contains_key(&m.topic) {
                seen.insert(m.topic);
            }
        }
        for c in r.channels().filter(|c| seen.contains(&c.topic)) {
            if let Some(name) = sel.target(&c.topic) {
                wanted.insert(
                    c.topic.clone(),
                    Topic {
                        name,
                        ros_type: c.ros_type.clone(),
                        qos: empower::bag::qos_of(&c.metadata),
                    },
                );
            }
        }
    }
    let mut pubs: BTreeMap<String, (String, Box<dyn RawPublisher>)> = BTreeMap::new();
    for (recorded, topic) in wanted {
        let p = t.publisher(&topic)?;
        pubs.insert(recorded, (topic.name, p));
    }
    if pubs.is_empty() {
        bail!(
            "{}: no messages in the chosen topics and window",
            a.bag.display()
        );
    }
    let mut clock = match a.clock {
        Some(hz) => Some((
            t.publisher(&Topic {
                name: CLOCK.into(),
                ros_type: "rosgraph_msgs/msg/Clock".into(),
                qos: Qos {
                    latched: false,
                    lossy: true,
                    depth: 1,
                    never_waits: false,
                },
            })?,
            Duration::from_secs_f64(1.0 / hz),
        )),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        // A second Ctrl-C ends at once (the default action).
        let _ = ctrlc::set_handler(move || {
            if s.swap(true, Ordering::Relaxed) {
                std::process::exit(130);
            }
        });
    }
    if a.wait_for_subscribers > 0 {
        wait_for_subscribers(t.as_ref(), &mut pubs, a, &stop)?;
    }
    let began = Instant::now();
    let mut played = 0u64;
    loop {
        played += play_once(&files, &mut pubs, &mut clock, a.rate, (from, until), &stop)?;
        if !a.repeat || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    if played == 0 && !stop.load(Ordering::Relaxed) {
        bail!(
            "{}: no messages in the chosen topics and window",
            a.bag.display()
        );
    }
    println!(
        "played {played} messages on {} topics in {:.2} s over {}",
        pubs.len(),
        began.elapsed().as_secs_f64(),
        t.name()
    );
    // Delivered before the publishers go: acknowledged (ros2), then the
    // linger for subscribers that take their messages late.
    let bound = Duration::from_secs_f64(a.linger.clamp(0.0, 3600.0)).max(Duration::from_secs(1));
    for (topic, (_, p)) in pubs.iter_mut() {
        if !p.flush(bound)? {
            eprintln!("warning: {topic}: not every subscriber acknowledged within {bound:?}");
        }
    }
    if a.linger > 0.0 && a.linger.is_finite() && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_secs_f64(a.linger.min(3600.0)));
    }
    Ok(())
}

fn wait_for_subscribers(
    t: &dyn Transport,
    pubs: &mut BTreeMap<String, (String, Box<dyn RawPublisher>)>,
    a: &PlayArgs,
    stop: &AtomicBool,
) -> Result<()> {
    let t0 = Instant::now();
    loop {
        let short: Vec<String> = pubs
            .values_mut()
            .filter_map(|(name, p)| {
                let m = p.matched();
                (m < a.wait_for_subscribers).then(|| format!("{name} ({m})"))
            })
            .collect();
        if short.is_empty() {
            return Ok(());
        }
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted while waiting for subscribers");
        }
        if t0.elapsed().as_secs_f64() > a.wait_timeout {
            bail!(
                "--wait-for-subscribers {}: after {} s still short on {}",
                a.wait_for_subscribers,
                a.wait_timeout,
                short.join(", ")
            );
        }
        // Matching is discovery, which wakes no poll set: look again soon.
        t.wait(Duration::from_millis(20))?;
    }
}

/// One pass over the bag's window; returns the messages played.
fn play_once(
    files: &[PathBuf],
    pubs: &mut BTreeMap<String, (String, Box<dyn RawPublisher>)>,
    clock: &mut Option<(Box<dyn RawPublisher>, Duration)>,
    rate: f64,
    (from, until): (u64, u64),
    stop: &AtomicBool,
) -> Result<u64> {
    let start = Instant::now();
    let mut next_tick = start;
    let mut played = 0u64;
    let mut last_time = from;
    'files: for f in files {
        let mut r = BagReader::open(f)?;
        for m in r.by_ref() {
            if stop.load(Ordering::Relaxed) {
                return Ok(played);
            }
            if m.log_time < from {
                continue;
            }
            if m.log_time > until {
                break 'files;
            }
            let Some((_, p)) = pubs.get_mut(&m.topic) else {
                continue;
            };
            if rate > 0.0 {
                let at = start + Duration::from_secs_f64((m.log_time - from) as f64 / 1e9 / rate);
                // Pacing the replay is the point of this command; the
                // clock ticks in between.
                while let Some((c, period)) = clock.as_mut() {
                    if next_tick > at {
                        break;
                    }
                    std::thread::sleep(next_tick.saturating_duration_since(Instant::now()));
                    let bag_ns = from + ((next_tick - start).as_secs_f64() * rate * 1e9) as u64;
                    c.publish(&clock_message(bag_ns))?;
                    next_tick += *period;
                }
                std::thread::sleep(at.saturating_duration_since(Instant::now()));
            } else if let Some((c, period)) = clock.as_mut() {
                if Instant::now() >= next_tick {
                    c.publish(&clock_message(m.log_time))?;
                    next_tick = Instant::now() + *period;
                }
            }
            publish(p.as_mut(), &m)?;
            last_time = m.log_time;
            played += 1;
        }
        if let Some(why) = &r.stopped {
            eprintln!("warning: {why}; the messages before are played");
        }
    }
    if let Some((c, _)) = clock.as_mut() {
        c.publish(&clock_message(last_time))?;
    }
    Ok(played)
}

fn publish(p: &mut dyn RawPublisher, m: &BagMessage) -> Result<()> {
    p.publish(&m.data)
        .with_context(|| format!("publishing on {}", m.topic))
}
