//! Simulator settings that do not depend on the world: robot, LiDAR, episode rules and reward constants.
//!
//! Every section is optional in TOML; a missing key takes the default written once in the section's
//! `Default` impl, an unknown key is rejected. [`EnvConfig::validate`] checks ranges and consistency.
//!
//! Where the paper gives no number, the default and its source are documented on the field.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError, invalid};

/// All simulator settings. TOML layout: `[robot]`, `[lidar]`, `[observation]`, `[episode]`,
/// `[goals]`, `[reward]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Robot body and velocity limits.
    pub robot: RobotConfig,
    /// The 2D LiDAR.
    pub lidar: LidarConfig,
    /// What the policy sees: goal-distance normalisation, LiDAR history.
    pub observation: ObservationConfig,
    /// Test-protocol rules of goal sampling that apply to every scenario.
    pub goals: GoalRulesConfig,
    /// Control step and termination rules.
    pub episode: EpisodeConfig,
    /// Constants of the multilayer reward (paper equations 7-13).
    pub reward: RewardConfig,
}

/// A TurtleBot3-burger-like differential-drive robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Radius of the circular footprint in m. 0.105 m: the circle circumscribing the burger's
    /// 138 x 178 mm base around its LiDAR. Used for rendering, free-space checks and the overlap test;
    /// collisions are declared earlier, at `episode.collision_distance`.
    pub radius: f32,
    /// Maximum linear velocity in m/s (paper section 4: 0.5).
    pub v_max: f32,
    /// Most negative linear velocity in m/s, at most 0: the reverse limit. The paper gives only the
    /// maximum; 0 (no reversing, the common choice of mapless-navigation work and this project's
    /// default) keeps every earlier run's action mapping. A TurtleBot3 can reverse, and with a
    /// 360-degree LiDAR it sees what is behind it; `-0.25` lets a robot that a mover approaches
    /// head-on back off instead of standing in the mover's path (issue "Navigation that works").
    pub v_min: f32,
    /// Maximum angular velocity magnitude in rad/s (paper section 4: 2).
    pub omega_max: f32,
}

impl RobotConfig {
    /// Maps policy outputs in [-1, 1] ([`crate::ACT_DIM`] per robot: v first, omega second) to
    /// velocity commands: `v = v_min + (a0 + 1) / 2 * (v_max - v_min)`, `omega = a1 * omega_max`.
    /// The one mapping: training, evaluation and the actor-workers all act through it (the
    /// learner's tensor form, `acrnav_learner::acr::physical`, is the same affine map).
    pub fn to_physical(&self, normalized: &[f32], physical: &mut [f32]) {
        debug_assert_eq!(normalized.len(), physical.len());
        debug_assert_eq!(normalized.len() % crate::ACT_DIM, 0);
        for (p, a) in physical
            .chunks_exact_mut(crate::ACT_DIM)
            .zip(normalized.chunks_exact(crate::ACT_DIM))
        {
            p[0] = self.v_min + (a[0] + 1.0) * 0.5 * (self.v_max - self.v_min);
            p[1] = a[1] * self.omega_max;
        }
    }
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            radius: 0.105,
            v_max: 0.5,
            v_min: 0.0,
            omega_max: 2.0,
        }
    }
}

/// A 360-degree scanning LiDAR mounted at the robot's centre. Beam 0 looks forward, beams go
/// counter-clockwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Number of beams over 360 degrees (TurtleBot3 LDS-01: 360).
    pub beams: usize,
    /// Minimum range in m; closer returns are clamped up to it (LDS-01: 0.12).
    pub range_min: f32,
    /// Maximum range in m; no return is reported as this value (LDS-01: 3.5).
    pub range_max: f32,
    /// Standard deviation of additive Gaussian range noise in m (0 = exact).
    pub noise_std: f32,
    /// Number of sectors in the observation; each sector reports the minimum of its beams.
    /// 40, as the closest public peer (turtlebot3_drlnav) feeds 40 samples: 9 beams per sector at
    /// 360 beams, so a 0.15 m cylinder at 3.5 m (4.9 degrees wide) always falls in some sector.
    pub sectors: usize,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: 360,
            range_min: 0.12,
            range_max: 3.5,
            noise_std: 0.0,
            sectors: 40,
        }
    }
}

