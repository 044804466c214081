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
//! removed at start. A restarted learner loads them, republishes its policy (under a version
//! above every one published before, see `versions`; the same one after a clean stop), reports
//! what it resumed (`resumed_*` gauges) and continues; a learner started without its run folder
//! (lost) starts a new lineage, whose policies the actors take although their versions count
//! from 1 again (`acrnav_proto::PolicyId`); what is
//! lost is the updates since the last checkpoint (`--checkpoint-every-s`, and always at a clean
//! stop). A failed periodic checkpoint (disk full) is logged and counted
//! (`checkpoint_failures_total`); training goes on and the previous checkpoint stays (a failed
//! version reservation likewise: that publish is skipped). An
//! unreadable checkpoint stops the start with the file named, instead of starting over on it.
//!
//! Shape: a replay-server that stores another transition shape than the config's (its
//! `Replay.Info`, asked at every connect of the sampling stream) ends the run with
//! [`LearnerServiceError::Layout`], naming both.
//!
//! Operations (`acrnav-ops`): TLS and the shared token on the server and on the replay client,
//! Prometheus metrics (`--metrics-listen`), plaintext health for probes (`--health-listen`);
//! the sampling stream reconnects with backoff, and HTTP/2 keep-alive notices a dead
//! replay-server.
//!
//! # Layout
//! - [`args`]: [`LearnerArgs`] (the flags) and [`LearnerConfig`] (what [`run`] takes).
//! - [`run`]: the process, on a listener and [`acrnav_ops::Ops`] the caller bound (`main.rs`
//!   binds them through `acrnav_ops::process::serve`; tests bind port 0 and call it in-process).
//! - [`error`]: [`LearnerServiceError`], what `run` and `to_config` return.
//! - `state`: what the threads and services share; `sampler`: the replay clients (sampling
//!   stream, inserters poll); `trainer`: the update thread; `checkpoint`: the checkpoint set;
//!   `service`: the `Policy` and `Monitor` services; `versions`: policy versions that are never
//!   reused. Server setup is `acrnav_ops::serve`.

pub mod args;
mod checkpoint;
pub mod error;
mod sampler;
mod service;
mod state;
mod trainer;
mod versions;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use acrnav_learner::Agent;
use acrnav_learner::fsio;
use acrnav_ops::Ops;
use acrnav_ops::serve::{DRAIN_GRACE, Serving};
use acrnav_proto::shm::ShmLimits;
use acrnav_proto::v1::policy_server::PolicyServer;
use acrnav_proto::v1::{PolicyWeights, SampledBatch};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tracing::info;

pub use args::{LearnerArgs, LearnerConfig};
pub use error::LearnerServiceError;
pub use state::LearnerState;

use crate::error::learner;
use crate::service::{MonitorService, PolicyService};
use crate::state::{ACT_DIM, Resumed, Shared};
use crate::trainer::TrainThread;
use crate::versions::Versions;

