//! Runtime state of the moving cylinders. Path motions are closed-form functions of time (the
//! position at any `t` is exact, not integrated); random walks are integrated per sub-step.

use nalgebra::{Point2, Vector2};
use rand::Rng;

use crate::geometry::{Arena, Real, Shape};
use crate::scenario::{DynamicObstacle, Motion};

/// A polyline parametrised by arc length.
#[derive(Debug, Clone)]
pub(crate) struct Polyline {
    points: Vec<Point2<Real>>,
    /// Cumulative length at the start of each segment, plus the total at the end.
    cumulative: Vec<Real>,
    closed: bool,
}

impl Polyline {
    pub(crate) fn new(points: &[Point2<Real>], closed: bool) -> Self {
        let mut pts = points.to_vec();
        if closed {
            pts.push(points[0]);
        }
        let mut cumulative = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        cumulative.push(0.0);
        for w in pts.windows(2) {
            acc += (w[1] - w[0]).norm();
            cumulative.push(acc);
        }
        Self {
            points: pts,
            cumulative,
            closed,
        }
    }

    pub(crate) fn length(&self) -> Real {
        *self
            .cumulative
            .last()
            .expect("a polyline has at least one point")
    }

    /// Position after travelling `s` along the path (wrapping for loops, reflecting at the ends
    /// for back-and-forth).
    pub(crate) fn at(&self, s: Real) -> Point2<Real> {
        let total = self.length();
        let u = if self.closed {
            s.rem_euclid(total)
        } else {
            let u = s.rem_euclid(2.0 * total);
            if u > total { 2.0 * total - u } else { u }
        };
        let seg = self.cumulative[1..]
            .iter()
            .position(|&c| u <= c)
            .unwrap_or(self.points.len() - 2);
        let (a, b) = (self.points[seg], self.points[seg + 1]);
        let len = self.cumulative[seg + 1] - self.cumulative[seg];
        let f = if len > 0.0 {
            ((u - self.cumulative[seg]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        a + (b - a) * f
    }

    /// Travel length of one full cycle (there and back for open paths).
    pub(crate) fn period_length(&self) -> Real {
        if self.closed {
            self.length()
        } else {
            2.0 * self.length()
        }
    }
}

#[derive(Debug, Clone)]
enum Kind {
    Path {
        line: Polyline,
        offset: Real,
    },
    Walk {
        position: Point2<Real>,
        heading: Real,
        min: Point2<Real>,
        max: Point2<Real>,
        turn_std: Real,
    },
}

/// One moving cylinder during an episode.
#[derive(Debug, Clone)]
pub(crate) struct Mover {
    pub(crate) radius: Real,
    speed: Real,
    kind: Kind,
    position: Point2<Real>,
}

impl Mover {
    pub(crate) fn new(spec: &DynamicObstacle) -> Self {
        let kind = match &spec.motion {
            Motion::Loop { waypoints } | Motion::BackAndForth { waypoints } => {
                let line = Polyline::new(waypoints, matches!(spec.motion, Motion::Loop { .. }));
                let offset = spec.phase * line.period_length();
                Kind::Path { line, offset }
            }
            Motion::RandomWalk {
                min,
                max,
                turn_std,
                start,
            } => Kind::Walk {
                position: start.unwrap_or_else(|| nalgebra::center(min, max)),
                heading: 0.0,
                min: *min,
                max: *max,
                turn_std: *turn_std,
            },
        };
        let mut m = Self {
            radius: spec.radius,
            speed: spec.speed,
            kind,
            position: Point2::origin(),
        };
        m.set_time(0.0);
        m
    }

    /// Re-draws the start of the motion for a new episode (only when the spec asks for it).
    pub(crate) fn reset(&mut self, spec: &DynamicObstacle, rng: &mut impl Rng) {
        *self = Self::new(spec);
        if !spec.random_phase {
            return;
        }
        match &mut self.kind {
            Kind::Path { line, offset } => *offset = rng.random::<Real>() * line.period_length(),
            Kind::Walk {
                position,
                heading,
                min,
                max,
                ..
            } => {
                if !matches!(spec.motion, Motion::RandomWalk { start: Some(_), .. }) {
                    *position = Point2::new(
                        rng.random_range(min.x..=max.x),
                        rng.random_range(min.y..=max.y),
                    );
                }
                *heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            }
        }
        self.set_time(0.0);
    }

    fn set_time(&mut self, t: Real) {
        match &self.kind {
            Kind::Path { line, offset } => self.position = line.at(offset + self.speed * t),
            Kind::Walk { position, .. } => self.position = *position,
        }
    }

    /// Called once per control step before its sub-steps: diffuses a random walker's heading.
    pub(crate) fn begin_step(&mut self, dt: Real, rng: &mut impl Rng) {
        if let Kind::Walk {
            heading, turn_std, ..
        } = &mut self.kind
            && *turn_std > 0.0
        {
            let n: Real = rng.sample(rand_distr::StandardNormal);
            *heading += *turn_std * dt.sqrt() * n;
        }
    }

    /// Moves to time `t`, the previous sub-step being `h` seconds ago.
    pub(crate) fn advance(&mut self, t: Real, h: Real, statics: &[Shape], arena: &Arena) {
        let (speed, radius) = (self.speed, self.radius);
        match &mut self.kind {
            Kind::Path { line, offset } => self.position = line.at(*offset + speed * t),
            Kind::Walk {
                position,
                heading,
                min,
                max,
                ..
            } => {
                let (s, c) = heading.sin_cos();
                let mut next = *position + Vector2::new(c, s) * (speed * h);
                if next.x < min.x || next.x > max.x {
                    *heading = std::f32::consts::PI - *heading;
                    next.x = next.x.clamp(min.x, max.x);
                }
                if next.y < min.y || next.y > max.y {
                    *heading = -*heading;
                    next.y = next.y.clamp(min.y, max.y);
                }
                let blocked = !arena.contains_disk(next, radius)
                    || statics.iter().any(|o| o.nearest(next).0 < radius);
                if blocked {
                    // Turn back; stay put this sub-step.
                    *heading += std::f32::consts::PI;
                } else {
                    *position = next;
                }
                self.position = *position;
            }
        }
    }

    pub(crate) fn shape(&self) -> Shape {
        Shape::Circle {
            center: self.position,
            radius: self.radius,
        }
    }

    pub(crate) fn center(&self) -> Point2<Real> {
        self.position
    }

    pub(crate) fn max_speed(&self) -> Real {
        self.speed
    }
}
