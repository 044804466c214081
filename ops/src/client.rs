//! Client endpoints that never hang: a connect timeout, HTTP/2 keep-alive pings that notice a
//! dead peer, wide flow-control windows, and connection with exponential backoff.
//!
//! The pieces [`crate::connect::Connector`] puts together: clients connect through it, and it
//! builds endpoints with [`crate::Security::endpoint`] (which applies [`configure`] and TLS).

use std::time::Duration;

use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tonic::transport::{Channel, Endpoint};
use tracing::debug;

/// First pause between connection attempts; doubled after each failure up to [`MAX_BACKOFF`].
pub const FIRST_BACKOFF: Duration = Duration::from_millis(100);
/// Longest pause between connection attempts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// Longest wait for one TCP (and TLS) connection.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);
/// HTTP/2 ping interval on open connections.
pub const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);
/// A connection whose ping is not answered within this is closed (its calls fail with
/// `UNAVAILABLE` and the caller reconnects).
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);
/// HTTP/2 stream window (h2's 64 KiB default stalls every batch of more than ~170
/// transitions on a window update).
pub const STREAM_WINDOW_BYTES: u32 = 8 << 20;
/// HTTP/2 connection window.
pub const CONNECTION_WINDOW_BYTES: u32 = 32 << 20;

/// `host:port` as `http://host:port` (`https` when `tls`); a URI's scheme is switched to
/// `https` when `tls`, else kept.
pub fn endpoint_uri(addr: &str, tls: bool) -> String {
    let rest = addr.split_once("://").map_or(addr, |(_, rest)| rest);
    match (tls, addr.contains("://")) {
        (true, _) => format!("https://{rest}"),
        (false, true) => addr.to_owned(),
        (false, false) => format!("http://{addr}"),
    }
}

/// The timeouts, keep-alive and windows every acrnav client uses.
pub fn configure(endpoint: Endpoint) -> Endpoint {
    endpoint
        .connect_timeout(CONNECT_TIMEOUT)
        .tcp_nodelay(true)
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
}

/// Why [`connect_with_backoff`] gave up.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// Every attempt failed until the wait ran out.
    #[error("cannot connect to {uri} after {attempts} attempts in {waited:?}: {last_error}")]
    Unreachable {
        /// The endpoint.
        uri: String,
        /// Attempts made.
        attempts: u32,
        /// Time spent.
        waited: Duration,
        /// The last attempt's error, with its causes.
        last_error: String,
    },
    /// `stop` said to give up.
    #[error("stopped while connecting to {uri}")]
    Stopped {
        /// The endpoint.
        uri: String,
    },
}

/// `wait` with equal jitter: `unit` in [0, 1] maps to a pause in [wait / 2, wait], so clients
/// that lost one server together do not all come back in the same instant.
pub fn jittered(wait: Duration, unit: f64) -> Duration {
    wait.mul_f64(0.5 + 0.5 * unit.clamp(0.0, 1.0))
}

/// A uniform number in [0, 1) from the standard library's randomly keyed hasher (no seed to
/// share between processes, no extra dependency).
fn random_unit() -> f64 {
    use std::hash::{BuildHasher as _, Hasher as _};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
    );
    (h.finish() >> 11) as f64 / (1u64 << 53) as f64
}

/// Connects, retrying with exponential backoff ([`FIRST_BACKOFF`] doubling to
/// [`MAX_BACKOFF`], each pause [`jittered`]) until it succeeds, `max_wait` has passed (`None` =
/// no limit) or `stop` is cancelled. At least one attempt is made.
pub async fn connect_with_backoff(
    endpoint: &Endpoint,
    max_wait: Option<Duration>,
    stop: &CancellationToken,
) -> Result<Channel, ConnectError> {
    let uri = endpoint.uri().to_string();
    let start = Instant::now();
    let mut wait = FIRST_BACKOFF;
    let mut attempts = 0;
    loop {
        attempts += 1;
        let last_error = match endpoint.connect().await {
            Ok(c) => return Ok(c),
            Err(e) => crate::error::error_chain(&e),
        };
        debug!(%uri, attempts, error = %last_error, "connect failed; retrying");
        let waited = start.elapsed();
        if max_wait.is_some_and(|m| waited + wait > m) {
            return Err(ConnectError::Unreachable {
                uri,
                attempts,
                waited,
                last_error,
            });
        }
        if !pause(stop, jittered(wait, random_unit())).await {
            return Err(ConnectError::Stopped { uri });
        }
        wait = (wait * 2).min(MAX_BACKOFF);
    }
}

/// Sleeps for `d` unless `stop` is cancelled first: `true` when the sleep ran out, `false` when
/// the caller should stop (the retry pause of every client loop).
pub async fn pause(stop: &CancellationToken, d: Duration) -> bool {
    tokio::select! {
        () = stop.cancelled() => false,
        () = tokio::time::sleep(d) => !stop.is_cancelled(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_stays_within_half_to_whole_and_varies() {
        let w = Duration::from_millis(800);
        assert_eq!(jittered(w, 0.0), Duration::from_millis(400));
        assert_eq!(jittered(w, 1.0), w);
        assert_eq!(jittered(w, 7.0), w);
        let draws: Vec<f64> = (0..64).map(|_| random_unit()).collect();
        assert!(draws.iter().all(|u| (0.0..1.0).contains(u)));
        let distinct = draws
            .iter()
            .map(|u| u.to_bits())
            .collect::<std::collections::HashSet<_>>();
        assert!(distinct.len() > 32, "{} distinct of 64", distinct.len());
    }

    #[test]
    fn uris() {
        assert_eq!(endpoint_uri("h:1", false), "http://h:1");
        assert_eq!(endpoint_uri("h:1", true), "https://h:1");
        assert_eq!(endpoint_uri("http://h:1", true), "https://h:1");
        assert_eq!(endpoint_uri("http://h:1", false), "http://h:1");
    }

    #[tokio::test]
    async fn gives_up_after_max_wait_and_on_stop() {
        // A port nobody listens on: bind, read the port, drop.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let e = configure(Endpoint::from_shared(format!("http://127.0.0.1:{port}")).unwrap());
        let never = CancellationToken::new();
        let err = connect_with_backoff(&e, Some(Duration::from_millis(300)), &never)
            .await
            .unwrap_err();
        assert!(
            matches!(err, ConnectError::Unreachable { attempts, .. } if attempts >= 2),
            "{err}"
        );
        let stopped = CancellationToken::new();
        stopped.cancel();
        let err = connect_with_backoff(&e, None, &stopped).await.unwrap_err();
        assert!(matches!(err, ConnectError::Stopped { .. }), "{err}");
        // A stop while it waits between attempts ends the wait at once.
        let stop = CancellationToken::new();
        let later = stop.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(150)).await;
            later.cancel();
        });
        let err = connect_with_backoff(&e, None, &stop).await.unwrap_err();
        assert!(matches!(err, ConnectError::Stopped { .. }), "{err}");
    }
}
