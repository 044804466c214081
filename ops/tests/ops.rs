//! The ops crate end to end, in one process: a TLS server with the token check in front of a
//! `Monitor` service (monitoring protected), health open, clients with and without the token or
//! the right CA, and the Prometheus endpoint counting the refusals; mutual TLS with a
//! certificate per component; the connection limits.

use std::time::Duration;

use acrnav_ops::{Ops, Security};
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::monitor_server::{Monitor, MonitorServer};
use acrnav_proto::v1::{Stats, StatsRequest};
use tokio_util::sync::CancellationToken;
use tonic::{Code, Request, Response, Status};

#[derive(Clone)]
struct Fixed;

#[tonic::async_trait]
impl Monitor for Fixed {
    async fn get_stats(&self, _r: Request<StatsRequest>) -> Result<Response<Stats>, Status> {
        let mut s = Stats {
            component: "test".into(),
            instance: "t0".into(),
            ..Stats::default()
        };
        s.counters.insert("things_total".into(), 42.0);
        Ok(Response::new(s))
    }
}

fn protected(token: &str, certs: &acrnav_ops::certs::Certs) -> Security {
    let args = acrnav_ops::SecurityArgs {
        protect_monitoring: true,
        ..Default::default()
    };
    Security::from_args_and_env(&args, |k| (k == "ACRNAV_TOKEN").then(|| token.to_owned()))
        .expect("security")
        .with_server_tls(
            certs.cert_pem.clone().into_bytes(),
            certs.key_pem.clone().into_bytes(),
        )
}

async fn get_stats(addr: &str, client: &Security) -> Result<Stats, Status> {
    let endpoint = client.endpoint(addr).expect("endpoint");
    let ch = tokio::time::timeout(Duration::from_secs(10), endpoint.connect())
        .await
        .expect("connect must not hang")
        .map_err(|e| Status::unavailable(e.to_string()))?;
    MonitorClient::new(client.channel(ch))
        .get_stats(StatsRequest {})
        .await
        .map(Response::into_inner)
}

/// `GET /metrics` over TLS, trusting `ca_pem` for `localhost`, with the extra header lines
/// `auth`: the raw response, or why the connection failed.
async fn https_get(addr: std::net::SocketAddr, ca_pem: &str, auth: &str) -> Result<String, String> {
    use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject as _;
    use tokio_rustls::rustls::pki_types::{CertificateDer, ServerName};
    let mut roots = rustls::RootCertStore::empty();
    for cert in CertificateDer::pem_slice_iter(ca_pem.as_bytes()) {
        roots.add(cert.unwrap()).unwrap();
    }
    let config = rustls::ClientConfig::builder_with_provider(acrnav_ops::security::tls_provider())
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(std::sync::Arc::new(config));
    let exchange = async {
        let tcp = tokio::net::TcpStream::connect(addr)
            .await
            .map_err(|e| e.to_string())?;
        let name = ServerName::try_from("localhost").unwrap();
        let mut tls = connector
            .connect(name, tcp)
            .await
            .map_err(|e| e.to_string())?;
        let req =
            format!("GET /metrics HTTP/1.1\r\nHost: localhost\r\n{auth}Connection: close\r\n\r\n");
        tls.write_all(req.as_bytes())
            .await
            .map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        tls.read_to_end(&mut out).await.map_err(|e| e.to_string())?;
        Ok(String::from_utf8_lossy(&out).into_owned())
    };
    tokio::time::timeout(Duration::from_secs(10), exchange)
        .await
        .map_err(|_| "timed out".to_string())?
}

