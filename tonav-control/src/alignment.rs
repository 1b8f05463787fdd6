//! Face-normal alignment for the AAM controller: a third error (the heading between the
//! base's forward axis and the object's face normal) and the lateral axis (the offset
//! from the normal line through the target), for a base that can move sideways.
//!
//! **Geometry** (planar, in the base frame: x forward, y left, z up). With `p` the target
//! point and `r` the camera's optical centre (where `e_d` is measured), both projected to
//! the ground plane, and `n` the face normal (from the surface towards the robot),
//! projected and normalised: the *approach frame* has `x_a = -n` (the direction the base
//! should face) and `y_a = z × x_a`. Then
//!
//! - heading error `e_psi = atan2(x_a.y, x_a.x)`, the angle from the base's forward axis
//!   to `x_a` (positive: the base must turn left);
//! - lateral error `e_l = (r - p) . y_a - l*`, the signed offset of the camera from the
//!   normal line through `p` (positive: left of it, seen facing the face) minus the
//!   desired offset `l*` ([`NormalAlignment::desired_lateral_offset_m`], 0 by default);
//! - along-normal stand-off `s = (p - r) . x_a` (reported; the forward law keeps using
//!   `e_d`, which equals `s - d*` once the heading is aligned and the camera looks along
//!   the base's x axis).
//!
//! **Control law** (in `Approach`; `Align` turns in place on `e_u` alone as in the paper,
//! `Ready` and `SafeStop` command zero):
//!
//! - yaw rate: `w = sat(sigma k_u e_u + g(e_u) k_psi e_psi)` with `sigma` the yaw sign of
//!   the camera mount, `g(e_u) = clamp(1 - |e_u| / e_view, 0, 1)`: the heading term fades
//!   out as the target nears the edge of the band `e_view`
//!   ([`NormalAlignment::view_limit_eu`]), so keeping the target in view wins over
//!   facing the normal; once `e_l = 0` (and `l* = 0`) both terms vanish together;
//! - forward speed: `v_x` from `e_d` with the braking cap, exactly as without alignment;
//! - lateral speed, decoupled: the camera moves across the normal line at
//!   `de_l/dt = -sin(e_psi) (v_x - w r_y) + cos(e_psi) (v_y + w r_x)` (yawing swings a
//!   camera mounted ahead of the base origin sideways, and driving forward at a heading
//!   error drifts across the line). The lateral speed cancels both couplings, with the
//!   already limited `v_x` and `w` of the same step, so that `de_l/dt = u`:
//!   `v_y = (u + sin(e_psi) (v_x - w r_y)) / cos(e_psi) - w r_x`, with
//!   `u = clamp(-k_l e_l, ±sqrt(2 a_y |e_l|))` (the braking cap: the base can stop on the
//!   line). `v_y` is then saturated to [`NormalAlignment::max_lateral_m_s`] and rate
//!   limited by [`NormalAlignment::max_lateral_accel_m_s2`] like `v_x`.
//!
//! **Fallback.** Without a usable normal on a step (none given, the filter says it is not
//! reliable, not finite, too tilted or not facing the robot) the step is the paper's
//! two-error law for yaw and forward speed, the lateral *command* is zero (the lateral
//! speed only ramps down within the acceleration limit: never a push on a stale normal),
//! and `Ready` is not entered (its dwell restarts). A base without a lateral axis
//! ([`LateralMotion::Unavailable`]) runs the paper's two-error law on every step and says
//! so in [`AlignmentStatus::NoLateralAxis`].

use nalgebra::{Point3, Unit, Vector3};
use tonav_core::Pose3;

use crate::ControlError;

/// Whether the base can move sideways.
///
/// ```
/// use tonav_control::{LateralMotion, NormalAlignment};
/// let wheeled_quadruped = NormalAlignment::default();
/// assert_eq!(wheeled_quadruped.lateral_motion, LateralMotion::Available);
/// let diff_drive = NormalAlignment { lateral_motion: LateralMotion::Unavailable, ..NormalAlignment::default() };
/// assert!(diff_drive.validate().is_ok()); // valid, and runs the paper's two-error law
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LateralMotion {
    /// The base commands `v_y` (the Go2-W and other holonomic bases).
    #[default]
    Available,
    /// The base has no lateral axis: the controller explicitly falls back to the paper's
    /// two-error law (`e_u` -> yaw, `e_d` -> forward) and reports
    /// [`AlignmentStatus::NoLateralAxis`].
    Unavailable,
}

