#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
// no_std discipline: core / alloc wherever they suffice.
#![warn(clippy::std_instead_of_core, clippy::std_instead_of_alloc)]
#![warn(clippy::alloc_instead_of_core)]
#![cfg_attr(docsrs, feature(doc_cfg))]

mod aam;
mod alignment;
mod error;
mod impedance;
#[cfg(feature = "qp")]
mod safety;
mod subgoal;
mod velocity_reference;

pub use aam::{
    AamConfig, AamController, AamErrors, AamMode, AamOutput, DEFAULT_STAND_OFF_M, PIPER_REACH_M,
    REACH_FRACTION, SafeStopReason, SafetyCheck, stand_off_from_reach,
};
pub use alignment::{
    AlignmentErrors, AlignmentStatus, LateralMotion, NormalAlignment, NormalEstimate, NormalFault,
};
pub use error::ControlError;
pub use impedance::{
    ImpedanceController, ImpedanceGains, ImpedanceMode, ImpedanceOutput, ImpedanceReference,
    JointSet, MitOutput,
};
#[cfg(feature = "qp")]
pub use safety::{
    Footprint, Obstacle, SafetyFilter, SafetyFilterConfig, SafetyOutput, SafetyVerdict,
    SolverFailure, StopReason, nearest_point_indices, nearest_points_as_obstacles,
};
pub use subgoal::{StepOverrides, SubgoalConfig, SubgoalExecutor, SubgoalStatus};
/// The MIT command ranges (defined in `tonav-core` with the Piper's other facts).
pub use tonav_core::MitRanges;
/// Planar pose of a base (defined in `tonav-core` beside the one angle wrap).
pub use tonav_core::planar_pose;
pub use velocity_reference::{
    GapPolicy, VelocityReference, VelocityReferenceConfig, VelocitySample,
};

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;
