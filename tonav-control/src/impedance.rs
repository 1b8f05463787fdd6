//! The MIT-style joint impedance law, with per-joint limits, and the equivalent
//! per-joint driver commands.
//!
//! `tau = Kp (q_ref - q) + Kd (qd_ref - qd) + tau_ff`, saturated per joint. The same
//! references and gains can instead be sent to an impedance-capable motor driver (the
//! Piper's MIT mode) as [`MitCommand`]s, so the law runs in the driver when the hardware
//! does it and in [`ImpedanceController::torque`] when it does not. Both paths clamp the
//! references identically, so for any state where the total torque does not saturate
//! they give the same torque (a property test checks this).

use tonav_core::{JointLimits, JointState, JointVector, MitCommand, MitRanges};

use crate::ControlError;

/// A set of joint indices, as a bit mask (joint `j` is bit `j`; at most 64 joints).
///
/// ```
/// use tonav_control::JointSet;
/// let s = JointSet::EMPTY.with(1).with(4);
/// assert!(s.contains(4) && !s.contains(0));
/// assert_eq!(s.count(), 2);
/// assert_eq!(s.iter().collect::<Vec<_>>(), vec![1, 4]);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JointSet(u64);

impl JointSet {
    /// No joint.
    pub const EMPTY: Self = Self(0);

    /// The set with joint `joint` added (indices of 64 and above are ignored).
    #[must_use]
    pub const fn with(self, joint: usize) -> Self {
        if joint < 64 {
            Self(self.0 | (1u64 << joint))
        } else {
            self
        }
    }

    /// `true` if joint `joint` is in the set.
    #[must_use]
    pub const fn contains(self, joint: usize) -> bool {
        joint < 64 && (self.0 >> joint) & 1 == 1
    }

    /// Number of joints in the set.
    #[must_use]
    pub const fn count(self) -> u32 {
        self.0.count_ones()
    }

    /// `true` if no joint is in the set.
    #[must_use]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The bit mask (bit `j` is joint `j`).
    #[must_use]
    pub const fn bits(self) -> u64 {
        self.0
    }

    /// The joint indices in ascending order.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..64).filter(move |&j| self.contains(j))
    }
}

/// Which reference terms the damping gain acts on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum ImpedanceMode {
    /// `tau = Kp (q_ref - q) + Kd (qd_ref - qd) + tau_ff`: position-velocity coupled
    /// tracking (the paper's AVTF and action-velocity chunks).
    #[default]
    PositionVelocity,
    /// `tau = Kp (q_ref - q) - Kd qd + tau_ff`: the reference velocity is ignored
    /// (`v_des = 0` in the driver command), so `Kd` only damps the *measured* velocity.
    /// With `Kd = 0` this is the paper's position-only baseline.
    PositionOnly,
}

/// Per-joint impedance gains and the mode they act in.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImpedanceGains<const N: usize> {
    /// Position gains, N·m/rad.
    pub kp: JointVector<N>,
    /// Velocity (damping) gains, N·m·s/rad.
    pub kd: JointVector<N>,
    /// Whether `kd` acts on the reference velocity too.
    pub mode: ImpedanceMode,
}

impl<const N: usize> ImpedanceGains<N> {
    /// The paper's gains on every joint: kp = 8 N·m/rad, kd = 0.1 N·m·s/rad,
    /// position-velocity mode.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            kp: JointVector::repeat(MitCommand::PAPER_KP),
            kd: JointVector::repeat(MitCommand::PAPER_KD),
            mode: ImpedanceMode::PositionVelocity,
        }
    }

    /// The paper's position-only baseline: kp = 8 N·m/rad, kd = 0, reference velocity
    /// ignored.
    #[must_use]
    pub fn paper_position_only() -> Self {
        Self {
            kp: JointVector::repeat(MitCommand::PAPER_KP),
            kd: JointVector::zeros(),
            mode: ImpedanceMode::PositionOnly,
        }
    }
}

/// The references of one control tick: position, velocity and feed-forward torque per joint.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImpedanceReference<const N: usize> {
    /// Reference positions, rad.
    pub q_ref_rad: JointVector<N>,
    /// Reference velocities, rad/s.
    pub qd_ref_rad_s: JointVector<N>,
    /// Feed-forward torques (gravity, friction), N·m.
    pub tau_ff_nm: JointVector<N>,
}

