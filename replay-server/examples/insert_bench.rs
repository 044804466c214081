//! Throughput of an in-process replay server: gRPC inserts over loopback (one `Insert`
//! stream), samples (`SampleStream`, batches of 256), iceoryx2 publish → ingest, and the time
//! of one checkpoint. Prints a Markdown table (the crate docs quote it).
//!
//! ```sh
//! cargo run -p acrnav-replay-server --example insert_bench -- [batches] [batch_size]
//! ```
//! Client and server share the process (and the machine's cores), so the figures are a lower
//! bound of what a dedicated server sustains.

use std::time::{Duration, Instant};

use acrnav_proto::v1;
use acrnav_replay_server::{ServerConfig, client};
use prost::Message;
use rand::{Rng, SeedableRng};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = std::env::args()
        .skip(1)
        .map(|a| a.parse::<usize>())
        .collect::<Result<Vec<_>, _>>()?;
    let batches = args.first().copied().unwrap_or(2000);
    let batch_size = args.get(1).copied().unwrap_or(256);
    let dir = std::env::temp_dir().join(format!("acrnav-insert-bench-{}", std::process::id()));

    let mut config = ServerConfig {
        capacity: (batches * batch_size).clamp(1, acrnav_replay::DEFAULT_CAPACITY),
        ..ServerConfig::default()
    };
    let run = format!("insert-bench-{}", std::process::id());
    config.shm.run.clone_from(&run);
    config.rate_limiter.min_size_to_sample = 1;
    config.checkpoint.dir = Some(dir.clone());
    config.checkpoint.on_exit = Some(false);
    let (od, ad) = (config.obs_dim, config.act_dim);

    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?.to_string();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(acrnav_replay_server::run(config, listener, async {
        let _ = stopped.await;
    }));
    let mut replay = client::replay_client(&addr, Duration::from_secs(10)).await?;

    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let mut floats =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let template = v1::TransitionBatch {
        obs_dim: od as u32,
        act_dim: ad as u32,
        count: batch_size as u32,
        obs: floats(batch_size * od),
        actions: floats(batch_size * ad),
        rewards: floats(batch_size),
        next_obs: floats(batch_size * od),
        terminated: vec![false; batch_size],
        truncated: vec![false; batch_size],
        actor_id: "bench".into(),
        ..v1::TransitionBatch::default()
    };
    let message_bytes = template.encoded_len();

    let start = Instant::now();
    let requests = tokio_stream::iter((0..batches as u64).map(move |seq| {
        let mut b = template.clone();
        b.seq = seq;
        b
    }));
    let mut acks = replay.insert(requests).await?.into_inner();
    let mut acked = 0;
    while acks.message().await?.is_some() {
        acked += 1;
    }
    let insert_s = start.elapsed().as_secs_f64();
    assert_eq!(acked, batches);
    let transitions = (batches * batch_size) as f64;

    let sample_batches = 500u64;
    let start = Instant::now();
    let mut stream = replay
        .sample_stream(v1::SampleStreamRequest {
            batch_size: 256,
            prefetch: 8,
            max_batches: sample_batches,
        })
        .await?
        .into_inner();
    while stream.message().await?.is_some() {}
    let sample_s = start.elapsed().as_secs_f64();

    // Shared memory: an actor publishes, the server's ingest thread inserts; the publisher
    // keeps at most 8 batches ahead of what the server has stored (no drops).
    let limits = acrnav_proto::shm::ShmLimits::default();
    let mut actor =
        acrnav_proto::shm::ShmTransitionPublisher::new(&run, 0, batch_size, od, ad, &limits)?;
    let shm_template = v1::TransitionBatch {
        obs: floats(batch_size * od),
        actions: floats(batch_size * ad),
        rewards: floats(batch_size),
        next_obs: floats(batch_size * od),
        terminated: vec![false; batch_size],
        truncated: vec![false; batch_size],
        ..v1::TransitionBatch::default()
    };
    let before = replay
        .info(v1::ReplayInfoRequest {})
        .await?
        .into_inner()
        .total_inserted;
    let start = Instant::now();
    let stored = |r: &mut acrnav_proto::v1::replay_client::ReplayClient<_>| {
        let mut r = r.clone();
        async move {
            r.info(v1::ReplayInfoRequest {})
                .await
                .map(|i| i.into_inner().total_inserted - before)
        }
    };
    for i in 0..batches {
        actor.publish_transitions(
            &shm_template.as_transitions(),
            &acrnav_proto::shm::BatchInfo::default(),
        )?;
        while ((i + 1) * batch_size) as u64 > stored(&mut replay).await? + 8 * batch_size as u64 {
            tokio::task::yield_now().await;
        }
    }
    while stored(&mut replay).await? < (batches * batch_size) as u64 {
        tokio::task::yield_now().await;
    }
    let shm_s = start.elapsed().as_secs_f64();
    drop(actor);

    let cp = replay
        .checkpoint(v1::CheckpointRequest {})
        .await?
        .into_inner();
    let info = replay.info(v1::ReplayInfoRequest {}).await?.into_inner();

    println!("| measure | value |");
    println!("|---|---|");
    println!(
        "| bytes per stored transition (obs {od}, act {ad}) | {} |",
        info.bytes_per_transition
    );
    println!("| insert batch | {batch_size} transitions, {message_bytes} bytes on the wire |");
    println!(
        "| gRPC insert, one stream | {:.0} transitions/s ({:.0} MB/s of messages) |",
        transitions / insert_s,
        (batches * message_bytes) as f64 / insert_s / 1e6
    );
    println!(
        "| gRPC SampleStream, batches of 256, prefetch 8 | {:.0} batches/s ({:.0} transitions/s) |",
        sample_batches as f64 / sample_s,
        (sample_batches * 256) as f64 / sample_s
    );
    println!(
        "| iceoryx2 publish → ingest, batches of {batch_size} | {:.0} transitions/s |",
        transitions / shm_s
    );
    println!(
        "| checkpoint of {} transitions | {:.3} s, {} bytes |",
        cp.transitions, cp.seconds, cp.bytes
    );

    let _ = stop.send(());
    server.await??;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
