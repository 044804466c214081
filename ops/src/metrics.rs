//! Prometheus metrics: a component's `Monitor/GetStats` in the text exposition format
//! (version 0.0.4), served on `GET /metrics` of an HTTP/1.1 listener: over TLS with the
//! servers' certificate when the process serves TLS ([`crate::Ops::spawn_side_servers`]), plain
//! otherwise.
//!
//! Mapping, with prefix `acrnav_`: every counter (its name ends in `_total`) becomes a
//! `counter`, every gauge a `gauge`, each with labels `component` and `instance`;
//! `acrnav_uptime_seconds`; the string labels become one `acrnav_info` gauge of value 1;
//! each actor gives `acrnav_actor_policy_lag`, `acrnav_actor_policy_version`,
//! `acrnav_actor_transitions_total`, `acrnav_actor_episodes_total` and
//! `acrnav_actor_seconds_since_seen` with an `actor` label; `acrnav_auth_rejected_total`
//! counts requests refused for a missing or wrong token.

use std::convert::Infallible;
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use acrnav_proto::v1::monitor_server::Monitor;
use acrnav_proto::v1::{Stats, StatsRequest};
use bytes::Bytes;
use http_body_util::Full;
use hyper::server::conn::http1;
use hyper_util::rt::TokioIo;
use tokio::net::TcpListener;
use tokio_rustls::TlsAcceptor;
use tokio_util::sync::CancellationToken;
use tracing::debug;

use crate::limits::{ConnectionTable, METRICS_CONNECTIONS};

/// The `Content-Type` of [`render`]'s output.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// One per-actor quantity.
type ActorField = fn(&acrnav_proto::v1::ActorStatus) -> f64;

/// `stats` in the Prometheus text format (see the module docs for the names).
pub fn render(stats: &Stats, auth_rejected: u64) -> String {
    let mut out = String::new();
    let base = format!(
        "component=\"{}\",instance=\"{}\"",
        escape(&stats.component),
        escape(&stats.instance)
    );
    let mut counters: Vec<_> = stats.counters.iter().collect();
    counters.sort_by(|a, b| a.0.cmp(b.0));
    for (name, v) in counters {
        sample(&mut out, &metric_name(name), "counter", &base, *v);
    }
    let mut gauges: Vec<_> = stats.gauges.iter().collect();
    gauges.sort_by(|a, b| a.0.cmp(b.0));
    for (name, v) in gauges {
        sample(&mut out, &metric_name(name), "gauge", &base, *v);
    }
    sample(
        &mut out,
        "acrnav_uptime_seconds",
        "gauge",
        &base,
        stats.uptime_s,
    );
    sample(
        &mut out,
        "acrnav_auth_rejected_total",
        "counter",
        &base,
        auth_rejected as f64,
    );
    let mut info = base.clone();
    let mut labels: Vec<_> = stats.labels.iter().collect();
    labels.sort_by(|a, b| a.0.cmp(b.0));
    for (k, v) in labels {
        let key = label_name(k);
        if key == "component" || key == "instance" {
            continue;
        }
        let _ = write!(info, ",{key}=\"{}\"", escape(v));
    }
    sample(&mut out, "acrnav_info", "gauge", &info, 1.0);
    let per_actor: [(&str, &str, ActorField); 5] = [
        ("acrnav_actor_policy_lag", "gauge", |a| a.policy_lag as f64),
        ("acrnav_actor_policy_version", "gauge", |a| {
            a.policy_version as f64
        }),
        ("acrnav_actor_transitions_total", "counter", |a| {
            a.transitions as f64
        }),
        ("acrnav_actor_episodes_total", "counter", |a| {
            a.episodes as f64
        }),
        ("acrnav_actor_seconds_since_seen", "gauge", |a| {
            a.seconds_since_seen
        }),
    ];
    if !stats.actors.is_empty() {
        for (name, kind, get) in per_actor {
            let _ = writeln!(out, "# TYPE {name} {kind}");
            for a in &stats.actors {
                let _ = writeln!(
                    out,
                    "{name}{{{base},actor=\"{}\"}} {}",
                    escape(&a.actor_id),
                    number(get(a))
                );
            }
        }
    }
    out
}

