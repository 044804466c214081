//! TLS and the shared token.
//!
//! Servers: [`Security::server`] gives a `tonic` server builder with TLS (when
//! `--tls-cert`/`--tls-key` are set), mutual TLS (when `--tls-client-ca` is set too: a client
//! without a certificate signed by that CA fails the handshake, before any request) and the
//! [`AuthLayer`] (when a token is configured).
//! Clients: [`Security::endpoint`] (TLS with `--tls-ca`, presenting `--tls-client-cert` when a
//! server asks) and [`Security::channel`] (the token on every request).
//!
//! The token comes from `--token-file FILE`, else `ACRNAV_TOKEN_FILE`, else `ACRNAV_TOKEN`;
//! never from a flag value, which any user of the host could read in the process list. Leading
//! and trailing whitespace is ignored; an empty token is an error, not "no token", and so is a
//! token under [`MIN_TOKEN_BYTES`] or one that reads as an example's placeholder
//! ([`PLACEHOLDER_WORDS`]): the error names where the token came from.
//!
//! Which paths need the token: everything but `grpc.health.v1` (always open, for probes) and,
//! unless `protect_monitoring`, `acrnav.v1.Monitor`, reflection and the Prometheus endpoint
//! (`GET /metrics`, checked in [`crate::metrics`]: 401 without the token). The check runs as a tower
//! layer in front of every service, so a refused request never reaches a handler: it changes
//! nothing and costs one header comparison (constant time).

use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};

use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{
    Certificate, Channel, ClientTlsConfig, Endpoint, Identity, Server, ServerTlsConfig,
};
use tower::layer::util::{Identity as NoLayer, Stack};
use tower::{Layer, Service};
use tracing::warn;

use crate::OpsError;
use crate::error::error_chain;

/// Environment variable holding the shared token.
pub const TOKEN_ENV: &str = "ACRNAV_TOKEN";
/// Environment variable naming a file that holds the shared token.
pub const TOKEN_FILE_ENV: &str = "ACRNAV_TOKEN_FILE";
/// Shortest token accepted, by servers and clients alike: 16 bytes of base64 carry 96 bits.
pub const MIN_TOKEN_BYTES: usize = 16;
/// A token containing one of these (any case) is a placeholder from an example, refused.
pub const PLACEHOLDER_WORDS: [&str; 4] = ["replace-me", "placeholder", "not-a-secret", "changeme"];

/// Paths open without a token, always.
const ALWAYS_OPEN: &[&str] = &["/grpc.health.v1.Health/"];
/// Paths open without a token unless monitoring is protected.
const MONITORING: &[&str] = &[
    "/acrnav.v1.Monitor/",
    "/grpc.reflection.v1.ServerReflection/",
    "/grpc.reflection.v1alpha.ServerReflection/",
];

/// TLS and token flags of a server (which is also a client of the other components).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SecurityArgs {
    /// Serve TLS with this certificate chain (PEM; needs `--tls-key`).
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of `--tls-cert` (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: accept only clients presenting a certificate signed by this CA (PEM; needs
    /// `--tls-cert`). Health on `--health-listen` stays plaintext and open, for probes.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// Require the token for monitoring (`Monitor`, reflection, and `GET /metrics` on
    /// `--metrics-listen`) too; health stays open.
    #[arg(long)]
    pub protect_monitoring: bool,
    /// The client side: CA, server name, token.
    #[command(flatten)]
    pub client: ClientSecurityArgs,
}

/// TLS and token flags of a client (`acrnav status`, and every server's outgoing calls).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClientSecurityArgs {
    /// Connect to the other components over TLS, trusting this CA certificate (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// Server name expected in the other components' certificates (default: the address' host).
    #[arg(long, value_name = "NAME")]
    pub tls_domain: Option<String>,
    /// Mutual TLS: the certificate (PEM) to present to servers that ask for one (needs
    /// `--tls-client-key` and `--tls-ca`).
    #[arg(long, value_name = "FILE", requires = "tls_client_key")]
    pub tls_client_cert: Option<PathBuf>,
    /// The private key of `--tls-client-cert` (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_client_cert")]
    pub tls_client_key: Option<PathBuf>,
    /// File holding the shared token (else `ACRNAV_TOKEN_FILE`, else `ACRNAV_TOKEN`); the
    /// data-plane RPCs require it.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
}

