//! The arm's side of the Piper protocol: feedback encoding (the inverse of
//! [`decode_feedback`](super::decode_feedback)) and [`VirtualPiper`], a virtual CAN bus
//! whose far end is an emulated Piper controller driving any [`Arm<6>`](Arm) (the
//! simulated arm in dry runs, a recording fake in tests).
//!
//! A [`PiperArm`](super::PiperArm) over a [`VirtualPiper`] goes through the whole real
//! protocol: the firmware query and its ASCII answer, the enable frame and the
//! low-speed status bits it sets, the mode frame, the MIT frames (decoded with the
//! firmware's codec, so quantisation and the torque pre-scaling are in the loop) and
//! joint, high-speed, low-speed, status and gripper feedback encoded from the inner
//! arm's state.

use alloc::collections::VecDeque;

use tonav_core::{JointVector, MitCommand, PIPER_ARM_JOINTS, Timestamp};

use super::codec::{CodecError, MitCodec, ModeCtrl, ids};
use super::feedback::{
    ArmStatus, DriverStatus, EFFORT_PER_CURRENT, Feedback, GripperFeedback, HighSpeed, JointAngles,
    LowSpeed,
};
use super::firmware::{FirmwareVersion, TorqueScaling};
use crate::can::{CanBus, CanFrame};
use crate::{Arm, ErrorType, Gripper, GripperCommand};

/// The feedback frame of `feedback`, byte for byte what
/// [`decode_feedback`](super::decode_feedback) reads back.
///
/// ```
/// use tonav_hw::piper::{Feedback, JointAngles, decode_feedback, encode_feedback};
/// let f = Feedback::JointAngles(JointAngles { pair: 1, mdeg: [1000, -1000] });
/// let frame = encode_feedback(&f).unwrap();
/// assert_eq!(frame.id(), 0x2A6);
/// assert_eq!(decode_feedback(&frame).unwrap(), Some(f));
/// ```
///
/// # Errors
/// [`CodecError::InvalidMotor`] for a joint pair above 2 or a motor outside 1..=6;
/// [`CodecError::Malformed`] for a firmware chunk longer than 8 bytes.
pub fn encode_feedback(feedback: &Feedback) -> Result<CanFrame, CodecError> {
    let motor_id = |base: u16, motor: u8| {
        if (1..=6).contains(&motor) {
            Ok(base + u16::from(motor) - 1)
        } else {
            Err(CodecError::InvalidMotor(motor))
        }
    };
    Ok(match *feedback {
        Feedback::ArmStatus(s) => {
            let e = s.err_code.to_be_bytes();
            CanFrame::with_data8(
                ids::ARM_STATUS,
                [
                    s.ctrl_mode,
                    s.arm_status,
                    s.mode_feed,
                    s.teach_status,
                    s.motion_status,
                    s.trajectory_num,
                    e[0],
                    e[1],
                ],
            )
        }
        Feedback::JointAngles(j) => {
            if j.pair > 2 {
                return Err(CodecError::InvalidMotor(j.pair));
            }
            let (a, b) = (j.mdeg[0].to_be_bytes(), j.mdeg[1].to_be_bytes());
            CanFrame::with_data8(
                ids::JOINT_FEEDBACK_12 + u16::from(j.pair),
                [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]],
            )
        }
        Feedback::Gripper(g) => {
            let a = g.angle_um.to_be_bytes();
            let e = g.effort_mnm.to_be_bytes();
            CanFrame::with_data8(
                ids::GRIPPER_FEEDBACK,
                [a[0], a[1], a[2], a[3], e[0], e[1], g.status, 0],
            )
        }
        Feedback::HighSpeed(h) => {
            let (s, c, p) = (
                h.speed_mrad_s.to_be_bytes(),
                h.current_ma.to_be_bytes(),
                h.position_raw.to_be_bytes(),
            );
            CanFrame::with_data8(
                motor_id(ids::HIGH_SPEED_1, h.motor)?,
                [s[0], s[1], c[0], c[1], p[0], p[1], p[2], p[3]],
            )
        }
        Feedback::LowSpeed(l) => {
            let (v, t, c) = (
                l.voltage_dv.to_be_bytes(),
                l.driver_temp_c.to_be_bytes(),
                l.bus_current_ma.to_be_bytes(),
            );
            CanFrame::with_data8(
                motor_id(ids::LOW_SPEED_1, l.motor)?,
                [
                    v[0],
                    v[1],
                    t[0],
                    t[1],
                    l.motor_temp_c.to_be_bytes()[0],
                    l.status.0,
                    c[0],
                    c[1],
                ],
            )
        }
        Feedback::FirmwareChunk { bytes, len } => {
            let n = usize::from(len);
            let data = bytes.get(..n).ok_or(CodecError::Malformed {
                id: ids::FIRMWARE,
                what: "firmware chunk longer than 8 bytes",
            })?;
            CanFrame::new(ids::FIRMWARE, data).map_err(|_| CodecError::Malformed {
                id: ids::FIRMWARE,
                what: "firmware chunk longer than 8 bytes",
            })?
        }
    })
}

