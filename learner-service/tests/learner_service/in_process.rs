//! The replay-server, the learner and an actor in this test's process, through their library
//! `run`s on port 0 (no binaries, no shared memory): the learner stops by itself at
//! `--max-updates` with its final checkpoint and policy, the actor swapped in the policies it
//! published, and every `run` returns `Ok` at its shutdown.

use std::time::Duration;

use acrnav_learner_service::{LearnerArgs, LearnerState};
use acrnav_ops::Ops;
use clap::Parser;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use super::common::{get, run_name, stats, write_config};

const UPDATES: u64 = 40;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_learner_and_actor_train_in_one_process() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = write_config(d, 1).display().to_string();
    let out = d.join("run");
    let run = run_name("inproc");

    let learner = LearnerArgs::try_parse_from([
        "learner",
        "--config",
        &cfg,
        "--replay",
        "http://127.0.0.1:1", // replaced below, once the replay-server is bound
        "--out",
        &out.display().to_string(),
        "--no-shm",
        "--max-updates",
        &UPDATES.to_string(),
        "--checkpoint-every-s",
        "0",
        "--run",
        &run,
    ])
    .expect("learner flags")
    .to_config()
    .expect("learner config");
    let obs_dim = learner.train.layout().obs_dim();

    let mut rc = acrnav_replay_server::ServerConfig {
        obs_dim,
        act_dim: acrnav_sim::ACT_DIM,
        capacity: 50_000,
        seed: Some(1),
        ..acrnav_replay_server::ServerConfig::default()
    };
    rc.shm.enabled = false;
    rc.rate_limiter.min_size_to_sample = 300;
    let replay_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let replay_addr = replay_listener.local_addr().expect("addr");
    let replay_stop = CancellationToken::new();
    let replay = tokio::spawn(acrnav_replay_server::run(
        rc,
        replay_listener,
        replay_stop.clone().cancelled_owned(),
    ));

    let learner = acrnav_learner_service::LearnerConfig {
        replay: format!("http://{replay_addr}"),
        ..learner
    };
    let learner_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let learner_addr = learner_listener.local_addr().expect("addr");
    let learner = tokio::spawn(acrnav_learner_service::run(
        learner,
        learner_listener,
        Ops::default(),
        std::future::pending(),
    ));

    let actor = acrnav_actor_worker::WorkerArgs::try_parse_from([
        "actor-worker",
        "--config",
        &cfg,
        "--replay",
        &format!("http://{replay_addr}"),
        "--learner",
        &format!("http://{learner_addr}"),
        "--transport",
        "grpc",
        "--run",
        &run,
    ])
    .expect("actor flags")
    .to_config()
    .expect("actor config");
    let actor_listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let actor_addr = actor_listener.local_addr().expect("addr").to_string();
    let actor_stop = CancellationToken::new();
    let actor = tokio::spawn(acrnav_actor_worker::run(
        actor,
        actor_listener,
        Ops::default(),
        actor_stop.clone().cancelled_owned(),
    ));

    // The learner ends by itself at UPDATES, publishing every 5 (`publish_every`).
    tokio::time::timeout(Duration::from_secs(240), learner)
        .await
        .expect("the learner reaches its updates")
        .expect("join")
        .expect("the learner's run");
    let state: LearnerState = serde_json::from_str(
        &std::fs::read_to_string(out.join("learner").join("learner.json"))
            .expect("the final checkpoint"),
    )
    .expect("learner.json");
    assert!(state.updates >= UPDATES, "{state:?}");
    assert!(state.policy_version >= UPDATES / 5, "{state:?}");
    assert!(
        out.join("policy.safetensors").exists(),
        "the exported policy"
    );

    let s = stats(&actor_addr).await.expect("the actor's monitoring");
    assert!(
        get(&s, "policy_updates_total") >= 1.0,
        "the actor swapped in a published policy: {s:?}"
    );
    assert!(get(&s, "transitions_acked_total") >= 300.0, "{s:?}");
    assert_eq!(s.labels.get("transport").map(String::as_str), Some("grpc"));

    actor_stop.cancel();
    tokio::time::timeout(Duration::from_secs(60), actor)
        .await
        .expect("the actor stops")
        .expect("join")
        .expect("the actor's run");
    replay_stop.cancel();
    tokio::time::timeout(Duration::from_secs(30), replay)
        .await
        .expect("the replay-server stops")
        .expect("join")
        .expect("the replay-server's run");
}
