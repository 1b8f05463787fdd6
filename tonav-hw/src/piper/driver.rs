//! The Piper driver: owns a [`CanBus`], implements [`Arm<6>`].

use tonav_core::{JointState, JointVector, MitCommand, PIPER_ARM_JOINTS, TimeDelta, Timestamp};

use super::codec::{
    ALL_JOINT_MOTORS, CodecError, GripperCtrl, MitCodec, ModeCtrl, MotionCtrl, RangePolicy,
    encode_enable, encode_firmware_query, encode_joint_position, mdeg_from_rad,
};
use super::feedback::{Feedback, GripperFeedback, HighSpeed, LowSpeed, decode_feedback};
use super::firmware::{FirmwareAssembler, FirmwareVersion, TorqueScaling};
use crate::can::{CanBus, CanFrame};
use crate::{Arm, Clock, Error, ErrorKind, ErrorType, Gripper, GripperCommand, GripperState};

/// Errors of [`PiperArm`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PiperError<E: core::fmt::Debug> {
    /// The CAN transport failed.
    #[error("CAN bus: {0:?}")]
    Bus(E),
    /// A command value could not be encoded (nothing was sent).
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// No feedback frame arrived within the watchdog period.
    #[error("no feedback for {silent_for} (watchdog)")]
    Disconnected {
        /// How long the arm has been silent.
        silent_for: TimeDelta,
    },
    /// No complete feedback cycle has arrived yet.
    #[error("no complete feedback yet")]
    NoFeedback,
    /// The firmware version is not known yet, so the MIT codec cannot be chosen.
    #[error("firmware version unknown (query 0x4AF first)")]
    FirmwareUnknown,
    /// The firmware did not answer the version query in time.
    #[error("firmware version query timed out")]
    Timeout,
    /// A command needs every joint driver enabled.
    #[error("joint drivers not enabled")]
    NotEnabled,
    /// The arm status (0x2A1) reports a fault (e-stop, joint error, collision, ...).
    #[error("arm reports fault status {arm_status:#04x}")]
    ArmFault {
        /// The raw arm status code.
        arm_status: u8,
    },
    /// A joint driver's low-speed feedback has a fault bit set.
    #[error("motor {motor} driver fault, status bits {status:#010b}")]
    DriverFault {
        /// Motor 1 to 6.
        motor: u8,
        /// The raw status byte.
        status: u8,
    },
    /// The configuration is invalid.
    #[error("invalid configuration: {0}")]
    Config(&'static str),
}

impl<E: Error> Error for PiperError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Bus(e) => e.kind(),
            Self::Codec(e) => e.kind(),
            Self::Disconnected { .. } => ErrorKind::Disconnected,
            Self::NoFeedback | Self::Timeout => ErrorKind::Timeout,
            Self::NotEnabled => ErrorKind::NotEnabled,
            Self::ArmFault { .. } | Self::DriverFault { .. } => ErrorKind::Fault,
            Self::FirmwareUnknown | Self::Config(_) => ErrorKind::Other,
        }
    }
}

/// Settings of a [`PiperArm`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PiperConfig {
    /// No feedback for this long → [`PiperError::Disconnected`]. Default 50 ms (the arm
    /// streams feedback at about 200 Hz).
    pub watchdog: TimeDelta,
    /// What to do with finite out-of-range command values. Default: reject.
    pub range_policy: RangePolicy,
    /// Torque pre-scaling; `None` (default) picks [`TorqueScaling::piper`] for the
    /// firmware band. [`TorqueScaling::IDENTITY`] reproduces `piper_sdk` 0.6.2.
    pub torque_scaling: Option<TorqueScaling>,
    /// Speed for position commands, percent (default 50, the SDK's `ModeCtrl` default).
    pub position_speed_percent: u8,
    /// Re-send the mode frame (0x151) every this many commands (default 10; 1 matches
    /// the SDK demo, which sends it before every cycle).
    pub mode_refresh_every: u32,
    /// Refuse MIT / position commands until every joint driver reports enabled
    /// (default true).
    pub require_enabled: bool,
    /// Largest gripper opening, m (default 0.07).
    pub gripper_max_opening_m: f64,
    /// How long [`PiperArm::connect`] waits for the firmware version (default 1 s).
    pub firmware_timeout: TimeDelta,
}

