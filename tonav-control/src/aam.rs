//! The Adaptive Approach Module's hybrid alignment / stand-off controller and its mode
//! machine.
//!
//! From the filtered target position `p_hat` in the current camera frame:
//! `e_u = (u_hat - W/2) / (W/2)` with `u_hat` the column `p_hat` projects to, and
//! `e_d = Z_hat - d*` with `Z_hat` its depth and `d*` the stand-off distance. `e_u`
//! drives the yaw rate, `e_d` the forward speed. Modes:
//!
//! - [`AamMode::Align`]: yaw only, until `|e_u| < align_exit_eu`.
//! - [`AamMode::Approach`]: forward speed from `e_d` while yaw keeps `e_u` small; back to
//!   `Align` if `|e_u| > align_enter_eu` (a wider band: hysteresis).
//! - [`AamMode::Ready`]: both errors inside the entry tolerances for the dwell time; zero
//!   command (reached within the acceleration limits); left (back to `Approach`) only
//!   when an error leaves the wider exit tolerance.
//! - [`AamMode::SafeStop`]: perception unreliable or a safety constraint violated. Zero
//!   twist, with the reason; left (to `Align`) only when every check passes again, with
//!   the covariance below a stricter recovery bound.
//!
//! The twist is saturated and rate-limited (acceleration limits); the forward speed is
//! further capped by the braking distance `sqrt(2 a_max e_d)`, so the base can always
//! stop before the stand-off distance.
//!
//! With [`AamController::with_alignment`] a third error, the heading to the object's face
//! normal, and the lateral axis join in (see [`NormalAlignment`] and the equations in
//! the alignment module's docs, repeated on [`AamController::step_with_normal`]):
//! `Ready` then also needs the heading and the lateral offset within their tolerances.
//! Without it, every step is the paper's two-error law, bit for bit.

use nalgebra::{Point3, Vector3};
use tonav_core::{BaseTwist, CameraIntrinsics, Pose3, TargetEstimate, TimeDelta, Timestamp};

use crate::ControlError;
use crate::alignment::{
    AlignmentErrors, AlignmentStatus, LateralMotion, NormalAlignment, NormalEstimate, NormalFault,
};

/// Maximum reach of the AgileX Piper, m (defined in `tonav-core` with its other facts).
pub use tonav_core::PIPER_REACH_M;

/// Fraction of the arm's reach at which the target should sit, 0.7: the paper asks that
/// "the end-effector remains within a suitable operating range while avoiding excessive
/// arm extension or potential collision". At full extension the arm is singular (no
/// manipulability along the arm); 0.7 keeps 30% of the reach (19 cm on the Piper) as
/// margin for the manipulation motion itself, such as pulling a drawer towards the base.
pub const REACH_FRACTION: f64 = 0.7;

/// The stand-off distance `d*` (m, measured along the camera's optical axis) that puts
/// the target at `reach_fraction` of the arm's reach, for a camera mounted
/// `camera_ahead_of_shoulder_m` in front of the arm's shoulder (negative: behind it).
///
/// ```
/// use tonav_control::{stand_off_from_reach, PIPER_REACH_M, REACH_FRACTION, DEFAULT_STAND_OFF_M};
/// let d = stand_off_from_reach(PIPER_REACH_M, REACH_FRACTION, 0.0);
/// assert!((d - DEFAULT_STAND_OFF_M).abs() < 1e-3);
/// ```
#[must_use]
pub fn stand_off_from_reach(
    reach_m: f64,
    reach_fraction: f64,
    camera_ahead_of_shoulder_m: f64,
) -> f64 {
    reach_m * reach_fraction - camera_ahead_of_shoulder_m
}

/// Default stand-off distance, m: [`stand_off_from_reach`]`(`[`PIPER_REACH_M`]`,
/// `[`REACH_FRACTION`]`, 0.0)` = 0.4396 m, for a camera level with the arm's shoulder
/// (on the Go2-W the head camera and the arm mount are within a few centimetres along
/// the body axis; measure yours and use [`stand_off_from_reach`]).
pub const DEFAULT_STAND_OFF_M: f64 = PIPER_REACH_M * REACH_FRACTION;

/// Why the controller stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum SafeStopReason {
    /// No target estimate was given.
    NoEstimate,
    /// The estimator has never accepted a measurement.
    NoMeasurement,
    /// The last accepted measurement is older than the timeout (or stamped more than the
    /// estimate timeout in the future).
    MeasurementTimeout,
    /// The estimate itself is older than its timeout (the estimator stopped running) or
    /// stamped in the future.
    EstimateStale,
    /// The trace of the position covariance is above its bound.
    Uncertain,
    /// The estimate holds a NaN or an infinity.
    NonFinite,
    /// The target is not in front of the camera.
    BehindCamera,
    /// The target projects outside the image.
    OutOfImage,
    /// The caller reported a violated safety constraint (for example the safety filter
    /// stopped).
    SafetyViolation,
    /// `now` went backwards between two steps.
    ClockNotMonotonic,
}

impl SafeStopReason {
    /// Every reason, in declaration order.
    pub const ALL: [Self; 10] = [
        Self::NoEstimate,
        Self::NoMeasurement,
        Self::MeasurementTimeout,
        Self::EstimateStale,
        Self::Uncertain,
        Self::NonFinite,
        Self::BehindCamera,
        Self::OutOfImage,
        Self::SafetyViolation,
        Self::ClockNotMonotonic,
    ];

    /// The reason's snake_case name, as reports and logs write it (`"no_estimate"`, …).
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::NoEstimate => "no_estimate",
            Self::NoMeasurement => "no_measurement",
            Self::MeasurementTimeout => "measurement_timeout",
            Self::EstimateStale => "estimate_stale",
            Self::Uncertain => "uncertain",
            Self::NonFinite => "non_finite",
            Self::BehindCamera => "behind_camera",
            Self::OutOfImage => "out_of_image",
            Self::SafetyViolation => "safety_violation",
            Self::ClockNotMonotonic => "clock_not_monotonic",
        }
    }

    /// `true` for reasons about the target estimate (perception), `false` for a safety
    /// violation and the clock.
    #[must_use]
    pub const fn is_perception(self) -> bool {
        !matches!(self, Self::SafetyViolation | Self::ClockNotMonotonic)
    }
}

impl core::fmt::Display for SafeStopReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NoEstimate => "no estimate",
            Self::NoMeasurement => "no measurement",
            Self::MeasurementTimeout => "measurement timeout",
            Self::EstimateStale => "estimate stale",
            Self::Uncertain => "estimate uncertain",
            Self::NonFinite => "estimate not finite",
            Self::BehindCamera => "target behind camera",
            Self::OutOfImage => "target out of image",
            Self::SafetyViolation => "safety constraint violated",
            Self::ClockNotMonotonic => "clock not monotonic",
        })
    }
}

