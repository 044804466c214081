//! `acrnav.v1.Replay` over gRPC: insert → sample with values and shapes checked, acks, `Info`,
//! `SampleStream`, and rejected batches (INVALID_ARGUMENT naming the field, counted, buffer
//! unchanged).

use acrnav_proto::v1;
use tonic::Code;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inserted_transitions_come_back_from_sample() {
    let server = TestServer::start(config()).await;
    let mut replay = server.replay().await;
    let acks = insert_ok(
        &mut replay,
        vec![batch(0, 10), batch(10, 10), batch(20, 10)],
    )
    .await;
    let got: Vec<(u64, u32, u64, u64)> = acks
        .iter()
        .map(|a| (a.seq, a.accepted, a.total_inserted, a.size))
        .collect();
    assert_eq!(got, [(0, 10, 10, 10), (10, 10, 20, 20), (20, 10, 30, 30)]);

    let info = server.info().await;
    assert_eq!(
        (
            info.obs_dim,
            info.act_dim,
            info.capacity,
            info.size,
            info.total_inserted
        ),
        (3, 2, 1000, 30, 30)
    );
    assert_eq!(info.bytes_per_transition, 4 * (2 * 3 + 2 + 1) + 2);

    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 64 })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(sampled.total_inserted, 30);
    let ks = check_sampled(&sampled, 64, 30);
    assert!(
        ks.iter().collect::<std::collections::HashSet<_>>().len() > 10,
        "uniform sampling spreads"
    );

    let stats = server.stats().await;
    assert_eq!(stats.component, "replay-server");
    assert_eq!(counter(&stats, "inserted_total"), 30.0);
    assert_eq!(counter(&stats, "inserted_grpc_total"), 30.0);
    assert_eq!(counter(&stats, "inserted_shm_total"), 0.0);
    assert_eq!(counter(&stats, "sampled_total"), 64.0);
    assert_eq!(counter(&stats, "sample_batches_total"), 1.0);
    assert_eq!(counter(&stats, "episodes_total"), 3.0);
    assert_eq!(counter(&stats, "episodes_success_total"), 3.0);
    assert_eq!(gauge(&stats, "success_rate_recent"), 1.0);
    assert_eq!(gauge(&stats, "buffer_size"), 30.0);
    assert_eq!(gauge(&stats, "buffer_fill_ratio"), 0.03);
    assert_eq!(gauge(&stats, "bytes_per_transition"), 38.0);
    assert_eq!(stats.actors.len(), 1);
    let actor = &stats.actors[0];
    assert_eq!(
        (
            actor.actor_id.as_str(),
            actor.transitions,
            actor.episodes,
            actor.policy_version
        ),
        ("actor-7", 30, 3, 3)
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rejected_batches_are_invalid_argument_counted_and_change_nothing() {
    let mut cfg = config();
    cfg.max_insert_batch = 16;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 8)]).await;

    type Spoil = fn(&mut v1::TransitionBatch);
    let cases: [(&str, &str, Spoil); 9] = [
        ("wrong obs_dim", "obs_dim", |b| b.obs_dim = 4),
        ("wrong act_dim", "act_dim", |b| b.act_dim = 1),
        ("NaN", "obs", |b| b.obs[5] = f32::NAN),
        ("+Inf", "rewards", |b| b.rewards[1] = f32::INFINITY),
        ("-Inf", "next_obs", |b| b.next_obs[0] = f32::NEG_INFINITY),
        ("empty", "count", |b| {
            *b = v1::TransitionBatch {
                obs_dim: 3,
                act_dim: 2,
                ..Default::default()
            };
        }),
        ("oversized", "count", |b| *b = batch(100, 17)),
        ("short column", "terminated", |b| {
            b.terminated.pop();
        }),
        ("bad outcome", "episodes.outcome", |b| {
            b.episodes[0].outcome = 9
        }),
    ];
    for (i, (what, field, spoil)) in cases.iter().enumerate() {
        let mut bad = batch(200, 4);
        spoil(&mut bad);
        let (acks, status) = insert(&mut replay, vec![batch(100, 2), bad, batch(300, 2)]).await;
        assert_eq!(acks.len(), 1, "{what}: the batch before is acknowledged");
        assert_eq!(acks[0].total_inserted, 8 + 2 * (i as u64 + 1));
        let status = status.unwrap_or_else(|| panic!("{what}: the stream must fail"));
        assert_eq!(status.code(), Code::InvalidArgument, "{what}: {status:?}");
        assert!(
            status.message().contains(&format!("`{field}`")),
            "{what}: {}",
            status.message()
        );
    }
    let info = server.info().await;
    assert_eq!(
        info.total_inserted,
        8 + 2 * cases.len() as u64,
        "only the good batches before each bad one"
    );
    let stats = server.stats().await;
    assert_eq!(
        counter(&stats, "rejected_batches_total"),
        cases.len() as f64
    );
    assert_eq!(
        counter(&stats, "rejected_grpc_batches_total"),
        cases.len() as f64
    );
    // Nothing of a rejected (k >= 200) or later batch was stored.
    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 512 })
        .await
        .unwrap()
        .into_inner();
    let ks = check_sampled(&sampled, 512, 200);
    assert!(ks.iter().all(|&k| k < 8 || (100..102).contains(&k)));
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sample_stream_delivers_max_batches_then_ends() {
    let server = TestServer::start(config()).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 50)]).await;
    let mut stream = replay
        .sample_stream(v1::SampleStreamRequest {
            batch_size: 32,
            prefetch: 2,
            max_batches: 5,
        })
        .await
        .unwrap()
        .into_inner();
    let mut n = 0;
    while let Some(b) = stream.message().await.unwrap() {
        check_sampled(&b, 32, 50);
        n += 1;
    }
    assert_eq!(n, 5);
    let stats = server.stats().await;
    assert_eq!(counter(&stats, "sample_batches_total"), 5.0);
    assert_eq!(counter(&stats, "sampled_total"), 160.0);

    // A stream the client drops early stops drawing batches.
    let stream = replay
        .sample_stream(v1::SampleStreamRequest {
            batch_size: 8,
            prefetch: 3,
            max_batches: 0,
        })
        .await
        .unwrap()
        .into_inner();
    drop(stream);
    eventually("the abandoned stream to stop", || async {
        let a = counter(&server.stats().await, "sample_batches_total");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        a == counter(&server.stats().await, "sample_batches_total")
    })
    .await;
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_sample_requests_are_invalid_argument() {
    let mut cfg = config();
    cfg.max_sample_batch = 100;
    cfg.max_prefetch = 8;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    for batch_size in [0, 101] {
        let status = replay
            .sample(v1::SampleRequest { batch_size })
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument);
        assert!(
            status.message().contains("batch_size"),
            "{}",
            status.message()
        );
    }
    let status = replay
        .sample_stream(v1::SampleStreamRequest {
            batch_size: 10,
            prefetch: 9,
            max_batches: 1,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status.message().contains("prefetch"),
        "{}",
        status.message()
    );
    let status = replay
        .checkpoint(v1::CheckpointRequest {})
        .await
        .unwrap_err();
    assert_eq!(
        status.code(),
        Code::FailedPrecondition,
        "no checkpoint dir: {status:?}"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifo_overwrites_the_oldest() {
    let mut cfg = config();
    cfg.capacity = 20;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 15), batch(15, 15)]).await;
    let info = server.info().await;
    assert_eq!((info.size, info.total_inserted), (20, 30));
    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 400 })
        .await
        .unwrap()
        .into_inner();
    let ks = check_sampled(&sampled, 400, 30);
    assert!(
        ks.iter().all(|&k| k >= 10),
        "transitions 0..10 were overwritten"
    );
    server.stop().await.unwrap();
}
