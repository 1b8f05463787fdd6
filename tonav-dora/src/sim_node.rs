//! The simulator node (`tonav-dora-sim`): the built-in simulator behind the dataflow.
//!
//! Inputs `advance` (step to a time), `twist` and `joint_command`; outputs `image` and
//! `depth` (the RealSense hub node's encoding), `instances` (for the simulated
//! segmenter), `odometry`, `joint_state`, then `sim_state` (the time and the ground
//! truth), in that order, after each step. A frame is sent when the camera rendered a
//! new one (its rate is the scenario's).

use std::time::{Duration, Instant};

use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, IntoArrow, MetadataParameters};
use tonav_core::Timestamp;
use tonav_hw::{Arm, MobileBase, Pacer, RgbdCamera};
use tonav_sim::{Sim, SimPacer};

use crate::contract::{self, Advance, JointCommand, SimState, ids};
use crate::{NodeError, ScenarioChoice, next_input};

/// What the simulator node is told on its command line.
#[derive(Clone, Debug, PartialEq)]
pub struct SimNodeOptions {
    /// The scenario and its seed.
    pub scenario: ScenarioChoice,
    /// Keep simulated time at most this many times as fast as the wall clock (`None`:
    /// as fast as asked).
    pub real_time_factor: Option<f64>,
    /// A fault: send no frames from `start` for `duration` seconds of simulated time
    /// (the camera stalls; the messages stop crossing the dataflow).
    pub camera_stall_s: Option<(f64, f64)>,
}

/// How long a step waits for the last commands sent before it (they come on other
/// inputs, which dora does not order against `advance`) before it is taken without
/// them (a message lost on the way).
pub const COMMAND_WAIT: Duration = Duration::from_millis(300);

/// The simulator and its devices, and what the node has sent.
struct SimNode {
    sim: Sim,
    arm: tonav_sim::SimArm,
    base: tonav_sim::SimBase,
    camera: tonav_sim::SimCamera,
    pacer: SimPacer,
    node: DoraNode,
    started: Instant,
    last_frame: Option<Timestamp>,
    /// The numbers of the newest `twist` and `joint_command` received.
    seen: (u64, u64),
}

impl SimNode {
    fn send(
        &mut self,
        output: &str,
        params: MetadataParameters,
        data: impl IntoArrow,
    ) -> Result<(), NodeError> {
        self.node
            .send_output(DataId::from(output.to_owned()), params, data)
            .map_err(|e| NodeError::Dora(format!("sending {output}: {e}")))
    }

    /// Applies one command (or says why it could not).
    fn command(
        &mut self,
        input: &str,
        p: &MetadataParameters,
        data: &dora_node_api::DoraArray,
    ) -> Result<(), NodeError> {
        let seq = contract::command_seq(p);
        if input == ids::TWIST {
            self.seen.0 = self.seen.0.max(seq);
            match contract::decode_twist(data, p) {
                Ok(t) => self.base.send_twist(&t)?,
                Err(r) => eprintln!("tonav-dora-sim: twist {r}"),
            }
            return Ok(());
        }
        self.seen.1 = self.seen.1.max(seq);
        match contract::decode_joint_command(data, p) {
            Ok(JointCommand::Mit(c)) => self.arm.send_mit(&c)?,
            Ok(JointCommand::Position(q)) => self.arm.send_position(&q)?,
            Ok(JointCommand::Enable) => self.arm.enable()?,
            Ok(JointCommand::Disable) => self.arm.disable()?,
            Err(r) => eprintln!("tonav-dora-sim: joint_command {r}"),
        }
        Ok(())
    }

