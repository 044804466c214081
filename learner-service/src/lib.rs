//! `acrnav-learner-service`: the learner process of the distributed run. It keeps a few sampled
//! batches in flight from the replay-server (`Replay.SampleStream`), applies the updates of the
//! `acrnav-learner` library (DDPG, TD3, ACR-TD3 or SAC, tch on CPU), publishes the policy every
//! `distributed.publish_every` updates (a `Policy.Watch` stream for any host, iceoryx2 for this
//! host), checkpoints (agent weights, optimiser moments, RNG state, policy version) and resumes
//! from its checkpoint, and serves monitoring (`acrnav.v1.Monitor`, `grpc.health.v1`, reflection).
//!
//! Threads: the updates run on their own OS thread (tch is synchronous); the tokio runtime carries
//! the sampling stream, the gRPC servers and the watch streams.
//!
//! Resume: `<out>/learner/` holds `agent.safetensors`, `agent.json` and `learner.json` (policy
//! version, updates), written as one set through `learner.new/` and `learner.old/`, every step
//! flushed to disk before the next (`acrnav_learner::fsio::CheckpointDir`: a kill or a power cut
//! at any point leaves one complete set, which is used); temporary files a crash left behind are
//! removed at start. A restarted learner loads them, republishes its policy
//! under the same version, reports what it resumed (`resumed_*` gauges) and continues; what is
//! lost is the updates since the last checkpoint (`--checkpoint-every-s`, and always at a clean
//! stop). A failed periodic checkpoint (disk full) is logged and counted
//! (`checkpoint_failures_total`); training goes on and the previous checkpoint stays. An
//! unreadable checkpoint stops the start with the file named, instead of starting over on it.
//!
//! Operations (`acrnav-ops`): TLS and the shared token on the server and on the replay client,
//! Prometheus metrics (`--metrics-listen`), plaintext health for probes (`--health-listen`);
//! the sampling stream reconnects with backoff, and HTTP/2 keep-alive notices a dead
//! replay-server.
//!
//! # Layout
//! - [`LearnerArgs`]: the flags; [`run`]: the process.
//! - `PolicyService`, `MonitorService`: the gRPC services; `train_loop`: the update thread.

use std::collections::{HashMap, HashSet};
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acrnav_learner::fsio::{self, write_atomic};
use acrnav_learner::train::TrainConfig;
use acrnav_learner::{Agent, TensorBatch, UpdateStats};
use acrnav_proto::shm::{ShmLimits, ShmPolicyPublisher};
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::monitor_server::{Monitor, MonitorServer};
use acrnav_proto::v1::policy_server::{Policy, PolicyServer};
use acrnav_proto::v1::replay_client::ReplayClient;
use acrnav_proto::v1::{
    ActorReport, ActorReportAck, ActorStatus, GetPolicyRequest, PolicyWeights, SampleStreamRequest,
    SampledBatch, Stats, StatsRequest, WatchPolicyRequest,
};
use anyhow::Context as _;
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};
use tracing::{debug, info, warn};

/// Action dimension (v, omega) as the wire formats carry it; defined by the simulator.
const ACT_DIM: u32 = acrnav_learner::agent::ACT_DIM as u32;
/// An actor that reported within this is active: the count is what actors pace by, so a
/// Deployment scaled up or down re-divides the learner's budget within seconds.
const ACTIVE_ACTOR_WINDOW: Duration = Duration::from_secs(10);
/// How often the learner asks the replay-server which actors inserted transitions lately.
const INSERTERS_POLL: Duration = Duration::from_secs(2);

/// The learner's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "learner",
    about = "acrnav learner: replay batches in, updates, versioned policies out"
)]
pub struct LearnerArgs {
    /// The run's training config (TOML: algo, seed, `[agent]`, `[train]`, `[distributed]`, `[env]`).
    #[arg(long)]
    pub config: PathBuf,
    /// The replay-server's gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub replay: String,
    /// gRPC address to serve `Policy`, `Monitor`, health and reflection on (port 0 = any).
    #[arg(long, default_value = "127.0.0.1:50052")]
    pub listen: SocketAddr,
    /// Write the bound address to this file.
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
    /// The iceoryx2 run name (policy service `acrnav/<run>/policy`).
    #[arg(long, default_value = "acrnav")]
    pub run: String,
    /// Do not publish policies over shared memory.
    #[arg(long)]
    pub no_shm: bool,
    /// Run directory: `learner/` (checkpoint), `learner-metrics.jsonl`, `policy.safetensors`.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many updates in total (0 = until stopped).
    #[arg(long, default_value_t = 0)]
    pub max_updates: u64,
    /// Checkpoint every this many seconds (0 = only at the end; default:
    /// `distributed.learner_checkpoint_every_s` of the config).
    #[arg(long)]
    pub checkpoint_every_s: Option<f64>,
    /// Shared-memory limits: the number of actors the services are sized for (default: `distributed.actors`).
    #[arg(long)]
    pub max_actors: Option<usize>,
    /// TLS, token, metrics and probe listeners.
    #[command(flatten)]
    pub ops: acrnav_ops::OpsArgs,
}

