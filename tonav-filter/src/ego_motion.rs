//! [`EgoMotionKf`]: the target estimator.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point2, Point3, Quaternion, RealField, Translation3,
    UnitQuaternion, Vector3,
};
use tonav_core::{CameraIntrinsics, CameraMotion, TargetEstimate, TimeDelta, Timestamp};

use crate::{
    DelayMode, FilterConfig, FilterError, GateOutcome, PointObservation,
    gaussian::{Gaussian, ProcessNoise, Updated, mul, mul_v, sym_abt},
    history::{ObservationStore, StoredObservation, Tick, TickRing},
    to_f64,
};

/// Seconds of a (non-negative) duration in `T`.
#[inline(always)]
fn secs<T: RealField + Copy>(d: TimeDelta) -> T {
    nalgebra::convert(d.as_secs_f64())
}

/// The part `s ∈ [0, 1]` of a one-tick camera motion (`C_b <- C_a`), mapping `C_a` to
/// the camera frame at the fraction `s` of the tick: translation `s t`, rotation the
/// normalised linear blend of the identity and `q` (shortest arc). Exact at `s = 0`
/// and `s = 1`, exact for pure translations, and within `O(θ³)` of the constant-rate
/// rotation for a per-tick angle `θ`. Both the fast modes and the replay use it, so
/// their answers agree.
pub(crate) fn interpolate_motion<T: RealField + Copy>(motion: &Isometry3<T>, s: T) -> Isometry3<T> {
    if s <= T::zero() {
        return Isometry3::identity();
    }
    if s >= T::one() {
        return *motion;
    }
    let mut c = motion.rotation.quaternion().coords;
    if c.w < T::zero() {
        c = -c;
    }
    let one_minus = T::one() - s;
    let blend = Quaternion::new(one_minus + s * c.w, s * c.x, s * c.y, s * c.z);
    let rotation = UnitQuaternion::try_new(blend, T::default_epsilon()).unwrap_or(motion.rotation);
    Isometry3::from_parts(Translation3::from(motion.translation.vector * s), rotation)
}

/// Checks a camera motion and returns it with an exactly renormalised rotation.
#[inline(always)]
pub(crate) fn validated_motion<T: RealField + Copy>(
    motion: &CameraMotion<T>,
) -> Result<Isometry3<T>, FilterError> {
    let iso = &motion.current_from_previous;
    let q = iso.rotation.quaternion();
    let off = (q.norm_squared() - T::one()).abs();
    // The usual case: finite values (`x * 0 == 0` exactly for finite `x`, NaN
    // otherwise) and a rotation unit to rounding: kept as is, as the detailed checks
    // would.
    let zero = T::zero();
    let finite_probe = iso
        .translation
        .vector
        .iter()
        .chain(q.coords.iter())
        .fold(zero, |acc, &x| acc + x * zero);
    if finite_probe == zero && off <= T::default_epsilon() * nalgebra::convert(8.0) {
        return Ok(*iso);
    }
    validated_motion_detailed(motion)
}

/// [`validated_motion`] without the fast path.
fn validated_motion_detailed<T: RealField + Copy>(
    motion: &CameraMotion<T>,
) -> Result<Isometry3<T>, FilterError> {
    let iso = &motion.current_from_previous;
    for value in iso.translation.vector.iter() {
        if !value.is_finite() {
            return Err(FilterError::NotFinite {
                what: "camera motion translation (m)",
                value: to_f64(*value),
            });
        }
    }
    let q = iso.rotation.quaternion();
    for value in q.coords.iter() {
        if !value.is_finite() {
            return Err(FilterError::NotFinite {
                what: "camera motion rotation quaternion",
                value: to_f64(*value),
            });
        }
    }
    let norm_squared = q.norm_squared();
    let off = (norm_squared - T::one()).abs();
    // Unit to rounding (the usual case): keep as is.
    if off <= T::default_epsilon() * nalgebra::convert(8.0) {
        return Ok(*iso);
    }
    let norm = norm_squared.sqrt();
    let tolerance: T = nalgebra::convert(1e-4);
    // Written so that a NaN norm is rejected too.
    if off.partial_cmp(&tolerance) != Some(core::cmp::Ordering::Less) {
        return Err(FilterError::NotUnitRotation { norm: to_f64(norm) });
    }
    let rotation = UnitQuaternion::new_unchecked(q / norm);
    Ok(Isometry3::from_parts(iso.translation, rotation))
}

