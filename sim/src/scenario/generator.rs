//! Procedural training worlds: a seeded family of arenas with random static layouts (boxes,
//! circles, walls, corridors), 2-10 moving cylinders on crossing, radial, loop and random-walk
//! motions, random starts and headings, and goal distances spanning the test range and beyond.
//!
//! A generator is a scenario kind: a TOML file with a `[generator]` table (every key optional,
//! defaults below) loads through [`crate::Scenario::load`] like any world, and every episode of a
//! [`crate::NavEnv`] draws a new world from the environment's own generator, so a run is as
//! deterministic as with a fixed world.
//!
//! ```toml
//! name = "gen-train"
//! [generator]
//! width = [6.0, 9.0]            # arena width range, m
//! height = [5.0, 7.0]
//! statics = [3, 8]              # number of static obstacles (inclusive range)
//! corridor_probability = 0.25   # chance of a corridor of two long parallel walls
//! movers = [2, 10]
//! mover_speed = [0.1, 0.4]      # m/s
//! mover_radius = [0.12, 0.2]
//! mover_mix = [0.4, 0.3, 0.1, 0.2]   # weights of crossing, radial, loop, random-walk movers
//! goal_distance = [1.0, 7.0]    # start-goal distance, uniform, m
//! ```
//!
//! Every generated world is valid and solvable by construction: start and goal keep their
//! clearances from walls and static obstacles, a path of free cells at `path_margin` from every
//! static surface joins them ([`static_path_exists`]), no mover's path or region comes within
//! `start_keep_out` of the start or within `goal_clearance` of the goal (so the goal is never on
//! a mover's path, the test protocol's `mover_clearance = "path"`), and no mover path crosses a
//! static obstacle.

use std::collections::VecDeque;
use std::f32::consts::PI;

use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{DynamicObstacle, GoalOrder, Goals, Motion, Scenario, Start, segment_hits_static};
use crate::error::{Result, SimError, invalid};
use crate::geometry::{Arena, Real, Shape};

/// The file form: `name`, `description` and the `[generator]` table.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct GeneratorFile {
    name: String,
    #[serde(default)]
    description: String,
    generator: GeneratorSpec,
}

/// Ranges the generator draws from (all uniform).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeneratorSpec {
    /// Arena width range, m.
    pub width: [Real; 2],
    /// Arena height range, m.
    pub height: [Real; 2],
    /// Number of static obstacles, inclusive range (a corridor counts as two).
    pub statics: [usize; 2],
    /// Probability that the layout includes a corridor (two long parallel walls 0.8-1.4 m apart).
    pub corridor_probability: Real,
    /// Number of moving cylinders, inclusive range.
    pub movers: [usize; 2],
    /// Mover speed range, m/s.
    pub mover_speed: [Real; 2],
    /// Mover radius range, m.
    pub mover_radius: [Real; 2],
    /// Weights of the mover kinds: crossing (a long line across the start-goal route, like the
    /// test worlds' sweeping movers), radial (a 1.5-3.5 m line out from a random point, like the
    /// training arena's), loop (a rectangle) and random walk (a region).
    pub mover_mix: [Real; 4],
    /// Start-goal distance range, m.
    pub goal_distance: [Real; 2],
    /// Free radius around the goal: from walls and static surfaces, and from every mover's whole
    /// path or region (plus the mover's radius), m.
    pub goal_clearance: Real,
    /// Free radius around the start from walls and static surfaces, m.
    pub start_clearance: Real,
    /// No mover's path or region comes closer to the start than this plus its radius, m.
    pub start_keep_out: Real,
    /// Clearance from static surfaces and walls of the cells of the solvability check, m
    /// (the collision distance plus a little).
    pub path_margin: Real,
    /// Cell size of the solvability check, m.
    pub grid: Real,
}