/// Whether a safety constraint outside the controller holds on this step (the argument
/// of [`AamController::step`]; a violation is a [`SafeStopReason::SafetyViolation`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SafetyCheck {
    /// Nothing outside the controller objects.
    #[default]
    Clear,
    /// A constraint is violated: stop.
    Violated,
}

impl SafetyCheck {
    /// [`SafetyCheck::Violated`] if `violated`, else [`SafetyCheck::Clear`].
    #[must_use]
    pub const fn violated_if(violated: bool) -> Self {
        if violated {
            Self::Violated
        } else {
            Self::Clear
        }
    }
}

/// The controller's mode.
///
/// `Align` (yaw only) → `Approach` once `|e_u| < align_exit_eu`; back to `Align` if
/// `|e_u| > align_enter_eu`. `Approach` → `Ready` after both errors stay inside the entry
/// tolerances for `ready_dwell`; `Ready` → `Approach` only past the wider exit
/// tolerances (with the face-normal alignment, also the heading and lateral ones:
/// [`AamController::step_with_normal`]). Any mode → `SafeStop` when perception is
/// unreliable or a safety
/// constraint is violated; `SafeStop` → `Align` once every check passes again.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum AamMode {
    /// Turning in place to centre the target.
    Align,
    /// Driving towards the stand-off distance while keeping the target centred.
    Approach,
    /// Manipulation-ready: both errors (with the face-normal alignment: all four, the
    /// heading and lateral errors from a reliable normal) within tolerance for the dwell
    /// time.
    Ready,
    /// Stopped, with the reason.
    SafeStop(SafeStopReason),
}

/// Configuration of the [`AamController`], validated by [`AamConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AamConfig {
    /// Stand-off distance `d*`, m. Default [`DEFAULT_STAND_OFF_M`].
    pub stand_off_m: f64,
    /// `|e_u|` below which `Align` hands over to `Approach`. Default 0.10.
    pub align_exit_eu: f64,
    /// `|e_u|` above which `Approach` falls back to `Align` (> `align_exit_eu`). Default 0.25.
    pub align_enter_eu: f64,
    /// `|e_u|` below which the `Ready` dwell runs. Default 0.05 (16 px of a 640 px image).
    pub ready_enter_eu: f64,
    /// `|e_u|` above which `Ready` is left (> `ready_enter_eu`). Default 0.10.
    pub ready_exit_eu: f64,
    /// `|e_d|` below which the `Ready` dwell runs, m. Default 0.03.
    pub ready_enter_ed_m: f64,
    /// `|e_d|` above which `Ready` is left (> `ready_enter_ed_m`), m. Default 0.06.
    pub ready_exit_ed_m: f64,
    /// How long both errors must stay inside the entry tolerances. Default 0.5 s.
    pub ready_dwell: TimeDelta,
    /// Yaw rate per unit `e_u`, rad/s. Default 0.8.
    pub yaw_gain_rad_s: f64,
    /// Forward speed per metre of `e_d`, 1/s. Default 0.8.
    pub forward_gain_1_s: f64,
    /// Largest forward speed, m/s. Default 0.3.
    pub max_forward_m_s: f64,
    /// Largest backward speed (to back off when too close), m/s. Default 0.1.
    pub max_reverse_m_s: f64,
    /// Largest yaw rate magnitude, rad/s. Default 0.5.
    pub max_yaw_rate_rad_s: f64,
    /// Largest forward acceleration magnitude, m/s². Default 0.5.
    pub max_forward_accel_m_s2: f64,
    /// Largest yaw acceleration magnitude, rad/s². Default 1.5.
    pub max_yaw_accel_rad_s2: f64,
    /// Longest time since the last accepted measurement's capture. Default 0.5 s
    /// (15 frames at 30 Hz).
    pub measurement_timeout: TimeDelta,
    /// Longest age of the estimate itself. Default 0.1 s (22 ticks at 220 Hz).
    pub estimate_timeout: TimeDelta,
    /// Largest trace of the position covariance, m². Default 0.03 (10 cm standard
    /// deviation per axis).
    pub max_position_variance_m2: f64,
    /// Leaving a safe stop needs the trace below this fraction of the bound. Default 0.5.
    pub recover_variance_fraction: f64,
    /// The longest interval the rate limiter integrates over; longer gaps count as this
    /// (a late tick must not unlock a large jump). Default 0.05 s.
    pub max_step: TimeDelta,
    /// The interval assumed for the first step. Default 1/220 s.
    pub nominal_step: TimeDelta,
}

impl Default for AamConfig {
    fn default() -> Self {
        Self {
            stand_off_m: DEFAULT_STAND_OFF_M,
            align_exit_eu: 0.10,
            align_enter_eu: 0.25,
            ready_enter_eu: 0.05,
            ready_exit_eu: 0.10,
            ready_enter_ed_m: 0.03,
            ready_exit_ed_m: 0.06,
            ready_dwell: TimeDelta::from_millis(500),
            yaw_gain_rad_s: 0.8,
            forward_gain_1_s: 0.8,
            max_forward_m_s: 0.3,
            max_reverse_m_s: 0.1,
            max_yaw_rate_rad_s: 0.5,
            max_forward_accel_m_s2: 0.5,
            max_yaw_accel_rad_s2: 1.5,
            measurement_timeout: TimeDelta::from_millis(500),
            estimate_timeout: TimeDelta::from_millis(100),
            max_position_variance_m2: 0.03,
            recover_variance_fraction: 0.5,
            max_step: TimeDelta::from_millis(50),
            nominal_step: TimeDelta::from_nanos(4_545_455),
        }
    }
}

fn positive(what: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidConfig {
            what,
            value,
            why: "must be finite and > 0",
        })
    }
}

fn positive_time(what: &'static str, value: TimeDelta) -> Result<(), ControlError> {
    if value.is_positive() {
        Ok(())
    } else {
        Err(ControlError::InvalidConfig {
            what,
            value: value.as_secs_f64(),
            why: "must be > 0",
        })
    }
}

fn band(what: &'static str, enter: f64, exit: f64) -> Result<(), ControlError> {
    positive(what, enter)?;
    if exit.is_finite() && exit > enter {
        Ok(())
    } else {
        Err(ControlError::InvalidConfig {
            what,
            value: exit,
            why: "exit threshold must be finite and above the entry threshold (hysteresis)",
        })
    }
}