impl Default for PiperConfig {
    fn default() -> Self {
        Self {
            watchdog: TimeDelta::from_millis(50),
            range_policy: RangePolicy::Reject,
            torque_scaling: None,
            position_speed_percent: 50,
            mode_refresh_every: 10,
            require_enabled: true,
            gripper_max_opening_m: tonav_core::PIPER_GRIPPER_MAX_OPENING_M,
            firmware_timeout: TimeDelta::from_millis(1000),
        }
    }
}

/// Rate of one message group, measured over windows of [`RateTracker::WINDOW`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RateTracker {
    total: u64,
    window_start: Option<Timestamp>,
    window_count: u32,
    rate_hz: f64,
}

impl RateTracker {
    /// Length of a measuring window.
    pub const WINDOW: TimeDelta = TimeDelta::from_millis(500);

    /// Counts one message at `now`.
    pub fn tick(&mut self, now: Timestamp) {
        self.total += 1;
        let start = *self.window_start.get_or_insert(now);
        self.window_count += 1;
        if let Some(elapsed) = now.checked_since(start)
            && elapsed >= Self::WINDOW
        {
            self.rate_hz = f64::from(self.window_count - 1) / elapsed.as_secs_f64();
            self.window_start = Some(now);
            self.window_count = 1;
        }
    }
    /// Messages counted since start.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.total
    }
    /// The rate over the last complete window, Hz (0 before the first window closes).
    #[must_use]
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// Per-group message rates of the feedback stream.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FeedbackRates {
    /// Arm status (0x2A1).
    pub status: RateTracker,
    /// Complete joint-angle cycles (0x2A5 to 0x2A7).
    pub joint_cycles: RateTracker,
    /// Gripper (0x2A8).
    pub gripper: RateTracker,
    /// Complete high-speed cycles (all six of 0x251 to 0x256).
    pub high_speed_cycles: RateTracker,
    /// Low-speed frames (0x261 to 0x266, each counted).
    pub low_speed: RateTracker,
    /// Frames that failed to decode or were dropped as implausible.
    pub rejected: RateTracker,
}

/// Driver for an AgileX Piper arm over CAN, protocol V2.
///
/// Start-up, as the SDK demos do it: [`PiperArm::connect`] (firmware query 0x4AF),
/// [`Arm::enable`] (0x471 `07 02`), wait until [`Arm::is_enabled`] (bit 6 of all six
/// low-speed feedbacks), then stream [`Arm::send_mit`]: the driver sends the MIT mode
/// frame (0x151 `01 04|06 00 AD`) before the first MIT frames and every
/// [`PiperConfig::mode_refresh_every`] commands after. Motion commands are refused
/// while the watchdog has tripped, the arm or a driver reports a fault, or (by default)
/// a driver is not enabled. Position targets are not clamped to joint limits: clamp
/// with `tonav_core::JointLimits::piper()` first if you want the SDK's optional limits.
/// Velocities and efforts are zero until the first complete high-speed cycle.
///
/// It owns its bus and clock. [`PiperArm::connect`] queries the firmware and picks the
/// MIT codec from its band; every `Arm` call first drains the bus ([`PiperArm::poll`]),
/// so feedback is as fresh as the last call. Joint states are published per complete
/// cycle: positions from the three 0x2A5..0x2A7 frames of one cycle, velocities and
/// efforts from the latest complete set of six high-speed frames; the stamp is the
/// driver clock's time when the cycle's last frame was read.
#[derive(Debug)]
pub struct PiperArm<B, C> {
    bus: B,
    clock: C,
    config: PiperConfig,
    firmware: Option<FirmwareVersion>,
    assembler: FirmwareAssembler,
    joints_mdeg: [i32; 6],
    joint_pairs_seen: u8,
    high_speed: [HighSpeed; 6],
    high_speed_seen: u8,
    high_speed_complete: [HighSpeed; 6],
    low_speed: [Option<LowSpeed>; 6],
    gripper: Option<(Timestamp, GripperFeedback)>,
    status: Option<super::ArmStatus>,
    state: Option<JointState<PIPER_ARM_JOINTS>>,
    last_feedback: Option<Timestamp>,
    created: Timestamp,
    commands_since_mode: u32,
    mode_sent: Option<ModeCtrl>,
    rates: FeedbackRates,
}

