//! The shared fixtures: position-encoded batches (`acrnav_test_support::batches`), unique run
//! names and the float strategy.

pub use acrnav_test_support::batches::*;

/// An iceoryx2 run name no other test (or test process) uses.
pub fn unique_run(tag: &str) -> String {
    acrnav_test_support::unique_run("proto", tag)
}

pub use acrnav_test_support::f32_in;
