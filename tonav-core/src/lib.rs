#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
// no_std discipline: core / alloc wherever they suffice.
#![warn(clippy::std_instead_of_core, clippy::std_instead_of_alloc)]
#![warn(clippy::alloc_instead_of_core)]
#![cfg_attr(docsrs, feature(doc_cfg))]

mod action;
mod camera;
mod error;
mod estimate;
mod geometry;
#[cfg(feature = "glam")]
pub mod glam_interop;
mod joint;
mod mit;
mod nav;
mod perception;
mod piper;
mod planar;
mod time;
mod twist;

pub use action::{ActionVelocity, ActionVelocityChunk, DEFAULT_CHUNK_LEN, DEFAULT_CHUNK_STEP};
pub use camera::CameraIntrinsics;
pub use error::CoreError;
pub use estimate::TargetEstimate;
pub use geometry::{CameraMotion, Pose3};
pub use joint::{JointLimits, JointState, JointVector};
pub use mit::{MitCommand, MitRanges};
pub use nav::NavStep;
pub use perception::{DepthImage, DepthRange, Mask, MaskObservation, RgbImage};
pub use piper::{
    PIPER_ARM_JOINTS, PIPER_GRIPPER_MAX_OPENING_M, PIPER_JOINTS_WITH_GRIPPER, PIPER_REACH_M,
};
pub use planar::{planar_pose, wrap_angle};
#[cfg(feature = "serde")]
pub use time::serde_seconds;
pub use time::{TimeDelta, Timestamp};
pub use twist::BaseTwist;

/// Re-export of the glam version the `glam_interop` conversions target.
#[cfg(feature = "glam")]
pub use glam;
/// Re-export of the nalgebra version whose types appear in this crate's API.
pub use nalgebra;
