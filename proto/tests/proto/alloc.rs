//! A counting global allocator for this test binary: [`measure`] runs a closure and reports the
//! largest single allocation and the bytes allocated in total by the calling thread while it
//! ran, so the fuzz tests can check that hostile length fields never make the decoders allocate
//! more than the input's size justifies.
//!
//! Counting is per thread (the test harness runs tests on several threads at once) and costs one
//! thread-local check per allocation otherwise.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

#[global_allocator]
static ALLOCATOR: Counting = Counting;

thread_local! {
    static TRACKING: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
    static TOTAL: Cell<usize> = const { Cell::new(0) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    // `try_with`: allocations during thread teardown must not panic.
    let tracking = TRACKING.try_with(Cell::get).unwrap_or(false);
    if tracking {
        let _ = LARGEST.try_with(|c| c.set(c.get().max(size)));
        let _ = TOTAL.try_with(|c| c.set(c.get().saturating_add(size)));
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting only reads the
// requested size.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// What the calling thread allocated while a closure ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Usage {
    /// The largest single allocation (or reallocation), in bytes.
    pub largest: usize,
    /// Bytes requested in total (reallocations count their new size).
    pub total: usize,
    /// Allocations and reallocations.
    pub count: usize,
}

/// Runs `f`, counting the calling thread's allocations.
pub fn measure<R>(f: impl FnOnce() -> R) -> (R, Usage) {
    LARGEST.with(|c| c.set(0));
    TOTAL.with(|c| c.set(0));
    COUNT.with(|c| c.set(0));
    TRACKING.with(|c| c.set(true));
    let result = f();
    TRACKING.with(|c| c.set(false));
    let usage = Usage {
        largest: LARGEST.with(Cell::get),
        total: TOTAL.with(Cell::get),
        count: COUNT.with(Cell::get),
    };
    (result, usage)
}

#[test]
fn the_allocator_counts() {
    let (v, usage) = measure(|| vec![0u8; 12_345]);
    assert_eq!(v.len(), 12_345);
    assert_eq!(usage.largest, 12_345);
    assert!(usage.count >= 1);
    let ((), usage) = measure(|| {});
    assert_eq!(
        usage,
        Usage {
            largest: 0,
            total: 0,
            count: 0
        }
    );
}
