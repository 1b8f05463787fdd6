//! [`FaceNormalKf`]: the filter of the object's front-face normal in the current camera
//! frame, fed by delayed [`NormalObservation`]s (from [`PlaneFit`]s of the mask's depth
//! points) while the camera turns.
//!
//! **State.** A unit vector `n̂` (the face normal, pointing towards the camera) and the
//! 2x2 covariance `P` (rad²) of its error `δ` in a tangent basis `(b1, b2)` carried
//! with it: the true normal is `exp_n̂(δ) = cos|δ| n̂ + sin|δ|/|δ| (δ1 b1 + δ2 b2)`.
//!
//! **Prediction** ([`FaceNormalKf::predict`]) with the camera motion from the previous
//! frame to the current one, `(R, t)`: a direction ignores the translation, so
//! `n̂' = R n̂` and the basis turns with it (`b' = R b`), which leaves `P` unchanged;
//! then `P' = P + q dt I` for the face's own random walk plus the odometry's rotation
//! error, `q =` [`FaceNormalConfig::normal_psd_rad2_s`] `+`
//! [`FaceNormalConfig::odom_rotation_psd_rad2_s`] (a rotation error `θ` of the frame
//! moves the normal by `-[n]× θ`, whose tangent covariance is `σ² dt I`).
//!
//! **Delayed update** ([`FaceNormalKf::update`]) of a normal `z` captured at `t_k`, with
//! covariance `Σ` (rad², in the capture frame), fused at `t = now`, `Δ = t - t_k`: it is
//! rotated into the current frame with the stored odometry, `z~ = R_(t<-tk) z`,
//! `Σ~ = R Σ R^T`; the innovation is `y = log_n̂(z~)` and its noise
//! `R2 = B^T Σ~ B` (`B = [b1 b2]`). The random walk over the delay is in `z~` too: with
//! `Δ2 = min(Δ, t - t_u)` (`t_u` the filter time of the last fused update), the part
//! `q Δ2` accumulated since the last update is also in the state's error, the older
//! part `q (Δ - Δ2)` is extra measurement noise:
//! `G = P - q Δ2 I`, `S = G + R2 + q (Δ - Δ2) I`, `K = G S^-1`, `δ = K y`,
//! `P+ = P - K G^T - G K^T + K S K^T`, then `n̂+ = exp_n̂(δ)` with the basis
//! transported along. With one observation in flight at a time this equals fusing it
//! at its capture time and predicting to now (the tests check it); the rotations
//! commute with the tangent maps and `q I` is isotropic.
//!
//! **Gating** on the NIS `y^T S^-1 y` against the chi-square (2 dof) quantile of
//! [`FaceNormalConfig::gate_probability`]; **health** from the measurement age and
//! `trace P`.
//!
//! ```
//! use tonav_filter::core_types::nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};
//! use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
//! use tonav_filter::{FaceNormalConfig, FaceNormalKf, GateOutcome, NormalObservation};
//!
//! let t0 = Timestamp::from_millis(1_000).unwrap();
//! let mut kf = FaceNormalKf::new(FaceNormalConfig::default(), t0).unwrap();
//! // The camera yaws at 0.4 rad/s (about its y axis) in front of a static face whose
//! // normal is -z (facing the camera) in the first frame.
//! let tick = TimeDelta::from_millis(5);
//! let step = CameraMotion {
//!     current_from_previous: Isometry3::rotation(Vector3::y() * (-0.4 * 0.005)),
//! };
//! let normal_in_frame = |ticks: u32| {
//!     UnitQuaternion::from_scaled_axis(Vector3::y() * (-0.4 * 0.005 * f64::from(ticks)))
//!         * Unit::new_unchecked(-Vector3::z())
//! };
//! let mut now = t0;
//! for n in 1..=200u32 {
//!     now = now.checked_add(tick).unwrap();
//!     kf.predict(now, &step).unwrap();
//!     // Every 6th tick a plane fit arrives, of a depth image captured 60 ms earlier.
//!     if n % 6 == 0 && n > 12 {
//!         let capture = now.checked_sub(TimeDelta::from_millis(60)).unwrap();
//!         let obs = NormalObservation::isotropic(capture, normal_in_frame(n - 12), 0.02);
//!         assert!(kf.update(&obs.unwrap()).unwrap().is_fused());
//!     }
//! }
//! // The camera turned 0.4 rad; the filtered normal turned with it.
//! let angle = kf.normal().unwrap().angle(&normal_in_frame(200));
//! assert!(angle < 0.01, "{angle}");
//! assert!(kf.is_reliable(now));
//! // A normal 40° off is gated out, a value and not an error.
//! let off = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.7) * normal_in_frame(200);
//! let bogus = NormalObservation::isotropic(now, off, 0.02).unwrap();
//! assert!(matches!(kf.update(&bogus).unwrap(), GateOutcome::Rejected { .. }));
//! ```

