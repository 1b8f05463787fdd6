//! A scripted expert for the three manipulation tasks and the randomisation of its
//! episodes, for recording demonstrations that a policy has to look at the image to
//! imitate.
//!
//! # The expert
//! [`ExpertPlanner::new`] takes a scenario as written (its demonstration's joint
//! waypoints, made for its `manipulation.ready_pose`) and turns every waypoint after the
//! first into a tool-centre-point pose in the frame of the task's articulation
//! ([`task_frames`], from the object's pose and its joint geometry): the drawer's slide
//! at the closed position, the lamp switch's rest position, the toilet lid's hinge. Each
//! task has a *contact index*: the waypoints before it approach the moving part (the
//! open drawer's front, the open lid), so they are kept relative to that part where it
//! actually is (the drawn opening, the drawn lid angle); the waypoints from it on push
//! along the joint's motion (past the drawer's closed position, into the switch, the
//! sweep that rotates the lid about its hinge) and retreat, so they are kept relative
//! to the joint's fixed frame.
//!
//! [`ExpertPlanner::trajectory`] then reads the privileged state of a world (the base's
//! *actual* pose, the object's pose and joint state) and solves each waypoint by inverse
//! kinematics ([`piper_inverse_kinematics`], seeded with the scenario's joint waypoint
//! and then the previous solution) in the arm base frame of that base pose, giving a
//! [`JointTrajectory`] with the scenario's timing. A waypoint whose exact pose a joint
//! limit keeps out of reach takes the nearest pose within the limits if that misses by
//! at most [`ACCEPTED_MISS_M`] / [`ACCEPTED_MISS_RAD`] ([`VIA_MISS_FACTOR`] times that
//! for via points of the reach); otherwise the episode has no trajectory. The first
//! waypoint (the folded arm the episode starts in) is kept in joint space, and so is,
//! relative to its nearest solved waypoint, every waypoint the scenario puts within
//! [`LIMIT_BOUND_RAD`] of a joint limit (the drawer's and the lamp's reach with the elbow
//! straight, the lid's approach with joint 5 at its limit): solved by IK, the arm at the
//! edge of its workspace reached a moved target with its wrist, in a posture that
//! changed from draw to draw. Where a segment of the plan asks for more than
//! [`EXPERT_VELOCITY_FRACTION`] of the joint velocity limits, that segment is played
//! slower ([`JointTrajectory::within_velocity`]).
//!
//! # Randomisation
//! [`randomize`] draws, from an episode seed (reproducibly), the object's pose offset
//! and parameters and the base's offset from the manipulation-ready pose within
//! [`RandomizationRanges`], and returns the changed scenario with what was drawn
//! ([`EpisodeParams`]). The base offset ranges are the approach-end distribution of the
//! mission (`scripts/approach_end_distribution.sh`, see
//! [`RandomizationRanges::for_task`]).

use tonav_core::nalgebra::{Translation3, UnitQuaternion, Vector3};
use tonav_core::{JointVector, PIPER_ARM_JOINTS, Pose3};

use super::arm::piper_forward_kinematics;
use super::ik::{IkConfig, IkError, clamp, piper_inverse_kinematics};
use super::rng::SimRng;
use super::scenario::{PlanarPose, Scenario, TaskKind, Waypoint};
use super::trajectory::JointTrajectory;

/// The share of the joint velocity limits the expert's trajectory keeps to (60 %): where
/// its IK asks for more, the segments that do are played slower. A policy
/// trained on it then has room to overshoot before the chunk executor's velocity check
/// (the limits themselves) refuses its chunks: a policy trained on a toilet-lid expert
/// at 90 % of the limits had 59 % of its chunks refused for steps above them. The
/// drawer's and the lamp's experts peak near 55 % and are not slowed.
pub const EXPERT_VELOCITY_FRACTION: f64 = 0.6;
use super::{SimError, TaskStatus};

/// Why the expert has no trajectory.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExpertError {
    /// The scenario's demonstration is too short for the task's contact index.
    #[error(
        "the scenario's demonstration makes {found} moves (waypoints that change the joints); the {task:?} expert needs at least {needed}"
    )]
    TooFewWaypoints {
        /// The task.
        task: TaskKind,
        /// Moves in the scenario's demonstration (holds not counted).
        found: usize,
        /// Moves needed.
        needed: usize,
    },
    /// A waypoint is out of the arm's reach from the actual base pose.
    #[error("waypoint {index} is out of reach from the base pose: {source}")]
    Unreachable {
        /// Index of the waypoint in the scenario's demonstration.
        index: usize,
        /// The inverse kinematics' error.
        source: IkError,
    },
    /// The world failed to report its state, or its task is not the planner's.
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
}

/// Where the task's articulation is, in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskFrames {
    /// The joint's fixed frame: the drawer's centre at the closed position (slide along
    /// its `+x`, opening toward the room), the switch's centre at rest (pressed along
    /// `-x`), the lid's hinge (axis `x`, closed lid along `+y`).
    pub joint: Pose3,
    /// The moving part where it is now: the drawer frame moved out by its opening, the
    /// switch at rest, the hinge frame turned about its `x` by the lid's angle.
    pub part: Pose3,
}

