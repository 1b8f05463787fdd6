//! The Piper driver over the in-memory bus, with a scripted fake arm on the other end.

// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use tonav_core::{JointVector, MitCommand, TimeDelta, Timestamp};
use tonav_hw::can::{CanBus, CanFrame, InMemoryBus};
use tonav_hw::piper::{
    FirmwareVersion, MitCodec, PiperArm, PiperConfig, PiperError, RangePolicy, TorqueScaling,
    decode_feedback, ids,
};
use tonav_hw::{Arm, Error, ErrorKind, Gripper, GripperCommand, ManualClock};

fn be32(v: i32) -> [u8; 4] {
    v.to_be_bytes()
}

fn firmware_reply(arm: &mut InMemoryBus, version: &[u8]) {
    let mut bytes = version.to_vec();
    bytes.extend_from_slice(b"  ");
    for chunk in bytes.chunks(8) {
        arm.transmit(&CanFrame::new(ids::FIRMWARE, chunk).unwrap())
            .unwrap();
    }
}

fn joint_cycle(arm: &mut InMemoryBus, mdeg: [i32; 6]) {
    for k in 0..3 {
        let (a, b) = (be32(mdeg[2 * k]), be32(mdeg[2 * k + 1]));
        let d = [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]];
        arm.transmit(&CanFrame::with_data8(0x2A5 + k as u16, d))
            .unwrap();
    }
}

fn high_speed(arm: &mut InMemoryBus, speed_mrad_s: i16, current_ma: i16) {
    for m in 1..=6u16 {
        let (s, c) = (speed_mrad_s.to_be_bytes(), current_ma.to_be_bytes());
        arm.transmit(&CanFrame::with_data8(
            0x250 + m,
            [s[0], s[1], c[0], c[1], 0, 0, 0, 0],
        ))
        .unwrap();
    }
}

fn low_speed(arm: &mut InMemoryBus, enabled: bool) {
    for m in 1..=6u16 {
        let status = if enabled { 0x40 } else { 0x00 };
        arm.transmit(&CanFrame::with_data8(
            0x260 + m,
            [0, 240, 0, 30, 30, status, 0, 0],
        ))
        .unwrap();
    }
}

fn drain(arm: &mut InMemoryBus) -> Vec<CanFrame> {
    std::iter::from_fn(|| arm.receive().unwrap()).collect()
}

type Driver<'c> = PiperArm<InMemoryBus, &'c ManualClock>;

fn connected<'c>(clock: &'c ManualClock, version: &[u8]) -> (Driver<'c>, InMemoryBus) {
    let (host, mut arm) = InMemoryBus::pair(256);
    firmware_reply(&mut arm, version);
    let driver = PiperArm::connect(host, clock, PiperConfig::default()).unwrap();
    let sent = drain(&mut arm);
    assert_eq!(sent.len(), 1);
    assert_eq!(sent[0].data(), &[1, 0, 0, 0, 0, 0, 0, 0]);
    (driver, arm)
}

#[test]
fn firmware_selects_the_codec() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (d, _a) = connected(&clock, b"S-V1.6-3");
    assert_eq!(d.mit_codec(), Some(MitCodec::Legacy));
    assert_eq!(d.torque_scaling().unwrap().divisor[0], 4.0);
    let (d, _a) = connected(&clock, b"S-V1.8-5");
    assert_eq!(d.mit_codec(), Some(MitCodec::Legacy));
    assert_eq!(d.torque_scaling().unwrap().divisor[0], 1.0);
    let (d, _a) = connected(&clock, b"S-V1.8-8");
    assert_eq!(d.mit_codec(), Some(MitCodec::V188));
    assert_eq!(d.firmware(), Some(FirmwareVersion::new(1, 8, 8)));
}

/// A clock that advances 10 ms each time it is read (so `connect` can time out).
struct Ticking(std::cell::Cell<u64>);
impl tonav_hw::Clock for Ticking {
    fn now(&self) -> Timestamp {
        let t = self.0.get();
        self.0.set(t + 10_000_000);
        Timestamp::from_nanos(t)
    }
}

#[test]
fn connect_times_out_without_a_reply() {
    let (host, _arm) = InMemoryBus::pair(16);
    let r = PiperArm::connect(host, Ticking(0.into()), PiperConfig::default());
    let e = r.err().unwrap();
    assert!(matches!(e, PiperError::Timeout));
    assert_eq!(e.kind(), ErrorKind::Timeout);
}

