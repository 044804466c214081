//! The one rollout path: `n` environments stepped together, from the policy's output to the
//! transitions and finished episodes. The in-process trainer (`acrnav train`), the evaluation
//! (`acrnav eval`) and the actor-worker's collector all step their environments through
//! [`Rollout::step`], so they map actions, explore, keep final observations and count episodes
//! the same way (the actor-worker's equivalence test checks the trainer and the collector
//! produce identical transitions from the same seed and policy).
//!
//! # Layout
//! - [`Acting`]: where one step's actions come from (uniform random, or a policy with or
//!   without exploration noise).
//! - [`Rollout`]: the environments, the action and noise generator, per-episode bookkeeping.
//! - [`EpisodeEnd`]: one finished episode, as every caller reports it.
//!
//! The generator is seeded from the environments' seed (`seed ^ ACTION_SEED_SALT`): uniform
//! warm-up actions and the exploration noise are drawn from it, two values per environment per
//! step, in environment order.

use std::sync::Arc;

use acrnav_replay::TransitionsRef;
use acrnav_sim::analysis::SpinDetector;
use acrnav_sim::{
    ACT_DIM, Contact, EnvConfig, Impact, Outcome, RewardTerms, RobotConfig, Scenario, VecEnv,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::LearnerError;

/// Mixed into the environments' seed for the action and noise generator.
pub const ACTION_SEED_SALT: u64 = 0x00AC_7012;

/// Names of the reward terms (equation 7's parts and the mover-approach term), in [`RewardTerms::parts`] order.
pub const TERM_NAMES: [&str; RewardTerms::COUNT] = RewardTerms::NAMES;

/// A policy: row-major observations and, when exploring, standard normal noise ([`ACT_DIM`]
/// values per row) to actions in [-1, 1].
pub type PolicyFn<'a> = dyn FnMut(&[f32], Option<&[f32]>) -> Result<Vec<f32>, LearnerError> + 'a;

/// Where the actions of one step come from.
pub enum Acting<'p, 'a> {
    /// Uniform in [-1, 1] from the rollout's generator (warm-up, or an actor without a policy).
    Random,
    /// `policy(obs, Some(eps))` with fresh noise from the rollout's generator.
    Exploring(&'p mut PolicyFn<'a>),
    /// `policy(obs, None)`: the deterministic action (evaluation).
    Greedy(&'p mut PolicyFn<'a>),
}

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    /// Which environment.
    pub env: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// What the robot touched, for a collision.
    pub contact: Option<Contact>,
    /// On a collision with a mover, how it came about.
    pub impact: Option<Impact>,
    /// Undiscounted return.
    pub episode_return: f32,
    /// Summed reward terms ([`TERM_NAMES`] order).
    pub terms: [f32; RewardTerms::COUNT],
    /// Control steps.
    pub length: u32,
    /// Simulated seconds.
    pub time: f32,
    /// Distance driven in m.
    pub path_length: f32,
    /// Start-goal distance in m.
    pub start_distance: f32,
    /// The goal.
    pub goal: [f32; 2],
    /// Whether the spin-in-place detector fired.
    pub spinning: bool,
    /// Steps whose linear velocity command was negative (reversing; 0 unless `robot.v_min < 0`).
    pub reverse_steps: u32,
}

/// `n` environments stepped together (see the module doc).
pub struct Rollout {
    venv: VecEnv,
    robot: RobotConfig,
    obs_dim: usize,
    /// The observations the last step's actions were taken from.
    acted: Vec<f32>,
    actions: Vec<f32>,
    physical: Vec<f32>,
    eps: Vec<f32>,
    /// The last step's next observations: the true last observation where an episode ended.
    next_obs: Vec<f32>,
    rng: ChaCha8Rng,
    returns: Vec<f32>,
    reverse_steps: Vec<u32>,
    terms: Vec<[f32; RewardTerms::COUNT]>,
    start_distance: Vec<f32>,
    spin: Vec<SpinDetector>,
    /// Environments whose episode ended in the last step (their detector is reset lazily, so the
    /// caller can still read the finished episode's trajectory).
    restart: Vec<bool>,
    ended: Vec<EpisodeEnd>,
    env_steps: u64,
    episodes: u64,
}

impl std::fmt::Debug for Rollout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rollout")
            .field("envs", &self.venv.len())
            .field("env_steps", &self.env_steps)
            .field("episodes", &self.episodes)
            .finish_non_exhaustive()
    }
}

