//! Encoding of host-to-arm command frames, byte for byte as `piper_sdk` 0.6.2 sends them.

use tonav_core::{MitCommand, MitRanges};

use crate::can::CanFrame;

/// CAN ids of the Piper protocol (V2, default id base).
pub mod ids {
    /// Motion control 1: quick stop / resume, trajectory, drag-teach.
    pub const MOTION_CTRL_1: u16 = 0x150;
    /// Motion control 2: control mode, move mode, speed, MIT flag.
    pub const MOTION_CTRL_2: u16 = 0x151;
    /// Joint position target J1, J2 (then `+1`: J3, J4; `+2`: J5, J6).
    pub const JOINT_CTRL_12: u16 = 0x155;
    /// Gripper command.
    pub const GRIPPER_CTRL: u16 = 0x159;
    /// MIT frame of joint 1; joint `n` (1-based) uses `0x159 + n`.
    pub const MIT_CTRL_1: u16 = 0x15A;
    /// Motor enable / disable.
    pub const MOTOR_ENABLE: u16 = 0x471;
    /// Firmware version query (request and the ASCII reply chunks).
    pub const FIRMWARE: u16 = 0x4AF;
    /// Arm status feedback.
    pub const ARM_STATUS: u16 = 0x2A1;
    /// Joint angle feedback J1, J2 (then J3, J4 at `+1`, J5, J6 at `+2`).
    pub const JOINT_FEEDBACK_12: u16 = 0x2A5;
    /// Gripper feedback.
    pub const GRIPPER_FEEDBACK: u16 = 0x2A8;
    /// High-speed driver feedback of motor 1 (motor `n` at `0x250 + n`).
    pub const HIGH_SPEED_1: u16 = 0x251;
    /// Low-speed driver feedback of motor 1 (motor `n` at `0x260 + n`).
    pub const LOW_SPEED_1: u16 = 0x261;
}

/// Why a command could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CodecError {
    /// A value is NaN or infinite.
    #[error("{field} of joint {joint} is not finite ({value})")]
    NotFinite {
        /// Which field.
        field: &'static str,
        /// 1-based joint (0 where not per joint).
        joint: u8,
        /// The value.
        value: f64,
    },
    /// A value lies outside what the wire format can carry.
    #[error("{field} of joint {joint} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Which field.
        field: &'static str,
        /// 1-based joint (0 where not per joint).
        joint: u8,
        /// The value.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// A joint / motor number the command does not address.
    #[error("motor number {0} is not valid here")]
    InvalidMotor(u8),
    /// A byte-valued field holds a code the protocol does not define.
    #[error("{field} = {value:#04x} is not a valid code")]
    InvalidCode {
        /// Which field.
        field: &'static str,
        /// The code.
        value: u8,
    },
    /// A frame to decode has the wrong id, length or checksum.
    #[error("malformed frame {id:#x}: {what}")]
    Malformed {
        /// The frame id.
        id: u16,
        /// What was wrong.
        what: &'static str,
    },
}

impl crate::Error for CodecError {
    fn kind(&self) -> crate::ErrorKind {
        match self {
            Self::Malformed { .. } => crate::ErrorKind::Bus,
            _ => crate::ErrorKind::LimitExceeded,
        }
    }
}

/// What to do with a finite command value outside the wire range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum RangePolicy {
    /// Return [`CodecError::OutOfRange`] (the default). The SDK instead wraps such
    /// values into unrelated bits; this crate never does.
    #[default]
    Reject,
    /// Clamp into the range.
    Clamp,
}

/// The SDK's float-to-unsigned conversion (`FloatToUint`), bit for bit:
/// `int((x - min) * float((1 << bits) - 1) / (max - min))`, evaluated in f64 from left to
/// right and truncated toward zero. The caller guarantees `min <= x <= max`.
#[must_use]
pub fn float_to_uint(x: f64, min: f64, max: f64, bits: u32) -> u32 {
    let steps = ((1u32 << bits) - 1) as f64;
    // In range, the value lies in [0, steps]: the cast is exact truncation.
    ((x - min) * steps / (max - min)) as u32
}

/// The value a quantised field stands for: `min + u * (max - min) / (2^bits - 1)`.
#[must_use]
pub fn uint_to_float(u: u32, min: f64, max: f64, bits: u32) -> f64 {
    let steps = ((1u32 << bits) - 1) as f64;
    min + f64::from(u) * (max - min) / steps
}

