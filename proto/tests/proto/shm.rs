//! The iceoryx2 transport: transitions published by an actor arrive at a subscriber with every
//! value intact; garbage (wrong dims, sizes, lengths, NaN/Inf, bad flags) is rejected with the
//! field named; a late policy subscriber gets the newest policy; more publishers than iceoryx2's
//! default fit; the nodes of a killed process are cleaned up.
//!
//! Every test uses its own run name (process id + counter) and holds [`lock`] for its whole body:
//! creating or dropping any iceoryx2 node cleans up every dead node on the machine, which would
//! race with the cleanup test.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard};

use acrnav_proto::ValidationError;
use acrnav_proto::shm::*;
use acrnav_replay::TransitionColumns;

use crate::common::*;

fn lock() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn limits() -> ShmLimits {
    ShmLimits::for_actors(4)
}

/// Receives one batch and unpacks it into owned columns (or the validation error).
fn receive_one(
    sub: &ShmTransitionSubscriber,
    scratch: &mut ShmScratch,
) -> Option<(ShmBatchHeader, Result<TransitionColumns, ValidationError>)> {
    sub.receive(|h, rows| {
        (
            *h,
            scratch.unpack(h, rows).map(|t| TransitionColumns::from(&t)),
        )
    })
    .unwrap()
}

fn owned_batch(first: usize, n: usize) -> TransitionColumns {
    let b = batch(first, n);
    TransitionColumns::from(&b.as_transitions())
}

#[test]
fn ports_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<ShmTransitionPublisher>();
    check::<ShmTransitionSubscriber>();
    check::<ShmPolicyPublisher>();
    check::<ShmPolicySubscriber>();
}

#[test]
fn row_layout_offsets() {
    let l = RowLayout {
        obs_dim: 44,
        act_dim: 2,
    };
    assert_eq!(l.row_len(), 93);
    assert_eq!(
        (
            l.action_at(),
            l.reward_at(),
            l.next_obs_at(),
            l.terminated_at()
        ),
        (44, 46, 47, 91)
    );
    let l = RowLayout {
        obs_dim: OD,
        act_dim: AD,
    };
    let mut row = vec![0.0; l.row_len()];
    l.write_row(
        &mut row,
        &[1.0, 2.0, 3.0],
        &[4.0, 5.0],
        6.0,
        &[7.0, 8.0, 9.0],
        true,
        false,
    );
    assert_eq!(row, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 1.0, 0.0]);
}

#[test]
fn published_transitions_arrive_intact() {
    let _guard = lock();
    let run = unique_run("roundtrip");
    let sub = ShmTransitionSubscriber::new(&run, "replay-server", &limits()).unwrap();
    let mut publisher = ShmTransitionPublisher::new(&run, 3, 16, OD, AD, &limits()).unwrap();
    let mut scratch = ShmScratch::new(OD, AD, 16);
    assert!(receive_one(&sub, &mut scratch).is_none());

    let info = BatchInfo {
        policy_version: 9,
        episodes_success: 2,
        episodes_collision: 1,
        episodes_timeout: 3,
        episodes_spinning: 1,
        episode_return_sum: -17.5,
    };
    let b = batch(0, 10);
    assert_eq!(
        publisher
            .publish_transitions(&b.as_transitions(), &info)
            .unwrap(),
        0
    );
    // The zero-copy path: rows written in place.
    let layout = publisher.layout();
    let second = batch(10, 5);
    let seq = publisher
        .publish(5, &BatchInfo::default(), |rows| {
            layout.pack(&second.as_transitions(), rows)
        })
        .unwrap();
    assert_eq!(seq, 1);
    assert_eq!(publisher.next_seq(), 2);

    let (h, t) = receive_one(&sub, &mut scratch).unwrap();
    assert_eq!(
        h,
        ShmBatchHeader {
            obs_dim: OD as u32,
            act_dim: AD as u32,
            count: 10,
            actor_index: 3,
            policy_version: 9,
            seq: 0,
            episodes_success: 2,
            episodes_collision: 1,
            episodes_timeout: 3,
            episodes_spinning: 1,
            episode_return_sum: -17.5,
        }
    );
    assert_eq!(h.episodes(), 6);
    assert_eq!(t.unwrap(), owned_batch(0, 10));
    let (h, t) = receive_one(&sub, &mut scratch).unwrap();
    assert_eq!((h.seq, h.count, h.policy_version), (1, 5, 0));
    assert_eq!(t.unwrap(), owned_batch(10, 5));
    assert!(receive_one(&sub, &mut scratch).is_none());
}

