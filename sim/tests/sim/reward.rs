//! Each reward term against numbers computed by hand from equations 7-13.

use acrnav_sim::reward::{RewardInput, reward};
use acrnav_sim::{Outcome, RewardConfig, RewardTerms};

use crate::common::{assert_close, builtin, clearance, default_config, env, step};

fn terms(outcome: Outcome, alpha: f32, dg: f32, dt: f32, v: f32, omega: f32) -> RewardTerms {
    reward(
        &RewardConfig::default(),
        &RewardInput {
            outcome,
            heading_angle: alpha,
            goal_distance: dg,
            progress: 0.0,
            obstacle_distance: dt,
            v,
            omega,
        },
    )
}

/// Compares every field with the expected values `[term, yaw, gdis, odis, v, w, step]`.
#[track_caller]
fn check(t: &RewardTerms, expected: [f64; 7], case: &str) {
    let names = [
        "R_term", "R_yaw", "R_gdis", "R_odis", "R_v", "R_w", "r (step)",
    ];
    for ((name, g), e) in names.iter().zip(t.parts()).zip(expected) {
        assert_close(g, e, 1e-4, format!("{case}: {name}"));
    }
    let sum: f64 = expected.iter().sum();
    assert_close(
        t.total,
        sum,
        1e-3,
        format!("{case}: total R = sum of the terms"),
    );
}

#[test]
fn reward_success_near_obstacle_slow() {
    // alpha 0.5, d_g 3 (far branch), d_t 0.2 < D = 0.35 (near branch), v 0.03 <= 0.05, omega 1.
    let t = terms(Outcome::Success, 0.5, 3.0, 0.2, 0.03, 1.0);
    let odis = -10.0 * (2.0 * 0.35 - 0.2) / 0.35; // -14.2857
    check(
        &t,
        [2500.0, -0.25, 2.0 * (1.0 - 3.0), odis, -10.0, -0.5, -1.0],
        "success",
    );
    assert_close(t.total, 2_469.964_286, 1e-3, "success: total by hand");
}

#[test]
fn reward_collision_near_goal_fast() {
    // alpha -1.2, d_g 0.5 (near branch), d_t 1.0 >= D (far branch), v 0.5 > V = 0.3, omega -2.
    let t = terms(Outcome::Collision, -1.2, 0.5, 1.0, 0.5, -2.0);
    let odis = -2.0 * (-2.0f64).exp(); // -0.2707
    let rv = -(10.0f64 * (0.3 - 0.5)).powi(2); // -4
    check(
        &t,
        [-2000.0, -1.44, 4.0 * 0.5, odis, rv, -2.0, -1.0],
        "collision",
    );
    assert_close(t.total, -2_006.710_671, 1e-3, "collision: total by hand");
}

#[test]
fn reward_timeout_and_running_have_no_terminal_term() {
    let t = terms(Outcome::Timeout, 0.0, 2.0, 2.0, 0.3, 0.0);
    let odis = -2.0 * (-4.0f64).exp();
    check(&t, [0.0, 0.0, -2.0, odis, 0.0, 0.0, -1.0], "timeout");
    let t = terms(Outcome::Running, 0.0, 2.0, 2.0, 0.3, 0.0);
    check(&t, [0.0, 0.0, -2.0, odis, 0.0, 0.0, -1.0], "running");
}

#[test]
fn reward_branch_boundaries() {
    // d_t = D exactly takes the exponential branch; v = 0.05 exactly is "slow"; d_g = 1 gives 0
    // on either goal branch; v slightly above 0.05 is the worst moving penalty (10 * 0.25)^2.
    let t = terms(Outcome::Running, 0.0, 1.0, 0.35, 0.05, 0.0);
    check(
        &t,
        [0.0, 0.0, 0.0, -2.0 * (-0.7f64).exp(), -10.0, 0.0, -1.0],
        "boundaries",
    );
    let t = terms(Outcome::Running, 0.0, 1.0, 0.34, 0.051, 0.0);
    let odis = -10.0 * (0.7 - 0.34) / 0.35;
    let rv = -(10.0 * (0.3 - 0.051f64)).powi(2);
    check(
        &t,
        [0.0, 0.0, 0.0, odis, rv, 0.0, -1.0],
        "just inside the thresholds",
    );
    assert!(
        rv > -10.0,
        "the slow penalty is worse than any moving penalty"
    );
}

#[test]
fn env_step_reward_matches_hand_computation() {
    let scn = builtin("env1");
    let mut e = env(&scn, &default_config(), 21);
    for (k, (v, omega)) in [(0.3f32, 0.4f32), (0.5, -1.0), (0.02, 2.0), (0.4, 0.0)]
        .into_iter()
        .enumerate()
    {
        let s = step(&mut e, v, omega);
        let i = &s.info;
        let case = format!("env1 step {}", k + 1);
        // The info's geometry, recomputed from the pose and the shapes.
        let (gx, gy) = (i.goal[0] - i.pose.x, i.goal[1] - i.pose.y);
        assert_close(
            i.goal_distance,
            gx.hypot(gy),
            1e-5,
            format!("{case}: goal distance"),
        );
        let alpha = f64::from(gy.atan2(gx) - i.pose.yaw);
        let alpha =
            (alpha + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        assert_close(i.goal_angle, alpha, 1e-5, format!("{case}: goal angle"));
        let d = clearance(&scn, e.shapes(), e.pose().position());
        assert_close(
            i.obstacle_distance,
            d,
            1e-6,
            format!("{case}: obstacle distance"),
        );
        assert_eq!(i.outcome, Outcome::Running, "{case}: still running");

        // Equations 9-13 by hand from the info.
        let (a, dg, dt) = (
            f64::from(i.goal_angle),
            f64::from(i.goal_distance),
            f64::from(i.obstacle_distance),
        );
        let (v, w) = (f64::from(i.action.v), f64::from(i.action.omega));
        let gdis = if dg > 1.0 {
            2.0 * (1.0 - dg)
        } else {
            4.0 * (1.0 - dg)
        };
        let odis = if dt < 0.35 {
            -10.0 * (0.7 - dt) / 0.35
        } else {
            -2.0 * (-2.0 * dt).exp()
        };
        let rv = if v <= 0.05 {
            -10.0
        } else {
            -(10.0 * (0.3 - v)).powi(2)
        };
        check(
            &i.reward,
            [0.0, -a * a, gdis, odis, rv, -0.5 * w * w, -1.0],
            &case,
        );
        assert_eq!(
            s.reward, i.reward.total,
            "{case}: Step::reward is the total"
        );
    }
}

#[test]
fn progress_term_pays_for_approaching_and_nothing_for_waiting() {
    let cfg = RewardConfig {
        goal_far_coef: 0.0,
        goal_near_coef: 0.0,
        goal_progress_coef: 100.0,
        ..RewardConfig::default()
    };
    let at = |progress: f32| {
        reward(
            &cfg,
            &RewardInput {
                outcome: Outcome::Running,
                heading_angle: 0.0,
                goal_distance: 4.4,
                progress,
                obstacle_distance: 2.0,
                v: 0.3,
                omega: 0.0,
            },
        )
        .goal_distance
    };
    assert_close(at(0.03), 3.0, 1e-4, "0.03 m closer");
    assert_close(at(0.0), 0.0, 1e-6, "waiting");
    assert_close(at(-0.02), -2.0, 1e-4, "0.02 m away");
}
