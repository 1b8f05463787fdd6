//! Fixed-capacity histories: control-rate ticks (odometry and filter snapshots) and the
//! fused observations that [`DelayMode::Replay`](crate::DelayMode::Replay) re-fuses.
//!
//! The ring is generic over what a tick holds: the target estimator keeps full camera
//! motions and filter snapshots ([`Tick`]), the face-normal filter only rotations
//! ([`RotationTick`]).

use nalgebra::{Isometry3, Matrix3, Point3, RealField, UnitQuaternion};
use tonav_core::Timestamp;

/// An entry of a [`Ring`]: anything with a time stamp.
pub(crate) trait Stamped: Copy {
    /// When.
    fn stamp(&self) -> Timestamp;
}

use crate::gaussian::Gaussian;

/// One control-rate tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tick<T: RealField + Copy> {
    /// When.
    pub(crate) stamp: Timestamp,
    /// Camera motion from the previous tick's frame to this one (`current_from_previous`).
    pub(crate) motion: Isometry3<T>,
    /// An arbitrary fixed anchor frame (the camera frame of the first tick) in this
    /// tick's camera frame: the running product of the motions.
    pub(crate) camera_from_anchor: Isometry3<T>,
    /// The filter state at this tick (kept in [`DelayMode::Replay`](crate::DelayMode)
    /// only), after every fused observation captured at or before `stamp`.
    pub(crate) state: Option<Gaussian<T>>,
}

impl<T: RealField + Copy> Stamped for Tick<T> {
    #[inline(always)]
    fn stamp(&self) -> Timestamp {
        self.stamp
    }
}

/// One control-rate tick of the face-normal filter: only the camera's rotation matters
/// for a direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RotationTick<T: RealField + Copy> {
    /// When.
    pub(crate) stamp: Timestamp,
    /// Camera rotation from the previous tick's frame to this one.
    pub(crate) motion: UnitQuaternion<T>,
    /// The anchor frame's orientation in this tick's camera frame (running product).
    pub(crate) camera_from_anchor: UnitQuaternion<T>,
}

impl<T: RealField + Copy> RotationTick<T> {
    pub(crate) fn new(stamp: Timestamp) -> Self {
        Self {
            stamp,
            motion: UnitQuaternion::identity(),
            camera_from_anchor: UnitQuaternion::identity(),
        }
    }
}

impl<T: RealField + Copy> Stamped for RotationTick<T> {
    #[inline(always)]
    fn stamp(&self) -> Timestamp {
        self.stamp
    }
}

impl<T: RealField + Copy> Tick<T> {
    pub(crate) fn new(stamp: Timestamp) -> Self {
        Self {
            stamp,
            motion: Isometry3::identity(),
            camera_from_anchor: Isometry3::identity(),
            state: None,
        }
    }
}

/// The target estimator's tick history.
pub(crate) type TickRing<T, const N: usize> = Ring<Tick<T>, N>;

/// A ring of the last `N` ticks, oldest first, stamps strictly increasing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Ring<E: Stamped, const N: usize> {
    buf: [E; N],
    /// Physical index of the oldest tick.
    head: usize,
    /// Physical index of the newest tick.
    tail: usize,
    len: usize,
}

impl<E: Stamped, const N: usize> Ring<E, N> {
    /// A ring holding one tick.
    pub(crate) fn new(first: E) -> Self {
        let mut buf = [first; N];
        buf[0] = first;
        Self {
            buf,
            head: 0,
            tail: 0,
            len: 1,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.len
    }

    #[inline(always)]
    fn physical(&self, i: usize) -> usize {
        let k = self.head + i;
        if k >= N { k - N } else { k }
    }

    /// The `i`-th tick, oldest first; `i < len()`.
    #[inline(always)]
    pub(crate) fn get(&self, i: usize) -> &E {
        &self.buf[self.physical(i)]
    }

    #[inline(always)]
    pub(crate) fn get_mut(&mut self, i: usize) -> &mut E {
        let k = self.physical(i);
        &mut self.buf[k]
    }

    #[inline(always)]
    pub(crate) fn newest(&self) -> &E {
        &self.buf[self.tail]
    }

    #[inline(always)]
    pub(crate) fn newest_mut(&mut self) -> &mut E {
        &mut self.buf[self.tail]
    }

    #[inline(always)]
    pub(crate) fn oldest(&self) -> &E {
        self.get(0)
    }

    /// Appends, dropping the oldest tick when full.
    #[cfg(test)]
    pub(crate) fn push(&mut self, tick: E) {
        *self.push_slot() = tick;
    }

    /// Appends a tick and returns it for the caller to fill in place (cheaper than
    /// moving a whole `Tick` when only some fields change); drops the oldest when full.
    /// The returned slot holds stale values.
    #[inline(always)]
    pub(crate) fn push_slot(&mut self) -> &mut E {
        let k = if self.len < N {
            let k = self.physical(self.len);
            self.len += 1;
            k
        } else {
            let k = self.head;
            self.head = if self.head + 1 == N { 0 } else { self.head + 1 };
            k
        };
        self.tail = k;
        &mut self.buf[k]
    }

    /// Index of the newest tick stamped at or before `t`, or `None` if `t` predates
    /// them all. A guess from the newest tick spacing (exact for a steady control
    /// rate), then binary search.
    #[inline]
    pub(crate) fn last_at_or_before(&self, t: Timestamp) -> Option<usize> {
        let newest = self.len - 1;
        let t_newest = self.newest().stamp();
        if t >= t_newest {
            return Some(newest);
        }
        if t < self.oldest().stamp() {
            return None;
        }
        // Here len >= 2. Guess with the last interval, then verify.
        let period = t_newest.as_nanos() - self.get(newest - 1).stamp().as_nanos();
        if period > 0 {
            let back = (t_newest.as_nanos() - t.as_nanos()).div_ceil(period);
            if let Some(guess) = newest.checked_sub(usize::try_from(back).unwrap_or(usize::MAX))
                && self.get(guess).stamp() <= t
                && self.get(guess + 1).stamp() > t
            {
                return Some(guess);
            }
        }
        // Invariant: stamp(lo) <= t, and every index >= hi has stamp > t.
        let (mut lo, mut hi) = (0, self.len);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if self.get(mid).stamp() <= t {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(lo)
    }
}

/// An observation kept for re-fusion, already validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct StoredObservation<T: RealField + Copy> {
    pub(crate) capture: Timestamp,
    pub(crate) point: Point3<T>,
    pub(crate) covariance: Matrix3<T>,
}

/// The last `M` fused observations, sorted by capture time (oldest first).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ObservationStore<T: RealField + Copy, const M: usize> {
    buf: [StoredObservation<T>; M],
    len: usize,
}