/// The task frames of `scenario`'s object for its joint state `status` (from the same
/// geometry that builds the object in the world): privileged state no robot sensor
/// gives.
#[must_use]
pub fn task_frames(scenario: &Scenario, status: &TaskStatus) -> TaskFrames {
    let world_from_obj = scenario.task.pose.to_pose3();
    match scenario.task.kind {
        TaskKind::Drawer => {
            let d = &scenario.task.drawer;
            let depth = d.cabinet_size_m[0] - 0.04;
            let joint =
                world_from_obj * Translation3::new(-depth / 2.0 + 0.005, 0.0, d.drawer_height_m);
            let opening = match status {
                TaskStatus::Drawer { opening_m, .. } => *opening_m,
                _ => d.initial_opening_m,
            };
            TaskFrames {
                joint,
                part: joint * Translation3::new(opening, 0.0, 0.0),
            }
        }
        TaskKind::Lamp => {
            let l = &scenario.task.lamp;
            let joint =
                world_from_obj * Translation3::new(l.button_half_m[0], 0.0, l.button_height_m);
            TaskFrames { joint, part: joint }
        }
        TaskKind::ToiletLid => {
            let l = &scenario.task.toilet_lid;
            let [bx, by, bz] = l.bowl_size_m;
            let joint = world_from_obj
                * Translation3::new(-bx / 2.0, -by / 2.0 + 0.04, bz + l.lid_size_m[2] / 2.0);
            let angle = match status {
                TaskStatus::ToiletLid { angle_rad, .. } => *angle_rad,
                _ => l.initial_angle_rad,
            };
            TaskFrames {
                joint,
                part: joint * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle),
            }
        }
    }
}

/// The first demonstration waypoint that pushes along the joint's motion (see the module
/// docs), counted in moves (a waypoint that repeats the one before, a hold, does not
/// count): the drawer's push past closed (the 3rd move), the switch press (the lamp
/// never moves before contact, so the 1st), the lid sweep (the 4th: the 3rd lowers the
/// tool behind the open lid, relative to the lid). [`contact_waypoint`] finds it in a
/// scenario's list.
#[must_use]
pub fn contact_index(task: TaskKind) -> usize {
    match task {
        TaskKind::Drawer => 3,
        TaskKind::Lamp => 1,
        TaskKind::ToiletLid => 4,
    }
}

/// The index in `waypoints` of the task's [`contact_index`]-th move, holds skipped: the
/// same waypoint whether or not the demonstration pauses on its way there (the toilet
/// lid's scenario held still behind the lid for 0.5 s until this version). Also the
/// number of moves in `waypoints` when it has fewer (`Err`).
///
/// ```
/// use tonav_sim::Waypoint;
/// use tonav_sim::expert::contact_waypoint;
/// use tonav_sim::scenario::TaskKind;
/// let w = |t_s: f64, q0: f64| Waypoint { t_s, q_rad: [q0, 0.0, 0.0, 0.0, 0.0, 0.0], gripper_m: 0.0 };
/// let moves = [w(0.0, 0.0), w(1.0, 1.0), w(2.0, 2.0), w(3.0, 3.0), w(4.0, 4.0)];
/// assert_eq!(contact_waypoint(TaskKind::ToiletLid, &moves), Ok(4));
/// let paused = [w(0.0, 0.0), w(1.0, 1.0), w(2.0, 2.0), w(2.5, 2.0), w(3.0, 3.0), w(4.0, 4.0)];
/// assert_eq!(contact_waypoint(TaskKind::ToiletLid, &paused), Ok(5));
/// assert_eq!(contact_waypoint(TaskKind::ToiletLid, &paused[..4]), Err(2));
/// ```
///
/// # Errors
/// The number of moves, when there are fewer than [`contact_index`].
pub fn contact_waypoint(task: TaskKind, waypoints: &[Waypoint]) -> Result<usize, usize> {
    let mut moves = 0;
    for (i, pair) in waypoints.windows(2).enumerate() {
        if pair[1].q_rad != pair[0].q_rad {
            moves += 1;
            if moves == contact_index(task) {
                return Ok(i + 1);
            }
        }
    }
    Err(moves)
}

/// The largest TCP position miss of a waypoint the expert accepts when a joint limit
/// keeps the exact pose out of reach, m.
pub const ACCEPTED_MISS_M: f64 = 0.025;
/// The largest orientation miss accepted with it, rad.
pub const ACCEPTED_MISS_RAD: f64 = 0.25;
/// A scenario waypoint with a joint this close to a limit (rad) is not solved by IK
/// for a moved object: it keeps the scenario's joints relative to its nearest solved
/// waypoint (see [`ExpertPlanner::trajectory_from`]).
pub const LIMIT_BOUND_RAD: f64 = 0.05;
/// How many times [`ACCEPTED_MISS_M`] and [`ACCEPTED_MISS_RAD`] a via point of the reach
/// (a waypoint before the one just ahead of contact) may miss by.
pub const VIA_MISS_FACTOR: f64 = 2.5;

/// The world pose of the arm's base frame for the base at `world_from_base`.
fn arm_base(scenario: &Scenario, world_from_base: &Pose3) -> Pose3 {
    let [x, y, z] = scenario.robot.arm.mount_m;
    world_from_base * Translation3::new(x, y, z)
}

/// The expert's task-space plan, made once per scenario (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct ExpertPlanner {
    task: TaskKind,
    waypoints: Vec<Waypoint>,
    /// Index of the contact waypoint in `waypoints` ([`contact_waypoint`]).
    contact: usize,
    /// TCP pose of each waypoint in its reference frame (the moving part's before the
    /// contact waypoint, the joint's from it on).
    tcp_in_frame: Vec<Pose3>,
    ik: IkConfig,
}

