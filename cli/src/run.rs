//! `acrnav run`: the distributed training run on this machine. Starts the replay-server, the
//! learner and N actor-workers as separate OS processes (binaries next to `acrnav`), shows one
//! progress display, writes one run directory, stops every child cleanly on Ctrl-C / SIGTERM (or
//! when the budget is spent) with final checkpoints, then evaluates the final policy.
//!
//! Run directory: `config.toml` (effective), `env.toml` (its simulator part, for `eval`),
//! `replay/` (replay checkpoint), `learner/` (learner checkpoint), `policy-versions.json` (the
//! learner's reservation of policy versions, so a restart never reuses one), `policy.safetensors`,
//! `metrics.jsonl` (one line per second of the progress display), `learner-metrics.jsonl`,
//! `logs/<component>.log`, `curves.png`, `eval/`.
//!
//! Children get `PR_SET_PDEATHSIG` (SIGTERM), so none outlives a killed launcher; a restart with the
//! same run directory resumes from the checkpoints and first removes the iceoryx2 resources of
//! dead processes of the same run.
//!
//! Supervision: a child that dies is started again with the same arguments after a backoff
//! (`supervise`), up to `distributed.max_restarts` times in a row; the replay-server and the
//! learner keep the ports of their first start (so clients reconnect) and resume from their
//! checkpoints, actors rejoin. Each restart shows in the progress line, in `restarts.jsonl`
//! (which `acrnav status --run-dir` reads) and in the child's log; only a crash loop ends the run.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::supervise::{Decision, Restarts};
use acrnav_learner::Algo;
use acrnav_learner::train::{TrainConfig, Transport};
use acrnav_ops::children::{OmpWait, Proc, Threads, respawn, sibling, spawn, stop, wait_addr};
use acrnav_ops::connect::Connector;
use acrnav_proto::v1::{Stats, StatsRequest};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

/// Flags of `acrnav run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Training config TOML (as for `train`, plus `[distributed]`); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Algorithm (overrides the config).
    #[arg(long)]
    pub algo: Option<Algo>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Actor-worker processes (overrides `distributed.actors`).
    #[arg(long)]
    pub actors: Option<usize>,
    /// shm, grpc or auto (= shm on one machine; overrides `distributed.transport`).
    #[arg(long)]
    pub transport: Option<Transport>,
    /// Environment-step budget (overrides `train.total_env_steps`).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Wall-clock budget in minutes (overrides `train.max_minutes`; 0 = none).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Run directory; an existing one is resumed from its checkpoints.
    #[arg(long, default_value = "runs/distributed")]
    pub out: PathBuf,
    /// Episodes of the fixed evaluation set per environment for the final evaluation (0 = skip it).
    #[arg(long, default_value_t = 500)]
    pub eval_episodes: usize,
    /// Threads of each process's libtorch (1 suits a 2-core machine).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Threads of the learner's libtorch (default: --threads): the learner's updates pace the
    /// whole run, the actors' inference is light.
    #[arg(long)]
    pub learner_threads: Option<usize>,
    /// What the learner's idle libtorch threads do (`OMP_WAIT_POLICY`): passive (sleep) or active
    /// (spin). Every other process's threads sleep.
    #[arg(long, value_enum, default_value_t = OmpWait::Passive)]
    pub learner_omp_wait: OmpWait,
}

/// A run name for iceoryx2 that is stable for one run directory (so a restart finds and cleans
/// its predecessor's stale resources) and distinct between directories.
fn run_name(out: &Path) -> String {
    let abs = std::fs::canonicalize(out).unwrap_or_else(|_| out.to_path_buf());
    let h = crc32fast::hash(abs.display().to_string().as_bytes());
    format!("r{h:08x}")
}

async fn stats(addr: &str) -> Option<Stats> {
    let once = Connector::insecure().max_wait(Duration::ZERO);
    let mut c = tokio::time::timeout(Duration::from_secs(1), once.monitor(addr))
        .await
        .ok()?
        .ok()?;
    let mut req = tonic::Request::new(StatsRequest {});
    req.set_timeout(Duration::from_secs(1));
    c.get_stats(req).await.ok().map(tonic::Response::into_inner)
}

