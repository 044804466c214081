//! One navigation episode at a time: reset, step, observation, info.

use std::f32::consts::PI;
use std::sync::Arc;

use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::{EnvConfig, GoalNorm, HistoryMode, MoverClearance};
use crate::error::{Result, SimError, invalid};
use crate::generator::Generator;
use crate::geometry::{Real, Shape, wrap_angle};
use crate::lidar::Lidar;
use crate::motion::Mover;
use crate::reward::{MovingDisk, Outcome, RewardInput, RewardTerms, mover_risk, reward};
use crate::scenario::{GoalOrder, Goals, Scenario};

/// Planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Pose {
    /// x in m.
    pub x: Real,
    /// y in m.
    pub y: Real,
    /// Heading in radians, in (-pi, pi].
    pub yaw: Real,
}

impl Pose {
    /// Position part.
    pub fn position(&self) -> Point2<Real> {
        Point2::new(self.x, self.y)
    }
}

/// Floats in an [`Action`] as the learners and every wire format see it: (v, omega). The one
/// definition; every crate that sizes an action buffer uses this.
pub const ACT_DIM: usize = 2;

/// A velocity command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize, Default)]
pub struct Action {
    /// Linear velocity in m/s, clamped to `[v_min, v_max]` (negative: reversing).
    pub v: Real,
    /// Angular velocity in rad/s, clamped to `[-omega_max, omega_max]`.
    pub omega: Real,
}

/// What the nearest obstacle surface belongs to (on a collision: what was hit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(tag = "kind", content = "index", rename_all = "snake_case")]
pub enum Contact {
    /// The arena boundary.
    #[default]
    Wall,
    /// Static obstacle `i` of the scenario (interior walls included).
    Static(usize),
    /// Moving cylinder `i` of the scenario.
    Mover(usize),
}

/// How a collision with a moving cylinder came about: the closing speeds along the line between
/// the two centres at contact, m/s, positive when approaching (the robot at its command, the
/// mover at its average velocity over the step). Which of the two closed the gap tells a robot
/// that drove into a mover from one that was run into while standing, retreating or crossing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Impact {
    /// The robot's velocity towards the mover's centre.
    pub robot_closing: Real,
    /// The mover's velocity towards the robot's centre.
    pub mover_closing: Real,
    /// The robot's speed (magnitude of its commanded linear velocity).
    pub robot_speed: Real,
    /// The robot stood: speed at most eq. 12's `reward.slow_speed` (a reversing robot did not
    /// stand, though eq. 12 as written pays it `r_v` too).
    pub standing: bool,
}

impl Impact {
    /// The mover closed the gap at least as fast as the robot: the robot was run into.
    pub fn struck(&self) -> bool {
        self.mover_closing >= self.robot_closing
    }
}

/// Everything a user may want to know about the state after a step (or a reset).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepInfo {
    /// Episode counter of this environment (1 for the first).
    pub episode: u64,
    /// Control steps taken in this episode.
    pub step: u32,
    /// Simulated time in s.
    pub time: Real,
    /// Robot pose.
    pub pose: Pose,
    /// Goal position.
    pub goal: [Real; 2],
    /// Distance to the goal `d_g`, m.
    pub goal_distance: Real,
    /// Heading angle to the goal `alpha` (goal direction minus heading), radians in (-pi, pi].
    pub goal_angle: Real,
    /// Distance from the robot centre to the nearest obstacle or wall surface `d_t`, m (exact).
    pub obstacle_distance: Real,
    /// Bearing of that nearest point relative to the heading, radians.
    pub obstacle_bearing: Real,
    /// What that nearest surface belongs to; on a collision, what was hit.
    pub contact: Contact,
    /// On a collision with a mover, how it came about.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub impact: Option<Impact>,
    /// The command applied in this step, after clamping.
    pub action: Action,
    /// Outcome after the step.
    pub outcome: Outcome,
    /// Reward terms of this step (all zero after a reset).
    pub reward: RewardTerms,
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// Total reward `R` (equation 7).
    pub reward: Real,
    /// The episode reached a terminal state (success or collision): do not bootstrap.
    pub terminated: bool,
    /// The episode was cut by the timeout: bootstrap from the last observation.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// Nearest obstacle surface point.
