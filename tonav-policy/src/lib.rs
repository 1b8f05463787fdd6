#![doc = include_str!("../README.md")]

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;

pub mod executor;

pub mod features;

pub mod losses;

pub mod thumbnail;

#[cfg(feature = "act")]
pub mod act;
