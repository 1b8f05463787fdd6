//! What the mission runs on: the robot's devices (time passes through a
//! [`tonav_hw::Pacer`]), an optional monitor that sees the ground truth, and the source of manipulation chunks.

use tonav_core::{
    ActionVelocityChunk, BaseTwist, JointLimits, JointState, JointVector, MitRanges,
    PIPER_ARM_JOINTS, Pose3, Timestamp,
};
use tonav_hw::RgbdFrame;

use super::{ManipulationSourceKind, MissionError, Stage};

/// The chunk length the mission's executor runs (the paper's `H = 30`).
pub const CHUNK_LEN: usize = tonav_core::DEFAULT_CHUNK_LEN;

/// An action-velocity chunk of the Piper arm.
pub type ArmChunk = ActionVelocityChunk<PIPER_ARM_JOINTS, CHUNK_LEN>;

/// The robot's devices and the camera's fixed extrinsic.
#[derive(Debug)]
pub struct Robot<A, B, C, S> {
    /// The 6-joint arm ([`tonav_hw::Arm`]).
    pub arm: A,
    /// The mobile base ([`tonav_hw::MobileBase`]).
    pub base: B,
    /// The base camera ([`tonav_hw::RgbdCamera`]).
    pub camera: C,
    /// The late segmenter ([`tonav_hw::Segmenter`]).
    pub segmenter: S,
    /// `p_base = base_from_camera * p_camera`, m.
    pub base_from_camera: Pose3,
    /// The arm's joint limits: the chunk executor and the impedance law keep to them.
    pub arm_limits: JointLimits<PIPER_ARM_JOINTS>,
    /// What the arm's motor drivers accept: the impedance law clamps its commands to it.
    pub mit_ranges: MitRanges,
}

impl<A, B, C, S> Robot<A, B, C, S> {
    /// A robot with the AgileX Piper's joint limits and MIT ranges
    /// ([`JointLimits::piper`], [`MitRanges::PIPER`]); set the fields for another arm of
    /// six joints or another firmware's ranges.
    pub fn piper(arm: A, base: B, camera: C, segmenter: S, base_from_camera: Pose3) -> Self {
        Self {
            arm,
            base,
            camera,
            segmenter,
            base_from_camera,
            arm_limits: JointLimits::piper(),
            mit_ranges: MitRanges::PIPER,
        }
    }
}

/// One control tick as the mission saw it, for monitors (plots, logs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickRecord {
    /// Time since the mission started, s.
    pub t_s: f64,
    /// The stage.
    pub stage: Stage,
    /// Odometry pose `(x, y, yaw)`, m, m, rad.
    pub odometry_xy_yaw: (f64, f64, f64),
    /// The twist sent to the base.
    pub twist: BaseTwist,
    /// The approach controller's mode (`None` outside the approach).
    pub mode: Option<tonav_control::AamMode>,
    /// `e_u` of this tick (approach only).
    pub e_u: Option<f64>,
    /// `e_d`, m (approach only).
    pub e_d_m: Option<f64>,
    /// Filtered target position in the current camera frame, m.
    pub target_camera_m: Option<[f64; 3]>,
    /// An observation fused this tick: its capture time (s since the start) and its
    /// point in the capture-time camera frame, m.
    pub fused: Option<(f64, [f64; 3])>,
    /// Measured joint positions (manipulation only), rad.
    pub q_rad: Option<JointVector<PIPER_ARM_JOINTS>>,
    /// Reference joint positions (manipulation only), rad.
    pub q_ref_rad: Option<JointVector<PIPER_ARM_JOINTS>>,
}

