//! # TONAV-rs
//!
//! The facade of the TONAV-rs crate family: one dependency that brings every crate under
//! a short name. See the [README](https://github.com/tonav-rs/tonav-rs) for the
//! architecture.
//!
//! | module | crate | owns |
//! |---|---|---|
//! | [`core`] | `tonav-core` | shared vocabulary: time, joints, chunks, poses, intrinsics, masks |
//! | [`filter`] | `tonav-filter` | the ego-motion-aware, delayed-measurement target estimator |
//! | [`control`] | `tonav-control` | impedance law, velocity references, AAM controller, safety filter |
//! | [`policy`] | `tonav-policy` | action-velocity chunk policy (ACT), chunk executor, losses |
//! | [`dataset`] | `tonav-dataset` | LeRobot v3.0 demonstration datasets (std) |
//! | `plan` | `tonav-plan` | PP-CoT navigation planning (feature `ppcot`) |
//! | [`hw`] | `tonav-hw` | hardware traits, loop runner, Piper and Go2-W drivers |
//! | [`sim`] | `tonav-sim` | the built-in simulator (feature `sim`, default) |
//! | [`mission`] | (this crate) | the end-to-end mission pipeline and its report |
//! | [`teleop`] | (this crate) | AVTF teleoperation and LeRobot demonstration recording |
//!
//! ```
//! use tonav::core::{TimeDelta, Timestamp};
//! let t = Timestamp::ZERO.checked_add(TimeDelta::from_millis(5)).unwrap();
//! assert_eq!(t.as_nanos(), 5_000_000);
//! ```

#[cfg(feature = "std")]
pub mod mission;

// Teleoperation and demonstration recording (AVTF); documented by its module docs.
#[cfg(feature = "std")]
pub mod teleop;

pub use tonav_control as control;
pub use tonav_core as core;
#[cfg(feature = "std")]
pub use tonav_dataset as dataset;
pub use tonav_filter as filter;
pub use tonav_hw as hw;
#[cfg(feature = "ppcot")]
pub use tonav_plan as plan;
pub use tonav_policy as policy;
#[cfg(feature = "sim")]
pub use tonav_sim as sim;
