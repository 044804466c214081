//! Scenarios are data: a TOML file names the arena, start, goal sampling, static obstacles and
//! moving cylinders. The four worlds of the paper ship built in ([`Scenario::builtin`]); a user's
//! own file loads through [`Scenario::from_file`] and is validated the same way.
//!
//! Layout of a file (all lengths in m, angles in radians, the arena is centred at the origin):
//!
//! ```toml
//! name = "my-world"
//! [arena]
//! width = 8.0
//! height = 6.0
//! [start]
//! position = [0.0, 0.0]
//! yaw = 0.0                         # optional; absent = uniformly random each episode
//! [goals]
//! mode = "sample"                   # or "list" with points = [[x, y], ...] and order = "cycle"|"random"
//! clearance = 0.35                  # free radius around a sampled goal
//! min_distance = 2.0                # from the start (optional)
//! max_distance = 4.5                # from the start (optional)
//! [[static]]
//! shape = "box"                     # "box" (center, size, angle), "circle" (center, radius),
//! center = [1.0, 1.0]               # or "wall" (from, to, thickness)
//! size = [0.5, 0.5]
//! [[dynamic]]
//! radius = 0.15
//! speed = 0.3                       # m/s
//! motion = "loop"                   # "loop", "back_and_forth" (waypoints) or "random_walk" (region)
//! waypoints = [[-1.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
//! random_phase = true               # start each episode at a random point of the path
//! ```
//!
//! `goals.mover_clearance = "start"` (default, the original rule) keeps a sampled goal clear of
//! the movers where they are at t = 0; `"path"` keeps it clear of their whole path or region.
//!
//! A file with a `[generator]` table instead describes a procedural world family: every episode
//! draws a new world from it (the child module [`generator`]: a generator is a kind of
//! scenario, and draws scenarios).

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::config::MoverClearance;
use crate::error::{Result, SimError, invalid};
use crate::geometry::{Arena, Real, Shape};

pub mod generator;

use generator::{Generator, GeneratorFile};

/// Names of the built-in scenarios, in the order of the paper.
pub const BUILTIN_SCENARIOS: [&str; 4] = ["train", "env1", "env2", "env3"];

fn builtin_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "train" => include_str!("../../scenarios/train.toml"),
        "env1" => include_str!("../../scenarios/env1.toml"),
        "env2" => include_str!("../../scenarios/env2.toml"),
        "env3" => include_str!("../../scenarios/env3.toml"),
        _ => return None,
    })
}