/// What `learner.json` holds next to the agent checkpoint.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct LearnerState {
    /// Last published policy version.
    pub policy_version: u64,
    /// Updates done.
    pub updates: u64,
    /// Batches received.
    pub batches: u64,
}

#[derive(Debug, Clone)]
struct ActorSeen {
    policy_version: u64,
    env_steps: u64,
    episodes: u64,
    seen: Instant,
}

/// What a restarted learner found in its checkpoint (reported in monitoring).
#[derive(Debug, Clone, Copy)]
struct Resumed {
    updates: u64,
    policy_version: u64,
    actor_opt_steps: i64,
    critic_opt_steps: i64,
}

#[derive(Debug, Default, Clone, Copy)]
struct Losses {
    critic: f64,
    q_mean: f64,
    actor: Option<f64>,
    actor_q: Option<f64>,
    smooth: Option<f64>,
    obstacle: Option<f64>,
    boundary: Option<f64>,
    alpha: Option<f64>,
}

#[derive(Debug, Default)]
struct Shared {
    updates: AtomicU64,
    batches: AtomicU64,
    version: AtomicU64,
    checkpoints: AtomicU64,
    checkpoint_failures: AtomicU64,
    resumed: Mutex<Option<Resumed>>,
    sample_errors: AtomicU64,
    bad_batches: AtomicU64,
    replay_inserted: AtomicU64,
    waiting_ns: AtomicU64,
    losses: Mutex<Losses>,
    rate: Mutex<RateMeter>,
    actors: Mutex<HashMap<String, ActorSeen>>,
    inserters: Mutex<Option<Inserters>>,
}

/// The actor ids the replay-server saw inserting within [`ACTIVE_ACTOR_WINDOW`], as of a poll.
#[derive(Debug)]
struct Inserters {
    at: Instant,
    ids: HashSet<String>,
}

/// The actors the others pace by: those that reported within [`ACTIVE_ACTOR_WINDOW`] and, while
/// the replay-server's view is fresh (polled within the window), that it saw inserting in it
/// too, so that a client reporting made-up ids (with the token) cannot divide the honest
/// actors' budget. Without a fresh view (the replay-server unreachable) the reports alone count.
fn count_active(
    actors: &HashMap<String, ActorSeen>,
    inserters: Option<&Inserters>,
    now: Instant,
) -> usize {
    let fresh = inserters.filter(|i| now.saturating_duration_since(i.at) <= ACTIVE_ACTOR_WINDOW);
    actors
        .iter()
        .filter(|(_, a)| now.saturating_duration_since(a.seen) <= ACTIVE_ACTOR_WINDOW)
        .filter(|(id, _)| fresh.is_none_or(|i| i.ids.contains(*id)))
        .count()
}

/// A rate (updates per second) from a monotone counter, over windows of at least
/// [`RateMeter::WINDOW`]. Invariant: the stamped count never decreases, and a count below the
/// stamp (a reader that loaded it before another reader stamped) reads as no progress, never as
/// an underflow.
#[derive(Debug, Default)]
struct RateMeter {
    rate: f64,
    stamp: Option<(Instant, u64)>,
}

impl RateMeter {
    const WINDOW: Duration = Duration::from_millis(500);

    /// The rate after seeing `count` at `now`.
    fn observe(&mut self, now: Instant, count: u64) -> f64 {
        let Some((t, u)) = self.stamp else {
            self.stamp = Some((now, count));
            return self.rate;
        };
        let dt = now.saturating_duration_since(t);
        if dt >= Self::WINDOW {
            self.rate = count.saturating_sub(u) as f64 / dt.as_secs_f64();
            self.stamp = Some((now, count.max(u)));
        }
        self.rate
    }
}

