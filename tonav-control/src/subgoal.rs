//! Execution of navigation sub-goals ([`NavStep`]s from PP-CoT) against odometry.
//!
//! One step at a time: [`SubgoalExecutor::start`] it with the current odometry pose, then
//! call [`SubgoalExecutor::update`] at control rate with each new pose until it returns
//! [`SubgoalStatus::Done`] (or [`SubgoalStatus::HandOver`] for
//! [`NavStep::Approach`], which belongs to the [`AamController`](crate::AamController)).
//! A step that cannot complete returns a typed failure — [`ControlError::StepTimeout`]
//! or [`ControlError::StepBlocked`] — and is cleared; it never spins forever. The caller
//! must then command zero.
//!
//! Odometry is `world_from_base` as a [`Pose3`]; only its planar part (x, y, yaw) is used.

use tonav_core::{BaseTwist, NavStep, Pose3, TimeDelta, Timestamp, planar_pose, wrap_angle};

use crate::ControlError;
use crate::aam::rate_limit;

/// Configuration of the [`SubgoalExecutor`], validated by [`SubgoalConfig::validate`].
///
/// Serialized (feature `serde`, e.g. the mission's `[subgoal]` section) every field is
/// optional (missing: its default), unknown keys are refused, and the durations are
/// seconds under an `_s` name: `timeout_slack_s`, `blocked_window_s`, `stop_timeout_s`,
/// `max_step_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SubgoalConfig {
    /// Largest forward or backward speed, m/s. Default 0.4.
    pub max_speed_m_s: f64,
    /// Largest yaw rate, rad/s. Default 0.6.
    pub max_yaw_rate_rad_s: f64,
    /// Largest forward acceleration, m/s². Default 0.5.
    pub max_accel_m_s2: f64,
    /// Largest yaw acceleration, rad/s². Default 1.5.
    pub max_yaw_accel_rad_s2: f64,
    /// Forward speed per metre remaining, 1/s. Default 1.0.
    pub distance_gain_1_s: f64,
    /// Yaw rate per radian remaining (turns) or of heading error (forward), 1/s. Default 1.5.
    pub yaw_gain_1_s: f64,
    /// `Forward` is done within this distance, m. Default 0.03.
    pub distance_tolerance_m: f64,
    /// `Turn` / `TurnToward` are done within this angle, rad. Default 0.03 (1.7°).
    pub angle_tolerance_rad: f64,
    /// Longest `Forward`, m. Default 20.
    pub max_forward_m: f64,
    /// Longest reverse (`Forward` with negative metres), m. Default 0.5: the base has no
    /// rear sensing (the safety filter sees only the forward camera), so reversing is
    /// short and slow; a longer reverse is refused when the step starts.
    pub max_reverse_m: f64,
    /// Largest reverse speed, m/s. Default 0.1 (the approach controller's).
    pub max_reverse_speed_m_s: f64,
    /// Longest turn, rad. Default 2π.
    pub max_turn_rad: f64,
    /// Time limit = `timeout_factor` × the nominal duration (trapezoidal profile at the
    /// limits) + `timeout_slack`. Default 2.0.
    pub timeout_factor: f64,
    /// See `timeout_factor`. Default 3 s.
    #[cfg_attr(
        feature = "serde",
        serde(rename = "timeout_slack_s", with = "tonav_core::serde_seconds")
    )]
    pub timeout_slack: TimeDelta,
    /// The window over which progress is checked. Default 2 s.
    #[cfg_attr(
        feature = "serde",
        serde(rename = "blocked_window_s", with = "tonav_core::serde_seconds")
    )]
    pub blocked_window: TimeDelta,
    /// Least forward progress per window, m. Default 0.02.
    pub blocked_min_progress_m: f64,
    /// Least turning progress per window, rad. Default 0.02.
    pub blocked_min_progress_rad: f64,
    /// `Stop` is done once the odometry speed is below this, m/s (and the yaw rate below
    /// this in rad/s). Default 0.02.
    pub stop_speed: f64,
    /// `Stop` fails after this long without settling. Default 2 s.
    #[cfg_attr(
        feature = "serde",
        serde(rename = "stop_timeout_s", with = "tonav_core::serde_seconds")
    )]
    pub stop_timeout: TimeDelta,
    /// The longest interval the rate limiter integrates over. Default 0.05 s.
    #[cfg_attr(
        feature = "serde",
        serde(rename = "max_step_s", with = "tonav_core::serde_seconds")
    )]
    pub max_step: TimeDelta,
}