/// Settings of a [`VirtualPiper`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualPiperConfig {
    /// The version it answers the 0x4AF query with; `None`: it never answers (a
    /// controller that is off, or a bus without the arm).
    pub firmware: Option<FirmwareVersion>,
    /// The host's torque pre-scaling, undone on the MIT torque; `None` (default): the
    /// driver's default for the firmware band ([`TorqueScaling::piper`]).
    pub torque_scaling: Option<TorqueScaling>,
    /// Supply voltage reported in low-speed feedback, V (default 24).
    pub supply_voltage_v: f64,
}

impl Default for VirtualPiperConfig {
    fn default() -> Self {
        Self {
            firmware: Some(FirmwareVersion::new(1, 8, 8)),
            torque_scaling: None,
            supply_voltage_v: 24.0,
        }
    }
}

/// What a [`VirtualPiper`] did with the host's frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VirtualPiperStats {
    /// Frames the host transmitted.
    pub received: u64,
    /// Complete six-joint MIT commands passed to the inner arm.
    pub mit_applied: u64,
    /// Complete joint-position targets passed to the inner arm.
    pub position_applied: u64,
    /// MIT frames ignored because no MIT mode frame (0x151) for the firmware preceded
    /// them, or (legacy codec) their checksum was wrong.
    pub mit_ignored: u64,
    /// Commands the inner arm refused (not enabled, out of its limits).
    pub refused_by_arm: u64,
    /// Feedback cycles published.
    pub feedback_cycles: u64,
}

/// A virtual CAN bus whose other end is an emulated Piper controller over `A`.
///
/// Use it as the bus of a [`PiperArm`](super::PiperArm). On the host's frames it:
/// - 0x4AF query: answers with the configured firmware string in 8-byte chunks
///   (nothing if [`VirtualPiperConfig::firmware`] is `None`);
/// - 0x471 enable / disable (all joints): [`Arm::enable`] / [`Arm::disable`] on the
///   inner arm, then reports the drivers' status at once (six low-speed frames);
/// - 0x151: remembers the control and move mode; MIT frames (0x15A..0x15F) count
///   only after a mode frame with the firmware's MIT move mode, are decoded with the
///   firmware's [`MitCodec`] (the torque pre-scaling undone) and, once all six joints
///   have arrived, go to [`Arm::send_mit`];
/// - 0x155..0x157: joint position targets, to [`Arm::send_position`] once complete;
/// - 0x150 quick stop: holds the current position; resume: disables the drivers;
/// - 0x159: the gripper command, to [`Gripper::send_gripper`].
///
/// Feedback is published when the host reads and the inner arm's state has a new
/// stamp (in a simulation: once per world step the host polls after): high-speed
/// frames first, then joint angles (so the driver's published state pairs them from
/// the same cycle), arm status, low-speed and gripper. Unlike the real arm, which
/// streams at about 200 Hz whether or not anyone listens, frames are not generated
/// while nobody reads, and at most one cycle per state is.
#[derive(Debug)]
pub struct VirtualPiper<A> {
    arm: A,
    config: VirtualPiperConfig,
    outbox: VecDeque<CanFrame>,
    mode: Option<ModeCtrl>,
    mit: [Option<MitCommand>; PIPER_ARM_JOINTS],
    position_mdeg: [Option<i32>; PIPER_ARM_JOINTS],
    last_stamp: Option<Timestamp>,
    stats: VirtualPiperStats,
}