/// Configuration of the face-normal alignment, validated by [`NormalAlignment::validate`]
/// (and against the [`AamConfig`](crate::AamConfig) by
/// [`AamController::with_alignment`](crate::AamController::with_alignment)).
///
/// The defaults are what a manipulation needs: ready within 2 cm of the normal line and
/// 2° of the normal (left past 4 cm / 4°).
///
/// ```
/// use tonav_control::NormalAlignment;
/// let a = NormalAlignment { desired_lateral_offset_m: 0.01, ..NormalAlignment::default() };
/// assert!(a.validate().is_ok());
/// assert!((a.ready_enter_heading_rad.to_degrees() - 2.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct NormalAlignment {
    /// Whether the base can move sideways. Default [`LateralMotion::Available`].
    pub lateral_motion: LateralMotion,
    /// Desired signed offset `l*` of the camera from the normal line through the target,
    /// m (positive: left of it, seen facing the face). Default 0.
    pub desired_lateral_offset_m: f64,
    /// Yaw rate per radian of heading error `k_psi`, 1/s. Default 1.0.
    pub heading_gain_1_s: f64,
    /// Lateral speed per metre of lateral error `k_l`, 1/s. Default 0.8.
    pub lateral_gain_1_s: f64,
    /// `|e_u|` at which the heading term has faded out, `e_view` (at most
    /// `align_enter_eu`, above `ready_enter_eu`). Default 0.2.
    pub view_limit_eu: f64,
    /// Largest lateral speed magnitude, m/s. Default 0.2.
    pub max_lateral_m_s: f64,
    /// The approach funnel: while `|e_l|` exceeds `ready_enter_lateral_m`, the forward
    /// axis regulates the distance to `d* + funnel_slope · (|e_l| - ready_enter_lateral_m)`
    /// instead of `d*`, so the base closes in on the object only as fast as it centres
    /// on the normal line and does its sideways motion away from the object's sides.
    /// Metres of distance per metre of lateral error; 0 turns the funnel off. Default
    /// 1.0. Must be `>= 0`.
    pub funnel_slope: f64,
    /// Largest lateral acceleration magnitude, m/s². Default 0.5.
    pub max_lateral_accel_m_s2: f64,
    /// `|e_psi|` below which the `Ready` dwell runs, rad. Default 2° (0.0349 rad).
    pub ready_enter_heading_rad: f64,
    /// `|e_psi|` above which `Ready` is left (> `ready_enter_heading_rad`), rad.
    /// Default 4°.
    pub ready_exit_heading_rad: f64,
    /// `|e_l|` below which the `Ready` dwell runs, m. Default 0.02.
    pub ready_enter_lateral_m: f64,
    /// `|e_l|` above which `Ready` is left (> `ready_enter_lateral_m`), m. Default 0.04.
    pub ready_exit_lateral_m: f64,
    /// Largest angle between the normal and the ground plane, rad; a face tilted further
    /// (a table top, a floor) gives no heading. Default 60°.
    pub max_normal_tilt_rad: f64,
    /// Largest `|e_psi|`, rad; a normal further from the base's backward axis does not
    /// face the robot (or `cos(e_psi)` would be too small to decouple). Default 75°.
    pub max_heading_error_rad: f64,
}

impl Default for NormalAlignment {
    fn default() -> Self {
        Self {
            lateral_motion: LateralMotion::Available,
            desired_lateral_offset_m: 0.0,
            heading_gain_1_s: 1.0,
            lateral_gain_1_s: 0.8,
            view_limit_eu: 0.2,
            max_lateral_m_s: 0.2,
            funnel_slope: 1.0,
            max_lateral_accel_m_s2: 0.5,
            ready_enter_heading_rad: 2.0_f64.to_radians(),
            ready_exit_heading_rad: 4.0_f64.to_radians(),
            ready_enter_lateral_m: 0.02,
            ready_exit_lateral_m: 0.04,
            max_normal_tilt_rad: 60.0_f64.to_radians(),
            max_heading_error_rad: 75.0_f64.to_radians(),
        }
    }
}

fn invalid(what: &'static str, value: f64, why: &'static str) -> ControlError {
    ControlError::InvalidConfig { what, value, why }
}

