//! The Piper-like 6-DoF arm: its kinematic chain, its rapier multibody and the
//! impedance law that drives it.
//!
//! # Where the numbers come from
//! Joint origins (`xyz`, `rpy`), axes, link masses, centres of mass and the diagonal of
//! the link inertias are those of AgileX's public robot description,
//! `agilexrobotics/Piper_ros`, `src/piper_description/urdf/piper_description.urdf`
//! (links `link1` … `link6`; off-diagonal inertia products, all below 1e-4 kg·m², are
//! dropped). The two finger links (`link7`, `link8`, 0.026 kg each) are folded into
//! `link6`. Joint ranges are [`JointLimits::piper`] (AgileX's SDK). Joint friction,
//! damping and armature are not in the URDF; the defaults in [`ArmConfig`] are
//! plausible values for a low-cost geared arm, chosen so that position-only tracking
//! visibly lags.
//!
//! # How the impedance law is applied
//! Each joint's `kp (p_des - q) + kd (v_des - qd)` is a rapier multibody joint motor in
//! the force-based model (stiffness `kp` N·m/rad, damping `kd` N·m·s/rad, force limit =
//! the joint's effort limit). The motor is solved implicitly, so the paper's gains stay
//! stable at 1 kHz on the light wrist links, where an explicit torque would not. The
//! feed-forward `t_ff` is folded into the motor target (`p_des + t_ff / kp`, or
//! `v_des + t_ff / kd` when `kp = 0`), which is exact while the torque limit is not hit
//! and saturates the *total* torque like a real driver; with `kp = kd = 0` it is applied
//! as an equal and opposite torque pair on the joint's two links.

use rapier3d::prelude::*;
use tonav_core::nalgebra::{Translation3, UnitQuaternion, Vector3};
use tonav_core::{JointLimits, JointVector, MitCommand, PIPER_ARM_JOINTS, Pose3};

use super::convert::{to_rapier, x_to_z};
use super::scenario::ArmConfig;
use super::world::groups;

/// One joint of the chain and the link it carries, as the URDF gives them.
pub(crate) struct LinkSpec {
    /// Joint origin in the parent link frame, m.
    origin_xyz: [f64; 3],
    /// Joint origin rotation (URDF roll, pitch, yaw), rad.
    origin_rpy: [f64; 3],
    /// The joint axis is `axis_sign * z` of the joint frame.
    pub(crate) axis_sign: f64,
    /// Link mass, kg.
    mass_kg: f64,
    /// Centre of mass in the link frame, m.
    com_m: [f64; 3],
    /// Diagonal of the inertia tensor at the centre of mass, kg·m².
    inertia_kg_m2: [f64; 3],
}

/// The chain of `piper_description.urdf` (see the module docs); 1.5708 is the URDF's
/// literal, kept as written.
#[allow(clippy::approx_constant)]
pub(crate) const PIPER_CHAIN: [LinkSpec; PIPER_ARM_JOINTS] = [
    LinkSpec {
        origin_xyz: [0.0, 0.0, 0.123],
        origin_rpy: [0.0, 0.0, -1.5708],
        axis_sign: 1.0,
        mass_kg: 0.0979,
        com_m: [0.00132, 0.00031, -0.00923],
        inertia_kg_m2: [7.77e-5, 9.25e-5, 8.25e-5],
    },
    LinkSpec {
        origin_xyz: [0.0, 0.0, 0.0],
        origin_rpy: [1.5708, -0.10095, -1.5708],
        axis_sign: 1.0,
        mass_kg: 0.2896,
        com_m: [0.1476, -0.0174, 0.00176],
        inertia_kg_m2: [1.50e-4, 1.726e-3, 1.774e-3],
    },
    LinkSpec {
        origin_xyz: [0.28503, 0.0, 0.0],
        origin_rpy: [0.0, 0.0, 1.3826],
        axis_sign: 1.0,
        mass_kg: 0.2906,
        com_m: [0.01567, 0.10447, 0.00051],
        inertia_kg_m2: [2.217e-4, 1.009e-4, 2.418e-4],
    },
    LinkSpec {
        origin_xyz: [0.021984, 0.25075, 0.0],
        origin_rpy: [-1.5708, 0.0, 0.0],
        axis_sign: -1.0,
        mass_kg: 0.1271,
        com_m: [0.00028, -0.00103, -0.00473],
        inertia_kg_m2: [3.82e-5, 4.87e-5, 4.11e-5],
    },
    LinkSpec {
        origin_xyz: [0.0, 0.0, 0.0],
        origin_rpy: [1.5708, -0.087266, 0.0],
        axis_sign: 1.0,
        mass_kg: 0.1447,
        com_m: [0.000088, 0.05668, -0.00196],
        inertia_kg_m2: [4.40e-5, 5.63e-5, 4.89e-5],
    },
    LinkSpec {
        origin_xyz: [0.0, 0.091, 0.0014165],
        origin_rpy: [-1.5708, -1.5708, 0.0],
        axis_sign: -1.0,
        // link6 (0.150 kg) plus both fingers (2 x 0.026 kg) at z = 0.135 m.
        mass_kg: 0.203,
        com_m: [0.0, 0.00025, 0.0606],
        inertia_kg_m2: [1.6e-4, 2.2e-4, 1.2e-4],
    },
];

