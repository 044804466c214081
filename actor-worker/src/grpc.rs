//! The actor's gRPC clients: the `Replay.Insert` stream with per-batch acknowledgements, the
//! `Policy.Watch` stream into [`PolicySlot`], and the reports to the learner (whose answer is
//! the active-actor count the pacing divides by). Each reconnects with backoff until `stop`;
//! the insert stream first asks the replay-server for the transition shape it stores
//! ([`check_replay_shape`]), and a shape other than this actor's stops the actor with an error
//! naming both (retrying could never succeed).

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use acrnav_ops::client::pause;
use acrnav_ops::connect::{ClientError, Connector, check_replay_shape};
use acrnav_proto::PolicyId;
use acrnav_proto::v1::{ActorReport, TransitionBatch, WatchPolicyRequest};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tracing::{debug, warn};

use crate::collector::ACT_DIM;
use crate::error::ActorError;
use crate::stats::WorkerStats;

/// A policy received, over gRPC or shared memory, for the collection thread to swap in.
#[derive(Debug)]
pub(crate) struct Incoming {
    pub(crate) id: PolicyId,
    pub(crate) learner_step: u64,
    pub(crate) bytes: Vec<u8>,
}

/// The newest policy received over gRPC, waiting for the collection thread.
#[derive(Debug, Default)]
pub(crate) struct PolicySlot {
    pub(crate) latest: Mutex<Option<Incoming>>,
}

/// `made`, or `None` when the loop should end: on stop, or when the address or TLS settings are
/// unusable (logged; retrying would not help). A [`Connector`] without `max_wait` retries with
/// backoff until one of those.
fn connected<T>(addr: &str, made: Result<T, ClientError>) -> Option<T> {
    match made {
        Ok(client) => Some(client),
        Err(e) if e.is_stopped() => None,
        Err(e) => {
            warn!(%addr, error = %e, "cannot connect");
            None
        }
    }
}

/// Streams the collection thread's batches (`rx`, of `obs_dim`-float observations) to the
/// replay-server at `addr` until `stop` or the collector's end. On every (re)connect it first
/// checks the replay-server's shape ([`check_replay_shape`]): a mismatch cancels `stop` and is
/// returned, so the actor ends with that error instead of having each batch refused forever.
pub(crate) async fn grpc_insert_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    obs_dim: usize,
    mut rx: mpsc::Receiver<TransitionBatch>,
    stats: Arc<WorkerStats>,
    stop: CancellationToken,
) -> Result<(), ActorError> {
    let connector = Connector::new(security).until(stop.clone());
    let mut first = true;
    'connect: loop {
        let Some(mut client) = connected(&addr, connector.replay(&addr).await) else {
            // Stopping: whatever is queued is lost.
            while let Ok(b) = rx.try_recv() {
                stats
                    .dropped
                    .fetch_add(u64::from(b.count), Ordering::Relaxed);
            }
            return Ok(());
        };
        if let Err(e) = check_replay_shape(&mut client, &addr, "actor", obs_dim, ACT_DIM).await {
            stop.cancel();
            return Err(ActorError::Layout(e));
        }
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let (tx, stream_rx) = mpsc::channel::<TransitionBatch>(4);
        let mut in_flight: VecDeque<(u64, u32)> = VecDeque::new();
        // Send the first batch before opening the stream so the call has something to carry.
        let Some(firstb) = rx.recv().await else {
            return Ok(());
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
                    pause(&stop, Duration::from_secs(5)).await;
                } else {
                    warn!(%addr, %status, "insert stream refused; reconnecting");
                    pause(&stop, Duration::from_millis(200)).await;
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
                        if tx.is_none() { return Ok(()); }
                        warn!(%addr, "replay-server closed the insert stream; reconnecting");
                        drop_in_flight(&stats, &mut in_flight);
                        continue 'connect;
                    }
                    Err(status) => {
                        warn!(%addr, %status, "insert stream failed; reconnecting");
                        drop_in_flight(&stats, &mut in_flight);
                        if tx.is_none() { return Ok(()); }
                        pause(&stop, Duration::from_millis(200)).await;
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

pub(crate) async fn grpc_watch_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    actor_id: String,
    slot: Arc<PolicySlot>,
    stats: Arc<WorkerStats>,
    stop: CancellationToken,
) {
    let connector = Connector::new(security).until(stop.clone());
    let mut first = true;
    loop {
        let Some(mut client) = connected(&addr, connector.policy(&addr).await) else {
            return;
        };
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let held = stats.policy_id();
        let mut stream = match client
            .watch(WatchPolicyRequest {
                after_version: held.version,
                actor_id: actor_id.clone(),
                lineage: held.lineage,
            })
            .await
        {
            Ok(s) => s.into_inner(),
            Err(status) => {
                if status.code() == tonic::Code::Unauthenticated {
                    tracing::error!(%addr, %status, "the learner refused our token; retrying in 5 s");
                    pause(&stop, Duration::from_secs(5)).await;
                } else {
                    debug!(%addr, %status, "policy watch refused; retrying");
                    pause(&stop, Duration::from_millis(500)).await;
                }
                continue;
            }
        };
        loop {
            tokio::select! {
                m = stream.message() => match m {
                    Ok(Some(p)) => {
                        *slot.latest.lock().expect("slot") = Some(Incoming {
                            id: p.id(),
                            learner_step: p.learner_step,
                            bytes: p.safetensors,
                        });
                    }
                    Ok(None) | Err(_) => break,
                },
                () = stop.cancelled() => return,
            }
        }
        pause(&stop, Duration::from_millis(200)).await;
    }
}

pub(crate) async fn report_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    actor_id: String,
    stats: Arc<WorkerStats>,
    stop: CancellationToken,
) {
    let connector = Connector::new(security).until(stop.clone());
    let Some(mut client) = connected(&addr, connector.policy(&addr).await) else {
        return;
    };
    while pause(&stop, Duration::from_secs(1)).await {
        let r = ActorReport {
            actor_id: actor_id.clone(),
            policy_version: stats.policy_version.load(Ordering::Relaxed),
            env_steps: stats.env_steps.load(Ordering::Relaxed),
            episodes: stats.episodes.load(Ordering::Relaxed),
        };
        let mut req = tonic::Request::new(r);
        req.set_timeout(Duration::from_secs(2));
        let answer = tokio::select! {
            () = stop.cancelled() => return,
            answer = client.report(req) => answer,
        };
        match answer {
            Ok(ack) => stats
                .active_actors
                .store(u64::from(ack.into_inner().active_actors), Ordering::Relaxed),
            Err(status) => debug!(%status, "report to the learner failed"),
        }
    }
}
