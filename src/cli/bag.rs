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
        other => bail!("unknown bag action {other:?}: expected info, plot or export"),
    }
    Ok(())
}
