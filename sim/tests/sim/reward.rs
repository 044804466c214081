//! Each reward term against numbers computed by hand from equations 7-13.

use acrnav_sim::reward::{MovingDisk, RewardInput, mover_risk, reward};
use acrnav_sim::{Outcome, RewardConfig, RewardTerms};
use nalgebra::{Point2, Vector2};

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
            mover_risk: 0.0,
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
    assert_eq!(
        t.mover, 0.0,
        "{case}: the mover-approach term is off by default"
    );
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
                mover_risk: 0.0,
            },
        )
        .goal_distance
    };
    assert_close(at(0.03), 3.0, 1e-4, "0.03 m closer");
    assert_close(at(0.0), 0.0, 1e-6, "waiting");
    assert_close(at(-0.02), -2.0, 1e-4, "0.02 m away");
}

fn disk(x: f32, y: f32, vx: f32, vy: f32) -> MovingDisk {
    MovingDisk {
        center: Point2::new(x, y),
        velocity: Vector2::new(vx, vy),
        radius: 0.15,
    }
}

/// `mover_risk` with the defaults' horizon 2 s, margin 0.3 m and collision distance 0.13 m, the
/// robot at the origin driving +x at `v`.
fn risk(v: f32, movers: &[MovingDisk]) -> f32 {
    mover_risk(
        Point2::origin(),
        Vector2::new(v, 0.0),
        movers.iter().copied(),
        0.13,
        2.0,
        0.3,
    )
}

#[test]
fn mover_risk_by_hand() {
    // Head-on at 1.2 m, closing at 0.3 + 0.4 m/s: they meet at t = 1.2 / 0.7 = 1.714 s (gap 0,
    // near = 1), so risk = 1 - 1.714 / 2.
    assert_close(
        risk(0.3, &[disk(1.2, 0.0, -0.4, 0.0)]),
        1.0 - (1.2 / 0.7) / 2.0,
        1e-5,
        "head-on",
    );
    // Head-on at 2 m: closest approach is after the horizon; at t = 2 the centres are 0.6 m
    // apart, a gap of 0.6 - 0.15 - 0.13 = 0.32 > margin 0.3: no risk.
    assert_eq!(
        risk(0.3, &[disk(2.0, 0.0, -0.4, 0.0)]),
        0.0,
        "head-on, beyond the horizon"
    );
    // A mover 1 m ahead and 0.5 m to the side, crossing the robot's line at 0.4 m/s, the robot
    // waiting: closest at t = 0.5 / 0.4 = 1.25 s, 1 m away: gap 0.72 > margin, no risk.
    assert_eq!(
        risk(0.0, &[disk(1.0, 0.5, 0.0, -0.4)]),
        0.0,
        "waiting beside a crossing line"
    );
    // The same crossing with the robot driving 0.4 m/s into it: relative velocity (-0.4, -0.4),
    // closest at t = (0.4 + 0.2) / 0.32 = 1.875 s, centre distance |(1, 0.5) - 1.875 (0.4, 0.4)|
    // = |(0.25, -0.25)| = 0.354, gap 0.074: near = 1 - 0.074 / 0.3, risk = near (1 - 1.875 / 2).
    let gap = (0.125f32).sqrt() - 0.28;
    assert_close(
        risk(0.4, &[disk(1.0, 0.5, 0.0, -0.4)]),
        (1.0 - gap / 0.3) * (1.0 - 1.875 / 2.0),
        1e-5,
        "driving into a crossing line",
    );
    // Already touching: risk 1; no movers: 0; the worst mover counts.
    assert_close(
        risk(0.0, &[disk(0.2, 0.0, 0.0, 0.0)]),
        1.0,
        1e-6,
        "in contact",
    );
    assert_eq!(risk(0.3, &[]), 0.0, "no movers");
    assert_close(
        risk(0.3, &[disk(2.0, 0.0, -0.4, 0.0), disk(1.2, 0.0, -0.4, 0.0)]),
        1.0 - (1.2 / 0.7) / 2.0,
        1e-5,
        "max over movers",
    );
}

#[test]
fn mover_term_charges_coef_times_risk_and_is_off_by_default() {
    let input = RewardInput {
        outcome: Outcome::Running,
        heading_angle: 0.0,
        goal_distance: 2.0,
        progress: 0.0,
        obstacle_distance: 1.0,
        v: 0.3,
        omega: 0.0,
        mover_risk: 0.25,
    };
    let off = reward(&RewardConfig::default(), &input);
    assert_eq!(off.mover, 0.0);
    let on = reward(
        &RewardConfig {
            mover_coef: 10.0,
            ..RewardConfig::default()
        },
        &input,
    );
    assert_close(on.mover, -2.5, 1e-6, "R_mov = -10 * 0.25");
    assert_close(
        on.total,
        off.total - 2.5,
        1e-4,
        "R_mov is part of the total",
    );
    assert_eq!(RewardTerms::NAMES.len(), on.parts().len());
}

#[test]
fn mover_term_in_the_env_charges_approaches_and_changes_nothing_else() {
    let world = builtin("env3");
    let off_cfg = default_config();
    let mut on = (*off_cfg).clone();
    on.reward.mover_coef = 10.0;
    let on_cfg = std::sync::Arc::new(on);
    let (mut a, mut b) = (env(&world, &off_cfg, 7), env(&world, &on_cfg, 7));
    let mut charged = 0;
    for k in 0..600 {
        // Drive forward, weaving, through the movers; both envs see the same commands.
        let omega = if (k / 15) % 2 == 0 { 0.6 } else { -0.6 };
        let (sa, sb) = (step(&mut a, 0.3, omega), step(&mut b, 0.3, omega));
        assert_eq!(
            sa.info.pose, sb.info.pose,
            "step {k}: the term changes no dynamics"
        );
        assert_eq!(sa.info.reward.mover, 0.0, "step {k}: off by default");
        let m = sb.info.reward.mover;
        assert!(
            (-10.0..=0.0).contains(&m),
            "step {k}: R_mov {m} outside [-coef, 0]"
        );
        assert_close(
            sb.reward - m,
            sa.reward,
            1e-3,
            format!("step {k}: the rest of R"),
        );
        charged += usize::from(m < 0.0);
        if sa.terminated || sa.truncated {
            a.reset().expect("reset");
            b.reset().expect("reset");
        }
    }
    assert!(
        charged > 0,
        "600 steps among Env3's movers never charged an approach"
    );
}

#[test]
fn reversing_pays_r_v_as_written_or_the_deviation_penalty_when_asked() {
    let at = |v: f32, reverse_pays_deviation: bool| {
        reward(
            &RewardConfig {
                reverse_pays_deviation,
                ..RewardConfig::default()
            },
            &RewardInput {
                outcome: Outcome::Running,
                heading_angle: 0.0,
                goal_distance: 2.0,
                progress: 0.0,
                obstacle_distance: 1.0,
                v,
                omega: 0.0,
                mover_risk: 0.0,
            },
        )
        .linear_velocity
    };
    // As written: any v below 0.05 m/s pays r_v = -10, reversing included.
    assert_eq!(at(-0.25, false), -10.0);
    assert_eq!(at(0.0, false), -10.0);
    // Asked: standing still pays r_v, reversing at 0.25 m/s pays -(10 (0.3 + 0.25))^2.
    assert_eq!(at(0.0, true), -10.0);
    assert_eq!(at(-0.04, true), -10.0, "|v| <= slow_speed is standing");
    assert_close(at(-0.25, true), -30.25, 1e-4, "reverse at 0.25 m/s");
    // Forward driving is the same either way.
    assert_eq!(at(0.4, true), at(0.4, false));
}
