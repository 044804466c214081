//! Errors of the learner crate.

/// What can go wrong while building, updating, saving or loading an agent.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// A hyperparameter is out of range.
    #[error("config field `{field}`: {message}")]
    Config {
        /// Dotted field path.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A TOML document does not parse into a config (syntax, a wrong type, an unknown key).
    #[error("{origin}: {message}")]
    Parse {
        /// The document: a file path, or what the caller named it.
        origin: String,
        /// The parser's message (line, key and what was expected).
        message: String,
    },
    /// libtorch reported an error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A checkpoint or policy file is missing, corrupt or does not fit this agent.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// A durable write or a checkpoint folder failed ([`crate::fsio`]).
    #[error(transparent)]
    Fs(#[from] acrnav_replay::fsio::FsError),
    /// A batch or observation has the wrong shape or non-finite values.
    #[error("invalid input: {0}")]
    Input(String),
    /// The replay buffer refused a shape, a batch or a sample (its error names which).
    #[error(transparent)]
    Replay(#[from] acrnav_replay::ReplayError),
    /// The simulator refused an action or a scenario (its error names which).
    #[error(transparent)]
    Sim(#[from] acrnav_sim::SimError),
}