/// How the goal distance is scaled into the observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalNorm {
    /// Divided by the scenario's arena diagonal (8.49 m in the 6 x 6 m training arena, 10 m in
    /// the 8 x 6 m test worlds): the same distance reads 15 % smaller at test time. The original
    /// behaviour, kept for the paper-protocol arm and the policies trained with it.
    Diagonal,
    /// Divided by the constant `goal_distance_scale`, the same in every world.
    Constant,
}

/// How LiDAR history enters the observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HistoryMode {
    /// The past sector vectors themselves (each / `range_max`).
    Frames,
    /// The change of each sector since that past scan: `(now - past) / range_max`, in [-1, 1].
    /// Zero for static surfaces seen from a still robot, so a mover shows up directly.
    Delta,
}

/// What the policy observes (the layout of [`crate::NavEnv::observe`]):
/// `sectors` LiDAR minima, goal distance, goal angle, previous v, previous omega, then
/// `history` past sector vectors (newest first), `history_stride` control steps apart.
/// The defaults are the paper's single-scan observation with the original diagonal
/// normalisation, so policies trained before this section existed read it unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    /// Goal-distance normalisation (see [`GoalNorm`]).
    pub goal_norm: GoalNorm,
    /// Divisor of the goal distance with `goal_norm = "constant"`, m; the value is clipped to 1.
    /// 10 m: the diagonal of the 8 x 6 m test worlds, so their goals read as they did before and
    /// every goal of the training generator (at most 7 m) stays below 1.
    pub goal_distance_scale: f32,
    /// Past LiDAR sector vectors appended to the observation (0 = the paper's single scan).
    pub history: usize,
    /// Control steps between two of those scans (and from the newest to the current one).
    pub history_stride: usize,
    /// Frames or differences (see [`HistoryMode`]).
    pub history_mode: HistoryMode,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            goal_norm: GoalNorm::Diagonal,
            goal_distance_scale: 10.0,
            history: 0,
            history_stride: 3,
            history_mode: HistoryMode::Delta,
        }
    }
}

impl ObservationConfig {
    /// Observation length for `sectors` LiDAR sectors.
    pub fn obs_dim(&self, sectors: usize) -> usize {
        sectors * (1 + self.history) + 4
    }
}

/// Which positions of the moving cylinders a sampled goal must keep `clearance` from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MoverClearance {
    /// Only where the movers are when the episode starts (the original rule: a goal may lie on
    /// a mover's path, and about 79 % of env3's goals lie within 0.5 m of one).
    Start,
    /// Their whole path (or random-walk region), so no mover ever sits on the goal.
    Path,
}

/// Goal-sampling rules applied on top of each scenario's `[goals]` section: a protocol choice of
/// the evaluation, not a property of the world, so one scenario file serves both protocols.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct GoalRulesConfig {
    /// See [`MoverClearance`]; `None` keeps each scenario's own `goals.mover_clearance`.
    pub mover_clearance: Option<MoverClearance>,
}

/// Control step and the paper's termination rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Control step in s (one action per step).
    pub dt: f32,
    /// Longest distance in m that the robot or any obstacle may move within one physics sub-step;
    /// a control step is split into as many sub-steps as needed. 0.05 m is well under the 0.26 m
    /// diameter of the collision disk, so nothing tunnels through a thin wall.
    pub max_substep_distance: f32,
    /// Success when the goal is closer than this, in m (paper: 0.2).
    pub goal_tolerance: f32,
    /// Collision when the nearest obstacle surface is closer to the robot centre than this, in m
    /// (paper: 0.13). Must be at least `robot.radius`.
    pub collision_distance: f32,
    /// Episode timeout in simulated seconds (paper: 50). A timeout is a truncation, not a termination.
    pub timeout: f32,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            dt: 0.1,
            max_substep_distance: 0.05,
            goal_tolerance: 0.2,
            collision_distance: 0.13,
            timeout: 50.0,
        }
    }
}

