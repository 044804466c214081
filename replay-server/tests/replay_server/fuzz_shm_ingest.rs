//! Fuzzing of the shared-memory ingest of a running server (proptest, so it runs in the stable
//! `cargo test`; cargo-fuzz would need a nightly toolchain and is not part of the setup):
//! samples with arbitrary header fields (dimensions, counts up to `u32::MAX`, episode counts up
//! to `u32::MAX`, any sequence numbers and actor indices, any return sum) and payloads of
//! arbitrary floats, published raw over iceoryx2 one at a time. Each must be handled by the
//! ingest thread, stored or counted as rejected exactly as `ShmScratch::unpack` run locally
//! says, and the thread must survive all of them (a panic there would stop the ingest silently;
//! the next case would then wait in vain).

use std::time::{Duration, Instant};

use acrnav_proto::shm::{RowLayout, ShmBatchHeader, ShmLimits, ShmScratch, ShmTransitionPublisher};
use acrnav_proto::v1;
use acrnav_proto::v1::monitor_client::MonitorClient;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use crate::common::*;

const MAX_BATCH: usize = 16;

#[derive(Debug, Clone)]
struct Sample {
    header: ShmBatchHeader,
    rows: Vec<f32>,
}

fn sample() -> impl Strategy<Value = Sample> {
    let layout = RowLayout {
        obs_dim: OD,
        act_dim: AD,
    };
    let row_len = layout.row_len();
    let dim = |d: usize| prop_oneof![6 => Just(d as u32), 1 => any::<u32>()];
    let count = prop_oneof![
        6 => 1u32..=MAX_BATCH as u32,
        1 => Just(0u32),
        1 => Just(u32::MAX),
        1 => any::<u32>(),
    ];
    let episodes = || prop_oneof![3 => 0u32..4, 1 => Just(u32::MAX), 1 => any::<u32>()];
    let float = prop_oneof![
        8 => f32_in(-100.0, 100.0),
        1 => any::<u32>().prop_map(f32::from_bits),
        1 => prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(0.5f32), Just(2.0f32)],
    ];
    (
        (
            dim(OD),
            dim(AD),
            count,
            any::<u32>(),
            any::<u64>(),
            any::<u64>(),
        ),
        (episodes(), episodes(), episodes(), episodes(), any::<f64>()),
        prop::collection::vec(float, MAX_BATCH * row_len),
        prop::collection::vec(any::<bool>(), 2 * MAX_BATCH),
        // Payload length: as the count says, or off by a little or a lot.
        prop_oneof![4 => Just(0i64), 1 => -12i64..12, 1 => Just(-10_000i64)],
        // Keep the flags valid (so the float checks are reached) most of the time.
        prop::bool::weighted(0.8),
    )
        .prop_map(
            move |((od, ad, count, actor, version, seq), eps, floats, flags, off, good_flags)| {
                let n = (count as usize).min(MAX_BATCH);
                let len = ((n * row_len) as i64 + off).clamp(0, (MAX_BATCH * row_len) as i64);
                let mut rows = floats[..len as usize].to_vec();
                if good_flags {
                    for (r, row) in rows.chunks_exact_mut(row_len).enumerate() {
                        row[layout.terminated_at()] = f32::from(u8::from(flags[2 * r]));
                        row[layout.terminated_at() + 1] = f32::from(u8::from(flags[2 * r + 1]));
                    }
                }
                Sample {
                    header: ShmBatchHeader {
                        obs_dim: od,
                        act_dim: ad,
                        count,
                        actor_index: actor % 64,
                        policy_version: version,
                        seq,
                        episodes_success: eps.0,
                        episodes_collision: eps.1,
                        episodes_timeout: eps.2,
                        episodes_spinning: eps.3,
                        episode_return_sum: eps.4,
                    },
                    rows,
                }
            },
        )
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Counts {
    handled: f64,
    inserted: f64,
    rejected: f64,
    episodes: f64,
    size: f64,
}

/// The ingest's counters. Panics after 10 s without an answer (the server runs in its own
/// runtime, so a handler stuck behind the ingest thread cannot stall this one's timer).
async fn counts(monitor: &MonitorClient<AuthChannel>) -> Counts {
    let mut monitor = monitor.clone();
    let s = tokio::time::timeout(
        Duration::from_secs(10),
        monitor.get_stats(v1::StatsRequest {}),
    )
    .await
    .expect("GetStats did not answer in 10 s")
    .unwrap()
    .into_inner();
    let rate = gauge(&s, "success_rate_recent");
    assert!((0.0..=1.0).contains(&rate), "success_rate_recent {rate}");
    Counts {
        handled: counter(&s, "insert_batches_shm_total")
            + counter(&s, "rejected_shm_batches_total"),
        inserted: counter(&s, "inserted_shm_total"),
        rejected: counter(&s, "rejected_shm_batches_total"),
        episodes: counter(&s, "episodes_total"),
        size: gauge(&s, "buffer_size"),
    }
}

