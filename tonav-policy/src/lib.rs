#![doc = include_str!("../README.md")]

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;

// PP-CoT two-stage vision-language navigation planning (feature `ppcot`); documented
// by its own module docs.
#[cfg(feature = "ppcot")]
pub mod ppcot;

pub mod executor;

pub mod features;

pub mod losses;

#[cfg(feature = "act")]
pub mod act;

// LeRobot v3.0 demonstration datasets (feature `dataset`); documented by its module docs.
#[cfg(feature = "dataset")]
pub mod dataset;
