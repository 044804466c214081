//! The action-constrained regularisation of ACR-TD3 (paper equations 3-6), computed from a batch
//! of states and the actor's proposed actions.
//!
//! Everything is read from the observation (see `acrnav_sim::NavEnv::observe`): `sectors` LiDAR
//! minima over `range_max`, then goal distance, goal angle, previous v / v_max, previous
//! omega / omega_max. `d_t` is the smallest sector times `range_max`; its bearing is the centre
//! angle of that sector (sector k is centred on `k * 2 pi / sectors`).

use tch::{Kind, Tensor};

use crate::config::{AcrConfig, ObstacleForm};

/// Where the pieces the regulariser needs sit in an observation, and the physical scales.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsLayout {
    /// Number of LiDAR sectors at the start of the observation.
    pub sectors: usize,
    /// LiDAR maximum range (the sectors' normaliser), m.
    pub range_max: f64,
    /// Linear velocity limit, m/s.
    pub v_max: f64,
    /// Reverse limit, m/s, at most 0 (`robot.v_min` of the simulator; 0 in policy files written
    /// before it existed).
    #[serde(default)]
    pub v_min: f64,
    /// Angular velocity limit, rad/s.
    pub omega_max: f64,
    /// Control step, s.
    pub dt: f64,
    /// Past LiDAR sector vectors after the four scalars (`observation.history` of the simulator;
    /// 0 in policy files written before it existed).
    #[serde(default)]
    pub history: usize,
}

impl ObsLayout {
    /// Observation length: sectors + goal distance + goal angle + previous (v, omega) + history.
    pub fn obs_dim(&self) -> usize {
        self.sectors * (1 + self.history) + 4
    }
}

/// The three terms (batch means) and their weighted sum `Loss_ACR`.
#[derive(Debug)]
pub struct AcrTerms {
    /// `L_sm`, eq. 4.
    pub smooth: Tensor,
    /// `L_sa`, eq. 5.
    pub obstacle: Tensor,
    /// `L_ac`, eq. 6.
    pub boundary: Tensor,
    /// `lambda_sm L_sm + lambda_sa L_sa + lambda_ac L_ac`, eq. 3.
    pub total: Tensor,
}

/// `psi(d)` of eq. 5: `near * (D - d)` below `D`, `exp(-decay * d)` above.
pub fn psi(d: &Tensor, cfg: &AcrConfig) -> Tensor {
    let big_d = cfg.obstacle_threshold;
    let near = (-d + big_d) * cfg.obstacle_near_coef;
    let far = (d * -cfg.obstacle_far_decay).exp();
    near.where_self(&d.lt(big_d), &far)
}

/// Physical (v, omega) of tanh actions `[batch, 2]`: the tensor form of
/// `acrnav_sim::RobotConfig::to_physical`.
pub fn physical(action: &Tensor, layout: &ObsLayout) -> (Tensor, Tensor) {
    let v = (action.select(1, 0) + 1.0) * (0.5 * (layout.v_max - layout.v_min)) + layout.v_min;
    let w = action.select(1, 1) * layout.omega_max;
    (v, w)
}

/// Nearest obstacle distance `d_t` (m) and its bearing (rad) from a batch of observations.
pub fn nearest_obstacle(obs: &Tensor, layout: &ObsLayout) -> (Tensor, Tensor) {
    let sectors = obs.narrow(1, 0, layout.sectors as i64);
    let (min, idx) = sectors.min_dim(1, false);
    let d = min * layout.range_max;
    let bearing = idx.to_kind(Kind::Float) * (std::f64::consts::TAU / layout.sectors as f64);
    (d, bearing)
}

/// Equations 3-6 for states `obs` and the actor's actions `action` (tanh units, with gradient).
pub fn acr_terms(obs: &Tensor, action: &Tensor, layout: &ObsLayout, cfg: &AcrConfig) -> AcrTerms {
    let n = layout.sectors as i64;
    let (v, w) = physical(action, layout);
    let v_prev = obs.select(1, n + 2) * layout.v_max;
    let w_prev = obs.select(1, n + 3) * layout.omega_max;
    let smooth =
        (&v - v_prev).square().mean(Kind::Float) + (&w - w_prev).square().mean(Kind::Float) * 2.0;

    let (d, bearing) = nearest_obstacle(obs, layout);
    let obstacle = match cfg.obstacle_form {
        ObstacleForm::Literal => psi(&d, cfg).mean(Kind::Float),
        ObstacleForm::Predictive => {
            let step = &v * layout.dt;
            let mid = &w * (0.5 * layout.dt);
            let dx = &d * bearing.cos() - &step * mid.cos();
            let dy = &d * bearing.sin() - &step * mid.sin();
            let predicted = (dx.square() + dy.square() + 1e-12).sqrt();
            psi(&predicted, cfg).mean(Kind::Float)
        }
    };

    let boundary = (&v * w.abs())
        .where_self(&v.gt(cfg.boundary_speed), &v.zeros_like())
        .mean(Kind::Float);
    let total =
        &smooth * cfg.smooth_coef + &obstacle * cfg.obstacle_coef + &boundary * cfg.boundary_coef;
    AcrTerms {
        smooth,
        obstacle,
        boundary,
        total,
    }
}