impl NormalAlignment {
    /// [`NormalAlignment::validate`], then the checks against the controller's
    /// configuration: `view_limit_eu` in `(ready_enter_eu, align_enter_eu]`. What
    /// [`AamController::with_alignment`](crate::AamController::with_alignment) checks.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the first bad field.
    ///
    /// ```
    /// use tonav_control::{AamConfig, NormalAlignment};
    /// let too_wide = NormalAlignment { view_limit_eu: 0.3, ..NormalAlignment::default() };
    /// assert!(too_wide.validate().is_ok()); // fine on its own,
    /// assert!(too_wide.validate_for(&AamConfig::default()).is_err()); // wider than align_enter_eu
    /// ```
    pub fn validate_for(&self, config: &crate::AamConfig) -> Result<(), ControlError> {
        self.validate()?;
        let v = self.view_limit_eu;
        if !(v > config.ready_enter_eu && v <= config.align_enter_eu) {
            return Err(invalid(
                "alignment.view_limit_eu",
                v,
                "must be in (ready_enter_eu, align_enter_eu]",
            ));
        }
        Ok(())
    }

    /// Checks every field on its own (the cross-checks with the
    /// [`AamConfig`](crate::AamConfig) are in [`NormalAlignment::validate_for`]).
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the first bad field.
    ///
    /// ```
    /// use tonav_control::NormalAlignment;
    /// let bad = NormalAlignment { ready_exit_lateral_m: 0.01, ..NormalAlignment::default() };
    /// assert!(bad.validate().is_err()); // exit below entry: no hysteresis
    /// ```
    pub fn validate(&self) -> Result<(), ControlError> {
        if !self.desired_lateral_offset_m.is_finite() {
            return Err(invalid(
                "alignment.desired_lateral_offset_m (m)",
                self.desired_lateral_offset_m,
                "must be finite",
            ));
        }
        for (what, v) in [
            ("alignment.heading_gain_1_s (1/s)", self.heading_gain_1_s),
            ("alignment.lateral_gain_1_s (1/s)", self.lateral_gain_1_s),
            ("alignment.view_limit_eu", self.view_limit_eu),
            ("alignment.max_lateral_m_s (m/s)", self.max_lateral_m_s),
            (
                "alignment.max_lateral_accel_m_s2 (m/s²)",
                self.max_lateral_accel_m_s2,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(what, v, "must be finite and > 0"));
            }
        }
        for (what, enter, exit) in [
            (
                "alignment.ready_enter_heading_rad / ready_exit_heading_rad (rad)",
                self.ready_enter_heading_rad,
                self.ready_exit_heading_rad,
            ),
            (
                "alignment.ready_enter_lateral_m / ready_exit_lateral_m (m)",
                self.ready_enter_lateral_m,
                self.ready_exit_lateral_m,
            ),
        ] {
            if !(enter.is_finite() && enter > 0.0) {
                return Err(invalid(
                    what,
                    enter,
                    "entry threshold must be finite and > 0",
                ));
            }
            if !(exit.is_finite() && exit > enter) {
                return Err(invalid(
                    what,
                    exit,
                    "exit threshold must be finite and above the entry threshold (hysteresis)",
                ));
            }
        }
        if !(self.funnel_slope.is_finite() && self.funnel_slope >= 0.0) {
            return Err(invalid(
                "alignment.funnel_slope",
                self.funnel_slope,
                "must be finite and >= 0",
            ));
        }
        let right_angle = core::f64::consts::FRAC_PI_2;
        if !(self.max_normal_tilt_rad > 0.0 && self.max_normal_tilt_rad < right_angle) {
            return Err(invalid(
                "alignment.max_normal_tilt_rad (rad)",
                self.max_normal_tilt_rad,
                "must be in (0, pi/2)",
            ));
        }
        if !(self.max_heading_error_rad > self.ready_exit_heading_rad
            && self.max_heading_error_rad < right_angle)
        {
            return Err(invalid(
                "alignment.max_heading_error_rad (rad)",
                self.max_heading_error_rad,
                "must be in (ready_exit_heading_rad, pi/2)",
            ));
        }
        Ok(())
    }
}

