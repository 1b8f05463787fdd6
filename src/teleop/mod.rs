//! Position-velocity-coupled master-follower teleoperation and demonstration recording
//! (the paper's AVTF).
//!
//! - [`TeleopController`] is the pure per-tick algorithm: read the master, estimate its
//!   velocity ([`tonav_control::VelocityReference`], backward difference over the
//!   measured interval, clipped), and send the follower the impedance law
//!   `tau = kp (q_m - q_f) + kd (qd_m_ref - qd_f)` through its MIT command
//!   ([`tonav_control::ImpedanceController`]; kp = 8, kd = 0.1, or kd = 0 for the
//!   position-only baseline).
//! - [`run_session`] runs it at 220 Hz on a [`tonav_hw::FixedRateLoop`] thread and, on
//!   a second 30 Hz loop thread, records frames (camera image, follower reached
//!   positions, master command and velocity) into a LeRobot dataset. The two loops
//!   share only a [`tonav_hw::latest`] channel: the recorder never blocks control.
//! - [`TeleopStats`] summarises a session: tracking lag (cross-correlation peak), RMS
//!   tracking error per joint, loop timing.
//! - [`sim`] drives a simulated master with a scripted operator (feature `sim`).

mod stats;

#[cfg(feature = "sim")]
pub mod sim;

pub use stats::{TeleopStats, cross_correlation_lag_s};

use std::ops::ControlFlow;
use std::sync::{Arc, Mutex, PoisonError};

use tonav_control::{
    ImpedanceController, ImpedanceGains, ImpedanceReference, MitRanges, VelocityReference,
    VelocityReferenceConfig,
};
use tonav_core::{JointLimits, JointVector, PIPER_ARM_JOINTS, Timestamp};
use tonav_dataset::{DatasetWriter, ENVIRONMENT_STATE, Frame, RgbFrame};
use tonav_hw::{
    Arm, Error as _, ErrorKind, FixedRateLoop, Gripper, GripperCommand, LatestReader, LoopConfig,
    LoopReport, MonotonicClock, RgbdCamera, Tick, latest,
};
use tonav_policy::thumbnail::{THUMBNAIL_LEN, rgbd_thumbnail};

/// Joints of the arms teleoperated here (the Piper's six).
pub const JOINTS: usize = PIPER_ARM_JOINTS;

