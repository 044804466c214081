//! The action-constrained regulariser (paper equations 3-6) against hand-computed values on a
//! fixed three-row batch, and which terms carry a gradient back to the actor.

use acrnav_learner::acr::{AcrTerms, acr_terms};
use acrnav_learner::config::{AcrConfig, ObstacleForm};
use acrnav_learner::net::Actor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use super::common::{LAYOUT, OBS_DIM, random_obs, torch_rng_lock, values};

/// One hand-built row: every sector at `fill` except `sector` at `nearest` (both over
/// range_max), then goal distance, goal angle, previous v / v_max, previous omega / omega_max.
fn row(fill: f32, sector: usize, nearest: f32, prev_v: f32, prev_w: f32) -> Vec<f32> {
    let mut r = vec![fill; LAYOUT.sectors];
    r[sector] = nearest;
    r.extend_from_slice(&[0.3, 0.1, prev_v, prev_w]);
    assert_eq!(r.len(), OBS_DIM);
    r
}

/// The fixed batch. With range_max 3.5, v_max 0.5, omega_max 2:
///
/// | row | min sector | d_t (m) | bearing     | v_prev | w_prev | action      | v   | w    |
/// |-----|------------|---------|-------------|--------|--------|-------------|-----|------|
/// | 0   | 5 at 0.05  | 0.175   | pi/4        | 0.2    | -1.0   | (0.6, 0.25) | 0.4 | 0.5  |
/// | 1   | 20 at 0.2  | 0.7     | pi          | 0.5    | 0.0    | (-0.6, -1)  | 0.1 | -2.0 |
/// | 2   | 39 at 0.12 | 0.42    | 39 pi / 20  | 0.0    | 2.0    | (1.0, 0.8)  | 0.5 | 1.6  |
fn fixed_batch() -> (Tensor, Tensor) {
    let rows = [
        row(1.0, 5, 0.05, 0.4, -0.5),
        row(0.9, 20, 0.2, 1.0, 0.0),
        row(0.5, 39, 0.12, 0.0, 1.0),
    ];
    let obs: Vec<f32> = rows.concat();
    let actions = [0.6f32, 0.25, -0.6, -1.0, 1.0, 0.8];
    (
        Tensor::from_slice(&obs).view([3, OBS_DIM as i64]),
        Tensor::from_slice(&actions).view([3, 2]),
    )
}

fn value(t: &Tensor) -> f64 {
    t.double_value(&[])
}

fn assert_close(what: &str, got: f64, expected: f64) {
    let tol = 1e-5 * expected.abs().max(1.0);
    assert!(
        (got - expected).abs() <= tol,
        "{what}: got {got}, expected {expected} (|diff| {:e} > {tol:e})",
        (got - expected).abs()
    );
}

fn terms(form: ObstacleForm, cfg: &AcrConfig) -> AcrTerms {
    let (obs, action) = fixed_batch();
    acr_terms(
        &obs,
        &action,
        &LAYOUT,
        &AcrConfig {
            obstacle_form: form,
            ..cfg.clone()
        },
    )
}

// Eq. 4: mean((v - v_prev)^2) + 2 mean((w - w_prev)^2)
//   v terms: (0.4 - 0.2)^2 + (0.1 - 0.5)^2 + (0.5 - 0)^2 = 0.04 + 0.16 + 0.25 = 0.45 -> 0.15
//   w terms: (0.5 + 1)^2 + (-2 - 0)^2 + (1.6 - 2)^2 = 2.25 + 4 + 0.16 = 6.41 -> 2.13667
//   L_sm = 0.15 + 2 * 2.136667 = 4.423333
const SMOOTH: f64 = 0.15 + 2.0 * 6.41 / 3.0;

// Eq. 5, literal: psi(d_t), psi(d) = 10 (0.35 - d) below 0.35, exp(-2 d) above.
//   psi(0.175) = 1.75, psi(0.7) = exp(-1.4) = 0.2465970, psi(0.42) = exp(-0.84) = 0.4317105
const OBSTACLE_LITERAL: f64 = 0.809_435_829_123_562;

// Eq. 5, predictive: d' = |d_t (cos b, sin b) - v dt (cos(w dt / 2), sin(w dt / 2))|
//   row 0: obstacle ahead-left, robot drives 0.04 m forward: d' = 0.1485972 -> psi 2.0140277
//   row 1: obstacle behind, robot drives 0.01 m away:        d' = 0.7099507 -> psi 0.2417378
//   row 2: obstacle ahead-right (-9 deg), 0.05 m forward:    d' = 0.3715842 -> psi 0.4756046
const OBSTACLE_PREDICTIVE: f64 = 0.910_456_712_664_668;

