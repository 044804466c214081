//! Experience collection, free of any transport: `M` environments stepped together with the
//! current policy plus Gaussian exploration noise (uniform random actions before the first
//! policy arrives), the transitions of each vector step appended to a [`PendingBatch`].

use std::sync::Arc;

use acrnav_learner::PolicyNet;
use acrnav_sim::analysis::SpinDetector;
use acrnav_sim::{EnvConfig, Outcome, RobotConfig, Scenario, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Action dimension (v, omega), defined by the simulator.
pub use acrnav_sim::ACT_DIM;

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    /// How it ended.
    pub outcome: Outcome,
    /// Undiscounted return.
    pub episode_return: f32,
    /// Control steps.
    pub length: u32,
    /// Whether the spin-in-place detector fired.
    pub spinning: bool,
}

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
pub struct Collector {
    venv: VecEnv,
    obs_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    physical: Vec<f32>,
    rng: ChaCha8Rng,
    noise: Normal<f32>,
    noise_std: f32,
    eps: Vec<f32>,
    robot: RobotConfig,
    returns: Vec<f32>,
    spin: Vec<SpinDetector>,
    /// Environment steps taken (summed over environments).
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Transitions waiting to be sent.
    pub pending: PendingBatch,
}

impl std::fmt::Debug for Collector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Collector")
            .field("envs", &self.venv.len())
            .field("env_steps", &self.env_steps)
            .finish_non_exhaustive()
    }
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
    ) -> Result<Self, String> {
        if !(noise_std.is_finite() && noise_std >= 0.0) {
            return Err(format!("exploration noise {noise_std} must be >= 0"));
        }
        let noise = Normal::new(0.0, 1.0).expect("standard normal");
        let (robot, dt) = (config.robot.clone(), config.episode.dt);
        let venv = VecEnv::new(scenario, config, envs, seed, false).map_err(|e| e.to_string())?;
        let obs_dim = venv.obs_dim();
        let spin = venv
            .envs()
            .iter()
            .map(|e| {
                let mut d = SpinDetector::new(dt);
                d.reset(e.info().pose);
                d
            })
            .collect();
        Ok(Self {
            obs: venv.observations.clone(),
            obs_dim,
            actions: vec![0.0; envs * ACT_DIM],
            physical: vec![0.0; envs * ACT_DIM],
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x00AC_7012),
            noise,
            noise_std,
            eps: vec![0.0; envs * ACT_DIM],
            robot,
            returns: vec![0.0; envs],
            spin,
            venv,
            env_steps: 0,
            episodes: 0,
            pending: PendingBatch::default(),
        })
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Environments.
    pub fn envs(&self) -> usize {
        self.venv.len()
    }

    /// One step of every environment; `policy` None means uniform random actions.
    pub fn step(&mut self, policy: Option<&PolicyNet>) -> Result<(), String> {
        let n = self.venv.len();
        let d = self.obs_dim;
        match policy {
            Some(p) => {
                for e in &mut self.eps {
                    *e = self.noise.sample(&mut self.rng);
                }
                let a = p
                    .act_exploring(&self.obs, &self.eps, self.noise_std)
                    .map_err(|e| e.to_string())?;
                if a.len() != n * ACT_DIM {
                    return Err(format!(
                        "policy returned {} actions for {n} environments",
                        a.len()
                    ));
                }
                self.actions.copy_from_slice(&a);
            }
            None => {
                for a in &mut self.actions {
                    *a = self.rng.random_range(-1.0f32..=1.0);
                }
            }
        }
        self.robot.to_physical(&self.actions, &mut self.physical);
        self.venv.step(&self.physical).map_err(|e| e.to_string())?;
        let b = &mut self.pending;
        b.obs.extend_from_slice(&self.obs);
        b.actions.extend_from_slice(&self.actions);
        b.rewards.extend_from_slice(&self.venv.rewards);
        for i in 0..n {
            let done = self.venv.terminated[i] || self.venv.truncated[i];
            let src = if done {
                &self.venv.final_observations
            } else {
                &self.venv.observations
            };
            b.next_obs.extend_from_slice(&src[i * d..(i + 1) * d]);
            b.terminated.push(self.venv.terminated[i]);
            b.truncated.push(self.venv.truncated[i]);
            let info = &self.venv.infos[i];
            self.returns[i] += self.venv.rewards[i];
            self.spin[i].record(info.action, info.pose);
            if done {
                self.episodes += 1;
                b.episodes.push(EpisodeEnd {
                    outcome: info.outcome,
                    episode_return: self.returns[i],
                    length: info.step,
                    spinning: self.spin[i].report().spun,
                });
                self.returns[i] = 0.0;
                self.spin[i].reset(self.venv.envs()[i].info().pose);
            }
        }
        self.obs.copy_from_slice(&self.venv.observations);
        self.env_steps += n as u64;
        Ok(())
    }
}
