//! The simulated world: rapier physics, the robot, the task object, the clock.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use rapier3d::parry::query::intersection_test;
use rapier3d::prelude::*;
use tonav_core::nalgebra::{Translation3, UnitQuaternion, Vector3};
use tonav_core::{BaseTwist, PIPER_ARM_JOINTS, Pose3, TimeDelta, Timestamp};

use super::SimError;
use super::arm::ArmModel;
use super::base::{BaseModel, Planar};
use super::camera::{CameraModel, FrameBuffers, Instance};
use super::convert::to_rapier;
use super::objects::{ObjectIds, TaskObject, TaskStatus};
use super::rng::SimRng;
use super::scenario::{BoxSpec, Scenario, TaskKind};
use tonav_hw::ManualClock;

/// Collision groups: the arm never touches the base it is mounted on.
pub(crate) mod groups {
    use rapier3d::prelude::Group;
    pub(crate) const ARM: Group = Group::GROUP_1;
    pub(crate) const BASE: Group = Group::GROUP_2;
    pub(crate) const ARM_FILTER: Group = Group::ALL.difference(BASE);
    pub(crate) const BASE_FILTER: Group = Group::ALL.difference(ARM);
}

/// Random streams, one per consumer, so that one consumer's draws do not shift another's.
pub(crate) mod streams {
    pub(crate) const ODOMETRY: u64 = 1;
    pub(crate) const ENCODERS: u64 = 2;
    pub(crate) const ARM_COMMANDS: u64 = 3;
    pub(crate) const CAMERA: u64 = 4;
    pub(crate) const SEGMENTER: u64 = 5;
}

/// How many rendered frames the world keeps for the segmenter's ground truth.
const GROUND_TRUTH_FRAMES: usize = 16;

/// The instance ids and masks of one rendered frame, for the segmenter.
pub(crate) struct GroundTruthFrame {
    pub(crate) stamp: Timestamp,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) ids: Vec<u16>,
}

struct Obstacle {
    collider: ColliderHandle,
    appear_s: f64,
    shown: bool,
}

/// Everything that changes as the simulation runs.
pub(crate) struct World {
    pub(crate) physics: PhysicsWorld,
    pub(crate) scenario: Scenario,
    pub(crate) time: Timestamp,
    pub(crate) steps: u64,
    dt: TimeDelta,
    pub(crate) dt_s: f64,
    pub(crate) clock: Arc<ManualClock>,
    pub(crate) base: BaseModel,
    pub(crate) base_body: RigidBodyHandle,
    base_shape: SharedShape,
    pub(crate) arm: ArmModel,
    pub(crate) task: TaskObject,
    pub(crate) instances: Vec<Instance>,
    pub(crate) target_instance: u16,
    obstacles: Vec<Obstacle>,
    /// Colliders the base cannot drive through.
    solid: Vec<ColliderHandle>,
    pub(crate) camera: CameraModel,
    floor: (ColliderHandle, u16),
    pub(crate) ground_truth: VecDeque<GroundTruthFrame>,
    pub(crate) rng_odometry: SimRng,
    pub(crate) rng_encoders: SimRng,
    pub(crate) rng_arm_commands: SimRng,
    pub(crate) rng_camera: SimRng,
    failed: Option<SimError>,
}

fn box_pose(b: &BoxSpec) -> Pose3 {
    let [x, y, z] = b.center_m;
    Pose3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.yaw_rad),
    )
}

fn rgb(c: [f64; 3]) -> [f32; 3] {
    c.map(|x| x as f32)
}

