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
//!   share only a bounded queue of control samples that control never waits on; the
//!   recorder writes one frame per recording period of the samples' clock from it, so a
//!   recorder thread that runs late catches up instead of leaving gaps in the
//!   dataset's timeline.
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
use tonav_core::{JointLimits, JointVector, PIPER_ARM_JOINTS, TimeDelta, Timestamp};
use tonav_dataset::{DatasetWriter, ENVIRONMENT_STATE, Frame, RgbFrame};
use tonav_hw::{
    Arm, Error as _, ErrorKind, FixedRateLoop, Gripper, GripperCommand, LoopConfig, LoopReport,
    MonotonicClock, RgbdCamera, Tick,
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
    /// Frames the recorder wrote late (catching up on queued samples): their image was
    /// captured at least one recording period after their sample.
    pub late_image_frames: u64,
    /// Control samples the recorder never saw because its queue was full
    /// ([`RECORD_QUEUE_SAMPLES`]); frames due in that time hold the next sample it saw.
    pub samples_not_queued: u64,
}

/// Control samples queued for the recorder (about 1.2 s at 220 Hz): the longest the
/// recorder may stall without losing a sample.
pub const RECORD_QUEUE_SAMPLES: usize = 256;

/// Runs teleoperation at `config.control_rate_hz` on a [`FixedRateLoop`] thread for at
/// most `max_cycles` cycles (or until the world ends it), and, with a `recording`, a
/// second loop at `config.record_rate_hz` that drains the control samples from a
/// bounded queue ([`RECORD_QUEUE_SAMPLES`]; control never waits on it) and appends a
/// frame for every recording period of the samples' clock: frame `k` (timestamp
/// `k / fps`) holds the first sample at or after `k / fps` from the first sample, and
/// the camera's newest image. A recorder that runs late writes the frames it owes from
/// the queued samples with the image it captures then, and counts them in
/// [`SessionResult::late_image_frames`]; the timeline has no gaps.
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
    let (tx, rx) = std::sync::mpsc::sync_channel::<TeleopSample>(RECORD_QUEUE_SAMPLES);
    let not_queued = Arc::new(core::sync::atomic::AtomicU64::new(0));
    let not_queued_c = Arc::clone(&not_queued);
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
                // Never blocks; without a recorder the queue is disconnected.
                if let Err(std::sync::mpsc::TrySendError::Full(_)) = tx.try_send(s) {
                    not_queued_c.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
                }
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
        None => {
            drop(rx);
            None
        }
    };
    let control_loop = control.wait()?;
    let interrupted = matches!(
        log.lock().unwrap_or_else(PoisonError::into_inner).1,
        Some(TeleopError::Interrupted)
    );
    let (recording, record_loop, late_image_frames) = match recorder {
        Some(h) => {
            // The recorder's own flag, not the loop's: its next step sees it, writes
            // the frames the queued samples still owe, hands its result over and ends
            // the loop. Stopping the loop itself (`join`) could end it before that step
            // ran.
            h.stop.store(true, core::sync::atomic::Ordering::Release);
            let report = h.handle.wait()?;
            let RecorderResult {
                mut recording,
                frames,
                late_image_frames,
                error,
            } = h
                .result
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
                .ok_or_else(|| TeleopError::Sim("recorder ended without a result".into()))?;
            if frames > 0 && !interrupted {
                recording.writer.finish_episode()?;
            } else {
                recording.writer.discard_episode();
            }
            if let Some(e) = error {
                return Err(e);
            }
            (Some((recording, frames)), report, late_image_frames)
        }
        None => (None, LoopReport::default(), 0),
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
        late_image_frames,
        samples_not_queued: not_queued.load(core::sync::atomic::Ordering::Relaxed),
    })
}

/// What the recorder thread hands back when it ends.
struct RecorderResult<C> {
    recording: Recording<C>,
    frames: u64,
    late_image_frames: u64,
    error: Option<TeleopError>,
}

struct RecorderHandle<C> {
    handle: tonav_hw::LoopHandle,
    stop: Arc<core::sync::atomic::AtomicBool>,
    result: Arc<Mutex<Option<RecorderResult<C>>>>,
}

/// The recording grid of one episode: which queued samples fill which frames.
struct FrameGrid {
    period_ns: f64,
    start: Option<Timestamp>,
    next_frame: u64,
}

impl FrameGrid {
    fn new(fps: u32) -> Self {
        Self {
            period_ns: 1e9 / f64::from(fps),
            start: None,
            next_frame: 0,
        }
    }

    /// How many frames `s` fills: one for each grid point at or before its stamp that
    /// no earlier sample filled (0 while the next grid point is still ahead of it).
    fn frames_due(&mut self, s: &TeleopSample) -> u64 {
        let t0 = *self.start.get_or_insert(s.stamp);
        let elapsed_ns = s.stamp.checked_since(t0).map_or(0, |d| d.as_nanos()) as f64;
        let reached = (elapsed_ns / self.period_ns).floor() as u64 + 1;
        let due = reached.saturating_sub(self.next_frame);
        self.next_frame = self.next_frame.max(reached);
        due
    }
}