#[test]
fn state_is_published_per_complete_cycle_and_stamped() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    assert!(matches!(d.read_state(), Err(PiperError::NoFeedback)));
    high_speed(&mut arm, 1500, -100);
    // Only J1..J4: no complete cycle yet.
    arm.transmit(&CanFrame::with_data8(0x2A5, [0, 1, 0x5F, 0x90, 0, 0, 0, 0]))
        .unwrap();
    arm.transmit(&CanFrame::with_data8(0x2A6, [0; 8])).unwrap();
    assert!(matches!(d.read_state(), Err(PiperError::NoFeedback)));
    clock.advance(TimeDelta::from_millis(5));
    arm.transmit(&CanFrame::with_data8(0x2A7, [0; 8])).unwrap();
    let s = d.read_state().unwrap();
    assert_eq!(s.stamp, Timestamp::from_nanos(5_000_000));
    assert!((s.position_rad[0] - 90f64.to_radians()).abs() < 1e-12);
    assert_eq!(s.velocity_rad_s, JointVector::<6>::repeat(1.5));
    assert!((s.effort_nm[0] + 0.118125).abs() < 1e-12);
    assert!((s.effort_nm[5] + 0.095844).abs() < 1e-12);
    // An implausible frame (|v| > 3e6 mdeg) is dropped like the SDK does.
    joint_cycle(&mut arm, [3_000_001, 0, 0, 0, 0, 0]);
    let s2 = d.read_state().unwrap();
    assert_eq!(s2.position_rad, s.position_rad);
    assert_eq!(d.rates().rejected.total(), 1);
    assert_eq!(d.rates().joint_cycles.total(), 1);
}

#[test]
fn watchdog_reports_disconnected() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    joint_cycle(&mut arm, [0; 6]);
    assert!(d.read_state().is_ok());
    clock.advance(TimeDelta::from_millis(49));
    assert!(d.read_state().is_ok());
    clock.advance(TimeDelta::from_millis(2));
    let e = d.read_state().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    joint_cycle(&mut arm, [0; 6]);
    assert!(d.read_state().is_ok(), "feedback resumes");
}

#[test]
fn mit_needs_enabled_drivers_then_sends_mode_and_six_frames() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    let cmds = [MitCommand {
        p_des_rad: 0.3,
        v_des_rad_s: 0.1,
        kp: MitCommand::PAPER_KP,
        kd: MitCommand::PAPER_KD,
        t_ff_nm: 0.5,
    }; 6];
    low_speed(&mut arm, false);
    assert_eq!(d.send_mit(&cmds).unwrap_err().kind(), ErrorKind::NotEnabled);
    assert!(drain(&mut arm).is_empty());
    d.enable().unwrap();
    assert_eq!(drain(&mut arm)[0].data(), &[7, 2, 0, 0, 0, 0, 0, 0]);
    low_speed(&mut arm, true);
    assert!(d.is_enabled().unwrap());
    d.send_mit(&cmds).unwrap();
    let sent = drain(&mut arm);
    assert_eq!(sent.len(), 7);
    assert_eq!(sent[0].id(), ids::MOTION_CTRL_2);
    assert_eq!(sent[0].data(), &[0x01, 0x06, 0x00, 0xAD, 0, 0, 0, 0]);
    let scaling = d.torque_scaling().unwrap();
    for (j, f) in sent[1..].iter().enumerate() {
        let (joint, back) = MitCodec::V188.decode(f).unwrap();
        assert_eq!(usize::from(joint), j + 1);
        let steps = MitCodec::V188.steps();
        assert!((back.p_des_rad - 0.3).abs() <= steps[0]);
        let wire_t = 0.5 / scaling.divisor[j];
        assert!((back.t_ff_nm - wire_t).abs() <= steps[4]);
    }
    // Next cycle: no mode frame (refresh every 10).
    d.send_mit(&cmds).unwrap();
    assert_eq!(drain(&mut arm).len(), 6);
}