impl From<ClientSecurityArgs> for SecurityArgs {
    fn from(client: ClientSecurityArgs) -> Self {
        Self {
            client,
            ..Self::default()
        }
    }
}

/// The shared secret, as a ready `authorization` header value.
#[derive(Clone)]
struct Token {
    header: MetadataValue<Ascii>,
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

impl Token {
    fn parse(raw: &str, origin: &str) -> Result<Self, OpsError> {
        let token = raw.trim();
        if token.is_empty() {
            return Err(OpsError::Invalid(format!(
                "the token from {origin} is empty"
            )));
        }
        if !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(OpsError::Invalid(format!(
                "the token from {origin} must be printable ASCII without spaces"
            )));
        }
        if token.len() < MIN_TOKEN_BYTES {
            return Err(OpsError::Invalid(format!(
                "the token from {origin} is {} bytes; at least {MIN_TOKEN_BYTES} are needed (e.g. `head -c 32 /dev/urandom | base64`)",
                token.len()
            )));
        }
        let lower = token.to_ascii_lowercase();
        if let Some(word) = PLACEHOLDER_WORDS.iter().find(|w| lower.contains(*w)) {
            return Err(OpsError::Invalid(format!(
                "the token from {origin} is a placeholder (it contains `{word}`): replace it with a random secret (e.g. `head -c 32 /dev/urandom | base64`)"
            )));
        }
        let header = format!("Bearer {token}").parse().map_err(|_| {
            OpsError::Invalid(format!("the token from {origin} is not a valid header"))
        })?;
        Ok(Self { header })
    }
}

/// The rustls crypto provider of the HTTPS endpoint: the process default if one is installed,
/// else *ring*'s, which is what tonic picks for the gRPC ports in the same case (the workspace
/// builds rustls with *ring* only, no aws-lc-rs). rustls 0.23.48 deprecated *ring*'s provider
/// for lacking post-quantum key exchange; it is the one this build has.
pub fn tls_provider() -> Arc<tokio_rustls::rustls::crypto::CryptoProvider> {
    use tokio_rustls::rustls::crypto::CryptoProvider;
    CryptoProvider::get_default().cloned().unwrap_or_else(|| {
        #[allow(deprecated)]
        Arc::new(tokio_rustls::rustls::crypto::ring::default_provider())
    })
}

/// Resolved TLS and token settings, shared by a process' servers and clients.
#[derive(Debug, Clone, Default)]
pub struct Security {
    server_tls: Option<(Vec<u8>, Vec<u8>)>,
    /// Mutual TLS: the CA client certificates must chain to.
    server_client_ca: Option<Vec<u8>>,
    client_ca: Option<Vec<u8>>,
    /// Mutual TLS: the certificate and key this process presents as a client.
    client_identity: Option<(Vec<u8>, Vec<u8>)>,
    domain: Option<String>,
    token: Option<Token>,
    protect_monitoring: bool,
    rejected: Arc<AtomicU64>,
}

impl Security {
    /// No TLS, no token (the loopback default).
    pub fn insecure() -> Self {
        Self::default()
    }

    /// Loads the files named by `args` and the token from `--token-file`, `ACRNAV_TOKEN_FILE`
    /// or `ACRNAV_TOKEN`.
    pub fn from_args(args: &SecurityArgs) -> Result<Self, OpsError> {
        Self::from_args_and_env(args, |k| std::env::var(k).ok())
    }