impl<B, C> PiperArm<B, C>
where
    B: CanBus,
    C: Clock,
{
    /// A driver over `bus` that does not know the firmware yet (see
    /// [`PiperArm::set_firmware`], [`PiperArm::query_firmware`], [`PiperArm::connect`]).
    ///
    /// # Errors
    /// [`PiperError::Config`] for a non-positive watchdog, an invalid torque scaling,
    /// a speed above 100 % or a non-positive gripper range.
    pub fn new(bus: B, clock: C, config: PiperConfig) -> Result<Self, PiperError<B::Error>> {
        if !config.watchdog.is_positive() {
            return Err(PiperError::Config("watchdog must be positive"));
        }
        if config.torque_scaling.is_some_and(|s| !s.is_valid()) {
            return Err(PiperError::Config(
                "torque scaling divisors must be finite and > 0",
            ));
        }
        if config.position_speed_percent > 100 {
            return Err(PiperError::Config("position speed percent above 100"));
        }
        if !(config.gripper_max_opening_m.is_finite() && config.gripper_max_opening_m > 0.0) {
            return Err(PiperError::Config("gripper range must be finite and > 0"));
        }
        let created = clock.now();
        Ok(Self {
            bus,
            clock,
            config,
            firmware: None,
            assembler: FirmwareAssembler::default(),
            joints_mdeg: [0; 6],
            joint_pairs_seen: 0,
            high_speed: [HighSpeed::default(); 6],
            high_speed_seen: 0,
            high_speed_complete: [HighSpeed::default(); 6],
            low_speed: [None; 6],
            gripper: None,
            status: None,
            state: None,
            last_feedback: None,
            created,
            commands_since_mode: 0,
            mode_sent: None,
            rates: FeedbackRates::default(),
        })
    }

    /// [`PiperArm::new`], then queries the firmware and polls until it answers.
    ///
    /// # Errors
    /// [`PiperError::Timeout`] if no version arrives within `config.firmware_timeout`
    /// of the driver clock, bus errors.
    pub fn connect(bus: B, clock: C, config: PiperConfig) -> Result<Self, PiperError<B::Error>> {
        let mut arm = Self::new(bus, clock, config)?;
        arm.query_firmware()?;
        let start = arm.clock.now();
        loop {
            arm.poll()?;
            if arm.firmware.is_some() {
                return Ok(arm);
            }
            let waited = arm
                .clock
                .now()
                .checked_since(start)
                .unwrap_or(TimeDelta::MAX);
            if waited > arm.config.firmware_timeout {
                return Err(PiperError::Timeout);
            }
            #[cfg(feature = "std")]
            std::thread::yield_now();
        }
    }

    /// Sends the firmware query (0x4AF) and forgets any partial answer.
    ///
    /// # Errors
    /// Bus errors.
    pub fn query_firmware(&mut self) -> Result<(), PiperError<B::Error>> {
        self.assembler.clear();
        self.send(&encode_firmware_query())
    }

    /// Sets the firmware version by hand (skips the query).
    pub fn set_firmware(&mut self, version: FirmwareVersion) {
        self.firmware = Some(version);
        self.mode_sent = None;
    }

    /// The firmware version, once known.
    #[must_use]
    pub fn firmware(&self) -> Option<FirmwareVersion> {
        self.firmware
    }

    /// The MIT codec of the firmware, once known.
    #[must_use]
    pub fn mit_codec(&self) -> Option<MitCodec> {
        self.firmware.map(|v| v.band().mit_codec())
    }

    /// The torque pre-scaling in use, once the firmware is known.
    #[must_use]
    pub fn torque_scaling(&self) -> Option<TorqueScaling> {
        self.config
            .torque_scaling
            .or_else(|| self.firmware.map(|v| TorqueScaling::piper(v.band())))
    }

    /// Per-message rates.
    #[must_use]
    pub fn rates(&self) -> &FeedbackRates {
        &self.rates
    }

    /// The latest arm status (0x2A1).
    #[must_use]
    pub fn arm_status(&self) -> Option<super::ArmStatus> {
        self.status
    }

    /// The latest low-speed feedback of motor `motor` (1 to 6).
    #[must_use]
    pub fn low_speed(&self, motor: u8) -> Option<LowSpeed> {
        self.low_speed
            .get(usize::from(motor).wrapping_sub(1))
            .copied()
            .flatten()
    }

    /// Gives the bus and clock back.
    pub fn release(self) -> (B, C) {
        (self.bus, self.clock)
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), PiperError<B::Error>> {
        self.bus.transmit(frame).map_err(PiperError::Bus)
    }

    /// Drains the bus and decodes every frame; returns how many were read.
    ///
    /// # Errors
    /// Bus errors. Malformed or implausible frames are counted in
    /// [`FeedbackRates::rejected`], not returned as errors.
    pub fn poll(&mut self) -> Result<usize, PiperError<B::Error>> {
        let mut n = 0;
        while let Some(frame) = self.bus.receive().map_err(PiperError::Bus)? {
            n += 1;
            let now = self.clock.now();
            match decode_feedback(&frame) {
                Ok(Some(fb)) => self.apply(fb, now),
                Ok(None) => {}
                Err(_) => self.rates.rejected.tick(now),
            }
        }
        Ok(n)
    }

    fn apply(&mut self, fb: Feedback, now: Timestamp) {
        match fb {
            Feedback::FirmwareChunk { bytes, len } => {
                if self.firmware.is_none() {
                    self.firmware = self.assembler.push(&bytes[..usize::from(len)]);
                }
                return;
            }
            Feedback::JointAngles(j) if !j.is_plausible() => {
                self.rates.rejected.tick(now);
                return;
            }
            Feedback::Gripper(g) if !g.is_plausible() => {
                self.rates.rejected.tick(now);
                return;
            }
            Feedback::ArmStatus(s) => {
                self.status = Some(s);
                self.rates.status.tick(now);
            }
            Feedback::JointAngles(j) => {
                let k = usize::from(j.pair);
                self.joints_mdeg[2 * k] = j.mdeg[0];
                self.joints_mdeg[2 * k + 1] = j.mdeg[1];
                // A cycle is J1/J2, J3/J4, J5/J6 in order; a J1/J2 frame starts a new one.
                self.joint_pairs_seen = if k == 0 {
                    1
                } else {
                    self.joint_pairs_seen | (1 << k)
                };
                if self.joint_pairs_seen == 0b111 {
                    self.joint_pairs_seen = 0;
                    self.publish_state(now);
                }
            }
            Feedback::Gripper(g) => {
                self.gripper = Some((now, g));
                self.rates.gripper.tick(now);
            }
            Feedback::HighSpeed(h) => {
                let i = usize::from(h.motor - 1);
                self.high_speed[i] = h;
                self.high_speed_seen |= 1 << i;
                if self.high_speed_seen == 0b11_1111 {
                    self.high_speed_seen = 0;
                    self.high_speed_complete = self.high_speed;
                    self.rates.high_speed_cycles.tick(now);
                }
            }
            Feedback::LowSpeed(l) => {
                self.low_speed[usize::from(l.motor - 1)] = Some(l);
                self.rates.low_speed.tick(now);
            }
        }
        self.last_feedback = Some(now);
    }

    fn publish_state(&mut self, now: Timestamp) {
        let to_rad = core::f64::consts::PI / 180_000.0;
        let hs = &self.high_speed_complete;
        self.state = Some(JointState {
            stamp: now,
            position_rad: JointVector::from_fn(|i, _| f64::from(self.joints_mdeg[i]) * to_rad),
            velocity_rad_s: JointVector::from_fn(|i, _| hs[i].speed_rad_s()),
            effort_nm: JointVector::from_fn(|i, _| hs[i].effort_nm()),
        });
        self.rates.joint_cycles.tick(now);
    }

    /// Polls, then fails with [`PiperError::Disconnected`] if the arm has been silent
    /// longer than the watchdog (counted from creation before the first frame).
    ///
    /// # Errors
    /// As described, and bus errors.
    pub fn check_watchdog(&mut self) -> Result<(), PiperError<B::Error>> {
        self.poll()?;
        let now = self.clock.now();
        let since = self.last_feedback.unwrap_or(self.created);
        let silent_for = now.checked_since(since).unwrap_or(TimeDelta::ZERO);
        if silent_for > self.config.watchdog {
            return Err(PiperError::Disconnected { silent_for });
        }
        Ok(())
    }

    fn all_enabled(&self) -> bool {
        self.low_speed
            .iter()
            .all(|l| l.is_some_and(|l| l.status.enabled()))
    }

    /// The first fault the latest feedback reports: arm status (0x2A1) other than
    /// normal or a teach state, or a fault bit in a driver's low-speed status.
    ///
    /// # Errors
    /// [`PiperError::ArmFault`], [`PiperError::DriverFault`].
    pub fn check_faults(&self) -> Result<(), PiperError<B::Error>> {
        if let Some(s) = self.status
            && s.is_fault()
        {
            return Err(PiperError::ArmFault {
                arm_status: s.arm_status,
            });
        }
        for l in self.low_speed.iter().flatten() {
            if l.status.has_fault() {
                return Err(PiperError::DriverFault {
                    motor: l.motor,
                    status: l.status.0,
                });
            }
        }
        Ok(())
    }

    fn ready_for_motion(&mut self) -> Result<MitCodec, PiperError<B::Error>> {
        self.check_watchdog()?;
        self.check_faults()?;
        let codec = self.mit_codec().ok_or(PiperError::FirmwareUnknown)?;
        if self.config.require_enabled && !self.all_enabled() {
            return Err(PiperError::NotEnabled);
        }
        Ok(codec)
    }

    fn send_mode(&mut self, mode: ModeCtrl) -> Result<(), PiperError<B::Error>> {
        let due = self.mode_sent != Some(mode)
            || self.commands_since_mode + 1 >= self.config.mode_refresh_every.max(1);
        if due {
            let frame = mode.encode()?;
            self.send(&frame)?;
            self.mode_sent = Some(mode);
            self.commands_since_mode = 0;
        } else {
            self.commands_since_mode += 1;
        }
        Ok(())
    }

    /// Encodes the six MIT frames with the firmware's codec and torque scaling, without
    /// sending anything: all six are validated before any is sent.
    ///
    /// # Errors
    /// [`PiperError::FirmwareUnknown`], [`PiperError::Codec`].
    pub fn encode_mit(
        &self,
        commands: &[MitCommand; PIPER_ARM_JOINTS],
    ) -> Result<[CanFrame; PIPER_ARM_JOINTS], PiperError<B::Error>> {
        let codec = self.mit_codec().ok_or(PiperError::FirmwareUnknown)?;
        let scaling = self.torque_scaling().unwrap_or(TorqueScaling::IDENTITY);
        let mut frames = [CanFrame::with_data8(0, [0; 8]); PIPER_ARM_JOINTS];
        for (i, (frame, cmd)) in frames.iter_mut().zip(commands).enumerate() {
            if !cmd.t_ff_nm.is_finite() {
                return Err(CodecError::NotFinite {
                    field: "feed-forward torque",
                    joint: i as u8 + 1,
                    value: cmd.t_ff_nm,
                }
                .into());
            }
            let wire = MitCommand {
                t_ff_nm: cmd.t_ff_nm / scaling.divisor[i],
                ..*cmd
            };
            *frame = codec
                .encode(i as u8 + 1, &wire, self.config.range_policy)
                .map_err(|e| match e {
                    // Report the physical torque and its physical range.
                    CodecError::OutOfRange {
                        field,
                        joint,
                        min,
                        max,
                        ..
                    } if field == "feed-forward torque" => CodecError::OutOfRange {
                        field,
                        joint,
                        value: cmd.t_ff_nm,
                        min: min * scaling.divisor[i],
                        max: max * scaling.divisor[i],
                    },
                    other => other,
                })?;
        }
        Ok(frames)
    }

    /// Quick stop (0x150 `01`).
    ///
    /// # Errors
    /// Bus errors.
    pub fn emergency_stop(&mut self) -> Result<(), PiperError<B::Error>> {
        let f = MotionCtrl::QUICK_STOP.encode()?;
        self.send(&f)
    }

    /// Resume after a quick stop (0x150 `02`; the arm loses power and drops).
    ///
    /// # Errors
    /// Bus errors.
    pub fn resume(&mut self) -> Result<(), PiperError<B::Error>> {
        let f = MotionCtrl::RESUME.encode()?;
        self.mode_sent = None;
        self.send(&f)
    }
}

