//! `acrnav-bench load`: the replay-server under load, with real processes (a benchmark, not a
//! test: it measures speed and memory, it asserts nothing).
//!
//! Starts the real `replay-server` (gRPC only, `--no-shm`) and, unless `--learner false`, the
//! real `learner` sampling from it (the default network, batch 256), both next to the running
//! `acrnav-bench` ([`acrnav_ops::children`]). Then `--inserters` concurrent gRPC clients, each on its own connection, stream
//! `TransitionBatch`es of `--batch` random transitions on the bidirectional `Insert` stream with
//! at most `--window` batches in flight, and time every batch from the moment it is handed to the
//! stream to its `InsertAck`. Every second it records the transitions acknowledged, the resident
//! memory (`VmRSS`) and CPU time of both children, the replay-server's `Monitor/GetStats`
//! (`sampled_total`, `buffer_size`) and the learner's `updates_total`.
//!
//! At the end it stops the children with SIGTERM and writes a Markdown report (`--out`):
//! throughput (mean, and per-second min/max after the warm-up), insert latency percentiles (an
//! exact sort of every post-warm-up latency), sampling and update rates under the load, RSS over
//! time and its peak (`VmHWM`), buffer fill; with `--checkpoint-every-s`, the replay-server's
//! checkpoints and the insert latencies and learner waits during them beside those outside;
//! optionally the same as JSON (`--json`).
//!
//! Children get `PR_SET_PDEATHSIG` (SIGTERM), so none outlives a killed benchmark; Ctrl-C ends the
//! load early and still writes the report.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use acrnav_learner::Algo;
use acrnav_learner::train::{TrainConfig, Transport};
use acrnav_ops::AuthChannel;
use acrnav_ops::children::{Proc, Threads, sibling, spawn, stop, wait_addr};
use acrnav_ops::connect::Connector;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::{ReplayInfo, ReplayInfoRequest, Stats, StatsRequest, TransitionBatch};
use anyhow::{Context, Result, bail};
use prost::Message as _;
use rand::{Rng, SeedableRng};

/// Flags of `acrnav-bench load`.
#[derive(Debug, clap::Args)]
pub struct LoadBenchArgs {
    /// Concurrent gRPC inserters, each on its own connection and `Insert` stream.
    #[arg(long, default_value_t = 8)]
    pub inserters: usize,
    /// Transitions per inserted batch (the actors send 64).
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Batches in flight per stream (sent, not yet acknowledged).
    #[arg(long, default_value_t = 4)]
    pub window: usize,
    /// Seconds of load.
    #[arg(long, default_value_t = 180.0)]
    pub seconds: f64,
    /// Seconds at the start left out of the rates, the per-second extremes and the latencies.
    #[arg(long, default_value_t = 10.0)]
    pub warmup: f64,
    /// Replay capacity in transitions.
    #[arg(long, default_value_t = 2_000_000)]
    pub capacity: usize,
    /// The replay-server's `--min-size-to-sample`.
    #[arg(long, default_value_t = 1000)]
    pub min_size_to_sample: usize,
    /// Run the real learner sampling from the replay-server during the load.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub learner: bool,
    /// The learner's algorithm (default network 256-256, batch 256, tau 0.005 as configs/repro.toml).
    #[arg(long, default_value = "acr-td3")]
    pub algo: Algo,
    /// libtorch threads of the learner (`OMP_NUM_THREADS`, as `acrnav run`).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Seconds between rows of the memory-over-time table.
    #[arg(long, default_value_t = 10.0)]
    pub table_every: f64,
    /// Markdown report.
    #[arg(long, default_value = "results/load-bench.md")]
    pub out: PathBuf,
    /// Also write the summary and every per-second sample as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Folder for the children's logs, address files and the learner's run directory (default: a
    /// fresh folder under the system temp dir, removed after a clean run).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Seed of the random transitions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The replay-server checkpoints every this many seconds during the load (into the work
    /// folder; 0 = never), and the report gives the insert latencies and the learner's waiting
    /// for batches during checkpoints beside those outside them.
    #[arg(long, default_value_t = 0.0)]
    pub checkpoint_every_s: f64,
    /// The replay-server's `--checkpoint-writer-nice` (how much nicer than the server its
    /// checkpoint writer thread runs; 0 = as the server; unset = the server's default).
    #[arg(long)]
    pub checkpoint_writer_nice: Option<i32>,
    /// The replay-server's `--checkpoint-write-mb-per-s` (its checkpoint writer's limit, written
    /// behind; 0 = no limit; unset = the server's default).
    #[arg(long)]
    pub checkpoint_write_mb_per_s: Option<f64>,
    /// The replay-server's `--checkpoint-copy-yields` (whether its checkpoint's copy lets
    /// waiting requests take the buffer's lock between two holds; unset = the server's default).
    #[arg(long)]
    pub checkpoint_copy_yields: Option<bool>,
    /// The replay-server's `--checkpoint-copy-kib-per-hold` (KiB its checkpoint's copy takes
    /// per hold of the buffer's lock; unset = the server's default).
    #[arg(long)]
    pub checkpoint_copy_kib_per_hold: Option<usize>,
}

/// A `kB` field of `/proc/<pid>/status` (`VmRSS`, `VmHWM`), in KiB.
fn proc_status_kib(pid: i32, field: &str) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
}

/// User + system CPU seconds of a process (`/proc/<pid>/stat`; `self` for this one).
fn cpu_seconds(pid: &str) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) start at field 3 (state).
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    Some(ticks / if hz > 0 { hz as f64 } else { 100.0 })
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// The benchmark's clients: no TLS, no token, the acrnav client settings, 30 s to come up.
fn connector() -> Connector {
    Connector::insecure().max_wait(Duration::from_secs(30))
}

async fn get_stats(client: &mut MonitorClient<AuthChannel>) -> Option<Stats> {
    let mut req = tonic::Request::new(StatsRequest {});
    req.set_timeout(Duration::from_secs(2));
    client
        .get_stats(req)
        .await
        .ok()
        .map(tonic::Response::into_inner)
}

fn stat(s: Option<&Stats>, key: &str) -> Option<f64> {
    s.and_then(|s| s.counters.get(key).or_else(|| s.gauges.get(key)).copied())
}

/// `n` random batches of `batch` valid transitions (finite values, at most one flag set).
fn batch_pool(
    n: usize,
    batch: usize,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Vec<TransitionBatch> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let mut b = TransitionBatch {
                obs_dim: obs_dim as u32,
                act_dim: act_dim as u32,
                count: batch as u32,
                obs: (0..batch * obs_dim).map(|_| rng.random::<f32>()).collect(),
                actions: (0..batch * act_dim)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect(),
                rewards: (0..batch)
                    .map(|_| rng.random_range(-25.0f32..25.0))
                    .collect(),
                next_obs: (0..batch * obs_dim).map(|_| rng.random::<f32>()).collect(),
                terminated: Vec::with_capacity(batch),
                truncated: Vec::with_capacity(batch),
                ..TransitionBatch::default()
            };
            for _ in 0..batch {
                let u: f32 = rng.random();
                b.terminated.push(u < 0.005);
                b.truncated.push((0.005..0.007).contains(&u));
            }
            b
        })
        .collect()
}

