//! Faults survived: SIGKILL of an actor, of the learner (with its run folder kept, and lost)
//! and of the replay-server mid-run, a full disk under the replay checkpoint, and corrupt
//! checkpoints. Each test states (and
//! prints) what was lost.

use std::path::Path;
use std::time::Duration;

use acrnav_proto::lineage::LINEAGE_LABEL;
use acrnav_proto::v1::replay_client::ReplayClient;
use acrnav_proto::v1::{CheckpointRequest, TransitionBatch};

use super::common::{Proc, Stage, eventually, get, stats, with};

const LIMIT: Duration = Duration::from_secs(240);

/// An actor killed with SIGKILL: the learner keeps updating on the other actor's data; the
/// actor restarted with the same index rejoins and receives the current policy. Lost: the
/// killed actor's unsent transitions (at most one batch per environment step window) and its
/// partial episodes.
#[test]
fn a_killed_actor_is_survived_and_a_restarted_one_rejoins() {
    let stage = Stage::new("fka", 2);
    let (mut replay, replay_addr) = stage.start("replay-server", &stage.replay_args(), "replay");
    let (mut learner, learner_addr) =
        stage.start("learner", &stage.learner_args(&replay_addr), "learner");
    let spawn_actor = |i: usize, transport: &str, log: &str| {
        let args = stage.actor_args(&replay_addr, &learner_addr, i, transport);
        stage.start("actor-worker", &args, log)
    };
    let (mut a0, a0_addr) = spawn_actor(0, "shm", "actor-0");
    let (mut a1, _) = spawn_actor(1, "grpc", "actor-1");
    eventually("20 learner updates", LIMIT, || {
        assert!(learner.alive() && a0.alive() && a1.alive());
        stage
            .stats(&learner_addr)
            .is_some_and(|l| get(&l, "updates_total") >= 20.0)
    });
    let before = stage.stats(&a0_addr).expect("actor-0 stats");
    a0.kill();
    let at_kill = get(
        &stage.stats(&learner_addr).expect("learner"),
        "updates_total",
    );
    let replay_at_kill = get(
        &stage.stats(&replay_addr).expect("replay"),
        "inserted_total",
    );
    eventually(
        "the learner and actor-1 keep going without actor-0",
        LIMIT,
        || {
            assert!(learner.alive() && a1.alive() && replay.alive());
            let l = stage.stats(&learner_addr).expect("learner");
            let r = stage.stats(&replay_addr).expect("replay");
            get(&l, "updates_total") >= at_kill + 20.0
                && get(&r, "inserted_total") > replay_at_kill + 100.0
        },
    );
    let (mut a0, a0_addr) = spawn_actor(0, "shm", "actor-0-restarted");
    let version_at_restart = get(
        &stage.stats(&learner_addr).expect("learner"),
        "policy_version",
    );
    eventually(
        "the restarted actor gets the current policy and sends again",
        LIMIT,
        || {
            assert!(a0.alive(), "restarted actor-0 died");
            let a = stage.stats(&a0_addr);
            a.is_some_and(|a| {
                get(&a, "policy_version") >= version_at_restart
                    && get(&a, "transitions_acked_total") > 0.0
            })
        },
    );
    eprintln!(
        "lost with actor-0: its transitions not yet published at the kill (it had sent {} of {} env steps)",
        get(&before, "transitions_sent_total"),
        get(&before, "env_steps_total"),
    );
    assert!(a1.terminate() && a0.terminate());
    assert!(learner.terminate() && replay.terminate());
}

