//! Errors of the simulator crate.

use std::path::PathBuf;

/// Everything that can go wrong when loading a scenario or configuration, or stepping an environment.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scenario or config file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A TOML document is malformed, has an unknown key, a missing field or a value of the wrong type.
    #[error("{origin}: {message}")]
    Parse {
        /// The file name, or a description such as `built-in scenario env3`.
        origin: String,
        /// The parser's message (names the key, with line and column).
        message: String,
    },
    /// A value parsed but is out of range or inconsistent with the rest of the document.
    #[error("{origin}: field `{field}`: {message}")]
    Invalid {
        /// The file name or description of the document.
        origin: String,
        /// Dotted path of the offending field, e.g. `static[2].radius`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An action with a non-finite component, or a batch of actions of the wrong length.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// Free space for a goal or start could not be found.
    #[error("scenario `{scenario}`: no free position found for the {what} after {tries} tries")]
    NoFreeSpace {
        /// Scenario name.
        scenario: String,
        /// `goal` or `start`.
        what: &'static str,
        /// How many samples were drawn.
        tries: usize,
    },
    /// `step` was called on an environment whose episode has ended; call `reset` first.
    #[error("step called after the episode ended; call reset first")]
    EpisodeOver,
}

/// Shorthand for results of this crate.
pub type Result<T, E = SimError> = std::result::Result<T, E>;

pub(crate) fn invalid(
    origin: &str,
    field: impl Into<String>,
    message: impl Into<String>,
) -> SimError {
    SimError::Invalid {
        origin: origin.to_owned(),
        field: field.into(),
        message: message.into(),
    }
}
