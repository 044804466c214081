//! The replay buffer: preallocated flat columns, validated batch insertion, FIFO ring overwrite.

use std::fmt;

use crate::error::ReplayError;

/// The capacity the trainers use unless configured otherwise (two million transitions).
pub const DEFAULT_CAPACITY: usize = 2_000_000;

/// A batch of `n` transitions to insert, as borrowed flat row-major slices.
///
/// `n` is `rewards.len()`; `obs` and `next_obs` must hold `n × obs_dim` floats (transition `i` at
/// `i*obs_dim..(i+1)*obs_dim`), `actions` `n × act_dim`, `terminated` and `truncated` `n` flags.
///
/// A transition with both `terminated` and `truncated` set is accepted and stored as terminated
/// only (`truncated` cleared), as in Gymnasium, where termination takes precedence: the episode
/// ended in a terminal state, so its value must not be bootstrapped.
#[derive(Debug, Clone, Copy)]
pub struct TransitionsRef<'a> {
    /// Observations `s`, `n × obs_dim`.
    pub obs: &'a [f32],
    /// Actions `a`, `n × act_dim`.
    pub actions: &'a [f32],
    /// Rewards `r`, `n`; its length is the batch size.
    pub rewards: &'a [f32],
    /// Next observations `s'`, `n × obs_dim`.
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state at `s'` (collision, goal): no bootstrap.
    pub terminated: &'a [bool],
    /// The episode was cut off at `s'` (time limit): bootstrap from `s'` as usual.
    pub truncated: &'a [bool],
}

impl TransitionsRef<'_> {
    /// The batch size `n` (`rewards.len()`).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the batch holds no transition.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Checks every length against `n` and the dimensions, then that `n > 0`, then that every
    /// float is finite; returns `n`.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<usize, ReplayError> {
        let n = self.rewards.len();
        let lengths: [(&'static str, usize, usize); 5] = [
            ("obs", self.obs.len(), n.saturating_mul(obs_dim)),
            ("actions", self.actions.len(), n.saturating_mul(act_dim)),
            ("next_obs", self.next_obs.len(), n.saturating_mul(obs_dim)),
            ("terminated", self.terminated.len(), n),
            ("truncated", self.truncated.len(), n),
        ];
        for (field, got, expected) in lengths {
            if got != expected {
                return Err(ReplayError::LengthMismatch {
                    field,
                    expected,
                    got,
                    n,
                });
            }
        }
        if n == 0 {
            return Err(ReplayError::EmptyBatch);
        }
        let floats: [(&'static str, &[f32], usize); 4] = [
            ("obs", self.obs, obs_dim),
            ("actions", self.actions, act_dim),
            ("rewards", self.rewards, 1),
            ("next_obs", self.next_obs, obs_dim),
        ];
        for (field, values, width) in floats {
            if let Some(index) = values.iter().position(|x| !x.is_finite()) {
                return Err(ReplayError::NonFinite {
                    field,
                    index,
                    row: index / width,
                    value: values[index],
                });
            }
        }
        Ok(n)
    }
}

/// Owned, growable columns of transitions: the counterpart of [`TransitionsRef`] for code that
/// gathers rows before handing them on (an actor's pending batch, the rollout's n-step output,
/// the shared-memory subscriber's unpacked rows). [`clear`](Self::clear) keeps the allocations.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransitionColumns {
    /// Observations, `len × obs_dim`.
    pub obs: Vec<f32>,
    /// Actions, `len × act_dim`.
    pub actions: Vec<f32>,
    /// Rewards, `len`.
    pub rewards: Vec<f32>,
    /// Next observations, `len × obs_dim`.
    pub next_obs: Vec<f32>,
    /// Terminal flags, `len`.
    pub terminated: Vec<bool>,
    /// Time-limit flags, `len`.
    pub truncated: Vec<bool>,
}