impl EpisodeConfig {
    /// Number of control steps before the timeout truncates the episode.
    pub fn max_steps(&self) -> u32 {
        // A tiny epsilon so that 50 / 0.1 gives 500, not 501.
        ((self.timeout / self.dt) - 1e-9).ceil().max(1.0) as u32
    }
}

/// Constants of the multilayer reward `R = R_term + R_yaw + R_gdis + R_odis + R_v + R_w + r`
/// (paper equation 7). The paper prints the shape constants of equations 9-13 (kept here as the
/// defaults) but none of `r_s`, `r_c`, `r_v`, `r`, `D` or `V`; those defaults are reasoned below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// `r_s`, eq. 8: reward on success. +2500, as turtlebot3_drlnav (the closest public peer).
    pub success: f32,
    /// `r_c`, eq. 8: reward on collision. -2000, as turtlebot3_drlnav.
    pub collision: f32,
    /// Eq. 8: reward on timeout (paper: 0).
    pub timeout: f32,
    /// Eq. 9: `R_yaw = -yaw_coef * alpha^2` (paper: 1).
    pub yaw_coef: f32,
    /// Eq. 10: `R_gdis = far * (1 - d_g)` when `d_g > switch` (paper: 2).
    pub goal_far_coef: f32,
    /// Eq. 10: `R_gdis = near * (1 - d_g)` when `d_g <= switch` (paper: 4).
    pub goal_near_coef: f32,
    /// Eq. 10: distance in m where the goal-distance slope changes (paper: 1).
    pub goal_switch_distance: f32,
    /// Progress reward added to `R_gdis`: `coef * (d_{t-1} - d_t)` (m), 0 = the paper's eq. 10
    /// alone. Unlike eq. 10, which charges `far * d_g` every step wherever the robot is (about
    /// -6.8 per step at a 4.4 m start), progress pays for approaching and costs nothing for
    /// waiting, so yielding to a mover can pay. Set `goal_far_coef = goal_near_coef = 0` to use it
    /// in place of eq. 10.
    pub goal_progress_coef: f32,
    /// `D`, eqs. 5 and 11: obstacle distance threshold in m. 0.35 m: 0.22 m of clearance beyond the
    /// 0.13 m collision distance, i.e. 0.44 s at full speed, about the time a 0.5 m/s robot needs to
    /// turn away (pi/2 at 2 rad/s is 0.79 s, half of that already clears a head-on course).
    pub obstacle_threshold: f32,
    /// Eq. 11: `R_odis = -near * (2D - d_t) / D` when `d_t < D` (paper: 10).
    pub obstacle_near_coef: f32,
    /// Eq. 11: `R_odis = -far * exp(-decay * d_t)` when `d_t >= D` (paper: 2).
    pub obstacle_far_coef: f32,
    /// Eq. 11: exponential decay rate per m (paper: 2).
    pub obstacle_far_decay: f32,
    /// `V`, eq. 12: desired linear velocity in m/s. 0.3: 60 % of the 0.5 m/s limit. The peer's 0.22 is
    /// the burger's own top speed; with the paper's 0.5 limit, 0.3 still finishes a 4.5 m path
    /// (the paper's Table 3 lengths) in 15 s, well inside the 50 s timeout.
    pub desired_speed: f32,
    /// Eq. 12: below this speed in m/s the robot counts as stopped or spinning in place (paper: 0.05).
    pub slow_speed: f32,
    /// `r_v`, eq. 12: fixed reward when `v <= slow_speed`. -10: worse than the worst moving penalty
    /// `-(10 (V - v))^2` at v just above 0.05 (-6.25), so standing or spinning never pays.
    pub slow_penalty: f32,
    /// Eq. 12: `R_v = -(coef * (V - v))^2` when `v > slow_speed` (paper: 10).
    pub speed_coef: f32,
    /// How eq. 12 charges reversing (only reachable with `robot.v_min < 0`). `false` (default):
    /// as written, "v less than 0.05 m/s" pays `r_v`, so reversing costs what standing costs.
    /// `true`: only `|v| <= slow_speed` pays `r_v`, and a reverse velocity pays the deviation
    /// penalty like any other, `-(coef (V - v))^2` (-30.25 at -0.25 m/s with V = 0.3), so backing
    /// away is dearer than waiting and is chosen only to escape.
    pub reverse_pays_deviation: bool,
    /// Eq. 13: `R_w = -coef * omega^2` (paper: 0.5).
    pub omega_coef: f32,
    /// `r`, eq. 7: constant reward every step. -1, as turtlebot3_drlnav.
    pub step: f32,
    /// Mover-approach term (not in the paper; 0 = off, the paper's eq. 7):
    /// `R_mov = -mover_coef * risk`, `risk` in [0, 1] from [`crate::reward::mover_risk`]: how
    /// close, and how soon, the robot at its commanded velocity and each mover at its velocity
    /// over the last step pass each other within `mover_horizon`. Shaping from the simulator's
    /// own state (the policy never sees it): eq. 11 charges only the nearest surface now, so a
    /// mover closing at 0.4 m/s costs nothing until it is within reach; this term charges the
    /// course that leads there while turning or waiting can still avoid it.
    pub mover_coef: f32,
    /// Look-ahead of the mover-approach term in s. 2 s: a 0.4 m/s mover and the robot at 0.3 m/s
    /// close 1.4 m, about the robot's sight of a crossing line at the movers' spacing.
    pub mover_horizon: f32,
    /// Clearance in m (beyond the collision distance) below which a predicted pass counts as a
    /// near miss in the mover-approach term. 0.3 m: about one robot length.
    pub mover_margin: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            success: 2500.0,
            collision: -2000.0,
            timeout: 0.0,
            yaw_coef: 1.0,
            goal_far_coef: 2.0,
            goal_near_coef: 4.0,
            goal_switch_distance: 1.0,
            goal_progress_coef: 0.0,
            obstacle_threshold: 0.35,
            obstacle_near_coef: 10.0,
            obstacle_far_coef: 2.0,
            obstacle_far_decay: 2.0,
            desired_speed: 0.3,
            slow_speed: 0.05,
            slow_penalty: -10.0,
            speed_coef: 10.0,
            reverse_pays_deviation: false,
            omega_coef: 0.5,
            step: -1.0,
            mover_coef: 0.0,
            mover_horizon: 2.0,
            mover_margin: 0.3,
        }
    }
}