#[test]
fn faults_block_motion_with_kind_fault() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    low_speed(&mut arm, true);
    let cmds = [MitCommand::default(); 6];
    d.send_mit(&cmds).unwrap();
    drain(&mut arm);
    // Arm status 0x01: emergency stop.
    arm.transmit(&CanFrame::with_data8(0x2A1, [1, 1, 6, 0, 0, 0, 0, 0]))
        .unwrap();
    let e = d.send_mit(&cmds).unwrap_err();
    assert!(matches!(e, PiperError::ArmFault { arm_status: 1 }));
    assert_eq!(e.kind(), ErrorKind::Fault);
    assert!(drain(&mut arm).is_empty());
    // Back to normal, but motor 3 reports over-current (bit 2) while enabled.
    arm.transmit(&CanFrame::with_data8(0x2A1, [1, 0, 6, 0, 0, 0, 0, 0]))
        .unwrap();
    arm.transmit(&CanFrame::with_data8(
        0x263,
        [0, 240, 0, 30, 30, 0x44, 0, 0],
    ))
    .unwrap();
    let e = d.send_mit(&cmds).unwrap_err();
    assert!(matches!(
        e,
        PiperError::DriverFault {
            motor: 3,
            status: 0x44
        }
    ));
    low_speed(&mut arm, true);
    assert!(d.send_mit(&cmds).is_ok());
}

#[test]
fn rates_are_measured_per_group() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    for _ in 0..=120 {
        joint_cycle(&mut arm, [0; 6]);
        high_speed(&mut arm, 0, 0);
        d.poll().unwrap();
        clock.advance(TimeDelta::from_millis(5));
    }
    let r = d.rates();
    assert_eq!(r.joint_cycles.total(), 121);
    assert_eq!(r.high_speed_cycles.total(), 121);
    assert!(
        (r.joint_cycles.rate_hz() - 200.0).abs() < 1e-6,
        "{}",
        r.joint_cycles.rate_hz()
    );
    assert_eq!(r.gripper.total(), 0);
}

#[test]
fn one_bad_joint_sends_nothing() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.6-3");
    low_speed(&mut arm, true);
    let mut cmds = [MitCommand::default(); 6];
    cmds[4].v_des_rad_s = 46.0;
    let e = d.send_mit(&cmds).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitExceeded);
    cmds[4].v_des_rad_s = f64::NAN;
    assert_eq!(
        d.send_mit(&cmds).unwrap_err().kind(),
        ErrorKind::LimitExceeded
    );
    // Torque is checked against the *physical* range: J1 on S-V1.6-3 allows ±32 N·m.
    cmds[4].v_des_rad_s = 0.0;
    cmds[0].t_ff_nm = 20.0;
    d.send_mit(&cmds).unwrap();
    let sent = drain(&mut arm);
    assert_eq!(sent.len(), 7);
    assert_eq!(sent[0].data()[1], 0x04);
    cmds[0].t_ff_nm = 33.0;
    assert!(matches!(
        d.send_mit(&cmds),
        Err(PiperError::Codec(tonav_hw::piper::CodecError::OutOfRange { max, .. })) if max == 32.0
    ));
    assert!(drain(&mut arm).is_empty());
}

#[test]
fn position_and_gripper_commands() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (mut d, mut arm) = connected(&clock, b"S-V1.8-8");
    low_speed(&mut arm, true);
    d.send_position(&JointVector::from([
        0.0,
        std::f64::consts::FRAC_PI_2,
        -0.1,
        0.0,
        0.0,
        0.0,
    ]))
    .unwrap();
    let sent = drain(&mut arm);
    assert_eq!(sent.len(), 4);
    assert_eq!(sent[0].data(), &[0x01, 0x01, 50, 0x00, 0, 0, 0, 0]);
    assert_eq!(&sent[1].data()[4..], &90_000i32.to_be_bytes());
    d.send_gripper(&GripperCommand {
        opening_m: 0.05,
        effort_nm: 1.0,
    })
    .unwrap();
    assert_eq!(
        drain(&mut arm)[0].data(),
        &[0x00, 0x00, 0xc3, 0x50, 0x03, 0xe8, 0x01, 0x00]
    );
    let e = d
        .send_gripper(&GripperCommand {
            opening_m: 0.08,
            effort_nm: 1.0,
        })
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitExceeded);
    arm.transmit(&CanFrame::with_data8(
        0x2A8,
        [0, 0, 0x88, 0xB8, 0x07, 0xD0, 0x40, 0],
    ))
    .unwrap();
    let g = d.read_gripper().unwrap();
    assert!((g.opening_m - 0.035).abs() < 1e-12);
    assert!((g.effort_nm - 2.0).abs() < 1e-12);
    assert!(g.enabled);
}

