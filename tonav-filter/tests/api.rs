//! Behaviour of the public API: configuration errors, health, projection, snapshots,
//! the mask helper, f32, and the lag of the paper's transform-only mode.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point2, Point3, Translation3, UnitQuaternion, Vector3,
};
use tonav_filter::core_types::{
    CameraIntrinsics, CameraMotion, MaskObservation, TimeDelta, Timestamp,
};
use tonav_filter::{
    DelayMode, EgoMotionKf, EstimatorSnapshot, FilterConfig, FilterError, GateOutcome,
    PointObservation,
};

fn t(ms: u64) -> Timestamp {
    Timestamp::from_millis(ms).unwrap()
}

#[test]
fn config_errors_name_the_field() {
    let bad = FilterConfig::<f64> {
        accel_psd_m2_s3: -1.0,
        ..FilterConfig::default()
    };
    assert!(matches!(
        EgoMotionKf::<f64, 8, 2>::with_capacities(bad, t(0)),
        Err(FilterError::OutOfRange {
            what: "accel_psd_m2_s3",
            ..
        })
    ));
    let bad = FilterConfig::<f64> {
        initial_velocity_std_m_s: f64::NAN,
        ..FilterConfig::default()
    };
    assert!(matches!(
        EgoMotionKf::<f64, 8, 2>::with_capacities(bad, t(0)),
        Err(FilterError::NotFinite {
            what: "initial_velocity_std_m_s",
            ..
        })
    ));
    let bad = FilterConfig::<f64> {
        gate_probability: Some(1.0),
        ..FilterConfig::default()
    };
    assert!(matches!(
        EgoMotionKf::<f64, 8, 2>::with_capacities(bad, t(0)),
        Err(FilterError::OutOfRange {
            what: "gate probability",
            ..
        })
    ));
    assert!(matches!(
        EgoMotionKf::<f64, 1, 2>::with_capacities(FilterConfig::default(), t(0)),
        Err(FilterError::CapacityTooSmall { .. })
    ));
    let replay = FilterConfig::default().with_delay_mode(DelayMode::Replay);
    assert!(matches!(
        EgoMotionKf::<f64, 8, 0>::with_capacities(replay, t(0)),
        Err(FilterError::CapacityTooSmall { .. })
    ));
    // The default gate is the 0.999 quantile of chi-square(3).
    let kf = EgoMotionKf::<f64, 8, 2>::with_capacities(FilterConfig::default(), t(0)).unwrap();
    assert!((kf.gate_threshold().unwrap() - 16.266_236_196_238_13).abs() < 1e-9);
}

#[test]
fn health_follows_age_and_covariance() {
    let config = FilterConfig::<f64>::default();
    let mut kf: EgoMotionKf<f64, 32, 4> = EgoMotionKf::with_capacities(config, t(1000)).unwrap();
    assert!(!kf.is_reliable(t(1000)));
    assert!(!kf.health(t(1000)).has_target);
    // A precise first fix: reliable at once.
    let obs = PointObservation::isotropic(t(1000), Point3::new(0.0, 0.0, 2.0), 0.01).unwrap();
    assert_eq!(kf.update(&obs).unwrap(), GateOutcome::Initialised);
    assert!(kf.is_reliable(t(1000)));
    // Older than max_measurement_age_s (0.5 s): unreliable.
    assert!(kf.is_reliable(t(1500)));
    assert!(!kf.is_reliable(t(1501)));
    let h = kf.health(t(1200));
    assert_eq!(h.measurement_age, Some(TimeDelta::from_millis(200)));
    assert!((h.position_trace_m2.unwrap() - 3e-4).abs() < 1e-12);
    // A vague first fix: too uncertain (trace 0.03 m^2 is the default limit).
    let mut vague: EgoMotionKf<f64, 32, 4> = EgoMotionKf::with_capacities(config, t(1000)).unwrap();
    let obs = PointObservation::isotropic(t(1000), Point3::new(0.0, 0.0, 2.0), 0.2).unwrap();
    assert!(vague.update(&obs).unwrap().is_fused());
    assert!(!vague.is_reliable(t(1000)));
    // Forgetting the target makes it unreliable again.
    kf.clear_target();
    assert!(!kf.has_target() && !kf.is_reliable(t(1000)));
}