    /// [`Security::from_args`] with the environment given as a function (for tests).
    pub fn from_args_and_env(
        args: &SecurityArgs,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Self, OpsError> {
        let server_tls = match (&args.tls_cert, &args.tls_key) {
            (Some(c), Some(k)) => Some((read(c, "--tls-cert")?, read(k, "--tls-key")?)),
            (None, None) => None,
            _ => {
                return Err(OpsError::Invalid(
                    "--tls-cert and --tls-key go together".into(),
                ));
            }
        };
        let server_client_ca = match (&args.tls_client_ca, &server_tls) {
            (Some(p), Some(_)) => Some(read(p, "--tls-client-ca")?),
            (Some(_), None) => {
                return Err(OpsError::Invalid(
                    "--tls-client-ca (mutual TLS) needs --tls-cert and --tls-key".into(),
                ));
            }
            (None, _) => None,
        };
        let client_ca = args
            .client
            .tls_ca
            .as_deref()
            .map(|p| read(p, "--tls-ca"))
            .transpose()?;
        let client_identity = match (&args.client.tls_client_cert, &args.client.tls_client_key) {
            (Some(c), Some(k)) => {
                Some((read(c, "--tls-client-cert")?, read(k, "--tls-client-key")?))
            }
            (None, None) => None,
            _ => {
                return Err(OpsError::Invalid(
                    "--tls-client-cert and --tls-client-key go together".into(),
                ));
            }
        };
        if client_identity.is_some() && client_ca.is_none() {
            return Err(OpsError::Invalid(
                "--tls-client-cert (mutual TLS) needs --tls-ca: a client certificate is only sent over TLS".into(),
            ));
        }
        let token = if let Some(path) = &args.client.token_file {
            Some(token_from_file(path, "--token-file")?)
        } else if let Some(path) = env(TOKEN_FILE_ENV).filter(|p| !p.is_empty()) {
            Some(token_from_file(Path::new(&path), TOKEN_FILE_ENV)?)
        } else if let Some(raw) = env(TOKEN_ENV) {
            Some(Token::parse(&raw, TOKEN_ENV)?)
        } else {
            None
        };
        if args.protect_monitoring && token.is_none() {
            return Err(OpsError::Invalid(
                "--protect-monitoring needs a token (--token-file, ACRNAV_TOKEN_FILE or ACRNAV_TOKEN)"
                    .into(),
            ));
        }
        Ok(Self {
            server_tls,
            server_client_ca,
            client_ca,
            client_identity,
            domain: args.client.tls_domain.clone(),
            token,
            protect_monitoring: args.protect_monitoring,
            rejected: Arc::default(),
        })
    }

    /// With this token (for tests and tools).
    pub fn with_token(mut self, token: &str) -> Result<Self, OpsError> {
        self.token = Some(Token::parse(token, "the caller")?);
        Ok(self)
    }

    /// Serving TLS with this PEM certificate chain and key.
    pub fn with_server_tls(mut self, cert_pem: Vec<u8>, key_pem: Vec<u8>) -> Self {
        self.server_tls = Some((cert_pem, key_pem));
        self
    }

    /// Connecting over TLS, trusting this PEM CA, expecting `domain` (default: the host).
    pub fn with_client_tls(mut self, ca_pem: Vec<u8>, domain: Option<String>) -> Self {
        self.client_ca = Some(ca_pem);
        self.domain = domain;
        self
    }

    /// Mutual TLS as a server: accept only clients whose certificate chains to this PEM CA
    /// (takes effect with [`Security::with_server_tls`]).
    pub fn with_client_auth(mut self, ca_pem: Vec<u8>) -> Self {
        self.server_client_ca = Some(ca_pem);
        self
    }

    /// Mutual TLS as a client: present this PEM certificate and key (with
    /// [`Security::with_client_tls`]).
    pub fn with_client_identity(mut self, cert_pem: Vec<u8>, key_pem: Vec<u8>) -> Self {
        self.client_identity = Some((cert_pem, key_pem));
        self
    }

    /// Whether servers require client certificates (mutual TLS).
    pub fn requires_client_certs(&self) -> bool {
        self.server_tls.is_some() && self.server_client_ca.is_some()
    }

    /// Whether the data-plane RPCs require a token.
    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }

    /// Whether servers speak TLS.
    pub fn serves_tls(&self) -> bool {
        self.server_tls.is_some()
    }

    /// Whether clients connect over TLS.
    pub fn connects_tls(&self) -> bool {
        self.client_ca.is_some()
    }

    /// Requests refused for a missing or wrong token so far (all servers of this process).
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }

    /// The `authorization` header `GET /metrics` must carry: the token's, with
    /// `--protect-monitoring` and a token; `None` (open) otherwise.
    pub(crate) fn metrics_credential(&self) -> Option<http::HeaderValue> {
        if !self.protect_monitoring {
            return None;
        }
        self.token
            .as_ref()
            .and_then(|t| http::HeaderValue::from_bytes(t.header.as_bytes()).ok())
    }

    /// The TLS acceptor of the HTTP side listener (`GET /metrics`): the servers' certificate
    /// and key (`--tls-cert`/`--tls-key`), HTTP/1.1 by ALPN; `None` without them. No client
    /// certificate is asked for even with `--tls-client-ca`: Prometheus' usual scrape jobs do
    /// not present one, and the metrics are read-only, gated by the token with
    /// `--protect-monitoring` (and in the cluster by the NetworkPolicy).
    pub(crate) fn http_tls(&self) -> Result<Option<tokio_rustls::TlsAcceptor>, OpsError> {
        use tokio_rustls::rustls;
        use tokio_rustls::rustls::pki_types::pem::PemObject;
        use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
        let Some((cert, key)) = &self.server_tls else {
            return Ok(None);
        };
        let tls_error = |what: &str, reason: String| OpsError::Tls {
            what: format!("the metrics endpoint's TLS configuration: {what}"),
            reason,
        };
        let chain = CertificateDer::pem_slice_iter(cert)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| tls_error("--tls-cert", e.to_string()))?;
        if chain.is_empty() {
            return Err(tls_error("--tls-cert", "no PEM certificate in it".into()));
        }
        let key = PrivateKeyDer::from_pem_slice(key)
            .map_err(|e| tls_error("--tls-key", e.to_string()))?;
        let mut config = rustls::ServerConfig::builder_with_provider(tls_provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| tls_error("protocol versions", e.to_string()))?
            .with_no_client_auth()
            .with_single_cert(chain, key)
            .map_err(|e| tls_error("--tls-cert with --tls-key", e.to_string()))?;
        config.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(Some(tokio_rustls::TlsAcceptor::from(Arc::new(config))))
    }

    pub(crate) fn rejected_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.rejected)
    }

    /// A server builder with TLS (when configured), the token check in front of every service,
    /// and the settings every acrnav server shares: HTTP/2 keep-alive (a dead client is
    /// dropped), the wide flow-control windows of [`crate::client`], `TCP_NODELAY`, and
    /// [`crate::limits::MAX_CONCURRENT_STREAMS`] per connection. Serve it from
    /// [`crate::incoming`] (connection limits). Warns when `addr` is not loopback and neither
    /// TLS nor a token protects it.
    pub fn server(
        &self,
        addr: std::net::SocketAddr,
    ) -> Result<Server<Stack<AuthLayer, NoLayer>>, OpsError> {
        let mut builder = Server::builder()
            .http2_keepalive_interval(Some(crate::client::KEEPALIVE_INTERVAL))
            .http2_keepalive_timeout(Some(crate::client::KEEPALIVE_TIMEOUT))
            .initial_stream_window_size(Some(crate::client::STREAM_WINDOW_BYTES))
            .initial_connection_window_size(Some(crate::client::CONNECTION_WINDOW_BYTES))
            .max_concurrent_streams(Some(crate::limits::MAX_CONCURRENT_STREAMS))
            .tcp_nodelay(true);
        if let Some((cert, key)) = &self.server_tls {
            let mut tls = ServerTlsConfig::new().identity(Identity::from_pem(cert, key));
            if let Some(ca) = &self.server_client_ca {
                tls = tls.client_ca_root(Certificate::from_pem(ca));
            }
            builder = builder.tls_config(tls).map_err(|e| OpsError::Tls {
                what: "the server TLS configuration (--tls-cert, --tls-key, --tls-client-ca)"
                    .into(),
                reason: error_chain(&e),
            })?;
        }
        if !addr.ip().is_loopback() && self.token.is_none() {
            warn!(%addr, "serving on a non-loopback address without a token: anyone who reaches it can insert, sample and read weights (set --token-file or ACRNAV_TOKEN)");
        }
        Ok(builder.layer(self.auth_layer()))
    }

    /// The token check as a tower layer (what [`Security::server`] installs).
    pub fn auth_layer(&self) -> AuthLayer {
        AuthLayer {
            inner: Arc::new(AuthPolicy {
                token: self.token.clone(),
                protect_monitoring: self.protect_monitoring,
                rejected: Arc::clone(&self.rejected),
            }),
        }
    }

    /// An endpoint for `addr` (`host:port` or a URI): TLS when a CA is configured (the scheme
    /// becomes `https`), connect timeout, keep-alive, wide windows (see [`crate::client`]).
    pub fn endpoint(&self, addr: &str) -> Result<Endpoint, OpsError> {
        let uri = crate::client::endpoint_uri(addr, self.client_ca.is_some());
        let endpoint =
            crate::client::configure(Endpoint::from_shared(uri.clone()).map_err(|e| {
                OpsError::InvalidAddress {
                    addr: addr.to_owned(),
                    reason: e.to_string(),
                }
            })?);
        let Some(ca) = &self.client_ca else {
            return Ok(endpoint);
        };
        let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
        if let Some(d) = &self.domain {
            tls = tls.domain_name(d.clone());
        }
        if let Some((cert, key)) = &self.client_identity {
            tls = tls.identity(Identity::from_pem(cert, key));
        }
        endpoint.tls_config(tls).map_err(|e| OpsError::Tls {
            what: format!("the client configuration for {uri} (--tls-ca)"),
            reason: error_chain(&e),
        })
    }

    /// `channel` with the token (if any) on every request.
    pub fn channel(&self, channel: Channel) -> AuthChannel {
        InterceptedService::new(channel, self.interceptor())
    }

    /// The client-side interceptor adding the token.
    pub fn interceptor(&self) -> TokenInterceptor {
        TokenInterceptor {
            header: self.token.as_ref().map(|t| t.header.clone()),
        }
    }
}

