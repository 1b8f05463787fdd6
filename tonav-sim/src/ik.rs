//! Inverse kinematics of the Piper chain: damped least squares on
//! [`piper_forward_kinematics`], position and orientation of the tool centre point,
//! joint limits respected.
//!
//! Each iteration takes the geometric Jacobian of the TCP from the forward kinematics'
//! link frames (joint `i` turns about `axis_sign_i * z` of frame `i`), weighs the
//! orientation rows by [`IkConfig::orientation_weight_m_per_rad`] (so that metres and
//! radians compare), and steps `dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` with the step's largest joint
//! change capped, then clamps `q` into [`JointLimits::piper`]. A target it cannot reach
//! within the tolerances is an [`IkError::Unreachable`] carrying the best residual; it
//! never panics.
//!
//! ```
//! use tonav_core::JointVector;
//! use tonav_sim::{IkConfig, piper_forward_kinematics, piper_inverse_kinematics};
//! let q = JointVector::from([0.2, 1.2, -0.8, 0.1, -0.6, 0.3]);
//! let target = piper_forward_kinematics(&q)[6];
//! let start = JointVector::from([0.0, 1.0, -0.5, 0.0, -0.5, 0.0]);
//! let solved = piper_inverse_kinematics(&target, &start, &IkConfig::default())?;
//! let reached = piper_forward_kinematics(&solved)[6];
//! assert!((reached.translation.vector - target.translation.vector).norm() < 1e-3);
//! # Ok::<(), tonav_sim::IkError>(())
//! ```

use tonav_core::nalgebra::{SMatrix, SVector, Vector3};
use tonav_core::{JointLimits, JointVector, PIPER_ARM_JOINTS, Pose3};

use super::arm::{PIPER_CHAIN, piper_forward_kinematics};

/// Settings of [`piper_inverse_kinematics`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkConfig {
    /// Iterations per start before giving up. Default 300.
    pub max_iterations: usize,
    /// Damping `λ` of the least-squares step, m. Default 0.02.
    pub damping_m: f64,
    /// Largest change of any joint in one iteration, rad. Default 0.2.
    pub max_step_rad: f64,
    /// Accepted TCP position error, m. Default 1 mm.
    pub position_tolerance_m: f64,
    /// Accepted TCP orientation error (angle of the residual rotation), rad. Default
    /// 0.01 rad.
    pub orientation_tolerance_rad: f64,
    /// How many metres of position error one radian of orientation error counts as.
    /// Default 0.2 m/rad.
    pub orientation_weight_m_per_rad: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            damping_m: 0.02,
            max_step_rad: 0.2,
            position_tolerance_m: 1e-3,
            orientation_tolerance_rad: 0.01,
            orientation_weight_m_per_rad: 0.2,
        }
    }
}

/// Why [`piper_inverse_kinematics`] found no joint positions.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// The target pose, the initial guess or a setting is not finite (or a setting not
    /// positive).
    #[error("inverse kinematics input is not finite or not positive: {what}")]
    InvalidInput {
        /// Which input.
        what: &'static str,
    },
    /// No joint positions within the limits put the TCP within the tolerances of the
    /// target; the best ones found miss it by this much.
    #[error(
        "TCP target unreachable within the joint limits: best miss {position_error_m:.4} m, \
         {orientation_error_rad:.4} rad"
    )]
    Unreachable {
        /// Position error of the best solution, m.
        position_error_m: f64,
        /// Orientation error of the best solution, rad.
        orientation_error_rad: f64,
        /// The best solution (inside the joint limits), rad.
        best_q_rad: [f64; PIPER_ARM_JOINTS],
    },
}

/// Position error (target minus reached, m) and orientation error (the rotation taking
/// the reached orientation to the target's, as a rotation vector in the arm base frame,
/// rad) of the TCP at `q_rad`, and the link frames.
fn residual(
    target: &Pose3,
    q_rad: &JointVector<PIPER_ARM_JOINTS>,
) -> (Vector3<f64>, Vector3<f64>, [Pose3; 7]) {
    let frames = piper_forward_kinematics(q_rad);
    let tcp = frames[6];
    let e_p = target.translation.vector - tcp.translation.vector;
    let e_r = (target.rotation * tcp.rotation.inverse()).scaled_axis();
    (e_p, e_r, frames)
}

