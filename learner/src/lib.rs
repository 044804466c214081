//! `acrnav-learner`: the learning side of acrnav on libtorch through `tch`.
//!
//! This crate will hold ACR-TD3, TD3, DDPG and SAC. For now it holds the network building block
//! and the squashing of actions into the robot's velocity limits.
//!
//! # Layout
//! - [`net`]: multilayer perceptrons and the deterministic actor head.

pub mod net;
