//! Bounded memory under a flood of inserts: the real `replay-server` binary with a small
//! buffer, several clients streaming batches as fast as the server takes them. The resident
//! memory of the server (VmRSS from `/proc/<pid>/status`, sampled during the flood) must stop
//! growing once the buffer is full: gRPC flow control and the bounded ack channel push back on
//! the clients instead of letting requests pile up in the server. The flood is a fixed number
//! of batches, not a duration, and nothing here is timed.

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use acrnav_proto::v1;
use acrnav_replay_server::client;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::common::{Guard, counter, gauge, wait_for_file};

const BIN: &str = env!("CARGO_BIN_EXE_replay-server");
const CAPACITY: usize = 20_000;
const OBS_DIM: usize = 44;
const ACT_DIM: usize = 2;
const CLIENTS: u64 = 4;
const BATCHES_PER_CLIENT: u64 = 2_000;
const BATCH: usize = 256;
/// Allowed growth of the server's resident memory from the end of the first quarter of the
/// flood to its end (the buffer itself, 20 000 × 366 bytes = 7.3 MB, is full long before).
const GROWTH_LIMIT_KIB: u64 = 64 * 1024;

/// VmRSS of `pid` in KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn flood_batch(client: u64) -> v1::TransitionBatch {
    let n = BATCH;
    let f = |i: usize| (i % 997) as f32 / 997.0;
    v1::TransitionBatch {
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        count: n as u32,
        obs: (0..n * OBS_DIM).map(f).collect(),
        actions: (0..n * ACT_DIM).map(f).collect(),
        rewards: (0..n).map(f).collect(),
        next_obs: (0..n * OBS_DIM).map(|i| f(i + 1)).collect(),
        terminated: (0..n).map(|i| i % 50 == 49).collect(),
        truncated: vec![false; n],
        actor_id: format!("flood-{client}"),
        policy_version: 1,
        seq: 0,
        episodes: Vec::new(),
    }
}

/// One client: streams its batches (made lazily, as the stream is polled) and counts the
/// acknowledged transitions.
async fn flood(addr: String, client_index: u64, acked_batches: Arc<AtomicU64>) -> u64 {
    let mut replay = client::replay_client(&addr, Duration::from_secs(20))
        .await
        .unwrap();
    let base = flood_batch(client_index);
    let batches = tokio_stream::iter((0..BATCHES_PER_CLIENT).map(move |seq| {
        let mut b = base.clone();
        b.seq = seq;
        b
    }));
    let mut acks = replay.insert(batches).await.unwrap().into_inner();
    let mut accepted = 0;
    let mut next_seq = 0;
    while let Some(ack) = acks.message().await.unwrap() {
        assert_eq!(ack.seq, next_seq, "acks come in order");
        assert!(ack.size <= CAPACITY as u64);
        next_seq += 1;
        accepted += u64::from(ack.accepted);
        acked_batches.fetch_add(1, Ordering::Relaxed);
    }
    assert_eq!(next_seq, BATCHES_PER_CLIENT, "every batch acknowledged");
    accepted
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn memory_stays_bounded_under_a_flood_of_inserts() {
    let dir = tempfile::tempdir().unwrap();
    let addr_file = dir.path().join("addr");
    let child = Command::new(BIN)
        .args(["--listen", "127.0.0.1:0", "--no-shm"])
        .args(["--obs-dim", &OBS_DIM.to_string()])
        .args(["--act-dim", &ACT_DIM.to_string()])
        .args(["--capacity", &CAPACITY.to_string()])
        .arg("--addr-file")
        .arg(&addr_file)
        .env("RUST_LOG", "warn")
        // A token in the test's environment would make the server require it.
        .env_remove(acrnav_ops::security::TOKEN_ENV)
        .env_remove(acrnav_ops::security::TOKEN_FILE_ENV)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = Guard(child);
    let pid = child.0.id();
    let addr = wait_for_file(&addr_file, &mut child.0);
    let rss_idle = rss_kib(pid).expect("VmRSS of the server");

    // Sample the server's RSS with the number of batches acknowledged so far.
    let acked = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (acked, stop) = (Arc::clone(&acked), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                let at = acked.load(Ordering::Relaxed);
                if let Some(rss) = rss_kib(pid) {
                    samples.push((at, rss));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            samples
        })
    };

    let clients: Vec<_> = (0..CLIENTS)
        .map(|i| tokio::spawn(flood(addr.clone(), i, Arc::clone(&acked))))
        .collect();
    let mut accepted = 0;
    for c in clients {
        accepted += c.await.unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    let mut samples = sampler.join().unwrap();
    samples.push((acked.load(Ordering::Relaxed), rss_kib(pid).unwrap()));

    let total_batches = CLIENTS * BATCHES_PER_CLIENT;
    assert_eq!(accepted, total_batches * BATCH as u64);
    let quarter = total_batches / 4;
    let after_quarter: Vec<u64> = samples
        .iter()
        .filter(|&&(at, _)| at >= quarter)
        .map(|&(_, rss)| rss)
        .collect();
    assert!(
        after_quarter.len() >= 2,
        "too few RSS samples after the first quarter: {samples:?}"
    );
    let at_quarter = after_quarter[0];
    let peak = *after_quarter.iter().max().unwrap();
    let end = *after_quarter.last().unwrap();
    eprintln!(
        "replay-server VmRSS: idle {rss_idle} KiB, after {quarter} of {total_batches} batches \
         {at_quarter} KiB, peak after that {peak} KiB, end {end} KiB ({} samples after the \
         quarter)",
        after_quarter.len()
    );
    assert!(
        peak - at_quarter < GROWTH_LIMIT_KIB,
        "the server grew by {} KiB after the first quarter of the flood (from {at_quarter} to \
         {peak} KiB)",
        peak - at_quarter
    );

    let mut monitor = client::monitor_client(&addr, Duration::from_secs(20))
        .await
        .unwrap();
    let stats = monitor
        .get_stats(v1::StatsRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(gauge(&stats, "buffer_size"), CAPACITY as f64);
    assert_eq!(counter(&stats, "inserted_total"), accepted as f64);
    assert_eq!(counter(&stats, "rejected_batches_total"), 0.0);
    drop(monitor);

    kill(Pid::from_raw(pid as i32), Signal::SIGTERM).unwrap();
    let give_up = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < give_up,
            "the server did not exit after SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "exit status {status:?}");
}