fn check(origin: &str, ok: bool, field: &str, message: impl Into<String>) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(invalid(origin, field, message))
    }
}

fn finite_positive(origin: &str, field: &str, value: f32) -> Result<()> {
    check(
        origin,
        value.is_finite() && value > 0.0,
        field,
        format!("must be a positive number, got {value}"),
    )
}

impl EnvConfig {
    /// Parses a TOML document; `origin` names it in errors (a file path, say).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let config: Self = toml::from_str(text).map_err(|e| SimError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Reads and validates a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every value's range and their consistency; the error names the field.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let r = &self.robot;
        finite_positive(origin, "robot.radius", r.radius)?;
        finite_positive(origin, "robot.v_max", r.v_max)?;
        check(
            origin,
            r.v_min.is_finite() && r.v_min <= 0.0 && r.v_min > -r.v_max * 4.0,
            "robot.v_min",
            format!(
                "must be finite, at most 0 and above -4 * v_max (the reverse limit), got {}",
                r.v_min
            ),
        )?;
        finite_positive(origin, "robot.omega_max", r.omega_max)?;

        let l = &self.lidar;
        check(
            origin,
            l.beams >= 1 && l.beams <= 100_000,
            "lidar.beams",
            format!("must be in 1..=100000, got {}", l.beams),
        )?;
        check(
            origin,
            l.range_min.is_finite() && l.range_min >= 0.0,
            "lidar.range_min",
            "must be >= 0",
        )?;
        finite_positive(origin, "lidar.range_max", l.range_max)?;
        check(
            origin,
            l.range_max > l.range_min,
            "lidar.range_max",
            "must be greater than lidar.range_min",
        )?;
        check(
            origin,
            l.noise_std.is_finite() && l.noise_std >= 0.0,
            "lidar.noise_std",
            "must be >= 0",
        )?;
        check(
            origin,
            l.sectors >= 1 && l.sectors <= l.beams,
            "lidar.sectors",
            format!(
                "must be in 1..=lidar.beams ({}), got {}",
                l.beams, l.sectors
            ),
        )?;

