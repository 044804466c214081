//! Errors of the replay crate.

use std::path::PathBuf;

/// Everything that can go wrong when creating, filling, sampling, saving or loading a buffer.
///
/// Every error of [`ReplayBuffer::push_batch`](crate::ReplayBuffer::push_batch) is raised before
/// anything is written: a rejected batch leaves the buffer unchanged.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A capacity, dimension or batch size of zero.
    #[error("invalid replay buffer shape: {what} must be greater than zero")]
    ZeroSize {
        /// `capacity`, `obs_dim`, `act_dim` or `batch size`.
        what: &'static str,
    },
    /// The storage of the requested shape would not fit in the address space.
    #[error(
        "replay buffer too large: {capacity} slots of {obs_dim} observation and {act_dim} action \
         floats exceed the addressable size"
    )]
    TooLarge {
        /// Requested capacity.
        capacity: usize,
        /// Requested observation size.
        obs_dim: usize,
        /// Requested action size.
        act_dim: usize,
    },
    /// A batch with no transitions (`rewards` is empty and every other field is too).
    #[error("empty batch: push_batch needs at least one transition")]
    EmptyBatch,
    /// A field of a [`TransitionsRef`](crate::TransitionsRef) whose length does not match the
    /// batch size `n` (which is `rewards.len()`) and the buffer's dimensions.
    #[error(
        "length mismatch in field `{field}`: expected {expected}, got {got} \
         (batch of n = {n} transitions, n = rewards.len())"
    )]
    LengthMismatch {
        /// The field: `obs`, `actions`, `next_obs`, `terminated` or `truncated`.
        field: &'static str,
        /// `n × dim` (or `n` for the flags).
        expected: usize,
        /// The slice's length.
        got: usize,
        /// The batch size, `rewards.len()`.
        n: usize,
    },
    /// A NaN or infinity in an inserted float field.
    #[error(
        "non-finite value {value} in field `{field}` at index {index} (transition {row} of the batch)"
    )]
    NonFinite {
        /// The field: `obs`, `actions`, `rewards` or `next_obs`.
        field: &'static str,
        /// Index of the first non-finite value in the field's flat slice.
        index: usize,
        /// The transition (row of the batch) holding it.
        row: usize,
        /// The value (NaN, +inf or -inf).
        value: f32,
    },
    /// Sampling was asked of a buffer holding no transition.
    #[error("cannot sample from an empty replay buffer")]
    EmptyBuffer,
    /// A [`Batch`](crate::Batch) whose dimensions differ from the buffer's.
    #[error("batch shape mismatch: batch {field} is {got}, the buffer's is {expected}")]
    BatchShape {
        /// `obs_dim` or `act_dim`.
        field: &'static str,
        /// The buffer's value.
        expected: usize,
        /// The batch's value.
        got: usize,
    },
    /// A checkpoint file could not be created, written, renamed, synced, opened or read.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file (for writes, the temporary file next to the target).
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file does not start with the replay file magic bytes.
    #[error("{path}: not a replay buffer file (bad magic bytes {found:02x?})")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first bytes of the file (zero-padded if shorter than 8).
        found: [u8; 8],
    },
    /// The file is a replay file of a format version this build cannot read.
    #[error(
        "{path}: unsupported replay file format version {found} (this build reads version {supported})"
    )]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads and writes.
        supported: u32,
    },
    /// The file is shorter than its header (or, for the payload, than its header says).
    #[error(
        "{path}: file truncated: the {section} needs {expected} bytes in all, the file has {actual}"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// `header` or `payload`.
        section: &'static str,
        /// Bytes needed up to the end of that section.
        expected: u64,
        /// The file's size.
        actual: u64,
    },
    /// The file's header or payload is inconsistent, fails its checksum, or has trailing bytes.
    #[error("{path}: corrupt replay file: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A durable write failed ([`crate::fsio`]).
    #[error(transparent)]
    Fs(#[from] crate::fsio::FsError),
}
