//! The simulator node (`tonav-dora-sim`): the built-in simulator behind the dataflow.
//!
//! Inputs `advance` (step to a time), `twist` and `joint_command`; outputs `image` and
//! `depth` (the RealSense hub node's encoding), `instances` (for the simulated
//! segmenter), `odometry`, `joint_state`, then `sim_state` (the time and the ground
//! truth), in that order, after each step. A frame is sent when the camera rendered a
//! new one (its rate is the scenario's).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use dora_node_api::dora_core::config::DataId;
use dora_node_api::futures::StreamExt;
use dora_node_api::{DoraNode, Event, IntoArrow, MetadataParameters};
use tonav_core::Timestamp;
use tonav_hw::{Arm, MobileBase, Pacer, RgbdCamera};
use tonav_sim::{Scenario, Sim, SimPacer};

use crate::NodeError;
use crate::contract::{self, JointCommand, SimState, ids};

/// What the simulator node is told on its command line.
#[derive(Clone, Debug, PartialEq)]
pub struct SimNodeOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// A seed instead of the scenario's.
    pub seed: Option<u64>,
    /// Keep simulated time at most this many times as fast as the wall clock (`None`:
    /// as fast as asked).
    pub real_time_factor: Option<f64>,
    /// A fault: send no frames from `start` for `duration` seconds of simulated time
    /// (the camera stalls; the messages stop crossing the dataflow).
    pub camera_stall_s: Option<(f64, f64)>,
}

fn send(
    node: &mut DoraNode,
    output: &str,
    params: MetadataParameters,
    data: impl IntoArrow,
) -> Result<(), NodeError> {
    node.send_output(DataId::from(output.to_owned()), params, data)
        .map_err(|e| NodeError::Dora(format!("sending {output}: {e}")))
}

/// Runs the node until its inputs close or it is stopped.
///
/// # Errors
/// A scenario that does not load, the simulator's errors, dora's.
pub fn run(options: &SimNodeOptions) -> Result<(), NodeError> {
    let mut scenario = Scenario::from_file(&options.scenario)
        .map_err(|e| NodeError::Setup(format!("{}: {e}", options.scenario.display())))?;
    if let Some(seed) = options.seed {
        scenario.seed = seed;
    }
    let sim_err = |e: tonav_sim::SimError| NodeError::Setup(format!("simulator: {e}"));
    let sim = Sim::new(&scenario).map_err(sim_err)?;
    let mut arm = sim.arm();
    let mut base = sim.base();
    let mut camera = sim.camera().map_err(sim_err)?;
    let mut pacer = SimPacer::new(sim.clone());
    let (mut node, mut events) =
        DoraNode::init_from_env().map_err(|e| NodeError::Dora(format!("init: {e}")))?;
    let started = Instant::now();
    let mut last_frame: Option<Timestamp> = None;
    while let Some(event) = dora_node_api::futures::executor::block_on(events.next()) {
        let (id, metadata, data) = match event {
            Event::Input { id, metadata, data } => (id, metadata, data),
            Event::Stop(_) => break,
            _ => continue,
        };
        let p = &metadata.parameters;
        match id.as_str() {
            ids::TWIST => match contract::decode_twist(&data, p) {
                Ok(t) => base.send_twist(&t).map_err(sim_err)?,
                Err(r) => eprintln!("tonav-dora-sim: twist {r}"),
            },
            ids::JOINT_COMMAND => match contract::decode_joint_command(&data, p) {
                Ok(JointCommand::Mit(c)) => arm.send_mit(&c).map_err(sim_err)?,
                Ok(JointCommand::Position(q)) => arm.send_position(&q).map_err(sim_err)?,
                Ok(JointCommand::Enable) => arm.enable().map_err(sim_err)?,
                Ok(JointCommand::Disable) => arm.disable().map_err(sim_err)?,
                Err(r) => eprintln!("tonav-dora-sim: joint_command {r}"),
            },
            ids::ADVANCE => {
                let (deadline, step) = match contract::decode_advance(&data, p) {
                    Ok(t) => t,
                    Err(r) => {
                        eprintln!("tonav-dora-sim: advance {r}");
                        continue;
                    }
                };
                if deadline > sim.now() {
                    pacer.wait_until(deadline).map_err(sim_err)?;
                }
                if let Some(f) = options.real_time_factor {
                    let ahead = sim.now().as_secs_f64() / f - started.elapsed().as_secs_f64();
                    if ahead > 0.0 {
                        std::thread::sleep(Duration::from_secs_f64(ahead));
                    }
                }
                let t_s = sim.now().as_secs_f64();
                let stalled = options
                    .camera_stall_s
                    .is_some_and(|(start, len)| t_s >= start && t_s < start + len);
                let frame = camera.capture().map_err(sim_err)?;
                if last_frame != Some(frame.stamp) && !stalled {
                    last_frame = Some(frame.stamp);
                    let (w, h) = frame.intrinsics.size();
                    let stamp = frame.stamp;
                    let (rgb, pi) = contract::encode_image(&frame);
                    let (mm, pd) = contract::encode_depth(&frame);
                    send(&mut node, ids::IMAGE, pi, rgb)?;
                    send(&mut node, ids::DEPTH, pd, mm)?;
                    let (ids_px, pn) =
                        contract::encode_instances(stamp, w, h, camera.instance_ids());
                    send(&mut node, ids::INSTANCES, pn, ids_px)?;
                }
                let odo = base.read_odometry().map_err(sim_err)?;
                let (v, po) = contract::encode_odometry(&odo);
                send(&mut node, ids::ODOMETRY, po, v)?;
                let state = arm.read_state().map_err(sim_err)?;
                let enabled = arm.is_enabled().map_err(sim_err)?;
                let (v, pj) = contract::encode_joint_state(&state, enabled);
                send(&mut node, ids::JOINT_STATE, pj, v)?;
                let gt = sim.ground_truth().map_err(sim_err)?;
                let status = sim.task_status().map_err(sim_err)?;
                let (now, ps) = contract::encode_sim_state(&SimState {
                    now: sim.now(),
                    task_success: status.is_success(),
                    world_from_base: gt.world_from_base,
                    base_collisions: gt.base_collisions,
                    step,
                });
                send(&mut node, ids::SIM_STATE, ps, now)?;
            }
            other => eprintln!("tonav-dora-sim: unknown input {other}"),
        }
    }
    Ok(())
}