impl AamConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("stand_off_m (m)", self.stand_off_m)?;
        band(
            "align_exit_eu / align_enter_eu",
            self.align_exit_eu,
            self.align_enter_eu,
        )?;
        band(
            "ready_enter_eu / ready_exit_eu",
            self.ready_enter_eu,
            self.ready_exit_eu,
        )?;
        band(
            "ready_enter_ed_m / ready_exit_ed_m (m)",
            self.ready_enter_ed_m,
            self.ready_exit_ed_m,
        )?;
        if self.ready_enter_eu >= self.align_exit_eu {
            return Err(ControlError::InvalidConfig {
                what: "ready_enter_eu",
                value: self.ready_enter_eu,
                why: "must be below align_exit_eu",
            });
        }
        for (what, v) in [
            ("yaw_gain_rad_s (rad/s)", self.yaw_gain_rad_s),
            ("forward_gain_1_s (1/s)", self.forward_gain_1_s),
            ("max_forward_m_s (m/s)", self.max_forward_m_s),
            ("max_reverse_m_s (m/s)", self.max_reverse_m_s),
            ("max_yaw_rate_rad_s (rad/s)", self.max_yaw_rate_rad_s),
            ("max_forward_accel_m_s2 (m/s²)", self.max_forward_accel_m_s2),
            ("max_yaw_accel_rad_s2 (rad/s²)", self.max_yaw_accel_rad_s2),
            (
                "max_position_variance_m2 (m²)",
                self.max_position_variance_m2,
            ),
        ] {
            positive(what, v)?;
        }
        let f = self.recover_variance_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(ControlError::InvalidConfig {
                what: "recover_variance_fraction",
                value: f,
                why: "must be in (0, 1]",
            });
        }
        positive_time("ready_dwell (s)", self.ready_dwell)?;
        positive_time("measurement_timeout (s)", self.measurement_timeout)?;
        positive_time("estimate_timeout (s)", self.estimate_timeout)?;
        positive_time("max_step (s)", self.max_step)?;
        positive_time("nominal_step (s)", self.nominal_step)?;
        Ok(())
    }
}

/// The control errors of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AamErrors {
    /// Normalised horizontal error `(u_hat - W/2) / (W/2)`; positive: target right of centre.
    pub e_u: f64,
    /// Stand-off error `Z_hat - d*`, m; positive: too far.
    pub e_d_m: f64,
}

/// The controller's output for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AamOutput {
    /// The base command: exactly zero in `SafeStop`; in `Ready` the command is zero and
    /// the twist ramps to it within the acceleration limits. `vy` is always 0 unless the
    /// face-normal alignment is active ([`AamController::with_alignment`]); it is then
    /// commanded only from a reliable normal and ramps to zero without one.
    pub twist: BaseTwist,
    /// The mode after this step.
    pub mode: AamMode,
    /// The errors, when the estimate was usable.
    pub errors: Option<AamErrors>,
    /// What the face-normal alignment did on this step; [`AlignmentStatus::Off`] without
    /// one (and in records written before it existed).
    #[cfg_attr(feature = "serde", serde(default))]
    pub alignment: AlignmentStatus,
}

/// The hybrid approach controller. Allocation-free; constant time per step.
///
/// ```
/// use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Matrix3};
/// use tonav_control::{AamConfig, AamController, AamMode, SafetyCheck};
/// use tonav_core::{CameraIntrinsics, TargetEstimate, Timestamp};
///
/// // Camera at the base origin looking forward: camera z = base x, camera x = base -y.
/// let rot = UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
/// let base_from_camera = Isometry3::from_parts(Translation3::identity(), rot);
/// let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
/// let mut aam = AamController::new(AamConfig::default(), k, base_from_camera)?;
/// let now = Timestamp::from_nanos(1_000_000_000);
/// let estimate = TargetEstimate {
///     stamp: now,
///     position_m: Point3::new(0.3, 0.0, 1.5), // right of centre, 1.5 m away
///     velocity_m_s: Vector3::zeros(),
///     covariance: Matrix6::identity() * 1e-4,
///     last_measurement: Some(now),
/// };
/// let out = aam.step(now, Some(&estimate), SafetyCheck::Clear);
/// assert_eq!(out.mode, AamMode::Align);
/// assert!(out.twist.yaw_rate_rad_s < 0.0); // turn right, towards the target
/// assert_eq!(out.twist.vx_m_s, 0.0);
/// // Without a fresh measurement the base stops:
/// let later = Timestamp::from_nanos(2_000_000_000);
/// let stale = TargetEstimate { stamp: later, ..estimate };
/// assert!(matches!(aam.step(later, Some(&stale), SafetyCheck::Clear).mode, AamMode::SafeStop(_)));
/// # Ok::<(), tonav_control::ControlError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AamController {
    config: AamConfig,
    intrinsics: CameraIntrinsics,
    /// Yaw rate sign per unit `e_u`: `-(camera x axis . base y axis)`.
    yaw_sign: f64,
    base_from_camera: Pose3,
    alignment: Option<NormalAlignment>,
    mode: AamMode,
    last_now: Option<Timestamp>,
    last_twist: BaseTwist,
    dwell_since: Option<Timestamp>,
}

impl AamController {
    /// A controller in `Align` mode.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for an invalid configuration, or for an extrinsic
    /// whose optical axis does not look forward (within 60° of the base's x axis) or whose
    /// image rows are not level enough (camera x axis within 60° of the base's y axis) for
    /// `e_u` to be a yaw error.
    pub fn new(
        config: AamConfig,
        intrinsics: CameraIntrinsics,
        base_from_camera: Pose3,
    ) -> Result<Self, ControlError> {
        config.validate()?;
        let forward = (base_from_camera.rotation * Vector3::z()).x;
        if !forward.is_finite() || forward < 0.5 {
            return Err(ControlError::InvalidConfig {
                what: "base_from_camera optical axis . base x",
                value: forward,
                why: "the camera must look forward (within 60° of the base x axis)",
            });
        }
        let lateral = (base_from_camera.rotation * Vector3::x()).y;
        if !lateral.is_finite() || lateral.abs() < 0.5 {
            return Err(ControlError::InvalidConfig {
                what: "base_from_camera image x axis . base y",
                value: lateral,
                why: "image rows must be within 60° of the base's horizontal plane",
            });
        }
        Ok(Self {
            config,
            intrinsics,
            // A target right of centre (e_u > 0) lies along the camera's +x, i.e. along
            // base y times `lateral`; yawing towards it turns by sign(lateral).
            yaw_sign: if lateral > 0.0 { 1.0 } else { -1.0 },
            base_from_camera,
            alignment: None,
            mode: AamMode::Align,
            last_now: None,
            last_twist: BaseTwist::ZERO,
            dwell_since: None,
        })
    }

