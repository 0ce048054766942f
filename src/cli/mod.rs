//! Command-line interface (SPEC §2.2).

mod bag;
mod bench;
mod bench_middleware;
mod experiment;
mod launch;
mod map;
mod progress;
mod run;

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
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Map(a) => map::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Launch(a) => launch::run(a),
        Command::Run(a) => run::run(a),
        Command::Bag(a) => bag::run(a),
    }
}
