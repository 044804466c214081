//! Errors of the replay server library.

use std::path::PathBuf;

use acrnav_replay::ReplayError;

use crate::config::ConfigError;

/// Everything that stops the server from starting, serving or shutting down cleanly.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An I/O operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The buffer could not be created, restored or saved.
    #[error("{what}: {source}")]
    Replay {
        /// What was being done.
        what: String,
        /// The error.
        source: ReplayError,
    },
    /// The checkpoint on disk does not match the configuration.
    #[error(
        "checkpoint {path} does not match the configuration: its {field} is {found}, the \
         configured {field} is {expected} (move the file away or fix the configuration)"
    )]
    CheckpointMismatch {
        /// The file.
        path: PathBuf,
        /// `obs_dim`, `act_dim` or `capacity`.
        field: &'static str,
        /// The configured value.
        expected: usize,
        /// The file's value.
        found: usize,
    },
    /// A checkpoint was asked for but no directory is configured.
    #[error("no checkpoint directory is configured (checkpoint.dir / --checkpoint-dir)")]
    NoCheckpointDir,
    /// The shared-memory ingest could not start.
    #[error("shared-memory ingest: {0}")]
    Shm(#[from] acrnav_proto::shm::ShmError),
    /// TLS, the token or a side listener could not be set up.
    #[error(transparent)]
    Ops(#[from] acrnav_ops::OpsError),
    /// A background task or thread panicked or was cancelled.
    #[error("{what} failed: {reason}")]
    Task {
        /// The task.
        what: &'static str,
        /// The panic message or cancellation.
        reason: String,
    },
}
