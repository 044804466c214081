//! The learner's replay clients: the sampling stream that feeds the update thread, and the poll
//! of which actors the replay-server saw inserting.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use acrnav_ops::client::pause;
use acrnav_ops::connect::{Connector, ShapeMismatch, check_replay_shape};
use acrnav_proto::v1::{SampleStreamRequest, SampledBatch, StatsRequest};
use tokio_util::sync::CancellationToken;
use tracing::{debug, warn};

use crate::state::{ACT_DIM, ACTIVE_ACTOR_WINDOW, Inserters, Shared};

/// How often the learner asks the replay-server which actors inserted transitions lately.
const INSERTERS_POLL: Duration = Duration::from_secs(2);

/// Polls the replay-server's `Monitor/GetStats` every [`INSERTERS_POLL`] for the actors it saw
/// inserting within [`ACTIVE_ACTOR_WINDOW`] (see [`crate::state::count_active`]); reconnects with backoff.
pub(crate) async fn inserters_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    shared: Arc<Shared>,
    stop: CancellationToken,
) {
    let connector = Connector::new(security).until(stop.clone());
    while !stop.is_cancelled() {
        // A bad address is reported by sample_loop; stopping ends both.
        let Ok(mut client) = connector.monitor(&addr).await else {
            return;
        };
        while !stop.is_cancelled() {
            let stats = tokio::select! {
                () = stop.cancelled() => return,
                stats = client.get_stats(StatsRequest {}) => stats,
            };
            match stats {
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
            if !pause(&stop, INSERTERS_POLL).await {
                return;
            }
        }
        if !pause(&stop, INSERTERS_POLL).await {
            return;
        }
    }
}

/// What the learner samples: batches of `batch_size` transitions of `obs_dim`-float
/// observations, `prefetch` of them in flight.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sampling {
    pub(crate) obs_dim: usize,
    pub(crate) batch_size: u32,
    pub(crate) prefetch: u32,
}

/// Keeps a `Replay.SampleStream` of `sampling`'s batches open and hands each batch to the update
/// thread through `tx`; reconnects with backoff until `stop`. On every (re)connect it first
/// checks that the replay-server stores transitions of `sampling.obs_dim` floats
/// ([`check_replay_shape`]): a mismatch cancels `stop` and is returned, so the learner ends with
/// that error instead of counting every batch as bad.
pub(crate) async fn sample_loop(
    security: Arc<acrnav_ops::Security>,
    addr: String,
    sampling: Sampling,
    tx: std::sync::mpsc::SyncSender<SampledBatch>,
    shared: Arc<Shared>,
    stop: CancellationToken,
) -> Result<(), ShapeMismatch> {
    let connector = Connector::new(security).until(stop.clone());
    while !stop.is_cancelled() {
        let mut client = match connector.replay(&addr).await {
            Ok(c) => c,
            Err(e) if e.is_stopped() => {
                debug!(%addr, "stopped connecting to the replay-server");
                return Ok(());
            }
            Err(e) => {
                warn!(%addr, error = %e, "cannot connect to the replay-server");
                return Ok(());
            }
        };
        if let Err(e) = check_replay_shape(
            &mut client,
            &addr,
            "learner",
            sampling.obs_dim,
            ACT_DIM as usize,
        )
        .await
        {
            stop.cancel();
            return Err(e);
        }
        let mut stream = match client
            .sample_stream(SampleStreamRequest {
                batch_size: sampling.batch_size,
                prefetch: sampling.prefetch,
                max_batches: 0,
            })
            .await
        {
            Ok(s) => s.into_inner(),
            Err(status) => {
                shared.sample_errors.fetch_add(1, Ordering::Relaxed);
                if status.code() == tonic::Code::Unauthenticated {
                    tracing::error!(%status, "the replay-server refused our token; retrying in 5 s");
                    pause(&stop, Duration::from_secs(5)).await;
                } else {
                    debug!(%status, "sample stream refused; retrying");
                    pause(&stop, Duration::from_millis(500)).await;
                }
                continue;
            }
        };
        loop {
            let next = tokio::select! {
                () = stop.cancelled() => return Ok(()),
                next = stream.message() => next,
            };
            match next {
                Ok(Some(b)) => {
                    shared
                        .replay_inserted
                        .store(b.total_inserted, Ordering::Relaxed);
                    // The update thread drains the channel; block this task, not the runtime.
                    let tx = tx.clone();
                    match tokio::task::spawn_blocking(move || tx.send(b).is_ok()).await {
                        Ok(true) => {}
                        _ => return Ok(()),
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
        pause(&stop, Duration::from_millis(200)).await;
    }
    Ok(())
}