#[test]
fn publisher_refuses_bad_batches() {
    let _guard = lock();
    let run = unique_run("pubcheck");
    let mut publisher = ShmTransitionPublisher::new(&run, 0, 4, OD, AD, &limits()).unwrap();
    let info = BatchInfo::default();
    let too_big = batch(0, 5);
    let e = publisher
        .publish_transitions(&too_big.as_transitions(), &info)
        .unwrap_err();
    assert!(
        matches!(
            e,
            ShmError::Invalid(ValidationError::TooLarge { max: 4, .. })
        ),
        "{e}"
    );
    let e = publisher.publish(0, &info, |_| {}).unwrap_err();
    assert!(
        matches!(
            e,
            ShmError::Invalid(ValidationError::Empty { field: "count" })
        ),
        "{e}"
    );
    let mut nan = batch(0, 2);
    nan.next_obs[4] = f32::NAN;
    let e = publisher
        .publish_transitions(&nan.as_transitions(), &info)
        .unwrap_err();
    assert!(e.to_string().contains("next_obs"), "{e}");
    let mut short = batch(0, 2);
    short.actions.pop();
    let e = publisher
        .publish_transitions(&short.as_transitions(), &info)
        .unwrap_err();
    assert!(e.to_string().contains("actions"), "{e}");
    assert_eq!(publisher.next_seq(), 0, "nothing was sent");
}

#[test]
fn garbage_is_rejected_by_the_subscriber() {
    let _guard = lock();
    let run = unique_run("garbage");
    let sub = ShmTransitionSubscriber::new(&run, "replay-server", &limits()).unwrap();
    // A publisher allowed to send more than the subscriber's scratch accepts.
    let mut publisher = ShmTransitionPublisher::new(&run, 1, 64, OD, AD, &limits()).unwrap();
    let mut scratch = ShmScratch::new(OD, AD, 8);
    let layout = publisher.layout();
    let good = |n: usize| {
        let mut rows = vec![0.0; n * layout.row_len()];
        layout.pack(&batch(0, n).as_transitions(), &mut rows);
        rows
    };
    let header = |n: u32| ShmBatchHeader {
        obs_dim: OD as u32,
        act_dim: AD as u32,
        count: n,
        ..Default::default()
    };

    let mut cases: Vec<(ShmBatchHeader, Vec<f32>, &str)> = vec![
        (
            ShmBatchHeader {
                obs_dim: 4,
                ..header(2)
            },
            good(2),
            "obs_dim",
        ),
        (
            ShmBatchHeader {
                act_dim: 0,
                ..header(2)
            },
            good(2),
            "act_dim",
        ),
        (header(0), good(1), "count"),
        (header(9), good(9), "count"),
        (header(3), good(2), "payload"),
        (header(2), good(3), "payload"),
        (header(2), good(2)[1..].to_vec(), "payload"),
        (header(u32::MAX), good(2), "count"),
    ];
    let at = |row: usize, offset: usize| row * layout.row_len() + offset;
    for (offset, field) in [
        (0, "obs"),
        (layout.action_at() + 1, "actions"),
        (layout.reward_at(), "rewards"),
        (layout.next_obs_at() + 2, "next_obs"),
    ] {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut rows = good(3);
            rows[at(2, offset)] = bad;
            cases.push((header(3), rows, field));
        }
    }
    for (offset, field) in [
        (layout.terminated_at(), "terminated"),
        (layout.terminated_at() + 1, "truncated"),
    ] {
        for bad in [0.5, -1.0, 2.0, f32::NAN] {
            let mut rows = good(3);
            rows[at(1, offset)] = bad;
            cases.push((header(3), rows, field));
        }
    }
    for (h, payload, field) in &cases {
        publisher.publish_raw(*h, payload).unwrap();
        let (_, result) = receive_one(&sub, &mut scratch).expect("the raw sample arrives");
        let e = result.expect_err("garbage must be rejected");
        assert_eq!(e.field(), *field, "{e}");
    }
    // Row indices are reported.
    let mut rows = good(3);
    rows[at(2, layout.reward_at())] = f32::NAN;
    publisher.publish_raw(header(3), &rows).unwrap();
    let (_, result) = receive_one(&sub, &mut scratch).unwrap();
    assert!(matches!(
        result,
        Err(ValidationError::NonFinite {
            field: "rewards",
            row: 2,
            index: 2,
            ..
        })
    ));
    // The scratch still unpacks good batches after all that.
    publisher.publish_raw(header(2), &good(2)).unwrap();
    assert_eq!(
        receive_one(&sub, &mut scratch).unwrap().1.unwrap(),
        owned_batch(0, 2)
    );
}

