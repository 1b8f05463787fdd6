//! The simulated segmenter node (`tonav-dora-sim-segmenter`): the simulator's
//! ground-truth segmenter ([`tonav_sim::SegmenterModel`]) answering `mask_request`s in
//! the SAM2 hub node's encoding, from the `instances` the simulator node publishes.
//!
//! Its answers carry `tonav_latency_s`, the latency the model drew (the mission holds
//! an answer until the simulated time has passed it), and `tonav_lost` for a request
//! the model lost, so that the mission need not wait for an answer that never comes.

use std::collections::VecDeque;
use std::path::PathBuf;

use dora_node_api::DoraNode;
use dora_node_api::dora_core::config::DataId;
use tonav_sim::{ModelAnswer, SegmenterModel, Sim, instance_named};

use crate::contract::{self, InstanceFrame, MaskAnswer, ids};
use crate::{NodeError, ScenarioChoice, next_input};

/// How many frames of instance ids the node keeps, newest last.
pub const KEPT_FRAMES: usize = 16;

/// What the segmenter node is told on its command line.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmenterNodeOptions {
    /// The scenario (its `[segmenter]` and `[faults]` and the object labels) and its
    /// seed.
    pub scenario: ScenarioChoice,
    /// A fault for tests: abort the process (as a crash or a kill would end it) on
    /// receiving this many requests.
    pub abort_after_requests: Option<u64>,
    /// With `abort_after_requests`: abort only if this file does not exist, and create
    /// it first, so that the node dora restarts runs on.
    pub fault_marker: Option<PathBuf>,
}

/// Runs the node until its inputs close or it is stopped.
///
/// # Errors
/// A scenario that does not load, dora's errors.
pub fn run(options: &SegmenterNodeOptions) -> Result<(), NodeError> {
    let scenario = options.scenario.load()?;
    // The world only for its objects' labels; it never steps here.
    let sim = Sim::new(&scenario)?;
    let instances = sim.instances()?;
    let target = sim.target_instance()?;
    let mut model = SegmenterModel::new(&scenario);
    let (mut node, mut events) =
        DoraNode::init_from_env().map_err(|e| NodeError::Dora(format!("init: {e}")))?;
    let mut frames: VecDeque<InstanceFrame> = VecDeque::with_capacity(KEPT_FRAMES);
    let mut requests = 0_u64;
    while let Some((id, metadata, data)) = next_input(&mut events) {
        let p = &metadata.parameters;
        match id.as_str() {
            ids::INSTANCES => match contract::decode_instances(&data, p) {
                Ok(f) => {
                    if frames.len() == KEPT_FRAMES {
                        frames.pop_front();
                    }
                    frames.push_back(f);
                }
                Err(r) => eprintln!("tonav-dora-sim-segmenter: instances {r}"),
            },
            ids::MASK_REQUEST => {
                let request = match contract::decode_mask_request(&data, p) {
                    Ok(r) => r,
                    Err(r) => {
                        eprintln!("tonav-dora-sim-segmenter: mask_request {r}");
                        continue;
                    }
                };
                requests += 1;
                let marked = options.fault_marker.as_ref().is_some_and(|m| m.exists());
                if !marked && options.abort_after_requests.is_some_and(|n| requests >= n) {
                    if let Some(m) = &options.fault_marker {
                        std::fs::write(m, b"aborted\n")
                            .map_err(|e| NodeError::Setup(format!("{}: {e}", m.display())))?;
                    }
                    eprintln!("tonav-dora-sim-segmenter: aborting on request {requests} (fault)");
                    std::process::abort();
                }
                let frame = frames.iter().rev().find(|f| f.stamp == request.captured_at);
                let mut answer = MaskAnswer {
                    captured_at: request.captured_at,
                    request: request.request,
                    size: request.size,
                    mask: None,
                    latency_s: None,
                    lost: true,
                };
                if let Some(f) = frame {
                    let t_s = request.sent_at.unwrap_or(request.captured_at).as_secs_f64();
                    let inst = instance_named(&request.query, &instances, target);
                    let drawn =
                        model.answer(t_s, &f.ids, f.width as usize, f.height as usize, inst);
                    if let ModelAnswer::Answer { latency_s, mask } = drawn {
                        answer.size = (f.width, f.height);
                        answer.mask = mask;
                        answer.latency_s = Some(latency_s);
                        answer.lost = false;
                    }
                } else {
                    eprintln!(
                        "tonav-dora-sim-segmenter: no frame at {} ns (kept {}): answered as lost",
                        request.captured_at.as_nanos(),
                        frames.len()
                    );
                }
                let (array, params) = contract::encode_masks(&answer);
                node.send_output(DataId::from(ids::MASKS.to_owned()), params, array)
                    .map_err(|e| NodeError::Dora(format!("sending masks: {e}")))?;
            }
            other => eprintln!("tonav-dora-sim-segmenter: unknown input {other}"),
        }
    }
    Ok(())
}
