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
    let cases: [(&str, Spoil); 13] = [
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
