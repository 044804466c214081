//! Checkpoints: on demand and on exit, restored by a new server on the same directory with the
//! same contents; periodic checkpoints; coalesced `Checkpoint` calls; a checkpoint that does not
//! fit the configuration.

use acrnav_proto::{v1, validate};
use acrnav_replay::ReplayBuffer;
use acrnav_replay_server::ServerError;

use crate::common::*;

fn with_dir(dir: &std::path::Path) -> acrnav_replay_server::ServerConfig {
    let mut cfg = config();
    cfg.capacity = 50;
    cfg.checkpoint.dir = Some(dir.to_path_buf());
    cfg
}

/// The same batches pushed into a local buffer, for comparison.
fn reference(batches: &[v1::TransitionBatch], into: &mut ReplayBuffer) {
    for b in batches {
        into.push_batch(validate::transitions_ref(b, OD, AD, 1000).unwrap())
            .unwrap();
    }
}

fn assert_same(a: &ReplayBuffer, b: &ReplayBuffer) {
    assert_eq!(
        (a.len(), a.total_inserted(), a.cursor()),
        (b.len(), b.total_inserted(), b.cursor())
    );
    assert!(a.iter().eq(b.iter()), "contents differ");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_server_restores_the_same_contents() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("replay.bin");
    let mut expected = ReplayBuffer::new(50, OD, AD).unwrap();
    let first = vec![batch(0, 30), batch(30, 40)]; // 70 > capacity: the ring wraps
    reference(&first, &mut expected);

    let server = TestServer::start(with_dir(dir.path())).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, first).await;
    let reply = replay
        .checkpoint(v1::CheckpointRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(reply.path, path.display().to_string());
    assert_eq!(reply.transitions, 50);
    assert_eq!(reply.bytes, std::fs::metadata(&path).unwrap().len());
    assert_same(&ReplayBuffer::load(&path).unwrap(), &expected);
    let stats = server.stats().await;
    assert_eq!(counter(&stats, "checkpoints_total"), 1.0);
    assert_eq!(gauge(&stats, "last_checkpoint_transitions"), 50.0);
    assert_eq!(
        stats.labels["last_checkpoint_path"],
        path.display().to_string()
    );

    // More inserts, then shutdown: the exit checkpoint has them too.
    let second = vec![batch(70, 5)];
    reference(&second, &mut expected);
    insert_ok(&mut replay, second).await;
    server.stop().await.unwrap();
    assert_same(&ReplayBuffer::load(&path).unwrap(), &expected);

    // A new server on the same directory starts where the old one stopped.
    let server = TestServer::start(with_dir(dir.path())).await;
    let info = server.info().await;
    assert_eq!((info.size, info.total_inserted), (50, 75));
    let mut replay = server.replay().await;
    let sampled = replay
        .sample(v1::SampleRequest { batch_size: 256 })
        .await
        .unwrap()
        .into_inner();
    assert!(
        check_sampled(&sampled, 256, 75).iter().all(|&k| k >= 25),
        "only the newest 50"
    );
    let third = vec![batch(75, 3)];
    reference(&third, &mut expected);
    insert_ok(&mut replay, third).await;
    replay.checkpoint(v1::CheckpointRequest {}).await.unwrap();
    let restored = ReplayBuffer::load(&path).unwrap();
    assert_same(&restored, &expected);
    check_view(&restored.get(49).unwrap(), 77);
    server.stop().await.unwrap();
}