impl ExpertPlanner {
    /// The plan of `scenario` as written: its demonstration's waypoints at its
    /// manipulation-ready pose with its object parameters, in the task frames.
    ///
    /// # Errors
    /// [`ExpertError::TooFewWaypoints`] when the demonstration has fewer moves than the
    /// task's [`contact_index`].
    pub fn new(scenario: &Scenario) -> Result<Self, ExpertError> {
        let task = scenario.task.kind;
        let waypoints = scenario.manipulation.waypoints.clone();
        let contact =
            contact_waypoint(task, &waypoints).map_err(|moves| ExpertError::TooFewWaypoints {
                task,
                found: moves,
                needed: contact_index(task),
            })?;
        let status = initial_status(scenario);
        let frames = task_frames(scenario, &status);
        let base = arm_base(scenario, &scenario.manipulation.ready_pose.to_pose3());
        let tcp_in_frame = waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let tcp = base * piper_forward_kinematics(&JointVector::from(w.q_rad))[6];
                let frame = if i < contact {
                    frames.part
                } else {
                    frames.joint
                };
                frame.inverse() * tcp
            })
            .collect();
        Ok(Self {
            task,
            waypoints,
            contact,
            tcp_in_frame,
            ik: IkConfig::default(),
        })
    }

    /// The expert's joint trajectory for a world built from (a randomised version of)
    /// the planner's scenario, from its base's actual pose and its object's actual pose
    /// and joint state.
    ///
    /// # Errors
    /// [`ExpertError::Unreachable`] for a waypoint the arm cannot reach from there;
    /// [`ExpertError::Sim`] when the world fails to report or holds another task.
    pub fn trajectory(&self, sim: &super::Sim) -> Result<JointTrajectory, ExpertError> {
        let scenario = sim.scenario()?;
        if scenario.task.kind != self.task {
            return Err(ExpertError::Sim(SimError::InvalidScenario {
                field: "task.kind".into(),
                reason: format!("the expert was planned for {:?}", self.task),
            }));
        }
        let truth = sim.ground_truth()?;
        self.trajectory_from(
            &scenario,
            &truth.world_from_base,
            &settled(&scenario, &truth.task),
        )
    }

    /// Waypoint `index`'s joints for the arm-base `target`: by IK from the scenario's
    /// joints, else from the previous waypoint's; a pose a joint limit keeps out of
    /// reach by little gives the nearest within the limits.
    fn solve(
        &self,
        index: usize,
        target: &Pose3,
        w: &Waypoint,
        previous: Option<JointVector<PIPER_ARM_JOINTS>>,
    ) -> Result<JointVector<PIPER_ARM_JOINTS>, ExpertError> {
        let seed = JointVector::from(w.q_rad);
        let solved =
            piper_inverse_kinematics(target, &seed, &self.ik).or_else(|e| match previous {
                Some(p) => piper_inverse_kinematics(target, &p, &self.ik),
                None => Err(e),
            });
        match solved {
            Ok(q) => Ok(q),
            // The pushes go 5-6 cm past the surfaces, so a short miss still makes
            // contact.
            Err(IkError::Unreachable {
                position_error_m,
                orientation_error_rad,
                best_q_rad,
            }) if self.miss_accepted(index, position_error_m, orientation_error_rad) => {
                Ok(JointVector::from(best_q_rad))
            }
            Err(source) => Err(ExpertError::Unreachable { index, source }),
        }
    }

    /// Whether waypoint `index` may miss its pose by this much. Via points of the reach
    /// (before the stand-off just ahead of contact) only shape the path, so they may
    /// miss by more.
    fn miss_accepted(&self, index: usize, position_m: f64, orientation_rad: f64) -> bool {
        let via = index + 1 < self.contact;
        let k = if via { VIA_MISS_FACTOR } else { 1.0 };
        position_m <= k * ACCEPTED_MISS_M && orientation_rad <= k * ACCEPTED_MISS_RAD
    }

    /// As [`ExpertPlanner::trajectory`] for a world of `scenario` not built yet: the
    /// base at `world_from_base` and the object as it starts (a lid open past vertical
    /// on its stop). `tonav eval` gives a policy the time this takes.
    ///
    /// # Errors
    /// [`ExpertError::Unreachable`].
    pub fn trajectory_at_start(
        &self,
        scenario: &Scenario,
        world_from_base: &Pose3,
    ) -> Result<JointTrajectory, ExpertError> {
        self.trajectory_from(scenario, world_from_base, &initial_status(scenario))
    }

    /// As [`ExpertPlanner::trajectory`], from a scenario, a base pose and a joint
    /// state given directly.
    ///
    /// # Errors
    /// [`ExpertError::Unreachable`].
    pub fn trajectory_from(
        &self,
        scenario: &Scenario,
        world_from_base: &Pose3,
        status: &TaskStatus,
    ) -> Result<JointTrajectory, ExpertError> {
        let frames = task_frames(scenario, status);
        let base_inv = arm_base(scenario, world_from_base).inverse();
        let limits = tonav_core::JointLimits::piper();
        let bound = |w: &Waypoint| {
            (0..PIPER_ARM_JOINTS).any(|k| {
                w.q_rad[k] - limits.position_min_rad()[k] < LIMIT_BOUND_RAD
                    || limits.position_max_rad()[k] - w.q_rad[k] < LIMIT_BOUND_RAD
            })
        };
        // Waypoints 1.. not at a joint limit in the scenario, by IK; the start as it is.
        let mut solved: Vec<Option<JointVector<PIPER_ARM_JOINTS>>> = Vec::new();
        let mut previous: Option<JointVector<PIPER_ARM_JOINTS>> = None;
        for (i, (w, tcp)) in self.waypoints.iter().zip(&self.tcp_in_frame).enumerate() {
            if i == 0 {
                solved.push(Some(JointVector::from(w.q_rad)));
                continue;
            }
            if bound(w) {
                solved.push(None);
                continue;
            }
            let frame = if i < self.contact {
                frames.part
            } else {
                frames.joint
            };
            let q = self.solve(i, &(base_inv * frame * tcp), w, previous)?;
            previous = Some(q);
            solved.push(Some(q));
        }
        // A waypoint at a joint limit in the scenario (the lamp's and the drawer's
        // reach, the elbow straight) keeps the scenario's joints relative to the nearest
        // solved waypoint after it (else before it): by IK, the arm at the edge of its
        // workspace reached a moved target with its wrist, in a posture that changed
        // from draw to draw (joint 1 within ±0.85 rad of the scenario's at the lamp's
        // stand-off), which no policy could learn from what it sees.
        let nominal = |j: usize| JointVector::from(self.waypoints[j].q_rad);
        let mut out = Vec::with_capacity(self.waypoints.len());
        for (i, w) in self.waypoints.iter().enumerate() {
            let q = match solved[i] {
                Some(q) => q,
                None => {
                    // The start (waypoint 0) is never the reference: it is not solved.
                    let nearest = (i + 1..solved.len())
                        .chain((1..i).rev())
                        .find_map(|j| solved[j].map(|qj| (j, qj)));
                    match nearest {
                        Some((j, qj)) => clamp(&(nominal(i) + (qj - nominal(j))), &limits),
                        None => nominal(i),
                    }
                }
            };
            out.push(Waypoint {
                t_s: w.t_s,
                q_rad: core::array::from_fn(|k| q[k]),
                gripper_m: w.gripper_m,
            });
        }
        let trajectory = JointTrajectory::new(out).ok_or_else(|| {
            ExpertError::Sim(SimError::InvalidScenario {
                field: "manipulation.waypoints".into(),
                reason: "times are not strictly increasing".into(),
            })
        })?;
        // The IK of a moved object can ask for more than the scenario's timing allows;
        // a policy learned from a trajectory at the velocity limits overshoots them and
        // the chunk executor refuses its chunks. Only the segments that ask for more are
        // slowed: played uniformly slower, a lid plan of 9 s took 17-33 s, its
        // near-still stretches as long as a chunk.
        Ok(trajectory.within_velocity(limits.velocity_max_rad_s(), EXPERT_VELOCITY_FRACTION))
    }
}