/// The NIS gate: `nis <= threshold` (written the accepting way, so NaN fails).
#[inline(always)]
fn gate<T: RealField + Copy>(threshold: Option<T>, nis: T) -> bool {
    match threshold {
        Some(threshold) => nis <= threshold,
        None => nis.is_finite(),
    }
}

/// Walks the filter state forward through the tick history (replay).
struct Walker<T: RealField + Copy> {
    g: Option<Gaussian<T>>,
    t_cur: Timestamp,
    /// Index of the tick that starts the interval holding `t_cur`.
    interval: usize,
    /// `C_cur <- C_interval`.
    cur_from_start: Isometry3<T>,
    /// `t_cur` is the interval's starting tick (`cur_from_start` is the identity).
    at_start: bool,
}

impl<T: RealField + Copy> Walker<T> {
    /// Predicts from `t_cur` to `t_x`, which lies in the current interval (its end
    /// included).
    fn advance_to<const N: usize>(
        &mut self,
        ticks: &TickRing<T, N>,
        t_x: Timestamp,
        noise: &ProcessNoise<T>,
    ) {
        if t_x <= self.t_cur || self.interval + 1 >= ticks.len() {
            return;
        }
        let a = ticks.get(self.interval);
        let b = ticks.get(self.interval + 1);
        let reaches_end = t_x >= b.stamp;
        let frac_x = if reaches_end {
            b.motion
        } else {
            let num = t_x.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
            let den = b.stamp.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
            interpolate_motion(&b.motion, secs::<T>(num) / secs::<T>(den))
        };
        // At a tick (the usual case) the step is the stored motion itself.
        let step = if self.at_start {
            frac_x
        } else {
            frac_x * self.cur_from_start.inverse()
        };
        let t_to = if reaches_end { b.stamp } else { t_x };
        if let Some(g) = &mut self.g {
            let dt = secs(t_to.checked_since(self.t_cur).unwrap_or(TimeDelta::ZERO));
            let rotation = step.rotation.to_rotation_matrix().into_inner();
            g.predict(dt, &rotation, &step.translation.vector, noise);
        }
        self.t_cur = t_to;
        if reaches_end {
            self.interval += 1;
            self.cur_from_start = Isometry3::identity();
            self.at_start = true;
        } else {
            self.cur_from_start = frac_x;
            self.at_start = false;
        }
    }
}

/// Health of the estimate, for the approach controller's safe stop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Health<T> {
    /// Whether a target is being tracked at all.
    pub has_target: bool,
    /// Time from the capture of the newest fused observation to the `now` asked about.
    pub measurement_age: Option<TimeDelta>,
    /// Trace of the position covariance at the filter time, m².
    pub position_trace_m2: Option<T>,
    /// The verdict of [`EgoMotionKf::is_reliable`].
    pub reliable: bool,
}

/// The estimator's state at one instant, to store, send or restore (serde with the
/// `serde` feature). The odometry history is not part of it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(
        serialize = "T: serde::Serialize",
        deserialize = "T: serde::Deserialize<'de>"
    ))
)]
pub struct EstimatorSnapshot<T: RealField + Copy> {
    /// The filter time the state refers to.
    pub stamp: Timestamp,
    /// Target position in the camera frame at `stamp`, m.
    pub position_m: Point3<T>,
    /// Target velocity in the camera frame at `stamp`, m/s.
    pub velocity_m_s: Vector3<T>,
    /// Covariance of `[p; v]` (m², m²/s, m²/s²).
    pub covariance: Matrix6<T>,
    /// Capture time of the newest fused observation.
    pub last_fused: Option<Timestamp>,
}

/// The ego-motion-aware, delayed-measurement Kalman estimator of one target.
///
/// State `x = [p; v]`: the target's position (m) and velocity (m/s) in the *current*
/// camera frame; covariance `P` (6x6). `T` is `f32` or `f64`; `N` is the number of
/// control-rate ticks kept (the longest delay handled is about `N - 1` ticks), `M`
/// the number of fused observations kept for [`DelayMode::Replay`]. Everything lives
/// inline: no allocation, ever; `size_of` grows linearly with `N` (about 400 bytes per
/// tick for `f64`).
///
/// Per control tick call [`EgoMotionKf::predict`] with the camera motion from
/// odometry; whenever a (late) observation arrives call [`EgoMotionKf::update`] with
/// its capture time. See [`DelayMode`] for the ways the delay is handled.
///
/// The history's camera poses are kept relative to the first tick's camera frame;
/// with `f32` their resolution degrades with the distance travelled (about 1e-5 m at
/// 100 m), which bounds the accuracy of the transformed observations.
///
/// `Clone` but deliberately not `Copy`: the value is large, copies should be visible.
#[derive(Clone, Debug, PartialEq)]
pub struct EgoMotionKf<T: RealField + Copy = f64, const N: usize = 128, const M: usize = 8> {
    config: FilterConfig<T>,
    gate_nis: Option<T>,
    noise: ProcessNoise<T>,
    velocity_var: T,
    jitter_var: T,
    state: Option<Gaussian<T>>,
    ticks: TickRing<T, N>,
    observations: ObservationStore<T, M>,
    /// Replay only: observations captured before this can no longer be fused exactly
    /// (an observation they would have to be re-fused with was dropped).
    replay_floor: Option<Timestamp>,
    last_fused: Option<Timestamp>,
    /// The filter time of the newest fused update (fast modes).
    last_update_at: Option<Timestamp>,
}

