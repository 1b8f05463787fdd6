//! The mission in the built-in simulator (feature `sim`).
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use tonav::mission::{MissionConfig, sim::{SimRunOptions, run_scenario}};
//! use tonav::sim::Scenario;
//!
//! let scenario = Scenario::from_file("tonav-sim/scenarios/drawer.toml")?;
//! let run = run_scenario(&scenario, &MissionConfig::default(), &SimRunOptions::default(),
//!                        &mut |_, line| println!("{line}"), &AtomicBool::new(false))?;
//! assert!(run.report.success);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::sync::atomic::AtomicBool;

use tonav_core::{JointState, PIPER_ARM_JOINTS, Pose3, Timestamp};
/// The simulator's pacer (defined in `tonav-sim`).
pub use tonav_sim::SimPacer;
use tonav_sim::{GroundTruth, JointTrajectory, PlanarPose, Scenario, Sim, SimError, TaskKind};

use super::devices::{ChunkSource, DemonstratorSource, Monitor, Robot, TickRecord};
use super::pipeline::{MissionStart, MissionTask, run_mission};
use super::report::{MissionReport, PlannerKind, Stage};
use super::{MissionConfig, MissionError};

/// Demonstrations are slowed down to stay below this fraction of the joint velocity
/// limits (see [`demonstrator`]); the same share as the
/// randomised expert's ([`tonav_sim::expert::EXPERT_VELOCITY_FRACTION`]).
pub const DEMO_VELOCITY_FRACTION: f64 = tonav_sim::expert::EXPERT_VELOCITY_FRACTION;

/// One tick of the mission with the simulator's ground truth beside it.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceSample {
    /// What the mission saw and did.
    pub record: TickRecord,
    /// True base pose `(x, y, yaw)`, m, m, rad.
    pub true_xy_yaw: (f64, f64, f64),
    /// The true target position in the current camera frame, m.
    pub true_target_camera_m: Option<[f64; 3]>,
}

/// The simulator's monitor: ground truth for the report, and the trace for plots.
#[derive(Debug)]
pub struct SimMonitor {
    sim: Sim,
    ready: Pose3,
    camera_from_world_of_base: Pose3,
    target_point_world: Option<tonav_core::nalgebra::Point3<f64>>,
    /// Every tick, with ground truth, when recording.
    pub trace: Vec<TraceSample>,
    record: bool,
}

impl SimMonitor {
    /// A monitor on `sim` (records the trace when `record`).
    ///
    /// # Errors
    /// [`SimError::Poisoned`].
    pub fn new(sim: Sim, record: bool) -> Result<Self, SimError> {
        let scenario = sim.scenario()?;
        let base_from_camera = sim.base_from_camera()?;
        let gt = sim.ground_truth()?;
        let target_point_world = gt.target_world.map(|p| p.translation.vector.into());
        Ok(Self {
            ready: scenario.manipulation.ready_pose.to_pose3(),
            camera_from_world_of_base: base_from_camera,
            target_point_world,
            sim,
            trace: Vec::new(),
            record,
        })
    }

    fn truth(&self) -> Option<GroundTruth> {
        self.sim.ground_truth().ok()
    }
}

impl Monitor for SimMonitor {
    fn tick(&mut self, record: &TickRecord) {
        if !self.record {
            return;
        }
        let Some(gt) = self.truth() else { return };
        let world_from_camera = gt.world_from_base * self.camera_from_world_of_base;
        let true_target_camera_m = self.target_point_world.map(|p| {
            let c = world_from_camera.inverse_transform_point(&p);
            [c.x, c.y, c.z]
        });
        self.trace.push(TraceSample {
            record: *record,
            true_xy_yaw: tonav_control::planar_pose(&gt.world_from_base),
            true_target_camera_m,
        });
    }

    fn task_success(&mut self) -> Option<bool> {
        self.sim.task_status().ok().map(|s| s.is_success())
    }

    fn base_pose(&mut self) -> Option<Pose3> {
        self.truth().map(|g| g.world_from_base)
    }

    fn ready_pose(&mut self) -> Option<Pose3> {
        Some(self.ready)
    }

