//! Fixed-size joint vectors, joint states and joint limits.

use nalgebra::SVector;

use crate::{CoreError, Timestamp};

/// A vector with one value per joint (rad, rad/s or N·m depending on use).
pub type JointVector<const N: usize> = SVector<f64, N>;

/// The state of `N` joints, all measured at one instant.
///
/// Positions in rad, velocities in rad/s, efforts in N·m (for a prismatic gripper
/// axis: m, m/s and N).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JointState<const N: usize> {
    /// When the state was measured.
    pub stamp: Timestamp,
    /// Joint positions, rad.
    pub position_rad: JointVector<N>,
    /// Joint velocities, rad/s.
    pub velocity_rad_s: JointVector<N>,
    /// Joint efforts (torques), N·m.
    pub effort_nm: JointVector<N>,
}

impl<const N: usize> JointState<N> {
    /// A state at rest: the given positions, zero velocity and effort.
    #[must_use]
    pub fn at_rest(stamp: Timestamp, position_rad: JointVector<N>) -> Self {
        Self {
            stamp,
            position_rad,
            velocity_rad_s: JointVector::zeros(),
            effort_nm: JointVector::zeros(),
        }
    }

    /// `true` if every position, velocity and effort is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        all_finite(&self.position_rad)
            && all_finite(&self.velocity_rad_s)
            && all_finite(&self.effort_nm)
    }
}

pub(crate) fn all_finite<const N: usize>(v: &JointVector<N>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Per-joint position range and velocity / effort magnitudes, validated on construction.
///
/// ```
/// use tonav_core::{JointLimits, JointVector};
/// let limits = JointLimits::<2>::new(
///     JointVector::from([-1.0, 0.0]),
///     JointVector::from([1.0, 3.0]),
///     JointVector::from([3.0, 3.0]),
///     JointVector::from([10.0, 10.0]),
/// )
/// .unwrap();
/// assert_eq!(limits.clamp_position(&JointVector::from([2.0, -1.0])), JointVector::from([1.0, 0.0]));
/// assert!(JointLimits::<1>::new(
///     JointVector::from([1.0]), JointVector::from([0.0]),
///     JointVector::from([1.0]), JointVector::from([1.0])).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct JointLimits<const N: usize> {
    pub(crate) position_min_rad: JointVector<N>,
    pub(crate) position_max_rad: JointVector<N>,
    pub(crate) velocity_max_rad_s: JointVector<N>,
    pub(crate) effort_max_nm: JointVector<N>,
}

impl<const N: usize> JointLimits<N> {
    /// Limits from their parts.
    ///
    /// # Errors
    /// [`CoreError::InvalidJointLimit`] naming the first joint whose position range is not
    /// finite and strictly ordered, or whose velocity or effort limit is not finite and > 0.
    pub fn new(
        position_min_rad: JointVector<N>,
        position_max_rad: JointVector<N>,
        velocity_max_rad_s: JointVector<N>,
        effort_max_nm: JointVector<N>,
    ) -> Result<Self, CoreError> {
        for joint in 0..N {
            let (lo, hi) = (position_min_rad[joint], position_max_rad[joint]);
            if !lo.is_finite() || !hi.is_finite() || lo >= hi {
                let value = if lo.is_finite() { hi } else { lo };
                return Err(CoreError::InvalidJointLimit {
                    joint,
                    what: "position",
                    value,
                });
            }
            for (what, value) in [
                ("velocity", velocity_max_rad_s[joint]),
                ("effort", effort_max_nm[joint]),
            ] {
                if !value.is_finite() || value <= 0.0 {
                    return Err(CoreError::InvalidJointLimit { joint, what, value });
                }
            }
        }
        Ok(Self {
            position_min_rad,
            position_max_rad,
            velocity_max_rad_s,
            effort_max_nm,
        })
    }

    /// Lower position limits, rad.
    #[must_use]
    pub fn position_min_rad(&self) -> &JointVector<N> {
        &self.position_min_rad
    }
    /// Upper position limits, rad.
    #[must_use]
    pub fn position_max_rad(&self) -> &JointVector<N> {
        &self.position_max_rad
    }
    /// Velocity magnitude limits, rad/s.
    #[must_use]
    pub fn velocity_max_rad_s(&self) -> &JointVector<N> {
        &self.velocity_max_rad_s
    }
    /// Effort magnitude limits, N·m.
    #[must_use]
    pub fn effort_max_nm(&self) -> &JointVector<N> {
        &self.effort_max_nm
    }

    /// `true` if every position lies within its closed range.
    #[must_use]
    pub fn contains_position(&self, position_rad: &JointVector<N>) -> bool {
        (0..N).all(|i| {
            position_rad[i] >= self.position_min_rad[i]
                && position_rad[i] <= self.position_max_rad[i]
        })
    }

    /// Positions clamped into their ranges (NaN stays NaN).
    #[must_use]
    pub fn clamp_position(&self, position_rad: &JointVector<N>) -> JointVector<N> {
        JointVector::from_fn(|i, _| {
            position_rad[i].clamp(self.position_min_rad[i], self.position_max_rad[i])
        })
    }

    /// Velocities clamped to `[-max, max]` per joint (NaN stays NaN).
    #[must_use]
    pub fn clamp_velocity(&self, velocity_rad_s: &JointVector<N>) -> JointVector<N> {
        JointVector::from_fn(|i, _| {
            velocity_rad_s[i].clamp(-self.velocity_max_rad_s[i], self.velocity_max_rad_s[i])
        })
    }

    /// Efforts clamped to `[-max, max]` per joint (NaN stays NaN).
    #[must_use]
    pub fn clamp_effort(&self, effort_nm: &JointVector<N>) -> JointVector<N> {
        JointVector::from_fn(|i, _| {
            effort_nm[i].clamp(-self.effort_max_nm[i], self.effort_max_nm[i])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piper_limits_are_valid() {
        let p = JointLimits::piper();
        let rebuilt = JointLimits::new(
            *p.position_min_rad(),
            *p.position_max_rad(),
            *p.velocity_max_rad_s(),
            *p.effort_max_nm(),
        );
        assert_eq!(rebuilt, Ok(p));
    }

    #[test]
    fn rejects_nan_and_zero() {
        let one = JointVector::<1>::from([1.0]);
        let nan = JointVector::<1>::from([f64::NAN]);
        assert!(matches!(
            JointLimits::new(nan, one, one, one),
            Err(CoreError::InvalidJointLimit {
                what: "position",
                ..
            })
        ));
        assert!(matches!(
            JointLimits::new(-one, one, JointVector::zeros(), one),
            Err(CoreError::InvalidJointLimit {
                what: "velocity",
                ..
            })
        ));
        assert!(matches!(
            JointLimits::new(-one, one, one, nan),
            Err(CoreError::InvalidJointLimit { what: "effort", .. })
        ));
    }
}
