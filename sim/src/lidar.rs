//! The 2D LiDAR: `beams` rays over 360 degrees cast with parry2d against the arena walls and every
//! obstacle, reduced to `sectors` minima for the observation.
//!
//! A ray is cast only against the shapes whose angular span (seen from the sensor) contains it:
//! each shape computes the interval of directions that can hit it and only those beams are tested.
//! A cylinder 2 m away covers 9 of 360 beams, so the cost per step is the wall pass plus a few
//! dozen casts, whatever the number of obstacles.

use std::f32::consts::TAU;

use nalgebra::{Point2, Vector2};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::config::LidarConfig;
use crate::geometry::{Arena, Real, Shape};

/// A configured LiDAR with its beam directions precomputed.
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    /// cos / sin of each beam's angle relative to the robot's heading.
    rel: Vec<(Real, Real)>,
    /// Sector of each beam; sector 0 is centred on the heading.
    sector_of: Vec<u32>,
    step: Real,
}

impl Lidar {
    /// Precomputes beam directions and the beam-to-sector map.
    pub fn new(config: &LidarConfig) -> Self {
        let n = config.beams;
        let step = TAU / n as Real;
        let rel = (0..n)
            .map(|i| ((i as Real * step).cos(), (i as Real * step).sin()))
            .collect();
        // Centre sector 0 on beam 0: shift by half a sector before binning.
        let half = n / (2 * config.sectors);
        let sector_of = (0..n)
            .map(|j| (((j + half) % n) * config.sectors / n) as u32)
            .collect();
        Self {
            config: config.clone(),
            rel,
            sector_of,
            step,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// Angle of beam `i` relative to the robot's heading.
    pub fn beam_angle(&self, i: usize) -> Real {
        i as Real * self.step
    }

    /// Exact ranges (no noise) from `origin` with heading `yaw` into `ranges` (length `beams`).
    /// Values lie in `[range_min, range_max]`; `range_max` means no return.
    pub fn scan_exact(
        &self,
        arena: &Arena,
        shapes: &[Shape],
        origin: Point2<Real>,
        yaw: Real,
        ranges: &mut [Real],
    ) {
        debug_assert_eq!(ranges.len(), self.config.beams);
        let (s, c) = yaw.sin_cos();
        let max = self.config.range_max;
        let n = self.config.beams;
        for (r, &(rc, rs)) in ranges.iter_mut().zip(&self.rel) {
            let dir = Vector2::new(c * rc - s * rs, s * rc + c * rs);
            *r = arena.cast(origin, dir, max);
        }
        for shape in shapes {
            if (shape.center() - origin).norm() - shape.bounding_radius() > max {
                continue;
            }
            let (first, count) = match shape.angular_span(origin) {
                None => (0, n as i64),
                Some((start, width)) => {
                    let lo = ((start - yaw) / self.step - 1e-4).ceil() as i64;
                    let hi = ((start + width - yaw) / self.step + 1e-4).floor() as i64;
                    (lo, (hi - lo + 1).clamp(0, n as i64))
                }
            };
            for k in first..first + count {
                let i = k.rem_euclid(n as i64) as usize;
                let (rc, rs) = self.rel[i];
                let dir = Vector2::new(c * rc - s * rs, s * rc + c * rs);
                if let Some(t) = shape.cast(origin, dir, ranges[i]) {
                    ranges[i] = ranges[i].min(t);
                }
            }
        }
        let min = self.config.range_min;
        for r in ranges.iter_mut() {
            *r = r.clamp(min, max);
        }
    }

    /// Like [`Lidar::scan_exact`], then adds Gaussian noise (when configured) and clamps again.
    pub fn scan(
        &self,
        arena: &Arena,
        shapes: &[Shape],
        origin: Point2<Real>,
        yaw: Real,
        ranges: &mut [Real],
        rng: &mut impl Rng,
    ) {
        self.scan_exact(arena, shapes, origin, yaw, ranges);
        if self.config.noise_std > 0.0 {
            let noise = Normal::new(0.0, self.config.noise_std).expect("noise_std validated >= 0");
            let (min, max) = (self.config.range_min, self.config.range_max);
            for r in ranges.iter_mut() {
                *r = (*r + noise.sample(rng)).clamp(min, max);
            }
        }
    }

    /// Reduces beam ranges to per-sector minima.
    pub fn sectors(&self, ranges: &[Real], out: &mut [Real]) {
        debug_assert_eq!(out.len(), self.config.sectors);
        out.fill(Real::INFINITY);
        for (&r, &k) in ranges.iter().zip(&self.sector_of) {
            let slot = &mut out[k as usize];
            *slot = slot.min(r);
        }
    }
}