impl<A: Arm<PIPER_ARM_JOINTS> + Gripper> VirtualPiper<A> {
    /// An emulated controller in front of `arm`.
    #[must_use]
    pub fn new(arm: A, config: VirtualPiperConfig) -> Self {
        Self {
            arm,
            config,
            outbox: VecDeque::new(),
            mode: None,
            mit: [None; PIPER_ARM_JOINTS],
            position_mdeg: [None; PIPER_ARM_JOINTS],
            last_stamp: None,
            stats: VirtualPiperStats::default(),
        }
    }

    /// What it did so far.
    #[must_use]
    pub fn stats(&self) -> VirtualPiperStats {
        self.stats
    }

    /// The inner arm.
    #[must_use]
    pub fn arm(&self) -> &A {
        &self.arm
    }

    /// The inner arm, mutably (e.g. to enable it "by hand", as an operator would with
    /// the vendor's tool before a run).
    pub fn arm_mut(&mut self) -> &mut A {
        &mut self.arm
    }

    /// The last mode frame (0x151) received.
    #[must_use]
    pub fn mode(&self) -> Option<ModeCtrl> {
        self.mode
    }

    fn codec(&self) -> Option<MitCodec> {
        self.config.firmware.map(|v| v.band().mit_codec())
    }

    fn scaling(&self) -> TorqueScaling {
        self.config
            .torque_scaling
            .or_else(|| self.config.firmware.map(|v| TorqueScaling::piper(v.band())))
            .unwrap_or(TorqueScaling::IDENTITY)
    }

    fn push(&mut self, feedback: &Feedback) {
        if let Ok(frame) = encode_feedback(feedback) {
            self.outbox.push_back(frame);
        }
    }

    fn answer_firmware(&mut self) {
        let Some(v) = self.config.firmware else {
            return;
        };
        // "S-V1.8-8" and two spaces, as the controller pads it; 8-byte chunks.
        let mut text = [b' '; 32];
        let mut cursor = Cursor {
            buf: &mut text,
            len: 0,
        };
        // Writing into a fixed buffer only fails if it is full: 32 bytes hold any
        // "S-V<u16>.<u16>-<u16>".
        let _ = core::fmt::write(&mut cursor, format_args!("{v}  "));
        let len = cursor.len;
        for chunk in text[..len].chunks(8) {
            let mut bytes = [0u8; 8];
            bytes[..chunk.len()].copy_from_slice(chunk);
            self.push(&Feedback::FirmwareChunk {
                bytes,
                len: chunk.len() as u8,
            });
        }
    }

    fn push_low_speed(&mut self) {
        let enabled = self.arm.is_enabled().unwrap_or(false);
        let status = DriverStatus(if enabled { DriverStatus::ENABLED } else { 0 });
        let voltage_dv = (self.config.supply_voltage_v * 10.0).clamp(0.0, 65_535.0) as u16;
        for motor in 1..=6 {
            self.push(&Feedback::LowSpeed(LowSpeed {
                motor,
                voltage_dv,
                driver_temp_c: 30,
                motor_temp_c: 30,
                status,
                bus_current_ma: 0,
            }));
        }
    }