impl TransitionColumns {
    /// Empty columns with room for `rows` transitions.
    pub fn with_capacity(rows: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs: Vec::with_capacity(rows * obs_dim),
            actions: Vec::with_capacity(rows * act_dim),
            rewards: Vec::with_capacity(rows),
            next_obs: Vec::with_capacity(rows * obs_dim),
            terminated: Vec::with_capacity(rows),
            truncated: Vec::with_capacity(rows),
        }
    }

    /// Transitions held (`rewards.len()`).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// No transitions held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Empties every column, keeping the allocations.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.next_obs.clear();
        self.terminated.clear();
        self.truncated.clear();
    }

    /// Appends one transition.
    pub fn push(&mut self, t: TransitionView<'_>) {
        self.obs.extend_from_slice(t.obs);
        self.actions.extend_from_slice(t.action);
        self.rewards.push(t.reward);
        self.next_obs.extend_from_slice(t.next_obs);
        self.terminated.push(t.terminated);
        self.truncated.push(t.truncated);
    }

    /// Appends a batch.
    pub fn extend(&mut self, t: &TransitionsRef<'_>) {
        self.obs.extend_from_slice(t.obs);
        self.actions.extend_from_slice(t.actions);
        self.rewards.extend_from_slice(t.rewards);
        self.next_obs.extend_from_slice(t.next_obs);
        self.terminated.extend_from_slice(t.terminated);
        self.truncated.extend_from_slice(t.truncated);
    }

    /// The columns, borrowed.
    pub fn view(&self) -> TransitionsRef<'_> {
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

impl From<&TransitionsRef<'_>> for TransitionColumns {
    fn from(t: &TransitionsRef<'_>) -> Self {
        let mut c = Self::default();
        c.extend(t);
        c
    }
}

/// One stored transition, borrowed from the buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionView<'a> {
    /// Observation `s`, `obs_dim` floats.
    pub obs: &'a [f32],
    /// Action `a`, `act_dim` floats.
    pub action: &'a [f32],
    /// Reward `r`.
    pub reward: f32,
    /// Next observation `s'`, `obs_dim` floats.
    pub next_obs: &'a [f32],
    /// Terminal at `s'`.
    pub terminated: bool,
    /// Cut off at `s'` (never set together with `terminated`).
    pub truncated: bool,
}

/// A fixed-capacity FIFO store of transitions in preallocated flat columns.
///
/// Insertion ([`push_batch`](Self::push_batch), [`push`](Self::push)) writes at a ring cursor and
/// overwrites the oldest transition once full; it never allocates. Occupied slots are always
/// `0..len()`; once full, the oldest transition is at slot [`cursor`](Self::cursor).
#[derive(Clone)]
pub struct ReplayBuffer {
    pub(crate) capacity: usize,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) len: usize,
    pub(crate) cursor: usize,
    pub(crate) total_inserted: u64,
    pub(crate) obs: Vec<f32>,
    pub(crate) actions: Vec<f32>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) terminated: Vec<u8>,
    pub(crate) truncated: Vec<u8>,
}

impl fmt::Debug for ReplayBuffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ReplayBuffer")
            .field("capacity", &self.capacity)
            .field("obs_dim", &self.obs_dim)
            .field("act_dim", &self.act_dim)
            .field("len", &self.len)
            .field("cursor", &self.cursor)
            .field("total_inserted", &self.total_inserted)
            .finish_non_exhaustive()
    }
}

