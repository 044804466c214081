//! Unicycle integration and action clamping.

use acrnav_sim::env::integrate;
use acrnav_sim::{Action, Pose, SimError};

use crate::common::{arena_toml, assert_close, default_config, env, pose, scenario, step};

fn act(v: f32, omega: f32) -> Action {
    Action { v, omega }
}

#[test]
fn integrate_straight_line() {
    let p = integrate(pose(1.0, 2.0, 0.5), act(0.4, 0.0), 2.0);
    assert_close(
        p.x,
        1.0 + 0.8 * 0.5f64.cos(),
        1e-6,
        "x after 2 s at 0.4 m/s, heading 0.5",
    );
    assert_close(
        p.y,
        2.0 + 0.8 * 0.5f64.sin(),
        1e-6,
        "y after 2 s at 0.4 m/s, heading 0.5",
    );
    assert_eq!(p.yaw, 0.5, "heading unchanged without rotation");
}

#[test]
fn integrate_pure_rotation() {
    let p = integrate(pose(1.0, -1.0, 0.5), act(0.0, 1.5), 1.0);
    assert_eq!((p.x, p.y), (1.0, -1.0), "v = 0 must not move the robot");
    assert_close(p.yaw, 2.0, 1e-6, "heading 0.5 + 1.5 rad/s * 1 s");
    // The heading wraps to (-pi, pi].
    let p = integrate(pose(0.0, 0.0, 3.0), act(0.0, 1.0), 1.0);
    assert_close(
        p.yaw,
        4.0 - std::f64::consts::TAU,
        1e-5,
        "heading 4 rad wrapped",
    );
    let p = integrate(pose(0.0, 0.0, -3.0), act(0.0, -2.0), 0.5);
    assert_close(
        p.yaw,
        -4.0 + std::f64::consts::TAU,
        1e-5,
        "heading -4 rad wrapped",
    );
}

#[test]
fn integrate_arc_follows_circle_of_radius_v_over_omega() {
    for (v, omega) in [(0.5f32, 1.0f32), (0.3, -0.75), (0.2, 2.0)] {
        let (x0, y0, yaw0) = (0.4f64, -0.3f64, 0.8f64);
        let r = f64::from(v) / f64::from(omega);
        // Centre of the turn: to the left of the heading for omega > 0.
        let (cx, cy) = (x0 - r * yaw0.sin(), y0 + r * yaw0.cos());
        for h in [0.1f32, 0.5, 1.0, 3.0] {
            let p = integrate(pose(x0 as f32, y0 as f32, yaw0 as f32), act(v, omega), h);
            let th = yaw0 + f64::from(omega) * f64::from(h);
            let what = format!("v {v}, omega {omega}, h {h}");
            assert_close(
                p.x,
                cx + r * th.sin(),
                1e-5,
                format!("x on the arc, {what}"),
            );
            assert_close(
                p.y,
                cy - r * th.cos(),
                1e-5,
                format!("y on the arc, {what}"),
            );
            let rho = (f64::from(p.x) - cx).hypot(f64::from(p.y) - cy);
            assert_close(
                rho,
                r.abs(),
                1e-5,
                format!("distance to the turn centre, {what}"),
            );
            // Heading difference wrapped to [-pi, pi).
            let dyaw = (f64::from(p.yaw) - th + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                dyaw.abs() < 1e-5,
                "heading on the arc, {what}: got {}, expected {th} modulo 2 pi",
                p.yaw
            );
        }
    }
    // A tiny omega is continuous with the straight line.
    let a = integrate(pose(0.0, 0.0, 0.3), act(0.5, 1e-4), 1.0);
    let b = integrate(pose(0.0, 0.0, 0.3), act(0.5, 0.0), 1.0);
    assert_close(a.x, b.x, 1e-4, "x with omega 1e-4 vs 0");
    assert_close(a.y, b.y, 1e-4, "y with omega 1e-4 vs 0");
}

fn open_env() -> acrnav_sim::NavEnv {
    // 20 x 20 m, no obstacles, the goal far from any path driven below.
    let scn = scenario(&arena_toml(20.0, 20.0, (0.0, 0.0), 0.0, (9.0, 9.0), ""));
    env(&scn, &default_config(), 1)
}

