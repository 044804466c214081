//! The actor process: flags, transports, policy swaps, pacing and monitoring.
//!
//! Threads: the collection loop runs on its own OS thread (the simulator and tch are
//! synchronous, and the iceoryx2 ports live there); the tokio runtime carries the gRPC insert
//! stream, the policy watch stream, the reports to the learner and the monitoring server.
//!
//! Clients use `acrnav-ops`: TLS (`--tls-ca`) and the shared token, connect timeouts, backoff
//! and HTTP/2 keep-alive; a refused token is logged as an error and retried every 5 s.

use std::collections::VecDeque;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acrnav_learner::PolicyNet;
use acrnav_learner::train::{TrainConfig, Transport};
use acrnav_proto::shm::{
    BatchInfo, ShmLimits, ShmPolicySubscriber, ShmTransitionPublisher, cleanup_stale,
};
use acrnav_proto::v1::monitor_server::{Monitor, MonitorServer};
use acrnav_proto::v1::policy_client::PolicyClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use acrnav_proto::v1::{
    ActorReport, EpisodeSummary, Outcome as PbOutcome, Stats, StatsRequest, TransitionBatch,
    WatchPolicyRequest,
};
use acrnav_sim::{EnvConfig, Outcome, Scenario};
use anyhow::Context as _;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tracing::{debug, info, warn};

use crate::collector::{ACT_DIM, Collector, PendingBatch};

/// The actor-worker's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "actor-worker",
    about = "acrnav actor: simulators + policy inference, transitions to the replay-server"
)]
pub struct WorkerArgs {
    /// The run's training config (TOML: scenario, `[env]`, `[agent]`, `[train]`, `[distributed]`).
    #[arg(long)]
    pub config: PathBuf,
    /// This actor's index in the run (0-based; names its iceoryx2 node and seeds its
    /// environments), or `auto`: derived from the host name (for the replicas of a Kubernetes
    /// Deployment, which have no ordinal).
    #[arg(long, default_value = "0", value_parser = parse_actor_index)]
    pub actor_index: u32,
    /// The replay-server's gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub replay: String,
    /// The learner's gRPC address (policy watch and reports).
    #[arg(long, default_value = "http://127.0.0.1:50052")]
    pub learner: String,
    /// The iceoryx2 run name (must match the replay-server's and the learner's).
    #[arg(long, default_value = "acrnav")]
    pub run: String,
    /// shm, grpc or auto (overrides `distributed.transport`).
    #[arg(long)]
    pub transport: Option<Transport>,
    /// Seed of the environments and of the exploration noise (default: config seed + 7919 * (index + 1)).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Monitoring gRPC address (`acrnav.v1.Monitor`, health).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub monitor_listen: SocketAddr,
    /// Write the bound monitoring address to this file.
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
    /// Stop after this many environment steps (0 = run until stopped).
    #[arg(long, default_value_t = 0)]
    pub max_env_steps: u64,
    /// Shared-memory limits: the number of actors the services are sized for (default: `distributed.actors`).
    #[arg(long)]
    pub max_actors: Option<usize>,
    /// TLS, token, metrics and probe listeners.
    #[command(flatten)]
    pub ops: acrnav_ops::OpsArgs,
}

/// `--actor-index`: a number, or `auto` = a stable hash (FNV-1a) of the host name into
/// `0..2^20`, so each pod of a Deployment gets its own seed and id.
pub fn parse_actor_index(s: &str) -> Result<u32, String> {
    if s != "auto" {
        return s
            .parse()
            .map_err(|_| format!("`{s}` is neither an index (0, 1, ...) nor `auto`"));
    }
    let host = std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| {
            std::fs::read_to_string("/etc/hostname")
                .ok()
                .map(|h| h.trim().to_owned())
        })
        .filter(|h| !h.is_empty())
        .ok_or("`auto` needs a host name (HOSTNAME or /etc/hostname)")?;
    Ok(host_index(&host))
}

