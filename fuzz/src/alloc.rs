//! The allocator of the fuzz binaries: the system allocator, which also remembers the largest
//! single request made on the current thread, so the engine can flag an input that makes a
//! parser allocate what the input's size cannot justify (a length read from a file and
//! trusted).
//!
//! Installed with `#[global_allocator]` in the `drysim-fuzz` binary and the fuzz tests only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Requests above this fail at once (the process aborts with Rust's "memory allocation of N
/// bytes failed") instead of swapping the shared machine to a halt; rerun with the seed the
/// engine printed to get the input (docs/fuzzing.md).
pub const HARD_CAP_BYTES: usize = 1 << 30;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    // `try_with`: allocations during thread teardown have no slot any more.
    let _ = LARGEST.try_with(|largest| largest.set(largest.get().max(size)));
}

/// Largest single allocation on this thread since the last [`reset_largest`], in bytes.
pub fn largest() -> usize {
    LARGEST.try_with(Cell::get).unwrap_or(0)
}

/// Starts a new measurement of [`largest`].
pub fn reset_largest() {
    let _ = LARGEST.try_with(|largest| largest.set(0));
}

/// [`System`] plus the bookkeeping of [`largest`].
pub struct Counting;

// SAFETY: every call is forwarded unchanged to `System`, which upholds the `GlobalAlloc`
// contract; the bookkeeping only touches a thread-local `Cell<usize>` (no allocation, no
// unwinding). Refusing a request by returning null is allowed by the contract. There is no
// safe API to observe allocation sizes, hence the one `unsafe` of the crate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        if layout.size() > HARD_CAP_BYTES {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        if layout.size() > HARD_CAP_BYTES {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (every path above forwards).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        if new_size > HARD_CAP_BYTES {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded unchanged; `ptr` and `layout` come from this allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