/// Tool centre point (between the finger tips) in the `link6` frame, m.
pub const TCP_IN_LINK6_M: [f64; 3] = [0.0, 0.0, 0.16];

fn origin(spec: &LinkSpec) -> Pose3 {
    let [x, y, z] = spec.origin_xyz;
    let [r, p, yaw] = spec.origin_rpy;
    Pose3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

/// Forward kinematics of the Piper chain: the poses of `link1` … `link6` and of the
/// tool centre point, in the arm's base frame (`base_link` of the URDF), for joint
/// positions `q_rad`.
///
/// ```
/// use tonav_core::JointVector;
/// use tonav_sim::piper_forward_kinematics;
/// let frames = piper_forward_kinematics(&JointVector::zeros());
/// assert!((frames[0].translation.z - 0.123).abs() < 1e-9); // joint 1 height
/// ```
#[must_use]
pub fn piper_forward_kinematics(q_rad: &JointVector<PIPER_ARM_JOINTS>) -> [Pose3; 7] {
    let mut frames = [Pose3::identity(); 7];
    let mut parent = Pose3::identity();
    for (i, spec) in PIPER_CHAIN.iter().enumerate() {
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spec.axis_sign * q_rad[i]);
        let pose = parent * origin(spec) * rot;
        frames[i] = pose;
        parent = pose;
    }
    let [x, y, z] = TCP_IN_LINK6_M;
    frames[6] = parent * Translation3::new(x, y, z);
    frames
}

/// What the joint drivers currently execute.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // one value per arm, copied rarely
pub(crate) enum DriveMode {
    /// Disabled: no torque.
    Limp,
    /// One MIT command per joint.
    Mit([MitCommand; PIPER_ARM_JOINTS]),
}

/// The arm inside the world.
pub(crate) struct ArmModel {
    pub(crate) root: RigidBodyHandle,
    pub(crate) links: [RigidBodyHandle; PIPER_ARM_JOINTS],
    joints: [MultibodyJointHandle; PIPER_ARM_JOINTS],
    fingers: [ColliderHandle; 2],
    pub(crate) limits: JointLimits<PIPER_ARM_JOINTS>,
    pub(crate) mode: DriveMode,
    pub(crate) enabled: bool,
    pub(crate) q_rad: JointVector<PIPER_ARM_JOINTS>,
    pub(crate) qd_rad_s: JointVector<PIPER_ARM_JOINTS>,
    pub(crate) effort_nm: JointVector<PIPER_ARM_JOINTS>,
    pub(crate) gripper_opening_m: f64,
    pub(crate) gripper_target_m: f64,
    pub(crate) gripper_effort_nm: f64,
    gripper_speed_m_s: f64,
    pub(crate) position_mode_kp: f64,
    pub(crate) position_mode_kd: f64,
    /// Pure feed-forward torques applied as torque pairs this step, N·m.
    torque_pairs: [f64; PIPER_ARM_JOINTS],
}

fn finger_pose(opening_m: f64, side: f64) -> Pose {
    let x = side * (opening_m / 2.0 + 0.006);
    Pose::from_translation(Vector::new(x as f32, 0.0, 0.135))
}