/// Errors of teleoperation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TeleopError {
    /// A configuration value is invalid.
    #[error("invalid teleoperation setting {what}: {why}")]
    InvalidConfig {
        /// The setting.
        what: &'static str,
        /// Why.
        why: String,
    },
    /// The master arm failed.
    #[error("master arm: {0}")]
    Master(ErrorKind),
    /// The follower arm failed.
    #[error("follower arm: {0}")]
    Follower(ErrorKind),
    /// The camera failed.
    #[error("camera: {0}")]
    Camera(ErrorKind),
    /// The velocity estimate or the impedance law rejected a value.
    #[error("control: {0}")]
    Control(#[from] tonav_control::ControlError),
    /// The loop runner failed.
    #[error("loop: {0}")]
    Loop(#[from] tonav_hw::LoopError),
    /// Recording failed.
    #[error("recording: {0}")]
    Dataset(#[from] tonav_dataset::DatasetError),
    /// A simulator error outside the arm traits (building or stepping a world).
    #[error("simulator: {0}")]
    Sim(String),
    /// The scripted expert found no trajectory (a waypoint out of reach from the base
    /// pose).
    #[cfg(feature = "sim")]
    #[error("expert: {0}")]
    Expert(#[from] tonav_sim::expert::ExpertError),
    /// An arm failed its start-up check (firmware not identified, incomplete feedback, a
    /// fault, drivers not enabled): nothing was commanded.
    #[error("arm check: {0}")]
    Preflight(String),
    /// The session was interrupted (Ctrl-C); a recording's partial episode is discarded,
    /// the episodes finished before it stay in the dataset.
    #[error("interrupted")]
    Interrupted,
}

/// Settings of a teleoperation session.
#[derive(Clone, Debug, PartialEq)]
pub struct TeleopConfig {
    /// Control rate, Hz. Default 220 (the paper).
    pub control_rate_hz: f64,
    /// Recording rate, Hz. Default 30 (the paper).
    pub record_rate_hz: u32,
    /// Follower impedance gains. Default kp = 8 N·m/rad, kd = 0.1 N·m·s/rad, coupled.
    pub gains: ImpedanceGains<JOINTS>,
    /// Follower joint limits. Default the Piper's.
    pub limits: JointLimits<JOINTS>,
    /// The master velocity estimate: clip per joint (default the Piper's velocity
    /// limits, 3 rad/s), gap handling, no filter.
    pub velocity: VelocityReferenceConfig<JOINTS>,
    /// Gripper effort sent with the master's opening, N·m. Default 1.
    pub gripper_effort_nm: f64,
}

impl TeleopConfig {
    /// The paper's position-velocity-coupled teleoperation.
    #[must_use]
    pub fn coupled() -> Self {
        let limits = JointLimits::piper();
        Self {
            control_rate_hz: 220.0,
            record_rate_hz: 30,
            gains: ImpedanceGains::paper(),
            velocity: VelocityReferenceConfig::new(*limits.velocity_max_rad_s()),
            limits,
            gripper_effort_nm: 1.0,
        }
    }

    /// The position-only baseline (kd = 0, the master velocity is not sent).
    #[must_use]
    pub fn position_only() -> Self {
        Self {
            gains: ImpedanceGains::paper_position_only(),
            ..Self::coupled()
        }
    }

    fn validate(&self) -> Result<(), TeleopError> {
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return Err(TeleopError::InvalidConfig {
                what: "control_rate_hz",
                why: format!("{} is not positive", self.control_rate_hz),
            });
        }
        if self.record_rate_hz == 0 || f64::from(self.record_rate_hz) > self.control_rate_hz {
            return Err(TeleopError::InvalidConfig {
                what: "record_rate_hz",
                why: format!(
                    "{} must be positive and at most the control rate",
                    self.record_rate_hz
                ),
            });
        }
        if !(self.gripper_effort_nm.is_finite() && self.gripper_effort_nm >= 0.0) {
            return Err(TeleopError::InvalidConfig {
                what: "gripper_effort_nm",
                why: format!("{}", self.gripper_effort_nm),
            });
        }
        Ok(())
    }
}

impl Default for TeleopConfig {
    fn default() -> Self {
        Self::coupled()
    }
}

/// What one control tick saw and commanded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeleopSample {
    /// When the master was measured.
    pub stamp: Timestamp,
    /// Master joint positions (the command), rad.
    pub master_q_rad: JointVector<JOINTS>,
    /// Master velocity reference (clipped backward difference), rad/s.
    pub master_qd_rad_s: JointVector<JOINTS>,
    /// Follower reached joint positions, rad.
    pub follower_q_rad: JointVector<JOINTS>,
    /// Master gripper opening (the command), m.
    pub master_gripper_m: f64,
    /// Master gripper opening rate, m/s (backward difference).
    pub master_gripper_m_s: f64,
    /// Follower gripper opening, m.
    pub follower_gripper_m: f64,
}

/// The per-tick teleoperation algorithm, on any master and follower [`Arm`]s.
#[derive(Debug, Clone)]
pub struct TeleopController {
    velocity: VelocityReference<JOINTS>,
    impedance: ImpedanceController<JOINTS>,
    gripper_effort_nm: f64,
    last_gripper: Option<(Timestamp, f64)>,
}

impl TeleopController {
    /// A controller from `config`.
    ///
    /// # Errors
    /// [`TeleopError::InvalidConfig`] / [`TeleopError::Control`] for invalid settings.
    pub fn new(config: &TeleopConfig) -> Result<Self, TeleopError> {
        config.validate()?;
        Ok(Self {
            velocity: VelocityReference::new(config.velocity)?,
            impedance: ImpedanceController::new(config.gains, config.limits, MitRanges::PIPER)?,
            gripper_effort_nm: config.gripper_effort_nm,
            last_gripper: None,
        })
    }

    /// One tick: reads the master, sends the follower its impedance command and gripper
    /// opening, reads the follower.
    ///
    /// # Errors
    /// The arms' errors (by kind), and [`TeleopError::Control`] for a master reading the
    /// estimator rejects (non-finite, time not advancing).
    pub fn step<M: Arm<JOINTS> + Gripper, F: Arm<JOINTS> + Gripper>(
        &mut self,
        master: &mut M,
        follower: &mut F,
    ) -> Result<TeleopSample, TeleopError> {
        let m = master
            .read_state()
            .map_err(|e| TeleopError::Master(e.kind()))?;
        let gm = master
            .read_gripper()
            .map_err(|e| TeleopError::Master(e.kind()))?;
        let v = self.velocity.update(m.stamp, &m.position_rad)?;
        let gripper_rate = match self.last_gripper {
            Some((t, g)) => m
                .stamp
                .checked_since(t)
                .map(|d| d.as_secs_f64())
                .filter(|d| *d > 0.0)
                .map_or(0.0, |d| (gm.opening_m - g) / d),
            None => 0.0,
        };
        self.last_gripper = Some((m.stamp, gm.opening_m));
        let reference = ImpedanceReference {
            q_ref_rad: m.position_rad,
            qd_ref_rad_s: v.qd_rad_s,
            tau_ff_nm: JointVector::zeros(),
        };
        let out = self.impedance.mit_commands(&reference)?;
        follower
            .send_mit(&out.commands)
            .map_err(|e| TeleopError::Follower(e.kind()))?;
        follower
            .send_gripper(&GripperCommand {
                opening_m: gm.opening_m,
                effort_nm: self.gripper_effort_nm,
            })
            .map_err(|e| TeleopError::Follower(e.kind()))?;
        let f = follower
            .read_state()
            .map_err(|e| TeleopError::Follower(e.kind()))?;
        let gf = follower
            .read_gripper()
            .map_err(|e| TeleopError::Follower(e.kind()))?;
        Ok(TeleopSample {
            stamp: m.stamp,
            master_q_rad: m.position_rad,
            master_qd_rad_s: v.qd_rad_s,
            follower_q_rad: f.position_rad,
            master_gripper_m: gm.opening_m,
            master_gripper_m_s: gripper_rate,
            follower_gripper_m: gf.opening_m,
        })
    }
}

/// What the control loop does around each tick besides teleoperating: advance a
/// simulated world, move a scripted operator. Real hardware needs nothing
/// ([`NoWorld`]).
pub trait World: Send + 'static {
    /// Called at the start of control cycle `tick`, before the arms are read; returning
    /// `false` ends the session (e.g. the operator's script is over).
    ///
    /// # Errors
    /// Whatever the world reports; the session stops with it.
    fn before_tick(&mut self, tick: &Tick) -> Result<bool, TeleopError>;
}

