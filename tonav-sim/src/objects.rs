//! The three articulated task objects and their success predicates.

use rapier3d::prelude::*;
use tonav_core::Pose3;
use tonav_core::nalgebra::{Translation3, UnitQuaternion, Vector3};

use super::convert::{from_rapier, to_rapier, vector_from_rapier};
use super::scenario::{DrawerConfig, LampConfig, TaskConfig, TaskKind, ToiletLidConfig};

/// How far a task has come, and whether it succeeded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TaskStatus {
    /// The drawer's opening, m; success once `opening_m <= tolerance_m`.
    Drawer {
        /// Current opening, m (0 = closed).
        opening_m: f64,
        /// Success tolerance, m.
        tolerance_m: f64,
    },
    /// The lamp; success once it is on.
    Lamp {
        /// Whether the lamp is on.
        on: bool,
        /// How far the button is pressed in, m.
        button_depth_m: f64,
        /// How many times the lamp has toggled.
        toggles: u32,
    },
    /// The lid's hinge angle, rad; success once `angle_rad <= tolerance_rad`.
    ToiletLid {
        /// Current angle, rad (0 = closed).
        angle_rad: f64,
        /// Success tolerance, rad.
        tolerance_rad: f64,
    },
}

impl TaskStatus {
    /// The task's success predicate: drawer opening within its tolerance of closed,
    /// lamp on, lid angle within its tolerance of closed.
    #[must_use]
    pub fn is_success(&self) -> bool {
        match *self {
            Self::Drawer {
                opening_m,
                tolerance_m,
            } => opening_m <= tolerance_m,
            Self::Lamp { on, .. } => on,
            Self::ToiletLid {
                angle_rad,
                tolerance_rad,
            } => angle_rad <= tolerance_rad,
        }
    }
}

/// A collider to create for an object part: shape, pose in its body, instance.
pub(crate) struct Part {
    pub(crate) shape: SharedShape,
    pub(crate) pose: Pose,
    pub(crate) instance: u16,
}

/// Which instance (segmentation id) each part of the object gets.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ObjectIds {
    /// The task target (drawer, button, lid).
    pub(crate) target: u16,
    /// The fixed carcass (cabinet, lamp base, bowl).
    pub(crate) fixture: u16,
    /// A secondary part (lamp bulb, lamp table).
    pub(crate) extra: u16,
    /// Another secondary part (the lamp's table).
    pub(crate) extra2: u16,
}

/// The task object in the world.
pub(crate) enum TaskObject {
    Drawer {
        body: RigidBodyHandle,
        closed_world: Pose3,
        cfg: DrawerConfig,
    },
    Lamp {
        button: RigidBodyHandle,
        rest_world: Pose3,
        cfg: LampConfig,
        on: bool,
        armed: bool,
        toggles: u32,
    },
    ToiletLid {
        lid: RigidBodyHandle,
        hinge_world: Pose3,
        cfg: ToiletLidConfig,
    },
}

fn cuboid(h: [f64; 3]) -> SharedShape {
    SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32)
}

fn at(x: f64, y: f64, z: f64) -> Pose {
    Pose::from_translation(Vector::new(x as f32, y as f32, z as f32))
}

fn add_parts(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    parts: Vec<Part>,
) -> Vec<ColliderHandle> {
    parts
        .into_iter()
        .map(|p| {
            let c = ColliderBuilder::new(p.shape)
                .position(p.pose)
                .friction(0.7)
                .user_data(u128::from(p.instance))
                .build();
            world.insert_collider(c, Some(body))
        })
        .collect()
}