fn checked(
    field: &'static str,
    joint: u8,
    value: f64,
    min: f64,
    max: f64,
    policy: RangePolicy,
) -> Result<f64, CodecError> {
    if !value.is_finite() {
        return Err(CodecError::NotFinite {
            field,
            joint,
            value,
        });
    }
    if value >= min && value <= max {
        return Ok(value);
    }
    match policy {
        RangePolicy::Clamp => Ok(value.clamp(min, max)),
        RangePolicy::Reject => Err(CodecError::OutOfRange {
            field,
            joint,
            value,
            min,
            max,
        }),
    }
}

/// The two layouts of the MIT frame (0x15A to 0x15F).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum MitCodec {
    /// Firmware up to S-V1.8-7 (and `piper_sdk` 0.6.2): 8-bit torque over ±8 N·m and a
    /// 4-bit checksum; MIT move-mode code 0x04.
    Legacy,
    /// Firmware S-V1.8-8 and later: 12-bit torque over ±16 N·m, no checksum; MIT
    /// move-mode code 0x06.
    V188,
}

/// Wire range of the MIT position, rad ([`MitRanges::PIPER`]).
pub const MIT_POS_RANGE: (f64, f64) = MitRanges::PIPER.position_rad;
/// Wire range of the MIT velocity, rad/s ([`MitRanges::PIPER`]).
pub const MIT_VEL_RANGE: (f64, f64) = MitRanges::PIPER.velocity_rad_s;
/// Wire range of the MIT position gain ([`MitRanges::PIPER`]).
pub const MIT_KP_RANGE: (f64, f64) = (0.0, MitRanges::PIPER.kp_max);
/// Wire range of the MIT velocity gain: symmetric about zero as the SDK encodes it
/// (only `0..=kd_max` of [`MitRanges::PIPER`] is ever sent).
pub const MIT_KD_RANGE: (f64, f64) = (-MitRanges::PIPER.kd_max, MitRanges::PIPER.kd_max);

impl MitCodec {
    /// The wire range of the feed-forward torque, N·m (after any pre-scaling).
    #[must_use]
    pub const fn torque_range(self) -> (f64, f64) {
        match self {
            Self::Legacy => MitRanges::PIPER.torque_nm,
            Self::V188 => MitRanges::PIPER_V188.torque_nm,
        }
    }

    /// Bits of the torque field.
    #[must_use]
    pub const fn torque_bits(self) -> u32 {
        match self {
            Self::Legacy => 8,
            Self::V188 => 12,
        }
    }

    /// The move-mode code that selects MIT control in 0x151 and that 0x2A1 reports.
    #[must_use]
    pub const fn mit_move_mode(self) -> u8 {
        match self {
            Self::Legacy => ModeCtrl::MOVE_MIT,
            Self::V188 => ModeCtrl::MOVE_MIT_V188,
        }
    }

    /// The MIT frame for `joint` (1 to 6) with wire-level values (torque already
    /// pre-scaled, see [`crate::piper::TorqueScaling`]).
    ///
    /// ```
    /// use tonav_core::MitCommand;
    /// use tonav_hw::piper::{MitCodec, RangePolicy};
    /// // The SDK's defaults (0, 0, 10, 0.8, 0) on joint 1:
    /// let cmd = MitCommand { p_des_rad: 0.0, v_des_rad_s: 0.0, kp: 10.0, kd: 0.8, t_ff_nm: 0.0 };
    /// let f = MitCodec::Legacy.encode(1, &cmd, RangePolicy::Reject).unwrap();
    /// assert_eq!((f.id(), f.data()), (0x15A, &[0x7f, 0xff, 0x7f, 0xf0, 0x51, 0x94, 0x77, 0xfd][..]));
    /// ```
    ///
    /// # Errors
    /// [`CodecError::InvalidMotor`] for a joint outside 1..=6; [`CodecError::NotFinite`];
    /// [`CodecError::OutOfRange`] under [`RangePolicy::Reject`].
    pub fn encode(
        self,
        joint: u8,
        cmd: &MitCommand,
        policy: RangePolicy,
    ) -> Result<CanFrame, CodecError> {
        if !(1..=6).contains(&joint) {
            return Err(CodecError::InvalidMotor(joint));
        }
        let q = |field, value, (min, max): (f64, f64), bits| {
            checked(field, joint, value, min, max, policy).map(|v| float_to_uint(v, min, max, bits))
        };
        let p = q("position", cmd.p_des_rad, MIT_POS_RANGE, 16)?;
        let v = q("velocity", cmd.v_des_rad_s, MIT_VEL_RANGE, 12)?;
        let kp = q("kp", cmd.kp, MIT_KP_RANGE, 12)?;
        let kd = q("kd", cmd.kd, MIT_KD_RANGE, 12)?;
        let t = q(
            "feed-forward torque",
            cmd.t_ff_nm,
            self.torque_range(),
            self.torque_bits(),
        )?;
        let mut d = [
            (p >> 8) as u8,
            p as u8,
            (v >> 4) as u8,
            (((v & 0xF) << 4) | ((kp >> 8) & 0xF)) as u8,
            kp as u8,
            (kd >> 4) as u8,
            0,
            0,
        ];
        match self {
            Self::Legacy => {
                d[6] = (((kd & 0xF) << 4) | ((t >> 4) & 0xF)) as u8;
                let crc = d[..7].iter().fold(0u8, |a, b| a ^ b) & 0x0F;
                d[7] = (((t & 0xF) << 4) as u8) | crc;
            }
            Self::V188 => {
                d[6] = (((kd & 0xF) << 4) | ((t >> 8) & 0xF)) as u8;
                d[7] = t as u8;
            }
        }
        Ok(CanFrame::with_data8(
            ids::MIT_CTRL_1 + u16::from(joint) - 1,
            d,
        ))
    }