fn spawn_recorder<C: RgbdCamera + Send + 'static>(
    config: &TeleopConfig,
    mut rec: Recording<C>,
    rx: std::sync::mpsc::Receiver<TeleopSample>,
) -> Result<RecorderHandle<C>, TeleopError> {
    rec.writer.start_episode(&rec.task)?;
    let fps = config.record_rate_hz;
    let stop = Arc::new(core::sync::atomic::AtomicBool::new(false));
    let stop_c = Arc::clone(&stop);
    let result: Arc<Mutex<Option<RecorderResult<C>>>> = Arc::new(Mutex::new(None));
    let result_c = Arc::clone(&result);
    let mut state = Some(rec);
    let mut grid = FrameGrid::new(fps);
    let mut frames: u64 = 0;
    let mut late_image_frames: u64 = 0;
    let mut error: Option<TeleopError> = None;
    let mut owed: Vec<TeleopSample> = Vec::new();
    let period = TimeDelta::from_nanos((1e9 / f64::from(fps)).round() as i64);
    let cfg = LoopConfig::at_rate("teleop-record", f64::from(fps))?;
    let handle = FixedRateLoop::spawn(cfg, MonotonicClock::new(), move |_tick| {
        // Read the flag first: every sample queued before it was set is drained below.
        let done = stop_c.load(core::sync::atomic::Ordering::Acquire);
        owed.clear();
        let mut newest = None;
        while let Ok(s) = rx.try_recv() {
            for _ in 0..grid.frames_due(&s) {
                owed.push(s);
            }
            newest = Some(s.stamp);
        }
        if error.is_none()
            && let Some(rec) = state.as_mut()
            && !owed.is_empty()
        {
            match capture(rec) {
                Ok((image, environment_state)) => {
                    for s in &owed {
                        let f = frame(s, frames, fps, image.clone(), environment_state.clone());
                        if let Err(e) = rec.writer.add_frame(f) {
                            error = Some(e.into());
                            break;
                        }
                        frames += 1;
                        // The newest sample stands for the capture's time.
                        let age = newest.and_then(|n| n.checked_since(s.stamp));
                        late_image_frames += u64::from(age.is_some_and(|a| a >= period));
                    }
                }
                Err(e) => error = Some(e),
            }
        }
        if done || error.is_some() {
            if let Some(recording) = state.take() {
                *result_c.lock().unwrap_or_else(PoisonError::into_inner) = Some(RecorderResult {
                    recording,
                    frames,
                    late_image_frames,
                    error: error.take(),
                });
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

/// The camera's newest image and, where the dataset has one, its thumbnail.
fn capture<C: RgbdCamera>(
    rec: &mut Recording<C>,
) -> Result<(Option<RgbFrame>, Option<Vec<f32>>), TeleopError> {
    let Some(cam) = rec.camera.as_mut() else {
        return Ok((None, None));
    };
    let frame = cam.capture().map_err(|e| TeleopError::Camera(e.kind()))?;
    let (w, h) = frame.intrinsics.size();
    let image = RgbFrame::new(w, h, frame.color.data().to_vec())?;
    if !rec.writer.info().features.contains_key(ENVIRONMENT_STATE) {
        return Ok((Some(image), None));
    }
    let mut t = [0.0; THUMBNAIL_LEN];
    rgbd_thumbnail(&frame.color, &frame.depth, &mut t).map_err(|e| TeleopError::InvalidConfig {
        what: "--thumbnail",
        why: e.to_string(),
    })?;
    Ok((Some(image), Some(t.to_vec())))
}

/// Frame `frame_index` of the episode (timestamp `frame_index / fps`) from sample `s`.
fn frame(
    s: &TeleopSample,
    frame_index: u64,
    fps: u32,
    image: Option<RgbFrame>,
    environment_state: Option<Vec<f32>>,
) -> Frame {
    let pack = |q: &JointVector<JOINTS>, g: f64| -> Vec<f32> {
        q.iter().map(|x| *x as f32).chain([g as f32]).collect()
    };
    let mut f = Frame::new(
        frame_index as f64 / f64::from(fps),
        pack(&s.follower_q_rad, s.follower_gripper_m),
        pack(&s.master_q_rad, s.master_gripper_m),
        pack(&s.master_qd_rad_s, s.master_gripper_m_s),
    );
    f.image = image;
    f.environment_state = environment_state;
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_at(ns: i64) -> TeleopSample {
        TeleopSample {
            stamp: Timestamp::from_nanos(1_000_000_000 + ns as u64),
            master_q_rad: JointVector::zeros(),
            master_qd_rad_s: JointVector::zeros(),
            follower_q_rad: JointVector::zeros(),
            master_gripper_m: 0.0,
            master_gripper_m_s: 0.0,
            follower_gripper_m: 0.0,
        }
    }

    proptest::proptest! {
        /// However the control samples arrive (any spacing), every grid point up to
        /// the newest sample gets exactly one frame, from the first sample at or after
        /// it: the recorded timeline has no gaps and no repeats.
        #[test]
        fn every_grid_point_gets_one_frame_from_the_first_sample_after_it(
            gaps_us in proptest::collection::vec(1u32..120_000, 1..400),
        ) {
            let period_ns = 1e9 / 30.0;
            let mut grid = FrameGrid::new(30);
            let mut t_ns = 0i64;
            let mut filled = 0u64;
            let mut previous: Option<i64> = None;
            for gap in std::iter::once(0).chain(gaps_us.iter().map(|g| i64::from(*g) * 1000)) {
                t_ns += gap;
                let due = grid.frames_due(&sample_at(t_ns));
                for k in filled..filled + due {
                    let grid_ns = k as f64 * period_ns;
                    // This sample is at or after grid point k, the previous one before it.
                    proptest::prop_assert!(t_ns as f64 >= grid_ns.floor());
                    if let Some(p) = previous {
                        proptest::prop_assert!((p as f64) < grid_ns.ceil());
                    }
                }
                filled += due;
                previous = Some(t_ns);
                proptest::prop_assert_eq!(filled, (t_ns as f64 / period_ns).floor() as u64 + 1);
            }
        }
    }
}