/// A channel whose requests carry the token.
pub type AuthChannel = InterceptedService<Channel, TokenInterceptor>;

/// Adds `authorization: Bearer <token>` to every request (nothing when no token is set).
#[derive(Clone)]
pub struct TokenInterceptor {
    header: Option<MetadataValue<Ascii>>,
}

impl std::fmt::Debug for TokenInterceptor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TokenInterceptor")
            .field("token", &self.header.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

impl Interceptor for TokenInterceptor {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(h) = &self.header {
            req.metadata_mut().insert("authorization", h.clone());
        }
        Ok(req)
    }
}

#[derive(Debug)]
struct AuthPolicy {
    token: Option<Token>,
    protect_monitoring: bool,
    rejected: Arc<AtomicU64>,
}

impl AuthPolicy {
    /// `None` when the request may pass, else the refusal.
    fn check<B>(&self, req: &http::Request<B>) -> Option<tonic::Status> {
        let token = self.token.as_ref()?;
        let path = req.uri().path();
        if ALWAYS_OPEN.iter().any(|p| path.starts_with(p)) {
            return None;
        }
        if !self.protect_monitoring && MONITORING.iter().any(|p| path.starts_with(p)) {
            return None;
        }
        let given = req.headers().get(http::header::AUTHORIZATION);
        let ok = given.is_some_and(|g| constant_time_eq(g.as_bytes(), token.header.as_bytes()));
        if ok {
            return None;
        }
        self.rejected.fetch_add(1, Ordering::Relaxed);
        let why = if given.is_none() {
            "missing token"
        } else {
            "wrong token"
        };
        Some(tonic::Status::unauthenticated(format!(
            "{why} for {path}: send `authorization: Bearer <token>` (the shared token of this deployment)"
        )))
    }
}

