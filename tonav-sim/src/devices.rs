//! The simulated devices: the traits of this crate implemented on a [`Sim`] world.

use tonav_core::{
    CameraIntrinsics, DepthImage, JointState, JointVector, MitCommand, MitRanges, PIPER_ARM_JOINTS,
};

use super::SimError;
use super::camera::FrameBuffers;
use super::world::Sim;
use tonav_hw::{
    Arm, ErrorType, Gripper, GripperCommand, GripperState, MobileBase, Odometry, RgbImage,
    RgbdCamera, RgbdFrame,
};

fn quantise(x: f64, q: f64) -> f64 {
    if q > 0.0 { (x / q).round() * q } else { x }
}

/// The simulated Piper arm: an [`Arm<6>`](Arm) whose MIT commands drive the rapier
/// multibody (see [`super::arm`] for how). Joint states carry encoder quantisation and
/// noise; a command-loss fault silently drops commands (the drivers keep the last one).
/// The drivers start disabled.
#[derive(Debug, Clone)]
pub struct SimArm {
    sim: Sim,
}

impl SimArm {
    pub(crate) fn new(sim: Sim) -> Self {
        Self { sim }
    }
}

/// The simulated drivers accept what the Piper's MIT frame can carry
/// ([`MitRanges::PIPER`]); anything else is an error, as the real driver's
/// `RangePolicy::Reject` makes it.
fn check_mit(c: &MitCommand) -> Result<(), SimError> {
    let r = MitRanges::PIPER;
    let checks = [
        ("p_des (rad)", c.p_des_rad, r.position_rad),
        ("v_des (rad/s)", c.v_des_rad_s, r.velocity_rad_s),
        ("kp (N·m/rad)", c.kp, (0.0, r.kp_max)),
        ("kd (N·m·s/rad)", c.kd, (0.0, r.kd_max)),
        ("t_ff (N·m)", c.t_ff_nm, r.torque_nm),
    ];
    for (what, value, (min, max)) in checks {
        if !(min..=max).contains(&value) {
            return Err(SimError::LimitExceeded { what, value });
        }
    }
    Ok(())
}

impl ErrorType for SimArm {
    type Error = SimError;
}

impl Arm<PIPER_ARM_JOINTS> for SimArm {
    fn read_state(&mut self) -> Result<JointState<PIPER_ARM_JOINTS>, SimError> {
        let mut w = self.sim.lock()?;
        let enc = w.scenario.robot.encoders.clone();
        let (q, qd, effort, stamp) = (w.arm.q_rad, w.arm.qd_rad_s, w.arm.effort_nm, w.time);
        let rng = &mut w.rng_encoders;
        let position_rad = JointVector::from_fn(|i, _| {
            quantise(
                q[i] + rng.gauss(enc.position_noise_rad),
                enc.position_quantum_rad,
            )
        });
        let velocity_rad_s = JointVector::from_fn(|i, _| {
            quantise(
                qd[i] + rng.gauss(enc.velocity_noise_rad_s),
                enc.velocity_quantum_rad_s,
            )
        });
        Ok(JointState {
            stamp,
            position_rad,
            velocity_rad_s,
            effort_nm: effort,
        })
    }

    fn send_mit(&mut self, commands: &[MitCommand; PIPER_ARM_JOINTS]) -> Result<(), SimError> {
        for c in commands {
            check_mit(c)?;
        }
        let mut w = self.sim.lock()?;
        if !w.arm.enabled {
            return Err(SimError::NotEnabled);
        }
        let t_s = w.time_s();
        let loss: f64 = w
            .scenario
            .faults
            .arm_command_loss
            .iter()
            .filter(|l| (l.start_s..l.start_s + l.duration_s).contains(&t_s))
            .map(|l| l.probability)
            .fold(0.0, f64::max);
        if loss > 0.0 && w.rng_arm_commands.chance(loss) {
            return Ok(());
        }
        w.arm.mode = super::arm::DriveMode::Mit(*commands);
        Ok(())
    }

