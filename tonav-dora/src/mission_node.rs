//! The mission node (`tonav-dora-mission`): `tonav::mission::run_mission` with the
//! camera and the segmenter over the dataflow ([`crate::link`]), and
//! - `--sim`: the arm and the base over the dataflow too, in lockstep with the
//!   simulator node, the report's ground truth from its `sim_state`;
//! - `--robot` (feature `robot`): the Piper arm over SocketCAN and the Go2-W base over
//!   DDS, checked at start-up as `tonav robot` checks them, on Unix time.
//!
//! The mission's task (instruction, query, plan, stand-off, demonstration) comes from
//! a scenario file, as in `tonav sim`. The report is the one `tonav sim` writes; the
//! link's statistics (frames, answers, refused messages by reason) go beside it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use crate::link::{
    Clocking, LinkArm, LinkBase, LinkCamera, LinkMonitor, LinkPacer, LinkSegmenter, LinkStats,
    MissionLink,
};
use crate::{NodeError, ScenarioChoice};
use dora_node_api::DoraNode;
use tonav::mission::sim::{SimRunOptions, demonstrator, scenario_task};
use tonav::mission::{MissionConfig, MissionReport, Robot, run_mission};

/// Which devices the mission drives.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MissionDevices {
    /// The simulator node's, over the dataflow, in lockstep.
    Sim,
    /// The real drivers: the Piper arm on this SocketCAN interface and, if given, the
    /// Go2-W base (`Some(None)`: all interfaces; `Some(Some(ip))`: this machine's
    /// address on the robot's network).
    Robot {
        /// SocketCAN interface of the arm.
        arm: String,
        /// The Go2-W base.
        base: Option<Option<std::net::IpAddr>>,
    },
}

/// What the mission node is told on its command line.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionNodeOptions {
    /// The devices.
    pub devices: MissionDevices,
    /// The scenario with the task (and, simulated, the world the simulator node runs;
    /// every node must be given the same file and seed).
    pub scenario: ScenarioChoice,
    /// A mission configuration file (`None`: the defaults).
    pub config: Option<PathBuf>,
    /// Where to write the report (JSON, as `tonav sim --report`).
    pub report: Option<PathBuf>,
    /// Where to write the link's statistics (JSON).
    pub stats: Option<PathBuf>,
    /// How long to wait for a mask answer in lockstep, s.
    pub answer_wait_s: f64,
}

/// A finished mission.
#[derive(Debug)]
pub struct MissionNodeRun {
    /// The report.
    pub report: MissionReport,
    /// What the link saw.
    pub stats: LinkStats,
}

fn write_json(path: &PathBuf, value: &impl serde::Serialize) -> Result<(), NodeError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| NodeError::Setup(format!("{}: {e}", path.display())))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| NodeError::Setup(format!("creating {}: {e}", dir.display())))?;
    }
    std::fs::write(path, text + "\n")
        .map_err(|e| NodeError::Setup(format!("writing {}: {e}", path.display())))
}

/// Runs the mission on the dataflow.
///
/// # Errors
/// A scenario or configuration that does not load, the mission's errors, dora's.
pub fn run(options: &MissionNodeOptions) -> Result<MissionNodeRun, NodeError> {
    let scenario = options.scenario.load()?;
    let config = match &options.config {
        Some(p) => MissionConfig::from_path(p).map_err(NodeError::Mission)?,
        None => MissionConfig::default(),
    };
    if !(options.answer_wait_s.is_finite() && options.answer_wait_s > 0.0) {
        return Err(NodeError::Setup(format!(
            "--answer-wait-s must be finite and > 0, got {}",
            options.answer_wait_s
        )));
    }
    let camera_config = &scenario.robot.camera;
    let base_from_camera = camera_config.base_from_camera();
    let intrinsics = camera_config
        .intrinsics()
        .map_err(|e| NodeError::Setup(e.to_string()))?;
    let interrupt = Arc::new(AtomicBool::new(false));
    let clocking = match options.devices {
        MissionDevices::Sim => Clocking::Lockstep,
        MissionDevices::Robot { .. } => Clocking::Wall,
    };
    let (node, events) =
        DoraNode::init_from_env().map_err(|e| NodeError::Dora(format!("init: {e}")))?;
    let link = MissionLink::new(
        node,
        events,
        clocking,
        Some(intrinsics),
        Duration::from_secs_f64(options.answer_wait_s),
        interrupt.clone(),
    )
    .shared();
    let device = |what: &'static str| {
        move |e: crate::link::LinkError| {
            NodeError::Mission(tonav::mission::MissionError::device(what, &e))
        }
    };
    link.borrow_mut()
        .wait_for_frame(Duration::from_secs(30))
        .map_err(device("camera"))?;
    let camera = LinkCamera::new(link.clone()).map_err(device("camera"))?;
    let segmenter = LinkSegmenter::new(link.clone());
    let task = scenario_task(&scenario, &SimRunOptions::default());
    let mut progress = |_, line: &str| println!("{line}");
    let mut source = demonstrator(&scenario, &mut progress).map_err(NodeError::Mission)?;
    let mut pacer = LinkPacer(link.clone());
    let report = match &options.devices {
        MissionDevices::Sim => {
            let mut robot = Robot::piper(
                LinkArm(link.clone()),
                LinkBase(link.clone()),
                camera,
                segmenter,
                base_from_camera,
            );
            let mut monitor = LinkMonitor::new(
                link.clone(),
                Some(scenario.manipulation.ready_pose.to_pose3()),
            );
            run_mission(
                &config,
                &mut robot,
                &mut pacer,
                &task,
                &mut source,
                &mut monitor,
                &mut progress,
                &interrupt,
            )
        }
        MissionDevices::Robot { arm, base } => robot::run(
            arm,
            *base,
            &config,
            camera,
            segmenter,
            base_from_camera,
            &mut pacer,
            &task,
            &mut source,
            &mut progress,
            &interrupt,
        ),
    }
    .map_err(NodeError::Mission)?;
    let stats = link.borrow().stats().clone();
    if let Some(p) = &options.report {
        write_json(p, &report)?;
    }
    if let Some(p) = &options.stats {
        write_json(p, &stats)?;
    }
    Ok(MissionNodeRun { report, stats })
}