use nalgebra::{
    Isometry3, Matrix2, Matrix3, Matrix3x2, RealField, Translation3, Unit, UnitQuaternion, Vector2,
    Vector3,
};
use tonav_core::{CameraMotion, TimeDelta, Timestamp};

use crate::{
    FilterError, GateOutcome, PlaneFit,
    ego_motion::{interpolate_motion, validated_motion},
    gating::chi_square_2_quantile,
    history::{Ring, RotationTick},
    observation::validate_symmetric3,
    to_f64,
    unit_sphere::{exp_map, log_map, orthonormal_pair, tangent_basis, transport},
};

/// Seconds of a (non-negative) duration in `T`.
#[inline(always)]
fn secs<T: RealField + Copy>(d: TimeDelta) -> T {
    nalgebra::convert(d.as_secs_f64())
}

/// A measured face normal: a unit direction in the camera frame *at its capture time*,
/// with its covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NormalObservation<T: RealField + Copy> {
    /// When the depth image the normal comes from was captured (not when it arrived).
    pub capture: Timestamp,
    /// The unit normal in the camera frame `C_tk` of the capture time, pointing towards
    /// the camera.
    pub normal: Unit<Vector3<T>>,
    /// Covariance of the direction, rad²: symmetric, positive definite on the plane
    /// orthogonal to `normal` (its component along `normal` is ignored).
    pub covariance_rad2: Matrix3<T>,
}

impl<T: RealField + Copy> NormalObservation<T> {
    /// A validated observation.
    ///
    /// # Errors
    /// As [`NormalObservation::validate`].
    pub fn new(
        capture: Timestamp,
        normal: Unit<Vector3<T>>,
        covariance_rad2: Matrix3<T>,
    ) -> Result<Self, FilterError> {
        let obs = Self {
            capture,
            normal,
            covariance_rad2,
        };
        obs.validate()?;
        Ok(obs)
    }

    /// An observation with isotropic direction noise of `std_rad` (rad) on each tangent
    /// axis: `Σ = std² (I - n n^T)`.
    ///
    /// # Errors
    /// As [`NormalObservation::validate`] (a zero or non-finite `std_rad` is rejected).
    pub fn isotropic(
        capture: Timestamp,
        normal: Unit<Vector3<T>>,
        std_rad: T,
    ) -> Result<Self, FilterError> {
        let n = normal.into_inner();
        let cov = (Matrix3::identity() - n * n.transpose()) * (std_rad * std_rad);
        Self::new(capture, normal, cov)
    }

    /// The observation of a plane fit of a depth image captured at `capture`: its normal
    /// and [`PlaneFit::normal_covariance`].
    ///
    /// # Errors
    /// As [`NormalObservation::validate`].
    pub fn from_plane_fit(capture: Timestamp, fit: &PlaneFit<T>) -> Result<Self, FilterError> {
        Self::new(capture, fit.normal, fit.normal_covariance)
    }

