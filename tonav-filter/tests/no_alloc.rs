//! The estimator never allocates: predict, update (every mode, accepted, gated out,
//! rejected with an error), replay and the accessors, counted by the global allocator of
//! `tonav-testkit`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use tonav_filter::core_types::{CameraIntrinsics, CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{
    DelayMode, EgoMotionKf, FaceNormalConfig, FaceNormalKf, FilterConfig, NormalObservation,
    PlaneFitConfig, PlaneFitter, PointObservation, RobustLoss,
};

// Only this thread's allocations: the tests of this binary run in parallel.
use tonav_testkit::count_thread_allocations as count;

fn workout(mode: DelayMode) -> f64 {
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    let config = FilterConfig::default().with_delay_mode(mode);
    let start = Timestamp::from_millis(1).unwrap();
    let mut kf: EgoMotionKf<f64, 64, 8> = EgoMotionKf::with_capacities(config, start).unwrap();
    let step = CameraMotion {
        current_from_previous: Isometry3::from_parts(
            Translation3::new(0.001, 0.0, -0.002),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.002, 0.0)),
        ),
    };
    let mut target = Point3::new(0.1, 0.0, 2.0);
    let mut now = start;
    let mut sum = 0.0;
    for n in 1..400u32 {
        now = now.checked_add(TimeDelta::from_millis(5)).unwrap();
        kf.predict(now, &step).unwrap();
        target = step.current_from_previous * target;
        if n % 6 == 0 && n > 20 {
            let capture = now.checked_sub(TimeDelta::from_millis(40)).unwrap();
            let obs = PointObservation::isotropic(capture, target, 0.01).unwrap();
            let _ = kf.update(&obs).unwrap();
            // Gated out, too old, from the future, invalid: values and errors, no heap.
            let far = PointObservation::isotropic(capture, target + Vector3::x() * 9.0, 0.01);
            let _ = kf.update(&far.unwrap());
            let _ = kf.update(&PointObservation::isotropic(start, target, 0.01).unwrap());
            let future = now.checked_add(TimeDelta::from_millis(1)).unwrap();
            let _ = kf.update(&PointObservation::isotropic(future, target, 0.01).unwrap());
            let _ = kf.predict(now, &step);
        }
        if let Some(uv) = kf.projected_pixel(&k) {
            sum += uv.x;
        }
        sum += kf.health(now).position_trace_m2.unwrap_or(0.0);
        if let Some(e) = kf.estimate() {
            sum += e.position_m.z;
        }
    }
    sum
}

#[test]
fn no_heap_allocation_in_any_mode() {
    for mode in [
        DelayMode::Uncompensated,
        DelayMode::Transform,
        DelayMode::Exact,
        DelayMode::Replay,
    ] {
        let (sum, allocations) = count(|| workout(mode));
        assert!(sum.is_finite());
        assert_eq!(allocations, 0, "{mode:?} allocated {allocations} times");
    }
}

/// Plane fits (both losses, every error) and the face-normal filter (predict, delayed
/// update, gated out, errors, accessors) on a stack buffer of points.
fn face_normal_workout() -> f64 {
    let mut sum = 0.0;
    let mut points = [Point3::origin(); 256];
    let fill = |points: &mut [Point3<f64>; 256], yaw: f64| {
        for (i, p) in points.iter_mut().enumerate() {
            let (a, b) = ((i % 16) as f64 / 15.0 - 0.5, (i / 16) as f64 / 15.0 - 0.5);
            let wobble = 0.002 * ((i * 7919) % 13) as f64 / 13.0;
            *p = Point3::new(
                0.3 * a * yaw.cos(),
                0.2 * b,
                1.2 + 0.3 * a * yaw.sin() + wobble,
            );
            if i % 7 == 0 {
                p.z += 0.4;
            }
        }
    };
    let tukey = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
    let huber = PlaneFitter::new(PlaneFitConfig {
        loss: RobustLoss::huber(),
        ..PlaneFitConfig::default()
    })
    .unwrap();
    let start = Timestamp::from_millis(1).unwrap();
    let mut kf: FaceNormalKf<f64, 64> =
        FaceNormalKf::with_capacity(FaceNormalConfig::default(), start).unwrap();
    let step = CameraMotion {
        current_from_previous: Isometry3::from_parts(
            Translation3::new(0.001, 0.0, -0.002),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.002, 0.0)),
        ),
    };
    let mut now = start;
    let mut yaw = 0.3;
    for n in 1..200u32 {
        now = now.checked_add(TimeDelta::from_millis(5)).unwrap();
        kf.predict(now, &step).unwrap();
        yaw -= 0.002;
        if n % 6 == 0 && n > 20 {
            fill(&mut points, yaw);
            let fit = tukey.fit(&mut points).unwrap();
            sum += huber.fit(&mut points).unwrap().distance_m;
            let capture = now.checked_sub(TimeDelta::from_millis(40)).unwrap();
            let obs = NormalObservation::from_plane_fit(capture, &fit).unwrap();
            let _ = kf.update(&obs).unwrap();
            // Gated out, too old, from the future, and fit errors: no heap either.
            let away = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.8) * fit.normal;
            let _ = kf.update(&NormalObservation::isotropic(capture, away, 0.01).unwrap());
            let _ = kf.update(&NormalObservation::isotropic(start, fit.normal, 0.01).unwrap());
            let future = now.checked_add(TimeDelta::from_millis(1)).unwrap();
            let _ = kf.update(&NormalObservation::isotropic(future, fit.normal, 0.01).unwrap());
            let _ = tukey.fit(&mut points[..8]);
            let mut line = [Point3::new(0.0, 0.0, 1.0); 32];
            for (i, p) in line.iter_mut().enumerate() {
                p.x = i as f64 * 0.01;
            }
            let _ = tukey.fit(&mut line);
        }
        if let Some(normal) = kf.normal() {
            sum += normal.z;
        }
        sum += kf.health(now).trace_rad2.unwrap_or(0.0);
        sum += kf.covariance().map_or(0.0, |c| c.trace());
    }
    sum
}

#[test]
fn no_heap_allocation_in_the_face_normal_fit_and_filter() {
    let (sum, allocations) = count(face_normal_workout);
    assert!(sum.is_finite());
    assert_eq!(
        allocations, 0,
        "the face normal allocated {allocations} times"
    );
}

#[test]
fn the_counter_does_count() {
    // In release builds too (`cargo test --release`), where a plain `vec!` is elided.
    assert!(tonav_testkit::counter_self_check() >= 1);
}