#[cfg(all(feature = "robot", target_os = "linux"))]
mod robot {
    use std::sync::atomic::AtomicBool;

    use tonav::hw::can::socketcan::SocketCanBus;
    use tonav::hw::go2::{DdsConfig, Go2Config, Go2DdsBase};
    use tonav::hw::piper::{PiperArm, PiperConfig};
    use tonav::mission::robot::{PreflightOptions, check_arm, check_base};
    use tonav::mission::{
        ChunkSource, MissionConfig, MissionError, MissionReport, MissionTask, Robot, Stage,
        run_mission,
    };
    use tonav_core::Pose3;

    use crate::link::{LinkCamera, LinkPacer, LinkSegmenter, UnixClock};

    #[allow(clippy::too_many_arguments)]
    pub(super) fn run(
        iface: &str,
        base: Option<Option<std::net::IpAddr>>,
        config: &MissionConfig,
        camera: LinkCamera,
        segmenter: LinkSegmenter,
        base_from_camera: Pose3,
        pacer: &mut LinkPacer,
        task: &MissionTask,
        source: &mut dyn ChunkSource,
        progress: &mut dyn FnMut(Stage, &str),
        interrupt: &AtomicBool,
    ) -> Result<MissionReport, MissionError> {
        let Some(addr) = base else {
            return Err(MissionError::Refused(
                "--robot needs the base (--base go2[:ADDR]): the mission drives it".into(),
            ));
        };
        let bus = SocketCanBus::open(iface).map_err(|e| {
            MissionError::Refused(format!(
                "cannot open the CAN interface {iface}: {e} (bring it up first: ip link set \
                 {iface} up type can bitrate 1000000); nothing was sent"
            ))
        })?;
        let mut arm = PiperArm::new(bus, UnixClock, PiperConfig::default())
            .map_err(|e| MissionError::device("arm", &e))?;
        let options = PreflightOptions::default();
        check_arm(&mut arm, pacer, &options, interrupt)?;
        let dds = DdsConfig {
            only_networks: addr.into_iter().collect(),
            ..DdsConfig::default()
        };
        let mut base = Go2DdsBase::connect(&dds, Go2Config::default())
            .map_err(|e| MissionError::device("base", &e))?;
        check_base(&mut base, pacer, &options, interrupt)?;
        let mut robot = Robot::piper(arm, base, camera, segmenter, base_from_camera);
        run_mission(
            config,
            &mut robot,
            pacer,
            task,
            source,
            &mut (),
            progress,
            interrupt,
        )
    }
}

#[cfg(not(all(feature = "robot", target_os = "linux")))]
mod robot {
    use std::sync::atomic::AtomicBool;

    use tonav::mission::{
        ChunkSource, MissionConfig, MissionError, MissionReport, MissionTask, Stage,
    };
    use tonav_core::Pose3;

    use crate::link::{LinkCamera, LinkPacer, LinkSegmenter};

    #[allow(clippy::too_many_arguments)]
    pub(super) fn run(
        iface: &str,
        _base: Option<Option<std::net::IpAddr>>,
        _config: &MissionConfig,
        _camera: LinkCamera,
        _segmenter: LinkSegmenter,
        _base_from_camera: Pose3,
        _pacer: &mut LinkPacer,
        _task: &MissionTask,
        _source: &mut dyn ChunkSource,
        _progress: &mut dyn FnMut(Stage, &str),
        _interrupt: &AtomicBool,
    ) -> Result<MissionReport, MissionError> {
        Err(MissionError::Refused(format!(
            "--arm {iface}: this build has no robot drivers (Linux, cargo feature `robot`: \
             cargo build --release -p tonav-dora --features robot); nothing was sent"
        )))
    }
}