    /// Checks that every value is finite, the normal of unit length (to `1e-6`), the
    /// covariance symmetric (to a relative `1e3 ε`) and positive definite on the
    /// tangent plane.
    ///
    /// # Errors
    /// [`FilterError::NotFinite`], [`FilterError::NotUnitVector`],
    /// [`FilterError::NotSymmetric`], [`FilterError::NotPositiveDefinite`].
    pub fn validate(&self) -> Result<(), FilterError> {
        let n = self.normal.as_ref();
        for value in n.iter() {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what: "observed normal",
                    value: to_f64(*value),
                });
            }
        }
        let norm = n.norm();
        let tolerance: T = nalgebra::convert(1e-6);
        if (norm - T::one()).abs().partial_cmp(&tolerance) != Some(core::cmp::Ordering::Less) {
            return Err(FilterError::NotUnitVector {
                what: "observed normal",
                norm: to_f64(norm),
            });
        }
        let what = "normal observation covariance (rad^2)";
        let m = &self.covariance_rad2;
        validate_symmetric3(m, what)?;
        let (b1, b2) = tangent_basis(n);
        if spd2_inverse(&project(m, &b1, &b2)).is_none() {
            return Err(FilterError::NotPositiveDefinite { what });
        }
        Ok(())
    }
}

/// `B^T m B` for `B = [b1 b2]`, exactly symmetric.
#[inline(always)]
fn project<T: RealField + Copy>(m: &Matrix3<T>, b1: &Vector3<T>, b2: &Vector3<T>) -> Matrix2<T> {
    let (m1, m2) = (m * b1, m * b2);
    let off = (b1.dot(&m2) + b2.dot(&m1)) * nalgebra::convert::<f64, T>(0.5);
    Matrix2::new(b1.dot(&m1), off, off, b2.dot(&m2))
}

/// The inverse of a symmetric 2x2 matrix, or `None` unless it is positive definite with
/// a finite inverse.
#[inline(always)]
fn spd2_inverse<T: RealField + Copy>(s: &Matrix2<T>) -> Option<Matrix2<T>> {
    let (a, b, d) = (s[(0, 0)], s[(0, 1)], s[(1, 1)]);
    let det = a * d - b * b;
    if !(a > T::zero() && det > T::zero()) {
        return None;
    }
    let inv = T::one() / det;
    if !inv.is_finite() {
        return None;
    }
    Some(Matrix2::new(d * inv, -b * inv, -b * inv, a * inv))
}

/// `P + s I`.
#[inline(always)]
fn add_diag<T: RealField + Copy>(p: &Matrix2<T>, s: T) -> Matrix2<T> {
    Matrix2::new(p[(0, 0)] + s, p[(0, 1)], p[(1, 0)], p[(1, 1)] + s)
}

/// Tunables of [`FaceNormalKf`]; angles in rad, times in s.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FaceNormalConfig<T> {
    /// Spectral density of the face normal's random walk in the world (an articulated
    /// front that turns, a mask that drifts across faces), rad²/s per tangent axis.
    /// Default `1e-3` (0.03 rad after 1 s). Must be `>= 0`.
    pub normal_psd_rad2_s: T,
    /// Spectral density of the odometry's rotation error, rad²/s. Default `0`.
    pub odom_rotation_psd_rad2_s: T,
    /// Variance added to every observation's covariance per tangent axis, rad²: the
    /// errors a plane fit's residuals do not show (depth calibration and multipath, a
    /// face that is not quite flat, a mask that takes in part of a neighbouring face).
    /// Without it a noise-free depth image gives a fit covariance of ~1e-9 rad² and the
    /// gate refuses every later view after the slightest bias. Default `3e-4` (1° per
    /// axis). Must be `>= 0`.
    pub observation_noise_rad2: T,
    /// Probability mass of the chi-square (2 dof) gate on the NIS; `None` disables
    /// gating. Default `Some(0.999)` (NIS threshold 13.82). Must lie in `(0, 1)`.
    pub gate_probability: Option<T>,
    /// [`FaceNormalKf::is_reliable`] is false once the newest fused observation was
    /// captured longer ago than this, s. Default `0.5`.
    pub max_measurement_age_s: T,
    /// [`FaceNormalKf::is_reliable`] is false while `trace P` exceeds this, rad².
    /// Default `0.01` (about 0.07 rad, 4°, per axis).
    pub max_trace_rad2: T,
}

