//! Parity with `filterpy.kalman.KalmanFilter` (Joseph form) on a static-camera,
//! no-delay constant-velocity problem. Vectors from `data/gen_filterpy.py`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Matrix3, Point3};
use serde_json::Value;
use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{DelayMode, EgoMotionKf, FilterConfig, GateOutcome, PointObservation};

const DATA: &str = include_str!("data/filterpy_cv3d.json");

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

fn mat3(v: &Value) -> Matrix3<f64> {
    let rows = v.as_array().unwrap();
    Matrix3::from_fn(|i, j| rows[i][j].as_f64().unwrap())
}

fn run_mode<T: nalgebra::RealField + Copy>(mode: DelayMode, tol: f64) {
    let data: Value = serde_json::from_str(DATA).unwrap();
    let config = FilterConfig::<T> {
        accel_psd_m2_s3: nalgebra::convert(data["accel_psd_m2_s3"].as_f64().unwrap()),
        initial_velocity_std_m_s: nalgebra::convert(
            data["initial_velocity_std_m_s"].as_f64().unwrap(),
        ),
        gate_probability: None,
        ..FilterConfig::default()
    }
    .with_delay_mode(mode);
    let mut now = Timestamp::from_millis(10).unwrap();
    let mut kf: EgoMotionKf<T, 16, 4> = EgoMotionKf::with_capacities(config, now).unwrap();
    let z0 = vec3(&data["z0"]).map(nalgebra::convert::<f64, T>);
    let r0 = mat3(&data["R0"]).map(nalgebra::convert::<f64, T>);
    let first = PointObservation::new(now, Point3::from(z0), r0).unwrap();
    assert_eq!(kf.update(&first).unwrap(), GateOutcome::Initialised);
    let mut worst = 0.0f64;
    for (n, step) in data["steps"].as_array().unwrap().iter().enumerate() {
        let dt = TimeDelta::from_nanos(step["dt_ns"].as_i64().unwrap());
        now = now.checked_add(dt).unwrap();
        kf.predict(now, &CameraMotion::identity()).unwrap();
        let z = vec3(&step["z"]).map(nalgebra::convert::<f64, T>);
        let r = mat3(&step["R"]).map(nalgebra::convert::<f64, T>);
        let obs = PointObservation::new(now, Point3::from(z), r).unwrap();
        assert!(kf.update(&obs).unwrap().is_fused());
        let x: Vec<f64> = step["x"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let p = kf.position().unwrap();
        let v = kf.velocity().unwrap();
        let ours = [p.x, p.y, p.z, v.x, v.y, v.z].map(tonav_filter_to_f64);
        for i in 0..6 {
            let err = (ours[i] - x[i]).abs();
            worst = worst.max(err);
            assert!(
                err <= tol,
                "{mode:?} step {n} x[{i}]: {} vs {}",
                ours[i],
                x[i]
            );
        }
        let cov = kf.covariance().unwrap();
        let rows = step["P"].as_array().unwrap();
        for i in 0..6 {
            for j in 0..6 {
                let theirs = rows[i][j].as_f64().unwrap();
                let err = (tonav_filter_to_f64(cov[(i, j)]) - theirs).abs();
                worst = worst.max(err);
                assert!(err <= tol, "{mode:?} step {n} P[{i}][{j}]: {err:e}");
            }
        }
    }
    println!(
        "{mode:?} ({}): worst abs difference {worst:e}",
        core::any::type_name::<T>()
    );
}

fn tonav_filter_to_f64<T: nalgebra::RealField + Copy>(x: T) -> f64 {
    x.to_subset().unwrap()
}

#[test]
fn every_mode_matches_filterpy_to_1e_9_in_f64() {
    for mode in [
        DelayMode::Exact,
        DelayMode::Transform,
        DelayMode::Uncompensated,
        DelayMode::Replay,
    ] {
        run_mode::<f64>(mode, 1e-9);
    }
}

#[test]
fn f32_tracks_filterpy_to_single_precision() {
    run_mode::<f32>(DelayMode::Exact, 2e-5);
}
