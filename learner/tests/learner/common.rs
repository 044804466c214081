//! Shared helpers of the learner integration tests: the paper's observation layout, small agent
//! configurations, random batches, tensor snapshots and a lock around libtorch's global generator.

use std::sync::{Mutex, MutexGuard};

use acrnav_learner::{AgentConfig, ObsLayout, TensorBatch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

/// The simulator's default layout: 40 sectors, 3.5 m LiDAR, 0.5 m/s, 2 rad/s, 0.1 s steps.
pub const LAYOUT: ObsLayout = ObsLayout {
    sectors: 40,
    range_max: 3.5,
    v_max: 0.5,
    v_min: 0.0,
    omega_max: 2.0,
    dt: 0.1,
    history: 0,
};

/// Observation length of [`LAYOUT`].
pub const OBS_DIM: usize = 44;

static TORCH_RNG: Mutex<()> = Mutex::new(());

/// Network initialisation draws from libtorch's process-wide generator (`tch::manual_seed` +
/// `uniform_`). Tests run on parallel threads, so every test that creates networks holds this
/// lock meanwhile; a seeded creation then gives the same weights whatever else runs.
pub fn torch_rng_lock() -> MutexGuard<'static, ()> {
    TORCH_RNG
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Small networks and batches so that the tests stay light.
pub fn small_config() -> AgentConfig {
    AgentConfig {
        hidden: vec![32, 32],
        batch_size: 64,
        ..AgentConfig::default()
    }
}

/// `n` plausible observations (row-major): sectors in [0.03, 1], goal distance in [0, 1], goal
/// angle in [-1, 1], previous v in [0, 1], previous omega in [-1, 1].
pub fn random_obs(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * OBS_DIM);
    for _ in 0..n {
        for _ in 0..LAYOUT.sectors {
            out.push(rng.random_range(0.03f32..=1.0));
        }
        out.push(rng.random_range(0.0f32..=1.0));
        out.push(rng.random_range(-1.0f32..=1.0));
        out.push(rng.random_range(0.0f32..=1.0));
        out.push(rng.random_range(-1.0f32..=1.0));
    }
    out
}

/// A random batch of `n` transitions: uniform tanh actions, rewards in [-50, 50], 10 % terminal.
pub fn random_batch(rng: &mut impl Rng, n: usize) -> TensorBatch {
    let obs = random_obs(rng, n);
    let next_obs = random_obs(rng, n);
    let actions: Vec<f32> = (0..2 * n)
        .map(|_| rng.random_range(-1.0f32..=1.0))
        .collect();
    let rewards: Vec<f32> = (0..n).map(|_| rng.random_range(-50.0f32..=50.0)).collect();
    let terminated: Vec<f32> = (0..n)
        .map(|_| if rng.random_bool(0.1) { 1.0 } else { 0.0 })
        .collect();
    TensorBatch::from_slices(&obs, &actions, &rewards, &next_obs, &terminated, OBS_DIM)
        .expect("consistent batch")
}

/// `count` random batches of `n` transitions from a seeded generator.
pub fn random_batches(seed: u64, count: usize, n: usize) -> Vec<TensorBatch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count).map(|_| random_batch(&mut rng, n)).collect()
}

/// The values of a float tensor, flattened (a copy).
pub fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().flatten(0, -1)).expect("f32 tensor")
}

/// The largest absolute difference between two equally long vectors.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Index and values of the first position where two vectors differ bitwise, if any.
pub fn first_bit_difference(a: &[f32], b: &[f32]) -> Option<(usize, f32, f32)> {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x.to_bits() != y.to_bits())
        .map(|(i, (x, y))| (i, *x, *y))
}

/// Asserts two vectors are bit-identical, naming `what` and the first difference.
pub fn assert_bit_identical(what: &str, a: &[f32], b: &[f32]) {
    if let Some((i, x, y)) = first_bit_difference(a, b) {
        panic!(
            "{what}: element {i} differs ({x:e} vs {y:e}); max |diff| {:e}",
            max_abs_diff(a, b)
        );
    }
}
