//! The measurement the estimator fuses: a 3-D point with its covariance and capture time.

use nalgebra::{Matrix3, Point3, RealField};
use tonav_core::{CameraIntrinsics, MaskObservation, Timestamp};

use crate::{FilterError, gaussian::inverse_spd3, to_f64};

/// A 3-D point measurement of the target in the camera frame *at its capture time*.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PointObservation<T: RealField + Copy> {
    /// When the image the point comes from was captured (not when it arrived).
    pub capture: Timestamp,
    /// The target's position in the camera frame `C_tk` of the capture time, m.
    pub point_m: Point3<T>,
    /// Covariance of `point_m`, m²; must be symmetric positive-definite.
    pub covariance_m2: Matrix3<T>,
}

impl<T: RealField + Copy> PointObservation<T> {
    /// A validated observation.
    ///
    /// # Errors
    /// As [`PointObservation::validate`].
    pub fn new(
        capture: Timestamp,
        point_m: Point3<T>,
        covariance_m2: Matrix3<T>,
    ) -> Result<Self, FilterError> {
        let obs = Self {
            capture,
            point_m,
            covariance_m2,
        };
        obs.validate()?;
        Ok(obs)
    }

    /// An observation with isotropic noise of standard deviation `std_m` (m) per axis.
    ///
    /// # Errors
    /// As [`PointObservation::validate`] (a zero or non-finite `std_m` is rejected).
    pub fn isotropic(
        capture: Timestamp,
        point_m: Point3<T>,
        std_m: T,
    ) -> Result<Self, FilterError> {
        Self::new(
            capture,
            point_m,
            Matrix3::from_diagonal_element(std_m * std_m),
        )
    }

    /// Checks that every value is finite and that the covariance is symmetric (to a
    /// relative `1e3 ε` of its largest entry) and positive definite.
    ///
    /// # Errors
    /// [`FilterError::NotFinite`], [`FilterError::NotSymmetric`],
    /// [`FilterError::NotPositiveDefinite`].
    pub fn validate(&self) -> Result<(), FilterError> {
        // The usual case, decided without a division: finite values, an exactly
        // symmetric covariance and a clearly positive-definite one. Anything else takes
        // the detailed checks below, which accept or name the problem exactly as before.
        if self.is_plainly_valid() {
            return Ok(());
        }
        self.validate_detailed()
    }

    /// [`PointObservation::validate`] without the fast path.
    fn validate_detailed(&self) -> Result<(), FilterError> {
        for value in self.point_m.coords.iter() {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what: "observation point (m)",
                    value: to_f64(*value),
                });
            }
        }
        validate_spd3(&self.covariance_m2, "observation covariance (m^2)")
    }
}

impl<T: RealField + Copy> PointObservation<T> {
    /// A sufficient condition for [`PointObservation::validate`] to pass: every value
    /// finite (`x * 0 == 0` exactly for finite `x`, NaN otherwise), the covariance
    /// exactly symmetric, and its leading minors positive with a determinant whose
    /// reciprocal is finite (Sylvester's criterion, as in `inverse_spd3`).
    #[inline(always)]
    fn is_plainly_valid(&self) -> bool {
        let m = &self.covariance_m2;
        let p = &self.point_m.coords;
        let zero = T::zero();
        let finite_probe = m
            .iter()
            .chain(p.iter())
            .fold(zero, |acc, &x| acc + x * zero);
        let (s00, s01, s02) = (m[(0, 0)], m[(0, 1)], m[(0, 2)]);
        let (s11, s12, s22) = (m[(1, 1)], m[(1, 2)], m[(2, 2)]);
        let symmetric = s01 == m[(1, 0)] && s02 == m[(2, 0)] && s12 == m[(2, 1)];
        let c00 = s11 * s22 - s12 * s12;
        let c01 = s02 * s12 - s01 * s22;
        let c02 = s01 * s12 - s02 * s11;
        let c22 = s00 * s11 - s01 * s01;
        let det = s00 * c00 + s01 * c01 + s02 * c02;
        // Above `4 / MAX`, `1 / det` is surely finite (the slow path decides below).
        let four: T = nalgebra::convert(4.0);
        let min_det = four / T::max_value().unwrap_or_else(T::one);
        finite_probe == zero && symmetric && s00 > zero && c22 > zero && det > min_det
    }
}

