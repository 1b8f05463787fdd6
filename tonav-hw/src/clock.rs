//! Monotonic clocks: the one source of `now` for drivers and loops.
//!
//! Algorithms never read the wall clock; they take a [`Timestamp`] or an injected
//! [`Clock`]. Tests use a [`ManualClock`] and advance it by hand.

use tonav_core::{TimeDelta, Timestamp};

/// A monotonic clock: successive calls to [`Clock::now`] never go backwards.
///
/// Reading a clock cannot fail; a clock that cannot be read is a programming error of
/// its implementation, not a run-time condition.
pub trait Clock {
    /// The current time on this clock, ns since its epoch.
    fn now(&self) -> Timestamp;
}

impl<T: Clock + ?Sized> Clock for &T {
    fn now(&self) -> Timestamp {
        T::now(self)
    }
}

impl<T: Clock + ?Sized> Clock for &mut T {
    fn now(&self) -> Timestamp {
        T::now(self)
    }
}

#[cfg(feature = "std")]
impl<T: Clock + ?Sized> Clock for alloc::sync::Arc<T> {
    fn now(&self) -> Timestamp {
        T::now(self)
    }
}

#[cfg(feature = "std")]
impl<T: Clock + ?Sized> Clock for alloc::boxed::Box<T> {
    fn now(&self) -> Timestamp {
        T::now(self)
    }
}

/// A clock that only moves when told to; for tests and deterministic replays.
///
/// It is shared by reference (`&ManualClock` and `Arc<ManualClock>` are clocks too),
/// so a test can hand it to a driver and advance it from outside. On targets with
/// 64-bit atomics it is `Sync`; elsewhere it uses a `Cell` and stays on one thread.
///
/// ```
/// use tonav_core::{TimeDelta, Timestamp};
/// use tonav_hw::{Clock, ManualClock};
/// let clock = ManualClock::new(Timestamp::from_nanos(10));
/// clock.advance(TimeDelta::from_millis(2));
/// assert_eq!(clock.now(), Timestamp::from_nanos(2_000_010));
/// clock.set(Timestamp::from_nanos(5)); // never goes back
/// assert_eq!(clock.now().as_nanos(), 2_000_010);
/// ```
#[derive(Debug, Default)]
pub struct ManualClock {
    #[cfg(target_has_atomic = "64")]
    nanos: core::sync::atomic::AtomicU64,
    #[cfg(not(target_has_atomic = "64"))]
    nanos: core::cell::Cell<u64>,
}

impl ManualClock {
    /// A clock reading `start`.
    #[must_use]
    pub fn new(start: Timestamp) -> Self {
        Self {
            nanos: start.as_nanos().into(),
        }
    }

    #[cfg(target_has_atomic = "64")]
    fn load(&self) -> u64 {
        self.nanos.load(core::sync::atomic::Ordering::Acquire)
    }
    #[cfg(not(target_has_atomic = "64"))]
    fn load(&self) -> u64 {
        self.nanos.get()
    }

    /// Moves the clock to `t` if that is later than now (a monotonic clock never goes back).
    pub fn set(&self, t: Timestamp) {
        #[cfg(target_has_atomic = "64")]
        self.nanos
            .fetch_max(t.as_nanos(), core::sync::atomic::Ordering::AcqRel);
        #[cfg(not(target_has_atomic = "64"))]
        self.nanos.set(self.nanos.get().max(t.as_nanos()));
    }

    /// Moves the clock forward by `dt` (negative spans are ignored; saturates at
    /// [`Timestamp::MAX`]).
    pub fn advance(&self, dt: TimeDelta) {
        if dt.is_positive() {
            let now = Timestamp::from_nanos(self.load());
            self.set(now.saturating_add(dt));
        }
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Timestamp {
        Timestamp::from_nanos(self.load())
    }
}

/// The operating system's monotonic clock (`std::time::Instant`), with its epoch at the
/// moment the clock was created. Clones share the epoch, so stamps from clones compare.
#[cfg(feature = "std")]
#[derive(Clone, Copy, Debug)]
pub struct MonotonicClock {
    epoch: std::time::Instant,
}

#[cfg(feature = "std")]
impl MonotonicClock {
    /// A clock whose epoch is now.
    #[must_use]
    pub fn new() -> Self {
        Self {
            epoch: std::time::Instant::now(),
        }
    }

