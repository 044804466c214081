//! The actor process ([`run`]): its monitoring server, the gRPC clients, the collection
//! thread, and the stop in order (collection, the streams' flush, monitoring, iceoryx2 cleanup).
//!
//! Threads: the collection loop runs on its own OS thread (the simulator and tch are
//! synchronous, and the iceoryx2 ports live there); the tokio runtime carries the gRPC insert
//! stream, the policy watch stream, the reports to the learner and the monitoring server.
//!
//! Clients use `acrnav-ops`: TLS (`--tls-ca`) and the shared token, connect timeouts, backoff
//! and HTTP/2 keep-alive; a refused token is logged as an error and retried every 5 s. A
//! replay-server that stores another transition shape (its `Info`) stops the actor with
//! [`ActorError::Layout`], which [`run`] returns.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use acrnav_learner::train::Transport;
use acrnav_ops::Ops;
use acrnav_ops::serve::{DRAIN_GRACE, Serving};
use acrnav_proto::shm::{ShmLimits, cleanup_stale};
use acrnav_proto::v1::TransitionBatch;
use acrnav_sim::Scenario;
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info};

use crate::args::WorkerConfig;
use crate::collect::{LoopArgs, Pace, collection_loop};
use crate::error::ActorError;
use crate::grpc::{PolicySlot, grpc_insert_loop, grpc_watch_loop, report_loop};
use crate::stats::{MonitorService, WorkerStats};

/// How long a stopping actor waits for its gRPC streams to deliver what is queued.
const FLUSH_GRACE: Duration = Duration::from_secs(5);

/// Runs the actor, serving its monitoring on `listener`, until `shutdown` completes (or
/// `max_env_steps` is reached).
pub async fn run(
    config: WorkerConfig,
    listener: TcpListener,
    mut ops: Ops,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ActorError> {
    let cfg = &config.train;
    let transport = config.transport;
    if transport == Transport::Auto {
        return Err(ActorError::Config(
            "the transport must be resolved (shm or grpc) before the actor runs".into(),
        ));
    }
    let actor_id = format!("actor-{}", config.actor_index);
    let scenario =
        Arc::new(
            Scenario::load(&cfg.scenario).map_err(|source| ActorError::Scenario {
                scenario: cfg.scenario.clone(),
                source,
            })?,
        );
    let env_cfg = Arc::new(cfg.env.clone());
    let stats = Arc::new(WorkerStats::default());
    let stop = CancellationToken::new();
    let slot = Arc::new(PolicySlot::default());
    let started = Instant::now();

    let security = Arc::new(ops.security.clone());
    let monitor = MonitorService {
        stats: stats.clone(),
        started,
        instance: actor_id.clone(),
        transport: transport.name().to_owned(),
        algo: cfg.algo.name().to_owned(),
    };
    // Its own token: monitoring stays up while the collection stops and the streams drain.
    let serving_stop = CancellationToken::new();
    let mut serving = Serving::start(&mut ops, listener, &[], monitor, &serving_stop, |router| {
        router
    })
    .await?;
    info!(%actor_id, ?transport, monitor_addr = %serving.addr(), envs = cfg.distributed.envs_per_actor, "actor-worker starting");

    let limits = ShmLimits::for_actors(config.max_actors);
    let (batch_tx, insert, watch) = if transport == Transport::Grpc {
        let (tx, rx) = mpsc::channel::<TransitionBatch>(4);
        let insert = tokio::spawn(grpc_insert_loop(
            security.clone(),
            config.replay.clone(),
            cfg.layout().obs_dim(),
            rx,
            stats.clone(),
            stop.clone(),
        ));
        let watch = tokio::spawn(grpc_watch_loop(
            security.clone(),
            config.learner.clone(),
            actor_id.clone(),
            slot.clone(),
            stats.clone(),
            stop.clone(),
        ));
        (Some(tx), Some(insert), Some(watch))
    } else {
        (None, None, None)
    };
    let report = tokio::spawn(report_loop(
        security.clone(),
        config.learner.clone(),
        actor_id.clone(),
        stats.clone(),
        stop.clone(),
    ));

    let loop_args = LoopArgs {
        run: config.run.clone(),
        actor_index: config.actor_index,
        actor_id: actor_id.clone(),
        transport,
        limits,
        scenario,
        env_cfg,
        envs: cfg.distributed.envs_per_actor,
        seed: config.seed,
        noise: cfg.agent.exploration_noise as f32,
        returns: cfg.agent.returns(),
        batch_transitions: cfg.distributed.batch_transitions,
        obs_dim: cfg.layout().obs_dim(),
        pace: Pace {
            warmup: cfg.train.warmup_steps,
            updates_per_step: cfg.train.updates_per_step,
            actors: cfg.distributed.actors.max(1) as u64,
            max_ahead: cfg.distributed.max_ahead_steps,
        },
        max_env_steps: config.max_env_steps,
        stats: stats.clone(),
        stop: stop.clone(),
        slot,
        batch_tx,
    };
    let (done_tx, mut done_rx) = tokio::sync::oneshot::channel();
    let collector = std::thread::Builder::new()
        .name("collect".into())
        .spawn(move || {
            let r = collection_loop(&loop_args);
            let _ = done_tx.send(());
            r
        })
        .map_err(|e| ActorError::Task {
            what: "starting the collection thread",
            reason: e.to_string(),
        })?;
    let collection_ended = tokio::select! {
        () = shutdown => {
            info!(%actor_id, "stop requested");
            false
        }
        _ = &mut done_rx => {
            info!(%actor_id, "collection ended");
            true
        }
        () = serving.ended() => {
            info!(%actor_id, "the monitoring server ended");
            false
        }
    };
    // The collection thread sees `stop` at its next step and sends its last partial batch;
    // the insert stream then drains what is queued (bounded by FLUSH_GRACE).
    stop.cancel();
    if !collection_ended {
        let _ = done_rx.await;
    }
    let collected = collector.join().map_err(|_| ActorError::Task {
        what: "the collection thread",
        reason: "it panicked".into(),
    })?;
    debug!(%actor_id, "collection thread joined");
    // A refusal the insert stream stopped on (it cancelled `stop`) is the actor's error.
    let mut refused = Ok(());
    if let Some(t) = insert
        && let Ok(Ok(Err(e))) = tokio::time::timeout(FLUSH_GRACE, t).await
    {
        refused = Err(e);
    }
    if let Some(t) = watch {
        let _ = tokio::time::timeout(FLUSH_GRACE, t).await;
    }
    let _ = report.await;
    let served = serving.shut_down(DRAIN_GRACE).await;
    let report = cleanup_stale(&config.run);
    debug!(?report, "iceoryx2 cleanup");
    info!(
        %actor_id,
        env_steps = stats.env_steps.load(Ordering::Relaxed),
        episodes = stats.episodes.load(Ordering::Relaxed),
        sent = stats.sent.load(Ordering::Relaxed),
        dropped = stats.dropped.load(Ordering::Relaxed),
        "actor-worker stopped"
    );
    refused?;
    collected?;
    Ok(served?)
}
