//! Scenario and configuration validation: every error names the document and the field.

use acrnav_sim::scenario::{Goals, Motion};
use acrnav_sim::{BUILTIN_SCENARIOS, EnvConfig, Scenario, Shape, SimError};

use crate::common::{ORIGIN, arena_toml};

/// A 4 x 4 arena with the start at the origin, then `extra`.
fn doc(extra: &str) -> String {
    arena_toml(4.0, 4.0, (0.0, 0.0), 0.0, (1.5, 1.5), extra)
}

/// Loads a document that must fail; checks the message names the origin and every `needles`.
#[track_caller]
fn assert_scenario_error(text: &str, needles: &[&str]) -> SimError {
    let err = match Scenario::from_toml_str(text, ORIGIN) {
        Ok(s) => panic!("expected an error mentioning {needles:?}, but it loaded: {s:?}"),
        Err(e) => e,
    };
    let msg = err.to_string();
    assert!(
        msg.contains(ORIGIN),
        "error does not name the origin {ORIGIN:?}: {msg}"
    );
    for n in needles {
        assert!(msg.contains(n), "error does not mention {n:?}: {msg}");
    }
    err
}

#[test]
fn valid_base_document_loads() {
    let s = Scenario::from_toml_str(&doc(""), ORIGIN).expect("the base document is valid");
    assert_eq!(s.arena.half_width, 2.0);
    assert_eq!(s.arena.half_height, 2.0);
    assert!(s.statics.is_empty() && s.dynamics.is_empty());
}

#[test]
fn missing_circle_radius() {
    let err = assert_scenario_error(
        &doc("[[static]]\nshape = \"circle\"\ncenter = [1.0, 1.0]\n"),
        &["static[0].radius", "missing"],
    );
    assert!(matches!(err, SimError::Invalid { .. }), "kind: {err:?}");
}

#[test]
fn unknown_keys_are_rejected() {
    let text = doc("").replace("height = 4.0", "height = 4.0\ncolour = \"red\"");
    assert!(text.contains("colour"), "the test inserted the key");
    let err = assert_scenario_error(&text, &["colour"]);
    assert!(matches!(err, SimError::Parse { .. }), "kind: {err:?}");
    assert_scenario_error(
        &doc("[[static]]\nshape = \"circle\"\ncenter = [1.0, 1.0]\nradius = 0.2\nradios = 1.0\n"),
        &["radios"],
    );
    assert_scenario_error(&format!("{}\nfoo = 1\n", doc("")), &["foo"]);
}

#[test]
fn negative_and_zero_sizes() {
    assert_scenario_error(
        &doc("[[static]]\nshape = \"circle\"\ncenter = [1.0, 1.0]\nradius = -0.2\n"),
        &["static[0].radius", "positive"],
    );
    assert_scenario_error(
        &doc("[[static]]\nshape = \"box\"\ncenter = [1.0, 1.0]\nsize = [0.5, 0.0]\n"),
        &["static[0].size", "positive"],
    );
    assert_scenario_error(
        &doc(
            "[[dynamic]]\nradius = -0.1\nspeed = 0.2\nmotion = \"loop\"\nwaypoints = [[1.0, 1.0], [1.0, -1.0]]\n",
        ),
        &["dynamic[0].radius", "positive"],
    );
    let text = doc("").replace("width = 4.0", "width = -4.0");
    assert_scenario_error(&text, &["arena.width", "positive"]);
}

#[test]
fn obstacles_outside_the_arena() {
    // The second obstacle is the bad one: the index in the field must say so.
    assert_scenario_error(
        &doc(
            "[[static]]\nshape = \"circle\"\ncenter = [1.0, 1.0]\nradius = 0.2\n\n\
             [[static]]\nshape = \"circle\"\ncenter = [1.8, 0.0]\nradius = 0.5\n",
        ),
        &["static[1].center", "outside"],
    );
    assert_scenario_error(
        &doc("[[static]]\nshape = \"box\"\ncenter = [1.5, -1.5]\nsize = [1.0, 0.5]\nangle = 0.5\n"),
        &["static[0].center", "outside"],
    );
    assert_scenario_error(
        &doc("[[static]]\nshape = \"wall\"\nfrom = [-1.0, 0.0]\nto = [2.5, 0.0]\n"),
        &["static[0].center", "outside"],
    );
    assert_scenario_error(
        &doc(
            "[[dynamic]]\nradius = 0.2\nspeed = 0.2\nmotion = \"back_and_forth\"\nwaypoints = [[0.0, 1.0], [1.9, 1.0]]\n",
        ),
        &["dynamic[0].waypoints[1]", "outside"],
    );
    let text = doc("").replace("points = [[1.5, 1.5]]", "points = [[1.5, 2.5]]");
    assert_scenario_error(&text, &["goals.points[0]", "outside"]);
}

