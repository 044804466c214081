//! The one way every acrnav client connects: [`Connector`] holds the TLS and token settings
//! ([`Security`]), how long to keep trying and what stops it, and builds typed clients with the
//! message limits of [`acrnav_proto::MAX_MESSAGE_BYTES`] both ways.
//!
//! ```no_run
//! # async fn f() -> Result<(), acrnav_ops::connect::ClientError> {
//! use std::time::Duration;
//! use acrnav_ops::connect::Connector;
//! let connector = Connector::insecure().max_wait(Duration::from_secs(30));
//! let mut replay = connector.replay("127.0.0.1:50051").await?;
//! # let _ = &mut replay;
//! # Ok(()) }
//! ```
//!
//! A service's client loops use [`Connector::new`] with their shared [`Security`] and
//! [`Connector::until`] with their shutdown token, and no `max_wait`: they retry until stopped.
//!
//! [`check_replay_shape`] is what the actor and the learner ask a replay-server before they
//! insert or sample: a transition shape other than theirs can never work, so it is an error
//! ([`ShapeMismatch`]) and not a retry.

use std::sync::Arc;
use std::time::Duration;

use acrnav_proto::MAX_MESSAGE_BYTES;
use acrnav_proto::v1::ReplayInfoRequest;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::policy_client::PolicyClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use tokio_util::sync::CancellationToken;
use tonic::transport::Channel;
use tonic_health::pb::health_client::HealthClient;

use crate::OpsError;
use crate::client::{ConnectError, connect_with_backoff};
use crate::security::{AuthChannel, Security};

/// Why a [`Connector`] made no connection.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address or the TLS settings are unusable (retrying would not help).
    #[error(transparent)]
    Settings(#[from] OpsError),
    /// Every attempt failed until the wait ran out, or the connector was stopped.
    #[error(transparent)]
    Unreachable(#[from] ConnectError),
}

impl ClientError {
    /// `true` when the connector's stop token ended the attempts (a shutdown, not a fault).
    pub fn is_stopped(&self) -> bool {
        matches!(self, Self::Unreachable(ConnectError::Stopped { .. }))
    }
}

/// How a client connects: TLS and token, the longest wait, and the token that stops retrying.
///
/// Every attempt uses [`Security::endpoint`] (connect timeout, keep-alive, wide windows, TLS)
/// and [`connect_with_backoff`] (exponential backoff with jitter); every typed client carries
/// the token ([`Security::channel`]) and the message limits.
#[derive(Debug, Clone)]
pub struct Connector {
    security: Arc<Security>,
    max_wait: Option<Duration>,
    stop: CancellationToken,
}

/// Applies [`MAX_MESSAGE_BYTES`] both ways to a generated client (tonic's clients share no
/// trait for it).
macro_rules! limited {
    ($client:expr) => {
        $client
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES)
    };
}

impl Connector {
    /// Connects with `security`, retrying until it succeeds (no `max_wait`, no stop).
    pub fn new(security: Arc<Security>) -> Self {
        Self {
            security,
            max_wait: None,
            stop: CancellationToken::new(),
        }
    }

    /// No TLS, no token (the loopback default).
    pub fn insecure() -> Self {
        Self::new(Arc::new(Security::insecure()))
    }

    /// Gives up once `max_wait` has passed (`Duration::ZERO`: exactly one attempt).
    #[must_use]
    pub fn max_wait(mut self, max_wait: Duration) -> Self {
        self.max_wait = Some(max_wait);
        self
    }

    /// Gives up as soon as `stop` is cancelled, also in the middle of a backoff pause.
    #[must_use]
    pub fn until(mut self, stop: CancellationToken) -> Self {
        self.stop = stop;
        self
    }

    /// The settings it connects with.
    pub fn security(&self) -> &Security {
        &self.security
    }

    /// A connection to `addr` (`host:port` or a URI) with TLS but without the token: for raw
    /// `tonic::client::Grpc` use. Typed clients come from [`Self::channel`] and the methods below.
    pub async fn connect(&self, addr: &str) -> Result<Channel, ClientError> {
        let endpoint = self.security.endpoint(addr)?;
        Ok(connect_with_backoff(&endpoint, self.max_wait, &self.stop).await?)
    }

    /// A connection to `addr` whose requests carry the token.
    pub async fn channel(&self, addr: &str) -> Result<AuthChannel, ClientError> {
        Ok(self.security.channel(self.connect(addr).await?))
    }

    /// An `acrnav.v1.Replay` client (replay-server).
    pub async fn replay(&self, addr: &str) -> Result<ReplayClient<AuthChannel>, ClientError> {
        Ok(limited!(ReplayClient::new(self.channel(addr).await?)))
    }

