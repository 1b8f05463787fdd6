//! Scenario files: the room, the robot, the task, the plan, the demonstration, the
//! sensor models and the faults, in TOML.
//!
//! Every table and field except `name` and `[task]`'s `kind` has a documented default,
//! so a scenario states only what it changes. Unknown fields are rejected (a typo is an
//! error that names the field), and [`Scenario::validate`] checks every range, naming
//! the field by its dotted path. See `tonav-sim/scenarios/*.toml` for complete examples.
//!
//! Frames: the world is z-up; planar poses are `(x_m, y_m, yaw_rad)` on the floor.
//! A task object's frame has its origin on the floor at the centre of the object's
//! front face, `+x` pointing out of the front (toward where the robot stands).
//!
//! The smallest valid file names the scenario, the task object and the demonstration;
//! everything else takes its default:
//!
//! ```
//! use tonav_sim::{Scenario, TaskKind};
//! let sc = Scenario::from_toml_str(r#"
//!     name = "minimal"
//!     [task]
//!     kind = "drawer"
//!     query = "the drawer"
//!     pose = { x_m = 2.0, y_m = 0.0, yaw_rad = 3.14159265 }
//!     [manipulation]
//!     ready_pose = { x_m = 1.25, y_m = 0.0 }
//!     waypoints = [{ t_s = 0.0, q_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }]
//! "#)?;
//! assert_eq!(sc.task.kind, TaskKind::Drawer);
//! assert_eq!(sc.physics.dt_s, 0.001);          // 1 kHz physics
//! assert_eq!(sc.room.size_m, [6.0, 5.0]);      // the default room
//! assert_eq!(sc.manipulation.kp, 8.0);         // the paper's gains
//! assert!(sc.nav_plan().is_empty());
//!
//! // A bad value is an error naming the field.
//! let err = Scenario::from_toml_str(&r#"
//!     name = "bad"
//!     [physics]
//!     dt_s = 0.01
//!     [task]
//!     kind = "lamp"
//!     query = "the switch"
//!     pose = { x_m = 2.0, y_m = 0.0 }
//!     [manipulation]
//!     ready_pose = { x_m = 1.25, y_m = 0.0 }
//!     waypoints = [{ t_s = 0.0, q_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }]
//! "#).unwrap_err();
//! assert!(err.to_string().contains("physics.dt_s"));
//! # Ok::<(), tonav_sim::SimError>(())
//! ```
//!
//! Tables: `[physics]` ([`PhysicsConfig`]), `[room]` with `[[room.furniture]]`
//! ([`RoomConfig`]), `[robot]` with `start`, `[robot.base]`, `[robot.odometry]`,
//! `[robot.arm]`, `[robot.encoders]`, `[robot.camera]` ([`RobotConfig`]), `[task]` with
//! `[task.drawer]` / `[task.lamp]` / `[task.toilet_lid]` ([`TaskConfig`]), the top-level
//! `nav_plan` list ([`NavStepSpec`]), `[manipulation]` ([`ManipulationConfig`]),
//! `[segmenter]` ([`SegmenterConfig`]) and `[faults]` ([`FaultConfig`]). Top-level keys
//! (`name`, `description`, `seed`, `nav_plan`) must come before the first table.

use std::path::Path;

use serde::Deserialize;
use tonav_core::nalgebra::{Translation3, UnitQuaternion};
use tonav_core::{JointLimits, JointVector, NavStep, PIPER_ARM_JOINTS, Pose3, TimeDelta};

use super::SimError;

/// A pose on the floor: position, m, and heading, rad (counter-clockwise from `+x`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanarPose {
    /// Position along world `x`, m.
    pub x_m: f64,
    /// Position along world `y`, m.
    pub y_m: f64,
    /// Heading, rad.
    #[serde(default)]
    pub yaw_rad: f64,
}

impl PlanarPose {
    /// The pose as an SE(3) transform (`world_from_frame`, z = 0).
    #[must_use]
    pub fn to_pose3(&self) -> Pose3 {
        Pose3::from_parts(
            Translation3::new(self.x_m, self.y_m, 0.0),
            UnitQuaternion::from_axis_angle(&tonav_core::nalgebra::Vector3::z_axis(), self.yaw_rad),
        )
    }

    fn check(&self, field: &str) -> Result<(), SimError> {
        finite(&format!("{field}.x_m"), self.x_m)?;
        finite(&format!("{field}.y_m"), self.y_m)?;
        finite(&format!("{field}.yaw_rad"), self.yaw_rad)
    }
}

/// A box of furniture (or an obstacle): static, axis-aligned in its own yawed frame.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Name (also the segmenter's label for it).
    pub name: String,
    /// Centre, m (world frame).
    pub center_m: [f64; 3],
    /// Half extents along the box's own axes, m.
    pub half_extents_m: [f64; 3],
    /// Rotation about world `z`, rad.
    #[serde(default)]
    pub yaw_rad: f64,
    /// Colour, linear RGB in `[0, 1]`.
    #[serde(default = "default_furniture_color")]
    pub color: [f64; 3],
}

fn default_furniture_color() -> [f64; 3] {
    [0.55, 0.45, 0.35]
}

impl BoxSpec {
    fn check(&self, field: &str) -> Result<(), SimError> {
        for (i, v) in self.center_m.iter().enumerate() {
            finite(&format!("{field}.center_m[{i}]"), *v)?;
        }
        for (i, v) in self.half_extents_m.iter().enumerate() {
            positive(&format!("{field}.half_extents_m[{i}]"), *v)?;
        }
        finite(&format!("{field}.yaw_rad"), self.yaw_rad)?;
        unit_color(&format!("{field}.color"), &self.color)
    }
}

/// The room: a floor, four walls and furniture.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoomConfig {
    /// Inner size along `x` and `y`, m; the room is centred on the world origin.
    pub size_m: [f64; 2],
    /// Wall height, m.
    pub wall_height_m: f64,
    /// Wall thickness, m.
    pub wall_thickness_m: f64,
    /// Wall colour, linear RGB.
    pub wall_color: [f64; 3],
    /// Floor colour, linear RGB.
    pub floor_color: [f64; 3],
    /// Static furniture boxes.
    pub furniture: Vec<BoxSpec>,
}