impl World {
    #[allow(clippy::too_many_lines)]
    pub(crate) fn new(scenario: &Scenario) -> Result<Self, SimError> {
        scenario.validate()?;
        let sc = scenario.clone();
        let seed = sc.seed;
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -9.81);
        physics.integration_parameters.dt = sc.physics.dt_s as f32;
        physics.integration_parameters.num_solver_iterations = sc.physics.solver_iterations;
        let mut instances: Vec<Instance> = Vec::new();
        let add = |instances: &mut Vec<Instance>,
                   name: &str,
                   labels: Vec<String>,
                   color: [f32; 3]|
         -> u16 {
            instances.push(Instance {
                name: name.to_owned(),
                labels,
                color,
                lit_color: None,
            });
            u16::try_from(instances.len()).unwrap_or(u16::MAX)
        };
        // Room.
        let room = &sc.room;
        let floor_id = add(
            &mut instances,
            "floor",
            vec!["floor".into()],
            rgb(room.floor_color),
        );
        let wall_id = add(
            &mut instances,
            "wall",
            vec!["wall".into()],
            rgb(room.wall_color),
        );
        let fixed = physics.insert_body(RigidBodyBuilder::fixed().build());
        let [sx, sy] = room.size_m;
        let (t, h) = (room.wall_thickness_m, room.wall_height_m);
        let floor = ColliderBuilder::cuboid((sx / 2.0 + t) as f32, (sy / 2.0 + t) as f32, 0.05)
            .translation(Vector::new(0.0, 0.0, -0.05))
            .friction(0.8)
            .user_data(u128::from(floor_id))
            .build();
        let floor_collider = physics.insert_collider(floor, Some(fixed));
        let mut solid = Vec::new();
        let walls = [
            ([sx / 2.0 + t / 2.0, 0.0], [t / 2.0, sy / 2.0 + t]),
            ([-sx / 2.0 - t / 2.0, 0.0], [t / 2.0, sy / 2.0 + t]),
            ([0.0, sy / 2.0 + t / 2.0], [sx / 2.0 + t, t / 2.0]),
            ([0.0, -sy / 2.0 - t / 2.0], [sx / 2.0 + t, t / 2.0]),
        ];
        for ([cx, cy], [hx, hy]) in walls {
            let c = ColliderBuilder::cuboid(hx as f32, hy as f32, (h / 2.0) as f32)
                .translation(Vector::new(cx as f32, cy as f32, (h / 2.0) as f32))
                .user_data(u128::from(wall_id))
                .build();
            solid.push(physics.insert_collider(c, Some(fixed)));
        }
        // A furniture or obstacle box: an instance named and labelled after it, its collider.
        let box_collider = |instances: &mut Vec<Instance>, b: &BoxSpec| {
            let id = add(
                instances,
                &b.name,
                vec![b.name.to_lowercase()],
                rgb(b.color),
            );
            let [hx, hy, hz] = b.half_extents_m;
            ColliderBuilder::cuboid(hx as f32, hy as f32, hz as f32)
                .position(to_rapier(&box_pose(b)))
                .user_data(u128::from(id))
        };
        for b in &room.furniture {
            let c = box_collider(&mut instances, b).build();
            solid.push(physics.insert_collider(c, Some(fixed)));
        }
        let mut obstacles = Vec::new();
        for o in &sc.faults.obstacles {
            let c = box_collider(&mut instances, &o.shape)
                .enabled(o.appear_s <= 0.0)
                .build();
            let handle = physics.insert_collider(c, Some(fixed));
            solid.push(handle);
            obstacles.push(Obstacle {
                collider: handle,
                appear_s: o.appear_s,
                shown: o.appear_s <= 0.0,
            });
        }
        // Task object.
        let labels = sc.task_labels();
        let (target_name, fixture_name, fixture_color, target_color) = match sc.task.kind {
            TaskKind::Drawer => ("drawer", "cabinet", [0.6, 0.5, 0.38], [0.75, 0.62, 0.45]),
            TaskKind::Lamp => ("lamp switch", "lamp", [0.2, 0.25, 0.5], [0.9, 0.15, 0.1]),
            TaskKind::ToiletLid => (
                "toilet lid",
                "toilet",
                [0.92, 0.92, 0.95],
                [0.8, 0.85, 0.95],
            ),
        };
        let target_id = add(&mut instances, target_name, labels, target_color);
        let fixture_id = add(
            &mut instances,
            fixture_name,
            vec![fixture_name.into()],
            fixture_color,
        );
        let extra_id = add(
            &mut instances,
            "lamp bulb",
            vec!["bulb".into()],
            [0.5, 0.5, 0.45],
        );
        let extra2_id = add(
            &mut instances,
            "table",
            vec!["table".into()],
            [0.5, 0.35, 0.2],
        );
        let (task, task_colliders) = TaskObject::build(
            &mut physics,
            &sc.task,
            ObjectIds {
                target: target_id,
                fixture: fixture_id,
                extra: extra_id,
                extra2: extra2_id,
            },
        );
        solid.extend(task_colliders);
        if let Some(bulb) = instances.get_mut(usize::from(extra_id - 1)) {
            bulb.lit_color = Some([1.0, 0.95, 0.6]);
        }
        // Robot: a kinematic base body carrying the arm's multibody.
        let robot_id = add(
            &mut instances,
            "robot",
            vec!["robot".into()],
            [0.25, 0.25, 0.28],
        );
        let base = BaseModel::new(&sc.robot.base, &sc.robot.odometry, &sc.robot.start);
        let bc = base.config().clone();
        let [hx, hy, hz] = bc.body_half_extents_m;
        let base_body = physics.insert_body(
            RigidBodyBuilder::kinematic_position_based()
                .pose(to_rapier(&base.pose.to_pose3()))
                .build(),
        );
        let base_shape = SharedShape::cuboid(hx as f32, hy as f32, hz as f32);
        let base_collider = ColliderBuilder::new(base_shape.clone())
            .translation(Vector::new(0.0, 0.0, bc.body_center_height_m as f32))
            .collision_groups(InteractionGroups::new(
                groups::BASE,
                groups::BASE_FILTER,
                InteractionTestMode::And,
            ))
            .user_data(u128::from(robot_id))
            .build();
        physics.insert_collider(base_collider, Some(base_body));
        let [mx, my, mz] = sc.robot.arm.mount_m;
        let arm_mount =
            Pose3::from_parts(Translation3::new(mx, my, mz), UnitQuaternion::identity());
        let arm = ArmModel::build(
            &mut physics,
            base_body,
            &arm_mount,
            &sc.robot.arm,
            u128::from(robot_id),
        )
        .ok_or_else(|| SimError::invalid("robot.arm", "the arm could not be built"))?;
        let camera = CameraModel::new(&sc.robot.camera)?;
        let clock = Arc::new(ManualClock::new(Timestamp::ZERO));
        let mut world = Self {
            physics,
            time: Timestamp::ZERO,
            steps: 0,
            dt: sc.physics_dt(),
            dt_s: sc.physics.dt_s,
            clock,
            base,
            base_body,
            base_shape,
            arm,
            task,
            instances,
            target_instance: target_id,
            obstacles,
            solid,
            camera,
            floor: (floor_collider, floor_id),
            ground_truth: VecDeque::with_capacity(GROUND_TRUTH_FRAMES),
            rng_odometry: SimRng::stream(seed, streams::ODOMETRY),
            rng_encoders: SimRng::stream(seed, streams::ENCODERS),
            rng_arm_commands: SimRng::stream(seed, streams::ARM_COMMANDS),
            rng_camera: SimRng::stream(seed, streams::CAMERA),
            scenario: sc,
            failed: None,
        };
        if world.base_collides(&world.base.pose) {
            let st = &world.scenario.robot.start;
            return Err(SimError::invalid(
                "robot.start",
                format!(
                    "the base at ({}, {}) overlaps a wall, furniture or the task object",
                    st.x_m, st.y_m
                ),
            ));
        }
        // One settling step builds the broad phase (so the first frame sees the scene);
        // simulated time still starts at zero.
        world.arm.apply_drive(&mut world.physics);
        world.physics.step();
        world.arm.read_joints(&world.physics);
        Ok(world)
    }

    /// Simulated time, s.
    pub(crate) fn time_s(&self) -> f64 {
        self.time.as_secs_f64()
    }

    fn base_collides(&self, pose: &Planar) -> bool {
        let h = self.base.config().body_center_height_m;
        let p = to_rapier(&(pose.to_pose3() * Translation3::new(0.0, 0.0, h)));
        self.solid.iter().any(|c| {
            self.physics.colliders.get(*c).is_some_and(|c| {
                c.is_enabled()
                    && intersection_test(&p, self.base_shape.as_ref(), c.position(), c.shape())
                        .is_ok_and(|hit| hit.intersecting)
            })
        })
    }

    /// One physics step.
    pub(crate) fn step(&mut self) -> Result<(), SimError> {
        if let Some(e) = &self.failed {
            return Err(match e {
                SimError::NonFinite { at, what } => SimError::NonFinite { at: *at, what },
                _ => SimError::PhysicsFailed { at: self.time },
            });
        }
        let t_s = self.time_s();
        for o in &mut self.obstacles {
            if !o.shown && t_s >= o.appear_s {
                if let Some(c) = self.physics.colliders.get_mut(o.collider) {
                    c.set_enabled(true);
                }
                o.shown = true;
            }
        }
        // The base.
        let dt = self.dt_s;
        let (pose, twist) = self.base.propose(self.time, dt);
        let bias = self
            .scenario
            .faults
            .odometry_bias
            .filter(|b| t_s >= b.start_s);
        if pose != self.base.pose && self.base_collides(&pose) {
            let here = self.base.pose;
            self.base.collide();
            self.base.commit(
                here,
                BaseTwist::ZERO,
                dt,
                &mut self.rng_odometry,
                bias.as_ref(),
            );
        } else {
            self.base
                .commit(pose, twist, dt, &mut self.rng_odometry, bias.as_ref());
        }
        if let Some(rb) = self.physics.bodies.get_mut(self.base_body) {
            rb.set_position(to_rapier(&self.base.pose.to_pose3()), true);
        }
        // The arm.
        self.arm.apply_drive(&mut self.physics);
        self.arm.step_gripper(&mut self.physics, dt);
        if !self.arm.is_finite() {
            return Err(self.fail_non_finite("arm joint state"));
        }
        let physics = &mut self.physics;
        let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| physics.step()));
        if stepped.is_err() {
            self.failed = Some(SimError::PhysicsFailed { at: self.time });
            return Err(SimError::PhysicsFailed { at: self.time });
        }
        self.arm.read_joints(&self.physics);
        if !self.arm.is_finite() {
            return Err(self.fail_non_finite("arm joint state"));
        }
        if !self.physics.quarantine().is_empty() {
            return Err(self.fail_non_finite("a body's state"));
        }
        self.task.after_step(&self.physics);
        self.steps += 1;
        self.time = self.time.saturating_add(self.dt);
        self.clock.set(self.time);
        Ok(())
    }

    fn fail_non_finite(&mut self, what: &'static str) -> SimError {
        self.failed = Some(SimError::NonFinite {
            at: self.time,
            what,
        });
        SimError::NonFinite {
            at: self.time,
            what,
        }
    }

    /// The task's status.
    pub(crate) fn task_status(&self) -> TaskStatus {
        self.task.status(&self.physics)
    }

    /// `world_from_camera` now.
    pub(crate) fn world_from_camera(&self) -> Pose3 {
        self.base.pose.to_pose3() * self.camera.base_from_camera
    }

    /// Renders a frame now into `out` and records its ground truth.
    pub(crate) fn render(&mut self, out: &mut FrameBuffers) {
        let pose = self.world_from_camera();
        self.camera.render(
            &self.physics,
            &pose,
            self.base_body,
            self.floor,
            &self.instances,
            self.task.lamp_on(),
            &mut self.rng_camera,
            out,
        );
        let mut gt = if self.ground_truth.len() >= GROUND_TRUTH_FRAMES {
            self.ground_truth.pop_front()
        } else {
            None
        }
        .unwrap_or(GroundTruthFrame {
            stamp: Timestamp::ZERO,
            width: 0,
            height: 0,
            ids: Vec::new(),
        });
        gt.stamp = self.time;
        let (w, h) = self.camera.intrinsics.size();
        gt.width = w;
        gt.height = h;
        gt.ids.clear();
        gt.ids.extend_from_slice(&out.ids);
        self.ground_truth.push_back(gt);
    }
}