/// The joint state a freshly built world of `scenario` starts in (the drawer at its
/// initial opening; the lid resting on its stop when it starts past vertical).
fn initial_status(scenario: &Scenario) -> TaskStatus {
    match scenario.task.kind {
        TaskKind::Drawer => TaskStatus::Drawer {
            opening_m: scenario.task.drawer.initial_opening_m,
            tolerance_m: scenario.task.drawer.closed_tolerance_m,
        },
        TaskKind::Lamp => TaskStatus::Lamp {
            on: scenario.task.lamp.initially_on,
            button_depth_m: 0.0,
            toggles: 0,
        },
        TaskKind::ToiletLid => {
            let l = &scenario.task.toilet_lid;
            let angle = if l.initial_angle_rad > core::f64::consts::FRAC_PI_2 {
                l.max_angle_rad
            } else {
                l.initial_angle_rad
            };
            TaskStatus::ToiletLid {
                angle_rad: angle,
                tolerance_rad: l.closed_tolerance_rad,
            }
        }
    }
}

/// `status` as the object will rest before the arm reaches it: a lid open past vertical
/// falls back onto its stop.
fn settled(scenario: &Scenario, status: &TaskStatus) -> TaskStatus {
    match *status {
        TaskStatus::ToiletLid {
            angle_rad,
            tolerance_rad,
        } if angle_rad > core::f64::consts::FRAC_PI_2 => TaskStatus::ToiletLid {
            angle_rad: scenario.task.toilet_lid.max_angle_rad,
            tolerance_rad,
        },
        other => other,
    }
}

/// A closed interval `[min, max]` to draw uniformly from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Interval {
    /// `[min, max]`.
    #[must_use]
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// `[-half, half]`.
    #[must_use]
    pub const fn symmetric(half: f64) -> Self {
        Self {
            min: -half,
            max: half,
        }
    }

    /// `[mean - k std, mean + k std]`.
    #[must_use]
    pub fn around(mean: f64, std: f64, k: f64) -> Self {
        Self {
            min: mean - k * std,
            max: mean + k * std,
        }
    }

    fn draw(&self, rng: &mut SimRng) -> f64 {
        if self.max > self.min {
            rng.uniform_in(self.min, self.max)
        } else {
            self.min
        }
    }

    fn check(&self, what: &str) -> Result<(), SimError> {
        if self.min.is_finite() && self.max.is_finite() && self.min <= self.max {
            Ok(())
        } else {
            Err(SimError::InvalidScenario {
                field: format!("randomization.{what}"),
                reason: format!("[{}, {}] is not a finite interval", self.min, self.max),
            })
        }
    }
}

