//! Validation of incoming transitions, from gRPC ([`transitions_ref`]) or shared memory
//! ([`ShmScratch::unpack`](crate::shm::ShmScratch::unpack)), before they reach a replay buffer.
//!
//! Checks run in this order, and the first failure is reported: declared dimensions equal the
//! expected ones, `count > 0`, `count <= max_count`, every column holds `count × dim` values,
//! every float is finite (and, for shared memory, every flag is 0 or 1), every episode summary
//! has a known outcome and a finite return, and (gRPC) `actor_id` is at most
//! [`MAX_ACTOR_ID_BYTES`] long. Validation never panics, whatever the input.

use acrnav_replay::TransitionsRef;

use crate::v1;

/// The longest `actor_id` a [`v1::TransitionBatch`] may carry, in bytes (the replay server keeps
/// every actor id it accepts in its monitoring, so an unbounded one would be unbounded memory).
pub const MAX_ACTOR_ID_BYTES: usize = 128;

/// What is wrong with a batch of transitions; every variant names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A declared dimension differs from the receiver's.
    #[error("field `{field}` is {got}, expected {expected}")]
    Dimension {
        /// `obs_dim` or `act_dim`.
        field: &'static str,
        /// The receiver's dimension.
        expected: u64,
        /// The declared one.
        got: u64,
    },
    /// `count` is 0.
    #[error("field `{field}` is 0: a batch needs at least one transition")]
    Empty {
        /// `count`.
        field: &'static str,
    },
    /// `count` exceeds the receiver's limit.
    #[error("field `{field}` is {got}, more than the maximum of {max} transitions per batch")]
    TooLarge {
        /// `count`.
        field: &'static str,
        /// The declared count.
        got: u64,
        /// The receiver's limit.
        max: u64,
    },
    /// A column whose length is not `count × dim`.
    #[error("field `{field}` has {got} values, expected {expected} (count = {count})")]
    Length {
        /// The column: `obs`, `actions`, `rewards`, `next_obs`, `terminated`, `truncated`, or
        /// `payload` (shared-memory rows).
        field: &'static str,
        /// `count × dim`.
        expected: u64,
        /// The column's length.
        got: u64,
        /// The declared count.
        count: u64,
    },
    /// A NaN or infinity.
    #[error("field `{field}` holds non-finite value {value} at index {index} (row {row})")]
    NonFinite {
        /// The column (`obs`, `actions`, `rewards`, `next_obs`, `episodes.episode_return`).
        field: &'static str,
        /// Index in the column's flat values.
        index: usize,
        /// The transition (or episode) holding it.
        row: usize,
        /// The value.
        value: f32,
    },
    /// A shared-memory flag that is neither 0.0 nor 1.0.
    #[error("field `{field}` is {value} in row {row}, expected 0 or 1")]
    Flag {
        /// `terminated` or `truncated`.
        field: &'static str,
        /// The transition.
        row: usize,
        /// The value.
        value: f32,
    },
    /// A string longer than the receiver accepts.
    #[error("field `{field}` is {got} bytes long, more than the maximum of {max}")]
    TooLong {
        /// `actor_id`.
        field: &'static str,
        /// Its length in bytes.
        got: u64,
        /// The limit.
        max: u64,
    },
    /// An episode summary with an outcome outside the `Outcome` enum.
    #[error("field `episodes.outcome` is {value} in episode {index}, not a known Outcome")]
    Outcome {
        /// The episode's index in `episodes`.
        index: usize,
        /// The raw enum value.
        value: i32,
    },
}

impl ValidationError {
    /// The field the error is about.
    pub fn field(&self) -> &'static str {
        match self {
            Self::Dimension { field, .. }
            | Self::Empty { field }
            | Self::TooLarge { field, .. }
            | Self::Length { field, .. }
            | Self::NonFinite { field, .. }
            | Self::Flag { field, .. }
            | Self::TooLong { field, .. } => field,
            Self::Outcome { .. } => "episodes.outcome",
        }
    }
}

/// The gRPC status for a rejected batch: `INVALID_ARGUMENT` with the error's text.
pub fn to_status(e: &ValidationError) -> tonic::Status {
    tonic::Status::invalid_argument(format!("invalid TransitionBatch: {e}"))
}