    fn base_collisions(&mut self) -> Option<u64> {
        self.truth().map(|g| g.base_collisions)
    }
}

/// Options of a simulated run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimRunOptions {
    /// The seed (`None`: the scenario's).
    pub seed: Option<u64>,
    /// Record the trace (for plots).
    pub record_trace: bool,
    /// A plan to use instead of the scenario's scripted one, with who made it.
    pub plan: Option<(Vec<tonav_core::NavStep>, PlannerKind)>,
    /// Skip the navigation: the base is put at this pose (in the world) and the mission
    /// starts with the manipulation ([`MissionStart::Manipulate`]), as `tonav eval` does
    /// from a pose drawn around the manipulation-ready pose. `None`: the whole mission.
    pub manipulate_from: Option<PlanarPose>,
    /// How long the manipulation runs before its settle time, s, whatever the chunk
    /// source's own [`ChunkSource::duration_s`]: `tonav eval` gives every source the
    /// time the expert takes on the drawn episode. `None`: the source's.
    pub manipulation_time_s: Option<f64>,
}

/// A chunk source run for a set time instead of its own.
struct Timed<'a> {
    source: &'a mut dyn ChunkSource,
    duration_s: f64,
}

impl ChunkSource for Timed<'_> {
    fn kind(&self) -> super::ManipulationSourceKind {
        self.source.kind()
    }

    fn duration_s(&self) -> f64 {
        self.duration_s
    }

    fn next_chunk(
        &mut self,
        stamp: Timestamp,
        t_s: f64,
        state: &JointState<PIPER_ARM_JOINTS>,
        frame: Option<&tonav_hw::RgbdFrame<'_>>,
    ) -> Result<Option<super::devices::ArmChunk>, MissionError> {
        self.source.next_chunk(stamp, t_s, state, frame)
    }

    fn needs_frames(&self) -> bool {
        self.source.needs_frames()
    }
}

/// A finished simulated run.
#[derive(Debug)]
pub struct SimRun {
    /// The report.
    pub report: MissionReport,
    /// The trace (empty unless recorded).
    pub trace: Vec<TraceSample>,
    /// The scenario as run (with its seed).
    pub scenario: Scenario,
}

/// The task's short name.
#[must_use]
pub fn task_name(kind: TaskKind) -> &'static str {
    match kind {
        TaskKind::Drawer => "drawer",
        TaskKind::Lamp => "lamp",
        TaskKind::ToiletLid => "toilet-lid",
    }
}

/// Runs the whole mission on a simulated world built from `scenario`: its scripted plan
/// (or `options.plan`), its demonstrator trajectory through the chunk executor.
///
/// # Errors
/// As [`run_mission`], and [`MissionError::Device`] for a scenario the simulator rejects.
pub fn run_scenario(
    scenario: &Scenario,
    config: &MissionConfig,
    options: &SimRunOptions,
    progress: &mut dyn FnMut(Stage, &str),
    interrupt: &AtomicBool,
) -> Result<SimRun, MissionError> {
    run_scenario_with(scenario, config, options, None, progress, interrupt)
}

/// The mission task of `scenario` (its seed set): its scripted plan unless
/// `options.plan` gives one, its query, stand-off and gains; started with the
/// manipulation when `options.manipulate_from` is set.
#[must_use]
pub fn scenario_task(scenario: &Scenario, options: &SimRunOptions) -> MissionTask {
    let (plan, planner) = options
        .plan
        .clone()
        .unwrap_or_else(|| (scenario.nav_plan(), PlannerKind::Scripted));
    MissionTask {
        name: task_name(scenario.task.kind).to_owned(),
        instruction: scenario.task.instruction.clone(),
        query: scenario.task.query.clone(),
        plan,
        planner,
        stand_off_m: Some(scenario.manipulation.stand_off_m),
        gains: Some((scenario.manipulation.kp, scenario.manipulation.kd)),
        seed: Some(scenario.seed),
        start: if options.manipulate_from.is_some() {
            MissionStart::Manipulate
        } else {
            MissionStart::Navigate
        },
    }
}