    /// A controller in `Align` mode that also aligns the base with the object's face
    /// normal and regulates the lateral axis (see [`AamController::step_with_normal`]).
    /// With [`LateralMotion::Unavailable`] it runs the paper's two-error law, explicitly
    /// ([`AlignmentStatus::NoLateralAxis`] on every step).
    ///
    /// # Errors
    /// As [`AamController::new`]; [`ControlError::InvalidConfig`] for an invalid
    /// alignment, or a `view_limit_eu` outside `(ready_enter_eu, align_enter_eu]` (the
    /// heading term must fade out before the target leaves the `Approach` band, and still
    /// act where `Ready` is decided).
    ///
    /// ```
    /// use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};
    /// use tonav_control::{AamConfig, AamController, NormalAlignment};
    /// use tonav_core::CameraIntrinsics;
    /// let rot = UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    /// let base_from_camera = Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot);
    /// let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
    /// let aam = AamController::with_alignment(AamConfig::default(), NormalAlignment::default(), k, base_from_camera)?;
    /// assert!(aam.alignment().is_some());
    /// let too_wide = NormalAlignment { view_limit_eu: 0.3, ..NormalAlignment::default() };
    /// assert!(AamController::with_alignment(AamConfig::default(), too_wide, k, base_from_camera).is_err());
    /// # Ok::<(), tonav_control::ControlError>(())
    /// ```
    pub fn with_alignment(
        config: AamConfig,
        alignment: NormalAlignment,
        intrinsics: CameraIntrinsics,
        base_from_camera: Pose3,
    ) -> Result<Self, ControlError> {
        let mut aam = Self::new(config, intrinsics, base_from_camera)?;
        alignment.validate_for(&config)?;
        aam.alignment = Some(alignment);
        Ok(aam)
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &AamConfig {
        &self.config
    }

    /// The face-normal alignment, if configured.
    ///
    /// ```
    /// use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};
    /// use tonav_control::{AamConfig, AamController};
    /// use tonav_core::CameraIntrinsics;
    /// let rot = UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    /// let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
    /// let aam = AamController::new(AamConfig::default(), k, Isometry3::from_parts(Translation3::identity(), rot))?;
    /// assert!(aam.alignment().is_none()); // the paper's two-error controller
    /// # Ok::<(), tonav_control::ControlError>(())
    /// ```
    #[must_use]
    pub fn alignment(&self) -> Option<&NormalAlignment> {
        self.alignment.as_ref()
    }

    /// The alignment errors for a camera-frame target position and face normal, or why
    /// the normal cannot be used ([`AlignmentErrors::compute`] in the base frame, through
    /// the controller's camera mount). Uses the configured alignment's limits and
    /// desired offset, or the defaults without one.
    ///
    /// # Errors
    /// The [`NormalFault`] for a normal that is not finite, too tilted or not facing the
    /// robot.
    ///
    /// ```
    /// use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
    /// use tonav_control::{AamConfig, AamController, NormalAlignment};
    /// use tonav_core::CameraIntrinsics;
    /// let rot = UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    /// let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
    /// let aam = AamController::with_alignment(AamConfig::default(), NormalAlignment::default(), k,
    ///     Isometry3::from_parts(Translation3::identity(), rot))?;
    /// // Target 1 m ahead, its face seen head-on, the camera 10 cm right of the normal line
    /// // (the target appears 10 cm left of the optical axis, camera x = -10 cm).
    /// let e = aam.alignment_errors_for(&Point3::new(-0.1, 0.0, 1.0), &Unit::new_unchecked(-Vector3::z())).unwrap();
    /// assert!(e.heading_rad.abs() < 1e-12 && (e.lateral_m + 0.1).abs() < 1e-12);
    /// # Ok::<(), tonav_control::ControlError>(())
    /// ```
    pub fn alignment_errors_for(
        &self,
        position_camera: &Point3<f64>,
        normal_camera: &nalgebra::Unit<Vector3<f64>>,
    ) -> Result<AlignmentErrors, NormalFault> {
        let a = self.alignment.unwrap_or_default();
        let p = self.base_from_camera * position_camera;
        let n = self.base_from_camera.rotation * *normal_camera;
        AlignmentErrors::compute(&self.base_from_camera, &p, &n, &a)
    }

    /// The current mode.
    #[must_use]
    pub fn mode(&self) -> AamMode {
        self.mode
    }

    /// The last commanded twist.
    #[must_use]
    pub fn last_twist(&self) -> BaseTwist {
        self.last_twist
    }

    /// Back to `Align`, standing still (for a new approach).
    pub fn reset(&mut self) {
        self.mode = AamMode::Align;
        self.last_now = None;
        self.last_twist = BaseTwist::ZERO;
        self.dwell_since = None;
    }

    /// The errors for a camera-frame position, or the reason it cannot be used.
    ///
    /// # Errors
    /// The [`SafeStopReason`] for a target that is not finite, behind the camera or off
    /// the image.
    pub fn errors_for(
        &self,
        position: &nalgebra::Point3<f64>,
    ) -> Result<AamErrors, SafeStopReason> {
        if !(position.x.is_finite() && position.y.is_finite() && position.z.is_finite()) {
            return Err(SafeStopReason::NonFinite);
        }
        if position.z <= 0.0 {
            return Err(SafeStopReason::BehindCamera);
        }
        let uv = self
            .intrinsics
            .project(position)
            .ok_or(SafeStopReason::BehindCamera)?;
        if !self.intrinsics.contains(&uv) {
            return Err(SafeStopReason::OutOfImage);
        }
        let half_w = f64::from(self.intrinsics.width()) / 2.0;
        Ok(AamErrors {
            e_u: (uv.x - half_w) / half_w,
            e_d_m: position.z - self.config.stand_off_m,
        })
    }

    fn perception_check(
        &self,
        now: Timestamp,
        estimate: Option<&TargetEstimate>,
    ) -> Result<AamErrors, SafeStopReason> {
        let c = &self.config;
        let est = estimate.ok_or(SafeStopReason::NoEstimate)?;
        let trace = est.position_variance_trace();
        if !trace.is_finite() || !est.velocity_m_s.iter().all(|v| v.is_finite()) {
            return Err(SafeStopReason::NonFinite);
        }
        match now.checked_since(est.stamp) {
            Some(age) if !age.is_negative() && age <= c.estimate_timeout => {}
            _ => return Err(SafeStopReason::EstimateStale),
        }
        let last = est.last_measurement.ok_or(SafeStopReason::NoMeasurement)?;
        // A capture stamp slightly after `now` (clock skew between camera and control
        // loop) is tolerated up to the estimate timeout; anything else out of range stops.
        let future_limit = c.estimate_timeout.checked_neg().unwrap_or(TimeDelta::MIN);
        match now.checked_since(last) {
            Some(age) if age <= c.measurement_timeout && age >= future_limit => {}
            _ => return Err(SafeStopReason::MeasurementTimeout),
        }
        let bound = if matches!(self.mode, AamMode::SafeStop(_)) {
            c.max_position_variance_m2 * c.recover_variance_fraction
        } else {
            c.max_position_variance_m2
        };
        if trace > bound {
            return Err(SafeStopReason::Uncertain);
        }
        self.errors_for(&est.position_m)
    }

    /// One control step at `now` with the filtered target (if any) and whether a safety
    /// constraint outside the controller is violated ([`SafetyCheck::Violated`], for
    /// example: the safety filter stopped on the previous tick, or a bumper or the base's
    /// own obstacle sensor fired).
    ///
    /// Never fails: every input problem becomes [`AamMode::SafeStop`] with its reason.
    /// With the face-normal alignment configured this is
    /// [`AamController::step_with_normal`] without a normal (the two-error law, zero
    /// lateral command, `Ready` not entered).
    pub fn step(
        &mut self,
        now: Timestamp,
        estimate: Option<&TargetEstimate>,
        safety: SafetyCheck,
    ) -> AamOutput {
        self.step_with_normal(now, estimate, None, safety)
    }

    /// One control step with the object's face normal (if any): [`AamController::step`]
    /// plus, with [`AamController::with_alignment`], the heading and lateral axes.
    /// Without a configured alignment the normal is ignored and the output is exactly
    /// that of [`AamController::step`].
    ///
    /// In `Approach`, with `e_psi` the heading error, `e_l` the lateral error (see
    /// [`AlignmentErrors`]), `r` the camera's position in the base frame and `sigma` the
    /// yaw sign of the mount:
    ///
    /// - `w = sat(sigma k_u e_u + clamp(1 - |e_u| / e_view, 0, 1) k_psi e_psi)`: the
    ///   heading term fades out as the target nears the edge of the view band;
    /// - `v_x` from `e_d` as without alignment (gain, braking cap `sqrt(2 a_x |e_d|)`);
    /// - `v_y = (u + sin(e_psi) (v_x - w r_y)) / cos(e_psi) - w r_x`, with
    ///   `u = clamp(-k_l e_l, ±sqrt(2 a_y |e_l|))`: the camera crosses the normal line at
    ///   exactly `de_l/dt = u` whatever the yaw rate and forward speed of the step;
    ///
    /// then each axis saturated and rate limited. `Align` turns in place on `e_u` (zero
    /// lateral command); `Ready` needs `|e_psi|` and `|e_l|` inside their entry
    /// tolerances as well, from a reliable normal, and is left past an exit tolerance of
    /// any error (measured from a reliable normal; while none is given, `Ready` holds).
    /// An unusable normal ([`AlignmentStatus::Fallback`]) gives the two-error law with a
    /// zero lateral command: `vy` only ramps down.
    ///
    /// ```
    /// use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};
    /// use tonav_control::{AamConfig, AamController, AamMode, AlignmentStatus, NormalAlignment, NormalEstimate, SafetyCheck};
    /// use tonav_core::{CameraIntrinsics, TargetEstimate, Timestamp};
    ///
    /// let rot = UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    /// let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
    /// let mut aam = AamController::with_alignment(AamConfig::default(), NormalAlignment::default(), k,
    ///     Isometry3::from_parts(Translation3::identity(), rot))?;
    /// let mut t = 1_000_000_000u64;
    /// let mut out = None;
    /// for _ in 0..50 {
    ///     t += 4_545_455;
    ///     let now = Timestamp::from_nanos(t);
    ///     // Target centred 1.5 m ahead; its face turned so that the normal (towards the
    ///     // camera) leans to camera -x (base left): the normal line passes 20 cm left
    ///     // of the camera.
    ///     let estimate = TargetEstimate { stamp: now, position_m: Point3::new(0.0, 0.0, 1.5),
    ///         velocity_m_s: Vector3::zeros(), covariance: Matrix6::identity() * 1e-4, last_measurement: Some(now) };
    ///     let n = Unit::new_normalize(Vector3::new(-0.2, 0.0, -1.5));
    ///     out = Some(aam.step_with_normal(now, Some(&estimate), Some(&NormalEstimate::new(n, true)), SafetyCheck::Clear));
    /// }
    /// let out = out.unwrap();
    /// assert_eq!(out.mode, AamMode::Approach);
    /// assert!(matches!(out.alignment, AlignmentStatus::Active(_)));
    /// assert!(out.twist.vy_m_s > 0.0); // right of the line: move left
    /// # Ok::<(), tonav_control::ControlError>(())
    /// ```
    pub fn step_with_normal(
        &mut self,
        now: Timestamp,
        estimate: Option<&TargetEstimate>,
        normal: Option<&NormalEstimate>,
        safety: SafetyCheck,
    ) -> AamOutput {
        let c = self.config;
        let dt = match self.last_now {
            None => Some(c.nominal_step),
            Some(prev) => now.checked_since(prev).filter(|d| !d.is_negative()),
        };
        let Some(dt) = dt else {
            // Keep `last_now`: time must pass the latest stamp seen before moving again.
            return self.stop(
                SafeStopReason::ClockNotMonotonic,
                None,
                AlignmentStatus::Off,
            );
        };
        self.last_now = Some(now);
        let dt_s = dt.min(c.max_step).as_secs_f64();

        let errors = match self.perception_check(now, estimate) {
            Ok(e) => e,
            Err(reason) => return self.stop(reason, None, self.status_without_target()),
        };
        // `perception_check` succeeded, so there is an estimate.
        let alignment = match estimate {
            Some(est) => self.alignment_status(&est.position_m, normal),
            None => self.status_without_target(),
        };
        if safety == SafetyCheck::Violated {
            return self.stop(SafeStopReason::SafetyViolation, Some(errors), alignment);
        }
        let (eu, ed) = (errors.e_u.abs(), errors.e_d_m.abs());
        let active = alignment.errors().copied();
        let gated = self.lateral_alignment().is_some();

        // Mode transitions, with hysteresis.
        let aligned_beyond_exit = match (self.lateral_alignment(), active) {
            (Some(a), Some(e)) => {
                e.heading_rad.abs() > a.ready_exit_heading_rad
                    || e.lateral_m.abs() > a.ready_exit_lateral_m
            }
            _ => false,
        };
        self.mode = match self.mode {
            AamMode::SafeStop(_) => AamMode::Align,
            AamMode::Align if eu < c.align_exit_eu => AamMode::Approach,
            AamMode::Approach if eu > c.align_enter_eu => AamMode::Align,
            AamMode::Ready
                if eu > c.ready_exit_eu || ed > c.ready_exit_ed_m || aligned_beyond_exit =>
            {
                AamMode::Approach
            }
            m => m,
        };
        if self.mode == AamMode::Approach {
            let aligned_inside = match (self.lateral_alignment(), active) {
                (Some(a), Some(e)) => {
                    e.heading_rad.abs() < a.ready_enter_heading_rad
                        && e.lateral_m.abs() < a.ready_enter_lateral_m
                }
                _ => !gated,
            };
            if eu < c.ready_enter_eu && ed < c.ready_enter_ed_m && aligned_inside {
                let since = *self.dwell_since.get_or_insert(now);
                if now.checked_since(since).is_some_and(|d| d >= c.ready_dwell) {
                    self.mode = AamMode::Ready;
                }
            } else {
                self.dwell_since = None;
            }
        }
        if self.mode != AamMode::Approach {
            self.dwell_since = None;
        }

        let steer = match (self.mode, self.lateral_alignment(), active) {
            (AamMode::Approach, Some(a), Some(e)) => Some((a, e)),
            _ => None,
        };
        let yaw_cmd = match steer {
            None => (self.yaw_sign * c.yaw_gain_rad_s * errors.e_u)
                .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s),
            Some((a, e)) => {
                let fade = (1.0 - eu / a.view_limit_eu).clamp(0.0, 1.0);
                (self.yaw_sign * c.yaw_gain_rad_s * errors.e_u
                    + fade * a.heading_gain_1_s * e.heading_rad)
                    .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s)
            }
        };
        let (vx_cmd, yaw_cmd) = match self.mode {
            AamMode::Align => (0.0, yaw_cmd),
            AamMode::Approach => {
                // With the alignment, the distance goal recedes with the lateral error.
                let funnel = steer.map_or(0.0, |(a, e)| {
                    a.funnel_slope * (e.lateral_m.abs() - a.ready_enter_lateral_m).max(0.0)
                });
                let e = errors.e_d_m - funnel;
                // Braking-distance cap: from speed v at deceleration a the base needs
                // v² / 2a to stop, so v <= sqrt(2 a e) never overshoots d*.
                let brake = libm::sqrt(2.0 * c.max_forward_accel_m_s2 * e.abs());
                let v = (c.forward_gain_1_s * e).clamp(-brake, brake);
                (v.clamp(-c.max_reverse_m_s, c.max_forward_m_s), yaw_cmd)
            }
            AamMode::Ready | AamMode::SafeStop(_) => (0.0, 0.0),
        };
        let vx = rate_limit(
            self.last_twist.vx_m_s,
            vx_cmd,
            c.max_forward_accel_m_s2 * dt_s,
        );
        let yaw_rate = rate_limit(
            self.last_twist.yaw_rate_rad_s,
            yaw_cmd,
            c.max_yaw_accel_rad_s2 * dt_s,
        );
        let vy = match self.lateral_alignment() {
            None => 0.0,
            Some(a) => {
                let cmd = match steer {
                    Some((_, e)) => self.lateral_command(&a, &e, vx, yaw_rate),
                    None => 0.0,
                };
                rate_limit(self.last_twist.vy_m_s, cmd, a.max_lateral_accel_m_s2 * dt_s)
            }
        };
        let twist = BaseTwist {
            vx_m_s: vx,
            vy_m_s: vy,
            yaw_rate_rad_s: yaw_rate,
        };
        self.last_twist = twist;
        AamOutput {
            twist,
            mode: self.mode,
            errors: Some(errors),
            alignment,
        }
    }

    /// The alignment when it drives the lateral axis (configured, with a lateral axis).
    fn lateral_alignment(&self) -> Option<NormalAlignment> {
        self.alignment
            .filter(|a| a.lateral_motion == LateralMotion::Available)
    }

    /// The status on a step whose target position is unusable.
    fn status_without_target(&self) -> AlignmentStatus {
        match self.alignment {
            Some(a) if a.lateral_motion == LateralMotion::Unavailable => {
                AlignmentStatus::NoLateralAxis
            }
            _ => AlignmentStatus::Off,
        }
    }

    fn alignment_status(
        &self,
        position_camera: &Point3<f64>,
        normal: Option<&NormalEstimate>,
    ) -> AlignmentStatus {
        let Some(a) = self.alignment else {
            return AlignmentStatus::Off;
        };
        if a.lateral_motion == LateralMotion::Unavailable {
            return AlignmentStatus::NoLateralAxis;
        }
        let Some(n) = normal else {
            return AlignmentStatus::Fallback(NormalFault::Missing);
        };
        if !n.reliable {
            return AlignmentStatus::Fallback(NormalFault::Unreliable);
        }
        let p = self.base_from_camera * n.line_point_camera_m.unwrap_or(*position_camera);
        let n_base = self.base_from_camera.rotation * n.normal_camera;
        match AlignmentErrors::compute(&self.base_from_camera, &p, &n_base, &a) {
            Ok(e) => AlignmentStatus::Active(e),
            Err(fault) => AlignmentStatus::Fallback(fault),
        }
    }

    /// The decoupled lateral speed command (before saturation by the rate limiter,
    /// saturated to the lateral speed limit).
    fn lateral_command(
        &self,
        a: &NormalAlignment,
        e: &AlignmentErrors,
        vx_m_s: f64,
        yaw_rate_rad_s: f64,
    ) -> f64 {
        let brake = libm::sqrt(2.0 * a.max_lateral_accel_m_s2 * e.lateral_m.abs());
        let u = (-a.lateral_gain_1_s * e.lateral_m).clamp(-brake, brake);
        let r = &self.base_from_camera.translation.vector;
        let (s, cos) = (libm::sin(e.heading_rad), libm::cos(e.heading_rad));
        // |e_psi| <= max_heading_error_rad < pi/2, so cos > 0.
        let vy = (u + s * (vx_m_s - yaw_rate_rad_s * r.y)) / cos - yaw_rate_rad_s * r.x;
        if vy.is_finite() {
            vy.clamp(-a.max_lateral_m_s, a.max_lateral_m_s)
        } else {
            0.0
        }
    }

    fn stop(
        &mut self,
        reason: SafeStopReason,
        errors: Option<AamErrors>,
        alignment: AlignmentStatus,
    ) -> AamOutput {
        self.mode = AamMode::SafeStop(reason);
        self.dwell_since = None;
        self.last_twist = BaseTwist::ZERO;
        AamOutput {
            twist: BaseTwist::ZERO,
            mode: self.mode,
            errors,
            alignment,
        }
    }
}

