//! Teleoperation in the built-in simulator: a scripted operator moves a simulated
//! master arm through the scenario's demonstration; the follower, in a second world
//! with the task object, tracks it (feature `sim`).
//!
//! Simulated time runs in lockstep with the control loop: each executed control cycle
//! advances both worlds by exactly one control period, so the control trajectory, and
//! with it the lag and error statistics, are deterministic for a scenario and seed,
//! however loaded the machine is (the world never runs ahead of wall-clock time; it
//! falls behind it when the machine cannot keep up). The recording loop reads the
//! newest sample and renders the follower's camera; a render holds the follower world
//! for its duration, which shows in the control loop's wall-clock jitter, not in the
//! simulated trajectory.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use tonav_core::{JointVector, TimeDelta, Timestamp};
use tonav_dataset::{DatasetSpec, DatasetWriter, ENVIRONMENT_STATE};
use tonav_hw::piper::{PiperArm, PiperConfig, VirtualPiper, VirtualPiperConfig};
use tonav_hw::{Arm, Error as _, Gripper, GripperCommand, Tick};
use tonav_sim::expert::{EpisodeParams, ExpertPlanner, RandomizationRanges, randomize};
use tonav_sim::{JointTrajectory, PlanarPose, Scenario, Sim, SimArm, SimCamera, SimPacer};

use crate::mission::robot::dry_run::SimClock;
use crate::mission::robot::{PreflightOptions, check_arm};

use super::{JOINTS, Recording, TeleopConfig, TeleopError, TeleopStats, World, run_session};

fn sim_err(e: tonav_sim::SimError) -> TeleopError {
    TeleopError::Sim(e.to_string())
}

/// How the scripted operator moves the master.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorConfig {
    /// Playback speed of the demonstration (1 = as scripted, 2 = twice as fast).
    pub speed: f64,
    /// Stiffness of the operator's hold on the master, N·m/rad. Default 60.
    pub kp: f64,
    /// Damping of that hold, N·m·s/rad. Default 1.5.
    pub kd: f64,
    /// Time after the script ends before the session stops, s. Default 0.5.
    pub settle_s: f64,
    /// Put the follower's base at the scenario's manipulation-ready pose, so that it
    /// does the task (default). `false` leaves it at the start pose, away from every
    /// object: contact-free tracking, for lag measurements that contact does not bend.
    pub follower_at_ready_pose: bool,
    /// Where the follower's base stands when `follower_at_ready_pose` is set: `None`
    /// (default) the scenario's manipulation-ready pose, else this pose (a randomised
    /// episode's approach end).
    pub follower_base: Option<PlanarPose>,
    /// `None` (default): the master replays the scenario's joint waypoints. `Some`: the
    /// scripted expert plans the master's trajectory by inverse kinematics from the
    /// follower's actual base pose and the object's actual pose and joint state
    /// ([`ExpertPlanner::trajectory`]).
    pub expert: Option<ExpertPlanner>,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            speed: 1.0,
            kp: 60.0,
            kd: 1.5,
            settle_s: 0.5,
            follower_at_ready_pose: true,
            follower_base: None,
            expert: None,
        }
    }
}

/// The two simulated worlds and the operator, advanced by the control loop.
#[derive(Debug)]
pub struct SimTeleopWorld {
    master: Sim,
    follower: Sim,
    operator: SimArm,
    trajectory: JointTrajectory,
    operator_config: OperatorConfig,
    period: TimeDelta,
    start: Timestamp,
    end_s: f64,
    cycles: u64,
    interrupt: Arc<AtomicBool>,
}

impl World for SimTeleopWorld {
    fn before_tick(&mut self, _tick: &Tick) -> Result<bool, TeleopError> {
        if self.interrupt.load(Ordering::Relaxed) {
            return Err(TeleopError::Interrupted);
        }
        let cycles = i64::try_from(self.cycles).unwrap_or(i64::MAX);
        let offset = TimeDelta::from_nanos(self.period.as_nanos().saturating_mul(cycles));
        let deadline = self.start.saturating_add(offset);
        self.master.run_until(deadline).map_err(sim_err)?;
        self.follower.run_until(deadline).map_err(sim_err)?;
        self.cycles += 1;
        let t_s = offset.as_secs_f64();
        if t_s > self.end_s {
            return Ok(false);
        }
        let speed = self.operator_config.speed;
        let s = self.trajectory.sample(t_s * speed);
        let qd = s.qd_rad_s * speed;
        self.operator
            .send_impedance(
                &s.q_rad,
                &qd,
                &JointVector::zeros(),
                self.operator_config.kp,
                self.operator_config.kd,
            )
            .map_err(sim_err)?;
        self.operator
            .send_gripper(&GripperCommand {
                opening_m: s.gripper_m,
                effort_nm: 1.0,
            })
            .map_err(sim_err)?;
        Ok(true)
    }
}