// Eq. 6: v |w| where v > 0.3 m/s: row 0 0.4 * 0.5 = 0.2, row 1 (v 0.1) 0, row 2 0.5 * 1.6 = 0.8.
const BOUNDARY: f64 = 1.0 / 3.0;

#[test]
fn smoothing_term_matches_hand_computed_value() {
    let t = terms(ObstacleForm::Predictive, &AcrConfig::default());
    assert_close("L_sm (eq. 4)", value(&t.smooth), SMOOTH);
}

#[test]
fn literal_obstacle_term_matches_hand_computed_value() {
    let t = terms(ObstacleForm::Literal, &AcrConfig::default());
    assert_close("L_sa literal (eq. 5)", value(&t.obstacle), OBSTACLE_LITERAL);
}

#[test]
fn predictive_obstacle_term_matches_hand_computed_value() {
    let t = terms(ObstacleForm::Predictive, &AcrConfig::default());
    assert_close(
        "L_sa predictive (eq. 5)",
        value(&t.obstacle),
        OBSTACLE_PREDICTIVE,
    );
}

#[test]
fn predictive_obstacle_term_equals_literal_when_standing_still() {
    // v = 0 (a0 = -1): the robot does not move, so the predicted clearance is d_t itself.
    let (obs, _) = fixed_batch();
    let still = Tensor::from_slice(&[-1.0f32, 0.3, -1.0, -0.7, -1.0, 1.0]).view([3, 2]);
    let cfg = |form| AcrConfig {
        obstacle_form: form,
        ..AcrConfig::default()
    };
    let lit = acr_terms(&obs, &still, &LAYOUT, &cfg(ObstacleForm::Literal));
    let pred = acr_terms(&obs, &still, &LAYOUT, &cfg(ObstacleForm::Predictive));
    assert_close(
        "predictive L_sa at v = 0",
        value(&pred.obstacle),
        value(&lit.obstacle),
    );
    assert_close(
        "literal L_sa at v = 0",
        value(&lit.obstacle),
        OBSTACLE_LITERAL,
    );
}

#[test]
fn boundary_term_matches_hand_computed_value() {
    let t = terms(ObstacleForm::Predictive, &AcrConfig::default());
    assert_close("L_ac (eq. 6)", value(&t.boundary), BOUNDARY);
    // Raising the threshold above row 0's 0.4 m/s leaves only row 2: 0.8 / 3.
    let high = AcrConfig {
        boundary_speed: 0.45,
        ..AcrConfig::default()
    };
    let t = terms(ObstacleForm::Predictive, &high);
    assert_close(
        "L_ac with boundary_speed 0.45",
        value(&t.boundary),
        0.8 / 3.0,
    );
}

#[test]
fn total_is_the_weighted_sum_of_the_three_terms() {
    // Distinct weights so that a swapped coefficient shows.
    let cfg = AcrConfig {
        smooth_coef: 0.3,
        obstacle_coef: 0.7,
        boundary_coef: 1.9,
        ..AcrConfig::default()
    };
    for (form, obstacle) in [
        (ObstacleForm::Literal, OBSTACLE_LITERAL),
        (ObstacleForm::Predictive, OBSTACLE_PREDICTIVE),
    ] {
        let t = terms(form, &cfg);
        let expected = 0.3 * SMOOTH + 0.7 * obstacle + 1.9 * BOUNDARY;
        assert_close(
            &format!("Loss_ACR (eq. 3), {form:?}"),
            value(&t.total),
            expected,
        );
    }
    let off = AcrConfig {
        smooth_coef: 0.0,
        obstacle_coef: 0.0,
        boundary_coef: 0.0,
        ..AcrConfig::default()
    };
    let t = terms(ObstacleForm::Predictive, &off);
    assert_eq!(
        value(&t.total),
        0.0,
        "all coefficients 0 must switch the regulariser off"
    );
}