#[derive(Debug, Clone, Copy)]
struct Nearest {
    distance: Real,
    point: Point2<Real>,
    contact: Contact,
}

/// A single navigation environment.
#[derive(Debug, Clone)]
pub struct NavEnv {
    /// The current world (for a generator: this episode's draw).
    scenario: Arc<Scenario>,
    /// Draws a new world every episode, for procedural scenarios.
    generator: Option<Arc<Generator>>,
    config: Arc<EnvConfig>,
    lidar: Lidar,
    rng: ChaCha8Rng,
    movers: Vec<Mover>,
    /// The movers' centres before the current step (scratch of the mover-approach reward).
    mover_before: Vec<Point2<Real>>,
    /// Static shapes followed by the movers' current circles.
    shapes: Vec<Shape>,
    pose: Pose,
    goal: Point2<Real>,
    time: Real,
    steps: u32,
    max_steps: u32,
    prev_action: Action,
    ranges: Vec<Real>,
    sectors: Vec<Real>,
    /// The last `history * history_stride + 1` sector vectors, a ring ending at `past_cursor - 1`.
    past: Vec<Vec<Real>>,
    past_cursor: usize,
    /// Goal distance before the latest step (for the progress reward).
    prev_goal_distance: Real,
    nearest: Nearest,
    goal_cursor: usize,
    info: StepInfo,
    done: bool,
}

