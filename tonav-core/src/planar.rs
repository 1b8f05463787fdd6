//! Planar (x-y-yaw) geometry of a ground robot: one angle convention for the family.

use nalgebra::Vector3;

use crate::Pose3;

/// `a` wrapped to `[-pi, pi)` rad (`pi` itself maps to `-pi`); non-finite input stays
/// non-finite.
///
/// ```
/// use core::f64::consts::PI;
/// use tonav_core::wrap_angle;
/// assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
/// assert_eq!(wrap_angle(PI), -PI);
/// ```
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    // remainder gives [-pi, pi]; fold +pi to -pi for a half-open range.
    let w = libm::remainder(a, TAU);
    if w >= PI { w - TAU } else { w }
}

/// `(x_m, y_m, yaw_rad)` of a `world_from_base` pose: its translation and the heading
/// of its x axis in the world's x-y plane (yaw in `(-pi, pi]`, from `atan2`).
#[must_use]
pub fn planar_pose(world_from_base: &Pose3) -> (f64, f64, f64) {
    let t = world_from_base.translation.vector;
    let heading = world_from_base.rotation * Vector3::x();
    (t.x, t.y, libm::atan2(heading.y, heading.x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        use core::f64::consts::PI;
        for a in [-7.0, -PI, -1.0, 0.0, 1.0, PI, 3.5, 10.0, 1e6] {
            let w = wrap_angle(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
            assert!(libm::fabs(libm::sin(w) - libm::sin(a)) < 1e-9);
            assert!(libm::fabs(libm::cos(w) - libm::cos(a)) < 1e-9);
        }
        assert!(wrap_angle(f64::NAN).is_nan());
    }
}