// ---- the file format ----------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    description: String,
    arena: ArenaFile,
    start: StartFile,
    goals: GoalsFile,
    #[serde(default, rename = "static")]
    statics: Vec<StaticFile>,
    #[serde(default)]
    dynamic: Vec<DynamicFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArenaFile {
    width: Real,
    height: Real,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StartFile {
    position: [Real; 2],
    yaw: Option<Real>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum GoalMode {
    Sample,
    List,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalsFile {
    mode: GoalMode,
    clearance: Option<Real>,
    min_distance: Option<Real>,
    max_distance: Option<Real>,
    mover_clearance: Option<MoverClearance>,
    points: Option<Vec<[Real; 2]>>,
    order: Option<GoalOrder>,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
enum StaticKind {
    Box,
    Circle,
    Wall,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StaticFile {
    shape: StaticKind,
    center: Option<[Real; 2]>,
    size: Option<[Real; 2]>,
    radius: Option<Real>,
    angle: Option<Real>,
    from: Option<[Real; 2]>,
    to: Option<[Real; 2]>,
    thickness: Option<Real>,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
enum MotionKind {
    Loop,
    BackAndForth,
    RandomWalk,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DynamicFile {
    radius: Real,
    speed: Real,
    motion: MotionKind,
    waypoints: Option<Vec<[Real; 2]>>,
    phase: Option<Real>,
    #[serde(default)]
    random_phase: bool,
    start: Option<[Real; 2]>,
    region: Option<[[Real; 2]; 2]>,
    turn_std: Option<Real>,
}

// ---- the validated scenario ---------------------------------------------------------------------

/// Where the robot starts each episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Start {
    /// Start position.
    pub position: Point2<Real>,
    /// Heading in radians; `None` draws it uniformly at random each episode.
    pub yaw: Option<Real>,
}

/// Order in which listed goals are used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalOrder {
    /// One after the other, then from the first again.
    Cycle,
    /// Uniformly at random.
    Random,
}

/// How each episode's goal is chosen.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Goals {
    /// Uniform in free space: at least `clearance` from every wall and obstacle surface (moving
    /// ones at their position when the episode starts), and `min_distance..=max_distance` from the start.
    Sample {
        /// Free radius around the goal.
        clearance: Real,
        /// Minimum distance from the start.
        min_distance: Real,
        /// Maximum distance from the start.
        max_distance: Real,
        /// Which mover positions the goal keeps `clearance` from.
        mover_clearance: MoverClearance,
    },
    /// From a fixed list.
    List {
        /// The goals.
        points: Vec<Point2<Real>>,
        /// Their order.
        order: GoalOrder,
    },
}

/// How a moving cylinder moves.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Motion {
    /// Around a closed polyline at constant speed.
    Loop {
        /// Polyline vertices; the last connects back to the first.
        waypoints: Vec<Point2<Real>>,
    },
    /// Along an open polyline to its end and back.
    BackAndForth {
        /// Polyline vertices.
        waypoints: Vec<Point2<Real>>,
    },
    /// Straight runs at constant speed whose heading diffuses (`turn_std` rad per sqrt(s)),
    /// reflected at the edges of `region` and bouncing off static obstacles.
    RandomWalk {
        /// Lower-left corner of the region the centre stays in.
        min: Point2<Real>,
        /// Upper-right corner.
        max: Point2<Real>,
        /// Heading diffusion in rad per sqrt(s).
        turn_std: Real,
        /// Start position; `None` draws one in the region each episode.
        start: Option<Point2<Real>>,
    },
}

/// A moving cylinder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DynamicObstacle {
    /// Radius in m.
    pub radius: Real,
    /// Speed in m/s.
    pub speed: Real,
    /// Its motion.
    pub motion: Motion,
    /// Fraction of the path already travelled at time 0 (path motions), in [0, 1).
    pub phase: Real,
    /// Draw the phase (or random-walk start and heading) at random each episode.
    pub random_phase: bool,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// Name, e.g. `env3`.
    pub name: String,
    /// Free text.
    pub description: String,
    /// The arena.
    pub arena: Arena,
    /// Start of every episode.
    pub start: Start,
    /// Goal selection.
    pub goals: Goals,
    /// Static obstacles (boxes, circles, interior walls).
    pub statics: Vec<Shape>,
    /// Moving cylinders.
    pub dynamics: Vec<DynamicObstacle>,
    /// A procedural scenario: every episode draws a new world from this generator (the fields
    /// above then hold the world drawn with seed 0, for rendering and inspection).
    #[serde(skip)]
    pub generator: Option<Arc<Generator>>,
}

struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> SimError {
        invalid(self.origin, field, message)
    }

    fn require<T>(&self, value: Option<T>, field: &str, why: &str) -> Result<T> {
        value.ok_or_else(|| self.err(field, format!("missing, required {why}")))
    }

    fn finite(&self, values: &[Real], field: &str) -> Result<()> {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(self.err(field, "must be finite"))
        }
    }

    fn positive(&self, value: Real, field: &str) -> Result<()> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.err(field, format!("must be a positive number, got {value}")))
        }
    }

    fn inside(&self, arena: &Arena, p: Point2<Real>, margin: Real, field: &str) -> Result<()> {
        if arena.contains_disk(p, margin) {
            return Ok(());
        }
        Err(self.err(
            field,
            format!(
                "({}, {}) with margin {margin} lies outside the arena [{}, {}] x [{}, {}]",
                p.x,
                p.y,
                -arena.half_width,
                arena.half_width,
                -arena.half_height,
                arena.half_height
            ),
        ))
    }
}

fn point(p: [Real; 2]) -> Point2<Real> {
    Point2::new(p[0], p[1])
}

