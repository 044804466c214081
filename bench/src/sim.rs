//! `acrnav-bench sim`: simulator throughput, written as Markdown.
//!
//! Measures (1) one `NavEnv` on one thread stepping a scenario with precomputed random actions
//! (policy cost excluded, resets included), (2) the LiDAR scan alone, (3) a `VecEnv` of N
//! environments stepped serially and on the rayon pool.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use acrnav_sim::{Action, EnvConfig, NavEnv, Scenario, VecEnv};
use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};

/// Arguments of `acrnav-bench sim`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Scenarios to measure.
    #[arg(long, value_delimiter = ',', default_value = "env3,env1,train")]
    pub scenarios: Vec<String>,
    /// LiDAR beam counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "360")]
    pub beams: Vec<usize>,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Environments in the vectorized measurement.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Markdown report path.
    #[arg(long, default_value = "results/sim-bench.md")]
    pub out: PathBuf,
}

fn actions(n: usize, seed: u64) -> Vec<Action> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| Action {
            v: rng.random_range(0.0..0.5),
            omega: rng.random_range(-2.0..2.0),
        })
        .collect()
}

/// CPU time of the calling thread in ns (`/proc/thread-self/schedstat`), so that rates per core
/// stay meaningful on a loaded machine.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Runs `body` for `seconds` of wall time; returns the count, the wall time and the calling
/// thread's CPU time.
fn time_loop(seconds: f64, mut body: impl FnMut() -> u64) -> (u64, Duration, Option<Duration>) {
    let cpu0 = thread_cpu_ns();
    let start = Instant::now();
    let mut count = 0;
    while start.elapsed().as_secs_f64() < seconds {
        count += body();
    }
    let cpu = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => Some(Duration::from_nanos(b - a)),
        _ => None,
    };
    (count, start.elapsed(), cpu)
}

fn single(
    scenario: &Arc<Scenario>,
    config: &Arc<EnvConfig>,
    seconds: f64,
) -> Result<(f64, f64, f64)> {
    let mut env = NavEnv::new(scenario.clone(), config.clone(), 1)?;
    let acts = actions(4096, 2);
    let mut obs = vec![0.0; env.obs_dim()];
    let mut i = 0;
    let mut episodes = 0u64;
    let (steps, elapsed, cpu) = time_loop(seconds, || {
        for _ in 0..256 {
            let s = env.step(acts[i % acts.len()]).expect("valid action");
            env.observe(&mut obs);
            i += 1;
            if s.terminated || s.truncated {
                episodes += 1;
                env.reset().expect("reset");
            }
        }
        256
    });
    let per_cpu = cpu.map_or(f64::NAN, |c| steps as f64 / c.as_secs_f64());
    Ok((
        steps as f64 / elapsed.as_secs_f64(),
        per_cpu,
        episodes as f64 / elapsed.as_secs_f64(),
    ))
}

fn scan_only(scenario: &Arc<Scenario>, config: &Arc<EnvConfig>, seconds: f64) -> Result<f64> {
    let env = NavEnv::new(scenario.clone(), config.clone(), 1)?;
    let lidar = env.lidar().clone();
    let shapes = env.shapes().to_vec();
    let mut ranges = vec![0.0; config.lidar.beams];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let a = scenario.arena;
    let poses: Vec<_> = (0..1024)
        .map(|_| {
            let p = nalgebra::Point2::new(
                rng.random_range(-a.half_width + 0.3..a.half_width - 0.3),
                rng.random_range(-a.half_height + 0.3..a.half_height - 0.3),
            );
            (
                p,
                rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
            )
        })
        .collect();
    let mut i = 0;
    let (scans, _, cpu) = time_loop(seconds, || {
        for _ in 0..256 {
            let (p, yaw) = poses[i % poses.len()];
            lidar.scan_exact(&a, &shapes, p, yaw, &mut ranges);
            i += 1;
        }
        256
    });
    Ok(cpu.map_or(f64::NAN, |c| scans as f64 / c.as_secs_f64()))
}

fn vectorized(
    scenario: &Arc<Scenario>,
    config: &Arc<EnvConfig>,
    n: usize,
    parallel: bool,
    seconds: f64,
) -> Result<f64> {
    let mut venv = VecEnv::new(scenario.clone(), config.clone(), n, 4, parallel)?;
    let acts: Vec<f32> = actions(n * 64, 5)
        .iter()
        .flat_map(|a| [a.v, a.omega])
        .collect();
    let mut k = 0;
    let (steps, elapsed, _) = time_loop(seconds, || {
        for _ in 0..8 {
            let off = (k % 64) * 2 * n;
            venv.step(&acts[off..off + 2 * n]).expect("valid actions");
            k += 1;
        }
        (8 * n) as u64
    });
    Ok(steps as f64 / elapsed.as_secs_f64())
}

/// The CPU's model name from `/proc/cpuinfo`.
pub(crate) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Runs the benchmark and writes the report.
pub fn run(args: &BenchArgs) -> Result<()> {
    let threads = rayon::current_num_threads();
    let mut md = String::new();
    writeln!(md, "# Simulator benchmark\n")?;
    writeln!(
        md,
        "Command: `cargo run --release -p acrnav-bench -- sim --scenarios {} --beams {} --seconds {} --envs {}`\n",
        args.scenarios.join(","),
        args.beams
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(","),
        args.seconds,
        args.envs
    )?;
    writeln!(
        md,
        "Machine: {} ({} rayon threads). Release build, default simulator config except the beam count.\n",
        cpu_model(),
        threads
    )?;
    writeln!(
        md,
        "A step is one 0.1 s control step: moving obstacles, sub-stepped kinematics and collision checks, a full LiDAR scan, the reward and the observation; resets are included. Actions are precomputed uniform random commands, so no policy cost is counted.\n"
    )?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    writeln!(
        md,
        "Load average at the start: {}. Per-core rates divide by the benchmark thread's own CPU time (`/proc/thread-self/schedstat`), so other processes on the machine do not lower them; wall-clock rates do depend on them.\n",
        load.trim()
    )?;
    writeln!(
        md,
        "| scenario | beams | steps per CPU-second, 1 env | steps/s wall, 1 env | episodes/s wall | LiDAR scans per CPU-second | VecEnv x{n} serial, steps/s wall | VecEnv x{n} on {threads} threads, steps/s wall |",
        n = args.envs
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    for name in &args.scenarios {
        let scenario = Arc::new(Scenario::load(name).with_context(|| format!("scenario {name}"))?);
        for &beams in &args.beams {
            let mut cfg = EnvConfig::default();
            cfg.lidar.beams = beams;
            cfg.lidar.sectors = cfg.lidar.sectors.min(beams);
            let cfg = Arc::new(cfg);
            let (sps, per_cpu, eps) = single(&scenario, &cfg, args.seconds)?;
            let scans = scan_only(&scenario, &cfg, args.seconds)?;
            let serial = vectorized(&scenario, &cfg, args.envs, false, args.seconds)?;
            let par = vectorized(&scenario, &cfg, args.envs, true, args.seconds)?;
            let row = format!(
                "| {name} | {beams} | {per_cpu:.0} | {sps:.0} | {eps:.1} | {scans:.0} | {serial:.0} | {par:.0} |"
            );
            println!("{row}");
            writeln!(md, "{row}")?;
        }
    }
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&args.out, &md).with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
