//! The demonstrator's joint trajectory: smooth interpolation between waypoints.

use tonav_core::{JointVector, PIPER_ARM_JOINTS};

use super::scenario::{ManipulationConfig, Waypoint};

/// A quintic smoothstep segment's peak speed over its mean speed (`30 s² (1 - s)²` at
/// `s = 1/2`).
const QUINTIC_PEAK_OVER_MEAN: f64 = 1.875;

/// One sample of a joint trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectorySample {
    /// Joint positions, rad.
    pub q_rad: JointVector<PIPER_ARM_JOINTS>,
    /// Joint velocities, rad/s.
    pub qd_rad_s: JointVector<PIPER_ARM_JOINTS>,
    /// Gripper opening, m.
    pub gripper_m: f64,
}

/// A joint trajectory through waypoints, each segment a quintic "smoothstep" (zero
/// velocity and acceleration at every waypoint), held at the last waypoint afterwards.
///
/// ```
/// use tonav_sim::{JointTrajectory, Waypoint};
/// let traj = JointTrajectory::new(vec![
///     Waypoint { t_s: 0.0, q_rad: [0.0; 6], gripper_m: 0.0 },
///     Waypoint { t_s: 1.0, q_rad: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], gripper_m: 0.0 },
/// ]).unwrap();
/// assert!((traj.sample(0.5).q_rad[0] - 0.5).abs() < 1e-12);
/// assert_eq!(traj.sample(2.0).q_rad[0], 1.0);
/// assert_eq!(traj.duration_s(), 1.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct JointTrajectory {
    waypoints: Vec<Waypoint>,
}

impl JointTrajectory {
    /// A trajectory through `waypoints` (strictly increasing times, at least one);
    /// `None` otherwise.
    #[must_use]
    pub fn new(waypoints: Vec<Waypoint>) -> Option<Self> {
        let ordered = waypoints.windows(2).all(|w| w[0].t_s < w[1].t_s);
        (!waypoints.is_empty() && ordered).then_some(Self { waypoints })
    }

    /// The scenario's demonstration (validated scenarios always have one).
    #[must_use]
    pub fn from_manipulation(m: &ManipulationConfig) -> Option<Self> {
        Self::new(m.waypoints.clone())
    }

    /// The factor (>= 1) by which every waypoint time must be stretched so that no
    /// joint's velocity exceeds `fraction` of `velocity_max_rad_s` (rad/s), from sampling
    /// the trajectory every 5 ms; 1 where it already keeps to it.
    #[must_use]
    pub fn slow_down_for(
        &self,
        velocity_max_rad_s: &JointVector<PIPER_ARM_JOINTS>,
        fraction: f64,
    ) -> f64 {
        let n = (self.duration_s() / 0.005).ceil() as usize;
        let mut worst: f64 = 1.0;
        for i in 0..=n {
            let qd = self.sample(i as f64 * 0.005).qd_rad_s;
            for j in 0..PIPER_ARM_JOINTS {
                let limit = velocity_max_rad_s[j] * fraction;
                if limit > 0.0 {
                    worst = worst.max(qd[j].abs() / limit);
                }
            }
        }
        worst
    }

    /// The same path with each segment stretched by just as much as it needs so that no
    /// joint's velocity exceeds `fraction` of `velocity_max_rad_s` (rad/s); segments
    /// already within keep their duration, and so does a pause. Exact: a quintic
    /// segment's peak speed is 1.875 times its mean. Unlike a uniform
    /// [`JointTrajectory::time_scaled`] by [`JointTrajectory::slow_down_for`], one fast
    /// segment does not slow the others, nor lengthen the pauses, whose length a policy
    /// that sees only the present cannot tell.
    ///
    /// ```
    /// use tonav_core::JointVector;
    /// use tonav_sim::{JointTrajectory, Waypoint};
    /// let w = |t_s: f64, q0: f64| Waypoint { t_s, q_rad: [q0, 0.0, 0.0, 0.0, 0.0, 0.0], gripper_m: 0.0 };
    /// // A pause of 1 s, then 1 rad in 0.25 s: 7.5 rad/s at its peak.
    /// let traj = JointTrajectory::new(vec![w(0.0, 0.0), w(1.0, 0.0), w(1.25, 1.0)]).unwrap();
    /// let within = traj.within_velocity(&JointVector::repeat(3.0), 1.0);
    /// assert_eq!(within.waypoints()[1].t_s, 1.0); // the pause is as long as it was
    /// assert!((within.duration_s() - (1.0 + 0.625)).abs() < 1e-12); // 1.875 rad / 3 rad/s
    /// ```
    #[must_use]
    pub fn within_velocity(
        &self,
        velocity_max_rad_s: &JointVector<PIPER_ARM_JOINTS>,
        fraction: f64,
    ) -> Self {
        let mut waypoints = Vec::with_capacity(self.waypoints.len());
        let mut t_s = 0.0;
        for (i, w) in self.waypoints.iter().enumerate() {
            if let Some(before) = i.checked_sub(1).map(|k| &self.waypoints[k]) {
                let span = w.t_s - before.t_s;
                let stretch = (0..PIPER_ARM_JOINTS)
                    .filter_map(|j| {
                        let limit = velocity_max_rad_s[j] * fraction;
                        (limit > 0.0).then(|| {
                            QUINTIC_PEAK_OVER_MEAN * (w.q_rad[j] - before.q_rad[j]).abs() / limit
                        })
                    })
                    .fold(span, f64::max);
                t_s += stretch;
            } else {
                t_s = w.t_s;
            }
            waypoints.push(Waypoint { t_s, ..w.clone() });
        }
        Self { waypoints }
    }

