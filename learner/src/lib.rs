//! `acrnav-learner`: ACR-TD3 and its baselines (DDPG, TD3, SAC) on libtorch through `tch`,
//! free of any transport so that services can wrap it.
//!
//! # Layout
//! - [`config`]: hyperparameters (TOML), paper Table 1 as defaults.
//! - [`net`]: MLP, deterministic actor, critic, squashed Gaussian actor.
//! - [`acr`]: the action-constrained regulariser, equations 3-6.
//! - [`adam`]: Adam with checkpointable state.
//! - [`fpenv`]: subnormals flushed to zero during an update (`agent.flush_denormal`).
//! - [`agent`]: the four algorithms' updates, checkpoints.
//! - [`policy`]: the inference policy file and its loader.
//! - [`fsio`]: durable writes and checkpoint sets (`acrnav_replay::fsio`, re-exported).
//! - [`rollout`]: the one rollout path (actions, exploration, stepping, episode bookkeeping)
//!   that training, evaluation and the actor-worker share.
//! - [`eval`]: deterministic evaluation on a fixed episode set.
//! - [`train`]: the in-process training loop, run directories, resume.

pub mod acr;
pub mod adam;
pub mod agent;
pub mod config;
pub mod error;
pub mod eval;
pub mod fpenv;
pub use acrnav_replay::fsio;
pub mod net;
pub mod policy;
pub mod rollout;
pub mod train;

pub use acr::ObsLayout;
pub use agent::{Agent, TensorBatch, UpdateStats};
pub use config::{AgentConfig, Algo};
pub use error::LearnerError;
pub use policy::PolicyNet;
pub use rollout::{Acting, EpisodeEnd, Rollout};
