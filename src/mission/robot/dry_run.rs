//! `tonav robot --dry-run` (feature `sim`): the whole mission with the real drivers'
//! encoding in the loop and nothing sent to hardware.
//!
//! - The arm is a [`PiperArm`] over a [`VirtualPiper`] bus whose far end is the
//!   simulated arm: the firmware identification (0x4AF), the drivers' enable status,
//!   the joint feedback and every MIT frame go through the Piper protocol and its
//!   quantisation. The same [`check_arm`] as on hardware runs first, so a virtual arm
//!   that is not enabled, or does not answer the firmware query, is refused.
//! - The base (feature `go2`, [`BaseEncoding::Go2`]) is a `Go2Session` over a
//!   virtual transport whose far end is the simulated base: twists become the sport
//!   requests the driver publishes (`Move` 1008 with its JSON parameter, `StopMove`
//!   1003), and odometry comes back as `SportModeState` samples. Without `go2`
//!   ([`BaseEncoding::Twist`]) twists go to the simulated base as they are.
//! - Camera, segmenter and ground truth come from the simulator scenario.
//!
//! Every command the host sends is recorded in a [`CommandLog`], stamped with the
//! simulated time.
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use tonav::sim::Scenario;
//! use tonav::mission::MissionConfig;
//! use tonav::mission::robot::{CommandLog, summarize};
//! use tonav::mission::robot::dry_run::{DryRunOptions, dry_run};
//!
//! let scenario = Scenario::from_file("tonav-sim/scenarios/drawer.toml")?;
//! let log = CommandLog::new();
//! let run = dry_run(&scenario, &MissionConfig::default(), &DryRunOptions::default(), &log,
//!                   &mut |_, line| println!("{line}"), &AtomicBool::new(false))?;
//! for c in summarize(&log.records(), run.start) {
//!     println!("{}: {} from {:.2} s to {:.2} s ({:.1} Hz)", c.key, c.count, c.first_s,
//!              c.last_s, c.rate_hz);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::sync::atomic::AtomicBool;

use tonav_core::Timestamp;
use tonav_hw::piper::{
    FirmwareVersion, PiperArm, PiperConfig, VirtualPiper, VirtualPiperConfig, VirtualPiperStats,
};
use tonav_hw::{Arm, Clock, MobileBase, Odometry};
use tonav_sim::{Scenario, Sim, SimArm, SimError};

use super::super::devices::Robot;
use super::super::pipeline::run_mission;
use super::super::report::{MissionReport, Stage};
use super::super::sim::{SimMonitor, SimPacer, SimRunOptions, demonstrator, scenario_task};
use super::super::{MissionConfig, MissionError};
#[cfg(feature = "go2")]
use super::check_base;
use super::{ArmReadiness, CommandLog, PreflightOptions, RecordingBus, SentCommand, check_arm};

/// The simulator's time as a [`Clock`] (the drivers' clock in a dry run).
#[derive(Clone, Debug)]
pub struct SimClock(pub Sim);

impl Clock for SimClock {
    fn now(&self) -> Timestamp {
        self.0.now()
    }
}

/// How base commands are encoded in a dry run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BaseEncoding {
    /// As the Go2 driver sends them (feature `go2`; the default with it).
    #[cfg_attr(feature = "go2", default)]
    Go2,
    /// Twists as they are (the default without `go2`).
    #[cfg_attr(not(feature = "go2"), default)]
    Twist,
}

/// Options of a dry run.
#[derive(Clone, Debug, PartialEq)]
pub struct DryRunOptions {
    /// The seed (`None`: the scenario's).
    pub seed: Option<u64>,
    /// The firmware the virtual arm reports; `None`: it does not answer the query.
    pub firmware: Option<FirmwareVersion>,
    /// Whether the arm's drivers were enabled before the run (by the operator, as
    /// `tonav robot` requires on hardware). Default `true`.
    pub arm_enabled: bool,
    /// How base commands are encoded.
    pub base: BaseEncoding,
    /// The start-up checks' timeouts.
    pub preflight: PreflightOptions,
    /// The Piper driver's settings.
    pub piper: PiperConfig,
}

impl Default for DryRunOptions {
    fn default() -> Self {
        Self {
            seed: None,
            firmware: Some(FirmwareVersion::new(1, 8, 8)),
            arm_enabled: true,
            base: BaseEncoding::default(),
            preflight: PreflightOptions::default(),
            piper: PiperConfig::default(),
        }
    }
}

/// A finished dry run.
#[derive(Debug)]
pub struct DryRun {
    /// The mission's report.
    pub report: MissionReport,
    /// What the arm's start-up check found.
    pub readiness: ArmReadiness,
    /// When the run started, on the devices' clock (records' stamps are on it too).
    pub start: Timestamp,
    /// What the virtual arm did with the frames.
    pub piper: VirtualPiperStats,
    /// The scenario as run (with its seed).
    pub scenario: Scenario,
}

type DryArm = PiperArm<RecordingBus<VirtualPiper<SimArm>, SimClock>, SimClock>;

