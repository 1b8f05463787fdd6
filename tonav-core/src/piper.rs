//! The AgileX Piper's facts, each written once: joint count, joint limits, MIT command
//! ranges, reach and gripper opening. The driver (`tonav-hw`), the simulator
//! (`tonav-sim`), the controllers (`tonav-control`) and the mission read them from here.

use crate::{JointLimits, JointVector, MitRanges};

/// Number of revolute joints of an AgileX Piper arm.
pub const PIPER_ARM_JOINTS: usize = 6;
/// Piper joints plus its gripper, the vector size that policies and recordings use.
pub const PIPER_JOINTS_WITH_GRIPPER: usize = PIPER_ARM_JOINTS + 1;

/// Maximum reach of the AgileX Piper, m: shoulder-to-flange length from the
/// Denavit-Hartenberg parameters in AgileX's `piper_sdk` (`kinematics/piper_fk.py`):
/// upper arm 0.28503 m, elbow offset 0.02198 m and forearm 0.25075 m
/// (`hypot` = 0.25171 m), wrist-to-flange 0.091 m; sum 0.628 m (AgileX quotes 626 mm).
pub const PIPER_REACH_M: f64 = 0.628;

/// Widest opening of the Piper's parallel gripper, m (70 mm between the fingers; the
/// SDK's gripper command range).
pub const PIPER_GRIPPER_MAX_OPENING_M: f64 = 0.07;

impl MitRanges {
    /// The Piper's MIT ranges as encoded by `piper_sdk` 0.6.2 (legacy firmware frame, up
    /// to S-V1.8-7): p ±12.5 rad, v ±45 rad/s, kp 0–500, kd 0–5 (the wire range is ±5; a
    /// negative damping gain is never sent), t ±8 N·m.
    pub const PIPER: Self = Self {
        position_rad: (-12.5, 12.5),
        velocity_rad_s: (-45.0, 45.0),
        kp_max: 500.0,
        kd_max: 5.0,
        torque_nm: (-8.0, 8.0),
    };

    /// The Piper's MIT ranges on firmware S-V1.8-8 and later: as [`MitRanges::PIPER`]
    /// with a 12-bit torque field over ±16 N·m.
    pub const PIPER_V188: Self = Self {
        torque_nm: (-16.0, 16.0),
        ..Self::PIPER
    };
}

impl JointLimits<PIPER_ARM_JOINTS> {
    /// The Piper's joint ranges as AgileX's SDK (`piper_sdk` 0.6, `piper_param_manager.py`)
    /// states them, with a velocity limit of 3 rad/s and an effort limit of 10 N·m per
    /// joint (conservative values for a low-cost arm; tune them for your unit).
    #[must_use]
    #[allow(clippy::approx_constant)] // 3.14 is the SDK's literal value, not pi
    pub fn piper() -> Self {
        Self {
            position_min_rad: JointVector::from([-2.6179, 0.0, -2.967, -1.745, -1.22, -2.094_39]),
            position_max_rad: JointVector::from([2.6179, 3.14, 0.0, 1.745, 1.22, 2.094_39]),
            velocity_max_rad_s: JointVector::repeat(3.0),
            effort_max_nm: JointVector::repeat(10.0),
        }
    }
}