/// Storage bytes of one slot for the given dimensions.
pub(crate) fn slot_bytes(obs_dim: usize, act_dim: usize) -> Option<usize> {
    let floats = obs_dim
        .checked_mul(2)?
        .checked_add(act_dim)?
        .checked_add(1)?;
    floats.checked_mul(size_of::<f32>())?.checked_add(2)
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions with observations of `obs_dim` floats and actions
    /// of `act_dim` floats. All storage is allocated here, zeroed (so untouched pages stay lazy).
    ///
    /// Errors: [`ReplayError::ZeroSize`] if any argument is 0, [`ReplayError::TooLarge`] if the
    /// storage size overflows.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self, ReplayError> {
        for (what, value) in [
            ("capacity", capacity),
            ("obs_dim", obs_dim),
            ("act_dim", act_dim),
        ] {
            if value == 0 {
                return Err(ReplayError::ZeroSize { what });
            }
        }
        let too_large = ReplayError::TooLarge {
            capacity,
            obs_dim,
            act_dim,
        };
        let fits = slot_bytes(obs_dim, act_dim)
            .and_then(|b| b.checked_mul(capacity))
            .is_some_and(|total| total <= isize::MAX as usize);
        if !fits {
            return Err(too_large);
        }
        Ok(Self {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            cursor: 0,
            total_inserted: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0; capacity],
            truncated: vec![0; capacity],
        })
    }

    /// Number of transitions stored, `min(total_inserted, capacity)`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no transition is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum number of transitions stored.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Whether the buffer is full (the next insertion overwrites the oldest transition).
    pub fn is_full(&self) -> bool {
        self.len == self.capacity
    }

    /// Number of transitions ever inserted, overwritten ones included.
    pub fn total_inserted(&self) -> u64 {
        self.total_inserted
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Floats per action.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The slot the next transition is written to (`total_inserted % capacity`); once full, the
    /// slot of the oldest transition.
    pub fn cursor(&self) -> usize {
        self.cursor
    }

    /// Storage bytes of one slot: `4 × (2·obs_dim + act_dim + 1)` for the float columns plus one
    /// byte each for `terminated` and `truncated` (366 bytes for obs_dim 44, act_dim 2).
    pub fn bytes_per_transition(&self) -> usize {
        // Cannot overflow: checked in `new`.
        slot_bytes(self.obs_dim, self.act_dim).unwrap_or(usize::MAX)
    }

    /// Inserts `t.len()` transitions in order, overwriting the oldest when full, and returns how
    /// many were inserted. If the batch is larger than the capacity, only its last `capacity`
    /// transitions remain, exactly as if they had been pushed one at a time.
    ///
    /// Everything is validated first (see [`TransitionsRef::validate`]): lengths, `n > 0`,
    /// finiteness. On error nothing is written. Both flags set is stored as terminated only.
    pub fn push_batch(&mut self, t: TransitionsRef<'_>) -> Result<usize, ReplayError> {
        let n = t.validate(self.obs_dim, self.act_dim)?;
        let cap = self.capacity;
        // Transitions before `skip` would be overwritten by later ones of the same batch.
        let skip = n.saturating_sub(cap);
        let mut slot = (self.cursor + skip % cap) % cap;
        let mut i = skip;
        while i < n {
            let k = (cap - slot).min(n - i);
            self.write_rows(slot, &t, i, k);
            i += k;
            slot = (slot + k) % cap;
        }
        self.cursor = slot;
        self.len = (self.len + n).min(cap);
        self.total_inserted += n as u64;
        Ok(n)
    }

    /// Inserts one transition; see [`push_batch`](Self::push_batch).
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<(), ReplayError> {
        self.push_batch(TransitionsRef {
            obs,
            actions: action,
            rewards: std::slice::from_ref(&reward),
            next_obs,
            terminated: std::slice::from_ref(&terminated),
            truncated: std::slice::from_ref(&truncated),
        })
        .map(|_| ())
    }

    /// Copies transitions `i..i + k` of `t` to slots `slot..slot + k` (no wrap inside).
    fn write_rows(&mut self, slot: usize, t: &TransitionsRef<'_>, i: usize, k: usize) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        self.obs[slot * od..(slot + k) * od].copy_from_slice(&t.obs[i * od..(i + k) * od]);
        self.next_obs[slot * od..(slot + k) * od]
            .copy_from_slice(&t.next_obs[i * od..(i + k) * od]);
        self.actions[slot * ad..(slot + k) * ad].copy_from_slice(&t.actions[i * ad..(i + k) * ad]);
        self.rewards[slot..slot + k].copy_from_slice(&t.rewards[i..i + k]);
        let flags = t.terminated[i..i + k].iter().zip(&t.truncated[i..i + k]);
        let dst = self.terminated[slot..slot + k]
            .iter_mut()
            .zip(&mut self.truncated[slot..slot + k]);
        for ((te, tr), (&term, &trunc)) in dst.zip(flags) {
            *te = u8::from(term);
            *tr = u8::from(trunc && !term);
        }
    }

    /// The transition in storage slot `slot` (`0..len()`), or `None` if the slot is unoccupied.
    pub fn slot(&self, slot: usize) -> Option<TransitionView<'_>> {
        if slot >= self.len {
            return None;
        }
        let (od, ad) = (self.obs_dim, self.act_dim);
        Some(TransitionView {
            obs: &self.obs[slot * od..(slot + 1) * od],
            action: &self.actions[slot * ad..(slot + 1) * ad],
            reward: self.rewards[slot],
            next_obs: &self.next_obs[slot * od..(slot + 1) * od],
            terminated: self.terminated[slot] != 0,
            truncated: self.truncated[slot] != 0,
        })
    }

    /// The `age`-th stored transition in insertion order (0 is the oldest, `len() - 1` the newest).
    pub fn get(&self, age: usize) -> Option<TransitionView<'_>> {
        if age >= self.len {
            return None;
        }
        let oldest = if self.is_full() { self.cursor } else { 0 };
        self.slot((oldest + age) % self.capacity)
    }

    /// The stored transitions, oldest first.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = TransitionView<'_>> + '_ {
        (0..self.len).map(|age| self.get(age).expect("age < len"))
    }
}