/// The simulated base with every twist recorded.
#[derive(Debug)]
struct RecordingSimBase {
    base: tonav_sim::SimBase,
    clock: SimClock,
    log: CommandLog,
}

impl tonav_hw::ErrorType for RecordingSimBase {
    type Error = SimError;
}

impl MobileBase for RecordingSimBase {
    fn send_twist(&mut self, twist: &tonav_core::BaseTwist) -> Result<(), SimError> {
        self.base.send_twist(twist)?;
        self.log.push(self.clock.now(), SentCommand::Twist(*twist));
        Ok(())
    }

    fn read_odometry(&mut self) -> Result<Odometry, SimError> {
        self.base.read_odometry()
    }
}

/// Runs the mission of `scenario` through the Piper driver (and, with
/// [`BaseEncoding::Go2`], the Go2 driver) against the simulator, recording every command
/// in `log`.
///
/// # Errors
/// [`MissionError::Refused`] from the start-up check (a virtual arm not enabled or not
/// answering the firmware query: nothing but the query is sent then); as
/// [`run_mission`] otherwise.
pub fn dry_run(
    scenario: &Scenario,
    config: &MissionConfig,
    options: &DryRunOptions,
    log: &CommandLog,
    progress: &mut dyn FnMut(Stage, &str),
    interrupt: &AtomicBool,
) -> Result<DryRun, MissionError> {
    config.validate()?;
    if cfg!(not(feature = "go2")) && options.base == BaseEncoding::Go2 {
        return Err(go2_missing());
    }
    let mut scenario = scenario.clone();
    if let Some(seed) = options.seed {
        scenario.seed = seed;
    }
    let sim_err = |e: SimError| MissionError::device("simulator", &e);
    let sim = Sim::new(&scenario).map_err(sim_err)?;
    let clock = SimClock(sim.clone());
    let mut sim_arm = sim.arm();
    if options.arm_enabled {
        sim_arm.enable().map_err(sim_err)?;
    }
    let virtual_arm = VirtualPiper::new(
        sim_arm,
        VirtualPiperConfig {
            firmware: options.firmware,
            torque_scaling: options.piper.torque_scaling,
            ..VirtualPiperConfig::default()
        },
    );
    let bus = RecordingBus::new(virtual_arm, clock.clone(), log.clone());
    let mut arm: DryArm = PiperArm::new(bus, clock.clone(), options.piper)
        .map_err(|e| MissionError::device("arm", &e))?;
    let mut pacer = SimPacer::new(sim.clone());
    let start = clock.now();
    let readiness = check_arm(&mut arm, &mut pacer, &options.preflight, interrupt)?;
    progress(
        Stage::Plan,
        &format!(
            "arm: Piper driver over a virtual CAN bus to the simulated arm; firmware {} \
             identified ({:?} MIT frames), drivers enabled",
            readiness.firmware, readiness.codec
        ),
    );
    let parts = Parts {
        sim,
        scenario,
        config,
        arm,
        readiness,
        start,
        pacer,
        progress,
        interrupt,
    };
    match options.base {
        BaseEncoding::Twist => {
            let base = RecordingSimBase {
                base: parts.sim.base(),
                clock,
                log: log.clone(),
            };
            (parts.progress)(
                Stage::Plan,
                "base: simulated base, twists recorded as they are",
            );
            parts.run(base)
        }
        BaseEncoding::Go2 => go2_base(parts, clock, log, &options.preflight),
    }
}

struct Parts<'a> {
    sim: Sim,
    scenario: Scenario,
    config: &'a MissionConfig,
    arm: DryArm,
    readiness: ArmReadiness,
    start: Timestamp,
    pacer: SimPacer,
    progress: &'a mut dyn FnMut(Stage, &str),
    interrupt: &'a AtomicBool,
}

impl Parts<'_> {
    fn run<B: MobileBase>(mut self, base: B) -> Result<DryRun, MissionError> {
        let sim_err = |e: SimError| MissionError::device("simulator", &e);
        let sim = self.sim;
        let scenario = self.scenario;
        let mut robot = Robot::piper(
            self.arm,
            base,
            sim.camera().map_err(sim_err)?,
            sim.segmenter().map_err(sim_err)?,
            sim.base_from_camera().map_err(sim_err)?,
        );
        let mut monitor = SimMonitor::new(sim.clone(), false).map_err(sim_err)?;
        let mut source = demonstrator(&scenario, self.progress)?;
        let task = scenario_task(&scenario, &SimRunOptions::default());
        let report = run_mission(
            self.config,
            &mut robot,
            &mut self.pacer,
            &task,
            &mut source,
            &mut monitor,
            self.progress,
            self.interrupt,
        )?;
        let (bus, _) = robot.arm.release();
        Ok(DryRun {
            report,
            readiness: self.readiness,
            start: self.start,
            piper: bus.inner().stats(),
            scenario,
        })
    }
}

fn go2_missing() -> MissionError {
    MissionError::Refused(
        "the Go2 encoding of base commands needs the `go2` feature (cargo run --example \
         tonav --features go2 -- robot --dry-run --base go2 ...); nothing was sent"
            .into(),
    )
}

