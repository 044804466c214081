//! The configurable observation: constant goal normalisation, LiDAR history, the mover-path goal
//! rule, and collision contacts.

use std::sync::Arc;

use acrnav_sim::{Contact, EnvConfig, GoalNorm, HistoryMode, MoverClearance, NavEnv, Outcome};

use crate::common::{arena_toml, builtin, scenario};

fn cfg(f: impl FnOnce(&mut EnvConfig)) -> Arc<EnvConfig> {
    let mut c = EnvConfig::default();
    f(&mut c);
    c.validate("test").expect("valid config");
    Arc::new(c)
}

#[test]
fn constant_goal_normalisation_reads_the_same_in_every_arena() {
    // Goal 3 m straight ahead in a 6 x 6 m and in a 10 x 8 m arena.
    let small = scenario(&arena_toml(6.0, 6.0, (-1.5, 0.0), 0.0, (1.5, 0.0), ""));
    let large = scenario(&arena_toml(10.0, 8.0, (-1.5, 0.0), 0.0, (1.5, 0.0), ""));
    let n = EnvConfig::default().lidar.sectors;
    let read = |s: &Arc<acrnav_sim::Scenario>, c: &Arc<EnvConfig>| {
        NavEnv::new(s.clone(), c.clone(), 0)
            .expect("env")
            .observation()[n]
    };
    let diag = cfg(|_| {});
    let constant = cfg(|c| c.observation.goal_norm = GoalNorm::Constant);
    // Diagonal: 3 / 8.49 and 3 / 12.8 differ; constant: 3 / 10 in both.
    assert!((read(&small, &diag) - 3.0 / 72f32.sqrt()).abs() < 1e-4);
    assert!((read(&large, &diag) - 3.0 / 164f32.sqrt()).abs() < 1e-4);
    assert!((read(&small, &constant) - 0.3).abs() < 1e-5);
    assert!((read(&large, &constant) - 0.3).abs() < 1e-5);
    // Clipped at 1 beyond the scale.
    let short = cfg(|c| {
        c.observation.goal_norm = GoalNorm::Constant;
        c.observation.goal_distance_scale = 2.0;
    });
    assert_eq!(read(&large, &short), 1.0);
}

#[test]
fn history_appends_past_scans_with_their_stride() {
    let s = builtin("env3");
    for mode in [HistoryMode::Frames, HistoryMode::Delta] {
        let c = cfg(|c| {
            c.observation.history = 2;
            c.observation.history_stride = 3;
            c.observation.history_mode = mode;
        });
        let mut env = NavEnv::new(s.clone(), c.clone(), 5).expect("env");
        let n = c.lidar.sectors;
        let max = c.lidar.range_max;
        assert_eq!(env.obs_dim(), 3 * n + 4);
        let first = env.observation();
        // At reset the history repeats the first scan: deltas are zero, frames equal now.
        for k in 0..2 {
            for j in 0..n {
                let h = first[n + 4 + k * n + j];
                let want = if mode == HistoryMode::Delta {
                    0.0
                } else {
                    first[j]
                };
                assert!((h - want).abs() < 1e-6, "{mode:?} k={k} j={j}");
            }
        }
        let mut scans = vec![env.sector_ranges().to_vec()];
        for _ in 0..7 {
            env.step(acrnav_sim::Action { v: 0.3, omega: 0.5 })
                .expect("step");
            assert!(!env.is_done());
            scans.push(env.sector_ranges().to_vec());
        }
        let obs = env.observation();
        let now = &scans[7];
        for (k, ago) in [(0, 3), (1, 6)] {
            let past = &scans[7 - ago];
            for j in 0..n {
                let want = match mode {
                    HistoryMode::Frames => past[j] / max,
                    HistoryMode::Delta => (now[j] - past[j]) / max,
                };
                assert!(
                    (obs[n + 4 + k * n + j] - want).abs() < 1e-6,
                    "{mode:?} {ago} steps ago, sector {j}"
                );
            }
        }
    }
}

#[test]
fn path_rule_keeps_goals_off_every_mover_path() {
    let s = builtin("env3");
    let start_rule = cfg(|_| {});
    let path_rule = cfg(|c| c.goals.mover_clearance = Some(MoverClearance::Path));
    let near_path = |c: &Arc<EnvConfig>| {
        let mut env = NavEnv::new(s.clone(), c.clone(), 9).expect("env");
        let mut near = 0;
        for _ in 0..200 {
            let g = env.goal();
            if s.dynamics
                .iter()
                .any(|d| d.reach_distance(g) < 0.4 + d.radius)
            {
                near += 1;
            }
            env.reset().expect("reset");
        }
        near
    };
    assert!(
        near_path(&start_rule) > 50,
        "the original rule puts many goals on mover paths"
    );
    assert_eq!(near_path(&path_rule), 0);
}

#[test]
fn a_collision_names_what_was_hit() {
    // A static box straight ahead; a wall behind.
    let s = scenario(&arena_toml(
        6.0,
        4.0,
        (-1.0, 0.0),
        0.0,
        (2.5, 1.5),
        "[[static]]\nshape = \"box\"\ncenter = [0.0, 0.0]\nsize = [0.4, 0.4]\n",
    ));
    let mut env = NavEnv::new(s, cfg(|_| {}), 0).expect("env");
    let mut last = None;
    for _ in 0..100 {
        let st = env
            .step(acrnav_sim::Action { v: 0.5, omega: 0.0 })
            .expect("step");
        if st.terminated {
            last = Some(st);
            break;
        }
    }
    let st = last.expect("hits the box");
    assert_eq!(st.info.outcome, Outcome::Collision);
    assert_eq!(st.info.contact, Contact::Static(0));
    // A mover on a collision course.
    let m = scenario(&arena_toml(
        6.0,
        4.0,
        (-1.0, 0.0),
        0.0,
        (2.5, 1.5),
        "[[dynamic]]\nradius = 0.15\nspeed = 0.4\nmotion = \"back_and_forth\"\nwaypoints = [[1.5, 0.0], [-2.5, 0.0]]\n",
    ));
    let mut env = NavEnv::new(m, cfg(|_| {}), 0).expect("env");
    let outcome = loop {
        let st = env
            .step(acrnav_sim::Action { v: 0.0, omega: 0.0 })
            .expect("step");
        if st.terminated || st.truncated {
            break st;
        }
    };
    assert_eq!(outcome.info.outcome, Outcome::Collision);
    assert_eq!(outcome.info.contact, Contact::Mover(0));
}

#[test]
fn bad_observation_values_are_refused_by_name() {
    let err = EnvConfig::from_toml_str("[observation]\nhistory_stride = 0\n", "c.toml")
        .expect_err("stride 0");
    assert!(
        err.to_string().contains("observation.history_stride"),
        "{err}"
    );
    let err = EnvConfig::from_toml_str("[observation]\ngoal_distance_scale = -1.0\n", "c.toml")
        .expect_err("negative scale");
    assert!(
        err.to_string().contains("observation.goal_distance_scale"),
        "{err}"
    );
}