impl Default for RoomConfig {
    /// A 6 m x 5 m room with 2.5 m walls, no furniture.
    fn default() -> Self {
        Self {
            size_m: [6.0, 5.0],
            wall_height_m: 2.5,
            wall_thickness_m: 0.1,
            wall_color: [0.85, 0.85, 0.8],
            floor_color: [0.4, 0.4, 0.42],
            furniture: Vec::new(),
        }
    }
}

/// The Go2-W-like base: planar velocity limits, acceleration limits, a first-order
/// response to twist commands and a command timeout.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaseConfig {
    /// Largest |forward|, |lateral| speed, m/s.
    pub max_speed_m_s: [f64; 2],
    /// Largest |yaw rate|, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Largest |forward|, |lateral| acceleration, m/s².
    pub max_accel_m_s2: [f64; 2],
    /// Largest |yaw acceleration|, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Time constant of the first-order velocity response, s.
    pub time_constant_s: f64,
    /// A twist command holds this long, then the base stops (the Go2's `Move` holds ~1 s), s.
    pub command_timeout_s: f64,
    /// Half extents of the body box (collision and rendering), m.
    pub body_half_extents_m: [f64; 3],
    /// Height of the body box's centre above the floor, m.
    pub body_center_height_m: f64,
}

impl Default for BaseConfig {
    /// 0.8 / 0.4 m/s, 1.5 rad/s, 1.0 m/s², 3 rad/s², 0.1 s lag, 1 s timeout,
    /// a 0.70 x 0.40 x 0.30 m body centred 0.30 m above the floor.
    fn default() -> Self {
        Self {
            max_speed_m_s: [0.8, 0.4],
            max_yaw_rate_rad_s: 1.5,
            max_accel_m_s2: [1.0, 1.0],
            max_yaw_accel_rad_s2: 3.0,
            time_constant_s: 0.1,
            command_timeout_s: 1.0,
            body_half_extents_m: [0.35, 0.2, 0.15],
            body_center_height_m: 0.3,
        }
    }
}

/// Odometry: how the base's dead reckoning drifts.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryConfig {
    /// White noise on each measured planar speed sample (per physics step), m/s.
    pub speed_noise_m_s: f64,
    /// White noise on each measured yaw-rate sample, rad/s.
    pub yaw_rate_noise_rad_s: f64,
    /// Relative scale error of the measured speeds (0.02 = reads 2 % fast).
    pub speed_scale_error: f64,
    /// Relative scale error of the measured yaw rate.
    pub yaw_rate_scale_error: f64,
}

impl Default for OdometryConfig {
    /// 0.02 m/s and 0.02 rad/s noise per sample, 1 % speed scale error, no yaw scale error.
    fn default() -> Self {
        Self {
            speed_noise_m_s: 0.02,
            yaw_rate_noise_rad_s: 0.02,
            speed_scale_error: 0.01,
            yaw_rate_scale_error: 0.0,
        }
    }
}

/// The arm's mount, initial state, joint physics and drivers.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// Mount point of the arm's `base_link` in the base frame, m (the arm faces base `+x`).
    pub mount_m: [f64; 3],
    /// Joint positions at the start, rad.
    pub initial_q_rad: [f64; PIPER_ARM_JOINTS],
    /// Gripper opening at the start, m.
    pub initial_gripper_m: f64,
    /// Dry (Coulomb) friction per joint, N·m.
    pub joint_friction_nm: [f64; PIPER_ARM_JOINTS],
    /// Viscous damping per joint, N·m·s/rad.
    pub joint_damping_nm_s_rad: [f64; PIPER_ARM_JOINTS],
    /// Reflected rotor inertia per joint, kg·m².
    pub armature_kg_m2: [f64; PIPER_ARM_JOINTS],
    /// `true`: the drivers compensate gravity exactly (the links feel no gravity), as
    /// an ideal gravity feed-forward would; `false`: gravity acts and `t_ff` must carry it.
    pub gravity_compensation: bool,
    /// Gripper jaw speed, m/s.
    pub gripper_speed_m_s: f64,
    /// Gains of the device's own position mode ([`tonav_hw::Arm::send_position`]), N·m/rad.
    pub position_mode_kp: f64,
    /// Velocity gain of the position mode, N·m·s/rad.
    pub position_mode_kd: f64,
}

impl Default for ArmConfig {
    /// Mounted 0.25 m ahead of the base centre on top of the body (0.45 m), folded
    /// (all joints at 0), gripper closed; 0.1 N·m friction, 0.02 N·m·s/rad damping,
    /// 0.002 kg·m² armature per joint; ideal gravity compensation; 0.1 m/s jaws;
    /// position mode kp = 30 N·m/rad, kd = 1 N·m·s/rad.
    fn default() -> Self {
        Self {
            mount_m: [0.25, 0.0, 0.45],
            initial_q_rad: [0.0; PIPER_ARM_JOINTS],
            initial_gripper_m: 0.0,
            joint_friction_nm: [0.1; PIPER_ARM_JOINTS],
            joint_damping_nm_s_rad: [0.02; PIPER_ARM_JOINTS],
            armature_kg_m2: [0.002; PIPER_ARM_JOINTS],
            gravity_compensation: true,
            gripper_speed_m_s: 0.1,
            position_mode_kp: 30.0,
            position_mode_kd: 1.0,
        }
    }
}

/// Joint encoders: quantisation and noise of the reported joint state.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// Position quantum, rad (0 = none).
    pub position_quantum_rad: f64,
    /// Position noise, standard deviation, rad.
    pub position_noise_rad: f64,
    /// Velocity quantum, rad/s (0 = none).
    pub velocity_quantum_rad_s: f64,
    /// Velocity noise, standard deviation, rad/s.
    pub velocity_noise_rad_s: f64,
}

impl Default for EncoderConfig {
    /// The Piper's feedback units (0.001 deg, 0.001 rad/s), 5e-5 rad and 2e-3 rad/s noise.
    fn default() -> Self {
        Self {
            position_quantum_rad: 0.001_f64.to_radians(),
            position_noise_rad: 5e-5,
            velocity_quantum_rad_s: 0.001,
            velocity_noise_rad_s: 2e-3,
        }
    }
}