/// The learner killed with SIGKILL: the restarted learner resumes from its last checkpoint
/// on the same address with the same update count and optimiser step counts, republishes the
/// checkpoint's weights under a version above every one the killed learner published (versions
/// are never reused), and goes on; the actor swaps them in and follows.
/// Lost: the updates since the last checkpoint (`--checkpoint-every-s`).
#[test]
fn a_killed_learner_resumes_from_its_checkpoint() {
    let stage = Stage::new("fkl", 1);
    let d = stage.path();
    let (mut replay, replay_addr) = stage.start("replay-server", &stage.replay_args(), "replay");
    let largs = with(
        stage.learner_args(&replay_addr),
        "--checkpoint-every-s",
        "0.5",
    );
    let (mut learner, learner_addr) = stage.start("learner", &largs, "learner");
    let aargs = stage.actor_args(&replay_addr, &learner_addr, 0, "grpc");
    let (mut actor, actor_addr) = stage.start("actor-worker", &aargs, "actor-0");
    eventually("2 learner checkpoints after 20 updates", LIMIT, || {
        assert!(learner.alive() && actor.alive());
        stage.stats(&learner_addr).is_some_and(|l| {
            get(&l, "updates_total") >= 20.0 && get(&l, "checkpoints_total") >= 2.0
        })
    });
    let updates_before_kill = stage
        .stats(&learner_addr)
        .map_or(0.0, |l| get(&l, "updates_total"));
    learner.kill();
    // Past this point only the restarted learner can move the actor's policy on (give a policy
    // that was on its way a moment to arrive).
    std::thread::sleep(Duration::from_millis(500));
    let actor_version_at_kill = get(&stage.stats(&actor_addr).expect("actor"), "policy_version");
    // The kill may land inside a checkpoint's swap: read the set a restart would use (the newest
    // complete one, `learner/` or `learner.old/`), as the learner does.
    let ck = acrnav_learner::fsio::CheckpointDir::new(d.join("run/learner"), "learner.json")
        .newest()
        .expect("a readable checkpoint")
        .expect("a complete checkpoint after 2 of them");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ck.join("learner.json")).expect("json"))
            .expect("learner.json");
    let agent: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ck.join("agent.json")).expect("json"))
            .expect("agent.json");
    let updates = state["updates"].as_f64().expect("updates");
    let version = state["policy_version"].as_f64().expect("version");
    assert_eq!(
        agent["updates"].as_f64(),
        Some(updates),
        "agent.json and learner.json are from different checkpoints"
    );

    // On the address the actor knows (a Service's, in a cluster).
    let largs = with(largs, "--listen", &learner_addr);
    let (mut learner, addr) = stage.start("learner", &largs, "learner-restarted");
    assert_eq!(addr, learner_addr);
    let s = stage.stats(&learner_addr).expect("stats");
    assert_eq!(get(&s, "resumed_updates"), updates);
    assert_eq!(get(&s, "resumed_policy_version"), version);
    assert_eq!(
        Some(get(&s, "resumed_critic_opt_steps")),
        agent["critic_steps"].as_f64()
    );
    assert_eq!(
        Some(get(&s, "resumed_actor_opt_steps")),
        agent["actor_steps"].as_f64()
    );
    assert!(get(&s, "updates_total") >= updates);
    // The killed learner published past its checkpoint (every 5 updates, checkpoints every
    // 0.5 s), and the actor may hold such a version: counting on from the checkpoint's version
    // would give new weights numbers the actor already holds, so it would keep the dead
    // learner's policy. The reservation (`policy-versions.json`) puts the resumed weights above.
    let republished = get(&s, "policy_version");
    assert!(
        republished > version && republished > actor_version_at_kill,
        "resumed weights republished as version {republished}: the checkpoint's is {version}, the actor holds {actor_version_at_kill}"
    );
    eventually(
        "the restarted learner trains on and the actor follows",
        LIMIT,
        || {
            assert!(learner.alive() && actor.alive());
            let l = stage.stats(&learner_addr).expect("learner");
            let a = stage.stats(&actor_addr).expect("actor");
            get(&l, "updates_total") >= updates + 10.0 && get(&a, "policy_version") >= republished
        },
    );
    eprintln!(
        "learner killed at update >= {updates_before_kill}: resumed at update {updates}, checkpoint version {version}, republished as {republished} (the actor held {actor_version_at_kill}); lost about {} updates (those after the checkpoint)",
        updates_before_kill - updates
    );
    assert!(actor.terminate() && learner.terminate() && replay.terminate());
}