        let o = &self.observation;
        finite_positive(
            origin,
            "observation.goal_distance_scale",
            o.goal_distance_scale,
        )?;
        check(
            origin,
            o.history <= 16,
            "observation.history",
            format!("must be in 0..=16, got {}", o.history),
        )?;
        check(
            origin,
            (1..=100).contains(&o.history_stride),
            "observation.history_stride",
            format!("must be in 1..=100, got {}", o.history_stride),
        )?;

        let e = &self.episode;
        finite_positive(origin, "episode.dt", e.dt)?;
        finite_positive(
            origin,
            "episode.max_substep_distance",
            e.max_substep_distance,
        )?;
        finite_positive(origin, "episode.goal_tolerance", e.goal_tolerance)?;
        finite_positive(origin, "episode.collision_distance", e.collision_distance)?;
        check(
            origin,
            e.collision_distance >= r.radius,
            "episode.collision_distance",
            format!(
                "must be at least robot.radius ({}), got {}",
                r.radius, e.collision_distance
            ),
        )?;
        finite_positive(origin, "episode.timeout", e.timeout)?;
        check(
            origin,
            e.timeout >= e.dt,
            "episode.timeout",
            "must be at least one control step (episode.dt)",
        )?;

        let w = &self.reward;
        let fields = [
            ("reward.success", w.success),
            ("reward.collision", w.collision),
            ("reward.timeout", w.timeout),
            ("reward.yaw_coef", w.yaw_coef),
            ("reward.goal_far_coef", w.goal_far_coef),
            ("reward.goal_near_coef", w.goal_near_coef),
            ("reward.goal_switch_distance", w.goal_switch_distance),
            ("reward.goal_progress_coef", w.goal_progress_coef),
            ("reward.obstacle_near_coef", w.obstacle_near_coef),
            ("reward.obstacle_far_coef", w.obstacle_far_coef),
            ("reward.obstacle_far_decay", w.obstacle_far_decay),
            ("reward.desired_speed", w.desired_speed),
            ("reward.slow_speed", w.slow_speed),
            ("reward.slow_penalty", w.slow_penalty),
            ("reward.speed_coef", w.speed_coef),
            ("reward.omega_coef", w.omega_coef),
            ("reward.step", w.step),
            ("reward.mover_coef", w.mover_coef),
        ];
        for (field, value) in fields {
            check(
                origin,
                value.is_finite(),
                field,
                format!("must be finite, got {value}"),
            )?;
        }
        finite_positive(origin, "reward.obstacle_threshold", w.obstacle_threshold)?;
        finite_positive(origin, "reward.mover_horizon", w.mover_horizon)?;
        finite_positive(origin, "reward.mover_margin", w.mover_margin)?;
        Ok(())
    }
}