    /// The waypoints the trajectory passes through, at their times.
    #[must_use]
    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// The same path with every waypoint time multiplied by `factor` (> 0): its
    /// velocities divided by `factor`.
    #[must_use]
    pub fn time_scaled(&self, factor: f64) -> Self {
        let factor = if factor.is_finite() && factor > 0.0 {
            factor
        } else {
            1.0
        };
        Self {
            waypoints: self
                .waypoints
                .iter()
                .map(|w| Waypoint {
                    t_s: w.t_s * factor,
                    ..w.clone()
                })
                .collect(),
        }
    }

    /// Time of the last waypoint, s.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.waypoints.last().map_or(0.0, |w| w.t_s)
    }

    /// The sample at `t_s` seconds from the start.
    #[must_use]
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        let hold = |w: &Waypoint| TrajectorySample {
            q_rad: JointVector::from(w.q_rad),
            qd_rad_s: JointVector::zeros(),
            gripper_m: w.gripper_m,
        };
        let (Some(first), Some(last)) = (self.waypoints.first(), self.waypoints.last()) else {
            return TrajectorySample {
                q_rad: JointVector::zeros(),
                qd_rad_s: JointVector::zeros(),
                gripper_m: 0.0,
            };
        };
        if t_s.is_nan() || t_s <= first.t_s {
            return hold(first);
        }
        if t_s >= last.t_s {
            return hold(last);
        }
        let k = self
            .waypoints
            .partition_point(|w| w.t_s <= t_s)
            .saturating_sub(1);
        let (a, b) = (&self.waypoints[k], &self.waypoints[k + 1]);
        let span = b.t_s - a.t_s;
        let s = (t_s - a.t_s) / span;
        let blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let dblend = 30.0 * s * s * (1.0 - s) * (1.0 - s) / span;
        let qa = JointVector::from(a.q_rad);
        let qb = JointVector::from(b.q_rad);
        TrajectorySample {
            q_rad: qa + (qb - qa) * blend,
            qd_rad_s: (qb - qa) * dblend,
            gripper_m: a.gripper_m + (b.gripper_m - a.gripper_m) * blend,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn waypoint(t_s: f64, q0: f64) -> Waypoint {
        Waypoint {
            t_s,
            q_rad: [q0, 0.0, 0.0, 0.0, 0.0, 0.0],
            gripper_m: 0.0,
        }
    }

    #[test]
    fn a_trajectory_over_the_limits_is_stretched_to_keep_to_their_share() {
        // 1 rad in 0.2 s: a quintic blend peaks at 1.875 / 0.2 = 9.375 rad/s.
        let fast = JointTrajectory::new(vec![waypoint(0.0, 0.0), waypoint(0.2, 1.0)]).unwrap();
        let limits = JointVector::repeat(3.0);
        let slow = fast.slow_down_for(&limits, 0.9);
        assert!((slow - 9.375 / 2.7).abs() < 1e-3, "{slow}");
        let stretched = fast.time_scaled(slow);
        assert!((stretched.duration_s() - 0.2 * slow).abs() < 1e-12);
        assert!(stretched.slow_down_for(&limits, 0.9) <= 1.0 + 1e-3);
        // The same path: the end and the midpoint are where they were.
        assert_eq!(stretched.sample(10.0).q_rad[0], 1.0);
        assert!((stretched.sample(0.1 * slow).q_rad[0] - 0.5).abs() < 1e-12);
        // Within the limits already: unchanged.
        let gentle = JointTrajectory::new(vec![waypoint(0.0, 0.0), waypoint(2.0, 1.0)]).unwrap();
        assert_eq!(gentle.slow_down_for(&limits, 0.9), 1.0);
        assert_eq!(gentle.within_velocity(&limits, 0.9), gentle);
    }

    proptest::proptest! {
        /// Per segment: the stretched path keeps to the share, goes through the same
        /// waypoints in the same order, never shortens a segment and leaves one already
        /// within as long as it was.
        #[test]
        fn a_segment_is_stretched_only_as_much_as_it_needs(
            steps in proptest::collection::vec((0.05f64..2.0, -2.0f64..2.0), 1..8),
            fraction in 0.2f64..1.0,
        ) {
            let mut points = vec![waypoint(0.0, 0.0)];
            for (dt, dq) in &steps {
                let last = points.last().unwrap();
                points.push(waypoint(last.t_s + dt, last.q_rad[0] + dq));
            }
            let traj = JointTrajectory::new(points).unwrap();
            let limits = JointVector::repeat(3.0);
            let within = traj.within_velocity(&limits, fraction);
            proptest::prop_assert!(within.slow_down_for(&limits, fraction) <= 1.0 + 1e-6);
            for (k, pair) in traj.waypoints().windows(2).enumerate() {
                let got = &within.waypoints()[k..k + 2];
                proptest::prop_assert_eq!(got[1].q_rad, pair[1].q_rad);
                let (span, stretched) = (pair[1].t_s - pair[0].t_s, got[1].t_s - got[0].t_s);
                proptest::prop_assert!(stretched >= span - 1e-12);
                let needed = 1.875 * (pair[1].q_rad[0] - pair[0].q_rad[0]).abs() / (3.0 * fraction);
                if needed <= span {
                    proptest::prop_assert!((stretched - span).abs() < 1e-9);
                } else {
                    proptest::prop_assert!((stretched - needed).abs() < 1e-9);
                }
            }
        }
    }
}