    /// Decodes an MIT frame into its joint (1 to 6) and the quantised values it carries
    /// (what the motor driver will use).
    ///
    /// # Errors
    /// [`CodecError::Malformed`] for another id, a length other than 8 or (legacy) a
    /// wrong checksum.
    pub fn decode(self, frame: &CanFrame) -> Result<(u8, MitCommand), CodecError> {
        let id = frame.id();
        if !(ids::MIT_CTRL_1..ids::MIT_CTRL_1 + 6).contains(&id) {
            return Err(CodecError::Malformed {
                id,
                what: "not an MIT frame id",
            });
        }
        if frame.len() != 8 {
            return Err(CodecError::Malformed {
                id,
                what: "length is not 8",
            });
        }
        let d = frame.padded();
        let b = |i: usize| u32::from(d[i]);
        let p = (b(0) << 8) | b(1);
        let v = (b(2) << 4) | (b(3) >> 4);
        let kp = ((b(3) & 0xF) << 8) | b(4);
        let kd = (b(5) << 4) | (b(6) >> 4);
        let t = match self {
            Self::Legacy => {
                let crc = d[..7].iter().fold(0u8, |a, b| a ^ b) & 0x0F;
                if crc != d[7] & 0x0F {
                    return Err(CodecError::Malformed {
                        id,
                        what: "checksum mismatch",
                    });
                }
                ((b(6) & 0xF) << 4) | (b(7) >> 4)
            }
            Self::V188 => ((b(6) & 0xF) << 8) | b(7),
        };
        let (tmin, tmax) = self.torque_range();
        let f = |u, (min, max): (f64, f64), bits| uint_to_float(u, min, max, bits);
        Ok((
            (id - ids::MIT_CTRL_1 + 1) as u8,
            MitCommand {
                p_des_rad: f(p, MIT_POS_RANGE, 16),
                v_des_rad_s: f(v, MIT_VEL_RANGE, 12),
                kp: f(kp, MIT_KP_RANGE, 12),
                kd: f(kd, MIT_KD_RANGE, 12),
                t_ff_nm: f(t, (tmin, tmax), self.torque_bits()),
            },
        ))
    }

    /// One quantisation step of each field `(position, velocity, kp, kd, torque)`.
    #[must_use]
    pub fn steps(self) -> [f64; 5] {
        let s = |(min, max): (f64, f64), bits: u32| (max - min) / ((1u32 << bits) - 1) as f64;
        [
            s(MIT_POS_RANGE, 16),
            s(MIT_VEL_RANGE, 12),
            s(MIT_KP_RANGE, 12),
            s(MIT_KD_RANGE, 12),
            s(self.torque_range(), self.torque_bits()),
        ]
    }
}