/// What [`randomize`] varies, and within which ranges. Offsets of the object are in its
/// own frame (`x` out of its front toward the robot, `y` to its left); the base offset is
/// in the frame of the (moved) manipulation-ready pose, with the mission report's signs
/// (`stand_off`: along the ready heading, positive closer to the target; `lateral`:
/// positive to the left; `yaw`: positive counter-clockwise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomizationRanges {
    /// Base offset along the ready heading, m.
    pub stand_off_m: Interval,
    /// Base offset across the ready heading, m.
    pub lateral_m: Interval,
    /// Base heading offset, rad.
    pub yaw_rad: Interval,
    /// Object offset along its `x` (toward the robot; never into the wall behind), m.
    pub object_x_m: Interval,
    /// Object offset along its `y`, m.
    pub object_y_m: Interval,
    /// Object heading offset, rad.
    pub object_yaw_rad: Interval,
    /// Drawer opening at the start, m (drawer task).
    pub drawer_opening_m: Interval,
    /// Drawer height offset, m (drawer task).
    pub drawer_height_m: Interval,
    /// Switch height offset, m (lamp task).
    pub button_height_m: Interval,
    /// The open lid's stop angle (it rests there), rad (toilet-lid task).
    pub lid_angle_rad: Interval,
}

impl RandomizationRanges {
    /// No randomisation at all: every interval is `[0, 0]` (offsets) or the scenario's
    /// value (parameters), so [`randomize`] returns the scenario as written.
    #[must_use]
    pub fn none(scenario: &Scenario) -> Self {
        let z = Interval::new(0.0, 0.0);
        let opening = scenario.task.drawer.initial_opening_m;
        let lid = scenario.task.toilet_lid.max_angle_rad;
        Self {
            stand_off_m: z,
            lateral_m: z,
            yaw_rad: z,
            object_x_m: z,
            object_y_m: z,
            object_yaw_rad: z,
            drawer_opening_m: Interval::new(opening, opening),
            drawer_height_m: z,
            button_height_m: z,
            lid_angle_rad: Interval::new(lid, lid),
        }
    }

    /// The documented ranges for `scenario`'s task. The base offsets are the mean ± 2
    /// standard deviations of where the mission's approach ended, measured over 20
    /// seeds per task (`scripts/approach_end_distribution.sh`,
    /// `scripts/approach_end_summary.csv`, 20/20 missions successful per task), widened
    /// to at least ±1.5 cm and ±1.5°: the simulated approach, without faults, ends
    /// within a few millimetres of its (biased) mean, which under-represents a real
    /// approach's odometry and segmentation errors, so the floor sets the spread and the
    /// measured means set the centre (the drawer's approach ends 24 mm left of the
    /// ready pose). The object moves up to 3 cm toward the robot (never
    /// into the wall behind it), ±3 cm sideways and turns ±10° (the paper's approach,
    /// which regulates bearing and distance only, then ends seeing it up to 10° off its
    /// normal: [`randomize`]); the drawer opens 10–20 cm (the base stands back with its
    /// front) and sits up to 3 cm lower (higher would leave `drawer.toml`'s cabinet); the
    /// switch sits ±4.5 cm high (±6 cm leaves the expert's reach from some starts); the
    /// lid's stop is at 1.72–1.85 rad.
    #[must_use]
    pub fn for_task(scenario: &Scenario) -> Self {
        // (stand-off mean, std; lateral mean, std; yaw mean, std), m and rad.
        let measured = match scenario.task.kind {
            TaskKind::Drawer => APPROACH_END_DRAWER,
            TaskKind::Lamp => APPROACH_END_LAMP,
            TaskKind::ToiletLid => APPROACH_END_TOILET_LID,
        };
        let widen = |mean: f64, std: f64, floor: f64| {
            let half = (2.0 * std).max(floor);
            Interval::new(mean - half, mean + half)
        };
        Self {
            stand_off_m: widen(measured[0], measured[1], 0.015),
            lateral_m: widen(measured[2], measured[3], 0.015),
            yaw_rad: widen(measured[4], measured[5], 1.5_f64.to_radians()),
            object_x_m: Interval::new(0.0, 0.03),
            object_y_m: Interval::symmetric(0.03),
            object_yaw_rad: Interval::symmetric(10.0_f64.to_radians()),
            drawer_opening_m: Interval::new(0.10, 0.20),
            drawer_height_m: Interval::new(-0.03, 0.0),
            button_height_m: Interval::symmetric(0.045),
            lid_angle_rad: Interval::new(1.72, 1.85),
        }
    }

    fn check(&self) -> Result<(), SimError> {
        self.stand_off_m.check("stand_off_m")?;
        self.lateral_m.check("lateral_m")?;
        self.yaw_rad.check("yaw_rad")?;
        self.object_x_m.check("object_x_m")?;
        self.object_y_m.check("object_y_m")?;
        self.object_yaw_rad.check("object_yaw_rad")?;
        self.drawer_opening_m.check("drawer_opening_m")?;
        self.drawer_height_m.check("drawer_height_m")?;
        self.button_height_m.check("button_height_m")?;
        self.lid_angle_rad.check("lid_angle_rad")
    }
}

/// Approach-end distribution of the drawer mission: stand-off mean, std; lateral mean,
/// std; yaw mean, std (m, m, m, m, rad, rad).
pub const APPROACH_END_DRAWER: [f64; 6] = [-0.00597, 0.00034, 0.02406, 0.00111, -0.00870, 0.00281];
/// As [`APPROACH_END_DRAWER`], lamp mission.
pub const APPROACH_END_LAMP: [f64; 6] = [-0.00888, 0.00093, -0.00042, 0.00263, 0.00220, 0.00484];
/// As [`APPROACH_END_DRAWER`], toilet-lid mission.
pub const APPROACH_END_TOILET_LID: [f64; 6] =
    [-0.00580, 0.00018, -0.00355, 0.00085, 0.00940, 0.00228];

