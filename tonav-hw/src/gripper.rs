//! The [`Gripper`] trait: the end effector of an arm that has one.

use tonav_core::Timestamp;

use crate::ErrorType;

/// What the gripper should do: open to a width and squeeze with at most an effort.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GripperCommand {
    /// Target opening (jaw stroke), m. `0` is closed.
    pub opening_m: f64,
    /// Maximum gripping effort, N·m (the Piper's unit; a linear gripper reads it as N).
    pub effort_nm: f64,
}

/// What the gripper reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GripperState {
    /// When the state was measured.
    pub stamp: Timestamp,
    /// Current opening (jaw stroke), m.
    pub opening_m: f64,
    /// Current effort, N·m.
    pub effort_nm: f64,
    /// `true` if the gripper's driver is enabled.
    pub enabled: bool,
}

/// A gripper: an opening commanded with an effort limit, and its state.
///
/// Separate from [`crate::Arm`] so that an arm without one implements only `Arm`, and
/// code that needs a gripper says so in its bounds (`A: Arm<6> + Gripper`).
/// Implementations: the Piper CAN driver ([`crate::piper::PiperArm`]) and the simulator.
pub trait Gripper: ErrorType {
    /// Commands the gripper.
    ///
    /// # Errors
    /// [`crate::ErrorKind::LimitExceeded`] for values out of range, bus errors.
    fn send_gripper(&mut self, command: &GripperCommand) -> Result<(), Self::Error>;

    /// The latest gripper state.
    ///
    /// # Errors
    /// As [`Gripper::send_gripper`].
    fn read_gripper(&mut self) -> Result<GripperState, Self::Error>;
}

impl<T: Gripper + ?Sized> Gripper for &mut T {
    fn send_gripper(&mut self, command: &GripperCommand) -> Result<(), Self::Error> {
        T::send_gripper(self, command)
    }
    fn read_gripper(&mut self) -> Result<GripperState, Self::Error> {
        T::read_gripper(self)
    }
}