impl Default for SubgoalConfig {
    fn default() -> Self {
        Self {
            max_speed_m_s: 0.4,
            max_yaw_rate_rad_s: 0.6,
            max_accel_m_s2: 0.5,
            max_yaw_accel_rad_s2: 1.5,
            distance_gain_1_s: 1.0,
            yaw_gain_1_s: 1.5,
            distance_tolerance_m: 0.03,
            angle_tolerance_rad: 0.03,
            max_forward_m: 20.0,
            max_reverse_m: 0.5,
            max_reverse_speed_m_s: 0.1,
            max_turn_rad: core::f64::consts::TAU,
            timeout_factor: 2.0,
            timeout_slack: TimeDelta::from_millis(3000),
            blocked_window: TimeDelta::from_millis(2000),
            blocked_min_progress_m: 0.02,
            blocked_min_progress_rad: 0.02,
            stop_speed: 0.02,
            stop_timeout: TimeDelta::from_millis(2000),
            max_step: TimeDelta::from_millis(50),
        }
    }
}

impl SubgoalConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ControlError> {
        for (what, v) in [
            ("max_speed_m_s (m/s)", self.max_speed_m_s),
            ("max_yaw_rate_rad_s (rad/s)", self.max_yaw_rate_rad_s),
            ("max_accel_m_s2 (m/s²)", self.max_accel_m_s2),
            ("max_yaw_accel_rad_s2 (rad/s²)", self.max_yaw_accel_rad_s2),
            ("distance_gain_1_s (1/s)", self.distance_gain_1_s),
            ("yaw_gain_1_s (1/s)", self.yaw_gain_1_s),
            ("distance_tolerance_m (m)", self.distance_tolerance_m),
            ("angle_tolerance_rad (rad)", self.angle_tolerance_rad),
            ("max_forward_m (m)", self.max_forward_m),
            ("max_reverse_m (m)", self.max_reverse_m),
            ("max_reverse_speed_m_s (m/s)", self.max_reverse_speed_m_s),
            ("max_turn_rad (rad)", self.max_turn_rad),
            ("timeout_factor", self.timeout_factor),
            ("blocked_min_progress_m (m)", self.blocked_min_progress_m),
            (
                "blocked_min_progress_rad (rad)",
                self.blocked_min_progress_rad,
            ),
            ("stop_speed", self.stop_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControlError::InvalidConfig {
                    what,
                    value: v,
                    why: "must be finite and > 0",
                });
            }
        }
        for (what, t) in [
            ("blocked_window (s)", self.blocked_window),
            ("stop_timeout (s)", self.stop_timeout),
            ("max_step (s)", self.max_step),
        ] {
            if !t.is_positive() {
                return Err(ControlError::InvalidConfig {
                    what,
                    value: t.as_secs_f64(),
                    why: "must be > 0",
                });
            }
        }
        if self.timeout_slack.is_negative() {
            return Err(ControlError::InvalidConfig {
                what: "timeout_slack (s)",
                value: self.timeout_slack.as_secs_f64(),
                why: "must be >= 0",
            });
        }
        Ok(())
    }
}

/// Per-step overrides of the configured tolerance and time limit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StepOverrides {
    /// Tolerance (m for `Forward`, rad for turns) instead of the configured one.
    pub tolerance: Option<f64>,
    /// Time limit instead of the derived one.
    pub timeout: Option<TimeDelta>,
}

