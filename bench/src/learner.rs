//! `acrnav-bench learner`: learner updates per second, ours and PyTorch's, side by side in one run.
//!
//! One update is a uniform sample of a batch from a 100,000-transition replay of random
//! transitions and one critic step; every `policy_delay`-th update also the actor step (with the
//! ACR terms for ACR-TD3) and the soft target updates. Shapes and hyperparameters come from a training config
//! (`--config`, else the defaults), and the PyTorch side (`bench/python/td3_update_bench.py`, a
//! child process) is handed the same values, so both compute the same update: twin critics, the
//! same ACR terms in the same form (predictive eq. 5 included), Adam with PyTorch's defaults.
//!
//! Each round measures per algorithm our update in this process at every `--precisions` setting
//! of `agent.matmul`, then, with `--python`, PyTorch in every `--python-modes` mode, one after the
//! other; medians and ranges over the rounds are
//! reported, with the load average before each measurement, thread counts and library versions.
//!
//! With `--checkpoint` (a run's `learner/` folder) every measurement of ours starts from that
//! trained state instead of a fresh agent, and with `--replay` (a run's `replay/replay.bin`) the
//! batches come from that run's data: a trained state carries what a fresh one lacks, such as
//! subnormal Adam moments, and `--flush-denormal false,true` measures `agent.flush_denormal`
//! against it side by side, each measurement reporting the state's subnormal share.
//!
//! Layout: [`LearnerBenchArgs`] (flags), [`run_learner`] (rounds, report), `rust_replay` and
//! `start_agent` (what ours starts from), `measure_rust`, `measure_python` (one measurement
//! each), `report` (Markdown).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use acrnav_learner::config::{MatmulPrecision, ObstacleForm};
use acrnav_learner::fpenv;
use acrnav_learner::train::TrainConfig;
use acrnav_learner::{Agent, Algo, TensorBatch};
use acrnav_sim::ACT_DIM;
use anyhow::{Context, Result, bail, ensure};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::sim::cpu_model;

/// Transitions in the benchmark's replay (both sides).
const REPLAY_SIZE: usize = 100_000;
/// Untimed updates before each measurement (both sides).
const WARMUP_UPDATES: usize = 50;

/// A mode of the PyTorch side (`--mode` of the script).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PyMode {
    /// fp32 eager, CleanRL-style: what most users run.
    Eager,
    /// Forward passes under `torch.autocast("cpu", bfloat16)`, fp32 weights and Adam state.
    Bf16,
    /// `torch.compile` of the actor and the critics (inductor, C++ codegen).
    Compile,
}

impl PyMode {
    fn name(self) -> &'static str {
        match self {
            PyMode::Eager => "eager",
            PyMode::Bf16 => "bf16",
            PyMode::Compile => "compile",
        }
    }
}

/// Arguments of `acrnav-bench learner`.
#[derive(Debug, clap::Args)]
pub struct LearnerBenchArgs {
    /// Algorithms to measure (TD3-family; the PyTorch side has no SAC). Default acr-td3,td3;
    /// with `--checkpoint`, the checkpoint's algorithm (the flag is then refused).
    #[arg(long, value_delimiter = ',')]
    pub algos: Option<Vec<Algo>>,
    /// Start every measurement of our update from this learner checkpoint (a run's
    /// `learner/` folder: weights and Adam moments, as training left them) instead of a fresh
    /// agent; `--config` should be that run's `config.toml` (its shapes are checked).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Sample the batches from this replay checkpoint (a run's `replay/replay.bin`) instead of
    /// random transitions.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Settings of `agent.flush_denormal` to measure for our update, each in every round.
    #[arg(long, value_delimiter = ',', default_value = "false")]
    pub flush_denormal: Vec<bool>,
    /// Training config whose [agent] and [env] set shapes and hyperparameters (default: defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds per measurement (after 50 warm-up updates).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Rounds; each measures every implementation once, one after the other.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// libtorch intra-op threads, both sides (training runs use 1).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Precisions of our update's matrix products to measure (`agent.matmul`), each in every
    /// round; the config's own setting is overridden.
    #[arg(long, value_delimiter = ',', default_value = "f32,bf16")]
    pub precisions: Vec<MatmulPrecision>,
    /// Also measure PyTorch (bench/python/td3_update_bench.py as a child process) in each round.
    #[arg(long)]
    pub python: bool,
    /// PyTorch modes to measure.
    #[arg(long, value_delimiter = ',', default_value = "eager,bf16,compile")]
    pub python_modes: Vec<PyMode>,
    /// Python interpreter.
    #[arg(long, default_value = "python3")]
    pub python_exe: String,
    /// The PyTorch side's script.
    #[arg(long, default_value = "bench/python/td3_update_bench.py")]
    pub python_script: PathBuf,
    /// PYTHONPATH for the child: the torch wheel and its dependencies as bench/python/setup.sh
    /// lays them out.
    #[arg(
        long,
        default_value = ".deps/torch-2.13.0:.deps/pydeps:.deps/torch-cuda-libs"
    )]
    pub python_path: String,
    /// Markdown report path; the raw measurements go beside it as .json.
    #[arg(long, default_value = "results/learner-bench.md")]
    pub out: PathBuf,
}