/// No world to advance: real arms.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoWorld;

impl World for NoWorld {
    fn before_tick(&mut self, _tick: &Tick) -> Result<bool, TeleopError> {
        Ok(true)
    }
}

/// A world for real arms that ends the session once `0` is set (Ctrl-C):
/// [`TeleopError::Interrupted`].
#[derive(Clone, Debug)]
pub struct UntilInterrupted(pub Arc<core::sync::atomic::AtomicBool>);

impl World for UntilInterrupted {
    fn before_tick(&mut self, _tick: &Tick) -> Result<bool, TeleopError> {
        if self.0.load(core::sync::atomic::Ordering::Relaxed) {
            Err(TeleopError::Interrupted)
        } else {
            Ok(true)
        }
    }
}

/// What to record in a session.
#[derive(Debug)]
pub struct Recording<C> {
    /// The dataset to append an episode to.
    pub writer: DatasetWriter,
    /// The episode's task (instruction).
    pub task: String,
    /// The camera, if any (captured on the recording thread).
    pub camera: Option<C>,
}

/// The result of [`run_session`].
#[derive(Debug)]
pub struct SessionResult<C> {
    /// Every control tick, in order.
    pub samples: Vec<TeleopSample>,
    /// The control loop's timing.
    pub control_loop: LoopReport,
    /// The recording loop's timing (default when not recording).
    pub record_loop: LoopReport,
    /// The recording, handed back (its episode finished) with the frames recorded.
    pub recording: Option<(Recording<C>, u64)>,
    /// The error that ended the session early, if any.
    pub error: Option<TeleopError>,
}