/// The geometric Jacobian of the TCP (rows: linear velocity, angular velocity, both in
/// the arm base frame) from the link frames of the forward kinematics.
fn jacobian(frames: &[Pose3; 7]) -> SMatrix<f64, 6, PIPER_ARM_JOINTS> {
    let tcp = frames[6].translation.vector;
    let mut j = SMatrix::<f64, 6, PIPER_ARM_JOINTS>::zeros();
    for (i, spec) in PIPER_CHAIN.iter().enumerate() {
        let axis = frames[i].rotation * (Vector3::z() * spec.axis_sign);
        let lin = axis.cross(&(tcp - frames[i].translation.vector));
        for r in 0..3 {
            j[(r, i)] = lin[r];
            j[(r + 3, i)] = axis[r];
        }
    }
    j
}

/// `q` with each joint clamped into `limits`.
pub(crate) fn clamp(
    q: &JointVector<PIPER_ARM_JOINTS>,
    limits: &JointLimits<PIPER_ARM_JOINTS>,
) -> JointVector<PIPER_ARM_JOINTS> {
    let (lo, hi) = (limits.position_min_rad(), limits.position_max_rad());
    JointVector::from(core::array::from_fn(|i| q[i].clamp(lo[i], hi[i])))
}

/// Joint positions that put the Piper's tool centre point at `target` (a pose in the
/// arm's base frame, as [`piper_forward_kinematics`] gives the TCP), found by damped
/// least squares from `initial` (clamped into the joint limits first), then, if that
/// start fails, from a few fixed starts spread over the workspace. The solution is the
/// one nearest `initial` in the sense that the iteration starts there: seed it with the
/// previous waypoint's solution for a smooth trajectory.
///
/// # Errors
/// [`IkError::InvalidInput`] for a non-finite target, guess or setting;
/// [`IkError::Unreachable`] when no start converges within the tolerances.
pub fn piper_inverse_kinematics(
    target: &Pose3,
    initial: &JointVector<PIPER_ARM_JOINTS>,
    config: &IkConfig,
) -> Result<JointVector<PIPER_ARM_JOINTS>, IkError> {
    let finite_target = target.translation.vector.iter().all(|x| x.is_finite())
        && target.rotation.coords.iter().all(|x| x.is_finite());
    if !finite_target {
        return Err(IkError::InvalidInput { what: "target" });
    }
    if !initial.iter().all(|x| x.is_finite()) {
        return Err(IkError::InvalidInput { what: "initial" });
    }
    let positive = [
        config.damping_m,
        config.max_step_rad,
        config.position_tolerance_m,
        config.orientation_tolerance_rad,
        config.orientation_weight_m_per_rad,
    ]
    .iter()
    .all(|x| x.is_finite() && *x > 0.0);
    if !positive {
        return Err(IkError::InvalidInput { what: "config" });
    }
    let limits = JointLimits::piper();
    let starts = [
        *initial,
        JointVector::from([0.0, 1.2, -1.2, 0.0, 0.0, 0.0]),
        JointVector::from([0.0, 1.8, -0.9, 0.0, -0.9, 0.0]),
        JointVector::from([0.0, 0.8, -2.0, 0.0, 1.0, 0.0]),
        JointVector::from([0.5, 1.5, -1.5, 0.5, 0.5, 0.0]),
        JointVector::from([-0.5, 1.5, -1.5, -0.5, 0.5, 0.0]),
    ];
    let mut best = (
        f64::INFINITY,
        f64::INFINITY,
        f64::INFINITY,
        clamp(initial, &limits),
    );
    for start in &starts {
        match solve_from(target, &clamp(start, &limits), &limits, config) {
            Ok(q) => return Ok(q),
            Err(b) => {
                if b.0 < best.0 {
                    best = b;
                }
            }
        }
    }
    Err(IkError::Unreachable {
        position_error_m: best.1,
        orientation_error_rad: best.2,
        best_q_rad: core::array::from_fn(|i| best.3[i]),
    })
}

