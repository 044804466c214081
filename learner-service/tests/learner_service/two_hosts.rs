//! A second host, for real: two network namespaces joined by a veth pair. The replay-server
//! and the learner run in one ("host A", 10.x.y.1), an actor-worker in the other ("host B",
//! 10.x.y.2); the actor can reach A only over the link, so every transition and every policy
//! crosses it over gRPC. Needs root (CI runs as root) and iproute2 (`scripts/setup.sh`).

use std::process::Command;
use std::time::Duration;

use super::common::{
    Proc, actor_args, eventually, get, learner_args, replay_args, run_name, wait_addr, with,
    write_config,
};

/// Two namespaces and the veth pair between them; removed on drop (deleting a namespace
/// deletes its end of the pair, and with it the other end).
struct Hosts {
    a: String,
    b: String,
    ip_a: String,
    ip_b: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().unwrap_or_else(|e| {
        panic!(
            "running `ip {}`: {e} (install iproute2: scripts/setup.sh)",
            args.join(" ")
        )
    });
    assert!(
        out.status.success(),
        "`ip {}` failed (this test needs root): {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Hosts {
    fn create() -> Self {
        let id = std::process::id();
        let (a, b) = (format!("acrA{id}"), format!("acrB{id}"));
        // A /30 of 10.200.0.0/16 per test process.
        let base = (id % 16000) * 4;
        let net = format!("10.200.{}.{}", base / 256, base % 256);
        let prefix = &net[..net.rfind('.').expect("dotted")];
        let last: u32 = net[net.rfind('.').expect("dotted") + 1..]
            .parse()
            .expect("octet");
        let ip_a = format!("{prefix}.{}", last + 1);
        let ip_b = format!("{prefix}.{}", last + 2);
        let hosts = Self { a, b, ip_a, ip_b };
        let (va, vb) = (format!("va{id}"), format!("vb{id}"));
        ip(&["netns", "add", &hosts.a]);
        ip(&["netns", "add", &hosts.b]);
        ip(&[
            "link", "add", &va, "netns", &hosts.a, "type", "veth", "peer", "name", &vb, "netns",
            &hosts.b,
        ]);
        for (ns, dev, addr) in [(&hosts.a, &va, &hosts.ip_a), (&hosts.b, &vb, &hosts.ip_b)] {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        hosts
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// Runs `f` on a thread inside the network namespace `ns` (its sockets are opened there).
fn in_netns<T: Send + 'static>(ns: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let path = format!("/var/run/netns/{ns}");
    std::thread::spawn(move || {
        let fd = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        nix::sched::setns(&fd, nix::sched::CloneFlags::CLONE_NEWNET).expect("setns");
        f()
    })
    .join()
    .expect("netns thread")
}

fn stats_in(ns: &str, addr: &str) -> Option<acrnav_proto::v1::Stats> {
    let addr = addr.to_owned();
    in_netns(ns, move || {
        super::common::rt().block_on(super::common::stats(&addr))
    })
}

#[test]
fn an_actor_on_another_host_trains_over_grpc_across_a_veth_link() {
    let hosts = Hosts::create();
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let run = run_name("2h");
    let cfg = write_config(d, 1);
    let rargs = with(
        replay_args(d, &run, 1),
        "--listen",
        &format!("{}:0", hosts.ip_a),
    );
    let mut rargs = rargs;
    rargs.push("--no-shm".into());
    let mut replay = Proc::spawn_in_netns(&hosts.a, "replay-server", &rargs, d, "replay@A");
    let replay_addr = wait_addr(&d.join("replay.addr"), &mut replay);
    assert!(replay_addr.starts_with(&hosts.ip_a), "{replay_addr}");
    let largs = with(
        learner_args(d, &cfg, &run, &replay_addr, 1),
        "--listen",
        &format!("{}:0", hosts.ip_a),
    );
    let mut largs = largs;
    largs.push("--no-shm".into());
    let mut learner = Proc::spawn_in_netns(&hosts.a, "learner", &largs, d, "learner@A");
    let learner_addr = wait_addr(&d.join("learner.addr"), &mut learner);
    let aargs = with(
        actor_args(d, &cfg, &run, &replay_addr, &learner_addr, 0, "grpc", 1),
        "--monitor-listen",
        &format!("{}:0", hosts.ip_b),
    );
    let mut actor = Proc::spawn_in_netns(&hosts.b, "actor-worker", &aargs, d, "actor@B");
    let actor_addr = wait_addr(&d.join("actor-0.addr"), &mut actor);
    assert!(actor_addr.starts_with(&hosts.ip_b), "{actor_addr}");
    eventually(
        "transitions from host B in the replay-server, 10 updates, weights back on B",
        Duration::from_secs(240),
        || {
            assert!(replay.alive() && learner.alive() && actor.alive());
            let r = stats_in(&hosts.a, &replay_addr);
            let l = stats_in(&hosts.a, &learner_addr);
            let a = stats_in(&hosts.b, &actor_addr);
            match (r, l, a) {
                (Some(r), Some(l), Some(a)) => {
                    get(&r, "inserted_grpc_total") >= 500.0
                        && r.actors.iter().any(|x| x.actor_id == "actor-0")
                        && get(&l, "updates_total") >= 10.0
                        && get(&a, "policy_version") >= 2.0
                }
                _ => false,
            }
        },
    );
    // Host B really is another host: A's addresses are only reachable over the link, and the
    // root namespace reaches neither.
    assert!(
        stats_in(&hosts.b, &replay_addr).is_some(),
        "B reaches A's replay-server"
    );
    assert!(
        super::common::rt()
            .block_on(async {
                tokio::time::timeout(Duration::from_secs(3), super::common::stats(&replay_addr))
                    .await
                    .ok()
                    .flatten()
            })
            .is_none(),
        "the test's own namespace should not reach host A"
    );
    assert!(actor.terminate() && learner.terminate() && replay.terminate());
    drop(hosts);
}