fn value(s: &Option<Stats>, key: &str) -> f64 {
    s.as_ref()
        .and_then(|s| s.counters.get(key).or_else(|| s.gauges.get(key)).copied())
        .unwrap_or(0.0)
}

/// The run directory's record of restarts, one JSON line each (read by `acrnav status`).
pub const RESTARTS_FILE: &str = "restarts.jsonl";

/// `acrnav run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => TrainConfig::from_toml_str(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            &p.display().to_string(),
        )?,
        None => TrainConfig::new(args.algo.unwrap_or(Algo::AcrTd3)),
    };
    if let Some(a) = args.algo {
        cfg.algo = a;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(n) = args.actors {
        cfg.distributed.actors = n;
    }
    if let Some(t) = args.transport {
        cfg.distributed.transport = t;
    }
    if let Some(s) = args.steps {
        cfg.train.total_env_steps = s;
    }
    if let Some(m) = args.minutes {
        cfg.train.max_minutes = m;
    }
    cfg.validate()?;
    let out = &args.out;
    let logs = out.join("logs");
    let addrs = out.join("addr");
    for d in [out, &logs, &addrs] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    for f in std::fs::read_dir(&addrs)? {
        let _ = std::fs::remove_file(f?.path());
    }
    let cfg_path = out.join("config.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg)?)
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    let env_path = out.join("env.toml");
    std::fs::write(&env_path, toml::to_string(&cfg.env)?)
        .with_context(|| format!("writing {}", env_path.display()))?;
    let run = run_name(out);
    let cleaned = acrnav_proto::shm::cleanup_stale(&run).unwrap_or_default();
    if cleaned.removed > 0 {
        eprintln!(
            "removed the iceoryx2 resources of {} dead processes of an earlier run",
            cleaned.removed
        );
    }
    let actors = cfg.distributed.actors;
    let threads = Threads::passive(args.threads);
    let learner_threads = Threads {
        count: args.learner_threads.unwrap_or(args.threads),
        wait: args.learner_omp_wait,
    };
    let d = cfg.layout().obs_dim();
    let cfg_arg = cfg_path.display().to_string();
    let mut procs: Vec<Proc> = Vec::new();
    let result = (|| -> Result<()> {
        let shm = cfg.distributed.transport != Transport::Grpc;
        let mut replay_args = vec![
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--addr-file".into(),
            addrs.join("replay").display().to_string(),
            "--run".into(),
            run.clone(),
            "--obs-dim".into(),
            d.to_string(),
            "--act-dim".into(),
            "2".into(),
            "--capacity".into(),
            cfg.train.replay_capacity.to_string(),
            "--checkpoint-dir".into(),
            out.join("replay").display().to_string(),
            "--checkpoint-every-s".into(),
            cfg.distributed.replay_checkpoint_every_s.to_string(),
            "--max-actors".into(),
            actors.to_string(),
            "--min-size-to-sample".into(),
            cfg.train
                .warmup_steps
                .max(cfg.agent.batch_size as u64)
                .to_string(),
        ];
        if !shm {
            replay_args.push("--no-shm".into());
        }
        procs.push(spawn(
            &sibling("replay-server")?,
            &replay_args,
            "replay-server",
            &logs,
            threads,
        )?);
        let replay = wait_addr(
            &addrs.join("replay"),
            &mut procs[0],
            Duration::from_secs(60),
        )?;
        let pinned = procs[0].set_arg("--listen", &replay);
        debug_assert!(pinned, "the replay-server is started with --listen");
        let mut learner_args = vec![
            "--config".into(),
            cfg_arg.clone(),
            "--replay".into(),
            format!("http://{replay}"),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--addr-file".into(),
            addrs.join("learner").display().to_string(),
            "--run".into(),
            run.clone(),
            "--out".into(),
            out.display().to_string(),
            "--max-actors".into(),
            actors.to_string(),
        ];
        if !shm {
            learner_args.push("--no-shm".into());
        }
        procs.push(spawn(
            &sibling("learner")?,
            &learner_args,
            "learner",
            &logs,
            learner_threads,
        )?);
        let learner = wait_addr(
            &addrs.join("learner"),
            &mut procs[1],
            Duration::from_secs(60),
        )?;
        let pinned = procs[1].set_arg("--listen", &learner);
        debug_assert!(pinned, "the learner is started with --listen");
        let worker = sibling("actor-worker")?;
        for i in 0..actors {
            let a = vec![
                "--config".into(),
                cfg_arg.clone(),
                "--actor-index".into(),
                i.to_string(),
                "--replay".into(),
                format!("http://{replay}"),
                "--learner".into(),
                format!("http://{learner}"),
                "--run".into(),
                run.clone(),
                "--transport".into(),
                if shm { "shm" } else { "grpc" }.into(),
                "--addr-file".into(),
                addrs.join(format!("actor-{i}")).display().to_string(),
                "--max-actors".into(),
                actors.to_string(),
            ];
            procs.push(spawn(&worker, &a, &format!("actor-{i}"), &logs, threads)?);
        }
        monitor(&cfg, out, &run, &replay, &learner, &mut procs)
    })();
    // Actors first (they flush their last batch), then the learner (final checkpoint and
    // policy), then the replay-server (final replay checkpoint).
    let mut order: Vec<usize> = (2..procs.len()).collect();
    order.extend([1, 0].into_iter().filter(|i| *i < procs.len()));
    for i in order {
        let grace = if i <= 1 { 120 } else { 20 };
        match stop(&mut procs[i], Duration::from_secs(grace)) {
            Some(s) if s.success() => {}
            Some(s) => eprintln!(
                "{} ended with {s}; see {}",
                procs[i].name,
                logs.join(format!("{}.log", procs[i].name)).display()
            ),
            None => eprintln!("{} could not be waited for", procs[i].name),
        }
    }
    let cleaned = acrnav_proto::shm::cleanup_stale(&run).unwrap_or_default();
    if cleaned.failed > 0 {
        eprintln!(
            "{} stale iceoryx2 nodes could not be removed",
            cleaned.failed
        );
    }
    result?;
    let metrics = out.join("metrics.jsonl");
    if metrics.exists() {
        crate::train::plot_curves(
            &metrics,
            &out.join("curves.png"),
            &format!("{} distributed ({} actors)", cfg.algo.display(), actors),
        )?;
    }
    let policy = out.join("policy.safetensors");
    if args.eval_episodes > 0 && policy.exists() {
        eprintln!("evaluating {} on env1, env2, env3", policy.display());
        crate::eval::run(&crate::eval::EvalArgs {
            policy,
            scenarios: vec!["env1".into(), "env2".into(), "env3".into()],
            episodes: args.eval_episodes,
            seed: 1000,
            mover_clearance: None,
            config: Some(env_path),
            allow_observation_change: false,
            out: out.join("eval"),
            label: None,
        })?;
    }
    Ok(())
}

/// The progress display and the stop conditions: budget, time, a child's death, a signal.
fn monitor(
    cfg: &TrainConfig,
    out: &Path,
    run: &str,
    replay: &str,
    learner: &str,
    procs: &mut [Proc],
) -> Result<()> {
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C / SIGTERM handler")?;
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let budget = cfg.train.total_env_steps;
    let bar = ProgressBar::new(budget);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} env steps {msg}",
        )
        .expect("template")
        .progress_chars("=> "),
    );
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("metrics.jsonl"))?;
    let started = Instant::now();
    let mut last_log = Instant::now() - Duration::from_secs(10);
    let mut prev: Option<(Instant, f64, f64)> = None;
    let d = &cfg.distributed;
    let stable = Duration::from_secs_f64(d.restart_stable_s);
    let mut restarts: Vec<Restarts> = procs
        .iter()
        .map(|_| Restarts::new(d.max_restarts, stable))
        .collect();
    let mut restart_log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join(RESTARTS_FILE))?;
    let (mut steps, mut updates) = (0.0, 0.0);
    loop {
        if interrupted.load(Ordering::SeqCst) {
            bar.abandon_with_message("stopping (signal)");
            return Ok(());
        }
        for (p, r) in procs.iter_mut().zip(&mut restarts) {
            let Some(status) = p.child.try_wait()? else {
                continue;
            };
            let uptime = p.started.elapsed();
            let (after, in_a_row) = match r.on_death(uptime) {
                Decision::Restart { after, in_a_row } => (after, in_a_row),
                Decision::GiveUp { in_a_row } => {
                    bar.abandon();
                    bail!(
                        "{} exited unexpectedly ({status}) after {in_a_row} restarts in a row \
                         (distributed.max_restarts = {}), a crash loop; see logs/{}.log",
                        p.name,
                        d.max_restarts,
                        p.name
                    );
                }
            };
            let line = serde_json::json!({
                "kind": "restart",
                "component": p.name,
                "status": status.to_string(),
                "uptime_s": uptime.as_secs_f64(),
                "in_a_row": in_a_row,
                "restarts_total": r.total(),
                "env_steps": steps,
                "updates": updates,
                "wall_s": started.elapsed().as_secs_f64(),
            });
            writeln!(restart_log, "{line}")?;
            bar.println(format!(
                "{} exited ({status}) after {:.1} s; restarting in {:.1} s (restart {in_a_row} in a row); see logs/{}.log",
                p.name,
                uptime.as_secs_f64(),
                after.as_secs_f64(),
                p.name
            ));
            std::thread::sleep(after);
            // A dead process leaves its iceoryx2 node behind; its successor's ports need it gone.
            let _ = acrnav_proto::shm::cleanup_stale(run);
            respawn(p, &format!("exited: {status}"))?;
        }
        let (rs, ls) = rt.block_on(async { tokio::join!(stats(replay), stats(learner)) });
        // While a server restarts, its figures are unknown: keep the last ones.
        if rs.is_some() {
            steps = value(&rs, "inserted_total");
        }
        if ls.is_some() {
            updates = value(&ls, "updates_total");
        }
        let total_restarts: u32 = restarts.iter().map(Restarts::total).sum();
        let now = Instant::now();
        let (sps, ups) = match prev {
            Some((t, s, u)) => {
                let dt = now.duration_since(t).as_secs_f64().max(1e-9);
                ((steps - s) / dt, (updates - u) / dt)
            }
            None => (0.0, 0.0),
        };
        prev = Some((now, steps, updates));
        let lag = ls.as_ref().map_or(0, |s| {
            s.actors.iter().map(|a| a.policy_lag).max().unwrap_or(0)
        });
        let success = value(&rs, "success_rate_recent");
        bar.set_position(steps as u64);
        bar.set_message(format!(
            "| ep {} | success {:.0}% | {:.0} steps/s | {:.0} upd/s | policy v{} lag {}{}",
            value(&rs, "episodes_total"),
            100.0 * success,
            sps,
            ups,
            value(&ls, "policy_version"),
            lag,
            if total_restarts > 0 {
                format!(" | restarts {total_restarts}")
            } else {
                String::new()
            }
        ));
        let spent = steps as u64 >= budget;
        let timed_out = cfg.train.max_minutes > 0.0
            && started.elapsed().as_secs_f64() >= cfg.train.max_minutes * 60.0;
        // Every 2 s, and once more at the end, so the last line holds the final figures.
        if spent || timed_out || last_log.elapsed() >= Duration::from_secs(2) {
            last_log = Instant::now();
            let line = serde_json::json!({
                "kind": "train",
                "env_steps": steps,
                "episodes": value(&rs, "episodes_total"),
                "success_rate": success,
                "updates": updates,
                "env_steps_per_s": sps,
                "updates_per_s": ups,
                "policy_version": value(&ls, "policy_version"),
                "max_policy_lag": lag,
                "critic_loss": value(&ls, "loss_critic"),
                "q_mean": value(&ls, "q_mean"),
                "actor_q_loss": ls.as_ref().and_then(|s| s.gauges.get("loss_actor_q").copied()),
                "acr_smooth": ls.as_ref().and_then(|s| s.gauges.get("loss_acr_smooth").copied()),
                "acr_obstacle": ls.as_ref().and_then(|s| s.gauges.get("loss_acr_obstacle").copied()),
                "acr_boundary": ls.as_ref().and_then(|s| s.gauges.get("loss_acr_boundary").copied()),
                "alpha": ls.as_ref().and_then(|s| s.gauges.get("sac_alpha").copied()),
                "buffer_size": value(&rs, "buffer_size"),
                "restarts": total_restarts,
                "wall_s": started.elapsed().as_secs_f64(),
            });
            writeln!(metrics, "{line}")?;
        }
        if spent {
            bar.finish_with_message("budget reached");
            return Ok(());
        }
        if timed_out {
            bar.finish_with_message("time budget reached");
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}
