//! The real `replay-server` binary: listens on port 0, reports the port through `--addr-file`,
//! serves, and exits cleanly on SIGTERM (final checkpoint written, iceoryx2 node removed).

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use acrnav_proto::shm::live_nodes;
use acrnav_replay::ReplayBuffer;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::common::*;

const BIN: &str = env!("CARGO_BIN_EXE_replay-server");

fn wait_for_exit(child: &mut Child) -> std::process::ExitStatus {
    let give_up = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < give_up,
            "the server did not exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_binary_serves_and_stops_cleanly_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let addr_file = dir.path().join("addr");
    let checkpoints = dir.path().join("ckpt");
    let run = unique_run("binary");
    let child = Command::new(BIN)
        .args([
            "--listen",
            "127.0.0.1:0",
            "--obs-dim",
            "3",
            "--act-dim",
            "2",
            "--capacity",
            "100",
        ])
        .args([
            "--min-size-to-sample",
            "1",
            "--run",
            &run,
            "--max-actors",
            "2",
        ])
        .arg("--addr-file")
        .arg(&addr_file)
        .arg("--checkpoint-dir")
        .arg(&checkpoints)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = Guard(child);
    let addr = wait_for_file(&addr_file, &mut child.0);
    assert!(
        addr.starts_with("127.0.0.1:") && !addr.ends_with(":0"),
        "bound address {addr}"
    );

    let mut replay = acrnav_replay_server::client::replay_client(&addr, Duration::from_secs(20))
        .await
        .unwrap();
    insert_ok(&mut replay, vec![batch(0, 12)]).await;
    let info = replay
        .info(acrnav_proto::v1::ReplayInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!((info.size, info.capacity), (12, 100));
    assert!(
        live_nodes(&run)
            .unwrap()
            .contains(&format!("acrnav/{run}/replay-server"))
    );
    drop(replay);

    kill(Pid::from_raw(child.0.id() as i32), Signal::SIGTERM).unwrap();
    let status = tokio::task::block_in_place(|| wait_for_exit(&mut child.0));
    assert!(status.success(), "exit status {status:?}");
    let saved = ReplayBuffer::load(&checkpoints.join("replay.bin")).unwrap();
    assert_eq!(saved.len(), 12, "final checkpoint on exit");
    check_view(&saved.get(11).unwrap(), 11);
    assert!(
        live_nodes(&run).unwrap().is_empty(),
        "the iceoryx2 node is gone"
    );
}

#[test]
fn print_config_and_bad_flags() {
    let out = Command::new(BIN)
        .args(["--print-config", "--obs-dim", "9", "--no-shm"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let config =
        acrnav_replay_server::ServerConfig::from_toml_str(&String::from_utf8(out.stdout).unwrap())
            .unwrap();
    assert_eq!(config.obs_dim, 9);
    assert!(!config.shm.enabled);

    let out = Command::new(BIN)
        .args(["--act-dim", "0", "--no-shm"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("act_dim"), "{stderr}");
}
