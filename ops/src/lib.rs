//! `acrnav-ops`: what every acrnav server (replay-server, learner, actor-worker) and client
//! shares to run on a cluster network.
//!
//! - **Access control** ([`security`]): TLS (rustls) on every gRPC endpoint when a certificate
//!   and key are configured, the CA that clients trust, and a shared token (from a file or the
//!   environment, never a flag value) that the data-plane RPCs require: `Replay/*` (insert,
//!   sample, checkpoint, info) and `Policy/*` (weights, reports). Monitoring
//!   (`acrnav.v1.Monitor`, reflection) is readable without it unless `--protect-monitoring`;
//!   `grpc.health.v1` always is. A missing or wrong token gets `UNAUTHENTICATED` before the
//!   request reaches the service, so it changes nothing.
//! - **Clients** ([`client`]): endpoints with connect timeouts, HTTP/2 keep-alive (a dead peer
//!   is noticed within [`client::KEEPALIVE_TIMEOUT`] instead of a hang), wide flow-control
//!   windows, and connection with exponential backoff; every client is built by one
//!   [`connect::Connector`].
//! - **Metrics** ([`metrics`]): the component's `Monitor/GetStats` rendered in the Prometheus
//!   text format on `GET /metrics` of an HTTP/1.1 listener (`--metrics-listen`): HTTPS with the
//!   servers' certificate when they serve TLS, plain HTTP otherwise or with
//!   `--metrics-plaintext`.
//! - **Health for probes**: kubelet's native gRPC probes cannot speak TLS, so `--health-listen`
//!   serves `grpc.health.v1` alone, in plaintext, sharing the main server's serving status.
//!
//! # Layout
//! - [`OpsArgs`]: the flags every binary flattens in; [`Ops`]: them, resolved and bound.
//! - [`security`]: the settings, [`Security`], the server check, [`security::AuthLayer`], and
//!   the client side, [`security::TokenInterceptor`].
//! - [`client`]: endpoint settings, [`client::configure`], and [`client::connect_with_backoff`].
//! - [`connect`]: the one way clients connect, [`connect::Connector`] (security, longest wait,
//!   stop token) and its typed clients with the message limits.
//! - [`metrics`]: the text format, [`metrics::render`], and the endpoint, [`metrics::serve`].
//! - [`limits`]: connections per server and per peer address, streams per connection;
//!   [`incoming`], the accepted-connection stream every server serves from.
//! - [`certs`]: a private CA and server certificate ([`certs::generate`], `acrnav certs`).
//! - [`serve`]: one server's life, [`serve::Serving`]: health, reflection, side listeners,
//!   `NOT_SERVING` at shutdown, a bounded drain.
//! - [`error`]: the crate's error, [`OpsError`].
//! - [`reflection`]: the reflection service of a server, advertising only what it serves.
//! - [`process`]: a server binary's first steps: [`process::init_logging`],
//!   [`process::serve`] (runtime, signals, ops, listener, then the library's `run`) and
//!   [`process::bind_announced`] (bind, announce, address file).
//! - [`children`]: child processes of a supervisor or a benchmark ([`children::spawn`],
//!   [`children::wait_addr`], [`children::respawn`], [`children::stop`]).
//! - [`shutdown_signal`]: Ctrl-C / SIGTERM handlers, registered before the server starts.

pub mod certs;
pub mod children;
pub mod client;
pub mod connect;
pub mod error;
pub mod limits;
pub mod metrics;
pub mod process;
pub mod security;
pub mod serve;

use std::net::SocketAddr;

use acrnav_proto::v1::monitor_server::Monitor;
use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tonic_health::pb::health_server::{Health, HealthServer};
use tracing::{info, warn};

pub use error::OpsError;

/// `grpc.health.v1.Health`, which every acrnav server serves.
pub const HEALTH_SERVICE: &str = "grpc.health.v1.Health";
/// `grpc.reflection.v1.ServerReflection`, which every acrnav server serves.
pub const REFLECTION_SERVICE: &str = "grpc.reflection.v1.ServerReflection";

/// Registers SIGINT (Ctrl-C) and SIGTERM handlers now, inside the Tokio runtime, and returns a
/// future that resolves on the first of them: the `shutdown` every binary hands its server.
///
/// Registering at once, before the server binds or writes its address file, matters: a handler
/// created inside an `async fn` exists only once that future is first polled, and a SIGTERM
/// that arrives earlier (a supervisor stopping a server that is already serving) takes the
/// default action, killing the process without its final checkpoint.
pub fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = ()> + Send + 'static>
{
    use tokio::signal::unix::{SignalKind, signal};
    let mut interrupt = signal(SignalKind::interrupt())?;
    let mut terminate = signal(SignalKind::terminate())?;
    Ok(async move {
        tokio::select! {
            _ = interrupt.recv() => info!("SIGINT received"),
            _ = terminate.recv() => info!("SIGTERM received"),
        }
    })
}

/// The reflection service of a server whose own services are `served` (fully qualified, e.g.
/// `acrnav_proto::v1::replay_server::SERVICE_NAME`): it lists those, health and itself, and no
/// other service of the acrnav descriptors, so a stock client asking an actor for `Replay` is
/// told it is not there instead of being offered it and getting `UNIMPLEMENTED`.
pub fn reflection(
    served: &[&str],
) -> Result<
    tonic_reflection::server::v1::ServerReflectionServer<
        impl tonic_reflection::server::v1::ServerReflection,
    >,
    tonic_reflection::server::Error,
