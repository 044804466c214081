//! Shapes of the world and the three queries the simulator needs of them: ray casts (parry2d),
//! nearest surface point, and the angular span a shape covers as seen from a point (for culling
//! LiDAR beams).
//!
//! Each shape implements its queries in its local frame (parry's `cast_local_ray`,
//! `project_local_point`); [`Shape`] moves world-frame inputs into that frame.

use nalgebra::{Point2, Vector2};
use parry2d::query::{PointQuery, Ray, RayCast};
use parry2d::shape::{Ball, Cuboid};
use serde::Serialize;

/// Scalar type of the simulator (parry2d's `Real`).
pub type Real = f32;

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: Real) -> Real {
    use std::f32::consts::{PI, TAU};
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

/// The rectangular arena, centred at the origin; its inside is free, its boundary is a wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Arena {
    /// Half of the width (x extent) in m.
    pub half_width: Real,
    /// Half of the height (y extent) in m.
    pub half_height: Real,
}

impl Arena {
    /// Distance from an inside point to the nearest wall, and that wall's nearest point.
    pub fn nearest(&self, p: Point2<Real>) -> (Real, Point2<Real>) {
        let candidates = [
            (p.x + self.half_width, Point2::new(-self.half_width, p.y)),
            (self.half_width - p.x, Point2::new(self.half_width, p.y)),
            (p.y + self.half_height, Point2::new(p.x, -self.half_height)),
            (self.half_height - p.y, Point2::new(p.x, self.half_height)),
        ];
        candidates.into_iter().fold(
            (Real::INFINITY, p),
            |best, c| if c.0 < best.0 { c } else { best },
        )
    }

    /// Whether a disk of `radius` at `p` lies fully inside the arena.
    pub fn contains_disk(&self, p: Point2<Real>, radius: Real) -> bool {
        p.x - radius >= -self.half_width
            && p.x + radius <= self.half_width
            && p.y - radius >= -self.half_height
            && p.y + radius <= self.half_height
    }

    /// Distance along a ray from an inside point to the boundary (parry2d, hollow cuboid).
    pub fn cast(&self, origin: Point2<Real>, dir: Vector2<Real>, max: Real) -> Real {
        let shape = Cuboid::new(Vector2::new(self.half_width, self.half_height));
        shape
            .cast_local_ray(&Ray::new(origin, dir), max, false)
            .unwrap_or(max)
    }
}

/// A convex obstacle shape placed in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    /// A disk.
    Circle {
        /// Centre in world coordinates.
        center: Point2<Real>,
        /// Radius in m.
        radius: Real,
    },
    /// A rectangle rotated by `angle` (radians, counter-clockwise) about its centre.
    Box {
        /// Centre in world coordinates.
        center: Point2<Real>,
        /// Half extents along the box's own axes.
        half: Vector2<Real>,
        /// Rotation in radians.
        angle: Real,
    },
}

impl Shape {
    /// The four corners of a box (`None` for a circle), counter-clockwise from the local
    /// (-x, -y) corner.
    pub fn corners(&self) -> Option<[Point2<Real>; 4]> {
        let Shape::Box {
            center,
            half,
            angle,
        } = *self
        else {
            return None;
        };
        let (sn, cs) = angle.sin_cos();
        Some(
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(sx, sy)| {
                center
                    + Vector2::new(
                        cs * sx * half.x - sn * sy * half.y,
                        sn * sx * half.x + cs * sy * half.y,
                    )
            }),
        )
    }

    /// Centre of the shape.
    pub fn center(&self) -> Point2<Real> {
        match *self {
            Shape::Circle { center, .. } | Shape::Box { center, .. } => center,
        }
    }

    /// Radius of the smallest disk around the centre that contains the shape.
    pub fn bounding_radius(&self) -> Real {
        match *self {
            Shape::Circle { radius, .. } => radius,
            Shape::Box { half, .. } => half.norm(),
        }
    }

    fn to_local(self, p: Point2<Real>) -> Point2<Real> {
        match self {
            Shape::Circle { center, .. } => Point2::from(p - center),
            Shape::Box { center, angle, .. } => {
                let (s, c) = angle.sin_cos();
                let d = p - center;
                Point2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
            }
        }
    }

    fn dir_to_local(&self, v: Vector2<Real>) -> Vector2<Real> {
        match *self {
            Shape::Circle { .. } => v,
            Shape::Box { angle, .. } => {
                let (s, c) = angle.sin_cos();
                Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y)
            }
        }
    }

    fn to_world(self, p: Point2<Real>) -> Point2<Real> {
        match self {
            Shape::Circle { center, .. } => center + p.coords,
            Shape::Box { center, angle, .. } => {
                let (s, c) = angle.sin_cos();
                center + Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y)
            }
        }
    }

    /// Distance along the ray (unit `dir`) to the first hit, if closer than `max`. A ray starting
    /// inside the shape hits at 0.
    pub fn cast(&self, origin: Point2<Real>, dir: Vector2<Real>, max: Real) -> Option<Real> {
        let ray = Ray::new(self.to_local(origin), self.dir_to_local(dir));
        match *self {
            Shape::Circle { radius, .. } => Ball::new(radius).cast_local_ray(&ray, max, true),
            Shape::Box { half, .. } => Cuboid::new(half).cast_local_ray(&ray, max, true),
        }
    }

    /// Distance from `p` to the shape's surface (0 inside) and the nearest point of the shape.
    pub fn nearest(&self, p: Point2<Real>) -> (Real, Point2<Real>) {
        let local = self.to_local(p);
        let proj = match *self {
            Shape::Circle { radius, .. } => Ball::new(radius).project_local_point(&local, true),
            Shape::Box { half, .. } => Cuboid::new(half).project_local_point(&local, true),
        };
        if proj.is_inside {
            return (0.0, p);
        }
        ((proj.point - local).norm(), self.to_world(proj.point))
    }

    /// Angular interval `(start, width)` (world angles, radians) that contains every direction from
    /// `origin` hitting the shape; `None` when `origin` lies inside (every direction hits).
    pub fn angular_span(&self, origin: Point2<Real>) -> Option<(Real, Real)> {
        match *self {
            Shape::Circle { center, radius } => {
                let d = center - origin;
                let rho = d.norm();
                if rho <= radius {
                    return None;
                }
                let half = (radius / rho).asin();
                Some((d.y.atan2(d.x) - half, 2.0 * half))
            }
            Shape::Box { center, half, .. } => {
                let d = center - origin;
                let reference = d.y.atan2(d.x);
                if self.nearest(origin).0 <= 0.0 {
                    return None;
                }
                let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let corner = self.to_world(Point2::new(sx * half.x, sy * half.y));
                    let v = corner - origin;
                    let rel = wrap_angle(v.y.atan2(v.x) - reference);
                    lo = lo.min(rel);
                    hi = hi.max(rel);
                }
                Some((reference + lo, hi - lo))
            }
        }
    }
}