impl<B: CanBus, C> ErrorType for PiperArm<B, C> {
    type Error = PiperError<B::Error>;
}

impl<B: CanBus, C: Clock> Arm<PIPER_ARM_JOINTS> for PiperArm<B, C> {
    fn read_state(&mut self) -> Result<JointState<PIPER_ARM_JOINTS>, Self::Error> {
        self.check_watchdog()?;
        self.state.ok_or(PiperError::NoFeedback)
    }

    fn send_mit(&mut self, commands: &[MitCommand; PIPER_ARM_JOINTS]) -> Result<(), Self::Error> {
        let codec = self.ready_for_motion()?;
        let frames = self.encode_mit(commands)?;
        self.send_mode(ModeCtrl::mit(codec))?;
        for f in &frames {
            self.send(f)?;
        }
        Ok(())
    }

    fn send_position(
        &mut self,
        position_rad: &JointVector<PIPER_ARM_JOINTS>,
    ) -> Result<(), Self::Error> {
        self.ready_for_motion()?;
        let mut mdeg = [0i32; 6];
        for (i, m) in mdeg.iter_mut().enumerate() {
            *m = mdeg_from_rad(i as u8 + 1, position_rad[i])?;
        }
        self.send_mode(ModeCtrl::joint_position(self.config.position_speed_percent))?;
        for f in &encode_joint_position(&mdeg) {
            self.send(f)?;
        }
        Ok(())
    }

