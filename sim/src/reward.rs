//! The multilayer reward of the paper, equations 7-13, each term kept apart for logging.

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
    /// Their sum `R`.
    pub total: Real,
}

impl RewardTerms {
    /// Short names of the seven terms, in [`RewardTerms::parts`] order (the metrics' `r_*` keys).
    pub const NAMES: [&'static str; 7] = [
        "r_term", "r_yaw", "r_gdis", "r_odis", "r_v", "r_w", "r_step",
    ];

    /// The seven terms (not their sum) in equation 7's order: termination, heading, goal
    /// distance, obstacle distance, linear velocity, angular velocity, step.
    pub fn parts(&self) -> [Real; 7] {
        [
            self.termination,
            self.heading,
            self.goal_distance,
            self.obstacle_distance,
            self.linear_velocity,
            self.angular_velocity,
            self.step,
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
    let linear_velocity = if x.v <= cfg.slow_speed {
        cfg.slow_penalty
    } else {
        -(cfg.speed_coef * (cfg.desired_speed - x.v)).powi(2)
    };
    let angular_velocity = -cfg.omega_coef * x.omega * x.omega;
    let step = cfg.step;
    let total = termination
        + heading
        + goal_distance
        + obstacle_distance
        + linear_velocity
        + angular_velocity
        + step;
    RewardTerms {
        termination,
        heading,
        goal_distance,
        obstacle_distance,
        linear_velocity,
        angular_velocity,
        step,
        total,
    }
}
