//! Shared-memory ingest: batches an actor publishes over iceoryx2 land in the server's buffer
//! with every value intact; invalid ones are counted and dropped; gaps in an actor's batch
//! numbers are counted; the server's node goes away with it. Each test has its own run name.

use acrnav_proto::shm::{BatchInfo, ShmBatchHeader, ShmLimits, ShmTransitionPublisher, live_nodes};
use acrnav_proto::v1;

use crate::common::*;

fn shm_config(run: &str) -> acrnav_replay_server::ServerConfig {
    let mut cfg = config();
    cfg.shm.enabled = true;
    cfg.shm.run = run.to_owned();
    cfg.shm.max_actors = 4;
    cfg.shm.poll_interval_us = 200;
    cfg
}

fn publisher(run: &str, actor: u32) -> ShmTransitionPublisher {
    ShmTransitionPublisher::new(run, actor, 64, OD, AD, &ShmLimits::for_actors(4)).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn published_batches_fill_the_buffer() {
    let run = unique_run("ingest");
    let server = TestServer::start(shm_config(&run)).await;
    server.info().await; // serving, so subscribed
    assert!(
        live_nodes(&run)
            .unwrap()
            .contains(&format!("acrnav/{run}/replay-server"))
    );

    let mut actor = publisher(&run, 2);
    let info = BatchInfo {
        policy_version: 4,
        episodes_success: 1,
        episodes_collision: 2,
        episodes_timeout: 1,
        episodes_spinning: 1,
        episode_return_sum: -30.0,
    };
    actor
        .publish_transitions(&batch(0, 10).as_transitions(), &info)
        .unwrap();
    let second = batch(10, 20);
    let layout = actor.layout();
    actor
        .publish(
            20,
            &BatchInfo {
                policy_version: 5,
                ..BatchInfo::default()
            },
            |rows| layout.pack(&second.as_transitions(), rows),
        )
        .unwrap();
    eventually("30 transitions over shared memory", || async {
        counter(&server.stats().await, "inserted_shm_total") == 30.0
    })
    .await;

    let stats = server.stats().await;
    assert_eq!(counter(&stats, "inserted_total"), 30.0);
    assert_eq!(counter(&stats, "inserted_grpc_total"), 0.0);
    assert_eq!(counter(&stats, "insert_batches_shm_total"), 2.0);
    assert_eq!(counter(&stats, "episodes_total"), 4.0);
    assert_eq!(counter(&stats, "episodes_collision_total"), 2.0);
    assert_eq!(counter(&stats, "spinning_total"), 1.0);
    assert_eq!(gauge(&stats, "success_rate_recent"), 0.25);
    assert_eq!(counter(&stats, "shm_dropped_batches_total"), 0.0);
    let a = &stats.actors[0];
    assert_eq!(
        (
            a.actor_id.as_str(),
            a.transitions,
            a.episodes,
            a.policy_version
        ),
        ("actor-2", 30, 4, 5)
    );

    let mut replay = server.replay().await;
    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 300 })
        .await
        .unwrap()
        .into_inner();
    let ks = check_sampled(&sampled, 300, 30);
    assert!(ks.iter().any(|&k| k < 10) && ks.iter().any(|&k| k >= 10));

    // gRPC and shared memory fill the same buffer.
    insert_ok(&mut replay, vec![batch(30, 5)]).await;
    assert_eq!(server.info().await.total_inserted, 35);

    drop(actor);
    server.stop().await.unwrap();
    assert!(
        live_nodes(&run).unwrap().is_empty(),
        "the server removed its node"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_shared_memory_batches_are_dropped_and_gaps_counted() {
    let run = unique_run("garbage");
    let server = TestServer::start(shm_config(&run)).await;
    server.info().await;
    let mut actor = publisher(&run, 0);
    let layout = actor.layout();
    let rows = |first: usize, n: usize| {
        let mut rows = vec![0.0; n * layout.row_len()];
        layout.pack(&batch(first, n).as_transitions(), &mut rows);
        rows
    };
    let header = |seq: u64, count: u32| ShmBatchHeader {
        obs_dim: OD as u32,
        act_dim: AD as u32,
        count,
        seq,
        ..ShmBatchHeader::default()
    };
    actor.publish_raw(header(0, 4), &rows(0, 4)).unwrap();
    let mut nan = rows(100, 4);
    nan[layout.reward_at()] = f32::NAN;
    actor.publish_raw(header(1, 4), &nan).unwrap();
    actor
        .publish_raw(
            ShmBatchHeader {
                obs_dim: 9,
                ..header(2, 4)
            },
            &rows(100, 4),
        )
        .unwrap();
    let mut flag = rows(100, 4);
    flag[layout.terminated_at()] = 0.5;
    actor.publish_raw(header(3, 4), &flag).unwrap();
    actor.publish_raw(header(4, 5), &rows(100, 4)).unwrap(); // count disagrees with the payload
    // Batches 5..=8 never arrive; 9 does.
    actor.publish_raw(header(9, 2), &rows(4, 2)).unwrap();
    eventually("every batch handled", || async {
        let s = server.stats().await;
        counter(&s, "rejected_shm_batches_total") == 4.0 && counter(&s, "inserted_shm_total") == 6.0
    })
    .await;
    let stats = server.stats().await;
    assert_eq!(counter(&stats, "rejected_batches_total"), 4.0);
    assert_eq!(
        counter(&stats, "shm_dropped_batches_total"),
        4.0,
        "seq 5..=8 missing"
    );
    let mut replay = server.replay().await;
    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 200 })
        .await
        .unwrap()
        .into_inner();
    check_sampled(&sampled, 200, 6); // nothing of the rejected batches (k >= 100)
    drop(actor);
    server.stop().await.unwrap();
}
