//! The mission on hardware (`tonav robot`): start-up checks of the Piper arm and the
//! base, a recorder of every command sent, and, with feature `sim`, the dry run
//! (`dry_run::dry_run`): the whole mission with the real drivers' encoding in the loop
//! and the simulator on the far side of the wire.
//!
//! # Start-up checks
//! [`check_arm`] queries the firmware (0x4AF) and listens to the arm's feedback; it
//! refuses ([`MissionError::Refused`], naming what is missing) unless the firmware was
//! identified, joint feedback arrives, no fault is reported and every joint driver
//! reports enabled. It sends nothing but the firmware query: it neither enables the
//! drivers nor moves anything. [`check_base`] waits for the base's odometry.
//!
//! # Perception comes from you
//! The mission needs an RGB-D camera ([`RgbdCamera`](tonav_hw::RgbdCamera)) and a
//! segmenter ([`Segmenter`](tonav_hw::Segmenter)). tonav-hw has drivers for the arm and
//! the base only, so `tonav robot` stops after its checks with [`perception_missing`]
//! and never commands a motion. To run on hardware, give
//! [`run_mission`](super::run_mission) your own
//! camera and segmenter, with the checked drivers:
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use tonav::core::Pose3;
//! use tonav::hw::can::CanBus;
//! use tonav::hw::piper::{PiperArm, PiperConfig};
//! use tonav::hw::{MobileBase, MonotonicClock, RgbdCamera, Segmenter};
//! use tonav::mission::robot::{PreflightOptions, check_arm, check_base};
//! use tonav::mission::{
//!     ChunkSource, MissionConfig, MissionError, MissionReport, MissionTask, Robot,
//!     WallClockPacer, run_mission,
//! };
//!
//! /// `bus`: `tonav::hw::can::socketcan::SocketCanBus::open("can0")` (feature
//! /// `socketcan`); `base`: `tonav::hw::go2::Go2Base::new(DdsTransport::new(&dds)?,
//! /// clock, Go2Config::default())` (feature `go2`), on the same `clock` as the arm,
//! /// the pacer and your camera's stamps.
//! #[allow(clippy::too_many_arguments)]
//! fn on_hardware<Bus: CanBus, B: MobileBase, C: RgbdCamera, S: Segmenter>(
//!     bus: Bus,
//!     clock: MonotonicClock,
//!     mut base: B,
//!     camera: C,
//!     segmenter: S,
//!     base_from_camera: Pose3,
//!     task: &MissionTask,
//!     source: &mut dyn ChunkSource,
//!     interrupt: &AtomicBool,
//! ) -> Result<MissionReport, MissionError> {
//!     let config = MissionConfig::default();
//!     let mut pacer = WallClockPacer::new(clock);
//!     let mut arm = PiperArm::new(bus, clock, PiperConfig::default())
//!         .map_err(|e| MissionError::device("arm", &e))?;
//!     let options = PreflightOptions::default();
//!     // Refuses unless the firmware is identified and the drivers report enabled.
//!     let ready = check_arm(&mut arm, &mut pacer, &options, interrupt)?;
//!     println!("arm firmware {}", ready.firmware);
//!     check_base(&mut base, &mut pacer, &options, interrupt)?;
//!     let mut robot = Robot::piper(arm, base, camera, segmenter, base_from_camera);
//!     // Ctrl-C (`interrupt`): zero twist and the arm held at the next tick.
//!     run_mission(&config, &mut robot, &mut pacer, task, source, &mut (),
//!                 &mut |_, line| println!("{line}"), interrupt)
//! }
//! ```

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use tonav_core::{BaseTwist, JointState, PIPER_ARM_JOINTS, TimeDelta, Timestamp};
use tonav_hw::can::{CanBus, CanFrame};
use tonav_hw::piper::{FirmwareVersion, MitCodec, PiperArm, hex};
/// What a frame means and which frames move the arm (defined beside the Piper driver).
pub use tonav_hw::piper::{describe_frame, is_motion_frame};
use tonav_hw::{Arm, Clock, ErrorType, MobileBase, Odometry};