pub(crate) fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The server-side token check (see the module docs for which paths it guards).
#[derive(Debug, Clone)]
pub struct AuthLayer {
    inner: Arc<AuthPolicy>,
}

impl<S> Layer<S> for AuthLayer {
    type Service = AuthService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        AuthService {
            inner,
            policy: Arc::clone(&self.inner),
        }
    }
}

/// [`AuthLayer`]'s service.
#[derive(Debug, Clone)]
pub struct AuthService<S> {
    inner: S,
    policy: Arc<AuthPolicy>,
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send>>;

impl<S, ReqBody, ResBody> Service<http::Request<ReqBody>> for AuthService<S>
where
    S: Service<http::Request<ReqBody>, Response = http::Response<ResBody>> + Clone,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ResBody: Default + Send + 'static,
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = BoxFuture<Result<Self::Response, Self::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<ReqBody>) -> Self::Future {
        if let Some(status) = self.policy.check(&req) {
            return Box::pin(std::future::ready(Ok(status.into_http())));
        }
        // The clone is the one that was not polled ready: swap so the ready one serves.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        Box::pin(inner.call(req))
    }
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>, OpsError> {
    std::fs::read(path).map_err(|source| OpsError::Read {
        what: what.to_owned(),
        path: path.to_owned(),
        source,
    })
}