#[test]
fn more_publishers_than_the_iceoryx2_default() {
    let _guard = lock();
    let run = unique_run("many");
    let limits = ShmLimits {
        max_actors: 4,
        spare_ports: 1,
        ..ShmLimits::default()
    };
    let sub = ShmTransitionSubscriber::new(&run, "replay-server", &limits).unwrap();
    let mut publishers: Vec<_> = (0..5)
        .map(|i| ShmTransitionPublisher::new(&run, i, 4, OD, AD, &limits).unwrap())
        .collect();
    // max_actors + spare_ports = 5 publishers; a sixth does not fit.
    let e = ShmTransitionPublisher::new(&run, 5, 4, OD, AD, &limits).unwrap_err();
    assert!(
        matches!(
            e,
            ShmError::Port {
                port: "publisher",
                ..
            }
        ),
        "{e}"
    );
    for (i, p) in publishers.iter_mut().enumerate() {
        p.publish_transitions(&batch(i, 1).as_transitions(), &BatchInfo::default())
            .unwrap();
    }
    let mut scratch = ShmScratch::new(OD, AD, 4);
    let mut seen = Vec::new();
    while let Some((h, t)) = receive_one(&sub, &mut scratch) {
        let t = t.unwrap();
        assert_eq!(t, owned_batch(h.actor_index as usize, 1));
        seen.push(h.actor_index);
    }
    seen.sort_unstable();
    assert_eq!(seen, [0, 1, 2, 3, 4]);
    assert!(
        live_nodes(&run)
            .unwrap()
            .contains(&format!("acrnav/{run}/actor-4"))
    );
    drop(publishers);
    assert_eq!(
        live_nodes(&run).unwrap(),
        [format!("acrnav/{run}/replay-server")]
    );
}

#[test]
fn late_policy_subscriber_gets_the_newest_policy() {
    let _guard = lock();
    let run = unique_run("policy");
    let publisher = ShmPolicyPublisher::new(&run, "learner", &limits()).unwrap();
    let policy = |v: u8| -> Vec<u8> { (0..1000u32).map(|i| (i as u8).wrapping_mul(v)).collect() };
    let header = |lineage: u64, version: u64| ShmPolicyHeader {
        version,
        learner_step: 100 * version,
        lineage,
        obs_dim: OD as u32,
        act_dim: AD as u32,
    };
    publisher.publish(header(1, 1), &policy(1)).unwrap();
    publisher.publish(header(1, 2), &policy(2)).unwrap();

    let sub = ShmPolicySubscriber::new(&run, "actor-0-policy", &limits()).unwrap();
    publisher.update_connections().unwrap();
    let (h, bytes) = sub.latest().unwrap().expect("the history holds version 2");
    assert_eq!(
        h,
        ShmPolicyHeader {
            version: 2,
            learner_step: 200,
            lineage: 1,
            obs_dim: OD as u32,
            act_dim: AD as u32
        }
    );
    assert_eq!(bytes, policy(2));
    assert!(sub.latest().unwrap().is_none(), "nothing new");

    // Several versions while the actor was busy: only the newest is kept.
    for v in 3..=5u8 {
        publisher
            .publish(header(1, u64::from(v)), &policy(v))
            .unwrap();
    }
    let (h, bytes) = sub.latest().unwrap().unwrap();
    assert_eq!((h.version, h.learner_step), (5, 500));
    assert_eq!(bytes, policy(5));

    // A learner that lost its run folder starts a new lineage from version 1: its policy is
    // the newest although its version is lower.
    publisher.publish(header(1, 6), &policy(6)).unwrap();
    publisher.publish(header(2, 1), &policy(7)).unwrap();
    let (h, bytes) = sub.latest().unwrap().unwrap();
    assert_eq!((h.lineage, h.version), (2, 1));
    assert_eq!(bytes, policy(7));

    // A policy larger than the initial segment still goes through.
    let big: Vec<u8> = (0..(3usize << 20)).map(|i| (i % 251) as u8).collect();
    publisher.publish(header(2, 2), &big).unwrap();
    assert_eq!(sub.latest().unwrap().unwrap().1, big);
    assert!(matches!(
        publisher.publish(header(2, 3), &[]),
        Err(ShmError::EmptyPolicy)
    ));
}