use super::{MissionError, Pacer};

#[cfg(feature = "sim")]
pub mod dry_run;

/// How long the start-up checks wait.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreflightOptions {
    /// For the firmware's answer to the version query (default 1 s).
    pub firmware_timeout: TimeDelta,
    /// For a complete picture of the arm's feedback (joint angles and all six drivers'
    /// status) after the firmware answered (default 500 ms; the drivers' low-speed
    /// status comes at a few tens of Hz).
    pub feedback_timeout: TimeDelta,
    /// For the base's first odometry (default 2 s).
    pub base_timeout: TimeDelta,
    /// Between polls (default 2 ms).
    pub poll_period: TimeDelta,
}

impl Default for PreflightOptions {
    fn default() -> Self {
        Self {
            firmware_timeout: TimeDelta::from_millis(1000),
            feedback_timeout: TimeDelta::from_millis(500),
            base_timeout: TimeDelta::from_millis(2000),
            poll_period: TimeDelta::from_millis(2),
        }
    }
}

/// What [`check_arm`] found: an arm ready to be commanded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmReadiness {
    /// The identified firmware.
    pub firmware: FirmwareVersion,
    /// The MIT frame layout it selects.
    pub codec: MitCodec,
    /// The joint state at the end of the check.
    pub state: JointState<PIPER_ARM_JOINTS>,
}

fn elapsed(now: Timestamp, since: Timestamp) -> TimeDelta {
    now.checked_since(since).unwrap_or(TimeDelta::ZERO)
}

fn ms(d: TimeDelta) -> f64 {
    d.as_secs_f64() * 1e3
}

fn interrupted(interrupt: &AtomicBool) -> Result<(), MissionError> {
    if interrupt.load(Ordering::Relaxed) {
        return Err(MissionError::Refused(
            "interrupted (Ctrl-C) during the start-up checks; nothing was commanded".into(),
        ));
    }
    Ok(())
}

/// Polls `arm` every `poll_period` (through `pacer`) until `done` or `timeout`.
fn poll_until<B, C, P>(
    arm: &mut PiperArm<B, C>,
    pacer: &mut P,
    options: &PreflightOptions,
    timeout: TimeDelta,
    interrupt: &AtomicBool,
    mut done: impl FnMut(&PiperArm<B, C>) -> bool,
) -> Result<bool, MissionError>
where
    B: CanBus,
    C: Clock,
    P: Pacer,
{
    let start = pacer.now();
    loop {
        arm.poll().map_err(|e| MissionError::device("arm", &e))?;
        if done(arm) {
            return Ok(true);
        }
        interrupted(interrupt)?;
        let now = pacer.now();
        if elapsed(now, start) > timeout {
            return Ok(false);
        }
        let name = pacer.name();
        pacer
            .wait_until(now.saturating_add(options.poll_period))
            .map_err(|e| MissionError::device(name, &e))?;
    }
}

