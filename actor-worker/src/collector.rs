//! Experience collection, free of any transport: `M` environments stepped together through the
//! learner's [`Rollout`] (the one rollout path `acrnav train` uses too) with the current policy
//! plus Gaussian exploration noise (uniform random actions before the first policy arrives), the
//! transitions of each vector step appended to a [`PendingBatch`].

use std::sync::Arc;

pub use acrnav_learner::rollout::EpisodeEnd;
use acrnav_learner::rollout::{Acting, NStep, Rollout};
use acrnav_learner::{LearnerError, PolicyNet};
use acrnav_replay::TransitionColumns;
use acrnav_sim::{EnvConfig, Scenario};

/// Action dimension (v, omega), defined by the simulator.
pub use acrnav_sim::ACT_DIM;

/// Transitions collected since the last send, as columns, and the episodes they ended.
#[derive(Debug, Default, Clone)]
pub struct PendingBatch {
    /// The transitions (actions in tanh units; next observations are the true last ones where
    /// an episode ended).
    pub transitions: TransitionColumns,
    /// Episodes that ended in these transitions.
    pub episodes: Vec<EpisodeEnd>,
}

impl PendingBatch {
    /// Transitions held.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// No transitions held.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Empties it, keeping the allocations.
    pub fn clear(&mut self) {
        self.transitions.clear();
        self.episodes.clear();
    }
}

/// Steps `M` environments and gathers their transitions.
#[derive(Debug)]
pub struct Collector {
    rollout: Rollout,
    noise_std: f32,
    /// Transitions waiting to be sent.
    pub pending: PendingBatch,
}

impl Collector {
    /// `envs` environments of `scenario`, seeded from `seed`; `noise_std` is the exploration
    /// noise in tanh units, `returns` the training config's n-step setting
    /// (`AgentConfig::returns`).
    pub fn new(
        scenario: Arc<Scenario>,
        config: Arc<EnvConfig>,
        envs: usize,
        seed: u64,
        noise_std: f32,
        returns: NStep,
    ) -> Result<Self, LearnerError> {
        if !(noise_std.is_finite() && noise_std >= 0.0) {
            return Err(LearnerError::Config {
                field: "agent.exploration_noise".into(),
                message: format!("{noise_std} must be a number >= 0"),
            });
        }
        let rollout = Rollout::new(scenario, config, envs, seed)?.with_returns(returns);
        Ok(Self {
            rollout,
            noise_std,
            pending: PendingBatch::default(),
        })
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.rollout.obs_dim()
    }

    /// Environments.
    pub fn envs(&self) -> usize {
        self.rollout.envs()
    }

    /// Environment steps taken (summed over environments).
    pub fn env_steps(&self) -> u64 {
        self.rollout.env_steps()
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u64 {
        self.rollout.episodes()
    }

    /// The most transitions one [`step`](Self::step) can add to [`pending`](Self::pending).
    pub fn max_transitions_per_step(&self) -> usize {
        self.rollout.max_transitions_per_step()
    }

    /// One step of every environment; `policy` None means uniform random actions.
    pub fn step(&mut self, policy: Option<&PolicyNet>) -> Result<(), LearnerError> {
        let std = self.noise_std;
        let ended = match policy {
            Some(p) => {
                let mut act = |o: &[f32], eps: Option<&[f32]>| match eps {
                    Some(e) => p.act_exploring(o, e, std),
                    None => p.act(o),
                };
                self.rollout.step(Acting::Exploring(&mut act))
            }
            None => self.rollout.step(Acting::Random),
        }?;
        self.pending.episodes.extend_from_slice(ended);
        self.pending.transitions.extend(&self.rollout.transitions());
        Ok(())
    }
}