/// Finite, symmetric to rounding, positive definite.
pub(crate) fn validate_spd3<T: RealField + Copy>(
    m: &Matrix3<T>,
    what: &'static str,
) -> Result<(), FilterError> {
    validate_symmetric3(m, what)?;
    if inverse_spd3(m).is_none() {
        return Err(FilterError::NotPositiveDefinite { what });
    }
    Ok(())
}

/// `m` is finite and symmetric (to a relative 1000 ulp of its largest entry).
pub(crate) fn validate_symmetric3<T: RealField + Copy>(
    m: &Matrix3<T>,
    what: &'static str,
) -> Result<(), FilterError> {
    let mut scale = T::zero();
    for value in m.iter() {
        if !value.is_finite() {
            return Err(FilterError::NotFinite {
                what,
                value: to_f64(*value),
            });
        }
        scale = scale.max(value.abs());
    }
    let tolerance = T::default_epsilon() * nalgebra::convert(1e3) * scale;
    for (row, col) in [(0, 1), (0, 2), (1, 2)] {
        let asymmetry = (m[(row, col)] - m[(col, row)]).abs();
        if asymmetry > tolerance {
            return Err(FilterError::NotSymmetric {
                what,
                row,
                col,
                asymmetry: to_f64(asymmetry),
            });
        }
    }
    Ok(())
}

