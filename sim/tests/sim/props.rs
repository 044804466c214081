//! Property tests: LiDAR ranges stay in bounds, no step ends overlapping an obstacle without a
//! collision, observations stay in their documented ranges.

use std::f32::consts::PI;
use std::sync::Arc;

use acrnav_sim::{Action, EnvConfig, NavEnv, Outcome, Scenario};
use proptest::prelude::*;

use crate::common::{builtin, clearance, f32_in, pose};

fn config_with_noise(noise_std: f32) -> Arc<EnvConfig> {
    let mut c = EnvConfig::default();
    c.lidar.noise_std = noise_std;
    Arc::new(c)
}

fn action_seq() -> impl Strategy<Value = Vec<(f32, f32)>> {
    // Slightly beyond the limits on both sides, to exercise clamping too.
    prop::collection::vec((f32_in(-0.1, 0.7), f32_in(-2.5, 2.5)), 1..120)
}

fn scenario_name() -> impl Strategy<Value = &'static str> {
    prop_oneof![Just("env3"), Just("train")]
}

/// Checks after every step of `env`; returns Err with a readable message on a violation.
fn check_step(
    env: &NavEnv,
    scn: &Scenario,
    k: usize,
    outcome: Outcome,
) -> Result<(), TestCaseError> {
    let cfg = env.config();
    let p = env.pose().position();
    let d = clearance(scn, env.shapes(), p);
    let info = env.info();
    prop_assert!(
        (info.obstacle_distance - d).abs() <= 1e-5,
        "step {}: info.obstacle_distance {} but the shapes say {}",
        k,
        info.obstacle_distance,
        d
    );
    if d < cfg.robot.radius {
        prop_assert_eq!(
            outcome,
            Outcome::Collision,
            "step {}: robot at {:?} overlaps an obstacle (clearance {} < radius {}) but the outcome is {:?}",
            k,
            env.pose(),
            d,
            cfg.robot.radius,
            outcome
        );
    }
    if outcome != Outcome::Collision {
        prop_assert!(
            d >= cfg.episode.collision_distance,
            "step {}: clearance {} below the collision distance yet outcome {:?}",
            k,
            d,
            outcome
        );
    }
    Ok(())
}

fn check_ranges(env: &NavEnv, k: usize) -> Result<(), TestCaseError> {
    let l = &env.config().lidar;
    for (i, &r) in env.ranges().iter().enumerate() {
        prop_assert!(
            r.is_finite() && r >= l.range_min && r <= l.range_max,
            "step {}: beam {} range {} outside [{}, {}]",
            k,
            i,
            r,
            l.range_min,
            l.range_max
        );
    }
    for (i, &r) in env.sector_ranges().iter().enumerate() {
        prop_assert!(
            r >= l.range_min && r <= l.range_max,
            "step {}: sector {} range {} out of bounds",
            k,
            i,
            r
        );
    }
    Ok(())
}

fn check_observation(env: &NavEnv, k: usize) -> Result<(), TestCaseError> {
    let obs = env.observation();
    let n = env.config().lidar.sectors;
    prop_assert_eq!(obs.len(), n + 4, "observation length");
    for (i, &o) in obs.iter().enumerate() {
        prop_assert!(
            o.is_finite(),
            "step {}: observation[{}] = {} is not finite",
            k,
            i,
            o
        );
    }
    let min_sector = env.config().lidar.range_min / env.config().lidar.range_max;
    for (i, &o) in obs[..n].iter().enumerate() {
        prop_assert!(
            (min_sector..=1.0).contains(&o),
            "step {}: sector {} = {} outside [{}, 1]",
            k,
            i,
            o,
            min_sector
        );
    }
    let (dist, angle, v, w) = (obs[n], obs[n + 1], obs[n + 2], obs[n + 3]);
    prop_assert!(
        (0.0..=1.0).contains(&dist),
        "step {}: goal distance {} outside [0, 1]",
        k,
        dist
    );
    prop_assert!(
        angle > -1.0 && angle <= 1.0,
        "step {}: goal angle {} outside (-1, 1]",
        k,
        angle
    );
    prop_assert!(
        (0.0..=1.0).contains(&v),
        "step {}: previous v {} outside [0, 1]",
        k,
        v
    );
    prop_assert!(
        (-1.0..=1.0).contains(&w),
        "step {}: previous omega {} outside [-1, 1]",
        k,
        w
    );
    let info = env.info();
    prop_assert!(
        info.pose.yaw > -PI && info.pose.yaw <= PI,
        "step {}: yaw {} not wrapped",
        k,
        info.pose.yaw
    );
    Ok(())
}

/// Runs `actions` with resets after each ended episode, calling `check` after every step.
fn drive(
    name: &str,
    seed: u64,
    noise: f32,
    actions: &[(f32, f32)],
    mut check: impl FnMut(&NavEnv, &Scenario, usize, Outcome) -> Result<(), TestCaseError>,
) -> Result<(), TestCaseError> {
    let scn = builtin(name);
    let mut env = NavEnv::new(scn.clone(), config_with_noise(noise), seed)
        .map_err(|e| TestCaseError::fail(format!("NavEnv::new: {e}")))?;
    check(&env, &scn, 0, Outcome::Running)?;
    for (k, &(v, omega)) in actions.iter().enumerate() {
        let s = env
            .step(Action { v, omega })
            .map_err(|e| TestCaseError::fail(format!("step {k}: {e}")))?;
        prop_assert_eq!(
            s.terminated,
            s.info.outcome.is_terminated(),
            "terminated flag"
        );
        prop_assert_eq!(s.truncated, s.info.outcome.is_truncated(), "truncated flag");
        check(&env, &scn, k + 1, s.info.outcome)?;
        if s.terminated || s.truncated {
            env.reset()
                .map_err(|e| TestCaseError::fail(format!("reset: {e}")))?;
            check(&env, &scn, k + 1, Outcome::Running)?;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn probe_ranges_within_bounds(
        x in f32_in(-4.0, 4.0),
        y in f32_in(-3.0, 3.0),
        yaw in f32_in(-PI, PI),
        time in f32_in(0.0, 200.0),
    ) {
        let scn = builtin("env3");
        let cfg = EnvConfig::default();
        let ranges = NavEnv::probe(&scn, &cfg, pose(x, y, yaw), time);
        prop_assert_eq!(ranges.len(), cfg.lidar.beams);
        for (i, &r) in ranges.iter().enumerate() {
            prop_assert!(
                r.is_finite() && r >= cfg.lidar.range_min && r <= cfg.lidar.range_max,
                "beam {} range {} outside [{}, {}] at ({}, {}, {}) t {}",
                i, r, cfg.lidar.range_min, cfg.lidar.range_max, x, y, yaw, time
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn noisy_ranges_within_bounds(
        seed in any::<u64>(),
        noise in prop_oneof![Just(0.05f32), Just(1.0f32)],
        actions in action_seq(),
    ) {
        drive("env3", seed, noise, &actions, |env, _, k, _| check_ranges(env, k))?;
    }

    #[test]
    fn never_overlaps_without_collision(
        name in scenario_name(),
        seed in any::<u64>(),
        actions in action_seq(),
    ) {
        drive(name, seed, 0.0, &actions, check_step)?;
    }

    #[test]
    fn observations_in_documented_ranges(
        name in scenario_name(),
        seed in any::<u64>(),
        noise in prop_oneof![Just(0.0f32), Just(0.1f32)],
        actions in action_seq(),
    ) {
        drive(name, seed, noise, &actions, |env, _, k, _| check_observation(env, k))?;
    }
}