/// Sees the mission from outside: ground truth for the report (where the environment
/// knows it: the simulator) and every tick for traces. Every method has a default that
/// knows nothing.
pub trait Monitor {
    /// Called once per control tick.
    fn tick(&mut self, _record: &TickRecord) {}
    /// Whether the task has succeeded, if known.
    fn task_success(&mut self) -> Option<bool> {
        None
    }
    /// The true base pose (`world_from_base`), if known.
    fn base_pose(&mut self) -> Option<Pose3> {
        None
    }
    /// The manipulation-ready base pose (`world_from_base`), if known.
    fn ready_pose(&mut self) -> Option<Pose3> {
        None
    }
    /// Base collisions so far, if known.
    fn base_collisions(&mut self) -> Option<u64> {
        None
    }
}

/// A monitor that knows nothing.
impl Monitor for () {}

/// Where the manipulation's action-velocity chunks come from.
pub trait ChunkSource {
    /// What it is, for the report.
    fn kind(&self) -> ManipulationSourceKind;

    /// How long the manipulation runs before the settle time, s.
    fn duration_s(&self) -> f64;

    /// The chunk for an observation taken now (`stamp`, `t_s` seconds into the
    /// manipulation) of the arm's `state` and the camera's `frame`, or `None` to send
    /// nothing this time.
    ///
    /// # Errors
    /// Whatever keeps the source from predicting (a policy's error).
    fn next_chunk(
        &mut self,
        stamp: Timestamp,
        t_s: f64,
        state: &JointState<PIPER_ARM_JOINTS>,
        frame: Option<&RgbdFrame<'_>>,
    ) -> Result<Option<ArmChunk>, MissionError>;

    /// Whether the source needs camera frames (the demonstrator does not).
    fn needs_frames(&self) -> bool {
        false
    }
}

/// A demonstrator trajectory `t_s -> (q, qd)` sampled into chunks of `H` samples at the
/// chunk step (1/30 s), stamped with the observation time: the same path through the
/// chunk executor and the impedance law that a policy's chunks take.
pub struct DemonstratorSource<F> {
    sample: F,
    duration_s: f64,
}

impl<F> core::fmt::Debug for DemonstratorSource<F> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DemonstratorSource")
            .field("duration_s", &self.duration_s)
            .finish_non_exhaustive()
    }
}

impl<F> DemonstratorSource<F>
where
    F: FnMut(f64) -> (JointVector<PIPER_ARM_JOINTS>, JointVector<PIPER_ARM_JOINTS>),
{
    /// A source from `sample(t_s) = (q_rad, qd_rad_s)`, running `duration_s` seconds.
    ///
    /// # Errors
    /// [`MissionError::Config`] for a duration that is not finite and >= 0.
    pub fn new(sample: F, duration_s: f64) -> Result<Self, MissionError> {
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(MissionError::config(
                "demonstration duration (s)",
                format!("must be finite and >= 0, got {duration_s}"),
            ));
        }
        Ok(Self { sample, duration_s })
    }
}

impl<F> ChunkSource for DemonstratorSource<F>
where
    F: FnMut(f64) -> (JointVector<PIPER_ARM_JOINTS>, JointVector<PIPER_ARM_JOINTS>),
{
    fn kind(&self) -> ManipulationSourceKind {
        ManipulationSourceKind::Demonstrator
    }

    fn duration_s(&self) -> f64 {
        self.duration_s
    }

    fn next_chunk(
        &mut self,
        stamp: Timestamp,
        t_s: f64,
        _state: &JointState<PIPER_ARM_JOINTS>,
        _frame: Option<&RgbdFrame<'_>>,
    ) -> Result<Option<ArmChunk>, MissionError> {
        let step = tonav_core::DEFAULT_CHUNK_STEP;
        let mut chunk =
            ArmChunk::new(stamp, step).map_err(|e| MissionError::Plan(e.to_string()))?;
        for i in 0..CHUNK_LEN {
            let (q, qd) = (self.sample)(t_s + i as f64 * step.as_secs_f64());
            chunk
                .push(tonav_core::ActionVelocity::new(q, qd))
                .map_err(|e| MissionError::Plan(e.to_string()))?;
        }
        Ok(Some(chunk))
    }
}
