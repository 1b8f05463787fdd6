//! Replaying the scenario's demonstrator trajectory through the [`Arm`] trait.

use tonav_core::{JointVector, TimeDelta};

use super::{JointTrajectory, Sim, SimError, TaskStatus};
use tonav_hw::{Arm, Gripper, GripperCommand};

/// The paper's control rate, Hz.
pub const CONTROL_RATE_HZ: f64 = 220.0;

/// Replays the scenario's demonstration on the simulated arm from wherever the robot
/// stands now: enables the arm, then streams the impedance law with the trajectory's
/// `(q, qd)` and the scenario's `kp`, `kd` at `control_hz` for the trajectory's duration
/// plus `settle_s`, and returns the task status at the end. Put the base at
/// [`super::ManipulationConfig::ready_pose`] first ([`Sim::teleport_base`], or drive it
/// there) for the demonstration to work.
///
/// # Errors
/// [`SimError::LimitExceeded`] for a bad `control_hz`, and any error of the arm or of
/// stepping the world.
pub fn replay_demonstration(
    sim: &Sim,
    control_hz: f64,
    settle_s: f64,
) -> Result<TaskStatus, SimError> {
    if !(control_hz.is_finite() && control_hz > 0.0 && control_hz <= 10_000.0) {
        return Err(SimError::LimitExceeded {
            what: "control rate (Hz)",
            value: control_hz,
        });
    }
    if !(settle_s.is_finite() && settle_s >= 0.0) {
        return Err(SimError::LimitExceeded {
            what: "settle time (s)",
            value: settle_s,
        });
    }
    let scenario = sim.scenario()?;
    let m = &scenario.manipulation;
    let traj = JointTrajectory::from_manipulation(m)
        .ok_or_else(|| SimError::invalid("manipulation.waypoints", "not a valid trajectory"))?;
    let mut arm = sim.arm();
    arm.enable()?;
    let start = sim.now();
    let end_s = traj.duration_s() + settle_s;
    let until = start.saturating_add(TimeDelta::from_secs_f64(end_s).map_err(|_| {
        SimError::LimitExceeded {
            what: "demonstration duration (s)",
            value: end_s,
        }
    })?);
    let mut failure = None;
    sim.run_at_rate(control_hz, until, |now| {
        let t_s = now.checked_since(start).map_or(0.0, TimeDelta::as_secs_f64);
        let s = traj.sample(t_s);
        let sent = arm
            .send_impedance(&s.q_rad, &s.qd_rad_s, &JointVector::zeros(), m.kp, m.kd)
            .and_then(|()| {
                arm.send_gripper(&GripperCommand {
                    opening_m: s.gripper_m,
                    effort_nm: 1.0,
                })
            });
        match sent {
            Ok(()) => core::ops::ControlFlow::Continue(()),
            Err(e) => {
                failure = Some(e);
                core::ops::ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    sim.task_status()
}
