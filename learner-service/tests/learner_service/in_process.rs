//! The replay-server, the learner and an actor in this test's process, through their library
//! `run`s on port 0 (no binaries, no shared memory): the learner stops by itself at
//! `--max-updates` with its final checkpoint and policy, the actor swapped in the policies it
//! published, and every `run` returns `Ok` at its shutdown. And the pacing count: made-up
//! reporters beside an actor that inserts do not count as active actors. And a learner whose
//! config does not fit the replay-server's transition shape stops by itself, naming both.

use std::time::Duration;

use acrnav_learner_service::{LearnerArgs, LearnerServiceError, LearnerState};
use acrnav_ops::AuthChannel;
use acrnav_ops::Ops;
use acrnav_ops::connect::Connector;
use acrnav_proto::v1::policy_client::PolicyClient;
use acrnav_proto::v1::{ActorReport, TransitionBatch};
use clap::Parser;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use super::common::{get, run_name, stats, write_config};

const UPDATES: u64 = 40;

type Served<E> = tokio::task::JoinHandle<Result<(), E>>;

/// A replay-server on port 0 for `obs_dim`-float observations, gRPC only, sampling from 300
/// transitions on; it stops when the token is cancelled.
async fn start_replay(
    obs_dim: usize,
) -> (
    std::net::SocketAddr,
    CancellationToken,
    Served<acrnav_replay_server::ServerError>,
) {
    let mut rc = acrnav_replay_server::ServerConfig {
        obs_dim,
        act_dim: acrnav_sim::ACT_DIM,
        capacity: 50_000,
        seed: Some(1),
        ..acrnav_replay_server::ServerConfig::default()
    };
    rc.shm.enabled = false;
    rc.rate_limiter.min_size_to_sample = 300;
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let stop = CancellationToken::new();
    let served = tokio::spawn(acrnav_replay_server::run(
        rc,
        listener,
        stop.clone().cancelled_owned(),
    ));
    (addr, stop, served)
}

/// The learner's config from its flags: `cfg`, `out`, no shared memory, checkpoints only at the
/// end, the iceoryx2 name `run`, then `extra`; the replay address is set once it is bound.
fn learner_config(
    cfg: &str,
    out: &std::path::Path,
    run: &str,
    extra: &[&str],
) -> acrnav_learner_service::LearnerConfig {
    let out = out.display().to_string();
    let mut args = vec![
        "learner",
        "--config",
        cfg,
        "--replay",
        "http://127.0.0.1:1", // replaced by the caller, once the replay-server is bound
        "--out",
        &out,
        "--no-shm",
        "--checkpoint-every-s",
        "0",
        "--run",
        run,
    ];
    args.extend_from_slice(extra);
    LearnerArgs::try_parse_from(args)
        .expect("learner flags")
        .to_config()
        .expect("learner config")
}

/// The learner on port 0, sampling from the replay-server at `replay`; it stops when the token
/// is cancelled (or by itself at its `--max-updates`).
async fn start_learner(
    learner: acrnav_learner_service::LearnerConfig,
    replay: std::net::SocketAddr,
) -> (
    String,
    CancellationToken,
    Served<acrnav_learner_service::LearnerServiceError>,
) {
    let learner = acrnav_learner_service::LearnerConfig {
        replay: format!("http://{replay}"),
        ..learner
    };
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr").to_string();
    let stop = CancellationToken::new();
    let served = tokio::spawn(acrnav_learner_service::run(
        learner,
        listener,
        Ops::default(),
        stop.clone().cancelled_owned(),
    ));
    (addr, stop, served)
}