impl PointObservation<f64> {
    /// The observation behind a mask (`tonav-core`'s median pixel and median depth),
    /// with its covariance from pixel noise `pixel_std_px` (px, on `u` and `v`) and
    /// depth noise `depth_std_m` (m) through the back-projection Jacobian:
    /// `Σ = J diag(σ_u², σ_v², σ_Z²) J^T`, `J = ∂(x, y, z)/∂(u, v, Z)`.
    ///
    /// # Errors
    /// [`FilterError::OutOfRange`] unless both standard deviations are finite and > 0;
    /// [`FilterError::NotFinite`] for a non-finite point.
    pub fn from_mask(
        capture: Timestamp,
        mask: &MaskObservation,
        intrinsics: &CameraIntrinsics,
        pixel_std_px: f64,
        depth_std_m: f64,
    ) -> Result<Self, FilterError> {
        for (what, value) in [("pixel_std_px", pixel_std_px), ("depth_std_m", depth_std_m)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FilterError::OutOfRange {
                    what,
                    value,
                    bound: "finite and > 0",
                });
            }
        }
        let z = mask.depth_m;
        let (fx, fy) = (intrinsics.fx(), intrinsics.fy());
        let du = (mask.pixel.x - intrinsics.cx()) / fx;
        let dv = (mask.pixel.y - intrinsics.cy()) / fy;
        let j = Matrix3::new(z / fx, 0.0, du, 0.0, z / fy, dv, 0.0, 0.0, 1.0);
        let d = Matrix3::from_diagonal(&nalgebra::Vector3::new(
            pixel_std_px * pixel_std_px,
            pixel_std_px * pixel_std_px,
            depth_std_m * depth_std_m,
        ));
        let mut cov = j * d * j.transpose();
        cov = (cov + cov.transpose()) * 0.5;
        Self::new(capture, mask.point_camera, cov)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn observation(point: [f64; 3], cov: [f64; 9]) -> PointObservation<f64> {
        PointObservation {
            capture: Timestamp::ZERO,
            point_m: Point3::from(point),
            covariance_m2: Matrix3::from_column_slice(&cov),
        }
    }

    /// Values that probe every check: zeros, signs, non-finite, huge, tiny, subnormal.
    fn entry() -> impl Strategy<Value = f64> {
        prop_oneof![
            3 => -2.0..2.0f64,
            1 => prop::sample::select(vec![
                0.0,
                -0.0,
                1.0,
                1e-4,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MAX,
                1e300,
                1e-300,
                1e-160,
                f64::MIN_POSITIVE,
                5e-324,
            ]),
        ]
    }

    /// A covariance close to the boundaries: SPD, barely SPD or not, a little asymmetric.
    fn covariance() -> impl Strategy<Value = [f64; 9]> {
        prop_oneof![
            prop::array::uniform9(entry()),
            (
                prop::array::uniform3(-2.0..2.0f64),
                prop::array::uniform3(-2.0..2.0f64),
                prop::array::uniform3(-2.0..2.0f64),
                -1e-3..1e-3f64,
                prop::sample::select(vec![1.0, 1e-100, 1e-103, 1e-110, 1e-150, 1e150]),
                prop::sample::select(vec![0.0, 1e-16, 1e-12, 1e-9]),
            )
                .prop_map(|(a, b, c, shift, scale, skew)| {
                    // Gram matrix (positive semi-definite) plus a diagonal shift.
                    let rows = [a, b, c];
                    let mut m = [0.0; 9];
                    for i in 0..3 {
                        for j in 0..3 {
                            let dot: f64 = (0..3).map(|k| rows[i][k] * rows[j][k]).sum();
                            m[j * 3 + i] = (dot + if i == j { shift } else { 0.0 }) * scale;
                        }
                    }
                    m[3] += skew * m[0].abs();
                    m
                }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 4096, ..ProptestConfig::default() })]

        /// The fast path decides exactly as the detailed checks: it only ever accepts
        /// what they accept, and everything else is left to them.
        #[test]
        fn fast_validation_agrees_with_the_detailed_checks(
            point in prop::array::uniform3(entry()),
            cov in covariance(),
        ) {
            let obs = observation(point, cov);
            let fast = obs.validate();
            let detailed = obs.validate_detailed();
            prop_assert_eq!(format!("{fast:?}"), format!("{detailed:?}"));
            if obs.is_plainly_valid() {
                prop_assert!(detailed.is_ok());
            }
        }
    }

    #[test]
    fn fast_path_takes_the_usual_case_only() {
        let good = observation(
            [0.1, -0.2, 3.0],
            [4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 9e-4],
        );
        assert!(good.is_plainly_valid());
        assert_eq!(good.validate(), Ok(()));
        // Symmetric only to rounding: the detailed checks accept it.
        let mut cov = [
            4e-4,
            1e-5,
            0.0,
            1e-5 * (1.0 + 1e-15),
            4e-4,
            0.0,
            0.0,
            0.0,
            9e-4,
        ];
        let nearly = observation([0.1, -0.2, 3.0], cov);
        assert!(!nearly.is_plainly_valid());
        assert_eq!(nearly.validate(), Ok(()));
        // Each failure is named by the detailed checks.
        cov[3] = 2e-4;
        assert!(matches!(
            observation([0.0; 3], cov).validate(),
            Err(FilterError::NotSymmetric { .. })
        ));
        let indefinite = [1e-4, 0.0, 0.0, 0.0, -1e-4, 0.0, 0.0, 0.0, 1e-4];
        assert!(matches!(
            observation([0.0; 3], indefinite).validate(),
            Err(FilterError::NotPositiveDefinite { .. })
        ));
        assert!(matches!(
            observation(
                [f64::NAN, 0.0, 0.0],
                good.covariance_m2.as_slice().try_into().unwrap()
            )
            .validate(),
            Err(FilterError::NotFinite { .. })
        ));
        // A determinant so small that its reciprocal overflows.
        let tiny = [1e-103, 0.0, 0.0, 0.0, 1e-103, 0.0, 0.0, 0.0, 1e-103];
        assert!(!observation([0.0; 3], tiny).is_plainly_valid());
        assert!(matches!(
            observation([0.0; 3], tiny).validate(),
            Err(FilterError::NotPositiveDefinite { .. })
        ));
    }
}