#[test]
fn projection_helpers_use_the_filtered_position() {
    let k = CameraIntrinsics::new(600.0, 610.0, 320.0, 240.0, 640, 480).unwrap();
    let mut kf: EgoMotionKf<f64, 8, 2> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(0)).unwrap();
    assert_eq!(kf.projected_pixel(&k), None);
    let p = Point3::new(0.2, -0.1, 2.5);
    assert!(
        kf.update(&PointObservation::isotropic(t(0), p, 0.01).unwrap())
            .unwrap()
            .is_fused()
    );

    assert_eq!(kf.depth_m(), Some(2.5));
    assert_eq!(kf.projected_pixel(&k), k.project(&p));
    let uv = kf.projected_pixel(&k).unwrap();
    assert!((uv - Point2::new(320.0 + 600.0 * 0.08, 240.0 - 610.0 * 0.04)).norm() < 1e-9);
    let est = kf.estimate().unwrap();
    assert_eq!(est.position_m, p);
    assert_eq!(est.last_measurement, Some(t(0)));
    assert_eq!(est.covariance, kf.covariance().unwrap());
}

#[test]
fn snapshot_restores_the_estimate() {
    let mut kf: EgoMotionKf<f64, 8, 2> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(0)).unwrap();
    assert!(kf.snapshot().is_none());
    assert!(
        kf.update(&PointObservation::isotropic(t(0), Point3::new(0.1, 0.0, 2.0), 0.02).unwrap())
            .unwrap()
            .is_fused()
    );

    kf.predict(t(5), &CameraMotion::identity()).unwrap();
    let snap = kf.snapshot().unwrap();
    for mode in [DelayMode::Exact, DelayMode::Replay] {
        let config = FilterConfig::default().with_delay_mode(mode);
        let restored: EgoMotionKf<f64, 8, 2> = EgoMotionKf::from_snapshot(config, &snap).unwrap();
        assert_eq!(restored.now(), t(5));
        assert_eq!(restored.snapshot(), Some(snap));
        // Nothing older than the snapshot can be fused after a restore.
        let mut restored = restored;
        let old = PointObservation::isotropic(t(4), Point3::new(0.1, 0.0, 2.0), 0.02).unwrap();
        assert!(matches!(
            restored.update(&old),
            Err(FilterError::ObservationTooOld { .. })
        ));
    }
    let mut bad = snap;
    bad.covariance[(0, 1)] += 1e-3;
    assert!(matches!(
        EgoMotionKf::<f64, 8, 2>::from_snapshot(FilterConfig::default(), &bad),
        Err(FilterError::NotSymmetric { .. })
    ));
    bad.covariance = -Matrix6::identity();
    assert!(matches!(
        EgoMotionKf::<f64, 8, 2>::from_snapshot(FilterConfig::default(), &bad),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
}

#[cfg(feature = "serde")]
#[test]
fn snapshot_and_config_round_trip_through_json() {
    let mut kf: EgoMotionKf<f64, 8, 2> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(0)).unwrap();
    assert!(
        kf.update(&PointObservation::isotropic(t(0), Point3::new(0.1, 0.0, 2.0), 0.02).unwrap())
            .unwrap()
            .is_fused()
    );

    let snap = kf.snapshot().unwrap();
    let json = serde_json::to_string(&snap).unwrap();
    let back: EstimatorSnapshot<f64> = serde_json::from_str(&json).unwrap();
    assert_eq!(back, snap);
    let config = FilterConfig::<f32>::default().with_delay_mode(DelayMode::Replay);
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(
        serde_json::from_str::<FilterConfig<f32>>(&json).unwrap(),
        config
    );
}