/// The RGB-D camera on the base.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal lengths `fx`, `fy`, px.
    pub focal_px: [f64; 2],
    /// Principal point `cx`, `cy`, px (`None`: the image centre).
    pub principal_px: Option<[f64; 2]>,
    /// Optical centre in the base frame, m.
    pub position_m: [f64; 3],
    /// Downward tilt of the optical axis, rad.
    pub pitch_down_rad: f64,
    /// Frame rate, Hz: capturing faster returns the previous frame again.
    pub rate_hz: f64,
    /// Farthest depth reported, m (farther: 0 = no reading).
    pub max_depth_m: f64,
    /// Depth noise, standard deviation per metre of depth (0.01 = 1 cm at 1 m).
    pub depth_noise_per_m: f64,
}

impl Default for CameraConfig {
    /// 160 x 120 px, 60 deg horizontal field of view, 30 Hz, at the front of the body
    /// (0.36 m ahead, 0.50 m up) looking level, depth to 8 m, no depth noise.
    fn default() -> Self {
        Self {
            width: 160,
            height: 120,
            focal_px: [138.6, 138.6],
            principal_px: None,
            position_m: [0.36, 0.0, 0.50],
            pitch_down_rad: 0.0,
            rate_hz: 30.0,
            max_depth_m: 8.0,
            depth_noise_per_m: 0.0,
        }
    }
}

/// The robot: where it starts, and its parts.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Start pose of the base.
    pub start: PlanarPose,
    /// The base.
    pub base: BaseConfig,
    /// Odometry drift.
    pub odometry: OdometryConfig,
    /// The arm.
    pub arm: ArmConfig,
    /// Joint encoders.
    pub encoders: EncoderConfig,
    /// The camera.
    pub camera: CameraConfig,
}

/// Which task object the scenario contains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// A cabinet with a drawer; the task is to close the drawer.
    Drawer,
    /// A lamp with a push switch; the task is to turn it on.
    Lamp,
    /// A toilet; the task is to lower its lid from open to closed.
    ToiletLid,
}

/// The cabinet and its drawer.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrawerConfig {
    /// Cabinet size (depth along the object's `-x`, width, height), m.
    pub cabinet_size_m: [f64; 3],
    /// Height of the drawer's centre above the floor, m.
    pub drawer_height_m: f64,
    /// Drawer front size (width, height), m.
    pub front_size_m: [f64; 2],
    /// How far the drawer can open, m.
    pub travel_m: f64,
    /// Opening at the start, m.
    pub initial_opening_m: f64,
    /// Drawer mass, kg.
    pub mass_kg: f64,
    /// Coulomb friction of the slide, N.
    pub friction_n: f64,
    /// Viscous friction of the slide, N·s/m.
    pub damping_n_s_m: f64,
    /// The task succeeds once the opening is at most this, m.
    pub closed_tolerance_m: f64,
}

impl Default for DrawerConfig {
    /// A 0.45 x 0.6 x 0.7 m cabinet, drawer centred 0.5 m up with a 0.5 x 0.18 m front,
    /// 0.3 m travel, 0.2 m open at the start, 2 kg, 1.5 N + 4 N·s/m friction; closed
    /// within 1 cm.
    fn default() -> Self {
        Self {
            cabinet_size_m: [0.45, 0.6, 0.7],
            drawer_height_m: 0.5,
            front_size_m: [0.5, 0.18],
            travel_m: 0.3,
            initial_opening_m: 0.2,
            mass_kg: 2.0,
            friction_n: 1.5,
            damping_n_s_m: 4.0,
            closed_tolerance_m: 0.01,
        }
    }
}

/// The lamp and its push switch.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LampConfig {
    /// Size of the lamp's base block (depth, width, height), m; it stands on the floor
    /// or on a furniture box under it.
    pub base_size_m: [f64; 3],
    /// Height of the base block's bottom above the floor, m.
    pub base_elevation_m: f64,
    /// Height of the button's centre above the floor, m.
    pub button_height_m: f64,
    /// Button half size (along the push axis, width, height), m.
    pub button_half_m: [f64; 3],
    /// Button travel, m.
    pub travel_m: f64,
    /// Pressing past this depth toggles the lamp, m.
    pub toggle_depth_m: f64,
    /// The button re-arms once it is back above this depth, m.
    pub release_depth_m: f64,
    /// Return spring stiffness, N/m.
    pub spring_n_m: f64,
    /// Button mass, kg.
    pub mass_kg: f64,
    /// Whether the lamp is on at the start.
    pub initially_on: bool,
}

impl Default for LampConfig {
    /// A 0.2 x 0.2 x 0.25 m base on a 0.6 m table, a 5 x 4 x 4 cm button 0.7 m up with
    /// 12 mm travel that toggles past 8 mm and re-arms above 3 mm, 150 N/m spring, 50 g,
    /// off at the start.
    fn default() -> Self {
        Self {
            base_size_m: [0.2, 0.2, 0.25],
            base_elevation_m: 0.6,
            button_height_m: 0.7,
            button_half_m: [0.025, 0.02, 0.02],
            travel_m: 0.012,
            toggle_depth_m: 0.008,
            release_depth_m: 0.003,
            spring_n_m: 150.0,
            mass_kg: 0.05,
            initially_on: false,
        }
    }
}

/// The toilet and its lid.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToiletLidConfig {
    /// Bowl size along the object's `x` (its side faces the robot), `y` (front to back
    /// of the toilet) and `z`, m. The hinge runs along `x` across the back (`-y`) end.
    pub bowl_size_m: [f64; 3],
    /// Lid size (length from the hinge, width along the hinge, thickness), m.
    pub lid_size_m: [f64; 3],
    /// Lid mass, kg.
    pub mass_kg: f64,
    /// Hinge angle at the start (0 = closed, positive = open), rad.
    pub initial_angle_rad: f64,
    /// Largest hinge angle (the open lid rests against it, leaning back), rad.
    pub max_angle_rad: f64,
    /// Hinge damping (a soft-close hinge), N·m·s/rad.
    pub hinge_damping_nm_s_rad: f64,
    /// The task succeeds once the angle is at most this, rad.
    pub closed_tolerance_rad: f64,
}