impl Default for GeneratorSpec {
    fn default() -> Self {
        Self {
            width: [6.0, 9.0],
            height: [5.0, 7.0],
            statics: [3, 8],
            corridor_probability: 0.25,
            movers: [2, 10],
            mover_speed: [0.1, 0.4],
            mover_radius: [0.12, 0.2],
            mover_mix: [0.4, 0.3, 0.1, 0.2],
            goal_distance: [1.0, 7.0],
            goal_clearance: 0.4,
            start_clearance: 0.5,
            start_keep_out: 0.5,
            path_margin: 0.18,
            grid: 0.1,
        }
    }
}

/// A validated generator (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Generator {
    /// Name of every generated world.
    pub name: String,
    /// Description of every generated world.
    pub description: String,
    /// The ranges.
    pub spec: GeneratorSpec,
}

/// Worlds tried before [`Generator::generate`] gives up.
const WORLD_TRIES: usize = 500;

fn draw(rng: &mut impl Rng, r: [Real; 2]) -> Real {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

fn draw_count(rng: &mut impl Rng, r: [usize; 2]) -> usize {
    rng.random_range(r[0]..=r[1])
}

impl Generator {
    /// Validates the file; the scenario it returns holds the world drawn with seed 0 and the
    /// generator itself.
    pub(crate) fn from_file(file: GeneratorFile, origin: &str) -> Result<Scenario> {
        let s = &file.generator;
        let err = |field: &str, msg: String| invalid(origin, format!("generator.{field}"), msg);
        if file.name.trim().is_empty() {
            return Err(invalid(origin, "name", "must not be empty"));
        }
        for (field, r, lo) in [
            ("width", s.width, 1.0),
            ("height", s.height, 1.0),
            ("mover_speed", s.mover_speed, 0.0),
            ("mover_radius", s.mover_radius, 0.01),
            ("goal_distance", s.goal_distance, 0.5),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] >= lo && r[1] >= r[0]) {
                return Err(err(
                    field,
                    format!("must be [min, max] with {lo} <= min <= max, got {r:?}"),
                ));
            }
        }
        for (field, r, hi) in [("statics", s.statics, 64), ("movers", s.movers, 64)] {
            if r[1] < r[0] || r[1] > hi {
                return Err(err(
                    field,
                    format!("must be [min, max] with min <= max <= {hi}, got {r:?}"),
                ));
            }
        }
        if s.mover_mix.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || s.mover_mix.iter().sum::<Real>() <= 0.0
        {
            return Err(err(
                "mover_mix",
                "needs four weights >= 0 with a positive sum".into(),
            ));
        }
        if !(0.0..=1.0).contains(&s.corridor_probability) {
            return Err(err("corridor_probability", "must be in [0, 1]".into()));
        }
        for (field, v) in [
            ("goal_clearance", s.goal_clearance),
            ("start_clearance", s.start_clearance),
            ("start_keep_out", s.start_keep_out),
            ("path_margin", s.path_margin),
            ("grid", s.grid),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(field, format!("must be positive, got {v}")));
            }
        }
        let generator = Self {
            name: file.name,
            description: file.description,
            spec: s.clone(),
        };
        let mut world = generator.generate(&mut ChaCha8Rng::seed_from_u64(0))?;
        world.generator = Some(std::sync::Arc::new(generator));
        Ok(world)
    }

    /// Draws one world.
    pub fn generate(&self, rng: &mut impl Rng) -> Result<Scenario> {
        for _ in 0..WORLD_TRIES {
            if let Some(world) = self.try_generate(rng) {
                return Ok(world);
            }
        }
        Err(SimError::NoFreeSpace {
            scenario: self.name.clone(),
            what: "generated world (start, goal and a static path between them)",
            tries: WORLD_TRIES,
        })
    }

    fn try_generate(&self, rng: &mut impl Rng) -> Option<Scenario> {
        let s = &self.spec;
        let arena = Arena {
            half_width: draw(rng, s.width) / 2.0,
            half_height: draw(rng, s.height) / 2.0,
        };
        let statics = self.statics(rng, &arena);
        let (start, goal) = self.start_goal(rng, &arena, &statics)?;
        if !static_path_exists(&arena, &statics, start, goal, s.path_margin, s.grid) {
            return None;
        }
        let n = draw_count(rng, s.movers);
        let mut dynamics = Vec::with_capacity(n);
        for _ in 0..n {
            if let Some(d) = (0..30).find_map(|_| self.mover(rng, &arena, &statics, start, goal)) {
                dynamics.push(d);
            }
        }
        Some(Scenario {
            name: self.name.clone(),
            description: self.description.clone(),
            arena,
            start: Start {
                position: start,
                yaw: None,
            },
            goals: Goals::List {
                points: vec![goal],
                order: GoalOrder::Cycle,
            },
            statics,
            dynamics,
            generator: None,
        })
    }

    fn statics(&self, rng: &mut impl Rng, arena: &Arena) -> Vec<Shape> {
        let s = &self.spec;
        let n = draw_count(rng, s.statics);
        let mut out = Vec::with_capacity(n);
        let (hw, hh) = (arena.half_width, arena.half_height);
        if n >= 2 && rng.random::<Real>() < s.corridor_probability {
            // Two parallel walls along x or y, 0.8-1.4 m apart.
            let along_x = rng.random::<bool>();
            let (long, short) = if along_x { (hw, hh) } else { (hh, hw) };
            let len = rng.random_range(0.4..0.7) * 2.0 * long;
            let gap = rng.random_range(0.8..1.4);
            let c_long = rng.random_range(-(long - len / 2.0)..=(long - len / 2.0));
            let c_short = rng.random_range(-(short - gap - 0.3)..=(short - gap - 0.3));
            for off in [-gap / 2.0, gap / 2.0] {
                let (center, angle) = if along_x {
                    (Point2::new(c_long, c_short + off), 0.0)
                } else {
                    (Point2::new(c_short + off, c_long), PI / 2.0)
                };
                out.push(Shape::Box {
                    center,
                    half: Vector2::new(len / 2.0, 0.075),
                    angle,
                });
            }
        }
        let mut tries = 0;
        while out.len() < n && tries < 200 {
            tries += 1;
            let center = Point2::new(
                rng.random_range(-hw..=hw) * 0.9,
                rng.random_range(-hh..=hh) * 0.9,
            );
            let shape = match rng.random_range(0..3) {
                0 => Shape::Box {
                    center,
                    half: Vector2::new(rng.random_range(0.15..0.5), rng.random_range(0.15..0.5)),
                    angle: rng.random_range(-PI..PI),
                },
                1 => Shape::Circle {
                    center,
                    radius: rng.random_range(0.15..0.45),
                },
                _ => Shape::Box {
                    center,
                    half: Vector2::new(rng.random_range(0.4..1.1), 0.075),
                    angle: rng.random_range(-PI..PI),
                },
            };
            if shape_inside(&shape, arena) {
                out.push(shape);
            }
        }
        out
    }

    fn start_goal(
        &self,
        rng: &mut impl Rng,
        arena: &Arena,
        statics: &[Shape],
    ) -> Option<(Point2<Real>, Point2<Real>)> {
        let s = &self.spec;
        let clear = |p: Point2<Real>, c: Real| {
            arena.contains_disk(p, c) && statics.iter().all(|sh| sh.nearest(p).0 >= c)
        };
        let d = draw(rng, s.goal_distance);
        for _ in 0..100 {
            let start = Point2::new(
                rng.random_range(-arena.half_width..=arena.half_width),
                rng.random_range(-arena.half_height..=arena.half_height),
            );
            if !clear(start, s.start_clearance) {
                continue;
            }
            let a = rng.random_range(-PI..PI);
            let goal = start + Vector2::new(a.cos(), a.sin()) * d;
            if clear(goal, s.goal_clearance) {
                return Some((start, goal));
            }
        }
        None
    }

    fn mover(
        &self,
        rng: &mut impl Rng,
        arena: &Arena,
        statics: &[Shape],
        start: Point2<Real>,
        goal: Point2<Real>,
    ) -> Option<DynamicObstacle> {
        let s = &self.spec;
        let radius = draw(rng, s.mover_radius);
        let speed = draw(rng, s.mover_speed);
        let inner = Arena {
            half_width: arena.half_width - radius - 0.02,
            half_height: arena.half_height - radius - 0.02,
        };
        let total: Real = s.mover_mix.iter().sum();
        let mut pick = rng.random::<Real>() * total;
        let mut kind = 3;
        for (k, w) in s.mover_mix.iter().enumerate() {
            if pick < *w {
                kind = k;
                break;
            }
            pick -= w;
        }
        let motion = match kind {
            0 => {
                // Crossing: a full-width line through a point of the start-goal route.
                let route = goal - start;
                let c = start
                    + route * rng.random_range(0.15..0.85)
                    + Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
                let a = route.y.atan2(route.x) + PI / 2.0 + rng.random_range(-0.7..0.7);
                let (p, q) = clip_line(&inner, c, Vector2::new(a.cos(), a.sin()))?;
                Motion::BackAndForth {
                    waypoints: vec![p, q],
                }
            }
            1 => {
                let p = random_point(rng, &inner);
                let a = rng.random_range(-PI..PI);
                let len = rng.random_range(1.5..3.5);
                let q = p + Vector2::new(a.cos(), a.sin()) * len;
                let q = Point2::new(
                    q.x.clamp(-inner.half_width, inner.half_width),
                    q.y.clamp(-inner.half_height, inner.half_height),
                );
                if (q - p).norm() < 0.5 {
                    return None;
                }
                Motion::BackAndForth {
                    waypoints: vec![p, q],
                }
            }
            2 => {
                let c = random_point(rng, &inner);
                let (hx, hy) = (rng.random_range(0.4..1.0), rng.random_range(0.4..1.0));
                let pts = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                    .map(|(dx, dy)| Point2::new(c.x + dx, c.y + dy));
                if !pts.iter().all(|p| inner.contains_disk(*p, 0.0)) {
                    return None;
                }
                Motion::Loop {
                    waypoints: pts.to_vec(),
                }
            }
            _ => {
                let c = random_point(rng, &inner);
                let (hx, hy) = (rng.random_range(0.5..1.5), rng.random_range(0.5..1.5));
                let min = Point2::new(
                    (c.x - hx).max(-inner.half_width),
                    (c.y - hy).max(-inner.half_height),
                );
                let max = Point2::new(
                    (c.x + hx).min(inner.half_width),
                    (c.y + hy).min(inner.half_height),
                );
                if max.x - min.x < 0.3 || max.y - min.y < 0.3 {
                    return None;
                }
                Motion::RandomWalk {
                    min,
                    max,
                    turn_std: 0.5,
                    start: None,
                }
            }
        };
        if let Motion::Loop { waypoints } | Motion::BackAndForth { waypoints } = &motion {
            let closed = matches!(motion, Motion::Loop { .. });
            let n = if closed {
                waypoints.len()
            } else {
                waypoints.len() - 1
            };
            for k in 0..n {
                let (a, b) = (waypoints[k], waypoints[(k + 1) % waypoints.len()]);
                if segment_hits_static(a, b, radius, statics).is_some() {
                    return None;
                }
            }
        }
        let d = DynamicObstacle {
            radius,
            speed,
            motion,
            phase: 0.0,
            random_phase: true,
        };
        let clear_of_start = d.reach_distance(start) >= radius + s.start_keep_out;
        let clear_of_goal = d.reach_distance(goal) >= radius + s.goal_clearance;
        (clear_of_start && clear_of_goal).then_some(d)
    }
}