impl ArmModel {
    /// Builds the multibody on `root` (the base body), mounted at `mount`
    /// (`root_from_arm_base`), in the configuration `cfg.initial_q_rad`.
    pub(crate) fn build(
        world: &mut PhysicsWorld,
        root: RigidBodyHandle,
        mount: &Pose3,
        cfg: &ArmConfig,
        user_data: u128,
    ) -> Option<Self> {
        let limits = JointLimits::piper();
        let q0 = JointVector::from(cfg.initial_q_rad);
        let root_pose = *world.bodies.get(root)?.position();
        let frames = piper_forward_kinematics(&JointVector::zeros());
        let groups =
            InteractionGroups::new(groups::ARM, groups::ARM_FILTER, InteractionTestMode::And);
        let mut links = [root; PIPER_ARM_JOINTS];
        let mut joints = Vec::with_capacity(PIPER_ARM_JOINTS);
        let mut parent = root;
        for (i, spec) in PIPER_CHAIN.iter().enumerate() {
            let link_pose = root_pose * to_rapier(&(mount * frames[i]));
            let [cx, cy, cz] = spec.com_m;
            let [ix, iy, iz] = spec.inertia_kg_m2;
            let mprops = MassProperties::new(
                Vector::new(cx as f32, cy as f32, cz as f32),
                spec.mass_kg as f32,
                Vector::new(ix as f32, iy as f32, iz as f32),
            );
            let body = RigidBodyBuilder::dynamic()
                .pose(link_pose)
                .additional_mass_properties(mprops)
                .gravity_scale(if cfg.gravity_compensation { 0.0 } else { 1.0 })
                .can_sleep(false)
                .build();
            let handle = world.insert_body(body);
            links[i] = handle;
            for shape in link_shapes(i) {
                let collider = ColliderBuilder::new(shape.0)
                    .position(shape.1)
                    .density(0.0)
                    .friction(0.6)
                    .collision_groups(groups)
                    .user_data(user_data)
                    .build();
                world.insert_collider(collider, Some(handle));
            }
            let a = x_to_z(spec.axis_sign);
            let frame1 = if i == 0 {
                to_rapier(&(mount * origin(spec)))
            } else {
                to_rapier(&origin(spec))
            } * Pose::from_rotation(a);
            let lo = limits.position_min_rad()[i] as f32;
            let hi = limits.position_max_rad()[i] as f32;
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(frame1)
                .local_frame2(Pose::from_rotation(a))
                .limits(JointAxis::AngX, [lo, hi])
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_max_force(JointAxis::AngX, 0.0)
                .contacts_enabled(false)
                .build();
            joints.push(world.insert_multibody_joint(parent, handle, joint)?);
            parent = handle;
        }
        let fingers = [-1.0, 1.0].map(|side| {
            let collider = ColliderBuilder::cuboid(0.006, 0.01, 0.025)
                .position(finger_pose(cfg.initial_gripper_m, side))
                .density(0.0)
                .friction(0.8)
                .collision_groups(groups)
                .user_data(user_data)
                .build();
            world.insert_collider(collider, Some(links[PIPER_ARM_JOINTS - 1]))
        });
        let joints: [MultibodyJointHandle; PIPER_ARM_JOINTS] = joints.try_into().ok()?;
        // Per-DoF friction, damping, armature, and the initial configuration.
        let (mb, _) = world.multibody_joints.get_mut(joints[0])?;
        mb.set_self_contacts_enabled(false);
        for i in 0..PIPER_ARM_JOINTS {
            let (mb, link_id) = world.multibody_joints.get_mut(joints[i])?;
            let dof = mb.link(link_id)?.assembly_id();
            mb.frictions_mut()[dof] = cfg.joint_friction_nm[i] as f32;
            mb.damping_mut()[dof] = cfg.joint_damping_nm_s_rad[i] as f32;
            mb.armature_mut()[dof] = cfg.armature_kg_m2[i] as f32;
            let mut disp = vec![0.0f32; mb.ndofs()];
            disp[dof] = q0[i] as f32;
            mb.apply_displacements(&disp);
        }
        let (mb, _) = world.multibody_joints.get_mut(joints[0])?;
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, false);
        let mut arm = Self {
            root,
            links,
            joints,
            fingers,
            limits,
            mode: DriveMode::Limp,
            enabled: false,
            q_rad: q0,
            qd_rad_s: JointVector::zeros(),
            effort_nm: JointVector::zeros(),
            gripper_opening_m: cfg.initial_gripper_m,
            gripper_target_m: cfg.initial_gripper_m,
            gripper_effort_nm: 0.0,
            gripper_speed_m_s: cfg.gripper_speed_m_s,
            position_mode_kp: cfg.position_mode_kp,
            position_mode_kd: cfg.position_mode_kd,
            torque_pairs: [0.0; PIPER_ARM_JOINTS],
        };
        arm.read_joints(world);
        Some(arm)
    }

    /// Reads joint positions and velocities from the multibody.
    pub(crate) fn read_joints(&mut self, world: &PhysicsWorld) {
        for i in 0..PIPER_ARM_JOINTS {
            if let Some((mb, link_id)) = world.multibody_joints.get(self.joints[i])
                && let Some(link) = mb.link(link_id)
            {
                self.q_rad[i] = f64::from(link.joint().coords()[3]);
                self.qd_rad_s[i] = mb
                    .joint_velocity(link)
                    .get(0)
                    .copied()
                    .map_or(0.0, f64::from);
            }
        }
    }

    /// `true` if every joint position and velocity is finite.
    pub(crate) fn is_finite(&self) -> bool {
        self.q_rad
            .iter()
            .chain(self.qd_rad_s.iter())
            .all(|x| x.is_finite())
    }

    /// Sets the joint motors for the coming step from the current drive mode and
    /// records the torque each driver applies (the reported effort).
    pub(crate) fn apply_drive(&mut self, world: &mut PhysicsWorld) {
        let effort_max = *self.limits.effort_max_nm();
        for i in 0..PIPER_ARM_JOINTS {
            let (target_pos, target_vel, kp, kd, max, pair) = match (self.enabled, self.mode) {
                (true, DriveMode::Mit(cmds)) => {
                    let c = cmds[i];
                    let tau = c.torque_nm(self.q_rad[i], self.qd_rad_s[i]);
                    self.effort_nm[i] = tau.clamp(-effort_max[i], effort_max[i]);
                    if c.kp > 1e-9 {
                        (
                            c.p_des_rad + c.t_ff_nm / c.kp,
                            c.v_des_rad_s,
                            c.kp,
                            c.kd,
                            effort_max[i],
                            0.0,
                        )
                    } else if c.kd > 1e-9 {
                        (
                            c.p_des_rad,
                            c.v_des_rad_s + c.t_ff_nm / c.kd,
                            0.0,
                            c.kd,
                            effort_max[i],
                            0.0,
                        )
                    } else {
                        (0.0, 0.0, 0.0, 0.0, 0.0, self.effort_nm[i])
                    }
                }
                _ => {
                    self.effort_nm[i] = 0.0;
                    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                }
            };
            self.torque_pairs[i] = pair;
            if let Some((mb, link_id)) = world.multibody_joints.get_mut(self.joints[i])
                && let Some(link) = mb.link_mut(link_id)
            {
                link.joint
                    .data
                    .set_motor(
                        JointAxis::AngX,
                        target_pos as f32,
                        target_vel as f32,
                        kp as f32,
                        kd as f32,
                    )
                    .set_motor_max_force(JointAxis::AngX, max as f32);
            }
        }
        self.apply_torque_pairs(world);
    }

    fn apply_torque_pairs(&self, world: &mut PhysicsWorld) {
        for (i, spec) in PIPER_CHAIN.iter().enumerate() {
            let child = self.links[i];
            let parent = if i == 0 { self.root } else { self.links[i - 1] };
            for h in [child, parent] {
                if let Some(rb) = world.bodies.get_mut(h) {
                    rb.reset_torques(false);
                }
            }
            let tau = self.torque_pairs[i];
            if tau == 0.0 {
                continue;
            }
            let Some(rb) = world.bodies.get(child) else {
                continue;
            };
            let axis = rb.rotation() * Vector::new(0.0, 0.0, spec.axis_sign as f32);
            let torque = axis * tau as f32;
            if let Some(rb) = world.bodies.get_mut(child) {
                rb.add_torque(torque, true);
            }
            if i > 0
                && let Some(rb) = world.bodies.get_mut(parent)
            {
                rb.add_torque(-torque, true);
            }
        }
    }

    /// Moves the gripper toward its target at its speed limit.
    pub(crate) fn step_gripper(&mut self, world: &mut PhysicsWorld, dt_s: f64) {
        let err = self.gripper_target_m - self.gripper_opening_m;
        if err == 0.0 {
            return;
        }
        let step = self.gripper_speed_m_s * dt_s;
        self.gripper_opening_m += err.clamp(-step, step);
        for (h, side) in self.fingers.iter().zip([-1.0, 1.0]) {
            if let Some(c) = world.colliders.get_mut(*h) {
                c.set_position_wrt_parent(finger_pose(self.gripper_opening_m, side));
            }
        }
    }

    /// World pose of the tool centre point.
    pub(crate) fn tcp_world(&self, world: &PhysicsWorld) -> Option<Pose3> {
        let rb = world.bodies.get(self.links[PIPER_ARM_JOINTS - 1])?;
        let [x, y, z] = TCP_IN_LINK6_M;
        Some(super::convert::from_rapier(rb.position()) * Translation3::new(x, y, z))
    }
}

/// Collision shapes of link `i` in its own frame (a coarse hull of the URDF meshes).
fn link_shapes(i: usize) -> Vec<(SharedShape, Pose)> {
    let capsule = |a: [f32; 3], b: [f32; 3], r: f32| {
        (
            SharedShape::capsule(Vector::from(a), Vector::from(b), r),
            Pose::IDENTITY,
        )
    };
    match i {
        1 => vec![capsule([0.03, 0.0, 0.0], [0.26, 0.0, 0.0], 0.03)],
        2 => vec![capsule([0.005, 0.03, 0.0], [0.02, 0.23, 0.0], 0.025)],
        4 => vec![capsule([0.0, 0.0, 0.0], [0.0, 0.07, 0.0], 0.025)],
        5 => vec![(
            SharedShape::cuboid(0.035, 0.025, 0.04),
            Pose::from_translation(Vector::new(0.0, 0.0, 0.07)),
        )],
        _ => Vec::new(),
    }
}
