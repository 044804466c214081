//! `acrnav-sim`: a headless, deterministic 2D simulator of the mapless navigation task of the
//! ACR-TD3 paper: a TurtleBot3-like differential-drive robot with a 2D LiDAR in an arena of walls,
//! static obstacles and moving cylinders, with the paper's termination rules and multilayer reward.
//!
//! No libtorch here: the learner and the actors build on this crate.
//!
//! # Layout
//! - [`config`]: robot, LiDAR, episode and reward settings (TOML, defaults written once).
//! - [`scenario`]: worlds as TOML data, validated; the paper's four built in.
//! - [`generator`] (`scenario::generator`, re-exported): procedural training worlds, a kind of
//!   scenario; the solvability check.
//! - [`geometry`]: shapes and their queries (parry2d ray casts, nearest point, angular span).
//! - [`lidar`]: ray casting with angular culling, sector reduction.
//! - `motion`: closed-form paths and random walks of the moving cylinders.
//! - [`reward`]: equations 7-13, each term apart.
//! - [`env`]: [`NavEnv`], one episode at a time; [`vec_env`]: [`VecEnv`], N with auto-reset.
//! - [`policy`]: a random and a goal-seeking reference policy.
//! - [`analysis`]: path length and the spin-in-place detector.
//!
//! # Example
//! ```
//! use std::sync::Arc;
//! use acrnav_sim::{Action, EnvConfig, NavEnv, Scenario};
//! let scenario = Arc::new(Scenario::builtin("env3").unwrap());
//! let mut env = NavEnv::new(scenario, Arc::new(EnvConfig::default()), 7).unwrap();
//! let step = env.step(Action { v: 0.3, omega: 0.0 }).unwrap();
//! assert_eq!(env.observation().len(), 44);
//! assert!(!step.terminated || step.info.outcome != acrnav_sim::Outcome::Running);
//! ```

pub mod analysis;
pub mod config;
pub mod env;
pub mod error;
pub mod geometry;
pub mod lidar;
mod motion;
pub mod policy;
pub mod reward;
pub mod scenario;
pub use scenario::generator;
pub mod vec_env;

pub use config::{
    EnvConfig, EpisodeConfig, GoalNorm, HistoryMode, LidarConfig, MoverClearance,
    ObservationConfig, RewardConfig, RobotConfig,
};
pub use env::{ACT_DIM, Action, Contact, Impact, NavEnv, Pose, Step, StepInfo};
pub use error::{Result, SimError};
pub use geometry::{Arena, Real, Shape};
pub use reward::{Outcome, RewardTerms};
pub use scenario::{BUILTIN_SCENARIOS, Scenario};
pub use vec_env::VecEnv;
