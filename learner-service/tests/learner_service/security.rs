//! Access control: TLS on every gRPC endpoint and the shared token on the data plane. A
//! missing or wrong token gets `UNAUTHENTICATED` and changes nothing; monitoring and health
//! stay readable; Prometheus metrics and the plaintext health listener work beside TLS.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use acrnav_ops::Security;
use acrnav_ops::connect::Connector;
use acrnav_proto::v1::{
    ActorReport, CheckpointRequest, GetPolicyRequest, ReplayInfoRequest, SampleRequest, Stats,
    StatsRequest, TransitionBatch, WatchPolicyRequest,
};
use acrnav_replay_server::client::secure_replay_client;
use tonic::Code;

use super::common::{
    Proc, actor_args, eventually, free_port, get, learner_args, replay_args, rt, run_name,
    wait_addr, with, write_config,
};

const TOKEN: &str = "s3cret-acrnav-token";

struct Files {
    ca: Vec<u8>,
    ca_path: String,
    cert: String,
    key: String,
    token: String,
}

fn files(d: &Path) -> Files {
    let c = acrnav_ops::certs::generate(&["localhost".into(), "127.0.0.1".into()])
        .expect("certificates");
    let w = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).expect("write");
        p.display().to_string()
    };
    Files {
        ca: c.ca_pem.clone().into_bytes(),
        ca_path: w("ca.crt", &c.ca_pem),
        cert: w("tls.crt", &c.cert_pem),
        key: w("tls.key", &c.key_pem),
        token: w("token", &format!("{TOKEN}\n")),
    }
}

fn tls_server(args: Vec<String>, f: &Files) -> Vec<String> {
    with(with(args, "--tls-cert", &f.cert), "--tls-key", &f.key)
}

async fn secure_stats(addr: &str, sec: &Security) -> Option<Stats> {
    Connector::new(Arc::new(sec.clone()))
        .max_wait(Duration::ZERO)
        .monitor(addr)
        .await
        .ok()?
        .get_stats(StatsRequest {})
        .await
        .ok()
        .map(tonic::Response::into_inner)
}

fn batch(n: u32) -> TransitionBatch {
    TransitionBatch {
        obs_dim: 44,
        act_dim: 2,
        count: n,
        obs: vec![0.5; (n * 44) as usize],
        actions: vec![0.1; (n * 2) as usize],
        rewards: vec![1.0; n as usize],
        next_obs: vec![0.25; (n * 44) as usize],
        terminated: vec![false; n as usize],
        truncated: vec![false; n as usize],
        actor_id: "token-test".into(),
        policy_version: 0,
        seq: 0,
        episodes: Vec::new(),
    }
}

fn http_get(port: u16, path: &str) -> String {
    use std::io::{Read as _, Write as _};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics connect");
    s.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n"
    )
    .expect("request");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("response");
    out
}

