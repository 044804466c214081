//! `acrnav`: the project's user commands.
//!
//! # Layout
//! - `main.rs`: argument parsing and dispatch (thin).
//! - `episodes.rs`: run episodes of a scenario with a built-in policy; PNG + JSON lines.
//! - `render.rs`: PNG rendering of arena, obstacles, trajectories and LiDAR rays.
//! - `train.rs`: training runs with progress, Ctrl-C and learning curves.
//! - `eval.rs`: evaluation on the test environments and the paper's tables.
//! - `run.rs`: the distributed run (launches and supervises replay-server, learner, actor-workers).
//! - `status.rs`: `acrnav status` (live view of a running run) and `acrnav certs` (TLS files).
//!
//! The benchmarks are a binary of their own, `acrnav-bench` (`bench/`); child processes are
//! `acrnav_ops::children`.

mod episodes;
mod eval;
mod render;
mod run;
mod status;
mod supervise;
mod train;

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};

/// Mapless robot navigation with deep RL: simulator, training and evaluation tools.
#[derive(Debug, Parser)]
#[command(name = "acrnav", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// A built-in reference policy.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyKind {
    /// Uniformly random (v, omega).
    Random,
    /// Reactive follow-the-gap toward the goal.
    GoalSeeker,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Renders an episode of env3 with the goal seeker: PNG + JSON lines under --out.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
        /// Random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Runs episodes of a scenario with a built-in policy; writes steps.jsonl, episodes.jsonl and a PNG.
    Episodes(episodes::EpisodesArgs),
    /// Prints the LiDAR ranges at a pose as JSON.
    Lidar {
        /// Built-in scenario name (train, env1, env2, env3) or a TOML file.
        #[arg(long, default_value = "env3")]
        scenario: String,
        /// Pose as x,y,yaw (metres, metres, radians).
        #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
        pose: acrnav_sim::Pose,
        /// Time in s at which path-following cylinders are placed (from their configured phase).
        #[arg(long, default_value_t = 0.0)]
        time: f32,
        /// Simulator config TOML (robot, lidar, episode, reward); defaults otherwise.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also write a PNG of the rays here.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Lists the built-in scenarios.
    Scenarios,
    /// Validates a scenario file (and optionally a simulator config) and prints it as JSON.
    Validate {
        /// Scenario name or TOML file.
        scenario: String,
        /// Simulator config TOML.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Prints the default simulator config as TOML (a starting point for --config).
    DefaultConfig,
    /// Trains a policy (ACR-TD3, TD3, DDPG or SAC) in one process.
    Train(train::TrainArgs),
    /// The distributed training run on this machine: replay-server, learner and N actor-workers as
    /// separate processes (iceoryx2 by default), one progress display, one run directory, then eval.
    Run(run::RunArgs),
    /// Live terminal view of a running distributed run (replay, learner, actors); `--once` for scripts.
    Status(status::StatusArgs),
    /// Writes a private CA and a server certificate for `--tls-*` (or a Kubernetes TLS Secret).
    Certs(status::CertsArgs),
    /// Evaluates a policy file on a fixed evaluation set per scenario (500 episodes by default).
    Eval(eval::EvalArgs),
    /// Builds paper Tables 2 and 3, the validation or the ablation table from `eval` outputs (seeds aggregated).
    Report(eval::ReportArgs),
    /// Renders the learning curves of a run directory to curves.png.
    Curves {
        /// Run directory (holds metrics.jsonl).
        run: PathBuf,
    },
}

fn parse_pose(s: &str) -> Result<acrnav_sim::Pose, String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y, yaw] = parts.as_slice() else {
        return Err(format!("expected x,y,yaw, got `{s}`"));
    };
    let num = |v: &str, what: &str| {
        v.trim()
            .parse::<f32>()
            .map_err(|e| format!("{what} `{v}`: {e}"))
    };
    Ok(acrnav_sim::Pose {
        x: num(x, "x")?,
        y: num(y, "y")?,
        yaw: num(yaw, "yaw")?,
    })
}

/// Loads the simulator config from a file, or the defaults.
pub fn load_config(path: Option<&PathBuf>) -> Result<acrnav_sim::EnvConfig> {
    match path {
        Some(p) => acrnav_sim::EnvConfig::from_file(p).context("loading the simulator config"),
        None => Ok(acrnav_sim::EnvConfig::default()),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo { out, seed } => episodes::run(&episodes::EpisodesArgs::demo(out, seed)),
        Command::Episodes(args) => episodes::run(&args),
        Command::Lidar {
            scenario,
            pose,
            time,
            config,
            png,
        } => episodes::lidar(&scenario, pose, time, config.as_ref(), png.as_deref()),
        Command::Scenarios => {
            for name in acrnav_sim::BUILTIN_SCENARIOS {
                let s = acrnav_sim::Scenario::builtin(name)?;
                println!("{name:6} {}", s.description);
            }
            Ok(())
        }
        Command::Validate { scenario, config } => {
            let s = acrnav_sim::Scenario::load(&scenario).context("loading the scenario")?;
            let c = std::sync::Arc::new(load_config(config.as_ref())?);
            // Creating an environment runs the checks that need both (start clearance, free goal space).
            acrnav_sim::NavEnv::new(std::sync::Arc::new(s.clone()), c, 0)
                .context("checking the scenario against the config")?;
            println!("{}", serde_json::to_string_pretty(&s)?);
            Ok(())
        }
        Command::DefaultConfig => {
            print!(
                "{}",
                toml::to_string_pretty(&acrnav_sim::EnvConfig::default())?
            );
            Ok(())
        }
        Command::Train(args) => match train::run(&args)? {
            train::Ended::Finished => Ok(()),
            train::Ended::Interrupted => std::process::exit(train::INTERRUPTED_EXIT),
        },
        Command::Run(args) => run::run(&args),
        Command::Status(args) => status::run(&args),
        Command::Certs(args) => status::certs(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Report(args) => eval::report(&args),
        Command::Curves { run } => train::plot_curves(
            &run.join("metrics.jsonl"),
            &run.join("curves.png"),
            &run.display().to_string(),
        ),
    }
}