/// FNV-1a of `host`, folded into `0..2^20`.
pub fn host_index(host: &str) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for b in host.bytes() {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    h & 0xF_FFFF
}

/// Counters of one actor, shared between its threads and its monitoring server.
#[derive(Debug, Default)]
pub struct WorkerStats {
    /// Environment steps.
    pub env_steps: AtomicU64,
    /// Episodes finished.
    pub episodes: AtomicU64,
    /// Transitions handed to the transport.
    pub sent: AtomicU64,
    /// Batches handed to the transport.
    pub batches: AtomicU64,
    /// Transitions the replay-server acknowledged (gRPC) or that were published (shm).
    pub acked: AtomicU64,
    /// Transitions that could not be delivered.
    pub dropped: AtomicU64,
    /// Policy versions swapped in.
    pub policy_updates: AtomicU64,
    /// Policy messages refused (bad bytes or dimensions).
    pub bad_policies: AtomicU64,
    /// Current policy version (0 = random actions).
    pub policy_version: AtomicU64,
    /// Learner updates at the current policy.
    pub learner_step: AtomicU64,
    /// Reconnections of the gRPC streams.
    pub reconnects: AtomicU64,
    /// Times the pacing made the actor wait for the learner.
    pub paced_waits: AtomicU64,
    /// Actors active in the run as the learner counts them (0 = not heard yet).
    pub active_actors: AtomicU64,
    /// Episodes ended at the goal.
    pub success: AtomicU64,
    /// Episodes ended in a collision.
    pub collision: AtomicU64,
    /// Episodes cut by the time limit.
    pub timeout: AtomicU64,
    /// Episodes flagged as spinning in place.
    pub spinning: AtomicU64,
    recent: Mutex<VecDeque<bool>>,
}

impl WorkerStats {
    fn record_episode(&self, outcome: Outcome, spinning: bool) {
        self.episodes.fetch_add(1, Ordering::Relaxed);
        match outcome {
            Outcome::Success => &self.success,
            Outcome::Collision => &self.collision,
            _ => &self.timeout,
        }
        .fetch_add(1, Ordering::Relaxed);
        if spinning {
            self.spinning.fetch_add(1, Ordering::Relaxed);
        }
        let mut r = self.recent.lock().expect("stats lock");
        r.push_back(outcome == Outcome::Success);
        if r.len() > 100 {
            r.pop_front();
        }
    }

    /// Success rate over the last 100 episodes (0 before any).
    pub fn recent_success(&self) -> f64 {
        let r = self.recent.lock().expect("stats lock");
        if r.is_empty() {
            return 0.0;
        }
        r.iter().filter(|s| **s).count() as f64 / r.len() as f64
    }
}

/// The newest policy received over gRPC, waiting for the collection thread.
#[derive(Debug, Default)]
struct PolicySlot {
    latest: Mutex<Option<(u64, u64, Vec<u8>)>>,
}