/// Runs the learner until `shutdown` completes or `max_updates` is reached; always ends with a
/// checkpoint and `policy.safetensors`.
pub async fn run(args: LearnerArgs, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading the config {}", args.config.display()))?;
    let cfg = TrainConfig::from_toml_str(&text, &args.config.display().to_string())?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the run directory {}", args.out.display()))?;
    let stale = fsio::remove_stale_temps(&args.out)?;
    if stale > 0 {
        info!(stale, dir = %args.out.display(), "removed temporary files a crash left behind");
    }
    let (mut agent, state) = match load_checkpoint(&args.out)? {
        Some((agent, state)) => {
            info!(
                updates = state.updates,
                version = state.policy_version,
                "resumed from the checkpoint"
            );
            (agent, state)
        }
        None => {
            let agent = Agent::new(cfg.algo, cfg.agent.clone(), cfg.layout(), cfg.seed)?;
            (agent, LearnerState::default())
        }
    };
    agent.set_env_config(cfg.env.clone());
    let obs_dim = cfg.layout().obs_dim() as u32;
    let shared = Arc::new(Shared::default());
    if state.updates > 0 || state.policy_version > 0 {
        let (actor_opt_steps, critic_opt_steps) = agent.optimizer_steps();
        *shared.resumed.lock().expect("resumed") = Some(Resumed {
            updates: state.updates,
            policy_version: state.policy_version,
            actor_opt_steps,
            critic_opt_steps,
        });
    }
    shared.updates.store(state.updates, Ordering::Relaxed);
    shared.batches.store(state.batches, Ordering::Relaxed);
    shared
        .version
        .store(state.policy_version, Ordering::Relaxed);
    let (policy_tx, policy_rx) = watch::channel::<Option<Arc<PolicyWeights>>>(None);
    if state.policy_version > 0 {
        let bytes = agent.policy_bytes()?;
        policy_tx.send_replace(Some(Arc::new(PolicyWeights {
            version: state.policy_version,
            learner_step: state.updates,
            safetensors: bytes,
            obs_dim,
            act_dim: ACT_DIM,
        })));
    }

    let mut ops = acrnav_ops::Ops::bind(&args.ops)
        .await
        .context("TLS, token and side listeners")?;
    let security = Arc::new(ops.security.clone());
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("binding {}", args.listen))?;
    let addr = listener.local_addr()?;
    if let Some(f) = &args.addr_file {
        write_atomic(f, addr.to_string().as_bytes())?;
    }
    info!(%addr, algo = cfg.algo.name(), "learner serving");
    let stop = Arc::new(AtomicBool::new(false));
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<PolicyServer<PolicyService>>()
        .await;
    health_reporter
        .set_serving::<MonitorServer<MonitorService>>()
        .await;
    let reflection = acrnav_ops::reflection(&[
        acrnav_proto::v1::policy_server::SERVICE_NAME,
        acrnav_proto::v1::monitor_server::SERVICE_NAME,
    ])
    .context("building the reflection service")?;
    let policy_service = PolicyService {
        latest: policy_rx.clone(),
        shared: shared.clone(),
    };
    let monitor = MonitorService {
        shared: shared.clone(),
        started: Instant::now(),
        algo: cfg.algo.name().to_owned(),
    };
    let side_stop = tokio_util::sync::CancellationToken::new();
    let side = ops.spawn_side_servers(monitor.clone(), health.clone(), &side_stop);
    let server_stop = stop.clone();
    let server = tokio::spawn(
        ops.security
            .server(addr)?
            .add_service(health)
            .add_service(reflection)
            .add_service(
                PolicyServer::new(policy_service)
                    .max_encoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES),
            )
            .add_service(MonitorServer::new(monitor))
            .serve_with_incoming_shutdown(acrnav_ops::incoming(listener), wait_flag(server_stop)),
    );

    let prefetch = cfg.distributed.prefetch as usize;
    let (batch_tx, batch_rx) = std::sync::mpsc::sync_channel::<SampledBatch>(prefetch);
    let sampler = tokio::spawn(sample_loop(
        security.clone(),
        args.replay.clone(),
        cfg.agent.batch_size as u32,
        cfg.distributed.prefetch,
        batch_tx,
        shared.clone(),
        stop.clone(),
    ));
    let poller = tokio::spawn(inserters_loop(
        security,
        args.replay.clone(),
        shared.clone(),
        stop.clone(),
    ));
    let limits = ShmLimits::for_actors(args.max_actors.unwrap_or(cfg.distributed.actors).max(1));
    let t = TrainThread {
        agent,
        cfg: cfg.clone(),
        obs_dim: obs_dim as usize,
        shared: shared.clone(),
        policy_tx,
        stop: stop.clone(),
        batches: batch_rx,
        out: args.out.clone(),
        shm: (!args.no_shm).then(|| (args.run.clone(), limits)),
        max_updates: args.max_updates,
        checkpoint_every: Duration::from_secs_f64(
            args.checkpoint_every_s
                .unwrap_or(cfg.distributed.learner_checkpoint_every_s)
                .max(0.0),
        ),
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let trainer = std::thread::Builder::new()
        .name("update".into())
        .spawn(move || {
            let r = t.run();
            let _ = done_tx.send(());
            r
        })?;
    tokio::select! {
        () = shutdown => info!("stop requested"),
        _ = done_rx => info!("update loop ended"),
    }
    stop.store(true, Ordering::SeqCst);
    let result = tokio::task::spawn_blocking(move || trainer.join())
        .await?
        .map_err(|_| anyhow::anyhow!("the update thread panicked"))?;
    sampler.abort();
    poller.abort();
    // Graceful, but bounded: a client that keeps its connection open must not hold us up.
    let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
    side_stop.cancel();
    for t in side {
        let _ = t.await;
    }
    info!(
        updates = shared.updates.load(Ordering::Relaxed),
        version = shared.version.load(Ordering::Relaxed),
        "learner stopped"
    );
    result
}