impl Scenario {
    /// A built-in scenario by name (see [`BUILTIN_SCENARIOS`]).
    pub fn builtin(name: &str) -> Result<Self> {
        let text = builtin_text(name).ok_or_else(|| {
            invalid(
                "scenario",
                "name",
                format!(
                    "no built-in scenario `{name}`; known: {}",
                    BUILTIN_SCENARIOS.join(", ")
                ),
            )
        })?;
        Self::from_toml_str(text, &format!("built-in scenario {name}"))
    }

    /// A built-in name, or else a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if builtin_text(name_or_path).is_some() {
            return Self::builtin(name_or_path);
        }
        Self::from_file(Path::new(name_or_path))
    }

    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates a scenario; `origin` names the document in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let parse_err = |e: toml::de::Error| SimError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        };
        let value: toml::Table = toml::from_str(text).map_err(parse_err)?;
        if value.contains_key("generator") {
            let file: GeneratorFile = toml::from_str(text).map_err(parse_err)?;
            return Generator::from_file(file, origin);
        }
        let file: ScenarioFile = toml::from_str(text).map_err(|e| SimError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        Self::validate(file, origin)
    }

    #[allow(clippy::too_many_lines)]
    fn validate(file: ScenarioFile, origin: &str) -> Result<Self> {
        let c = Checker { origin };
        if file.name.trim().is_empty() {
            return Err(c.err("name", "must not be empty"));
        }
        c.positive(file.arena.width, "arena.width")?;
        c.positive(file.arena.height, "arena.height")?;
        let arena = Arena {
            half_width: file.arena.width / 2.0,
            half_height: file.arena.height / 2.0,
        };

        let mut statics = Vec::with_capacity(file.statics.len());
        for (i, s) in file.statics.iter().enumerate() {
            let f = |name: &str| format!("static[{i}].{name}");
            let shape = match s.shape {
                StaticKind::Circle => {
                    let center = c.require(s.center, &f("center"), "for shape = \"circle\"")?;
                    let radius = c.require(s.radius, &f("radius"), "for shape = \"circle\"")?;
                    c.finite(&center, &f("center"))?;
                    c.positive(radius, &f("radius"))?;
                    for (field, given) in [
                        ("size", s.size.is_some()),
                        ("from", s.from.is_some()),
                        ("to", s.to.is_some()),
                    ] {
                        if given {
                            return Err(c.err(f(field), "not used by shape = \"circle\""));
                        }
                    }
                    Shape::Circle {
                        center: point(center),
                        radius,
                    }
                }
                StaticKind::Box => {
                    let center = c.require(s.center, &f("center"), "for shape = \"box\"")?;
                    let size = c.require(s.size, &f("size"), "for shape = \"box\"")?;
                    let angle = s.angle.unwrap_or(0.0);
                    c.finite(&center, &f("center"))?;
                    c.positive(size[0], &f("size"))?;
                    c.positive(size[1], &f("size"))?;
                    c.finite(&[angle], &f("angle"))?;
                    if s.radius.is_some() {
                        return Err(c.err(f("radius"), "not used by shape = \"box\""));
                    }
                    Shape::Box {
                        center: point(center),
                        half: Vector2::new(size[0] / 2.0, size[1] / 2.0),
                        angle,
                    }
                }
                StaticKind::Wall => {
                    let from = point(c.require(s.from, &f("from"), "for shape = \"wall\"")?);
                    let to = point(c.require(s.to, &f("to"), "for shape = \"wall\"")?);
                    let thickness = s.thickness.unwrap_or(0.1);
                    c.finite(&[from.x, from.y], &f("from"))?;
                    c.finite(&[to.x, to.y], &f("to"))?;
                    c.positive(thickness, &f("thickness"))?;
                    let d = to - from;
                    if d.norm() <= 0.0 {
                        return Err(c.err(f("to"), "must differ from `from`"));
                    }
                    Shape::Box {
                        center: nalgebra::center(&from, &to),
                        half: Vector2::new(d.norm() / 2.0, thickness / 2.0),
                        angle: d.y.atan2(d.x),
                    }
                }
            };
            let (field, margin) = match shape {
                Shape::Circle { radius, .. } => (f("center"), radius),
                Shape::Box { .. } => (f("center"), 0.0),
            };
            match shape {
                Shape::Circle { center, .. } => c.inside(&arena, center, margin, &field)?,
                Shape::Box { .. } => {
                    for corner in shape.corners().expect("a box has corners") {
                        c.inside(&arena, corner, 0.0, &format!("{field} (a corner)"))?;
                    }
                }
            }
            statics.push(shape);
        }

        c.finite(&file.start.position, "start.position")?;
        let start_pos = point(file.start.position);
        c.inside(&arena, start_pos, 0.0, "start.position")?;
        if let Some(yaw) = file.start.yaw {
            c.finite(&[yaw], "start.yaw")?;
        }
        for (i, s) in statics.iter().enumerate() {
            if s.nearest(start_pos).0 <= 0.0 {
                return Err(c.err("start.position", format!("lies inside static[{i}]")));
            }
        }
        let start = Start {
            position: start_pos,
            yaw: file.start.yaw,
        };

        let goals = match file.goals.mode {
            GoalMode::Sample => {
                if file.goals.points.is_some() {
                    return Err(c.err("goals.points", "only used with mode = \"list\""));
                }
                let clearance = file.goals.clearance.unwrap_or(0.3);
                c.positive(clearance, "goals.clearance")?;
                let min_distance = file.goals.min_distance.unwrap_or(0.0);
                let max_distance = file.goals.max_distance.unwrap_or(Real::INFINITY);
                if !(min_distance >= 0.0 && min_distance.is_finite()) {
                    return Err(c.err("goals.min_distance", "must be >= 0"));
                }
                if max_distance.is_nan() || max_distance <= min_distance {
                    return Err(c.err(
                        "goals.max_distance",
                        "must be greater than goals.min_distance",
                    ));
                }
                Goals::Sample {
                    clearance,
                    min_distance,
                    max_distance,
                    mover_clearance: file.goals.mover_clearance.unwrap_or(MoverClearance::Start),
                }
            }
            GoalMode::List => {
                let points = c.require(
                    file.goals.points.as_ref(),
                    "goals.points",
                    "for mode = \"list\"",
                )?;
                if points.is_empty() {
                    return Err(c.err("goals.points", "must hold at least one point"));
                }
                let mut out = Vec::with_capacity(points.len());
                for (i, p) in points.iter().enumerate() {
                    let field = format!("goals.points[{i}]");
                    c.finite(p, &field)?;
                    c.inside(&arena, point(*p), 0.0, &field)?;
                    if let Some(j) = statics.iter().position(|s| s.nearest(point(*p)).0 <= 0.0) {
                        return Err(c.err(field, format!("lies inside static[{j}]")));
                    }
                    out.push(point(*p));
                }
                Goals::List {
                    points: out,
                    order: file.goals.order.unwrap_or(GoalOrder::Cycle),
                }
            }
        };

        let mut dynamics = Vec::with_capacity(file.dynamic.len());
        for (i, d) in file.dynamic.iter().enumerate() {
            let f = |name: &str| format!("dynamic[{i}].{name}");
            c.positive(d.radius, &f("radius"))?;
            if !(d.speed.is_finite() && d.speed >= 0.0) {
                return Err(c.err(f("speed"), format!("must be >= 0, got {}", d.speed)));
            }
            let phase = d.phase.unwrap_or(0.0);
            if !(0.0..1.0).contains(&phase) {
                return Err(c.err(f("phase"), format!("must be in [0, 1), got {phase}")));
            }
            let motion = match d.motion {
                MotionKind::Loop | MotionKind::BackAndForth => {
                    let why = "for motion = \"loop\" or \"back_and_forth\"";
                    let wps = c.require(d.waypoints.as_ref(), &f("waypoints"), why)?;
                    if wps.len() < 2 {
                        return Err(c.err(f("waypoints"), "needs at least two points"));
                    }
                    let mut pts = Vec::with_capacity(wps.len());
                    for (k, p) in wps.iter().enumerate() {
                        let field = format!("dynamic[{i}].waypoints[{k}]");
                        c.finite(p, &field)?;
                        c.inside(&arena, point(*p), d.radius, &field)?;
                        pts.push(point(*p));
                    }
                    let closed = matches!(d.motion, MotionKind::Loop);
                    let n = if closed { pts.len() } else { pts.len() - 1 };
                    for k in 0..n {
                        let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
                        if let Some(j) = segment_hits_static(a, b, d.radius, &statics) {
                            return Err(c.err(
                                f("waypoints"),
                                format!("the path from waypoint {k} passes through static[{j}]"),
                            ));
                        }
                    }
                    if pts.windows(2).any(|w| w[0] == w[1]) {
                        return Err(c.err(f("waypoints"), "two consecutive waypoints coincide"));
                    }
                    if closed {
                        Motion::Loop { waypoints: pts }
                    } else {
                        Motion::BackAndForth { waypoints: pts }
                    }
                }
                MotionKind::RandomWalk => {
                    let region = d.region.unwrap_or([
                        [-arena.half_width + d.radius, -arena.half_height + d.radius],
                        [arena.half_width - d.radius, arena.half_height - d.radius],
                    ]);
                    let (min, max) = (point(region[0]), point(region[1]));
                    c.finite(&[min.x, min.y, max.x, max.y], &f("region"))?;
                    if !(min.x < max.x && min.y < max.y) {
                        return Err(c.err(
                            f("region"),
                            "must be [[xmin, ymin], [xmax, ymax]] with xmin < xmax and ymin < ymax",
                        ));
                    }
                    c.inside(&arena, min, 0.0, &f("region"))?;
                    c.inside(&arena, max, 0.0, &f("region"))?;
                    let turn_std = d.turn_std.unwrap_or(0.5);
                    if !(turn_std.is_finite() && turn_std >= 0.0) {
                        return Err(c.err(f("turn_std"), "must be >= 0"));
                    }
                    let start = d.start.map(point);
                    if start.is_none() && !d.random_phase {
                        return Err(c.err(f("start"), "missing, required for motion = \"random_walk\" unless random_phase = true"));
                    }
                    if let Some(s) = start
                        && !(s.x >= min.x && s.x <= max.x && s.y >= min.y && s.y <= max.y)
                    {
                        return Err(c.err(f("start"), "must lie inside the region"));
                    }
                    Motion::RandomWalk {
                        min,
                        max,
                        turn_std,
                        start,
                    }
                }
            };
            dynamics.push(DynamicObstacle {
                radius: d.radius,
                speed: d.speed,
                motion,
                phase,
                random_phase: d.random_phase,
            });
        }

        Ok(Self {
            name: file.name,
            description: file.description,
            arena,
            start,
            goals,
            statics,
            dynamics,
            generator: None,
        })
    }

    /// Length of the arena's diagonal: the largest possible goal distance.
    pub fn diagonal(&self) -> Real {
        2.0 * self.arena.half_width.hypot(self.arena.half_height)
    }
}