    fn send_position(
        &mut self,
        position_rad: &JointVector<PIPER_ARM_JOINTS>,
    ) -> Result<(), SimError> {
        let (kp, kd, limits) = {
            let w = self.sim.lock()?;
            (w.arm.position_mode_kp, w.arm.position_mode_kd, w.arm.limits)
        };
        for i in 0..PIPER_ARM_JOINTS {
            let q = position_rad[i];
            let (lo, hi) = (limits.position_min_rad()[i], limits.position_max_rad()[i]);
            if !q.is_finite() || q < lo - 1e-6 || q > hi + 1e-6 {
                return Err(SimError::LimitExceeded {
                    what: "joint position target (rad)",
                    value: q,
                });
            }
        }
        let commands = core::array::from_fn(|i| MitCommand {
            p_des_rad: position_rad[i],
            v_des_rad_s: 0.0,
            kp,
            kd,
            t_ff_nm: 0.0,
        });
        self.send_mit(&commands)
    }

    fn enable(&mut self) -> Result<(), SimError> {
        let mut w = self.sim.lock()?;
        if !w.arm.enabled {
            // Enabling holds the current position, as the Piper does.
            let q = w.arm.q_rad;
            let (kp, kd) = (w.arm.position_mode_kp, w.arm.position_mode_kd);
            w.arm.mode = super::arm::DriveMode::Mit(core::array::from_fn(|i| MitCommand {
                p_des_rad: q[i],
                v_des_rad_s: 0.0,
                kp,
                kd,
                t_ff_nm: 0.0,
            }));
            w.arm.enabled = true;
        }
        Ok(())
    }

    fn disable(&mut self) -> Result<(), SimError> {
        let mut w = self.sim.lock()?;
        w.arm.enabled = false;
        w.arm.mode = super::arm::DriveMode::Limp;
        Ok(())
    }

    fn is_enabled(&mut self) -> Result<bool, SimError> {
        Ok(self.sim.lock()?.arm.enabled)
    }
}

impl Gripper for SimArm {
    fn send_gripper(&mut self, command: &GripperCommand) -> Result<(), SimError> {
        let max = tonav_core::PIPER_GRIPPER_MAX_OPENING_M;
        if !(command.opening_m.is_finite() && (0.0..=max).contains(&command.opening_m)) {
            return Err(SimError::Gripper {
                what: "opening_m",
                value: command.opening_m,
            });
        }
        if !(command.effort_nm.is_finite() && command.effort_nm >= 0.0) {
            return Err(SimError::Gripper {
                what: "effort_nm",
                value: command.effort_nm,
            });
        }
        let mut w = self.sim.lock()?;
        if !w.arm.enabled {
            return Err(SimError::NotEnabled);
        }
        w.arm.gripper_target_m = command.opening_m;
        w.arm.gripper_effort_nm = command.effort_nm;
        Ok(())
    }

    fn read_gripper(&mut self) -> Result<GripperState, SimError> {
        let w = self.sim.lock()?;
        Ok(GripperState {
            stamp: w.time,
            opening_m: w.arm.gripper_opening_m,
            effort_nm: if (w.arm.gripper_opening_m - w.arm.gripper_target_m).abs() < 1e-6 {
                0.0
            } else {
                w.arm.gripper_effort_nm
            },
            enabled: w.arm.enabled,
        })
    }
}

/// The simulated Go2-W base: a [`MobileBase`] whose twist commands hold for the
/// configured command timeout and whose odometry drifts. Components beyond the
/// configured speed limits are rejected with [`SimError::LimitExceeded`].
#[derive(Debug, Clone)]
pub struct SimBase {
    sim: Sim,
}

impl SimBase {
    pub(crate) fn new(sim: Sim) -> Self {
        Self { sim }
    }
}

impl ErrorType for SimBase {
    type Error = SimError;
}

