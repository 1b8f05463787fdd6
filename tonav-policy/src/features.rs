//! The LeRobot feature keys that datasets and checkpoints share: one definition for the
//! recorder, the dataset reader, the checkpoint loader and the mission.

/// The follower's reached joint positions (rad; a gripper in m), a policy's state input.
pub const STATE: &str = "observation.state";
/// The master's command, the positions a policy predicts.
pub const ACTION: &str = "action";
/// The master's velocity reference (rad/s), the velocity head's label and output, and
/// the prefix of its normaliser statistics in a checkpoint.
pub const ACTION_VELOCITY: &str = "action.velocity";
/// A vector of the robot's surroundings (LeRobot's `observation.environment_state`, ACT's
/// environment-state token); tonav records the camera's RGB-D thumbnail there
/// ([`crate::thumbnail`]).
pub const ENVIRONMENT_STATE: &str = "observation.environment_state";
