//! Deterministic evaluation of a policy on a scenario: N episodes run side by side (one
//! environment each, batched inference), with outcomes, path lengths, time to goal and the
//! spin-in-place detector; a collision with a mover also records how it came about (the
//! simulator's `Impact`: whether the robot drove into the mover or was run into, standing or
//! not), summarised as [`MoverImpacts`].

use std::sync::Arc;

use acrnav_sim::{Contact, EnvConfig, Impact, Outcome, Scenario};
use serde::{Deserialize, Serialize};

use crate::error::LearnerError;
use crate::rollout::{Acting, Rollout};

/// A batched policy: row-major observations to tanh actions.
pub type ActFn<'a> = dyn FnMut(&[f32]) -> Result<Vec<f32>, LearnerError> + 'a;

/// One evaluated episode.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRecord {
    /// How it ended.
    pub outcome: Outcome,
    /// Control steps.
    pub steps: u32,
    /// Simulated seconds.
    pub time: f32,
    /// Path length in m.
    pub path_length: f32,
    /// Straight-line start-goal distance in m.
    pub start_distance: f32,
    /// What was hit, for a collision.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hit: Option<Contact>,
    /// For a collision with a mover, how it came about.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub impact: Option<Impact>,
    /// Undiscounted, unscaled return.
    pub episode_return: f32,
    /// The spin-in-place detector fired.
    pub spun: bool,
    /// Steps with a negative linear velocity command (reversing).
    #[serde(default)]
    pub reverse_steps: u32,
    /// Goal position.
    pub goal: [f32; 2],
    /// Robot positions, when recorded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Vec<(f32, f32)>>,
}

/// The collisions with movers of a set of episodes, by how they came about ([`Impact`]), as
/// fractions of all its episodes.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default, PartialEq)]
pub struct MoverImpacts {
    /// The mover closed the gap at least as fast as the robot ([`Impact::struck`]): the robot
    /// was run into while standing, retreating or crossing.
    pub struck_rate: f64,
    /// The robot stood ([`Impact::standing`]).
    pub standing_rate: f64,
    /// The robot drove into the mover faster than the mover closed in.
    pub drove_into_rate: f64,
}

/// The fraction of `records` for which `f` holds (0 for none).
fn share(records: &[EpisodeRecord], f: impl Fn(&EpisodeRecord) -> bool) -> f64 {
    records.iter().filter(|r| f(r)).count() as f64 / records.len().max(1) as f64
}

impl MoverImpacts {
    fn of(records: &[EpisodeRecord]) -> Self {
        let count = |f: fn(&Impact) -> bool| share(records, |r| r.impact.as_ref().is_some_and(f));
        Self {
            struck_rate: count(Impact::struck),
            standing_rate: count(|i| i.standing),
            drove_into_rate: count(|i| !i.struck()),
        }
    }
}

/// A mean over no episodes is NaN, which JSON cannot hold: serde_json writes it as `null`, and
/// this reads that `null` back as NaN, so that the summary of a set without one successful episode
/// (an untrained policy) survives its own `eval.json`.
fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Summary of one set of episodes.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct EvalSummary {
    /// Episodes.
    pub episodes: usize,
    /// Fraction that reached the goal.
    pub success_rate: f64,
    /// Fraction that collided.
    pub collision_rate: f64,
    /// Fraction that collided with the arena boundary.
    pub collision_wall_rate: f64,
    /// Fraction that collided with a static obstacle.
    pub collision_static_rate: f64,
    /// Fraction that collided with a moving cylinder.
    pub collision_mover_rate: f64,
    /// Collisions per moving cylinder (index in the scenario), for fixed worlds.
    pub collisions_by_mover: Vec<u32>,
    /// How the collisions with movers came about (absent in files written before it was
    /// recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mover_impacts: Option<MoverImpacts>,
    /// Standard error of `success_rate` (binomial, `sqrt(p (1 - p) / n)`).
    pub success_stderr: f64,
    /// Fraction that timed out.
    pub timeout_rate: f64,
    /// Fraction flagged as spinning in place.
    pub spin_rate: f64,
    /// Mean path length of successful episodes, m (NaN if none).
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_success_path: f64,
    /// Mean path efficiency of successful episodes: path length / start-goal distance (NaN if none).
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_path_efficiency: f64,
    /// Mean start-goal distance of all episodes, m.
    pub mean_start_distance: f64,
    /// Mean time to goal of successful episodes, s (NaN if none).
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_time_to_goal: f64,
    /// Mean return.
    pub mean_return: f64,
    /// Fraction of all control steps driven in reverse (absent in files written before it was
    /// recorded; 0 for a robot with `robot.v_min = 0`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reverse_step_share: Option<f64>,
}

