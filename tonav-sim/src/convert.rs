//! The one place where TONAV's nalgebra double-precision types meet rapier's
//! single-precision glam types.

use rapier3d::math::{Pose, Rotation, Vector};
use tonav_core::Pose3;
use tonav_core::glam_interop::{isometry_from_glam_f32, isometry_to_glam_f32};
use tonav_core::nalgebra::Vector3;

/// A TONAV pose as a rapier pose.
pub(crate) fn to_rapier(pose: &Pose3) -> Pose {
    let (q, t) = isometry_to_glam_f32(pose);
    Pose::from_parts(t, q)
}

/// A rapier pose as a TONAV pose (identity for a degenerate rotation, which rapier
/// never produces for finite states).
pub(crate) fn from_rapier(pose: &Pose) -> Pose3 {
    isometry_from_glam_f32(pose.rotation, pose.translation).unwrap_or_else(Pose3::identity)
}

/// A rapier vector as a vector.
pub(crate) fn vector_from_rapier(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

/// The rotation that maps the x axis onto `+z` (`sign > 0`) or `-z`.
pub(crate) fn x_to_z(sign: f64) -> Rotation {
    let angle = if sign > 0.0 {
        -core::f32::consts::FRAC_PI_2
    } else {
        core::f32::consts::FRAC_PI_2
    };
    Rotation::from_axis_angle(Vector::Y, angle)
}