/// Runs teleoperation at `config.control_rate_hz` on a [`FixedRateLoop`] thread for at
/// most `max_cycles` cycles (or until the world ends it), and, with a `recording`, a
/// second loop at `config.record_rate_hz` that takes the newest control sample through a
/// [`latest`] channel and the camera's newest frame, and appends a frame at each
/// recording period of the samples' clock (timestamps `k / fps` from the first sample).
///
/// # Errors
/// Invalid settings and loop start-up failures; errors during the run end it and are
/// reported in [`SessionResult::error`] (the recorded episode is still finished).
pub fn run_session<M, F, W, C>(
    config: &TeleopConfig,
    mut master: M,
    mut follower: F,
    mut world: W,
    recording: Option<Recording<C>>,
    max_cycles: u64,
) -> Result<SessionResult<C>, TeleopError>
where
    M: Arm<JOINTS> + Gripper + Send + 'static,
    F: Arm<JOINTS> + Gripper + Send + 'static,
    W: World,
    C: RgbdCamera + Send + 'static,
{
    let mut controller = TeleopController::new(config)?;
    let clock = MonotonicClock::new();
    let (mut tx, rx) = latest::<TeleopSample>();
    let capacity = usize::try_from(max_cycles.min(1 << 22)).unwrap_or(0);
    // The log is behind a mutex that only the control thread takes until it has ended,
    // so locking it each tick never waits; a loop that stops on `max_cycles` keeps it.
    let log = Arc::new(Mutex::new((
        Vec::with_capacity(capacity),
        None::<TeleopError>,
    )));
    let log_c = Arc::clone(&log);
    let mut control_cfg = LoopConfig::at_rate("teleop-control", config.control_rate_hz)?;
    control_cfg.max_cycles = Some(max_cycles);
    let control = FixedRateLoop::spawn(control_cfg, clock, move |tick| {
        let result = world.before_tick(tick).and_then(|go| {
            if go {
                controller.step(&mut master, &mut follower).map(Some)
            } else {
                Ok(None)
            }
        });
        let mut g = log_c.lock().unwrap_or_else(PoisonError::into_inner);
        match result {
            Ok(Some(s)) => {
                g.0.push(s);
                drop(g);
                tx.publish(s);
                ControlFlow::Continue(())
            }
            Ok(None) => ControlFlow::Break(()),
            Err(e) => {
                g.1 = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    let recorder = match recording {
        Some(rec) => Some(spawn_recorder(config, rec, rx)?),
        None => None,
    };
    let control_loop = control.wait()?;
    let interrupted = matches!(
        log.lock().unwrap_or_else(PoisonError::into_inner).1,
        Some(TeleopError::Interrupted)
    );
    let (recording, record_loop) = match recorder {
        Some(h) => {
            // The recorder's own flag, not the loop's: its next step sees it, records
            // the newest sample, hands its result over and ends the loop. Stopping the
            // loop itself (`join`) could end it before that step ran.
            h.stop.store(true, core::sync::atomic::Ordering::Release);
            let report = h.handle.wait()?;
            let (mut rec, frames, err) = h
                .result
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
                .ok_or_else(|| TeleopError::Sim("recorder ended without a result".into()))?;
            if frames > 0 && !interrupted {
                rec.writer.finish_episode()?;
            } else {
                rec.writer.discard_episode();
            }
            if let Some(e) = err {
                return Err(e);
            }
            (Some((rec, frames)), report)
        }
        None => (None, LoopReport::default()),
    };
    let (samples, error) = {
        let mut g = log.lock().unwrap_or_else(PoisonError::into_inner);
        (core::mem::take(&mut g.0), g.1.take())
    };
    Ok(SessionResult {
        samples,
        control_loop,
        record_loop,
        recording,
        error,
    })
}

type RecorderResult<C> = Option<(Recording<C>, u64, Option<TeleopError>)>;

struct RecorderHandle<C> {
    handle: tonav_hw::LoopHandle,
    stop: Arc<core::sync::atomic::AtomicBool>,
    result: Arc<Mutex<RecorderResult<C>>>,
}

fn spawn_recorder<C: RgbdCamera + Send + 'static>(
    config: &TeleopConfig,
    mut rec: Recording<C>,
    mut rx: LatestReader<TeleopSample>,
) -> Result<RecorderHandle<C>, TeleopError> {
    rec.writer.start_episode(&rec.task)?;
    let fps = config.record_rate_hz;
    let period_ns = 1e9 / f64::from(fps);
    let stop = Arc::new(core::sync::atomic::AtomicBool::new(false));
    let stop_c = Arc::clone(&stop);
    let result: Arc<Mutex<RecorderResult<C>>> = Arc::new(Mutex::new(None));
    let result_c = Arc::clone(&result);
    let mut state = Some(rec);
    let mut start: Option<Timestamp> = None;
    let mut next_frame: u64 = 0;
    let mut frames: u64 = 0;
    let mut error: Option<TeleopError> = None;
    let cfg = LoopConfig::at_rate("teleop-record", f64::from(fps))?;
    let handle = FixedRateLoop::spawn(cfg, MonotonicClock::new(), move |_tick| {
        let done = stop_c.load(core::sync::atomic::Ordering::Acquire);
        if error.is_none()
            && let Some(rec) = state.as_mut()
            && let Some((_, s)) = rx.latest()
        {
            let t0 = *start.get_or_insert(s.stamp);
            let elapsed_ns = s.stamp.checked_since(t0).map_or(0, |d| d.as_nanos());
            let due_ns = (next_frame as f64 * period_ns).round() as i64;
            if elapsed_ns >= due_ns {
                match record_frame(rec, &s, next_frame, fps) {
                    Ok(()) => {
                        frames += 1;
                        // The first grid point at or after this sample.
                        next_frame = (elapsed_ns as f64 / period_ns).floor() as u64 + 1;
                    }
                    Err(e) => error = Some(e),
                }
            }
        }
        if done || error.is_some() {
            if let Some(rec) = state.take() {
                *result_c.lock().unwrap_or_else(PoisonError::into_inner) =
                    Some((rec, frames, error.take()));
            }
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    })?;
    Ok(RecorderHandle {
        handle,
        stop,
        result,
    })
}

fn record_frame<C: RgbdCamera>(
    rec: &mut Recording<C>,
    s: &TeleopSample,
    frame_index: u64,
    fps: u32,
) -> Result<(), TeleopError> {
    let pack = |q: &JointVector<JOINTS>, g: f64| -> Vec<f32> {
        q.iter().map(|x| *x as f32).chain([g as f32]).collect()
    };
    let thumbnail = rec.writer.info().features.contains_key(ENVIRONMENT_STATE);
    let (image, environment_state) = match rec.camera.as_mut() {
        Some(cam) => {
            let frame = cam.capture().map_err(|e| TeleopError::Camera(e.kind()))?;
            let (w, h) = frame.intrinsics.size();
            let image = RgbFrame::new(w, h, frame.color.data().to_vec())?;
            let env = if thumbnail {
                let mut t = [0.0; THUMBNAIL_LEN];
                rgbd_thumbnail(&frame.color, &frame.depth, &mut t).map_err(|e| {
                    TeleopError::InvalidConfig {
                        what: "--thumbnail",
                        why: e.to_string(),
                    }
                })?;
                Some(t.to_vec())
            } else {
                None
            };
            (Some(image), env)
        }
        None => (None, None),
    };
    let mut f = Frame::new(
        frame_index as f64 / f64::from(fps),
        pack(&s.follower_q_rad, s.follower_gripper_m),
        pack(&s.master_q_rad, s.master_gripper_m),
        pack(&s.master_qd_rad_s, s.master_gripper_m_s),
    );
    f.image = image;
    f.environment_state = environment_state;
    rec.writer.add_frame(f)?;
    Ok(())
}