impl MobileBase for SimBase {
    fn send_twist(&mut self, twist: &tonav_core::BaseTwist) -> Result<(), SimError> {
        let mut w = self.sim.lock()?;
        let c = w.base.config().clone();
        let checks = [
            ("vx (m/s)", twist.vx_m_s, c.max_speed_m_s[0]),
            ("vy (m/s)", twist.vy_m_s, c.max_speed_m_s[1]),
            (
                "yaw rate (rad/s)",
                twist.yaw_rate_rad_s,
                c.max_yaw_rate_rad_s,
            ),
        ];
        for (what, value, max) in checks {
            if !value.is_finite() || value.abs() > max + 1e-9 {
                return Err(SimError::LimitExceeded { what, value });
            }
        }
        let now = w.time;
        w.base.command(twist, now);
        Ok(())
    }

    fn read_odometry(&mut self) -> Result<Odometry, SimError> {
        let w = self.sim.lock()?;
        Ok(Odometry {
            stamp: w.time,
            world_from_base: w.base.odom_pose.to_pose3(),
            twist: w.base.odom_twist,
        })
    }
}

/// The simulated RGB-D camera on the base: renders the scene by ray casting when
/// captured. It never blocks: capturing again within one frame period (or while a
/// camera-freeze fault is active) returns the previous frame with its old stamp.
#[derive(Debug)]
pub struct SimCamera {
    sim: Sim,
    intrinsics: CameraIntrinsics,
    frame_interval_ns: u64,
    buffers: FrameBuffers,
    last_stamp: Option<tonav_core::Timestamp>,
}

impl SimCamera {
    pub(crate) fn new(sim: Sim, intrinsics: CameraIntrinsics, frame_interval_ns: u64) -> Self {
        Self {
            sim,
            intrinsics,
            frame_interval_ns,
            buffers: FrameBuffers::default(),
            last_stamp: None,
        }
    }

    /// The instance id of every pixel of the last frame (0 = nothing), row-major:
    /// ground truth for tests.
    #[must_use]
    pub fn instance_ids(&self) -> &[u16] {
        &self.buffers.ids
    }
}

impl ErrorType for SimCamera {
    type Error = SimError;
}

impl RgbdCamera for SimCamera {
    fn intrinsics(&self) -> CameraIntrinsics {
        self.intrinsics
    }

    fn capture(&mut self) -> Result<RgbdFrame<'_>, SimError> {
        {
            let mut w = self.sim.lock()?;
            let now = w.time;
            let t_s = w.time_s();
            let frozen = w
                .scenario
                .faults
                .camera_freezes
                .iter()
                .any(|f| f.contains(t_s));
            let fresh = self.last_stamp.is_some_and(|last| {
                now.as_nanos().saturating_sub(last.as_nanos()) < self.frame_interval_ns
            });
            if self.last_stamp.is_none() || !(frozen || fresh) {
                w.render(&mut self.buffers);
                self.last_stamp = Some(now);
            }
        }
        let (width, height) = self.intrinsics.size();
        let stamp = self.last_stamp.unwrap_or_default();
        Ok(RgbdFrame {
            stamp,
            intrinsics: self.intrinsics,
            color: RgbImage::new(width, height, &self.buffers.color)
                .map_err(|_| SimError::UnknownFrame { stamp })?,
            depth: DepthImage::from_metres(width, height, &self.buffers.depth_m)
                .map_err(|_| SimError::UnknownFrame { stamp })?,
        })
    }
}

impl Sim {
    /// The simulated arm.
    #[must_use]
    pub fn arm(&self) -> SimArm {
        SimArm::new(self.clone())
    }

    /// The simulated base.
    #[must_use]
    pub fn base(&self) -> SimBase {
        SimBase::new(self.clone())
    }

    /// The simulated base camera.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn camera(&self) -> Result<SimCamera, SimError> {
        let w = self.lock()?;
        Ok(SimCamera::new(
            self.clone(),
            w.camera.intrinsics,
            w.camera.frame_interval_ns,
        ))
    }

    /// The simulated late segmenter.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn segmenter(&self) -> Result<super::SimSegmenter, SimError> {
        let w = self.lock()?;
        Ok(super::SimSegmenter::new(self.clone(), &w))
    }
}
