//! The AgileX Piper arm over CAN: a pure `no_std` codec that matches AgileX's own
//! `piper_sdk` (0.6.2, protocol V2) byte for byte, and a driver ([`PiperArm`]) that
//! owns a [`crate::can::CanBus`] and implements [`crate::Arm`].
//!
//! Wire format: classic CAN, 11-bit ids, DLC 8, big-endian fields, 1 Mbit/s.
//!
//! Deliberate differences from the SDK:
//! - out-of-range command values are rejected with [`CodecError::OutOfRange`] (or
//!   clamped under [`RangePolicy::Clamp`]) instead of being wrapped into unrelated bits;
//!   non-finite values are always rejected;
//! - the firmware version is parsed with all its patch digits (`S-V1.8-10`), and
//!   firmware S-V1.8-8 and later get the 12-bit-torque MIT frame and move mode 0x06,
//!   which `piper_sdk` 0.6.2 does not know;
//! - feedback frames shorter than 8 bytes are reported as malformed instead of being
//!   decoded from the bytes present.
//!
//! With `std`, [`VirtualPiper`] is the arm's side of the protocol over any
//! [`crate::Arm`] (feedback encoded with [`encode_feedback`]): a virtual bus for dry
//! runs and tests of the driver against a simulated arm.

mod codec;
#[cfg(feature = "std")]
mod describe;
mod driver;
mod feedback;
mod firmware;
#[cfg(feature = "std")]
mod virtual_arm;

pub use codec::{
    ALL_JOINT_MOTORS, ALL_MOTORS, CodecError, GripperCtrl, MIT_KD_RANGE, MIT_KP_RANGE,
    MIT_POS_RANGE, MIT_VEL_RANGE, MitCodec, ModeCtrl, MotionCtrl, RangePolicy, encode_enable,
    encode_firmware_query, encode_joint_position, float_to_uint, ids, mdeg_from_rad, uint_to_float,
};
#[cfg(feature = "std")]
pub use describe::{describe_frame, hex, is_motion_frame};
pub use driver::{FeedbackRates, PiperArm, PiperConfig, PiperError, RateTracker};
pub use feedback::{
    ArmStatus, DriverStatus, EFFORT_PER_CURRENT, Feedback, GripperFeedback, HighSpeed, JointAngles,
    LowSpeed, MAX_PLAUSIBLE_GRIPPER_UM, MAX_PLAUSIBLE_JOINT_MDEG, decode_feedback,
};
pub use firmware::{
    FIRMWARE_FIELD_LEN, FirmwareAssembler, FirmwareBand, FirmwareVersion, PIPER_TORQUE_B_J123,
    PIPER_TORQUE_C_J456, TorqueScaling,
};
#[cfg(feature = "std")]
pub use virtual_arm::{VirtualPiper, VirtualPiperConfig, VirtualPiperStats, encode_feedback};
