//! The procedural training worlds: seeded determinism, validity and solvability of every world,
//! goals clear of every mover's reach, and the scenario-file form.

use std::sync::Arc;

use acrnav_sim::generator::static_path_exists;
use acrnav_sim::scenario::Goals;
use acrnav_sim::{EnvConfig, NavEnv, Scenario};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const GEN: &str = r#"
name = "gen-test"
[generator]
goal_distance = [1.0, 7.0]
"#;

fn generator() -> Arc<Scenario> {
    Arc::new(Scenario::from_toml_str(GEN, "gen.toml").expect("generator loads"))
}

#[test]
fn same_seed_same_worlds_other_seed_other_worlds() {
    let g = generator();
    let g = g.generator.as_ref().expect("a generator scenario");
    let draw = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..5)
            .map(|_| format!("{:?}", g.generate(&mut rng).expect("world")))
            .collect::<Vec<_>>()
    };
    assert_eq!(draw(3), draw(3));
    assert_ne!(draw(3), draw(4));
}

#[test]
fn every_generated_world_is_valid_and_solvable() {
    let g = generator();
    let spec = g.generator.as_ref().expect("generator").spec.clone();
    let config = Arc::new(EnvConfig::default());
    let mut env = NavEnv::new(g, config, 11).expect("env");
    let mut distances = Vec::new();
    let mut movers = 0;
    for episode in 0..300 {
        if episode > 0 {
            env.reset().expect("reset draws a new world");
        }
        let w = env.scenario();
        let start = w.start.position;
        let Goals::List { points, .. } = &w.goals else {
            panic!("a generated world lists its goal")
        };
        let goal = points[0];
        assert_eq!(env.goal(), goal);
        let a = w.arena;
        assert!(
            a.contains_disk(start, spec.start_clearance),
            "{episode}: start inside"
        );
        assert!(
            a.contains_disk(goal, spec.goal_clearance),
            "{episode}: goal inside"
        );
        for s in &w.statics {
            assert!(
                s.nearest(start).0 >= spec.start_clearance,
                "{episode}: start clear"
            );
            assert!(
                s.nearest(goal).0 >= spec.goal_clearance,
                "{episode}: goal clear"
            );
        }
        for d in &w.dynamics {
            assert!(
                d.reach_distance(goal) >= spec.goal_clearance + d.radius,
                "{episode}: goal off mover reach"
            );
            assert!(
                d.reach_distance(start) >= spec.start_keep_out + d.radius,
                "{episode}: start off mover reach"
            );
            assert!((spec.mover_speed[0]..=spec.mover_speed[1]).contains(&d.speed));
        }
        assert!(
            static_path_exists(&a, &w.statics, start, goal, spec.path_margin, spec.grid),
            "{episode}: a static path joins start and goal"
        );
        assert!((spec.statics[0]..=spec.statics[1]).contains(&w.statics.len()));
        assert!(w.dynamics.len() <= spec.movers[1]);
        movers += w.dynamics.len();
        distances.push((goal - start).norm());
        // The world round-trips through the simulator: a step runs and observes.
        let _ = env
            .step(acrnav_sim::Action { v: 0.2, omega: 0.0 })
            .expect("step");
        assert_eq!(env.observation().len(), env.obs_dim());
        if env.is_done() {
            continue;
        }
    }
    // Goal distances span the range: some short, some beyond the test worlds' 5.5 m.
    assert!(distances.iter().any(|&d| d < 2.0));
    assert!(distances.iter().any(|&d| d > 5.5));
    assert!(distances.iter().all(|&d| (0.99..=7.01).contains(&d)));
    assert!(
        movers as f64 / 300.0 >= 3.0,
        "movers are placed (mean {})",
        movers as f64 / 300.0
    );
}

#[test]
fn static_path_check_sees_a_sealed_wall() {
    let sealed = Scenario::from_toml_str(
        r#"
name = "sealed"
[arena]
width = 6.0
height = 4.0
[start]
position = [-2.0, 0.0]
[goals]
mode = "list"
points = [[2.0, 0.0]]
[[static]]
shape = "wall"
from = [0.0, -2.0]
to = [0.0, 2.0]
thickness = 0.2
"#,
        "sealed.toml",
    )
    .expect("loads");
    let (s, g) = (sealed.start.position, nalgebra::Point2::new(2.0, 0.0));
    assert!(!static_path_exists(
        &sealed.arena,
        &sealed.statics,
        s,
        g,
        0.18,
        0.1
    ));
    assert!(static_path_exists(&sealed.arena, &[], s, g, 0.18, 0.1));
}

#[test]
fn bad_generator_values_are_refused_by_name() {
    let err = Scenario::from_toml_str("name = \"g\"\n[generator]\nmovers = [5, 2]\n", "g.toml")
        .expect_err("min > max");
    assert!(err.to_string().contains("generator.movers"), "{err}");
    let err = Scenario::from_toml_str("name = \"g\"\n[generator]\nspeed = 1.0\n", "g.toml")
        .expect_err("unknown key");
    assert!(err.to_string().contains("speed"), "{err}");
}

#[test]
fn shipped_training_generator_loads() {
    let s = Scenario::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/gen-train.toml"
    ))
    .expect("scenarios/gen-train.toml");
    assert!(s.generator.is_some());
}