impl Default for ToiletLidConfig {
    /// A bowl 0.4 m wide (along the object's `x`), 0.55 m long and 0.42 m high, a
    /// 0.42 x 0.36 x 0.03 m lid of 1 kg hinged across the back, open at 1.75 rad (leaning
    /// back past vertical) against a 1.8 rad stop, 1 N·m·s/rad hinge damping; closed
    /// within 0.1 rad.
    fn default() -> Self {
        Self {
            bowl_size_m: [0.4, 0.55, 0.42],
            lid_size_m: [0.42, 0.36, 0.03],
            mass_kg: 1.0,
            initial_angle_rad: 1.75,
            max_angle_rad: 1.8,
            hinge_damping_nm_s_rad: 1.0,
            closed_tolerance_rad: 0.1,
        }
    }
}

/// The task: which object, where, and how the segmenter is asked for it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Which object.
    pub kind: TaskKind,
    /// The instruction given to the robot ("close the drawer").
    #[serde(default)]
    pub instruction: String,
    /// The text query for the segmenter ("the drawer"); any query containing one of
    /// [`TaskConfig::labels`] finds the object.
    pub query: String,
    /// Words that name the object for the segmenter (`query` matches if it contains one).
    #[serde(default)]
    pub labels: Vec<String>,
    /// The object's frame on the floor (see the module docs).
    pub pose: PlanarPose,
    /// Drawer parameters (used when `kind = "drawer"`).
    #[serde(default)]
    pub drawer: DrawerConfig,
    /// Lamp parameters (used when `kind = "lamp"`).
    #[serde(default)]
    pub lamp: LampConfig,
    /// Lid parameters (used when `kind = "toilet_lid"`).
    #[serde(default)]
    pub toilet_lid: ToiletLidConfig,
}

/// One step of a scripted navigation plan (a [`NavStep`] in the file).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(tag = "step", rename_all = "snake_case", deny_unknown_fields)]
pub enum NavStepSpec {
    /// [`NavStep::Forward`].
    Forward {
        /// Distance, m.
        metres: f64,
    },
    /// [`NavStep::Turn`].
    Turn {
        /// Angle, rad.
        radians: f64,
    },
    /// [`NavStep::TurnToward`].
    TurnToward {
        /// Bearing, rad.
        bearing_rad: f64,
    },
    /// [`NavStep::Approach`]. (Written `{}`: serde ignores extra keys on a unit
    /// variant of a tagged enum; an empty struct variant refuses them.)
    Approach {},
    /// [`NavStep::Stop`].
    Stop {},
}

impl From<NavStepSpec> for NavStep {
    fn from(s: NavStepSpec) -> Self {
        match s {
            NavStepSpec::Forward { metres } => NavStep::Forward { metres },
            NavStepSpec::Turn { radians } => NavStep::Turn { radians },
            NavStepSpec::TurnToward { bearing_rad } => NavStep::TurnToward { bearing_rad },
            NavStepSpec::Approach {} => NavStep::Approach,
            NavStepSpec::Stop {} => NavStep::Stop,
        }
    }
}

/// One waypoint of the demonstrator's joint trajectory.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time from the start of the manipulation, s.
    pub t_s: f64,
    /// Joint positions, rad.
    pub q_rad: [f64; PIPER_ARM_JOINTS],
    /// Gripper opening, m.
    #[serde(default)]
    pub gripper_m: f64,
}

/// The manipulation: where the base must stand, and a demonstrator trajectory that
/// completes the task from there.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulationConfig {
    /// The manipulation-ready base pose (world frame) the trajectory was made for.
    pub ready_pose: PlanarPose,
    /// Stand-off distance from the target's observed point the approach controller
    /// should hold, m.
    #[serde(default = "default_stand_off")]
    pub stand_off_m: f64,
    /// Position gain for replaying the trajectory, N·m/rad: the mission's manipulation
    /// runs with it unless its configuration sets `manipulation.kp`.
    #[serde(default = "default_kp")]
    pub kp: f64,
    /// Velocity gain for replaying the trajectory, N·m·s/rad (as `kp`: unless the
    /// configuration sets `manipulation.kd`).
    #[serde(default = "default_kd")]
    pub kd: f64,
    /// Waypoints with strictly increasing `t_s`, starting at 0.
    pub waypoints: Vec<Waypoint>,
}

fn default_stand_off() -> f64 {
    0.6
}
fn default_kp() -> f64 {
    tonav_core::MitCommand::PAPER_KP
}
fn default_kd() -> f64 {
    tonav_core::MitCommand::PAPER_KD
}

/// A distribution of segmenter latencies, s.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(tag = "distribution", rename_all = "snake_case", deny_unknown_fields)]
pub enum LatencyDistribution {
    /// Always the same.
    Fixed {
        /// Latency, s.
        s: f64,
    },
    /// Uniform in `[min_s, max_s]`.
    Uniform {
        /// Smallest latency, s.
        min_s: f64,
        /// Largest latency, s.
        max_s: f64,
    },
    /// Normal, truncated below at `min_s` (resampled, at most 16 times, then clamped).
    Normal {
        /// Mean, s.
        mean_s: f64,
        /// Standard deviation, s.
        std_s: f64,
        /// Lower bound, s.
        min_s: f64,
    },
}

impl Default for LatencyDistribution {
    /// Uniform between 100 and 300 ms (an asynchronous SAM2 on a GPU).
    fn default() -> Self {
        Self::Uniform {
            min_s: 0.1,
            max_s: 0.3,
        }
    }
}

impl LatencyDistribution {
    /// Mean of the distribution (of the untruncated normal), s.
    #[must_use]
    pub fn mean_s(&self) -> f64 {
        match *self {
            Self::Fixed { s } => s,
            Self::Uniform { min_s, max_s } => 0.5 * (min_s + max_s),
            Self::Normal { mean_s, .. } => mean_s,
        }
    }

    /// Standard deviation (of the untruncated normal), s.
    #[must_use]
    pub fn std_s(&self) -> f64 {
        match *self {
            Self::Fixed { .. } => 0.0,
            Self::Uniform { min_s, max_s } => (max_s - min_s) / 12f64.sqrt(),
            Self::Normal { std_s, .. } => std_s,
        }
    }

