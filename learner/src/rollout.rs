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
//! - [`NStep`]: how rewards fold into transitions (`agent.n_step`), and the per-environment
//!   windows of steps whose n-step transition is not complete yet.
//!
//! The generator is seeded from the environments' seed (`seed ^ ACTION_SEED_SALT`): uniform
//! warm-up actions and the exploration noise are drawn from it, two values per environment per
//! step, in environment order.

use std::sync::Arc;

use acrnav_replay::{TransitionColumns, TransitionView, TransitionsRef};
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

/// n-step returns (`agent.n_step`, [`crate::config::AgentConfig::returns`]). With `n = 1` a
/// transition is one step, as in the paper. With `n > 1` the transition of step `t` is
/// `(s_t, a_t, sum_{k<n} gamma^k r_{t+k}, s_{t+n})` and is emitted `n - 1` steps late; the
/// critics bootstrap with `gamma^n`. At an episode's end:
/// - terminated (goal, collision): the last `n - 1` steps' shorter sums are emitted as
///   terminated transitions, exact since nothing is bootstrapped from a terminal state;
/// - truncated (time limit): the full window is emitted (bootstrapped with `gamma^n`, exact) and
///   the shorter ones are dropped, because a `k < n`-step sum would need `gamma^k`, which a
///   transition does not carry. That loses `n - 1` of an episode's ~500 steps, and only on a
///   timeout; a sitting that ends mid-episode drops its windows the same way.
///
/// The returns are the behaviour policy's rewards, uncorrected (as D4PG and Rainbow); for SAC
/// the entropy bonus is counted at the bootstrap step only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NStep {
    /// Steps per return, at least 1.
    pub n: usize,
    /// Discount per step.
    pub gamma: f32,
}

impl NStep {
    /// One-step transitions (the default).
    pub const ONE: Self = Self { n: 1, gamma: 1.0 };
}

/// Per-environment rings of the last `n` steps whose transition is not complete, and the
/// transitions completed in the last step (unused when `n = 1`).
#[derive(Debug)]
struct Windows {
    returns: NStep,
    obs_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    /// Ring start and length per environment.
    start: Vec<usize>,
    len: Vec<usize>,
    /// The transitions completed in the last step.
    out: TransitionColumns,
}

impl Windows {
    fn new(returns: NStep, envs: usize, obs_dim: usize) -> Self {
        let n = returns.n;
        Self {
            returns,
            obs_dim,
            obs: vec![0.0; envs * n * obs_dim],
            actions: vec![0.0; envs * n * ACT_DIM],
            rewards: vec![0.0; envs * n],
            start: vec![0; envs],
            len: vec![0; envs],
            out: TransitionColumns::with_capacity(envs * n, obs_dim, ACT_DIM),
        }
    }

    /// Adds environment `env`'s step `(obs, action, reward)` to its window and emits what it
    /// completes, given the step's next observation and end flags.
    fn record(&mut self, env: usize, step: StepRow<'_>) {
        let (n, d) = (self.returns.n, self.obs_dim);
        debug_assert!(self.len[env] < n, "a window never stays full");
        let slot = env * n + (self.start[env] + self.len[env]) % n;
        self.obs[slot * d..(slot + 1) * d].copy_from_slice(step.obs);
        self.actions[slot * ACT_DIM..(slot + 1) * ACT_DIM].copy_from_slice(step.action);
        self.rewards[slot] = step.reward;
        self.len[env] += 1;
        if self.len[env] == n {
            self.emit_front(env, step);
        }
        if step.terminated {
            while self.len[env] > 0 {
                self.emit_front(env, step);
            }
        }
        if step.terminated || step.truncated {
            self.start[env] = 0;
            self.len[env] = 0;
        }
    }

    /// Emits the transition of the oldest step in `env`'s window, its return summed over the
    /// window, and drops that step.
    fn emit_front(&mut self, env: usize, step: StepRow<'_>) {
        let (n, d) = (self.returns.n, self.obs_dim);
        let first = env * n + self.start[env];
        let mut ret = 0.0f32;
        let mut discount = 1.0f32;
        for k in 0..self.len[env] {
            ret += discount * self.rewards[env * n + (self.start[env] + k) % n];
            discount *= self.returns.gamma;
        }
        self.out.push(TransitionView {
            obs: &self.obs[first * d..(first + 1) * d],
            action: &self.actions[first * ACT_DIM..(first + 1) * ACT_DIM],
            reward: ret,
            next_obs: step.next_obs,
            terminated: step.terminated,
            truncated: step.truncated,
        });
        self.start[env] = (self.start[env] + 1) % n;
        self.len[env] -= 1;
    }
}

/// One environment's step as the windows take it.
#[derive(Clone, Copy)]
struct StepRow<'a> {
    obs: &'a [f32],
    action: &'a [f32],
    reward: f32,
    next_obs: &'a [f32],
    terminated: bool,
    truncated: bool,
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
    /// n-step windows, `None` for one-step transitions.
    windows: Option<Windows>,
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
            windows: None,
        })
    }

    /// Folds rewards into `returns.n`-step transitions from now on ([`NStep`]); `n = 1` keeps
    /// one-step transitions.
    pub fn with_returns(mut self, returns: NStep) -> Self {
        debug_assert!(returns.n >= 1, "n-step returns need n >= 1");
        self.windows =
            (returns.n > 1).then(|| Windows::new(returns, self.venv.len(), self.obs_dim));
        self
    }

    /// The most transitions one step can complete: `n` per environment (a terminal step
    /// flushes a full window).
    pub fn max_transitions_per_step(&self) -> usize {
        self.venv.len() * self.windows.as_ref().map_or(1, |w| w.returns.n)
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
        if let Some(w) = &mut self.windows {
            w.out.clear();
        }
        for i in 0..n {
            let done = self.venv.terminated[i] || self.venv.truncated[i];
            let src = if done {
                &self.venv.final_observations
            } else {
                &self.venv.observations
            };
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(&src[i * d..(i + 1) * d]);
            if let Some(w) = &mut self.windows {
                w.record(
                    i,
                    StepRow {
                        obs: &self.acted[i * d..(i + 1) * d],
                        action: &self.actions[i * ACT_DIM..(i + 1) * ACT_DIM],
                        reward: self.venv.rewards[i],
                        next_obs: &self.next_obs[i * d..(i + 1) * d],
                        terminated: self.venv.terminated[i],
                        truncated: self.venv.truncated[i],
                    },
                );
            }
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

    /// The transitions the last step completed, as columns: one per environment for one-step
    /// returns; with [`NStep`] `n > 1`, between none and `n` per environment, each
    /// environment's oldest first, environments in order (empty in the first `n - 1` steps).
    pub fn transitions(&self) -> TransitionsRef<'_> {
        if let Some(w) = &self.windows {
            return w.out.view();
        }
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