async fn wait_flag(flag: Arc<AtomicBool>) {
    while !flag.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Polls the replay-server's `Monitor/GetStats` every [`INSERTERS_POLL`] for the actors it saw
/// inserting within [`ACTIVE_ACTOR_WINDOW`] (see [`count_active`]); reconnects with backoff.
async fn inserters_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
) {
    let Ok(endpoint) = security.endpoint(&addr) else {
        return; // sample_loop reports the bad address
    };
    while !stop.load(Ordering::SeqCst) {
        let Ok(channel) = acrnav_ops::client::connect_with_backoff(&endpoint, None, || {
            stop.load(Ordering::SeqCst)
        })
        .await
        else {
            return;
        };
        let mut client = MonitorClient::new(security.channel(channel));
        while !stop.load(Ordering::SeqCst) {
            match client.get_stats(StatsRequest {}).await {
                Ok(r) => {
                    let window = ACTIVE_ACTOR_WINDOW.as_secs_f64();
                    let ids = r
                        .into_inner()
                        .actors
                        .into_iter()
                        .filter(|a| a.seconds_since_seen <= window)
                        .map(|a| a.actor_id)
                        .collect();
                    *shared
                        .inserters
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(Inserters {
                        at: Instant::now(),
                        ids,
                    });
                }
                Err(status) => {
                    debug!(%status, "replay-server stats unavailable; actors count by reports alone");
                    break;
                }
            }
            tokio::time::sleep(INSERTERS_POLL).await;
        }
        tokio::time::sleep(INSERTERS_POLL).await;
    }
}