/// The learner killed with SIGKILL and its run folder lost with it (a deleted volume): the
/// restarted learner starts afresh under a new lineage and counts versions from 1 again, below
/// the ones the actors hold; both actors (shared memory and gRPC) swap its policies in at once
/// and go on collecting. Lost: the learner's weights and optimiser state (replay data is kept).
#[test]
fn a_learner_that_lost_its_run_folder_starts_a_new_lineage_that_the_actors_follow() {
    let stage = Stage::new("fkf", 2);
    let d = stage.path();
    // A run folder of a long run: a million versions published (a file from before lineages,
    // so the learner draws its lineage at start).
    const LONG_RUN: f64 = 1_000_000.0;
    std::fs::create_dir_all(d.join("run")).expect("run dir");
    std::fs::write(
        d.join("run/policy-versions.json"),
        "{\"reserved\": 1000000}",
    )
    .expect("reservation");
    let (mut replay, replay_addr) = stage.start("replay-server", &stage.replay_args(), "replay");
    let largs = stage.learner_args(&replay_addr);
    let (mut learner, learner_addr) = stage.start("learner", &largs, "learner");
    let spawn_actor = |i: usize, transport: &str, log: &str| {
        let args = stage.actor_args(&replay_addr, &learner_addr, i, transport);
        stage.start("actor-worker", &args, log)
    };
    let (mut a0, a0_addr) = spawn_actor(0, "shm", "actor-0");
    let (mut a1, a1_addr) = spawn_actor(1, "grpc", "actor-1");
    let actors = [a0_addr.as_str(), a1_addr.as_str()];
    let lineage_of = |addr: &str| {
        stage
            .stats(addr)
            .map(|s| s.labels.get(LINEAGE_LABEL).cloned().unwrap_or_default())
    };
    let first = lineage_of(&learner_addr).expect("learner");
    eventually("both actors hold the long run's policies", LIMIT, || {
        assert!(learner.alive() && a0.alive() && a1.alive());
        actors.iter().all(|a| {
            stage
                .stats(a)
                .is_some_and(|s| get(&s, "policy_version") > LONG_RUN)
                && lineage_of(a).as_ref() == Some(&first)
        })
    });
    learner.kill();
    std::fs::remove_dir_all(d.join("run")).expect("the run folder lost");
    // As `acrnav run` does before a restart: the dead learner's iceoryx2 node goes.
    let _ = acrnav_proto::shm::cleanup_stale(&stage.run);
    let acked_at_kill: Vec<f64> = actors
        .iter()
        .map(|a| get(&stage.stats(a).expect("actor"), "transitions_acked_total"))
        .collect();

    let largs = with(largs, "--listen", &learner_addr);
    let (mut learner, addr) = stage.start("learner", &largs, "learner-restarted");
    assert_eq!(addr, learner_addr);
    let second = lineage_of(&learner_addr).expect("learner");
    assert_ne!(
        second, first,
        "a learner without its run folder keeps the lineage"
    );
    // Compared by version alone, the new learner's policies (from 1) are older than the ones
    // the actors hold, and they would keep the lost learner's weights for a million publishes.
    eventually(
        "both actors swap in the new lineage's policies and collect on",
        LIMIT,
        || {
            assert!(learner.alive() && a0.alive() && a1.alive());
            let l = stage.stats(&learner_addr).expect("learner");
            actors.iter().zip(&acked_at_kill).all(|(a, &acked)| {
                stage.stats(a).is_some_and(|s| {
                    get(&s, "policy_version") < LONG_RUN
                        && get(&s, "transitions_acked_total") > acked + 100.0
                }) && lineage_of(a).as_ref() == Some(&second)
            }) && get(&l, "updates_total") >= 20.0
        },
    );
    let versions: Vec<f64> = actors
        .iter()
        .map(|a| get(&stage.stats(a).expect("actor"), "policy_version"))
        .collect();
    eprintln!(
        "learner killed and its run folder lost: lineage {first} (versions above {LONG_RUN}) replaced by {second}; the actors hold versions {versions:?} of it and collect on"
    );
    assert!(a0.terminate() && a1.terminate());
    assert!(learner.terminate() && replay.terminate());
}