/// One simulated teleoperation episode's outcome.
#[derive(Debug)]
pub struct SimEpisode {
    /// Lag, error and timing statistics.
    pub stats: TeleopStats,
    /// Whether the follower completed the scenario's task.
    pub success: bool,
    /// The dataset writer, handed back, and the frames recorded into it.
    pub recorded: Option<(DatasetWriter, u64)>,
    /// The recording loop's timing.
    pub record_loop: tonav_hw::LoopReport,
    /// Frames written late, with a newer image ([`super::SessionResult::late_image_frames`]).
    pub late_image_frames: u64,
    /// Control samples the recorder's queue had no room for
    /// ([`super::SessionResult::samples_not_queued`]).
    pub samples_not_queued: u64,
}

/// Runs one episode of `scenario` (seed `seed`): builds the master world (the robot at
/// its start pose, away from the task) and the follower world (the base at the
/// scenario's manipulation-ready pose), enables both arms and teleoperates until the
/// operator's script (at `operator.speed`) and `operator.settle_s` are over. With a
/// `writer`, records the episode under the scenario's instruction with the follower's
/// camera.
///
/// # Errors
/// Settings, simulator and recording errors.
pub fn run_sim_episode(
    scenario: &Scenario,
    seed: u64,
    config: &TeleopConfig,
    operator: &OperatorConfig,
    writer: Option<DatasetWriter>,
) -> Result<SimEpisode, TeleopError> {
    let never = Arc::new(AtomicBool::new(false));
    run_sim_episode_with(scenario, seed, config, operator, writer, &never)
}

/// As [`run_sim_episode`], stopping within a control cycle once `interrupt` is set
/// (Ctrl-C): [`TeleopError::Interrupted`], the episode being recorded discarded and the
/// dataset's finished episodes kept.
///
/// # Errors
/// As [`run_sim_episode`]; [`TeleopError::Interrupted`].
pub fn run_sim_episode_with(
    scenario: &Scenario,
    seed: u64,
    config: &TeleopConfig,
    operator: &OperatorConfig,
    writer: Option<DatasetWriter>,
    interrupt: &Arc<AtomicBool>,
) -> Result<SimEpisode, TeleopError> {
    let worlds = EpisodeWorlds::new(scenario, seed, operator)?;
    let (master, follower) = (worlds.master.arm(), worlds.follower.arm());
    worlds.run(scenario, config, master, follower, writer, interrupt)
}

/// As [`run_sim_episode_with`], but each simulated arm sits behind an emulated Piper
/// controller on a virtual CAN bus ([`VirtualPiper`]) and is driven by the Piper driver
/// ([`PiperArm`]) through the protocol and its quantisation, as two real arms would be
/// by `tonav teleop --master IFACE --follower IFACE`: both are checked first as
/// [`check_arm`] checks a mission's arm (firmware identified, complete feedback, no
/// fault, all six drivers enabled; the arms are enabled beforehand, as an operator
/// would with the vendor's tool).
///
/// # Errors
/// As [`run_sim_episode_with`]; [`TeleopError::Preflight`] for an arm that fails its
/// check.
pub fn run_sim_episode_over_can(
    scenario: &Scenario,
    seed: u64,
    config: &TeleopConfig,
    operator: &OperatorConfig,
    interrupt: &Arc<AtomicBool>,
) -> Result<SimEpisode, TeleopError> {
    let worlds = EpisodeWorlds::new(scenario, seed, operator)?;
    let piper = |sim: &Sim| -> Result<PiperArm<VirtualPiper<SimArm>, SimClock>, TeleopError> {
        let mut arm = sim.arm();
        arm.enable().map_err(sim_err)?;
        let bus = VirtualPiper::new(arm, VirtualPiperConfig::default());
        let mut driver = PiperArm::new(bus, SimClock(sim.clone()), PiperConfig::default())
            .map_err(|e| TeleopError::Preflight(e.to_string()))?;
        check_arm(
            &mut driver,
            &mut SimPacer::new(sim.clone()),
            &PreflightOptions::default(),
            interrupt,
        )
        .map_err(|e| TeleopError::Preflight(e.to_string()))?;
        Ok(driver)
    };
    let master = piper(&worlds.master)?;
    let follower = piper(&worlds.follower)?;
    worlds.run(scenario, config, master, follower, None, interrupt)
}

