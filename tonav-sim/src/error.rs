//! The simulator's error type.

use tonav_core::Timestamp;

use tonav_hw::ErrorKind;

/// What went wrong in the simulator: a bad scenario file, a bad command, or a
/// physics state that stopped being finite.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scenario file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The path given.
        path: String,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The scenario text is not valid TOML or does not match the scenario schema
    /// (the message names the line, the column and the field).
    #[error("scenario is not valid: {0}")]
    Parse(String),
    /// A scenario value is out of its valid range.
    #[error("scenario field `{field}`: {reason}")]
    InvalidScenario {
        /// The dotted path of the field, e.g. `task.drawer.travel_m`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A command value that is not finite or outside what the simulated device accepts.
    #[error("{what} out of range or not finite: {value}")]
    LimitExceeded {
        /// Which value.
        what: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A command to the arm while its drivers are disabled.
    #[error("the simulated arm is not enabled")]
    NotEnabled,
    /// The physics state became non-finite; the world refuses to step further.
    #[error("simulation state became non-finite at t = {at:?} ({what})")]
    NonFinite {
        /// Simulated time of the step that found it.
        at: Timestamp,
        /// What was not finite.
        what: &'static str,
    },
    /// The physics engine panicked inside a step (it does on NaN input); the world is
    /// no longer usable.
    #[error("the physics engine failed at t = {at:?}")]
    PhysicsFailed {
        /// Simulated time of the failed step.
        at: Timestamp,
    },
    /// The segmenter was given a frame the simulated camera did not render (or one too
    /// old to still be held).
    #[error("frame captured at {stamp:?} is unknown to the simulator")]
    UnknownFrame {
        /// The frame's capture stamp.
        stamp: Timestamp,
    },
    /// The simulated gripper was asked for something it cannot do.
    #[error("gripper command out of range: {what} = {value}")]
    Gripper {
        /// Which field.
        what: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The shared world lock was poisoned by a panic in another thread.
    #[error("the simulated world is unusable after a panic in another thread")]
    Poisoned,
}

impl SimError {
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidScenario {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl tonav_hw::Error for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::LimitExceeded { .. } | Self::Gripper { .. } => ErrorKind::LimitExceeded,
            Self::NotEnabled => ErrorKind::NotEnabled,
            Self::NonFinite { .. } | Self::PhysicsFailed { .. } | Self::Poisoned => {
                ErrorKind::Fault
            }
            Self::Io { .. }
            | Self::Parse(_)
            | Self::InvalidScenario { .. }
            | Self::UnknownFrame { .. } => ErrorKind::Other,
        }
    }
}
