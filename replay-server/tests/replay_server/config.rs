//! The configuration: defaults, TOML round trip, unknown keys, validation naming the key, and
//! the binary's flags over a config file.

use acrnav_replay_server::Cli;
use acrnav_replay_server::config::{ConfigError, ServerConfig};
use clap::Parser;

fn invalid_field(c: &ServerConfig) -> &'static str {
    match c.validate() {
        Err(ConfigError::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    }
}

#[test]
fn defaults_are_valid_and_round_trip() {
    let c = ServerConfig::default();
    c.validate().unwrap();
    assert_eq!((c.obs_dim, c.act_dim, c.capacity), (44, 2, 2_000_000));
    assert_eq!(c.listen, "127.0.0.1:50051");
    assert!(c.shm.enabled);
    assert!(!c.rate_limiter.block_inserts);
    assert!(!c.checkpoint.on_exit(), "no directory, no exit checkpoint");
    assert_eq!(ServerConfig::from_toml_str(&c.to_toml()).unwrap(), c);
    assert_eq!(
        ServerConfig::from_toml_str("").unwrap(),
        c,
        "every key is optional"
    );
}

#[test]
fn unknown_keys_and_wrong_types_are_errors() {
    let e = ServerConfig::from_toml_str("obs_dims = 44").unwrap_err();
    assert!(e.to_string().contains("obs_dims"), "{e}");
    let e = ServerConfig::from_toml_str("[rate_limiter]\nsamples_per_inserts = 1.0").unwrap_err();
    assert!(e.to_string().contains("samples_per_inserts"), "{e}");
    let e = ServerConfig::from_toml_str("capacity = \"big\"").unwrap_err();
    assert!(e.to_string().contains("capacity"), "{e}");
    let c = ServerConfig::from_toml_str("[checkpoint]\ndir = \"/tmp/x\"\n").unwrap();
    assert!(
        c.checkpoint.on_exit(),
        "exit checkpoint defaults on with a directory"
    );
    assert!(c.checkpoint.restore);
}

#[test]
fn validation_names_the_key() {
    type Spoil = fn(&mut ServerConfig);
    let cases: [(&str, Spoil); 19] = [
        ("obs_dim", |c| c.obs_dim = 0),
        ("capacity", |c| c.capacity = 0),
        ("default_prefetch", |c| c.default_prefetch = 100),
        ("max_sample_batch", |c| c.max_sample_batch = 10_000_000),
        ("rate_limiter.min_size_to_sample", |c| {
            c.rate_limiter.min_size_to_sample = c.capacity + 1
        }),
        ("rate_limiter.samples_per_insert", |c| {
            c.rate_limiter.samples_per_insert = -1.0
        }),
        ("rate_limiter.error_buffer", |c| {
            c.rate_limiter.error_buffer = f64::NAN
        }),
        ("rate_limiter.timeout_s", |c| c.rate_limiter.timeout_s = 0.0),
        ("rate_limiter.error_buffer", |c| {
            c.rate_limiter.block_inserts = true;
            c.rate_limiter.samples_per_insert = 1.0;
            c.rate_limiter.error_buffer = 10.0;
        }),
        ("shm.run", |c| c.shm.run = "a/b".into()),
        ("shm.max_actors", |c| c.shm.max_actors = 0),
        ("checkpoint.every_s", |c| c.checkpoint.every_s = 60.0),
        ("checkpoint.on_exit", |c| c.checkpoint.on_exit = Some(true)),
        ("checkpoint.writer_nice", |c| c.checkpoint.writer_nice = 20),
        ("checkpoint.writer_nice", |c| c.checkpoint.writer_nice = -1),
        ("checkpoint.write_mb_per_s", |c| {
            c.checkpoint.write_mb_per_s = -1.0
        }),
        ("checkpoint.write_mb_per_s", |c| {
            c.checkpoint.write_mb_per_s = f64::INFINITY
        }),
        ("checkpoint.copy_kib_per_hold", |c| {
            c.checkpoint.copy_kib_per_hold = 0
        }),
        ("checkpoint.copy_kib_per_hold", |c| {
            c.checkpoint.copy_kib_per_hold = (1 << 20) + 1
        }),
    ];
    for (field, spoil) in cases {
        let mut c = ServerConfig::default();
        spoil(&mut c);
        assert_eq!(invalid_field(&c), field);
        assert!(c.validate().unwrap_err().to_string().contains(field));
    }
    // shm settings do not matter when shm is off.
    let mut c = ServerConfig::default();
    c.shm.enabled = false;
    c.shm.run = "a/b".into();
    c.validate().unwrap();
}