#[test]
fn without_the_token_nothing_changes_and_with_it_everything_works() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let f = files(d);
    let run = run_name("sec");
    let (mport, hport) = (free_port(), free_port());
    let args = with(
        with(
            with(
                tls_server(replay_args(d, &run, 1), &f),
                "--token-file",
                &f.token,
            ),
            "--metrics-listen",
            &format!("127.0.0.1:{mport}"),
        ),
        "--health-listen",
        &format!("127.0.0.1:{hport}"),
    );
    // The metrics beside TLS in plain HTTP, as asked for (their HTTPS default is tested in
    // acrnav-ops' tests).
    let mut args = args;
    args.push("--metrics-plaintext".into());
    let mut replay = Proc::spawn("replay-server", &args, d, "replay");
    let addr = wait_addr(&d.join("replay.addr"), &mut replay);
    let tls = Security::insecure().with_client_tls(f.ca, None);
    let good = tls.clone().with_token(TOKEN).expect("token");
    let wrong = tls
        .clone()
        .with_token("not-the-real-token-0123")
        .expect("token");
    rt().block_on(async {
        // Plaintext against the TLS port: an error, not a hang.
        let plain =
            acrnav_replay_server::client::replay_client(&addr, Duration::from_secs(5)).await;
        if let Ok(mut c) = plain {
            let r = tokio::time::timeout(Duration::from_secs(20), c.info(ReplayInfoRequest {}))
                .await
                .expect("a plaintext call to a TLS server must fail, not hang");
            assert!(r.is_err(), "plaintext accepted by a TLS server");
        }
        let mut rejected = 0;
        for (who, sec) in [("no token", &tls), ("wrong token", &wrong)] {
            let mut c = secure_replay_client(&addr, Duration::from_secs(20), sec)
                .await
                .expect("TLS connect");
            let e = c
                .insert(tokio_stream::iter(vec![batch(8)]))
                .await
                .map(|r| r.into_inner());
            let code = match e {
                Err(s) => s.code(),
                Ok(mut acks) => acks.message().await.expect_err("insert accepted").code(),
            };
            assert_eq!(code, Code::Unauthenticated, "insert with {who}");
            let e = c.checkpoint(CheckpointRequest {}).await.expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "checkpoint with {who}");
            assert!(e.message().contains("token"), "{e:?}");
            let e = c
                .sample(SampleRequest { batch_size: 4 })
                .await
                .expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "sample with {who}");
            let e = c.info(ReplayInfoRequest {}).await.expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "info with {who}");
            rejected += 4;
        }
        // Monitoring is readable without the token, and shows that nothing changed.
        let s = secure_stats(&addr, &tls)
            .await
            .expect("monitor without token");
        assert_eq!(get(&s, "inserted_total"), 0.0);
        assert_eq!(get(&s, "checkpoints_total"), 0.0);
        assert!(
            !d.join("replay/replay.bin").exists(),
            "a checkpoint was written"
        );
        // With the token: insert and checkpoint work.
        let mut c = secure_replay_client(&addr, Duration::from_secs(20), &good)
            .await
            .expect("connect");
        let mut acks = c
            .insert(tokio_stream::iter(vec![batch(8)]))
            .await
            .expect("insert with token")
            .into_inner();
        assert_eq!(acks.message().await.expect("ack").expect("ack").accepted, 8);
        c.checkpoint(CheckpointRequest {})
            .await
            .expect("checkpoint with token");
        assert!(d.join("replay/replay.bin").exists());
        let s = secure_stats(&addr, &tls).await.expect("stats");
        assert_eq!(get(&s, "inserted_total"), 8.0);
        // Prometheus, beside TLS, in plain HTTP (--metrics-plaintext).
        let m = http_get(mport, "/metrics");
        assert!(m.starts_with("HTTP/1.1 200"), "{m}");
        assert!(
            m.lines()
                .any(|l| l.starts_with("acrnav_inserted_total{") && l.ends_with(" 8")),
            "{m}"
        );
        assert!(
            m.lines()
                .any(|l| l.starts_with("acrnav_auth_rejected_total{")
                    && l.ends_with(&format!(" {rejected}"))),
            "expected {rejected} rejections in\n{m}"
        );
        assert!(http_get(mport, "/other").starts_with("HTTP/1.1 404"));
        // The plaintext health listener, for kubelet's probes.
        let h = Connector::insecure()
            .max_wait(Duration::ZERO)
            .health(&format!("127.0.0.1:{hport}"))
            .await
            .expect("health connect")
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .expect("health")
            .into_inner();
        assert_eq!(
            h.status(),
            tonic_health::pb::health_check_response::ServingStatus::Serving
        );
    });
    assert!(replay.terminate());
}

