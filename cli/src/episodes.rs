//! Running episodes with a built-in policy, and LiDAR probes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use acrnav_sim::policy::{GoalSeeker, Policy, RandomPolicy};
use acrnav_sim::{NavEnv, Outcome, Pose, Scenario, Shape};
use anyhow::{Context, Result};
use serde::Serialize;

use crate::PolicyKind;
use crate::render::{Scan, Trajectory, render_png};

/// Arguments of `acrnav episodes`.
#[derive(Debug, clap::Args)]
pub struct EpisodesArgs {
    /// Built-in scenario name (train, env1, env2, env3) or a TOML file.
    #[arg(long, default_value = "env3")]
    pub scenario: String,
    /// Which built-in policy drives the robot.
    #[arg(long, value_enum, default_value_t = PolicyKind::GoalSeeker)]
    pub policy: PolicyKind,
    /// Number of episodes.
    #[arg(long, default_value_t = 1)]
    pub episodes: u32,
    /// Random seed (environment and random policy).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder for steps.jsonl, episodes.jsonl and episodes.png.
    #[arg(long, default_value = "runs/episodes")]
    pub out: PathBuf,
    /// Simulator config TOML (robot, lidar, episode, reward); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Leave the full LiDAR ranges out of steps.jsonl (keeps the 40-sector observation).
    #[arg(long)]
    pub no_ranges: bool,
}

impl EpisodesArgs {
    /// The demo: one goal-seeker episode of env3.
    pub fn demo(out: PathBuf, seed: u64) -> Self {
        Self {
            scenario: "env3".into(),
            policy: PolicyKind::GoalSeeker,
            episodes: 3,
            seed,
            out,
            config: None,
            no_ranges: false,
        }
    }
}

#[derive(Serialize)]
struct StepLine<'a> {
    info: &'a acrnav_sim::StepInfo,
    observation: &'a [f32],
    #[serde(skip_serializing_if = "Option::is_none")]
    ranges: Option<&'a [f32]>,
}

#[derive(Serialize)]
struct EpisodeLine {
    episode: u64,
    outcome: Outcome,
    steps: u32,
    time: f32,
    path_length: f32,
    episode_return: f32,
    goal: [f32; 2],
}

