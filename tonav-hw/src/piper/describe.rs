//! What a host-to-arm frame means, in words: for logs and dry runs, so that a person can
//! read what would have been sent to the arm.

use alloc::borrow::ToOwned;
use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec::Vec;

use super::{MitCodec, ids};
use crate::can::CanFrame;

/// `true` for a host-to-arm frame that powers or moves the arm: motion control
/// (0x150, 0x151), joint position (0x155..0x157), gripper (0x159), MIT (0x15A..0x15F)
/// and motor enable (0x471).
#[must_use]
pub fn is_motion_frame(id: u16) -> bool {
    matches!(
        id,
        ids::MOTION_CTRL_1
            | ids::MOTION_CTRL_2
            | ids::JOINT_CTRL_12..=0x157
            | ids::GRIPPER_CTRL
            | ids::MIT_CTRL_1..=0x15F
            | ids::MOTOR_ENABLE
    )
}

/// The frame's data bytes as hex (`"01 A2 ..."`).
#[must_use]
pub fn hex(data: &[u8]) -> String {
    data.iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// What a host-to-arm frame means, decoded with the codec of the firmware
/// (`codec`; MIT frames need it).
#[must_use]
pub fn describe_frame(frame: &CanFrame, codec: Option<MitCodec>) -> String {
    let d = frame.padded();
    match frame.id() {
        ids::FIRMWARE => "firmware version query".to_owned(),
        ids::MOTOR_ENABLE => format!(
            "{} motor {}",
            match d[1] {
                0x02 => "enable",
                0x01 => "disable",
                _ => "enable/disable?",
            },
            if d[0] == 7 {
                "1-6".to_owned()
            } else {
                d[0].to_string()
            }
        ),
        ids::MOTION_CTRL_1 => match d[0] {
            1 => "quick stop".to_owned(),
            2 => "resume (drivers drop)".to_owned(),
            _ => format!("motion control 1 track {} drag {}", d[1], d[2]),
        },
        ids::MOTION_CTRL_2 => format!(
            "mode: control {:#04x}, move {:#04x}{}, speed {} %, mit {:#04x}",
            d[0],
            d[1],
            match d[1] {
                0x01 => " (MOVE J)",
                0x04 | 0x06 => " (MIT)",
                _ => "",
            },
            d[2],
            d[3]
        ),
        id @ ids::JOINT_CTRL_12..=0x157 => {
            let k = (id - ids::JOINT_CTRL_12) * 2 + 1;
            let a = i32::from_be_bytes([d[0], d[1], d[2], d[3]]);
            let b = i32::from_be_bytes([d[4], d[5], d[6], d[7]]);
            format!(
                "position J{k} {:+.4} rad, J{} {:+.4} rad",
                f64::from(a).to_radians() / 1000.0,
                k + 1,
                f64::from(b).to_radians() / 1000.0
            )
        }
        ids::GRIPPER_CTRL => format!(
            "gripper {:.4} m, effort {:.3} N·m, code {}",
            f64::from(i32::from_be_bytes([d[0], d[1], d[2], d[3]])) * 1e-6,
            f64::from(u16::from_be_bytes([d[4], d[5]])) * 1e-3,
            d[6]
        ),
        ids::MIT_CTRL_1..=0x15F => match codec.map(|c| c.decode(frame)) {
            Some(Ok((j, c))) => format!(
                "MIT J{j} p {:+.4} rad, v {:+.3} rad/s, kp {:.1}, kd {:.3}, t {:+.3} N·m (wire)",
                c.p_des_rad, c.v_des_rad_s, c.kp, c.kd, c.t_ff_nm
            ),
            Some(Err(e)) => format!("MIT (undecodable: {e})"),
            None => "MIT (firmware unknown)".to_owned(),
        },
        _ => "other".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_frames_are_the_commanding_ids() {
        for id in [
            0x150, 0x151, 0x155, 0x156, 0x157, 0x159, 0x15A, 0x15F, 0x471,
        ] {
            assert!(is_motion_frame(id), "{id:#x}");
        }
        for id in [0x4AF, 0x2A1, 0x2A5, 0x251, 0x261, 0x158, 0x160] {
            assert!(!is_motion_frame(id), "{id:#x}");
        }
    }

    #[test]
    fn frames_are_described_with_their_meaning() {
        let f = super::super::encode_enable(7, true).unwrap();
        assert_eq!(describe_frame(&f, None), "enable motor 1-6");
        let cmd = tonav_core::MitCommand {
            p_des_rad: 0.5,
            v_des_rad_s: 0.0,
            kp: 10.0,
            kd: 0.8,
            t_ff_nm: 0.0,
        };
        let f = MitCodec::V188
            .encode(2, &cmd, super::super::RangePolicy::Reject)
            .unwrap();
        let text = describe_frame(&f, Some(MitCodec::V188));
        assert!(text.starts_with("MIT J2 p +0.4999 rad"), "{text}");
        assert_eq!(hex(&[0x01, 0xA2]), "01 A2");
    }
}
