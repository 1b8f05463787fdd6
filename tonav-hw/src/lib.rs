#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
// no_std discipline: core / alloc wherever they suffice.
#![warn(clippy::std_instead_of_core, clippy::std_instead_of_alloc)]
#![warn(clippy::alloc_instead_of_core)]

#[cfg(feature = "std")]
extern crate alloc;

mod arm;
mod base;
mod camera;
pub mod can;
mod clock;
mod error;
#[cfg(feature = "go2")]
pub mod go2;
mod gripper;
pub mod perception;
pub mod piper;
#[cfg(feature = "std")]
mod runner;
mod stats;

pub use arm::Arm;
pub use base::{MobileBase, Odometry};
pub use camera::{RgbdCamera, RgbdFrame};
pub use clock::{Clock, ManualClock, Pacer};
#[cfg(feature = "std")]
pub use clock::{MonotonicClock, WallClockPacer};
pub use error::{Error, ErrorKind, ErrorType};
pub use gripper::{Gripper, GripperCommand, GripperState};
pub use perception::{SegmentRequestId, Segmentation, Segmenter};
#[cfg(feature = "std")]
pub use runner::{
    FixedRateLoop, LatestReader, LatestWriter, LoopConfig, LoopError, LoopHandle, LoopReport, Tick,
    latest,
};
pub use stats::{DurationHistogram, Summary};

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;
/// The colour image of an [`RgbdFrame`] (defined in `tonav-core`, beside its mask and
/// depth images).
pub use tonav_core::RgbImage;
