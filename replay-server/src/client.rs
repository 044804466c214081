//! Client helpers for the actor-worker, the learner and tools: connect to a server that may
//! not be up yet, with exponential backoff bounded by a total wait. Shorthands for
//! [`acrnav_ops::connect::Connector`], which every acrnav client connects through.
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

use std::sync::Arc;
use std::time::Duration;

use acrnav_ops::Security;
use acrnav_ops::connect::Connector;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use tonic::transport::Channel;

pub use acrnav_ops::client::{
    CONNECTION_WINDOW_BYTES, FIRST_BACKOFF, MAX_BACKOFF, STREAM_WINDOW_BYTES,
};
pub use acrnav_ops::connect::ClientError;
pub use acrnav_ops::{AuthChannel, OpsError};

/// `host:port` as `http://host:port`; addresses with a scheme are kept.
pub fn endpoint_uri(addr: &str) -> String {
    acrnav_ops::client::endpoint_uri(addr, false)
}

/// Connects to `addr` (`host:port` or a URI) without TLS, retrying with exponential backoff
/// ([`FIRST_BACKOFF`] doubling to [`MAX_BACKOFF`]) until `max_wait` has passed. At least one
/// attempt is made.
pub async fn connect_with_backoff(addr: &str, max_wait: Duration) -> Result<Channel, ClientError> {
    Connector::insecure().max_wait(max_wait).connect(addr).await
}

/// [`connect_with_backoff`] with `security`'s TLS settings (the token is added by
/// [`Security::channel`]).
pub async fn connect(
    addr: &str,
    max_wait: Duration,
    security: &Security,
) -> Result<Channel, ClientError> {
    Connector::new(Arc::new(security.clone()))
        .max_wait(max_wait)
        .connect(addr)
        .await
}

/// A `Replay` client on a new connection (see [`connect_with_backoff`]), with message limits
/// of [`acrnav_proto::MAX_MESSAGE_BYTES`] both ways.
pub async fn replay_client(
    addr: &str,
    max_wait: Duration,
) -> Result<ReplayClient<AuthChannel>, ClientError> {
    Connector::insecure().max_wait(max_wait).replay(addr).await
}

/// A `Replay` client with `security`'s TLS and token.
pub async fn secure_replay_client(
    addr: &str,
    max_wait: Duration,
    security: &Security,
) -> Result<ReplayClient<AuthChannel>, ClientError> {
    Connector::new(Arc::new(security.clone()))
        .max_wait(max_wait)
        .replay(addr)
        .await
}

/// A `Monitor` client on a new connection (see [`connect_with_backoff`]).
pub async fn monitor_client(
    addr: &str,
    max_wait: Duration,
) -> Result<MonitorClient<AuthChannel>, ClientError> {
    Connector::insecure().max_wait(max_wait).monitor(addr).await
}