fn display_name<S: serde::Serializer>(a: &Algo, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(a.display())
}

/// One measurement.
#[derive(Debug, Clone, Serialize)]
struct Measurement {
    round: usize,
    implementation: String,
    /// Written as the paper prints it (`ACR-TD3`), as the committed reports have it.
    #[serde(serialize_with = "display_name")]
    algo: Algo,
    updates_per_s: f64,
    updates: u64,
    /// Ours only: the part of an update spent sampling the batch and making its tensors (what a
    /// prefetching sampler thread could overlap with the update), ms.
    sample_ms: Option<f64>,
    /// Ours only: the share of the agent's state (weights, targets, Adam moments) that is
    /// subnormal, at the measurement's start and end.
    subnormal_share: Option<[f64; 2]>,
    threads: i64,
    loadavg_before: Option<[f64; 3]>,
}

fn loadavg() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// The libtorch version this binary was built against (`build-version` of scripts/setup.sh's
/// LIBTORCH layout), if known.
fn libtorch_version() -> String {
    option_env!("LIBTORCH")
        .and_then(|dir| std::fs::read_to_string(Path::new(dir).join("build-version")).ok())
        .map_or_else(|| "unknown".to_owned(), |s| s.trim().to_owned())
}

/// What one measurement of our update found.
struct RustRate {
    updates_per_s: f64,
    updates: u64,
    /// Mean time per update in `sample_into` and `TensorBatch::from_slices`, ms.
    sample_ms: f64,
    /// [`Agent::subnormal_share`] before the first update and after the last.
    subnormal_share: [f64; 2],
}

/// The replay our update samples from: random transitions, or a run's replay checkpoint.
fn rust_replay(args: &LearnerBenchArgs, d: usize) -> Result<acrnav_replay::ReplayBuffer> {
    let Some(path) = &args.replay else {
        return random_replay(d);
    };
    let replay = acrnav_replay::ReplayBuffer::load(path)
        .with_context(|| format!("loading the replay checkpoint {}", path.display()))?;
    ensure!(
        replay.obs_dim() == d && replay.act_dim() == ACT_DIM,
        "{} holds {}-dimensional observations and {}-dimensional actions; the config's are {d} and {ACT_DIM}",
        path.display(),
        replay.obs_dim(),
        replay.act_dim()
    );
    ensure!(
        !replay.is_empty(),
        "{} holds no transitions",
        path.display()
    );
    Ok(replay)
}

/// [`REPLAY_SIZE`] random transitions (seed 0).
fn random_replay(d: usize) -> Result<acrnav_replay::ReplayBuffer> {
    let a = ACT_DIM;
    let mut replay = acrnav_replay::ReplayBuffer::new(REPLAY_SIZE, d, a)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let n = REPLAY_SIZE;
    let obs: Vec<f32> = (0..n * d).map(|_| rng.random_range(0.0..1.0)).collect();
    let next: Vec<f32> = (0..n * d).map(|_| rng.random_range(0.0..1.0)).collect();
    let acts: Vec<f32> = (0..n * a).map(|_| rng.random_range(-1.0..1.0)).collect();
    let rews: Vec<f32> = (0..n).map(|_| rng.random_range(-20.0..5.0)).collect();
    let term: Vec<bool> = (0..n).map(|_| rng.random_bool(0.01)).collect();
    let trunc = vec![false; n];
    replay.push_batch(acrnav_replay::TransitionsRef {
        obs: &obs,
        actions: &acts,
        rewards: &rews,
        next_obs: &next,
        terminated: &term,
        truncated: &trunc,
    })?;
    Ok(replay)
}

