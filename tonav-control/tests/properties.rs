//! Property tests of the invariants each controller promises.
// Test helpers outside #[test] functions unwrap and panic on purpose: a failure is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;
use tonav_control::{
    AamConfig, AamController, AamMode, AlignmentStatus, ControlError, GapPolicy,
    ImpedanceController, ImpedanceGains, ImpedanceMode, ImpedanceReference, LateralMotion,
    MitRanges, NormalAlignment, NormalEstimate, SafeStopReason, SafetyCheck, VelocityReference,
    VelocityReferenceConfig,
};
use tonav_core::{
    CameraIntrinsics, JointLimits, JointState, JointVector, TargetEstimate, TimeDelta, Timestamp,
};

const N: usize = 6;

fn joint_vec(range: core::ops::Range<f64>) -> impl Strategy<Value = JointVector<N>> {
    proptest::array::uniform6(range).prop_map(JointVector::from)
}

fn gains() -> impl Strategy<Value = ImpedanceGains<N>> {
    (joint_vec(0.0..50.0), joint_vec(0.0..2.0), any::<bool>()).prop_map(|(kp, kd, pv)| {
        ImpedanceGains {
            kp,
            kd,
            mode: if pv {
                ImpedanceMode::PositionVelocity
            } else {
                ImpedanceMode::PositionOnly
            },
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    /// |tau_j| <= effort_max_j for any finite input, and the saturation report is exact.
    #[test]
    fn torque_stays_within_effort_limits(
        g in gains(),
        q in joint_vec(-4.0..4.0),
        qd in joint_vec(-1e3..1e3),
        q_ref in joint_vec(-20.0..20.0),
        qd_ref in joint_vec(-100.0..100.0),
        ff in joint_vec(-50.0..50.0),
    ) {
        let limits = JointLimits::piper();
        let ctl = ImpedanceController::new(g, limits, MitRanges::PIPER).unwrap();
        let mut state = JointState::at_rest(Timestamp::ZERO, q);
        state.velocity_rad_s = qd;
        let reference = ImpedanceReference { q_ref_rad: q_ref, qd_ref_rad_s: qd_ref, tau_ff_nm: ff };
        let out = ctl.torque(&reference, &state).unwrap();
        for j in 0..N {
            let max = limits.effort_max_nm()[j];
            prop_assert!(out.torque_nm[j].abs() <= max);
            // The driver command evaluates the same law with the same clamped references.
            let unsaturated = ctl.mit_commands(&reference).unwrap().commands[j].torque_nm(q[j], qd[j]);
            prop_assert_eq!(out.saturated.contains(j), unsaturated.abs() > max);
            if !out.saturated.contains(j) {
                prop_assert_eq!(out.torque_nm[j], unsaturated);
            }
        }
    }

    /// The driver-side MIT command reproduces our torque wherever it does not saturate,
    /// and its fields stay inside the joint limits and the driver's ranges.
    #[test]
    fn mit_command_matches_local_law(
        g in gains(),
        q in joint_vec(-3.0..3.0),
        qd in joint_vec(-3.0..3.0),
        q_ref in joint_vec(-4.0..4.0),
        qd_ref in joint_vec(-5.0..5.0),
        ff in joint_vec(-12.0..12.0),
    ) {
        let limits = JointLimits::piper();
        let ranges = MitRanges::PIPER;
        let ctl = ImpedanceController::new(g, limits, ranges).unwrap();
        let mut state = JointState::at_rest(Timestamp::ZERO, q);
        state.velocity_rad_s = qd;
        let reference = ImpedanceReference { q_ref_rad: q_ref, qd_ref_rad_s: qd_ref, tau_ff_nm: ff };
        let out = ctl.torque(&reference, &state).unwrap();
        let mit = ctl.mit_commands(&reference).unwrap();
        prop_assert_eq!(mit.reference_clamped, out.reference_clamped);
        for j in 0..N {
            let c = mit.commands[j];
            prop_assert!(c.is_finite());
            prop_assert!(c.p_des_rad >= limits.position_min_rad()[j] && c.p_des_rad <= limits.position_max_rad()[j]);
            prop_assert!(c.v_des_rad_s.abs() <= limits.velocity_max_rad_s()[j]);
            prop_assert!(c.t_ff_nm >= ranges.torque_nm.0 && c.t_ff_nm <= ranges.torque_nm.1);
            prop_assert!(c.t_ff_nm.abs() <= limits.effort_max_nm()[j]);
            if g.mode == ImpedanceMode::PositionOnly {
                prop_assert_eq!(c.v_des_rad_s, 0.0);
            }
            if !out.saturated.contains(j) {
                prop_assert!((c.torque_nm(q[j], qd[j]) - out.torque_nm[j]).abs() < 1e-9);
            }
        }
    }

    /// Bit-identical outputs for identical inputs (no hidden state).
    #[test]
    fn impedance_is_deterministic(q in joint_vec(-3.0..3.0), q_ref in joint_vec(-3.0..3.0)) {
        let ctl = ImpedanceController::new(ImpedanceGains::paper(), JointLimits::piper(), MitRanges::PIPER).unwrap();
        let state = JointState::at_rest(Timestamp::ZERO, q);
        let r = ImpedanceReference::hold(q_ref);
        prop_assert_eq!(ctl.torque(&r, &state).unwrap(), ctl.torque(&r, &state).unwrap());
    }

    /// Whatever the positions and stamps (including repeats, reversals and long gaps),
    /// a returned velocity is within the clip; bad time is an error, never a big value.
    #[test]
    fn velocity_reference_never_exceeds_clip(
        samples in proptest::collection::vec(
            (-5_000_000i64..60_000_000, proptest::array::uniform6(-10.0f64..10.0)), 1..60),
        filtered in any::<bool>(),
        error_on_gap in any::<bool>(),
    ) {
        let qd_max = JointVector::<N>::from([3.0, 3.0, 3.0, 2.0, 2.0, 1.0]);
        let mut cfg = VelocityReferenceConfig::new(qd_max);
        cfg.low_pass_cutoff_hz = filtered.then_some(20.0);
        cfg.on_gap = if error_on_gap { GapPolicy::Error } else { GapPolicy::Reset };
        let mut est = VelocityReference::new(cfg).unwrap();
        let mut t: i64 = 1_000_000_000;
        let mut last_ok: Option<i64> = None;
        for (step, q) in samples {
            t += step;
            let stamp = Timestamp::from_nanos(t as u64);
            match est.update(stamp, &JointVector::from(q)) {
                Ok(s) => {
                    for j in 0..N {
                        prop_assert!(s.qd_rad_s[j].abs() <= qd_max[j]);
                    }
                    if let Some(prev) = last_ok {
                        prop_assert!(t > prev);
                        prop_assert!(s.reset || (t - prev) as u64 <= 50_000_000);
                    }
                    last_ok = Some(t);
                }
                Err(ControlError::TimeNotAdvancing { .. }) => {
                    prop_assert!(last_ok.is_some_and(|p| t <= p));
                }
                Err(ControlError::GapTooLong { .. }) => {
                    prop_assert!(error_on_gap);
                    prop_assert!(last_ok.is_some_and(|p| t - p > 50_000_000));
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }
    }

    /// Below the clip and without the filter, the estimate is the exact difference
    /// quotient over the measured (jittered) interval.
    #[test]
    fn velocity_reference_is_the_measured_difference(
        v in proptest::array::uniform6(-2.5f64..2.5),
        jitter in proptest::collection::vec(1_000_000u64..12_000_000, 2..30),
    ) {
        let mut est = VelocityReference::new(VelocityReferenceConfig::new(JointVector::<N>::repeat(3.0))).unwrap();
        let v = JointVector::from(v);
        let mut t = 2_000_000_000u64;
        est.update(Timestamp::from_nanos(t), &(v * 2.0)).unwrap();
        for dt in jitter {
            t += dt;
            let secs = t as f64 / 1e9;
            let s = est.update(Timestamp::from_nanos(t), &(v * secs)).unwrap();
            prop_assert!(!s.reset);
            for j in 0..N {
                prop_assert!((s.qd_rad_s[j] - v[j]).abs() < 1e-5, "{} vs {}", s.qd_rad_s[j], v[j]);
            }
        }
    }
}

fn forward_camera() -> Isometry3<f64> {
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot)
}

fn aam() -> AamController {
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    AamController::new(AamConfig::default(), k, forward_camera()).unwrap()
}

#[derive(Clone, Debug)]
struct Tick {
    dt_ns: i64,
    p: (f64, f64, f64),
    sigma2: f64,
    meas_age_ms: u64,
    est_age_ms: u64,
    violated: bool,
    present: bool,
}

fn tick() -> impl Strategy<Value = Tick> {
    (
        prop_oneof![8 => 1_000_000i64..20_000_000, 1 => -5_000_000i64..0, 1 => 20_000_000i64..500_000_000],
        (-1.5f64..1.5, -0.5f64..0.5, -0.5f64..4.0),
        prop_oneof![8 => 1e-6f64..1e-3, 1 => 1e-3f64..0.1],
        prop_oneof![8 => 0u64..100, 1 => 0u64..2000],
        prop_oneof![8 => 0u64..20, 1 => 0u64..500],
        proptest::bool::weighted(0.05),
        proptest::bool::weighted(0.97),
    )
        .prop_map(|(dt_ns, p, sigma2, meas_age_ms, est_age_ms, violated, present)| Tick {
            dt_ns,
            p,
            sigma2,
            meas_age_ms,
            est_age_ms,
            violated,
            present,
        })
}

fn estimate_at(now: Timestamp, t: &Tick) -> TargetEstimate {
    TargetEstimate {
        stamp: now.saturating_add(TimeDelta::from_millis(-(t.est_age_ms as i64))),
        position_m: Point3::new(t.p.0, t.p.1, t.p.2),
        velocity_m_s: Vector3::zeros(),
        covariance: Matrix6::identity() * t.sigma2,
        last_measurement: Some(now.saturating_add(TimeDelta::from_millis(-(t.meas_age_ms as i64)))),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The twist never exceeds its saturation limits; lateral speed is always zero; the
    /// change per step obeys the acceleration limits except for a drop to zero on a stop.
    #[test]
    fn aam_twist_within_limits(ticks in proptest::collection::vec(tick(), 1..200)) {
        let mut ctl = aam();
        let c = *ctl.config();
        let mut now = Timestamp::from_nanos(10_000_000_000);
        let mut prev_twist = ctl.last_twist();
        let mut prev_now: Option<Timestamp> = None;
        for t in &ticks {
            now = now.saturating_add(TimeDelta::from_nanos(t.dt_ns));
            let est = estimate_at(now, t);
            let out = ctl.step(now, t.present.then_some(&est), SafetyCheck::violated_if(t.violated));
            let tw = out.twist;
            prop_assert!(tw.is_finite());
            prop_assert_eq!(tw.vy_m_s, 0.0);
            prop_assert!(tw.vx_m_s <= c.max_forward_m_s + 1e-12 && tw.vx_m_s >= -c.max_reverse_m_s - 1e-12);
            prop_assert!(tw.yaw_rate_rad_s.abs() <= c.max_yaw_rate_rad_s + 1e-12);
            if let AamMode::SafeStop(_) = out.mode {
                prop_assert!(tw.is_zero());
            } else {
                let dt = match prev_now {
                    Some(p) => now.checked_since(p).unwrap().min(c.max_step),
                    None => c.nominal_step,
                }
                .as_secs_f64();
                prop_assert!((tw.vx_m_s - prev_twist.vx_m_s).abs() <= c.max_forward_accel_m_s2 * dt + 1e-12);
                prop_assert!((tw.yaw_rate_rad_s - prev_twist.yaw_rate_rad_s).abs() <= c.max_yaw_accel_rad_s2 * dt + 1e-12);
            }
            if out.mode == AamMode::Ready {
                prop_assert!(out.errors.is_some());
            }
            if !matches!(out.mode, AamMode::SafeStop(SafeStopReason::ClockNotMonotonic)) {
                prev_now = Some(now);
            }
            prev_twist = tw;
        }
    }

    /// Whatever happened before, a stale or uncertain estimate stops the base at once.
    #[test]
    fn stale_or_uncertain_always_stops(
        history in proptest::collection::vec(tick(), 0..50),
        p in (-0.5f64..0.5, -0.3f64..0.3, 0.5f64..3.0),
        which in 0u8..3,
        excess in 1.0001f64..100.0,
    ) {
        let mut ctl = aam();
        let c = *ctl.config();
        let mut now = Timestamp::from_nanos(10_000_000_000);
        for t in &history {
            now = now.saturating_add(TimeDelta::from_nanos(t.dt_ns.max(1)));
            let est = estimate_at(now, t);
            ctl.step(now, t.present.then_some(&est), SafetyCheck::violated_if(t.violated));
        }
        now = now.saturating_add(TimeDelta::from_millis(5));
        let mut est = TargetEstimate {
            stamp: now,
            position_m: Point3::new(p.0, p.1, p.2),
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-5,
            last_measurement: Some(now),
        };
        let expected = match which {
            0 => {
                let age = (c.measurement_timeout.as_nanos() as f64 * excess) as i64 + 1;
                est.last_measurement = Some(now.saturating_add(TimeDelta::from_nanos(-age)));
                SafeStopReason::MeasurementTimeout
            }
            1 => {
                est.covariance = Matrix6::identity() * (c.max_position_variance_m2 / 3.0 * excess);
                SafeStopReason::Uncertain
            }
            _ => {
                let age = (c.estimate_timeout.as_nanos() as f64 * excess) as i64 + 1;
                est.stamp = now.saturating_add(TimeDelta::from_nanos(-age));
                SafeStopReason::EstimateStale
            }
        };
        let out = ctl.step(now, Some(&est), SafetyCheck::Clear);
        prop_assert_eq!(out.mode, AamMode::SafeStop(expected));
        prop_assert!(out.twist.is_zero());
    }
}

#[cfg(feature = "serde")]
mod serde_round_trip {
    use super::*;
    use tonav_control::{StepOverrides, SubgoalConfig};

    fn round_trip<T>(value: &T) -> T
    where
        T: serde::Serialize + serde::de::DeserializeOwned,
    {
        let json = serde_json::to_string(value).unwrap();
        serde_json::from_str(&json).unwrap()
    }

    #[test]
    fn configurations_round_trip_through_json() {
        let aam = AamConfig {
            stand_off_m: 0.5,
            ..AamConfig::default()
        };
        assert_eq!(round_trip(&aam), aam);
        let sub = SubgoalConfig::default();
        assert_eq!(round_trip(&sub), sub);
        let ov = StepOverrides {
            tolerance: Some(0.01),
            timeout: Some(TimeDelta::from_millis(1500)),
        };
        assert_eq!(round_trip(&ov), ov);
        let gains = ImpedanceGains::<N>::paper_position_only();
        assert_eq!(round_trip(&gains), gains);
        assert_eq!(round_trip(&MitRanges::PIPER), MitRanges::PIPER);
        let vr = VelocityReferenceConfig::new(JointVector::<N>::repeat(2.0));
        assert_eq!(round_trip(&vr), vr);
        let mode = AamMode::SafeStop(SafeStopReason::Uncertain);
        assert_eq!(round_trip(&mode), mode);
        let alignment = NormalAlignment {
            lateral_motion: LateralMotion::Unavailable,
            desired_lateral_offset_m: 0.01,
            ..NormalAlignment::default()
        };
        assert_eq!(round_trip(&alignment), alignment);
        // A partial alignment section takes the defaults for the rest.
        let partial: NormalAlignment =
            serde_json::from_str(r#"{"ready_enter_lateral_m": 0.01}"#).unwrap();
        assert_eq!(partial.ready_enter_lateral_m, 0.01);
        assert_eq!(
            partial.ready_exit_lateral_m,
            NormalAlignment::default().ready_exit_lateral_m
        );
        let normal = NormalEstimate::new(Unit::new_unchecked(-Vector3::z()), true);
        assert_eq!(round_trip(&normal), normal);
    }

    /// An output recorded before the alignment existed (no `alignment` field) still
    /// loads, as `AlignmentStatus::Off`; a new one round-trips.
    #[test]
    fn outputs_load_with_and_without_the_alignment_status() {
        let old = r#"{"twist":{"vx_m_s":0.1,"vy_m_s":0.0,"yaw_rate_rad_s":-0.2},"mode":"Approach","errors":{"e_u":0.01,"e_d_m":0.5}}"#;
        let out: tonav_control::AamOutput = serde_json::from_str(old).unwrap();
        assert_eq!(out.alignment, AlignmentStatus::Off);
        assert_eq!(round_trip(&out), out);
        let active = tonav_control::AamOutput {
            alignment: AlignmentStatus::Active(tonav_control::AlignmentErrors {
                heading_rad: 0.1,
                lateral_m: -0.02,
                along_normal_m: 0.5,
            }),
            ..out
        };
        assert_eq!(round_trip(&active), active);
        #[cfg(feature = "qp")]
        {
            use tonav_control::{SafetyFilterConfig, SafetyVerdict, SolverFailure, StopReason};
            let cfg = SafetyFilterConfig::default();
            assert_eq!(round_trip(&cfg), cfg);
            let v = SafetyVerdict::Stopped(StopReason::SolverFailed(SolverFailure::MaxIterations));
            assert_eq!(round_trip(&v), v);
        }
    }
}

/// The two-error controller exactly as it was before the face-normal alignment (commit
/// d894e43), rebuilt on the public API: the reference that the alignment-off output must
/// equal bit for bit.
mod paper_reference {
    use nalgebra::{Point3, Vector3};
    use tonav_control::{AamConfig, AamErrors, AamMode, SafeStopReason, SafetyCheck};
    use tonav_core::{BaseTwist, CameraIntrinsics, Pose3, TargetEstimate, TimeDelta, Timestamp};

    pub(crate) struct PaperAam {
        c: AamConfig,
        k: CameraIntrinsics,
        yaw_sign: f64,
        mode: AamMode,
        last_now: Option<Timestamp>,
        last_twist: BaseTwist,
        dwell_since: Option<Timestamp>,
    }

    fn rate_limit(previous: f64, target: f64, max_change: f64) -> f64 {
        target.clamp(previous - max_change, previous + max_change)
    }

    impl PaperAam {
        pub(crate) fn new(c: AamConfig, k: CameraIntrinsics, base_from_camera: Pose3) -> Self {
            let lateral = (base_from_camera.rotation * Vector3::x()).y;
            Self {
                c,
                k,
                yaw_sign: if lateral > 0.0 { 1.0 } else { -1.0 },
                mode: AamMode::Align,
                last_now: None,
                last_twist: BaseTwist::ZERO,
                dwell_since: None,
            }
        }

        fn errors_for(&self, p: &Point3<f64>) -> Result<AamErrors, SafeStopReason> {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(SafeStopReason::NonFinite);
            }
            if p.z <= 0.0 {
                return Err(SafeStopReason::BehindCamera);
            }
            let uv = self.k.project(p).ok_or(SafeStopReason::BehindCamera)?;
            if !self.k.contains(&uv) {
                return Err(SafeStopReason::OutOfImage);
            }
            let half_w = f64::from(self.k.width()) / 2.0;
            Ok(AamErrors {
                e_u: (uv.x - half_w) / half_w,
                e_d_m: p.z - self.c.stand_off_m,
            })
        }

        fn perception(
            &self,
            now: Timestamp,
            est: Option<&TargetEstimate>,
        ) -> Result<AamErrors, SafeStopReason> {
            let c = &self.c;
            let est = est.ok_or(SafeStopReason::NoEstimate)?;
            let trace = est.position_variance_trace();
            if !trace.is_finite() || !est.velocity_m_s.iter().all(|v| v.is_finite()) {
                return Err(SafeStopReason::NonFinite);
            }
            match now.checked_since(est.stamp) {
                Some(age) if !age.is_negative() && age <= c.estimate_timeout => {}
                _ => return Err(SafeStopReason::EstimateStale),
            }
            let last = est.last_measurement.ok_or(SafeStopReason::NoMeasurement)?;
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

        fn stop(
            &mut self,
            r: SafeStopReason,
            e: Option<AamErrors>,
        ) -> (BaseTwist, AamMode, Option<AamErrors>) {
            self.mode = AamMode::SafeStop(r);
            self.dwell_since = None;
            self.last_twist = BaseTwist::ZERO;
            (BaseTwist::ZERO, self.mode, e)
        }

        pub(crate) fn step(
            &mut self,
            now: Timestamp,
            estimate: Option<&TargetEstimate>,
            safety: SafetyCheck,
        ) -> (BaseTwist, AamMode, Option<AamErrors>) {
            let c = self.c;
            let dt = match self.last_now {
                None => Some(c.nominal_step),
                Some(prev) => now.checked_since(prev).filter(|d| !d.is_negative()),
            };
            let Some(dt) = dt else {
                return self.stop(SafeStopReason::ClockNotMonotonic, None);
            };
            self.last_now = Some(now);
            let dt_s = dt.min(c.max_step).as_secs_f64();
            let errors = match self.perception(now, estimate) {
                Ok(e) => e,
                Err(r) => return self.stop(r, None),
            };
            if safety == SafetyCheck::Violated {
                return self.stop(SafeStopReason::SafetyViolation, Some(errors));
            }
            let (eu, ed) = (errors.e_u.abs(), errors.e_d_m.abs());
            self.mode = match self.mode {
                AamMode::SafeStop(_) => AamMode::Align,
                AamMode::Align if eu < c.align_exit_eu => AamMode::Approach,
                AamMode::Approach if eu > c.align_enter_eu => AamMode::Align,
                AamMode::Ready if eu > c.ready_exit_eu || ed > c.ready_exit_ed_m => {
                    AamMode::Approach
                }
                m => m,
            };
            if self.mode == AamMode::Approach {
                if eu < c.ready_enter_eu && ed < c.ready_enter_ed_m {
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
            let yaw_cmd = (self.yaw_sign * c.yaw_gain_rad_s * errors.e_u)
                .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s);
            let (vx_cmd, yaw_cmd) = match self.mode {
                AamMode::Align => (0.0, yaw_cmd),
                AamMode::Approach => {
                    let e = errors.e_d_m;
                    let brake = libm::sqrt(2.0 * c.max_forward_accel_m_s2 * e.abs());
                    let v = (c.forward_gain_1_s * e).clamp(-brake, brake);
                    (v.clamp(-c.max_reverse_m_s, c.max_forward_m_s), yaw_cmd)
                }
                AamMode::Ready | AamMode::SafeStop(_) => (0.0, 0.0),
            };
            let twist = BaseTwist {
                vx_m_s: rate_limit(
                    self.last_twist.vx_m_s,
                    vx_cmd,
                    c.max_forward_accel_m_s2 * dt_s,
                ),
                vy_m_s: 0.0,
                yaw_rate_rad_s: rate_limit(
                    self.last_twist.yaw_rate_rad_s,
                    yaw_cmd,
                    c.max_yaw_accel_rad_s2 * dt_s,
                ),
            };
            self.last_twist = twist;
            (twist, self.mode, Some(errors))
        }
    }
}

fn intrinsics() -> CameraIntrinsics {
    CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap()
}

fn aligned_aam(alignment: NormalAlignment) -> AamController {
    AamController::with_alignment(
        AamConfig::default(),
        alignment,
        intrinsics(),
        forward_camera(),
    )
    .unwrap()
}

/// A face normal in the camera frame: mostly facing the camera (turned by `yaw` about the
/// camera's vertical axis and tilted by `tilt`), sometimes anything, sometimes not
/// reliable, sometimes missing.
#[derive(Clone, Debug)]
struct NormalTick {
    yaw: f64,
    tilt: f64,
    any: Option<(f64, f64, f64)>,
    reliable: bool,
    present: bool,
}

fn normal_tick() -> impl Strategy<Value = NormalTick> {
    (
        -1.2f64..1.2,
        -0.3f64..0.3,
        proptest::option::weighted(0.1, (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)),
        proptest::bool::weighted(0.85),
        proptest::bool::weighted(0.95),
    )
        .prop_map(|(yaw, tilt, any, reliable, present)| NormalTick {
            yaw,
            tilt,
            any,
            reliable,
            present,
        })
}

fn normal_at(t: &NormalTick) -> Option<NormalEstimate> {
    let v = match t.any {
        Some((x, y, z)) => Vector3::new(x, y, z),
        // Towards the camera is -z; turn it about the camera's y (vertical) axis, tilt
        // it about x.
        None => {
            UnitQuaternion::from_euler_angles(t.tilt, t.yaw, 0.0) * Vector3::new(0.0, 0.0, -1.0)
        }
    };
    let n = Unit::try_new(v, 1e-6)?;
    t.present.then_some(NormalEstimate::new(n, t.reliable))
}

/// Ticks whose target mostly sits in view at approach distances, so that `Approach`
/// (and the lateral axis) is reached often.
fn approach_tick() -> impl Strategy<Value = Tick> {
    (tick(), -0.3f64..0.3, 0.3f64..2.5, any::<bool>()).prop_map(|(mut t, x, z, keep)| {
        if keep {
            t.p = (x, 0.0, z);
        }
        t
    })
}

/// A tick near the goal: the target and normal held at a per-case pose (`x_m`, `z_m`,
/// `yaw_rad` of the normal about the camera's vertical axis) with a little jitter, the
/// estimate mostly fresh and certain, the normal mostly reliable, so that `Ready` is
/// reached in many cases and missed in others.
fn near_goal(
    t: &Tick,
    nt: &NormalTick,
    (x_m, z_m, yaw_rad): (f64, f64, f64),
    clean: bool,
) -> (Tick, NormalTick) {
    let mut t = t.clone();
    let mut nt = nt.clone();
    t.p = (x_m + 0.002 * nt.tilt, 0.0, z_m + 0.002 * nt.yaw);
    nt.yaw = yaw_rad + 0.003 * nt.tilt;
    nt.tilt *= 0.01;
    nt.any = None;
    if clean {
        t.dt_ns = t.dt_ns.clamp(1_000_000, 20_000_000);
        t.sigma2 = 1e-5;
        t.meas_age_ms = 10;
        t.est_age_ms = 0;
        t.violated = false;
        t.present = true;
        nt.reliable = true;
        nt.present = true;
    }
    (t, nt)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// With the alignment on, whatever the normals: every axis within its saturation
    /// limit, the change per step within its acceleration limit (except the drop to zero
    /// of a safe stop), and lateral speed only from a reliable, usable normal: on a step
    /// without one, `|vy|` does not grow (it only ramps towards zero), and before the
    /// first usable normal it is exactly zero.
    #[test]
    fn aligned_twist_within_limits_and_no_lateral_motion_without_a_normal(
        ticks in proptest::collection::vec((approach_tick(), normal_tick()), 1..300),
    ) {
        let a = NormalAlignment::default();
        let mut ctl = aligned_aam(a);
        let c = *ctl.config();
        let mut now = Timestamp::from_nanos(10_000_000_000);
        let mut prev_twist = ctl.last_twist();
        let mut prev_now: Option<Timestamp> = None;
        let mut ever_active = false;
        for (t, nt) in &ticks {
            now = now.saturating_add(TimeDelta::from_nanos(t.dt_ns));
            let est = estimate_at(now, t);
            let normal = normal_at(nt);
            let out = ctl.step_with_normal(
                now,
                t.present.then_some(&est),
                normal.as_ref(),
                SafetyCheck::violated_if(t.violated),
            );
            let tw = out.twist;
            prop_assert!(tw.is_finite());
            prop_assert!(tw.vx_m_s <= c.max_forward_m_s + 1e-12 && tw.vx_m_s >= -c.max_reverse_m_s - 1e-12);
            prop_assert!(tw.yaw_rate_rad_s.abs() <= c.max_yaw_rate_rad_s + 1e-12);
            prop_assert!(tw.vy_m_s.abs() <= a.max_lateral_m_s + 1e-12);
            let usable = matches!(out.alignment, AlignmentStatus::Active(_));
            if usable {
                prop_assert!(normal.is_some_and(|n| n.reliable));
            }
            ever_active |= usable;
            if !ever_active {
                prop_assert_eq!(tw.vy_m_s, 0.0);
            }
            if let AamMode::SafeStop(_) = out.mode {
                prop_assert!(tw.is_zero());
            } else {
                let dt = match prev_now {
                    Some(p) => now.checked_since(p).unwrap().min(c.max_step),
                    None => c.nominal_step,
                }
                .as_secs_f64();
                prop_assert!((tw.vx_m_s - prev_twist.vx_m_s).abs() <= c.max_forward_accel_m_s2 * dt + 1e-12);
                prop_assert!((tw.yaw_rate_rad_s - prev_twist.yaw_rate_rad_s).abs() <= c.max_yaw_accel_rad_s2 * dt + 1e-12);
                prop_assert!((tw.vy_m_s - prev_twist.vy_m_s).abs() <= a.max_lateral_accel_m_s2 * dt + 1e-12);
                if !usable || out.mode != AamMode::Approach {
                    // Lateral command zero: the speed only decays, never changes sign.
                    prop_assert!(tw.vy_m_s.abs() <= prev_twist.vy_m_s.abs());
                    prop_assert!(tw.vy_m_s * prev_twist.vy_m_s >= 0.0);
                }
            }
            if out.mode == AamMode::Ready && prev_twist.vy_m_s == 0.0 {
                prop_assert_eq!(tw.vy_m_s, 0.0);
            }
            if !matches!(out.mode, AamMode::SafeStop(SafeStopReason::ClockNotMonotonic)) {
                prev_now = Some(now);
            }
            prev_twist = tw;
        }
    }

    /// `Ready` with the alignment on is only entered from a step whose reliable normal
    /// puts the heading and lateral errors inside their entry tolerances (ticks near the
    /// goal, so that `Ready` is often reached).
    #[test]
    fn aligned_ready_needs_heading_and_lateral(
        pose in (-0.012f64..0.012, 0.42f64..0.46, -0.06f64..0.06),
        withheld in proptest::bool::weighted(0.25),
        ticks in proptest::collection::vec((tick(), normal_tick(), proptest::bool::weighted(0.99)), 1..400),
    ) {
        let a = NormalAlignment::default();
        let mut ctl = aligned_aam(a);
        let mut now = Timestamp::from_nanos(10_000_000_000);
        let mut prev_mode = ctl.mode();
        for (t, nt, clean) in &ticks {
            let (t, mut nt) = near_goal(t, nt, pose, *clean);
            // In some cases the normal is never reliable (the filter has not converged).
            nt.reliable &= !withheld;
            now = now.saturating_add(TimeDelta::from_nanos(t.dt_ns));
            let est = estimate_at(now, &t);
            let out = ctl.step_with_normal(now, t.present.then_some(&est), normal_at(&nt).as_ref(), SafetyCheck::violated_if(t.violated));
            if out.mode == AamMode::Ready && prev_mode != AamMode::Ready {
                let e = out.alignment.errors().copied();
                prop_assert!(e.is_some(), "entered Ready with {:?}", out.alignment);
                let e = e.unwrap();
                prop_assert!(e.heading_rad.abs() < a.ready_enter_heading_rad);
                prop_assert!(e.lateral_m.abs() < a.ready_enter_lateral_m);
            }
            prev_mode = out.mode;
        }
    }

    /// Without an alignment, and with one for a base without a lateral axis, the output
    /// (twist, mode, errors) equals the pre-alignment controller's bit for bit, whatever
    /// normal is passed.
    #[test]
    fn alignment_off_equals_the_paper_controller(
        ticks in proptest::collection::vec((tick(), normal_tick()), 1..200),
    ) {
        let mut reference = paper_reference::PaperAam::new(AamConfig::default(), intrinsics(), forward_camera());
        let mut reference_b = paper_reference::PaperAam::new(AamConfig::default(), intrinsics(), forward_camera());
        let mut off = aam();
        let mut plain = aam();
        let mut no_axis = aligned_aam(NormalAlignment {
            lateral_motion: LateralMotion::Unavailable,
            ..NormalAlignment::default()
        });
        let mut now = Timestamp::from_nanos(10_000_000_000);
        for (t, nt) in &ticks {
            now = now.saturating_add(TimeDelta::from_nanos(t.dt_ns));
            let est = estimate_at(now, t);
            let est = t.present.then_some(&est);
            let normal = normal_at(nt);
            let safety = SafetyCheck::violated_if(t.violated);
            let want = reference.step(now, est, safety);
            let _ = reference_b.step(now, est, safety);
            let got = off.step_with_normal(now, est, normal.as_ref(), safety);
            prop_assert_eq!((got.twist, got.mode, got.errors), want);
            prop_assert_eq!(got.alignment, AlignmentStatus::Off);
            let got_plain = plain.step(now, est, safety);
            prop_assert_eq!(got_plain, got);
            let got = no_axis.step_with_normal(now, est, normal.as_ref(), safety);
            prop_assert_eq!((got.twist, got.mode, got.errors), want);
            prop_assert!(matches!(got.alignment, AlignmentStatus::NoLateralAxis | AlignmentStatus::Off));
        }
    }
}
