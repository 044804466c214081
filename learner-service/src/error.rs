//! The learner service's error: what [`crate::run`] and [`crate::LearnerArgs::to_config`] return.

use std::path::PathBuf;

use acrnav_learner::LearnerError;
use acrnav_learner::fsio::FsError;
use acrnav_ops::OpsError;
use acrnav_proto::shm::ShmError;

/// Why the learner could not start or stopped with an error; each variant names what it was
/// doing and, where there is one, the file.
#[derive(Debug, thiserror::Error)]
pub enum LearnerServiceError {
    /// A flag is out of range (the message names it).
    #[error("{0}")]
    Config(String),
    /// The training config, an agent operation or a checkpoint failed; `what` says which.
    #[error("{what}: {source}")]
    Learner {
        /// What was being done.
        what: String,
        /// The learner library's error.
        source: LearnerError,
    },
    /// A file could not be opened, read or written.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A JSON state file could not be parsed.
    #[error("parsing {}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// A durable write or a checkpoint folder failed (the error names the file).
    #[error(transparent)]
    Fs(#[from] FsError),
    /// The shared-memory policy service could not be opened or written.
    #[error("shared-memory policy service: {0}")]
    Shm(#[from] ShmError),
    /// TLS, the token, a listener or the gRPC server failed.
    #[error(transparent)]
    Ops(#[from] OpsError),
    /// The replay-server stores transitions of another shape than the training config's: every
    /// batch would be of the wrong width, so the learner stops instead of counting them.
    #[error(transparent)]
    Layout(acrnav_ops::connect::ShapeMismatch),
    /// A background task or thread panicked or was cancelled.
    #[error("{what} failed: {reason}")]
    Task {
        /// The task.
        what: &'static str,
        /// The panic message or cancellation.
        reason: String,
    },
}

/// `LearnerError` with what was being done: `result.map_err(learner("loading ..."))`. The
/// message is allocated only on the error path (the update thread maps every publish's result).
pub(crate) fn learner(what: &'static str) -> impl FnOnce(LearnerError) -> LearnerServiceError {
    move |source| LearnerServiceError::Learner {
        what: what.to_owned(),
        source,
    }
}
