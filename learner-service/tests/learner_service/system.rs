//! Replay-server, learner and three actor-workers (two over shared memory, one over gRPC) as
//! real processes: transitions from both transports arrive with the right shapes and values,
//! counts add up, the learner's step advances, every actor receives at least two policy
//! versions, health reports SERVING, and every process stops cleanly on SIGTERM.

use std::time::Duration;

use acrnav_ops::connect::Connector;
use acrnav_proto::v1::SampleRequest;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;

use super::common::{Proc, Stage, eventually, get};

const ACTORS: usize = 3;

async fn serving(addr: &str) -> bool {
    let Ok(mut c) = Connector::insecure()
        .max_wait(Duration::ZERO)
        .health(addr)
        .await
    else {
        return false;
    };
    c.check(HealthCheckRequest {
        service: String::new(),
    })
    .await
    .is_ok_and(|r| r.into_inner().status == ServingStatus::Serving as i32)
}

#[test]
fn two_shm_actors_and_one_grpc_actor_train_a_learner() {
    system_run("sys", "", 44);
}

/// The stacked observation (two LiDAR history deltas and the constant goal normalisation) flows
/// through both transports, the replay buffer, the learner and the policy file without any code
/// knowing its shape: 40 * 3 + 4 = 124 floats.
#[test]
fn stacked_observation_flows_through_both_transports() {
    system_run(
        "stk",
        "[env.observation]\ngoal_norm = \"constant\"\nhistory = 2\nhistory_stride = 3\n",
        124,
    );
}

fn system_run(tag: &str, extra: &str, obs_dim: usize) {
    let stage = Stage::with_config(tag, ACTORS, extra, obs_dim);
    let (d, rt) = (stage.path(), &stage.rt);
    let (mut replay, replay_addr) = stage.start("replay-server", &stage.replay_args(), "replay");
    let (mut learner, learner_addr) =
        stage.start("learner", &stage.learner_args(&replay_addr), "learner");
    let (mut actors, actor_addrs): (Vec<Proc>, Vec<String>) = (0..ACTORS)
        .map(|i| {
            let transport = if i < 2 { "shm" } else { "grpc" };
            let args = stage.actor_args(&replay_addr, &learner_addr, i, transport);
            stage.start("actor-worker", &args, &format!("actor-{i}"))
        })
        .unzip();

    assert!(
        rt.block_on(serving(&replay_addr)),
        "replay-server health is not SERVING"
    );
    assert!(
        rt.block_on(serving(&learner_addr)),
        "learner health is not SERVING"
    );
    assert!(
        rt.block_on(serving(&actor_addrs[0])),
        "actor health is not SERVING"
    );

    eventually(
        "transitions over both transports, 20 learner updates, 2 policy versions at every actor",
        Duration::from_secs(240),
        || {
            for a in &mut actors {
                assert!(a.alive(), "{} died; see {}.log", a.name, a.name);
            }
            assert!(learner.alive(), "the learner died");
            let Some(r) = stage.stats(&replay_addr) else {
                return false;
            };
            let Some(l) = stage.stats(&learner_addr) else {
                return false;
            };
            let versions: Vec<f64> = actor_addrs
                .iter()
                .map(|a| {
                    stage
                        .stats(a)
                        .map_or(0.0, |s| get(&s, "policy_updates_total"))
                })
                .collect();
            get(&r, "inserted_shm_total") > 0.0
                && get(&r, "inserted_grpc_total") > 0.0
                && get(&l, "updates_total") >= 20.0
                && versions.iter().all(|v| *v >= 2.0)
        },
    );

    // Shapes and values of what arrived.
    let batch = rt.block_on(async {
        let mut c = Connector::insecure()
            .max_wait(Duration::from_secs(20))
            .replay(&replay_addr)
            .await
            .expect("connect");
        c.sample(SampleRequest { batch_size: 64 })
            .await
            .expect("sample")
            .into_inner()
    });
    assert_eq!(
        (batch.obs_dim as usize, batch.act_dim, batch.count),
        (obs_dim, 2, 64)
    );
    assert_eq!(batch.obs.len(), 64 * obs_dim);
    assert_eq!(batch.next_obs.len(), 64 * obs_dim);
    assert_eq!(batch.actions.len(), 64 * 2);
    assert!(
        batch
            .obs
            .iter()
            .chain(&batch.next_obs)
            .all(|v| v.is_finite() && (-1.0..=1.0).contains(v)),
        "observations outside the normalised range"
    );
    assert!(
        batch.actions.iter().all(|a| (-1.0..=1.0).contains(a)),
        "actions outside [-1, 1]"
    );
    assert!(
        batch
            .terminated
            .iter()
            .chain(&batch.truncated)
            .all(|f| *f == 0.0 || *f == 1.0)
    );
    // The LiDAR sectors (first 40 floats) are ranges / 3.5: never all zero.
    assert!(
        batch
            .obs
            .chunks(obs_dim)
            .all(|o| o[..40].iter().any(|v| *v > 0.0))
    );

    // Learner step advances.
    let step1 = get(
        &stage.stats(&learner_addr).expect("learner stats"),
        "updates_total",
    );
    eventually("the learner step advances", Duration::from_secs(60), || {
        stage
            .stats(&learner_addr)
            .is_some_and(|l| get(&l, "updates_total") > step1)
    });

    // Stop the actors: then every transition they had acknowledged is in the server.
    let mut acked = 0.0;
    for (i, a) in actors.iter_mut().enumerate() {
        let s = stage.stats(&actor_addrs[i]).expect("actor stats");
        assert!(get(&s, "env_steps_total") > 0.0);
        assert!(a.terminate(), "{} did not exit cleanly on SIGTERM", a.name);
    }
    // Their final counts are in their logs' last line; the server's per-actor view must match
    // what the actors sent, and the totals must add up across transports.
    let r = stage.stats(&replay_addr).expect("replay stats");
    let total = get(&r, "inserted_total");
    assert_eq!(
        total,
        get(&r, "inserted_shm_total") + get(&r, "inserted_grpc_total"),
        "shm + gRPC inserts do not add up to the total"
    );
    for a in &r.actors {
        acked += a.transitions as f64;
    }
    assert_eq!(
        acked, total,
        "the per-actor counts do not add up to the total: {:?}",
        r.actors
    );
    assert_eq!(
        r.actors.len(),
        ACTORS,
        "the server saw {} actors",
        r.actors.len()
    );
    assert_eq!(get(&r, "rejected_batches_total"), 0.0);

    assert!(learner.terminate(), "the learner did not exit cleanly");
    assert!(
        d.join("run/learner/agent.json").exists(),
        "no learner checkpoint at exit"
    );
    assert!(
        d.join("run/policy.safetensors").exists(),
        "no policy at exit"
    );
    // The policy file carries the simulator settings it was trained with.
    let policy =
        acrnav_learner::PolicyNet::load(&d.join("run/policy.safetensors")).expect("policy");
    assert_eq!(policy.layout().obs_dim(), obs_dim);
    let env = policy
        .env_config()
        .expect("the policy carries its env config");
    assert_eq!(env.observation.obs_dim(env.lidar.sectors), obs_dim);
    assert!(replay.terminate(), "the replay-server did not exit cleanly");
    let cleanup = acrnav_proto::shm::cleanup_stale(&stage.run).expect("iceoryx2 node listing");
    assert_eq!(cleanup.removed, 0, "stale iceoryx2 nodes were left behind");
}