async fn sample_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    batch_size: u32,
    prefetch: u32,
    tx: std::sync::mpsc::SyncSender<SampledBatch>,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
) {
    let endpoint = match security.endpoint(&addr) {
        Ok(e) => e,
        Err(e) => {
            warn!(%addr, error = %e, "cannot connect to the replay-server");
            return;
        }
    };
    while !stop.load(Ordering::SeqCst) {
        let channel = match acrnav_ops::client::connect_with_backoff(&endpoint, None, || {
            stop.load(Ordering::SeqCst)
        })
        .await
        {
            Ok(c) => security.channel(c),
            Err(e) => {
                debug!(%addr, error = %e, "stopped connecting to the replay-server");
                return;
            }
        };
        let mut client =
            ReplayClient::new(channel).max_decoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES);
        let mut stream = match client
            .sample_stream(SampleStreamRequest {
                batch_size,
                prefetch,
                max_batches: 0,
            })
            .await
        {
            Ok(s) => s.into_inner(),
            Err(status) => {
                shared.sample_errors.fetch_add(1, Ordering::Relaxed);
                if status.code() == tonic::Code::Unauthenticated {
                    tracing::error!(%status, "the replay-server refused our token; retrying in 5 s");
                    tokio::time::sleep(Duration::from_secs(5)).await;
                } else {
                    debug!(%status, "sample stream refused; retrying");
                    tokio::time::sleep(Duration::from_millis(500)).await;
                }
                continue;
            }
        };
        loop {
            match stream.message().await {
                Ok(Some(b)) => {
                    shared
                        .replay_inserted
                        .store(b.total_inserted, Ordering::Relaxed);
                    // The update thread drains the channel; block this task, not the runtime.
                    let tx = tx.clone();
                    match tokio::task::spawn_blocking(move || tx.send(b).is_ok()).await {
                        Ok(true) => {}
                        _ => return,
                    }
                }
                Ok(None) => break,
                Err(status) => {
                    shared.sample_errors.fetch_add(1, Ordering::Relaxed);
                    warn!(%status, "sample stream failed; reconnecting");
                    break;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

struct TrainThread {
    agent: Agent,
    cfg: TrainConfig,
    obs_dim: usize,
    shared: Arc<Shared>,
    policy_tx: watch::Sender<Option<Arc<PolicyWeights>>>,
    stop: Arc<AtomicBool>,
    batches: std::sync::mpsc::Receiver<SampledBatch>,
    out: PathBuf,
    shm: Option<(String, ShmLimits)>,
    max_updates: u64,
    checkpoint_every: Duration,
}

impl TrainThread {
    fn run(mut self) -> anyhow::Result<()> {
        let shm = match &self.shm {
            Some((run, limits)) => Some(
                ShmPolicyPublisher::new(run, "learner", limits)
                    .context("opening the shared-memory policy service")?,
            ),
            None => None,
        };
        let current = self.policy_tx.borrow().clone();
        if let Some(p) = &shm
            && let Some(w) = current
        {
            p.publish(
                w.version,
                w.learner_step,
                w.obs_dim,
                w.act_dim,
                &w.safetensors,
            )?;
        }
        let metrics_path = self.out.join("learner-metrics.jsonl");
        let mut metrics = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&metrics_path)
            .with_context(|| format!("opening {}", metrics_path.display()))?;
        let mut last_ck = Instant::now();
        let mut last_log = Instant::now();
        let mut window: Vec<UpdateStats> = Vec::new();
        let mut last_conn = Instant::now();
        loop {
            if self.stop.load(Ordering::SeqCst) {
                break;
            }
            let updates = self.shared.updates.load(Ordering::Relaxed);
            if self.max_updates > 0 && updates >= self.max_updates {
                break;
            }
            if let Some(p) = &shm
                && last_conn.elapsed() >= Duration::from_millis(200)
            {
                last_conn = Instant::now();
                let _ = p.update_connections();
            }
            let waited = Instant::now();
            let b = match self.batches.recv_timeout(Duration::from_millis(100)) {
                Ok(b) => b,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            };
            self.shared
                .waiting_ns
                .fetch_add(waited.elapsed().as_nanos() as u64, Ordering::Relaxed);
            if b.obs_dim as usize != self.obs_dim || b.act_dim != ACT_DIM {
                self.shared.bad_batches.fetch_add(1, Ordering::Relaxed);
                warn!(
                    obs_dim = b.obs_dim,
                    act_dim = b.act_dim,
                    "batch of the wrong dimensions"
                );
                continue;
            }
            let batch = match TensorBatch::from_slices(
                &b.obs,
                &b.actions,
                &b.rewards,
                &b.next_obs,
                &b.terminated,
                self.obs_dim,
            ) {
                Ok(t) => t,
                Err(e) => {
                    self.shared.bad_batches.fetch_add(1, Ordering::Relaxed);
                    warn!(error = %e, "refused a batch");
                    continue;
                }
            };
            self.shared.batches.fetch_add(1, Ordering::Relaxed);
            let stats = self.agent.update(&batch);
            let updates = self.shared.updates.fetch_add(1, Ordering::Relaxed) + 1;
            self.record(&stats);
            window.push(stats);
            if updates.is_multiple_of(self.cfg.distributed.publish_every) {
                self.publish(shm.as_ref())?;
            }
            if last_log.elapsed() >= Duration::from_secs(5) {
                last_log = Instant::now();
                self.log(&mut metrics, &window)?;
                window.clear();
            }
            if !self.checkpoint_every.is_zero() && last_ck.elapsed() >= self.checkpoint_every {
                last_ck = Instant::now();
                // Training goes on; the previous checkpoint stays in place.
                if let Err(e) = self.checkpoint() {
                    self.shared
                        .checkpoint_failures
                        .fetch_add(1, Ordering::Relaxed);
                    warn!(
                        error = format!("{e:#}"),
                        "checkpoint failed; the previous one is kept"
                    );
                }
            }
        }
        if self.shared.updates.load(Ordering::Relaxed) > 0 {
            self.publish(shm.as_ref())?;
        }
        self.checkpoint()?;
        Ok(())
    }

    fn record(&self, s: &UpdateStats) {
        let mut l = self.shared.losses.lock().expect("losses");
        l.critic = s.critic_loss;
        l.q_mean = s.q_mean;
        l.actor = s.actor_loss.or(l.actor);
        l.actor_q = s.actor_q_loss.or(l.actor_q);
        l.smooth = s.acr_smooth.or(l.smooth);
        l.obstacle = s.acr_obstacle.or(l.obstacle);
        l.boundary = s.acr_boundary.or(l.boundary);
        l.alpha = s.alpha.or(l.alpha);
    }

    fn publish(&self, shm: Option<&ShmPolicyPublisher>) -> anyhow::Result<()> {
        let bytes = self.agent.policy_bytes()?;
        let version = self.shared.version.fetch_add(1, Ordering::Relaxed) + 1;
        let step = self.shared.updates.load(Ordering::Relaxed);
        if let Some(p) = shm
            && let Err(e) = p.publish(version, step, self.obs_dim as u32, ACT_DIM, &bytes)
        {
            warn!(error = %e, "publishing the policy over shared memory failed");
        }
        self.policy_tx.send_replace(Some(Arc::new(PolicyWeights {
            version,
            learner_step: step,
            safetensors: bytes,
            obs_dim: self.obs_dim as u32,
            act_dim: ACT_DIM,
        })));
        Ok(())
    }

    fn log(&self, out: &mut std::fs::File, window: &[UpdateStats]) -> anyhow::Result<()> {
        use std::io::Write as _;
        if window.is_empty() {
            return Ok(());
        }
        let mean = |f: &dyn Fn(&UpdateStats) -> Option<f64>| {
            let v: Vec<f64> = window.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let line = serde_json::json!({
            "updates": self.shared.updates.load(Ordering::Relaxed),
            "policy_version": self.shared.version.load(Ordering::Relaxed),
            "replay_inserted": self.shared.replay_inserted.load(Ordering::Relaxed),
            "critic_loss": mean(&|s| Some(s.critic_loss)),
            "q_mean": mean(&|s| Some(s.q_mean)),
            "actor_loss": mean(&|s| s.actor_loss),
            "acr_smooth": mean(&|s| s.acr_smooth),
            "acr_obstacle": mean(&|s| s.acr_obstacle),
            "acr_boundary": mean(&|s| s.acr_boundary),
            "alpha": mean(&|s| s.alpha),
        });
        writeln!(out, "{line}").context("writing learner metrics")?;
        Ok(())
    }

    /// Writes the checkpoint as one set (agent, then `learner.json` as its marker) through
    /// `learner.new/` and `learner.old/`, each step flushed to disk before the next
    /// ([`fsio::CheckpointDir`]): a kill or a power cut at any point leaves one complete set, and
    /// a failure (disk full) leaves the previous checkpoint as it was.
    fn checkpoint(&self) -> anyhow::Result<()> {
        let state = LearnerState {
            policy_version: self.shared.version.load(Ordering::Relaxed),
            updates: self.shared.updates.load(Ordering::Relaxed),
            batches: self.shared.batches.load(Ordering::Relaxed),
        };
        let json = serde_json::to_string_pretty(&state)?;
        let ck = checkpoint_dir(&self.out);
        ck.write(
            |dir| {
                self.agent.save(dir)?;
                Ok::<_, acrnav_learner::LearnerError>(fsio::write_atomic(
                    &dir.join(LEARNER_STATE),
                    json.as_bytes(),
                )?)
            },
            &mut fsio::no_failpoint,
        )
        .with_context(|| format!("writing the learner checkpoint {}", ck.path().display()))?;
        self.agent
            .export_policy(&self.out.join("policy.safetensors"))
            .context("exporting the policy")?;
        self.shared.checkpoints.fetch_add(1, Ordering::Relaxed);
        debug!(updates = state.updates, "checkpoint written");
        Ok(())
    }
}

/// The file that completes a learner checkpoint set (written last).
const LEARNER_STATE: &str = "learner.json";

/// `<out>/learner/`, a set marked complete by [`LEARNER_STATE`].
fn checkpoint_dir(out: &std::path::Path) -> fsio::CheckpointDir {
    fsio::CheckpointDir::new(out.join("learner"), LEARNER_STATE)
}

/// The newest complete checkpoint (`<out>/learner/`, else `<out>/learner.old/` after a crash
/// inside the swap); `None` when there is none. A checkpoint that exists but cannot be read is
/// an error naming the file: the learner does not start over from scratch on top of it.
fn load_checkpoint(out: &std::path::Path) -> anyhow::Result<Option<(Agent, LearnerState)>> {
    let ck = checkpoint_dir(out);
    let Some(dir) = ck.newest()? else {
        return Ok(None);
    };
    if dir != ck.path() {
        warn!(dir = %dir.display(), "using the previous checkpoint (the newest was not complete)");
    }
    let agent = Agent::load(&dir)
        .with_context(|| format!("loading the learner checkpoint {}", dir.display()))?;
    let path = dir.join(LEARNER_STATE);
    let state: LearnerState = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("parsing {}", path.display()))?;
    Ok(Some((agent, state)))
}

#[derive(Debug)]
struct PolicyService {
    latest: watch::Receiver<Option<Arc<PolicyWeights>>>,
    shared: Arc<Shared>,
}

#[tonic::async_trait]
impl Policy for PolicyService {
    async fn get_latest(
        &self,
        _request: Request<GetPolicyRequest>,
    ) -> Result<Response<PolicyWeights>, Status> {
        match self.latest.borrow().clone() {
            Some(w) => Ok(Response::new((*w).clone())),
            None => Err(Status::unavailable("no policy published yet")),
        }
    }

    type WatchStream = ReceiverStream<Result<PolicyWeights, Status>>;

    async fn watch(
        &self,
        request: Request<WatchPolicyRequest>,
    ) -> Result<Response<Self::WatchStream>, Status> {
        let req = request.into_inner();
        let mut rx = self.latest.clone();
        let (tx, out) = mpsc::channel(2);
        tokio::spawn(async move {
            let mut sent = req.after_version;
            loop {
                let w = rx.borrow_and_update().clone();
                if let Some(w) = w
                    && w.version > sent
                {
                    sent = w.version;
                    if tx.send(Ok((*w).clone())).await.is_err() {
                        return;
                    }
                }
                if rx.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(out)))
    }

    async fn report(
        &self,
        request: Request<ActorReport>,
    ) -> Result<Response<ActorReportAck>, Status> {
        let r = request.into_inner();
        if r.actor_id.is_empty() || r.actor_id.len() > 128 {
            return Err(Status::invalid_argument(
                "actor_id must be 1 to 128 bytes long",
            ));
        }
        let active = {
            let mut actors = self
                .shared
                .actors
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            // Capped like the replay-server's table: made-up ids cannot grow it without bound.
            acrnav_ops::limits::make_room(
                &mut actors,
                acrnav_ops::limits::MAX_TRACKED_ACTORS,
                &r.actor_id,
                |a| a.seen,
            );
            actors.insert(
                r.actor_id,
                ActorSeen {
                    policy_version: r.policy_version,
                    env_steps: r.env_steps,
                    episodes: r.episodes,
                    seen: Instant::now(),
                },
            );
            let inserters = self
                .shared
                .inserters
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            count_active(&actors, inserters.as_ref(), Instant::now())
        };
        Ok(Response::new(ActorReportAck {
            latest_version: self.shared.version.load(Ordering::Relaxed),
            active_actors: u32::try_from(active).unwrap_or(u32::MAX),
        }))
    }
}

#[derive(Debug, Clone)]
struct MonitorService {
    shared: Arc<Shared>,
    started: Instant,
    algo: String,
}

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_stats(&self, _request: Request<StatsRequest>) -> Result<Response<Stats>, Status> {
        let s = &self.shared;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64;
        let up = self.started.elapsed().as_secs_f64();
        // The count is read under the meter's lock, so concurrent callers stamp in order.
        let (updates, rate) = {
            let mut meter = s
                .rate
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let updates = s.updates.load(Ordering::Relaxed);
            (updates, meter.observe(Instant::now(), updates))
        };
        let version = s.version.load(Ordering::Relaxed);
        let l = *s.losses.lock().expect("losses");
        let mut gauges: HashMap<String, f64> = [
            ("learner_step", updates as f64),
            ("policy_version", version as f64),
            ("updates_per_s", rate),
            ("loss_critic", l.critic),
            ("q_mean", l.q_mean),
            ("replay_inserted", get(&s.replay_inserted)),
            ("waiting_for_batches_s", get(&s.waiting_ns) * 1e-9),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        if let Some(r) = *s.resumed.lock().expect("resumed") {
            gauges.insert("resumed_updates".into(), r.updates as f64);
            gauges.insert("resumed_policy_version".into(), r.policy_version as f64);
            gauges.insert("resumed_actor_opt_steps".into(), r.actor_opt_steps as f64);
            gauges.insert("resumed_critic_opt_steps".into(), r.critic_opt_steps as f64);
        }
        for (k, v) in [
            ("loss_actor", l.actor),
            ("loss_actor_q", l.actor_q),
            ("loss_acr_smooth", l.smooth),
            ("loss_acr_obstacle", l.obstacle),
            ("loss_acr_boundary", l.boundary),
            ("sac_alpha", l.alpha),
        ] {
            if let Some(v) = v {
                gauges.insert(k.to_owned(), v);
            }
        }
        let counters = [
            ("updates_total", updates as f64),
            ("batches_total", get(&s.batches)),
            ("policy_versions_total", version as f64),
            ("checkpoints_total", get(&s.checkpoints)),
            ("checkpoint_failures_total", get(&s.checkpoint_failures)),
            ("sample_errors_total", get(&s.sample_errors)),
            ("bad_batches_total", get(&s.bad_batches)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        let actors = s
            .actors
            .lock()
            .expect("actors")
            .iter()
            .map(|(id, a)| ActorStatus {
                actor_id: id.clone(),
                policy_version: a.policy_version,
                policy_lag: version.saturating_sub(a.policy_version),
                transitions: a.env_steps,
                episodes: a.episodes,
                seconds_since_seen: a.seen.elapsed().as_secs_f64(),
            })
            .collect();
        Ok(Response::new(Stats {
            component: "learner".into(),
            instance: "learner".into(),
            uptime_s: up,
            counters,
            gauges,
            labels: [("algo".to_owned(), self.algo.clone())]
                .into_iter()
                .collect(),
            actors,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_actors_the_replay_server_saw_inserting_count_while_its_view_is_fresh() {
        let now = Instant::now();
        let seen = |ago: u64| ActorSeen {
            policy_version: 0,
            env_steps: 0,
            episodes: 0,
            seen: now - Duration::from_secs(ago),
        };
        let mut actors = HashMap::new();
        actors.insert("actor-0".to_owned(), seen(1));
        actors.insert("actor-1".to_owned(), seen(2));
        actors.insert("actor-9".to_owned(), seen(30)); // went quiet
        for i in 0..100 {
            actors.insert(format!("made-up-{i}"), seen(0)); // reports, never inserts
        }
        assert_eq!(count_active(&actors, None, now), 102, "reports alone");
        let view = |ago: u64| Inserters {
            at: now - Duration::from_secs(ago),
            ids: ["actor-0", "actor-1", "actor-9"]
                .map(str::to_owned)
                .into_iter()
                .collect(),
        };
        assert_eq!(count_active(&actors, Some(&view(1)), now), 2);
        // A stale view (the replay-server unreachable for longer than the window) is ignored.
        assert_eq!(count_active(&actors, Some(&view(60)), now), 102);
    }

    #[test]
    fn rate_meter_never_underflows_when_readers_race() {
        let t0 = Instant::now();
        let mut m = RateMeter::default();
        assert_eq!(m.observe(t0, 100), 0.0);
        // Within the window: no new rate.
        assert_eq!(m.observe(t0 + Duration::from_millis(100), 150), 0.0);
        let r = m.observe(t0 + Duration::from_secs(1), 200);
        assert!((r - 100.0).abs() < 1e-9, "{r}");
        // A reader that loaded the count before the last stamp: no progress, not 2^64.
        let r = m.observe(t0 + Duration::from_secs(2), 150);
        assert_eq!(r, 0.0);
        // The stamp kept the larger count.
        let r = m.observe(t0 + Duration::from_secs(3), 260);
        assert!((r - 60.0).abs() < 1e-9, "{r}");
        // A clock reading before the stamp is a zero window, not a panic.
        assert!((m.observe(t0, 300) - 60.0).abs() < 1e-9);
    }
}
