//! Monotonic time stamps and signed durations in integer nanoseconds.
//!
//! Every measurement in TONAV-rs carries the time at which it was *valid* (for a
//! camera frame: its capture time), as a [`Timestamp`] on one monotonic clock.
//! Differences are [`TimeDelta`]s, which are signed so that "this observation is
//! 40 ms older than now" and "time went backwards" are both representable.
//!
//! All arithmetic is checked: an operation that would overflow returns `None`
//! instead of wrapping silently.

use crate::CoreError;

const NANOS_PER_SEC: f64 = 1e9;

/// A point on a monotonic clock, in integer nanoseconds since the clock's epoch.
///
/// The epoch is whatever the clock chose (boot, process start, simulation start):
/// only differences between stamps of the same clock are meaningful.
///
/// ```
/// use tonav_core::{Timestamp, TimeDelta};
/// let t0 = Timestamp::from_nanos(1_000);
/// let t1 = t0.checked_add(TimeDelta::from_millis(5)).unwrap();
/// assert_eq!(t1.checked_since(t0), Some(TimeDelta::from_nanos(5_000_000)));
/// assert_eq!(Timestamp::MAX.checked_add(TimeDelta::from_nanos(1)), None);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct Timestamp {
    nanos: u64,
}

impl Timestamp {
    /// The clock's epoch.
    pub const ZERO: Self = Self { nanos: 0 };
    /// The latest representable stamp (about 584 years after the epoch).
    pub const MAX: Self = Self { nanos: u64::MAX };

    /// A stamp `nanos` nanoseconds after the epoch.
    #[must_use]
    pub const fn from_nanos(nanos: u64) -> Self {
        Self { nanos }
    }

    /// A stamp `micros` microseconds after the epoch, or `None` if not representable.
    #[must_use]
    pub const fn from_micros(micros: u64) -> Option<Self> {
        match micros.checked_mul(1_000) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// A stamp `millis` milliseconds after the epoch, or `None` if not representable.
    #[must_use]
    pub const fn from_millis(millis: u64) -> Option<Self> {
        match millis.checked_mul(1_000_000) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// A stamp `secs` seconds after the epoch, rounded to the nearest nanosecond.
    ///
    /// # Errors
    /// [`CoreError::InvalidTime`] if `secs` is negative, not finite or past [`Timestamp::MAX`].
    pub fn from_secs_f64(secs: f64) -> Result<Self, CoreError> {
        let nanos = secs * NANOS_PER_SEC;
        // `u64::MAX as f64` rounds up to 2^64, so `<` excludes every value that cannot fit.
        if !nanos.is_finite() || nanos < 0.0 || nanos >= u64::MAX as f64 {
            return Err(CoreError::InvalidTime { secs });
        }
        // In range and non-negative: the cast is exact after rounding.
        Ok(Self {
            nanos: libm::round(nanos) as u64,
        })
    }

    /// Nanoseconds since the epoch.
    #[must_use]
    pub const fn as_nanos(self) -> u64 {
        self.nanos
    }

    /// Seconds since the epoch. Converting back with [`Timestamp::from_secs_f64`] gives the
    /// same stamp for stamps below 2^50 ns (about 13 days); beyond that an f64 second count
    /// cannot resolve single nanoseconds.
    #[must_use]
    pub fn as_secs_f64(self) -> f64 {
        self.nanos as f64 / NANOS_PER_SEC
    }

    /// `self + delta`, or `None` if the result is before the epoch or past [`Timestamp::MAX`].
    #[must_use]
    pub const fn checked_add(self, delta: TimeDelta) -> Option<Self> {
        match self.nanos.checked_add_signed(delta.nanos) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// `self - delta`, or `None` if the result is not representable.
    #[must_use]
    pub const fn checked_sub(self, delta: TimeDelta) -> Option<Self> {
        match delta.checked_neg() {
            Some(neg) => self.checked_add(neg),
            // -i64::MIN overflows; subtracting it is adding 2^63.
            None => match self.nanos.checked_add(1u64 << 63) {
                Some(nanos) => Some(Self { nanos }),
                None => None,
            },
        }
    }

    /// `self + delta`, clamped to `[ZERO, MAX]`.
    #[must_use]
    pub const fn saturating_add(self, delta: TimeDelta) -> Self {
        Self {
            nanos: self.nanos.saturating_add_signed(delta.nanos),
        }
    }

    /// The signed time from `earlier` to `self` (negative if `earlier` is later), or `None`
    /// if the difference does not fit in a [`TimeDelta`] (about ±292 years).
    #[must_use]
    pub const fn checked_since(self, earlier: Timestamp) -> Option<TimeDelta> {
        let diff = self.nanos as i128 - earlier.nanos as i128;
        if diff > i64::MAX as i128 || diff < i64::MIN as i128 {
            None
        } else {
            Some(TimeDelta { nanos: diff as i64 })
        }
    }
}

impl core::fmt::Display for Timestamp {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{}.{:09} s",
            self.nanos / 1_000_000_000,
            self.nanos % 1_000_000_000
        )
    }
}

/// A signed span of time in integer nanoseconds.
///
/// ```
/// use tonav_core::TimeDelta;
/// let dt = TimeDelta::from_secs_f64(1.0 / 220.0).unwrap();
/// assert_eq!(dt.as_nanos(), 4_545_455);
/// assert!((dt.as_secs_f64() - 1.0 / 220.0).abs() < 1e-9);
/// assert!(TimeDelta::from_millis(-3).is_negative());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct TimeDelta {
    nanos: i64,
}