impl Rollout {
    /// `envs` environments of `scenario` seeded from `seed` (environment `i` from `(seed, i)`).
    pub fn new(
        scenario: Arc<Scenario>,
        config: Arc<EnvConfig>,
        envs: usize,
        seed: u64,
    ) -> Result<Self, LearnerError> {
        let (robot, dt) = (config.robot.clone(), config.episode.dt);
        let venv =
            VecEnv::new(scenario, config, envs, seed, false).map_err(|e| LearnerError::Config {
                field: "scenario".into(),
                message: e.to_string(),
            })?;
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
        let start_distance = venv.envs().iter().map(|e| e.info().goal_distance).collect();
        Ok(Self {
            acted: venv.observations.clone(),
            next_obs: venv.observations.clone(),
            actions: vec![0.0; envs * ACT_DIM],
            physical: vec![0.0; envs * ACT_DIM],
            eps: vec![0.0; envs * ACT_DIM],
            rng: ChaCha8Rng::seed_from_u64(seed ^ ACTION_SEED_SALT),
            returns: vec![0.0; envs],
            reverse_steps: vec![0; envs],
            terms: vec![[0.0; RewardTerms::COUNT]; envs],
            start_distance,
            spin,
            restart: vec![false; envs],
            ended: Vec::new(),
            obs_dim,
            robot,
            venv,
            env_steps: 0,
            episodes: 0,
        })
    }

    /// Environments.
    pub fn envs(&self) -> usize {
        self.venv.len()
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The current observations (row-major), what the next step acts on.
    pub fn observations(&self) -> &[f32] {
        &self.venv.observations
    }

    /// Environment steps taken (summed over environments).
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// One step of every environment; returns the episodes that ended in it.
    pub fn step(&mut self, acting: Acting<'_, '_>) -> Result<&[EpisodeEnd], LearnerError> {
        let n = self.venv.len();
        let d = self.obs_dim;
        for i in 0..n {
            if std::mem::take(&mut self.restart[i]) {
                let info = self.venv.envs()[i].info();
                self.spin[i].reset(info.pose);
                self.start_distance[i] = info.goal_distance;
            }
        }
        self.acted.copy_from_slice(&self.venv.observations);
        let chosen = match acting {
            Acting::Random => {
                for a in &mut self.actions {
                    *a = self.rng.random_range(-1.0f32..=1.0);
                }
                None
            }
            Acting::Exploring(policy) => {
                for e in &mut self.eps {
                    *e = self.rng.sample(rand_distr::StandardNormal);
                }
                Some(policy(&self.acted, Some(&self.eps))?)
            }
            Acting::Greedy(policy) => Some(policy(&self.acted, None)?),
        };
        if let Some(a) = chosen {
            if a.len() != n * ACT_DIM {
                return Err(LearnerError::Input(format!(
                    "policy returned {} actions for {n} environments ({ACT_DIM} each)",
                    a.len()
                )));
            }
            self.actions.copy_from_slice(&a);
        }
        self.robot.to_physical(&self.actions, &mut self.physical);
        self.venv.step(&self.physical)?;
        self.ended.clear();
        for i in 0..n {
            let done = self.venv.terminated[i] || self.venv.truncated[i];
            let src = if done {
                &self.venv.final_observations
            } else {
                &self.venv.observations
            };
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(&src[i * d..(i + 1) * d]);
            let info = &self.venv.infos[i];
            self.returns[i] += self.venv.rewards[i];
            for (acc, t) in self.terms[i].iter_mut().zip(info.reward.parts()) {
                *acc += t;
            }
            self.spin[i].record(info.action, info.pose);
            self.reverse_steps[i] += u32::from(info.action.v < 0.0);
            if done {
                self.episodes += 1;
                self.ended.push(EpisodeEnd {
                    env: i,
                    outcome: info.outcome,
                    contact: (info.outcome == Outcome::Collision).then_some(info.contact),
                    impact: info.impact,
                    episode_return: self.returns[i],
                    terms: self.terms[i],
                    length: info.step,
                    time: info.time,
                    path_length: self.spin[i].path_length(),
                    start_distance: self.start_distance[i],
                    goal: info.goal,
                    spinning: self.spin[i].report().spun,
                    reverse_steps: self.reverse_steps[i],
                });
                self.returns[i] = 0.0;
                self.reverse_steps[i] = 0;
                self.terms[i] = [0.0; RewardTerms::COUNT];
                self.restart[i] = true;
            }
        }
        self.env_steps += n as u64;
        Ok(&self.ended)
    }

    /// The last step's transitions, as columns.
    pub fn transitions(&self) -> TransitionsRef<'_> {
        TransitionsRef {
            obs: &self.acted,
            actions: &self.actions,
            rewards: &self.venv.rewards,
            next_obs: &self.next_obs,
            terminated: &self.venv.terminated,
            truncated: &self.venv.truncated,
        }
    }

    /// The positions of environment `env`'s current episode or, right after the step that ended
    /// it, of the finished one.
    pub fn trajectory(&self, env: usize) -> impl Iterator<Item = (f32, f32)> + '_ {
        self.spin[env].positions()
    }
}
