//! The learner's flags ([`LearnerArgs`]) and what [`crate::run`] takes, resolved from them
//! ([`LearnerConfig`]).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use acrnav_learner::train::TrainConfig;

use crate::error::{LearnerServiceError, learner};

/// The learner's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "learner",
    about = "acrnav learner: replay batches in, updates, versioned policies out"
)]
pub struct LearnerArgs {
    /// The run's training config (TOML: algo, seed, `[agent]`, `[train]`, `[distributed]`, `[env]`).
    #[arg(long)]
    pub config: PathBuf,
    /// The replay-server's gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub replay: String,
    /// gRPC address to serve `Policy`, `Monitor`, health and reflection on (port 0 = any).
    #[arg(long, default_value = "127.0.0.1:50052")]
    pub listen: SocketAddr,
    /// Write the bound address to this file.
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
    /// The iceoryx2 run name (policy service `acrnav/<run>/policy`).
    #[arg(long, default_value = "acrnav")]
    pub run: String,
    /// Do not publish policies over shared memory.
    #[arg(long)]
    pub no_shm: bool,
    /// Run directory: `learner/` (checkpoint), `learner-metrics.jsonl`, `policy.safetensors`.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many updates in total (0 = until stopped).
    #[arg(long, default_value_t = 0)]
    pub max_updates: u64,
    /// Checkpoint every this many seconds (0 = only at the end; default:
    /// `distributed.learner_checkpoint_every_s` of the config).
    #[arg(long)]
    pub checkpoint_every_s: Option<f64>,
    /// Shared-memory limits: the number of actors the services are sized for (default: `distributed.actors`).
    #[arg(long)]
    pub max_actors: Option<usize>,
    /// TLS, token, metrics and probe listeners.
    #[command(flatten)]
    pub ops: acrnav_ops::OpsArgs,
}

impl LearnerArgs {
    /// Reads the training config and resolves the flags that default to it.
    pub fn to_config(&self) -> Result<LearnerConfig, LearnerServiceError> {
        let train = TrainConfig::load(&self.config).map_err(learner("the training config"))?;
        let checkpoint_every = self
            .checkpoint_every_s
            .unwrap_or(train.distributed.learner_checkpoint_every_s);
        if !(checkpoint_every.is_finite() && checkpoint_every >= 0.0) {
            return Err(LearnerServiceError::Config(format!(
                "--checkpoint-every-s must be a number of seconds >= 0, not {checkpoint_every}"
            )));
        }
        Ok(LearnerConfig {
            replay: self.replay.clone(),
            run: self.run.clone(),
            shm: !self.no_shm,
            out: self.out.clone(),
            max_updates: self.max_updates,
            checkpoint_every: Duration::from_secs_f64(checkpoint_every),
            max_actors: self.max_actors.unwrap_or(train.distributed.actors).max(1),
            train,
        })
    }
}

/// What one learner runs with: the training config and the resolved flags.
#[derive(Debug, Clone)]
pub struct LearnerConfig {
    /// The run's training config.
    pub train: TrainConfig,
    /// The replay-server's gRPC address.
    pub replay: String,
    /// The iceoryx2 run name.
    pub run: String,
    /// Publish policies over shared memory too.
    pub shm: bool,
    /// Run directory.
    pub out: PathBuf,
    /// Stop after this many updates in total (0 = until stopped).
    pub max_updates: u64,
    /// Checkpoint period (zero = only at the end).
    pub checkpoint_every: Duration,
    /// The number of actors the shared-memory services are sized for (>= 1).
    pub max_actors: usize,
}
