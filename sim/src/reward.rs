//! The multilayer reward of the paper, equations 7-13, each term kept apart for logging.

use nalgebra::{Point2, Vector2};
use serde::Serialize;

use crate::config::RewardConfig;
use crate::geometry::Real;

/// How an episode stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Still going.
    Running,
    /// Reached the goal (terminated).
    Success,
    /// Came closer than the collision distance to an obstacle (terminated).
    Collision,
    /// Ran out of time (truncated: the value of the last state must be bootstrapped).
    Timeout,
}

impl Outcome {
    /// Success or collision: the episode ended in a true terminal state.
    pub fn is_terminated(self) -> bool {
        matches!(self, Outcome::Success | Outcome::Collision)
    }

    /// Timeout: the episode was cut short.
    pub fn is_truncated(self) -> bool {
        self == Outcome::Timeout
    }
}

/// The terms of equation 7, each as in its own equation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RewardTerms {
    /// `R_term`, eq. 8.
    pub termination: Real,
    /// `R_yaw`, eq. 9.
    pub heading: Real,
    /// `R_gdis`, eq. 10.
    pub goal_distance: Real,
    /// `R_odis`, eq. 11.
    pub obstacle_distance: Real,
    /// `R_v`, eq. 12.
    pub linear_velocity: Real,
    /// `R_w`, eq. 13.
    pub angular_velocity: Real,
    /// `r`, the constant per-step reward.
    pub step: Real,
    /// `R_mov`, the mover-approach term (not in the paper; 0 unless `reward.mover_coef` is set).
    pub mover: Real,
    /// Their sum `R`.
    pub total: Real,
}

impl RewardTerms {
    /// Number of terms (not counting the sum).
    pub const COUNT: usize = 8;

    /// Short names of the terms, in [`RewardTerms::parts`] order (the metrics' `r_*` keys).
    pub const NAMES: [&'static str; Self::COUNT] = [
        "r_term", "r_yaw", "r_gdis", "r_odis", "r_v", "r_w", "r_step", "r_mov",
    ];

    /// The terms (not their sum) in equation 7's order: termination, heading, goal distance,
    /// obstacle distance, linear velocity, angular velocity, step; then the mover-approach term.
    pub fn parts(&self) -> [Real; Self::COUNT] {
        [
            self.termination,
            self.heading,
            self.goal_distance,
            self.obstacle_distance,
            self.linear_velocity,
            self.angular_velocity,
            self.step,
            self.mover,
        ]
    }
}

/// What the reward of one step depends on.
#[derive(Debug, Clone, Copy)]
pub struct RewardInput {
    /// Outcome after the step.
    pub outcome: Outcome,
    /// Heading angle to the goal `alpha`, radians.
    pub heading_angle: Real,
    /// Goal distance `d_g`, m.
    pub goal_distance: Real,
    /// Progress towards the goal this step, `d_{t-1} - d_t`, m.
    pub progress: Real,
    /// Nearest obstacle distance `d_t`, m.
    pub obstacle_distance: Real,
    /// Linear velocity `v` commanded this step, m/s.
    pub v: Real,
    /// Angular velocity `omega` commanded this step, rad/s.
    pub omega: Real,
    /// [`mover_risk`] after the step (0 when the mover-approach term is off).
    pub mover_risk: Real,
}

/// A mover as the mover-approach term sees it: centre, velocity, radius.
#[derive(Debug, Clone, Copy)]
pub struct MovingDisk {
    /// Centre, m.
    pub center: Point2<Real>,
    /// Velocity, m/s.
    pub velocity: Vector2<Real>,
    /// Radius, m.
    pub radius: Real,
}

/// Risk in [0, 1] that the robot (at `robot`, moving at `robot_velocity`) and one of `movers`
/// pass each other closely within `horizon` s, all at constant velocity: for each mover the
/// time `t` in `[0, horizon]` of closest approach and the clearance `gap` there (centre distance
/// minus the mover's radius minus `collision_distance`); its risk is
/// `(1 - gap / margin)^+ * (1 - t / horizon)`, near and soon counting most. The maximum over
/// movers; 0 without movers.
pub fn mover_risk(
    robot: Point2<Real>,
    robot_velocity: Vector2<Real>,
    movers: impl IntoIterator<Item = MovingDisk>,
    collision_distance: Real,
    horizon: Real,
    margin: Real,
) -> Real {
    debug_assert!(
        horizon > 0.0 && margin > 0.0,
        "horizon and margin are positive"
    );
    let mut worst: Real = 0.0;
    for m in movers {
        let p = m.center - robot;
        let u = m.velocity - robot_velocity;
        let uu = u.norm_squared();
        let t = if uu > 1e-12 {
            (-p.dot(&u) / uu).clamp(0.0, horizon)
        } else {
            0.0
        };
        let gap = (p + u * t).norm() - m.radius - collision_distance;
        let near = (1.0 - gap.max(0.0) / margin).max(0.0);
        worst = worst.max(near * (1.0 - t / horizon));
    }
    debug_assert!((0.0..=1.0).contains(&worst), "risk {worst} outside [0, 1]");
    worst
}

/// Evaluates equations 7-13.
pub fn reward(cfg: &RewardConfig, x: &RewardInput) -> RewardTerms {
    let termination = match x.outcome {
        Outcome::Success => cfg.success,
        Outcome::Collision => cfg.collision,
        Outcome::Timeout => cfg.timeout,
        Outcome::Running => 0.0,
    };
    let heading = -cfg.yaw_coef * x.heading_angle * x.heading_angle;
    let dg = x.goal_distance;
    let goal_distance = if dg > cfg.goal_switch_distance {
        cfg.goal_far_coef * (1.0 - dg)
    } else {
        cfg.goal_near_coef * (1.0 - dg)
    } + cfg.goal_progress_coef * x.progress;
    let (d, big_d) = (x.obstacle_distance, cfg.obstacle_threshold);
    let obstacle_distance = if d < big_d {
        -cfg.obstacle_near_coef * ((2.0 * big_d - d) / big_d)
    } else {
        -cfg.obstacle_far_coef * (-cfg.obstacle_far_decay * d).exp()
    };
    // Eq. 12 as written: "v less than 0.05 m/s" pays r_v, so with `robot.v_min < 0` reversing
    // costs what standing costs (the reverse ablation); `reverse_pays_deviation` charges a
    // reverse velocity eq. 12's deviation penalty instead (measured as its own ablation).
    let stood = if cfg.reverse_pays_deviation {
        x.v.abs() <= cfg.slow_speed
    } else {
        x.v <= cfg.slow_speed
    };
    let linear_velocity = if stood {
        cfg.slow_penalty
    } else {
        -(cfg.speed_coef * (cfg.desired_speed - x.v)).powi(2)
    };
    let angular_velocity = -cfg.omega_coef * x.omega * x.omega;
    let step = cfg.step;
    let mover = -cfg.mover_coef * x.mover_risk;
    let total = termination
        + heading
        + goal_distance
        + obstacle_distance
        + linear_velocity
        + angular_velocity
        + step
        + mover;
    RewardTerms {
        termination,
        heading,
        goal_distance,
        obstacle_distance,
        linear_velocity,
        angular_velocity,
        step,
        mover,
        total,
    }
}
