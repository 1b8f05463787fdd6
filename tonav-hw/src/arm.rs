//! The [`Arm`] trait: a joint-space manipulator (its gripper, if any, is a
//! [`crate::Gripper`]).

use tonav_core::{JointState, JointVector, MitCommand};

use crate::ErrorType;

/// A manipulator with `N` actuated joints, commanded in joint space.
///
/// Every method that touches the device is fallible and none blocks for long: a call
/// sends at most a handful of frames or reads what has already arrived, so it can run
/// inside a 220 Hz control loop. Enabling is a request ([`Arm::enable`]); the device
/// is ready once [`Arm::is_enabled`] says so.
///
/// Impedance ("MIT") commands are executed by the motor drivers:
/// `tau = kp (p_des - q) + kd (v_des - qd) + t_ff` per joint.
///
/// Implementations: the Piper CAN driver ([`crate::piper::PiperArm`]) and the simulator.
pub trait Arm<const N: usize>: ErrorType {
    /// The latest complete joint state, stamped with the time it was measured.
    ///
    /// All joints come from the same feedback cycle.
    ///
    /// # Errors
    /// [`crate::ErrorKind::Disconnected`] if the device has gone quiet, others per
    /// implementation.
    fn read_state(&mut self) -> Result<JointState<N>, Self::Error>;

    /// Sends one impedance command per joint, applied by the motor drivers.
    ///
    /// # Errors
    /// [`crate::ErrorKind::LimitExceeded`] if a value is not finite or out of the
    /// device's range (nothing is sent then), [`crate::ErrorKind::NotEnabled`], bus errors.
    fn send_mit(&mut self, commands: &[MitCommand; N]) -> Result<(), Self::Error>;

    /// Sends a joint position target, rad, tracked by the device's own position loop.
    ///
    /// # Errors
    /// As [`Arm::send_mit`].
    fn send_position(&mut self, position_rad: &JointVector<N>) -> Result<(), Self::Error>;

    /// Requests that the joint drivers be enabled (powered and holding).
    ///
    /// # Errors
    /// Bus errors.
    fn enable(&mut self) -> Result<(), Self::Error>;

    /// Disables the joint drivers (they go limp: make sure the arm is supported).
    ///
    /// # Errors
    /// Bus errors.
    fn disable(&mut self) -> Result<(), Self::Error>;

    /// `true` once every joint driver reports being enabled.
    ///
    /// # Errors
    /// As [`Arm::read_state`].
    fn is_enabled(&mut self) -> Result<bool, Self::Error>;

    /// Sends the impedance law `tau = kp (q_ref - q) + kd (qd_ref - qd) + tau_ff` with the
    /// same gains on every joint (positions rad, velocities rad/s, torques N·m).
    ///
    /// # Errors
    /// As [`Arm::send_mit`].
    fn send_impedance(
        &mut self,
        q_ref_rad: &JointVector<N>,
        qd_ref_rad_s: &JointVector<N>,
        tau_ff_nm: &JointVector<N>,
        kp: f64,
        kd: f64,
    ) -> Result<(), Self::Error> {
        let commands = core::array::from_fn(|i| MitCommand {
            p_des_rad: q_ref_rad[i],
            v_des_rad_s: qd_ref_rad_s[i],
            kp,
            kd,
            t_ff_nm: tau_ff_nm[i],
        });
        self.send_mit(&commands)
    }

    /// Holds the joints where they are now: reads the state and sends an impedance
    /// command to it with zero velocity and feed-forward, gains `kp` (N·m/rad) and `kd`
    /// (N·m·s/rad) on every joint. What a controller sends when it must stop moving the
    /// arm without letting it fall ([`Arm::disable`] would).
    ///
    /// # Errors
    /// As [`Arm::read_state`] and [`Arm::send_mit`].
    fn hold(&mut self, kp: f64, kd: f64) -> Result<(), Self::Error> {
        let q = self.read_state()?.position_rad;
        let zero = JointVector::zeros();
        self.send_impedance(&q, &zero, &zero, kp, kd)
    }
}

impl<const N: usize, T: Arm<N> + ?Sized> Arm<N> for &mut T {
    fn read_state(&mut self) -> Result<JointState<N>, Self::Error> {
        T::read_state(self)
    }
    fn send_mit(&mut self, commands: &[MitCommand; N]) -> Result<(), Self::Error> {
        T::send_mit(self, commands)
    }
    fn send_position(&mut self, position_rad: &JointVector<N>) -> Result<(), Self::Error> {
        T::send_position(self, position_rad)
    }
    fn enable(&mut self) -> Result<(), Self::Error> {
        T::enable(self)
    }
    fn disable(&mut self) -> Result<(), Self::Error> {
        T::disable(self)
    }
    fn is_enabled(&mut self) -> Result<bool, Self::Error> {
        T::is_enabled(self)
    }
    fn hold(&mut self, kp: f64, kd: f64) -> Result<(), Self::Error> {
        T::hold(self, kp, kd)
    }
    fn send_impedance(
        &mut self,
        q_ref_rad: &JointVector<N>,
        qd_ref_rad_s: &JointVector<N>,
        tau_ff_nm: &JointVector<N>,
        kp: f64,
        kd: f64,
    ) -> Result<(), Self::Error> {
        T::send_impedance(self, q_ref_rad, qd_ref_rad_s, tau_ff_nm, kp, kd)
    }
}