    /// The clock's epoch as an `Instant`.
    #[must_use]
    pub fn epoch(&self) -> std::time::Instant {
        self.epoch
    }

    /// The stamp of `instant` on this clock (instants before the epoch map to zero;
    /// saturates after about 584 years).
    #[must_use]
    pub fn stamp(&self, instant: std::time::Instant) -> Timestamp {
        let nanos = instant.saturating_duration_since(self.epoch).as_nanos();
        Timestamp::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
    }

    /// The `Instant` of stamp `t` on this clock, or `None` if not representable.
    #[must_use]
    pub fn instant(&self, t: Timestamp) -> Option<std::time::Instant> {
        self.epoch
            .checked_add(core::time::Duration::from_nanos(t.as_nanos()))
    }
}

#[cfg(feature = "std")]
impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(feature = "std")]
impl Clock for MonotonicClock {
    fn now(&self) -> Timestamp {
        self.stamp(std::time::Instant::now())
    }
}

/// How the control loop's time passes: on hardware it sleeps until the deadline; in the
/// simulator it steps the world to it.
pub trait Pacer: Clock {
    /// The error of waiting.
    type Error: crate::Error;

    /// Returns once the time ([`Clock::now`]) is at least `deadline`.
    ///
    /// # Errors
    /// Whatever prevents time from passing (a broken simulation).
    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), <Self as Pacer>::Error>;

    /// What makes time pass, for error messages: `"clock"` (sleeping on real hardware);
    /// a simulator's pacer says `"simulator"`, whose errors come from stepping the world.
    fn name(&self) -> &'static str {
        "clock"
    }
}

/// A manual clock paces by jumping to the deadline: time passes only when the loop
/// waits, as in a test or a lock-step simulation.
impl Pacer for ManualClock {
    type Error = core::convert::Infallible;

    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), core::convert::Infallible> {
        if deadline > Clock::now(self) {
            self.set(deadline);
        }
        Ok(())
    }
}

/// The pacer of real hardware: the operating system's monotonic clock and `sleep`.
#[derive(Clone, Copy, Debug, Default)]
#[cfg(feature = "std")]
pub struct WallClockPacer {
    clock: MonotonicClock,
}

#[cfg(feature = "std")]
impl WallClockPacer {
    /// A pacer on `clock` (the devices' clock).
    #[must_use]
    pub fn new(clock: MonotonicClock) -> Self {
        Self { clock }
    }
}

#[cfg(feature = "std")]
impl Clock for WallClockPacer {
    fn now(&self) -> Timestamp {
        self.clock.now()
    }
}

#[cfg(feature = "std")]
impl Pacer for WallClockPacer {
    type Error = core::convert::Infallible;

    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), core::convert::Infallible> {
        let now = self.now();
        if let Some(d) = deadline.checked_since(now).filter(|d| d.is_positive()) {
            std::thread::sleep(core::time::Duration::from_nanos(
                u64::try_from(d.as_nanos()).unwrap_or(0),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manual_clock_paces_by_jumping_to_the_deadline() {
        let mut c = ManualClock::new(Timestamp::from_nanos(100));
        c.wait_until(Timestamp::from_nanos(250)).unwrap();
        assert_eq!(c.now().as_nanos(), 250);
        // A deadline already passed does not move time back.
        c.wait_until(Timestamp::from_nanos(200)).unwrap();
        assert_eq!(c.now().as_nanos(), 250);
    }

    #[test]
    fn manual_clock_is_monotonic_and_saturates() {
        let c = ManualClock::new(Timestamp::from_nanos(100));
        c.advance(TimeDelta::from_nanos(-50));
        assert_eq!(c.now().as_nanos(), 100);
        c.advance(TimeDelta::MAX);
        c.advance(TimeDelta::MAX);
        c.advance(TimeDelta::MAX);
        assert_eq!(c.now(), Timestamp::MAX);
    }

    #[cfg(feature = "std")]
    #[test]
    fn monotonic_clock_never_goes_back() {
        let c = MonotonicClock::new();
        let mut last = c.now();
        for _ in 0..1000 {
            let t = c.now();
            assert!(t >= last);
            last = t;
        }
        assert_eq!(c.stamp(c.epoch()), Timestamp::ZERO);
        assert_eq!(c.instant(Timestamp::ZERO), Some(c.epoch()));
    }
}
