//! Client helpers for the actor-worker, the learner and tools: connect to a server that may
//! not be up yet, with exponential backoff bounded by a total wait.
//!
//! ```no_run
//! # async fn f() -> Result<(), Box<dyn std::error::Error>> {
//! use std::time::Duration;
//! use acrnav_replay_server::client;
//! let mut replay = client::replay_client("127.0.0.1:50051", Duration::from_secs(30)).await?;
//! let info = replay.info(acrnav_proto::v1::ReplayInfoRequest {}).await?.into_inner();
//! println!("{} transitions", info.size);
//! # Ok(()) }
//! ```

use std::time::Duration;

use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use tokio::time::Instant;
use tonic::transport::{Channel, Endpoint};
use tracing::debug;

/// First pause between connection attempts; doubled after each failure up to [`MAX_BACKOFF`].
pub const FIRST_BACKOFF: Duration = Duration::from_millis(50);
/// Longest pause between connection attempts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// HTTP/2 stream flow-control window of the server and of these clients (h2's default of
/// 64 KiB would stall every batch of more than ~170 transitions on a window update).
pub const STREAM_WINDOW_BYTES: u32 = 8 << 20;
/// HTTP/2 connection flow-control window of the server and of these clients.
pub const CONNECTION_WINDOW_BYTES: u32 = 32 << 20;

/// Why no connection was made.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address is not a valid URI.
    #[error("invalid server address `{addr}`: {reason}")]
    InvalidAddress {
        /// The address given.
        addr: String,
        /// The parser's error.
        reason: String,
    },
    /// Every attempt failed until the wait ran out.
    #[error("cannot connect to {addr} after {attempts} attempts in {waited:?}: {last_error}")]
    Unreachable {
        /// The address given.
        addr: String,
        /// Attempts made.
        attempts: u32,
        /// Time spent.
        waited: Duration,
        /// The last attempt's error.
        last_error: String,
    },
}

/// `host:port` as `http://host:port`; addresses with a scheme are kept.
pub fn endpoint_uri(addr: &str) -> String {
    if addr.contains("://") {
        addr.to_owned()
    } else {
        format!("http://{addr}")
    }
}

/// Connects to `addr` (`host:port` or a URI), retrying with exponential backoff
/// ([`FIRST_BACKOFF`] doubling to [`MAX_BACKOFF`]) until `max_wait` has passed. At least one
/// attempt is made.
pub async fn connect_with_backoff(addr: &str, max_wait: Duration) -> Result<Channel, ClientError> {
    let endpoint = Endpoint::from_shared(endpoint_uri(addr))
        .map_err(|e| ClientError::InvalidAddress {
            addr: addr.to_owned(),
            reason: e.to_string(),
        })?
        .tcp_nodelay(true)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES));
    let start = Instant::now();
    let deadline = start + max_wait;
    let mut backoff = FIRST_BACKOFF;
    let mut attempts = 0;
    loop {
        attempts += 1;
        let remaining = deadline.saturating_duration_since(Instant::now());
        let attempt = endpoint
            .clone()
            .connect_timeout(remaining.clamp(Duration::from_millis(100), MAX_BACKOFF * 2));
        let error = match attempt.connect().await {
            Ok(channel) => return Ok(channel),
            Err(e) => e,
        };
        let now = Instant::now();
        if now + backoff > deadline {
            return Err(ClientError::Unreachable {
                addr: addr.to_owned(),
                attempts,
                waited: now - start,
                last_error: source_chain(&error),
            });
        }
        debug!(addr, attempts, error = %source_chain(&error), ?backoff, "server not reachable yet");
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(MAX_BACKOFF);
    }
}

/// A `Replay` client on a new connection (see [`connect_with_backoff`]), with message limits
/// of [`acrnav_proto::MAX_MESSAGE_BYTES`] both ways.
pub async fn replay_client(
    addr: &str,
    max_wait: Duration,
) -> Result<ReplayClient<Channel>, ClientError> {
    let channel = connect_with_backoff(addr, max_wait).await?;
    Ok(ReplayClient::new(channel)
        .max_decoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES))
}

/// A `Monitor` client on a new connection (see [`connect_with_backoff`]).
pub async fn monitor_client(
    addr: &str,
    max_wait: Duration,
) -> Result<MonitorClient<Channel>, ClientError> {
    Ok(MonitorClient::new(
        connect_with_backoff(addr, max_wait).await?,
    ))
}

/// An error and its sources, `: `-separated (tonic's transport errors hide the cause).
fn source_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}
