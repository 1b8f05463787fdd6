//! The mission pipeline: instruction → navigation plan → sub-goals → AAM approach to a
//! manipulation-ready pose under delayed perception → sustained-contact manipulation →
//! a [`MissionReport`].
//!
//! Generic over the tonav-hw traits ([`tonav_hw::Arm`], [`tonav_hw::MobileBase`],
//! [`tonav_hw::RgbdCamera`], [`tonav_hw::Segmenter`]) and a [`Pacer`] that says how time
//! passes, so the same loop runs on the robot ([`WallClockPacer`]) and in the simulator
//! ([`sim::SimPacer`], feature `sim`). Per control tick (220 Hz by default):
//!
//! 1. odometry → camera motion → [`tonav_filter::EgoMotionKf::predict`];
//! 2. new camera frames → segmentation requests (every few frames), the depth cloud
//!    (the safety filter's point obstacles, with the points that left the view kept by
//!    an obstacle memory) and the grid of the floor the camera has seen; late masks → median pixel and depth →
//!    [`tonav_filter::PointObservation`] stamped with the *capture* time →
//!    [`tonav_filter::EgoMotionKf::update`] (the configured delay mode);
//! 3. the stage's controller: the [`tonav_control::SubgoalExecutor`] for the plan's
//!    steps up to `Approach`, then the [`tonav_control::AamController`] on the filtered
//!    target until `Ready`; its twist goes through the [`tonav_control::SafetyFilter`];
//!    a base the filter holds back for too long backs off and drives a detour planned
//!    over the remembered obstacles and the seen floor ([`DetourSettings`]), or, where
//!    none exists, safe-stops;
//! 4. at `Ready`: the [`ChunkSource`]'s 30 Hz action-velocity chunks → the chunk
//!    executor ([`tonav_policy::executor::ChunkExecutor`]) → `(q_ref, qd_ref)` → the
//!    impedance law as MIT commands ([`tonav_control::ImpedanceController`]). The chunks
//!    come from the scenario's demonstrator ([`DemonstratorSource`]) or, with the `act`
//!    feature, from a LeRobot ACT checkpoint (`ActSource`).
//!
//! Every safe stop is reported with its reason; one that lasts
//! [`ApproachSettings::max_safe_stop_s`] ends the mission.

#[cfg(feature = "sim")]
pub mod ablation;
#[cfg(feature = "act")]
mod act_source;
mod config;
mod detour;
mod devices;
mod error;
#[cfg(feature = "sim")]
pub mod evaluation;
mod manipulation;
mod manipulation_meter;
mod obstacle_memory;
mod perception;
mod pipeline;
mod report;
pub mod robot;
mod sensed_region;
#[cfg(feature = "sim")]
pub mod sim;
mod stages;

#[cfg(feature = "act")]
pub use act_source::{
    ACTION_KEY, ActSource, ActSourceError, ActSourceOptions, InferenceLatency, InferenceStats,
    MAX_ASPECT_MISMATCH, STATE_KEY, check_robot_fit,
};
pub use config::{
    ApproachSettings, DelaySetting, DetourSettings, FILTER_HISTORY_TICKS, FilterSettings,
    LoopSettings, ManipulationSettings, MissionConfig, PerceptionSettings, SafetySettings,
    SubgoalSettings,
};
pub use devices::{
    ArmChunk, CHUNK_LEN, ChunkSource, DemonstratorSource, Monitor, Robot, TickRecord,
};
pub use error::MissionError;
pub use pipeline::{MissionStart, MissionTask, pose_error, run_mission, step_text};
pub use report::{
    ChunkRejectionRecord, DetourRecord, ManipulationMetrics, ManipulationSourceKind, MissionReport,
    PerceptionMetrics, PlannerKind, PolicyLatency, PolicyVelocitySource, PoseError, SafeStopReason,
    SafeStopRecord, Stage, StageRecord, format_table,
};
/// How time passes for the mission loop (defined in `tonav-hw` beside its clocks).
pub use tonav_hw::{Pacer, WallClockPacer};
