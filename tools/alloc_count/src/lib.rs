//! Counting the heap allocations of the calling thread, and of no other.
//!
//! The no-allocation tests (DESIGN.md section 3) and the CLIK benchmark install
//! [`CountingAllocator`] as their binary's global allocator and wrap the code under test in
//! [`allocations_in`]. The count is per thread on purpose: a process-wide count also sees the
//! test harness's own threads, and did so in CI, where the harness's main thread allocated 4 times
//! while `kin_no_alloc` ran its 20,000 evaluations (and, earlier, 15 times during `write_frame`).
//! The 1 kHz loop is one thread, so what it allocates is what its thread allocates.
//!
//! ```
//! #[global_allocator]
//! static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;
//!
//! fn main() {
//!     let (sum, allocations) = alloc_count::allocations_in(|| (1..=4).sum::<u32>());
//!     assert_eq!((sum, allocations), (10, 0));
//!     let (v, allocations) = alloc_count::allocations_in(|| vec![1, 2, 3]);
//!     assert_eq!((v.len(), allocations), (3, 1));
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // Const-initialised and without destructors, so that reading them never allocates (which
    // would recurse into the allocator) and still works while a thread is being torn down.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator, counting `alloc` and `realloc` calls made by a thread inside
/// [`allocations_in`]. Frees are not counted: returning memory is not what the real-time rule
/// forbids, obtaining it is.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

fn count_one() {
    // `try_with`: during thread teardown the slots may already be gone; nothing is counted then.
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only two
// thread-local cells and has no effect on the memory handed out.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as this function's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as this function's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as this function's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as this function's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Runs `f` and returns its value with the number of heap allocations (and reallocations) this
/// thread made during it. Calls nest: an inner count is also part of the outer one.
///
/// Only meaningful in a binary whose global allocator is [`CountingAllocator`]; elsewhere the
/// count is always 0, which is why the tests that use it also check it can see an allocation
/// (see this crate's tests).
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCATIONS.with(Cell::get);
    let was_counting = COUNTING.with(|c| c.replace(true));
    let r = f();
    COUNTING.with(|c| c.set(was_counting));
    (r, ALLOCATIONS.with(Cell::get) - before)
}