    fn check(&self, field: &str) -> Result<(), SimError> {
        match *self {
            Self::Fixed { s } => non_negative(&format!("{field}.s"), s),
            Self::Uniform { min_s, max_s } => {
                non_negative(&format!("{field}.min_s"), min_s)?;
                non_negative(&format!("{field}.max_s"), max_s)?;
                if max_s < min_s {
                    return Err(SimError::invalid(
                        format!("{field}.max_s"),
                        "must be >= min_s",
                    ));
                }
                Ok(())
            }
            Self::Normal {
                mean_s,
                std_s,
                min_s,
            } => {
                non_negative(&format!("{field}.mean_s"), mean_s)?;
                non_negative(&format!("{field}.std_s"), std_s)?;
                non_negative(&format!("{field}.min_s"), min_s)
            }
        }
    }
}

/// The late segmenter's behaviour.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmenterConfig {
    /// Latency from submission to answer.
    pub latency: LatencyDistribution,
    /// Probability that a request is never answered.
    pub drop_probability: f64,
    /// Probability that a mask is eroded or dilated.
    pub mask_noise_probability: f64,
    /// Largest erosion / dilation, px (the amount is uniform in `1..=max`; at most 16).
    pub mask_noise_max_px: u32,
    /// Probability that the answer is the mask of another visible object (an outlier).
    pub outlier_probability: f64,
    /// Requests beyond this many in flight drop the oldest one (1 to 10 000).
    pub max_pending: usize,
    /// The score reported with each mask, in `[0, 1]`.
    pub score: f64,
}

impl Default for SegmenterConfig {
    /// 100–300 ms latency, 2 % drops, 30 % masks eroded/dilated by up to 2 px, 2 %
    /// outliers, 4 requests in flight, score 0.9.
    fn default() -> Self {
        Self {
            latency: LatencyDistribution::default(),
            drop_probability: 0.02,
            mask_noise_probability: 0.3,
            mask_noise_max_px: 2,
            outlier_probability: 0.02,
            max_pending: 4,
            score: 0.9,
        }
    }
}

/// A window of simulated time.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Start, s of simulated time.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
}

impl Window {
    /// `true` if `t_s` lies in `[start, start + duration)`.
    #[must_use]
    pub fn contains(&self, t_s: f64) -> bool {
        (self.start_s..self.start_s + self.duration_s).contains(&t_s)
    }

    fn check(&self, field: &str) -> Result<(), SimError> {
        non_negative(&format!("{field}.start_s"), self.start_s)?;
        non_negative(&format!("{field}.duration_s"), self.duration_s)
    }
}

/// Extra segmenter latency during a window.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatencySpike {
    /// Start, s.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Latency added to requests submitted in the window, s.
    pub extra_s: f64,
}

/// Lost arm commands during a window (like CAN frames lost on the bus: the sender is
/// not told, the drivers keep the last command they got).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandLoss {
    /// Start, s.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Probability that each command is lost.
    pub probability: f64,
}

/// A constant bias added to the measured base velocity from a given time on.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryBias {
    /// Start, s.
    pub start_s: f64,
    /// Forward speed bias, m/s.
    #[serde(default)]
    pub vx_m_s: f64,
    /// Lateral speed bias, m/s.
    #[serde(default)]
    pub vy_m_s: f64,
    /// Yaw-rate bias, rad/s.
    #[serde(default)]
    pub yaw_rate_rad_s: f64,
}

/// A static obstacle that appears at a given time (e.g. on the approach path).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// The box.
    #[serde(flatten)]
    pub shape: BoxSpec,
    /// When it appears, s.
    #[serde(default)]
    pub appear_s: f64,
}

/// Faults to inject.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Requests submitted to the segmenter in these windows are never answered.
    pub observation_drops: Vec<Window>,
    /// Extra segmenter latency.
    pub latency_spikes: Vec<LatencySpike>,
    /// The camera repeats its last frame (same stamp) during these windows.
    pub camera_freezes: Vec<Window>,
    /// Arm command loss.
    pub arm_command_loss: Vec<CommandLoss>,
    /// Odometry bias.
    pub odometry_bias: Option<OdometryBias>,
    /// Obstacles.
    pub obstacles: Vec<ObstacleSpec>,
}

/// Physics settings.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics time step, s (1 ms or finer, down to 10 µs).
    pub dt_s: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
}

impl Default for PhysicsConfig {
    /// 1 kHz, 2 solver iterations (enough for the arm, whose joints are reduced
    /// coordinates; raise it for stiff stacks of contacts).
    fn default() -> Self {
        Self {
            dt_s: 0.001,
            solver_iterations: 2,
        }
    }
}

/// A complete scenario. Build one with [`Scenario::from_file`] or
/// [`Scenario::from_toml_str`] (both validate), then a world with
/// [`Sim::new`](super::Sim::new).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What it is about.
    #[serde(default)]
    pub description: String,
    /// Seed of every random draw (same seed, bit-identical run).
    #[serde(default)]
    pub seed: u64,
    /// Physics settings.
    #[serde(default)]
    pub physics: PhysicsConfig,
    /// The room.
    #[serde(default)]
    pub room: RoomConfig,
    /// The robot.
    #[serde(default)]
    pub robot: RobotConfig,
    /// The task object.
    pub task: TaskConfig,
    /// A scripted navigation plan from the start pose to where the target is in view.
    #[serde(default)]
    pub nav_plan: Vec<NavStepSpec>,
    /// The manipulation.
    pub manipulation: ManipulationConfig,
    /// The segmenter.
    #[serde(default)]
    pub segmenter: SegmenterConfig,
    /// Faults.
    #[serde(default)]
    pub faults: FaultConfig,
}

fn finite(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SimError::invalid(field, format!("must be finite, got {v}")))
    }
}

/// Finest physics step, s (100 kHz: 100 000 steps per simulated second already).
const MIN_PHYSICS_DT_S: f64 = 1e-5;
/// Most segmentation requests in flight.
const MAX_PENDING_REQUESTS: usize = 10_000;
/// Largest mask erosion / dilation, px.
const MAX_MASK_NOISE_PX: u32 = 16;
/// Largest offset of the arm's mount from the base origin, m.
const MAX_MOUNT_OFFSET_M: f64 = 1.0;