/// `target`, moved at most `max_change` away from `previous`.
pub(crate) fn rate_limit(previous: f64, target: f64, max_change: f64) -> f64 {
    target.clamp(previous - max_change, previous + max_change)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion};

    fn controller() -> AamController {
        let rot = UnitQuaternion::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        AamController::new(
            AamConfig::default(),
            k,
            Isometry3::from_parts(Translation3::identity(), rot),
        )
        .unwrap()
    }

    fn estimate(now: Timestamp, p: Point3<f64>) -> TargetEstimate {
        TargetEstimate {
            stamp: now,
            position_m: p,
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-4,
            last_measurement: Some(now),
        }
    }

    #[test]
    fn stand_off_default_is_documented_value() {
        assert!((DEFAULT_STAND_OFF_M - 0.4396).abs() < 1e-4);
        let dh = 0.28503 + libm::hypot(0.02198, 0.25075) + 0.091;
        assert!((dh - PIPER_REACH_M).abs() < 1e-3);
    }

    #[test]
    fn each_safe_stop_reason() {
        let now = Timestamp::from_nanos(10_000_000_000);
        let mut aam = controller();
        let good = estimate(now, Point3::new(0.0, 0.0, 1.0));
        let cases: [(TargetEstimate, SafeStopReason); 6] = [
            (
                TargetEstimate {
                    last_measurement: None,
                    ..good
                },
                SafeStopReason::NoMeasurement,
            ),
            (
                TargetEstimate {
                    covariance: Matrix6::identity() * 0.02,
                    ..good
                },
                SafeStopReason::Uncertain,
            ),
            (
                estimate(now, Point3::new(0.0, 0.0, -1.0)),
                SafeStopReason::BehindCamera,
            ),
            (
                estimate(now, Point3::new(5.0, 0.0, 1.0)),
                SafeStopReason::OutOfImage,
            ),
            (
                estimate(now, Point3::new(f64::NAN, 0.0, 1.0)),
                SafeStopReason::NonFinite,
            ),
            (
                TargetEstimate {
                    stamp: Timestamp::from_nanos(1),
                    ..good
                },
                SafeStopReason::EstimateStale,
            ),
        ];
        for (k, (est, reason)) in cases.iter().enumerate() {
            let t = Timestamp::from_nanos(now.as_nanos() + k as u64);
            let est = TargetEstimate {
                stamp: if *reason == SafeStopReason::EstimateStale {
                    est.stamp
                } else {
                    t
                },
                ..*est
            };
            let out = aam.step(t, Some(&est), SafetyCheck::Clear);
            assert_eq!(out.mode, AamMode::SafeStop(*reason));
            assert!(out.twist.is_zero());
        }
        assert_eq!(
            aam.step(
                Timestamp::from_nanos(now.as_nanos() + 100),
                None,
                SafetyCheck::Clear
            )
            .mode,
            AamMode::SafeStop(SafeStopReason::NoEstimate)
        );
        let t = Timestamp::from_nanos(now.as_nanos() + 200);
        assert_eq!(
            aam.step(
                t,
                Some(&estimate(t, Point3::new(0.0, 0.0, 1.0))),
                SafetyCheck::Violated
            )
            .mode,
            AamMode::SafeStop(SafeStopReason::SafetyViolation)
        );
        // Recovery goes through Align.
        let t = Timestamp::from_nanos(now.as_nanos() + 300);
        assert_eq!(
            aam.step(
                t,
                Some(&estimate(t, Point3::new(0.5, 0.0, 2.0))),
                SafetyCheck::Clear
            )
            .mode,
            AamMode::Align
        );
        // Time going backwards stops.
        assert_eq!(
            aam.step(
                now,
                Some(&estimate(now, Point3::new(0.0, 0.0, 1.0))),
                SafetyCheck::Clear
            )
            .mode,
            AamMode::SafeStop(SafeStopReason::ClockNotMonotonic)
        );
    }

    #[test]
    fn recovery_needs_the_stricter_covariance_bound() {
        let mut aam = controller();
        let t0 = Timestamp::from_nanos(1_000_000_000);
        let mut est = estimate(t0, Point3::new(0.0, 0.0, 1.0));
        est.covariance = Matrix6::identity() * 0.011; // trace 0.033 > 0.03
        assert_eq!(
            aam.step(t0, Some(&est), SafetyCheck::Clear).mode,
            AamMode::SafeStop(SafeStopReason::Uncertain)
        );
        let t1 = Timestamp::from_nanos(1_010_000_000);
        est.stamp = t1;
        est.covariance = Matrix6::identity() * 0.009; // 0.027 < 0.03 but > 0.015
        assert_eq!(
            aam.step(t1, Some(&est), SafetyCheck::Clear).mode,
            AamMode::SafeStop(SafeStopReason::Uncertain)
        );
        let t2 = Timestamp::from_nanos(1_020_000_000);
        est.stamp = t2;
        est.covariance = Matrix6::identity() * 0.004;
        assert_eq!(
            aam.step(t2, Some(&est), SafetyCheck::Clear).mode,
            AamMode::Align
        );
    }

    fn aligned(camera_x_m: f64) -> AamController {
        let rot = UnitQuaternion::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        AamController::with_alignment(
            AamConfig::default(),
            NormalAlignment::default(),
            k,
            Isometry3::from_parts(Translation3::new(camera_x_m, 0.05, 0.2), rot),
        )
        .unwrap()
    }

    /// The funnel holds the base back while it is far off the normal line (here the line
    /// passes through a point 0.4 m beside the centred target), and the same controller
    /// without it drives on to `d*`.
    #[test]
    fn the_funnel_holds_the_distance_while_the_lateral_error_is_large() {
        let t = |i: u64| Timestamp::from_nanos(1_000_000_000 + i * 4_545_455);
        let p = Point3::new(0.0, 0.0, 0.6);
        let normal = NormalEstimate::new(nalgebra::Unit::new_unchecked(-Vector3::z()), true)
            .through(Point3::new(0.4, 0.0, 0.6));
        let run = |mut aam: AamController| {
            let mut last = None;
            for i in 1..200 {
                last = Some(aam.step_with_normal(
                    t(i),
                    Some(&estimate(t(i), p)),
                    Some(&normal),
                    SafetyCheck::Clear,
                ));
            }
            last.unwrap()
        };
        let with = run(aligned(0.0));
        let AlignmentStatus::Active(e) = with.alignment else {
            panic!("{:?}", with.alignment);
        };
        assert!((e.lateral_m.abs() - 0.4).abs() < 1e-9, "{e:?}");
        // 0.6 m ahead is inside the funnel's d* + (0.4 - 0.02) m: no forward motion.
        assert!(with.twist.vx_m_s <= 0.0, "{:?}", with.twist);
        assert!(with.twist.vy_m_s.abs() > 0.05, "{:?}", with.twist);
        let mut without = aligned(0.0);
        without.alignment = Some(NormalAlignment {
            funnel_slope: 0.0,
            ..NormalAlignment::default()
        });
        assert!(run(without).twist.vx_m_s > 0.05);
    }

    /// The lateral law's decoupling: moving the base by the commanded twist for a short
    /// time changes the lateral error by `u dt`, whatever the heading error, yaw rate and
    /// forward speed (the camera sits ahead of and beside the base origin).
    #[test]
    fn lateral_command_moves_the_camera_across_the_line_at_u() {
        let aam = aligned(0.3);
        let a = NormalAlignment::default();
        for (heading, vx, w, lateral) in [
            (0.3, 0.2, 0.4, 0.25),
            (-0.5, 0.1, -0.3, -0.1),
            (0.0, 0.0, 0.5, 0.05),
            (1.0, 0.3, 0.2, 0.3),
        ] {
            // Face normal (towards the base) at angle `heading` from the base's backward
            // axis; place the target so the camera is `lateral` off the normal line.
            let x_a = Vector3::new(libm::cos(heading), libm::sin(heading), 0.0);
            let y_a = Vector3::new(-x_a.y, x_a.x, 0.0);
            let cam = aam.base_from_camera.translation.vector;
            let p = Point3::new(cam.x, cam.y, 0.25) + x_a * 1.0 - y_a * lateral;
            let n = nalgebra::Unit::new_unchecked(-x_a);
            let e = AlignmentErrors::compute(&aam.base_from_camera, &p, &n, &a).unwrap();
            assert!((e.lateral_m - lateral).abs() < 1e-12);
            assert!((e.heading_rad - heading).abs() < 1e-12);
            let brake = libm::sqrt(2.0 * a.max_lateral_accel_m_s2 * lateral.abs());
            let u = (-a.lateral_gain_1_s * lateral).clamp(-brake, brake);
            let vy = aam.lateral_command(&a, &e, vx, w);
            if vy.abs() >= a.max_lateral_m_s {
                continue; // saturated: the identity does not hold
            }
            // Move the base by the twist over dt (exact for constant twist, to first order).
            let dt = 1e-6;
            let motion = Isometry3::new(
                Vector3::new(vx * dt, vy * dt, 0.0),
                Vector3::new(0.0, 0.0, w * dt),
            );
            // New target and normal in the moved base frame.
            let p_new = motion.inverse() * p;
            let n_new = motion.inverse().rotation * n;
            let e_new =
                AlignmentErrors::compute(&aam.base_from_camera, &p_new, &n_new, &a).unwrap();
            let rate = (e_new.lateral_m - e.lateral_m) / dt;
            assert!((rate - u).abs() < 1e-4, "rate {rate} vs u {u}");
            assert!(((e_new.heading_rad - e.heading_rad) / dt + w).abs() < 1e-4);
        }
    }

    #[test]
    fn fallback_without_a_reliable_normal_and_ready_gating() {
        let mut aam = aligned(0.0);
        let t = |i: u64| Timestamp::from_nanos(1_000_000_000 + i * 4_545_455);
        // Centred target at d*: the two-error Ready would come after the dwell.
        let p = Point3::new(-0.01, 0.0, DEFAULT_STAND_OFF_M);
        let turned = NormalEstimate::new(
            nalgebra::Unit::try_new(Vector3::new(0.2, 0.0, -1.0), 1e-9).unwrap(),
            true,
        );
        let mut last = None;
        for i in 1..300 {
            let out =
                aam.step_with_normal(t(i), Some(&estimate(t(i), p)), None, SafetyCheck::Clear);
            assert_eq!(
                out.alignment,
                AlignmentStatus::Fallback(NormalFault::Missing)
            );
            assert_eq!(out.twist.vy_m_s, 0.0);
            last = Some(out);
        }
        // Without a normal, Ready never comes.
        assert_eq!(last.map(|o| o.mode), Some(AamMode::Approach));
        let stale = NormalEstimate {
            reliable: false,
            ..turned
        };
        let out = aam.step_with_normal(
            t(300),
            Some(&estimate(t(300), p)),
            Some(&stale),
            SafetyCheck::Clear,
        );
        assert_eq!(
            out.alignment,
            AlignmentStatus::Fallback(NormalFault::Unreliable)
        );
        assert_eq!(out.twist.vy_m_s, 0.0);
        // With the turned normal the base moves sideways and turns.
        let out = aam.step_with_normal(
            t(301),
            Some(&estimate(t(301), p)),
            Some(&turned),
            SafetyCheck::Clear,
        );
        assert!(matches!(out.alignment, AlignmentStatus::Active(_)));
        assert!(out.twist.vy_m_s != 0.0);
        // The normal is lost again: the lateral speed only ramps down.
        let vy = out.twist.vy_m_s;
        let out =
            aam.step_with_normal(t(302), Some(&estimate(t(302), p)), None, SafetyCheck::Clear);
        assert!(out.twist.vy_m_s.abs() < vy.abs() && out.twist.vy_m_s * vy >= 0.0);
    }

    #[test]
    fn a_base_without_lateral_axis_runs_the_paper_law() {
        let mut plain = controller();
        let rot = UnitQuaternion::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        let mut no_axis = AamController::with_alignment(
            AamConfig::default(),
            NormalAlignment {
                lateral_motion: LateralMotion::Unavailable,
                ..NormalAlignment::default()
            },
            k,
            Isometry3::from_parts(Translation3::identity(), rot),
        )
        .unwrap();
        let n = NormalEstimate::new(
            nalgebra::Unit::try_new(Vector3::new(0.3, 0.0, -1.0), 1e-9).unwrap(),
            true,
        );
        for i in 1..300u64 {
            let now = Timestamp::from_nanos(1_000_000_000 + i * 4_545_455);
            let est = estimate(now, Point3::new(0.1, 0.0, 1.2));
            let a = plain.step(now, Some(&est), SafetyCheck::Clear);
            let b = no_axis.step_with_normal(now, Some(&est), Some(&n), SafetyCheck::Clear);
            assert_eq!((a.twist, a.mode, a.errors), (b.twist, b.mode, b.errors));
            assert_eq!(b.alignment, AlignmentStatus::NoLateralAxis);
        }
    }

    #[test]
    fn rejects_a_backward_camera_and_bad_bands() {
        let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        assert!(AamController::new(AamConfig::default(), k, Isometry3::identity()).is_err());
        let cfg = AamConfig {
            ready_exit_eu: 0.01,
            ..AamConfig::default()
        };
        assert!(cfg.validate().is_err());
    }
}
