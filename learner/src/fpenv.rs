//! Subnormal floats flushed to zero during the learner's update (`agent.flush_denormal`).
//!
//! Over a long run Adam's moments of weights whose gradient is (nearly) always zero decay into
//! the subnormal range (below 1.2e-38 in fp32): `results/learner-phases/subnormals.md` counts 3-6
//! % of a trained checkpoint's values there, and x86 CPUs compute on subnormals through a slow
//! path (Adam's element-wise step on those tensors ran 2.7-3.6x slower). Flush-to-zero (results
//! that would be subnormal are written as zero) and denormals-are-zero (subnormal inputs read as
//! zero) remove that path. To Adam at eps 1e-8 a moment below 1.2e-38 moves a weight by less
//! than 1e-30 of the learning rate, so learning should not move; `results/navigation.md` measures
//! it rather than assuming it.
//!
//! The switch is libtorch's own, `at::Context::setFlushDenormal(on)`, the function behind
//! PyTorch's `torch.set_flush_denormal`: it sets the FTZ and DAZ bits of the calling thread's
//! MXCSR where the CPU has DAZ and reports whether it could. tch does not bind it, so it is
//! declared here by its Itanium-mangled name. It is a *static* member (`ATen/Context.h`:
//! `static bool setFlushDenormal(bool on)`), so it takes no `this`; the mangling does not say
//! static or not, which is why the header was read. The libtorch that `scripts/setup.sh` lays
//! out exports the symbol; a libtorch without it fails at link time, not at run time.
//!
//! Reasoned choice (the floating-point environment under Rust code): Rust, like C without
//! `FENV_ACCESS`, compiles as if the default environment held. With FTZ/DAZ set only values that
//! are or would be subnormal change (read or written as zero); nothing in memory safety depends
//! on them. To keep that change to the update's libtorch kernels, [`FlushDenormal`] sets the bits
//! for one scope (one [`crate::Agent::update`]) and clears them when dropped, so the thread's
//! other code (sampling, metrics, the simulator in `acrnav train`) runs in the default
//! environment. The bits are per thread: with more than one libtorch intra-op thread, the worker
//! threads' share of a kernel is not flushed (libtorch's switch has the same limit); training
//! runs use one.
//!
//! Layout: [`FLUSHED`] (the setting's name), `set` (the switch), [`FlushDenormal`] (the scope),
//! [`supported`], [`subnormals`] (a tensor's count).

use tch::{Kind, Tensor};

/// What start lines and benchmark reports call the setting when it is on.
pub const FLUSHED: &str = "subnormals flushed";

unsafe extern "C" {
    /// `static bool at::Context::setFlushDenormal(bool on)`: true when the CPU could do it.
    #[link_name = "_ZN2at7Context16setFlushDenormalEb"]
    fn at_context_set_flush_denormal(on: bool) -> bool;
}

/// Sets (or clears) flush-to-zero and denormals-are-zero on the calling thread; false when the
/// CPU cannot (then nothing changed).
fn set(on: bool) -> bool {
    // SAFETY: a plain function of libtorch's C++ API with this signature (a static member: no
    // `this`; `bool` is one byte, 0 or 1, in both languages' x86-64 ABI); it touches only the
    // calling thread's MXCSR. What the changed environment means for Rust code is reasoned in
    // the module's doc and confined by `FlushDenormal`.
    unsafe { at_context_set_flush_denormal(on) }
}

/// Whether this CPU can flush subnormals (x86 with DAZ: every x86-64 CPU in use). Leaves the
/// calling thread in the default environment.
pub fn supported() -> bool {
    let ok = set(true);
    set(false);
    ok
}

/// Flush-to-zero and denormals-are-zero on this thread while the value lives (when `on`); the
/// default environment again when it is dropped.
#[derive(Debug)]
#[must_use = "subnormals are flushed only while the guard lives"]
pub struct FlushDenormal {
    on: bool,
}

impl FlushDenormal {
    /// Enters the scope: with `on`, subnormals are flushed on this thread until the guard drops;
    /// without, nothing changes.
    pub fn enter(on: bool) -> Self {
        let on = on && set(true);
        Self { on }
    }

    /// Whether the scope flushes (asked for, and the CPU could).
    pub fn active(&self) -> bool {
        self.on
    }
}

impl Drop for FlushDenormal {
    fn drop(&mut self) {
        if self.on {
            set(false);
        }
    }
}

/// How many of `t`'s values are subnormal: non-zero and smaller in magnitude than the
/// smallest normal fp32. Read outside a [`FlushDenormal`] scope (inside it they read as zero).
pub fn subnormals(t: &Tensor) -> i64 {
    tch::no_grad(|| {
        let a = t.abs();
        a.gt(0.0)
            .logical_and(&a.lt(f64::from(f32::MIN_POSITIVE)))
            .sum(Kind::Int64)
            .int64_value(&[])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `x * y` through a libtorch kernel, read back.
    fn mul(x: f32, y: f32) -> f32 {
        (Tensor::from_slice(&[x]) * f64::from(y)).double_value(&[0]) as f32
    }

    #[test]
    fn subnormals_are_flushed_inside_the_scope_only() {
        assert!(supported(), "x86-64 CPUs have DAZ");
        let sub = 1e-40f32;
        assert!(sub.is_subnormal());
        // Default environment: a subnormal result and a subnormal input survive.
        assert!(mul(1e-30, 1e-10).is_subnormal());
        assert_eq!(mul(sub, 1.0), sub);
        let t = Tensor::from_slice(&[0.0f32, sub, -sub, f32::MIN_POSITIVE, 1.0]);
        assert_eq!(subnormals(&t), 2);
        {
            let guard = FlushDenormal::enter(true);
            assert!(guard.active());
            // Flush-to-zero: a result below the normal range is written as zero.
            assert_eq!(mul(1e-30, 1e-10), 0.0);
            // Denormals-are-zero: a subnormal input reads as zero.
            assert_eq!(mul(sub, 1.0), 0.0);
            // Normal values are untouched.
            let normal = mul(1e-30, 1e-5);
            assert!(
                (normal / 1e-35 - 1.0).abs() < 1e-6,
                "1e-35 read as {normal}"
            );
        }
        // Dropped: the default environment again.
        assert!(mul(1e-30, 1e-10).is_subnormal());
        assert_eq!(mul(sub, 1.0), sub);
        // Off: nothing changes.
        let off = FlushDenormal::enter(false);
        assert!(!off.active());
        assert!(mul(1e-30, 1e-10).is_subnormal());
    }
}