/// The start-up check of the Piper arm: the firmware identified (query 0x4AF), joint
/// feedback arriving, no fault, every joint driver reporting enabled.
///
/// Sends the firmware query and nothing else (no enable, no mode, no motion frame).
///
/// # Errors
/// [`MissionError::Refused`] naming what is missing (firmware not identified, no joint
/// feedback, drivers not reporting enabled, a fault, Ctrl-C); [`MissionError::Device`]
/// for a failing bus or pacer.
pub fn check_arm<B, C, P>(
    arm: &mut PiperArm<B, C>,
    pacer: &mut P,
    options: &PreflightOptions,
    interrupt: &AtomicBool,
) -> Result<ArmReadiness, MissionError>
where
    B: CanBus,
    C: Clock,
    P: Pacer,
{
    arm.query_firmware()
        .map_err(|e| MissionError::device("arm", &e))?;
    let identified = poll_until(
        arm,
        pacer,
        options,
        options.firmware_timeout,
        interrupt,
        |a| a.firmware().is_some(),
    )?;
    let Some(firmware) = arm.firmware().filter(|_| identified) else {
        return Err(MissionError::Refused(format!(
            "the arm's firmware was not identified: no answer to the version query (CAN \
             id 0x4AF) within {:.0} ms. Check that the arm is powered and the CAN \
             interface is up at 1 Mbit/s; without the firmware version the MIT frame \
             layout is unknown, so nothing is sent",
            ms(options.firmware_timeout)
        )));
    };
    let complete = |a: &PiperArm<B, C>| {
        a.mit_codec().is_some()
            && a.rates().joint_cycles.total() > 0
            && (1..=6).all(|m| a.low_speed(m).is_some())
    };
    poll_until(
        arm,
        pacer,
        options,
        options.feedback_timeout,
        interrupt,
        complete,
    )?;
    let codec = arm.mit_codec().unwrap_or(MitCodec::Legacy);
    arm.check_faults().map_err(|e| {
        MissionError::Refused(format!(
            "the arm (firmware {firmware}) reports a fault: {e}; clear it before a run"
        ))
    })?;
    let state = arm.read_state().map_err(|e| {
        MissionError::Refused(format!(
            "the arm (firmware {firmware}) sends no complete joint feedback (CAN ids \
             0x2A5..0x2A7) within {:.0} ms: {e}",
            ms(options.feedback_timeout)
        ))
    })?;
    let silent: Vec<String> = (1..=6u8)
        .filter(|m| arm.low_speed(*m).is_none())
        .map(|m| m.to_string())
        .collect();
    let disabled: Vec<String> = (1..=6u8)
        .filter(|m| arm.low_speed(*m).is_some_and(|l| !l.status.enabled()))
        .map(|m| m.to_string())
        .collect();
    if !silent.is_empty() || !disabled.is_empty() {
        let mut what = Vec::new();
        if !disabled.is_empty() {
            what.push(format!(
                "joint drivers {} report disabled",
                disabled.join(", ")
            ));
        }
        if !silent.is_empty() {
            what.push(format!(
                "joint drivers {} sent no status (0x261..0x266) within {:.0} ms",
                silent.join(", "),
                ms(options.feedback_timeout)
            ));
        }
        return Err(MissionError::Refused(format!(
            "the arm (firmware {firmware}) does not report enabled: {}. Enable the \
             drivers (for example piper_sdk's EnablePiper) and start again; tonav robot \
             does not enable them itself",
            what.join("; ")
        )));
    }
    Ok(ArmReadiness {
        firmware,
        codec,
        state,
    })
}

/// The start-up check of the base: odometry arrives within
/// [`PreflightOptions::base_timeout`]. Sends nothing.
///
/// # Errors
/// [`MissionError::Refused`] naming the last error if no odometry came, or on Ctrl-C;
/// [`MissionError::Device`] for a failing pacer.
pub fn check_base<B, P>(
    base: &mut B,
    pacer: &mut P,
    options: &PreflightOptions,
    interrupt: &AtomicBool,
) -> Result<Odometry, MissionError>
where
    B: MobileBase,
    P: Pacer,
{
    let start = pacer.now();
    loop {
        let last = match base.read_odometry() {
            Ok(o) => return Ok(o),
            Err(e) => e,
        };
        interrupted(interrupt)?;
        let now = pacer.now();
        if elapsed(now, start) > options.base_timeout {
            return Err(MissionError::Refused(format!(
                "the base sends no odometry within {:.0} ms ({}: {last:?}); check its \
                 network link",
                ms(options.base_timeout),
                tonav_hw::Error::kind(&last)
            )));
        }
        let name = pacer.name();
        pacer
            .wait_until(now.saturating_add(options.poll_period))
            .map_err(|e| MissionError::device(name, &e))?;
    }
}

