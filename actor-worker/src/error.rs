//! The actor's error: what [`crate::run`] and [`crate::WorkerArgs::to_config`] return.

use acrnav_learner::LearnerError;
use acrnav_ops::OpsError;
use acrnav_proto::shm::ShmError;
use acrnav_sim::SimError;

/// Why the actor could not start or stopped with an error; each variant names what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The configuration does not fit together (the message says how).
    #[error("{0}")]
    Config(String),
    /// The training config, the environments or a step failed; `what` says which.
    #[error("{what}: {source}")]
    Learner {
        /// What was being done.
        what: &'static str,
        /// The learner library's error.
        source: LearnerError,
    },
    /// The scenario could not be loaded.
    #[error("loading scenario {scenario}: {source}")]
    Scenario {
        /// The scenario's name or file.
        scenario: String,
        /// The simulator's error (names the file and the field).
        source: SimError,
    },
    /// A shared-memory service could not be opened.
    #[error("opening the shared-memory {what} service: {source}")]
    Shm {
        /// `transitions` or `policy`.
        what: &'static str,
        /// iceoryx2's error.
        source: ShmError,
    },
    /// The replay-server stores transitions of another shape than this actor makes: every
    /// batch would be refused, so the actor stops instead of retrying.
    #[error(transparent)]
    Layout(acrnav_ops::connect::ShapeMismatch),
    /// TLS, the token, a listener or the monitoring server failed.
    #[error(transparent)]
    Ops(#[from] OpsError),
    /// A thread or stream panicked, stopped early or could not start.
    #[error("{what} failed: {reason}")]
    Task {
        /// The thread or stream.
        what: &'static str,
        /// The panic, the early stop or the OS error.
        reason: String,
    },
}

/// `LearnerError` with what was being done: `result.map_err(learner("..."))`.
pub(crate) fn learner(what: &'static str) -> impl FnOnce(LearnerError) -> ActorError {
    move |source| ActorError::Learner { what, source }
}