fn token_from_file(path: &Path, what: &str) -> Result<Token, OpsError> {
    let bytes = read(path, &format!("the token file ({what})"))?;
    let text = String::from_utf8(bytes).map_err(|_| {
        OpsError::Invalid(format!(
            "the token file {} ({what}) is not UTF-8",
            path.display()
        ))
    })?;
    Token::parse(&text, &format!("{} ({what})", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> SecurityArgs {
        SecurityArgs::default()
    }

    #[test]
    fn token_sources_in_order_and_empty_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("t");
        std::fs::write(&f, "from-file-0123456789\n").unwrap();
        let env = |k: &str| (k == TOKEN_ENV).then(|| "from-env-0123456789".to_owned());
        let s = Security::from_args_and_env(&args(), env).unwrap();
        assert_eq!(
            s.interceptor().header.unwrap(),
            "Bearer from-env-0123456789"
        );
        let a = SecurityArgs::from(ClientSecurityArgs {
            token_file: Some(f.clone()),
            ..ClientSecurityArgs::default()
        });
        let s = Security::from_args_and_env(&a, env).unwrap();
        assert_eq!(
            s.interceptor().header.unwrap(),
            "Bearer from-file-0123456789"
        );
        std::fs::write(&f, "  \n").unwrap();
        let e = Security::from_args_and_env(&a, env)
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty") && e.contains("--token-file"), "{e}");
        let e = Security::from_args_and_env(&args(), |k| {
            (k == TOKEN_ENV).then(|| "two words".to_owned())
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("ACRNAV_TOKEN") && e.contains("spaces"), "{e}");
        let none = Security::from_args_and_env(&args(), |_| None).unwrap();
        assert!(!none.has_token());
    }

    #[test]
    fn short_and_placeholder_tokens_refused_naming_the_source() {
        let env = |v: &'static str| move |k: &str| (k == TOKEN_ENV).then(|| v.to_owned());
        let e = Security::from_args_and_env(&args(), env("short-token"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ACRNAV_TOKEN") && e.contains("11 bytes"), "{e}");
        // The token the example overlays used to ship.
        let e =
            Security::from_args_and_env(&args(), env("REPLACE-ME-placeholder-token-not-a-secret"))
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("ACRNAV_TOKEN") && e.contains("placeholder"),
            "{e}"
        );
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("token");
        std::fs::write(&f, "changeme-changeme-changeme\n").unwrap();
        let a = SecurityArgs::from(ClientSecurityArgs {
            token_file: Some(f),
            ..ClientSecurityArgs::default()
        });
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--token-file") && e.contains("placeholder"),
            "{e}"
        );
        assert!(Security::insecure().with_token("0123456789abcdef").is_ok());
        assert!(Security::insecure().with_token("0123456789abcde").is_err());
    }

    #[test]
    fn policy_guards_data_plane_only() {
        let s = Security::insecure()
            .with_token("s3cret-0123456789")
            .unwrap();
        let layer = s.auth_layer();
        let req = |path: &str, auth: Option<&str>| {
            let mut b = http::Request::builder().uri(format!("http://x{path}"));
            if let Some(a) = auth {
                b = b.header("authorization", a);
            }
            b.body(()).unwrap()
        };
        let p = &layer.inner;
        assert!(p.check(&req("/acrnav.v1.Replay/Insert", None)).is_some());
        assert!(
            p.check(&req("/acrnav.v1.Replay/Insert", Some("Bearer nope")))
                .is_some()
        );
        assert!(
            p.check(&req(
                "/acrnav.v1.Replay/Insert",
                Some("Bearer s3cret-0123456789")
            ))
            .is_none()
        );
        assert!(p.check(&req("/acrnav.v1.Policy/Watch", None)).is_some());
        assert!(p.check(&req("/acrnav.v1.Monitor/GetStats", None)).is_none());
        assert!(
            p.check(&req("/grpc.health.v1.Health/Check", None))
                .is_none()
        );
        assert_eq!(s.rejected(), 3);
        let guarded = Security {
            protect_monitoring: true,
            ..s
        }
        .auth_layer();
        assert!(
            guarded
                .inner
                .check(&req("/acrnav.v1.Monitor/GetStats", None))
                .is_some()
        );
        assert!(
            guarded
                .inner
                .check(&req("/grpc.health.v1.Health/Check", None))
                .is_none()
        );
    }

    #[test]
    fn tls_flags_pair_and_missing_files_named() {
        let a = SecurityArgs {
            tls_cert: Some("/nonexistent/cert.pem".into()),
            tls_key: Some("/nonexistent/key.pem".into()),
            ..args()
        };
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--tls-cert") && e.contains("/nonexistent/cert.pem"),
            "{e}"
        );
        let a = SecurityArgs {
            protect_monitoring: true,
            ..args()
        };
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--protect-monitoring"), "{e}");
    }

    #[test]
    fn mutual_tls_flags_need_their_tls_side() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("pem");
        std::fs::write(&f, "x").unwrap();
        let a = SecurityArgs {
            tls_client_ca: Some(f.clone()),
            ..args()
        };
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--tls-client-ca") && e.contains("--tls-cert"),
            "{e}"
        );
        let a = SecurityArgs::from(ClientSecurityArgs {
            tls_client_cert: Some(f.clone()),
            tls_client_key: Some(f.clone()),
            ..ClientSecurityArgs::default()
        });
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--tls-client-cert") && e.contains("--tls-ca"),
            "{e}"
        );
        let a = SecurityArgs::from(ClientSecurityArgs {
            tls_ca: Some(f.clone()),
            tls_client_cert: Some(f.clone()),
            ..ClientSecurityArgs::default()
        });
        let e = Security::from_args_and_env(&a, |_| None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("go together"), "{e}");
        let a = SecurityArgs {
            tls_cert: Some(f.clone()),
            tls_key: Some(f.clone()),
            tls_client_ca: Some(f),
            ..args()
        };
        let s = Security::from_args_and_env(&a, |_| None).unwrap();
        assert!(s.requires_client_certs());
    }
}