impl TaskObject {
    /// Builds the task object of `task` in `world`. Returns the object and the handles
    /// of its colliders (all of them obstacles for the base).
    pub(crate) fn build(
        world: &mut PhysicsWorld,
        task: &TaskConfig,
        ids: ObjectIds,
    ) -> (Self, Vec<ColliderHandle>) {
        let world_from_obj = task.pose.to_pose3();
        let obj_pose = to_rapier(&world_from_obj);
        let fixed = world.insert_body(RigidBodyBuilder::fixed().pose(obj_pose).build());
        let mut colliders = Vec::new();
        let object = match task.kind {
            TaskKind::Drawer => {
                let d = task.drawer.clone();
                let [cd, cw, ch] = d.cabinet_size_m;
                colliders.extend(add_parts(
                    world,
                    fixed,
                    vec![Part {
                        shape: cuboid([cd / 2.0, cw / 2.0, ch / 2.0]),
                        pose: at(-cd / 2.0, 0.0, ch / 2.0),
                        instance: ids.fixture,
                    }],
                ));
                // The drawer box: its front sits 5 mm proud of the cabinet when closed.
                let depth = cd - 0.04;
                let [fw, fh] = d.front_size_m;
                let closed_center = Translation3::new(-depth / 2.0 + 0.005, 0.0, d.drawer_height_m);
                let closed_world = world_from_obj * closed_center;
                let start = closed_world * Translation3::new(d.initial_opening_m, 0.0, 0.0);
                let body = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(to_rapier(&start))
                        .additional_mass(d.mass_kg as f32)
                        .linear_damping((d.damping_n_s_m / d.mass_kg) as f32)
                        .build(),
                );
                colliders.extend(add_parts(
                    world,
                    body,
                    vec![
                        Part {
                            shape: cuboid([depth / 2.0, fw / 2.0, fh / 2.0]),
                            pose: Pose::IDENTITY,
                            instance: ids.target,
                        },
                        Part {
                            shape: cuboid([0.012, fw / 5.0, 0.012]),
                            pose: at(depth / 2.0 + 0.012, 0.0, 0.0),
                            instance: ids.target,
                        },
                    ],
                ));
                for c in colliders.iter().skip(1) {
                    if let Some(c) = world.colliders.get_mut(*c) {
                        c.set_density(0.0);
                    }
                }
                // Coulomb friction: a velocity motor toward 0 that saturates at the
                // friction force (linear below 1 cm/s).
                let joint = PrismaticJointBuilder::new(Vector::X)
                    .local_anchor1(Vector::new(
                        closed_center.x as f32,
                        0.0,
                        closed_center.z as f32,
                    ))
                    .local_anchor2(Vector::ZERO)
                    .limits([0.0, d.travel_m as f32])
                    .motor_model(MotorModel::ForceBased)
                    .motor_velocity(0.0, (d.friction_n / 0.01) as f32)
                    .motor_max_force(d.friction_n as f32)
                    .contacts_enabled(false);
                world.insert_impulse_joint(fixed, body, joint);
                Self::Drawer {
                    body,
                    closed_world,
                    cfg: d,
                }
            }
            TaskKind::Lamp => {
                let l = task.lamp.clone();
                let [bd, bw, bh] = l.base_size_m;
                let mut parts = vec![
                    Part {
                        shape: cuboid([bd / 2.0, bw / 2.0, bh / 2.0]),
                        pose: at(-bd / 2.0, 0.0, l.base_elevation_m + bh / 2.0),
                        instance: ids.fixture,
                    },
                    Part {
                        shape: SharedShape::ball(0.09),
                        pose: at(-bd / 2.0, 0.0, l.base_elevation_m + bh + 0.12),
                        instance: ids.extra,
                    },
                ];
                if l.base_elevation_m > 0.0 {
                    let e = l.base_elevation_m;
                    parts.push(Part {
                        shape: cuboid([0.3, 0.4, e / 2.0]),
                        pose: at(-0.3 + 0.02, 0.0, e / 2.0),
                        instance: ids.extra2,
                    });
                }
                colliders.extend(add_parts(world, fixed, parts));
                let [hx, hy, hz] = l.button_half_m;
                let rest = Translation3::new(hx, 0.0, l.button_height_m);
                let rest_world = world_from_obj * rest;
                let button = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(to_rapier(&rest_world))
                        .additional_mass(l.mass_kg as f32)
                        .build(),
                );
                let c = add_parts(
                    world,
                    button,
                    vec![Part {
                        shape: cuboid([hx, hy, hz]),
                        pose: Pose::IDENTITY,
                        instance: ids.target,
                    }],
                );
                for h in &c {
                    if let Some(c) = world.colliders.get_mut(*h) {
                        c.set_density(0.0);
                    }
                }
                colliders.extend(c);
                // Pressing moves the button along the object's -x; a spring returns it.
                let joint = PrismaticJointBuilder::new(-Vector::X)
                    .local_anchor1(Vector::new(rest.x as f32, 0.0, rest.z as f32))
                    .local_anchor2(Vector::ZERO)
                    .limits([0.0, l.travel_m as f32])
                    .motor_model(MotorModel::ForceBased)
                    .motor_position(0.0, l.spring_n_m as f32, 2.0)
                    .motor_max_force(100.0)
                    .contacts_enabled(false);
                world.insert_impulse_joint(fixed, button, joint);
                let on = l.initially_on;
                Self::Lamp {
                    button,
                    rest_world,
                    cfg: l,
                    on,
                    armed: true,
                    toggles: 0,
                }
            }
            TaskKind::ToiletLid => {
                let l = task.toilet_lid.clone();
                let [bx, by, bz] = l.bowl_size_m;
                colliders.extend(add_parts(
                    world,
                    fixed,
                    vec![Part {
                        shape: cuboid([bx / 2.0, by / 2.0, bz / 2.0]),
                        pose: at(-bx / 2.0, 0.0, bz / 2.0),
                        instance: ids.fixture,
                    }],
                ));
                let [len, width, thick] = l.lid_size_m;
                // The hinge runs along the object's x across the back (-y) of the bowl.
                let hinge = Translation3::new(-bx / 2.0, -by / 2.0 + 0.04, bz + thick / 2.0);
                let hinge_world = world_from_obj * hinge;
                let open = hinge_world
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), l.initial_angle_rad);
                let lid =
                    world.insert_body(RigidBodyBuilder::dynamic().pose(to_rapier(&open)).build());
                let c = add_parts(
                    world,
                    lid,
                    vec![Part {
                        shape: cuboid([width / 2.0, len / 2.0, thick / 2.0]),
                        pose: at(0.0, len / 2.0, 0.0),
                        instance: ids.target,
                    }],
                );
                let volume = len * width * thick;
                for h in &c {
                    if let Some(c) = world.colliders.get_mut(*h) {
                        c.set_density((l.mass_kg / volume) as f32);
                    }
                }
                colliders.extend(c);
                let joint = RevoluteJointBuilder::new(Vector::X)
                    .local_anchor1(Vector::new(hinge.x as f32, hinge.y as f32, hinge.z as f32))
                    .local_anchor2(Vector::ZERO)
                    .limits([0.0, l.max_angle_rad as f32])
                    .motor_model(MotorModel::ForceBased)
                    .motor_velocity(0.0, l.hinge_damping_nm_s_rad as f32)
                    .motor_max_force(1000.0)
                    .contacts_enabled(false);
                world.insert_impulse_joint(fixed, lid, joint);
                Self::ToiletLid {
                    lid,
                    hinge_world,
                    cfg: l,
                }
            }
        };
        (object, colliders)
    }

    /// The task's current status.
    pub(crate) fn status(&self, world: &PhysicsWorld) -> TaskStatus {
        match self {
            Self::Drawer {
                body,
                closed_world,
                cfg,
            } => {
                let opening_m = world.bodies.get(*body).map_or(f64::NAN, |rb| {
                    let p = from_rapier(rb.position());
                    let axis = closed_world.rotation * Vector3::x();
                    (p.translation.vector - closed_world.translation.vector).dot(&axis)
                });
                TaskStatus::Drawer {
                    opening_m,
                    tolerance_m: cfg.closed_tolerance_m,
                }
            }
            Self::Lamp { on, toggles, .. } => TaskStatus::Lamp {
                on: *on,
                button_depth_m: self.button_depth(world),
                toggles: *toggles,
            },
            Self::ToiletLid {
                lid,
                hinge_world,
                cfg,
            } => {
                let angle_rad = world.bodies.get(*lid).map_or(f64::NAN, |rb| {
                    let y_lid = vector_from_rapier(rb.rotation() * Vector::Y);
                    let y = hinge_world.rotation * Vector3::y();
                    let z = hinge_world.rotation * Vector3::z();
                    y_lid.dot(&z).atan2(y_lid.dot(&y))
                });
                TaskStatus::ToiletLid {
                    angle_rad,
                    tolerance_rad: cfg.closed_tolerance_rad,
                }
            }
        }
    }

    fn button_depth(&self, world: &PhysicsWorld) -> f64 {
        match self {
            Self::Lamp {
                button, rest_world, ..
            } => world.bodies.get(*button).map_or(0.0, |rb| {
                let p = from_rapier(rb.position());
                let push = rest_world.rotation * -Vector3::x();
                (p.translation.vector - rest_world.translation.vector).dot(&push)
            }),
            _ => 0.0,
        }
    }

    /// Updates discrete state after a physics step (the lamp's toggle).
    pub(crate) fn after_step(&mut self, world: &PhysicsWorld) {
        let depth = self.button_depth(world);
        if let Self::Lamp {
            cfg,
            on,
            armed,
            toggles,
            ..
        } = self
        {
            if *armed && depth >= cfg.toggle_depth_m {
                *on = !*on;
                *armed = false;
                *toggles += 1;
            } else if !*armed && depth <= cfg.release_depth_m {
                *armed = true;
            }
        }
    }

    /// `true` if the lamp exists and is on.
    pub(crate) fn lamp_on(&self) -> bool {
        matches!(self, Self::Lamp { on: true, .. })
    }

    /// The target body's world pose.
    pub(crate) fn target_pose(&self, world: &PhysicsWorld) -> Option<Pose3> {
        let h = match self {
            Self::Drawer { body, .. } => *body,
            Self::Lamp { button, .. } => *button,
            Self::ToiletLid { lid, .. } => *lid,
        };
        world.bodies.get(h).map(|rb| from_rapier(rb.position()))
    }
}