/// The replay-server killed with SIGKILL and restarted on the same address: it restores its
/// last checkpoint; actors and learner reconnect by themselves (backoff, deadlines) and go on.
/// Lost: the transitions inserted after the last checkpoint (`--checkpoint-every-s`).
#[test]
fn a_killed_replay_server_restores_its_checkpoint_and_clients_reconnect() {
    let stage = Stage::new("fkr", 1);
    let rargs = with(stage.replay_args(), "--checkpoint-every-s", "0.5");
    let (mut replay, replay_addr) = stage.start("replay-server", &rargs, "replay");
    let (mut learner, learner_addr) =
        stage.start("learner", &stage.learner_args(&replay_addr), "learner");
    let aargs = stage.actor_args(&replay_addr, &learner_addr, 0, "grpc");
    let (mut actor, _) = stage.start("actor-worker", &aargs, "actor-0");
    let mut checkpointed = 0.0;
    eventually("a replay checkpoint and 10 updates", LIMIT, || {
        assert!(learner.alive() && actor.alive() && replay.alive());
        let r = stage.stats(&replay_addr).expect("replay");
        let l = stage.stats(&learner_addr).expect("learner");
        checkpointed = r
            .gauges
            .get("last_checkpoint_transitions")
            .copied()
            .unwrap_or(0.0);
        checkpointed >= 400.0 && get(&l, "updates_total") >= 10.0
    });
    let before = stage.stats(&replay_addr).expect("replay");
    replay.kill();
    let size_at_kill = get(&before, "buffer_size");
    let updates_at_kill = get(
        &stage.stats(&learner_addr).expect("learner"),
        "updates_total",
    );
    // Down for a while: clients must keep retrying, not hang or exit.
    std::thread::sleep(Duration::from_secs(2));
    assert!(learner.alive() && actor.alive());
    let rargs = with(rargs, "--listen", &replay_addr);
    let (mut replay, addr) = stage.start("replay-server", &rargs, "replay-restarted");
    assert_eq!(addr, replay_addr);
    let r = stage.stats(&replay_addr).expect("replay stats");
    let restored = get(&r, "restored_transitions");
    assert!(
        restored >= checkpointed && restored <= size_at_kill,
        "restored {restored}, last checkpoint seen {checkpointed}, size at kill {size_at_kill}"
    );
    eventually(
        "the actor inserts and the learner samples again",
        LIMIT,
        || {
            assert!(learner.alive() && actor.alive() && replay.alive());
            let r = stage.stats(&replay_addr).expect("replay");
            let l = stage.stats(&learner_addr).expect("learner");
            get(&r, "inserted_grpc_total") > 0.0
                && get(&r, "sampled_total") > 0.0
                && get(&l, "updates_total") > updates_at_kill + 5.0
        },
    );
    eprintln!(
        "replay-server killed: {size_at_kill} transitions held, {restored} restored; lost {}",
        size_at_kill - restored
    );
    assert!(actor.terminate() && learner.terminate() && replay.terminate());
}

fn batch(n: u32, seq: u64) -> TransitionBatch {
    let obs = 44;
    TransitionBatch {
        obs_dim: obs,
        act_dim: 2,
        count: n,
        obs: vec![0.5; (n * obs) as usize],
        actions: vec![0.1; (n * 2) as usize],
        rewards: vec![1.0; n as usize],
        next_obs: vec![0.25; (n * obs) as usize],
        terminated: vec![false; n as usize],
        truncated: vec![false; n as usize],
        actor_id: "disk-test".into(),
        policy_version: 0,
        seq,
        episodes: Vec::new(),
    }
}

async fn insert(c: &mut ReplayClient<acrnav_ops::AuthChannel>, batches: u32, first_seq: u64) {
    let msgs: Vec<_> = (0..batches)
        .map(|i| batch(250, first_seq + u64::from(i)))
        .collect();
    let mut acks = c
        .insert(tokio_stream::iter(msgs))
        .await
        .expect("insert")
        .into_inner();
    let mut n = 0;
    while let Some(_ack) = acks.message().await.expect("ack") {
        n += 1;
    }
    assert_eq!(n, batches);
}

