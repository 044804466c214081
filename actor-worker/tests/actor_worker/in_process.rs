//! An actor-worker and a replay-server in this test's process, through their library `run`s on
//! port 0: the actor collects `max_env_steps` with no learner to be found (warm-up actions, its
//! policy and report clients retrying in the background), stops by itself, and every transition
//! it collected is in the replay-server, delivered over the gRPC insert stream, before its
//! `run` returns.

use std::time::Duration;

use acrnav_actor_worker::WorkerConfig;
use acrnav_learner::Algo;
use acrnav_learner::train::{TrainConfig, Transport};
use acrnav_ops::Ops;
use acrnav_proto::v1::StatsRequest;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

const STEPS: u64 = 400;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_delivers_every_transition_it_collected_before_run_returns() {
    let mut train = TrainConfig::new(Algo::Td3);
    train.agent.hidden = vec![16, 16];
    train.train.warmup_steps = 2 * STEPS;
    train.distributed.actors = 1;
    train.distributed.envs_per_actor = 2;
    train.distributed.batch_transitions = 16;
    let obs_dim = train.layout().obs_dim();

    let mut rc = acrnav_replay_server::ServerConfig {
        obs_dim,
        act_dim: acrnav_sim::ACT_DIM,
        capacity: 10_000,
        seed: Some(1),
        ..acrnav_replay_server::ServerConfig::default()
    };
    rc.shm.enabled = false;
    let replay_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let replay_addr = replay_listener.local_addr().expect("addr");
    let replay_stop = CancellationToken::new();
    let replay = tokio::spawn(acrnav_replay_server::run(
        rc,
        replay_listener,
        replay_stop.clone().cancelled_owned(),
    ));

    // A learner address nobody serves: the actor must not need one to collect its warm-up.
    let nobody = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port");
    let actor = WorkerConfig {
        train,
        actor_index: 0,
        replay: format!("http://{replay_addr}"),
        learner: format!("http://{nobody}"),
        run: format!("inproc{}", std::process::id()),
        transport: Transport::Grpc,
        seed: 11,
        max_env_steps: STEPS,
        max_actors: 1,
    };
    let actor_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let ran = tokio::time::timeout(
        Duration::from_secs(120),
        acrnav_actor_worker::run(
            actor,
            actor_listener,
            Ops::default(),
            std::future::pending(),
        ),
    )
    .await
    .expect("the actor stops by itself at max_env_steps");
    ran.expect("the actor's run");

    let mut monitor = acrnav_replay_server::client::monitor_client(
        &replay_addr.to_string(),
        Duration::from_secs(20),
    )
    .await
    .expect("the replay-server's monitor");
    let stats = monitor
        .get_stats(StatsRequest {})
        .await
        .expect("replay stats")
        .into_inner();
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

    replay_stop.cancel();
    tokio::time::timeout(Duration::from_secs(30), replay)
        .await
        .expect("the replay-server stops")
        .expect("join")
        .expect("the replay-server's run");
}
