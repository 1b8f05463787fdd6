//! The mission's error type.

use tonav_hw::ErrorKind;

/// What stopped the mission from running (a mission that runs and fails is a
/// [`MissionReport`](super::MissionReport), not an error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MissionError {
    /// A configuration value is invalid.
    #[error("configuration: {field}: {reason}")]
    Config {
        /// Dotted path of the field.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// A device failed.
    #[error("{device}: {kind}: {message}")]
    Device {
        /// Which device (`arm`, `base`, `camera`, `segmenter`; `clock` or `simulator` for
        /// the pacer).
        device: &'static str,
        /// The coarse kind of the failure.
        kind: ErrorKind,
        /// The device's own description.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The plan could not be made or is unusable.
    #[error("plan: {0}")]
    Plan(String),
    /// The robot refused to start (for example the arm is not enabled).
    #[error("refused to start: {0}")]
    Refused(String),
    /// The manipulation policy cannot be used (a checkpoint that does not load or does
    /// not fit the robot, a failed forward).
    #[error("policy: {reason}")]
    Policy {
        /// The checkpoint feature key (`observation.state`, `action`,
        /// `observation.images.<cam>`), the checkpoint directory, or the option at fault.
        key: String,
        /// What is wrong, naming the key.
        reason: String,
    },
}

impl MissionError {
    /// A [`MissionError::Config`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// A [`MissionError::Device`] from a device error.
    pub fn device<E: tonav_hw::Error>(device: &'static str, e: &E) -> Self {
        Self::Device {
            device,
            kind: e.kind(),
            message: e.to_string(),
        }
    }
}