/// Runs the episodes, prints one line per episode, writes the files.
pub fn run(args: &EpisodesArgs) -> Result<()> {
    let scenario = Arc::new(Scenario::load(&args.scenario).context("loading the scenario")?);
    let config = Arc::new(crate::load_config(args.config.as_ref())?);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut env = NavEnv::new(scenario.clone(), config.clone(), args.seed)
        .context("creating the environment")?;
    let mut policy: Box<dyn Policy> = match args.policy {
        PolicyKind::Random => Box::new(RandomPolicy::new(args.seed)),
        PolicyKind::GoalSeeker => Box::new(GoalSeeker::default()),
    };
    let steps_path = args.out.join("steps.jsonl");
    let mut steps_out = BufWriter::new(
        File::create(&steps_path).with_context(|| format!("creating {}", steps_path.display()))?,
    );
    let episodes_path = args.out.join("episodes.jsonl");
    let mut episodes_out = BufWriter::new(
        File::create(&episodes_path)
            .with_context(|| format!("creating {}", episodes_path.display()))?,
    );

    let mut trajectories = Vec::new();
    let mut last_scan = None;
    let mut last_movers: Vec<Shape> = Vec::new();
    let mut obs = vec![0.0; env.obs_dim()];
    let mut counts = [0u32; 3];
    for ep in 0..args.episodes {
        if ep > 0 {
            env.reset().context("resetting")?;
        }
        let write_line =
            |env: &NavEnv, obs: &mut Vec<f32>, out: &mut BufWriter<File>| -> Result<()> {
                env.observe(obs);
                let line = StepLine {
                    info: env.info(),
                    observation: obs,
                    ranges: (!args.no_ranges).then(|| env.ranges()),
                };
                serde_json::to_writer(&mut *out, &line)?;
                out.write_all(b"\n")?;
                Ok(())
            };
        write_line(&env, &mut obs, &mut steps_out)?;
        let mut points = vec![(env.pose().x, env.pose().y)];
        let (mut ret, mut length) = (0.0f32, 0.0f32);
        let outcome = loop {
            let action = policy.act(&env);
            let before = env.pose();
            let step = env.step(action)?;
            ret += step.reward;
            let after = env.pose();
            length += (after.x - before.x).hypot(after.y - before.y);
            points.push((after.x, after.y));
            write_line(&env, &mut obs, &mut steps_out)?;
            if step.terminated || step.truncated {
                break step.info.outcome;
            }
        };
        let info = env.info();
        let line = EpisodeLine {
            episode: info.episode,
            outcome,
            steps: info.step,
            time: info.time,
            path_length: length,
            episode_return: ret,
            goal: info.goal,
        };
        serde_json::to_writer(&mut episodes_out, &line)?;
        episodes_out.write_all(b"\n")?;
        println!(
            "episode {:3}: {:9} after {:3} steps ({:5.1} s), path {:5.2} m, return {:9.1}",
            line.episode,
            format!("{:?}", outcome).to_lowercase(),
            line.steps,
            line.time,
            line.path_length,
            line.episode_return
        );
        counts[match outcome {
            Outcome::Success => 0,
            Outcome::Collision => 1,
            _ => 2,
        }] += 1;
        trajectories.push(Trajectory {
            points,
            goal: (info.goal[0], info.goal[1]),
            outcome,
        });
        last_scan = Some(Scan {
            pose: env.pose(),
            ranges: env.ranges().to_vec(),
            range_max: config.lidar.range_max,
        });
        last_movers = env.shapes()[scenario.statics.len()..].to_vec();
    }
    steps_out.flush()?;
    episodes_out.flush()?;
    let png = args.out.join("episodes.png");
    let title = format!(
        "{} | {:?} | {} episodes: {} success, {} collision, {} timeout",
        scenario.name, args.policy, args.episodes, counts[0], counts[1], counts[2]
    );
    render_png(
        &png,
        &scenario,
        &last_movers,
        &trajectories,
        last_scan.as_ref(),
        &title,
    )?;
    println!(
        "wrote {}, {} and {}",
        png.display(),
        steps_path.display(),
        episodes_path.display()
    );
    Ok(())
}

#[derive(Serialize)]
struct LidarOut<'a> {
    scenario: &'a str,
    pose: Pose,
    time: f32,
    beams: usize,
    range_min: f32,
    range_max: f32,
    /// Angle of each beam relative to the heading, radians.
    angle_increment: f32,
    ranges: &'a [f32],
    sectors: Vec<f32>,
}

/// `acrnav lidar`.
pub fn lidar(
    scenario: &str,
    pose: Pose,
    time: f32,
    config: Option<&PathBuf>,
    png: Option<&Path>,
) -> Result<()> {
    let scenario = Scenario::load(scenario).context("loading the scenario")?;
    let config = crate::load_config(config)?;
    if !scenario.arena.contains_disk(pose.position(), 0.0) {
        anyhow::bail!(
            "pose ({}, {}) lies outside the arena of `{}`",
            pose.x,
            pose.y,
            scenario.name
        );
    }
    let ranges = NavEnv::probe(&scenario, &config, pose, time);
    let lidar = acrnav_sim::lidar::Lidar::new(&config.lidar);
    let mut sectors = vec![0.0; config.lidar.sectors];
    lidar.sectors(&ranges, &mut sectors);
    let out = LidarOut {
        scenario: &scenario.name,
        pose,
        time,
        beams: ranges.len(),
        range_min: config.lidar.range_min,
        range_max: config.lidar.range_max,
        angle_increment: std::f32::consts::TAU / ranges.len() as f32,
        ranges: &ranges,
        sectors,
    };
    println!("{}", serde_json::to_string(&out)?);
    if let Some(png) = png {
        let movers = NavEnv::movers_at(&scenario, time);
        let scan = Scan {
            pose,
            ranges: ranges.clone(),
            range_max: config.lidar.range_max,
        };
        render_png(
            png,
            &scenario,
            &movers,
            &[],
            Some(&scan),
            &format!("{} LiDAR at t = {time} s", scenario.name),
        )?;
    }
    Ok(())
}
