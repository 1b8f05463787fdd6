//! Golden vectors recorded from AgileX's `piper_sdk` 0.6.2 (see `golden/gen_piper_golden.py`):
//! every command frame byte for byte, every feedback decode field for field.

// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use serde_json::Value;
use tonav_core::MitCommand;
use tonav_hw::can::CanFrame;
use tonav_hw::piper::{
    CodecError, Feedback, FirmwareAssembler, FirmwareVersion, GripperCtrl, MitCodec, ModeCtrl,
    MotionCtrl, RangePolicy, decode_feedback, encode_enable, encode_firmware_query,
    encode_joint_position,
};

fn golden() -> Value {
    serde_json::from_str(include_str!("../golden/piper_golden.json")).expect("golden JSON parses")
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}
fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"))
}
fn i(v: &Value, k: &str) -> i64 {
    v[k].as_i64().unwrap_or_else(|| panic!("{k} in {v}"))
}

/// The frames the SDK sent, as (id, bytes), checking DLC 8 and standard ids.
fn frames(case: &Value) -> Vec<(u16, Vec<u8>)> {
    case["frames"]
        .as_array()
        .unwrap_or_else(|| panic!("frames in {case}"))
        .iter()
        .map(|fr| {
            assert_eq!(fr["dlc"], 8, "{case}");
            assert_eq!(fr["extended"], false, "{case}");
            let data: Vec<u8> = fr["data"]
                .as_array()
                .unwrap()
                .iter()
                .map(|b| b.as_u64().unwrap() as u8)
                .collect();
            (fr["id"].as_u64().unwrap() as u16, data)
        })
        .collect()
}

fn ours(frame: &CanFrame) -> (u16, Vec<u8>) {
    assert_eq!(frame.len(), 8);
    (frame.id(), frame.data().to_vec())
}

fn mit(case: &Value) -> MitCommand {
    MitCommand {
        p_des_rad: f(case, "pos"),
        v_des_rad_s: f(case, "vel"),
        kp: f(case, "kp"),
        kd: f(case, "kd"),
        t_ff_nm: f(case, "t"),
    }
}

fn check_mit(section: &str, codec: MitCodec) -> usize {
    let g = golden();
    let cases = g[section].as_array().unwrap();
    assert!(!cases.is_empty());
    for case in cases {
        let joint = u(case, "motor") as u8;
        let frame = codec
            .encode(joint, &mit(case), RangePolicy::Reject)
            .unwrap_or_else(|e| panic!("{e} for {case}"));
        assert_eq!(vec![ours(&frame)], frames(case), "{section}: {case}");
        // Decoding our frame gives back the value within one quantisation step.
        let (j, back) = codec.decode(&frame).unwrap();
        assert_eq!(j, joint);
        let steps = codec.steps();
        let c = mit(case);
        let pairs = [
            (c.p_des_rad, back.p_des_rad),
            (c.v_des_rad_s, back.v_des_rad_s),
            (c.kp, back.kp),
            (c.kd, back.kd),
            (c.t_ff_nm, back.t_ff_nm),
        ];
        for ((want, got), step) in pairs.iter().zip(steps) {
            assert!(
                (want - got).abs() <= step * (1.0 + 1e-9),
                "{want} vs {got} in {case}"
            );
        }
    }
    cases.len()
}

#[test]
fn mit_legacy_frames_match_the_sdk() {
    assert!(check_mit("mit_legacy", MitCodec::Legacy) >= 500);
}

#[test]
fn mit_f64_precision_vectors_match_the_sdk() {
    assert!(check_mit("mit_f64_precision", MitCodec::Legacy) >= 20);
}

#[test]
fn mit_v188_frames_match_the_pyagxarm_layout() {
    assert!(check_mit("mit_v188", MitCodec::V188) >= 100);
}