/// Cancels `stop` and waits up to `limit` for `served` to return `Ok` (`what` names it).
async fn stop_and_join<E: std::fmt::Debug>(
    what: &str,
    stop: &CancellationToken,
    served: Served<E>,
    limit: Duration,
) {
    stop.cancel();
    tokio::time::timeout(limit, served)
        .await
        .unwrap_or_else(|_| panic!("{what} did not stop within {limit:?}"))
        .expect("join")
        .unwrap_or_else(|e| panic!("{what}'s run: {e:?}"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_learner_and_actor_train_in_one_process() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = write_config(d, 1).display().to_string();
    let out = d.join("run");
    let run = run_name("inproc");

    let learner = learner_config(&cfg, &out, &run, &["--max-updates", &UPDATES.to_string()]);
    let obs_dim = learner.train.layout().obs_dim();

    let (replay_addr, replay_stop, replay) = start_replay(obs_dim).await;

    // It ends by itself at UPDATES; its stop token is never cancelled.
    let (learner_addr, _learner_stop, learner) = start_learner(learner, replay_addr).await;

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
    // Every metrics line says where the update thread's time went; the last one, written at the
    // stop, counts every update.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("learner-metrics.jsonl"))
        .expect("the learner's metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let last = lines.last().expect("at least the stop's line");
    assert_eq!(last["updates"].as_u64(), Some(state.updates), "{last}");
    for l in &lines {
        let secs = |k: &str| l[k].as_f64().unwrap_or_else(|| panic!("{k} in {l}"));
        let phases: f64 = [
            "waiting_s",
            "tensors_s",
            "update_s",
            "publish_s",
            "checkpoint_s",
        ]
        .iter()
        .map(|k| secs(k))
        .sum();
        assert!(secs("update_s") > 0.0, "{l}");
        assert!(
            phases <= secs("window_s"),
            "the phases lie inside the interval: {l}"
        );
    }

    let s = stats(&actor_addr).await.expect("the actor's monitoring");
    assert!(
        get(&s, "policy_updates_total") >= 1.0,
        "the actor swapped in a published policy: {s:?}"
    );
    assert!(get(&s, "transitions_acked_total") >= 300.0, "{s:?}");
    assert_eq!(s.labels.get("transport").map(String::as_str), Some("grpc"));

    stop_and_join("the actor", &actor_stop, actor, Duration::from_secs(60)).await;
    stop_and_join(
        "the replay-server",
        &replay_stop,
        replay,
        Duration::from_secs(30),
    )
    .await;
}

/// `Policy/Report` as `id`; the learner's answer, the active actors the pacing divides by.
async fn report(policy: &mut PolicyClient<AuthChannel>, id: &str) -> u32 {
    policy
        .report(ActorReport {
            actor_id: id.to_owned(),
            policy_version: 0,
            env_steps: 0,
            episodes: 0,
        })
        .await
        .expect("report")
        .into_inner()
        .active_actors
}

/// A token holder that reports made-up actor ids does not divide the honest actors' pacing
/// budget (issue 12, item 5), through the real services: the learner counts only the reporters
/// the replay-server saw inserting (`Monitor/GetStats`, polled every 2 s), so with 20 made-up
/// reporters beside one actor that also inserts, every `Policy/Report` answer settles at 1.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn made_up_reporters_do_not_count_as_active_actors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = write_config(d, 1).display().to_string();
    let out = d.join("run");
    let learner = learner_config(&cfg, &out, &run_name("inproc-active"), &[]);
    let obs_dim = learner.train.layout().obs_dim();
    let (replay_addr, replay_stop, replay) = start_replay(obs_dim).await;
    let (learner_addr, learner_stop, served) = start_learner(learner, replay_addr).await;

    let connector = Connector::insecure().max_wait(Duration::from_secs(20));
    let mut policy = connector.policy(&learner_addr).await.expect("learner");
    // The honest actor inserts (as the replay-server sees it) and reports; the others only report.
    let mut replay_client = connector
        .replay(&replay_addr.to_string())
        .await
        .expect("replay");
    let n = 64u32;
    let batch = TransitionBatch {
        obs_dim: obs_dim as u32,
        act_dim: acrnav_sim::ACT_DIM as u32,
        count: n,
        obs: vec![0.5; n as usize * obs_dim],
        actions: vec![0.1; n as usize * acrnav_sim::ACT_DIM],
        rewards: vec![1.0; n as usize],
        next_obs: vec![0.25; n as usize * obs_dim],
        terminated: vec![false; n as usize],
        truncated: vec![false; n as usize],
        actor_id: "honest".into(),
        policy_version: 0,
        seq: 0,
        episodes: Vec::new(),
    };
    let mut acks = replay_client
        .insert(tokio_stream::iter([batch]))
        .await
        .expect("insert")
        .into_inner();
    let ack = acks.message().await.expect("ack").expect("one ack");
    assert_eq!(ack.accepted, n);

    // Until the learner's poll has seen the insert, the reports alone count (up to 21).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let mut answers = vec![report(&mut policy, "honest").await];
        for i in 0..20 {
            answers.push(report(&mut policy, &format!("made-up-{i}")).await);
        }
        if answers.iter().all(|a| *a == 1) {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "active_actors never settled at 1, the honest inserter: last answers {answers:?} \
             (the honest actor's first)"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    // The learner heard from all 21: the filter, not a missing report, made the answer 1.
    let heard = stats(&learner_addr)
        .await
        .expect("the learner's monitoring");
    assert_eq!(heard.actors.len(), 21, "{:?}", heard.actors);

    stop_and_join(
        "the learner",
        &learner_stop,
        served,
        Duration::from_secs(60),
    )
    .await;
    stop_and_join(
        "the replay-server",
        &replay_stop,
        replay,
        Duration::from_secs(30),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_learner_of_another_observation_width_than_the_replay_server_stops_naming_both() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = write_config(d, 1).display().to_string();
    let learner = learner_config(&cfg, &d.join("run"), &run_name("shape"), &[]);
    let ours = learner.train.layout().obs_dim();
    let (replay_addr, replay_stop, replay) = start_replay(ours + 80).await;
    // No --max-updates: only the refusal can end this learner.
    let (_, _learner_stop, served) = start_learner(learner, replay_addr).await;
    let err = tokio::time::timeout(Duration::from_secs(120), served)
        .await
        .expect("the learner stops by itself")
        .expect("join")
        .expect_err("a learner the replay-server's shape does not fit stops with an error");
    let LearnerServiceError::Layout(mismatch) = &err else {
        panic!("not a shape error: {err:?}");
    };
    assert_eq!(mismatch.client, "learner");
    assert_eq!(mismatch.replay_obs_dim as usize, ours + 80);
    let text = err.to_string();
    assert!(
        text.contains(&format!("is {ours}, expected {}", ours + 80)) && text.contains("--obs-dim"),
        "{text}"
    );
    let limit = Duration::from_secs(30);
    stop_and_join("the replay-server", &replay_stop, replay, limit).await;
}