fn random_point(rng: &mut impl Rng, inner: &Arena) -> Point2<Real> {
    Point2::new(
        rng.random_range(-inner.half_width..=inner.half_width),
        rng.random_range(-inner.half_height..=inner.half_height),
    )
}

fn shape_inside(shape: &Shape, arena: &Arena) -> bool {
    match (*shape, shape.corners()) {
        (_, Some(corners)) => corners.iter().all(|p| arena.contains_disk(*p, 0.0)),
        (Shape::Circle { center, radius }, None) => arena.contains_disk(center, radius),
        (Shape::Box { .. }, None) => unreachable!("a box has corners"),
    }
}

/// The chord of the line through `c` along `dir` inside the rectangle `inner` (None if `c`
/// lies outside it or the chord is shorter than 1 m).
fn clip_line(
    inner: &Arena,
    c: Point2<Real>,
    dir: Vector2<Real>,
) -> Option<(Point2<Real>, Point2<Real>)> {
    if !inner.contains_disk(c, 0.0) {
        return None;
    }
    let mut t_hi = Real::INFINITY;
    let mut t_lo = Real::NEG_INFINITY;
    for (p, d, h) in [
        (c.x, dir.x, inner.half_width),
        (c.y, dir.y, inner.half_height),
    ] {
        if d.abs() < 1e-6 {
            continue;
        }
        let (a, b) = ((-h - p) / d, (h - p) / d);
        t_lo = t_lo.max(a.min(b));
        t_hi = t_hi.min(a.max(b));
    }
    let (p, q) = (c + dir * t_lo, c + dir * t_hi);
    ((q - p).norm() >= 1.0).then_some((p, q))
}