/// splitmix64: decorrelates consecutive seeds.
pub(crate) fn mix_seed(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const FREE_SPACE_TRIES: usize = 10_000;

impl NavEnv {
    /// Creates an environment and resets it for its first episode. Fails when the configuration
    /// does not fit the scenario (start too close to an obstacle, no free space for goals).
    pub fn new(scenario: Arc<Scenario>, config: Arc<EnvConfig>, seed: u64) -> Result<Self> {
        config.validate("config")?;
        let start = scenario.start.position;
        for (i, s) in scenario.statics.iter().enumerate() {
            if s.nearest(start).0 < config.episode.collision_distance {
                return Err(invalid(
                    &scenario.name,
                    "start.position",
                    format!(
                        "closer than episode.collision_distance ({}) to static[{i}]",
                        config.episode.collision_distance
                    ),
                ));
            }
        }
        if scenario.arena.nearest(start).0 < config.episode.collision_distance {
            return Err(invalid(
                &scenario.name,
                "start.position",
                "closer than episode.collision_distance to a wall",
            ));
        }
        let lidar = Lidar::new(&config.lidar);
        let movers = scenario.dynamics.iter().map(Mover::new).collect();
        let o = &config.observation;
        let ring = if o.history > 0 {
            o.history * o.history_stride + 1
        } else {
            0
        };
        let pose = Pose {
            x: start.x,
            y: start.y,
            yaw: 0.0,
        };
        let mut env = Self {
            lidar,
            rng: ChaCha8Rng::seed_from_u64(mix_seed(seed)),
            movers,
            mover_before: Vec::new(),
            shapes: Vec::with_capacity(scenario.statics.len() + scenario.dynamics.len()),
            pose,
            goal: start,
            time: 0.0,
            steps: 0,
            max_steps: config.episode.max_steps(),
            prev_action: Action::default(),
            ranges: vec![0.0; config.lidar.beams],
            sectors: vec![0.0; config.lidar.sectors],
            past: vec![vec![0.0; config.lidar.sectors]; ring],
            past_cursor: 0,
            prev_goal_distance: 0.0,
            nearest: Nearest {
                distance: 0.0,
                point: start,
                contact: Contact::Wall,
            },
            goal_cursor: 0,
            info: StepInfo {
                episode: 0,
                step: 0,
                time: 0.0,
                pose,
                goal: [start.x, start.y],
                goal_distance: 0.0,
                goal_angle: 0.0,
                obstacle_distance: 0.0,
                obstacle_bearing: 0.0,
                contact: Contact::Wall,
                impact: None,
                action: Action::default(),
                outcome: Outcome::Running,
                reward: RewardTerms::default(),
            },
            done: true,
            generator: scenario.generator.clone(),
            scenario,
            config,
        };
        env.reset()?;
        Ok(env)
    }

    /// Length of the observation vector: `sectors * (1 + history) + 4`.
    pub fn obs_dim(&self) -> usize {
        self.config.observation.obs_dim(self.config.lidar.sectors)
    }

    /// Starts a new episode: for a procedural scenario a new world; movers at their (possibly
    /// random) start, robot at the start pose, new goal.
    pub fn reset(&mut self) -> Result<()> {
        if let Some(g) = &self.generator {
            let world = g.generate(&mut self.rng)?;
            self.movers = world.dynamics.iter().map(Mover::new).collect();
            self.scenario = Arc::new(world);
        }
        let start = self.scenario.start.position;
        let keep_out = self.config.episode.collision_distance + 0.2;
        for _ in 0..100 {
            for (m, spec) in self.movers.iter_mut().zip(&self.scenario.dynamics) {
                m.reset(spec, &mut self.rng);
            }
            let blocked = self
                .movers
                .iter()
                .any(|m| m.shape().nearest(start).0 < keep_out);
            if !blocked || !self.scenario.dynamics.iter().any(|d| d.random_phase) {
                break;
            }
        }
        self.refresh_shapes();
        let yaw = match self.scenario.start.yaw {
            Some(y) => wrap_angle(y),
            None => wrap_angle(self.rng.random_range(-PI..PI)),
        };
        self.pose = Pose {
            x: start.x,
            y: start.y,
            yaw,
        };
        self.goal = self.next_goal()?;
        self.time = 0.0;
        self.steps = 0;
        self.prev_action = Action::default();
        self.done = false;
        self.nearest = self.compute_nearest();
        self.scan();
        for frame in &mut self.past {
            frame.copy_from_slice(&self.sectors);
        }
        self.past_cursor = 0;
        self.prev_goal_distance = self.goal_geometry().0;
        self.info.episode += 1;
        self.info = self.make_info(
            Outcome::Running,
            Action::default(),
            RewardTerms::default(),
            None,
        );
        Ok(())
    }

    fn next_goal(&mut self) -> Result<Point2<Real>> {
        let start = self.scenario.start.position;
        match &self.scenario.goals {
            Goals::List { points, order } => {
                let i = match order {
                    GoalOrder::Cycle => {
                        let i = self.goal_cursor % points.len();
                        self.goal_cursor += 1;
                        i
                    }
                    GoalOrder::Random => self.rng.random_range(0..points.len()),
                };
                Ok(points[i])
            }
            &Goals::Sample {
                clearance,
                min_distance,
                max_distance,
                mover_clearance,
            } => {
                let rule = self.config.goals.mover_clearance.unwrap_or(mover_clearance);
                let statics = &self.scenario.statics;
                let a = self.scenario.arena;
                let (hx, hy) = (a.half_width - clearance, a.half_height - clearance);
                let min_distance = min_distance.max(2.0 * self.config.episode.goal_tolerance);
                if hx > 0.0 && hy > 0.0 {
                    for _ in 0..FREE_SPACE_TRIES {
                        let p = Point2::new(
                            self.rng.random_range(-hx..=hx),
                            self.rng.random_range(-hy..=hy),
                        );
                        let d = (p - start).norm();
                        if d < min_distance || d > max_distance {
                            continue;
                        }
                        let clear = match rule {
                            MoverClearance::Start => {
                                self.shapes.iter().all(|s| s.nearest(p).0 >= clearance)
                            }
                            MoverClearance::Path => {
                                statics.iter().all(|s| s.nearest(p).0 >= clearance)
                                    && self
                                        .scenario
                                        .dynamics
                                        .iter()
                                        .all(|d| d.reach_distance(p) >= clearance + d.radius)
                            }
                        };
                        if clear {
                            return Ok(p);
                        }
                    }
                }
                Err(SimError::NoFreeSpace {
                    scenario: self.scenario.name.clone(),
                    what: "goal",
                    tries: FREE_SPACE_TRIES,
                })
            }
        }
    }

    fn refresh_shapes(&mut self) {
        self.shapes.clear();
        self.shapes.extend_from_slice(&self.scenario.statics);
        self.shapes.extend(self.movers.iter().map(Mover::shape));
    }

    fn compute_nearest(&self) -> Nearest {
        let p = self.pose.position();
        let (d, point) = self.scenario.arena.nearest(p);
        let mut best = Nearest {
            distance: d,
            point,
            contact: Contact::Wall,
        };
        let n_static = self.scenario.statics.len();
        for (i, s) in self.shapes.iter().enumerate() {
            let (d, point) = s.nearest(p);
            if d < best.distance {
                let contact = if i < n_static {
                    Contact::Static(i)
                } else {
                    Contact::Mover(i - n_static)
                };
                best = Nearest {
                    distance: d,
                    point,
                    contact,
                };
            }
        }
        best
    }

    fn scan(&mut self) {
        let (a, p, yaw) = (self.scenario.arena, self.pose.position(), self.pose.yaw);
        self.lidar
            .scan(&a, &self.shapes, p, yaw, &mut self.ranges, &mut self.rng);
        self.lidar.sectors(&self.ranges, &mut self.sectors);
    }

    /// Appends the current sector vector to the history ring.
    fn remember_scan(&mut self) {
        if self.past.is_empty() {
            return;
        }
        self.past[self.past_cursor].copy_from_slice(&self.sectors);
        self.past_cursor = (self.past_cursor + 1) % self.past.len();
    }

    /// The sector vector of `k` control steps ago (`k` <= history * stride; clamped to the
    /// episode's first scan).
    fn scan_ago(&self, k: usize) -> &[Real] {
        let n = self.past.len();
        &self.past[(self.past_cursor + n - 1 - k % n) % n]
    }

    fn goal_geometry(&self) -> (Real, Real) {
        let d = self.goal - self.pose.position();
        (d.norm(), wrap_angle(d.y.atan2(d.x) - self.pose.yaw))
    }

    fn make_info(
        &self,
        outcome: Outcome,
        action: Action,
        reward: RewardTerms,
        impact: Option<Impact>,
    ) -> StepInfo {
        let (goal_distance, goal_angle) = self.goal_geometry();
        let v = self.nearest.point - self.pose.position();
        let obstacle_bearing = if v.norm() > 0.0 {
            wrap_angle(v.y.atan2(v.x) - self.pose.yaw)
        } else {
            0.0
        };
        StepInfo {
            episode: self.info.episode,
            step: self.steps,
            time: self.time,
            pose: self.pose,
            goal: [self.goal.x, self.goal.y],
            goal_distance,
            goal_angle,
            obstacle_distance: self.nearest.distance,
            obstacle_bearing,
            contact: self.nearest.contact,
            impact,
            action,
            outcome,
            reward,
        }
    }

    /// Mover `i`'s average velocity over the last `elapsed` s (its centre then is in
    /// `mover_before`); zero when no time passed.
    fn mover_velocity(&self, i: usize, elapsed: Real) -> Vector2<Real> {
        debug_assert_eq!(self.mover_before.len(), self.movers.len());
        let inv = if elapsed > 0.0 { 1.0 / elapsed } else { 0.0 };
        (self.movers[i].center() - self.mover_before[i]) * inv
    }

    /// The robot's velocity at its current command.
    fn robot_velocity(&self) -> Vector2<Real> {
        let (s, c) = self.pose.yaw.sin_cos();
        Vector2::new(c, s) * self.prev_action.v
    }

    /// [`mover_risk`] now, each mover at its average velocity over the last `elapsed` s, the
    /// robot at its commanded velocity.
    fn mover_risk(&self, elapsed: Real) -> Real {
        let movers = self.movers.iter().enumerate().map(|(i, m)| MovingDisk {
            center: m.center(),
            velocity: self.mover_velocity(i, elapsed),
            radius: m.radius,
        });
        let r = &self.config.reward;
        mover_risk(
            self.pose.position(),
            self.robot_velocity(),
            movers,
            self.config.episode.collision_distance,
            r.mover_horizon,
            r.mover_margin,
        )
    }

    /// The [`Impact`] of a collision with mover `i`, `elapsed` s into the step.
    fn impact(&self, i: usize, elapsed: Real) -> Impact {
        let to_mover = self.movers[i].center() - self.pose.position();
        let n = if to_mover.norm() > 1e-9 {
            to_mover.normalize()
        } else {
            Vector2::zeros()
        };
        Impact {
            robot_closing: self.robot_velocity().dot(&n),
            mover_closing: -self.mover_velocity(i, elapsed).dot(&n),
            robot_speed: self.prev_action.v.abs(),
            standing: self.prev_action.v.abs() <= self.config.reward.slow_speed,
        }
    }

    /// Clamps a command to the robot's limits; rejects non-finite values.
    pub fn clamp_action(&self, action: Action) -> Result<Action> {
        if !action.v.is_finite() || !action.omega.is_finite() {
            return Err(SimError::InvalidAction(format!(
                "non-finite command v={}, omega={}",
                action.v, action.omega
            )));
        }
        let r = &self.config.robot;
        Ok(Action {
            v: action.v.clamp(r.v_min, r.v_max),
            omega: action.omega.clamp(-r.omega_max, r.omega_max),
        })
    }

    /// Advances one control step of `episode.dt` seconds.
    pub fn step(&mut self, action: Action) -> Result<Step> {
        if self.done {
            return Err(SimError::EpisodeOver);
        }
        let action = self.clamp_action(action)?;
        let ep = &self.config.episode;
        let (dt, collision_distance, goal_tolerance) =
            (ep.dt, ep.collision_distance, ep.goal_tolerance);
        let fastest_mover = self
            .movers
            .iter()
            .map(Mover::max_speed)
            .fold(0.0, Real::max);
        let travel = (action.v.abs() + fastest_mover) * dt;
        let substeps = ((travel / ep.max_substep_distance).ceil() as u32).max(1);
        let h = dt / substeps as Real;
        for m in &mut self.movers {
            m.begin_step(dt, &mut self.rng);
        }
        let risk_on = self.config.reward.mover_coef != 0.0;
        // The movers' centres at the step's start: their velocities for the risk term and for
        // the impact of a collision.
        self.mover_before.clear();
        self.mover_before
            .extend(self.movers.iter().map(Mover::center));
        let t0 = self.time;
        let mut outcome = Outcome::Running;
        for k in 1..=substeps {
            let t = t0 + h * k as Real;
            let statics = &self.scenario.statics;
            for m in &mut self.movers {
                m.advance(t, h, statics, &self.scenario.arena);
            }
            self.refresh_shapes();
            self.pose = integrate(self.pose, action, h);
            self.time = t;
            self.nearest = self.compute_nearest();
            if self.nearest.distance < collision_distance {
                outcome = Outcome::Collision;
                break;
            }
            if (self.goal - self.pose.position()).norm() < goal_tolerance {
                outcome = Outcome::Success;
                break;
            }
        }
        self.steps += 1;
        if outcome == Outcome::Running && self.steps >= self.max_steps {
            outcome = Outcome::Timeout;
        }
        self.done = outcome != Outcome::Running;
        self.prev_action = action;
        self.scan();
        self.remember_scan();
        let (goal_distance, heading_angle) = self.goal_geometry();
        let progress = self.prev_goal_distance - goal_distance;
        self.prev_goal_distance = goal_distance;
        let risk = if risk_on {
            self.mover_risk(self.time - t0)
        } else {
            0.0
        };
        let impact = match (outcome, self.nearest.contact) {
            (Outcome::Collision, Contact::Mover(i)) => Some(self.impact(i, self.time - t0)),
            _ => None,
        };
        let terms = reward(
            &self.config.reward,
            &RewardInput {
                outcome,
                heading_angle,
                goal_distance,
                progress,
                obstacle_distance: self.nearest.distance,
                v: action.v,
                omega: action.omega,
                mover_risk: risk,
            },
        );
        self.info = self.make_info(outcome, action, terms, impact);
        Ok(Step {
            reward: terms.total,
            terminated: outcome.is_terminated(),
            truncated: outcome.is_truncated(),
            info: self.info.clone(),
        })
    }

    /// Writes the normalised observation into `out` (length [`NavEnv::obs_dim`]):
    /// `sectors` LiDAR minima / `range_max` in [0, 1], goal distance / the scale of
    /// `observation.goal_norm` (arena diagonal or a constant) clipped to [0, 1], heading angle / pi
    /// in (-1, 1], previous v / v_max in [v_min / v_max, 1], previous omega / omega_max in
    /// [-1, 1]; then, with `observation.history = K`, K past sector vectors (or their differences to now), newest
    /// first, `history_stride` steps apart. Before an episode's first K strides the oldest scans
    /// repeat its first.
    pub fn observe(&self, out: &mut [Real]) {
        let n = self.sectors.len();
        let o = &self.config.observation;
        debug_assert_eq!(out.len(), o.obs_dim(n));
        let max = self.config.lidar.range_max;
        for (o, s) in out.iter_mut().zip(&self.sectors) {
            *o = s / max;
        }
        let (d, alpha) = self.goal_geometry();
        let scale = match o.goal_norm {
            GoalNorm::Diagonal => self.scenario.diagonal(),
            GoalNorm::Constant => o.goal_distance_scale,
        };
        out[n] = (d / scale).min(1.0);
        out[n + 1] = alpha / PI;
        out[n + 2] = self.prev_action.v / self.config.robot.v_max;
        out[n + 3] = self.prev_action.omega / self.config.robot.omega_max;
        for k in 1..=o.history {
            let past = self.scan_ago(k * o.history_stride);
            let row = &mut out[n + 4 + (k - 1) * n..n + 4 + k * n];
            for ((x, p), now) in row.iter_mut().zip(past).zip(&self.sectors) {
                *x = match o.history_mode {
                    HistoryMode::Frames => p / max,
                    HistoryMode::Delta => (now - p) / max,
                };
            }
        }
    }

    /// The observation as a new vector.
    pub fn observation(&self) -> Vec<Real> {
        let mut out = vec![0.0; self.obs_dim()];
        self.observe(&mut out);
        out
    }

    /// Info of the latest step or reset.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }

    /// Full-resolution LiDAR ranges of the latest step, beam 0 forward, counter-clockwise.
    pub fn ranges(&self) -> &[Real] {
        &self.ranges
    }

    /// Per-sector minima of the latest scan (unnormalised, m).
    pub fn sector_ranges(&self) -> &[Real] {
        &self.sectors
    }

    /// Static obstacles followed by the moving cylinders at their current positions.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Current robot pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Current goal.
    pub fn goal(&self) -> Point2<Real> {
        self.goal
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The LiDAR model.
    pub fn lidar(&self) -> &Lidar {
        &self.lidar
    }

    /// Whether the current episode has ended (call [`NavEnv::reset`]).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The moving cylinders `time` seconds after the start of their configured phase (random
    /// walkers at their configured start, or the centre of their region).
    pub fn movers_at(scenario: &Scenario, time: Real) -> Vec<Shape> {
        scenario
            .dynamics
            .iter()
            .map(|spec| {
                let mut m = Mover::new(spec);
                m.advance(time, 0.0, &scenario.statics, &scenario.arena);
                m.shape()
            })
            .collect()
    }

    /// Exact LiDAR ranges at an arbitrary pose, with path-following cylinders where they are at
    /// `time` seconds from their configured phase (random walkers at their configured start).
    /// Leaves the episode untouched.
    pub fn probe(scenario: &Scenario, config: &EnvConfig, pose: Pose, time: Real) -> Vec<Real> {
        let lidar = Lidar::new(&config.lidar);
        let mut shapes = scenario.statics.clone();
        shapes.extend(Self::movers_at(scenario, time));
        let mut ranges = vec![0.0; config.lidar.beams];
        lidar.scan_exact(
            &scenario.arena,
            &shapes,
            pose.position(),
            pose.yaw,
            &mut ranges,
        );
        ranges
    }
}

/// Exact unicycle integration over `h` seconds at constant (v, omega): an arc, or a line.
pub fn integrate(p: Pose, a: Action, h: Real) -> Pose {
    let theta = p.yaw + a.omega * h;
    let (x, y) = if a.omega.abs() < 1e-6 {
        let (s, c) = p.yaw.sin_cos();
        (p.x + a.v * h * c, p.y + a.v * h * s)
    } else {
        let r = a.v / a.omega;
        (
            p.x + r * (theta.sin() - p.yaw.sin()),
            p.y - r * (theta.cos() - p.yaw.cos()),
        )
    };
    Pose {
        x,
        y,
        yaw: wrap_angle(theta),
    }
}

/// Unit vector of a heading.
pub fn heading(yaw: Real) -> Vector2<Real> {
    Vector2::new(yaw.cos(), yaw.sin())
}
