//! `acrnav-replay-server`: the replay buffer of the distributed actor-learner setup, as a
//! service.
//!
//! One [`ReplayBuffer`](acrnav_replay::ReplayBuffer) (FIFO, preallocated) is filled by actors
//! over two transports and sampled by learners over gRPC:
//!
//! - **gRPC** (`acrnav.v1.Replay`): `Insert` (a bidirectional stream of `TransitionBatch` →
//!   `InsertAck`; an invalid batch ends the stream with `INVALID_ARGUMENT` naming the problem and
//!   leaves the buffer unchanged), `Sample`, `SampleStream` (`prefetch` batches drawn ahead in a
//!   bounded channel), `Checkpoint`, `Info`; plus `acrnav.v1.Monitor` (`GetStats`),
//!   `grpc.health.v1` (`SERVING` for `""`, `acrnav.v1.Replay` and `acrnav.v1.Monitor`) and
//!   reflection (v1). Messages up to `max_message_bytes` (64 MiB).
//! - **iceoryx2** (same host, zero copy): a thread drains `acrnav/{run}/transitions`
//!   ([`acrnav_proto::shm`]) into the same buffer; invalid batches are counted and dropped.
//!
//! A Reverb-style [`RateLimiter`] (`min_size_to_sample`, `samples_per_insert`, `error_buffer`)
//! makes samplers wait; inserts wait too only with `block_inserts`. Checkpoints go to
//! `<checkpoint.dir>/replay.bin` on demand, every `checkpoint.every_s` and on shutdown, and are
//! restored on start.
//!
//! Start it in-process with [`run`] or [`run_with`] (TLS, the shared token, Prometheus metrics
//! and a plaintext health port from `acrnav_ops`; the binary `replay-server` is a thin wrapper
//! taking them as `--tls-cert`, `--tls-key`, `--token-file`, `--metrics-listen`,
//! `--health-listen`), connect with [`client`].
//!
//! # Layout
//! - [`config`]: the configuration, [`ServerConfig`] (TOML, defaults, validation naming the key).
//! - [`cli`]: the binary's flags, [`Cli`].
//! - [`limiter`]: the rate limiter, [`RateLimiter`], a pure state machine.
//! - `state`: the shared buffer, counters and per-actor monitoring; `service`: the gRPC
//!   handlers; `ingest`: the shared-memory thread; `checkpoint`: save, restore, periodic.
//! - [`client`]: connecting with backoff ([`client::connect_with_backoff`]), typed clients.
//! - [`error`]: the library's error, [`ServerError`].
//!
//! # Monitoring (`acrnav.v1.Monitor/GetStats`)
//! Counters: `inserted_total` (= `inserted_grpc_total` + `inserted_shm_total`),
//! `insert_batches_{grpc,shm}_total`, `sampled_total` (transitions), `sample_batches_total`,
//! `rejected_batches_total` (= `rejected_grpc_batches_total` + `rejected_shm_batches_total`),
//! `shm_dropped_batches_total` (gaps in the actors' batch numbers), `rate_limiter_blocked_total`
//! (samples that had to wait), `rate_limiter_insert_blocked_total`, `rate_limiter_timeouts_total`,
//! `checkpoints_total`, `checkpoint_failures_total`, `episodes_total`,
//! `episodes_{success,collision,timeout}_total`, `spinning_total`, `episode_return_sum_total`.
//! Gauges: `buffer_size`, `buffer_capacity`, `restored_transitions` (from the checkpoint at
//! start), `buffer_fill_ratio`, `bytes_per_transition`,
//! `insert_rate_per_s`, `sample_rate_per_s` (last 10 s), `success_rate_recent` and
//! `episodes_recent` (last 100 episodes), `episode_return_mean`, `actors`,
//! `newest_policy_version`, `rate_limiter_{samples_per_insert,min_size_to_sample,diff,min_diff,
//! max_diff,waiting_samplers,waiting_inserters}`, `last_checkpoint_{unix_s,age_s,transitions,
//! bytes,seconds}`. Labels: `listen`, `shm` (run name or `off`), `checkpoint_dir`,
//! `rate_limiter_state` (`open`, `below_min_size`, `waiting_for_inserts`),
//! `last_checkpoint_path`. `actors`: one entry per `actor_id` (shared-memory batches count as
//! `actor-<index>`), with `policy_lag` relative to the newest policy version seen.
//!
//! # Measured
//! `cargo run -p acrnav-replay-server --example insert_bench -- 2000 256` (client, actor and
//! server in one process over loopback and shared memory, dev profile with dependencies at opt-level 2, on the project's
//! 2-core machine while a training run used both cores; obs_dim 44, act_dim 2):
//!
//! | measure | value |
//! |---|---|
//! | bytes per stored transition | 366 = 4 × (2·44 + 2 + 1) + 2 (the default 2 000 000 take 732 MB) |
//! | one 256-transition `TransitionBatch` on the wire | 93 730 bytes (366 per transition) |
//! | gRPC insert, one stream of 256-transition batches | 480 000–580 000 transitions/s (175–215 MB/s) |
//! | gRPC `SampleStream`, batches of 256, prefetch 8 | 2 000–3 350 batches/s (0.5–0.86 M transitions/s) |
//! | iceoryx2 publish → ingest thread → buffer, batches of 256 | 0.6–1.1 M transitions/s (publisher kept ≤ 8 batches ahead) |
//! | checkpoint of 512 000 transitions (187 MB) | 0.18–0.45 s |
//!
//! Ranges are over runs on the shared machine (the CPU share varied).
//!
//! The HTTP/2 flow-control windows ([`client::STREAM_WINDOW_BYTES`],
//! [`client::CONNECTION_WINDOW_BYTES`]) matter: with h2's default 64 KiB window the same insert
//! ran at ~130 000 transitions/s. Clients made with [`client`] use the large windows.

