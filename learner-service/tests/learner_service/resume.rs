//! A learner stopped and restarted on the same run directory continues from its checkpoint:
//! same update count and policy version, then further.

use std::time::Duration;

use super::common::{
    Proc, actor_args, eventually, get, learner_args, replay_args, rt, run_name, stats, wait_addr,
    write_config,
};

#[test]
fn a_restarted_learner_resumes_its_step_and_policy_version() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let run = run_name("res");
    let cfg = write_config(d, 1);
    let rt = rt();
    let mut replay = Proc::spawn("replay-server", &replay_args(d, &run, 1), d, "replay");
    let replay_addr = wait_addr(&d.join("replay.addr"), &mut replay);
    let mut learner = Proc::spawn(
        "learner",
        &learner_args(d, &cfg, &run, &replay_addr, 1),
        d,
        "learner",
    );
    let learner_addr = wait_addr(&d.join("learner.addr"), &mut learner);
    let mut actor = Proc::spawn(
        "actor-worker",
        &actor_args(d, &cfg, &run, &replay_addr, &learner_addr, 0, "grpc", 1),
        d,
        "actor-0",
    );
    eventually("10 learner updates", Duration::from_secs(240), || {
        assert!(actor.alive() && learner.alive());
        rt.block_on(stats(&learner_addr))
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

    std::fs::remove_file(d.join("learner.addr")).expect("remove addr");
    let mut learner = Proc::spawn(
        "learner",
        &learner_args(d, &cfg, &run, &replay_addr, 1),
        d,
        "learner2",
    );
    let learner_addr = wait_addr(&d.join("learner.addr"), &mut learner);
    let s = rt.block_on(stats(&learner_addr)).expect("stats");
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
            rt.block_on(stats(&learner_addr))
                .is_some_and(|l| get(&l, "updates_total") > updates)
        },
    );
    assert!(actor.terminate());
    assert!(learner.terminate());
    assert!(replay.terminate());
}