/// A handle on one simulated world, shared by the simulated devices.
///
/// Cloning is cheap (the world is behind an `Arc<Mutex<_>>`); every device made from a
/// handle acts on the same world. Simulated time advances only through
/// [`Sim::step`], [`Sim::advance`] and [`Sim::run_until`]; the clock from [`Sim::clock`]
/// reads it.
#[derive(Clone)]
pub struct Sim {
    pub(crate) world: Arc<Mutex<World>>,
    clock: Arc<ManualClock>,
}

impl core::fmt::Debug for Sim {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Sim")
            .field("now", &tonav_hw::Clock::now(&*self.clock))
            .finish_non_exhaustive()
    }
}

impl Sim {
    /// A world built from `scenario` with the scenario's seed.
    ///
    /// # Errors
    /// [`SimError::InvalidScenario`] if the scenario does not validate.
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        let world = World::new(scenario)?;
        let clock = Arc::clone(&world.clock);
        Ok(Self {
            world: Arc::new(Mutex::new(world)),
            clock,
        })
    }

    /// A world built from `scenario` with another seed.
    ///
    /// # Errors
    /// As [`Sim::new`].
    pub fn with_seed(scenario: &Scenario, seed: u64) -> Result<Self, SimError> {
        let mut s = scenario.clone();
        s.seed = seed;
        Self::new(&s)
    }

    /// A world from a scenario file.
    ///
    /// # Errors
    /// As [`super::Scenario::from_file`] and [`Sim::new`].
    pub fn from_file(path: impl AsRef<std::path::Path>) -> Result<Self, SimError> {
        Self::new(&Scenario::from_file(path)?)
    }

    pub(crate) fn lock(&self) -> Result<MutexGuard<'_, World>, SimError> {
        self.world.lock().map_err(|_| SimError::Poisoned)
    }

    /// The simulated clock: it reads simulated time, which moves only when the world
    /// steps. Hand it to loops and filters instead of a wall clock.
    #[must_use]
    pub fn clock(&self) -> Arc<ManualClock> {
        Arc::clone(&self.clock)
    }

    /// Simulated time now.
    #[must_use]
    pub fn now(&self) -> Timestamp {
        tonav_hw::Clock::now(&*self.clock)
    }

    /// The physics time step.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn dt(&self) -> Result<TimeDelta, SimError> {
        Ok(self.lock()?.dt)
    }

    /// Advances one physics step.
    ///
    /// # Errors
    /// [`SimError::NonFinite`] / [`SimError::PhysicsFailed`] if the physics state broke
    /// (the world then refuses every further step).
    pub fn step(&self) -> Result<(), SimError> {
        self.lock()?.step()
    }

    /// Advances by `duration` (rounded down to whole steps).
    ///
    /// # Errors
    /// As [`Sim::step`].
    pub fn advance(&self, duration: TimeDelta) -> Result<(), SimError> {
        let end = self.now().saturating_add(duration);
        self.run_until(end)
    }

    /// Steps until simulated time reaches `t` (no step past it).
    ///
    /// # Errors
    /// As [`Sim::step`].
    pub fn run_until(&self, t: Timestamp) -> Result<(), SimError> {
        let mut w = self.lock()?;
        let dt = w.dt;
        while w.time.checked_add(dt).is_some_and(|next| next <= t) {
            w.step()?;
        }
        Ok(())
    }

    /// Runs a loop at `rate_hz` in simulated time: calls `step` with the current
    /// simulated time, then advances the world to the next tick, until `step` breaks
    /// (its value is returned) or simulated time reaches `until` (`None`). This is the
    /// simulator's stand-in for a wall-clock loop runner: the world never runs ahead of
    /// the loop, so the run is deterministic.
    ///
    /// ```no_run
    /// use core::ops::ControlFlow;
    /// use tonav_core::Timestamp;
    /// use tonav_hw::MobileBase;
    /// use tonav_sim::Sim;
    /// let sim = Sim::from_file("tonav-sim/scenarios/drawer.toml")?;
    /// let mut base = sim.base();
    /// let mut ticks = 0;
    /// let stopped = sim.run_at_rate(220.0, Timestamp::from_nanos(2_000_000_000), |_now| {
    ///     ticks += 1;
    ///     match base.read_odometry() {
    ///         Ok(odo) if odo.world_from_base.translation.x > 0.0 => ControlFlow::Break("far enough"),
    ///         _ => ControlFlow::Continue(()),
    ///     }
    /// })?;
    /// # let _ = stopped;
    /// # Ok::<(), tonav_sim::SimError>(())
    /// ```
    ///
    /// # Errors
    /// [`SimError::LimitExceeded`] for a rate that is not finite and in (0, 100 kHz];
    /// errors of stepping the world.
    pub fn run_at_rate<B>(
        &self,
        rate_hz: f64,
        until: Timestamp,
        mut step: impl FnMut(Timestamp) -> core::ops::ControlFlow<B>,
    ) -> Result<Option<B>, SimError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
            return Err(SimError::LimitExceeded {
                what: "loop rate (Hz)",
                value: rate_hz,
            });
        }
        // Absolute deadlines: each tick lands on the last physics step at or before
        // `start + k / rate`, so the average rate is exact and the jitter one step.
        let start = self.now();
        let period_s = 1.0 / rate_hz;
        let mut k: u64 = 0;
        while self.now() < until {
            if let core::ops::ControlFlow::Break(b) = step(self.now()) {
                return Ok(Some(b));
            }
            k += 1;
            let offset = TimeDelta::from_nanos((k as f64 * period_s * 1e9).round() as i64);
            let deadline = start.saturating_add(offset).min(until);
            let before = self.now();
            self.run_until(deadline)?;
            if self.now() == before {
                // A period shorter than the physics step: take one step anyway.
                self.step()?;
            }
        }
        Ok(None)
    }

    /// The task's current status (its success predicate is [`TaskStatus::is_success`]).
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn task_status(&self) -> Result<TaskStatus, SimError> {
        Ok(self.lock()?.task_status())
    }

    /// Ground truth for tests and reports (not visible to the robot's software).
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn ground_truth(&self) -> Result<GroundTruth, SimError> {
        let w = self.lock()?;
        Ok(GroundTruth {
            stamp: w.time,
            world_from_base: w.base.pose.to_pose3(),
            base_twist: w.base.twist,
            odometry_world_from_base: w.base.odom_pose.to_pose3(),
            base_collisions: w.base.collisions,
            arm_q_rad: w.arm.q_rad,
            arm_qd_rad_s: w.arm.qd_rad_s,
            arm_effort_nm: w.arm.effort_nm,
            tcp_world: w.arm.tcp_world(&w.physics).unwrap_or_else(Pose3::identity),
            target_world: w.task.target_pose(&w.physics),
            gripper_opening_m: w.arm.gripper_opening_m,
            task: w.task_status(),
            steps: w.steps,
        })
    }

    /// The fixed transform from the camera's optical frame to the base frame
    /// (`p_base = base_from_camera * p_camera`).
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn base_from_camera(&self) -> Result<Pose3, SimError> {
        Ok(self.lock()?.camera.base_from_camera)
    }

    /// The segmentation instances of the world; instance id `i + 1` is entry `i`
    /// (0 means "nothing hit").
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn instances(&self) -> Result<Vec<Instance>, SimError> {
        Ok(self.lock()?.instances.clone())
    }

    /// The instance id of the task target.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn target_instance(&self) -> Result<u16, SimError> {
        Ok(self.lock()?.target_instance)
    }

    /// The scenario the world was built from.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn scenario(&self) -> Result<Scenario, SimError> {
        Ok(self.lock()?.scenario.clone())
    }

    /// Moves the base to `pose` instantly (for tests and for starting a manipulation
    /// episode at the manipulation-ready pose); odometry is reset to it too.
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn teleport_base(&self, pose: &super::scenario::PlanarPose) -> Result<(), SimError> {
        let mut w = self.lock()?;
        let p = Planar::from_pose(pose);
        w.base.pose = p;
        w.base.odom_pose = p;
        w.base.twist = BaseTwist::ZERO;
        let body = w.base_body;
        if let Some(rb) = w.physics.bodies.get_mut(body) {
            rb.set_position(to_rapier(&p.to_pose3()), true);
        }
        Ok(())
    }
}

/// The true state of the world at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// Simulated time.
    pub stamp: Timestamp,
    /// True base pose.
    pub world_from_base: Pose3,
    /// True base velocity in the base frame.
    pub base_twist: BaseTwist,
    /// What odometry believes.
    pub odometry_world_from_base: Pose3,
    /// Steps in which the base was stopped by a collision.
    pub base_collisions: u64,
    /// True joint positions, rad.
    pub arm_q_rad: tonav_core::JointVector<PIPER_ARM_JOINTS>,
    /// True joint velocities, rad/s.
    pub arm_qd_rad_s: tonav_core::JointVector<PIPER_ARM_JOINTS>,
    /// Joint torques the drivers applied in the last step, N·m.
    pub arm_effort_nm: tonav_core::JointVector<PIPER_ARM_JOINTS>,
    /// World pose of the tool centre point.
    pub tcp_world: Pose3,
    /// World pose of the task target's body.
    pub target_world: Option<Pose3>,
    /// Gripper opening, m.
    pub gripper_opening_m: f64,
    /// The task's status.
    pub task: TaskStatus,
    /// Physics steps taken.
    pub steps: u64,
}