    /// Steps to the advance's deadline and sends what the mission reads.
    fn step(&mut self, advance: &Advance, options: &SimNodeOptions) -> Result<(), NodeError> {
        if advance.deadline > self.sim.now() {
            self.pacer.wait_until(advance.deadline)?;
        }
        if let Some(f) = options.real_time_factor {
            let ahead = self.sim.now().as_secs_f64() / f - self.started.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
        let t_s = self.sim.now().as_secs_f64();
        let stalled = options
            .camera_stall_s
            .is_some_and(|(start, len)| t_s >= start && t_s < start + len);
        let frame = self.camera.capture()?;
        if self.last_frame != Some(frame.stamp) && !stalled {
            let stamp = frame.stamp;
            let (w, h) = frame.intrinsics.size();
            let (rgb, pi) = contract::encode_image(&frame);
            let (mm, pd) = contract::encode_depth(&frame);
            let (ids_px, pn) = contract::encode_instances(stamp, w, h, self.camera.instance_ids());
            self.last_frame = Some(stamp);
            self.send(ids::IMAGE, pi, rgb)?;
            self.send(ids::DEPTH, pd, mm)?;
            self.send(ids::INSTANCES, pn, ids_px)?;
        }
        let odo = self.base.read_odometry()?;
        let (v, po) = contract::encode_odometry(&odo);
        self.send(ids::ODOMETRY, po, v)?;
        let state = self.arm.read_state()?;
        let enabled = self.arm.is_enabled()?;
        let (v, pj) = contract::encode_joint_state(&state, enabled);
        self.send(ids::JOINT_STATE, pj, v)?;
        let gt = self.sim.ground_truth()?;
        let status = self.sim.task_status()?;
        let (now, ps) = contract::encode_sim_state(&SimState {
            now: self.sim.now(),
            task_success: status.is_success(),
            world_from_base: gt.world_from_base,
            base_collisions: gt.base_collisions,
            step: advance.step,
        });
        self.send(ids::SIM_STATE, ps, now)
    }
}

/// Runs the node until its inputs close or it is stopped.
///
/// A step is taken once the last commands the mission sent before asking for it have
/// arrived (`advance` names them), or after [`COMMAND_WAIT`].
///
/// # Errors
/// A scenario that does not load, the simulator's errors, dora's.
pub fn run(options: &SimNodeOptions) -> Result<(), NodeError> {
    let sim = Sim::new(&options.scenario.load()?)?;
    let (node, mut events) =
        DoraNode::init_from_env().map_err(|e| NodeError::Dora(format!("init: {e}")))?;
    let mut s = SimNode {
        arm: sim.arm(),
        base: sim.base(),
        camera: sim.camera()?,
        pacer: SimPacer::new(sim.clone()),
        sim,
        node,
        started: Instant::now(),
        last_frame: None,
        seen: (0, 0),
    };
    let mut pending: Option<(Advance, Instant)> = None;
    while let Some((id, metadata, data)) = next_input(&mut events) {
        let p = &metadata.parameters;
        match id.as_str() {
            ids::TWIST | ids::JOINT_COMMAND => s.command(id.as_str(), p, &data)?,
            ids::ADVANCE => match contract::decode_advance(&data, p) {
                // A repeated step keeps the time the first asking began.
                Ok(a) => {
                    let since = pending
                        .filter(|(q, _)| q.step == a.step)
                        .map_or_else(Instant::now, |(_, t)| t);
                    pending = Some((a, since));
                }
                Err(r) => eprintln!("tonav-dora-sim: advance {r}"),
            },
            other => eprintln!("tonav-dora-sim: unknown input {other}"),
        }
        if let Some((a, since)) = pending {
            let complete = s.seen.0 >= a.last_twist && s.seen.1 >= a.last_joint_command;
            if complete || since.elapsed() >= COMMAND_WAIT {
                if !complete {
                    eprintln!(
                        "tonav-dora-sim: step {} taken without its last commands \
                         (twist {} of {}, joint command {} of {})",
                        a.step, s.seen.0, a.last_twist, s.seen.1, a.last_joint_command
                    );
                }
                s.step(&a, options)?;
                pending = None;
            }
        }
    }
    Ok(())
}
