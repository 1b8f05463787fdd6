//! Fork-join on two cores without heap allocation: the calling thread plus one worker
//! thread that the policy starts at load and keeps.
//!
//! `std::thread::scope` spawns (and allocates) per call, and faer's rayon path allocates
//! about 2 200 times per full-size forward, so the forward splits its work itself:
//! [`Team::join`] runs one closure on the caller and one on the worker and returns when
//! both have finished, like `rayon::join`. Posting a job is a mutex store, an atomic
//! counter and an `unpark`; waiting is a spin that falls back to `yield_now` (caller) or
//! `park` (worker), none of which allocates. Whichever thread claims a posted job first
//! runs it: a caller that finishes its half before the worker has started (a busy
//! machine, a worker still waking up) runs the other half itself instead of waiting.
//!
//! This is the only module of the crate with `unsafe`: the worker needs a pointer to a
//! closure that borrows the caller's stack, so its lifetime is erased; `join` does not
//! return, nor unwind, before the worker has reported that it is done with it.
#![allow(unsafe_code)]

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

/// How long the worker spins for the next job before parking (jobs of one forward
/// follow each other within microseconds; forwards are tens of milliseconds apart).
const WORKER_SPIN: Duration = Duration::from_micros(100);
/// Spins of the caller waiting for the worker before it starts yielding its core.
const CALLER_SPINS: u32 = 1 << 10;

type PanicPayload = Box<dyn std::any::Any + Send>;

/// The caller's closure, type- and lifetime-erased.
#[derive(Clone, Copy)]
struct Job(*mut (dyn FnMut() + Send + 'static));

// SAFETY: the pointee is `Send` (its type is), and `Team::join` lends it to the worker
// exclusively: the caller does not touch it between posting the job and seeing it done.
unsafe impl Send for Job {}

struct Shared {
    /// Number of jobs posted (the shutdown request counts as one).
    posted: AtomicUsize,
    /// Number of the last job claimed, by the worker or by the caller (compare-exchange
    /// from the previous number: exactly one of them runs each job).
    claimed: AtomicUsize,
    /// Number of the last job the worker has finished.
    done: AtomicUsize,
    /// The job `posted` refers to; `None` asks the worker to exit.
    job: Mutex<Option<Job>>,
    /// A panic of the worker's closure, resumed on the caller.
    panic: Mutex<Option<PanicPayload>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn worker_loop(shared: &Shared) {
    let mut seen = 0;
    loop {
        let idle_since = Instant::now();
        let mut spins = 0_u32;
        while shared.posted.load(Ordering::Acquire) == seen {
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(64) || idle_since.elapsed() < WORKER_SPIN {
                std::hint::spin_loop();
            } else {
                // `join` unparks after posting; a token left by an earlier unpark only
                // makes this return early, and the loop re-checks.
                thread::park();
            }
        }
        seen = shared.posted.load(Ordering::Acquire);
        if lock(&shared.job).is_none() {
            shared.done.store(seen, Ordering::Release);
            return;
        }
        if shared
            .claimed
            .compare_exchange(seen - 1, seen, Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            // The caller ran job `seen` itself (and may have posted the next one).
            continue;
        }
        // Claimed: the caller is still in `join` for job `seen` (it posts no other job
        // before this one is done), so the slot holds this job's closure.
        let Some(Job(f)) = *lock(&shared.job) else {
            shared.done.store(seen, Ordering::Release);
            return;
        };
        // SAFETY: `join` posted this pointer for job `seen`; having claimed the job, this
        // thread alone runs it, and `join` keeps the pointee alive and untouched until
        // `done` reaches `seen`, which happens only below.
        let run = AssertUnwindSafe(|| unsafe { (*f)() });
        if let Err(payload) = catch_unwind(run) {
            *lock(&shared.panic) = Some(payload);
        }
        shared.done.store(seen, Ordering::Release);
    }
}

struct Worker {
    shared: Arc<Shared>,
    thread: Thread,
    handle: Option<JoinHandle<()>>,
    posted: usize,
}

/// Resolves job `posted` in `drop` (so also while unwinding): unless `resolved`, either
/// claims it (the worker will not run it) or waits until the worker has finished it.
struct Resolve<'a> {
    shared: &'a Shared,
    posted: usize,
    resolved: bool,
    /// Wait for the worker rather than claim the job (see
    /// [`Team::set_worker_runs_its_half`]).
    wait: bool,
}

impl Resolve<'_> {
    /// Claims the job for the caller; false if the worker has claimed it.
    fn claim(&self) -> bool {
        self.shared
            .claimed
            .compare_exchange(
                self.posted - 1,
                self.posted,
                Ordering::AcqRel,
                Ordering::Acquire,
            )
            .is_ok()
    }
}

impl Drop for Resolve<'_> {
    fn drop(&mut self) {
        if self.resolved || (!self.wait && self.claim()) {
            return;
        }
        let mut spins = 0_u32;
        while self.shared.done.load(Ordering::Acquire) != self.posted {
            if spins < CALLER_SPINS {
                spins += 1;
                std::hint::spin_loop();
            } else {
                thread::yield_now();
            }
        }
    }
}

/// The calling thread plus at most one persistent worker.
pub(crate) struct Team {
    worker: Option<Worker>,
    /// Who runs the second half of a [`Team::join`].
    second_half: SecondHalf,
}

/// Who runs the second half of a [`Team::join`] (see [`Team::set_second_half`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SecondHalf {
    /// Whichever thread claims it first (the normal mode).
    Either,
    /// Always the worker.
    Worker,
    /// Always the caller, after the first half.
    Caller,
}

