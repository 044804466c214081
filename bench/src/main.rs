//! `acrnav-bench`: the project's benchmarks, apart from the user commands of `acrnav`. They
//! measure speed and memory and assert nothing; each writes its report under `results/`.
//!
//! # Layout
//! - `main.rs`: argument parsing and dispatch (thin).
//! - `sim.rs`: `acrnav-bench sim`, simulator steps/s (one env, the LiDAR alone, a `VecEnv`).
//! - `learner.rs`: `acrnav-bench learner`, learner updates/s; with `--python` against PyTorch
//!   (`bench/python/`), side by side in one run.
//! - `load.rs`: `acrnav-bench load`, the real replay-server under concurrent gRPC inserters and
//!   the real learner sampling, started through `acrnav_ops::children`.

mod learner;
mod load;
mod sim;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// acrnav benchmarks: simulator, learner and replay-server throughput, reports under results/.
#[derive(Debug, Parser)]
#[command(name = "acrnav-bench", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Benchmarks the simulator and writes a Markdown report.
    Sim(sim::BenchArgs),
    /// Benchmarks learner updates/s, with `--python` against PyTorch side by side in one run, and
    /// writes a Markdown report (raw measurements beside it as .json).
    Learner(learner::LearnerBenchArgs),
    /// Benchmarks the replay-server under N concurrent gRPC inserters and the learner sampling:
    /// throughput, insert latency, resident memory over time -> `results/load-bench.md`.
    Load(load::LoadBenchArgs),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Sim(args) => sim::run(&args),
        Command::Learner(args) => learner::run_learner(&args),
        Command::Load(args) => load::run(&args),
    }
}