/// Why `tonav robot` stops after its checks: the binary has no perception.
#[must_use]
pub fn perception_missing(arm: &ArmReadiness, base: Option<&str>) -> MissionError {
    MissionError::Refused(format!(
        "arm ready (firmware {}, {:?} MIT frames){}, but the mission needs an RGB-D camera \
         and a segmenter and tonav-hw has no driver for either, so this binary cannot \
         run it on hardware and has commanded no motion. Supply them through the \
         library: tonav::mission::run_mission with your own RgbdCamera and Segmenter \
         (example in the tonav::mission::robot docs). `tonav robot --dry-run` runs the \
         whole mission through the drivers' encoding against the simulator; the \
         tonav-dora mission node runs it on the robot with the dora hub's RealSense \
         and SAM2 nodes (dataflows/ROBOT.md)",
        arm.firmware,
        arm.codec,
        base.map_or(String::new(), |b| format!(", base {b} ready"))
    ))
}

/// One command the host sent.
#[derive(Clone, Debug, PartialEq)]
pub enum SentCommand {
    /// A CAN frame to the arm.
    Can(CanFrame),
    /// A Go2 sport-service request: API id, JSON parameter, CDR payload size.
    Sport {
        /// The API id (1008 `Move`, 1003 `StopMove`, ...).
        api_id: i64,
        /// The JSON parameter (`{"x":..,"y":..,"z":..}` for `Move`).
        parameter: String,
        /// Size of the request's CDR payload as published, bytes.
        payload_bytes: usize,
    },
    /// A twist to a base without a wire encoding (the simulated base).
    Twist(BaseTwist),
}

/// A command and when it was sent.
#[derive(Clone, Debug, PartialEq)]
pub struct SentRecord {
    /// When it was sent, on the devices' clock.
    pub stamp: Timestamp,
    /// What was sent.
    pub command: SentCommand,
}

/// A shared, append-only record of sent commands (clones share it).
#[derive(Clone, Debug, Default)]
pub struct CommandLog {
    records: Arc<Mutex<Vec<SentRecord>>>,
}

impl CommandLog {
    /// An empty log.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> MutexGuard<'_, Vec<SentRecord>> {
        // A panic while holding the lock leaves a plain vector behind: still usable.
        self.records
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends a record.
    pub fn push(&self, stamp: Timestamp, command: SentCommand) {
        self.lock().push(SentRecord { stamp, command });
    }

    /// A copy of every record so far.
    #[must_use]
    pub fn records(&self) -> Vec<SentRecord> {
        self.lock().clone()
    }

    /// Number of records.
    #[must_use]
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// `true` if nothing was sent.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.lock().is_empty()
    }

    /// The CAN frames sent so far, in order.
    #[must_use]
    pub fn can_frames(&self) -> Vec<CanFrame> {
        self.lock()
            .iter()
            .filter_map(|r| match r.command {
                SentCommand::Can(f) => Some(f),
                _ => None,
            })
            .collect()
    }
}

/// A [`CanBus`] that records every transmitted frame, stamped by `clock`, in a
/// [`CommandLog`].
#[derive(Debug)]
pub struct RecordingBus<B, K> {
    bus: B,
    clock: K,
    log: CommandLog,
}

impl<B, K> RecordingBus<B, K> {
    /// Records what is sent on `bus` into `log`.
    pub fn new(bus: B, clock: K, log: CommandLog) -> Self {
        Self { bus, clock, log }
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.bus
    }

    /// Gives the wrapped bus back.
    pub fn into_inner(self) -> B {
        self.bus
    }
}

impl<B: ErrorType, K> ErrorType for RecordingBus<B, K> {
    type Error = B::Error;
}

impl<B: CanBus, K: Clock> CanBus for RecordingBus<B, K> {
    fn transmit(&mut self, frame: &CanFrame) -> Result<(), B::Error> {
        self.bus.transmit(frame)?;
        self.log.push(self.clock.now(), SentCommand::Can(*frame));
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<CanFrame>, B::Error> {
        self.bus.receive()
    }
}

/// A sport API id's name (`"other"` for an id the driver does not send); the table is
/// [`tonav_hw::go2::sport::api_id::name`].
#[cfg(feature = "go2")]
#[must_use]
pub fn sport_api_name(api_id: i64) -> &'static str {
    tonav_hw::go2::sport::api_id::name(api_id).unwrap_or("other")
}