#[test]
fn flags_override_the_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("replay.toml");
    std::fs::write(
        &file,
        "capacity = 5000\nobs_dim = 10\n[rate_limiter]\nmin_size_to_sample = 7\n",
    )
    .unwrap();
    let cli = Cli::try_parse_from([
        "replay-server",
        "--config",
        file.to_str().unwrap(),
        "--obs-dim",
        "12",
        "--listen",
        "127.0.0.1:0",
        "--run",
        "exp1",
        "--max-actors",
        "64",
        "--checkpoint-dir",
        "/tmp/ckpt",
        "--checkpoint-every-s",
        "30",
        "--samples-per-insert",
        "2.5",
    ])
    .unwrap();
    let c = cli.to_config().unwrap();
    assert_eq!((c.capacity, c.obs_dim, c.act_dim), (5000, 12, 2));
    assert_eq!(c.rate_limiter.min_size_to_sample, 7);
    assert_eq!(c.rate_limiter.samples_per_insert, 2.5);
    assert_eq!(c.listen, "127.0.0.1:0");
    assert_eq!(
        (c.shm.run.as_str(), c.shm.max_actors, c.shm.enabled),
        ("exp1", 64, true)
    );
    assert_eq!(
        c.checkpoint.dir.as_deref(),
        Some(std::path::Path::new("/tmp/ckpt"))
    );
    assert_eq!(c.checkpoint.every_s, 30.0);
    assert!(c.checkpoint.on_exit());

    let cli = Cli::try_parse_from([
        "replay-server",
        "--no-shm",
        "--checkpoint-dir",
        "/tmp/c",
        "--checkpoint-on-exit",
        "false",
    ])
    .unwrap();
    let c = cli.to_config().unwrap();
    assert!(!c.shm.enabled);
    assert!(!c.checkpoint.on_exit());

    let cli = Cli::try_parse_from(["replay-server", "--capacity", "0"]).unwrap();
    assert!(
        cli.to_config()
            .unwrap_err()
            .to_string()
            .contains("capacity")
    );
    let cli =
        Cli::try_parse_from(["replay-server", "--config", "/nonexistent/replay.toml"]).unwrap();
    assert!(matches!(cli.to_config(), Err(ConfigError::Read { .. })));
}