impl Team {
    /// A team of `threads` threads, capped at 2 (the caller and one worker); 0 and 1 mean
    /// the caller alone.
    pub(crate) fn new(threads: usize) -> std::io::Result<Self> {
        if threads < 2 {
            return Ok(Self {
                worker: None,
                second_half: SecondHalf::Either,
            });
        }
        let shared = Arc::new(Shared {
            posted: AtomicUsize::new(0),
            claimed: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            job: Mutex::new(None),
            panic: Mutex::new(None),
        });
        let for_worker = Arc::clone(&shared);
        let handle = thread::Builder::new()
            .name("tonav-act-worker".into())
            .spawn(move || worker_loop(&for_worker))?;
        Ok(Self {
            worker: Some(Worker {
                thread: handle.thread().clone(),
                handle: Some(handle),
                shared,
                posted: 0,
            }),
            second_half: SecondHalf::Either,
        })
    }

    /// Who runs the second half of each [`Team::join`]. For warm-up passes: state that a
    /// thread creates lazily on first use (a GEMM library's thread-local workspace) is
    /// created on each thread for every job in a pass with [`SecondHalf::Worker`] and
    /// one with [`SecondHalf::Caller`], and not later, in a forward that must not
    /// allocate, the first time timing hands a job to the other thread.
    pub(crate) fn set_second_half(&mut self, who: SecondHalf) {
        self.second_half = who;
    }

    /// Threads that share the work: 1 or 2.
    pub(crate) fn threads(&self) -> usize {
        1 + usize::from(self.worker.is_some())
    }

    /// Runs `a` on the calling thread and `b` on the worker (here, after `a`, without a
    /// worker or when the worker has not started `b` by the time `a` is done) and
    /// returns when both have finished. A panic of `b` on the worker is resumed here
    /// after both have finished.
    pub(crate) fn join(&mut self, a: impl FnOnce(), b: impl FnOnce() + Send) {
        let second_half = self.second_half;
        let Some(w) = self
            .worker
            .as_mut()
            .filter(|_| second_half != SecondHalf::Caller)
        else {
            a();
            b();
            return;
        };
        let mut b = Some(b);
        let mut call = move || {
            if let Some(b) = b.take() {
                b();
            }
        };
        let borrowed: *mut (dyn FnMut() + Send + '_) = &mut call;
        // SAFETY: only the lifetime bound of the trait object changes (same layout). The
        // pointer is dereferenced by the worker only after claiming job `w.posted`, and
        // `resolve` below keeps this frame, hence `call`, alive until the worker has
        // reported that job done, even if `a` unwinds; if this thread claims the job
        // instead, the worker never dereferences the pointer.
        let erased: *mut (dyn FnMut() + Send + 'static) = unsafe {
            std::mem::transmute::<*mut (dyn FnMut() + Send + '_), *mut (dyn FnMut() + Send + 'static)>(
                borrowed,
            )
        };
        *lock(&w.shared.job) = Some(Job(erased));
        w.posted += 1;
        w.shared.posted.store(w.posted, Ordering::Release);
        w.thread.unpark();
        let mut resolve = Resolve {
            shared: &w.shared,
            posted: w.posted,
            resolved: false,
            wait: second_half == SecondHalf::Worker,
        };
        a();
        if !resolve.wait && resolve.claim() {
            resolve.resolved = true;
            call();
            return;
        }
        drop(resolve);
        if let Some(payload) = lock(&w.shared.panic).take() {
            resume_unwind(payload);
        }
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        if let Some(w) = &mut self.worker {
            *lock(&w.shared.job) = None;
            w.posted += 1;
            w.shared.posted.store(w.posted, Ordering::Release);
            w.thread.unpark();
            if let Some(handle) = w.handle.take() {
                // The worker catches its jobs' panics, so it only exits on this request.
                let _ = handle.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{SecondHalf, Team};

    #[test]
    fn both_halves_run_and_write_their_own_data() {
        for threads in [1, 2] {
            let mut team = Team::new(threads).unwrap();
            assert_eq!(team.threads(), threads);
            let mut data = vec![0_u64; 1000];
            for round in 1..=50_u64 {
                let (lo, hi) = data.split_at_mut(400);
                team.join(
                    || lo.iter_mut().for_each(|v| *v += round),
                    || hi.iter_mut().for_each(|v| *v += 2 * round),
                );
            }
            let sum: u64 = (1..=50).sum();
            assert!(data[..400].iter().all(|&v| v == sum));
            assert!(data[400..].iter().all(|&v| v == 2 * sum));
        }
    }

    #[test]
    fn the_second_half_runs_where_it_is_told_to() {
        let mut team = Team::new(2).unwrap();
        let caller = std::thread::current().id();
        for (who, on_caller) in [(SecondHalf::Worker, false), (SecondHalf::Caller, true)] {
            team.set_second_half(who);
            for _ in 0..20 {
                let mut ran_on = None;
                // An empty first half: in the normal mode the caller would often claim
                // the second.
                team.join(|| {}, || ran_on = Some(std::thread::current().id()));
                assert_eq!(ran_on == Some(caller), on_caller, "{who:?}");
            }
        }
    }

    #[test]
    fn a_worker_panic_reaches_the_caller_and_the_team_survives() {
        let mut team = Team::new(2).unwrap();
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            team.join(|| {}, || panic!("worker half"));
        }));
        assert!(caught.is_err());
        let mut x = 0;
        let mut y = 0;
        team.join(|| x = 1, || y = 2);
        assert_eq!((x, y), (1, 2));
    }
}
