//! One acrnav gRPC server's life, written once for the replay-server, the learner and the
//! actors.
//!
//! [`Serving::start`] serves, on a listener the caller bound:
//! - `grpc.health.v1`: every service `SERVING` (and the server as a whole, `""`);
//! - reflection of exactly the services served ([`crate::reflection`]);
//! - `acrnav.v1.Monitor` (every component has one) and the component's own services;
//! - TLS, the token, HTTP/2 keep-alive and the flow-control windows ([`crate::Security::server`]),
//!   connection limits ([`crate::incoming`]);
//! - the metrics and plaintext health side listeners of [`Ops`], when bound.
//!
//! [`Serving::shut_down`] stops it in one order: health turns `NOT_SERVING` (a load balancer
//! stops sending before anything closes), the stop token is cancelled (the component's streams
//! end and the server stops accepting), open connections get `grace` to drain and are then
//! dropped, and the side listeners are joined.
//!
//! Invariant: the server task is awaited at most once; a server that ended early (its error)
//! is kept and returned by `shut_down`.

use std::net::SocketAddr;
use std::time::Duration;

use acrnav_proto::v1::monitor_server::{Monitor, MonitorServer};
use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tonic::transport::server::Router;
use tonic_health::ServingStatus;
use tonic_health::server::HealthReporter;
use tower::layer::util::{Identity as NoLayer, Stack};
use tracing::{info, warn};

use crate::security::AuthLayer;
use crate::{Ops, OpsError};

/// The layers of every acrnav server ([`Security::server`](crate::Security::server)).
pub type ServerLayer = Stack<AuthLayer, NoLayer>;
/// The router a component adds its services to in [`Serving::start`].
pub type ServerRouter = Router<ServerLayer>;

/// How long the learner and the actors let open connections drain at shutdown (the
/// replay-server's is its `shutdown_grace_s`): a client that keeps its connection open must not
/// hold a stop up.
pub const DRAIN_GRACE: Duration = Duration::from_secs(2);

/// A running server (see the module docs).
#[derive(Debug)]
pub struct Serving {
    addr: SocketAddr,
    health: HealthReporter,
    /// The names whose health status this server sets: `""` and every service.
    statuses: Vec<&'static str>,
    server: Option<JoinHandle<Result<(), tonic::transport::Error>>>,
    /// The result of a server that ended before `shut_down`.
    early: Option<Result<(), OpsError>>,
    side: Vec<JoinHandle<()>>,
    stop: CancellationToken,
}

impl Serving {
    /// Starts serving `monitor` and what `add` adds (whose fully qualified names are `served`)
    /// on `listener`, until `stop` is cancelled or [`Serving::shut_down`].
    pub async fn start<M: Monitor + Clone>(
        ops: &mut Ops,
        listener: TcpListener,
        served: &[&'static str],
        monitor: M,
        stop: &CancellationToken,
        add: impl FnOnce(ServerRouter) -> ServerRouter,
    ) -> Result<Self, OpsError> {
        let addr = listener.local_addr().map_err(|source| OpsError::Io {
            what: "reading the listener's address".into(),
            source,
        })?;
        let mut services = served.to_vec();
        services.push(acrnav_proto::v1::monitor_server::SERVICE_NAME);
        let (health, health_service) = tonic_health::server::health_reporter();
        let mut statuses = vec![""];
        statuses.extend(services.iter().copied());
        for name in &statuses {
            health
                .set_service_status(*name, ServingStatus::Serving)
                .await;
        }
        let reflection = crate::reflection(&services)?;
        let side = ops.spawn_side_servers(monitor.clone(), health_service.clone(), stop)?;
        let router = ops
            .security
            .server(addr)?
            .add_service(health_service)
            .add_service(reflection)
            .add_service(MonitorServer::new(monitor));
        let server = tokio::spawn(add(router).serve_with_incoming_shutdown(
            crate::incoming(listener),
            stop.clone().cancelled_owned(),
        ));
        info!(
            %addr,
            tls = ops.security.serves_tls(),
            client_certs = ops.security.requires_client_certs(),
            token = ops.security.has_token(),
            "serving gRPC"
        );
        Ok(Self {
            addr,
            health,
            statuses,
            server: Some(server),
            early: None,
            side,
            stop: stop.clone(),
        })
    }

    /// The address served.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Resolves when the server ends on its own (it failed, or `stop` was cancelled); pending
    /// after that. [`Serving::shut_down`] returns how it ended. Cancel-safe: for `select!` beside
    /// the component's own work.
    pub async fn ended(&mut self) {
        let Some(server) = self.server.as_mut() else {
            return std::future::pending().await;
        };
        let result = join_result(server.await);
        self.server = None;
        self.early = Some(result);
    }

    /// Stops serving in the order of the module docs; the server's error, if it failed.
    pub async fn shut_down(mut self, grace: Duration) -> Result<(), OpsError> {
        for name in &self.statuses {
            self.health
                .set_service_status(*name, ServingStatus::NotServing)
                .await;
        }
        self.stop.cancel();
        let result = match self.server.take() {
            None => self.early.take().unwrap_or(Ok(())),
            Some(mut server) => match tokio::time::timeout(grace, &mut server).await {
                Ok(r) => join_result(r),
                Err(_) => {
                    warn!(
                        ?grace,
                        addr = %self.addr,
                        "open connections did not close in time; dropping them"
                    );
                    server.abort();
                    Ok(())
                }
            },
        };
        for t in self.side.drain(..) {
            let _ = t.await;
        }
        result
    }
}

fn join_result(
    r: Result<Result<(), tonic::transport::Error>, tokio::task::JoinError>,
) -> Result<(), OpsError> {
    match r {
        Ok(served) => served.map_err(OpsError::from),
        Err(e) => Err(OpsError::Task {
            what: "gRPC server",
            reason: e.to_string(),
        }),
    }
}