/// The face normal handed to
/// [`AamController::step_with_normal`](crate::AamController::step_with_normal): a unit
/// vector in the current camera frame pointing from the surface towards the camera, and
/// whether its filter trusts it now (for `tonav-filter`'s `FaceNormalKf`:
/// `normal()` and `is_reliable(now)`).
///
/// ```
/// use nalgebra::{Unit, Vector3};
/// use tonav_control::NormalEstimate;
/// // A face seen head-on: its normal points back along the optical axis.
/// let n = NormalEstimate::new(Unit::new_unchecked(-Vector3::z()), true);
/// assert!(n.reliable);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NormalEstimate {
    /// The unit normal in the current camera frame, towards the camera.
    pub normal_camera: Unit<Vector3<f64>>,
    /// The filter's verdict (fresh enough and certain enough). An unreliable normal is
    /// never acted on.
    pub reliable: bool,
    /// A point of the face the normal line passes through, in the current camera frame,
    /// m; `None`: the tracked target's position. For a face larger than the view near
    /// the stand-off: once the mask is cut by the image's sides its centroid follows the
    /// camera and the lateral error would vanish with it, so the caller remembers the
    /// face's centre from the last full view ([`NormalEstimate::through`]).
    #[cfg_attr(feature = "serde", serde(default))]
    pub line_point_camera_m: Option<Point3<f64>>,
}

impl NormalEstimate {
    /// A normal with its reliability.
    ///
    /// ```
    /// use nalgebra::{Unit, Vector3};
    /// use tonav_control::NormalEstimate;
    /// let stale = NormalEstimate::new(Unit::new_unchecked(-Vector3::z()), false);
    /// assert!(!stale.reliable);
    /// ```
    #[must_use]
    pub const fn new(normal_camera: Unit<Vector3<f64>>, reliable: bool) -> Self {
        Self {
            normal_camera,
            reliable,
            line_point_camera_m: None,
        }
    }

    /// The same normal, with its line through `point_camera_m` (current camera frame, m)
    /// instead of the tracked target.
    ///
    /// ```
    /// use nalgebra::{Point3, Unit, Vector3};
    /// use tonav_control::NormalEstimate;
    /// let n = NormalEstimate::new(Unit::new_unchecked(-Vector3::z()), true)
    ///     .through(Point3::new(0.05, 0.0, 0.4));
    /// assert_eq!(n.line_point_camera_m, Some(Point3::new(0.05, 0.0, 0.4)));
    /// ```
    #[must_use]
    pub const fn through(self, point_camera_m: Point3<f64>) -> Self {
        Self {
            line_point_camera_m: Some(point_camera_m),
            ..self
        }
    }
}

/// Why a normal was not used on a step (the step then runs the two-error law, with a
/// zero lateral command).
///
/// ```
/// use tonav_control::NormalFault;
/// assert_eq!(NormalFault::Unreliable.as_str(), "unreliable");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum NormalFault {
    /// No normal was given.
    Missing,
    /// The filter does not trust it (stale, uncertain, never measured).
    Unreliable,
    /// It holds a NaN or an infinity (or is not of unit length).
    NonFinite,
    /// The face is tilted more than [`NormalAlignment::max_normal_tilt_rad`] from
    /// vertical: its horizontal projection gives no heading.
    TooTilted,
    /// The heading error is above [`NormalAlignment::max_heading_error_rad`]: the normal
    /// does not face the robot.
    NotFacing,
}

impl NormalFault {
    /// The fault's snake_case name, as reports and logs write it.
    ///
    /// ```
    /// use tonav_control::NormalFault;
    /// assert_eq!(NormalFault::NotFacing.as_str(), "not_facing");
    /// ```
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Missing => "missing",
            Self::Unreliable => "unreliable",
            Self::NonFinite => "non_finite",
            Self::TooTilted => "too_tilted",
            Self::NotFacing => "not_facing",
        }
    }
}