/// The master's and the follower's worlds of one episode and the operator's script.
struct EpisodeWorlds {
    master: Sim,
    follower: Sim,
    trajectory: JointTrajectory,
    operator: OperatorConfig,
}

impl EpisodeWorlds {
    /// Builds the master world (seed `seed`) and the follower's (`seed + 1`, its base
    /// at the ready pose or `operator.follower_base`) and the operator's trajectory.
    fn new(scenario: &Scenario, seed: u64, operator: &OperatorConfig) -> Result<Self, TeleopError> {
        if !(operator.speed.is_finite() && operator.speed > 0.0 && operator.settle_s >= 0.0) {
            return Err(TeleopError::InvalidConfig {
                what: "operator",
                why: format!("speed {} / settle {} s", operator.speed, operator.settle_s),
            });
        }
        let master = Sim::with_seed(scenario, seed).map_err(sim_err)?;
        let follower = Sim::with_seed(scenario, seed.wrapping_add(1)).map_err(sim_err)?;
        if operator.follower_at_ready_pose {
            let pose = operator
                .follower_base
                .unwrap_or(scenario.manipulation.ready_pose);
            follower.teleport_base(&pose).map_err(sim_err)?;
        }
        let trajectory = match &operator.expert {
            Some(planner) => planner.trajectory(&follower)?,
            None => JointTrajectory::from_manipulation(&scenario.manipulation)
                .ok_or_else(|| TeleopError::Sim("the scenario has no demonstration".into()))?,
        };
        Ok(Self {
            master,
            follower,
            trajectory,
            operator: operator.clone(),
        })
    }

    /// Teleoperates the follower through `follower_arm` from `master_arm` while the
    /// operator moves the master world's arm (and records, with a `writer`).
    fn run<M, F>(
        self,
        scenario: &Scenario,
        config: &TeleopConfig,
        mut master_arm: M,
        mut follower_arm: F,
        writer: Option<DatasetWriter>,
        interrupt: &Arc<AtomicBool>,
    ) -> Result<SimEpisode, TeleopError>
    where
        M: Arm<JOINTS> + Gripper + Send + 'static,
        F: Arm<JOINTS> + Gripper + Send + 'static,
    {
        let Self {
            master,
            follower,
            trajectory,
            operator,
        } = self;
        master_arm
            .enable()
            .map_err(|e| TeleopError::Master(e.kind()))?;
        follower_arm
            .enable()
            .map_err(|e| TeleopError::Follower(e.kind()))?;
        let end_s = trajectory.duration_s() / operator.speed + operator.settle_s;
        let period = TimeDelta::from_nanos((1e9 / config.control_rate_hz).round() as i64);
        // The world ends the session; the cycle cap (which counts cycles the wall-clock
        // loop skipped on an overloaded machine) is only a safety net.
        let max_cycles = 4 * (end_s * config.control_rate_hz).ceil() as u64 + 1000;
        let world = SimTeleopWorld {
            operator: master.arm(),
            start: master.now().max(follower.now()),
            master,
            follower: follower.clone(),
            trajectory,
            operator_config: operator,
            period,
            end_s,
            cycles: 0,
            interrupt: Arc::clone(interrupt),
        };
        let recording = match writer {
            Some(writer) => Some(Recording {
                writer,
                task: scenario.task.instruction.clone(),
                camera: Some(follower.camera().map_err(sim_err)?),
            }),
            None => None,
        };
        let result = run_session::<_, _, _, SimCamera>(
            config,
            master_arm,
            follower_arm,
            world,
            recording,
            max_cycles,
        )?;
        if let Some(e) = result.error {
            return Err(e);
        }
        let success = follower.task_status().map_err(sim_err)?.is_success();
        Ok(SimEpisode {
            stats: TeleopStats::from_samples(
                &result.samples,
                config.control_rate_hz,
                result.control_loop,
            ),
            success,
            recorded: result.recording.map(|(r, n)| (r.writer, n)),
            record_loop: result.record_loop,
            late_image_frames: result.late_image_frames,
            samples_not_queued: result.samples_not_queued,
        })
    }
}

