//! Command-line flags of the `replay-server` binary: a config file plus overrides of the most
//! used keys.

use std::path::PathBuf;

use clap::Parser;

use crate::config::{ConfigError, ServerConfig};

/// The acrnav replay server: the replay buffer over gRPC and iceoryx2.
#[derive(Debug, Clone, Parser)]
#[command(name = "replay-server", version)]
pub struct Cli {
    /// TOML config file (every key optional; see `--print-config`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// TLS, token, metrics and probe listeners.
    #[command(flatten)]
    pub ops: acrnav_ops::OpsArgs,
    /// Address to listen on (port 0 = any free port) [config: listen; default 127.0.0.1:50051].
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<String>,
    /// Write the bound address (`host:port`) to this file once listening.
    #[arg(long, value_name = "FILE")]
    pub addr_file: Option<PathBuf>,
    /// iceoryx2 run name; the shared-memory ingest listens on `acrnav/<run>/transitions`
    /// [config: shm.run].
    #[arg(long, value_name = "NAME")]
    pub run: Option<String>,
    /// No shared-memory ingest (gRPC only) [config: shm.enabled = false].
    #[arg(long)]
    pub no_shm: bool,
    /// Floats per observation [config: obs_dim; default 44].
    #[arg(long)]
    pub obs_dim: Option<usize>,
    /// Floats per action [config: act_dim; default 2].
    #[arg(long)]
    pub act_dim: Option<usize>,
    /// Transitions stored [config: capacity; default 2000000].
    #[arg(long)]
    pub capacity: Option<usize>,
    /// Checkpoint directory (`<dir>/replay.bin`, restored on start) [config: checkpoint.dir].
    #[arg(long, value_name = "DIR")]
    pub checkpoint_dir: Option<PathBuf>,
    /// Seconds between periodic checkpoints, 0 = off [config: checkpoint.every_s].
    #[arg(long, value_name = "S")]
    pub checkpoint_every_s: Option<f64>,
    /// How much nicer (0-19) than the server the checkpoint writer thread runs, 0 = as the server
    /// [config: checkpoint.writer_nice; default 10].
    #[arg(long, value_name = "N")]
    pub checkpoint_writer_nice: Option<i32>,
    /// The checkpoint writer's limit in MB/s, written behind in 8 MiB chunks, 0 = no limit
    /// [config: checkpoint.write_mb_per_s; default 0].
    #[arg(long, value_name = "MB_PER_S")]
    pub checkpoint_write_mb_per_s: Option<f64>,
    /// Whether the checkpoint's copy lets waiting requests take the buffer's lock between two
    /// of its holds [config: checkpoint.copy_yields; default true].
    #[arg(long, value_name = "BOOL")]
    pub checkpoint_copy_yields: Option<bool>,
    /// KiB of the buffer the checkpoint's copy takes per hold of the buffer's lock
    /// [config: checkpoint.copy_kib_per_hold; default 4096].
    #[arg(long, value_name = "KIB")]
    pub checkpoint_copy_kib_per_hold: Option<usize>,
    /// Checkpoint on shutdown (default: yes when a checkpoint directory is set)
    /// [config: checkpoint.on_exit].
    #[arg(long, value_name = "BOOL")]
    pub checkpoint_on_exit: Option<bool>,
    /// Actor processes the shared-memory service must fit [config: shm.max_actors].
    #[arg(long, value_name = "N")]
    pub max_actors: Option<usize>,
    /// Sampling waits until the buffer holds this many [config: rate_limiter.min_size_to_sample].
    #[arg(long, value_name = "N")]
    pub min_size_to_sample: Option<usize>,
    /// Transitions sampled per transition inserted, 0 = off
    /// [config: rate_limiter.samples_per_insert].
    #[arg(long, value_name = "R")]
    pub samples_per_insert: Option<f64>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
}

impl Cli {
    /// The config file (or the defaults) with the flags applied, validated.
    pub fn to_config(&self) -> Result<ServerConfig, ConfigError> {
        let mut c = match &self.config {
            Some(path) => ServerConfig::load(path)?,
            None => ServerConfig::default(),
        };
        if let Some(v) = &self.listen {
            c.listen.clone_from(v);
        }
        if let Some(v) = &self.run {
            c.shm.run.clone_from(v);
        }
        if self.no_shm {
            c.shm.enabled = false;
        }
        if let Some(v) = self.obs_dim {
            c.obs_dim = v;
        }
        if let Some(v) = self.act_dim {
            c.act_dim = v;
        }
        if let Some(v) = self.capacity {
            c.capacity = v;
        }
        if let Some(v) = &self.checkpoint_dir {
            c.checkpoint.dir = Some(v.clone());
        }
        if let Some(v) = self.checkpoint_every_s {
            c.checkpoint.every_s = v;
        }
        if let Some(v) = self.checkpoint_writer_nice {
            c.checkpoint.writer_nice = v;
        }
        if let Some(v) = self.checkpoint_write_mb_per_s {
            c.checkpoint.write_mb_per_s = v;
        }
        if let Some(v) = self.checkpoint_copy_yields {
            c.checkpoint.copy_yields = v;
        }
        if let Some(v) = self.checkpoint_copy_kib_per_hold {
            c.checkpoint.copy_kib_per_hold = v;
        }
        if let Some(v) = self.checkpoint_on_exit {
            c.checkpoint.on_exit = Some(v);
        }
        if let Some(v) = self.max_actors {
            c.shm.max_actors = v;
        }
        if let Some(v) = self.min_size_to_sample {
            c.rate_limiter.min_size_to_sample = v;
        }
        if let Some(v) = self.samples_per_insert {
            c.rate_limiter.samples_per_insert = v;
        }
        c.validate()?;
        Ok(c)
    }
}