/// The agent a measurement starts from: `cfg`'s fresh agent, or the checkpoint's state run at
/// `cfg`'s `matmul` and `flush_denormal`.
fn start_agent(cfg: &TrainConfig, checkpoint: Option<&Path>) -> Result<Agent> {
    let Some(dir) = checkpoint else {
        return Ok(Agent::new(cfg.algo, cfg.agent.clone(), cfg.layout(), 0)?);
    };
    let agent = Agent::load_with(dir, |c| {
        c.matmul = cfg.agent.matmul;
        c.flush_denormal = cfg.agent.flush_denormal;
    })
    .with_context(|| format!("loading the learner checkpoint {}", dir.display()))?;
    Ok(agent)
}

/// Our update: `seconds` of updates on batches from `replay` (the same batches every
/// measurement: the sampler's seed is 0), starting from [`start_agent`].
fn measure_rust(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    replay: &acrnav_replay::ReplayBuffer,
    seconds: f64,
) -> Result<RustRate> {
    let mut agent = start_agent(cfg, checkpoint)?;
    let d = cfg.layout().obs_dim();
    let a = ACT_DIM;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut batch = acrnav_replay::Batch::new(cfg.agent.batch_size, d, a);
    // One update; returns the time spent sampling.
    let mut one = |agent: &mut Agent| -> Result<std::time::Duration> {
        let t0 = Instant::now();
        replay.sample_into(&mut batch, &mut rng)?;
        let tb = TensorBatch::from_slices(
            &batch.obs,
            &batch.actions,
            &batch.rewards,
            &batch.next_obs,
            &batch.terminated,
            d,
        )?;
        let sampled = t0.elapsed();
        agent.update(&tb);
        Ok(sampled)
    };
    let share_start = agent.subnormal_share();
    for _ in 0..WARMUP_UPDATES {
        one(&mut agent)?;
    }
    let mut sampling = std::time::Duration::ZERO;
    let start = Instant::now();
    let mut count = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        for _ in 0..10 {
            sampling += one(&mut agent)?;
        }
        count += 10;
    }
    let elapsed = start.elapsed().as_secs_f64();
    Ok(RustRate {
        updates_per_s: count as f64 / elapsed,
        updates: count,
        sample_ms: sampling.as_secs_f64() * 1000.0 / count.max(1) as f64,
        subnormal_share: [share_start, agent.subnormal_share()],
    })
}

/// The ceiling the update's matrix products could reach here: `seconds` of libtorch matrix
/// products of the update's largest shape (batch x hidden times hidden x hidden), GFLOP/s.
fn measure_matmul(cfg: &TrainConfig, seconds: f64) -> f64 {
    let b = cfg.agent.batch_size as i64;
    let h = cfg.agent.hidden.iter().copied().max().unwrap_or(256);
    let x = tch::Tensor::randn([b, h], (tch::Kind::Float, tch::Device::Cpu));
    let w = tch::Tensor::randn([h, h], (tch::Kind::Float, tch::Device::Cpu));
    let mut out = x.mm(&w);
    for _ in 0..20 {
        out = x.mm(&w);
    }
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        for _ in 0..50 {
            out = x.mm(&w);
        }
        n += 50;
    }
    debug_assert!(out.size() == [b, h]);
    2.0 * (b * h * h) as f64 * n as f64 / start.elapsed().as_secs_f64() / 1e9
}

/// Eq. 5's form as the script's `--acr-form` and the report name it.
fn form_name(form: ObstacleForm) -> &'static str {
    match form {
        ObstacleForm::Literal => "literal",
        ObstacleForm::Predictive => "predictive",
    }
}