#[test]
fn identity_scaling_reproduces_the_sdk_bytes() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (host, mut arm) = InMemoryBus::pair(64);
    let config = PiperConfig {
        torque_scaling: Some(TorqueScaling::IDENTITY),
        ..PiperConfig::default()
    };
    let mut d = PiperArm::new(host, &clock, config).unwrap();
    d.set_firmware(FirmwareVersion::new(1, 6, 3));
    let cmds = [MitCommand {
        p_des_rad: 0.0,
        v_des_rad_s: 0.0,
        kp: 10.0,
        kd: 0.8,
        t_ff_nm: 0.0,
    }; 6];
    let frames = d.encode_mit(&cmds).unwrap();
    assert_eq!(
        frames[0].data(),
        &[0x7f, 0xff, 0x7f, 0xf0, 0x51, 0x94, 0x77, 0xfd]
    );
    drain(&mut arm);
}

fn mit_strategy(torque: f64) -> impl Strategy<Value = MitCommand> {
    (
        -12.5..=12.5f64,
        -45.0..=45.0f64,
        0.0..=500.0f64,
        -5.0..=5.0f64,
        -torque..=torque,
    )
        .prop_map(|(p, v, kp, kd, t)| MitCommand {
            p_des_rad: p,
            v_des_rad_s: v,
            kp,
            kd,
            t_ff_nm: t,
        })
}

proptest! {
    /// decode(encode(cmd)) is within one quantisation step of cmd, for both codecs.
    #[test]
    fn round_trip_within_one_step(cmd in mit_strategy(8.0), joint in 1u8..=6, v188 in any::<bool>()) {
        let codec = if v188 { MitCodec::V188 } else { MitCodec::Legacy };
        let f = codec.encode(joint, &cmd, RangePolicy::Reject).unwrap();
        let (j, back) = codec.decode(&f).unwrap();
        prop_assert_eq!(j, joint);
        let s = codec.steps();
        prop_assert!((back.p_des_rad - cmd.p_des_rad).abs() <= s[0] * (1.0 + 1e-9));
        prop_assert!((back.v_des_rad_s - cmd.v_des_rad_s).abs() <= s[1] * (1.0 + 1e-9));
        prop_assert!((back.kp - cmd.kp).abs() <= s[2] * (1.0 + 1e-9));
        prop_assert!((back.kd - cmd.kd).abs() <= s[3] * (1.0 + 1e-9));
        prop_assert!((back.t_ff_nm - cmd.t_ff_nm).abs() <= s[4] * (1.0 + 1e-9));
        // Truncation: the decoded value never exceeds the command.
        prop_assert!(back.p_des_rad <= cmd.p_des_rad + 1e-12);
    }

    /// Clamping never produces a value outside the wire range, and never wraps.
    #[test]
    fn clamp_stays_in_range(p in -1e6..1e6f64, v in -1e6..1e6f64, t in -1e3..1e3f64) {
        let cmd = MitCommand { p_des_rad: p, v_des_rad_s: v, kp: 10.0, kd: 0.5, t_ff_nm: t };
        for codec in [MitCodec::Legacy, MitCodec::V188] {
            let f = codec.encode(1, &cmd, RangePolicy::Clamp).unwrap();
            let (_, back) = codec.decode(&f).unwrap();
            let (tmin, tmax) = codec.torque_range();
            prop_assert!((-12.5..=12.5).contains(&back.p_des_rad));
            prop_assert!((tmin..=tmax).contains(&back.t_ff_nm));
            // Monotone: the sign of an out-of-range value survives clamping.
            if p > 12.5 { prop_assert!(back.p_des_rad > 12.0); }
            if p < -12.5 { prop_assert!(back.p_des_rad < -12.0); }
        }
    }

    /// The feedback decoder never panics and never accepts short fixed-layout frames.
    #[test]
    fn decoder_total_on_any_bytes(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let f = CanFrame::new(id, &data).unwrap();
        let r = decode_feedback(&f);
        let fixed = matches!(id, 0x2A1 | 0x2A5..=0x2A8 | 0x251..=0x256 | 0x261..=0x266);
        if fixed && data.len() < 8 { prop_assert!(r.is_err()); }
        if !fixed && id != 0x4AF { prop_assert_eq!(r, Ok(None)); }
    }
}