    fn push_status(&mut self) {
        let mode = self.mode;
        self.push(&Feedback::ArmStatus(ArmStatus {
            ctrl_mode: mode.map_or(ModeCtrl::CTRL_STANDBY, |m| m.ctrl_mode),
            arm_status: 0,
            mode_feed: mode.map_or(0, |m| m.move_mode),
            teach_status: 0,
            motion_status: 0,
            trajectory_num: 0,
            err_code: 0,
        }));
    }

    /// Publishes one feedback cycle if the inner arm has a state newer than the last.
    fn publish(&mut self) {
        let Ok(state) = self.arm.read_state() else {
            return;
        };
        if self.last_stamp == Some(state.stamp) {
            return;
        }
        self.last_stamp = Some(state.stamp);
        self.stats.feedback_cycles += 1;
        let sat16 = |x: f64| x.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        for (i, per_current) in EFFORT_PER_CURRENT.iter().enumerate() {
            self.push(&Feedback::HighSpeed(HighSpeed {
                motor: i as u8 + 1,
                speed_mrad_s: sat16(state.velocity_rad_s[i] * 1000.0),
                current_ma: sat16(state.effort_nm[i] * 1000.0 / per_current),
                position_raw: 0,
            }));
        }
        let to_mdeg = 180_000.0 / core::f64::consts::PI;
        let mdeg = |i: usize| {
            (state.position_rad[i] * to_mdeg)
                .round()
                .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        };
        for pair in 0..3u8 {
            let k = usize::from(pair) * 2;
            self.push(&Feedback::JointAngles(JointAngles {
                pair,
                mdeg: [mdeg(k), mdeg(k + 1)],
            }));
        }
        self.push_status();
        self.push_low_speed();
        if let Ok(g) = self.arm.read_gripper() {
            self.push(&Feedback::Gripper(GripperFeedback {
                angle_um: (g.opening_m * 1e6).round().clamp(0.0, 150_000.0) as i32,
                effort_mnm: sat16(g.effort_nm * 1000.0),
                status: if g.enabled { 1 << 6 } else { 0 },
            }));
        }
    }

    fn refused<T, E>(&mut self, r: Result<T, E>) {
        if r.is_err() {
            self.stats.refused_by_arm += 1;
        }
    }

    fn handle(&mut self, frame: &CanFrame) {
        self.stats.received += 1;
        let d = frame.padded();
        match frame.id() {
            ids::FIRMWARE if d[0] == 1 => self.answer_firmware(),
            ids::MOTOR_ENABLE => {
                // Only "all joints" (7 or 0xFF) is emulated; single motors are ignored.
                if matches!(d[0], 7 | 0xFF) {
                    let r = match d[1] {
                        0x02 => self.arm.enable(),
                        0x01 => {
                            self.mode = None;
                            self.arm.disable()
                        }
                        _ => Ok(()),
                    };
                    self.refused(r);
                    self.push_low_speed();
                }
            }
            ids::MOTION_CTRL_2 => {
                self.mode = Some(ModeCtrl {
                    ctrl_mode: d[0],
                    move_mode: d[1],
                    speed_percent: d[2],
                    mit_mode: d[3],
                    residence_time: d[4],
                    installation_pos: d[5],
                });
                self.mit = [None; PIPER_ARM_JOINTS];
            }
            ids::MOTION_CTRL_1 => match d[0] {
                1 => {
                    if let Ok(s) = self.arm.read_state() {
                        let r = self.arm.send_position(&s.position_rad);
                        self.refused(r);
                    }
                }
                2 => {
                    self.mode = None;
                    let r = self.arm.disable();
                    self.refused(r);
                }
                _ => {}
            },
            id @ ids::MIT_CTRL_1..=0x15F => self.handle_mit(id, frame),
            id @ ids::JOINT_CTRL_12..=0x157 => {
                let k = usize::from(id - ids::JOINT_CTRL_12) * 2;
                self.position_mdeg[k] = Some(i32::from_be_bytes([d[0], d[1], d[2], d[3]]));
                self.position_mdeg[k + 1] = Some(i32::from_be_bytes([d[4], d[5], d[6], d[7]]));
                if self.position_mdeg.iter().all(Option::is_some) {
                    let to_rad = core::f64::consts::PI / 180_000.0;
                    let q = JointVector::from_fn(|i, _| {
                        f64::from(self.position_mdeg[i].unwrap_or(0)) * to_rad
                    });
                    self.position_mdeg = [None; PIPER_ARM_JOINTS];
                    let r = self.arm.send_position(&q);
                    if r.is_ok() {
                        self.stats.position_applied += 1;
                    }
                    self.refused(r);
                }
            }
            ids::GRIPPER_CTRL => {
                let angle_um = i32::from_be_bytes([d[0], d[1], d[2], d[3]]);
                let effort_mnm = u16::from_be_bytes([d[4], d[5]]);
                if matches!(d[6], 1 | 3) {
                    let r = self.arm.send_gripper(&GripperCommand {
                        opening_m: f64::from(angle_um) * 1e-6,
                        effort_nm: f64::from(effort_mnm) * 1e-3,
                    });
                    self.refused(r);
                }
            }
            _ => {}
        }
    }