/// A config file with `text`, read the way the binary reads it (`--config FILE`: parse, then
/// validate); the error's text.
fn refused(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("replay.toml");
    std::fs::write(&file, text).unwrap();
    let cli = Cli::try_parse_from(["replay-server", "--config", file.to_str().unwrap()]).unwrap();
    match cli.to_config() {
        Ok(c) => panic!("accepted {text:?} as {c:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_keys_are_refused_in_every_section() {
    // (file, the key the error must name, its line)
    let cases = [
        ("capacity = 10\nbogus_key = 1\n", "bogus_key", 2),
        ("[rate_limiter]\ntimeout = 3.0\n", "timeout", 2),
        ("[shm]\nenabled = false\nrun_name = \"x\"\n", "run_name", 3),
        ("[checkpoint]\ndirectory = \"/tmp/x\"\n", "directory", 2),
        // A whole unknown section, and a known key in the wrong section.
        ("[metrics]\nport = 9000\n", "metrics", 1),
        ("[shm]\ncapacity = 10\n", "capacity", 2),
        ("[rate_limiter.extra]\nx = 1\n", "extra", 1),
    ];
    for (text, key, line) in cases {
        let e = refused(text);
        assert!(e.contains(&format!("`{key}`")), "{text:?}: {e}");
        assert!(e.contains(&format!("line {line}")), "{text:?}: {e}");
    }
}

#[test]
fn out_of_range_values_in_a_file_are_refused_with_the_key_named() {
    // Each a file that parses but cannot be used, or a value of the wrong sign or type; the
    // error names the dotted key.
    let cases = [
        ("capacity = 0", "capacity"),
        ("capacity = -1", "capacity"),
        ("obs_dim = 0", "obs_dim"),
        ("obs_dim = 5000000000", "obs_dim"),
        ("act_dim = 0", "act_dim"),
        ("max_insert_batch = 0", "max_insert_batch"),
        ("max_insert_batch = 1000000", "max_insert_batch"),
        ("max_sample_batch = 0", "max_sample_batch"),
        ("max_prefetch = 0", "max_prefetch"),
        ("default_prefetch = 0", "default_prefetch"),
        ("max_message_bytes = 1000", "max_message_bytes"),
        ("max_message_bytes = -5", "max_message_bytes"),
        ("shutdown_grace_s = -1.0", "shutdown_grace_s"),
        ("shutdown_grace_s = inf", "shutdown_grace_s"),
        ("shutdown_grace_s = nan", "shutdown_grace_s"),
        ("seed = -3", "seed"),
        ("[rate_limiter]\ntimeout_s = -1.0", "rate_limiter.timeout_s"),
        ("[rate_limiter]\ntimeout_s = 0.0", "rate_limiter.timeout_s"),
        ("[rate_limiter]\ntimeout_s = nan", "rate_limiter.timeout_s"),
        (
            "[rate_limiter]\nsamples_per_insert = -0.5",
            "rate_limiter.samples_per_insert",
        ),
        (
            "[rate_limiter]\nsamples_per_insert = inf",
            "rate_limiter.samples_per_insert",
        ),
        (
            "[rate_limiter]\nerror_buffer = -1.0",
            "rate_limiter.error_buffer",
        ),
        (
            "[rate_limiter]\nmin_size_to_sample = -1",
            "min_size_to_sample",
        ),
        (
            "capacity = 100\n[rate_limiter]\nmin_size_to_sample = 101",
            "rate_limiter.min_size_to_sample",
        ),
        ("[rate_limiter]\nblock_inserts = \"yes\"", "block_inserts"),
        ("[shm]\nrun = \"\"", "shm.run"),
        ("[shm]\nrun = \"../etc\"", "shm.run"),
        ("[shm]\npoll_interval_us = 0", "shm.poll_interval_us"),
        ("[shm]\npoll_interval_us = 2000000", "shm.poll_interval_us"),
        ("[shm]\ntransitions_buffer = 0", "shm.transitions_buffer"),
        ("[shm]\nmax_actors = 0", "shm.max_actors"),
        ("[shm]\nmax_actors = 70000", "shm.max_actors"),
        ("[shm]\nspare_ports = 65536", "spare_ports"),
        ("[checkpoint]\nevery_s = -5.0", "checkpoint.every_s"),
        ("[checkpoint]\nevery_s = 60.0", "checkpoint.every_s"),
        ("[checkpoint]\non_exit = true", "checkpoint.on_exit"),
    ];
    for (text, field) in cases {
        let e = refused(text);
        assert!(
            e.contains(field),
            "{text:?}: the error does not name `{field}`: {e}"
        );
    }
}

/// The binary refuses such files at start, naming the key, with a failing exit status.
#[test]
fn the_binary_refuses_a_bad_config_file() {
    let dir = tempfile::tempdir().unwrap();
    for (text, field) in [
        (
            "[rate_limiter]\ntimeout_s = -1.0\n",
            "rate_limiter.timeout_s",
        ),
        ("[checkpoint]\nrestore = true\nkeep = 3\n", "keep"),
    ] {
        let file = dir.path().join("replay.toml");
        std::fs::write(&file, text).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_replay-server"))
            .arg("--config")
            .arg(&file)
            .args(["--listen", "127.0.0.1:0", "--no-shm"])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{text:?} accepted");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(field), "{text:?}: {stderr}");
    }
}

/// Durations so large that `Duration::from_secs_f64` panics (above ~1.8e19 s) or that overflow
/// `Instant + Duration` (above ~9.2e18 s) pass `validate` today: `shutdown_grace_s = 1e300`
/// panics the server on shutdown (no final checkpoint), `rate_limiter.timeout_s = 1e300` panics
/// every `Sample` handler, `checkpoint.every_s = 1e300` the periodic checkpoint task.
#[test]
fn absurdly_long_durations_are_refused() {
    for (text, field) in [
        ("shutdown_grace_s = 1e300", "shutdown_grace_s"),
        (
            "[rate_limiter]\ntimeout_s = 1e300",
            "rate_limiter.timeout_s",
        ),
        ("[rate_limiter]\ntimeout_s = 1e19", "rate_limiter.timeout_s"),
        (
            "[checkpoint]\ndir = \"/tmp/x\"\nevery_s = 1e300",
            "checkpoint.every_s",
        ),
    ] {
        let e = refused(text);
        assert!(e.contains(field), "{text:?}: {e}");
    }
}