/// The PyTorch script's arguments for the same update as ours under `cfg`.
fn python_args(cfg: &TrainConfig, args: &LearnerBenchArgs, mode: PyMode) -> Result<Vec<String>> {
    let ag = &cfg.agent;
    let [h1, h2] = ag.hidden[..] else {
        bail!(
            "the PyTorch side has two hidden layers; agent.hidden is {:?}",
            ag.hidden
        );
    };
    ensure!(
        h1 == h2,
        "the PyTorch side has two hidden layers of one width; agent.hidden is {:?}",
        ag.hidden
    );
    ensure!(
        cfg.algo != Algo::Sac,
        "the PyTorch side measures TD3 and ACR-TD3, not {}",
        cfg.algo.display()
    );
    ensure!(
        ag.target_min_weight == 1.0,
        "the PyTorch side bootstraps from the critics' minimum (TD3's); agent.target_min_weight is {}",
        ag.target_min_weight
    );
    let layout = cfg.layout();
    let n = layout.sectors;
    let c = &ag.acr;
    let delay = cfg.algo.actor_every(ag.policy_delay);
    // (flag, value) pairs of the script; one place per setting.
    let mut flags: Vec<(&str, String)> = vec![
        ("--mode", mode.name().into()),
        ("--seconds", args.seconds.to_string()),
        ("--critic-seconds", "0".to_owned()),
        ("--warmup", WARMUP_UPDATES.to_string()),
        ("--threads", args.threads.max(1).to_string()),
        ("--obs-dim", layout.obs_dim().to_string()),
        ("--act-dim", ACT_DIM.to_string()),
        ("--hidden", h1.to_string()),
        ("--buffer-size", REPLAY_SIZE.to_string()),
        ("--batch-size", ag.batch_size.to_string()),
        ("--actor-lr", ag.actor_lr.to_string()),
        ("--critic-lr", ag.critic_lr.to_string()),
        ("--gamma", ag.gamma.to_string()),
        ("--reward-scale", ag.reward_scale.to_string()),
        ("--tau", ag.tau.to_string()),
        (
            "--policy-noise",
            if cfg.algo == Algo::Ddpg {
                0.0
            } else {
                ag.target_noise
            }
            .to_string(),
        ),
        ("--noise-clip", ag.target_noise_clip.to_string()),
        ("--policy-delay", delay.to_string()),
        ("--lidar-beams", n.to_string()),
        ("--lidar-range", layout.range_max.to_string()),
        ("--v-max", layout.v_max.to_string()),
        ("--w-max", layout.omega_max.to_string()),
        ("--prev-v-index", (n + 2).to_string()),
        ("--prev-w-index", (n + 3).to_string()),
        ("--dt", layout.dt.to_string()),
    ];
    if cfg.algo == Algo::AcrTd3 {
        flags.extend([
            ("--acr-smooth-coef", c.smooth_coef.to_string()),
            ("--acr-obstacle-coef", c.obstacle_coef.to_string()),
            ("--acr-boundary-coef", c.boundary_coef.to_string()),
            ("--acr-form", form_name(c.obstacle_form).into()),
            ("--safe-dist", c.obstacle_threshold.to_string()),
            ("--obstacle-gain", c.obstacle_near_coef.to_string()),
            ("--obstacle-decay", c.obstacle_far_decay.to_string()),
            ("--v-boundary", c.boundary_speed.to_string()),
        ]);
    }
    let mut v = vec![args.python_script.display().to_string()];
    if cfg.algo == Algo::AcrTd3 {
        v.push("--acr".into());
    }
    for (flag, value) in flags {
        v.extend([flag.to_owned(), value]);
    }
    Ok(v)
}

/// What the PyTorch side reported of one measurement.
struct PyResult {
    updates_per_s: f64,
    updates: u64,
    threads: i64,
    environment: serde_json::Value,
}

