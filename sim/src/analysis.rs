//! Episode analysis that does not depend on how the policy was made: path length and the
//! spin-in-place detector (the common failure of these policies: turning on the spot instead of
//! going anywhere, often until the timeout).

use serde::Serialize;

use crate::env::{Action, Pose};
use crate::geometry::Real;

/// Flags an episode in which, within some window of `window` seconds, the robot turned through
/// more than `min_turn` radians while its position moved less than `max_displacement` metres.
#[derive(Debug, Clone)]
pub struct SpinDetector {
    window_steps: usize,
    min_turn: Real,
    max_displacement: Real,
    dt: Real,
    poses: Vec<Pose>,
    turns: Vec<Real>,
    spun: bool,
    spin_steps: u32,
}

/// What the detector concluded about an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpinReport {
    /// Some window met the spinning criterion.
    pub spun: bool,
    /// Steps that ended such a window.
    pub spin_steps: u32,
}

impl SpinDetector {
    /// Default criterion: a full turn (2 pi) within 5 s while moving under 0.25 m.
    pub fn new(dt: Real) -> Self {
        Self::with_params(dt, 5.0, std::f32::consts::TAU, 0.25)
    }

    /// Custom criterion.
    pub fn with_params(dt: Real, window: Real, min_turn: Real, max_displacement: Real) -> Self {
        let window_steps = ((window / dt).round() as usize).max(1);
        Self {
            window_steps,
            min_turn,
            max_displacement,
            dt,
            poses: Vec::new(),
            turns: Vec::new(),
            spun: false,
            spin_steps: 0,
        }
    }

    /// Starts a new episode at `pose`.
    pub fn reset(&mut self, pose: Pose) {
        self.poses.clear();
        self.turns.clear();
        self.poses.push(pose);
        self.spun = false;
        self.spin_steps = 0;
    }

    /// Records a step: the command applied and the pose after it.
    pub fn record(&mut self, action: Action, pose: Pose) {
        self.poses.push(pose);
        self.turns.push(action.omega.abs() * self.dt);
        let n = self.turns.len();
        if n < self.window_steps {
            return;
        }
        let turned: Real = self.turns[n - self.window_steps..].iter().sum();
        let a = self.poses[self.poses.len() - 1 - self.window_steps];
        let moved = (pose.x - a.x).hypot(pose.y - a.y);
        if turned >= self.min_turn && moved < self.max_displacement {
            self.spun = true;
            self.spin_steps += 1;
        }
    }

    /// The verdict so far.
    pub fn report(&self) -> SpinReport {
        SpinReport {
            spun: self.spun,
            spin_steps: self.spin_steps,
        }
    }

    /// Length of the recorded path in m.
    pub fn path_length(&self) -> Real {
        self.poses
            .windows(2)
            .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
            .sum()
    }

    /// The recorded positions.
    pub fn positions(&self) -> impl Iterator<Item = (Real, Real)> + '_ {
        self.poses.iter().map(|p| (p.x, p.y))
    }
}