/// One randomised expert demonstration: draws episode `seed`'s variation of `nominal`
/// within `ranges` ([`randomize`]: object pose and parameters, the follower's base pose
/// around the moved manipulation-ready pose), puts the follower's base there, lets the
/// scripted expert ([`ExpertPlanner`], made from `nominal`) plan the master's trajectory
/// from that actual base pose, and teleoperates (and, with a `writer`, records) it as
/// [`run_sim_episode_with`] does. Returns the episode and what was drawn.
///
/// # Errors
/// As [`run_sim_episode_with`]; [`TeleopError::Sim`] for ranges that do not give a
/// valid scenario; [`TeleopError::Expert`] when a waypoint is out of reach.
pub fn run_randomized_episode(
    nominal: &Scenario,
    planner: &ExpertPlanner,
    seed: u64,
    ranges: &RandomizationRanges,
    config: &TeleopConfig,
    writer: Option<DatasetWriter>,
    interrupt: &Arc<AtomicBool>,
) -> Result<(SimEpisode, EpisodeParams), TeleopError> {
    let (scenario, params) = randomize(nominal, seed, ranges).map_err(sim_err)?;
    let operator = OperatorConfig {
        follower_base: Some(params.base_pose),
        expert: Some(planner.clone()),
        ..OperatorConfig::default()
    };
    let ep = run_sim_episode_with(&scenario, seed, config, &operator, writer, interrupt)?;
    Ok((ep, params))
}

/// The file, under a dataset's root, that lists each randomised episode's draw: one JSON
/// object per line, `episode_index`, `seed`, `mode`, `success`, `frames` and the
/// [`EpisodeParams`] fields (SI units; poses as `{x_m, y_m, yaw_rad}`).
pub const EPISODE_PARAMS_FILE: &str = "meta/tonav_episodes.jsonl";

/// The [`EPISODE_PARAMS_FILE`] line of one episode.
#[must_use]
pub fn episode_params_json(
    episode_index: usize,
    mode: &str,
    success: bool,
    frames: u64,
    p: &EpisodeParams,
) -> String {
    let pose = |q: &PlanarPose| {
        format!(
            "{{\"x_m\":{},\"y_m\":{},\"yaw_rad\":{}}}",
            q.x_m, q.y_m, q.yaw_rad
        )
    };
    format!(
        "{{\"episode_index\":{episode_index},\"seed\":{},\"mode\":\"{mode}\",\"success\":{success},\
         \"frames\":{frames},\"stand_off_m\":{},\"lateral_m\":{},\"yaw_rad\":{},\
         \"object_x_m\":{},\"object_y_m\":{},\"object_yaw_rad\":{},\
         \"drawer_opening_m\":{},\"drawer_height_m\":{},\"button_height_m\":{},\
         \"lid_angle_rad\":{},\"object_pose\":{},\"base_pose\":{}}}",
        p.seed,
        p.stand_off_m,
        p.lateral_m,
        p.yaw_rad,
        p.object_x_m,
        p.object_y_m,
        p.object_yaw_rad,
        p.drawer_opening_m,
        p.drawer_height_m,
        p.button_height_m,
        p.lid_angle_rad,
        pose(&p.object_pose),
        pose(&p.base_pose),
    )
}

fn append_line(path: &Path, line: &str) -> Result<(), TeleopError> {
    use std::io::Write as _;
    let io = |e: std::io::Error| TeleopError::Sim(format!("{}: {e}", path.display()));
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    writeln!(f, "{line}").map_err(io)?;
    f.sync_all().map_err(io)
}