/// What a running step asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SubgoalStatus {
    /// Keep going with this twist.
    Running(BaseTwist),
    /// The step reached its tolerance; command zero and start the next one.
    Done,
    /// An [`NavStep::Approach`]: hand the base to the approach controller.
    HandOver,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    /// Signed distance to cover along the start heading, m.
    Forward {
        target_m: f64,
    },
    /// Signed angle to turn, rad.
    Turn {
        target_rad: f64,
    },
    Stop,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Active {
    step: NavStep,
    kind: Kind,
    started: Timestamp,
    limit: TimeDelta,
    tolerance: f64,
    start_xy: (f64, f64),
    start_yaw: f64,
    /// Accumulated (unwrapped) yaw change since the start, rad.
    turned_rad: f64,
    last_yaw: f64,
    last_xy: (f64, f64),
    last_now: Timestamp,
    /// Progress and time at the start of the current blocked-check window.
    window: (Timestamp, f64),
    last_twist: BaseTwist,
}

impl Active {
    /// A step starting `now` at the planar pose `(x, y, yaw)`, nothing turned or commanded yet.
    fn new(
        step: NavStep,
        kind: Kind,
        now: Timestamp,
        limit: TimeDelta,
        tolerance: f64,
        (x, y, yaw): (f64, f64, f64),
    ) -> Self {
        Self {
            step,
            kind,
            started: now,
            limit,
            tolerance,
            start_xy: (x, y),
            start_yaw: yaw,
            turned_rad: 0.0,
            last_yaw: yaw,
            last_xy: (x, y),
            last_now: now,
            window: (now, 0.0),
            last_twist: BaseTwist::ZERO,
        }
    }
}

/// Executes one [`NavStep`] at a time. Allocation-free; constant time per update.
///
/// ```
/// use nalgebra::Isometry3;
/// use tonav_control::{SubgoalConfig, SubgoalExecutor, SubgoalStatus};
/// use tonav_core::{NavStep, Timestamp, TimeDelta};
///
/// let mut exec = SubgoalExecutor::new(SubgoalConfig::default())?;
/// let mut now = Timestamp::from_nanos(0);
/// let mut odom = Isometry3::identity();
/// exec.start(NavStep::Forward { metres: 0.5 }, now, &odom)?;
/// let dt = TimeDelta::from_millis(10);
/// loop {
///     now = now.checked_add(dt).unwrap();
///     match exec.update(now, &odom)? {
///         SubgoalStatus::Running(t) => odom = odom * Isometry3::translation(t.vx_m_s * 0.01, 0.0, 0.0),
///         SubgoalStatus::Done => break,
///         SubgoalStatus::HandOver => unreachable!(),
///     }
/// }
/// assert!((odom.translation.x - 0.5).abs() < 0.03);
/// # Ok::<(), tonav_control::ControlError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubgoalExecutor {
    config: SubgoalConfig,
    active: Option<Active>,
}