/// Motion control 2 (0x151): control mode, move mode, speed and the MIT flag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ModeCtrl {
    /// Control mode (`CTRL_*`).
    pub ctrl_mode: u8,
    /// Move mode (`MOVE_*`).
    pub move_mode: u8,
    /// Speed, percent of maximum (0 to 100).
    pub speed_percent: u8,
    /// `MIT_MODE_*`.
    pub mit_mode: u8,
    /// Residence time at offline trajectory points, s (255 = end of trajectory).
    pub residence_time: u8,
    /// Installation position (0 invalid, 1 horizontal, 2 side-left, 3 side-right).
    pub installation_pos: u8,
}

impl ModeCtrl {
    /// Standby.
    pub const CTRL_STANDBY: u8 = 0x00;
    /// Commands over CAN.
    pub const CTRL_CAN: u8 = 0x01;
    /// Commands over Ethernet.
    pub const CTRL_ETHERNET: u8 = 0x03;
    /// Commands over Wi-Fi.
    pub const CTRL_WIFI: u8 = 0x04;
    /// Offline trajectory.
    pub const CTRL_OFFLINE: u8 = 0x07;
    /// MOVE P (Cartesian point to point).
    pub const MOVE_P: u8 = 0x00;
    /// MOVE J (joint space).
    pub const MOVE_J: u8 = 0x01;
    /// MOVE L (linear).
    pub const MOVE_L: u8 = 0x02;
    /// MOVE C (circular).
    pub const MOVE_C: u8 = 0x03;
    /// MOVE M: per-joint MIT control on firmware before S-V1.8-8.
    pub const MOVE_MIT: u8 = 0x04;
    /// MOVE CPV.
    pub const MOVE_CPV: u8 = 0x05;
    /// Per-joint MIT control on firmware S-V1.8-8 and later.
    pub const MOVE_MIT_V188: u8 = 0x06;
    /// Position-velocity mode.
    pub const MIT_MODE_POSITION_VELOCITY: u8 = 0x00;
    /// MIT mode.
    pub const MIT_MODE_MIT: u8 = 0xAD;
    /// Invalid (no change).
    pub const MIT_MODE_INVALID: u8 = 0xFF;

    /// "CAN control, MIT move mode, MIT flag" for `codec`: what the SDK's MIT demo sends
    /// before its MIT frames.
    #[must_use]
    pub const fn mit(codec: MitCodec) -> Self {
        Self {
            ctrl_mode: Self::CTRL_CAN,
            move_mode: codec.mit_move_mode(),
            speed_percent: 0,
            mit_mode: Self::MIT_MODE_MIT,
            residence_time: 0,
            installation_pos: 0,
        }
    }

    /// "CAN control, MOVE J at `speed_percent`, position-velocity mode".
    #[must_use]
    pub const fn joint_position(speed_percent: u8) -> Self {
        Self {
            ctrl_mode: Self::CTRL_CAN,
            move_mode: Self::MOVE_J,
            speed_percent,
            mit_mode: Self::MIT_MODE_POSITION_VELOCITY,
            residence_time: 0,
            installation_pos: 0,
        }
    }

    /// The 0x151 frame.
    ///
    /// Accepts exactly what the SDK accepts, plus move mode 0x06 (MIT on firmware
    /// S-V1.8-8 and later, which `piper_sdk` 0.6.2 predates).
    ///
    /// # Errors
    /// [`CodecError::InvalidCode`] naming the field, or [`CodecError::OutOfRange`] for a
    /// speed above 100 %.
    pub fn encode(&self) -> Result<CanFrame, CodecError> {
        let code = |field, value: u8, ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(CodecError::InvalidCode { field, value })
            }
        };
        code(
            "control mode",
            self.ctrl_mode,
            matches!(self.ctrl_mode, 0x00 | 0x01 | 0x03 | 0x04 | 0x07),
        )?;
        code("move mode", self.move_mode, self.move_mode <= 0x06)?;
        if self.speed_percent > 100 {
            return Err(CodecError::OutOfRange {
                field: "speed percent",
                joint: 0,
                value: f64::from(self.speed_percent),
                min: 0.0,
                max: 100.0,
            });
        }
        code(
            "MIT mode",
            self.mit_mode,
            matches!(self.mit_mode, 0x00 | 0xAD | 0xFF),
        )?;
        code(
            "installation position",
            self.installation_pos,
            self.installation_pos <= 3,
        )?;
        Ok(CanFrame::with_data8(
            ids::MOTION_CTRL_2,
            [
                self.ctrl_mode,
                self.move_mode,
                self.speed_percent,
                self.mit_mode,
                self.residence_time,
                self.installation_pos,
                0,
                0,
            ],
        ))
    }
}