impl<T: RealField + Copy> EgoMotionKf<T> {
    /// An estimator with no target, whose clock starts at `start`, with the default
    /// capacities: 128 control ticks of history (0.58 s at 220 Hz) and 8 observations
    /// kept for replay. `EgoMotionKf::new(config, start)` needs no type annotation; for
    /// other capacities use [`EgoMotionKf::with_capacities`].
    ///
    /// # Errors
    /// The errors of [`FilterConfig::validate`].
    pub fn new(config: FilterConfig<T>, start: Timestamp) -> Result<Self, FilterError> {
        Self::with_capacities(config, start)
    }
}

impl<T: RealField + Copy, const N: usize, const M: usize> EgoMotionKf<T, N, M> {
    /// An estimator with no target, whose clock starts at `start`, keeping `N` control
    /// ticks of history (the longest measurement delay it can fuse is `N - 2` control
    /// periods) and `M` observations for [`DelayMode::Replay`]:
    /// `EgoMotionKf::<f64, 256, 8>::with_capacities(config, start)`.
    ///
    /// # Errors
    /// [`FilterError::CapacityTooSmall`] if `N < 2` (or `M < 1` with
    /// [`DelayMode::Replay`]); the errors of [`FilterConfig::validate`].
    pub fn with_capacities(config: FilterConfig<T>, start: Timestamp) -> Result<Self, FilterError> {
        if N < 2 {
            return Err(FilterError::CapacityTooSmall {
                what: "tick history N",
                capacity: N,
                min: 2,
            });
        }
        if M < 1 && config.delay_mode == DelayMode::Replay {
            return Err(FilterError::CapacityTooSmall {
                what: "observation history M",
                capacity: M,
                min: 1,
            });
        }
        let gate_nis = config.validate()?;
        Ok(Self {
            config,
            gate_nis,
            noise: ProcessNoise {
                accel_psd: config.accel_psd_m2_s3,
                odom_translation_psd: config.odom_translation_psd_m2_s,
                odom_rotation_psd: config.odom_rotation_psd_rad2_s,
            },
            velocity_var: config.initial_velocity_std_m_s * config.initial_velocity_std_m_s,
            jitter_var: config.capture_jitter_std_s * config.capture_jitter_std_s,
            state: None,
            ticks: TickRing::new(Tick::new(start)),
            observations: ObservationStore::new(),
            replay_floor: None,
            last_fused: None,
            last_update_at: None,
        })
    }