    fn enable(&mut self) -> Result<(), Self::Error> {
        let f = encode_enable(ALL_JOINT_MOTORS, true)?;
        self.send(&f)
    }

    fn disable(&mut self) -> Result<(), Self::Error> {
        let f = encode_enable(ALL_JOINT_MOTORS, false)?;
        self.mode_sent = None;
        self.send(&f)
    }

    fn is_enabled(&mut self) -> Result<bool, Self::Error> {
        self.check_watchdog()?;
        Ok(self.all_enabled())
    }
}

impl<B: CanBus, C: Clock> Gripper for PiperArm<B, C> {
    fn send_gripper(&mut self, command: &GripperCommand) -> Result<(), Self::Error> {
        self.check_watchdog()?;
        let max = self.config.gripper_max_opening_m;
        let policy = self.config.range_policy;
        let limit = |field, value: f64, hi: f64| -> Result<f64, CodecError> {
            if !value.is_finite() {
                return Err(CodecError::NotFinite {
                    field,
                    joint: 7,
                    value,
                });
            }
            match policy {
                _ if (0.0..=hi).contains(&value) => Ok(value),
                RangePolicy::Clamp => Ok(value.clamp(0.0, hi)),
                RangePolicy::Reject => Err(CodecError::OutOfRange {
                    field,
                    joint: 7,
                    value,
                    min: 0.0,
                    max: hi,
                }),
            }
        };
        let opening = limit("gripper opening (m)", command.opening_m, max)?;
        let effort = limit("gripper effort (N·m)", command.effort_nm, 5.0)?;
        let ctrl = GripperCtrl {
            angle_um: super::codec::round_half_away(opening * 1e6) as i32,
            effort_mnm: super::codec::round_half_away(effort * 1e3) as u16,
            code: 0x01,
            set_zero: 0,
        };
        let f = ctrl.encode()?;
        self.send(&f)
    }

    fn read_gripper(&mut self) -> Result<GripperState, Self::Error> {
        self.check_watchdog()?;
        let (stamp, g) = self.gripper.ok_or(PiperError::NoFeedback)?;
        Ok(GripperState {
            stamp,
            opening_m: f64::from(g.angle_um) * 1e-6,
            effort_nm: f64::from(g.effort_mnm) * 1e-3,
            enabled: g.status & (1 << 6) != 0,
        })
    }
}
