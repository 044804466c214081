//! Conversions between the wire messages and the replay crate's types, and a builder for
//! [`v1::TransitionBatch`].
//!
//! - [`v1::SampledBatch`] ⇄ [`Batch`]: [`sampled_from_batch`] (moves the columns, no copy) and
//!   `Batch::try_from(SampledBatch)` (checks the shape, moves the columns).
//! - [`v1::TransitionBatch::from_columns`]: a whole batch from borrowed columns (copied).
//! - [`TransitionBatchBuilder`]: rows appended one at a time, then [`finish`](TransitionBatchBuilder::finish)ed.

use acrnav_replay::{Batch, TransitionsRef};

use crate::v1;
use crate::validate::{self, ValidationError};

/// A [`v1::SampledBatch`] holding `batch`'s columns (moved, not copied) and the server's insert
/// count when it was drawn.
pub fn sampled_from_batch(batch: Batch, total_inserted: u64) -> v1::SampledBatch {
    v1::SampledBatch {
        obs_dim: to_u32(batch.obs_dim),
        act_dim: to_u32(batch.act_dim),
        count: to_u32(batch.size),
        obs: batch.obs,
        actions: batch.actions,
        rewards: batch.rewards,
        next_obs: batch.next_obs,
        terminated: batch.terminated,
        truncated: batch.truncated,
        total_inserted,
    }
}

/// Saturating `usize` → `u32` (dimensions and counts on the wire are `u32`).
fn to_u32(x: usize) -> u32 {
    u32::try_from(x).unwrap_or(u32::MAX)
}

impl From<Batch> for v1::SampledBatch {
    /// [`sampled_from_batch`] with `total_inserted = 0`.
    fn from(batch: Batch) -> Self {
        sampled_from_batch(batch, 0)
    }
}

impl TryFrom<v1::SampledBatch> for Batch {
    type Error = ValidationError;

    /// Checks `count > 0` and every column's length against `count` and the declared dimensions
    /// (`obs_dim`, `act_dim` must be non-zero), then moves the columns into a [`Batch`].
    fn try_from(s: v1::SampledBatch) -> Result<Self, ValidationError> {
        for (field, dim) in [("obs_dim", s.obs_dim), ("act_dim", s.act_dim)] {
            if dim == 0 {
                return Err(ValidationError::Empty { field });
            }
        }
        let n = validate::count(u64::from(s.count), usize::MAX)?;
        let (od, ad) = (s.obs_dim as usize, s.act_dim as usize);
        validate::length("obs", s.obs.len(), n, od)?;
        validate::length("actions", s.actions.len(), n, ad)?;
        validate::length("rewards", s.rewards.len(), n, 1)?;
        validate::length("next_obs", s.next_obs.len(), n, od)?;
        validate::length("terminated", s.terminated.len(), n, 1)?;
        validate::length("truncated", s.truncated.len(), n, 1)?;
        Ok(Batch {
            size: n,
            obs_dim: od,
            act_dim: ad,
            obs: s.obs,
            actions: s.actions,
            rewards: s.rewards,
            next_obs: s.next_obs,
            terminated: s.terminated,
            truncated: s.truncated,
        })
    }
}

impl v1::TransitionBatch {
    /// A batch holding a copy of `t`'s columns, with `count = t.len()`. The lengths are checked
    /// against the dimensions (as [`TransitionsRef::validate`] does, but reported as a
    /// [`ValidationError`]); finiteness is left to the receiver. `actor_id`, `policy_version`,
    /// `seq` and `episodes` are left empty for the caller to fill.
    pub fn from_columns(
        t: TransitionsRef<'_>,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<Self, ValidationError> {
        let n = t.len();
        validate::count(n as u64, u32::MAX as usize)?;
        validate::length("obs", t.obs.len(), n, obs_dim)?;
        validate::length("actions", t.actions.len(), n, act_dim)?;
        validate::length("next_obs", t.next_obs.len(), n, obs_dim)?;
        validate::length("terminated", t.terminated.len(), n, 1)?;
        validate::length("truncated", t.truncated.len(), n, 1)?;
        Ok(Self {
            obs_dim: to_u32(obs_dim),
            act_dim: to_u32(act_dim),
            count: to_u32(n),
            obs: t.obs.to_vec(),
            actions: t.actions.to_vec(),
            rewards: t.rewards.to_vec(),
            next_obs: t.next_obs.to_vec(),
            terminated: t.terminated.to_vec(),
            truncated: t.truncated.to_vec(),
            ..Self::default()
        })
    }