impl<const N: usize> ImpedanceReference<N> {
    /// A reference to hold `q_ref_rad` still, without feed-forward.
    #[must_use]
    pub fn hold(q_ref_rad: JointVector<N>) -> Self {
        Self {
            q_ref_rad,
            qd_ref_rad_s: JointVector::zeros(),
            tau_ff_nm: JointVector::zeros(),
        }
    }
}

/// The torque command of one tick and which joints hit a limit.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImpedanceOutput<const N: usize> {
    /// Saturated joint torques, N·m; `|tau_j| <= effort_max_j` always.
    pub torque_nm: JointVector<N>,
    /// Joints whose unsaturated torque exceeded the effort limit.
    pub saturated: JointSet,
    /// Joints whose reference (position, velocity or feed-forward) was clamped to a limit.
    pub reference_clamped: JointSet,
}

/// Driver-side commands for every joint and which references were clamped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitOutput<const N: usize> {
    /// One command per joint.
    pub commands: [MitCommand; N],
    /// Joints whose reference (position, velocity or feed-forward) was clamped to a limit.
    pub reference_clamped: JointSet,
}

/// The impedance law with its gains and limits, validated once at construction.
///
/// ```
/// use tonav_control::{ImpedanceController, ImpedanceGains, ImpedanceReference, MitRanges};
/// use tonav_core::{JointLimits, JointState, JointVector, Timestamp};
///
/// let ctl = ImpedanceController::new(ImpedanceGains::paper(), JointLimits::piper(), MitRanges::PIPER)?;
/// let state = JointState::at_rest(Timestamp::ZERO, JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]));
/// let mut reference = ImpedanceReference::hold(state.position_rad);
/// reference.q_ref_rad[0] = 0.1; // 0.1 rad ahead on joint 1
/// let out = ctl.torque(&reference, &state)?;
/// assert!((out.torque_nm[0] - 0.8).abs() < 1e-12); // kp = 8 N·m/rad
/// assert!(out.saturated.is_empty());
/// // The same law, to run in the Piper's motor drivers:
/// let mit = ctl.mit_commands(&reference)?;
/// assert!((mit.commands[0].torque_nm(0.0, 0.0) - 0.8).abs() < 1e-12);
/// # Ok::<(), tonav_control::ControlError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImpedanceController<const N: usize> {
    gains: ImpedanceGains<N>,
    limits: JointLimits<N>,
    ranges: MitRanges,
    /// Per-joint effort bound, N·m: the joint limit, narrowed by the driver range.
    tau_max_nm: JointVector<N>,
    /// Per-joint velocity bound, rad/s: the joint limit, narrowed by the driver range.
    qd_min_rad_s: JointVector<N>,
    qd_max_rad_s: JointVector<N>,
    /// Per-joint position bound, rad.
    q_min_rad: JointVector<N>,
    q_max_rad: JointVector<N>,
    /// Feed-forward bounds, N·m.
    ff_min_nm: JointVector<N>,
    ff_max_nm: JointVector<N>,
}

fn check_range(what: &'static str, (lo, hi): (f64, f64)) -> Result<(), ControlError> {
    if !lo.is_finite() || !hi.is_finite() || lo >= hi {
        return Err(ControlError::InvalidConfig {
            what,
            value: if lo.is_finite() { hi } else { lo },
            why: "must be finite with min < max",
        });
    }
    Ok(())
}