impl<T: RealField + Copy> Default for FaceNormalConfig<T> {
    fn default() -> Self {
        Self {
            normal_psd_rad2_s: nalgebra::convert(1e-3),
            odom_rotation_psd_rad2_s: T::zero(),
            observation_noise_rad2: nalgebra::convert(3e-4),
            gate_probability: Some(nalgebra::convert(0.999)),
            max_measurement_age_s: nalgebra::convert(0.5),
            max_trace_rad2: nalgebra::convert(0.01),
        }
    }
}

impl<T: RealField + Copy> FaceNormalConfig<T> {
    /// Checks every field; returns the NIS gate threshold (`None`: no gate).
    ///
    /// # Errors
    /// [`FilterError::NotFinite`] / [`FilterError::OutOfRange`] naming the bad field.
    pub fn validate(&self) -> Result<Option<T>, FilterError> {
        let checks = [
            ("normal_psd_rad2_s", self.normal_psd_rad2_s, false),
            (
                "odom_rotation_psd_rad2_s",
                self.odom_rotation_psd_rad2_s,
                false,
            ),
            ("observation_noise_rad2", self.observation_noise_rad2, false),
            ("max_measurement_age_s", self.max_measurement_age_s, true),
            ("max_trace_rad2", self.max_trace_rad2, true),
        ];
        for (what, value, strict) in checks {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what,
                    value: to_f64(value),
                });
            }
            let ok = if strict {
                value > T::zero()
            } else {
                value >= T::zero()
            };
            if !ok {
                return Err(FilterError::OutOfRange {
                    what,
                    value: to_f64(value),
                    bound: if strict { "> 0" } else { ">= 0" },
                });
            }
        }
        match self.gate_probability {
            None => Ok(None),
            Some(p) => Ok(Some(nalgebra::convert(chi_square_2_quantile(to_f64(p))?))),
        }
    }
}

/// Health of the normal estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceNormalHealth<T> {
    /// Whether a normal is being tracked at all.
    pub has_normal: bool,
    /// Time from the capture of the newest fused observation to the `now` asked about.
    pub measurement_age: Option<TimeDelta>,
    /// `trace P`, rad².
    pub trace_rad2: Option<T>,
    /// The verdict of [`FaceNormalKf::is_reliable`].
    pub reliable: bool,
}

/// The normal and its tangent-plane covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
struct NormalState<T: RealField + Copy> {
    n: Vector3<T>,
    b1: Vector3<T>,
    b2: Vector3<T>,
    p: Matrix2<T>,
}

/// The filter of the object's front-face normal in the current camera frame (see the
/// [module docs](crate::face_normal) for the model). `T` is `f32` or `f64`; `N` control
/// ticks of camera rotation are kept for delayed observations (the longest delay is
/// about `N - 1` ticks). Everything lives inline: no allocation, ever.
///
/// `Clone` but deliberately not `Copy`: the value is large, copies should be visible.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceNormalKf<T: RealField + Copy = f64, const N: usize = 128> {
    config: FaceNormalConfig<T>,
    gate_nis: Option<T>,
    psd: T,
    state: Option<NormalState<T>>,
    ticks: Ring<RotationTick<T>, N>,
    last_fused: Option<Timestamp>,
    last_update_at: Option<Timestamp>,
}

impl<T: RealField + Copy> FaceNormalKf<T> {
    /// A filter with no normal, its clock at `start`, keeping 128 control ticks.
    ///
    /// # Errors
    /// The errors of [`FaceNormalConfig::validate`].
    pub fn new(config: FaceNormalConfig<T>, start: Timestamp) -> Result<Self, FilterError> {
        Self::with_capacity(config, start)
    }
}

