//! Experience collection, free of any transport: `M` environments stepped together through the
//! learner's [`Rollout`] (the one rollout path `acrnav train` uses too) with the current policy
//! plus Gaussian exploration noise (uniform random actions before the first policy arrives), the
//! transitions of each vector step appended to a [`PendingBatch`].

use std::sync::Arc;

pub use acrnav_learner::rollout::EpisodeEnd;
use acrnav_learner::rollout::{Acting, Rollout};
use acrnav_learner::{LearnerError, PolicyNet};
use acrnav_sim::{EnvConfig, Scenario};

/// Action dimension (v, omega), defined by the simulator.
pub use acrnav_sim::ACT_DIM;

/// Transitions collected since the last send, as columns.
#[derive(Debug, Default, Clone)]
pub struct PendingBatch {
    /// `count * obs_dim`.
    pub obs: Vec<f32>,
    /// `count * 2`, tanh units.
    pub actions: Vec<f32>,
    /// `count`.
    pub rewards: Vec<f32>,
    /// `count * obs_dim`: the true last observation where an episode ended.
    pub next_obs: Vec<f32>,
    /// `count`.
    pub terminated: Vec<bool>,
    /// `count`.
    pub truncated: Vec<bool>,
    /// Episodes that ended in these transitions.
    pub episodes: Vec<EpisodeEnd>,
}

impl PendingBatch {
    /// Transitions held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// No transitions held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Empties it, keeping the allocations.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.next_obs.clear();
        self.terminated.clear();
        self.truncated.clear();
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
    /// noise in tanh units.
    pub fn new(
        scenario: Arc<Scenario>,
        config: Arc<EnvConfig>,
        envs: usize,
        seed: u64,
        noise_std: f32,
    ) -> Result<Self, LearnerError> {
        if !(noise_std.is_finite() && noise_std >= 0.0) {
            return Err(LearnerError::Config {
                field: "agent.exploration_noise".into(),
                message: format!("{noise_std} must be a number >= 0"),
            });
        }
        let rollout = Rollout::new(scenario, config, envs, seed)?;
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
        let t = self.rollout.transitions();
        let b = &mut self.pending;
        b.obs.extend_from_slice(t.obs);
        b.actions.extend_from_slice(t.actions);
        b.rewards.extend_from_slice(t.rewards);
        b.next_obs.extend_from_slice(t.next_obs);
        b.terminated.extend_from_slice(t.terminated);
        b.truncated.extend_from_slice(t.truncated);
        Ok(())
    }
}