fn sample(out: &mut String, name: &str, kind: &str, labels: &str, v: f64) {
    let _ = writeln!(out, "# TYPE {name} {kind}");
    let _ = writeln!(out, "{name}{{{labels}}} {}", number(v));
}

fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "+Inf".into()
        } else {
            "-Inf".into()
        }
    } else {
        format!("{v}")
    }
}

/// `acrnav_` + the name with every character outside `[a-zA-Z0-9_]` as `_`.
fn metric_name(name: &str) -> String {
    format!("acrnav_{}", label_name(name))
}

fn label_name(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

fn escape(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Who may read `GET /metrics`, and the process' count of refused requests.
#[derive(Debug, Clone)]
pub struct Access {
    /// The `authorization` header required (`Bearer <token>`, with `--protect-monitoring`);
    /// `None`: open.
    pub credential: Option<http::HeaderValue>,
    /// Requests refused for a missing or wrong token (all servers of the process).
    pub rejected: Arc<AtomicU64>,
}

/// How long a client may take over the TLS handshake before its connection is dropped (a
/// connection that never completes one must not hold a task for ever).
const TLS_HANDSHAKE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Serves `GET /metrics` (anything else: 404) on `listener` until `stop`, over TLS when `tls`
/// is given, to at most [`METRICS_CONNECTIONS`] open connections; with a credential, a request without it gets 401 (Prometheus sends it with
/// `authorization: credentials_file`).
pub async fn serve<M: Monitor>(
    listener: TcpListener,
    monitor: M,
    access: Access,
    tls: Option<TlsAcceptor>,
    stop: CancellationToken,
) {
    let monitor = Arc::new(monitor);
    let access = Arc::new(access);
    let table = ConnectionTable::new(METRICS_CONNECTIONS);
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    debug!(error = %e, "metrics accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = stop.cancelled() => return,
        };
        // Over the limits the connection is closed at once (the slot, held by the connection's
        // task, is given back when it ends).
        let Some(slot) = table.admit(peer.ip()) else {
            debug!(%peer, "metrics connection refused: over the connection limits");
            continue;
        };
        let monitor = Arc::clone(&monitor);
        let access = Arc::clone(&access);
        let stop = stop.clone();
        let tls = tls.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let served = async {
                match tls {
                    None => serve_connection(stream, monitor, access).await,
                    Some(tls) => {
                        let stream =
                            tokio::time::timeout(TLS_HANDSHAKE_TIMEOUT, tls.accept(stream))
                                .await
                                .map_err(|_| "the TLS handshake timed out".to_string())?
                                .map_err(|e| format!("TLS handshake: {e}"))?;
                        serve_connection(stream, monitor, access).await
                    }
                }
            };
            tokio::select! {
                r = served => if let Err(e) = r { debug!(%peer, error = %e, "metrics connection"); },
                () = stop.cancelled() => {}
            }
        });
    }
}

/// One HTTP/1.1 connection of the metrics endpoint, plain or TLS.
async fn serve_connection<M: Monitor, S>(
    stream: S,
    monitor: Arc<M>,
    access: Arc<Access>,
) -> Result<(), String>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let service = hyper::service::service_fn(move |req| {
        let monitor = Arc::clone(&monitor);
        let access = Arc::clone(&access);
        async move { Ok::<_, Infallible>(respond(&*monitor, &req, &access).await) }
    });
    http1::Builder::new()
        .serve_connection(TokioIo::new(stream), service)
        .await
        .map_err(|e| e.to_string())
}