#[tokio::test]
async fn tls_token_health_and_metrics() {
    let certs = acrnav_ops::certs::generate(&["localhost".into()]).expect("certs");
    let server_sec = protected("token-one-0123456789", &certs);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let metrics = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let metrics_addr = metrics.local_addr().unwrap();
    let mut ops = Ops::new(server_sec.clone(), Some(metrics), None);
    let stop = CancellationToken::new();
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_service_status("", tonic_health::ServingStatus::Serving)
        .await;
    let side = ops
        .spawn_side_servers(Fixed, health_service.clone(), &stop)
        .expect("side servers");
    let server = tokio::spawn(
        server_sec
            .server(addr)
            .expect("server")
            .add_service(health_service)
            .add_service(MonitorServer::new(Fixed))
            .serve_with_incoming_shutdown(
                acrnav_ops::incoming(listener),
                stop.clone().cancelled_owned(),
            ),
    );
    let target = format!("localhost:{}", addr.port());
    let ca = certs.ca_pem.clone().into_bytes();
    let good = Security::insecure()
        .with_client_tls(ca.clone(), None)
        .with_token("token-one-0123456789")
        .unwrap();
    let no_token = Security::insecure().with_client_tls(ca.clone(), None);
    let wrong = no_token.clone().with_token("token-two-0123456789").unwrap();

    let s = get_stats(&target, &good).await.expect("with the token");
    assert_eq!(s.counters["things_total"], 42.0);
    for (who, sec) in [("no token", &no_token), ("wrong token", &wrong)] {
        let e = get_stats(&target, sec).await.expect_err(who);
        assert_eq!(e.code(), Code::Unauthenticated, "{who}: {e:?}");
    }
    assert_eq!(server_sec.rejected(), 2);

    // Health is open, even with monitoring protected.
    let ch = no_token.endpoint(&target).unwrap().connect().await.unwrap();
    let h = tonic_health::pb::health_client::HealthClient::new(ch)
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .expect("health without a token");
    assert_eq!(h.into_inner().status, 1, "SERVING");

    // A client that trusts another CA does not get through, and does not hang.
    let other = acrnav_ops::certs::generate(&["localhost".into()]).unwrap();
    let other_ca = other.ca_pem.clone();
    let stranger = Security::insecure()
        .with_client_tls(other.ca_pem.into_bytes(), None)
        .with_token("token-one-0123456789")
        .unwrap();
    assert!(get_stats(&target, &stranger).await.is_err());
    // Plaintext to the TLS port fails too.
    assert!(get_stats(&target, &Security::insecure()).await.is_err());

    // Prometheus: over TLS with the server's certificate (the process serves TLS), protected
    // like the rest of monitoring (401 without the token), then the monitor's counters and the
    // refusals.
    let refused = https_get(metrics_addr, &certs.ca_pem, "").await.unwrap();
    assert!(refused.starts_with("HTTP/1.1 401"), "{refused}");
    let body = https_get(
        metrics_addr,
        &certs.ca_pem,
        "Authorization: Bearer token-one-0123456789\r\n",
    )
    .await
    .unwrap();
    assert!(body.starts_with("HTTP/1.1 200"), "{body}");
    assert!(body.contains("text/plain; version=0.0.4"), "{body}");
    assert!(
        body.contains("acrnav_things_total{component=\"test\",instance=\"t0\"} 42"),
        "{body}"
    );
    assert!(
        body.contains("acrnav_auth_rejected_total{component=\"test\",instance=\"t0\"} 3"),
        "{body}"
    );
    // A scraper that trusts another CA fails the handshake; plain HTTP gets no metrics.
    let e = https_get(metrics_addr, &other_ca, "")
        .await
        .expect_err("another CA");
    assert!(e.contains("certificate"), "{e}");
    let plain = tokio::task::spawn_blocking(move || {
        use std::io::{Read as _, Write as _};
        let mut c = std::net::TcpStream::connect(metrics_addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let req = "GET /metrics HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer token-one-0123456789\r\nConnection: close\r\n\r\n";
        c.write_all(req.as_bytes()).unwrap();
        let mut out = Vec::new();
        let _ = c.read_to_end(&mut out);
        String::from_utf8_lossy(&out).into_owned()
    })
    .await
    .unwrap();
    assert!(!plain.contains("acrnav_things_total"), "{plain}");
    stop.cancel();
    server.await.unwrap().unwrap();
    for t in side {
        t.await.unwrap();
    }
}

/// Mutual TLS with a certificate per component: a client presenting its own certificate from
/// the deployment's CA is served; one with none, or with one from another CA, is refused at
/// the handshake (without hanging), even though it trusts the server.
#[tokio::test]
async fn mutual_tls_admits_only_clients_with_a_certificate_from_the_ca() {
    use acrnav_ops::certs::{LeafSpec, generate_set};
    let spec = |s: &str| s.parse::<LeafSpec>().unwrap();
    let set = generate_set(&[
        spec("replay=localhost"),
        spec("actor=localhost"),
        spec("operator"),
    ])
    .expect("certificates");
    let leaf = |i: usize| {
        (
            set.leaves[i].cert_pem.clone().into_bytes(),
            set.leaves[i].key_pem.clone().into_bytes(),
        )
    };
    let ca = set.ca_pem.clone().into_bytes();
    let (cert, key) = leaf(0);
    let server_sec = Security::insecure()
        .with_server_tls(cert, key)
        .with_client_auth(ca.clone());
    assert!(server_sec.requires_client_certs());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let stop = CancellationToken::new();
    let server = tokio::spawn(
        server_sec
            .server(addr)
            .expect("server")
            .add_service(MonitorServer::new(Fixed))
            .serve_with_incoming_shutdown(
                acrnav_ops::incoming(listener),
                stop.clone().cancelled_owned(),
            ),
    );
    let target = format!("localhost:{}", addr.port());
    let trusting = Security::insecure().with_client_tls(ca.clone(), None);
    for i in [1, 2] {
        let (c, k) = leaf(i);
        let who = &set.leaves[i].name;
        let s = get_stats(&target, &trusting.clone().with_client_identity(c, k))
            .await
            .unwrap_or_else(|e| panic!("{who}'s certificate must be accepted: {e:?}"));
        assert_eq!(s.counters["things_total"], 42.0);
    }
    assert!(
        get_stats(&target, &trusting).await.is_err(),
        "a client without a certificate must be refused"
    );
    let other = acrnav_ops::certs::generate(&["localhost".into()]).unwrap();
    let stranger =
        trusting.with_client_identity(other.cert_pem.into_bytes(), other.key_pem.into_bytes());
    assert!(
        get_stats(&target, &stranger).await.is_err(),
        "a certificate from another CA must be refused"
    );
    stop.cancel();
    server.await.unwrap().unwrap();
}

/// A `GetStats` call over a connection from `source` (a loopback address of this host).
async fn stats_from(source: &str, addr: std::net::SocketAddr) -> Result<Stats, String> {
    let source: std::net::SocketAddr = format!("{source}:0").parse().unwrap();
    let connector = tower::service_fn(move |_: tonic::transport::Uri| async move {
        let sock = tokio::net::TcpSocket::new_v4()?;
        sock.bind(source)?;
        let stream = sock.connect(addr).await?;
        Ok::<_, std::io::Error>(hyper_util::rt::TokioIo::new(stream))
    });
    let ch = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .unwrap()
        .connect_timeout(Duration::from_secs(5))
        .connect_with_connector(connector)
        .await
        .map_err(|e| format!("connect: {e}"))?;
    let mut client = MonitorClient::new(ch);
    match tokio::time::timeout(Duration::from_secs(5), client.get_stats(StatsRequest {})).await {
        Ok(Ok(r)) => Ok(r.into_inner()),
        Ok(Err(s)) => Err(format!("call: {s}")),
        Err(_) => Err("call timed out".into()),
    }
}

/// One address holding all its connections cannot crowd out another address; the server's
/// open connections stay at the limit, and a slot given back serves the flooding address again.
#[tokio::test]
async fn a_flooding_address_is_capped_and_others_are_served() {
    let listener = tokio::net::TcpListener::bind("0.0.0.0:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let limits = acrnav_ops::limits::ConnectionLimits {
        total: 16,
        per_ip: 4,
    };
    let (incoming, table) = acrnav_ops::limits::incoming_with(listener, limits);
    let stop = CancellationToken::new();
    let server = tokio::spawn(
        Security::insecure()
            .server(addr)
            .expect("server")
            .add_service(MonitorServer::new(Fixed))
            .serve_with_incoming_shutdown(incoming, stop.clone().cancelled_owned()),
    );
    // The flood: 12 idle connections from 127.0.0.1, more than its share of 4.
    let mut flood = Vec::new();
    for _ in 0..12 {
        flood.push(tokio::net::TcpStream::connect(addr).await.unwrap());
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while table.refused() < 8 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "refused {}",
            table.refused()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(table.open(), 4, "the flood holds exactly its share");
    assert!(
        stats_from("127.0.0.1", addr).await.is_err(),
        "a fifth connection from the flooding address is closed"
    );
    // Another address is served while the flood goes on.
    let s = stats_from("127.0.0.2", addr)
        .await
        .expect("127.0.0.2 served");
    assert_eq!(s.counters["things_total"], 42.0);
    // The flood ends: its slots come back and the address is served again.
    drop(flood);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    loop {
        match stats_from("127.0.0.1", addr).await {
            Ok(_) => break,
            Err(e) => assert!(tokio::time::Instant::now() < deadline, "{e}"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    stop.cancel();
    server.await.unwrap().unwrap();
}

/// The Prometheus endpoint takes connection slots like the gRPC ports, from a smaller table:
/// idle connections from one address beyond `METRICS_CONNECTIONS.per_ip` are closed at once,
/// the admitted ones stay open, and a slot given back serves a scrape again.
#[tokio::test]
async fn the_metrics_port_caps_idle_connections_per_address() {
    use std::io::{Read as _, Write as _};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let mut ops = Ops::new(Security::insecure(), Some(listener), None);
    let stop = CancellationToken::new();
    let (_health, health_service) = tonic_health::server::health_reporter();
    let side = ops
        .spawn_side_servers(Fixed, health_service, &stop)
        .expect("side servers");
    let per_ip = acrnav_ops::limits::METRICS_CONNECTIONS.per_ip;
    let (kept, scrape) = tokio::task::spawn_blocking(move || {
        let mut idle: Vec<std::net::TcpStream> = (0..per_ip)
            .map(|_| std::net::TcpStream::connect(addr).unwrap())
            .collect();
        // The server admits in accept order; give it time to take every idle slot.
        std::thread::sleep(Duration::from_millis(300));
        let mut over = std::net::TcpStream::connect(addr).unwrap();
        over.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut buf = [0u8; 16];
        match over.read(&mut buf) {
            Ok(0) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {}
            other => panic!("a connection over the per-address cap must be closed: {other:?}"),
        }
        // The admitted ones are still open: a read waits instead of seeing the end.
        idle[0]
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let e = idle[0]
            .read(&mut buf)
            .expect_err("an admitted connection stays open");
        assert!(
            matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ),
            "{e:?}"
        );
        // A slot given back is taken by the next scrape.
        drop(idle.pop());
        std::thread::sleep(Duration::from_millis(300));
        let mut c = std::net::TcpStream::connect(addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        c.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .unwrap();
        let mut out = String::new();
        c.read_to_string(&mut out).unwrap();
        (idle.len(), out)
    })
    .await
    .unwrap();
    assert_eq!(kept, per_ip - 1);
    assert!(scrape.starts_with("HTTP/1.1 200"), "{scrape}");
    stop.cancel();
    for t in side {
        t.await.unwrap();
    }
}