/// What [`randomize`] drew for one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeParams {
    /// The episode seed it was drawn from.
    pub seed: u64,
    /// Base offset along the ready heading (positive closer), m.
    pub stand_off_m: f64,
    /// Base offset across the ready heading (positive left), m.
    pub lateral_m: f64,
    /// Base heading offset, rad.
    pub yaw_rad: f64,
    /// Object offset along its `x`, m.
    pub object_x_m: f64,
    /// Object offset along its `y`, m.
    pub object_y_m: f64,
    /// Object heading offset, rad.
    pub object_yaw_rad: f64,
    /// Drawer opening at the start, m (drawer task; else the scenario's).
    pub drawer_opening_m: f64,
    /// Drawer height offset, m.
    pub drawer_height_m: f64,
    /// Switch height offset, m.
    pub button_height_m: f64,
    /// The lid's stop angle, rad.
    pub lid_angle_rad: f64,
    /// The object's pose in the world.
    pub object_pose: PlanarPose,
    /// The base's pose in the world (where the follower starts).
    pub base_pose: PlanarPose,
}

/// The randomisation stream of the episode seed (distinct from the world's streams).
const RANDOMIZE_STREAM: u64 = 0x6465_6d6f; // "demo"

fn compose(a: &PlanarPose, b: &PlanarPose) -> PlanarPose {
    let (s, c) = a.yaw_rad.sin_cos();
    PlanarPose {
        x_m: a.x_m + c * b.x_m - s * b.y_m,
        y_m: a.y_m + s * b.x_m + c * b.y_m,
        yaw_rad: tonav_core::wrap_angle(a.yaw_rad + b.yaw_rad),
    }
}

fn relative(a: &PlanarPose, b: &PlanarPose) -> PlanarPose {
    // a^-1 * b
    let (s, c) = a.yaw_rad.sin_cos();
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    PlanarPose {
        x_m: c * dx + s * dy,
        y_m: -s * dx + c * dy,
        yaw_rad: tonav_core::wrap_angle(b.yaw_rad - a.yaw_rad),
    }
}