fn positive(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

fn probability(field: &str, v: f64) -> Result<(), SimError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be in [0, 1], got {v}"),
        ))
    }
}

fn unit_color(field: &str, c: &[f64; 3]) -> Result<(), SimError> {
    for (i, v) in c.iter().enumerate() {
        probability(&format!("{field}[{i}]"), *v)?;
    }
    Ok(())
}

impl Scenario {
    /// Reads and validates a scenario file.
    ///
    /// # Errors
    /// [`SimError::Io`], [`SimError::Parse`] (with the line and the field),
    /// [`SimError::InvalidScenario`] naming the field.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Parses and validates a scenario from TOML text.
    ///
    /// # Errors
    /// As [`Scenario::from_file`], without the I/O.
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let scenario: Self = toml::from_str(text).map_err(|e| SimError::Parse(e.to_string()))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The scripted navigation plan as [`NavStep`]s.
    #[must_use]
    pub fn nav_plan(&self) -> Vec<NavStep> {
        self.nav_plan.iter().copied().map(NavStep::from).collect()
    }

    /// The physics time step.
    #[must_use]
    pub fn physics_dt(&self) -> TimeDelta {
        TimeDelta::from_nanos((self.physics.dt_s * 1e9).round() as i64)
    }

    /// The labels the segmenter matches queries against for the task object (the
    /// configured labels, or the kind's name).
    #[must_use]
    pub fn task_labels(&self) -> Vec<String> {
        if self.task.labels.is_empty() {
            vec![match self.task.kind {
                TaskKind::Drawer => "drawer".to_owned(),
                TaskKind::Lamp => "lamp".to_owned(),
                TaskKind::ToiletLid => "lid".to_owned(),
            }]
        } else {
            self.task.labels.clone()
        }
    }