/// Runs the actor until `shutdown` completes (or `max_env_steps` is reached).
pub async fn run(args: WorkerArgs, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading the config {}", args.config.display()))?;
    let cfg = TrainConfig::from_toml_str(&text, &args.config.display().to_string())?;
    let transport = match args.transport.unwrap_or(cfg.distributed.transport) {
        Transport::Auto if is_local(&args.replay) => Transport::Shm,
        Transport::Auto => Transport::Grpc,
        t => t,
    };
    let actor_id = format!("actor-{}", args.actor_index);
    let seed = args.seed.unwrap_or_else(|| {
        cfg.seed
            .wrapping_add(7919u64.wrapping_mul(u64::from(args.actor_index) + 1))
    });
    let scenario = Arc::new(
        Scenario::load(&cfg.scenario)
            .with_context(|| format!("loading scenario {}", cfg.scenario))?,
    );
    let env_cfg = Arc::new(cfg.env.clone());
    let stats = Arc::new(WorkerStats::default());
    let stop = Arc::new(AtomicBool::new(false));
    let slot = Arc::new(PolicySlot::default());
    let started = Instant::now();

    let mut ops = acrnav_ops::Ops::bind(&args.ops)
        .await
        .context("TLS, token and side listeners")?;
    let security = Arc::new(ops.security.clone());
    let listener = tokio::net::TcpListener::bind(args.monitor_listen)
        .await
        .with_context(|| format!("binding the monitoring address {}", args.monitor_listen))?;
    let monitor_addr = listener.local_addr()?;
    if let Some(f) = &args.addr_file {
        acrnav_learner::fsio::write_atomic(f, monitor_addr.to_string().as_bytes())?;
    }
    info!(%actor_id, ?transport, %monitor_addr, envs = cfg.distributed.envs_per_actor, "actor-worker starting");
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<MonitorServer<MonitorService>>()
        .await;
    let monitor = MonitorService {
        stats: stats.clone(),
        started,
        instance: actor_id.clone(),
        transport: transport.name().to_owned(),
        algo: cfg.algo.name().to_owned(),
    };
    let side_stop = tokio_util::sync::CancellationToken::new();
    let side = ops.spawn_side_servers(monitor.clone(), health.clone(), &side_stop);
    let reflection = acrnav_ops::reflection(&[acrnav_proto::v1::monitor_server::SERVICE_NAME])
        .context("building the reflection service")?;
    let server_stop = stop.clone();
    let server = tokio::spawn(
        ops.security
            .server(monitor_addr)?
            .add_service(health)
            .add_service(reflection)
            .add_service(MonitorServer::new(monitor))
            .serve_with_incoming_shutdown(acrnav_ops::incoming(listener), wait_flag(server_stop)),
    );

    let limits = ShmLimits::for_actors(args.max_actors.unwrap_or(cfg.distributed.actors).max(1));
    let (batch_tx, grpc_tasks) = if transport == Transport::Grpc {
        let (tx, rx) = mpsc::channel::<TransitionBatch>(4);
        let insert = tokio::spawn(grpc_insert_loop(
            security.clone(),
            args.replay.clone(),
            rx,
            stats.clone(),
            stop.clone(),
        ));
        let watch = tokio::spawn(grpc_watch_loop(
            security.clone(),
            args.learner.clone(),
            actor_id.clone(),
            slot.clone(),
            stats.clone(),
            stop.clone(),
        ));
        (Some(tx), vec![insert, watch])
    } else {
        (None, Vec::new())
    };
    let report = tokio::spawn(report_loop(
        security.clone(),
        args.learner.clone(),
        actor_id.clone(),
        stats.clone(),
        stop.clone(),
    ));

    let loop_args = LoopArgs {
        run: args.run.clone(),
        actor_index: args.actor_index,
        actor_id: actor_id.clone(),
        transport,
        limits,
        scenario,
        env_cfg,
        envs: cfg.distributed.envs_per_actor,
        seed,
        noise: cfg.agent.exploration_noise as f32,
        batch_transitions: cfg.distributed.batch_transitions,
        obs_dim: cfg.layout().obs_dim(),
        pace: Pace {
            warmup: cfg.train.warmup_steps,
            updates_per_step: cfg.train.updates_per_step,
            actors: cfg.distributed.actors.max(1) as u64,
            max_ahead: cfg.distributed.max_ahead_steps,
        },
        max_env_steps: args.max_env_steps,
        stats: stats.clone(),
        stop: stop.clone(),
        slot,
        batch_tx,
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let collector = std::thread::Builder::new()
        .name("collect".into())
        .spawn(move || {
            let r = collection_loop(&loop_args);
            let _ = done_tx.send(());
            r
        })?;
    let mut done_rx = done_rx;
    let finished = tokio::select! {
        () = shutdown => {
            info!(%actor_id, "stop requested");
            false
        }
        _ = &mut done_rx => {
            info!(%actor_id, "collection ended");
            true
        }
    };
    stop.store(true, Ordering::SeqCst);
    if !finished {
        let _ = done_rx.await;
    }
    let result = collector
        .join()
        .map_err(|_| anyhow::anyhow!("the collection thread panicked"))?;
    debug!(%actor_id, "collection thread joined");
    for t in grpc_tasks {
        let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
    }
    report.abort();
    // Graceful, but bounded: a client that keeps its connection open must not hold us up.
    let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
    side_stop.cancel();
    for t in side {
        let _ = t.await;
    }
    let report = cleanup_stale(&args.run);
    debug!(?report, "iceoryx2 cleanup");
    info!(
        %actor_id,
        env_steps = stats.env_steps.load(Ordering::Relaxed),
        episodes = stats.episodes.load(Ordering::Relaxed),
        sent = stats.sent.load(Ordering::Relaxed),
        dropped = stats.dropped.load(Ordering::Relaxed),
        "actor-worker stopped"
    );
    result
}

/// Whether `addr` (a URI or host:port) names this host.
pub fn is_local(addr: &str) -> bool {
    let rest = addr.split("://").nth(1).unwrap_or(addr);
    let host = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    matches!(host, "localhost" | "127.0.0.1" | "::1" | "0.0.0.0") || host.starts_with("127.")
}

async fn wait_flag(flag: Arc<AtomicBool>) {
    while !flag.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Connects to `addr` (TLS and token from `security`), retrying with exponential backoff
/// (0.1 s doubling to 5 s; each attempt bounded by a connect timeout) until it succeeds or
/// `stop` is set.
pub async fn connect_with_backoff(
    security: &acrnav_ops::Security,
    addr: &str,
    stop: &AtomicBool,
) -> Option<acrnav_ops::AuthChannel> {
    let endpoint = match security.endpoint(addr) {
        Ok(e) => e,
        Err(e) => {
            warn!(%addr, error = %e, "cannot connect");
            return None;
        }
    };
    acrnav_ops::client::connect_with_backoff(&endpoint, None, || stop.load(Ordering::SeqCst))
        .await
        .ok()
        .map(|c| security.channel(c))
}

async fn grpc_insert_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    mut rx: mpsc::Receiver<TransitionBatch>,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
) {
    let mut first = true;
    'connect: loop {
        let Some(channel) = connect_with_backoff(&security, &addr, &stop).await else {
            // Stopping: whatever is queued is lost.
            while let Ok(b) = rx.try_recv() {
                stats
                    .dropped
                    .fetch_add(u64::from(b.count), Ordering::Relaxed);
            }
            return;
        };
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let mut client = ReplayClient::new(channel)
            .max_encoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES)
            .max_decoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES);
        let (tx, stream_rx) = mpsc::channel::<TransitionBatch>(4);
        let mut in_flight: VecDeque<(u64, u32)> = VecDeque::new();
        // Send the first batch before opening the stream so the call has something to carry.
        let Some(firstb) = rx.recv().await else {
            return;
        };
        in_flight.push_back((firstb.seq, firstb.count));
        let _ = tx.send(firstb).await;
        let mut acks = match client.insert(ReceiverStream::new(stream_rx)).await {
            Ok(r) => r.into_inner(),
            Err(status) => {
                drop_in_flight(&stats, &mut in_flight);
                if status.code() == tonic::Code::Unauthenticated {
                    // A wrong token does not fix itself quickly: say so loudly, retry slowly.
                    tracing::error!(%addr, %status, "the replay-server refused our token; retrying in 5 s");
                    tokio::time::sleep(Duration::from_secs(5)).await;
                } else {
                    warn!(%addr, %status, "insert stream refused; reconnecting");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                continue 'connect;
            }
        };
        let mut tx = Some(tx);
        loop {
            tokio::select! {
                b = rx.recv(), if tx.is_some() => match b {
                    Some(b) => {
                        in_flight.push_back((b.seq, b.count));
                        if tx.as_ref().expect("open").send(b).await.is_err() {
                            drop_in_flight(&stats, &mut in_flight);
                            continue 'connect;
                        }
                    }
                    // The collector is done: close our side and wait for the last acks.
                    None => tx = None,
                },
                ack = acks.message() => match ack {
                    Ok(Some(ack)) => {
                        while let Some((seq, count)) = in_flight.front().copied() {
                            if seq > ack.seq { break; }
                            in_flight.pop_front();
                            if seq == ack.seq {
                                stats.acked.fetch_add(u64::from(ack.accepted), Ordering::Relaxed);
                                stats.dropped.fetch_add(u64::from(count - ack.accepted.min(count)), Ordering::Relaxed);
                            } else {
                                stats.dropped.fetch_add(u64::from(count), Ordering::Relaxed);
                            }
                        }
                    }
                    Ok(None) => {
                        if tx.is_none() { return; }
                        warn!(%addr, "replay-server closed the insert stream; reconnecting");
                        drop_in_flight(&stats, &mut in_flight);
                        continue 'connect;
                    }
                    Err(status) => {
                        warn!(%addr, %status, "insert stream failed; reconnecting");
                        drop_in_flight(&stats, &mut in_flight);
                        if tx.is_none() { return; }
                        tokio::time::sleep(Duration::from_millis(200)).await;
                        continue 'connect;
                    }
                },
            }
        }
    }
}