    fn handle_mit(&mut self, id: u16, frame: &CanFrame) {
        let Some(codec) = self.codec() else {
            self.stats.mit_ignored += 1;
            return;
        };
        let in_mit_mode = self.mode.is_some_and(|m| {
            m.ctrl_mode == ModeCtrl::CTRL_CAN
                && m.move_mode == codec.mit_move_mode()
                && m.mit_mode == ModeCtrl::MIT_MODE_MIT
        });
        let Ok((joint, cmd)) = codec.decode(frame) else {
            self.stats.mit_ignored += 1;
            return;
        };
        if !in_mit_mode || u16::from(joint) != id - ids::MIT_CTRL_1 + 1 {
            self.stats.mit_ignored += 1;
            return;
        }
        let i = usize::from(joint - 1);
        let scaling = self.scaling();
        // The gains' grids have no exact zero (kd 0 decodes to -0.0012): a driver
        // treats that as zero, and so does this emulation.
        self.mit[i] = Some(MitCommand {
            t_ff_nm: cmd.t_ff_nm * scaling.divisor[i],
            kp: cmd.kp.max(0.0),
            kd: cmd.kd.max(0.0),
            ..cmd
        });
        if self.mit.iter().all(Option::is_some) {
            let commands = core::array::from_fn(|j| self.mit[j].unwrap_or_default());
            self.mit = [None; PIPER_ARM_JOINTS];
            let r = self.arm.send_mit(&commands);
            if r.is_ok() {
                self.stats.mit_applied += 1;
            }
            self.refused(r);
        }
    }
}