#[test]
fn limits_are_validated() {
    let e = ShmLimits {
        max_actors: 0,
        ..ShmLimits::default()
    }
    .validate()
    .unwrap_err();
    assert!(e.to_string().contains("max_actors"), "{e}");
    let e = ShmLimits {
        transitions_buffer: 0,
        ..ShmLimits::default()
    }
    .validate()
    .unwrap_err();
    assert!(e.to_string().contains("transitions_buffer"), "{e}");
    let bad = ShmLimits {
        policy_max_bytes: 0,
        ..ShmLimits::default()
    };
    let _guard = lock();
    let e = ShmPolicyPublisher::new(&unique_run("limits"), "learner", &bad).unwrap_err();
    assert!(
        matches!(
            e,
            ShmError::Limits {
                field: "policy_max_bytes",
                ..
            }
        ),
        "{e}"
    );
}

const CHILD_RUN: &str = "ACRNAV_PROTO_TEST_CHILD_RUN";

/// Not a test: the child process of `nodes_of_a_killed_process_are_cleaned_up`, which holds a
/// publisher until it is killed (or gives up after a minute).
#[test]
#[ignore = "helper process for nodes_of_a_killed_process_are_cleaned_up"]
fn child_holding_a_publisher() {
    let run = std::env::var(CHILD_RUN).expect("only run as a child process");
    let _publisher = ShmTransitionPublisher::new(&run, 0, 4, OD, AD, &limits()).unwrap();
    println!("READY");
    std::thread::sleep(std::time::Duration::from_secs(60));
}

#[test]
fn nodes_of_a_killed_process_are_cleaned_up() {
    let _guard = lock();
    let run = unique_run("stale");
    let node = format!("acrnav/{run}/actor-0");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "shm::child_holding_a_publisher",
            "--include-ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_RUN, &run)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let ready = stdout
        .lines()
        .map_while(Result::ok)
        .any(|l| l.contains("READY"));
    assert!(ready, "child did not get ready");
    assert_eq!(live_nodes(&run).unwrap(), [node]);
    child.kill().unwrap(); // SIGKILL: no chance to clean up
    child.wait().unwrap();
    assert!(
        live_nodes(&run).unwrap().is_empty(),
        "a killed node is not alive"
    );
    assert_eq!(
        cleanup_stale(&run).unwrap(),
        CleanupReport {
            removed: 1,
            failed: 0
        }
    );
    assert_eq!(cleanup_stale(&run).unwrap(), CleanupReport::default());
    // The killed actor's slot is free again: a restarted actor 0 publishes as before.
    let sub = ShmTransitionSubscriber::new(&run, "replay-server", &limits()).unwrap();
    let mut restarted = ShmTransitionPublisher::new(&run, 0, 4, OD, AD, &limits()).unwrap();
    restarted
        .publish_transitions(&batch(0, 2).as_transitions(), &BatchInfo::default())
        .unwrap();
    let mut scratch = ShmScratch::new(OD, AD, 4);
    assert_eq!(
        receive_one(&sub, &mut scratch).unwrap().1.unwrap(),
        owned_batch(0, 2)
    );
}