fn measure_python(cfg: &TrainConfig, args: &LearnerBenchArgs, mode: PyMode) -> Result<PyResult> {
    let json = std::env::temp_dir().join(format!(
        "acrnav-bench-learner-{}-{}.json",
        std::process::id(),
        mode.name()
    ));
    let mut argv = python_args(cfg, args, mode)?;
    argv.extend(["--json".into(), json.display().to_string()]);
    let out = Command::new(&args.python_exe)
        .args(&argv)
        .env("PYTHONPATH", &args.python_path)
        .env("OMP_NUM_THREADS", args.threads.max(1).to_string())
        .output()
        .with_context(|| format!("starting {} {}", args.python_exe, argv[0]))?;
    if !out.status.success() {
        bail!(
            "the PyTorch side ({} {}, mode {}) failed with {}: {}\n(set it up with `bash scripts/setup.sh && bash bench/python/setup.sh`)",
            args.python_exe,
            argv[0],
            mode.name(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text =
        std::fs::read_to_string(&json).with_context(|| format!("reading {}", json.display()))?;
    let _ = std::fs::remove_file(&json);
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", json.display()))?;
    let num = |p: &str| v.pointer(p).and_then(serde_json::Value::as_f64);
    Ok(PyResult {
        updates_per_s: num("/updates_per_s").context("no updates_per_s in the PyTorch result")?,
        updates: num("/full/updates").unwrap_or(f64::NAN) as u64,
        threads: num("/environment/threads").unwrap_or(f64::NAN) as i64,
        environment: v.pointer("/environment").cloned().unwrap_or_default(),
    })
}

fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    debug_assert!(n > 0, "median of nothing");
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    }
}

const RUST: &str = "Rust + tch (acrnav)";

/// Our implementation's name at precision `p`: [`RUST`] for fp32, as in earlier reports; `auto`
/// is named with what it resolved to on this CPU; `flush` appends [`fpenv::FLUSHED`].
fn rust_name(p: MatmulPrecision, flush: bool) -> String {
    let name = match p {
        MatmulPrecision::F32 => RUST.to_owned(),
        MatmulPrecision::Bf16 => format!("{RUST}, {}", p.name()),
        MatmulPrecision::Auto => format!("{RUST}, {} ({})", p.name(), p.resolved().name()),
    };
    if flush {
        return format!("{name}, {}", fpenv::FLUSHED);
    }
    name
}

fn py_name(mode: PyMode) -> String {
    format!("PyTorch Python, {}", mode.name())
}

/// Runs the rounds and writes the report.
pub fn run_learner(args: &LearnerBenchArgs) -> Result<()> {
    ensure!(args.rounds >= 1, "--rounds must be at least 1");
    ensure!(
        args.seconds > 0.0 && args.seconds.is_finite(),
        "--seconds must be positive"
    );
    if args.threads > 0 {
        tch::set_num_threads(args.threads);
    }
    let mut base = match &args.config {
        Some(p) => TrainConfig::load(p)?,
        None => TrainConfig::new(Algo::AcrTd3),
    };
    let algos = match (&args.checkpoint, &args.algos) {
        (Some(_), Some(_)) => bail!("--algos with --checkpoint: the checkpoint sets the algorithm"),
        (Some(dir), None) => {
            ensure!(
                !args.python,
                "--python with --checkpoint: the PyTorch side starts from a fresh agent"
            );
            let agent = Agent::load(dir)
                .with_context(|| format!("loading the learner checkpoint {}", dir.display()))?;
            ensure!(
                *agent.layout() == base.layout(),
                "the checkpoint {} was trained on another observation layout than {} gives; pass its run's config.toml",
                dir.display(),
                args.config
                    .as_ref()
                    .map_or("the default config".to_owned(), |p| p.display().to_string())
            );
            base.agent = agent.config().clone();
            vec![agent.algo()]
        }
        (None, Some(algos)) => algos.clone(),
        (None, None) => vec![Algo::AcrTd3, Algo::Td3],
    };
    let configs: Vec<TrainConfig> = algos
        .iter()
        .map(|&algo| TrainConfig {
            algo,
            ..base.clone()
        })
        .collect();
    let replay = rust_replay(args, base.layout().obs_dim())?;
    if args.python {
        for c in &configs {
            python_args(c, args, PyMode::Eager)?;
        }
    }
    let mut all = Vec::new();
    let mut py_env = serde_json::Value::Null;
    for round in 1..=args.rounds {
        for cfg in &configs {
            let algo = cfg.algo;
            for (&p, &flush) in args
                .precisions
                .iter()
                .flat_map(|p| args.flush_denormal.iter().map(move |f| (p, f)))
            {
                let mut at = cfg.clone();
                at.agent.matmul = p;
                at.agent.flush_denormal = flush;
                let name = rust_name(p, flush);
                let load = loadavg();
                let r = measure_rust(&at, args.checkpoint.as_deref(), &replay, args.seconds)?;
                println!(
                    "round {round} {name} {}: {:.1} updates/s, {:.3} ms/update sampling, state {:.2} -> {:.2} % subnormal",
                    algo.display(),
                    r.updates_per_s,
                    r.sample_ms,
                    100.0 * r.subnormal_share[0],
                    100.0 * r.subnormal_share[1]
                );
                all.push(Measurement {
                    round,
                    implementation: name,
                    algo,
                    updates_per_s: r.updates_per_s,
                    updates: r.updates,
                    sample_ms: Some(r.sample_ms),
                    subnormal_share: Some(r.subnormal_share),
                    threads: i64::from(tch::get_num_threads()),
                    loadavg_before: load,
                });
            }
            if !args.python {
                continue;
            }
            for &mode in &args.python_modes {
                let load = loadavg();
                let r = measure_python(cfg, args, mode)?;
                println!(
                    "round {round} {} {}: {:.1} updates/s",
                    py_name(mode),
                    algo.display(),
                    r.updates_per_s
                );
                py_env = r.environment;
                all.push(Measurement {
                    round,
                    implementation: py_name(mode),
                    algo,
                    updates_per_s: r.updates_per_s,
                    updates: r.updates,
                    sample_ms: None,
                    subnormal_share: None,
                    threads: r.threads,
                    loadavg_before: load,
                });
            }
        }
    }
    let matmul = measure_matmul(&base, args.seconds.min(5.0));
    println!("libtorch matrix products of the largest shape: {matmul:.1} GFLOP/s");
    let md = report(args, &base, &replay, &all, &py_env, matmul)?;
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&args.out, &md).with_context(|| format!("writing {}", args.out.display()))?;
    let json_path = args.out.with_extension("json");
    let json = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "cpu": cpu_model(),
        "libtorch": libtorch_version(),
        "python_environment": py_env,
        "matmul_gflops": matmul,
        "measurements": all,
    });
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    println!("wrote {} and {}", args.out.display(), json_path.display());
    Ok(())
}

