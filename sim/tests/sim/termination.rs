//! The termination rules: success, collision, timeout, and stepping after the end.

use std::sync::Arc;

use acrnav_sim::{Contact, EnvConfig, Outcome, SimError};

use crate::common::{
    arena_toml, assert_close, assert_outcome, clearance, default_config, env, run_until_done,
    scenario, step,
};

#[test]
fn success_within_goal_tolerance() {
    let scn = scenario(&arena_toml(8.0, 8.0, (-2.0, 0.0), 0.0, (1.0, 0.0), ""));
    let mut e = env(&scn, &default_config(), 3);
    let steps = run_until_done(&mut e, 0.5, 0.0, 200);
    let last = steps.last().expect("at least one step");
    assert_outcome(last, Outcome::Success);
    assert!(
        last.info.goal_distance < 0.2,
        "success declared at goal distance {} (tolerance 0.2)",
        last.info.goal_distance
    );
    // 3 m to go, 0.05 m per step: the goal is within 0.2 m after 2.8 m, i.e. about 56 steps.
    assert!(
        (55..=58).contains(&last.info.step),
        "success after {} steps, expected about 56",
        last.info.step
    );
    for s in &steps[..steps.len() - 1] {
        assert_eq!(
            s.info.outcome,
            Outcome::Running,
            "before the end, step {}",
            s.info.step
        );
        assert!(
            s.info.goal_distance >= 0.2 - 1e-6,
            "step {} was within tolerance ({}) yet running",
            s.info.step,
            s.info.goal_distance
        );
    }
    assert_eq!(last.info.reward.termination, 2500.0, "R_term on success");
    assert!(e.is_done(), "the env reports the episode as done");
}

/// Drives straight at +x from the origin of an arena `width` x 4 m until the episode ends and
/// checks the collision in front of the surface at `surface_x`. With `expected` the distance at
/// which it is declared is known exactly (the robot closes in by 0.05 m per step).
fn assert_collides_before(
    extra: &str,
    width: f32,
    surface_x: f32,
    expected: Option<f32>,
    config: &Arc<EnvConfig>,
) {
    let scn = scenario(&arena_toml(
        width,
        4.0,
        (0.0, 0.0),
        0.0,
        (-1.5, -1.5),
        extra,
    ));
    let mut e = env(&scn, config, 5);
    let steps = run_until_done(&mut e, 0.5, 0.0, 1000);
    let last = steps.last().expect("at least one step");
    assert_outcome(last, Outcome::Collision);
    let d = last.info.obstacle_distance;
    let x = last.info.pose.x;
    assert!(
        d < 0.13,
        "collision declared at obstacle distance {d} >= 0.13"
    );
    let substep = config.episode.max_substep_distance;
    assert!(
        d >= 0.13 - substep - 1e-5,
        "the robot got to {d} m of the surface: more than one sub-step ({substep} m) past 0.13"
    );
    if let Some(expected) = expected {
        assert_close(
            d,
            expected,
            1e-4,
            "distance at which the collision is declared",
        );
    }
    assert!(
        x < surface_x,
        "the robot passed the surface at {surface_x}: x = {x}"
    );
    assert_close(
        x,
        surface_x - d,
        1e-4,
        "robot x against the surface and obstacle_distance",
    );
    assert_close(
        clearance(&scn, e.shapes(), e.pose().position()),
        d,
        1e-6,
        "info.obstacle_distance against the shapes",
    );
    assert_eq!(last.info.reward.termination, -2000.0, "R_term on collision");
    for s in &steps[..steps.len() - 1] {
        assert_eq!(
            s.info.outcome,
            Outcome::Running,
            "before the end, step {}",
            s.info.step
        );
        assert!(
            s.info.obstacle_distance >= 0.13,
            "step {} ran on at obstacle distance {}",
            s.info.step,
            s.info.obstacle_distance
        );
    }
}

#[test]
fn collision_with_arena_wall() {
    // Wall at x = 2.02: distances 2.02 - 0.05 k pass 0.17 and then 0.12 < 0.13.
    assert_collides_before("", 4.04, 2.02, Some(0.12), &default_config());
}

#[test]
fn collision_with_box() {
    // Near face at x = 1.32: distances pass 0.17, then 0.12 < 0.13.
    let extra = r#"
[[static]]
shape = "box"
center = [1.52, 0.0]
size = [0.4, 1.0]
"#;
    assert_collides_before(extra, 4.0, 1.32, Some(0.12), &default_config());
}

#[test]
fn thin_wall_is_not_tunnelled_with_large_dt() {
    // A 2 cm wall across the whole arena at x = 1, the goal behind it; one control step of 1 s at
    // full speed covers 0.5 m, 25 times the wall's thickness.
    let extra = r#"
[[static]]
shape = "wall"
from = [1.0, -1.95]
to = [1.0, 1.95]
thickness = 0.02
"#;
    let mut config = EnvConfig::default();
    config.episode.dt = 1.0;
    let config = Arc::new(config);
    assert_collides_before(extra, 4.0, 0.99, None, &config);

    // Also with the goal right behind the wall: the episode must not end in success.
    let scn = scenario(&arena_toml(4.0, 4.0, (0.0, 0.0), 0.0, (1.1, 0.0), extra));
    let mut e = env(&scn, &config, 9);
    let steps = run_until_done(&mut e, 0.5, 0.0, 100);
    let last = steps.last().expect("at least one step");
    assert_outcome(last, Outcome::Collision);
    assert!(
        last.info.pose.x < 0.99,
        "the robot crossed the wall: x = {}",
        last.info.pose.x
    );
}