/// The `tonav teleop` command in the simulator.
#[derive(Clone, Debug, PartialEq)]
pub struct TeleopCommand {
    /// `(name, scenario file)` per task.
    pub tasks: Vec<(String, PathBuf)>,
    /// Record into `DIR/<task>/` (one LeRobot dataset per task).
    pub record: Option<PathBuf>,
    /// Teleoperate position-only (kd = 0) instead of coupled.
    pub position_only: bool,
    /// Also record `observation.environment_state`: the camera's RGB-D thumbnail
    /// (`tonav_policy::thumbnail`), for policies trained without the image.
    pub thumbnail: bool,
    /// Episodes to record per task (with `record`; [`run_randomized_command_with`]
    /// runs them without it too).
    pub episodes: usize,
}

/// Runs [`TeleopCommand`]: per task, the Fig. 2 comparison (coupled and position-only
/// at 1x and 2x speed, contact-free, printing lag, RMS error and loop jitter), then with `record`
/// `episodes` recorded episodes (1x, seeds 0, 1, ...; at 2x the follower lags enough
/// to miss the lamp button and the toilet lid), printing each dataset's size. Lines go to `out`.
/// Every scenario is read and every recording opened (created, or checked for its
/// teleoperation mode) before anything runs, so a bad file or an unwritable or
/// mixed-mode dataset is refused at once.
///
/// # Errors
/// Scenario, simulator and recording errors.
pub fn run_command(cmd: &TeleopCommand, out: &mut dyn FnMut(&str)) -> Result<(), TeleopError> {
    run_command_with(cmd, out, &Arc::new(AtomicBool::new(false)))
}

/// As [`run_command`], stopping within a control cycle once `interrupt` is set (Ctrl-C)
/// with [`TeleopError::Interrupted`]: the episode being recorded is discarded, those
/// finished before stay in the dataset.
///
/// # Errors
/// As [`run_command`]; [`TeleopError::Interrupted`].
pub fn run_command_with(
    cmd: &TeleopCommand,
    out: &mut dyn FnMut(&str),
    interrupt: &Arc<AtomicBool>,
) -> Result<(), TeleopError> {
    let config = mode_config(cmd);
    let tasks = prepare(cmd, &config, out)?;
    for (name, scenario, recording) in tasks {
        for speed in [1.0, 2.0] {
            let operator = OperatorConfig {
                speed,
                follower_at_ready_pose: false,
                ..OperatorConfig::default()
            };
            for (mode, config) in [
                ("coupled", TeleopConfig::coupled()),
                ("position-only", TeleopConfig::position_only()),
            ] {
                let ep = run_sim_episode_with(
                    &scenario,
                    scenario.seed,
                    &config,
                    &operator,
                    None,
                    interrupt,
                )?;
                out(&format!("{name} {speed}x {mode:>13}: {}", ep.stats));
            }
        }
        if let Some((mut writer, root)) = recording {
            for e in 0..cmd.episodes {
                let operator = OperatorConfig::default();
                let ep = run_sim_episode_with(
                    &scenario,
                    e as u64,
                    &config,
                    &operator,
                    Some(writer),
                    interrupt,
                )?;
                let (w, frames) = ep
                    .recorded
                    .ok_or_else(|| TeleopError::Sim("recording lost".into()))?;
                writer = w;
                out(&format!(
                    "{name}: recorded episode {} ({}x, {frames} frames, success {}, lag with contact {:.1} ms)",
                    writer.episode_count().saturating_sub(1),
                    operator.speed,
                    ep.success,
                    ep.stats.mean_lag_s.unwrap_or(f64::NAN) * 1e3
                ));
            }
            out(&dataset_line(name, &root, &writer));
        }
    }
    Ok(())
}

/// The closing line of a task's recording: where its dataset is and what it holds.
fn dataset_line(name: &str, root: &Path, writer: &DatasetWriter) -> String {
    format!(
        "{name}: dataset {} holds {} episodes, {} frames, {} bytes",
        root.display(),
        writer.info().total_episodes,
        writer.info().total_frames,
        dir_size(root)
    )
}

fn mode_config(cmd: &TeleopCommand) -> TeleopConfig {
    if cmd.position_only {
        TeleopConfig::position_only()
    } else {
        TeleopConfig::coupled()
    }
}

type Prepared<'a> = Vec<(&'a String, Scenario, Option<(DatasetWriter, PathBuf)>)>;

