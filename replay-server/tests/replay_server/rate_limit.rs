//! The rate limiter inside the server: samples wait (and are released by inserts), time out
//! with DEADLINE_EXCEEDED or RESOURCE_EXHAUSTED, and inserts wait with `block_inserts`.

use std::time::Duration;

use acrnav_proto::v1;
use tonic::Code;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_blocked_sample_is_released_by_inserts() {
    let mut cfg = config();
    cfg.rate_limiter.min_size_to_sample = 10;
    cfg.rate_limiter.samples_per_insert = 1.0;
    cfg.rate_limiter.error_buffer = 5.0;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 10)]).await;
    replay
        .sample(v1::SampleRequest { batch_size: 5 })
        .await
        .unwrap();

    let mut waiting_client = server.replay().await;
    let waiting = tokio::spawn(async move {
        waiting_client
            .sample(v1::SampleRequest { batch_size: 4 })
            .await
    });
    eventually("the sample to wait", || async {
        gauge(&server.stats().await, "rate_limiter_waiting_samplers") == 1.0
    })
    .await;
    let stats = server.stats().await;
    assert_eq!(counter(&stats, "rate_limiter_blocked_total"), 1.0);
    assert_eq!(stats.labels["rate_limiter_state"], "waiting_for_inserts");
    assert!(!waiting.is_finished());

    insert_ok(&mut replay, vec![batch(10, 10)]).await;
    let sampled = waiting.await.unwrap().unwrap().into_inner();
    check_sampled(&sampled, 4, 20);
    let stats = server.stats().await;
    assert_eq!(gauge(&stats, "rate_limiter_waiting_samplers"), 0.0);
    assert_eq!(gauge(&stats, "rate_limiter_diff"), 20.0 - 9.0);
    assert_eq!(stats.labels["rate_limiter_state"], "open");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn waiting_samples_give_up_with_the_right_code() {
    let mut cfg = config();
    cfg.rate_limiter.min_size_to_sample = 100;
    cfg.rate_limiter.timeout_s = 0.3;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 10)]).await;
    assert_eq!(
        server.stats().await.labels["rate_limiter_state"],
        "below_min_size"
    );

    // The client's deadline comes first: DEADLINE_EXCEEDED.
    let mut request = tonic::Request::new(v1::SampleRequest { batch_size: 8 });
    request.set_timeout(Duration::from_millis(200));
    let status = replay.sample(request).await.unwrap_err();
    assert_eq!(status.code(), Code::DeadlineExceeded, "{status:?}");
    assert!(
        status.message().contains("min_size_to_sample"),
        "{}",
        status.message()
    );

    // No deadline: the configured timeout, RESOURCE_EXHAUSTED.
    let status = replay
        .sample(v1::SampleRequest { batch_size: 8 })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");

    let stats = server.stats().await;
    assert_eq!(counter(&stats, "rate_limiter_blocked_total"), 2.0);
    assert_eq!(counter(&stats, "rate_limiter_timeouts_total"), 2.0);
    assert_eq!(counter(&stats, "sampled_total"), 0.0);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_block_inserts_an_insert_waits_for_sampling() {
    let mut cfg = config();
    cfg.max_insert_batch = 16;
    cfg.max_sample_batch = 16;
    cfg.rate_limiter.min_size_to_sample = 10;
    cfg.rate_limiter.samples_per_insert = 1.0;
    cfg.rate_limiter.error_buffer = 20.0; // max_diff = 30
    cfg.rate_limiter.block_inserts = true;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 10), batch(10, 16)]).await; // diff 26

    let mut inserter = server.replay().await;
    let waiting = tokio::spawn(async move { insert(&mut inserter, vec![batch(26, 16)]).await });
    eventually("the insert to wait", || async {
        gauge(&server.stats().await, "rate_limiter_waiting_inserters") == 1.0
    })
    .await;
    assert_eq!(server.info().await.total_inserted, 26);
    assert_eq!(
        counter(&server.stats().await, "rate_limiter_insert_blocked_total"),
        1.0
    );

    replay
        .sample(v1::SampleRequest { batch_size: 16 })
        .await
        .unwrap(); // diff 10
    let (acks, status) = waiting.await.unwrap();
    assert!(status.is_none(), "{status:?}");
    assert_eq!(acks[0].total_inserted, 42);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_releases_waiting_samplers() {
    let mut cfg = config();
    cfg.rate_limiter.min_size_to_sample = 100;
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    let mut stream = replay
        .sample_stream(v1::SampleStreamRequest {
            batch_size: 4,
            prefetch: 1,
            max_batches: 0,
        })
        .await
        .unwrap()
        .into_inner();
    eventually("the stream to wait", || async {
        gauge(&server.stats().await, "rate_limiter_waiting_samplers") == 1.0
    })
    .await;
    server.stop().await.unwrap();
    let status = stream.message().await.unwrap_err();
    assert_eq!(status.code(), Code::Unavailable, "{status:?}");
}