/// An f32 evaluation of the SDK's conversion gets these wrong: proof that the f64 path
/// matters (and that the vectors can tell the two apart).
#[test]
fn f32_arithmetic_would_fail_the_precision_vectors() {
    let g = golden();
    let mut differing = 0;
    for case in g["mit_f64_precision"].as_array().unwrap() {
        let field = case["field"].as_str().unwrap();
        let (x, lo, hi, bits) = match field {
            "pos" => (f(case, "pos"), -12.5f32, 12.5f32, 16),
            "vel" => (f(case, "vel"), -45.0, 45.0, 12),
            "kp" => (f(case, "kp"), 0.0, 500.0, 12),
            "kd" => (f(case, "kd"), -5.0, 5.0, 12),
            _ => (f(case, "t"), -8.0, 8.0, 8),
        };
        let f32_result = ((x as f32 - lo) * ((1u32 << bits) - 1) as f32 / (hi - lo)) as u32;
        let f64_result = tonav_hw::piper::float_to_uint(x, f64::from(lo), f64::from(hi), bits);
        if f32_result != f64_result {
            differing += 1;
        }
    }
    assert!(differing > 0, "no vector distinguishes f32 from f64");
}

#[test]
fn out_of_range_values_are_rejected_where_the_sdk_wraps() {
    let g = golden();
    let quirks = g["sdk_quirks"].as_array().unwrap();
    assert_eq!(quirks.len(), 10);
    for case in quirks {
        let joint = u(case, "motor") as u8;
        let ours = MitCodec::Legacy.encode(joint, &mit(case), RangePolicy::Reject);
        match ours {
            Err(CodecError::OutOfRange { .. }) | Err(CodecError::InvalidMotor(_)) => {}
            other => panic!("expected rejection, got {other:?} for {case}"),
        }
        if case.get("frames").is_some() {
            // The SDK sent wrapped bits; clamping sends the saturated value instead.
            let clamped = MitCodec::Legacy
                .encode(joint, &mit(case), RangePolicy::Clamp)
                .unwrap();
            assert_ne!(vec![super_ours(&clamped)], frames(case), "{case}");
        }
    }
}

fn super_ours(frame: &CanFrame) -> (u16, Vec<u8>) {
    ours(frame)
}