impl core::fmt::Display for NormalFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The alignment errors of one step (see the module equations).
///
/// ```
/// use nalgebra::{Isometry3, Point3, Unit, Vector3};
/// use tonav_control::{AlignmentErrors, NormalAlignment};
/// // Camera = base frame here (x forward); target 1 m ahead, its face turned 10° left.
/// let (s, c) = 10f64.to_radians().sin_cos();
/// let n = Unit::new_unchecked(Vector3::new(-c, -s, 0.0));
/// let e = AlignmentErrors::compute(&Isometry3::identity(), &Point3::new(1.0, 0.0, 0.0), &n, &NormalAlignment::default()).unwrap();
/// assert!((e.heading_rad - 10f64.to_radians()).abs() < 1e-12); // turn left by 10°
/// // The normal line runs from the target back to y = -tan(10°) m at the base: the base
/// // is left of it (move right).
/// assert!((e.lateral_m - 10f64.to_radians().sin()).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AlignmentErrors {
    /// `e_psi`, rad, in (-pi, pi]: angle from the base's forward axis to `-n`; positive:
    /// turn left.
    pub heading_rad: f64,
    /// `e_l`, m: the camera's signed offset from the normal line minus the desired
    /// offset; positive: too far left (move right).
    pub lateral_m: f64,
    /// Distance from the camera to the target along `-n`, `s`, m.
    pub along_normal_m: f64,
}

impl AlignmentErrors {
    /// The errors for a target `position_base` and a normal `normal_base`, both in the
    /// base frame, with the camera at `base_from_camera`'s translation.
    ///
    /// # Errors
    /// The [`NormalFault`] for a normal that is not finite, too tilted or not facing the
    /// robot.
    ///
    /// ```
    /// use nalgebra::{Isometry3, Point3, Unit, Vector3};
    /// use tonav_control::{AlignmentErrors, NormalAlignment, NormalFault};
    /// let up = Unit::new_unchecked(Vector3::z()); // a table top
    /// let e = AlignmentErrors::compute(&Isometry3::identity(), &Point3::new(1.0, 0.0, 0.0), &up, &NormalAlignment::default());
    /// assert_eq!(e, Err(NormalFault::TooTilted));
    /// ```
    pub fn compute(
        base_from_camera: &Pose3,
        position_base: &Point3<f64>,
        normal_base: &Unit<Vector3<f64>>,
        config: &NormalAlignment,
    ) -> Result<Self, NormalFault> {
        let n = normal_base.as_ref();
        let norm2 = n.norm_squared();
        if !(norm2.is_finite() && (norm2 - 1.0).abs() < 1e-6) {
            return Err(NormalFault::NonFinite);
        }
        let horizontal = libm::hypot(n.x, n.y);
        if horizontal < libm::cos(config.max_normal_tilt_rad) {
            return Err(NormalFault::TooTilted);
        }
        // x_a = -n (planar, unit); y_a = z × x_a.
        let (ax, ay) = (-n.x / horizontal, -n.y / horizontal);
        let (yx, yy) = (-ay, ax);
        let heading_rad = libm::atan2(ay, ax);
        if heading_rad.abs() > config.max_heading_error_rad {
            return Err(NormalFault::NotFacing);
        }
        let r = &base_from_camera.translation.vector;
        let (dx, dy) = (r.x - position_base.x, r.y - position_base.y);
        Ok(Self {
            heading_rad,
            lateral_m: dx * yx + dy * yy - config.desired_lateral_offset_m,
            along_normal_m: -(dx * ax + dy * ay),
        })
    }
}

/// What the alignment did on a step ([`AamOutput::alignment`](crate::AamOutput::alignment)).
///
/// ```
/// use tonav_control::{AlignmentStatus, NormalFault};
/// let s = AlignmentStatus::Fallback(NormalFault::Missing);
/// assert!(s.errors().is_none());
/// assert_eq!(AlignmentStatus::default(), AlignmentStatus::Off);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum AlignmentStatus {
    /// No alignment configured: the paper's two-error law. Also reported on a safe stop
    /// before the target's errors could be computed (no usable target, a clock going
    /// backwards), where no alignment error exists.
    #[default]
    Off,
    /// Alignment configured for a base without a lateral axis: the paper's two-error law.
    NoLateralAxis,
    /// Alignment configured but the normal was not usable this step: two-error law for
    /// yaw and forward, zero lateral command, `Ready` not entered.
    Fallback(NormalFault),
    /// The normal was used, with these errors.
    Active(AlignmentErrors),
}

impl AlignmentStatus {
    /// The errors, when the normal was used.
    ///
    /// ```
    /// use tonav_control::AlignmentStatus;
    /// assert!(AlignmentStatus::NoLateralAxis.errors().is_none());
    /// ```
    #[must_use]
    pub const fn errors(&self) -> Option<&AlignmentErrors> {
        match self {
            Self::Active(e) => Some(e),
            _ => None,
        }
    }
}