#[test]
fn a_tls_and_token_system_trains_and_an_actor_without_the_token_is_kept_out() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let f = files(d);
    let run = run_name("sys");
    let cfg = write_config(d, 2);
    let rt = rt();
    let tls = Security::insecure().with_client_tls(f.ca.clone(), None);
    let mut replay = Proc::spawn_env(
        "replay-server",
        &tls_server(replay_args(d, &run, 2), &f),
        &[("ACRNAV_TOKEN", TOKEN)],
        d,
        "replay",
    );
    let replay_addr = wait_addr(&d.join("replay.addr"), &mut replay);
    let largs = with(
        tls_server(learner_args(d, &cfg, &run, &replay_addr, 2), &f),
        "--tls-ca",
        &f.ca_path,
    );
    let mut learner = Proc::spawn_env(
        "learner",
        &largs,
        &[("ACRNAV_TOKEN_FILE", &f.token)],
        d,
        "learner",
    );
    let learner_addr = wait_addr(&d.join("learner.addr"), &mut learner);
    let aargs = |i: usize| {
        with(
            tls_server(
                actor_args(d, &cfg, &run, &replay_addr, &learner_addr, i, "grpc", 2),
                &f,
            ),
            "--tls-ca",
            &f.ca_path,
        )
    };
    let mut actor = Proc::spawn_env(
        "actor-worker",
        &aargs(0),
        &[("ACRNAV_TOKEN", TOKEN)],
        d,
        "actor-0",
    );
    let mut intruder = Proc::spawn_env(
        "actor-worker",
        &aargs(1),
        &[("ACRNAV_TOKEN", "guessed-token-0123456789")],
        d,
        "actor-1-wrong-token",
    );
    let intruder_addr = wait_addr(&d.join("actor-1.addr"), &mut intruder);
    let actor_addr = wait_addr(&d.join("actor-0.addr"), &mut actor);
    eventually(
        "training over TLS: 10 updates, the actor on a learned policy",
        Duration::from_secs(240),
        || {
            assert!(replay.alive() && learner.alive() && actor.alive());
            let l = rt.block_on(secure_stats(&learner_addr, &tls));
            let a = rt.block_on(secure_stats(&actor_addr, &tls));
            l.zip(a).is_some_and(|(l, a)| {
                get(&l, "updates_total") >= 10.0 && get(&a, "policy_version") >= 1.0
            })
        },
    );
    let i = rt
        .block_on(secure_stats(&intruder_addr, &tls))
        .expect("intruder stats");
    assert_eq!(get(&i, "transitions_acked_total"), 0.0, "{i:?}");
    assert_eq!(get(&i, "policy_version"), 0.0, "the intruder got weights");
    let r = rt
        .block_on(secure_stats(&replay_addr, &tls))
        .expect("replay");
    assert!(
        r.actors.iter().all(|a| a.actor_id != "actor-1"),
        "the intruder's transitions were stored: {:?}",
        r.actors
    );
    // The learner's data plane refuses a client without the token or with a wrong one: weights
    // (GetLatest, Watch) and actor reports (Report, which would raise `active_actors`).
    let wrong = tls
        .clone()
        .with_token("not-the-real-token-0123")
        .expect("token");
    rt.block_on(async {
        for (who, sec) in [("no token", &tls), ("wrong token", &wrong)] {
            let mut c = Connector::new(Arc::new(sec.clone()))
                .max_wait(Duration::ZERO)
                .policy(&learner_addr)
                .await
                .expect("TLS connect");
            let e = c.get_latest(GetPolicyRequest {}).await.expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "GetLatest with {who}");
            let e = c
                .watch(WatchPolicyRequest {
                    after_version: 0,
                    actor_id: "intruder".into(),
                    lineage: 0,
                })
                .await
                .expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "Watch with {who}");
            let e = c
                .report(ActorReport {
                    actor_id: "intruder".into(),
                    policy_version: 0,
                    env_steps: 1,
                    episodes: 0,
                })
                .await
                .expect_err(who);
            assert_eq!(e.code(), Code::Unauthenticated, "Report with {who}");
        }
    });
    let l = rt
        .block_on(secure_stats(&learner_addr, &tls))
        .expect("learner");
    assert!(
        l.actors.iter().all(|a| a.actor_id != "intruder"),
        "a refused report was counted: {:?}",
        l.actors
    );
    // `acrnav status` over TLS: one snapshot of every component.
    let out = std::process::Command::new(super::common::bin("acrnav"))
        .args([
            "status",
            "--once",
            "--replay",
            &replay_addr,
            "--learner",
            &learner_addr,
        ])
        .args(["--actor", &actor_addr, "--tls-ca", &f.ca_path])
        .output()
        .expect("acrnav status");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        "replay-server",
        "buffer",
        "learner",
        "updates/s",
        "actor-0",
        "lag",
    ] {
        assert!(
            text.contains(want),
            "`{want}` missing from acrnav status:\n{text}"
        );
    }
    assert!(actor.terminate() && learner.terminate() && replay.terminate());
    intruder.kill();
}