/// Every scenario read and every recording opened before any work, so that a bad file
/// or an unwritable or mixed-mode dataset is refused up front, not after the others.
fn prepare<'a>(
    cmd: &'a TeleopCommand,
    config: &TeleopConfig,
    out: &mut dyn FnMut(&str),
) -> Result<Prepared<'a>, TeleopError> {
    let mut tasks = Vec::with_capacity(cmd.tasks.len());
    for (name, file) in &cmd.tasks {
        let scenario = Scenario::from_file(file).map_err(sim_err)?;
        let writer = match &cmd.record {
            Some(dir) => {
                let (w, h) = Sim::new(&scenario)
                    .and_then(|s| s.camera())
                    .map(|c| tonav_hw::RgbdCamera::intrinsics(&c).size())
                    .map_err(sim_err)?;
                let mut spec = DatasetSpec::piper_arm(config.record_rate_hz, Some((w, h)));
                if cmd.thumbnail {
                    spec.environment_state = Some(tonav_policy::thumbnail::thumbnail_names());
                }
                spec.extra.insert(
                    TASK_KEY.to_owned(),
                    crate::mission::sim::task_name(scenario.task.kind).into(),
                );
                let root = dir.join(name);
                Some((open_recording(&root, spec, cmd.position_only, out)?, root))
            }
            None => None,
        };
        tasks.push((name, scenario, writer));
    }
    Ok(tasks)
}

/// `tonav teleop --randomize`: per task of `cmd`, `cmd.episodes` randomised expert
/// demonstrations ([`run_randomized_episode`], ranges [`RandomizationRanges::for_task`])
/// in `cmd`'s mode, without the Fig. 2 comparison. With `cmd.record` each is recorded
/// into `DIR/<task>/` (opened up front as [`run_command_with`] does), its draw appended
/// to [`EPISODE_PARAMS_FILE`]; the episode seeds continue from the episodes the dataset
/// already holds (0, 1, ... without `record`), so appending never repeats a draw. Prints
/// each episode's draw, success and wall time, and the expert's success rate. Stops
/// within a control cycle once `interrupt` is set, as [`run_command_with`] does.
///
/// # Errors
/// As [`run_command_with`]; [`TeleopError::Expert`] when a waypoint is out of reach.
pub fn run_randomized_command_with(
    cmd: &TeleopCommand,
    out: &mut dyn FnMut(&str),
    interrupt: &Arc<AtomicBool>,
) -> Result<(), TeleopError> {
    let config = mode_config(cmd);
    let tasks = prepare(cmd, &config, out)?;
    for (name, scenario, recording) in tasks {
        run_randomized(cmd, name, &scenario, &config, recording, out, interrupt)?;
    }
    Ok(())
}

/// The [`run_randomized_command_with`] work of one task.
fn run_randomized(
    cmd: &TeleopCommand,
    name: &str,
    scenario: &Scenario,
    config: &TeleopConfig,
    recording: Option<(DatasetWriter, PathBuf)>,
    out: &mut dyn FnMut(&str),
    interrupt: &Arc<AtomicBool>,
) -> Result<(), TeleopError> {
    let planner = ExpertPlanner::new(scenario)?;
    let ranges = RandomizationRanges::for_task(scenario);
    let mode = if cmd.position_only {
        POSITION_ONLY
    } else {
        COUPLED
    };
    let (mut writer, root) = match recording {
        Some((w, root)) => (Some(w), Some(root)),
        None => (None, None),
    };
    let first_seed = writer.as_ref().map_or(0, DatasetWriter::episode_count) as u64;
    let mut successes = 0usize;
    let mut wall_s = 0.0;
    for e in 0..cmd.episodes {
        let seed = first_seed + e as u64;
        let started = std::time::Instant::now();
        let (ep, p) = run_randomized_episode(
            scenario,
            &planner,
            seed,
            &ranges,
            config,
            writer.take(),
            interrupt,
        )?;
        let took = started.elapsed().as_secs_f64();
        wall_s += took;
        successes += usize::from(ep.success);
        let frames = match (ep.recorded, &root) {
            (Some((w, frames)), Some(root)) => {
                let index = w.episode_count().saturating_sub(1);
                append_line(
                    &root.join(EPISODE_PARAMS_FILE),
                    &episode_params_json(index, mode, ep.success, frames, &p),
                )?;
                writer = Some(w);
                frames
            }
            (None, Some(_)) => return Err(TeleopError::Sim("recording lost".into())),
            _ => 0,
        };
        out(&format!(
            "{name}: randomised episode seed {seed} ({mode}): success {}, {frames} frames \
             ({} with a late image, {} samples not queued), base offset {:+.1} mm stand-off {:+.1} mm lateral {:+.2} deg, object \
             {:+.1}/{:+.1} mm {:+.2} deg, {took:.1} s",
            ep.success,
            ep.late_image_frames,
            ep.samples_not_queued,
            p.stand_off_m * 1e3,
            p.lateral_m * 1e3,
            p.yaw_rad.to_degrees(),
            p.object_x_m * 1e3,
            p.object_y_m * 1e3,
            p.object_yaw_rad.to_degrees(),
        ));
    }
    out(&format!(
        "{name}: expert ({mode}) succeeded in {successes}/{} randomised episodes, {:.1} s per episode",
        cmd.episodes,
        if cmd.episodes > 0 {
            wall_s / cmd.episodes as f64
        } else {
            0.0
        }
    ));
    if let (Some(w), Some(root)) = (writer, root) {
        out(&dataset_line(name, &root, &w));
    }
    Ok(())
}

