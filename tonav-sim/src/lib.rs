//! The built-in simulator of TONAV-rs: a rapier3d world built from a TOML scenario
//! file, and simulated devices that implement the `tonav-hw` traits.
//!
//! ```
//! use tonav_core::TimeDelta;
//! use tonav_sim::{Scenario, Sim};
//! use tonav_hw::{Arm, Clock, MobileBase, RgbdCamera, Segmenter};
//!
//! let scenario = Scenario::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/drawer.toml"))?;
//! let sim = Sim::new(&scenario)?;
//! let clock = sim.clock();           // simulated time; moves only when the world steps
//! let mut arm = sim.arm();           // Arm<6>
//! let mut base = sim.base();         // MobileBase
//! let mut camera = sim.camera()?;    // RgbdCamera
//! let mut segmenter = sim.segmenter()?; // Segmenter
//! arm.enable()?;
//! let frame = camera.capture()?;
//! let request = segmenter.submit(&frame, &scenario.task.query)?;
//! sim.advance(TimeDelta::from_millis(300))?; // 300 physics steps
//! while let Some(answer) = segmenter.poll()? {
//!     assert_eq!(answer.captured_at.as_nanos(), 0);
//!     # let _ = request;
//! }
//! println!("{:?} at {:?}", sim.task_status()?, clock.now());
//! # let _ = base.read_odometry()?;
//! # Ok::<(), tonav_sim::SimError>(())
//! ```
//!
//! # What is simulated, and how
//! - **World**: floor, four walls, furniture boxes and one task object from the
//!   scenario ([`scenario`] documents the file). Physics is rapier3d at the scenario's
//!   step (1 kHz by default), deterministic for a given seed on a given build.
//! - **Base** ([`SimBase`]): a kinematic Go2-W-like body following twist commands with
//!   a first-order response under velocity and acceleration limits; it stops at
//!   obstacles (counted in [`GroundTruth::base_collisions`]). Odometry integrates the
//!   measured twist (scale error, bias, white noise) and drifts.
//! - **Arm** ([`SimArm`]): the Piper chain as a rapier multibody on the base, driven by
//!   the impedance law through force-based joint motors ([`arm`] explains why).
//! - **Camera** ([`SimCamera`]): pinhole, one ray per pixel; depth in metres along the
//!   optical axis, instance ids (ground-truth masks), a Lambert-shaded colour image.
//! - **Segmenter** ([`SimSegmenter`]): ground-truth masks delivered late, dropped,
//!   eroded / dilated, or of the wrong object, each stamped with its frame's capture time.
//! - **Faults** ([`FaultConfig`]): observation drop bursts, latency spikes, a frozen
//!   camera, arm command loss, odometry bias, obstacles that appear.
//! - **Perturbations** ([`perturb::Perturbation`]): seeded changes of a scenario for
//!   ablation studies (late, spiky segmentation; a misaligned hand-over; an obstacle on
//!   the approach path; faster demonstrations, stiffer objects), written into the
//!   scenario's own fields before the world is built.
//!
//! Nothing here reads the wall clock.

// The simulator needs the standard library throughout (threads' mutexes, files, maps).
#![allow(clippy::std_instead_of_core, clippy::std_instead_of_alloc)]

pub mod arm;
mod base;
mod camera;
mod convert;
mod demo;
mod devices;
mod error;
pub mod expert;
mod ik;
mod objects;
mod pacer;
pub mod perturb;
mod rng;
pub mod scenario;
mod segmenter;
mod trajectory;
mod world;

pub use arm::{TCP_IN_LINK6_M, piper_forward_kinematics};
pub use camera::Instance;
pub use demo::{CONTROL_RATE_HZ, replay_demonstration};
pub use devices::{SimArm, SimBase, SimCamera};
pub use error::SimError;
pub use ik::{IkConfig, IkError, piper_inverse_kinematics};
pub use objects::TaskStatus;
pub use pacer::SimPacer;
pub use scenario::{
    FaultConfig, LatencyDistribution, ManipulationConfig, PlanarPose, Scenario, TaskKind, Waypoint,
};
pub use segmenter::{
    ModelAnswer, SegmenterModel, SegmenterStats, SimSegmenter, instance_named, query_names,
};
pub use trajectory::{JointTrajectory, TrajectorySample};
pub(crate) use world::World;
pub use world::{GroundTruth, Sim};