fn drop_in_flight(stats: &WorkerStats, in_flight: &mut VecDeque<(u64, u32)>) {
    for (_, count) in in_flight.drain(..) {
        stats.dropped.fetch_add(u64::from(count), Ordering::Relaxed);
    }
}

async fn grpc_watch_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    actor_id: String,
    slot: Arc<PolicySlot>,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
) {
    let mut first = true;
    loop {
        let Some(channel) = connect_with_backoff(&security, &addr, &stop).await else {
            return;
        };
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let mut client =
            PolicyClient::new(channel).max_decoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES);
        let after = stats.policy_version.load(Ordering::Relaxed);
        let mut stream = match client
            .watch(WatchPolicyRequest {
                after_version: after,
                actor_id: actor_id.clone(),
            })
            .await
        {
            Ok(s) => s.into_inner(),
            Err(status) => {
                if status.code() == tonic::Code::Unauthenticated {
                    tracing::error!(%addr, %status, "the learner refused our token; retrying in 5 s");
                    tokio::time::sleep(Duration::from_secs(5)).await;
                } else {
                    debug!(%addr, %status, "policy watch refused; retrying");
                    tokio::time::sleep(Duration::from_millis(500)).await;
                }
                continue;
            }
        };
        loop {
            tokio::select! {
                m = stream.message() => match m {
                    Ok(Some(p)) => {
                        *slot.latest.lock().expect("slot") = Some((p.version, p.learner_step, p.safetensors));
                    }
                    Ok(None) | Err(_) => break,
                },
                () = wait_flag(stop.clone()) => return,
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn report_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    actor_id: String,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
) {
    let Some(channel) = connect_with_backoff(&security, &addr, &stop).await else {
        return;
    };
    let mut client = PolicyClient::new(channel);
    loop {
        tokio::time::sleep(Duration::from_secs(1)).await;
        let r = ActorReport {
            actor_id: actor_id.clone(),
            policy_version: stats.policy_version.load(Ordering::Relaxed),
            env_steps: stats.env_steps.load(Ordering::Relaxed),
            episodes: stats.episodes.load(Ordering::Relaxed),
        };
        let mut req = tonic::Request::new(r);
        req.set_timeout(Duration::from_secs(2));
        match client.report(req).await {
            Ok(ack) => stats
                .active_actors
                .store(u64::from(ack.into_inner().active_actors), Ordering::Relaxed),
            Err(status) => debug!(%status, "report to the learner failed"),
        }
    }
}

/// The update-to-data ratio enforced at the actor.
#[derive(Debug, Clone, Copy)]
struct Pace {
    warmup: u64,
    updates_per_step: f64,
    actors: u64,
    max_ahead: u64,
}

impl Pace {
    /// Environment steps this actor may have taken once the learner has done `learner_step`
    /// updates, with `active` actors sharing the budget (0 = unknown: `distributed.actors`).
    fn allowed(&self, learner_step: u64, active: u64) -> u64 {
        if self.updates_per_step <= 0.0 {
            return u64::MAX;
        }
        let actors = if active > 0 { active } else { self.actors };
        let paid = (learner_step as f64 / (self.updates_per_step * actors as f64)) as u64;
        self.warmup / actors + paid + self.max_ahead
    }
}

struct LoopArgs {
    run: String,
    actor_index: u32,
    actor_id: String,
    transport: Transport,
    limits: ShmLimits,
    scenario: Arc<Scenario>,
    env_cfg: Arc<EnvConfig>,
    envs: usize,
    seed: u64,
    noise: f32,
    batch_transitions: usize,
    obs_dim: usize,
    pace: Pace,
    max_env_steps: u64,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
    slot: Arc<PolicySlot>,
    batch_tx: Option<mpsc::Sender<TransitionBatch>>,
}

enum Sink {
    Shm(ShmTransitionPublisher),
    Grpc(mpsc::Sender<TransitionBatch>),
}

fn collection_loop(a: &LoopArgs) -> anyhow::Result<()> {
    let mut collector = Collector::new(
        a.scenario.clone(),
        a.env_cfg.clone(),
        a.envs,
        a.seed,
        a.noise,
    )
    .map_err(|e| anyhow::anyhow!("creating the environments: {e}"))?;
    anyhow::ensure!(
        collector.obs_dim() == a.obs_dim,
        "the scenario gives {}-float observations, the config {}",
        collector.obs_dim(),
        a.obs_dim
    );
    // Room for one vector step beyond the batch size.
    let max_batch = a.batch_transitions + a.envs;
    let (mut sink, shm_policy) = match a.transport {
        Transport::Grpc => (Sink::Grpc(a.batch_tx.clone().expect("gRPC sender")), None),
        _ => {
            let publisher = ShmTransitionPublisher::new(
                &a.run,
                a.actor_index,
                max_batch,
                a.obs_dim,
                ACT_DIM,
                &a.limits,
            )
            .context("opening the shared-memory transitions service")?;
            let policy =
                ShmPolicySubscriber::new(&a.run, &format!("{}-policy", a.actor_id), &a.limits)
                    .context("opening the shared-memory policy service")?;
            (Sink::Shm(publisher), Some(policy))
        }
    };
    let mut policy: Option<PolicyNet> = None;
    let mut seq = 0u64;
    let mut last_policy_poll = Instant::now() - Duration::from_secs(1);
    while !a.stop.load(Ordering::SeqCst) {
        // New policy?
        let incoming = match &shm_policy {
            Some(sub) if last_policy_poll.elapsed() >= Duration::from_millis(5) => {
                last_policy_poll = Instant::now();
                match sub.latest() {
                    Ok(p) => p.map(|(h, bytes)| (h.version, h.learner_step, bytes)),
                    Err(e) => {
                        warn!(error = %e, "reading the policy service failed");
                        None
                    }
                }
            }
            Some(_) => None,
            None => a.slot.latest.lock().expect("slot").take(),
        };
        if let Some((version, step, bytes)) = incoming
            && version > a.stats.policy_version.load(Ordering::Relaxed)
        {
            {
                match PolicyNet::from_bytes(&bytes, &format!("policy v{version}")).and_then(|p| {
                    if p.layout().obs_dim() == a.obs_dim {
                        Ok(p)
                    } else {
                        Err(acrnav_learner::LearnerError::Input(format!(
                            "policy v{version} expects {}-float observations, this actor has {}",
                            p.layout().obs_dim(),
                            a.obs_dim
                        )))
                    }
                }) {
                    Ok(p) => {
                        policy = Some(p);
                        a.stats.policy_version.store(version, Ordering::Relaxed);
                        a.stats.learner_step.store(step, Ordering::Relaxed);
                        a.stats.policy_updates.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        a.stats.bad_policies.fetch_add(1, Ordering::Relaxed);
                        warn!(error = %e, "refused a policy");
                    }
                }
            }
        }
        // Pacing.
        let learner_step = a.stats.learner_step.load(Ordering::Relaxed);
        let active = a.stats.active_actors.load(Ordering::Relaxed);
        if collector.env_steps() >= a.pace.allowed(learner_step, active) {
            a.stats.paced_waits.fetch_add(1, Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        if a.max_env_steps > 0 && collector.env_steps() >= a.max_env_steps {
            break;
        }
        collector
            .step(policy.as_ref())
            .map_err(|e| anyhow::anyhow!("stepping the environments: {e}"))?;
        a.stats
            .env_steps
            .store(collector.env_steps(), Ordering::Relaxed);
        if collector.pending.len() >= a.batch_transitions {
            send(&mut sink, &mut collector.pending, a, &mut seq)?;
        }
    }
    if !collector.pending.is_empty() {
        send(&mut sink, &mut collector.pending, a, &mut seq)?;
    }
    Ok(())
}

fn send(sink: &mut Sink, b: &mut PendingBatch, a: &LoopArgs, seq: &mut u64) -> anyhow::Result<()> {
    let count = b.len() as u64;
    let version = a.stats.policy_version.load(Ordering::Relaxed);
    for e in &b.episodes {
        a.stats.record_episode(e.outcome, e.spinning);
    }
    a.stats.sent.fetch_add(count, Ordering::Relaxed);
    a.stats.batches.fetch_add(1, Ordering::Relaxed);
    match sink {
        Sink::Shm(p) => {
            let mut info = BatchInfo {
                policy_version: version,
                ..BatchInfo::default()
            };
            for e in &b.episodes {
                match e.outcome {
                    Outcome::Success => info.episodes_success += 1,
                    Outcome::Collision => info.episodes_collision += 1,
                    _ => info.episodes_timeout += 1,
                }
                info.episodes_spinning += u32::from(e.spinning);
                info.episode_return_sum += f64::from(e.episode_return);
            }
            let t = acrnav_replay::TransitionsRef {
                obs: &b.obs,
                actions: &b.actions,
                rewards: &b.rewards,
                next_obs: &b.next_obs,
                terminated: &b.terminated,
                truncated: &b.truncated,
            };
            match p.publish_transitions(&t, &info) {
                Ok(_) => {
                    a.stats.acked.fetch_add(count, Ordering::Relaxed);
                }
                Err(e) => {
                    a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                    warn!(error = %e, "publishing a batch failed");
                }
            }
        }
        Sink::Grpc(tx) => {
            let msg = TransitionBatch {
                obs_dim: a.obs_dim as u32,
                act_dim: ACT_DIM as u32,
                count: count as u32,
                obs: std::mem::take(&mut b.obs),
                actions: std::mem::take(&mut b.actions),
                rewards: std::mem::take(&mut b.rewards),
                next_obs: std::mem::take(&mut b.next_obs),
                terminated: std::mem::take(&mut b.terminated),
                truncated: std::mem::take(&mut b.truncated),
                actor_id: a.actor_id.clone(),
                policy_version: version,
                seq: *seq,
                episodes: b
                    .episodes
                    .iter()
                    .map(|e| EpisodeSummary {
                        outcome: match e.outcome {
                            Outcome::Success => PbOutcome::Success,
                            Outcome::Collision => PbOutcome::Collision,
                            _ => PbOutcome::Timeout,
                        } as i32,
                        episode_return: e.episode_return,
                        length: e.length,
                        spinning: e.spinning,
                    })
                    .collect(),
            };
            // Backpressure: wait while the stream is full, but give up when stopping.
            let mut msg = Some(msg);
            while let Some(m) = msg.take() {
                match tx.try_send(m) {
                    Ok(()) => {}
                    Err(mpsc::error::TrySendError::Full(m)) => {
                        if a.stop.load(Ordering::SeqCst) {
                            a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(1));
                        msg = Some(m);
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => {
                        a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                        anyhow::bail!("the gRPC sender has stopped");
                    }
                }
            }
        }
    }
    *seq += 1;
    b.clear();
    Ok(())
}

#[derive(Debug, Clone)]
struct MonitorService {
    stats: Arc<WorkerStats>,
    started: Instant,
    instance: String,
    transport: String,
    algo: String,
}

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_stats(
        &self,
        _request: tonic::Request<StatsRequest>,
    ) -> Result<tonic::Response<Stats>, tonic::Status> {
        let s = &self.stats;
        let up = self.started.elapsed().as_secs_f64();
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64;
        let counters = [
            ("env_steps_total", get(&s.env_steps)),
            ("episodes_total", get(&s.episodes)),
            ("transitions_sent_total", get(&s.sent)),
            ("batches_sent_total", get(&s.batches)),
            ("transitions_acked_total", get(&s.acked)),
            ("dropped_transitions_total", get(&s.dropped)),
            ("policy_updates_total", get(&s.policy_updates)),
            ("bad_policies_total", get(&s.bad_policies)),
            ("reconnects_total", get(&s.reconnects)),
            ("paced_waits_total", get(&s.paced_waits)),
            ("episodes_success_total", get(&s.success)),
            ("episodes_collision_total", get(&s.collision)),
            ("episodes_timeout_total", get(&s.timeout)),
            ("spinning_total", get(&s.spinning)),
        ];
        let gauges = [
            ("policy_version", get(&s.policy_version)),
            ("learner_step", get(&s.learner_step)),
            ("active_actors", get(&s.active_actors)),
            ("success_rate_recent", s.recent_success()),
            ("env_steps_per_s", get(&s.env_steps) / up.max(1e-9)),
        ];
        Ok(tonic::Response::new(Stats {
            component: "actor-worker".into(),
            instance: self.instance.clone(),
            uptime_s: up,
            counters: counters
                .iter()
                .map(|(k, v)| ((*k).to_owned(), *v))
                .collect(),
            gauges: gauges.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect(),
            labels: [
                ("transport".to_owned(), self.transport.clone()),
                ("algo".to_owned(), self.algo.clone()),
            ]
            .into_iter()
            .collect(),
            actors: Vec::new(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_addresses_are_recognised() {
        assert!(is_local("http://127.0.0.1:50051"));
        assert!(is_local("http://localhost:1"));
        assert!(is_local("[::1]:5"));
        assert!(!is_local("http://10.0.0.2:50051"));
        assert!(!is_local("http://replay-0.replay:50051"));
    }

    #[test]
    fn pace_allows_warmup_then_follows_the_learner() {
        let p = Pace {
            warmup: 10_000,
            updates_per_step: 0.5,
            actors: 2,
            max_ahead: 100,
        };
        assert_eq!(p.allowed(0, 0), 5_100);
        // 1000 updates pay for 2000 env steps, 1000 per actor.
        assert_eq!(p.allowed(1_000, 0), 6_100);
        // Four actors reported active (a Deployment scaled up): the budget is re-divided.
        assert_eq!(p.allowed(1_000, 4), 2_500 + 500 + 100);
        let off = Pace {
            updates_per_step: 0.0,
            ..p
        };
        assert_eq!(off.allowed(0, 0), u64::MAX);
    }
}