    /// Checks every value; the error names the first bad field.
    ///
    /// # Errors
    /// [`SimError::InvalidScenario`].
    #[allow(clippy::too_many_lines)]
    pub fn validate(&self) -> Result<(), SimError> {
        if self.name.trim().is_empty() {
            return Err(SimError::invalid("name", "must not be empty"));
        }
        let p = &self.physics;
        if !(p.dt_s.is_finite() && p.dt_s >= MIN_PHYSICS_DT_S && p.dt_s <= 0.001 + 1e-12) {
            return Err(SimError::invalid(
                "physics.dt_s",
                format!(
                    "must be in [{MIN_PHYSICS_DT_S}, 0.001] s (1 to 100 kHz), got {}",
                    p.dt_s
                ),
            ));
        }
        if p.solver_iterations == 0 || p.solver_iterations > 64 {
            return Err(SimError::invalid(
                "physics.solver_iterations",
                "must be in 1..=64",
            ));
        }
        let r = &self.room;
        positive("room.size_m[0]", r.size_m[0])?;
        positive("room.size_m[1]", r.size_m[1])?;
        positive("room.wall_height_m", r.wall_height_m)?;
        positive("room.wall_thickness_m", r.wall_thickness_m)?;
        unit_color("room.wall_color", &r.wall_color)?;
        unit_color("room.floor_color", &r.floor_color)?;
        for (i, b) in r.furniture.iter().enumerate() {
            b.check(&format!("room.furniture[{i}]"))?;
        }
        let rb = &self.robot;
        rb.start.check("robot.start")?;
        self.inside_room("robot.start", &rb.start)?;
        let b = &rb.base;
        for (i, v) in b.max_speed_m_s.iter().enumerate() {
            positive(&format!("robot.base.max_speed_m_s[{i}]"), *v)?;
        }
        for (i, v) in b.max_accel_m_s2.iter().enumerate() {
            positive(&format!("robot.base.max_accel_m_s2[{i}]"), *v)?;
        }
        positive("robot.base.max_yaw_rate_rad_s", b.max_yaw_rate_rad_s)?;
        positive("robot.base.max_yaw_accel_rad_s2", b.max_yaw_accel_rad_s2)?;
        non_negative("robot.base.time_constant_s", b.time_constant_s)?;
        positive("robot.base.command_timeout_s", b.command_timeout_s)?;
        for (i, v) in b.body_half_extents_m.iter().enumerate() {
            positive(&format!("robot.base.body_half_extents_m[{i}]"), *v)?;
        }
        positive("robot.base.body_center_height_m", b.body_center_height_m)?;
        let o = &rb.odometry;
        non_negative("robot.odometry.speed_noise_m_s", o.speed_noise_m_s)?;
        non_negative(
            "robot.odometry.yaw_rate_noise_rad_s",
            o.yaw_rate_noise_rad_s,
        )?;
        finite("robot.odometry.speed_scale_error", o.speed_scale_error)?;
        finite(
            "robot.odometry.yaw_rate_scale_error",
            o.yaw_rate_scale_error,
        )?;
        let a = &rb.arm;
        for (i, v) in a.mount_m.iter().enumerate() {
            finite(&format!("robot.arm.mount_m[{i}]"), *v)?;
            // On the base: within a metre of its origin (the Go2-W is 0.7 m long).
            if v.abs() > MAX_MOUNT_OFFSET_M {
                return Err(SimError::invalid(
                    format!("robot.arm.mount_m[{i}]"),
                    format!("must be within ±{MAX_MOUNT_OFFSET_M} m of the base origin, got {v}"),
                ));
            }
        }
        check_q("robot.arm.initial_q_rad", &a.initial_q_rad)?;
        gripper("robot.arm.initial_gripper_m", a.initial_gripper_m)?;
        for i in 0..PIPER_ARM_JOINTS {
            non_negative(
                &format!("robot.arm.joint_friction_nm[{i}]"),
                a.joint_friction_nm[i],
            )?;
            non_negative(
                &format!("robot.arm.joint_damping_nm_s_rad[{i}]"),
                a.joint_damping_nm_s_rad[i],
            )?;
            non_negative(
                &format!("robot.arm.armature_kg_m2[{i}]"),
                a.armature_kg_m2[i],
            )?;
        }
        positive("robot.arm.gripper_speed_m_s", a.gripper_speed_m_s)?;
        non_negative("robot.arm.position_mode_kp", a.position_mode_kp)?;
        non_negative("robot.arm.position_mode_kd", a.position_mode_kd)?;
        let e = &rb.encoders;
        non_negative(
            "robot.encoders.position_quantum_rad",
            e.position_quantum_rad,
        )?;
        non_negative("robot.encoders.position_noise_rad", e.position_noise_rad)?;
        non_negative(
            "robot.encoders.velocity_quantum_rad_s",
            e.velocity_quantum_rad_s,
        )?;
        non_negative(
            "robot.encoders.velocity_noise_rad_s",
            e.velocity_noise_rad_s,
        )?;
        let c = &rb.camera;
        if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
            return Err(SimError::invalid(
                "robot.camera.width",
                "image sides must be in 1..=4096 px",
            ));
        }
        positive("robot.camera.focal_px[0]", c.focal_px[0])?;
        positive("robot.camera.focal_px[1]", c.focal_px[1])?;
        if let Some([cx, cy]) = c.principal_px {
            finite("robot.camera.principal_px[0]", cx)?;
            finite("robot.camera.principal_px[1]", cy)?;
        }
        for (i, v) in c.position_m.iter().enumerate() {
            finite(&format!("robot.camera.position_m[{i}]"), *v)?;
        }
        finite("robot.camera.pitch_down_rad", c.pitch_down_rad)?;
        positive("robot.camera.rate_hz", c.rate_hz)?;
        positive("robot.camera.max_depth_m", c.max_depth_m)?;
        non_negative("robot.camera.depth_noise_per_m", c.depth_noise_per_m)?;
        self.validate_task()?;
        for (i, s) in self.nav_plan.iter().enumerate() {
            if !NavStep::from(*s).is_finite() {
                return Err(SimError::invalid(
                    format!("nav_plan[{i}]"),
                    "must be finite",
                ));
            }
        }
        let m = &self.manipulation;
        m.ready_pose.check("manipulation.ready_pose")?;
        positive("manipulation.stand_off_m", m.stand_off_m)?;
        // What the Piper's MIT frame can carry (the mission refuses more).
        let ranges = tonav_core::MitRanges::PIPER;
        for (field, value, max) in [
            ("manipulation.kp", m.kp, ranges.kp_max),
            ("manipulation.kd", m.kd, ranges.kd_max),
        ] {
            non_negative(field, value)?;
            if value > max {
                return Err(SimError::invalid(
                    field,
                    format!("must be at most {max} (the Piper's MIT range), got {value}"),
                ));
            }
        }
        if m.waypoints.is_empty() {
            return Err(SimError::invalid(
                "manipulation.waypoints",
                "needs at least one waypoint",
            ));
        }
        let mut last = -1.0;
        for (i, w) in m.waypoints.iter().enumerate() {
            let f = format!("manipulation.waypoints[{i}]");
            non_negative(&format!("{f}.t_s"), w.t_s)?;
            if i == 0 && w.t_s != 0.0 {
                return Err(SimError::invalid(
                    format!("{f}.t_s"),
                    "the first waypoint must be at 0 s",
                ));
            }
            if w.t_s <= last {
                return Err(SimError::invalid(
                    format!("{f}.t_s"),
                    "times must increase strictly",
                ));
            }
            last = w.t_s;
            check_q(&format!("{f}.q_rad"), &w.q_rad)?;
            gripper(&format!("{f}.gripper_m"), w.gripper_m)?;
        }
        let s = &self.segmenter;
        s.latency.check("segmenter.latency")?;
        probability("segmenter.drop_probability", s.drop_probability)?;
        probability("segmenter.mask_noise_probability", s.mask_noise_probability)?;
        probability("segmenter.outlier_probability", s.outlier_probability)?;
        probability("segmenter.score", s.score)?;
        if !(1..=MAX_PENDING_REQUESTS).contains(&s.max_pending) {
            return Err(SimError::invalid(
                "segmenter.max_pending",
                format!(
                    "must be in 1..={MAX_PENDING_REQUESTS}, got {}",
                    s.max_pending
                ),
            ));
        }
        // Each pixel of noise is one erosion or dilation pass over the mask.
        if s.mask_noise_max_px > MAX_MASK_NOISE_PX {
            return Err(SimError::invalid(
                "segmenter.mask_noise_max_px",
                format!(
                    "must be at most {MAX_MASK_NOISE_PX} px, got {}",
                    s.mask_noise_max_px
                ),
            ));
        }
        let f = &self.faults;
        for (i, w) in f.observation_drops.iter().enumerate() {
            w.check(&format!("faults.observation_drops[{i}]"))?;
        }
        for (i, w) in f.camera_freezes.iter().enumerate() {
            w.check(&format!("faults.camera_freezes[{i}]"))?;
        }
        for (i, l) in f.latency_spikes.iter().enumerate() {
            let field = format!("faults.latency_spikes[{i}]");
            Window {
                start_s: l.start_s,
                duration_s: l.duration_s,
            }
            .check(&field)?;
            non_negative(&format!("{field}.extra_s"), l.extra_s)?;
        }
        for (i, l) in f.arm_command_loss.iter().enumerate() {
            let field = format!("faults.arm_command_loss[{i}]");
            Window {
                start_s: l.start_s,
                duration_s: l.duration_s,
            }
            .check(&field)?;
            probability(&format!("{field}.probability"), l.probability)?;
        }
        if let Some(bias) = &f.odometry_bias {
            non_negative("faults.odometry_bias.start_s", bias.start_s)?;
            finite("faults.odometry_bias.vx_m_s", bias.vx_m_s)?;
            finite("faults.odometry_bias.vy_m_s", bias.vy_m_s)?;
            finite("faults.odometry_bias.yaw_rate_rad_s", bias.yaw_rate_rad_s)?;
        }
        for (i, o) in f.obstacles.iter().enumerate() {
            let field = format!("faults.obstacles[{i}]");
            o.shape.check(&field)?;
            non_negative(&format!("{field}.appear_s"), o.appear_s)?;
        }
        Ok(())
    }

    /// `pose` lies inside the room's walls (the room is centred on the origin).
    fn inside_room(&self, field: &str, pose: &PlanarPose) -> Result<(), SimError> {
        let [sx, sy] = self.room.size_m;
        if pose.x_m.abs() < sx / 2.0 && pose.y_m.abs() < sy / 2.0 {
            return Ok(());
        }
        Err(SimError::invalid(
            field,
            format!(
                "({}, {}) is outside the {sx} m x {sy} m room (centred on the origin)",
                pose.x_m, pose.y_m
            ),
        ))
    }

    fn validate_task(&self) -> Result<(), SimError> {
        let t = &self.task;
        t.pose.check("task.pose")?;
        self.inside_room("task.pose", &t.pose)?;
        if t.query.trim().is_empty() {
            return Err(SimError::invalid("task.query", "must not be empty"));
        }
        if t.labels.iter().any(|l| l.trim().is_empty()) {
            return Err(SimError::invalid("task.labels", "labels must not be empty"));
        }
        let labels = self.task_labels();
        if !super::segmenter::query_names(&t.query, &labels) {
            return Err(SimError::invalid(
                "task.query",
                format!(
                    "{:?} names none of the task object's labels {labels:?}: the segmenter would never find it",
                    t.query
                ),
            ));
        }
        match t.kind {
            TaskKind::Drawer => {
                let d = &t.drawer;
                for i in 0..3 {
                    positive(
                        &format!("task.drawer.cabinet_size_m[{i}]"),
                        d.cabinet_size_m[i],
                    )?;
                }
                positive("task.drawer.front_size_m[0]", d.front_size_m[0])?;
                positive("task.drawer.front_size_m[1]", d.front_size_m[1])?;
                positive("task.drawer.drawer_height_m", d.drawer_height_m)?;
                positive("task.drawer.travel_m", d.travel_m)?;
                if d.travel_m >= d.cabinet_size_m[0] {
                    return Err(SimError::invalid(
                        "task.drawer.travel_m",
                        "must be below the cabinet depth",
                    ));
                }
                non_negative("task.drawer.initial_opening_m", d.initial_opening_m)?;
                if d.initial_opening_m > d.travel_m {
                    return Err(SimError::invalid(
                        "task.drawer.initial_opening_m",
                        "must be <= travel_m",
                    ));
                }
                positive("task.drawer.mass_kg", d.mass_kg)?;
                non_negative("task.drawer.friction_n", d.friction_n)?;
                non_negative("task.drawer.damping_n_s_m", d.damping_n_s_m)?;
                non_negative("task.drawer.closed_tolerance_m", d.closed_tolerance_m)?;
                if d.drawer_height_m + d.front_size_m[1] / 2.0 > d.cabinet_size_m[2] {
                    return Err(SimError::invalid(
                        "task.drawer.drawer_height_m",
                        "drawer sticks out of the cabinet top",
                    ));
                }
            }
            TaskKind::Lamp => {
                let l = &t.lamp;
                for i in 0..3 {
                    positive(&format!("task.lamp.base_size_m[{i}]"), l.base_size_m[i])?;
                    positive(&format!("task.lamp.button_half_m[{i}]"), l.button_half_m[i])?;
                }
                non_negative("task.lamp.base_elevation_m", l.base_elevation_m)?;
                positive("task.lamp.button_height_m", l.button_height_m)?;
                positive("task.lamp.travel_m", l.travel_m)?;
                positive("task.lamp.toggle_depth_m", l.toggle_depth_m)?;
                non_negative("task.lamp.release_depth_m", l.release_depth_m)?;
                if !(l.release_depth_m < l.toggle_depth_m && l.toggle_depth_m < l.travel_m) {
                    return Err(SimError::invalid(
                        "task.lamp.toggle_depth_m",
                        "needs release_depth_m < toggle_depth_m < travel_m",
                    ));
                }
                positive("task.lamp.spring_n_m", l.spring_n_m)?;
                positive("task.lamp.mass_kg", l.mass_kg)?;
            }
            TaskKind::ToiletLid => {
                let l = &t.toilet_lid;
                for i in 0..3 {
                    positive(
                        &format!("task.toilet_lid.bowl_size_m[{i}]"),
                        l.bowl_size_m[i],
                    )?;
                    positive(&format!("task.toilet_lid.lid_size_m[{i}]"), l.lid_size_m[i])?;
                }
                positive("task.toilet_lid.mass_kg", l.mass_kg)?;
                positive("task.toilet_lid.max_angle_rad", l.max_angle_rad)?;
                if l.max_angle_rad >= core::f64::consts::PI {
                    return Err(SimError::invalid(
                        "task.toilet_lid.max_angle_rad",
                        "must be below pi",
                    ));
                }
                non_negative("task.toilet_lid.initial_angle_rad", l.initial_angle_rad)?;
                if l.initial_angle_rad > l.max_angle_rad {
                    return Err(SimError::invalid(
                        "task.toilet_lid.initial_angle_rad",
                        "must be <= max_angle_rad",
                    ));
                }
                non_negative(
                    "task.toilet_lid.hinge_damping_nm_s_rad",
                    l.hinge_damping_nm_s_rad,
                )?;
                non_negative(
                    "task.toilet_lid.closed_tolerance_rad",
                    l.closed_tolerance_rad,
                )?;
            }
        }
        Ok(())
    }
}

fn check_q(field: &str, q: &[f64; PIPER_ARM_JOINTS]) -> Result<(), SimError> {
    let limits = JointLimits::piper();
    let qv = JointVector::from(*q);
    for (i, v) in q.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *v)?;
    }
    if !limits.contains_position(&qv) {
        let i = (0..PIPER_ARM_JOINTS)
            .find(|&i| q[i] < limits.position_min_rad()[i] || q[i] > limits.position_max_rad()[i])
            .unwrap_or(0);
        return Err(SimError::invalid(
            format!("{field}[{i}]"),
            format!(
                "{} rad is outside the Piper joint range [{}, {}]",
                q[i],
                limits.position_min_rad()[i],
                limits.position_max_rad()[i]
            ),
        ));
    }
    Ok(())
}

fn gripper(field: &str, g: f64) -> Result<(), SimError> {
    if (0.0..=tonav_core::PIPER_GRIPPER_MAX_OPENING_M).contains(&g) {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!(
                "must be in [0, {}] m, got {g}",
                tonav_core::PIPER_GRIPPER_MAX_OPENING_M
            ),
        ))
    }
}