#[cfg(not(feature = "go2"))]
fn go2_base(
    _parts: Parts<'_>,
    _clock: SimClock,
    _log: &CommandLog,
    _preflight: &PreflightOptions,
) -> Result<DryRun, MissionError> {
    Err(go2_missing())
}

#[cfg(feature = "go2")]
fn go2_base(
    mut parts: Parts<'_>,
    clock: SimClock,
    log: &CommandLog,
    preflight: &PreflightOptions,
) -> Result<DryRun, MissionError> {
    use tonav_hw::go2::{Go2Config, Go2Session};
    let transport = go2::VirtualGo2 {
        base: parts.sim.base(),
        clock: clock.clone(),
        log: log.clone(),
    };
    let session = Go2Session::new(transport, clock, Go2Config::default())
        .map_err(|e| MissionError::device("base", &e))?;
    let mut base = go2::PumpedGo2(session);
    check_base(&mut base, &mut parts.pacer, preflight, parts.interrupt)?;
    (parts.progress)(
        Stage::Plan,
        "base: Go2 driver (sport requests as published on rt/api/sport/request) to the \
         simulated base; odometry from SportModeState",
    );
    parts.run(base)
}

#[cfg(feature = "go2")]
mod go2 {
    use tonav_core::BaseTwist;
    use tonav_core::nalgebra::{UnitQuaternion, Vector3};
    use tonav_hw::go2::cdr::{CdrMessage, Encoding};
    use tonav_hw::go2::msg::ImuState;
    use tonav_hw::go2::sport::{api_id, parse_move_parameter};
    use tonav_hw::go2::{Go2Error, Go2Session, Request, SportModeState, SportTransport};
    use tonav_hw::{Clock, ErrorType, MobileBase, Odometry};
    use tonav_sim::SimBase;

    use super::super::{CommandLog, SentCommand};
    use super::SimClock;

    /// The robot's side of the sport topics over the simulated base.
    #[derive(Debug)]
    pub(super) struct VirtualGo2 {
        pub(super) base: SimBase,
        pub(super) clock: SimClock,
        pub(super) log: CommandLog,
    }

    fn sim_failed(operation: &'static str, e: &impl core::fmt::Debug) -> Go2Error {
        Go2Error::Dds {
            operation,
            detail: format!("simulated base: {e:?}"),
        }
    }

    impl SportTransport for VirtualGo2 {
        fn send_request(&mut self, request: &Request) -> Result<(), Go2Error> {
            let payload = request.to_payload(Encoding::XCDR1_LE)?;
            let id = request.header.identity.api_id;
            self.log.push(
                self.clock.now(),
                SentCommand::Sport {
                    api_id: id,
                    parameter: request.parameter.clone(),
                    payload_bytes: payload.len(),
                },
            );
            let twist = match id {
                api_id::MOVE => parse_move_parameter(&request.parameter)
                    .ok_or_else(|| sim_failed("decode Move", &request.parameter))?,
                api_id::STOP_MOVE | api_id::DAMP | api_id::STAND_DOWN => BaseTwist::ZERO,
                _ => return Ok(()),
            };
            self.base
                .send_twist(&twist)
                .map_err(|e| sim_failed("write", &e))
        }

        fn poll_state(&mut self) -> Result<Option<SportModeState>, Go2Error> {
            let o = self
                .base
                .read_odometry()
                .map_err(|e| sim_failed("read", &e))?;
            let p = o.world_from_base.translation.vector;
            let q = o.world_from_base.rotation;
            let (roll, pitch, yaw) = q.euler_angles();
            let v_world = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
                * Vector3::new(o.twist.vx_m_s, o.twist.vy_m_s, 0.0);
            let s = SportModeState {
                imu_state: ImuState {
                    quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                    rpy: [roll as f32, pitch as f32, yaw as f32],
                    ..ImuState::default()
                },
                position: [p.x as f32, p.y as f32, p.z as f32],
                velocity: [v_world.x as f32, v_world.y as f32, 0.0],
                yaw_speed: o.twist.yaw_rate_rad_s as f32,
                // Unitree's "locomotion" mode.
                mode: 3,
                ..SportModeState::default()
            };
            Ok(Some(s))
        }
    }

    /// The session pumped whenever odometry is read (once per control tick), so
    /// `Move` re-sending and the watchdog run as with the driver's own thread.
    #[derive(Debug)]
    pub(super) struct PumpedGo2(pub(super) Go2Session<VirtualGo2, SimClock>);

    impl ErrorType for PumpedGo2 {
        type Error = Go2Error;
    }

    impl MobileBase for PumpedGo2 {
        fn send_twist(&mut self, twist: &BaseTwist) -> Result<(), Go2Error> {
            self.0.send_twist(twist)
        }

        fn read_odometry(&mut self) -> Result<Odometry, Go2Error> {
            self.0.pump()?;
            self.0.read_odometry()
        }

        fn stop(&mut self) -> Result<(), Go2Error> {
            self.0.stop()
        }
    }
}