#[test]
fn mask_observation_covariance_follows_the_back_projection() {
    let k = CameraIntrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
    let pixel = Point2::new(420.0, 240.0);
    let mask = MaskObservation {
        pixel,
        depth_m: 2.0,
        point_camera: k.back_project(&pixel, 2.0).unwrap(),
        mask_pixels: 100,
        valid_depth_pixels: 90,
    };
    let obs = PointObservation::from_mask(t(0), &mask, &k, 2.0, 0.03).unwrap();
    assert_eq!(obs.point_m, mask.point_camera);
    let c = obs.covariance_m2;
    // x = (u - cx) Z / fx: var = (Z/fx)^2 su^2 + ((u - cx)/fx)^2 sZ^2.
    let sx = (2.0f64 / 500.0 * 2.0).powi(2) + (100.0f64 / 500.0 * 0.03).powi(2);
    assert!((c[(0, 0)] - sx).abs() < 1e-15);
    assert!((c[(1, 1)] - (2.0f64 / 500.0 * 2.0).powi(2)).abs() < 1e-15);
    assert!((c[(2, 2)] - 0.03f64.powi(2)).abs() < 1e-15);
    assert!((c[(0, 2)] - 0.2 * 0.03f64.powi(2)).abs() < 1e-15);
    assert!(PointObservation::from_mask(t(0), &mask, &k, 0.0, 0.03).is_err());
}

#[test]
fn predict_rejects_time_that_does_not_advance() {
    let mut kf: EgoMotionKf<f64, 8, 2> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(10)).unwrap();
    assert!(matches!(
        kf.predict(t(10), &CameraMotion::identity()),
        Err(FilterError::TimeNotIncreasing { .. })
    ));
    assert!(matches!(
        kf.predict(t(9), &CameraMotion::identity()),
        Err(FilterError::TimeNotIncreasing { .. })
    ));
    assert_eq!(kf.now(), t(10));
}

#[test]
fn observation_older_than_the_history_is_too_old() {
    let mut kf: EgoMotionKf<f64, 4, 2> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(0)).unwrap();
    for n in 1..=10 {
        kf.predict(t(n * 5), &CameraMotion::identity()).unwrap();
    }
    // Four ticks kept: 35, 40, 45, 50 ms.
    assert_eq!(kf.oldest_usable_capture(), t(35));
    let obs = |ms| PointObservation::isotropic(t(ms), Point3::new(0.0, 0.0, 1.0), 0.01).unwrap();
    assert_eq!(
        kf.update(&obs(34)),
        Err(FilterError::ObservationTooOld {
            capture: t(34),
            oldest: t(35)
        })
    );
    assert_eq!(
        kf.update(&obs(51)),
        Err(FilterError::ObservationFromFuture {
            capture: t(51),
            now: t(50)
        })
    );
    assert_eq!(kf.update(&obs(35)), Ok(GateOutcome::Initialised));
}