impl DynamicObstacle {
    /// Distance from `p` to the nearest point its centre can ever occupy: its whole path
    /// (path motions) or its region (random walks).
    pub fn reach_distance(&self, p: Point2<Real>) -> Real {
        match &self.motion {
            Motion::Loop { waypoints } | Motion::BackAndForth { waypoints } => {
                let closed = matches!(self.motion, Motion::Loop { .. });
                let n = if closed {
                    waypoints.len()
                } else {
                    waypoints.len() - 1
                };
                (0..n)
                    .map(|k| {
                        segment_distance(p, waypoints[k], waypoints[(k + 1) % waypoints.len()])
                    })
                    .fold(Real::INFINITY, Real::min)
            }
            Motion::RandomWalk { min, max, .. } => {
                let dx = (min.x - p.x).max(p.x - max.x).max(0.0);
                let dy = (min.y - p.y).max(p.y - max.y).max(0.0);
                dx.hypot(dy)
            }
        }
    }
}

/// Distance from `p` to the segment `a`-`b`.
pub fn segment_distance(p: Point2<Real>, a: Point2<Real>, b: Point2<Real>) -> Real {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Index of a static shape that a disk of `radius` sweeping from `a` to `b` would overlap.
pub(crate) fn segment_hits_static(
    a: Point2<Real>,
    b: Point2<Real>,
    radius: Real,
    statics: &[Shape],
) -> Option<usize> {
    let len = (b - a).norm();
    let samples = (len / 0.02).ceil().max(1.0) as usize;
    (0..=samples).find_map(|k| {
        let p = a + (b - a) * (k as Real / samples as Real);
        statics.iter().position(|s| s.nearest(p).0 < radius)
    })
}
