//! A learner stopped and restarted on the same run directory continues from its checkpoint:
//! same update count and policy version, then further.

use std::time::Duration;

use super::common::{Stage, eventually, get};

#[test]
fn a_restarted_learner_resumes_its_step_and_policy_version() {
    let stage = Stage::new("res", 1);
    let d = stage.path();
    let (mut replay, replay_addr) = stage.start("replay-server", &stage.replay_args(), "replay");
    let largs = stage.learner_args(&replay_addr);
    let (mut learner, learner_addr) = stage.start("learner", &largs, "learner");
    let aargs = stage.actor_args(&replay_addr, &learner_addr, 0, "grpc");
    let (mut actor, _) = stage.start("actor-worker", &aargs, "actor-0");
    eventually("10 learner updates", Duration::from_secs(240), || {
        assert!(actor.alive() && learner.alive());
        stage
            .stats(&learner_addr)
            .is_some_and(|l| get(&l, "updates_total") >= 10.0)
    });
    assert!(learner.terminate(), "learner did not stop cleanly");
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("run/learner/learner.json")).expect("learner.json"),
    )
    .expect("json");
    let (updates, version) = (
        state["updates"].as_f64().expect("updates"),
        state["policy_version"].as_f64().expect("version"),
    );
    assert!(updates >= 10.0 && version >= 1.0, "{state}");

    let (mut learner, learner_addr) = stage.start("learner", &largs, "learner2");
    let s = stage.stats(&learner_addr).expect("stats");
    assert!(
        get(&s, "updates_total") >= updates,
        "resumed at {} < {updates}",
        get(&s, "updates_total")
    );
    assert!(get(&s, "policy_version") >= version);
    eventually(
        "updates continue after the restart",
        Duration::from_secs(120),
        || {
            stage
                .stats(&learner_addr)
                .is_some_and(|l| get(&l, "updates_total") > updates)
        },
    );
    assert!(actor.terminate());
    assert!(learner.terminate());
    assert!(replay.terminate());
}