impl<T: RealField + Copy, const M: usize> ObservationStore<T, M> {
    pub(crate) fn new() -> Self {
        let blank = StoredObservation {
            capture: Timestamp::ZERO,
            point: Point3::origin(),
            covariance: Matrix3::zeros(),
        };
        Self {
            buf: [blank; M],
            len: 0,
        }
    }

    pub(crate) fn as_slice(&self) -> &[StoredObservation<T>] {
        &self.buf[..self.len]
    }

    /// Drops every observation captured before `t`.
    pub(crate) fn drop_before(&mut self, t: Timestamp) {
        let keep_from = self.as_slice().partition_point(|o| o.capture < t);
        if keep_from > 0 {
            self.buf.copy_within(keep_from..self.len, 0);
            self.len -= keep_from;
        }
    }

    /// Inserts in capture order (after any with the same capture time); when full, the
    /// oldest (possibly `obs` itself) is dropped and returned.
    pub(crate) fn insert(&mut self, obs: StoredObservation<T>) -> Option<StoredObservation<T>> {
        if M == 0 {
            return Some(obs);
        }
        let at = self
            .as_slice()
            .partition_point(|o| o.capture <= obs.capture);
        if self.len == M {
            if at == 0 {
                return Some(obs);
            }
            let dropped = self.buf[0];
            self.buf.copy_within(1..at, 0);
            self.buf[at - 1] = obs;
            return Some(dropped);
        }
        self.buf.copy_within(at..self.len, at + 1);
        self.buf[at] = obs;
        self.len += 1;
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(ms: u64) -> StoredObservation<f64> {
        StoredObservation {
            capture: Timestamp::from_millis(ms).unwrap(),
            point: Point3::origin(),
            covariance: Matrix3::identity(),
        }
    }

    #[test]
    fn ring_keeps_the_newest_in_order() {
        let mut ring: TickRing<f64, 4> = TickRing::new(Tick::new(Timestamp::from_nanos(0)));
        for n in 1..10 {
            ring.push(Tick::new(Timestamp::from_nanos(n * 10)));
        }
        assert_eq!(ring.len(), 4);
        let stamps: [u64; 4] = core::array::from_fn(|i| ring.get(i).stamp.as_nanos());
        assert_eq!(stamps, [60, 70, 80, 90]);
        assert_eq!(ring.last_at_or_before(Timestamp::from_nanos(59)), None);
        assert_eq!(ring.last_at_or_before(Timestamp::from_nanos(60)), Some(0));
        assert_eq!(ring.last_at_or_before(Timestamp::from_nanos(75)), Some(1));
        assert_eq!(ring.last_at_or_before(Timestamp::from_nanos(90)), Some(3));
        assert_eq!(ring.last_at_or_before(Timestamp::from_nanos(1000)), Some(3));
    }

    #[test]
    fn store_stays_sorted_and_drops_the_oldest() {
        let mut store: ObservationStore<f64, 3> = ObservationStore::new();
        assert_eq!(store.insert(obs(30)), None);
        assert_eq!(store.insert(obs(10)), None);
        assert_eq!(store.insert(obs(20)), None);
        assert_eq!(store.insert(obs(25)), Some(obs(10)));
        assert_eq!(store.insert(obs(5)), Some(obs(5)));
        let caps: [u64; 3] = core::array::from_fn(|i| store.as_slice()[i].capture.as_nanos());
        assert_eq!(caps, [20_000_000, 25_000_000, 30_000_000]);
        store.drop_before(Timestamp::from_millis(26).unwrap());
        assert_eq!(store.as_slice().len(), 1);
    }
}