/// The best iterate of a run that did not converge: weighted cost, position error,
/// orientation error, joint positions.
type Best = (f64, f64, f64, JointVector<PIPER_ARM_JOINTS>);

/// One damped-least-squares run; `Err` with the best iterate when it does not converge.
fn solve_from(
    target: &Pose3,
    start: &JointVector<PIPER_ARM_JOINTS>,
    limits: &JointLimits<PIPER_ARM_JOINTS>,
    config: &IkConfig,
) -> Result<JointVector<PIPER_ARM_JOINTS>, Best> {
    let w = config.orientation_weight_m_per_rad;
    let lambda2 = config.damping_m * config.damping_m;
    let mut q = *start;
    let mut best = (f64::INFINITY, f64::INFINITY, f64::INFINITY, q);
    for _ in 0..=config.max_iterations {
        let (e_p, e_r, frames) = residual(target, &q);
        let (p_err, o_err) = (e_p.norm(), e_r.norm());
        if !(p_err.is_finite() && o_err.is_finite()) {
            break;
        }
        if p_err <= config.position_tolerance_m && o_err <= config.orientation_tolerance_rad {
            return Ok(q);
        }
        let cost = p_err.hypot(w * o_err);
        if cost < best.0 {
            best = (cost, p_err, o_err, q);
        }
        let mut j = jacobian(&frames);
        for r in 3..6 {
            for c in 0..PIPER_ARM_JOINTS {
                j[(r, c)] *= w;
            }
        }
        let mut e = SVector::<f64, 6>::zeros();
        for r in 0..3 {
            e[r] = e_p[r];
            e[r + 3] = w * e_r[r];
        }
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
        let Some(y) = jjt.cholesky().map(|c| c.solve(&e)) else {
            break;
        };
        let mut dq = j.transpose() * y;
        let largest = dq.amax();
        if largest > config.max_step_rad {
            dq *= config.max_step_rad / largest;
        }
        let next = JointVector::from(core::array::from_fn(|i| q[i] + dq[i]));
        q = clamp(&next, limits);
    }
    Err(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use tonav_core::nalgebra::{Translation3, UnitQuaternion};

    fn within_limits(q: &JointVector<PIPER_ARM_JOINTS>) -> bool {
        let l = JointLimits::piper();
        (0..PIPER_ARM_JOINTS).all(|i| {
            q[i] >= l.position_min_rad()[i] - 1e-12 && q[i] <= l.position_max_rad()[i] + 1e-12
        })
    }

    fn arb_q() -> impl Strategy<Value = [f64; PIPER_ARM_JOINTS]> {
        let l = JointLimits::piper();
        let (lo, hi) = (*l.position_min_rad(), *l.position_max_rad());
        // Away from the limits by 0.1 rad, so that nearby starts are inside too.
        (
            (lo[0] + 0.1)..(hi[0] - 0.1),
            (lo[1] + 0.3)..(hi[1] - 0.3),
            (lo[2] + 0.3)..(hi[2] - 0.3),
            (lo[3] + 0.1)..(hi[3] - 0.1),
            (lo[4] + 0.1)..(hi[4] - 0.1),
            (lo[5] + 0.1)..(hi[5] - 0.1),
        )
            .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let q = JointVector::from([0.3, 1.1, -0.7, 0.4, -0.5, 0.2]);
        let frames = piper_forward_kinematics(&q);
        let j = jacobian(&frames);
        let h = 1e-6;
        for i in 0..PIPER_ARM_JOINTS {
            let mut qp = q;
            qp[i] += h;
            let fp = piper_forward_kinematics(&qp)[6];
            let v = (fp.translation.vector - frames[6].translation.vector) / h;
            let w = (fp.rotation * frames[6].rotation.inverse()).scaled_axis() / h;
            for r in 0..3 {
                assert!((j[(r, i)] - v[r]).abs() < 1e-4, "lin {i} {r}");
                assert!((j[(r + 3, i)] - w[r]).abs() < 1e-4, "ang {i} {r}");
            }
        }
    }

    #[test]
    fn far_targets_are_unreachable_errors() {
        let far = Pose3::from_parts(Translation3::new(2.0, 0.0, 0.5), UnitQuaternion::identity());
        let r = piper_inverse_kinematics(&far, &JointVector::zeros(), &IkConfig::default());
        match r {
            Err(IkError::Unreachable {
                position_error_m, ..
            }) => assert!(position_error_m > 1.0, "{position_error_m}"),
            other => panic!("expected unreachable, got {other:?}"),
        }
    }

    #[test]
    fn non_finite_inputs_are_refused() {
        let nan = Pose3::from_parts(
            Translation3::new(f64::NAN, 0.0, 0.5),
            UnitQuaternion::identity(),
        );
        let cfg = IkConfig::default();
        assert_eq!(
            piper_inverse_kinematics(&nan, &JointVector::zeros(), &cfg),
            Err(IkError::InvalidInput { what: "target" })
        );
        let ok = piper_forward_kinematics(&JointVector::zeros())[6];
        let bad = JointVector::from([f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(matches!(
            piper_inverse_kinematics(&ok, &bad, &cfg),
            Err(IkError::InvalidInput { .. })
        ));
        let zero_tol = IkConfig {
            position_tolerance_m: 0.0,
            ..cfg
        };
        assert!(matches!(
            piper_inverse_kinematics(&ok, &JointVector::zeros(), &zero_tol),
            Err(IkError::InvalidInput { .. })
        ));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// FK ∘ IK: a pose the arm reaches (FK of joint positions inside the limits),
        /// solved from a start up to 0.3 rad per joint away, is reached within the
        /// tolerances by joint positions inside the limits.
        #[test]
        fn fk_of_ik_round_trips(q in arb_q(), d in proptest::array::uniform6(-0.3f64..0.3)) {
            let q = JointVector::from(q);
            let target = piper_forward_kinematics(&q)[6];
            let start = JointVector::from(core::array::from_fn(|i| q[i] + d[i]));
            let cfg = IkConfig::default();
            let solved = piper_inverse_kinematics(&target, &start, &cfg);
            prop_assert!(solved.is_ok(), "{solved:?}");
            let Ok(solved) = solved else { unreachable!() };
            prop_assert!(within_limits(&solved));
            let (e_p, e_r, _) = residual(&target, &solved);
            prop_assert!(e_p.norm() <= cfg.position_tolerance_m);
            prop_assert!(e_r.norm() <= cfg.orientation_tolerance_rad);
        }

        /// Any finite target, reachable or not, gives joint positions inside the limits
        /// or a typed error: never a panic, never a non-finite solution.
        #[test]
        fn any_target_is_solved_or_refused(
            p in proptest::array::uniform3(-1.5f64..1.5),
            r in proptest::array::uniform3(-3.0f64..3.0),
        ) {
            let target = Pose3::from_parts(
                Translation3::new(p[0], p[1], p[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2])),
            );
            let cfg = IkConfig { max_iterations: 60, ..IkConfig::default() };
            match piper_inverse_kinematics(&target, &JointVector::zeros(), &cfg) {
                Ok(q) => {
                    prop_assert!(within_limits(&q));
                    let (e_p, _, _) = residual(&target, &q);
                    prop_assert!(e_p.norm() <= cfg.position_tolerance_m);
                }
                Err(IkError::Unreachable { position_error_m, orientation_error_rad, best_q_rad }) => {
                    prop_assert!(within_limits(&JointVector::from(best_q_rad)));
                    prop_assert!(position_error_m.is_finite() && orientation_error_rad.is_finite());
                    prop_assert!(
                        position_error_m > cfg.position_tolerance_m
                            || orientation_error_rad > cfg.orientation_tolerance_rad
                    );
                }
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }
}