/// Root only: mounts a tmpfs of `size` at `dir`; unmounted on drop.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).expect("mount point");
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Self(dir.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// A full disk under the replay checkpoint: the checkpoint call fails with a clear error
/// (ENOSPC named), the previous checkpoint stays byte for byte, no temporary file is left,
/// the server keeps serving. Then a corrupted checkpoint: the server refuses to start, naming
/// the file and the problem, and leaves the file as it was. A corrupt learner checkpoint
/// likewise stops the learner with the file named. Lost: nothing already checkpointed.
#[test]
fn a_full_disk_and_corrupt_checkpoints_are_refused_keeping_the_previous() {
    let stage = Stage::new("fkd", 1);
    let d = stage.path();
    let ck = d.join("ckdisk");
    // 1 MiB: room for one checkpoint of 500 transitions (~183 KB) and not for 4000 (~1.5 MB).
    let Some(_tmpfs) = Tmpfs::mount(&ck, "1m") else {
        panic!("mounting a tmpfs needs root (CI runs as root); run this test as root");
    };
    let args = with(
        with(
            stage.replay_args(),
            "--checkpoint-dir",
            &ck.display().to_string(),
        ),
        "--checkpoint-on-exit",
        "false",
    );
    let (mut replay, addr) = stage.start("replay-server", &args, "replay");
    stage.rt.block_on(async {
        let mut c = acrnav_ops::connect::Connector::insecure()
            .max_wait(Duration::from_secs(20))
            .replay(&addr)
            .await
            .expect("connect");
        insert(&mut c, 2, 0).await;
        let first = c
            .checkpoint(CheckpointRequest {})
            .await
            .expect("first checkpoint fits")
            .into_inner();
        assert_eq!(first.transitions, 500);
        let file = ck.join("replay.bin");
        let good = std::fs::read(&file).expect("checkpoint file");
        insert(&mut c, 14, 2).await;
        let err = c
            .checkpoint(CheckpointRequest {})
            .await
            .expect_err("the disk is full");
        assert!(
            err.message().contains("No space left") || err.message().contains("space"),
            "the error does not say the disk is full: {err:?}"
        );
        assert_eq!(
            std::fs::read(&file).expect("previous checkpoint"),
            good,
            "the previous checkpoint changed"
        );
        let leftovers: Vec<_> = std::fs::read_dir(&ck)
            .expect("dir")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(leftovers, vec![std::ffi::OsString::from("replay.bin")]);
        let s = stats(&addr).await.expect("still serving");
        assert_eq!(get(&s, "checkpoint_failures_total"), 1.0);
        assert_eq!(get(&s, "buffer_size"), 4000.0);
    });
    assert!(replay.terminate());

    // Corrupt one byte in the middle of the (good) checkpoint, on a normal disk.
    let ck2 = d.join("ckcorrupt");
    std::fs::create_dir_all(&ck2).expect("dir");
    let mut bytes = std::fs::read(ck.join("replay.bin")).expect("good checkpoint");
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5A;
    std::fs::write(ck2.join("replay.bin"), &bytes).expect("write corrupt");
    let args = with(args, "--checkpoint-dir", &ck2.display().to_string());
    let mut bad = Proc::spawn("replay-server", &args, d, "replay-corrupt");
    let status = bad.wait_exit(Duration::from_secs(120));
    assert!(
        !status.success(),
        "a corrupt checkpoint must stop the server"
    );
    let log = std::fs::read_to_string(&bad.log).expect("log");
    assert!(
        log.contains("replay.bin") && (log.contains("CRC") || log.contains("corrupt")),
        "the error does not name the file and the problem:\n{log}"
    );
    assert_eq!(
        std::fs::read(ck2.join("replay.bin")).expect("file"),
        bytes,
        "the corrupt file was touched"
    );

    // A corrupt learner checkpoint: the learner refuses to start and names the file.
    let lck = d.join("run/learner");
    std::fs::create_dir_all(&lck).expect("dir");
    std::fs::write(
        lck.join("learner.json"),
        r#"{"policy_version":3,"updates":30,"batches":30}"#,
    )
    .expect("learner.json");
    std::fs::write(lck.join("agent.json"), "{ not json").expect("agent.json");
    let mut l = Proc::spawn(
        "learner",
        &stage.learner_args("127.0.0.1:1"),
        d,
        "learner-corrupt",
    );
    let status = l.wait_exit(Duration::from_secs(120));
    assert!(!status.success());
    let log = std::fs::read_to_string(&l.log).expect("log");
    assert!(
        log.contains("agent.json"),
        "the learner's error does not name the file:\n{log}"
    );
    assert_eq!(
        std::fs::read_to_string(lck.join("agent.json")).expect("kept"),
        "{ not json"
    );
}