impl<const N: usize> ImpedanceController<N> {
    /// A controller from gains, joint limits and the driver's command ranges.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] if a gain is negative, not finite or beyond the
    /// driver range, if a driver range is empty, if a joint's position range does not
    /// overlap the driver's, or if `N > 64`.
    pub fn new(
        gains: ImpedanceGains<N>,
        limits: JointLimits<N>,
        ranges: MitRanges,
    ) -> Result<Self, ControlError> {
        if N > 64 {
            return Err(ControlError::InvalidConfig {
                what: "joint count",
                value: N as f64,
                why: "at most 64 joints",
            });
        }
        check_range("MIT position range (rad)", ranges.position_rad)?;
        check_range("MIT velocity range (rad/s)", ranges.velocity_rad_s)?;
        check_range("MIT torque range (N·m)", ranges.torque_nm)?;
        for (what, value) in [
            ("MIT kp_max (N·m/rad)", ranges.kp_max),
            ("MIT kd_max (N·m·s/rad)", ranges.kd_max),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(ControlError::InvalidConfig {
                    what,
                    value,
                    why: "must be finite and >= 0",
                });
            }
        }
        for j in 0..N {
            let (kp, kd) = (gains.kp[j], gains.kd[j]);
            if !kp.is_finite() || kp < 0.0 || kp > ranges.kp_max {
                return Err(ControlError::InvalidConfig {
                    what: "kp (N·m/rad)",
                    value: kp,
                    why: "must be finite, >= 0 and <= the driver's kp_max",
                });
            }
            if !kd.is_finite() || kd < 0.0 || kd > ranges.kd_max {
                return Err(ControlError::InvalidConfig {
                    what: "kd (N·m·s/rad)",
                    value: kd,
                    why: "must be finite, >= 0 and <= the driver's kd_max",
                });
            }
        }
        let mut tau_max_nm = JointVector::zeros();
        let (mut q_min_rad, mut q_max_rad) = (JointVector::zeros(), JointVector::zeros());
        let (mut qd_min_rad_s, mut qd_max_rad_s) = (JointVector::zeros(), JointVector::zeros());
        let (mut ff_min_nm, mut ff_max_nm) = (JointVector::zeros(), JointVector::zeros());
        for j in 0..N {
            let qlo = limits.position_min_rad()[j].max(ranges.position_rad.0);
            let qhi = limits.position_max_rad()[j].min(ranges.position_rad.1);
            if qlo >= qhi {
                return Err(ControlError::InvalidConfig {
                    what: "joint position range (rad)",
                    value: limits.position_min_rad()[j],
                    why: "must overlap the driver's position range",
                });
            }
            q_min_rad[j] = qlo;
            q_max_rad[j] = qhi;
            let vmax = limits.velocity_max_rad_s()[j];
            qd_min_rad_s[j] = (-vmax).max(ranges.velocity_rad_s.0).min(0.0);
            qd_max_rad_s[j] = vmax.min(ranges.velocity_rad_s.1).max(0.0);
            let emax = limits.effort_max_nm()[j];
            tau_max_nm[j] = emax;
            ff_min_nm[j] = (-emax).max(ranges.torque_nm.0).min(0.0);
            ff_max_nm[j] = emax.min(ranges.torque_nm.1).max(0.0);
        }
        Ok(Self {
            gains,
            limits,
            ranges,
            tau_max_nm,
            qd_min_rad_s,
            qd_max_rad_s,
            q_min_rad,
            q_max_rad,
            ff_min_nm,
            ff_max_nm,
        })
    }

    /// The gains.
    #[must_use]
    pub fn gains(&self) -> &ImpedanceGains<N> {
        &self.gains
    }

    /// The joint limits.
    #[must_use]
    pub fn limits(&self) -> &JointLimits<N> {
        &self.limits
    }

    /// The driver's command ranges.
    #[must_use]
    pub fn ranges(&self) -> &MitRanges {
        &self.ranges
    }

    /// Joint `j`'s reference after clamping: position to the joint range (narrowed by
    /// the driver's), velocity to `±qd_max` (0 in position-only mode), feed-forward to
    /// the effort limit (narrowed by the driver's torque range); and whether any of the
    /// three changed. Inputs must be finite.
    #[inline(always)]
    fn clamp_joint(&self, j: usize, reference: &ImpedanceReference<N>) -> (f64, f64, f64, bool) {
        let q = reference.q_ref_rad[j];
        let qd = reference.qd_ref_rad_s[j];
        let ff = reference.tau_ff_nm[j];
        let qc = q.clamp(self.q_min_rad[j], self.q_max_rad[j]);
        let ffc = ff.clamp(self.ff_min_nm[j], self.ff_max_nm[j]);
        let (qdc, qd_changed) = match self.gains.mode {
            ImpedanceMode::PositionVelocity => {
                let c = qd.clamp(self.qd_min_rad_s[j], self.qd_max_rad_s[j]);
                (c, c != qd)
            }
            ImpedanceMode::PositionOnly => (0.0, false),
        };
        (qc, qdc, ffc, qc != q || qd_changed || ffc != ff)
    }

    /// `Ok` if every reference (and state) value is finite; otherwise the error naming
    /// the first bad one: references joint by joint (`q_ref`, `qd_ref`, `tau_ff`), then
    /// the state (`q`, `qd`).
    fn check_finite(
        reference: &ImpedanceReference<N>,
        state: Option<&JointState<N>>,
    ) -> Result<(), ControlError> {
        // One branch-free pass for the common case; the slow search only on failure.
        let mut ok = true;
        for j in 0..N {
            ok &= reference.q_ref_rad[j].is_finite()
                & reference.qd_ref_rad_s[j].is_finite()
                & reference.tau_ff_nm[j].is_finite();
        }
        if let Some(st) = state {
            for j in 0..N {
                ok &= st.position_rad[j].is_finite() & st.velocity_rad_s[j].is_finite();
            }
        }
        if ok {
            return Ok(());
        }
        for j in 0..N {
            finite(j, "q_ref", reference.q_ref_rad[j])?;
            finite(j, "qd_ref", reference.qd_ref_rad_s[j])?;
            finite(j, "tau_ff", reference.tau_ff_nm[j])?;
        }
        if let Some(st) = state {
            for j in 0..N {
                finite(j, "q", st.position_rad[j])?;
                finite(j, "qd", st.velocity_rad_s[j])?;
            }
        }
        Ok(())
    }

    /// The saturated torque for `reference` at the measured `state`.
    ///
    /// # Errors
    /// [`ControlError::JointNotFinite`] naming the first non-finite reference, position
    /// or velocity (no torque is computed from it).
    pub fn torque(
        &self,
        reference: &ImpedanceReference<N>,
        state: &JointState<N>,
    ) -> Result<ImpedanceOutput<N>, ControlError> {
        Self::check_finite(reference, Some(state))?;
        let mut torque_nm = JointVector::zeros();
        let (mut saturated, mut clamped) = (0u64, 0u64);
        for j in 0..N {
            let (q_ref, qd_ref, ff, changed) = self.clamp_joint(j, reference);
            let tau = self.gains.kp[j] * (q_ref - state.position_rad[j])
                + self.gains.kd[j] * (qd_ref - state.velocity_rad_s[j])
                + ff;
            let max = self.tau_max_nm[j];
            // Finite inputs can still overflow to infinity (clamp bounds it) or give NaN
            // from inf - inf (f64::clamp passes NaN through, so it is caught here).
            let sat = if tau.is_nan() {
                0.0
            } else {
                tau.clamp(-max, max)
            };
            saturated |= u64::from(sat != tau) << j;
            clamped |= u64::from(changed) << j;
            torque_nm[j] = sat;
        }
        Ok(ImpedanceOutput {
            torque_nm,
            saturated: JointSet(saturated),
            reference_clamped: JointSet(clamped),
        })
    }

    /// The per-joint driver commands `(p_des, v_des, kp, kd, t_ff)` for `reference`, with
    /// the same clamping as [`ImpedanceController::torque`]. In position-only mode
    /// `v_des = 0`, so the driver's `kd` damps the measured velocity only.
    ///
    /// # Errors
    /// [`ControlError::JointNotFinite`] naming the first non-finite reference.
    pub fn mit_commands(
        &self,
        reference: &ImpedanceReference<N>,
    ) -> Result<MitOutput<N>, ControlError> {
        Self::check_finite(reference, None)?;
        let mut clamped = 0u64;
        let commands = core::array::from_fn(|j| {
            let (p_des_rad, v_des_rad_s, t_ff_nm, changed) = self.clamp_joint(j, reference);
            clamped |= u64::from(changed) << j;
            MitCommand {
                p_des_rad,
                v_des_rad_s,
                kp: self.gains.kp[j],
                kd: self.gains.kd[j],
                t_ff_nm,
            }
        });
        Ok(MitOutput {
            commands,
            reference_clamped: JointSet(clamped),
        })
    }
}