/// Whether a chain of free grid cells (4-connected, `cell` m wide, each centre at least
/// `margin` from every wall and static surface) joins `start` to `goal`: the static layout
/// leaves the robot a way through. Movers are ignored; they never block a place for good.
pub fn static_path_exists(
    arena: &Arena,
    statics: &[Shape],
    start: Point2<Real>,
    goal: Point2<Real>,
    margin: Real,
    cell: Real,
) -> bool {
    let nx = ((2.0 * arena.half_width) / cell).ceil().max(1.0) as usize;
    let ny = ((2.0 * arena.half_height) / cell).ceil().max(1.0) as usize;
    let centre = |i: usize, j: usize| {
        Point2::new(
            -arena.half_width + (i as Real + 0.5) * cell,
            -arena.half_height + (j as Real + 0.5) * cell,
        )
    };
    let free = |i: usize, j: usize| {
        let p = centre(i, j);
        arena.nearest(p).0 >= margin && statics.iter().all(|s| s.nearest(p).0 >= margin)
    };
    let index = |p: Point2<Real>| {
        let i = ((p.x + arena.half_width) / cell)
            .floor()
            .clamp(0.0, (nx - 1) as Real) as usize;
        let j = ((p.y + arena.half_height) / cell)
            .floor()
            .clamp(0.0, (ny - 1) as Real) as usize;
        (i, j)
    };
    let (s, g) = (index(start), index(goal));
    // 0 = unknown, 1 = free and queued, 2 = blocked.
    let mut state = vec![0u8; nx * ny];
    let mut queue = VecDeque::new();
    state[s.1 * nx + s.0] = 1;
    queue.push_back(s);
    while let Some((i, j)) = queue.pop_front() {
        if (i, j) == g {
            return true;
        }
        let mut visit = |a: usize, b: usize| {
            let k = b * nx + a;
            if state[k] != 0 {
                return;
            }
            if (a, b) == g || free(a, b) {
                state[k] = 1;
                queue.push_back((a, b));
            } else {
                state[k] = 2;
            }
        };
        if i > 0 {
            visit(i - 1, j);
        }
        if i + 1 < nx {
            visit(i + 1, j);
        }
        if j > 0 {
            visit(i, j - 1);
        }
        if j + 1 < ny {
            visit(i, j + 1);
        }
    }
    false
}
