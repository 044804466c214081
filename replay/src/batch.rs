//! Sampled mini-batches and uniform sampling with replacement.

use rand::Rng;

use crate::buffer::ReplayBuffer;
use crate::error::ReplayError;

/// A mini-batch of `size` transitions in flat row-major columns, reused across samples.
///
/// Row `b` of `obs` is `obs[b*obs_dim..(b+1)*obs_dim]`, likewise `next_obs` and `actions`.
///
/// **TD target:** use only `terminated` as the done mask,
/// `y = r + γ · (1 − terminated) · Q'(s', a')`. `truncated` (a time limit cut the episode) is
/// informational, for episode-boundary bookkeeping; a truncated transition must still be
/// bootstrapped. The two are never both 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Number of transitions.
    pub size: usize,
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action.
    pub act_dim: usize,
    /// Observations `s`, `size × obs_dim`.
    pub obs: Vec<f32>,
    /// Actions `a`, `size × act_dim`.
    pub actions: Vec<f32>,
    /// Rewards `r`, `size`.
    pub rewards: Vec<f32>,
    /// Next observations `s'`, `size × obs_dim`.
    pub next_obs: Vec<f32>,
    /// 1.0 where `s'` is terminal, else 0.0: the TD target's done mask.
    pub terminated: Vec<f32>,
    /// 1.0 where the episode was cut off at `s'` (time limit), else 0.0; not a done mask.
    pub truncated: Vec<f32>,
}

impl Batch {
    /// A zeroed batch of `size` transitions of the given dimensions.
    pub fn new(size: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            size,
            obs_dim,
            act_dim,
            obs: vec![0.0; size * obs_dim],
            actions: vec![0.0; size * act_dim],
            rewards: vec![0.0; size],
            next_obs: vec![0.0; size * obs_dim],
            terminated: vec![0.0; size],
            truncated: vec![0.0; size],
        }
    }

    /// Makes the column lengths match `size` and the dimensions (a no-op, without allocation,
    /// when they already do).
    fn fit(&mut self) {
        let (n, od, ad) = (self.size, self.obs_dim, self.act_dim);
        self.obs.resize(n * od, 0.0);
        self.actions.resize(n * ad, 0.0);
        self.rewards.resize(n, 0.0);
        self.next_obs.resize(n * od, 0.0);
        self.terminated.resize(n, 0.0);
        self.truncated.resize(n, 0.0);
    }
}

impl ReplayBuffer {
    /// Fills `batch` with `batch.size` transitions drawn uniformly with replacement from the
    /// stored ones. Each index is drawn as `rng.random_range(0..len as u64)`, so the same buffer
    /// contents and rng state give the same batch. Does not allocate when the batch's columns
    /// already have the right lengths (they are resized if `size` was changed).
    ///
    /// Errors: [`ReplayError::EmptyBuffer`], [`ReplayError::ZeroSize`] for `batch.size == 0`,
    /// [`ReplayError::BatchShape`] if the batch's dimensions differ from the buffer's.
    pub fn sample_into(
        &self,
        batch: &mut Batch,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<(), ReplayError> {
        if self.is_empty() {
            return Err(ReplayError::EmptyBuffer);
        }
        if batch.size == 0 {
            return Err(ReplayError::ZeroSize { what: "batch size" });
        }
        for (field, expected, got) in [
            ("obs_dim", self.obs_dim, batch.obs_dim),
            ("act_dim", self.act_dim, batch.act_dim),
        ] {
            if expected != got {
                return Err(ReplayError::BatchShape {
                    field,
                    expected,
                    got,
                });
            }
        }
        batch.fit();
        let (od, ad) = (self.obs_dim, self.act_dim);
        let len = self.len as u64;
        let rows = batch
            .obs
            .chunks_exact_mut(od)
            .zip(batch.next_obs.chunks_exact_mut(od))
            .zip(batch.actions.chunks_exact_mut(ad))
            .zip(batch.rewards.iter_mut())
            .zip(batch.terminated.iter_mut().zip(batch.truncated.iter_mut()));
        for ((((obs, next_obs), action), reward), (terminated, truncated)) in rows {
            let i = rng.random_range(0..len) as usize;
            obs.copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            next_obs.copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            action.copy_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            *reward = self.rewards[i];
            *terminated = f32::from(self.terminated[i]);
            *truncated = f32::from(self.truncated[i]);
        }
        Ok(())
    }

    /// A new batch of `size` transitions drawn uniformly with replacement; see
    /// [`sample_into`](Self::sample_into), which reuses a batch and is the one for hot loops.
    pub fn sample(&self, size: usize, rng: &mut (impl Rng + ?Sized)) -> Result<Batch, ReplayError> {
        if self.is_empty() {
            return Err(ReplayError::EmptyBuffer);
        }
        let mut batch = Batch::new(size, self.obs_dim, self.act_dim);
        self.sample_into(&mut batch, rng)?;
        Ok(batch)
    }
}