    /// An estimator restored from a snapshot, its clock at `snapshot.stamp` (the odometry
    /// history starts empty there).
    ///
    /// # Errors
    /// As [`EgoMotionKf::with_capacities`]; [`FilterError::NotFinite`], [`FilterError::NotSymmetric`]
    /// or [`FilterError::NotPositiveDefinite`] for a bad snapshot.
    pub fn from_snapshot(
        config: FilterConfig<T>,
        snapshot: &EstimatorSnapshot<T>,
    ) -> Result<Self, FilterError> {
        let mut filter = Self::with_capacities(config, snapshot.stamp)?;
        for value in snapshot
            .position_m
            .coords
            .iter()
            .chain(snapshot.velocity_m_s.iter())
        {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what: "snapshot state",
                    value: to_f64(*value),
                });
            }
        }
        let cov = &snapshot.covariance;
        let mut scale = T::zero();
        for value in cov.iter() {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what: "snapshot covariance",
                    value: to_f64(*value),
                });
            }
            scale = scale.max(value.abs());
        }
        let tolerance = T::default_epsilon() * nalgebra::convert(1e3) * scale;
        for row in 0..6 {
            for col in row + 1..6 {
                let asymmetry = (cov[(row, col)] - cov[(col, row)]).abs();
                if asymmetry > tolerance {
                    return Err(FilterError::NotSymmetric {
                        what: "snapshot covariance",
                        row,
                        col,
                        asymmetry: to_f64(asymmetry),
                    });
                }
            }
        }
        if nalgebra::Cholesky::new(*cov).is_none() {
            return Err(FilterError::NotPositiveDefinite {
                what: "snapshot covariance",
            });
        }
        let g = Gaussian::from_parts(snapshot.position_m.coords, snapshot.velocity_m_s, cov);
        filter.state = Some(g);
        filter.last_fused = snapshot.last_fused;
        filter.last_update_at = Some(snapshot.stamp);
        if config.delay_mode == DelayMode::Replay {
            filter.ticks.newest_mut().state = Some(g);
            // Observations fused before the snapshot are gone: none may be re-fused.
            filter.replay_floor = Some(snapshot.stamp);
        }
        Ok(filter)
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &FilterConfig<T> {
        &self.config
    }

    /// The NIS gate threshold derived from [`FilterConfig::gate_probability`].
    #[must_use]
    pub fn gate_threshold(&self) -> Option<T> {
        self.gate_nis
    }

    /// The filter time: the stamp of the last prediction (or the start).
    #[must_use]
    pub fn now(&self) -> Timestamp {
        self.ticks.newest().stamp
    }

    /// The oldest capture time [`EgoMotionKf::update`] accepts now.
    #[must_use]
    pub fn oldest_usable_capture(&self) -> Timestamp {
        let oldest = self.ticks.oldest().stamp;
        match (self.config.delay_mode, self.replay_floor) {
            (DelayMode::Replay, Some(floor)) => oldest.max(floor),
            _ => oldest,
        }
    }

    /// Ego-motion prediction to `now` (the constant-velocity target model, moved into the
    /// new camera frame by `motion`, which maps the camera frame at the previous
    /// [`EgoMotionKf::now`] to the one at `now`); also records `motion` in the history.
    /// Runs whether or not a target is tracked.
    ///
    /// # Errors
    /// [`FilterError::TimeNotIncreasing`] unless `now` is after [`EgoMotionKf::now`];
    /// [`FilterError::NotFinite`] / [`FilterError::NotUnitRotation`] for a bad motion.
    /// The estimator is unchanged on error.
    pub fn predict(&mut self, now: Timestamp, motion: &CameraMotion<T>) -> Result<(), FilterError> {
        let last = self.ticks.newest();
        let last_stamp = last.stamp;
        let dt_ns = match now.checked_since(last_stamp) {
            Some(d) if d.is_positive() => d,
            _ => {
                return Err(FilterError::TimeNotIncreasing {
                    now,
                    last: last_stamp,
                });
            }
        };
        let motion = validated_motion(motion)?;
        let rotation = motion.rotation.to_rotation_matrix().into_inner();
        let last_pose = &last.camera_from_anchor;
        let mut camera_from_anchor = Isometry3::from_parts(
            Translation3::from(
                mul_v(&rotation, &last_pose.translation.vector) + motion.translation.vector,
            ),
            motion.rotation * last_pose.rotation,
        );
        camera_from_anchor.rotation.renormalize_fast();
        if let Some(g) = &mut self.state {
            g.predict(
                secs(dt_ns),
                &rotation,
                &motion.translation.vector,
                &self.noise,
            );
        }
        let keep_state = self.config.delay_mode == DelayMode::Replay;
        let slot = self.ticks.push_slot();
        slot.stamp = now;
        slot.motion = motion;
        slot.camera_from_anchor = camera_from_anchor;
        if keep_state {
            slot.state = self.state;
        } else if slot.state.is_some() {
            slot.state = None;
        }
        Ok(())
    }

    /// Fuses an observation captured at `obs.capture <= now()`, handling its delay as
    /// [`FilterConfig::delay_mode`] says. Starts the track if there is none.
    ///
    /// A NIS above the gate is an ordinary outcome, [`GateOutcome::Rejected`], and
    /// leaves the estimator unchanged.
    ///
    /// # Errors
    /// [`FilterError::ObservationFromFuture`], [`FilterError::ObservationTooOld`]
    /// (older than [`EgoMotionKf::oldest_usable_capture`]); the errors of
    /// [`PointObservation::validate`]; [`FilterError::NotPositiveDefinite`] if the
    /// innovation covariance is numerically not positive definite. The estimator is
    /// unchanged on error.
    pub fn update(&mut self, obs: &PointObservation<T>) -> Result<GateOutcome<T>, FilterError> {
        obs.validate()?;
        let now = self.now();
        if obs.capture > now {
            return Err(FilterError::ObservationFromFuture {
                capture: obs.capture,
                now,
            });
        }
        let oldest = self.oldest_usable_capture();
        let too_old = FilterError::ObservationTooOld {
            capture: obs.capture,
            oldest,
        };
        if obs.capture < oldest {
            return Err(too_old);
        }
        let Some(j) = self.ticks.last_at_or_before(obs.capture) else {
            return Err(too_old);
        };
        match self.config.delay_mode {
            DelayMode::Replay => self.update_replay(obs, j),
            mode => self.update_fast(obs, j, mode),
        }
    }

    /// The anchor frame in the camera frame at `t` (in tick interval `j`,
    /// `stamp(j) <= t`).
    fn camera_from_anchor_at(&self, j: usize, t: Timestamp) -> Isometry3<T> {
        let a = self.ticks.get(j);
        if t <= a.stamp || j + 1 >= self.ticks.len() {
            return a.camera_from_anchor;
        }
        let b = self.ticks.get(j + 1);
        let num = t.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
        let den = b.stamp.checked_since(a.stamp).unwrap_or(TimeDelta::ZERO);
        let frac = interpolate_motion(&b.motion, secs::<T>(num) / secs::<T>(den));
        frac * a.camera_from_anchor
    }

    /// The rigid motion `C_now <- C_t` for a `t` in tick interval `j`, as a rotation
    /// matrix and a translation.
    #[inline]
    pub(crate) fn now_from_camera_at(&self, j: usize, t: Timestamp) -> (Matrix3<T>, Vector3<T>) {
        if t == self.now() {
            return (Matrix3::identity(), Vector3::zeros());
        }
        let then = self.camera_from_anchor_at(j, t);
        let now = &self.ticks.newest().camera_from_anchor;
        // `C_now <- C_t = (C_now <- A) (C_t <- A)^-1`.
        let rotation = (now.rotation * then.rotation.inverse())
            .to_rotation_matrix()
            .into_inner();
        let translation = now.translation.vector - mul_v(&rotation, &then.translation.vector);
        (rotation, translation)
    }

    fn update_fast(
        &mut self,
        obs: &PointObservation<T>,
        j: usize,
        mode: DelayMode,
    ) -> Result<GateOutcome<T>, FilterError> {
        let delay = self
            .now()
            .checked_since(obs.capture)
            .unwrap_or(TimeDelta::ZERO);
        let delta: T = secs(delay);
        let (z, mut r, h_delta) = match mode {
            DelayMode::Uncompensated => (obs.point_m.coords, obs.covariance_m2, T::zero()),
            _ => {
                let (rotated, z, mut r) = if delta == T::zero() {
                    // Captured now: the transform is the identity.
                    (obs.point_m.coords, obs.point_m.coords, obs.covariance_m2)
                } else {
                    let (rc, tc) = self.now_from_camera_at(j, obs.capture);
                    let rotated = mul_v(&rc, &obs.point_m.coords);
                    let r = sym_abt(&mul(&rc, &obs.covariance_m2), &rc);
                    (rotated, rotated + tc, r)
                };
                if mode == DelayMode::Transform {
                    (z, r, T::zero())
                } else {
                    // Exact: odometry error accumulated over the delay ...
                    if self.noise.odom_translation_psd > T::zero() {
                        let s = self.noise.odom_translation_psd * delta;
                        for i in 0..3 {
                            r[(i, i)] += s;
                        }
                    }
                    if self.noise.odom_rotation_psd > T::zero() {
                        let s = self.noise.odom_rotation_psd * delta;
                        r += (Matrix3::from_diagonal_element(rotated.norm_squared())
                            - rotated * rotated.transpose())
                            * s;
                    }
                    // ... and the capture-time jitter, through the current velocity.
                    if let (Some(g), true) = (&self.state, self.jitter_var > T::zero()) {
                        r += g.v * g.v.transpose() * self.jitter_var;
                    }
                    (z, r, delta)
                }
            }
        };
        // Exact: the process noise over the delay, `w ~ N(0, Q(Δ))`, is also in the
        // transformed measurement (`z~ = H_d x_t - H_d w + n`). The part accumulated
        // since the last fused update (`Δ2 <= Δ`) is fully in the state's error: it
        // enters through the cross-covariance `(P - Q(Δ2)) H_d^T`; the older part is
        // treated as extra, independent measurement noise
        // `H_d (Q(Δ) - Q(Δ2)) H_d^T = q (Δ³/3 - (Δ2³/3 - Δ Δ2² + Δ² Δ2)) I`.
        let correlated = if mode == DelayMode::Exact
            && self.config.correlate_delay_noise
            && delta > T::zero()
            && self.noise.accel_psd > T::zero()
            && self.state.is_some()
        {
            let q = self.noise.accel_psd;
            let third: T = nalgebra::convert(1.0 / 3.0);
            let half: T = nalgebra::convert(0.5);
            let d2: T = match self.last_update_at {
                Some(u) if u > obs.capture => {
                    secs(self.now().checked_since(u).unwrap_or(TimeDelta::ZERO))
                }
                _ => delta,
            };
            let older = q
                * (delta * delta * delta * third
                    - (d2 * d2 * d2 * third - delta * d2 * d2 + delta * delta * d2));
            if older > T::zero() {
                for i in 0..3 {
                    r[(i, i)] += older;
                }
            }
            Some([q * d2 * d2 * d2 * third, q * d2 * d2 * half, q * d2])
        } else {
            None
        };
        let gate_nis = self.gate_nis;
        let Some(g) = self.state.as_mut() else {
            let init_delta = if mode == DelayMode::Exact {
                delta
            } else {
                T::zero()
            };
            self.state = Some(Gaussian::initial(
                &z,
                &r,
                self.velocity_var,
                init_delta,
                self.noise.accel_psd,
            ));
            self.note_fused(obs.capture);
            return Ok(GateOutcome::Initialised);
        };
        // In place: `update` changes nothing unless the gate accepts.
        let Updated { nis, accepted } = g
            .update(&z, &r, h_delta, correlated, |nis| gate(gate_nis, nis))
            .ok_or(FilterError::NotPositiveDefinite {
                what: "innovation covariance",
            })?;
        if !accepted {
            return Ok(GateOutcome::Rejected { nis });
        }
        self.note_fused(obs.capture);
        Ok(GateOutcome::Accepted { nis })
    }

    fn note_fused(&mut self, capture: Timestamp) {
        self.last_update_at = Some(self.now());
        self.last_fused = Some(self.last_fused.map_or(capture, |t| t.max(capture)));
    }

    fn update_replay(
        &mut self,
        obs: &PointObservation<T>,
        j: usize,
    ) -> Result<GateOutcome<T>, FilterError> {
        let t_k = obs.capture;
        let start = self.ticks.get(j);
        let t_j = start.stamp;
        let mut walker = Walker {
            g: start.state,
            t_cur: t_j,
            interval: j,
            cur_from_start: Isometry3::identity(),
            at_start: true,
        };
        let stored = self.observations.as_slice();
        let mut next = stored.partition_point(|o| o.capture <= t_j);
        // Phase 1, nothing written yet: re-fuse what lies in (t_j, t_k], then gate the
        // new observation at its capture time.
        while next < stored.len() && stored[next].capture <= t_k {
            walker.advance_to(&self.ticks, stored[next].capture, &self.noise);
            self.refuse(&mut walker.g, &stored[next]);
            next += 1;
        }
        walker.advance_to(&self.ticks, t_k, &self.noise);
        let outcome = match walker.g {
            None => {
                walker.g = Some(Gaussian::initial(
                    &obs.point_m.coords,
                    &obs.covariance_m2,
                    self.velocity_var,
                    T::zero(),
                    self.noise.accel_psd,
                ));
                GateOutcome::Initialised
            }
            Some(mut g) => {
                let gate_nis = self.gate_nis;
                let Updated { nis, accepted } = g
                    .update(
                        &obs.point_m.coords,
                        &obs.covariance_m2,
                        T::zero(),
                        None,
                        |nis| gate(gate_nis, nis),
                    )
                    .ok_or(FilterError::NotPositiveDefinite {
                        what: "innovation covariance",
                    })?;
                if !accepted {
                    return Ok(GateOutcome::Rejected { nis });
                }
                walker.g = Some(g);
                GateOutcome::Accepted { nis }
            }
        };
        // Phase 2: roll forward to now, re-fusing later observations and rewriting the
        // tick snapshots.
        if walker.t_cur == t_j {
            self.ticks.get_mut(j).state = walker.g;
        }
        let stored = self.observations;
        let stored = stored.as_slice();
        for i in j + 1..self.ticks.len() {
            let t_i = self.ticks.get(i).stamp;
            while next < stored.len() && stored[next].capture <= t_i {
                walker.advance_to(&self.ticks, stored[next].capture, &self.noise);
                self.refuse(&mut walker.g, &stored[next]);
                next += 1;
            }
            walker.advance_to(&self.ticks, t_i, &self.noise);
            self.ticks.get_mut(i).state = walker.g;
        }
        self.state = walker.g;
        self.note_fused(t_k);
        // Remember the observation for later replays.
        let oldest_tick = self.ticks.oldest().stamp;
        self.observations.drop_before(oldest_tick);
        let new = StoredObservation {
            capture: t_k,
            point: obs.point_m,
            covariance: obs.covariance_m2,
        };
        if let Some(dropped) = self.observations.insert(new) {
            // A replay starting before `dropped` would miss it: raise the floor to the
            // first tick at or after its capture.
            let floor = match self.ticks.last_at_or_before(dropped.capture) {
                Some(i) if self.ticks.get(i).stamp == dropped.capture => dropped.capture,
                Some(i) if i + 1 < self.ticks.len() => self.ticks.get(i + 1).stamp,
                Some(_) => self.now(),
                None => oldest_tick,
            };
            self.replay_floor = Some(self.replay_floor.map_or(floor, |f| f.max(floor)));
        }
        Ok(outcome)
    }

    /// Re-fuses a stored (previously accepted) observation, without gating; starts the
    /// track if there is none.
    fn refuse(&self, g: &mut Option<Gaussian<T>>, obs: &StoredObservation<T>) {
        match g {
            None => {
                *g = Some(Gaussian::initial(
                    &obs.point.coords,
                    &obs.covariance,
                    self.velocity_var,
                    T::zero(),
                    self.noise.accel_psd,
                ));
            }
            Some(prior) => {
                // A previously accepted observation whose innovation covariance has become
                // numerically indefinite is skipped (`update` leaves the state alone).
                let _ = prior.update(&obs.point.coords, &obs.covariance, T::zero(), None, |_| {
                    true
                });
            }
        }
    }

    /// Forgets the target (keeps the odometry history), e.g. after a safe stop.
    pub fn clear_target(&mut self) {
        self.state = None;
        self.last_fused = None;
        self.last_update_at = None;
        self.observations = ObservationStore::new();
        for i in 0..self.ticks.len() {
            self.ticks.get_mut(i).state = None;
        }
        self.replay_floor = None;
    }

    /// Whether a target is tracked.
    #[must_use]
    pub fn has_target(&self) -> bool {
        self.state.is_some()
    }

    /// Filtered target position in the current camera frame, m.
    #[must_use]
    pub fn position(&self) -> Option<Point3<T>> {
        self.state.map(|g| Point3::from(g.p))
    }

    /// Filtered target velocity in the current camera frame, m/s.
    #[must_use]
    pub fn velocity(&self) -> Option<Vector3<T>> {
        self.state.map(|g| g.v)
    }

    /// Covariance of `[p; v]` (m², m²/s, m²/s²), exactly symmetric.
    #[must_use]
    pub fn covariance(&self) -> Option<Matrix6<T>> {
        self.state.map(|g| g.covariance())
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

    /// Trace of the position covariance at the filter time, m².
    #[must_use]
    pub fn position_trace_m2(&self) -> Option<T> {
        self.state.map(|g| g.pp.trace())
    }

    /// `true` iff a target is tracked, its newest fused observation was captured at most
    /// [`FilterConfig::max_measurement_age_s`] before `now`, and the position
    /// covariance trace is at most [`FilterConfig::max_position_trace_m2`].
    #[must_use]
    pub fn is_reliable(&self, now: Timestamp) -> bool {
        self.health(now).reliable
    }

    /// The health figures behind [`EgoMotionKf::is_reliable`].
    #[must_use]
    pub fn health(&self, now: Timestamp) -> Health<T> {
        let measurement_age = self.measurement_age(now);
        let position_trace_m2 = self.position_trace_m2();
        let fresh =
            measurement_age.is_some_and(|age| secs::<T>(age) <= self.config.max_measurement_age_s);
        let tight = position_trace_m2.is_some_and(|tr| tr <= self.config.max_position_trace_m2);
        Health {
            has_target: self.state.is_some(),
            measurement_age,
            position_trace_m2,
            reliable: fresh && tight,
        }
    }

    /// Filtered target depth `Z_hat` (along the optical axis), m.
    #[must_use]
    pub fn depth_m(&self) -> Option<T> {
        self.state.map(|g| g.p.z)
    }

    /// The pixel `(u_hat, v_hat)` at which the filtered target position projects, px
    /// (`None` without a target or if it is not in front of the camera).
    #[must_use]
    pub fn projected_pixel(&self, intrinsics: &CameraIntrinsics) -> Option<Point2<f64>> {
        let p = self.state?.p;
        intrinsics.project(&Point3::new(to_f64(p.x), to_f64(p.y), to_f64(p.z)))
    }

    /// The estimate in `tonav-core`'s `f64` vocabulary, for the controller.
    #[must_use]
    pub fn estimate(&self) -> Option<TargetEstimate> {
        let g = self.state?;
        Some(TargetEstimate {
            stamp: self.now(),
            position_m: Point3::from(g.p.map(to_f64)),
            velocity_m_s: g.v.map(to_f64),
            covariance: g.covariance().map(to_f64),
            last_measurement: self.last_fused,
        })
    }

    /// The state now, to store or restore with [`EgoMotionKf::from_snapshot`].
    #[must_use]
    pub fn snapshot(&self) -> Option<EstimatorSnapshot<T>> {
        let g = self.state?;
        Some(EstimatorSnapshot {
            stamp: self.now(),
            position_m: Point3::from(g.p),
            velocity_m_s: g.v,
            covariance: g.covariance(),
            last_fused: self.last_fused,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_exact_at_the_ends_and_for_translations() {
        let m = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, 0.02, -0.03)),
        );
        assert_eq!(interpolate_motion(&m, 0.0), Isometry3::identity());
        assert_eq!(interpolate_motion(&m, 1.0), m);
        let half = interpolate_motion(&m, 0.5);
        assert!((half.translation.vector - m.translation.vector * 0.5).norm() < 1e-15);
        // Half the rotation, to O(θ³).
        let expect = UnitQuaternion::from_scaled_axis(m.rotation.scaled_axis() * 0.5);
        assert!(half.rotation.angle_to(&expect) < 1e-6);
        // The shortest arc even for a quaternion given with w < 0.
        let flipped = Isometry3::from_parts(
            m.translation,
            UnitQuaternion::new_unchecked(-m.rotation.into_inner()),
        );
        assert!(interpolate_motion(&flipped, 0.5).rotation.angle_to(&expect) < 1e-6);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 4096,
            ..proptest::prelude::ProptestConfig::default()
        })]

        /// The fast path of the motion check decides exactly as the detailed one.
        #[test]
        fn fast_motion_check_agrees_with_the_detailed_one(
            values in proptest::array::uniform7(proptest::prop_oneof![
                3 => -2.0..2.0f64,
                1 => proptest::sample::select(vec![
                    0.0, 1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, 1e-300,
                ]),
            ]),
            unit in proptest::bool::ANY,
            wobble in proptest::sample::select(vec![0.0, 1e-16, 1e-15, 1e-9, 1e-5, 1e-3]),
        ) {
            let mut q = Quaternion::new(values[3], values[4], values[5], values[6]);
            if unit && q.norm().is_finite() && q.norm() > 0.0 {
                q = q / q.norm() * (1.0 + wobble);
            }
            let motion = CameraMotion {
                current_from_previous: Isometry3::from_parts(
                    Translation3::new(values[0], values[1], values[2]),
                    UnitQuaternion::new_unchecked(q),
                ),
            };
            let fast = validated_motion(&motion);
            let detailed = validated_motion_detailed(&motion);
            proptest::prop_assert_eq!(format!("{fast:?}"), format!("{detailed:?}"));
        }
    }

    #[test]
    fn motion_validation() {
        let ok = CameraMotion::<f64>::identity();
        assert_eq!(validated_motion(&ok).unwrap(), Isometry3::identity());
        let slightly_off = CameraMotion {
            current_from_previous: Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::new_unchecked(Quaternion::new(1.00001, 0.0, 0.0, 0.0)),
            ),
        };
        let fixed = validated_motion(&slightly_off).unwrap();
        assert!((fixed.rotation.quaternion().norm() - 1.0f64).abs() < 1e-15);
        let far_off = CameraMotion {
            current_from_previous: Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::new_unchecked(Quaternion::new(0.5, 0.0, 0.0, 0.0)),
            ),
        };
        assert!(matches!(
            validated_motion(&far_off),
            Err(FilterError::NotUnitRotation { .. })
        ));
    }
}