fn finite(joint: usize, what: &'static str, value: f64) -> Result<f64, ControlError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ControlError::JointNotFinite { joint, what, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonav_core::Timestamp;

    fn piper() -> ImpedanceController<6> {
        ImpedanceController::new(
            ImpedanceGains::paper(),
            JointLimits::piper(),
            MitRanges::PIPER,
        )
        .unwrap()
    }

    #[test]
    fn law_matches_hand_computation() {
        let ctl = piper();
        let mut state = JointState::at_rest(Timestamp::ZERO, JointVector::repeat(0.0));
        state.position_rad[1] = 1.0;
        state.position_rad[2] = -1.0;
        state.velocity_rad_s[0] = 0.5;
        let reference = ImpedanceReference {
            q_ref_rad: JointVector::from([0.2, 1.1, -1.0, 0.0, 0.0, 0.0]),
            qd_ref_rad_s: JointVector::from([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            tau_ff_nm: JointVector::from([0.0, 0.3, 0.0, 0.0, 0.0, 0.0]),
        };
        let out = ctl.torque(&reference, &state).unwrap();
        assert!((out.torque_nm[0] - (8.0 * 0.2 + 0.1 * 0.5)).abs() < 1e-12);
        assert!((out.torque_nm[1] - (8.0 * 0.1 + 0.3)).abs() < 1e-12);
        assert!(out.saturated.is_empty() && out.reference_clamped.is_empty());
    }

    #[test]
    fn saturation_is_reported_per_joint() {
        let ctl = piper();
        let state = JointState::at_rest(
            Timestamp::ZERO,
            JointVector::from([2.0, 1.0, -1.0, 0.0, 0.0, 0.0]),
        );
        let mut reference = ImpedanceReference::hold(state.position_rad);
        reference.q_ref_rad[0] = -2.0; // 4 rad error * 8 = 32 N·m > 10 N·m
        let out = ctl.torque(&reference, &state).unwrap();
        assert_eq!(out.torque_nm[0], -10.0);
        assert_eq!(out.saturated, JointSet::EMPTY.with(0));
    }

    #[test]
    fn position_only_ignores_reference_velocity() {
        let gains = ImpedanceGains {
            kd: JointVector::repeat(0.2),
            ..ImpedanceGains::paper_position_only()
        };
        let ctl = ImpedanceController::new(gains, JointLimits::piper(), MitRanges::PIPER).unwrap();
        let mut state = JointState::at_rest(
            Timestamp::ZERO,
            JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]),
        );
        state.velocity_rad_s[0] = 1.0;
        let mut reference = ImpedanceReference::hold(state.position_rad);
        reference.qd_ref_rad_s[0] = 2.0;
        let out = ctl.torque(&reference, &state).unwrap();
        assert!(
            (out.torque_nm[0] + 0.2).abs() < 1e-12,
            "damping on measured velocity only"
        );
        let mit = ctl.mit_commands(&reference).unwrap();
        assert_eq!(mit.commands[0].v_des_rad_s, 0.0);
        assert!(out.reference_clamped.is_empty());
    }

    #[test]
    fn non_finite_input_is_an_error() {
        let ctl = piper();
        let mut state = JointState::at_rest(Timestamp::ZERO, JointVector::repeat(0.5));
        let reference = ImpedanceReference::hold(JointVector::repeat(0.5));
        state.velocity_rad_s[3] = f64::NAN;
        assert!(matches!(
            ctl.torque(&reference, &state),
            Err(ControlError::JointNotFinite {
                joint: 3,
                what: "qd",
                ..
            })
        ));
        let mut bad = reference;
        bad.tau_ff_nm[5] = f64::INFINITY;
        assert!(matches!(
            ctl.mit_commands(&bad),
            Err(ControlError::JointNotFinite {
                joint: 5,
                what: "tau_ff",
                ..
            })
        ));
    }

    #[test]
    fn rejects_gains_beyond_driver_range() {
        let mut gains = ImpedanceGains::<6>::paper();
        gains.kp[2] = 600.0;
        assert!(ImpedanceController::new(gains, JointLimits::piper(), MitRanges::PIPER).is_err());
        gains.kp[2] = -1.0;
        assert!(ImpedanceController::new(gains, JointLimits::piper(), MitRanges::PIPER).is_err());
    }
}