    /// The columns as a [`TransitionsRef`] without any check (see
    /// [`validate::transitions_ref`] for received batches).
    pub fn as_transitions(&self) -> TransitionsRef<'_> {
        TransitionsRef {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            next_obs: &self.next_obs,
            terminated: &self.terminated,
            truncated: &self.truncated,
        }
    }
}

/// Accumulates transitions row by row into the columns of a [`v1::TransitionBatch`].
///
/// [`finish`](Self::finish) hands the columns over and starts a new batch with the same
/// reserved capacity.
#[derive(Debug, Clone)]
pub struct TransitionBatchBuilder {
    obs_dim: usize,
    act_dim: usize,
    reserve: usize,
    batch: v1::TransitionBatch,
}

impl TransitionBatchBuilder {
    /// An empty builder for the given dimensions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self::with_capacity(obs_dim, act_dim, 0)
    }

    /// An empty builder whose columns are reserved for `rows` transitions (again after each
    /// [`finish`](Self::finish)).
    pub fn with_capacity(obs_dim: usize, act_dim: usize, rows: usize) -> Self {
        let mut b = Self {
            obs_dim,
            act_dim,
            reserve: rows,
            batch: v1::TransitionBatch::default(),
        };
        b.reset();
        b
    }

    fn reset(&mut self) {
        let n = self.reserve;
        self.batch = v1::TransitionBatch {
            obs_dim: to_u32(self.obs_dim),
            act_dim: to_u32(self.act_dim),
            obs: Vec::with_capacity(n * self.obs_dim),
            actions: Vec::with_capacity(n * self.act_dim),
            rewards: Vec::with_capacity(n),
            next_obs: Vec::with_capacity(n * self.obs_dim),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            ..v1::TransitionBatch::default()
        };
    }

    /// Appends one transition; the slices must have the builder's dimensions (else nothing is
    /// appended and the offending field is named).
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<(), ValidationError> {
        validate::length("obs", obs.len(), 1, self.obs_dim)?;
        validate::length("actions", action.len(), 1, self.act_dim)?;
        validate::length("next_obs", next_obs.len(), 1, self.obs_dim)?;
        let b = &mut self.batch;
        b.obs.extend_from_slice(obs);
        b.actions.extend_from_slice(action);
        b.rewards.push(reward);
        b.next_obs.extend_from_slice(next_obs);
        b.terminated.push(terminated);
        b.truncated.push(truncated);
        b.count += 1;
        Ok(())
    }

    /// Records an episode that ended within this batch.
    pub fn push_episode(&mut self, episode: v1::EpisodeSummary) {
        self.batch.episodes.push(episode);
    }

    /// Transitions appended since the last [`finish`](Self::finish).
    pub fn len(&self) -> usize {
        self.batch.rewards.len()
    }

    /// Whether no transition was appended since the last [`finish`](Self::finish).
    pub fn is_empty(&self) -> bool {
        self.batch.rewards.is_empty()
    }

    /// The batch built so far, stamped with the sender's id, the acting policy's version and the
    /// sender's sequence number; the builder starts over empty.
    pub fn finish(
        &mut self,
        actor_id: impl Into<String>,
        policy_version: u64,
        seq: u64,
    ) -> v1::TransitionBatch {
        let mut batch = std::mem::take(&mut self.batch);
        self.reset();
        batch.actor_id = actor_id.into();
        batch.policy_version = policy_version;
        batch.seq = seq;
        batch
    }
}