#[test]
fn timeout_after_fifty_seconds() {
    for (v, omega) in [(0.0f32, 1.0f32), (0.0, 0.0)] {
        let scn = scenario(&arena_toml(6.0, 6.0, (0.0, 0.0), 0.0, (2.0, 2.0), ""));
        let mut e = env(&scn, &default_config(), 11);
        let steps = run_until_done(&mut e, v, omega, 1000);
        assert_eq!(
            steps.len(),
            500,
            "v {v}, omega {omega}: episode length in steps"
        );
        let last = steps.last().expect("500 steps");
        assert_outcome(last, Outcome::Timeout);
        assert_eq!(last.info.step, 500, "info.step at the timeout");
        assert_close(last.info.time, 50.0, 1e-3, "simulated time at the timeout");
        assert_eq!(last.info.reward.termination, 0.0, "R_term on timeout");
        for s in &steps[..499] {
            assert_eq!(s.info.outcome, Outcome::Running, "step {}", s.info.step);
            assert!(
                !s.terminated && !s.truncated,
                "step {} flagged as the end",
                s.info.step
            );
        }
    }
}

#[test]
fn step_after_the_end_is_an_error_until_reset() {
    let scn = scenario(&arena_toml(4.0, 4.0, (0.0, 0.0), 0.0, (-1.5, -1.5), ""));
    let mut e = env(&scn, &default_config(), 13);
    let last = run_until_done(&mut e, 0.5, 0.0, 1000).pop().expect("steps");
    assert_outcome(&last, Outcome::Collision);
    let info = e.info().clone();
    for _ in 0..2 {
        match e.step(acrnav_sim::Action { v: 0.1, omega: 0.0 }) {
            Err(SimError::EpisodeOver) => {}
            other => panic!("step after the end should be EpisodeOver, got {other:?}"),
        }
    }
    assert_eq!(e.info(), &info, "a refused step leaves the info alone");
    e.reset().expect("reset");
    assert!(!e.is_done(), "reset starts a new episode");
    assert_eq!(
        e.info().episode,
        info.episode + 1,
        "episode counter after reset"
    );
    assert_eq!(e.info().step, 0, "step counter after reset");
    assert_eq!(e.info().outcome, Outcome::Running, "outcome after reset");
    let s = step(&mut e, 0.1, 0.0);
    assert_eq!(s.info.step, 1, "stepping works again after reset");
}

#[test]
fn a_mover_collision_says_who_closed_the_gap() {
    // A 6 x 4 m arena, the robot at (-1, 0) facing +x, one mover of radius 0.15 m going back
    // and forth along `path` at `speed`.
    let world = |speed: f32, path: &str| {
        scenario(&arena_toml(
            6.0,
            4.0,
            (-1.0, 0.0),
            0.0,
            (2.5, 1.5),
            &format!(
                "[[dynamic]]\nradius = 0.15\nspeed = {speed:?}\nmotion = \"back_and_forth\"\nwaypoints = {path}\n"
            ),
        ))
    };
    // Standing still in the path of a 0.4 m/s mover: run into, standing, the mover's whole speed.
    let mut e = env(
        &world(0.4, "[[1.5, 0.0], [-2.5, 0.0]]"),
        &default_config(),
        0,
    );
    let st = run_until_done(&mut e, 0.0, 0.0, 1000).pop().expect("steps");
    assert_eq!(st.info.contact, Contact::Mover(0));
    let i = st.info.impact.expect("a mover collision has an impact");
    assert!(i.struck() && i.standing, "{i:?}");
    assert!((i.mover_closing - 0.4).abs() < 1e-3, "{i:?}");
    assert!(i.robot_closing.abs() < 1e-6, "{i:?}");

    // Driving at 0.5 m/s into a mover crawling across the path at 0.05 m/s: drove into it.
    let mut e = env(
        &world(0.05, "[[0.5, 0.1], [0.5, -1.5]]"),
        &default_config(),
        0,
    );
    let st = run_until_done(&mut e, 0.5, 0.0, 1000).pop().expect("steps");
    assert_eq!(st.info.contact, Contact::Mover(0));
    let i = st.info.impact.expect("impact");
    assert!(!i.struck() && !i.standing, "{i:?}");
    assert!(
        i.robot_closing > 0.4 && i.mover_closing.abs() < 0.06,
        "{i:?}"
    );
    assert!((i.robot_speed - 0.5).abs() < 1e-6, "{i:?}");

    // Anything else carries none.
    let w = scenario(&arena_toml(3.0, 3.0, (0.0, 0.0), 0.0, (-1.0, 1.0), ""));
    let mut e = env(&w, &default_config(), 0);
    let st = run_until_done(&mut e, 0.5, 0.0, 1000).pop().expect("steps");
    assert_eq!(st.info.contact, Contact::Wall);
    assert!(st.info.impact.is_none());
}