/// Multiply-add work of one update of `algo`'s matrix products (2 FLOP per multiply-add), from
/// the shapes: a forward pass of a network is `F = sum over layers of 2 B in out`; its backward
/// pass costs about `2 F` (weights and inputs). With `m` critics (`Algo::critics`), per update:
/// the target actor (SAC: the actor) and the `m` target critics forward (`F_a + m F_c`), the
/// critics forward and backward (`3 m F_c`); every `Algo::actor_every` updates the actor forward
/// and backward (`3 F_a`) and the critics its loss reads forward and backward to their input
/// (`2 F_c` each: critic 1 for TD3, ACR-TD3 and DDPG, both for SAC). SAC's actor has twice the
/// outputs (mean and log-std). Element-wise work (the ACR terms, SAC's log-probabilities) is
/// not counted.
fn matmul_flops(cfg: &TrainConfig, algo: Algo) -> f64 {
    let b = cfg.agent.batch_size as f64;
    let net = |input: usize, out: usize| {
        let mut widths = vec![input as f64];
        widths.extend(cfg.agent.hidden.iter().map(|&h| h as f64));
        widths.push(out as f64);
        widths
            .windows(2)
            .map(|w| 2.0 * b * w[0] * w[1])
            .sum::<f64>()
    };
    let d = cfg.layout().obs_dim();
    let actor_out = if algo == Algo::Sac {
        2 * ACT_DIM
    } else {
        ACT_DIM
    };
    let (fa, fc) = (net(d, actor_out), net(d + ACT_DIM, 1));
    let m = algo.critics() as f64;
    let read = if algo == Algo::Sac { m } else { 1.0 };
    let every = algo.actor_every(cfg.agent.policy_delay).max(1) as f64;
    fa + 4.0 * m * fc + (3.0 * fa + 2.0 * read * fc) / every
}

/// The algorithms of a report's rows, in their order.
fn report_algos(all: &[Measurement]) -> Vec<Algo> {
    let mut out: Vec<Algo> = Vec::new();
    for m in all {
        if !out.contains(&m.algo) {
            out.push(m.algo);
        }
    }
    out
}

/// `MFLOP` per update of each algorithm in `algos`, as the report states it.
fn flops_line(cfg: &TrainConfig, algos: &[Algo]) -> String {
    algos
        .iter()
        .map(|&a| format!("{} {:.0}", a.display(), matmul_flops(cfg, a) / 1e6))
        .collect::<Vec<_>>()
        .join(", ")
}