/// Motion control 1 (0x150): quick stop / resume, trajectory and drag-teach control.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MotionCtrl {
    /// 0 none, 1 quick stop, 2 resume (the arm loses power and drops).
    pub emergency_stop: u8,
    /// Trajectory control, 0 to 8.
    pub track_ctrl: u8,
    /// Drag-teach control, 0 to 7.
    pub drag_teach: u8,
}

impl MotionCtrl {
    /// Quick stop.
    pub const QUICK_STOP: Self = Self {
        emergency_stop: 1,
        track_ctrl: 0,
        drag_teach: 0,
    };
    /// Resume after a quick stop (the SDK's `ResetPiper`).
    pub const RESUME: Self = Self {
        emergency_stop: 2,
        track_ctrl: 0,
        drag_teach: 0,
    };

    /// The 0x150 frame.
    ///
    /// # Errors
    /// [`CodecError::InvalidCode`] for a field above its range.
    pub fn encode(&self) -> Result<CanFrame, CodecError> {
        for (field, value, max) in [
            ("emergency stop", self.emergency_stop, 2),
            ("track control", self.track_ctrl, 8),
            ("drag teach", self.drag_teach, 7),
        ] {
            if value > max {
                return Err(CodecError::InvalidCode { field, value });
            }
        }
        Ok(CanFrame::with_data8(
            ids::MOTION_CTRL_1,
            [
                self.emergency_stop,
                self.track_ctrl,
                self.drag_teach,
                0,
                0,
                0,
                0,
                0,
            ],
        ))
    }
}

/// Motor number that addresses all six joint motors in 0x471 (the SDK's `EnablePiper`).
pub const ALL_JOINT_MOTORS: u8 = 7;
/// Motor number that addresses every motor including the gripper (per the message docs).
pub const ALL_MOTORS: u8 = 0xFF;

/// The enable (`true`) or disable frame (0x471) for `motor` (1 to 6, 7 or 0xFF).
///
/// # Errors
/// [`CodecError::InvalidMotor`] for any other motor number.
pub fn encode_enable(motor: u8, enable: bool) -> Result<CanFrame, CodecError> {
    if !matches!(motor, 1..=7 | 0xFF) {
        return Err(CodecError::InvalidMotor(motor));
    }
    Ok(CanFrame::with_data8(
        ids::MOTOR_ENABLE,
        [motor, if enable { 0x02 } else { 0x01 }, 0, 0, 0, 0, 0, 0],
    ))
}

/// The firmware version query (0x4AF `01 00 …`).
#[must_use]
pub const fn encode_firmware_query() -> CanFrame {
    CanFrame::with_data8(ids::FIRMWARE, [1, 0, 0, 0, 0, 0, 0, 0])
}

/// The three joint position frames (0x155 to 0x157), targets in 0.001°.
#[must_use]
pub fn encode_joint_position(mdeg: &[i32; 6]) -> [CanFrame; 3] {
    core::array::from_fn(|k| {
        let (a, b) = (mdeg[2 * k].to_be_bytes(), mdeg[2 * k + 1].to_be_bytes());
        CanFrame::with_data8(
            ids::JOINT_CTRL_12 + k as u16,
            [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]],
        )
    })
}

/// Radians to the protocol's 0.001° integers, rounded half away from zero
/// (`round(rad * 180000 / pi)`, the SDK demo's conversion).
///
/// # Errors
/// [`CodecError::NotFinite`]; [`CodecError::OutOfRange`] beyond the int32 range.
pub fn mdeg_from_rad(joint: u8, rad: f64) -> Result<i32, CodecError> {
    if !rad.is_finite() {
        return Err(CodecError::NotFinite {
            field: "joint position",
            joint,
            value: rad,
        });
    }
    let mdeg = round_half_away(rad * (180_000.0 / core::f64::consts::PI));
    if mdeg < f64::from(i32::MIN) || mdeg > f64::from(i32::MAX) {
        return Err(CodecError::OutOfRange {
            field: "joint position",
            joint,
            value: rad,
            min: f64::from(i32::MIN) * core::f64::consts::PI / 180_000.0,
            max: f64::from(i32::MAX) * core::f64::consts::PI / 180_000.0,
        });
    }
    Ok(mdeg as i32)
}