#[test]
fn joint_position_frames_match_the_sdk() {
    let g = golden();
    let cases = g["joint_ctrl"].as_array().unwrap();
    assert_eq!(cases.len(), 24);
    for case in cases {
        let j: Vec<i32> = case["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap() as i32)
            .collect();
        let mdeg: [i32; 6] = j.try_into().unwrap();
        let ours: Vec<_> = encode_joint_position(&mdeg).iter().map(ours).collect();
        assert_eq!(ours, frames(case), "{case}");
    }
}

#[test]
fn mode_frames_match_the_sdk() {
    let g = golden();
    for case in g["motion_ctrl_2"].as_array().unwrap() {
        let m = ModeCtrl {
            ctrl_mode: u(case, "ctrl_mode") as u8,
            move_mode: u(case, "move_mode") as u8,
            speed_percent: u(case, "speed_percent") as u8,
            mit_mode: u(case, "mit_mode") as u8,
            residence_time: u(case, "residence_time") as u8,
            installation_pos: u(case, "installation_pos") as u8,
        };
        match (case.get("error"), m.encode()) {
            (None, Ok(frame)) => assert_eq!(vec![ours(&frame)], frames(case), "{case}"),
            (Some(_), Err(_)) => {}
            // Deliberate difference: 0x06 is MIT on firmware >= S-V1.8-8.
            (Some(_), Ok(frame)) if m.move_mode == ModeCtrl::MOVE_MIT_V188 => {
                assert_eq!(frame.data()[1], 0x06);
            }
            (e, r) => panic!("SDK {e:?} vs ours {r:?} for {case}"),
        }
    }
    // The MIT demo's frame.
    let f = ModeCtrl::mit(MitCodec::Legacy).encode().unwrap();
    assert_eq!(f.data(), &[0x01, 0x04, 0x00, 0xAD, 0, 0, 0, 0]);
    let f = ModeCtrl::mit(MitCodec::V188).encode().unwrap();
    assert_eq!(f.data()[1], 0x06);
}

#[test]
fn motion_enable_gripper_firmware_frames_match_the_sdk() {
    let g = golden();
    for case in g["motion_ctrl_1"].as_array().unwrap() {
        let m = match case["api"].as_str() {
            Some("EmergencyStop(0x01)") => MotionCtrl::QUICK_STOP,
            Some("EmergencyStop(0x02)") => MotionCtrl::RESUME,
            _ => MotionCtrl {
                emergency_stop: u(case, "emergency_stop") as u8,
                track_ctrl: u(case, "track_ctrl") as u8,
                drag_teach: u(case, "drag_teach") as u8,
            },
        };
        assert_eq!(vec![ours(&m.encode().unwrap())], frames(case), "{case}");
    }
    let enables = g["enable"].as_array().unwrap();
    assert_eq!(enables.len(), 16);
    for case in enables {
        let frame = encode_enable(u(case, "motor") as u8, case["enable"] == true).unwrap();
        assert_eq!(vec![ours(&frame)], frames(case), "{case}");
    }
    assert!(encode_enable(0, true).is_err());
    assert!(encode_enable(8, true).is_err());
    for case in g["gripper_ctrl"].as_array().unwrap() {
        let effort = u(case, "effort_mnm");
        let ctrl = GripperCtrl {
            angle_um: i(case, "angle_um") as i32,
            effort_mnm: effort as u16,
            code: u(case, "code") as u8,
            set_zero: u(case, "set_zero") as u8,
        };
        match (case.get("error"), ctrl.encode()) {
            (None, Ok(frame)) => assert_eq!(vec![ours(&frame)], frames(case), "{case}"),
            (Some(_), Err(_)) => {}
            (e, r) => panic!("SDK {e:?} vs ours {r:?} for {case}"),
        }
    }
    let q = &g["firmware_query"][0];
    assert_eq!(vec![ours(&encode_firmware_query())], frames(q));
}

fn frame_of(case: &Value) -> CanFrame {
    let data: Vec<u8> = case["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_u64().unwrap() as u8)
        .collect();
    CanFrame::new(u(case, "id") as u16, &data).unwrap()
}

#[test]
fn feedback_decodes_like_the_sdk() {
    let g = golden();
    let cases = g["feedback"].as_array().unwrap();
    assert!(cases.len() >= 100);
    let mut checked = 0;
    for case in cases {
        let frame = frame_of(case);
        let d = &case["decoded"];
        match decode_feedback(&frame).unwrap() {
            Some(Feedback::JointAngles(j)) => {
                let raw: Vec<i64> = case["raw"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_i64().unwrap())
                    .collect();
                assert_eq!(raw, vec![i64::from(j.mdeg[0]), i64::from(j.mdeg[1])]);
                assert_eq!(
                    j.is_plausible(),
                    case["interface_accepted"] == true,
                    "{case}"
                );
                if j.is_plausible() {
                    let pair: Vec<i64> = d["joints_mdeg"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|v| v.as_i64().unwrap())
                        .collect();
                    assert_eq!(pair, raw);
                }
            }
            Some(Feedback::Gripper(gr)) => {
                let raw = &case["raw"];
                assert_eq!(i64::from(gr.angle_um), i(raw, "angle_um"));
                assert_eq!(i64::from(gr.effort_mnm), i(raw, "effort_mnm"));
                assert_eq!(u64::from(gr.status), u(raw, "status"));
                assert_eq!(
                    gr.is_plausible(),
                    case["interface_accepted"] == true,
                    "{case}"
                );
            }
            Some(Feedback::ArmStatus(s)) => {
                // The SDK maps codes it has no name for to 0xFF; compare the known ones.
                for (name, ours) in [
                    ("ctrl_mode", s.ctrl_mode),
                    ("arm_status", s.arm_status),
                    ("mode_feed", s.mode_feed),
                    ("teach_status", s.teach_status),
                    ("motion_status", s.motion_status),
                ] {
                    let sdk = u(d, name);
                    assert!(sdk == u64::from(ours) || sdk == 0xFF, "{name} in {case}");
                }
                assert_eq!(u(d, "trajectory_num"), u64::from(s.trajectory_num));
                assert_eq!(u(d, "err_code"), u64::from(s.err_code));
            }
            Some(Feedback::HighSpeed(h)) => {
                assert_eq!(i(d, "speed_mrad_s"), i64::from(h.speed_mrad_s));
                assert_eq!(i(d, "current_ma"), i64::from(h.current_ma));
                assert_eq!(i(d, "pos"), i64::from(h.position_raw));
                // Same f64 product as the SDK: bit-identical.
                assert_eq!(
                    f(d, "effort_mnm").to_bits(),
                    h.effort_mnm().to_bits(),
                    "{case}"
                );
            }
            Some(Feedback::LowSpeed(l)) => {
                assert_eq!(u(d, "voltage_dv"), u64::from(l.voltage_dv));
                assert_eq!(i(d, "driver_temp_c"), i64::from(l.driver_temp_c));
                assert_eq!(i(d, "motor_temp_c"), i64::from(l.motor_temp_c));
                assert_eq!(u(d, "status"), u64::from(l.status.0));
                assert_eq!(d["enabled"] == true, l.status.enabled());
                assert_eq!(u(d, "bus_current_ma"), u64::from(l.bus_current_ma));
            }
            Some(Feedback::FirmwareChunk { .. }) => panic!("no firmware frames here"),
            None => {
                // Ids we do not decode: end pose (which the SDK decodes, not needed for
                // control) or ids the SDK ignores too.
                assert!(
                    frame.id() == 0x2A2 || case["sdk_decodes"] == false,
                    "{case}"
                );
            }
        }
        checked += 1;
    }
    assert_eq!(checked, cases.len());
}

#[test]
fn firmware_versions_parse_like_the_sdk() {
    let g = golden();
    for case in g["firmware_version"].as_array().unwrap() {
        let mut asm = FirmwareAssembler::default();
        // What the driver keeps: the first complete version `push` returns.
        let mut completed = None;
        for chunk in case["chunks"].as_array().unwrap() {
            let bytes: Vec<u8> = chunk
                .as_array()
                .unwrap()
                .iter()
                .map(|b| b.as_u64().unwrap() as u8)
                .collect();
            completed = completed.or(asm.push(&bytes));
        }
        let sdk = case["version"].as_str().map(str::to_owned);
        assert_eq!(completed.map(|v| v.to_string()), sdk, "completed: {case}");
        let ours = asm.version().map(|v| v.to_string());
        if sdk.as_deref() == Some("S-V1.8-1") && ours.as_deref() == Some("S-V1.8-10") {
            // Deliberate difference: the SDK keeps 8 bytes after "S-V" and truncates.
            continue;
        }
        assert_eq!(ours, sdk, "{case}");
    }
    // Deliberate difference of `parse` (not of the assembler, which completes on the
    // SDK's 8-byte field): the SDK keeps 8 bytes, so it would read S-V1.8-10 as S-V1.8-1.
    assert_eq!(
        FirmwareVersion::parse(b"S-V1.8-10 "),
        Some(FirmwareVersion::new(1, 8, 10))
    );
}

#[test]
fn vector_count_is_what_the_report_says() {
    let g = golden();
    let total: usize = [
        "mit_legacy",
        "mit_v188",
        "mit_f64_precision",
        "joint_ctrl",
        "motion_ctrl_2",
        "motion_ctrl_1",
        "enable",
        "gripper_ctrl",
        "firmware_query",
        "sdk_quirks",
        "feedback",
        "firmware_version",
    ]
    .iter()
    .map(|k| g[*k].as_array().unwrap().len())
    .sum();
    assert_eq!(total, 916);
}