async fn respond<M: Monitor, B>(
    monitor: &M,
    req: &http::Request<B>,
    access: &Access,
) -> http::Response<Full<Bytes>> {
    let reply = |code: u16, ctype: &str, body: String| {
        http::Response::builder()
            .status(code)
            .header(http::header::CONTENT_TYPE, ctype)
            .body(Full::new(Bytes::from(body)))
            .expect("static response parts")
    };
    if req.method() != http::Method::GET || req.uri().path() != "/metrics" {
        return reply(
            404,
            "text/plain",
            "not found: the metrics are at GET /metrics\n".into(),
        );
    }
    if let Some(want) = &access.credential {
        let given = req.headers().get(http::header::AUTHORIZATION);
        if !given.is_some_and(|g| crate::security::constant_time_eq(g.as_bytes(), want.as_bytes()))
        {
            access.rejected.fetch_add(1, Ordering::Relaxed);
            let mut r = reply(
                401,
                "text/plain",
                "the metrics need the token (--protect-monitoring): send `authorization: Bearer <token>`\n".into(),
            );
            r.headers_mut().insert(
                http::header::WWW_AUTHENTICATE,
                http::HeaderValue::from_static("Bearer"),
            );
            return r;
        }
    }
    match monitor
        .get_stats(tonic::Request::new(StatsRequest {}))
        .await
    {
        Ok(stats) => reply(
            200,
            CONTENT_TYPE,
            render(stats.get_ref(), access.rejected.load(Ordering::Relaxed)),
        ),
        Err(status) => reply(
            500,
            "text/plain",
            format!("stats unavailable: {}\n", status.message()),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Fixed;

    #[tonic::async_trait]
    impl Monitor for Fixed {
        async fn get_stats(
            &self,
            _: tonic::Request<StatsRequest>,
        ) -> Result<tonic::Response<Stats>, tonic::Status> {
            Ok(tonic::Response::new(Stats::default()))
        }
    }

    #[tokio::test]
    async fn protected_metrics_need_the_token() {
        let get = |auth: Option<&str>| {
            let mut b = http::Request::builder().uri("http://x/metrics");
            if let Some(a) = auth {
                b = b.header("authorization", a);
            }
            b.body(()).unwrap()
        };
        let access = Access {
            credential: Some(http::HeaderValue::from_static("Bearer s3cret-0123456789")),
            rejected: Arc::default(),
        };
        assert_eq!(respond(&Fixed, &get(None), &access).await.status(), 401);
        let wrong = respond(&Fixed, &get(Some("Bearer guess-0123456789")), &access).await;
        assert_eq!(wrong.status(), 401);
        assert_eq!(wrong.headers()["www-authenticate"], "Bearer");
        let ok = respond(&Fixed, &get(Some("Bearer s3cret-0123456789")), &access).await;
        assert_eq!(ok.status(), 200);
        assert_eq!(access.rejected.load(Ordering::Relaxed), 2);
        let open = Access {
            credential: None,
            rejected: Arc::default(),
        };
        assert_eq!(respond(&Fixed, &get(None), &open).await.status(), 200);
    }

    #[test]
    fn renders_counters_gauges_labels_actors() {
        let mut s = Stats {
            component: "replay-server".into(),
            instance: "r\"0".into(),
            uptime_s: 2.5,
            ..Stats::default()
        };
        s.counters.insert("inserted_total".into(), 10.0);
        s.gauges.insert("buffer_fill_ratio".into(), 0.5);
        s.gauges.insert("weird-name".into(), f64::NAN);
        s.labels.insert("shm".into(), "off".into());
        s.actors.push(acrnav_proto::v1::ActorStatus {
            actor_id: "actor-1".into(),
            policy_lag: 3,
            ..Default::default()
        });
        let text = render(&s, 7);
        let l = "component=\"replay-server\",instance=\"r\\\"0\"";
        for line in [
            "# TYPE acrnav_inserted_total counter".to_owned(),
            format!("acrnav_inserted_total{{{l}}} 10"),
            format!("acrnav_buffer_fill_ratio{{{l}}} 0.5"),
            format!("acrnav_weird_name{{{l}}} NaN"),
            format!("acrnav_auth_rejected_total{{{l}}} 7"),
            format!("acrnav_info{{{l},shm=\"off\"}} 1"),
            format!("acrnav_actor_policy_lag{{{l},actor=\"actor-1\"}} 3"),
            format!("acrnav_uptime_seconds{{{l}}} 2.5"),
        ] {
            assert!(
                text.lines().any(|x| x == line),
                "missing `{line}` in\n{text}"
            );
        }
    }
}