> {
    let mut builder = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(acrnav_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .with_service_name(HEALTH_SERVICE)
        .with_service_name(REFLECTION_SERVICE);
    for name in served {
        builder = builder.with_service_name(*name);
    }
    builder.build_v1()
}
pub use security::{AuthChannel, ClientSecurityArgs, Security, SecurityArgs};

/// The operational flags of every acrnav server: access control, metrics and probe listeners.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct OpsArgs {
    /// TLS and token settings.
    #[command(flatten)]
    pub security: SecurityArgs,
    /// Serve Prometheus metrics (`GET /metrics`) on this address: over HTTPS with the servers'
    /// certificate when `--tls-cert`/`--tls-key` are set, else plain HTTP.
    #[arg(long, value_name = "ADDR")]
    pub metrics_listen: Option<SocketAddr>,
    /// Serve the metrics in plain HTTP even with `--tls-cert` (for a scraper that cannot speak
    /// TLS); with `--protect-monitoring` the token then crosses the network in the clear.
    #[arg(long)]
    pub metrics_plaintext: bool,
    /// Serve `grpc.health.v1` alone, in plaintext and without a token, on this address (for
    /// kubelet's gRPC probes, which cannot speak TLS).
    #[arg(long, value_name = "ADDR")]
    pub health_listen: Option<SocketAddr>,
}

/// [`OpsArgs`] resolved: the security settings loaded and the side listeners bound.
#[derive(Debug, Default)]
pub struct Ops {
    /// TLS and token.
    pub security: Security,
    metrics: Option<TcpListener>,
    /// `--metrics-plaintext`: plain HTTP on the metrics listener even with server TLS.
    metrics_plaintext: bool,
    health: Option<TcpListener>,
}

impl Ops {
    /// Loads the security settings (files, `ACRNAV_TOKEN`, `ACRNAV_TOKEN_FILE`) and binds the
    /// metrics and health listeners.
    pub async fn bind(args: &OpsArgs) -> Result<Self, OpsError> {
        let security = Security::from_args(&args.security)?;
        let metrics = bind_opt(args.metrics_listen, "--metrics-listen").await?;
        let health = bind_opt(args.health_listen, "--health-listen").await?;
        Ok(Self {
            security,
            metrics,
            metrics_plaintext: args.metrics_plaintext,
            health,
        })
    }

    /// Ops with these settings and already bound listeners (tests bind port 0); the metrics
    /// are served over TLS when `security` serves TLS.
    pub fn new(
        security: Security,
        metrics: Option<TcpListener>,
        health: Option<TcpListener>,
    ) -> Self {
        Self {
            security,
            metrics,
            metrics_plaintext: false,
            health,
        }
    }

    /// The metrics listener's address, when one is bound.
    pub fn metrics_addr(&self) -> Option<SocketAddr> {
        self.metrics.as_ref().and_then(|l| l.local_addr().ok())
    }

    /// The plaintext health listener's address, when one is bound.
    pub fn health_addr(&self) -> Option<SocketAddr> {
        self.health.as_ref().and_then(|l| l.local_addr().ok())
    }

    /// Starts the metrics endpoint (rendering `monitor`'s stats; HTTPS when the servers have
    /// TLS, unless `--metrics-plaintext`) and the plaintext health server (sharing `health`'s
    /// statuses) on their listeners, if bound, until `stop`. Fails only on a certificate or key
    /// that rustls refuses.
    pub fn spawn_side_servers<M, H>(
        &mut self,
        monitor: M,
        health: HealthServer<H>,
        stop: &CancellationToken,
    ) -> Result<Vec<JoinHandle<()>>, OpsError>
    where
        M: Monitor,
        H: Health,
    {
        let mut tasks = Vec::new();
        if let Some(listener) = self.metrics.take() {
            let tls = if self.metrics_plaintext {
                None
            } else {
                self.security.http_tls()?
            };
            let credential = self.security.metrics_credential();
            if let Ok(addr) = listener.local_addr() {
                info!(%addr, tls = tls.is_some(), "serving Prometheus metrics on /metrics");
                if tls.is_none() && credential.is_some() && !addr.ip().is_loopback() {
                    warn!(%addr, "the metrics are served in plain HTTP on a non-loopback address: the token scrapers send crosses the network in the clear (serve TLS with --tls-cert, without --metrics-plaintext)");
                }
            }
            tasks.push(tokio::spawn(metrics::serve(
                listener,
                monitor,
                metrics::Access {
                    credential,
                    rejected: self.security.rejected_counter(),
                },
                tls,
                stop.clone(),
            )));
        }
        if let Some(listener) = self.health.take() {
            if let Ok(addr) = listener.local_addr() {
                info!(%addr, "serving plaintext grpc.health.v1 for probes");
            }
            let stop = stop.clone();
            tasks.push(tokio::spawn(async move {
                let served = tonic::transport::Server::builder()
                    .add_service(health)
                    .serve_with_incoming_shutdown(incoming(listener), stop.cancelled_owned())
                    .await;
                if let Err(e) = served {
                    warn!(error = %e, "health server failed");
                }
            }));
        }
        Ok(tasks)
    }
}

pub use limits::incoming;

async fn bind_opt(
    addr: Option<SocketAddr>,
    flag: &'static str,
) -> Result<Option<TcpListener>, OpsError> {
    let Some(addr) = addr else {
        return Ok(None);
    };
    TcpListener::bind(addr)
        .await
        .map(Some)
        .map_err(|source| OpsError::Bind { flag, addr, source })
}
