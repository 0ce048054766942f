//! `empower bag info|plot|export FILE`: reads any bag the recorder wrote,
//! including one cut short by a killed recorder.

use anyhow::{bail, Result};
use clap::Args;
use empower::bag::{info, read_bag};
use empower::msgs::{EvalResult, Message};
use empower::plot::{line_chart, Series};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BagArgs {
    /// info | plot | export
    pub action: String,
    /// The bag (.mcap).
    pub file: PathBuf,
    /// Output file (plot: PNG, export: CSV of evaluations).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// play: speed relative to the recording (2 = twice as fast; 0 = as
    /// fast as possible).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// play: transport to publish on (iceoryx2 or ros2).
    #[arg(long, default_value = "iceoryx2")]
    pub transport: String,
    /// play: DDS domain (ros2; always localhost-only).
    #[arg(long, default_value_t = 0)]
    pub domain_id: u16,
    /// play: seconds the publishers stay after the last message. A
    /// subscriber loses what it has not taken when its publisher goes
    /// (iceoryx2 and DDS alike), and neither tells a publisher what its
    /// subscribers took.
    #[arg(long, default_value_t = 1.0)]
    pub linger: f64,
}

pub fn run(a: BagArgs) -> Result<()> {
    let (msgs, truncated) = read_bag(&a.file)?;
    if let Some(t) = &truncated {
        eprintln!(
            "warning: {} ends early ({t}); {} messages before that point are read",
            a.file.display(),
            msgs.len()
        );
    }
    let evals = || -> Vec<EvalResult> {
        msgs.iter()
            .filter(|m| m.ros_type == EvalResult::ros_type())
            .filter_map(|m| EvalResult::decode(&m.data).ok())
            .collect()
    };
    match a.action.as_str() {
        "info" => {
            let (topics, dur) = info(&msgs);
            println!("file:     {}", a.file.display());
            println!("duration: {dur:.3} s");
            println!("messages: {}", msgs.len());
            println!(
                "{:<34} {:<36} {:>8} {:>12} {:>6}  publishers",
                "topic", "type", "count", "bytes", "gaps"
            );
            for t in topics {
                println!(
                    "{:<34} {:<36} {:>8} {:>12} {:>6}  {}",
                    t.topic,
                    t.ros_type,
                    t.count,
                    t.bytes,
                    t.gaps,
                    t.publishers.join(", ")
                );
            }
        }
        "plot" => {
            let mut by: BTreeMap<String, Vec<EvalResult>> = BTreeMap::new();
            for e in evals() {
                by.entry(e.phase.clone()).or_default().push(e);
            }
            let series: Vec<Series> = by
                .into_iter()
                .map(|(name, mut v)| {
                    v.sort_by_key(|e| e.phase_env_steps);
                    Series {
                        name,
                        xs: v.iter().map(|e| e.phase_env_steps as f64).collect(),
                        mean: v.iter().map(|e| e.fraction_of_optimal).collect(),
                        sem: vec![0.0; v.len()],
                    }
                })
                .collect();
            if series.is_empty() {
                bail!("{}: no EvalResult messages", a.file.display());
            }
            let out = a.out.unwrap_or_else(|| a.file.with_extension("png"));
            line_chart(
                "evaluation return / optimal",
                "environment steps of the phase",
                "return / optimal",
                &series,
            )
            .write_png(&out)?;
            println!("{}", out.display());
        }
        "export" => {
            let mut s = String::from("phase,policy_version,env_steps,phase_env_steps,episodes,mean_return,optimal_return,fraction_of_optimal,success_rate,episode_length\n");
            for e in evals() {
                s.push_str(&format!(
                    "{},{},{},{},{},{},{},{},{},{}\n",
                    e.phase,
                    e.policy_version,
                    e.env_steps,
                    e.phase_env_steps,
                    e.episodes,
                    e.mean_return,
                    e.optimal_return,
                    e.fraction_of_optimal,
                    e.success_rate,
                    e.episode_length
                ));
            }
            match a.out {
                Some(p) => std::fs::write(&p, s)?,
                None => print!("{s}"),
            }
        }
        "play" => play(&a, &msgs)?,
        other => bail!("unknown bag action {other:?}: expected info, plot, export or play"),
    }
    Ok(())
}

/// Re-publishes every message, unchanged, on its topic at the recorded
/// pace (scaled by `--rate`).
fn play(a: &BagArgs, msgs: &[empower::bag::BagMessage]) -> Result<()> {
    use empower::nodes::make_transport;
    use empower::nodes::params::{TransportKind, TransportParams};
    use empower::transport::topics::{Qos, Topic};
    use std::time::{Duration, Instant};
    let kind = match a.transport.as_str() {
        "iceoryx2" => TransportKind::Iceoryx2,
        "ros2" => TransportKind::Ros2,
        other => bail!("--transport {other:?}: expected iceoryx2 or ros2"),
    };
    if !(a.rate >= 0.0 && a.rate.is_finite()) {
        bail!("--rate {}: expected a speed ≥ 0", a.rate);
    }
    let t = make_transport(
        &TransportParams {
            kind,
            domain_id: a.domain_id,
            localhost_only: true,
            ..Default::default()
        },
        "bag_player",
        None,
    )?;
    let mut order: Vec<&empower::bag::BagMessage> = msgs.iter().collect();
    order.sort_by_key(|m| m.log_time);
    let Some(first) = order.first() else {
        bail!("{}: no messages", a.file.display());
    };
    let t0 = first.log_time;
    let began = Instant::now();
    let mut pubs: BTreeMap<String, Box<dyn empower::transport::RawPublisher>> = BTreeMap::new();
    // Give subscribers a moment to match (DDS discovery).
    let start = Instant::now()
        + Duration::from_millis(if kind == TransportKind::Ros2 {
            1500
        } else {
            100
        });
    for m in &order {
        if !pubs.contains_key(&m.topic) {
            let latched = ["/policy", "/grid_map", "/empowerment_map"]
                .iter()
                .any(|s| m.topic.ends_with(s));
            let topic = Topic {
                name: m.topic.clone(),
                ros_type: m.ros_type.clone(),
                qos: if latched { Qos::LATCHED } else { Qos::STREAM },
            };
            pubs.insert(m.topic.clone(), t.publisher(&topic)?);
        }
        if a.rate > 0.0 {
            let at = start + Duration::from_secs_f64((m.log_time - t0) as f64 / 1e9 / a.rate);
            std::thread::sleep(at.saturating_duration_since(Instant::now()));
        }
        pubs.get_mut(&m.topic)
            .expect("inserted above")
            .publish(&m.data)?;
    }
    println!(
        "played {} messages on {} topics in {:.2} s over {}",
        order.len(),
        pubs.len(),
        began.elapsed().as_secs_f64(),
        t.name()
    );
    if a.linger > 0.0 && a.linger.is_finite() {
        std::thread::sleep(Duration::from_secs_f64(a.linger));
    }
    Ok(())
}