#[test]
fn dynamic_path_through_static_obstacle() {
    assert_scenario_error(
        &doc(
            "[[static]]\nshape = \"circle\"\ncenter = [0.0, 1.0]\nradius = 0.3\n\n\
             [[dynamic]]\nradius = 0.15\nspeed = 0.3\nmotion = \"back_and_forth\"\n\
             waypoints = [[-1.5, 1.0], [1.5, 1.0]]\n",
        ),
        &["dynamic[0].waypoints", "static[0]"],
    );
    // The same path just clear of the circle (0.3 + 0.15 < 0.5) loads.
    let ok = doc(
        "[[static]]\nshape = \"circle\"\ncenter = [0.0, 1.5]\nradius = 0.3\n\n\
         [[dynamic]]\nradius = 0.15\nspeed = 0.3\nmotion = \"back_and_forth\"\n\
         waypoints = [[-1.5, 1.0], [1.5, 1.0]]\n",
    );
    Scenario::from_toml_str(&ok, ORIGIN).expect("a path 0.5 m from a 0.3 m circle is clear");
}

#[test]
fn wrong_types() {
    let text = doc("").replace("width = 4.0", "width = \"four\"");
    let err = assert_scenario_error(&text, &["width"]);
    assert!(matches!(err, SimError::Parse { .. }), "kind: {err:?}");
    assert_scenario_error(
        &doc("[[static]]\nshape = \"circle\"\ncenter = 1.0\nradius = 0.2\n"),
        &["center"],
    );
    assert_scenario_error(
        &doc("[[static]]\nshape = \"triangle\"\ncenter = [1.0, 1.0]\n"),
        &["triangle"],
    );
}

#[test]
fn start_and_goal_inside_obstacles() {
    assert_scenario_error(
        &doc("[[static]]\nshape = \"circle\"\ncenter = [0.1, 0.0]\nradius = 0.3\n"),
        &["start.position", "static[0]"],
    );
    assert_scenario_error(
        &doc("[[static]]\nshape = \"box\"\ncenter = [1.5, 1.5]\nsize = [0.4, 0.4]\n"),
        &["goals.points[0]", "static[0]"],
    );
}

#[test]
fn config_errors_name_the_field() {
    let check = |text: &str, needles: &[&str]| {
        let msg = match EnvConfig::from_toml_str(text, ORIGIN) {
            Ok(c) => panic!("config should fail ({needles:?}) but loaded: {c:?}"),
            Err(e) => e.to_string(),
        };
        assert!(
            msg.contains(ORIGIN),
            "config error does not name the origin: {msg}"
        );
        for n in needles {
            assert!(
                msg.contains(n),
                "config error does not mention {n:?}: {msg}"
            );
        }
    };
    check("[lidar]\nbeems = 360\n", &["beems"]);
    check("[lidar]\nbeams = 360\nsectors = 400\n", &["lidar.sectors"]);
    check(
        "[episode]\ncollision_distance = 0.1\n",
        &["episode.collision_distance", "robot.radius"],
    );
    check("[episode]\ndt = 0.0\n", &["episode.dt", "positive"]);
    check("[lidar]\nrange_min = 4.0\n", &["lidar.range_max"]);
    check("[robot]\nv_max = \"fast\"\n", &["v_max"]);
    check("[rewards]\nsuccess = 1.0\n", &["rewards"]);

    // Missing keys take the defaults; a partial section keeps the rest.
    let empty = EnvConfig::from_toml_str("", ORIGIN).expect("an empty config is valid");
    assert_eq!(empty, EnvConfig::default(), "empty TOML gives the defaults");
    let c = EnvConfig::from_toml_str("[lidar]\nnoise_std = 0.01\n", ORIGIN).expect("valid");
    assert_eq!(c.lidar.noise_std, 0.01);
    assert_eq!(c.lidar.beams, 360, "other keys keep their defaults");
    assert_eq!(c.episode.max_steps(), 500, "50 s at 0.1 s per step");
}

#[test]
fn builtin_scenarios_load_with_the_papers_counts() {
    for name in BUILTIN_SCENARIOS {
        let s = Scenario::builtin(name).unwrap_or_else(|e| panic!("built-in {name}: {e}"));
        assert_eq!(s.name, name, "name field of built-in {name}");
        assert!(
            matches!(s.goals, Goals::Sample { .. }),
            "built-in {name} samples its goals"
        );
    }
    for (name, dynamics) in [("env1", 4), ("env2", 6), ("env3", 8)] {
        let s = Scenario::builtin(name).expect("loads");
        assert_eq!(s.statics.len(), 6, "{name}: static obstacles");
        assert_eq!(s.dynamics.len(), dynamics, "{name}: moving cylinders");
        assert_eq!(
            (s.arena.half_width, s.arena.half_height),
            (4.0, 3.0),
            "{name}: 8 x 6 m"
        );
        assert_eq!(
            s.start.position,
            nalgebra::Point2::new(-3.2, 0.0),
            "{name}: start"
        );
    }
    let t = Scenario::builtin("train").expect("loads");
    assert_eq!(
        (t.arena.half_width, t.arena.half_height),
        (3.0, 3.0),
        "train: 6 x 6 m"
    );
    assert_eq!(t.start.yaw, None, "train: random start heading");
    assert!(
        t.statics.iter().all(|s| matches!(s, Shape::Box { .. })),
        "train's walls are boxes"
    );
    assert!(
        t.dynamics
            .iter()
            .any(|d| matches!(d.motion, Motion::RandomWalk { .. })),
        "train has a random walker"
    );
    let err = Scenario::builtin("env4").expect_err("no such built-in");
    assert!(
        err.to_string().contains("env4"),
        "unknown built-in error: {err}"
    );
}
