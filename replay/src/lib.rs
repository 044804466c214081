//! `acrnav-replay`: the experience replay buffer of the off-policy learners (TD3, SAC, ACR-TD3).
//!
//! A [`ReplayBuffer`] holds a fixed number of transitions `(s, a, r, s', terminated, truncated)` in
//! storage allocated once, overwrites the oldest transition when full (FIFO ring), samples uniformly
//! with replacement into a reusable [`Batch`], and saves to / loads from an atomic, checksummed,
//! versioned binary checkpoint file. It is used in-process by the trainer now, and is meant to be
//! served by a replay server later; it does not depend on libtorch.
//!
//! `terminated` and `truncated` are kept apart: the TD target uses only `terminated`
//! (`y = r + γ (1 − terminated) Q'(s', a')`); a truncated transition (time limit) must still be
//! bootstrapped. See [`Batch`].
//!
//! # Layout
//! - [`buffer`]: [`ReplayBuffer`] (storage, insertion with validation, FIFO ring, read access) and
//!   [`TransitionsRef`] / [`TransitionView`], the borrowed forms of transitions going in and out,
//!   and [`TransitionColumns`], their owned, growable form.
//! - [`batch`]: [`Batch`], the sampled mini-batch, and uniform sampling.
//! - [`mirror`]: [`Mirror`], a shadow copy brought up to date a bounded number of rows at a
//!   time, so a checkpoint never holds a live buffer's lock for the whole copy or the write.
//! - [`persist`]: `save` / `load` and the file format (version [`persist::FORMAT_VERSION`]).
//! - [`pace`]: [`pace::PacedFile`], a checkpoint written behind at a bounded rate
//!   (`save_paced`), so its writeback does not come in bursts.
//! - [`error`]: [`ReplayError`], one enum for every failure.
//! - [`fsio`]: durable writes (fsync, unique temporary names) and checkpoint sets, for every
//!   crate that keeps files.
//!
//! Storage is column-major by field: `obs` is one flat `Vec<f32>` of `capacity × obs_dim`
//! (row `i` at `i*obs_dim..(i+1)*obs_dim`), likewise `actions` and `next_obs`; `rewards` is
//! `capacity` floats; `terminated` and `truncated` are `capacity` bytes (0 or 1). The columns are
//! zero-allocated, so pages never written stay unbacked. Occupied slots are always `0..len`.
//!
//! # Example
//! ```
//! use acrnav_replay::{Batch, ReplayBuffer, TransitionsRef};
//! use rand::SeedableRng;
//! let mut buf = ReplayBuffer::new(1000, 3, 2).unwrap();
//! buf.push(&[0.0, 1.0, 2.0], &[0.5, -0.5], 1.0, &[1.0, 2.0, 3.0], false, false).unwrap();
//! buf.push_batch(TransitionsRef {
//!     obs: &[0.0; 6],
//!     actions: &[0.0; 4],
//!     rewards: &[0.0, -1.0],
//!     next_obs: &[0.0; 6],
//!     terminated: &[false, true],
//!     truncated: &[true, false],
//! })
//! .unwrap();
//! assert_eq!(buf.len(), 3);
//! let mut rng = rand::rngs::StdRng::seed_from_u64(7);
//! let mut batch = Batch::new(256, 3, 2);
//! buf.sample_into(&mut batch, &mut rng).unwrap();
//! assert_eq!(batch.obs.len(), 256 * 3);
//! ```

pub mod batch;
pub mod buffer;
pub mod error;
pub mod fsio;
pub mod mirror;
pub mod pace;
pub mod persist;

pub use batch::Batch;
pub use buffer::{
    DEFAULT_CAPACITY, ReplayBuffer, TransitionColumns, TransitionView, TransitionsRef,
};
pub use error::ReplayError;
pub use mirror::Mirror;
