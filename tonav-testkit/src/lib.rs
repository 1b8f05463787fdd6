//! Test support shared by the TONAV-rs crates: a dev-dependency only, never published.
//!
//! [`CountingAllocator`] forwards every call to the system allocator and counts the
//! allocations and reallocations made, both process-wide and per thread. It is what the
//! "allocates nothing" tests of the family measure with.
//!
//! **Linking this crate installs it** as the global allocator of the test binary: a test
//! that calls [`count_allocations`] (or any function here) cannot forget to install it,
//! and since a binary can have only one `#[global_allocator]`, a test that uses this
//! crate must not declare another.
//!
//! ```
//! // Process-wide: every thread's allocations while the closure runs.
//! // `black_box`: in release builds the optimiser may elide an allocation it can see through.
//! let (v, n) = tonav_testkit::count_allocations(|| std::hint::black_box(vec![1u8; 16]));
//! assert_eq!(v.len(), 16);
//! assert!(n >= 1);
//! // What every "allocates nothing" test checks first: the counter counts.
//! assert!(tonav_testkit::counter_self_check() >= 1);
//!
//! // Only the calling thread's: for tests that run beside other tests.
//! let (sum, n) = tonav_testkit::count_thread_allocations(|| (1..=4u32).sum::<u32>());
//! assert_eq!((sum, n), (10, 0));
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A global allocator that forwards to [`System`] and counts allocations and
/// reallocations (not deallocations). Installed by this crate; read it with
/// [`allocations`], [`thread_allocations`], [`count_allocations`] or
/// [`count_thread_allocations`].
#[derive(Clone, Copy, Debug, Default)]
pub struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Const-initialised and without a destructor: reading it never allocates.
    static THREAD_ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note_allocation() {
    ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    // `try_with`: a thread being torn down may still allocate; then only the process
    // counts it.
    let _ = THREAD_ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every method forwards to `System` with the arguments it was given, so the
// `GlobalAlloc` contract holds as it does for `System`; counting touches no memory the
// allocator hands out.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations (and reallocations) made by the whole process so far, every thread.
#[must_use]
pub fn allocations() -> usize {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Allocations (and reallocations) made by the calling thread so far.
#[must_use]
pub fn thread_allocations() -> usize {
    THREAD_ALLOCATIONS.with(Cell::get)
}

/// Runs `f` and returns its result with the number of allocations the whole process
/// made meanwhile (threads `f` starts or wakes included, and any other test running in
/// parallel: run the measured test alone in its binary or use
/// [`count_thread_allocations`]).
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = allocations();
    let r = f();
    (r, allocations() - before)
}

/// Runs `f` and returns its result with the number of allocations the calling thread
/// made meanwhile (not those of threads `f` hands work to).
pub fn count_thread_allocations<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = thread_allocations();
    let r = f();
    (r, thread_allocations() - before)
}

/// The allocations the calling thread makes for one small `Vec` kept alive through
/// [`std::hint::black_box`], so that the optimiser cannot elide it (it elides a plain
/// `vec![1u8; 16]` in release builds): at least 1 when the counter works. The
/// self-check of every "allocates nothing" test, in debug and release alike.
#[must_use]
pub fn counter_self_check() -> usize {
    count_thread_allocations(|| drop(std::hint::black_box(vec![1u8; 16]))).1
}

/// `text` with each edit `(position, c, op)` applied in turn at `position` modulo the
/// current length: `op` 0 replaces the character there with `c`, 1 removes it, anything
/// else inserts `c` before it. For "edited file" properties over outside inputs
/// (scenarios, configuration files).
///
/// ```
/// assert_eq!(tonav_testkit::edit_text("abc", &[(1, 'x', 0), (0, '-', 1), (9, '!', 2)]), "x!c");
/// ```
#[must_use]
pub fn edit_text(text: &str, edits: &[(usize, char, u8)]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for &(at, c, op) in edits {
        if chars.is_empty() {
            chars.push(c);
            continue;
        }
        let i = at % chars.len();
        match op {
            0 => chars[i] = c,
            1 => {
                chars.remove(i);
            }
            _ => chars.insert(i, c),
        }
    }
    chars.into_iter().collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn an_allocating_closure_is_counted() {
        let (v, n) = count_thread_allocations(|| std::hint::black_box(vec![1u8; 16]));
        assert_eq!(v.len(), 16);
        assert!(n >= 1, "the allocation was missed");
        assert!(counter_self_check() >= 1);
        let (v, n) = count_allocations(|| std::hint::black_box(vec![0u64; 16]));
        assert_eq!(v.len(), 16);
        assert!(n >= 1, "the allocation was missed process-wide");
    }

    #[test]
    fn a_reallocation_is_counted() {
        let mut v: Vec<u8> = Vec::with_capacity(1);
        v.push(1);
        let ((), n) = count_thread_allocations(|| v.extend_from_slice(&[2; 64]));
        assert!(n >= 1, "the reallocation was missed");
    }

    #[test]
    fn a_closure_that_does_not_allocate_counts_zero() {
        let data = [3u32; 64];
        let (sum, n) = count_thread_allocations(|| data.iter().sum::<u32>());
        assert_eq!((sum, n), (192, 0));
    }

    #[test]
    fn another_threads_allocations_count_process_wide() {
        use std::sync::{Arc, Barrier};
        let start = Arc::new(Barrier::new(2));
        let handle = std::thread::spawn({
            let start = Arc::clone(&start);
            move || {
                start.wait();
                let (v, n) = count_thread_allocations(|| vec![7u8; 256]);
                (v.len(), n)
            }
        });
        // The other thread allocates only once this one is measuring.
        let (((len, theirs), ours), all) = count_allocations(|| {
            count_thread_allocations(|| {
                start.wait();
                handle.join().unwrap()
            })
        });
        assert_eq!(len, 256);
        assert!(theirs >= 1, "the other thread's counter missed it");
        assert!(all >= ours + theirs, "the process-wide counter missed it");
    }
}