/// A `fmt::Write` into a fixed buffer.
struct Cursor<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl core::fmt::Write for Cursor<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        let dst = self.buf.get_mut(self.len..end).ok_or(core::fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

impl<A> ErrorType for VirtualPiper<A> {
    type Error = core::convert::Infallible;
}

impl<A: Arm<PIPER_ARM_JOINTS> + Gripper> CanBus for VirtualPiper<A> {
    fn transmit(&mut self, frame: &CanFrame) -> Result<(), Self::Error> {
        self.handle(frame);
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<CanFrame>, Self::Error> {
        if self.outbox.is_empty() {
            self.publish();
        }
        Ok(self.outbox.pop_front())
    }
}

#[cfg(test)]
mod tests {
    use super::super::{PiperArm, PiperConfig, decode_feedback};
    use super::*;
    use crate::{GripperState, ManualClock};
    use proptest::prelude::*;
    use tonav_core::{JointState, TimeDelta};

    /// An arm that records what it is told; its state moves only when `tick` is called.
    #[derive(Debug, Default)]
    struct Recorder {
        enabled: bool,
        stamp: u64,
        q: [f64; 6],
        mit: Vec<[MitCommand; 6]>,
    }

    impl ErrorType for Recorder {
        type Error = crate::ErrorKind;
    }

    impl Arm<6> for Recorder {
        fn read_state(&mut self) -> Result<JointState<6>, Self::Error> {
            Ok(JointState {
                stamp: Timestamp::from_nanos(self.stamp),
                position_rad: JointVector::from_row_slice(&self.q),
                velocity_rad_s: JointVector::repeat(0.25),
                effort_nm: JointVector::repeat(-1.5),
            })
        }
        fn send_mit(&mut self, c: &[MitCommand; 6]) -> Result<(), Self::Error> {
            if !self.enabled {
                return Err(crate::ErrorKind::NotEnabled);
            }
            self.mit.push(*c);
            Ok(())
        }
        fn send_position(&mut self, _: &JointVector<6>) -> Result<(), Self::Error> {
            Ok(())
        }
        fn enable(&mut self) -> Result<(), Self::Error> {
            self.enabled = true;
            Ok(())
        }
        fn disable(&mut self) -> Result<(), Self::Error> {
            self.enabled = false;
            Ok(())
        }
        fn is_enabled(&mut self) -> Result<bool, Self::Error> {
            Ok(self.enabled)
        }
    }

    impl Gripper for Recorder {
        fn send_gripper(&mut self, _: &GripperCommand) -> Result<(), Self::Error> {
            Ok(())
        }
        fn read_gripper(&mut self) -> Result<GripperState, Self::Error> {
            Ok(GripperState::default())
        }
    }

    #[test]
    fn the_driver_identifies_enables_and_commands_through_the_protocol() {
        let clock = ManualClock::new(Timestamp::from_nanos(1));
        for version in [FirmwareVersion::new(1, 8, 8), FirmwareVersion::new(1, 8, 5)] {
            let bus = VirtualPiper::new(
                Recorder {
                    q: [0.1, -0.2, 0.3, -0.4, 0.5, -0.6],
                    ..Recorder::default()
                },
                VirtualPiperConfig {
                    firmware: Some(version),
                    ..VirtualPiperConfig::default()
                },
            );
            let mut arm = PiperArm::connect(bus, &clock, PiperConfig::default()).unwrap();
            assert_eq!(arm.firmware(), Some(version));
            assert!(!arm.is_enabled().unwrap());
            let cmd = MitCommand {
                p_des_rad: 0.5,
                v_des_rad_s: -1.0,
                kp: 20.0,
                kd: 1.0,
                t_ff_nm: 0.5,
            };
            // Not enabled: the driver refuses, nothing reaches the arm.
            assert!(arm.send_mit(&[cmd; 6]).is_err());
            arm.enable().unwrap();
            assert!(arm.is_enabled().unwrap());
            let s = arm.read_state().unwrap();
            assert!((s.position_rad[2] - 0.3).abs() < 1e-4, "{s:?}");
            assert!((s.velocity_rad_s[0] - 0.25).abs() < 1e-3);
            assert!((s.effort_nm[4] + 1.5).abs() < 2e-3, "{s:?}");
            arm.send_mit(&[cmd; 6]).unwrap();
            clock.advance(TimeDelta::from_millis(1));
            let (bus, _) = arm.release();
            let stats = bus.stats();
            assert_eq!(stats.mit_applied, 1, "{stats:?}");
            assert_eq!(stats.mit_ignored, 0);
            let got = bus.arm().mit[0];
            let steps = version.band().mit_codec().steps();
            for (j, c) in got.iter().enumerate() {
                assert!((c.p_des_rad - 0.5).abs() <= steps[0], "{c:?}");
                assert!((c.v_des_rad_s + 1.0).abs() <= steps[1], "{c:?}");
                // The host's pre-scaling is undone: the physical torque comes back.
                let div = TorqueScaling::piper(version.band()).divisor[j];
                assert!(
                    (c.t_ff_nm - 0.5).abs() <= steps[4] * div + 1e-9,
                    "{j} {c:?}"
                );
            }
        }
    }

    #[test]
    fn no_firmware_no_answer_and_mit_without_mode_is_ignored() {
        let mut bus = VirtualPiper::new(
            Recorder::default(),
            VirtualPiperConfig {
                firmware: None,
                ..VirtualPiperConfig::default()
            },
        );
        bus.transmit(&super::super::encode_firmware_query())
            .unwrap();
        // Only a feedback cycle comes back, no 0x4AF chunk.
        let mut ids_seen = Vec::new();
        while let Some(f) = bus.receive().unwrap() {
            ids_seen.push(f.id());
        }
        assert!(!ids_seen.contains(&ids::FIRMWARE), "{ids_seen:x?}");
        assert!(ids_seen.contains(&0x2A7));

        let mut bus = VirtualPiper::new(Recorder::default(), VirtualPiperConfig::default());
        bus.arm_mut().enabled = true;
        for j in 1..=6 {
            let f = MitCodec::V188
                .encode(j, &MitCommand::default(), super::super::RangePolicy::Reject)
                .unwrap();
            bus.transmit(&f).unwrap();
        }
        assert_eq!(bus.stats().mit_ignored, 6);
        assert!(bus.arm().mit.is_empty());
    }

    fn feedback_strategy() -> impl Strategy<Value = Feedback> {
        prop_oneof![
            (any::<[u8; 6]>(), any::<u16>()).prop_map(|(b, e)| Feedback::ArmStatus(ArmStatus {
                ctrl_mode: b[0],
                arm_status: b[1],
                mode_feed: b[2],
                teach_status: b[3],
                motion_status: b[4],
                trajectory_num: b[5],
                err_code: e,
            })),
            (0u8..3, any::<[i32; 2]>())
                .prop_map(|(pair, mdeg)| Feedback::JointAngles(JointAngles { pair, mdeg })),
            (any::<i32>(), any::<i16>(), any::<u8>()).prop_map(|(angle_um, effort_mnm, status)| {
                Feedback::Gripper(GripperFeedback {
                    angle_um,
                    effort_mnm,
                    status,
                })
            }),
            (1u8..=6, any::<i16>(), any::<i16>(), any::<i32>()).prop_map(|(motor, s, c, p)| {
                Feedback::HighSpeed(HighSpeed {
                    motor,
                    speed_mrad_s: s,
                    current_ma: c,
                    position_raw: p,
                })
            }),
            (
                1u8..=6,
                any::<u16>(),
                any::<i16>(),
                any::<i8>(),
                any::<u8>(),
                any::<u16>()
            )
                .prop_map(|(motor, v, dt, mt, st, bc)| Feedback::LowSpeed(LowSpeed {
                    motor,
                    voltage_dv: v,
                    driver_temp_c: dt,
                    motor_temp_c: mt,
                    status: DriverStatus(st),
                    bus_current_ma: bc,
                })),
            (any::<[u8; 8]>(), 0u8..=8).prop_map(|(mut bytes, len)| {
                bytes[usize::from(len)..].fill(0);
                Feedback::FirmwareChunk { bytes, len }
            }),
        ]
    }

    proptest! {
        #[test]
        fn feedback_round_trips(f in feedback_strategy()) {
            let frame = encode_feedback(&f).unwrap();
            prop_assert_eq!(decode_feedback(&frame).unwrap(), Some(f));
        }
    }

    #[test]
    fn bad_motor_numbers_are_rejected() {
        let h = Feedback::HighSpeed(HighSpeed {
            motor: 7,
            ..HighSpeed::default()
        });
        assert_eq!(encode_feedback(&h), Err(CodecError::InvalidMotor(7)));
        let j = Feedback::JointAngles(JointAngles {
            pair: 3,
            mdeg: [0, 0],
        });
        assert!(encode_feedback(&j).is_err());
    }
}
