//! Rigid transforms, named `a_from_b` so that `p_a = a_from_b * p_b` reads right to left.

use nalgebra::{Isometry3, Matrix3, RealField, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::CoreError;

/// A rigid SE(3) transform in metres and radians; by convention a value named
/// `a_from_b` maps coordinates in frame `b` to coordinates in frame `a`.
pub type Pose3 = Isometry3<f64>;

/// How the camera moved between two instants: the rigid transform that maps a point's
/// coordinates in the *previous* camera frame to its coordinates in the *current* one.
///
/// Built from odometry (`world_from_base` at both instants) and the fixed
/// `base_from_camera` extrinsic with [`CameraMotion::from_odometry`].
///
/// ```
/// use nalgebra::{Isometry3, Point3, Vector3};
/// use tonav_core::CameraMotion;
/// // The base drove 1 m forward (+x); the camera looks along +x too.
/// let before = Isometry3::identity();
/// let after = Isometry3::translation(1.0, 0.0, 0.0);
/// let motion = CameraMotion::from_odometry(&before, &after, &Isometry3::identity());
/// // A point 3 m ahead is now 2 m ahead.
/// let p = motion.current_from_previous * Point3::new(3.0, 0.0, 0.0);
/// assert!((p - Point3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
/// # let _ = Vector3::<f64>::zeros();
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(
        serialize = "T: serde::Serialize",
        deserialize = "T: serde::Deserialize<'de>"
    ))
)]
pub struct CameraMotion<T: RealField + Copy = f64> {
    /// Maps previous-camera-frame coordinates to current-camera-frame coordinates.
    pub current_from_previous: Isometry3<T>,
}

impl<T: RealField + Copy> CameraMotion<T> {
    /// No motion.
    #[must_use]
    pub fn identity() -> Self {
        Self {
            current_from_previous: Isometry3::identity(),
        }
    }

    /// The motion from two odometry poses of the base and the base-to-camera extrinsic:
    /// `current_from_previous = (world_from_base_now * base_from_camera)^-1 *
    /// (world_from_base_before * base_from_camera)`.
    #[must_use]
    pub fn from_odometry(
        world_from_base_before: &Isometry3<T>,
        world_from_base_now: &Isometry3<T>,
        base_from_camera: &Isometry3<T>,
    ) -> Self {
        let world_from_camera_before = world_from_base_before * base_from_camera;
        let world_from_camera_now = world_from_base_now * base_from_camera;
        Self {
            current_from_previous: world_from_camera_now.inv_mul(&world_from_camera_before),
        }
    }

    /// The motion from a rotation matrix and a translation, m, as visual odometry or a
    /// motion-capture system gives them: `p_current = rotation * p_previous + translation`.
    ///
    /// ```
    /// use nalgebra::{Matrix3, Point3, Vector3};
    /// use tonav_core::CameraMotion;
    /// // Turned 90 degrees about the optical axis and moved 0.5 m along it.
    /// let r = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    /// let m = CameraMotion::from_rotation_translation(&r, &Vector3::new(0.0, 0.0, 0.5))?;
    /// let p = m.current_from_previous * Point3::new(1.0, 0.0, 2.0);
    /// assert!((p - Point3::new(0.0, 1.0, 2.5)).norm() < 1e-12);
    /// # Ok::<(), tonav_core::CoreError>(())
    /// ```
    ///
    /// # Errors
    /// [`CoreError::NotFinite`] for a non-finite entry, [`CoreError::NotARotation`] if
    /// `rotation` is not orthonormal with determinant +1 (to within 1e-6 in `f64`, 1e-4
    /// in `f32`).
    pub fn from_rotation_translation(
        rotation: &Matrix3<T>,
        translation: &Vector3<T>,
    ) -> Result<Self, CoreError> {
        let to_f64 = |x: T| nalgebra::try_convert::<T, f64>(x).unwrap_or(f64::NAN);
        for (what, value) in rotation
            .iter()
            .map(|&x| ("rotation", x))
            .chain(translation.iter().map(|&x| ("translation", x)))
        {
            let v = to_f64(value);
            if !v.is_finite() {
                return Err(CoreError::NotFinite { what, value: v });
            }
        }
        let orthonormality_error = to_f64(
            (rotation.transpose() * rotation - Matrix3::identity())
                .abs()
                .max(),
        );
        let determinant = to_f64(rotation.determinant());
        let tolerance = if core::mem::size_of::<T>() >= 8 {
            1e-6
        } else {
            1e-4
        };
        if orthonormality_error > tolerance || (determinant - 1.0).abs() > tolerance {
            return Err(CoreError::NotARotation {
                orthonormality_error,
                determinant,
            });
        }
        let rotation =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*rotation));
        Ok(Self {
            current_from_previous: Isometry3::from_parts(
                Translation3::from(*translation),
                rotation,
            ),
        })
    }

    /// The motion of `self` followed by `next`: maps frame `k-1` coordinates to frame `k+1`.
    #[must_use]
    pub fn then(&self, next: &Self) -> Self {
        Self {
            current_from_previous: next.current_from_previous * self.current_from_previous,
        }
    }
}

impl CameraMotion<f64> {
    /// The same motion in single precision.
    #[must_use]
    pub fn to_f32(&self) -> CameraMotion<f32> {
        CameraMotion {
            current_from_previous: self.current_from_previous.cast::<f32>(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn composition_matches_direct_motion() {
        let base_from_camera =
            Isometry3::new(Vector3::new(0.2, 0.0, 0.4), Vector3::new(0.0, 0.3, 0.0));
        let a = Isometry3::new(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.1));
        let b = Isometry3::new(Vector3::new(0.5, 0.1, 0.0), Vector3::new(0.0, 0.0, -0.2));
        let c = Isometry3::new(Vector3::new(0.9, -0.3, 0.0), Vector3::new(0.0, 0.0, 0.4));
        let ab = CameraMotion::from_odometry(&a, &b, &base_from_camera);
        let bc = CameraMotion::from_odometry(&b, &c, &base_from_camera);
        let ac = CameraMotion::from_odometry(&a, &c, &base_from_camera);
        let p = Point3::new(1.0, -2.0, 3.0);
        let via = ab.then(&bc).current_from_previous * p;
        let direct = ac.current_from_previous * p;
        assert!((via - direct).norm() < 1e-12);
    }
}