#[test]
fn env_steps_match_analytic_pose() {
    // Arc: R = 0.3 / 0.5 = 0.6 around (0, 0.6); 100 steps of 0.1 s = 10 s, theta = 5 rad.
    let mut e = open_env();
    for k in 1..=100 {
        let s = step(&mut e, 0.3, 0.5);
        assert!(
            !s.terminated && !s.truncated,
            "episode ended at step {k}: {:?}",
            s.info.outcome
        );
    }
    let p: Pose = e.pose();
    let th = 5.0f64;
    assert_close(p.x, 0.6 * th.sin(), 1e-3, "x after 100 steps on the arc");
    assert_close(
        p.y,
        0.6 * (1.0 - th.cos()),
        1e-3,
        "y after 100 steps on the arc",
    );
    assert_close(
        p.yaw,
        th - std::f64::consts::TAU,
        1e-3,
        "heading after 100 steps on the arc",
    );
    assert_close(e.info().time, 10.0, 1e-3, "simulated time after 100 steps");
    assert_eq!(e.info().step, 100, "step counter");

    // Straight line: 100 steps at 0.5 m/s heading 0 = 5 m.
    let mut e = open_env();
    for _ in 0..100 {
        step(&mut e, 0.5, 0.0);
    }
    assert_close(e.pose().x, 5.0, 1e-3, "x after 100 straight steps");
    assert_close(e.pose().y, 0.0, 1e-6, "y after 100 straight steps");
}

#[test]
fn actions_are_clamped_to_robot_limits() {
    let mut e = open_env();
    let s = step(&mut e, 1.0, 5.0);
    assert_eq!(
        s.info.action,
        act(0.5, 2.0),
        "v and omega above the limits clamp to v_max, omega_max"
    );
    // The motion used the clamped command: 0.05 m along an arc of 0.2 rad.
    let expected = integrate(pose(0.0, 0.0, 0.0), act(0.5, 2.0), 0.1);
    assert_close(e.pose().x, expected.x, 1e-5, "x after a clamped step");
    assert_close(e.pose().yaw, 0.2, 1e-5, "heading after a clamped step");

    let before = e.pose();
    let s = step(&mut e, -0.3, -7.0);
    assert_eq!(
        s.info.action,
        act(0.0, -2.0),
        "negative v clamps to 0, omega to -omega_max"
    );
    assert_eq!(
        (e.pose().x, e.pose().y),
        (before.x, before.y),
        "v clamped to 0 does not move"
    );
    let obs = e.observation();
    let n = obs.len();
    assert_eq!(
        obs[n - 2],
        0.0,
        "observed previous v after the clamped step"
    );
    assert_eq!(
        obs[n - 1],
        -1.0,
        "observed previous omega after the clamped step"
    );
}

#[test]
fn a_reverse_limit_lets_the_robot_back_off_and_clamps_there() {
    let mut config = acrnav_sim::EnvConfig::default();
    config.robot.v_min = -0.25;
    let scn = scenario(&arena_toml(20.0, 20.0, (0.0, 0.0), 0.0, (9.0, 9.0), ""));
    let mut e = env(&scn, &std::sync::Arc::new(config), 1);
    let s = step(&mut e, -0.2, 0.0);
    assert_eq!(
        s.info.action,
        act(-0.2, 0.0),
        "v inside [v_min, v_max] is kept"
    );
    assert_close(
        e.pose().x,
        -0.02,
        1e-6,
        "0.1 s reversing at 0.2 m/s moves 2 cm back",
    );
    let obs = e.observation();
    assert_close(
        obs[obs.len() - 2],
        -0.4,
        1e-6,
        "observed previous v / v_max",
    );
    let s = step(&mut e, -3.0, 0.0);
    assert_eq!(s.info.action, act(-0.25, 0.0), "v below v_min clamps to it");
    // Normalised actions map onto [v_min, v_max]: -1 is full reverse, 1 full speed.
    let mut physical = [0.0f32; 4];
    e.config()
        .robot
        .to_physical(&[-1.0, 0.0, 1.0, 0.0], &mut physical);
    assert_eq!(physical, [-0.25, 0.0, 0.5, 0.0]);
}

#[test]
fn a_reverse_limit_outside_its_range_is_rejected_by_name() {
    for bad in ["0.1", "-5.0", "nan"] {
        let toml = format!("[robot]\nv_min = {bad}\n");
        let err = acrnav_sim::EnvConfig::from_toml_str(&toml, "test.toml")
            .expect_err("an out-of-range v_min is an error");
        assert!(err.to_string().contains("robot.v_min"), "{bad}: {err}");
    }
}

#[test]
fn non_finite_actions_are_rejected() {
    let mut e = open_env();
    step(&mut e, 0.2, 0.1);
    let (pose_before, info_before) = (e.pose(), e.info().clone());
    for (v, omega) in [
        (f32::NAN, 0.0),
        (0.1, f32::NAN),
        (f32::INFINITY, 0.0),
        (0.1, f32::NEG_INFINITY),
    ] {
        match e.step(act(v, omega)) {
            Err(SimError::InvalidAction(msg)) => {
                assert!(!msg.is_empty(), "the error explains itself");
            }
            other => {
                panic!("step(v={v}, omega={omega}) should fail with InvalidAction, got {other:?}")
            }
        }
        assert_eq!(
            e.pose(),
            pose_before,
            "a rejected action must not move the robot"
        );
        assert_eq!(
            e.info(),
            &info_before,
            "a rejected action must not change the info"
        );
    }
    let s = step(&mut e, 0.2, 0.1);
    assert_eq!(s.info.step, 2, "the env keeps going after rejected actions");
}
