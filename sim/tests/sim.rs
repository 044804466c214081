//! Integration tests of `acrnav-sim`: LiDAR ray casts against analytic answers, kinematics,
//! termination rules, reward terms, scenario and config validation, determinism, property tests
//! and a sanity check of the goal-seeking demo policy.
//!
//! The modules live in `tests/sim/`; `#[path]` points there because this file is the crate root.

#[path = "sim/common.rs"]
mod common;
#[path = "sim/determinism.rs"]
mod determinism;
#[path = "sim/generator.rs"]
mod generator;
#[path = "sim/kinematics.rs"]
mod kinematics;
#[path = "sim/lidar.rs"]
mod lidar;
#[path = "sim/observation.rs"]
mod observation;
#[path = "sim/policy.rs"]
mod policy;
#[path = "sim/props.rs"]
mod props;
#[path = "sim/reward.rs"]
mod reward;
#[path = "sim/scenario.rs"]
mod scenario;
#[path = "sim/termination.rs"]
mod termination;
