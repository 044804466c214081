//! The crate's error.

use std::net::SocketAddr;
use std::path::PathBuf;

/// Why an operational setting could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum OpsError {
    /// A file named by a flag or variable could not be read.
    #[error("{what} {}: {source}", path.display())]
    Read {
        /// What the file is (e.g. `--tls-cert`).
        what: String,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A setting is present but unusable; the message names it.
    #[error("{0}")]
    Invalid(String),
    /// TLS could not be set up from the given PEM files.
    #[error("TLS: {what}: {reason}")]
    Tls {
        /// Which side and files.
        what: String,
        /// tonic's / rustls' error.
        reason: String,
    },
    /// A side listener could not be bound.
    #[error("binding {flag} {addr}: {source}")]
    Bind {
        /// The flag that asked for it.
        flag: &'static str,
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A server address is not a valid URI.
    #[error("invalid server address `{addr}`: {reason}")]
    InvalidAddress {
        /// The address given.
        addr: String,
        /// The parser's error.
        reason: String,
    },
    /// An I/O operation on a listener or socket failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file could not be written durably (the error names the file).
    #[error("writing {what}: {source}")]
    Write {
        /// What the file is.
        what: String,
        /// The durable-write error, with the path.
        source: acrnav_replay::fsio::FsError,
    },
    /// The gRPC server failed.
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The reflection service could not be built.
    #[error("gRPC reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// A server task panicked or was cancelled.
    #[error("{what} failed: {reason}")]
    Task {
        /// The task.
        what: &'static str,
        /// The panic message or cancellation.
        reason: String,
    },
}

/// An error with its sources, `: `-joined (tonic's transport errors hide the cause).
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}
