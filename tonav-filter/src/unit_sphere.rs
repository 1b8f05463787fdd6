//! Unit vectors (directions) and their tangent planes: an orthonormal tangent basis, the
//! exponential and logarithm maps that turn a small 2-vector into a direction and back,
//! and the transport of a tangent basis along a small move of its direction.

use nalgebra::{RealField, Vector2, Vector3};

/// A deterministic orthonormal basis `(b1, b2)` of the plane orthogonal to the unit
/// vector `n`, right-handed (`b1 × b2 = n`): `b1` is the coordinate axis least aligned
/// with `n`, made orthogonal to it.
#[inline]
pub(crate) fn tangent_basis<T: RealField + Copy>(n: &Vector3<T>) -> (Vector3<T>, Vector3<T>) {
    let (ax, ay, az) = (n.x.abs(), n.y.abs(), n.z.abs());
    let axis = if ax <= ay && ax <= az {
        Vector3::x()
    } else if ay <= az {
        Vector3::y()
    } else {
        Vector3::z()
    };
    orthonormal_pair(n, &axis)
}

/// `b1` = `guess` made orthogonal to `n` and of unit length, `b2 = n × b1`. Falls back
/// to [`tangent_basis`] if `guess` is (nearly) parallel to `n`.
#[inline]
pub(crate) fn orthonormal_pair<T: RealField + Copy>(
    n: &Vector3<T>,
    guess: &Vector3<T>,
) -> (Vector3<T>, Vector3<T>) {
    let projected = guess - n * n.dot(guess);
    let tiny: T = nalgebra::convert(1e-3);
    match projected.try_normalize(T::zero()) {
        Some(b1) if projected.norm_squared() > tiny * tiny * guess.norm_squared() => {
            (b1, n.cross(&b1))
        }
        _ => tangent_basis(n),
    }
}

/// The direction reached from the unit vector `n` by walking the tangent vector
/// `delta` (coordinates in the basis `(b1, b2)`, rad) along the great circle:
/// `cos|δ| n + sin|δ| / |δ| (δ1 b1 + δ2 b2)`, renormalised.
#[inline]
pub(crate) fn exp_map<T: RealField + Copy>(
    n: &Vector3<T>,
    b1: &Vector3<T>,
    b2: &Vector3<T>,
    delta: &Vector2<T>,
) -> Vector3<T> {
    let angle = delta.norm();
    let tangent = b1 * delta.x + b2 * delta.y;
    let moved = if angle > T::default_epsilon() {
        n * angle.cos() + tangent * (angle.sin() / angle)
    } else {
        n + tangent
    };
    moved.try_normalize(T::zero()).unwrap_or(*n)
}

/// The inverse of [`exp_map`]: the tangent coordinates (rad) of the direction `z` seen
/// from `n`, of length the angle between them.
#[inline]
pub(crate) fn log_map<T: RealField + Copy>(
    n: &Vector3<T>,
    b1: &Vector3<T>,
    b2: &Vector3<T>,
    z: &Vector3<T>,
) -> Vector2<T> {
    let along = Vector2::new(b1.dot(z), b2.dot(z));
    let sine = along.norm();
    let angle = sine.atan2(n.dot(z));
    if sine > T::default_epsilon() {
        along * (angle / sine)
    } else {
        along
    }
}

/// `v` turned by the smallest rotation that takes the unit vector `from` to the unit
/// vector `to` (Rodrigues, with `k = from × to`, `c = from · to`:
/// `v c + k × v + k (k · v) / (1 + c)`); `v` unchanged when they are opposite.
#[inline]
pub(crate) fn transport<T: RealField + Copy>(
    v: &Vector3<T>,
    from: &Vector3<T>,
    to: &Vector3<T>,
) -> Vector3<T> {
    let c = from.dot(to);
    let one_plus = T::one() + c;
    if one_plus <= T::default_epsilon() {
        return *v;
    }
    let k = from.cross(to);
    v * c + k.cross(v) + k * (k.dot(v) / one_plus)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z).try_normalize(0.0).unwrap()
    }

    #[test]
    fn basis_is_orthonormal_and_right_handed() {
        for n in [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 0.0),
            unit(0.3, -0.4, -0.5),
            unit(-1.0, 1.0, 1.0),
        ] {
            let (b1, b2) = tangent_basis::<f64>(&n);
            assert!(b1.dot(&n).abs() < 1e-15 && b2.dot(&n).abs() < 1e-15);
            assert!(b1.dot(&b2).abs() < 1e-15);
            assert!((b1.norm() - 1.0).abs() < 1e-15 && (b2.norm() - 1.0).abs() < 1e-15);
            assert!((b1.cross(&b2) - n).norm() < 1e-15);
        }
    }

    #[test]
    fn log_inverts_exp() {
        let n = unit(0.2, -0.3, -0.9);
        let (b1, b2) = tangent_basis::<f64>(&n);
        for delta in [
            Vector2::new(0.0, 0.0),
            Vector2::new(1e-9, -2e-9),
            Vector2::new(0.1, 0.2),
            Vector2::new(-1.0, 0.5),
        ] {
            let z = exp_map(&n, &b1, &b2, &delta);
            assert!((z.norm() - 1.0).abs() < 1e-15);
            assert!((z.dot(&n) - delta.norm().cos()).abs() < 1e-12);
            assert!((log_map(&n, &b1, &b2, &z) - delta).norm() < 1e-12);
        }
    }

    #[test]
    fn transport_moves_from_onto_to_and_keeps_lengths() {
        let from: Vector3<f64> = unit(0.0, 0.1, -1.0);
        let to = unit(0.2, 0.0, -1.0);
        assert!((transport(&from, &from, &to) - to).norm() < 1e-15);
        let (b1, _) = tangent_basis(&from);
        let moved = transport(&b1, &from, &to);
        assert!((moved.norm() - 1.0).abs() < 1e-15);
        assert!(moved.dot(&to).abs() < 1e-15);
    }
}