/// Draws one episode's variation of `scenario` from `seed` within `ranges`: the object
/// moved, its parameters changed, the manipulation-ready pose moved to where the
/// paper's approach would end, and the base pose (returned in
/// [`EpisodeParams::base_pose`]) offset from it. Same seed, same draw.
///
/// The approach regulates the target's bearing and its distance, not the direction it
/// arrives from: the moved ready pose keeps the scenario's heading and stands where the
/// target point (the camera's `stand_off_m` ahead of the camera; for the drawer, on the
/// open drawer's front, which moves out with the drawn opening) puts it. A turned object
/// is therefore seen off its normal by its turn.
///
/// # Errors
/// [`SimError::InvalidScenario`] for a range that is not a finite interval, or a
/// changed scenario that does not validate.
pub fn randomize(
    scenario: &Scenario,
    seed: u64,
    ranges: &RandomizationRanges,
) -> Result<(Scenario, EpisodeParams), SimError> {
    ranges.check()?;
    let mut rng = SimRng::stream(seed, RANDOMIZE_STREAM);
    // Every value is drawn, in a fixed order, whatever the task, so that one range's
    // change does not shift the others' draws.
    let stand_off_m = ranges.stand_off_m.draw(&mut rng);
    let lateral_m = ranges.lateral_m.draw(&mut rng);
    let yaw_rad = ranges.yaw_rad.draw(&mut rng);
    let object_x_m = ranges.object_x_m.draw(&mut rng);
    let object_y_m = ranges.object_y_m.draw(&mut rng);
    let object_yaw_rad = ranges.object_yaw_rad.draw(&mut rng);
    let drawer_opening_m = ranges.drawer_opening_m.draw(&mut rng);
    let drawer_height_m = ranges.drawer_height_m.draw(&mut rng);
    let button_height_m = ranges.button_height_m.draw(&mut rng);
    let lid_angle_rad = ranges.lid_angle_rad.draw(&mut rng);

    let mut s = scenario.clone();
    let obj0 = scenario.task.pose;
    let obj = compose(
        &obj0,
        &PlanarPose {
            x_m: object_x_m,
            y_m: object_y_m,
            yaw_rad: object_yaw_rad,
        },
    );
    // The approach ends where the paper's AAM puts it: the target centred in the image at
    // the stand-off, seen from the direction the robot came from. It regulates bearing
    // and distance, not the direction of arrival, so the base keeps the nominal ready
    // heading and only follows the target point's displacement; an object turned by
    // `object_yaw_rad` is then seen that far off its normal.
    // The target point is the camera's stand-off ahead of the camera (it looks level);
    // an open drawer's front is the target, so it moves out with the opening.
    let ready0 = scenario.manipulation.ready_pose;
    let (s0, c0) = ready0.yaw_rad.sin_cos();
    let reach = scenario.robot.camera.position_m[0] + scenario.manipulation.stand_off_m;
    let target0 = PlanarPose {
        x_m: ready0.x_m + reach * c0,
        y_m: ready0.y_m + reach * s0,
        yaw_rad: 0.0,
    };
    let mut target_in_obj = relative(&obj0, &target0);
    if scenario.task.kind == TaskKind::Drawer {
        let opening = drawer_opening_m.min(scenario.task.drawer.travel_m);
        target_in_obj.x_m += opening - scenario.task.drawer.initial_opening_m;
    }
    let target = compose(&obj, &target_in_obj);
    let ready = PlanarPose {
        x_m: target.x_m - reach * c0,
        y_m: target.y_m - reach * s0,
        yaw_rad: ready0.yaw_rad,
    };
    let base = compose(
        &ready,
        &PlanarPose {
            x_m: stand_off_m,
            y_m: lateral_m,
            yaw_rad,
        },
    );
    s.task.pose = obj;
    s.manipulation.ready_pose = ready;
    match s.task.kind {
        TaskKind::Drawer => {
            s.task.drawer.initial_opening_m = drawer_opening_m.min(s.task.drawer.travel_m);
            s.task.drawer.drawer_height_m += drawer_height_m;
        }
        TaskKind::Lamp => s.task.lamp.button_height_m += button_height_m,
        TaskKind::ToiletLid => {
            let l = &mut s.task.toilet_lid;
            let open_past_vertical = l.initial_angle_rad > core::f64::consts::FRAC_PI_2;
            l.max_angle_rad = lid_angle_rad;
            if open_past_vertical {
                l.initial_angle_rad =
                    lid_angle_rad.min(l.initial_angle_rad.max(lid_angle_rad - 0.05));
            }
        }
    }
    s.validate()?;
    let params = EpisodeParams {
        seed,
        stand_off_m,
        lateral_m,
        yaw_rad,
        object_x_m,
        object_y_m,
        object_yaw_rad,
        drawer_opening_m: s.task.drawer.initial_opening_m,
        drawer_height_m,
        button_height_m,
        lid_angle_rad: s.task.toilet_lid.max_angle_rad,
        object_pose: obj,
        base_pose: base,
    };
    Ok((s, params))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(name: &str) -> Scenario {
        let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        match Scenario::from_file(&path) {
            Ok(s) => s,
            Err(e) => panic!("{path}: {e}"),
        }
    }

    #[test]
    fn plan_at_the_ready_pose_reproduces_the_scenario_waypoints_tcp() {
        for name in ["drawer", "lamp", "toilet_lid"] {
            let s = scenario(name);
            let planner = ExpertPlanner::new(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
            let traj = planner
                .trajectory_from(
                    &s,
                    &s.manipulation.ready_pose.to_pose3(),
                    &initial_status(&s),
                )
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            // Where the scenario's timing is over EXPERT_VELOCITY_FRACTION of the
            // limits (the toilet lid's sweep) those segments are played slower.
            let limits = tonav_core::JointLimits::piper();
            let within = traj.slow_down_for(limits.velocity_max_rad_s(), EXPERT_VELOCITY_FRACTION);
            assert!(within <= 1.0 + 1e-3, "{name}: {within}");
            assert_eq!(traj.waypoints().len(), s.manipulation.waypoints.len());
            for (w, got) in s.manipulation.waypoints.iter().zip(traj.waypoints()) {
                assert!(got.t_s >= w.t_s, "{name}: {} before {}", got.t_s, w.t_s);
                let want = piper_forward_kinematics(&JointVector::from(w.q_rad))[6];
                let got = piper_forward_kinematics(&JointVector::from(got.q_rad))[6];
                let d = (want.translation.vector - got.translation.vector).norm();
                assert!(d < 2e-3, "{name} t = {}: {d} m", w.t_s);
            }
        }
    }

    /// The demonstrated motion changes with the draw as little as its geometry asks. A
    /// waypoint at a joint limit in the scenario moves with its nearest solved waypoint
    /// (the lamp's stand-off with its press), and no joint strays far from the
    /// scenario's: 0.58 rad at most here, where by IK at the limit-bound waypoints the
    /// lamp's joint 4 strayed 1.25 rad and its joint 1 0.85.
    #[test]
    fn plans_keep_the_scenario_posture_over_the_draws() {
        for name in ["drawer", "lamp", "toilet_lid"] {
            let s = scenario(name);
            let planner = ExpertPlanner::new(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
            let ranges = RandomizationRanges::for_task(&s);
            let nominal = &s.manipulation.waypoints;
            let mut worst: f64 = 0.0;
            for seed in 0..40 {
                let (drawn, p) = randomize(&s, seed, &ranges).unwrap_or_else(|e| panic!("{e}"));
                let traj = planner
                    .trajectory_at_start(&drawn, &p.base_pose.to_pose3())
                    .unwrap_or_else(|e| panic!("{name} seed {seed}: {e}"));
                let change = |i: usize| {
                    let q = traj.waypoints()[i].q_rad;
                    JointVector::<PIPER_ARM_JOINTS>::from(core::array::from_fn(|j| {
                        q[j] - nominal[i].q_rad[j]
                    }))
                };
                for i in 1..nominal.len() {
                    worst = worst.max(change(i).amax());
                }
                if name == "lamp" {
                    // The stand-off (joint 3 at its limit) moves as the press does, but
                    // for the joints the limits clamp.
                    let limits = tonav_core::JointLimits::piper();
                    let q1 = traj.waypoints()[1].q_rad;
                    let (c1, c2) = (change(1), change(2));
                    for j in 0..PIPER_ARM_JOINTS {
                        let inside = q1[j] > limits.position_min_rad()[j]
                            && q1[j] < limits.position_max_rad()[j];
                        assert!(
                            !inside || (c1[j] - c2[j]).abs() < 1e-9,
                            "seed {seed} joint {j}"
                        );
                    }
                }
            }
            eprintln!(
                "{name}: largest joint change from the scenario's over 40 draws {worst:.3} rad"
            );
            assert!(worst < 0.65, "{name}: {worst}");
        }
    }

    /// A lid scenario written with the earlier layout, which held still behind the lid
    /// for 0.5 s, gets the same plan as today's pause-free one, plus the hold: its
    /// contact waypoint is found by moves, not by position in the list.
    #[test]
    fn a_lid_scenario_with_the_old_pause_plans_the_same_moves() {
        let s = scenario("toilet_lid");
        let mut paused = s.clone();
        let w = &mut paused.manipulation.waypoints;
        let hold = Waypoint {
            t_s: w[2].t_s + 0.5,
            ..w[2].clone()
        };
        for later in w.iter_mut().skip(3) {
            later.t_s += 0.5;
        }
        w.insert(3, hold);
        let ranges = RandomizationRanges::for_task(&s);
        let plan = |s: &Scenario, seed: u64| {
            let planner = ExpertPlanner::new(s).unwrap_or_else(|e| panic!("{e}"));
            let (drawn, p) = randomize(s, seed, &ranges).unwrap_or_else(|e| panic!("{e}"));
            planner
                .trajectory_at_start(&drawn, &p.base_pose.to_pose3())
                .unwrap_or_else(|e| panic!("{e}"))
        };
        for seed in 0..5 {
            let (new, old) = (plan(&s, seed), plan(&paused, seed));
            let mut old_q: Vec<_> = old.waypoints().iter().map(|w| w.q_rad).collect();
            assert_eq!(old_q.remove(3), old_q[2], "seed {seed}: the hold");
            let new_q: Vec<_> = new.waypoints().iter().map(|w| w.q_rad).collect();
            assert_eq!(old_q, new_q, "seed {seed}");
        }
    }

    #[test]
    fn randomize_is_reproducible_and_within_ranges() {
        let s = scenario("drawer");
        let r = RandomizationRanges::for_task(&s);
        let (a, pa) = randomize(&s, 7, &r).unwrap_or_else(|e| panic!("{e}"));
        let (b, pb) = randomize(&s, 7, &r).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a, b);
        assert_eq!(pa, pb);
        let (_, pc) = randomize(&s, 8, &r).unwrap_or_else(|e| panic!("{e}"));
        assert_ne!(pa, pc);
        for seed in 0..50 {
            let (_, p) = randomize(&s, seed, &r).unwrap_or_else(|e| panic!("{e}"));
            assert!(p.lateral_m >= r.lateral_m.min && p.lateral_m <= r.lateral_m.max);
            assert!(p.drawer_opening_m >= 0.10 && p.drawer_opening_m <= 0.20);
            assert!(p.object_x_m >= 0.0 && p.object_x_m <= 0.03);
        }
    }

    #[test]
    fn the_drawn_ready_pose_keeps_its_heading_and_the_target_at_the_stand_off() {
        for name in ["drawer", "lamp", "toilet_lid"] {
            let s = scenario(name);
            let r = RandomizationRanges::for_task(&s);
            let reach = s.robot.camera.position_m[0] + s.manipulation.stand_off_m;
            let ahead = |p: &PlanarPose| {
                compose(
                    p,
                    &PlanarPose {
                        x_m: reach,
                        y_m: 0.0,
                        yaw_rad: 0.0,
                    },
                )
            };
            let target0 = relative(&s.task.pose, &ahead(&s.manipulation.ready_pose));
            for seed in 0..20 {
                let (d, p) = randomize(&s, seed, &r).unwrap_or_else(|e| panic!("{e}"));
                let ready = d.manipulation.ready_pose;
                assert!((ready.yaw_rad - s.manipulation.ready_pose.yaw_rad).abs() < 1e-12);
                // The point the drawn ready pose looks at is the nominal target point
                // carried by the object (and, for the drawer, by the drawn opening).
                let mut expect = target0;
                if name == "drawer" {
                    expect.x_m += p.drawer_opening_m - s.task.drawer.initial_opening_m;
                }
                let seen = relative(&d.task.pose, &ahead(&ready));
                assert!(
                    (seen.x_m - expect.x_m).abs() < 1e-9,
                    "{name} {seed}: {seen:?} {expect:?}"
                );
                assert!(
                    (seen.y_m - expect.y_m).abs() < 1e-9,
                    "{name} {seed}: {seen:?} {expect:?}"
                );
            }
        }
    }

    #[test]
    fn no_randomization_returns_the_scenario() {
        for name in ["drawer", "lamp", "toilet_lid"] {
            let s = scenario(name);
            let (r, p) =
                randomize(&s, 3, &RandomizationRanges::none(&s)).unwrap_or_else(|e| panic!("{e}"));
            assert!((p.base_pose.x_m - s.manipulation.ready_pose.x_m).abs() < 1e-12);
            assert!((p.base_pose.y_m - s.manipulation.ready_pose.y_m).abs() < 1e-12);
            assert!((r.task.pose.x_m - s.task.pose.x_m).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_ranges_are_refused() {
        let s = scenario("lamp");
        let mut r = RandomizationRanges::for_task(&s);
        r.lateral_m = Interval::new(0.1, -0.1);
        assert!(randomize(&s, 0, &r).is_err());
        r.lateral_m = Interval::new(f64::NAN, 0.1);
        assert!(randomize(&s, 0, &r).is_err());
    }
}