#[test]
fn fuzz_shm_ingest() {
    let runtime = || {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap()
    };
    // The server in one runtime, the test's clients in another.
    let (server_rt, rt) = (runtime(), runtime());
    let run = unique_run("fuzz-ingest");
    let mut cfg = config();
    cfg.shm.enabled = true;
    cfg.shm.run = run.clone();
    cfg.shm.max_actors = 4;
    cfg.shm.poll_interval_us = 200;
    let max_insert_batch = cfg.max_insert_batch;
    let server = server_rt.block_on(TestServer::start(cfg));
    let monitor = rt.block_on(async {
        server.info().await; // serving, so subscribed
        server.monitor().await
    });
    let publisher = std::sync::Mutex::new(
        ShmTransitionPublisher::new(&run, 1, MAX_BATCH, OD, AD, &ShmLimits::for_actors(4)).unwrap(),
    );
    let scratch = std::sync::Mutex::new(ShmScratch::new(OD, AD, max_insert_batch));
    let last = std::sync::Mutex::new(None);

    let mut runner = TestRunner::new(Config {
        cases: 64,
        // No shrinking: a failure usually means the ingest thread is gone, after which every
        // case fails (slowly) whatever its input; the first failing input is the one to see.
        max_shrink_iters: 0,
        ..Config::default()
    });
    runner
        .run(&sample(), |s| {
            rt.block_on(async {
                // The counts after the last passing case, or new ones (one round trip fewer).
                let cached = last.lock().unwrap().take();
                let before = match cached {
                    Some(c) => c,
                    None => counts(&monitor).await,
                };
                // The oracle: the same unpacking the ingest thread does.
                let verdict = scratch
                    .lock()
                    .unwrap()
                    .unpack(&s.header, &s.rows)
                    .map(|t| t.len());
                publisher
                    .lock()
                    .unwrap()
                    .publish_raw(s.header, &s.rows)
                    .unwrap();
                let mut after = counts(&monitor).await;
                let give_up = Instant::now() + Duration::from_secs(10);
                while after.handled < before.handled + 1.0 {
                    prop_assert!(
                        Instant::now() < give_up,
                        "the ingest did not handle the sample in 10 s (ingest thread gone?)"
                    );
                    tokio::time::sleep(Duration::from_millis(2)).await;
                    after = counts(&monitor).await;
                }
                prop_assert_eq!(after.handled, before.handled + 1.0);
                match verdict {
                    Ok(n) => {
                        prop_assert_eq!(after.inserted, before.inserted + n as f64);
                        prop_assert_eq!(after.rejected, before.rejected);
                        prop_assert_eq!(after.size, (before.size + n as f64).min(1000.0));
                        prop_assert_eq!(
                            after.episodes,
                            before.episodes + s.header.episodes() as f64
                        );
                    }
                    Err(e) => {
                        prop_assert_eq!(after.inserted, before.inserted, "rejected for {}", e);
                        prop_assert_eq!(after.rejected, before.rejected + 1.0);
                        prop_assert_eq!(after.size, before.size);
                        prop_assert_eq!(after.episodes, before.episodes);
                    }
                }
                *last.lock().unwrap() = Some(after);
                Ok(())
            })
        })
        .unwrap();

    // Still ingesting, still serving.
    rt.block_on(async {
        let before = counts(&monitor).await;
        let b = batch(0, 4);
        let layout = RowLayout {
            obs_dim: OD,
            act_dim: AD,
        };
        let mut rows = vec![0.0; 4 * layout.row_len()];
        layout.pack(&b.as_transitions(), &mut rows);
        let header = ShmBatchHeader {
            obs_dim: OD as u32,
            act_dim: AD as u32,
            count: 4,
            ..ShmBatchHeader::default()
        };
        publisher
            .lock()
            .unwrap()
            .publish_raw(header, &rows)
            .unwrap();
        eventually("a last valid batch", || async {
            counts(&monitor).await.inserted == before.inserted + 4.0
        })
        .await;
    });
    drop(publisher);
    server_rt.block_on(server.stop()).unwrap();
}
