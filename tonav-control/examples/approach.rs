//! The AAM controller and the safety filter in a loop on a kinematic unicycle: a drawer
//! front (a box) 2 m ahead and a little to the left, the target at its centre. Prints
//! every mode change and the final errors.
//!
//! Run with `cargo run -p tonav-control --example approach`.

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3};
use tonav_control::{
    AamConfig, AamController, AamMode, ControlError, Footprint, Obstacle, SafetyCheck,
    SafetyFilter, SafetyFilterConfig, SafetyVerdict,
};
use tonav_core::{CameraIntrinsics, TargetEstimate, TimeDelta, Timestamp};

fn main() -> Result<(), ControlError> {
    // Camera 0.3 m ahead of the base origin, 0.2 m up, looking along the base's x axis.
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    let base_from_camera = Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot);
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
    let mut aam = AamController::new(AamConfig::default(), k, base_from_camera)?;
    let mut filter = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w())?;

    let world_from_drawer = Isometry3::new(Vector3::new(2.3, 0.4, 0.4), Vector3::zeros());
    let drawer_half = Vector3::new(0.2, 0.4, 0.4);
    let target_world = Point3::new(2.1, 0.4, 0.3); // the drawer's front face
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);

    let dt = TimeDelta::from_nanos(4_545_455); // 220 Hz
    let mut now = Timestamp::from_nanos(1_000_000_000);
    let mut mode = aam.mode();
    println!("t = 0.000 s  mode {mode:?}");
    for i in 0..(20 * 220) {
        let world_from_base = Isometry3::new(Vector3::new(x, y, 0.0), Vector3::new(0.0, 0.0, yaw));
        let world_from_camera = world_from_base * base_from_camera;
        // A perfect estimator: the true position, 40 ms after its capture.
        let estimate = TargetEstimate {
            stamp: now,
            position_m: world_from_camera.inverse() * target_world,
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-4,
            last_measurement: now.checked_sub(TimeDelta::from_millis(40)),
        };
        let base_from_drawer = world_from_base.inverse() * world_from_drawer;
        let drawer = Obstacle::cuboid(&base_from_drawer, drawer_half)?;

        let out = aam.step(now, Some(&estimate), SafetyCheck::Clear);
        let safe = filter.filter(&out.twist, dt, &[drawer]);
        if out.mode != mode {
            mode = out.mode;
            println!("t = {:.3} s  mode {mode:?}", i as f64 * dt.as_secs_f64());
        }
        if let SafetyVerdict::Stopped(reason) = safe.verdict {
            println!("safety filter stopped: {reason:?}");
        }
        let h = dt.as_secs_f64();
        x += safe.twist.vx_m_s * yaw.cos() * h;
        y += safe.twist.vx_m_s * yaw.sin() * h;
        yaw += safe.twist.yaw_rate_rad_s * h;
        now = now.checked_add(dt).unwrap_or(now);
        if mode == AamMode::Ready && i % 220 == 0 {
            if let Some(e) = out.errors {
                println!(
                    "ready: e_u = {:+.4}, e_d = {:+.4} m, clearance to the drawer {:.3} m",
                    e.e_u,
                    e.e_d_m,
                    safe.min_barrier_m
                        .map_or(f64::NAN, |h| h + filter.config().margin_m)
                );
            }
            break;
        }
    }
    Ok(())
}