/// The scenario's demonstrator as a chunk source, each segment that asks for more
/// than [`DEMO_VELOCITY_FRACTION`] of the joint velocity limits played slower
/// ([`JointTrajectory::within_velocity`]; said on `progress` when it is).
///
/// # Errors
/// [`MissionError::Config`] if the scenario's waypoints are not a trajectory.
pub fn demonstrator(
    scenario: &Scenario,
    progress: &mut dyn FnMut(Stage, &str),
) -> Result<impl ChunkSource + use<>, MissionError> {
    let nominal = JointTrajectory::from_manipulation(&scenario.manipulation)
        .ok_or_else(|| MissionError::config("manipulation.waypoints", "not a trajectory"))?;
    let traj = nominal.within_velocity(
        tonav_core::JointLimits::piper().velocity_max_rad_s(),
        DEMO_VELOCITY_FRACTION,
    );
    if traj.duration_s() > nominal.duration_s() {
        progress(
            Stage::Plan,
            &format!(
                "demonstration exceeds {:.0}% of the joint velocity limits: its fast segments slowed, {:.2} s instead of {:.2} s",
                DEMO_VELOCITY_FRACTION * 100.0,
                traj.duration_s(),
                nominal.duration_s()
            ),
        );
    }
    let duration = traj.duration_s();
    DemonstratorSource::new(
        move |t: f64| {
            let s = traj.sample(t);
            (s.q_rad, s.qd_rad_s)
        },
        duration,
    )
}

/// How long the scenario's demonstration plays, s (after the slow-down to the velocity
/// limits): the manipulation time a policy gets in `tonav sim --policy`.
///
/// # Errors
/// [`MissionError::Config`] if the scenario's waypoints are not a trajectory.
pub fn demonstration_duration_s(scenario: &Scenario) -> Result<f64, MissionError> {
    demonstrator(scenario, &mut |_, _| {}).map(|s| s.duration_s())
}

/// As [`run_scenario`], with `source` producing the manipulation chunks instead of the
/// scenario's demonstrator (`None`: the demonstrator).
///
/// # Errors
/// As [`run_scenario`].
pub fn run_scenario_with(
    scenario: &Scenario,
    config: &MissionConfig,
    options: &SimRunOptions,
    source: Option<&mut dyn ChunkSource>,
    progress: &mut dyn FnMut(Stage, &str),
    interrupt: &AtomicBool,
) -> Result<SimRun, MissionError> {
    let mut scenario = scenario.clone();
    if let Some(seed) = options.seed {
        scenario.seed = seed;
    }
    let sim_err = |e: SimError| MissionError::device("simulator", &e);
    let sim = Sim::new(&scenario).map_err(sim_err)?;
    if let Some(pose) = &options.manipulate_from {
        sim.teleport_base(pose).map_err(sim_err)?;
    }
    let mut robot = Robot::piper(
        sim.arm(),
        sim.base(),
        sim.camera().map_err(sim_err)?,
        sim.segmenter().map_err(sim_err)?,
        sim.base_from_camera().map_err(sim_err)?,
    );
    let mut pacer = SimPacer::new(sim.clone());
    let mut monitor = SimMonitor::new(sim.clone(), options.record_trace).map_err(sim_err)?;
    let mut demo;
    let source: &mut dyn ChunkSource = match source {
        Some(s) => s,
        None => {
            demo = demonstrator(&scenario, progress)?;
            &mut demo
        }
    };
    let mut timed;
    let source: &mut dyn ChunkSource = match options.manipulation_time_s {
        Some(t) if !(t.is_finite() && t >= 0.0) => {
            return Err(MissionError::config(
                "manipulation_time_s",
                format!("must be finite and >= 0, got {t}"),
            ));
        }
        Some(duration_s) => {
            timed = Timed { source, duration_s };
            &mut timed
        }
        None => source,
    };
    let task = scenario_task(&scenario, options);
    let report = run_mission(
        config,
        &mut robot,
        &mut pacer,
        &task,
        source,
        &mut monitor,
        progress,
        interrupt,
    )?;
    Ok(SimRun {
        report,
        trace: monitor.trace,
        scenario,
    })
}