/// Without the Go2 driver no sport request is ever sent, so none has a name.
#[cfg(not(feature = "go2"))]
fn sport_api_name(_api_id: i64) -> &'static str {
    "other"
}

/// One line per record: time since `start` (s), the wire form and its meaning.
#[must_use]
pub fn format_record(record: &SentRecord, start: Timestamp, codec: Option<MitCodec>) -> String {
    let t = elapsed(record.stamp, start).as_secs_f64();
    match &record.command {
        SentCommand::Can(f) => format!(
            "{t:10.4} s  can  {:03X} [{}] {:<23}  {}",
            f.id(),
            f.len(),
            hex(f.data()),
            describe_frame(f, codec)
        ),
        SentCommand::Sport {
            api_id,
            parameter,
            payload_bytes,
        } => format!(
            "{t:10.4} s  go2  rt/api/sport/request api {api_id} {} {parameter} ({payload_bytes} B CDR)",
            sport_api_name(*api_id)
        ),
        SentCommand::Twist(tw) => format!(
            "{t:10.4} s  base twist vx {:+.3} m/s, vy {:+.3} m/s, yaw {:+.3} rad/s",
            tw.vx_m_s, tw.vy_m_s, tw.yaw_rate_rad_s
        ),
    }
}

/// Count and rate of one kind of command.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandCount {
    /// `can 15A`, `go2 1008 Move`, `base twist`.
    pub key: String,
    /// How many were sent.
    pub count: u64,
    /// The first one's time since `start`, s.
    pub first_s: f64,
    /// The last one's time since `start`, s.
    pub last_s: f64,
    /// Rate while it was being sent: `(count - 1) / (last_s - first_s)`, Hz (0 for a
    /// single command).
    pub rate_hz: f64,
}

fn record_key(record: &SentRecord) -> String {
    match &record.command {
        SentCommand::Can(f) => format!("can {:03X}", f.id()),
        SentCommand::Sport { api_id, .. } => format!("go2 {api_id} {}", sport_api_name(*api_id)),
        SentCommand::Twist(_) => "base twist".to_owned(),
    }
}

/// Counts per CAN id / sport API id, with when each was first and last sent (s since
/// `start`) and its rate in between.
#[must_use]
pub fn summarize(records: &[SentRecord], start: Timestamp) -> Vec<CommandCount> {
    let mut counts: BTreeMap<String, (u64, f64, f64)> = BTreeMap::new();
    for r in records {
        let t = elapsed(r.stamp, start).as_secs_f64();
        let e = counts.entry(record_key(r)).or_insert((0, t, t));
        e.0 += 1;
        e.1 = e.1.min(t);
        e.2 = e.2.max(t);
    }
    counts
        .into_iter()
        .map(|(key, (count, first_s, last_s))| CommandCount {
            key,
            count,
            first_s,
            last_s,
            rate_hz: if count > 1 && last_s > first_s {
                (count - 1) as f64 / (last_s - first_s)
            } else {
                0.0
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_formatted_and_summarised() {
        let f = tonav_hw::piper::encode_enable(7, true).unwrap();
        let rec = SentRecord {
            stamp: Timestamp::from_nanos(1_500_000_000),
            command: SentCommand::Can(f),
        };
        let line = format_record(&rec, Timestamp::ZERO, Some(MitCodec::V188));
        assert!(
            line.contains("471 [8]") && line.contains("enable motor 1-6"),
            "{line}"
        );
        let later = SentRecord {
            stamp: Timestamp::from_nanos(2_000_000_000),
            ..rec.clone()
        };
        let s = summarize(&[rec.clone(), later, rec], Timestamp::ZERO);
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].key.as_str(), s[0].count), ("can 471", 3));
        assert_eq!((s[0].first_s, s[0].last_s), (1.5, 2.0));
        assert!((s[0].rate_hz - 4.0).abs() < 1e-12, "{s:?}");
        assert!(summarize(&[], Timestamp::ZERO).is_empty());
    }
}