/// `checkpoint.copy_kib_per_hold` decides how much of the buffer one hold of its lock copies:
/// at 1 KiB a checkpoint of 50 rows takes one hold per KiB's worth of rows, at the default one
/// hold, and both files hold the same rows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_copy_takes_as_many_holds_as_its_kib_per_hold_say() {
    let rows = vec![batch(0, 50)];
    let mut expected = ReplayBuffer::new(50, OD, AD).unwrap();
    reference(&rows, &mut expected);
    let per_kib = (1024 / expected.bytes_per_transition()).max(1);
    for (kib, holds) in [(1, 50usize.div_ceil(per_kib)), (4096, 1)] {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = with_dir(dir.path());
        cfg.checkpoint.copy_kib_per_hold = kib;
        let server = TestServer::start(cfg).await;
        let mut replay = server.replay().await;
        insert_ok(&mut replay, rows.clone()).await;
        replay.checkpoint(v1::CheckpointRequest {}).await.unwrap();
        let stats = server.stats().await;
        assert_eq!(
            gauge(&stats, "last_checkpoint_lock_holds"),
            holds as f64,
            "{kib} KiB per hold, {per_kib} rows per KiB"
        );
        assert_same(
            &ReplayBuffer::load(&dir.path().join("replay.bin")).unwrap(),
            &expected,
        );
        server.stop().await.unwrap();
    }
    assert!(per_kib < 50, "the test needs more than one hold at 1 KiB");
}

/// `Checkpoint` calls cannot keep the disk busy: a call with nothing new is answered with the
/// last checkpoint, and a burst of calls is answered by one checkpoint, started no sooner than
/// `checkpoint.min_interval_s` after the last, that holds every row inserted before the burst.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn checkpoint_calls_are_coalesced() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = with_dir(dir.path());
    cfg.checkpoint.min_interval_s = 0.3;
    cfg.checkpoint.on_exit = Some(false);
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 10)]).await;
    let first = replay
        .checkpoint(v1::CheckpointRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(first.transitions, 10);
    let again = replay
        .checkpoint(v1::CheckpointRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again, first, "nothing new: the last checkpoint answers");
    assert_eq!(counter(&server.stats().await, "checkpoints_total"), 1.0);

    insert_ok(&mut replay, vec![batch(10, 5)]).await;
    let mut calls = Vec::new();
    for _ in 0..6 {
        let mut c = server.replay().await;
        calls.push(tokio::spawn(async move {
            c.checkpoint(v1::CheckpointRequest {})
                .await
                .unwrap()
                .into_inner()
        }));
    }
    for call in calls {
        assert_eq!(
            call.await.unwrap().transitions,
            15,
            "every call sees the rows before it"
        );
    }
    assert_eq!(
        counter(&server.stats().await, "checkpoints_total"),
        2.0,
        "six calls, one checkpoint"
    );
    assert_eq!(
        ReplayBuffer::load(&dir.path().join("replay.bin"))
            .unwrap()
            .total_inserted(),
        15
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn periodic_checkpoints_follow_inserts() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = with_dir(dir.path());
    cfg.checkpoint.every_s = 0.05;
    cfg.checkpoint.on_exit = Some(false);
    let server = TestServer::start(cfg).await;
    let mut replay = server.replay().await;
    insert_ok(&mut replay, vec![batch(0, 12)]).await;
    eventually("a periodic checkpoint", || async {
        counter(&server.stats().await, "checkpoints_total") >= 1.0
    })
    .await;
    let saved = ReplayBuffer::load(&dir.path().join("replay.bin")).unwrap();
    assert_eq!(saved.total_inserted(), 12);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_checkpoint_of_other_dimensions_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut other = ReplayBuffer::new(50, OD + 1, AD).unwrap();
    other
        .push(
            &[0.0; OD + 1],
            &[0.0; AD],
            0.0,
            &[0.0; OD + 1],
            false,
            false,
        )
        .unwrap();
    other.save(&dir.path().join("replay.bin")).unwrap();
    let server = TestServer::start(with_dir(dir.path())).await;
    match server.result().await {
        Err(
            e @ ServerError::CheckpointMismatch {
                field: "obs_dim",
                expected: 3,
                found: 4,
                ..
            },
        ) => {
            assert!(e.to_string().contains("obs_dim"), "{e}");
        }
        other => panic!("expected a mismatch, got {other:?}"),
    }
    // restore = false starts empty instead (and overwrites the file on exit).
    let mut cfg = with_dir(dir.path());
    cfg.checkpoint.restore = false;
    let server = TestServer::start(cfg).await;
    assert_eq!(server.info().await.size, 0);
    server.stop().await.unwrap();
    assert_eq!(
        ReplayBuffer::load(&dir.path().join("replay.bin"))
            .unwrap()
            .obs_dim(),
        OD
    );
}
