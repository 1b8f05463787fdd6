//! Proves the control-rate paths allocate nothing: the counting global allocator of
//! `tonav-testkit` wraps the system one, and each hot call (including its error and
//! safe-stop paths) must leave the count unchanged. One test function, so no other test
//! thread allocates meanwhile.
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use tonav_control::{
    AamConfig, AamController, ImpedanceController, ImpedanceGains, ImpedanceReference, MitRanges,
    NormalAlignment, NormalEstimate, SafetyCheck, SubgoalConfig, SubgoalExecutor,
    VelocityReference, VelocityReferenceConfig,
};
use tonav_core::{
    CameraIntrinsics, JointLimits, JointState, JointVector, NavStep, TargetEstimate, Timestamp,
};

use tonav_testkit::count_allocations as count;

#[test]
fn control_rate_paths_do_not_allocate() {
    // The counter itself works: a Vec allocates.
    assert!(
        tonav_testkit::counter_self_check() >= 1,
        "the counting allocator missed an allocation"
    );

    // Impedance: torque, driver commands, and the non-finite error path.
    let ctl = ImpedanceController::new(
        ImpedanceGains::paper(),
        JointLimits::piper(),
        MitRanges::PIPER,
    )
    .unwrap();
    let q = JointVector::<6>::from([0.1, 1.0, -1.0, 0.2, -0.3, 0.4]);
    let mut state = JointState::at_rest(Timestamp::ZERO, q);
    let reference = ImpedanceReference::hold(q + JointVector::repeat(0.5));
    let (out, n) = count(|| ctl.torque(&reference, &state));
    assert!(out.is_ok());
    assert_eq!(n, 0, "torque allocated");
    let (out, n) = count(|| ctl.mit_commands(&reference));
    assert!(out.is_ok());
    assert_eq!(n, 0, "mit_commands allocated");
    state.velocity_rad_s[2] = f64::NAN;
    let (out, n) = count(|| ctl.torque(&reference, &state));
    assert!(out.is_err());
    assert_eq!(n, 0, "torque error path allocated");

    // Velocity reference: first sample, differences, clip, time going backwards.
    let mut est =
        VelocityReference::new(VelocityReferenceConfig::new(JointVector::<6>::repeat(3.0)))
            .unwrap();
    let (_, n) = count(|| {
        let mut ok = 0;
        for k in 1..100u64 {
            let t = Timestamp::from_nanos(k * 4_545_455);
            ok += usize::from(est.update(t, &(q * (k as f64))).is_ok());
        }
        ok += usize::from(est.update(Timestamp::from_nanos(1), &q).is_ok());
        ok
    });
    assert_eq!(n, 0, "velocity reference allocated");

    // AAM: normal steps and a safe stop.
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    let mut aam = AamController::new(
        AamConfig::default(),
        k,
        Isometry3::from_parts(Translation3::identity(), rot),
    )
    .unwrap();
    let (modes, n) = count(|| {
        let mut last = None;
        for i in 1..200u64 {
            let now = Timestamp::from_nanos(1_000_000_000 + i * 4_545_455);
            let est = TargetEstimate {
                stamp: now,
                position_m: Point3::new(0.2, 0.0, 1.5),
                velocity_m_s: Vector3::zeros(),
                covariance: Matrix6::identity() * if i % 50 == 0 { 1.0 } else { 1e-4 },
                last_measurement: Some(now),
            };
            last = Some(aam.step(now, Some(&est), SafetyCheck::Clear).mode);
        }
        last
    });
    assert!(modes.is_some());
    assert_eq!(n, 0, "AAM step allocated");

    // AAM with the face-normal alignment: reliable, unreliable, missing and unusable
    // normals, and a safe stop.
    let mut aligned = AamController::with_alignment(
        AamConfig::default(),
        NormalAlignment::default(),
        k,
        Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot),
    )
    .unwrap();
    let facing = NormalEstimate::new(
        Unit::try_new(Vector3::new(0.3, 0.0, -0.95), 1e-9).unwrap(),
        true,
    );
    let table_top = NormalEstimate::new(Unit::new_unchecked(-Vector3::y()), true);
    let (lateral, n) = count(|| {
        let mut lateral = 0.0f64;
        for i in 1..400u64 {
            let now = Timestamp::from_nanos(1_000_000_000 + i * 4_545_455);
            let est = TargetEstimate {
                stamp: now,
                position_m: Point3::new(0.02, 0.0, 1.5),
                velocity_m_s: Vector3::zeros(),
                covariance: Matrix6::identity() * if i % 97 == 0 { 1.0 } else { 1e-4 },
                last_measurement: Some(now),
            };
            let normal = match i % 10 {
                0 => None,
                1 => Some(NormalEstimate {
                    reliable: false,
                    ..facing
                }),
                2 => Some(table_top),
                _ => Some(facing),
            };
            let out =
                aligned.step_with_normal(now, Some(&est), normal.as_ref(), SafetyCheck::Clear);
            lateral = lateral.max(out.twist.vy_m_s.abs());
        }
        lateral
    });
    assert!(lateral > 0.0, "the lateral axis was never exercised");
    assert_eq!(n, 0, "aligned AAM step allocated");

    // Sub-goal executor: start and update.
    let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
    let odom = Isometry3::identity();
    let (_, n) = count(|| {
        let started = exec.start(NavStep::Turn { radians: 1.0 }, Timestamp::ZERO, &odom);
        let mut ok = usize::from(started.is_ok());
        for i in 1..100u64 {
            ok += usize::from(
                exec.update(Timestamp::from_nanos(i * 10_000_000), &odom)
                    .is_ok(),
            );
        }
        ok
    });
    assert_eq!(n, 0, "sub-goal executor allocated");
}