/// Checks the declared dimensions against the expected ones.
pub fn dims(
    obs_dim: u64,
    act_dim: u64,
    expected_obs: usize,
    expected_act: usize,
) -> Result<(), ValidationError> {
    for (field, expected, got) in [
        ("obs_dim", expected_obs, obs_dim),
        ("act_dim", expected_act, act_dim),
    ] {
        if expected as u64 != got {
            return Err(ValidationError::Dimension {
                field,
                expected: expected as u64,
                got,
            });
        }
    }
    Ok(())
}

/// Checks `0 < count <= max_count`.
pub fn count(count: u64, max_count: usize) -> Result<usize, ValidationError> {
    if count == 0 {
        return Err(ValidationError::Empty { field: "count" });
    }
    if count > max_count as u64 {
        return Err(ValidationError::TooLarge {
            field: "count",
            got: count,
            max: max_count as u64,
        });
    }
    // count <= max_count, a usize.
    Ok(count as usize)
}

/// Checks that a column holds `count × width` values.
pub fn length(
    field: &'static str,
    got: usize,
    count: usize,
    width: usize,
) -> Result<(), ValidationError> {
    let expected = (count as u64).saturating_mul(width as u64);
    if got as u64 != expected {
        return Err(ValidationError::Length {
            field,
            expected,
            got: got as u64,
            count: count as u64,
        });
    }
    Ok(())
}

/// Checks that every value of a column of rows of `width` floats is finite.
pub fn finite(field: &'static str, values: &[f32], width: usize) -> Result<(), ValidationError> {
    match values.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ValidationError::NonFinite {
            field,
            index,
            row: index / width.max(1),
            value: values[index],
        }),
    }
}

/// Checks the episode summaries of a batch: known outcomes, finite returns.
pub fn episodes(episodes: &[v1::EpisodeSummary]) -> Result<(), ValidationError> {
    for (index, e) in episodes.iter().enumerate() {
        if v1::Outcome::try_from(e.outcome).is_err() {
            return Err(ValidationError::Outcome {
                index,
                value: e.outcome,
            });
        }
        if !e.episode_return.is_finite() {
            return Err(ValidationError::NonFinite {
                field: "episodes.episode_return",
                index,
                row: index,
                value: e.episode_return,
            });
        }
    }
    Ok(())
}

/// Validates a received [`v1::TransitionBatch`] against the receiver's dimensions and batch-size
/// limit, and borrows its columns as a [`TransitionsRef`] ready for
/// [`ReplayBuffer::push_batch`](acrnav_replay::ReplayBuffer::push_batch).
///
/// Checks, in order: `obs_dim`, `act_dim`, `count > 0`, `count <= max_count`, the lengths of
/// `obs`, `actions`, `rewards`, `next_obs`, `terminated`, `truncated`, finiteness of the four
/// float columns, the `episodes`, then the length of `actor_id` (at most [`MAX_ACTOR_ID_BYTES`]).
pub fn transitions_ref(
    b: &v1::TransitionBatch,
    obs_dim: usize,
    act_dim: usize,
    max_count: usize,
) -> Result<TransitionsRef<'_>, ValidationError> {
    dims(u64::from(b.obs_dim), u64::from(b.act_dim), obs_dim, act_dim)?;
    let n = count(u64::from(b.count), max_count)?;
    length("obs", b.obs.len(), n, obs_dim)?;
    length("actions", b.actions.len(), n, act_dim)?;
    length("rewards", b.rewards.len(), n, 1)?;
    length("next_obs", b.next_obs.len(), n, obs_dim)?;
    length("terminated", b.terminated.len(), n, 1)?;
    length("truncated", b.truncated.len(), n, 1)?;
    finite("obs", &b.obs, obs_dim)?;
    finite("actions", &b.actions, act_dim)?;
    finite("rewards", &b.rewards, 1)?;
    finite("next_obs", &b.next_obs, obs_dim)?;
    episodes(&b.episodes)?;
    if b.actor_id.len() > MAX_ACTOR_ID_BYTES {
        return Err(ValidationError::TooLong {
            field: "actor_id",
            got: b.actor_id.len() as u64,
            max: MAX_ACTOR_ID_BYTES as u64,
        });
    }
    Ok(TransitionsRef {
        obs: &b.obs,
        actions: &b.actions,
        rewards: &b.rewards,
        next_obs: &b.next_obs,
        terminated: &b.terminated,
        truncated: &b.truncated,
    })
}
