//! Fuzzes the Piper feedback decoder and the driver's feedback state machine with
//! arbitrary frame streams: nothing may panic, and every published joint state must
//! be finite and within the SDK's plausibility bound.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav_core::{TimeDelta, Timestamp};
use tonav_hw::can::{CanBus, CanFrame, InMemoryBus};
use tonav_hw::piper::{MitCodec, PiperArm, PiperConfig, decode_feedback};
use tonav_hw::{Arm, Gripper, ManualClock};

fuzz_target!(|data: &[u8]| {
    let clock = ManualClock::new(Timestamp::ZERO);
    let (host, mut arm) = InMemoryBus::pair(4096);
    let Ok(mut driver) = PiperArm::new(host, &clock, PiperConfig::default()) else {
        return;
    };
    // Each record: 2 bytes id, 1 byte length, up to 8 data bytes.
    let mut rest = data;
    while rest.len() >= 3 {
        let id = u16::from_be_bytes([rest[0], rest[1]]) & 0x7FF;
        let len = usize::from(rest[2] % 9).min(rest.len() - 3);
        let payload = &rest[3..3 + len];
        rest = &rest[3 + len..];
        let Ok(frame) = CanFrame::new(id, payload) else {
            continue;
        };
        let _ = decode_feedback(&frame);
        let _ = MitCodec::Legacy.decode(&frame);
        let _ = MitCodec::V188.decode(&frame);
        if arm.transmit(&frame).is_err() {
            break;
        }
        clock.advance(TimeDelta::from_micros(500));
        if let Ok(state) = driver.read_state() {
            assert!(state.is_finite());
            let bound = 3_000_000.0_f64.to_radians() / 1000.0 + 1e-9;
            assert!(state.position_rad.iter().all(|q| q.abs() <= bound));
        }
        let _ = driver.read_gripper();
        let _ = driver.is_enabled();
    }
});
