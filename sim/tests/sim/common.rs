//! Helpers shared by the test modules.

use std::fmt::Display;
use std::sync::Arc;

use acrnav_sim::{Action, EnvConfig, NavEnv, Outcome, Pose, Real, Scenario, Shape, Step};
use nalgebra::Point2;

/// Origin given to every inline scenario, so that error messages can be checked for it.
pub const ORIGIN: &str = "test.toml";

/// Parses an inline scenario, panicking with the document when it does not load.
pub fn scenario(text: &str) -> Arc<Scenario> {
    Arc::new(
        Scenario::from_toml_str(text, ORIGIN)
            .unwrap_or_else(|e| panic!("test scenario does not load: {e}\n--- text ---\n{text}")),
    )
}

/// A built-in scenario.
pub fn builtin(name: &str) -> Arc<Scenario> {
    Arc::new(Scenario::builtin(name).unwrap_or_else(|e| panic!("built-in scenario {name}: {e}")))
}

/// TOML of an arena `width` x `height` with a fixed start and a single listed goal, followed by
/// `extra` (obstacle tables).
pub fn arena_toml(
    width: Real,
    height: Real,
    start: (Real, Real),
    yaw: Real,
    goal: (Real, Real),
    extra: &str,
) -> String {
    format!(
        r#"
name = "test"
[arena]
width = {width:?}
height = {height:?}
[start]
position = [{:?}, {:?}]
yaw = {yaw:?}
[goals]
mode = "list"
points = [[{:?}, {:?}]]
{extra}
"#,
        start.0, start.1, goal.0, goal.1
    )
}

/// The default configuration.
pub fn default_config() -> Arc<EnvConfig> {
    Arc::new(EnvConfig::default())
}

/// A new environment, panicking with the error.
pub fn env(scenario: &Arc<Scenario>, config: &Arc<EnvConfig>, seed: u64) -> NavEnv {
    NavEnv::new(scenario.clone(), config.clone(), seed)
        .unwrap_or_else(|e| panic!("NavEnv::new({}, seed {seed}): {e}", scenario.name))
}

/// Steps and panics on an error.
pub fn step(env: &mut NavEnv, v: Real, omega: Real) -> Step {
    env.step(Action { v, omega })
        .unwrap_or_else(|e| panic!("step(v={v}, omega={omega}) failed: {e}"))
}

/// Steps with a constant command until the episode ends or `limit` steps pass; returns every step.
pub fn run_until_done(env: &mut NavEnv, v: Real, omega: Real, limit: usize) -> Vec<Step> {
    let mut steps = Vec::new();
    for _ in 0..limit {
        let s = step(env, v, omega);
        let done = s.terminated || s.truncated;
        steps.push(s);
        if done {
            break;
        }
    }
    steps
}

/// Exact distance from `p` to the nearest obstacle or wall surface, computed from the public
/// shape queries (0 inside an obstacle, negative outside the arena).
pub fn clearance(scenario: &Scenario, shapes: &[Shape], p: Point2<Real>) -> Real {
    shapes
        .iter()
        .map(|s| s.nearest(p).0)
        .fold(scenario.arena.nearest(p).0, Real::min)
}

/// Pose shorthand.
pub fn pose(x: Real, y: Real, yaw: Real) -> Pose {
    Pose { x, y, yaw }
}

/// Asserts `|actual - expected| <= tol` with a message naming the quantity.
#[track_caller]
pub fn assert_close(
    actual: impl Into<f64>,
    expected: impl Into<f64>,
    tol: f64,
    what: impl Display,
) {
    let (a, e) = (actual.into(), expected.into());
    assert!(
        (a - e).abs() <= tol,
        "{what}: got {a}, expected {e} (difference {:e}, tolerance {tol:e})",
        a - e
    );
}

/// Asserts the outcome flags of a final step.
#[track_caller]
pub fn assert_outcome(step: &Step, outcome: Outcome) {
    assert_eq!(
        step.info.outcome, outcome,
        "outcome after step {} at pose {:?}",
        step.info.step, step.info.pose
    );
    assert_eq!(
        step.terminated,
        outcome.is_terminated(),
        "terminated flag for {outcome:?}"
    );
    assert_eq!(
        step.truncated,
        outcome.is_truncated(),
        "truncated flag for {outcome:?}"
    );
}

/// Bit patterns of a float slice, for bit-exact comparisons.
pub fn bits(values: &[Real]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

pub use acrnav_test_support::f32_in;