/// Runs the learner on `listener` until `shutdown` completes or `max_updates` is reached;
/// always ends with a checkpoint and `policy.safetensors`.
pub async fn run(
    config: LearnerConfig,
    listener: TcpListener,
    mut ops: Ops,
    shutdown: impl Future<Output = ()>,
) -> Result<(), LearnerServiceError> {
    let cfg = &config.train;
    std::fs::create_dir_all(&config.out).map_err(|source| LearnerServiceError::Io {
        what: "creating the run directory",
        path: config.out.clone(),
        source,
    })?;
    let stale = fsio::remove_stale_temps(&config.out)?;
    if stale > 0 {
        info!(stale, dir = %config.out.display(), "removed temporary files a crash left behind");
    }
    let (mut agent, state) = match checkpoint::load_checkpoint(&config.out)? {
        Some((agent, state)) => {
            info!(
                updates = state.updates,
                version = state.policy_version,
                "resumed from the checkpoint"
            );
            (agent, state)
        }
        None => {
            let agent = Agent::new(cfg.algo, cfg.agent.clone(), cfg.layout(), cfg.seed)
                .map_err(learner("creating the agent"))?;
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
    let stored = versions::load(&config.out)?;
    let mut counter = Versions::start(state.policy_version, stored);
    let (policy_tx, policy_rx) = watch::channel::<Option<Arc<PolicyWeights>>>(None);
    if state.policy_version > 0 {
        let bytes = agent
            .policy_bytes()
            .map_err(learner("serialising the resumed policy"))?;
        let version = counter.republish(state.policy_version, &config.out)?;
        if version != state.policy_version {
            info!(
                checkpoint = state.policy_version,
                version, "republished the resumed policy above every version published before"
            );
        }
        policy_tx.send_replace(Some(Arc::new(PolicyWeights {
            version,
            learner_step: state.updates,
            safetensors: bytes,
            obs_dim,
            act_dim: ACT_DIM,
            lineage: counter.lineage(),
        })));
    }
    shared
        .version
        .store(counter.held().unwrap_or(0), Ordering::Relaxed);

    let security = Arc::new(ops.security.clone());
    let stop = CancellationToken::new();
    let policy_service = PolicyService {
        latest: policy_rx.clone(),
        shared: shared.clone(),
    };
    let monitor = MonitorService {
        shared: shared.clone(),
        started: Instant::now(),
        algo: cfg.algo.name().to_owned(),
        lineage: counter.lineage(),
    };
    let mut serving = Serving::start(
        &mut ops,
        listener,
        &[acrnav_proto::v1::policy_server::SERVICE_NAME],
        monitor,
        &stop,
        |router| {
            router.add_service(
                PolicyServer::new(policy_service)
                    .max_encoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES),
            )
        },
    )
    .await?;
    info!(
        addr = %serving.addr(),
        algo = cfg.algo.name(),
        matmul = cfg.agent.matmul.resolved().name(),
        flush_denormal = cfg.agent.flush_denormal,
        "learner serving"
    );

    let prefetch = cfg.distributed.prefetch as usize;
    let (batch_tx, batch_rx) = std::sync::mpsc::sync_channel::<SampledBatch>(prefetch);
    let sampler = tokio::spawn(sampler::sample_loop(
        security.clone(),
        config.replay.clone(),
        sampler::Sampling {
            obs_dim: obs_dim as usize,
            batch_size: cfg.agent.batch_size as u32,
            prefetch: cfg.distributed.prefetch,
        },
        batch_tx,
        shared.clone(),
        stop.clone(),
    ));
    let poller = tokio::spawn(sampler::inserters_loop(
        security,
        config.replay.clone(),
        shared.clone(),
        stop.clone(),
    ));
    let t = TrainThread {
        agent,
        cfg: cfg.clone(),
        obs_dim: obs_dim as usize,
        shared: shared.clone(),
        policy_tx,
        stop: stop.clone(),
        batches: batch_rx,
        out: config.out.clone(),
        shm: config
            .shm
            .then(|| (config.run.clone(), ShmLimits::for_actors(config.max_actors))),
        versions: counter,
        max_updates: config.max_updates,
        checkpoint_every: config.checkpoint_every,
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let trainer = std::thread::Builder::new()
        .name("update".into())
        .spawn(move || {
            let r = t.run();
            let _ = done_tx.send(());
            r
        })
        .map_err(|e| LearnerServiceError::Task {
            what: "starting the update thread",
            reason: e.to_string(),
        })?;
    tokio::select! {
        () = shutdown => info!("stop requested"),
        _ = done_rx => info!("update loop ended"),
        () = serving.ended() => info!("the gRPC server ended"),
    }
    // NOT_SERVING, then `stop` ends the update loop (a last publish and checkpoint follow), the
    // sampler and the poll; open connections drain meanwhile.
    let served = serving.shut_down(DRAIN_GRACE).await;
    let trained = tokio::task::spawn_blocking(move || trainer.join())
        .await
        .map_err(|e| LearnerServiceError::Task {
            what: "joining the update thread",
            reason: e.to_string(),
        })?
        .map_err(|_| LearnerServiceError::Task {
            what: "the update thread",
            reason: "it panicked".into(),
        })?;
    let sampled = sampler.await;
    let _ = poller.await;
    info!(
        updates = shared.updates.load(Ordering::Relaxed),
        version = shared.version.load(Ordering::Relaxed),
        "learner stopped"
    );
    // A replay-server of another transition shape ended the run: that is its error.
    if let Ok(Err(e)) = sampled {
        return Err(LearnerServiceError::Layout(e));
    }
    trained?;
    Ok(served?)
}