impl<T: RealField + Copy, const N: usize> FaceNormalKf<T, N> {
    /// A filter with no normal, its clock at `start`, keeping `N` control ticks:
    /// `FaceNormalKf::<f64, 256>::with_capacity(config, start)`.
    ///
    /// # Errors
    /// [`FilterError::CapacityTooSmall`] if `N < 2`; the errors of
    /// [`FaceNormalConfig::validate`].
    pub fn with_capacity(
        config: FaceNormalConfig<T>,
        start: Timestamp,
    ) -> Result<Self, FilterError> {
        if N < 2 {
            return Err(FilterError::CapacityTooSmall {
                what: "tick history N",
                capacity: N,
                min: 2,
            });
        }
        let gate_nis = config.validate()?;
        Ok(Self {
            config,
            gate_nis,
            psd: config.normal_psd_rad2_s + config.odom_rotation_psd_rad2_s,
            state: None,
            ticks: Ring::new(RotationTick::new(start)),
            last_fused: None,
            last_update_at: None,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &FaceNormalConfig<T> {
        &self.config
    }

    /// The NIS gate threshold derived from [`FaceNormalConfig::gate_probability`].
    #[must_use]
    pub fn gate_threshold(&self) -> Option<T> {
        self.gate_nis
    }

    /// The filter time: the stamp of the last prediction (or the start).
    #[must_use]
    pub fn now(&self) -> Timestamp {
        self.ticks.newest().stamp
    }

    /// The oldest capture time [`FaceNormalKf::update`] accepts now.
    #[must_use]
    pub fn oldest_usable_capture(&self) -> Timestamp {
        self.ticks.oldest().stamp
    }

    /// Prediction to `now` with the camera motion from the frame at the previous
    /// [`FaceNormalKf::now`] to the one at `now` (only its rotation matters); also
    /// records the rotation in the history. Runs whether or not a normal is tracked.
    ///
    /// # Errors
    /// [`FilterError::TimeNotIncreasing`] unless `now` is after [`FaceNormalKf::now`];
    /// [`FilterError::NotFinite`] / [`FilterError::NotUnitRotation`] for a bad motion.
    /// The filter is unchanged on error.
    pub fn predict(&mut self, now: Timestamp, motion: &CameraMotion<T>) -> Result<(), FilterError> {
        let last = self.ticks.newest();
        let last_stamp = last.stamp;
        let dt = match now.checked_since(last_stamp) {
            Some(d) if d.is_positive() => d,
            _ => {
                return Err(FilterError::TimeNotIncreasing {
                    now,
                    last: last_stamp,
                });
            }
        };
        let rotation = validated_motion(motion)?.rotation;
        let mut camera_from_anchor = rotation * last.camera_from_anchor;
        camera_from_anchor.renormalize_fast();
        if let Some(s) = &mut self.state {
            let r = rotation.to_rotation_matrix().into_inner();
            s.n = r * s.n;
            s.b1 = r * s.b1;
            s.b2 = r * s.b2;
            if self.psd > T::zero() {
                s.p = add_diag(&s.p, self.psd * secs::<T>(dt));
            }
        }
        let slot = self.ticks.push_slot();
        slot.stamp = now;
        slot.motion = rotation;
        slot.camera_from_anchor = camera_from_anchor;
        Ok(())
    }

    /// The rotation `C_now <- C_t` for a `t` in tick interval `j` (`stamp(j) <= t`).
    fn now_from_camera_at(&self, j: usize, t: Timestamp) -> UnitQuaternion<T> {
        let a = self.ticks.get(j);
        let then = if t <= a.stamp || j + 1 >= self.ticks.len() {
            a.camera_from_anchor
        } else {
            let b = self.ticks.get(j + 1);
            let num = t.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
            let den = b.stamp.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
            let step = Isometry3::from_parts(Translation3::identity(), b.motion);
            interpolate_motion(&step, secs::<T>(num) / secs::<T>(den)).rotation
                * a.camera_from_anchor
        };
        self.ticks.newest().camera_from_anchor * then.inverse()
    }

    /// Fuses a normal captured at `obs.capture <= now()`: rotated into the current
    /// camera frame with the stored odometry, gated, fused with the delay accounted
    /// for (see the [module docs](crate::face_normal)). Starts the track if there is
    /// none.
    ///
    /// A NIS above the gate is an ordinary outcome, [`GateOutcome::Rejected`], and
    /// leaves the filter unchanged.
    ///
    /// # Errors
    /// [`FilterError::ObservationFromFuture`], [`FilterError::ObservationTooOld`]
    /// (older than [`FaceNormalKf::oldest_usable_capture`]); the errors of
    /// [`NormalObservation::validate`]; [`FilterError::NotPositiveDefinite`] if the
    /// innovation covariance is numerically not positive definite. The filter is
    /// unchanged on error.
    pub fn update(&mut self, obs: &NormalObservation<T>) -> Result<GateOutcome<T>, FilterError> {
        obs.validate()?;
        let now = self.now();
        if obs.capture > now {
            return Err(FilterError::ObservationFromFuture {
                capture: obs.capture,
                now,
            });
        }
        let oldest = self.oldest_usable_capture();
        let Some(j) = self
            .ticks
            .last_at_or_before(obs.capture)
            .filter(|_| obs.capture >= oldest)
        else {
            return Err(FilterError::ObservationTooOld {
                capture: obs.capture,
                oldest,
            });
        };
        let delta: T = secs(now.checked_since(obs.capture).unwrap_or(TimeDelta::ZERO));
        let (z, sigma) = if delta > T::zero() {
            let r = self.now_from_camera_at(j, obs.capture).to_rotation_matrix();
            let r = r.matrix();
            (
                r * obs.normal.as_ref(),
                r * obs.covariance_rad2 * r.transpose(),
            )
        } else {
            (obs.normal.into_inner(), obs.covariance_rad2)
        };
        let z = z.try_normalize(T::zero()).unwrap_or(z);
        let noise = self.config.observation_noise_rad2;
        let Some(s) = self.state else {
            let (b1, b2) = tangent_basis(&z);
            let p = add_diag(&project(&sigma, &b1, &b2), noise + self.psd * delta);
            self.state = Some(NormalState { n: z, b1, b2, p });
            self.note_fused(obs.capture);
            return Ok(GateOutcome::Initialised);
        };
        let r2 = add_diag(&project(&sigma, &s.b1, &s.b2), noise);
        let y = log_map(&s.n, &s.b1, &s.b2, &z);
        // The random walk since the last fused update is in the state's error too.
        let recent: T = match self.last_update_at {
            Some(u) if u > obs.capture => secs(now.checked_since(u).unwrap_or(TimeDelta::ZERO)),
            _ => delta,
        };
        let recent = recent.min(delta);
        let not_pd = FilterError::NotPositiveDefinite {
            what: "normal innovation covariance",
        };
        let correlated = {
            let g = add_diag(&s.p, -self.psd * recent);
            let s_mat = add_diag(&(g + r2), self.psd * (delta - recent));
            spd2_inverse(&g).and_then(|_| Some((g, s_mat, spd2_inverse(&s_mat)?)))
        };
        let (g, s_mat, s_inv) = match correlated {
            Some(terms) => terms,
            None => {
                // The assumption broke down numerically: all of the delay's noise as
                // independent measurement noise.
                let s_mat = add_diag(&(s.p + r2), self.psd * delta);
                (s.p, s_mat, spd2_inverse(&s_mat).ok_or(not_pd)?)
            }
        };
        let s_inv_y = s_inv * y;
        let nis = y.dot(&s_inv_y);
        let accept = match self.gate_nis {
            Some(threshold) => nis <= threshold,
            None => nis.is_finite(),
        };
        if !accept {
            return Ok(GateOutcome::Rejected { nis });
        }
        let k = g * s_inv;
        let delta_tangent: Vector2<T> = g * s_inv_y;
        let kg = k * g.transpose();
        let p = s.p - kg - kg.transpose() + k * s_mat * k.transpose();
        let p = (p + p.transpose()) * nalgebra::convert::<f64, T>(0.5);
        let n = exp_map(&s.n, &s.b1, &s.b2, &delta_tangent);
        let b1 = transport(&s.b1, &s.n, &n);
        let (b1, b2) = orthonormal_pair(&n, &b1);
        self.state = Some(NormalState { n, b1, b2, p });
        self.note_fused(obs.capture);
        Ok(GateOutcome::Accepted { nis })
    }

    fn note_fused(&mut self, capture: Timestamp) {
        self.last_update_at = Some(self.now());
        self.last_fused = Some(self.last_fused.map_or(capture, |t| t.max(capture)));
    }

    /// Forgets the normal (keeps the odometry history).
    pub fn clear(&mut self) {
        self.state = None;
        self.last_fused = None;
        self.last_update_at = None;
    }

    /// Whether a normal is tracked.
    #[must_use]
    pub fn has_normal(&self) -> bool {
        self.state.is_some()
    }

    /// The filtered unit normal in the current camera frame, pointing towards the
    /// camera.
    #[must_use]
    pub fn normal(&self) -> Option<Unit<Vector3<T>>> {
        self.state.map(|s| Unit::new_unchecked(s.n))
    }

    /// The tangent basis `(b1, b2)` the covariance refers to: orthonormal, orthogonal
    /// to the normal, `b1 × b2 = n`.
    #[must_use]
    pub fn tangent_basis(&self) -> Option<(Vector3<T>, Vector3<T>)> {
        self.state.map(|s| (s.b1, s.b2))
    }

    /// The 2x2 covariance `P` of the normal's error in [`FaceNormalKf::tangent_basis`],
    /// rad², exactly symmetric.
    #[must_use]
    pub fn tangent_covariance(&self) -> Option<Matrix2<T>> {
        self.state.map(|s| s.p)
    }

    /// The covariance as a 3x3 matrix in the camera frame, `B P B^T` (rank 2), rad².
    #[must_use]
    pub fn covariance(&self) -> Option<Matrix3<T>> {
        self.state.map(|s| {
            let b = Matrix3x2::from_columns(&[s.b1, s.b2]);
            let c = b * s.p * b.transpose();
            (c + c.transpose()) * nalgebra::convert::<f64, T>(0.5)
        })
    }

    /// `trace P`, rad².
    #[must_use]
    pub fn trace_rad2(&self) -> Option<T> {
        self.state.map(|s| s.p.trace())
    }

    /// Capture time of the newest fused observation.
    #[must_use]
    pub fn last_fused_capture(&self) -> Option<Timestamp> {
        self.last_fused
    }

    /// Time from the capture of the newest fused observation to `now` (`None` without
    /// one, or if it lies after `now`).
    #[must_use]
    pub fn measurement_age(&self, now: Timestamp) -> Option<TimeDelta> {
        now.checked_since(self.last_fused?)
            .filter(|d| !d.is_negative())
    }

    /// `true` iff a normal is tracked, its newest fused observation was captured at
    /// most [`FaceNormalConfig::max_measurement_age_s`] before `now`, and `trace P` is
    /// at most [`FaceNormalConfig::max_trace_rad2`].
    #[must_use]
    pub fn is_reliable(&self, now: Timestamp) -> bool {
        self.health(now).reliable
    }

    /// The health figures behind [`FaceNormalKf::is_reliable`].
    #[must_use]
    pub fn health(&self, now: Timestamp) -> FaceNormalHealth<T> {
        let measurement_age = self.measurement_age(now);
        let trace_rad2 = self.trace_rad2();
        let fresh =
            measurement_age.is_some_and(|age| secs::<T>(age) <= self.config.max_measurement_age_s);
        let tight = trace_rad2.is_some_and(|tr| tr <= self.config.max_trace_rad2);
        FaceNormalHealth {
            has_normal: self.state.is_some(),
            measurement_age,
            trace_rad2,
            reliable: fresh && tight,
        }
    }
}
