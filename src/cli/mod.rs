//! Command-line interface (SPEC §2.2).

mod bag;
mod bag_compare;
mod bag_eval;
mod bag_files;
mod bag_play;
mod bag_visits;
mod bench;
mod bench_cdr;
mod bench_loops;
mod bench_middleware;
mod experiment;
mod launch;
mod map;
mod progress;
mod run;
mod security;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "empower",
    version,
    about = "Empowerment-based policy pre-training (Schneider et al., 2025)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Compute an empowerment map (n-step and/or discounted), with JSON and PNG output.
    Map(map::MapArgs),
    /// Print performance figures.
    Bench(bench::BenchArgs),
    /// Run a sweep (seeds × variants × goals) from a YAML file, or merge shards.
    Experiment(experiment::ExperimentArgs),
    /// Run the whole system from a launch file (the main job).
    Launch(launch::LaunchArgs),
    /// Run one node (env, reward, learner, evaluator, recorder).
    Run(run::RunArgs),
    /// Inspect a recorded bag: info, plot, export.
    Bag(bag::BagArgs),
    /// Make DDS Security keystores and enclaves (SROS2's layout).
    Security(security::SecurityArgs),
}

/// An error that carries the process's exit code (2: refused before
/// anything started; 1: failed; 128 + n: stopped by signal n).
#[derive(Debug)]
pub struct Exit {
    pub code: i32,
    pub message: String,
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// A refusal before start (exit code 2).
pub fn refuse(message: impl Into<String>) -> anyhow::Error {
    Exit {
        code: 2,
        message: message.into(),
    }
    .into()
}

/// Node processes log through `tracing` to stderr (their log file) and,
/// on ros2, to `/rosout`; `RUST_LOG` selects the level (default `info`).
pub fn init_logging() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_target(false)
                .without_time(),
        )
        .with(empower::nodes::rosout::RosoutLayer)
        .try_init();
    // The DDS stack's log too: to stderr (the node's log file under a
    // launcher), never to /rosout (that would publish from inside DDS).
    empower::nodes::dds_log::install(|line| eprintln!("{line}"));
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Map(a) => map::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Launch(a) => launch::run(a),
        Command::Run(a) => run::run(a),
        Command::Bag(a) => bag::run(a),
        Command::Security(a) => security::run(a),
    }
}
