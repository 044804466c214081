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
//!
//! With TLS and the token: [`secure_replay_client`] and an [`acrnav_ops::Security`].

use std::time::Duration;

use acrnav_ops::Security;
use acrnav_ops::client::ConnectError;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use tonic::transport::Channel;

pub use acrnav_ops::client::{
    CONNECTION_WINDOW_BYTES, FIRST_BACKOFF, MAX_BACKOFF, STREAM_WINDOW_BYTES,
};
pub use acrnav_ops::{AuthChannel, OpsError};

/// Why no connection was made.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address or the TLS settings are unusable.
    #[error(transparent)]
    Settings(#[from] OpsError),
    /// Every attempt failed until the wait ran out.
    #[error(transparent)]
    Unreachable(#[from] ConnectError),
}

/// `host:port` as `http://host:port`; addresses with a scheme are kept.
pub fn endpoint_uri(addr: &str) -> String {
    acrnav_ops::client::endpoint_uri(addr, false)
}

/// Connects to `addr` (`host:port` or a URI) without TLS, retrying with exponential backoff
/// ([`FIRST_BACKOFF`] doubling to [`MAX_BACKOFF`]) until `max_wait` has passed. At least one
/// attempt is made.
pub async fn connect_with_backoff(addr: &str, max_wait: Duration) -> Result<Channel, ClientError> {
    connect(addr, max_wait, &Security::insecure()).await
}

/// [`connect_with_backoff`] with `security`'s TLS settings (the token is added by
/// [`Security::channel`]).
pub async fn connect(
    addr: &str,
    max_wait: Duration,
    security: &Security,
) -> Result<Channel, ClientError> {
    let endpoint = security.endpoint(addr)?;
    Ok(acrnav_ops::client::connect_with_backoff(
        &endpoint,
        Some(max_wait),
        &tokio_util::sync::CancellationToken::new(),
    )
    .await?)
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

/// A `Replay` client with `security`'s TLS and token.
pub async fn secure_replay_client(
    addr: &str,
    max_wait: Duration,
    security: &Security,
) -> Result<ReplayClient<AuthChannel>, ClientError> {
    let channel = security.channel(connect(addr, max_wait, security).await?);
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
