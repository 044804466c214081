//! The gRPC handlers: `acrnav.v1.Replay` and `acrnav.v1.Monitor`.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use acrnav_proto::v1;
use acrnav_proto::v1::monitor_server::Monitor;
use acrnav_proto::v1::replay_server::Replay;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
use tonic::metadata::MetadataMap;
use tonic::{Code, Request, Response, Status, Streaming};
use tracing::{debug, info};

use crate::error::ServerError;
use crate::state::{Shared, Wait};

/// Acks buffered per insert stream.
const INSERT_ACKS_IN_FLIGHT: usize = 32;

/// The `acrnav.v1.Replay` service.
#[derive(Clone)]
pub struct ReplayService {
    pub(crate) shared: Arc<Shared>,
}

/// The `acrnav.v1.Monitor` service of the replay server.
#[derive(Clone)]
pub struct MonitorService {
    pub(crate) shared: Arc<Shared>,
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// The client's deadline (`grpc-timeout` header), if any.
pub(crate) fn grpc_timeout(metadata: &MetadataMap) -> Option<Duration> {
    let value = metadata.get("grpc-timeout")?.to_str().ok()?;
    if value.len() < 2 {
        return None;
    }
    let (digits, unit) = value.split_at(value.len() - 1);
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

impl ReplayService {
    fn check_batch_size(&self, batch_size: u32) -> Result<usize, Status> {
        let max = self.shared.config.max_sample_batch;
        if batch_size == 0 || batch_size as usize > max {
            return Err(Status::invalid_argument(format!(
                "field `batch_size` is {batch_size}, expected 1 to {max}"
            )));
        }
        Ok(batch_size as usize)
    }

    /// How long a unary `Sample` may wait: the configured timeout, or (a little before) the
    /// client's deadline when that comes first, so the answer is ours, not tonic's `CANCELLED`.
    fn sample_wait(&self, metadata: &MetadataMap) -> Wait {
        let configured = Duration::from_secs_f64(self.shared.config.rate_limiter.timeout_s);
        let now = tokio::time::Instant::now();
        match grpc_timeout(metadata) {
            Some(deadline) if deadline <= configured => {
                let margin = (deadline / 10).min(Duration::from_millis(100));
                Wait {
                    until: Some(now + deadline.saturating_sub(margin)),
                    code: Code::DeadlineExceeded,
                }
            }
            _ => Wait {
                until: Some(now + configured),
                code: Code::ResourceExhausted,
            },
        }
    }
}

#[tonic::async_trait]
impl Replay for ReplayService {
    type InsertStream = BoxStream<v1::InsertAck>;
    type SampleStreamStream = BoxStream<v1::SampledBatch>;

    async fn insert(
        &self,
        request: Request<Streaming<v1::TransitionBatch>>,
    ) -> Result<Response<Self::InsertStream>, Status> {
        let peer = request.remote_addr();
        let mut inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(INSERT_ACKS_IN_FLIGHT);
        let shared = Arc::clone(&self.shared);
        tokio::spawn(async move {
            loop {
                let message = tokio::select! {
                    m = inbound.next() => m,
                    () = shared.shutdown.cancelled() => {
                        let _ = tx.send(Err(Status::unavailable("replay server is shutting down"))).await;
                        break;
                    }
                };
                let batch = match message {
                    None => break,
                    Some(Ok(batch)) => batch,
                    Some(Err(status)) => {
                        // An undecodable message (INTERNAL from the codec) or a broken stream:
                        // end the reply with that status, not with OK as if all went well.
                        debug!(?peer, %status, "insert stream failed");
                        let _ = tx.send(Err(status)).await;
                        break;
                    }
                };
                let reply = shared.insert_grpc(&batch).await;
                let failed = reply.is_err();
                if tx.send(reply).await.is_err() || failed {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn sample(
        &self,
        request: Request<v1::SampleRequest>,
    ) -> Result<Response<v1::SampledBatch>, Status> {
        let wait = self.sample_wait(request.metadata());
        let n = self.check_batch_size(request.get_ref().batch_size)?;
        let mut rng = self.shared.rng();
        let batch = self.shared.sample(n, &mut rng, wait).await?;
        Ok(Response::new(batch))
    }

    async fn sample_stream(
        &self,
        request: Request<v1::SampleStreamRequest>,
    ) -> Result<Response<Self::SampleStreamStream>, Status> {
        let req = request.into_inner();
        let n = self.check_batch_size(req.batch_size)?;
        let cfg = &self.shared.config;
        let prefetch = match req.prefetch as usize {
            0 => cfg.default_prefetch,
            p if p > cfg.max_prefetch => {
                return Err(Status::invalid_argument(format!(
                    "field `prefetch` is {p}, expected at most {}",
                    cfg.max_prefetch
                )));
            }
            p => p,
        };
        let max_batches = req.max_batches;
        let (tx, rx) = mpsc::channel(prefetch);
        let shared = Arc::clone(&self.shared);
        tokio::spawn(async move {
            let mut rng = shared.rng();
            let mut sent = 0u64;
            while max_batches == 0 || sent < max_batches {
                // A slot first, so at most `prefetch` batches are drawn ahead of the client.
                let permit = tokio::select! {
                    p = tx.reserve() => match p { Ok(p) => p, Err(_) => break },
                    () = shared.shutdown.cancelled() => break,
                };
                let result = tokio::select! {
                    r = shared.sample(n, &mut rng, Wait::FOREVER) => r,
                    () = tx.closed() => break,
                };
                let failed = result.is_err();
                permit.send(result);
                if failed {
                    break;
                }
                sent += 1;
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn checkpoint(
        &self,
        _request: Request<v1::CheckpointRequest>,
    ) -> Result<Response<v1::CheckpointReply>, Status> {
        match self.shared.checkpoint_requested().await {
            Ok(record) => Ok(Response::new(v1::CheckpointReply {
                path: record.path.display().to_string(),
                transitions: record.transitions,
                bytes: record.bytes,
                seconds: record.seconds,
            })),
            Err(ServerError::NoCheckpointDir) => Err(Status::failed_precondition(
                ServerError::NoCheckpointDir.to_string(),
            )),
            Err(e) => Err(Status::internal(format!("checkpoint failed: {e}"))),
        }
    }

    async fn info(
        &self,
        _request: Request<v1::ReplayInfoRequest>,
    ) -> Result<Response<v1::ReplayInfo>, Status> {
        Ok(Response::new(self.shared.info()))
    }
}

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_stats(
        &self,
        _request: Request<v1::StatsRequest>,
    ) -> Result<Response<v1::Stats>, Status> {
        Ok(Response::new(self.shared.stats()))
    }
}

/// Logs the end of the server's life with its totals.
pub(crate) fn log_totals(shared: &Shared) {
    let stats = shared.stats();
    let counter = |k: &str| stats.counters.get(k).copied().unwrap_or(0.0);
    info!(
        inserted_grpc = counter("inserted_grpc_total"),
        inserted_shm = counter("inserted_shm_total"),
        sampled = counter("sampled_total"),
        rejected = counter("rejected_batches_total"),
        size = stats.gauges.get("buffer_size").copied().unwrap_or(0.0),
        "replay server totals"
    );
}