pub mod cli;
pub mod client;
pub mod config;
pub mod error;
pub mod limiter;

mod checkpoint;
mod ingest;
mod service;
mod state;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use acrnav_ops::Ops;
use acrnav_ops::serve::Serving;
use acrnav_proto::v1::replay_server::ReplayServer;
use tokio::net::TcpListener;
use tracing::{info, warn};

pub use cli::Cli;
pub use config::ServerConfig;
pub use error::ServerError;
pub use limiter::RateLimiter;
pub use state::shm_actor_id;

use crate::ingest::Ingest;
use crate::service::{MonitorService, ReplayService};
use crate::state::Shared;

/// Serves the replay buffer on `listener` until `shutdown` resolves, then stops cleanly: health
/// turns `NOT_SERVING`, open streams end with `UNAVAILABLE` (after at most
/// `shutdown_grace_s` the server is dropped), the shared-memory ingest stops and removes its
/// node, and a final checkpoint is written when `checkpoint.on_exit`.
///
/// Before serving: validates `config`, restores `<checkpoint.dir>/replay.bin` when it exists,
/// removes stale iceoryx2 nodes of the run and subscribes (when `shm.enabled`).
pub async fn run(
    config: ServerConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    run_with(config, listener, Ops::default(), shutdown).await
}

/// [`run`] with TLS, the token and the metrics and health side listeners of `ops`.
pub async fn run_with(
    config: ServerConfig,
    listener: TcpListener,
    mut ops: Ops,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    config.validate()?;
    let local_addr = listener.local_addr().map_err(|source| ServerError::Io {
        what: "reading the listener's address".into(),
        source,
    })?;
    let buffer = checkpoint::initial_buffer(&config).await?;
    let shared = Arc::new(Shared::new(config, buffer, local_addr));
    let ingest = if shared.config.shm.enabled {
        Some(Ingest::start(Arc::clone(&shared))?)
    } else {
        None
    };

    let served = serve(&shared, listener, &mut ops, shutdown).await;

    let stopped = ingest.map_or(Ok(()), Ingest::stop);
    let mut result = served.and(stopped);
    if shared.config.checkpoint.on_exit()
        && let Err(e) = shared.checkpoint().await
    {
        warn!(error = %e, "final checkpoint failed");
        result = result.and(Err(e));
    }
    service::log_totals(&shared);
    info!("replay server stopped");
    result
}

/// Runs the gRPC server and the background tasks until `shutdown`, then stops them.
async fn serve(
    shared: &Arc<Shared>,
    listener: TcpListener,
    ops: &mut Ops,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    let cfg = &shared.config;
    let max = cfg.max_message_bytes;
    let replay = ReplayServer::new(ReplayService {
        shared: Arc::clone(shared),
    })
    .max_decoding_message_size(max)
    .max_encoding_message_size(max);

    let mut tasks = tokio::task::JoinSet::new();
    let ticker = Arc::clone(shared);
    tasks.spawn(async move {
        let mut every = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = every.tick() => ticker.tick_rates(),
                () = ticker.shutdown.cancelled() => return,
            }
        }
    });
    if cfg.checkpoint.every_s > 0.0 {
        tasks.spawn(checkpoint::periodic(Arc::clone(shared)));
    }

    // The shutdown token ends the open streams with UNAVAILABLE and the background tasks.
    let mut serving = Serving::start(
        ops,
        listener,
        &[acrnav_proto::v1::replay_server::SERVICE_NAME],
        MonitorService {
            shared: Arc::clone(shared),
        },
        &shared.shutdown,
        |router| router.add_service(replay),
    )
    .await?;
    info!(
        addr = %shared.local_addr,
        obs_dim = cfg.obs_dim,
        act_dim = cfg.act_dim,
        capacity = cfg.capacity,
        shm = if cfg.shm.enabled { cfg.shm.run.as_str() } else { "off" },
        "replay server listening"
    );

    tokio::select! {
        () = shutdown => {}
        () = serving.ended() => {}
    }
    info!("replay server shutting down");
    let result = serving
        .shut_down(Duration::from_secs_f64(cfg.shutdown_grace_s))
        .await;
    while tasks.join_next().await.is_some() {}
    Ok(result?)
}
