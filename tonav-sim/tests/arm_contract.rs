//! One generic contract, two implementations: the Piper CAN driver (over the in-memory
//! bus, with the test playing the arm) and the simulator's arm must give generic code
//! the same error kinds for the same situations.
// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tonav_core::{MitCommand, PIPER_ARM_JOINTS, Timestamp};
use tonav_hw::can::{CanBus, CanFrame, InMemoryBus};
use tonav_hw::piper::{PiperArm, PiperConfig, ids};
use tonav_hw::{Arm, Error, ErrorKind, ManualClock};
use tonav_sim::{Scenario, Sim};

const HOLD: MitCommand = MitCommand {
    p_des_rad: 0.0,
    v_des_rad_s: 0.0,
    kp: MitCommand::PAPER_KP,
    kd: MitCommand::PAPER_KD,
    t_ff_nm: 0.0,
};

/// The contract, written once against the trait. `settle` lets the device react
/// (the fake Piper reports its drivers enabled; the simulator needs nothing).
fn contract<A: Arm<PIPER_ARM_JOINTS>>(arm: &mut A, mut settle: impl FnMut()) {
    arm.disable().unwrap();
    settle();
    assert!(!arm.is_enabled().unwrap());
    let kind = arm.send_mit(&[HOLD; 6]).map_err(|e| e.kind());
    assert_eq!(kind, Err(ErrorKind::NotEnabled));
    let kind = arm.hold(HOLD.kp, HOLD.kd).map_err(|e| e.kind());
    assert_eq!(kind, Err(ErrorKind::NotEnabled));

    arm.enable().unwrap();
    settle();
    assert!(arm.is_enabled().unwrap());
    arm.send_mit(&[HOLD; 6]).unwrap();

    for bad in [f64::NAN, f64::INFINITY, 1e9] {
        let mut cmds = [HOLD; 6];
        cmds[3].v_des_rad_s = bad;
        let kind = arm.send_mit(&cmds).map_err(|e| e.kind());
        assert_eq!(kind, Err(ErrorKind::LimitExceeded), "v_des = {bad}");
    }
    // The provided method builds the same commands.
    let zeros = tonav_core::JointVector::<6>::zeros();
    arm.send_impedance(&zeros, &zeros, &zeros, HOLD.kp, HOLD.kd)
        .unwrap();
    // Holding where the arm is: accepted when enabled; a gain the drivers cannot take
    // is refused like any other out-of-range command.
    arm.hold(HOLD.kp, HOLD.kd).unwrap();
    let kind = arm.hold(f64::NAN, HOLD.kd).map_err(|e| e.kind());
    assert_eq!(kind, Err(ErrorKind::LimitExceeded));

    let s = arm.read_state().unwrap();
    assert!(s.is_finite());
    // Lending the device through `&mut` works for generic code too.
    let lent: &mut A = arm;
    assert!(Arm::is_enabled(&mut &mut *lent).unwrap());
}

#[test]
fn piper_driver_meets_the_arm_contract() {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (host, arm_end) = InMemoryBus::pair(1024);
    let arm_end = std::cell::RefCell::new(arm_end);
    for chunk in b"S-V1.8-8  ".chunks(8) {
        arm_end
            .borrow_mut()
            .transmit(&CanFrame::new(ids::FIRMWARE, chunk).unwrap())
            .unwrap();
    }
    let mut piper = PiperArm::connect(host, &clock, PiperConfig::default()).unwrap();
    // The fake arm: reads the last enable / disable request and reports it back in
    // low-speed feedback, plus a joint cycle.
    let enabled = std::cell::Cell::new(false);
    let settle = || {
        let mut bus = arm_end.borrow_mut();
        while let Some(f) = bus.receive().unwrap() {
            if f.id() == ids::MOTOR_ENABLE {
                enabled.set(f.data()[1] == 0x02);
            }
        }
        let status = if enabled.get() { 0x40 } else { 0x00 };
        for m in 0..6 {
            bus.transmit(&CanFrame::with_data8(
                ids::LOW_SPEED_1 + m,
                [0, 240, 0, 30, 30, status, 0, 0],
            ))
            .unwrap();
        }
        for k in 0..3 {
            bus.transmit(&CanFrame::with_data8(ids::JOINT_FEEDBACK_12 + k, [0; 8]))
                .unwrap();
        }
    };
    contract(&mut piper, settle);
}

#[test]
fn simulated_arm_meets_the_arm_contract() {
    let path = format!("{}/scenarios/drawer.toml", env!("CARGO_MANIFEST_DIR"));
    let sim = Sim::new(&Scenario::from_file(&path).unwrap()).unwrap();
    let mut arm = sim.arm();
    contract(&mut arm, || {});
}
