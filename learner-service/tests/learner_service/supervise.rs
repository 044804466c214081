//! `acrnav run` supervises its children: SIGKILL of an actor-worker, then of the learner, then of
//! the replay-server, each mid-run, and the run still reaches its step budget and exits 0. Each
//! restart is in `restarts.jsonl` and in the child's log. Printed: what each kill lost (the
//! replay-server's transitions since its last checkpoint, the learner's updates since its last).

use std::path::Path;
use std::time::Duration;

use super::common::{Proc, eventually, get, rt, stats, write_config_with};

const LIMIT: Duration = Duration::from_secs(300);
const BUDGET: u64 = 40_000;

/// The pid of the child of `parent` whose executable is named `name` (`/proc/*/stat`).
fn child_pid(parent: u32, name: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces, so split at the last ')'.
        let Some((head, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        let comm = head.split_once('(').map_or("", |(_, c)| c);
        let ppid = rest.split_whitespace().nth(1).and_then(|p| p.parse().ok());
        if comm == name && ppid == Some(parent) {
            return Some(pid);
        }
    }
    None
}

fn restarts(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("restarts.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).expect("restarts.jsonl line"))
        .collect()
}

fn addr(run: &Path, name: &str) -> String {
    std::fs::read_to_string(run.join("addr").join(name))
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}

#[test]
fn acrnav_run_restarts_each_killed_child_and_reaches_its_budget() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = write_config_with(
        d,
        2,
        "replay_checkpoint_every_s = 1.0\nlearner_checkpoint_every_s = 1.0\nrestart_stable_s = 5.0\n",
    );
    let run = d.join("run");
    let mut launcher = Proc::spawn(
        "acrnav",
        &[
            "run".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--steps".into(),
            BUDGET.to_string(),
            "--eval-episodes".into(),
            "0".into(),
            "--out".into(),
            run.display().to_string(),
        ],
        d,
        "acrnav-run",
    );
    let parent = launcher.child.as_ref().expect("launcher").id();
    let rt = rt();
    let replay = |rt: &tokio::runtime::Runtime| rt.block_on(stats(&addr(&run, "replay")));
    let learner = |rt: &tokio::runtime::Runtime| rt.block_on(stats(&addr(&run, "learner")));
    eventually("transitions and learner updates", LIMIT, || {
        assert!(launcher.alive(), "acrnav run ended early");
        let r = replay(&rt).map_or(0.0, |s| get(&s, "inserted_total"));
        let l = learner(&rt).map_or(0.0, |s| get(&s, "updates_total"));
        r >= 2_000.0 && l >= 20.0
    });
    // Give both servers time for a checkpoint, so the kills below lose little.
    std::thread::sleep(Duration::from_secs(2));

    for (k, name) in ["actor-worker", "learner", "replay-server"]
        .into_iter()
        .enumerate()
    {
        let before_r = replay(&rt).map_or(0.0, |s| get(&s, "buffer_size"));
        let before_l = learner(&rt).map_or(0.0, |s| get(&s, "updates_total"));
        let pid =
            child_pid(parent, name).unwrap_or_else(|| panic!("no {name} child of acrnav run"));
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid),
            nix::sys::signal::Signal::SIGKILL,
        )
        .expect("kill");
        eventually(
            &format!("restart {} ({name}) recorded", k + 1),
            LIMIT,
            || {
                assert!(
                    launcher.alive(),
                    "acrnav run ended after the {name} was killed"
                );
                restarts(&run).len() > k
            },
        );
        // Wait for the restarted child to serve and the run to go on.
        eventually(
            &format!("the run goes on after the {name} restart"),
            LIMIT,
            || {
                assert!(
                    launcher.alive(),
                    "acrnav run ended after the {name} restart"
                );
                let (Some(r), Some(l)) = (replay(&rt), learner(&rt)) else {
                    return false;
                };
                get(&l, "updates_total") > 0.0 && get(&r, "buffer_size") > 0.0
            },
        );
        let after_r = replay(&rt).map_or(0.0, |s| get(&s, "buffer_size"));
        let after_l = learner(&rt).map_or(0.0, |s| get(&s, "updates_total"));
        eprintln!(
            "killed the {name}: replay held {before_r} transitions, holds {after_r} after; learner at {before_l} updates, at {after_l} after"
        );
        let e = &restarts(&run)[k];
        let component = e["component"].as_str().expect("component");
        assert!(
            component.starts_with(name.trim_end_matches("-worker")),
            "restart {k} names {component}, expected the {name}"
        );
    }

    let status = launcher.wait_exit(LIMIT);
    assert!(
        status.success(),
        "acrnav run did not reach its budget after three restarts: {status}"
    );
    let events = restarts(&run);
    assert_eq!(events.len(), 3, "one restart per kill: {events:?}");
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics");
    let last: serde_json::Value =
        serde_json::from_str(metrics.lines().last().expect("a metrics line")).expect("json");
    assert!(
        last["env_steps"].as_f64().unwrap_or(0.0) >= BUDGET as f64,
        "the run ended below its budget: {last}"
    );
    assert_eq!(last["restarts"].as_u64(), Some(3), "{last}");
    let log = std::fs::read_to_string(run.join("logs").join("learner.log")).expect("learner log");
    assert!(
        log.contains("acrnav run: restarting learner"),
        "the learner's log does not record its restart"
    );
    assert!(run.join("policy.safetensors").exists(), "no final policy");
}
