//! The `acrnav` binary as a user runs it: a training run stopped by Ctrl-C leaves a final
//! checkpoint, says how to resume it and exits 130, so that a wrapper script (such as
//! `scripts/nav-experiments.sh`) never takes a stopped run for a finished one.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A failure bound for the child to exit once interrupted, not a timing assertion.
const EXIT_LIMIT: Duration = Duration::from_secs(120);

#[test]
fn an_interrupted_training_run_checkpoints_and_exits_130() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let total: u64 = 100_000_000;
    let mut child = Command::new(env!("CARGO_BIN_EXE_acrnav"))
        .args(["train", "--algo", "td3", "--threads", "1", "--steps"])
        .arg(total.to_string())
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning acrnav train");
    // The Ctrl-C handler is installed before the "training ..." line is printed.
    let mut lines = BufReader::new(child.stderr.take().expect("piped stderr")).lines();
    let mut seen = Vec::new();
    loop {
        match lines.next() {
            Some(Ok(line)) => {
                let started = line.starts_with("training ");
                seen.push(line);
                if started {
                    break;
                }
            }
            _ => {
                let _ = child.kill();
                panic!("acrnav train ended before it started training: {seen:?}");
            }
        }
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("running kill");
    assert!(sent.success(), "kill -INT failed");
    // Drained on a thread, so the child never blocks on a full pipe.
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let give_up = Instant::now() + EXIT_LIMIT;
    let status = loop {
        if let Some(status) = child.try_wait().expect("waiting for acrnav train") {
            break status;
        }
        if Instant::now() > give_up {
            let _ = child.kill();
            panic!("acrnav train did not exit within {EXIT_LIMIT:?} of SIGINT");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let rest = rest.join().expect("stderr reader");
    assert_eq!(status.code(), Some(130), "stderr after SIGINT: {rest:?}");
    assert!(
        rest.iter()
            .any(|l| l.starts_with("interrupted at ") && l.contains("--resume")),
        "no resume hint in {rest:?}"
    );
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("checkpoint/trainer.json")).expect("a final checkpoint"),
    )
    .expect("trainer.json is JSON");
    let steps = state["env_steps"].as_u64().expect("env_steps");
    assert!(steps < total, "stopped at {steps} of {total} steps");
}