/// Rounds to the nearest integer, halves away from zero (no `std` needed).
pub(crate) fn round_half_away(x: f64) -> f64 {
    let t = x as i64 as f64; // truncation; callers pass values well inside i64
    let frac = x - t;
    if frac >= 0.5 {
        t + 1.0
    } else if frac <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

/// The gripper command (0x159).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GripperCtrl {
    /// Jaw stroke, 0.001 mm (µm).
    pub angle_um: i32,
    /// Effort, 0.001 N·m, 0 to 5000.
    pub effort_mnm: u16,
    /// 0 disable, 1 enable, 2 disable and clear error, 3 enable and clear error.
    pub code: u8,
    /// 0, or 0xAE to take the current position as zero.
    pub set_zero: u8,
}

impl GripperCtrl {
    /// Largest accepted effort, 0.001 N·m.
    pub const MAX_EFFORT_MNM: u16 = 5000;

    /// The 0x159 frame.
    ///
    /// # Errors
    /// [`CodecError::OutOfRange`] for effort above 5000; [`CodecError::InvalidCode`]
    /// for a code above 3 or a set-zero byte other than 0 / 0xAE.
    pub fn encode(&self) -> Result<CanFrame, CodecError> {
        if self.effort_mnm > Self::MAX_EFFORT_MNM {
            return Err(CodecError::OutOfRange {
                field: "gripper effort (0.001 N·m)",
                joint: 7,
                value: f64::from(self.effort_mnm),
                min: 0.0,
                max: f64::from(Self::MAX_EFFORT_MNM),
            });
        }
        if self.code > 3 {
            return Err(CodecError::InvalidCode {
                field: "gripper code",
                value: self.code,
            });
        }
        if !matches!(self.set_zero, 0x00 | 0xAE) {
            return Err(CodecError::InvalidCode {
                field: "gripper set-zero",
                value: self.set_zero,
            });
        }
        let a = self.angle_um.to_be_bytes();
        let e = self.effort_mnm.to_be_bytes();
        Ok(CanFrame::with_data8(
            ids::GRIPPER_CTRL,
            [a[0], a[1], a[2], a[3], e[0], e[1], self.code, self.set_zero],
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_encodes_below_midpoint_like_the_sdk() {
        assert_eq!(float_to_uint(0.0, -12.5, 12.5, 16), 32767);
        assert_eq!(float_to_uint(0.0, -45.0, 45.0, 12), 2047);
        assert_eq!(float_to_uint(0.0, -8.0, 8.0, 8), 127);
        assert_eq!(float_to_uint(12.5, -12.5, 12.5, 16), 65535);
        assert_eq!(float_to_uint(-12.5, -12.5, 12.5, 16), 0);
    }

    #[test]
    fn rejects_non_finite_even_when_clamping() {
        let cmd = MitCommand {
            kd: f64::NAN,
            ..MitCommand::default()
        };
        for policy in [RangePolicy::Reject, RangePolicy::Clamp] {
            assert!(matches!(
                MitCodec::Legacy.encode(1, &cmd, policy),
                Err(CodecError::NotFinite { field: "kd", .. })
            ));
        }
    }

    #[test]
    fn clamp_policy_saturates_instead_of_wrapping() {
        let cmd = MitCommand {
            t_ff_nm: 12.0,
            ..MitCommand::default()
        };
        let f = MitCodec::Legacy
            .encode(3, &cmd, RangePolicy::Clamp)
            .unwrap();
        let (joint, back) = MitCodec::Legacy.decode(&f).unwrap();
        assert_eq!(joint, 3);
        assert_eq!(back.t_ff_nm, 8.0);
        assert!(
            MitCodec::Legacy
                .encode(3, &cmd, RangePolicy::Reject)
                .is_err()
        );
    }

    #[test]
    fn legacy_decode_checks_the_crc() {
        let f = MitCodec::Legacy
            .encode(1, &MitCommand::default(), RangePolicy::Reject)
            .unwrap();
        let mut d = f.padded();
        d[7] ^= 0x01;
        assert!(
            MitCodec::Legacy
                .decode(&CanFrame::with_data8(f.id(), d))
                .is_err()
        );
    }

    #[test]
    fn rounding_is_half_away_from_zero() {
        assert_eq!(round_half_away(2.5), 3.0);
        assert_eq!(round_half_away(-2.5), -3.0);
        assert_eq!(round_half_away(2.4999), 2.0);
        assert_eq!(mdeg_from_rad(1, core::f64::consts::FRAC_PI_2), Ok(90_000));
        assert!(mdeg_from_rad(1, 1e9).is_err());
    }
}