/// Regression for the paper's model: transforming a delayed point into the current
/// frame but updating with `H = [I, 0]` leaves the estimate `v Δ` behind a moving
/// target; `Exact` does not lag.
#[test]
fn paper_transform_mode_lags_by_velocity_times_delay() {
    let v = Vector3::new(0.5, 0.0, 0.0); // m/s, target in a static camera's frame
    let delay_ticks = 20u64; // 100 ms at 200 Hz
    let run = |mode: DelayMode| {
        let config = FilterConfig {
            gate_probability: None,
            ..FilterConfig::default()
        }
        .with_delay_mode(mode);
        let mut kf: EgoMotionKf<f64, 64, 8> = EgoMotionKf::with_capacities(config, t(0)).unwrap();
        for n in 1..=2000u64 {
            kf.predict(t(n * 5), &CameraMotion::identity()).unwrap();
            if n % 6 == 0 && n > delay_ticks {
                let capture_ms = (n - delay_ticks) * 5;
                let at_capture = Point3::from(v * (capture_ms as f64 * 1e-3));
                assert!(
                    kf.update(
                        &PointObservation::isotropic(t(capture_ms), at_capture, 0.005).unwrap()
                    )
                    .unwrap()
                    .is_fused()
                );
            }
        }
        let truth = v * 10.0;
        kf.position().unwrap().coords - truth
    };
    let lag = run(DelayMode::Transform);
    assert!((lag.x + 0.05).abs() < 0.005, "Transform lag {lag}"); // -v * 0.1 s
    let exact = run(DelayMode::Exact);
    assert!(exact.norm() < 1e-3, "Exact error {exact}");
    let replay = run(DelayMode::Replay);
    assert!(replay.norm() < 1e-3, "Replay error {replay}");
}

#[test]
fn f32_filter_tracks_a_moving_camera() {
    let mut kf: EgoMotionKf<f32, 64, 8> =
        EgoMotionKf::with_capacities(FilterConfig::default(), t(0)).unwrap();
    let step = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -0.002),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.003, 0.0)),
    );
    let mut target = Point3::new(0.3f32, 0.0, 3.0);
    let mut history = vec![target];
    for n in 1..=600u64 {
        target = step * target;
        history.push(target);
        kf.predict(
            t(n * 5),
            &CameraMotion {
                current_from_previous: step,
            },
        )
        .unwrap();
        if n % 6 == 0 && n > 10 {
            let k = (n - 10) as usize;
            let obs = PointObservation::new(
                t(k as u64 * 5),
                history[k],
                Matrix3::from_diagonal_element(1e-4),
            )
            .unwrap();
            assert!(kf.update(&obs).unwrap().is_fused());
        }
    }
    assert!((kf.position().unwrap() - target).norm() < 5e-3);
}

#[test]
fn replay_refuses_captures_it_could_not_replay_exactly() {
    let config = FilterConfig {
        gate_probability: None,
        ..FilterConfig::default()
    }
    .with_delay_mode(DelayMode::Replay);
    let mut small: EgoMotionKf<f64, 64, 2> = EgoMotionKf::with_capacities(config, t(0)).unwrap();
    let mut large: EgoMotionKf<f64, 64, 8> = EgoMotionKf::with_capacities(config, t(0)).unwrap();
    let obs = |ms: u64| {
        PointObservation::isotropic(t(ms), Point3::new(0.01 * ms as f64, 0.0, 2.0), 0.01).unwrap()
    };
    for n in 1..=40u64 {
        small.predict(t(n * 5), &CameraMotion::identity()).unwrap();
        large.predict(t(n * 5), &CameraMotion::identity()).unwrap();
        if n % 10 == 0 {
            assert!(small.update(&obs(n * 5)).unwrap().is_fused());
            assert!(large.update(&obs(n * 5)).unwrap().is_fused());
        }
    }
    // Four fused (50..200 ms), two kept: the one at 100 ms was dropped last, so replays
    // may start at 100 ms, not before.
    assert_eq!(small.oldest_usable_capture(), t(100));
    assert_eq!(large.oldest_usable_capture(), t(0));
    let late = obs(120);
    assert!(small.update(&late).unwrap().is_fused());
    assert!(large.update(&late).unwrap().is_fused());
    assert_eq!(small.position(), large.position());
    assert_eq!(small.covariance(), large.covariance());
    // The store still holds the two newest (150, 200 ms): the one at 120 ms was fused
    // exactly but not kept, so the floor is now 120 ms.
    assert_eq!(small.oldest_usable_capture(), t(120));
    let before = small.clone();
    assert!(matches!(
        small.update(&obs(95)),
        Err(FilterError::ObservationTooOld { oldest, .. }) if oldest == t(120)
    ));
    assert_eq!(small, before);
}