/// The `meta/info.json` key under which a `tonav teleop --record` dataset names its task
/// (`drawer`, `lamp`, `toilet-lid`), so that `tonav eval` can refuse a checkpoint trained
/// on another task's demonstrations. Datasets recorded before it existed lack it.
pub const TASK_KEY: &str = "tonav_task";

/// The `meta/info.json` key under which a `tonav teleop --record` dataset notes how its
/// demonstrations were teleoperated: [`COUPLED`] or [`POSITION_ONLY`].
pub const TELEOP_MODE_KEY: &str = "tonav_teleop_mode";
/// [`TELEOP_MODE_KEY`] of velocity-coupled demonstrations (the paper's AVTF).
pub const COUPLED: &str = "coupled";
/// [`TELEOP_MODE_KEY`] of position-only demonstrations (`--position-only`, kd = 0).
pub const POSITION_ONLY: &str = "position_only";

/// The dataset at `root` to append demonstrations of one mode to: created from `spec`
/// with the mode noted under [`TELEOP_MODE_KEY`] if `root` holds none, else opened. A
/// dataset of the other mode is refused, so that the two never mix under one task
/// string; one recorded before the mode was noted is appended to with a note sent to
/// `out`.
///
/// # Errors
/// [`TeleopError::InvalidConfig`] for a dataset of the other mode; dataset errors.
pub fn open_recording(
    root: &Path,
    mut spec: DatasetSpec,
    position_only: bool,
    out: &mut dyn FnMut(&str),
) -> Result<DatasetWriter, TeleopError> {
    let mode = if position_only {
        POSITION_ONLY
    } else {
        COUPLED
    };
    if !root.join("meta/info.json").exists() {
        spec.extra.insert(TELEOP_MODE_KEY.to_owned(), mode.into());
        return Ok(DatasetWriter::create(root, spec)?);
    }
    let writer = DatasetWriter::open(root)?;
    let has = writer.info().features.contains_key(ENVIRONMENT_STATE);
    if has != spec.environment_state.is_some() {
        return Err(TeleopError::InvalidConfig {
            what: "--thumbnail",
            why: format!(
                "{} was recorded {} the thumbnail (observation.environment_state); record \
                 {} into another directory",
                root.display(),
                if has { "with" } else { "without" },
                if has { "without it" } else { "with it" },
            ),
        });
    }
    match writer.info().extra.get(TELEOP_MODE_KEY).map(|v| v.as_str()) {
        Some(Some(m)) if m == mode => {}
        Some(found) => {
            return Err(TeleopError::InvalidConfig {
                what: "--position-only",
                why: format!(
                    "{} holds {} demonstrations; record {mode} ones into another directory",
                    root.display(),
                    found.unwrap_or("unknown")
                ),
            });
        }
        None => out(&format!(
            "note: {} does not say how its demonstrations were teleoperated (recorded \
             before the mode was noted); appending {mode} ones",
            root.display()
        )),
    }
    Ok(writer)
}

fn dir_size(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                total += e.metadata().map(|m| m.len()).unwrap_or(0);
            }
        }
    }
    total
}
