//! Two built-in policies for looking at the simulator: uniform random commands, and a reactive
//! goal seeker (steer toward the goal through the most open LiDAR direction, slow down near
//! obstacles). Neither learns; they are baselines and demo drivers.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{Action, NavEnv};
use crate::geometry::{Real, wrap_angle};

/// A policy that maps the environment's current state to a command.
pub trait Policy {
    /// The command for the current state of `env`.
    fn act(&mut self, env: &NavEnv) -> Action;
}

/// Uniformly random commands within the robot's limits.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    /// Seeded random policy.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, env: &NavEnv) -> Action {
        let r = &env.config().robot;
        Action {
            v: self.rng.random_range(r.v_min..=r.v_max),
            omega: self.rng.random_range(-r.omega_max..=r.omega_max),
        }
    }
}

/// Corridor-following goal seeker: among the headings whose corridor (the robot's width plus a
/// margin, out to a look-ahead) holds no LiDAR return, steer toward the one closest to the goal;
/// slow down when the way ahead is short.
#[derive(Debug, Clone)]
pub struct GoalSeeker {
    /// Half width in m of the corridor that must be free of LiDAR returns.
    pub half_width: Real,
    /// How far in m the corridor reaches (capped at the goal distance).
    pub lookahead: Real,
    /// Proportional gain from heading error to angular velocity.
    pub gain: Real,
}

impl Default for GoalSeeker {
    fn default() -> Self {
        Self {
            half_width: 0.28,
            lookahead: 1.2,
            gain: 2.5,
        }
    }
}

impl GoalSeeker {
    /// Free length of the corridor toward relative heading `dir`, up to `reach`.
    fn free_length(&self, env: &NavEnv, dir: Real, reach: Real) -> Real {
        let lidar = env.lidar();
        let mut free = reach;
        for (j, &r) in env.ranges().iter().enumerate() {
            let delta = wrap_angle(lidar.beam_angle(j) - dir);
            let (along, across) = (r * delta.cos(), (r * delta.sin()).abs());
            if along > 0.0 && across < self.half_width {
                free = free.min(along);
            }
        }
        free
    }
}

impl Policy for GoalSeeker {
    fn act(&mut self, env: &NavEnv) -> Action {
        let info = env.info();
        let robot = &env.config().robot;
        let reach = self.lookahead.min(info.goal_distance + 0.1);
        let candidates = 72;
        let mut best: Option<(Real, Real)> = None;
        for k in 0..candidates {
            let dir = wrap_angle(k as Real * std::f32::consts::TAU / candidates as Real);
            let free = self.free_length(env, dir, reach);
            if free < reach * 0.999 {
                continue;
            }
            let cost = wrap_angle(dir - info.goal_angle).abs();
            if best.is_none_or(|(_, c)| cost < c) {
                best = Some((dir, cost));
            }
        }
        let dir = match best {
            Some((dir, _)) => dir,
            // Boxed in: turn in place toward the direction with the longest free corridor.
            None => {
                let (dir, _) = (0..candidates)
                    .map(|k| {
                        let dir =
                            wrap_angle(k as Real * std::f32::consts::TAU / candidates as Real);
                        (dir, self.free_length(env, dir, 3.5))
                    })
                    .fold((0.0, -1.0), |b, c| if c.1 > b.1 { c } else { b });
                return Action {
                    v: 0.0,
                    omega: robot.omega_max * dir.signum(),
                };
            }
        };
        let omega = (self.gain * dir).clamp(-robot.omega_max, robot.omega_max);
        let ahead = self.free_length(env, 0.0, 1.0);
        let speed =
            robot.v_max * dir.cos().max(0.0).powi(2) * ((ahead - 0.2) / 0.8).clamp(0.15, 1.0);
        Action { v: speed, omega }
    }
}