impl EvalSummary {
    /// Summarises records.
    pub fn of(records: &[EpisodeRecord]) -> Self {
        let n = records.len().max(1) as f64;
        let frac = |o: Outcome| share(records, |r| r.outcome == o);
        let ok: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .collect();
        let mean = |f: &dyn Fn(&EpisodeRecord) -> f64| {
            if ok.is_empty() {
                f64::NAN
            } else {
                ok.iter().map(|r| f(r)).sum::<f64>() / ok.len() as f64
            }
        };
        let hit = |f: fn(&Contact) -> bool| share(records, |r| r.hit.as_ref().is_some_and(f));
        let mut by_mover: Vec<u32> = Vec::new();
        for r in records {
            if let Some(Contact::Mover(i)) = r.hit {
                if by_mover.len() <= i {
                    by_mover.resize(i + 1, 0);
                }
                by_mover[i] += 1;
            }
        }
        let p = frac(Outcome::Success);
        Self {
            episodes: records.len(),
            success_rate: p,
            success_stderr: (p * (1.0 - p) / n).sqrt(),
            collision_rate: frac(Outcome::Collision),
            collision_wall_rate: hit(|c| matches!(c, Contact::Wall)),
            collision_static_rate: hit(|c| matches!(c, Contact::Static(_))),
            collision_mover_rate: hit(|c| matches!(c, Contact::Mover(_))),
            collisions_by_mover: by_mover,
            mover_impacts: Some(MoverImpacts::of(records)),
            timeout_rate: frac(Outcome::Timeout),
            spin_rate: share(records, |r| r.spun),
            mean_success_path: mean(&|r| f64::from(r.path_length)),
            mean_path_efficiency: mean(&|r| {
                f64::from(r.path_length) / f64::from(r.start_distance.max(1e-6))
            }),
            mean_start_distance: records
                .iter()
                .map(|r| f64::from(r.start_distance))
                .sum::<f64>()
                / n,
            mean_time_to_goal: mean(&|r| f64::from(r.time)),
            mean_return: records
                .iter()
                .map(|r| f64::from(r.episode_return))
                .sum::<f64>()
                / n,
            reverse_step_share: Some(
                records
                    .iter()
                    .map(|r| f64::from(r.reverse_steps))
                    .sum::<f64>()
                    / records
                        .iter()
                        .map(|r| f64::from(r.steps))
                        .sum::<f64>()
                        .max(1.0),
            ),
        }
    }
}

/// Runs `episodes` episodes of `scenario` (environment `i` seeded from `(seed, i)`) with the
/// deterministic policy `act` (maps row-major observations to tanh actions).
///
/// The episode set is fixed by `(scenario, config, episodes, seed)`: each environment runs only
/// its first episode, whose start heading, goal, mover phases (and, for a generator, world) are
/// drawn at reset before any action, and whose random walkers draw the same numbers every step
/// whatever the robot does. Every policy evaluated with the same arguments meets the same episodes.
pub fn evaluate(
    scenario: Arc<Scenario>,
    config: Arc<EnvConfig>,
    episodes: usize,
    seed: u64,
    record_trajectories: bool,
    act: &mut ActFn<'_>,
) -> Result<Vec<EpisodeRecord>, LearnerError> {
    let mut rollout = Rollout::new(scenario, config, episodes, seed)?;
    let mut policy = |o: &[f32], _: Option<&[f32]>| act(o);
    let mut records: Vec<Option<EpisodeRecord>> = vec![None; episodes];
    let mut open = episodes;
    while open > 0 {
        let ended = rollout.step(Acting::Greedy(&mut policy))?.to_vec();
        // Only each environment's first episode counts; later ones run on unrecorded.
        for end in ended {
            if records[end.env].is_some() {
                continue;
            }
            open -= 1;
            records[end.env] = Some(EpisodeRecord {
                outcome: end.outcome,
                steps: end.length,
                time: end.time,
                path_length: end.path_length,
                start_distance: end.start_distance,
                hit: end.contact,
                impact: end.impact,
                episode_return: end.episode_return,
                spun: end.spinning,
                reverse_steps: end.reverse_steps,
                goal: end.goal,
                trajectory: record_trajectories.then(|| rollout.trajectory(end.env).collect()),
            });
        }
    }
    Ok(records
        .into_iter()
        .map(|r| r.expect("every episode finished"))
        .collect())
}