/// A small actor, 16 observations and its actions (with gradient).
fn actor_and_batch() -> (Actor, Tensor, Tensor) {
    let actor = {
        let _guard = torch_rng_lock();
        tch::manual_seed(11);
        Actor::new(OBS_DIM as i64, &[16, 16], 2)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 16;
    let obs = Tensor::from_slice(&random_obs(&mut rng, n)).view([n as i64, OBS_DIM as i64]);
    let action = actor.forward(&obs);
    (actor, obs, action)
}

/// Gradient of `loss` on the actor's flat parameters (cleared first).
fn actor_grad(actor: &Actor, loss: &Tensor) -> Vec<f32> {
    actor.mlp.flat().shallow_clone().zero_grad();
    loss.backward();
    let g = actor.mlp.flat().grad();
    assert!(g.defined(), "backward left no gradient on the actor");
    values(&g)
}

fn l2(v: &[f32]) -> f64 {
    v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn smoothing_predictive_obstacle_and_boundary_terms_reach_the_actor() {
    // boundary_speed 0.1 instead of 0.3: an untrained actor's tanh outputs sit near 0, i.e.
    // v near 0.25 m/s, so at 0.3 the term might not fire on any row and would have no gradient.
    let cfg = AcrConfig {
        boundary_speed: 0.1,
        obstacle_form: ObstacleForm::Predictive,
        ..AcrConfig::default()
    };
    let (actor, obs, _) = actor_and_batch();
    let v = values(&((actor.forward(&obs).select(1, 0) + 1.0) * (0.5 * LAYOUT.v_max)));
    assert!(
        v.iter().any(|&v| f64::from(v) > cfg.boundary_speed),
        "precondition: some v above boundary_speed, got {v:?}"
    );
    type Pick = fn(&AcrTerms) -> &Tensor;
    let pick: [(&str, Pick); 4] = [
        ("smooth", |t| &t.smooth),
        ("obstacle (predictive)", |t| &t.obstacle),
        ("boundary", |t| &t.boundary),
        ("total", |t| &t.total),
    ];
    for (name, term) in pick {
        let t = acr_terms(&obs, &actor.forward(&obs), &LAYOUT, &cfg);
        let g = actor_grad(&actor, term(&t));
        assert!(
            g.iter().all(|x| x.is_finite()),
            "{name}: non-finite gradient"
        );
        assert!(
            l2(&g) > 1e-6,
            "{name}: gradient on the actor is zero (|g| = {})",
            l2(&g)
        );
    }
}

#[test]
fn literal_obstacle_term_gives_the_actor_no_gradient() {
    // In the literal form d_t is read from the state (the smallest LiDAR sector); it does not
    // depend on the proposed action, so the term is a constant of the actor loss: libtorch does
    // not even record it in the graph, and adding it changes no gradient.
    let (actor, obs, action) = actor_and_batch();
    let lit = AcrConfig {
        obstacle_form: ObstacleForm::Literal,
        ..AcrConfig::default()
    };
    let t = acr_terms(&obs, &action, &LAYOUT, &lit);
    assert!(
        !t.obstacle.requires_grad(),
        "the literal L_sa must not depend on the action"
    );
    assert!(
        value(&t.obstacle) > 0.0,
        "precondition: the literal term is non-zero"
    );
    // Backward through "L_sa + 0 * sum(a)" so that there is a graph to the actor at all.
    let g = actor_grad(&actor, &(&t.obstacle + action.sum(Kind::Float) * 0.0));
    assert!(
        g.iter().all(|&x| x == 0.0),
        "literal L_sa produced a gradient, |g| = {}",
        l2(&g)
    );

    // The total with the literal term has the same gradient as the total without it ...
    let without = AcrConfig {
        obstacle_coef: 0.0,
        ..lit
    };
    let g_lit = actor_grad(
        &actor,
        &acr_terms(&obs, &actor.forward(&obs), &LAYOUT, &lit).total,
    );
    let g_none = actor_grad(
        &actor,
        &acr_terms(&obs, &actor.forward(&obs), &LAYOUT, &without).total,
    );
    assert_eq!(
        g_lit, g_none,
        "the literal term changed the total's gradient"
    );
    // ... while the predictive form does change it.
    let pred = AcrConfig {
        obstacle_form: ObstacleForm::Predictive,
        ..lit
    };
    let g_pred = actor_grad(
        &actor,
        &acr_terms(&obs, &actor.forward(&obs), &LAYOUT, &pred).total,
    );
    let diff: Vec<f32> = g_pred.iter().zip(&g_none).map(|(a, b)| a - b).collect();
    assert!(
        l2(&diff) > 1e-6,
        "the predictive term should add a gradient, |diff| = {}",
        l2(&diff)
    );
}
