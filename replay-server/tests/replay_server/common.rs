//! A server on a free port in the test's runtime, clients, and batches whose values encode
//! their index so any stored or sampled row can be checked field by field.

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use acrnav_proto::v1;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::v1::replay_client::ReplayClient;
use acrnav_replay::TransitionView;
pub use acrnav_replay_server::client::AuthChannel;
use acrnav_replay_server::{ServerConfig, ServerError, client};
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

pub use acrnav_test_support::batches::*;

/// A small server config: gRPC only, sampling from the first transition, seeded.
pub fn config() -> ServerConfig {
    let mut c = ServerConfig {
        obs_dim: OD,
        act_dim: AD,
        capacity: 1000,
        seed: Some(7),
        shutdown_grace_s: 5.0,
        ..ServerConfig::default()
    };
    c.shm.enabled = false;
    c.rate_limiter.min_size_to_sample = 1;
    c.rate_limiter.timeout_s = 10.0;
    c
}

pub struct TestServer {
    pub addr: SocketAddr,
    shutdown: Option<oneshot::Sender<()>>,
    handle: JoinHandle<Result<(), ServerError>>,
}

impl TestServer {
    pub async fn start(config: ServerConfig) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(acrnav_replay_server::run(config, listener, async {
            let _ = rx.await;
        }));
        Self {
            addr,
            shutdown: Some(tx),
            handle,
        }
    }

    pub async fn replay(&self) -> ReplayClient<AuthChannel> {
        client::replay_client(&self.addr.to_string(), Duration::from_secs(20))
            .await
            .unwrap()
    }

    pub async fn monitor(&self) -> MonitorClient<AuthChannel> {
        client::monitor_client(&self.addr.to_string(), Duration::from_secs(20))
            .await
            .unwrap()
    }

    pub async fn stats(&self) -> v1::Stats {
        self.monitor()
            .await
            .get_stats(v1::StatsRequest {})
            .await
            .unwrap()
            .into_inner()
    }

    pub async fn info(&self) -> v1::ReplayInfo {
        self.replay()
            .await
            .info(v1::ReplayInfoRequest {})
            .await
            .unwrap()
            .into_inner()
    }

    /// Requests shutdown and returns what `run` returned.
    pub async fn stop(mut self) -> Result<(), ServerError> {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        tokio::time::timeout(Duration::from_secs(30), &mut self.handle)
            .await
            .expect("server did not stop")
            .unwrap()
    }

    /// Waits for `run` to end by itself (a startup error).
    pub async fn result(self) -> Result<(), ServerError> {
        tokio::time::timeout(Duration::from_secs(30), self.handle)
            .await
            .expect("run did not end")
            .unwrap()
    }
}

pub fn counter(stats: &v1::Stats, name: &str) -> f64 {
    *stats
        .counters
        .get(name)
        .unwrap_or_else(|| panic!("no counter {name}"))
}

pub fn gauge(stats: &v1::Stats, name: &str) -> f64 {
    *stats
        .gauges
        .get(name)
        .unwrap_or_else(|| panic!("no gauge {name}"))
}

/// Polls `check` every 10 ms until it holds; panics after 20 s (a failure bound, not a timing
/// assertion).
pub async fn eventually<F, Fut>(what: &str, mut check: F)
where
    F: FnMut() -> Fut,
    Fut: Future<Output = bool>,
{
    let give_up = tokio::time::Instant::now() + Duration::from_secs(20);
    while !check().await {
        assert!(
            tokio::time::Instant::now() < give_up,
            "gave up waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Checks every row of a sampled batch is transition `k < below`, field by field; returns the
/// indices.
pub fn check_sampled(b: &v1::SampledBatch, count: usize, below: usize) -> Vec<usize> {
    assert_eq!(
        (b.obs_dim as usize, b.act_dim as usize, b.count as usize),
        (OD, AD, count)
    );
    assert_eq!(b.obs.len(), count * OD);
    assert_eq!(b.next_obs.len(), count * OD);
    assert_eq!(b.actions.len(), count * AD);
    assert_eq!(b.rewards.len(), count);
    assert_eq!(b.terminated.len(), count);
    assert_eq!(b.truncated.len(), count);
    (0..count)
        .map(|r| {
            let k = (b.obs[r * OD] / 100.0) as usize;
            assert!(
                k < below,
                "row {r} is transition {k}, not one of the {below} inserted"
            );
            for j in 0..OD {
                assert_eq!(b.obs[r * OD + j], obs_of(k, j));
                assert_eq!(b.next_obs[r * OD + j], next_obs_of(k, j));
            }
            for j in 0..AD {
                assert_eq!(b.actions[r * AD + j], act_of(k, j));
            }
            assert_eq!(b.rewards[r], reward_of(k));
            assert_eq!(b.terminated[r], f32::from(u8::from(terminated_of(k))));
            assert_eq!(b.truncated[r], f32::from(u8::from(truncated_of(k))));
            k
        })
        .collect()
}

/// Checks a stored transition is transition `k`.
pub fn check_view(v: &TransitionView<'_>, k: usize) {
    let obs: Vec<f32> = (0..OD).map(|j| obs_of(k, j)).collect();
    assert_eq!(v.obs, &obs[..]);
    assert_eq!(v.reward, reward_of(k));
    assert_eq!(v.terminated, terminated_of(k));
}

/// Streams `batches` on one `Insert` call; returns the acks, or the status the stream ended
/// with (and the acks received before it).
pub async fn insert(
    client: &mut ReplayClient<AuthChannel>,
    batches: Vec<v1::TransitionBatch>,
) -> (Vec<v1::InsertAck>, Option<tonic::Status>) {
    let mut acks = Vec::new();
    let mut stream = match client.insert(tokio_stream::iter(batches)).await {
        Ok(r) => r.into_inner(),
        Err(status) => return (acks, Some(status)),
    };
    loop {
        match stream.message().await {
            Ok(Some(ack)) => acks.push(ack),
            Ok(None) => return (acks, None),
            Err(status) => return (acks, Some(status)),
        }
    }
}

/// Inserts and expects every batch acknowledged.
pub async fn insert_ok(
    client: &mut ReplayClient<AuthChannel>,
    batches: Vec<v1::TransitionBatch>,
) -> Vec<v1::InsertAck> {
    let n = batches.len();
    let (acks, status) = insert(client, batches).await;
    assert!(status.is_none(), "insert failed: {status:?}");
    assert_eq!(acks.len(), n);
    acks
}

/// An iceoryx2 run name no other test (or test process) uses.
pub fn unique_run(tag: &str) -> String {
    acrnav_test_support::unique_run("rs", tag)
}

/// Kills the child if the test fails before it exits.
pub struct Guard(pub std::process::Child);

impl Drop for Guard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Waits (up to 30 s) for a child's address file; fails if the child exits first.
pub fn wait_for_file(path: &std::path::Path, child: &mut std::process::Child) -> String {
    let give_up = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && !text.is_empty()
        {
            return text;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the server exited early"
        );
        assert!(std::time::Instant::now() < give_up, "no address file");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

pub use acrnav_test_support::f32_in;