impl SubgoalExecutor {
    /// An idle executor.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for an invalid configuration.
    pub fn new(config: SubgoalConfig) -> Result<Self, ControlError> {
        config.validate()?;
        Ok(Self {
            config,
            active: None,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SubgoalConfig {
        &self.config
    }

    /// The step being executed, if any.
    #[must_use]
    pub fn active(&self) -> Option<NavStep> {
        self.active.map(|a| a.step)
    }

    /// Drops the active step (the caller commands zero).
    pub fn abort(&mut self) {
        self.active = None;
    }

    /// Starts `step` at `now` from the odometry pose `world_from_base`, with the
    /// configured tolerance and time limit. Replaces any active step.
    ///
    /// # Errors
    /// [`ControlError::InvalidStep`] for a non-finite or too long step,
    /// [`ControlError::OdometryNotFinite`] for a non-finite pose.
    pub fn start(
        &mut self,
        step: NavStep,
        now: Timestamp,
        world_from_base: &Pose3,
    ) -> Result<(), ControlError> {
        self.start_with(step, StepOverrides::default(), now, world_from_base)
    }

    /// [`SubgoalExecutor::start`] with per-step overrides.
    ///
    /// # Errors
    /// As [`SubgoalExecutor::start`], plus [`ControlError::InvalidConfig`] for an override
    /// tolerance that is not finite and > 0 or a timeout that is not > 0.
    pub fn start_with(
        &mut self,
        step: NavStep,
        overrides: StepOverrides,
        now: Timestamp,
        world_from_base: &Pose3,
    ) -> Result<(), ControlError> {
        let c = &self.config;
        self.active = None;
        let (x, y, yaw) = finite_pose(world_from_base)?;
        let kind = match step {
            NavStep::Forward { metres } => {
                check_step("Forward metres (m)", metres, c.max_forward_m)?;
                if metres < -c.max_reverse_m {
                    return Err(ControlError::InvalidStep {
                        what: "Forward metres (m)",
                        value: metres,
                        why: "reverses farther than max_reverse_m (no rear sensing)",
                    });
                }
                Kind::Forward { target_m: metres }
            }
            NavStep::Turn { radians } => {
                check_step("Turn radians (rad)", radians, c.max_turn_rad)?;
                Kind::Turn {
                    target_rad: radians,
                }
            }
            NavStep::TurnToward { bearing_rad } => {
                check_step(
                    "TurnToward bearing_rad (rad)",
                    bearing_rad,
                    core::f64::consts::PI,
                )?;
                Kind::Turn {
                    target_rad: bearing_rad,
                }
            }
            NavStep::Stop => Kind::Stop,
            // Approach belongs to the approach controller: the next update hands over.
            NavStep::Approach => {
                self.start_handover(step, now, x, y, yaw);
                return Ok(());
            }
            // A step kind added to tonav-core after this executor was written.
            _ => {
                return Err(ControlError::InvalidStep {
                    what: "step kind",
                    value: f64::NAN,
                    why: "not supported by this executor",
                });
            }
        };
        let tolerance = match (overrides.tolerance, kind) {
            (Some(t), _) if t.is_finite() && t > 0.0 => t,
            (Some(t), _) => {
                return Err(ControlError::InvalidConfig {
                    what: "step tolerance override",
                    value: t,
                    why: "must be finite and > 0",
                });
            }
            (None, Kind::Forward { .. }) => c.distance_tolerance_m,
            (None, _) => c.angle_tolerance_rad,
        };
        let limit = match overrides.timeout {
            Some(t) if t.is_positive() => t,
            Some(t) => {
                return Err(ControlError::InvalidConfig {
                    what: "step timeout override (s)",
                    value: t.as_secs_f64(),
                    why: "must be > 0",
                });
            }
            None => self.derived_limit(kind)?,
        };
        self.active = Some(Active::new(step, kind, now, limit, tolerance, (x, y, yaw)));
        Ok(())
    }

    fn start_handover(&mut self, step: NavStep, now: Timestamp, x: f64, y: f64, yaw: f64) {
        self.active = Some(Active::new(
            step,
            Kind::Stop,
            now,
            TimeDelta::MAX,
            0.0,
            (x, y, yaw),
        ));
    }

    fn derived_limit(&self, kind: Kind) -> Result<TimeDelta, ControlError> {
        let c = &self.config;
        // Trapezoidal profile: distance / v_max + v_max / a_max covers accelerating and
        // braking (exact when the cruise speed is reached, an upper bound otherwise).
        let nominal_s = match kind {
            Kind::Forward { target_m } => {
                let v_max = if target_m < 0.0 {
                    c.max_reverse_speed_m_s
                } else {
                    c.max_speed_m_s
                };
                target_m.abs() / v_max + v_max / c.max_accel_m_s2
            }
            Kind::Turn { target_rad } => {
                target_rad.abs() / c.max_yaw_rate_rad_s
                    + c.max_yaw_rate_rad_s / c.max_yaw_accel_rad_s2
            }
            Kind::Stop => return Ok(c.stop_timeout),
        };
        let secs = c.timeout_factor * nominal_s;
        TimeDelta::from_secs_f64(secs)?
            .checked_add(c.timeout_slack)
            .ok_or(ControlError::InvalidConfig {
                what: "timeout_slack (s)",
                value: c.timeout_slack.as_secs_f64(),
                why: "time limit overflows",
            })
    }

    /// Advances the active step with the odometry pose at `now`.
    ///
    /// # Errors
    /// - [`ControlError::NoActiveStep`] if no step is active.
    /// - [`ControlError::OdometryNotFinite`] for a non-finite pose (the step stays active).
    /// - [`ControlError::TimeNotAdvancing`] if `now` is before the previous update (the
    ///   step stays active).
    /// - [`ControlError::StepTimeout`] / [`ControlError::StepBlocked`]: the step failed
    ///   and is cleared.
    pub fn update(
        &mut self,
        now: Timestamp,
        world_from_base: &Pose3,
    ) -> Result<SubgoalStatus, ControlError> {
        let c = self.config;
        let mut a = self.active.ok_or(ControlError::NoActiveStep)?;
        if matches!(a.step, NavStep::Approach) {
            self.active = None;
            return Ok(SubgoalStatus::HandOver);
        }
        let (x, y, yaw) = finite_pose(world_from_base)?;
        let dt = match now.checked_since(a.last_now) {
            Some(d) if !d.is_negative() => d,
            _ => {
                return Err(ControlError::TimeNotAdvancing {
                    previous: a.last_now,
                    now,
                });
            }
        };
        let dt_s = dt.min(c.max_step).as_secs_f64();
        let raw_dt_s = dt.as_secs_f64();
        a.turned_rad += wrap_angle(yaw - a.last_yaw);
        let speed = if raw_dt_s > 0.0 {
            libm::hypot(x - a.last_xy.0, y - a.last_xy.1) / raw_dt_s
        } else {
            f64::INFINITY
        };
        let yaw_speed = if raw_dt_s > 0.0 {
            wrap_angle(yaw - a.last_yaw).abs() / raw_dt_s
        } else {
            f64::INFINITY
        };
        a.last_yaw = yaw;
        a.last_xy = (x, y);
        a.last_now = now;
        let elapsed = now.checked_since(a.started).unwrap_or(TimeDelta::MAX);

        let (progress, remaining, cmd) = match a.kind {
            Kind::Forward { target_m } => {
                let (dx, dy) = (x - a.start_xy.0, y - a.start_xy.1);
                let along = dx * libm::cos(a.start_yaw) + dy * libm::sin(a.start_yaw);
                let rem = target_m - along;
                let brake = libm::sqrt(2.0 * c.max_accel_m_s2 * rem.abs());
                let v = (c.distance_gain_1_s * rem)
                    .clamp(-brake, brake)
                    .clamp(-c.max_reverse_speed_m_s, c.max_speed_m_s);
                let heading_err = wrap_angle(a.start_yaw - yaw);
                let w = (c.yaw_gain_1_s * heading_err)
                    .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s);
                (along, rem, BaseTwist::new(v, 0.0, w))
            }
            Kind::Turn { target_rad } => {
                let rem = target_rad - a.turned_rad;
                let brake = libm::sqrt(2.0 * c.max_yaw_accel_rad_s2 * rem.abs());
                let w = (c.yaw_gain_1_s * rem)
                    .clamp(-brake, brake)
                    .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s);
                (a.turned_rad, rem, BaseTwist::new(0.0, 0.0, w))
            }
            Kind::Stop => {
                if dt.is_positive() && speed < c.stop_speed && yaw_speed < c.stop_speed {
                    self.active = None;
                    return Ok(SubgoalStatus::Done);
                }
                if elapsed > a.limit {
                    self.active = None;
                    return Err(ControlError::StepTimeout {
                        elapsed,
                        limit: a.limit,
                    });
                }
                a.last_twist = BaseTwist::ZERO;
                self.active = Some(a);
                return Ok(SubgoalStatus::Running(BaseTwist::ZERO));
            }
        };
        if remaining.abs() <= a.tolerance {
            self.active = None;
            return Ok(SubgoalStatus::Done);
        }
        if elapsed > a.limit {
            self.active = None;
            return Err(ControlError::StepTimeout {
                elapsed,
                limit: a.limit,
            });
        }
        let window_len = now.checked_since(a.window.0).unwrap_or(TimeDelta::MAX);
        if window_len >= c.blocked_window {
            let made = (progress - a.window.1).abs();
            let min = match a.kind {
                Kind::Forward { .. } => c.blocked_min_progress_m,
                _ => c.blocked_min_progress_rad,
            };
            if made < min {
                self.active = None;
                return Err(ControlError::StepBlocked {
                    progress: made,
                    window: window_len,
                    remaining,
                });
            }
            a.window = (now, progress);
        }
        let twist = BaseTwist {
            vx_m_s: rate_limit(a.last_twist.vx_m_s, cmd.vx_m_s, c.max_accel_m_s2 * dt_s),
            vy_m_s: 0.0,
            yaw_rate_rad_s: rate_limit(
                a.last_twist.yaw_rate_rad_s,
                cmd.yaw_rate_rad_s,
                c.max_yaw_accel_rad_s2 * dt_s,
            ),
        };
        a.last_twist = twist;
        self.active = Some(a);
        Ok(SubgoalStatus::Running(twist))
    }
}

fn check_step(what: &'static str, value: f64, max: f64) -> Result<(), ControlError> {
    if !value.is_finite() {
        return Err(ControlError::InvalidStep {
            what,
            value,
            why: "must be finite",
        });
    }
    if value.abs() > max {
        return Err(ControlError::InvalidStep {
            what,
            value,
            why: "magnitude exceeds the configured maximum",
        });
    }
    Ok(())
}

fn finite_pose(world_from_base: &Pose3) -> Result<(f64, f64, f64), ControlError> {
    let (x, y, yaw) = planar_pose(world_from_base);
    for (what, value) in [("x (m)", x), ("y (m)", y), ("yaw (rad)", yaw)] {
        if !value.is_finite() {
            return Err(ControlError::OdometryNotFinite { what, value });
        }
    }
    Ok((x, y, yaw))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_steps_are_rejected() {
        let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
        let odom = Pose3::identity();
        let now = Timestamp::ZERO;
        assert!(matches!(
            exec.start(NavStep::Forward { metres: f64::NAN }, now, &odom),
            Err(ControlError::InvalidStep { .. })
        ));
        assert!(matches!(
            exec.start(NavStep::Turn { radians: 100.0 }, now, &odom),
            Err(ControlError::InvalidStep { .. })
        ));
        assert!(exec.active().is_none());
        assert!(matches!(
            exec.update(now, &odom),
            Err(ControlError::NoActiveStep)
        ));
    }

    /// Reversing is blind (no rear sensing): a long reverse is refused at start, a short
    /// one runs at no more than the reverse speed (a plan with `forward -2.0` used to
    /// reverse into the wall at full speed).
    #[test]
    fn reverse_motion_is_short_and_slow() {
        let c = SubgoalConfig::default();
        let mut exec = SubgoalExecutor::new(c).unwrap();
        let odom = Pose3::identity();
        assert!(matches!(
            exec.start(NavStep::Forward { metres: -2.0 }, Timestamp::ZERO, &odom),
            Err(ControlError::InvalidStep { value, .. }) if value == -2.0
        ));
        exec.start(NavStep::Forward { metres: -0.4 }, Timestamp::ZERO, &odom)
            .unwrap();
        let mut fastest: f64 = 0.0;
        for k in 1..300u64 {
            // The odometry stands still: the command stays at its limit.
            let t = Timestamp::from_millis(k * 5).unwrap();
            match exec.update(t, &odom).unwrap() {
                SubgoalStatus::Running(tw) => fastest = fastest.min(tw.vx_m_s),
                other => panic!("{other:?}"),
            }
        }
        assert!(
            fastest < 0.0 && fastest >= -c.max_reverse_speed_m_s,
            "{fastest}"
        );
    }

    #[test]
    fn approach_hands_over() {
        let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
        exec.start(NavStep::Approach, Timestamp::ZERO, &Pose3::identity())
            .unwrap();
        assert_eq!(
            exec.update(Timestamp::from_nanos(1), &Pose3::identity())
                .unwrap(),
            SubgoalStatus::HandOver
        );
        assert!(exec.active().is_none());
    }
}