fn report(
    args: &LearnerBenchArgs,
    cfg: &TrainConfig,
    replay: &acrnav_replay::ReplayBuffer,
    all: &[Measurement],
    py_env: &serde_json::Value,
    matmul_gflops: f64,
) -> Result<String> {
    let mut md = String::new();
    let layout = cfg.layout();
    writeln!(md, "# Learner benchmark\n")?;
    writeln!(
        md,
        "Command: `{}`\n",
        std::env::args().collect::<Vec<_>>().join(" ")
    )?;
    writeln!(
        md,
        "Machine: {}, {} CPUs. Rust: libtorch {} (tch), {} intra-op thread(s), release build. PyTorch: torch {} (Python {}), {} thread(s). Load average before each measurement in the .json beside this file.\n",
        cpu_model(),
        std::thread::available_parallelism().map_or(0, usize::from),
        libtorch_version(),
        tch::get_num_threads(),
        py_env
            .get("torch_version")
            .and_then(|v| v.as_str())
            .unwrap_or("-"),
        py_env.get("python").and_then(|v| v.as_str()).unwrap_or("-"),
        py_env
            .get("threads")
            .map_or("-".to_owned(), ToString::to_string),
    )?;
    let hidden = cfg
        .agent
        .hidden
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("-");
    let form = form_name(cfg.agent.acr.obstacle_form);
    let source = args
        .config
        .as_ref()
        .map_or("the defaults".to_owned(), |p| format!("`{}`", p.display()));
    let algos = report_algos(all);
    writeln!(
        md,
        "Update: batch {batch} from {source_replay}, {start}; one critic step (twin critics), every {delay} updates the actor step (ACR-TD3: eq. 3-6 with eq. 5 {form}) and soft target updates; actor {d}-{hidden}-2, critics ({d}+2)-{hidden}-1, Adam (PyTorch defaults). Shapes from {source}. {rounds} rounds of {secs} s per implementation and algorithm, one after the other in each round. {others}Matrix-multiply work per update, counted from the shapes, MFLOP: {mflop} (element-wise work not counted).\n",
        batch = cfg.agent.batch_size,
        source_replay = args.replay.as_ref().map_or_else(
            || format!("a {REPLAY_SIZE}-transition replay of random transitions"),
            |p| format!("the replay checkpoint `{}` ({} transitions)", p.display(), replay.len())
        ),
        start = args.checkpoint.as_ref().map_or_else(
            || "from a fresh agent".to_owned(),
            |p| format!(
                "every measurement of ours starting from the learner checkpoint `{}` (its weights and Adam moments as training left them)",
                p.display()
            )
        ),
        delay = cfg.agent.policy_delay,
        d = layout.obs_dim(),
        rounds = args.rounds,
        secs = args.seconds,
        mflop = flops_line(cfg, &algos),
        others = if algos.iter().any(|&a| a == Algo::Ddpg || a == Algo::Sac) {
            "DDPG: one critic and its target, the actor every update. SAC: twin critics, a Gaussian actor with twice the outputs (mean and log-std), the actor and the temperature every update. "
        } else {
            ""
        },
    )?;
    writeln!(
        md,
        "| implementation | algorithm | updates/s (median) | range over rounds | ms/update | of which sampling, ms | matmul GFLOP/s | state subnormal, start -> end |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    let mut keys: Vec<(String, Algo)> = Vec::new();
    for m in all {
        if !keys
            .iter()
            .any(|(i, a)| *i == m.implementation && *a == m.algo)
        {
            keys.push((m.implementation.clone(), m.algo));
        }
    }
    let rates = |imp: &str, algo: Algo| -> Vec<(usize, f64)> {
        all.iter()
            .filter(|m| m.implementation == imp && m.algo == algo)
            .map(|m| (m.round, m.updates_per_s))
            .collect()
    };
    for (imp, algo) in &keys {
        let mut r: Vec<f64> = rates(imp, *algo).iter().map(|x| x.1).collect();
        let med = median(&mut r);
        let mut sample: Vec<f64> = all
            .iter()
            .filter(|m| m.implementation == *imp && m.algo == *algo)
            .filter_map(|m| m.sample_ms)
            .collect();
        let sample = if sample.is_empty() {
            "-".to_owned()
        } else {
            format!("{:.3}", median(&mut sample))
        };
        // The first round's shares (every round starts from the same state).
        let share = all
            .iter()
            .find(|m| m.implementation == *imp && m.algo == *algo)
            .and_then(|m| m.subnormal_share)
            .map_or("-".to_owned(), |[a, b]| {
                format!("{:.2} -> {:.2} %", 100.0 * a, 100.0 * b)
            });
        writeln!(
            md,
            "| {imp} | {} | {med:.1} | {:.1}-{:.1} | {:.2} | {sample} | {:.1} | {share} |",
            algo.display(),
            r[0],
            r[r.len() - 1],
            1000.0 / med,
            med * matmul_flops(cfg, *algo) / 1e9
        )?;
    }
    let b = cfg.agent.batch_size;
    let h = cfg.agent.hidden.iter().copied().max().unwrap_or(256);
    writeln!(
        md,
        "\nCeiling: libtorch multiplies a {b}x{h} by a {h}x{h} matrix (the update's largest product) at {matmul_gflops:.1} GFLOP/s with {} thread(s) here; an update's matrix products at that rate would take {} ms. The rest of an update's time is its smaller products, element-wise work, the optimiser, sampling and dispatch. Sampling (the replay gather and the batch's tensors, our column 'of which sampling') is what a prefetching sampler thread could overlap with the update, at most.",
        tch::get_num_threads(),
        algos
            .iter()
            .map(|&a| format!(
                "{:.2} ({})",
                matmul_flops(cfg, a) / (matmul_gflops * 1e9) * 1e3,
                a.display()
            ))
            .collect::<Vec<_>>()
            .join(", "),
    )?;
    let is_ours = |imp: &str| imp.starts_with(RUST);
    // A flushed variant's unflushed twin.
    let unflushed = |imp: &str| {
        imp.strip_suffix(fpenv::FLUSHED)
            .and_then(|rest| rest.strip_suffix(", "))
            .map(str::to_owned)
    };
    let pairs: Vec<(&str, &str, Algo)> = keys
        .iter()
        .filter(|(o, _)| is_ours(o))
        .flat_map(|(ours, algo)| {
            let twin = unflushed(ours);
            keys.iter()
                // Ours against every other implementation, bf16 against our fp32, and a
                // flushed variant against its unflushed twin.
                .filter(move |(t, a)| {
                    a == algo
                        && t != ours
                        && (!is_ours(t) || t == RUST || twin.as_deref() == Some(t.as_str()))
                })
                .map(move |(theirs, _)| (ours.as_str(), theirs.as_str(), *algo))
        })
        .collect();
    if !pairs.is_empty() {
        writeln!(
            md,
            "\nRatios: ratio of the medians, and the range of the per-round ratios (each round's measurements were made one after the other).\n"
        )?;
        writeln!(
            md,
            "| algorithm | ours | against | ratio (medians) | per-round range |"
        )?;
        writeln!(md, "|---|---|---|---|---|")?;
        for (us, imp, algo) in pairs {
            let ours = rates(us, algo);
            let theirs = rates(imp, algo);
            let mut o: Vec<f64> = ours.iter().map(|x| x.1).collect();
            let mut t: Vec<f64> = theirs.iter().map(|x| x.1).collect();
            let mut per_round: Vec<f64> = theirs
                .iter()
                .filter_map(|(round, rt)| {
                    ours.iter()
                        .find(|(r2, _)| r2 == round)
                        .map(|(_, ro)| ro / rt)
                })
                .collect();
            per_round.sort_by(f64::total_cmp);
            writeln!(
                md,
                "| {} | {us} | {imp} | **{:.2}x** | {:.2}-{:.2}x |",
                algo.display(),
                median(&mut o) / median(&mut t),
                per_round[0],
                per_round[per_round.len() - 1]
            )?;
        }
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The counts by hand for one hidden layer of 4 and a batch of 1: the actor `d-4-2` (SAC's
    /// `d-4-4`), a critic `(d+2)-4-1`, each layer `2 in out` FLOP forward.
    #[test]
    fn matrix_work_per_update_follows_each_algorithms_networks() {
        let mut cfg = TrainConfig::new(Algo::Td3);
        cfg.agent.hidden = vec![4];
        cfg.agent.batch_size = 1;
        cfg.agent.policy_delay = 2;
        let d = cfg.layout().obs_dim() as f64;
        let fa = 2.0 * (d * 4.0 + 4.0 * 2.0);
        let fa_sac = 2.0 * (d * 4.0 + 4.0 * 4.0);
        let fc = 2.0 * ((d + 2.0) * 4.0 + 4.0);
        // Twin critics, the actor every second update reading critic 1.
        let td3 = fa + 8.0 * fc + (3.0 * fa + 2.0 * fc) / 2.0;
        assert_eq!(matmul_flops(&cfg, Algo::Td3), td3);
        assert_eq!(matmul_flops(&cfg, Algo::AcrTd3), td3);
        // One critic, the actor every update.
        assert_eq!(matmul_flops(&cfg, Algo::Ddpg), 4.0 * fa + 6.0 * fc);
        // Twin critics, the Gaussian actor every update reading both.
        assert_eq!(matmul_flops(&cfg, Algo::Sac), 4.0 * fa_sac + 12.0 * fc);
    }
}