    /// An `acrnav.v1.Policy` client (learner).
    pub async fn policy(&self, addr: &str) -> Result<PolicyClient<AuthChannel>, ClientError> {
        Ok(limited!(PolicyClient::new(self.channel(addr).await?)))
    }

    /// An `acrnav.v1.Monitor` client (any component).
    pub async fn monitor(&self, addr: &str) -> Result<MonitorClient<AuthChannel>, ClientError> {
        Ok(limited!(MonitorClient::new(self.channel(addr).await?)))
    }

    /// A `grpc.health.v1.Health` client (any component; health needs no token, but carrying it
    /// costs nothing).
    pub async fn health(&self, addr: &str) -> Result<HealthClient<AuthChannel>, ClientError> {
        Ok(limited!(HealthClient::new(self.channel(addr).await?)))
    }
}

/// The replay-server stores transitions of another shape than this client makes or learns from:
/// every batch would be refused (inserting) or of the wrong width (sampling).
#[derive(Debug, thiserror::Error)]
#[error(
    "the replay-server at {addr} stores transitions with obs_dim {replay_obs_dim} and act_dim \
     {replay_act_dim}, and this {client}'s are not of that shape ({source}): start the \
     replay-server with the --obs-dim of the training config (its observation layout)"
)]
pub struct ShapeMismatch {
    /// The replay-server's address.
    pub addr: String,
    /// Who asked: `actor` or `learner`.
    pub client: &'static str,
    /// The observation width the replay-server stores.
    pub replay_obs_dim: u32,
    /// The action width the replay-server stores.
    pub replay_act_dim: u32,
    /// Which dimension differs: the client's value, and the replay-server's.
    pub source: acrnav_proto::ValidationError,
}

/// Asks the replay-server at `addr` (`Replay.Info`) for the transition shape it stores and
/// compares it with the `client`'s `obs_dim` and `act_dim`, by the check the server applies to
/// every batch ([`acrnav_proto::validate::dims`]). An `Info` that fails (an older server, or the
/// connection lost) is no verdict: `Ok`, and the caller's stream meets whatever is wrong.
pub async fn check_replay_shape(
    replay: &mut ReplayClient<AuthChannel>,
    addr: &str,
    client: &'static str,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(), ShapeMismatch> {
    let info = match replay.info(ReplayInfoRequest {}).await {
        Ok(info) => info.into_inner(),
        Err(status) => {
            tracing::debug!(%addr, %status, "replay-server info unavailable");
            return Ok(());
        }
    };
    acrnav_proto::validate::dims(
        obs_dim as u64,
        act_dim as u64,
        info.obs_dim as usize,
        info.act_dim as usize,
    )
    .map_err(|source| ShapeMismatch {
        addr: addr.to_owned(),
        client,
        replay_obs_dim: info.obs_dim,
        replay_act_dim: info.act_dim,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dead_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    #[tokio::test]
    async fn bad_address_is_a_settings_error_without_retrying() {
        let err = Connector::insecure()
            .connect("not a uri \u{7f}")
            .await
            .unwrap_err();
        assert!(matches!(err, ClientError::Settings(_)), "{err}");
        assert!(!err.is_stopped());
    }

    #[tokio::test]
    async fn zero_wait_makes_one_attempt_and_stop_ends_the_retries() {
        let addr = format!("127.0.0.1:{}", dead_port());
        let err = Connector::insecure()
            .max_wait(Duration::ZERO)
            .monitor(&addr)
            .await
            .unwrap_err();
        assert!(
            matches!(
                err,
                ClientError::Unreachable(ConnectError::Unreachable { attempts: 1, .. })
            ),
            "{err}"
        );
        let stop = CancellationToken::new();
        let later = stop.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(150)).await;
            later.cancel();
        });
        let err = Connector::insecure()
            .until(stop)
            .replay(&addr)
            .await
            .unwrap_err();
        assert!(err.is_stopped(), "{err}");
    }

    #[tokio::test]
    async fn a_live_server_answers_a_typed_client() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (_reporter, health) = tonic_health::server::health_reporter();
        let stop = CancellationToken::new();
        let server = tokio::spawn({
            let stop = stop.clone();
            async move {
                tonic::transport::Server::builder()
                    .add_service(health)
                    .serve_with_incoming_shutdown(crate::incoming(listener), stop.cancelled_owned())
                    .await
            }
        });
        let mut client = Connector::insecure()
            .max_wait(Duration::from_secs(10))
            .health(&addr.to_string())
            .await
            .unwrap();
        let reply = client
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            reply.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32
        );
        stop.cancel();
        server.await.unwrap().unwrap();
    }
}