/// What one inserter measured: `(ms since the load began, latency in µs)` per acknowledged batch.
struct InserterResult {
    latencies: Vec<(u32, u32)>,
}

/// One inserter: its own connection and `Insert` stream, at most `window` batches in flight.
async fn inserter(
    index: usize,
    addr: String,
    pool: Vec<TransitionBatch>,
    window: usize,
    started: Instant,
    stop: Arc<AtomicBool>,
    acked: Arc<AtomicU64>,
) -> Result<InserterResult> {
    let mut client = connector()
        .replay(&addr)
        .await
        .with_context(|| format!("connecting to {addr}"))?;
    let (tx, rx) = tokio::sync::mpsc::channel::<TransitionBatch>(window);
    let mut inflight: VecDeque<(u64, Instant)> = VecDeque::with_capacity(window);
    let mut latencies = Vec::with_capacity(1 << 16);
    let mut seq = 0u64;
    let actor_id = format!("load-{index}");
    let next = |seq: u64| {
        let mut b = pool[seq as usize % pool.len()].clone();
        b.seq = seq;
        b.actor_id.clone_from(&actor_id);
        b
    };
    // Fill the window before opening the call, then keep it full: one batch per ack.
    for _ in 0..window {
        seq += 1;
        inflight.push_back((seq, Instant::now()));
        tx.send(next(seq)).await.context("queueing a batch")?;
    }
    let mut acks = client
        .insert(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .with_context(|| format!("inserter {index}: opening the Insert stream"))?
        .into_inner();
    let mut tx = Some(tx);
    loop {
        let ack = acks
            .message()
            .await
            .with_context(|| format!("inserter {index}: the Insert stream failed"))?;
        let Some(ack) = ack else {
            if inflight.is_empty() {
                break;
            }
            bail!(
                "inserter {index}: the server ended the Insert stream with {} batches unacknowledged",
                inflight.len()
            );
        };
        let now = Instant::now();
        let Some((sent_seq, sent)) = inflight.pop_front() else {
            bail!("inserter {index}: an ack (seq {}) for no batch", ack.seq);
        };
        if ack.seq != sent_seq {
            bail!(
                "inserter {index}: ack for seq {} while {sent_seq} was the oldest in flight",
                ack.seq
            );
        }
        acked.fetch_add(u64::from(ack.accepted), Ordering::Relaxed);
        let lat_us = now
            .duration_since(sent)
            .as_micros()
            .min(u128::from(u32::MAX)) as u32;
        let at_ms = now
            .duration_since(started)
            .as_millis()
            .min(u128::from(u32::MAX)) as u32;
        latencies.push((at_ms, lat_us));
        if stop.load(Ordering::Relaxed) {
            // No more batches: close our half and drain the acks of those in flight.
            tx = None;
            if inflight.is_empty() {
                break;
            }
        } else if let Some(tx) = &tx {
            seq += 1;
            inflight.push_back((seq, Instant::now()));
            tx.send(next(seq)).await.context("queueing a batch")?;
        }
    }
    drop(tx);
    Ok(InserterResult { latencies })
}

/// One per-second observation.
#[derive(Debug, Clone, serde::Serialize)]
struct Sample {
    /// Seconds since the load began.
    t: f64,
    /// Transitions acknowledged so far.
    acked: u64,
    replay_rss_kib: Option<u64>,
    learner_rss_kib: Option<u64>,
    replay_cpu_s: Option<f64>,
    learner_cpu_s: Option<f64>,
    bench_cpu_s: Option<f64>,
    sampled_total: Option<f64>,
    buffer_size: Option<f64>,
    insert_rate_per_s: Option<f64>,
    updates_total: Option<f64>,
    /// The learner's cumulative seconds spent waiting for batches.
    learner_wait_s: Option<f64>,
    /// The replay-server's last checkpoint: when it finished (Unix s), its duration and its
    /// longest hold of the buffer lock (s).
    checkpoint_unix_s: Option<f64>,
    checkpoint_seconds: Option<f64>,
    checkpoint_lock_hold_s: Option<f64>,
    /// Its holds of the buffer lock, and how many of them the copier was descheduled in.
    checkpoint_lock_holds: Option<f64>,
    checkpoint_preempted_holds: Option<f64>,
    checkpoints_total: Option<f64>,
}

/// The exact `p`-quantile (nearest rank) of sorted values.
fn quantile(sorted: &[u32], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    f64::from(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// The rate of `f` between the first sample at or after `from` and the last sample.
fn rate(samples: &[Sample], from: f64, f: impl Fn(&Sample) -> Option<f64>) -> Option<f64> {
    let a = samples.iter().find(|s| s.t >= from && f(s).is_some())?;
    let b = samples.iter().rev().find(|s| f(s).is_some())?;
    if b.t > a.t {
        Some((f(b)? - f(a)?) / (b.t - a.t))
    } else {
        None
    }
}

fn mib(kib: Option<u64>) -> String {
    kib.map_or_else(|| "-".into(), |k| format!("{:.1}", k as f64 / 1024.0))
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

/// `acrnav-bench load`.
pub fn run(args: &LoadBenchArgs) -> Result<()> {
    if args.inserters == 0 || args.batch == 0 || args.window == 0 {
        bail!("--inserters, --batch and --window must be at least 1");
    }
    if args.seconds.is_nan() || args.seconds <= 0.0 {
        bail!("--seconds must be positive");
    }
    if !(args.checkpoint_every_s.is_finite() && args.checkpoint_every_s >= 0.0) {
        bail!("--checkpoint-every-s must be a number of seconds, 0 or more");
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let load_at_start = load_average();
    let replay_bin = sibling("replay-server")?;
    let learner_bin = if args.learner {
        Some(sibling("learner")?)
    } else {
        None
    };
    let (work, temp_work) = match &args.work_dir {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("acrnav-load-bench-{}", std::process::id())),
            true,
        ),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    for f in ["replay.addr", "learner.addr"] {
        let _ = std::fs::remove_file(work.join(f));
    }

    let mut cfg = TrainConfig::new(args.algo);
    cfg.agent.tau = 0.005;
    cfg.distributed.actors = 1;
    cfg.distributed.transport = Transport::Grpc;
    cfg.train.replay_capacity = args.capacity;
    cfg.validate()?;
    let obs_dim = cfg.layout().obs_dim();
    let act_dim = 2;

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C / SIGTERM handler")?;
    }

    let mut procs: Vec<Proc> = Vec::new();
    let outcome = (|| -> Result<Measured> {
        let mut replay_args: Vec<String> = vec![
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--addr-file".into(),
            work.join("replay.addr").display().to_string(),
            "--no-shm".into(),
            "--obs-dim".into(),
            obs_dim.to_string(),
            "--act-dim".into(),
            act_dim.to_string(),
            "--capacity".into(),
            args.capacity.to_string(),
            "--min-size-to-sample".into(),
            args.min_size_to_sample.to_string(),
            "--checkpoint-every-s".into(),
            args.checkpoint_every_s.to_string(),
        ];
        if args.checkpoint_every_s > 0.0 {
            replay_args.extend([
                "--checkpoint-dir".into(),
                work.join("replay-checkpoint").display().to_string(),
            ]);
        }
        if let Some(n) = args.checkpoint_writer_nice {
            replay_args.extend(["--checkpoint-writer-nice".into(), n.to_string()]);
        }
        if let Some(r) = args.checkpoint_write_mb_per_s {
            replay_args.extend(["--checkpoint-write-mb-per-s".into(), r.to_string()]);
        }
        if let Some(y) = args.checkpoint_copy_yields {
            replay_args.extend(["--checkpoint-copy-yields".into(), y.to_string()]);
        }
        if let Some(k) = args.checkpoint_copy_kib_per_hold {
            replay_args.extend(["--checkpoint-copy-kib-per-hold".into(), k.to_string()]);
        }
        procs.push(spawn(
            &replay_bin,
            &replay_args,
            "replay-server",
            &work,
            Threads::passive(args.threads),
        )?);
        let replay = wait_addr(
            &work.join("replay.addr"),
            &mut procs[0],
            Duration::from_secs(60),
        )?;
        let mut learner = None;
        if let Some(bin) = &learner_bin {
            let cfg_path = work.join("learner.toml");
            std::fs::write(&cfg_path, toml::to_string(&cfg)?)
                .with_context(|| format!("writing {}", cfg_path.display()))?;
            let learner_args: Vec<String> = vec![
                "--config".into(),
                cfg_path.display().to_string(),
                "--replay".into(),
                format!("http://{replay}"),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--addr-file".into(),
                work.join("learner.addr").display().to_string(),
                "--no-shm".into(),
                "--out".into(),
                work.join("learner-run").display().to_string(),
                "--checkpoint-every-s".into(),
                "0".into(),
            ];
            procs.push(spawn(
                bin,
                &learner_args,
                "learner",
                &work,
                Threads::passive(args.threads),
            )?);
            learner = Some(wait_addr(
                &work.join("learner.addr"),
                &mut procs[1],
                Duration::from_secs(120),
            )?);
        }
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(
                std::thread::available_parallelism()
                    .map(usize::from)
                    .unwrap_or(2)
                    .max(2),
            )
            .enable_all()
            .build()?;
        rt.block_on(measure(
            args,
            &replay,
            learner.as_deref(),
            &mut procs,
            obs_dim,
            act_dim,
            &interrupted,
        ))
    })();
    // Peak RSS (VmHWM) before the children go.
    let hwm: Vec<Option<u64>> = procs
        .iter()
        .map(|p| proc_status_kib(p.pid(), "VmHWM"))
        .collect();
    // The learner first (its final checkpoint), then the replay-server.
    let mut exits: Vec<(String, String)> = Vec::new();
    for p in procs.iter_mut().rev() {
        let t = Instant::now();
        let s = stop(p, Duration::from_secs(60));
        let how = match s {
            Some(s) if s.success() => format!(
                "exited cleanly {:.1} s after SIGTERM",
                t.elapsed().as_secs_f64()
            ),
            Some(s) => format!("{s} (see {})", p.log.display()),
            None => "could not be waited for".into(),
        };
        eprintln!("{}: {how}", p.name);
        exits.push((p.name.clone(), how));
    }
    exits.reverse();
    let measured = match outcome {
        Ok(m) => m,
        Err(e) => {
            eprintln!("logs kept in {}", work.display());
            return Err(e);
        }
    };
    let report = Report {
        args,
        command,
        load_at_start,
        load_at_end: load_average(),
        obs_dim,
        act_dim,
        cfg: &cfg,
        measured,
        replay_hwm_kib: hwm.first().copied().flatten(),
        learner_hwm_kib: hwm.get(1).copied().flatten(),
        exits,
    };
    let md = report.markdown()?;
    if let Some(dir) = args.out.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&args.out, &md).with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    if let Some(j) = &args.json {
        if let Some(dir) = j.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(j, serde_json::to_string_pretty(&report.json())?)
            .with_context(|| format!("writing {}", j.display()))?;
        eprintln!("wrote {}", j.display());
    }
    if temp_work {
        let _ = std::fs::remove_dir_all(&work);
    } else {
        eprintln!("logs in {}", work.display());
    }
    Ok(())
}

/// Everything the load phase measured.
struct Measured {
    info: ReplayInfo,
    wire_bytes_per_batch: usize,
    samples: Vec<Sample>,
    /// `(ms since start, µs)` of every acknowledged batch, in time order.
    latencies: Vec<(u32, u32)>,
    /// Seconds of load actually run (shorter when interrupted).
    load_s: f64,
    interrupted: bool,
    /// Unix time of the load's start (to place the server's checkpoints on its clock).
    started_unix: f64,
}

async fn measure(
    args: &LoadBenchArgs,
    replay: &str,
    learner: Option<&str>,
    procs: &mut [Proc],
    obs_dim: usize,
    act_dim: usize,
    interrupted: &AtomicBool,
) -> Result<Measured> {
    let mut replay_client = connector()
        .replay(replay)
        .await
        .with_context(|| format!("connecting to {replay}"))?;
    let info = replay_client
        .info(ReplayInfoRequest {})
        .await
        .context("Replay/Info")?
        .into_inner();
    let mut replay_mon = connector()
        .monitor(replay)
        .await
        .with_context(|| format!("connecting to {replay}"))?;
    let mut learner_mon = match learner {
        Some(a) => Some(
            connector()
                .monitor(a)
                .await
                .with_context(|| format!("connecting to {a}"))?,
        ),
        None => None,
    };
    let pools: Vec<Vec<TransitionBatch>> = (0..args.inserters)
        .map(|i| {
            batch_pool(
                8,
                args.batch,
                obs_dim,
                act_dim,
                args.seed.wrapping_add(i as u64),
            )
        })
        .collect();
    let wire_bytes_per_batch = {
        let mut b = pools[0][0].clone();
        b.seq = u64::MAX / 3;
        b.actor_id = "load-0".into();
        b.encoded_len()
    };
    let replay_pid = procs[0].pid().to_string();
    let learner_pid = procs.get(1).map(|p| p.pid().to_string());
    let stop = Arc::new(AtomicBool::new(false));
    let acked = Arc::new(AtomicU64::new(0));
    let started = Instant::now();
    let started_unix = unix_now();
    let tasks: Vec<_> = pools
        .into_iter()
        .enumerate()
        .map(|(i, pool)| {
            tokio::spawn(inserter(
                i,
                replay.to_owned(),
                pool,
                args.window,
                started,
                stop.clone(),
                acked.clone(),
            ))
        })
        .collect();
    eprintln!(
        "acrnav-bench load: {} inserters x {} transitions, window {}, capacity {}, learner {}, {} s",
        args.inserters,
        args.batch,
        args.window,
        args.capacity,
        if learner.is_some() { "on" } else { "off" },
        args.seconds
    );
    let mut samples: Vec<Sample> = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last_progress = 0.0f64;
    let mut was_interrupted = false;
    let mut failure: Option<anyhow::Error> = None;
    loop {
        tick.tick().await;
        let (rs, ls) = match &mut learner_mon {
            Some(l) => {
                let (r, l) = tokio::join!(get_stats(&mut replay_mon), get_stats(l));
                (r, l)
            }
            None => (get_stats(&mut replay_mon).await, None),
        };
        let t = started.elapsed().as_secs_f64();
        let s = Sample {
            t,
            acked: acked.load(Ordering::Relaxed),
            replay_rss_kib: proc_status_kib(procs[0].pid(), "VmRSS"),
            learner_rss_kib: procs.get(1).and_then(|p| proc_status_kib(p.pid(), "VmRSS")),
            replay_cpu_s: cpu_seconds(&replay_pid),
            learner_cpu_s: learner_pid.as_deref().and_then(cpu_seconds),
            bench_cpu_s: cpu_seconds("self"),
            sampled_total: stat(rs.as_ref(), "sampled_total"),
            buffer_size: stat(rs.as_ref(), "buffer_size"),
            insert_rate_per_s: stat(rs.as_ref(), "insert_rate_per_s"),
            updates_total: stat(ls.as_ref(), "updates_total"),
            learner_wait_s: stat(ls.as_ref(), "waiting_for_batches_s"),
            checkpoint_unix_s: stat(rs.as_ref(), "last_checkpoint_unix_s"),
            checkpoint_seconds: stat(rs.as_ref(), "last_checkpoint_seconds"),
            checkpoint_lock_hold_s: stat(rs.as_ref(), "last_checkpoint_longest_lock_hold_s"),
            checkpoint_lock_holds: stat(rs.as_ref(), "last_checkpoint_lock_holds"),
            checkpoint_preempted_holds: stat(rs.as_ref(), "last_checkpoint_preempted_holds"),
            checkpoints_total: stat(rs.as_ref(), "checkpoints_total"),
        };
        if t - last_progress >= 5.0 {
            last_progress = t;
            let back = samples.iter().rev().find(|p| t - p.t >= 4.5);
            let per_s = |f: &dyn Fn(&Sample) -> Option<f64>| -> String {
                back.and_then(|p| Some((f(&s)? - f(p)?) / (t - p.t)))
                    .map_or_else(|| "-".into(), |v| format!("{v:.0}"))
            };
            eprintln!(
                "[{t:5.0} s] inserted {:.2} M ({} /s) | buffer {} | sampled {} /s | learner {} upd/s | RSS replay {} MiB, learner {} MiB",
                s.acked as f64 / 1e6,
                per_s(&|x| Some(x.acked as f64)),
                opt(s.buffer_size, 0),
                per_s(&|x| x.sampled_total),
                per_s(&|x| x.updates_total),
                mib(s.replay_rss_kib),
                mib(s.learner_rss_kib),
            );
        }
        samples.push(s);
        for p in procs.iter_mut() {
            if let Some(status) = p.child.try_wait()? {
                failure = Some(anyhow::anyhow!(
                    "{} exited during the load ({status}); see {}",
                    p.name,
                    p.log.display()
                ));
            }
        }
        if let Some(done) = tasks.iter().position(tokio::task::JoinHandle::is_finished) {
            failure.get_or_insert_with(|| anyhow::anyhow!("inserter {done} stopped early"));
        }
        if interrupted.load(Ordering::SeqCst) {
            eprintln!("interrupted: stopping the load and writing the report");
            was_interrupted = true;
            break;
        }
        if failure.is_some() || t >= args.seconds {
            break;
        }
    }
    let load_s = started.elapsed().as_secs_f64();
    stop.store(true, Ordering::SeqCst);
    let mut latencies = Vec::new();
    for (i, t) in tasks.into_iter().enumerate() {
        match tokio::time::timeout(Duration::from_secs(30), t).await {
            Ok(Ok(Ok(r))) => latencies.extend(r.latencies),
            Ok(Ok(Err(e))) => {
                failure.get_or_insert(e);
            }
            Ok(Err(e)) => {
                failure.get_or_insert(anyhow::anyhow!("inserter {i} panicked: {e}"));
            }
            Err(_) => {
                failure.get_or_insert(anyhow::anyhow!(
                    "inserter {i} did not drain its acks within 30 s"
                ));
            }
        }
    }
    if let Some(e) = failure {
        return Err(e);
    }
    latencies.sort_unstable_by_key(|&(at, _)| at);
    Ok(Measured {
        info,
        wire_bytes_per_batch,
        samples,
        latencies,
        load_s,
        interrupted: was_interrupted,
        started_unix,
    })
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// One checkpoint the replay-server reported, on the load's clock.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct CheckpointWindow {
    /// Seconds since the load began: start and end.
    from_s: f64,
    to_s: f64,
    /// Its longest hold of the buffer lock (s).
    lock_hold_s: f64,
    /// Its holds of the buffer lock, and those the copier was descheduled in (NaN: not
    /// reported, a server from before the gauges).
    lock_holds: f64,
    preempted_holds: f64,
}

/// What the load measured during checkpoints and outside them.
#[derive(Debug, Clone, serde::Serialize)]
struct DuringCheckpoints {
    checkpoints: Vec<CheckpointWindow>,
    /// Batches in flight during a checkpoint, and their latency p50 / p99 / max (µs).
    batches_during: usize,
    during_us: [f64; 3],
    /// The same for the batches entirely outside checkpoints (after the warm-up).
    batches_outside: usize,
    outside_us: [f64; 3],
    /// The learner's waiting for batches, seconds per second, in the per-second intervals that
    /// overlap a checkpoint and in the others (after the warm-up).
    learner_wait_during: Option<f64>,
    learner_wait_outside: Option<f64>,
}

struct Report<'a> {
    args: &'a LoadBenchArgs,
    command: String,
    load_at_start: String,
    load_at_end: String,
    obs_dim: usize,
    act_dim: usize,
    cfg: &'a TrainConfig,
    measured: Measured,
    replay_hwm_kib: Option<u64>,
    learner_hwm_kib: Option<u64>,
    exits: Vec<(String, String)>,
}

/// The numbers of the results table.
struct Summary {
    acked: u64,
    mean_all: f64,
    mean_after: Option<f64>,
    min_s: Option<f64>,
    max_s: Option<f64>,
    batches_after: usize,
    lat_mean_us: f64,
    /// p50, p90, p99, p99.9, max in µs.
    lat: [f64; 5],
    lat_all_max_us: f64,
    sampled_per_s: Option<f64>,
    updates_per_s: Option<f64>,
    first_update_t: Option<f64>,
    buffer_end: Option<f64>,
    full_at: Option<f64>,
    cpu: [Option<f64>; 3],
}

impl Report<'_> {
    fn bytes_per_transition(&self) -> f64 {
        self.measured.info.bytes_per_transition as f64
    }

    fn wire_bytes_per_transition(&self) -> f64 {
        self.measured.wire_bytes_per_batch as f64 / self.args.batch as f64
    }

    fn summary(&self) -> Summary {
        let m = &self.measured;
        let s = &m.samples;
        let w = self.args.warmup;
        let acked = s.last().map_or(0, |x| x.acked);
        let per_sec: Vec<f64> = s
            .windows(2)
            .filter(|p| p[0].t >= w)
            .map(|p| (p[1].acked - p[0].acked) as f64 / (p[1].t - p[0].t))
            .collect();
        let mut after: Vec<u32> = m
            .latencies
            .iter()
            .filter(|&&(at, _)| f64::from(at) / 1e3 >= w)
            .map(|&(_, us)| us)
            .collect();
        after.sort_unstable();
        let lat_mean_us = if after.is_empty() {
            f64::NAN
        } else {
            after.iter().map(|&v| f64::from(v)).sum::<f64>() / after.len() as f64
        };
        let lat = [0.5, 0.9, 0.99, 0.999].map(|p| quantile(&after, p));
        let cpu_rate = |f: fn(&Sample) -> Option<f64>| rate(s, w, f);
        Summary {
            acked,
            mean_all: acked as f64 / m.load_s,
            mean_after: rate(s, w, |x| Some(x.acked as f64)),
            min_s: per_sec.iter().copied().reduce(f64::min),
            max_s: per_sec.iter().copied().reduce(f64::max),
            batches_after: after.len(),
            lat_mean_us,
            lat: [
                lat[0],
                lat[1],
                lat[2],
                lat[3],
                after.last().map_or(f64::NAN, |&v| f64::from(v)),
            ],
            lat_all_max_us: m
                .latencies
                .iter()
                .map(|&(_, us)| f64::from(us))
                .fold(f64::NAN, f64::max),
            sampled_per_s: rate(s, w, |x| x.sampled_total),
            updates_per_s: rate(s, w, |x| x.updates_total),
            first_update_t: s
                .iter()
                .find(|x| x.updates_total.is_some_and(|u| u > 0.0))
                .map(|x| x.t),
            buffer_end: s.iter().rev().find_map(|x| x.buffer_size),
            full_at: s
                .iter()
                .find(|x| {
                    x.buffer_size
                        .is_some_and(|b| b >= self.args.capacity as f64)
                })
                .map(|x| x.t),
            cpu: [
                cpu_rate(|x| x.replay_cpu_s),
                cpu_rate(|x| x.learner_cpu_s),
                cpu_rate(|x| x.bench_cpu_s),
            ],
        }
    }

    /// The checkpoints, and the latencies and learner waits during and outside them (None when
    /// the run made no checkpoint).
    fn during_checkpoints(&self) -> Option<DuringCheckpoints> {
        let m = &self.measured;
        let mut checkpoints: Vec<CheckpointWindow> = Vec::new();
        for x in &m.samples {
            let (Some(end), Some(secs)) = (x.checkpoint_unix_s, x.checkpoint_seconds) else {
                continue;
            };
            let to_s = end - m.started_unix;
            if checkpoints
                .last()
                .is_some_and(|c| (c.to_s - to_s).abs() < 1e-6)
                || to_s < 0.0
            {
                continue;
            }
            checkpoints.push(CheckpointWindow {
                from_s: to_s - secs,
                to_s,
                lock_hold_s: x.checkpoint_lock_hold_s.unwrap_or(f64::NAN),
                lock_holds: x.checkpoint_lock_holds.unwrap_or(f64::NAN),
                preempted_holds: x.checkpoint_preempted_holds.unwrap_or(f64::NAN),
            });
        }
        if checkpoints.is_empty() {
            return None;
        }
        let overlaps = |a: f64, b: f64| checkpoints.iter().any(|c| a <= c.to_s && b >= c.from_s);
        let w = self.args.warmup;
        let (mut during, mut outside): (Vec<u32>, Vec<u32>) = (Vec::new(), Vec::new());
        for &(at, us) in &m.latencies {
            let end = f64::from(at) / 1e3;
            if end < w {
                continue;
            }
            if overlaps(end - f64::from(us) / 1e6, end) {
                during.push(us);
            } else {
                outside.push(us);
            }
        }
        during.sort_unstable();
        outside.sort_unstable();
        let q = |v: &[u32]| {
            [
                quantile(v, 0.5),
                quantile(v, 0.99),
                v.last().map_or(f64::NAN, |&x| f64::from(x)),
            ]
        };
        let (mut wd, mut td, mut wo, mut to) = (0.0, 0.0, 0.0, 0.0);
        for p in m.samples.windows(2).filter(|p| p[0].t >= w) {
            let (Some(a), Some(b)) = (p[0].learner_wait_s, p[1].learner_wait_s) else {
                continue;
            };
            let dt = p[1].t - p[0].t;
            if overlaps(p[0].t, p[1].t) {
                (wd, td) = (wd + b - a, td + dt);
            } else {
                (wo, to) = (wo + b - a, to + dt);
            }
        }
        Some(DuringCheckpoints {
            checkpoints,
            batches_during: during.len(),
            during_us: q(&during),
            batches_outside: outside.len(),
            outside_us: q(&outside),
            learner_wait_during: (td > 0.0).then(|| wd / td),
            learner_wait_outside: (to > 0.0).then(|| wo / to),
        })
    }

    /// Rows of the memory-over-time table: one sample every `table_every` seconds, and the last.
    fn table_rows(&self) -> Vec<usize> {
        let s = &self.measured.samples;
        let mut rows = Vec::new();
        let mut next = 0.0;
        for (i, x) in s.iter().enumerate() {
            if x.t + 0.5 >= next {
                rows.push(i);
                next = (x.t / self.args.table_every).round() * self.args.table_every
                    + self.args.table_every;
            }
        }
        if let Some(last) = s.len().checked_sub(1)
            && rows.last() != Some(&last)
        {
            rows.push(last);
        }
        rows
    }

    fn markdown(&self) -> Result<String> {
        let a = self.args;
        let m = &self.measured;
        let sum = self.summary();
        let bpt = self.bytes_per_transition();
        let wire = self.wire_bytes_per_transition();
        let cores = std::thread::available_parallelism().map_or(0, usize::from);
        let profile = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        };
        let mut md = String::new();
        writeln!(md, "# Replay-server load benchmark\n")?;
        writeln!(md, "Command: `{}`\n", self.command)?;
        writeln!(
            md,
            "Machine: {cores} cores (`nproc`), {}; {profile} build. Load average (1, 5, 15 min) at the start: {}, at the end: {}. The benchmark, the replay-server and the learner share these cores with whatever else ran (another engineer's builds and tests may have been running), so the absolute rates are lower bounds of what the replay-server can take on an idle machine.\n",
            crate::sim::cpu_model(),
            self.load_at_start,
            self.load_at_end
        )?;
        writeln!(
            md,
            "What runs: the real `replay-server` (gRPC only, `--no-shm`, capacity {}, `--min-size-to-sample {}`, no rate limiter, {}){}, and {} inserter tasks in this process (a {}-thread tokio runtime), each on its own HTTP/2 connection (the acrnav client settings: 8 MiB stream and 32 MiB connection windows, keep-alive) with one bidirectional `Insert` stream. An inserter keeps {} batches of {} transitions in flight: it sends a batch whenever an ack comes back. The transitions are random and valid (obs_dim {}, act_dim {}, finite values, at most one flag set), drawn once into 8 batches per inserter and resent with new sequence numbers, so the client spends its CPU on gRPC, not on random numbers. A batch's latency runs from handing it to the stream to receiving its `InsertAck`; with the window full it includes the wait behind the batches ahead of it on the same stream.\n",
            a.capacity,
            a.min_size_to_sample,
            if a.checkpoint_every_s > 0.0 {
                format!(
                    "a checkpoint every {} s, its writer thread {}, {}, {}, {}",
                    a.checkpoint_every_s,
                    a.checkpoint_writer_nice.map_or_else(
                        || "at the server's default nice increment".to_owned(),
                        |n| format!("{n} nice steps below the server"),
                    ),
                    match a.checkpoint_write_mb_per_s {
                        None => "at the server's default write rate".to_owned(),
                        Some(r) if r > 0.0 => format!("written behind at most at {r} MB/s"),
                        Some(_) => "with no write rate limit".to_owned(),
                    },
                    match a.checkpoint_copy_yields {
                        None => "its copy yielding the lock as the server's default says",
                        Some(true) =>
                            "its copy letting waiting requests have the lock between holds",
                        Some(false) => "its copy locking again at once after each hold",
                    },
                    a.checkpoint_copy_kib_per_hold.map_or_else(
                        || "the server's default KiB per hold".to_owned(),
                        |k| format!("{k} KiB per hold"),
                    )
                )
            } else {
                "no checkpoints".into()
            },
            if a.learner {
                format!(
                    " and the real `learner` ({}, networks {:?}, batch {}, tau {}, `OMP_NUM_THREADS={}`, sampling with `SampleStream` as fast as it updates)",
                    self.cfg.algo.display(),
                    self.cfg.agent.hidden,
                    self.cfg.agent.batch_size,
                    self.cfg.agent.tau,
                    a.threads
                )
            } else {
                " (no learner)".into()
            },
            a.inserters,
            std::thread::available_parallelism()
                .map_or(2, usize::from)
                .max(2),
            a.window,
            a.batch,
            self.obs_dim,
            self.act_dim,
        )?;
        writeln!(md, "## Parameters\n")?;
        writeln!(md, "| parameter | value |\n|---|---|")?;
        for (k, v) in [
            ("inserters (connections, streams)", a.inserters.to_string()),
            ("transitions per batch", a.batch.to_string()),
            ("batches in flight per stream", a.window.to_string()),
            (
                "load duration",
                format!(
                    "{:.1} s{}",
                    m.load_s,
                    if m.interrupted { " (interrupted)" } else { "" }
                ),
            ),
            ("warm-up left out", format!("{} s", a.warmup)),
            ("replay capacity", format!("{} transitions", a.capacity)),
            (
                "storage per transition (replay `Info`)",
                format!("{bpt:.0} B"),
            ),
            (
                "protobuf bytes per batch (one transition)",
                format!("{} ({wire:.1}) B", m.wire_bytes_per_batch),
            ),
            (
                "learner",
                if a.learner {
                    format!("on ({})", self.cfg.algo.display())
                } else {
                    "off".into()
                },
            ),
            ("build profile", profile.into()),
        ] {
            writeln!(md, "| {k} | {v} |")?;
        }
        writeln!(md, "\n## Results\n")?;
        writeln!(md, "| metric | value |\n|---|---|")?;
        let mbs = |t: Option<f64>, b: f64| opt(t.map(|t| t * b / 1e6), 1);
        let ms = |us: f64| opt(Some(us / 1e3), 2);
        let rows: Vec<(String, String)> = vec![
            (
                "transitions inserted (acknowledged)".into(),
                format!("{}", sum.acked),
            ),
            (
                "insert throughput, mean over the whole run".into(),
                format!("{:.0} transitions/s", sum.mean_all),
            ),
            (
                format!("insert throughput, mean after {} s", a.warmup),
                format!(
                    "**{} transitions/s** ({} batches/s)",
                    opt(sum.mean_after, 0),
                    opt(sum.mean_after.map(|t| t / a.batch as f64), 0)
                ),
            ),
            (
                "insert throughput, MB/s after the warm-up".into(),
                format!(
                    "{} MB/s stored ({bpt:.0} B/transition), {} MB/s of protobuf",
                    mbs(sum.mean_after, bpt),
                    mbs(sum.mean_after, wire)
                ),
            ),
            (
                "insert throughput, per-second min / max after the warm-up".into(),
                format!(
                    "{} / {} transitions/s",
                    opt(sum.min_s, 0),
                    opt(sum.max_s, 0)
                ),
            ),
            (
                format!(
                    "insert-batch latency p50 / p90 / p99 / p99.9 / max (ms; {} batches after the warm-up)",
                    sum.batches_after
                ),
                format!(
                    "{} / {} / **{}** / {} / {}",
                    ms(sum.lat[0]),
                    ms(sum.lat[1]),
                    ms(sum.lat[2]),
                    ms(sum.lat[3]),
                    ms(sum.lat[4])
                ),
            ),
            (
                "insert-batch latency mean (ms); max including the warm-up".into(),
                format!("{}; {}", ms(sum.lat_mean_us), ms(sum.lat_all_max_us)),
            ),
            (
                "sampled by the learner during the load".into(),
                format!("{} transitions/s", opt(sum.sampled_per_s, 0)),
            ),
            (
                "learner updates during the load".into(),
                match (a.learner, sum.updates_per_s) {
                    (false, _) => "- (no learner)".into(),
                    (true, u) => format!(
                        "**{} updates/s** (first update at {} s)",
                        opt(u, 1),
                        opt(sum.first_update_t, 0)
                    ),
                },
            ),
            (
                "buffer fill at the end".into(),
                match sum.buffer_end {
                    Some(b) => format!(
                        "{b:.0} / {} ({:.1} %){}",
                        a.capacity,
                        100.0 * b / a.capacity as f64,
                        sum.full_at
                            .map_or_else(String::new, |t| format!(", full after {t:.0} s"))
                    ),
                    None => "-".into(),
                },
            ),
            (
                "replay-server RSS peak (`VmHWM`)".into(),
                format!(
                    "**{} MiB** (buffer columns: capacity x {bpt:.0} B = {:.1} MiB)",
                    mib(self.replay_hwm_kib),
                    a.capacity as f64 * bpt / (1 << 20) as f64
                ),
            ),
            (
                "learner RSS peak (`VmHWM`)".into(),
                if a.learner {
                    format!("**{} MiB**", mib(self.learner_hwm_kib))
                } else {
                    "-".into()
                },
            ),
            (
                "CPU used after the warm-up (cores): replay-server / learner / benchmark client"
                    .into(),
                format!(
                    "{} / {} / {}",
                    opt(sum.cpu[0], 2),
                    opt(sum.cpu[1], 2),
                    opt(sum.cpu[2], 2)
                ),
            ),
        ];
        for (k, v) in rows {
            writeln!(md, "| {k} | {v} |")?;
        }
        for (name, how) in &self.exits {
            writeln!(md, "| {name} after SIGTERM | {how} |")?;
        }
        writeln!(md, "\n## Memory and rates over time\n")?;
        writeln!(
            md,
            "Rates over the interval since the previous row; latency p99 of the batches acknowledged in that interval.\n"
        )?;
        writeln!(
            md,
            "| t (s) | inserted | buffer | fill | replay RSS (MiB) | learner RSS (MiB) | insert transitions/s | insert p99 (ms) | sampled/s | updates/s | CPU replay / learner / client |"
        )?;
        writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|")?;
        let s = &m.samples;
        let mut prev: Option<&Sample> = None;
        for i in self.table_rows() {
            let x = &s[i];
            let d = |f: fn(&Sample) -> Option<f64>| -> Option<f64> {
                let p = prev?;
                Some((f(x)? - f(p)?) / (x.t - p.t))
            };
            let p99 = prev.map(|p| {
                let mut v: Vec<u32> = m
                    .latencies
                    .iter()
                    .filter(|&&(at, _)| {
                        let t = f64::from(at) / 1e3;
                        t > p.t && t <= x.t
                    })
                    .map(|&(_, us)| us)
                    .collect();
                v.sort_unstable();
                quantile(&v, 0.99)
            });
            writeln!(
                md,
                "| {:.0} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} |",
                x.t,
                x.acked,
                opt(x.buffer_size, 0),
                x.buffer_size.map_or_else(
                    || "-".into(),
                    |b| format!("{:.0} %", 100.0 * b / a.capacity as f64)
                ),
                mib(x.replay_rss_kib),
                mib(x.learner_rss_kib),
                opt(d(|x| Some(x.acked as f64)), 0),
                opt(p99.map(|us| us / 1e3), 2),
                opt(d(|x| x.sampled_total), 0),
                opt(d(|x| x.updates_total), 1),
                opt(d(|x| x.replay_cpu_s), 2),
                opt(d(|x| x.learner_cpu_s), 2),
                opt(d(|x| x.bench_cpu_s), 2),
            )?;
            prev = Some(x);
        }
        if let Some(c) = self.during_checkpoints() {
            writeln!(md, "\n## During checkpoints\n")?;
            writeln!(
                md,
                "The replay-server checkpointed every {} s into the work folder (`--checkpoint-every-s`): each copies the rows inserted since the last one into its shadow copy, {} per hold of the buffer lock, then writes the copy to disk with the lock released. A batch counts as during a checkpoint when its time in flight overlaps one (start = end minus the server's reported duration). The table of checkpoints counts the holds in which the copying thread was descheduled (its involuntary context switches rose during the hold): such a hold lasts as long as the CPU takes to come back to it, not as long as its copy.\n",
                a.checkpoint_every_s,
                a.checkpoint_copy_kib_per_hold.map_or_else(
                    || "the server's default `checkpoint.copy_kib_per_hold`".to_owned(),
                    |k| format!("{k} KiB"),
                )
            )?;
            writeln!(md, "| metric | during checkpoints | outside |")?;
            writeln!(md, "|---|---|---|")?;
            writeln!(
                md,
                "| insert batches (after the warm-up) | {} | {} |",
                c.batches_during, c.batches_outside
            )?;
            writeln!(
                md,
                "| insert-batch latency p50 / p99 / max (ms) | {:.2} / **{:.2}** / {:.2} | {:.2} / {:.2} / {:.2} |",
                c.during_us[0] / 1e3,
                c.during_us[1] / 1e3,
                c.during_us[2] / 1e3,
                c.outside_us[0] / 1e3,
                c.outside_us[1] / 1e3,
                c.outside_us[2] / 1e3
            )?;
            writeln!(
                md,
                "| learner waiting for batches (s per s) | {} | {} |",
                opt(c.learner_wait_during, 3),
                opt(c.learner_wait_outside, 3)
            )?;
            writeln!(
                md,
                "\n| checkpoint | from (s) | to (s) | duration (s) | longest lock hold (ms) | lock holds | holds the copier was descheduled in |"
            )?;
            writeln!(md, "|---|---|---|---|---|---|---|")?;
            for (i, k) in c.checkpoints.iter().enumerate() {
                writeln!(
                    md,
                    "| {} | {:.1} | {:.1} | {:.2} | **{:.2}** | {:.0} | {:.0} |",
                    i + 1,
                    k.from_s,
                    k.to_s,
                    k.to_s - k.from_s,
                    k.lock_hold_s * 1e3,
                    k.lock_holds,
                    k.preempted_holds
                )?;
            }
        }
        writeln!(md, "\n## What it shows\n")?;
        writeln!(md, "{}", self.shows(&sum))?;
        Ok(md)
    }

    /// The short interpretation, from the numbers.
    fn shows(&self, sum: &Summary) -> String {
        let a = self.args;
        let s = &self.measured.samples;
        let bpt = self.bytes_per_transition();
        let cols_mib = a.capacity as f64 * bpt / (1 << 20) as f64;
        let mut p = String::new();
        let _ = write!(
            p,
            "{} concurrent streams pushed {} transitions/s ({} MB/s stored) into the replay-server{}; p99 of a {}-transition batch's round trip was {} ms with {} batches queued per stream. ",
            a.inserters,
            opt(sum.mean_after, 0),
            opt(sum.mean_after.map(|t| t * bpt / 1e6), 1),
            if a.learner {
                format!(
                    " while the learner sampled {} transitions/s ({} updates/s)",
                    opt(sum.sampled_per_s, 0),
                    opt(sum.updates_per_s, 1)
                )
            } else {
                String::new()
            },
            a.batch,
            opt(Some(sum.lat[2] / 1e3), 2),
            a.window
        );
        let rss_mib = |x: &Sample| x.replay_rss_kib.map(|k| k as f64 / 1024.0);
        let first = s.iter().find_map(|x| Some((x.buffer_size?, rss_mib(x)?)));
        let last = s
            .iter()
            .rev()
            .find_map(|x| Some((x.buffer_size?, rss_mib(x)?)));
        if let Some(full_at) = sum.full_at {
            let after: Vec<f64> = s
                .iter()
                .filter(|x| x.t >= full_at)
                .filter_map(rss_mib)
                .collect();
            let lo = after.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = after.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let _ = write!(
                p,
                "The replay-server's resident memory grew with the fill (its preallocated columns are zero pages until written) and, once the buffer was full at {full_at:.0} s, stayed between {lo:.0} and {hi:.0} MiB for the remaining {:.0} s while inserts kept overwriting the oldest transitions: capacity x {bpt:.0} B = {cols_mib:.0} MiB of columns plus {:.0} MiB of code, runtime and connection buffers. Memory is bounded by the capacity, not by the insert rate or the run's length. ",
                self.measured.load_s - full_at,
                lo - cols_mib,
            );
            if a.checkpoint_every_s > 0.0 {
                let _ = write!(
                    p,
                    "With checkpoints the top of that range is the checkpoints' shadow copy: from the first checkpoint on, a second {cols_mib:.0} MiB of columns that the rows are copied into before they are written ({hi:.0} MiB = twice the columns plus the rest). "
                );
            }
        } else if let (Some((b0, r0)), Some((b1, r1))) = (first, last) {
            let slope = if b1 > b0 {
                (r1 - r0) * f64::from(1 << 20) / (b1 - b0)
            } else {
                f64::NAN
            };
            let _ = write!(
                p,
                "The buffer did not fill in this run ({:.1} % at the end); the replay-server's resident memory grew by {} B per stored transition (storage is {bpt:.0} B: the preallocated columns are zero pages until written), so at capacity it tends to capacity x {bpt:.0} B = {cols_mib:.0} MiB plus overhead and no further. ",
                100.0 * b1 / a.capacity as f64,
                opt(Some(slope), 0),
            );
        }
        let _ = write!(
            p,
            "Nothing queues without bound on the way in: each stream has at most {} batches ({} KB) outstanding by the client's choice, the server reads a stream's next batch only after it has stored and acknowledged the previous one, and a sender that ignored acks would be held by HTTP/2 flow control (8 MiB per stream) rather than grow the server; more load shows up as latency. ",
            a.window,
            (a.window * self.measured.wire_bytes_per_batch).div_ceil(1000)
        );
        let [r, l, c] = sum.cpu;
        let cores = std::thread::available_parallelism().map_or(0, usize::from);
        let used: f64 = sum.cpu.iter().flatten().sum();
        let _ = write!(
            p,
            "{}: after the warm-up the replay-server used {} cores, the learner {} and the inserting client {} of the machine's {cores}{}.",
            if used >= 0.9 * cores as f64 {
                "The cores were the limit"
            } else {
                "CPU"
            },
            opt(r, 2),
            opt(l, 2),
            opt(c, 2),
            if used >= 0.9 * cores as f64 {
                " (the three processes compete for them, so the rates here are bound by CPU)"
            } else {
                ""
            }
        );
        p
    }

    fn json(&self) -> serde_json::Value {
        let sum = self.summary();
        let a = self.args;
        serde_json::json!({
            "command": self.command,
            "profile": if cfg!(debug_assertions) { "debug" } else { "release" },
            "cores": std::thread::available_parallelism().map_or(0, usize::from),
            "cpu_model": crate::sim::cpu_model(),
            "load_average_start": self.load_at_start,
            "load_average_end": self.load_at_end,
            "params": {
                "inserters": a.inserters, "batch": a.batch, "window": a.window,
                "seconds": a.seconds, "warmup_s": a.warmup, "capacity": a.capacity,
                "min_size_to_sample": a.min_size_to_sample, "learner": a.learner,
                "checkpoint_every_s": a.checkpoint_every_s,
                "checkpoint_writer_nice": a.checkpoint_writer_nice,
                "checkpoint_write_mb_per_s": a.checkpoint_write_mb_per_s,
                "checkpoint_copy_yields": a.checkpoint_copy_yields,
                "checkpoint_copy_kib_per_hold": a.checkpoint_copy_kib_per_hold,
                "algo": self.cfg.algo.name(), "threads": a.threads,
                "bytes_per_transition": self.measured.info.bytes_per_transition,
                "wire_bytes_per_batch": self.measured.wire_bytes_per_batch,
            },
            "summary": {
                "load_s": self.measured.load_s,
                "interrupted": self.measured.interrupted,
                "transitions_acked": sum.acked,
                "insert_per_s_mean_all": sum.mean_all,
                "insert_per_s_mean_after_warmup": sum.mean_after,
                "insert_per_s_min": sum.min_s,
                "insert_per_s_max": sum.max_s,
                "latency_batches": sum.batches_after,
                "latency_us_mean": sum.lat_mean_us,
                "latency_us_p50": sum.lat[0],
                "latency_us_p90": sum.lat[1],
                "latency_us_p99": sum.lat[2],
                "latency_us_p999": sum.lat[3],
                "latency_us_max": sum.lat[4],
                "sampled_per_s": sum.sampled_per_s,
                "learner_updates_per_s": sum.updates_per_s,
                "buffer_size_end": sum.buffer_end,
                "buffer_full_at_s": sum.full_at,
                "replay_rss_peak_kib": self.replay_hwm_kib,
                "learner_rss_peak_kib": self.learner_hwm_kib,
                "cpu_cores_replay": sum.cpu[0],
                "cpu_cores_learner": sum.cpu[1],
                "cpu_cores_client": sum.cpu[2],
                "exits": self.exits,
            },
            "during_checkpoints": self.during_checkpoints(),
            "samples": self.measured.samples,
        })
    }
}
