//! N environments stepped together with automatic reset, the shape the actors consume.
//!
//! After [`VecEnv::step`], `observations` holds each environment's next observation; for an
//! environment whose episode just ended it is the first observation of its new episode, and the
//! last observation of the ended episode is in `final_observations` (needed to bootstrap a
//! truncated episode).

use std::sync::Arc;

use rayon::prelude::*;

use crate::config::EnvConfig;
use crate::env::{Action, NavEnv, StepInfo, mix_seed};
use crate::error::{Result, SimError};
use crate::geometry::Real;
use crate::scenario::Scenario;

/// One environment's share of a batch step, as the zipped iterators hand it over:
/// environment, its action, observation row, final-observation row, (reward, (terminated,
/// truncated)), info.
type Slot<'a> = (
    (
        (
            ((&'a mut NavEnv, &'a [Real]), &'a mut [Real]),
            &'a mut [Real],
        ),
        (&'a mut Real, (&'a mut bool, &'a mut bool)),
    ),
    &'a mut StepInfo,
);

/// A batch of environments.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<NavEnv>,
    obs_dim: usize,
    parallel: bool,
    /// `n * obs_dim` next observations (post-reset for finished environments).
    pub observations: Vec<Real>,
    /// `n * obs_dim` last observations of finished episodes (rows of unfinished ones are stale).
    pub final_observations: Vec<Real>,
    /// Rewards of the last step.
    pub rewards: Vec<Real>,
    /// Terminated flags of the last step.
    pub terminated: Vec<bool>,
    /// Truncated flags of the last step.
    pub truncated: Vec<bool>,
    /// Infos of the last step (for finished environments: the final step of the episode).
    pub infos: Vec<StepInfo>,
}

impl VecEnv {
    /// `n` environments of one scenario; environment `i` is seeded from `(seed, i)`.
    /// `parallel` steps them on the rayon thread pool.
    #[allow(
        clippy::needless_pass_by_value,
        reason = "owned Arcs, as NavEnv::new takes them; callers hand theirs over"
    )]
    pub fn new(
        scenario: Arc<Scenario>,
        config: Arc<EnvConfig>,
        n: usize,
        seed: u64,
        parallel: bool,
    ) -> Result<Self> {
        if n == 0 {
            return Err(SimError::InvalidAction(
                "a VecEnv needs at least one environment".into(),
            ));
        }
        let envs = (0..n)
            .map(|i| {
                NavEnv::new(
                    scenario.clone(),
                    config.clone(),
                    mix_seed(seed ^ (i as u64).wrapping_mul(0x5851_F42D)),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let obs_dim = envs[0].obs_dim();
        let mut observations = vec![0.0; n * obs_dim];
        for (env, row) in envs.iter().zip(observations.chunks_mut(obs_dim)) {
            env.observe(row);
        }
        let infos = envs.iter().map(|e| e.info().clone()).collect();
        Ok(Self {
            envs,
            obs_dim,
            parallel,
            final_observations: observations.clone(),
            observations,
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            infos,
        })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: a `VecEnv` holds at least one environment.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The environments.
    pub fn envs(&self) -> &[NavEnv] {
        &self.envs
    }

    /// Steps every environment with `actions` (`n * 2` values: v, omega per environment),
    /// resetting those whose episode ended.
    pub fn step(&mut self, actions: &[Real]) -> Result<()> {
        if actions.len() != 2 * self.envs.len() {
            return Err(SimError::InvalidAction(format!(
                "expected {} values (2 per environment), got {}",
                2 * self.envs.len(),
                actions.len()
            )));
        }
        let dim = self.obs_dim;
        let work = |(((((env, a), obs), fin), (r, (te, tr))), info): Slot<'_>| -> Result<()> {
            let step = env.step(Action {
                v: a[0],
                omega: a[1],
            })?;
            *r = step.reward;
            *te = step.terminated;
            *tr = step.truncated;
            *info = step.info;
            if step.terminated || step.truncated {
                env.observe(fin);
                env.reset()?;
            }
            env.observe(obs);
            Ok(())
        };
        let flags = self
            .rewards
            .iter_mut()
            .zip(self.terminated.iter_mut().zip(self.truncated.iter_mut()));
        if self.parallel {
            let flags: Vec<_> = flags.collect();
            self.envs
                .par_iter_mut()
                .zip(actions.par_chunks(2))
                .zip(self.observations.par_chunks_mut(dim))
                .zip(self.final_observations.par_chunks_mut(dim))
                .zip(flags.into_par_iter())
                .zip(self.infos.par_iter_mut())
                .try_for_each(work)
        } else {
            self.envs
                .iter_mut()
                .zip(actions.chunks(2))
                .zip(self.observations.chunks_mut(dim))
                .zip(self.final_observations.chunks_mut(dim))
                .zip(flags)
                .zip(self.infos.iter_mut())
                .try_for_each(work)
        }
    }
}
