//! The real binary refuses bad configs and flags, naming what is wrong, before it starts anything.

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_actor-worker"))
        .args(args)
        .output()
        .expect("run actor-worker");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_missing_config_file_is_named() {
    let (ok, err) = run(&["--config", "/nonexistent/acrnav.toml"]);
    assert!(!ok);
    assert!(err.contains("/nonexistent/acrnav.toml"), "{err}");
}

#[test]
fn an_unknown_config_key_is_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "algo = \"td3\"\n[distributed]\nactorz = 3\n").expect("write");
    let (ok, err) = run(&["--config", cfg.to_str().expect("utf-8")]);
    assert!(!ok);
    assert!(err.contains("actorz"), "{err}");
}

#[test]
fn an_unknown_transport_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "algo = \"td3\"\n").expect("write");
    let (ok, err) = run(&[
        "--config",
        cfg.to_str().expect("utf-8"),
        "--transport",
        "carrier-pigeon",
    ]);
    assert!(!ok);
    assert!(err.contains("carrier-pigeon"), "{err}");
}