impl TimeDelta {
    /// No time.
    pub const ZERO: Self = Self { nanos: 0 };
    /// The longest representable span (about 292 years).
    pub const MAX: Self = Self { nanos: i64::MAX };
    /// The most negative representable span.
    pub const MIN: Self = Self { nanos: i64::MIN };

    /// A span of `nanos` nanoseconds.
    #[must_use]
    pub const fn from_nanos(nanos: i64) -> Self {
        Self { nanos }
    }

    /// A span of `micros` microseconds (saturating at [`TimeDelta::MIN`] / [`TimeDelta::MAX`],
    /// which lie ±292 years away).
    #[must_use]
    pub const fn from_micros(micros: i64) -> Self {
        Self {
            nanos: micros.saturating_mul(1_000),
        }
    }

    /// A span of `millis` milliseconds (saturating at [`TimeDelta::MIN`] / [`TimeDelta::MAX`]).
    #[must_use]
    pub const fn from_millis(millis: i64) -> Self {
        Self {
            nanos: millis.saturating_mul(1_000_000),
        }
    }

    /// A span of `secs` seconds, rounded to the nearest nanosecond.
    ///
    /// # Errors
    /// [`CoreError::InvalidTime`] if `secs` is not finite or outside ±292 years.
    pub fn from_secs_f64(secs: f64) -> Result<Self, CoreError> {
        let nanos = libm::round(secs * NANOS_PER_SEC);
        // i64::MAX as f64 is 2^63 (rounded up), so `<` keeps only representable values.
        if !nanos.is_finite() || nanos >= i64::MAX as f64 || nanos < i64::MIN as f64 {
            return Err(CoreError::InvalidTime { secs });
        }
        Ok(Self {
            nanos: nanos as i64,
        })
    }

    /// The span in nanoseconds.
    #[must_use]
    pub const fn as_nanos(self) -> i64 {
        self.nanos
    }

    /// The span in seconds.
    #[must_use]
    pub fn as_secs_f64(self) -> f64 {
        self.nanos as f64 / NANOS_PER_SEC
    }

    /// `true` if the span is strictly positive.
    #[must_use]
    pub const fn is_positive(self) -> bool {
        self.nanos > 0
    }

    /// `true` if the span is strictly negative.
    #[must_use]
    pub const fn is_negative(self) -> bool {
        self.nanos < 0
    }

