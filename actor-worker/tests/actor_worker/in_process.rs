//! An actor-worker and a replay-server in this test's process, through their library `run`s on
//! port 0, with no learner to be found (warm-up actions, the actor's policy and report clients
//! retrying in the background):
//! - the actor collects `max_env_steps`, stops by itself, and every transition it collected is
//!   in the replay-server, delivered over the gRPC insert stream, before its `run` returns;
//! - an actor whose observations are not the width the replay-server stores stops at once with
//!   an error naming both widths, instead of having every batch refused forever.

use std::net::SocketAddr;
use std::time::Duration;

use acrnav_actor_worker::{ActorError, WorkerConfig};
use acrnav_learner::Algo;
use acrnav_learner::train::{TrainConfig, Transport};
use acrnav_ops::Ops;
use acrnav_proto::v1::{Stats, StatsRequest};
use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

const STEPS: u64 = 400;

/// A small TD3 config for one actor of two environments.
fn train_config() -> TrainConfig {
    let mut train = TrainConfig::new(Algo::Td3);
    train.agent.hidden = vec![16, 16];
    train.train.warmup_steps = 2 * STEPS;
    train.distributed.actors = 1;
    train.distributed.envs_per_actor = 2;
    train.distributed.batch_transitions = 16;
    train
}

/// A replay-server storing `obs_dim`-float observations, gRPC only, on port 0.
struct Replay {
    addr: SocketAddr,
    stop: CancellationToken,
    task: JoinHandle<Result<(), acrnav_replay_server::ServerError>>,
}

impl Replay {
    async fn start(obs_dim: usize) -> Self {
        let mut rc = acrnav_replay_server::ServerConfig {
            obs_dim,
            act_dim: acrnav_sim::ACT_DIM,
            capacity: 10_000,
            seed: Some(1),
            ..acrnav_replay_server::ServerConfig::default()
        };
        rc.shm.enabled = false;
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("addr");
        let stop = CancellationToken::new();
        let task = tokio::spawn(acrnav_replay_server::run(
            rc,
            listener,
            stop.clone().cancelled_owned(),
        ));
        Self { addr, stop, task }
    }

    async fn stats(&self) -> Stats {
        let mut monitor = acrnav_replay_server::client::monitor_client(
            &self.addr.to_string(),
            Duration::from_secs(20),
        )
        .await
        .expect("the replay-server's monitor");
        monitor
            .get_stats(StatsRequest {})
            .await
            .expect("replay stats")
            .into_inner()
    }

    async fn stop(self) {
        self.stop.cancel();
        tokio::time::timeout(Duration::from_secs(30), self.task)
            .await
            .expect("the replay-server stops")
            .expect("join")
            .expect("the replay-server's run");
    }
}

/// Runs actor 0 of `train` against `replay` (gRPC, `max_env_steps` steps at most) until it
/// returns by itself; panics past 120 s.
async fn run_actor(
    train: TrainConfig,
    replay: &Replay,
    max_env_steps: u64,
) -> Result<(), ActorError> {
    // A learner address nobody serves: the actor must not need one to collect its warm-up.
    let nobody = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port");
    let actor = WorkerConfig {
        train,
        actor_index: 0,
        replay: format!("http://{}", replay.addr),
        learner: format!("http://{nobody}"),
        run: format!("inproc{}", std::process::id()),
        transport: Transport::Grpc,
        seed: 11,
        max_env_steps,
        max_actors: 1,
    };
    let actor_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    tokio::time::timeout(
        Duration::from_secs(120),
        acrnav_actor_worker::run(
            actor,
            actor_listener,
            Ops::default(),
            std::future::pending(),
        ),
    )
    .await
    .expect("the actor stops by itself")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_delivers_every_transition_it_collected_before_run_returns() {
    let train = train_config();
    let replay = Replay::start(train.layout().obs_dim()).await;
    run_actor(train, &replay, STEPS)
        .await
        .expect("the actor's run");

    let stats = replay.stats().await;
    assert_eq!(
        stats.counters.get("inserted_grpc_total").copied(),
        Some(STEPS as f64),
        "{stats:?}"
    );
    assert!(
        stats.actors.iter().any(|a| a.actor_id == "actor-0"),
        "the replay-server saw actor-0 insert: {:?}",
        stats.actors
    );
    replay.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_of_another_observation_width_than_the_replay_server_stops_naming_both() {
    let train = train_config();
    let ours = train.layout().obs_dim();
    let theirs = ours + 80;
    let replay = Replay::start(theirs).await;
    // Far more steps than the test waits for: only the refusal can end the run in time.
    let err = run_actor(train, &replay, 1_000_000)
        .await
        .expect_err("an actor the replay-server refuses stops with an error");
    assert!(matches!(err, ActorError::Layout(_)), "{err:?}");
    let text = err.to_string();
    for needle in [
        format!("obs_dim {theirs}"),
        format!("is {ours}, expected {theirs}"),
        "--obs-dim".to_owned(),
    ] {
        assert!(text.contains(&needle), "`{needle}` not in: {text}");
    }
    let stats = replay.stats().await;
    assert_eq!(
        stats.counters.get("inserted_grpc_total").copied(),
        Some(0.0),
        "{stats:?}"
    );
    replay.stop().await;
}
