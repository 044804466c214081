//! `acrnav-test-support`: what the acrnav test suites share, written once (a dev-dependency
//! only; `publish = false`).
//!
//! # Layout
//! - [`f32_in`]: a uniform `f32` strategy for proptest that never trips its float sampler.
//! - [`unique_run`]: an iceoryx2 run name no other test or test process uses.
//! - [`batches`]: transition batches whose values encode their position, checked field by field.

pub mod batches;

use std::sync::atomic::{AtomicU64, Ordering};

use proptest::strategy::Strategy;

/// Uniform `f32` in `[lo, hi)`, drawn through an integer: proptest's own float range sampler
/// trips a debug assertion on some seeds (`self.low - result < initial.step`, float_samplers.rs).
pub fn f32_in(lo: f32, hi: f32) -> impl Strategy<Value = f32> + Clone {
    debug_assert!(lo < hi, "an empty range [{lo}, {hi})");
    (0u32..1 << 20).prop_map(move |k| lo + (hi - lo) * (k as f32 / (1u32 << 20) as f32))
}

/// An iceoryx2 run name no other test (or test process) uses: `test-<suite>-<pid>-<n>-<tag>`.
pub fn unique_run(suite: &str, tag: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    format!(
        "test-{suite}-{}-{}-{tag}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

#[cfg(test)]
mod tests {
    use proptest::strategy::ValueTree as _;
    use proptest::test_runner::TestRunner;

    use super::*;

    #[test]
    fn f32_in_stays_in_its_range_and_spreads() {
        let mut runner = TestRunner::deterministic();
        let s = f32_in(-2.0, 3.0);
        let draws: Vec<f32> = (0..500)
            .map(|_| s.new_tree(&mut runner).expect("tree").current())
            .collect();
        assert!(draws.iter().all(|v| (-2.0..3.0).contains(v)), "{draws:?}");
        assert!(draws.iter().any(|v| *v < -1.0) && draws.iter().any(|v| *v > 2.0));
    }

    #[test]
    fn run_names_differ() {
        assert_ne!(unique_run("x", "a"), unique_run("x", "a"));
    }
}