    /// `self + other`, or `None` on overflow.
    #[must_use]
    pub const fn checked_add(self, other: TimeDelta) -> Option<Self> {
        match self.nanos.checked_add(other.nanos) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// `self - other`, or `None` on overflow.
    #[must_use]
    pub const fn checked_sub(self, other: TimeDelta) -> Option<Self> {
        match self.nanos.checked_sub(other.nanos) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// `-self`, or `None` for [`TimeDelta::MIN`].
    #[must_use]
    pub const fn checked_neg(self) -> Option<Self> {
        match self.nanos.checked_neg() {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// `self * factor`, or `None` on overflow.
    #[must_use]
    pub const fn checked_mul(self, factor: i64) -> Option<Self> {
        match self.nanos.checked_mul(factor) {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }

    /// The absolute span, or `None` for [`TimeDelta::MIN`].
    #[must_use]
    pub const fn checked_abs(self) -> Option<Self> {
        match self.nanos.checked_abs() {
            Some(nanos) => Some(Self { nanos }),
            None => None,
        }
    }
}

impl core::fmt::Display for TimeDelta {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let sign = if self.nanos < 0 { "-" } else { "" };
        let abs = self.nanos.unsigned_abs();
        write!(
            f,
            "{sign}{}.{:09} s",
            abs / 1_000_000_000,
            abs % 1_000_000_000
        )
    }
}

/// Serde for a [`TimeDelta`] written as seconds (`f64`), for human-edited files:
/// `#[serde(with = "tonav_core::serde_seconds")]` on a `TimeDelta` field. Reading rounds
/// to the nearest nanosecond and refuses a non-finite or unrepresentable value.
///
/// ```
/// # #[derive(serde::Serialize, serde::Deserialize)]
/// # struct Settings {
/// #     #[serde(with = "tonav_core::serde_seconds")]
/// #     timeout_s: tonav_core::TimeDelta,
/// # }
/// let s: Settings = serde_json::from_str(r#"{"timeout_s": 0.25}"#).unwrap();
/// assert_eq!(s.timeout_s.as_nanos(), 250_000_000);
/// assert_eq!(serde_json::to_string(&s).unwrap(), r#"{"timeout_s":0.25}"#);
/// assert!(serde_json::from_str::<Settings>(r#"{"timeout_s": 1e300}"#).is_err());
/// ```
#[cfg(feature = "serde")]
pub mod serde_seconds {
    use super::TimeDelta;

    /// Writes `delta` as seconds.
    ///
    /// # Errors
    /// The serializer's.
    pub fn serialize<S: serde::Serializer>(delta: &TimeDelta, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(delta.as_secs_f64())
    }

    /// Reads seconds into a [`TimeDelta`].
    ///
    /// # Errors
    /// The deserializer's, or a custom error for a value [`TimeDelta::from_secs_f64`]
    /// refuses.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<TimeDelta, D::Error> {
        let secs = <f64 as serde::Deserialize>::deserialize(d)?;
        TimeDelta::from_secs_f64(secs).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secs_round_trip_and_rejects() {
        assert_eq!(
            Timestamp::from_secs_f64(1.5).unwrap().as_nanos(),
            1_500_000_000
        );
        assert!(Timestamp::from_secs_f64(-1e-9).is_err());
        assert!(Timestamp::from_secs_f64(f64::NAN).is_err());
        assert!(Timestamp::from_secs_f64(1e20).is_err());
        assert!(TimeDelta::from_secs_f64(f64::INFINITY).is_err());
        assert_eq!(
            TimeDelta::from_secs_f64(-0.25).unwrap().as_nanos(),
            -250_000_000
        );
    }

    #[test]
    fn checked_sub_of_min_delta() {
        let t = Timestamp::from_nanos(5);
        assert_eq!(
            t.checked_sub(TimeDelta::MIN).map(Timestamp::as_nanos),
            Some(5 + (1u64 << 63))
        );
        assert_eq!(Timestamp::MAX.checked_sub(TimeDelta::MIN), None);
    }
}
