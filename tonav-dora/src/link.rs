//! The mission node's side of the dataflow: one [`MissionLink`] owns the dora node,
//! receives every input in order (a pump thread forwards the event stream), decodes it
//! by the [contracts](crate::contract) and keeps what the mission reads. The device
//! adapters ([`LinkCamera`], [`LinkSegmenter`], [`LinkArm`], [`LinkBase`]), the
//! [`LinkPacer`] and the [`LinkMonitor`] share it, so `tonav::mission::run_mission`
//! runs on the dataflow as it runs in process.
//!
//! Time: in [`Clocking::Lockstep`] the simulator node is the clock; the pacer asks it
//! to step (`advance`) and waits for its `sim_state`, and for the answers to the mask
//! requests in flight, so a simulated run is repeatable. With [`Clocking::Wall`] time is
//! Unix time in nanoseconds (what the RealSense hub node stamps its frames with).

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, Event, EventStream, IntoArrow, MetadataParameters};
use tonav_core::{
    BaseTwist, CameraIntrinsics, DepthImage, JointState, JointVector, Mask, MitCommand,
    PIPER_ARM_JOINTS, Pose3, RgbImage, TimeDelta, Timestamp,
};
use tonav_hw::{
    Arm, Clock, ErrorKind, ErrorType, MobileBase, Odometry, Pacer, RgbdCamera, RgbdFrame,
    SegmentRequestId, Segmentation, Segmenter,
};

use crate::contract::{
    self, ColorFrame, DepthFrame, JointCommand, MaskAnswer, MaskRequest, Refusal, RefusalCounts,
    Refused, SimState, ids,
};

/// What went wrong on the dataflow.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// Nothing has arrived yet on this input.
    #[error("no {0} has arrived on the dataflow yet")]
    NoData(&'static str),
    /// The other side did not answer in time.
    #[error("{0} did not answer within {1:?}")]
    Timeout(&'static str, Duration),
    /// The dataflow closed (the daemon stopped, or the sender exited).
    #[error("the dataflow closed: {0}")]
    Disconnected(String),
    /// An output could not be sent.
    #[error("sending {output}: {message}")]
    Send {
        /// The output.
        output: &'static str,
        /// dora's error.
        message: String,
    },
}

impl tonav_hw::Error for LinkError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::NoData(_) | Self::Timeout(..) => ErrorKind::Timeout,
            Self::Disconnected(_) => ErrorKind::Disconnected,
            Self::Send { .. } => ErrorKind::Bus,
        }
    }
}

/// Unix time in nanoseconds: the clock of the robot's dataflow (the RealSense hub node
/// stamps frames with `time.time_ns()`). Machines that share a dataflow need
/// synchronised clocks (chrony, PTP).
#[derive(Clone, Copy, Debug, Default)]
pub struct UnixClock;

impl Clock for UnixClock {
    fn now(&self) -> Timestamp {
        let ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Timestamp::from_nanos(ns)
    }
}

/// Where the mission's time comes from.
#[derive(Clone, Copy, Debug)]
pub enum Clocking {
    /// The simulator node steps when asked (`advance`) and answers with `sim_state`.
    Lockstep,
    /// Unix time; the pacer sleeps (receiving inputs meanwhile).
    Wall,
}

/// What the link saw, for the node's statistics file.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LinkStats {
    /// RGB-D frames received (an image and a depth with one stamp).
    pub frames: u64,
    /// Mask answers taken.
    pub answers: u64,
    /// Mask requests sent.
    pub requests: u64,
    /// Steps asked again because their answer was late.
    pub advance_retries: u64,
    /// Answers to a step that had been answered already: the first answer to a step
    /// asked again came late rather than not at all (or both answers came).
    pub repeated_step_answers: u64,
    /// Times the mission stopped waiting for the segmenter (no answer within the wait).
    pub segmenter_timeouts: u64,
    /// Upstream nodes that failed (`NodeFailed`) or closed an input.
    pub upstream_failures: Vec<String>,
    /// Upstream nodes restarted by dora (`NodeRestarted`).
    pub upstream_restarts: Vec<String>,
    /// Refused messages, per input and reason.
    pub refused: RefusalCounts,
}

#[derive(Clone, Copy, Debug)]
struct Outstanding {
    captured_at: Timestamp,
    submitted_at: Timestamp,
}

/// One RGB-D frame the camera adapter lends out.
#[derive(Clone, Debug)]
struct OwnedFrame {
    stamp: Timestamp,
    intrinsics: CameraIntrinsics,
    rgb: Vec<u8>,
    depth_mm: Vec<u16>,
}

/// The mission node's dataflow state (see the module docs).
pub struct MissionLink {
    node: DoraNode,
    events: mpsc::Receiver<Event>,
    clocking: Clocking,
    sim_now: Timestamp,
    image: Option<ColorFrame>,
    depth: Option<DepthFrame>,
    frame: Option<OwnedFrame>,
    intrinsics: Option<CameraIntrinsics>,
    odometry: Option<Odometry>,
    joint_state: Option<JointState<PIPER_ARM_JOINTS>>,
    joints_enabled: bool,
    sim_state: Option<SimState>,
    /// The last step asked for (`advance`'s `tonav_step`) and the last one answered
    /// (`sim_state` echoes it).
    steps: (u64, u64),
    /// Commands (`twist`, `joint_command`) sent so far, and the numbers of the last
    /// `twist` and the last `joint_command`: each `advance` names the last ones.
    commands_sent: u64,
    last_commands: (u64, u64),
    answers: VecDeque<(MaskAnswer, Timestamp)>,
    outstanding: BTreeMap<u64, Outstanding>,
    next_request: u64,
    segmenter_answering: bool,
    answer_wait: Duration,
    interrupt: Arc<AtomicBool>,
    closed: Vec<String>,
    stats: LinkStats,
}

impl core::fmt::Debug for MissionLink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MissionLink")
            .field("clocking", &self.clocking)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Mask requests kept waiting for an answer, at most.
pub const MAX_OUTSTANDING: usize = 64;

/// How long the lockstep pacer waits for the answer to a step before asking again.
pub const ADVANCE_RETRY: Duration = Duration::from_millis(200);

/// How long the lockstep pacer waits for the simulator before giving up.
pub const SIMULATOR_TIMEOUT: Duration = Duration::from_secs(20);

fn pump(mut events: EventStream, tx: mpsc::Sender<Event>) {
    use dora_node_api::futures::StreamExt;
    // `StreamExt::next` keeps the order the events arrived in (`recv` may reorder).
    while let Some(event) = dora_node_api::futures::executor::block_on(events.next()) {
        if tx.send(event).is_err() {
            return;
        }
    }
}

impl MissionLink {
    /// The link over a node the daemon started; Stop events set `interrupt`.
    /// `intrinsics`: used for frames whose metadata carries none. `answer_wait`: how
    /// long the lockstep pacer waits for a mask answer before it counts the segmenter
    /// as not answering (it waits again once an answer arrives).
    #[must_use]
    pub fn new(
        node: DoraNode,
        events: EventStream,
        clocking: Clocking,
        intrinsics: Option<CameraIntrinsics>,
        answer_wait: Duration,
        interrupt: Arc<AtomicBool>,
    ) -> Self {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || pump(events, tx));
        Self {
            node,
            events: rx,
            clocking,
            sim_now: Timestamp::default(),
            image: None,
            depth: None,
            frame: None,
            intrinsics,
            odometry: None,
            joint_state: None,
            joints_enabled: false,
            sim_state: None,
            steps: (0, 0),
            commands_sent: 0,
            last_commands: (0, 0),
            answers: VecDeque::new(),
            outstanding: BTreeMap::new(),
            next_request: 1,
            segmenter_answering: true,
            answer_wait,
            interrupt,
            closed: Vec::new(),
            stats: LinkStats::default(),
        }
    }

    /// The link shared by the adapters.
    #[must_use]
    pub fn shared(self) -> Rc<RefCell<Self>> {
        Rc::new(RefCell::new(self))
    }

    /// What it saw so far.
    #[must_use]
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The time now: the simulator's (lockstep) or Unix time.
    #[must_use]
    pub fn now(&self) -> Timestamp {
        match self.clocking {
            Clocking::Lockstep => self.sim_now,
            Clocking::Wall => UnixClock.now(),
        }
    }

    /// The ground truth of the last `sim_state`, if any.
    #[must_use]
    pub fn sim_state(&self) -> Option<&SimState> {
        self.sim_state.as_ref()
    }

    fn send(
        &mut self,
        output: &'static str,
        params: MetadataParameters,
        data: impl IntoArrow,
    ) -> Result<(), LinkError> {
        self.node
            .send_output(DataId::from(output.to_owned()), params, data)
            .map_err(|e| LinkError::Send {
                output,
                message: e.to_string(),
            })
    }

    /// Sends a command to the simulator's devices, numbered for the next `advance`.
    fn send_command(
        &mut self,
        output: &'static str,
        mut params: MetadataParameters,
        data: impl IntoArrow,
    ) -> Result<(), LinkError> {
        let seq = self.commands_sent + 1;
        contract::set_command_seq(&mut params, seq);
        self.send(output, params, data)?;
        self.commands_sent = seq;
        if output == ids::TWIST {
            self.last_commands.0 = seq;
        } else {
            self.last_commands.1 = seq;
        }
        Ok(())
    }

    fn refuse(&mut self, input: &str, refused: &Refused) {
        self.stats.refused.count(input, refused.reason);
        // The first few in full; the counts say the rest.
        if self.stats.refused.get(input, refused.reason) <= 3 {
            eprintln!("tonav-dora-mission: {input}: {refused}");
        }
    }

    fn pair_frame(&mut self) {
        let (Some(image), Some(depth)) = (&self.image, &self.depth) else {
            return;
        };
        if image.stamp != depth.stamp {
            return;
        }
        let (Some(image), Some(depth)) = (self.image.take(), self.depth.take()) else {
            return;
        };
        if (image.width, image.height) != (depth.width, depth.height) {
            let r = Refused {
                reason: Refusal::MismatchedFrame,
                detail: format!(
                    "image {}×{} and depth {}×{} at one stamp",
                    image.width, image.height, depth.width, depth.height
                ),
            };
            self.refuse(ids::DEPTH, &r);
            return;
        }
        let Some(intrinsics) = image.intrinsics.or(self.intrinsics) else {
            let r = Refused {
                reason: Refusal::BadIntrinsics,
                detail: "no intrinsics in the image metadata and none configured".into(),
            };
            self.refuse(ids::IMAGE, &r);
            return;
        };
        self.intrinsics.get_or_insert(intrinsics);
        self.stats.frames += 1;
        self.frame = Some(OwnedFrame {
            stamp: image.stamp,
            intrinsics,
            rgb: image.rgb,
            depth_mm: depth.depth_mm,
        });
    }

    fn take_answer(&mut self, answer: MaskAnswer) {
        let key = answer
            .request
            .filter(|id| self.outstanding.contains_key(id))
            .or_else(|| {
                self.outstanding
                    .iter()
                    .find(|(_, o)| o.captured_at == answer.captured_at)
                    .map(|(id, _)| *id)
            });
        let Some(key) = key else {
            let r = Refused {
                reason: Refusal::UnknownRequest,
                detail: format!(
                    "an answer for request {:?} (frame {} ns), which is not outstanding",
                    answer.request,
                    answer.captured_at.as_nanos()
                ),
            };
            self.refuse(ids::MASKS, &r);
            return;
        };
        let Some(o) = self.outstanding.remove(&key) else {
            return;
        };
        self.segmenter_answering = true;
        if answer.lost {
            return;
        }
        let release = match (self.clocking, answer.latency_s) {
            (Clocking::Lockstep, Some(l)) => o
                .submitted_at
                .saturating_add(TimeDelta::from_nanos((l * 1e9).round() as i64)),
            _ => self.now(),
        };
        let answer = MaskAnswer {
            request: Some(key),
            ..answer
        };
        self.stats.answers += 1;
        self.answers.push_back((answer, release));
    }

    fn upstream_gone(&mut self, what: String, masks: bool) {
        if masks {
            self.segmenter_answering = false;
            self.outstanding.clear();
        }
        self.stats.upstream_failures.push(what);
    }

    /// Handles one event.
    fn handle(&mut self, event: Event) {
        match event {
            Event::Input { id, metadata, data } => {
                let p = &metadata.parameters;
                let id = id.as_str().to_owned();
                let outcome = match id.as_str() {
                    ids::IMAGE => contract::decode_image(&data, p).map(|f| {
                        self.image = Some(f);
                        self.pair_frame();
                    }),
                    ids::DEPTH => contract::decode_depth(&data, p).map(|f| {
                        self.depth = Some(f);
                        self.pair_frame();
                    }),
                    ids::MASKS => contract::decode_masks(&data, p).map(|a| self.take_answer(a)),
                    ids::ODOMETRY => {
                        contract::decode_odometry(&data, p).map(|o| self.odometry = Some(o))
                    }
                    ids::JOINT_STATE => contract::decode_joint_state(&data, p).map(|s| {
                        self.joint_state = Some(s);
                        self.joints_enabled = contract::joints_enabled(p);
                    }),
                    ids::SIM_STATE => contract::decode_sim_state(&data, p).map(|s| {
                        if s.step <= self.steps.1 {
                            self.stats.repeated_step_answers += 1;
                        }
                        self.steps.1 = self.steps.1.max(s.step);
                        self.sim_now = s.now;
                        self.sim_state = Some(s);
                    }),
                    _ => Ok(()),
                };
                if let Err(r) = outcome {
                    self.refuse(&id, &r);
                }
            }
            Event::InputClosed { id } => {
                let masks = id.as_str() == ids::MASKS;
                self.closed.push(id.as_str().to_owned());
                self.upstream_gone(format!("input {} closed", id.as_str()), masks);
            }
            Event::NodeFailed {
                affected_input_ids,
                error,
                source_node_id,
            } => {
                let masks = affected_input_ids.iter().any(|i| i.as_str() == ids::MASKS);
                self.upstream_gone(format!("{source_node_id} failed: {error}"), masks);
            }
            Event::NodeRestarted { id } => {
                self.segmenter_answering = true;
                self.stats.upstream_restarts.push(id.to_string());
            }
            Event::InputRecovered { id } if id.as_str() == ids::MASKS => {
                self.segmenter_answering = true;
            }
            Event::Stop(_) => self.interrupt.store(true, Ordering::SeqCst),
            _ => {}
        }
    }

    /// Handles what has arrived, waiting up to `timeout` for the first event.
    ///
    /// # Errors
    /// [`LinkError::Disconnected`] when the event stream ended.
    fn receive(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        let first = match self.events.recv_timeout(timeout) {
            Ok(e) => e,
            Err(mpsc::RecvTimeoutError::Timeout) => return Ok(false),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(LinkError::Disconnected("the event stream ended".into()));
            }
        };
        self.handle(first);
        while let Ok(e) = self.events.try_recv() {
            self.handle(e);
        }
        Ok(true)
    }

    /// Lockstep: asks the simulator to step to `deadline` and waits for its answer, and for the
    /// answers to the requests in flight (not beyond `answer_wait` once the simulator
    /// is there).
    fn step_to(&mut self, deadline: Timestamp) -> Result<(), LinkError> {
        self.steps.0 += 1;
        let step = self.steps.0;
        let (data, p) = contract::encode_advance(&contract::Advance {
            deadline,
            step,
            last_twist: self.last_commands.0,
            last_joint_command: self.last_commands.1,
        });
        self.send(ids::ADVANCE, p.clone(), data)?;
        let mut asked = Instant::now();
        let started = Instant::now();
        let mut sim_at = None;
        loop {
            // The simulator steps in its own period: it may stop just short of the
            // deadline; its answer to this `advance` is what counts.
            let sim_done = self.steps.1 >= step;
            if sim_done && sim_at.is_none() {
                sim_at = Some(Instant::now());
            }
            let answered = self.outstanding.is_empty() || !self.segmenter_answering;
            if sim_done && answered {
                return Ok(());
            }
            if sim_at.is_some_and(|t| t.elapsed() >= self.answer_wait) {
                // Not waited for again until an answer arrives; these are abandoned.
                self.stats.segmenter_timeouts += 1;
                self.segmenter_answering = false;
                self.outstanding.clear();
                return Ok(());
            }
            // A step is asked again (the simulator answers a repeated step without
            // stepping) if its answer is late: an answer can be lost on the way.
            if !sim_done && asked.elapsed() >= ADVANCE_RETRY {
                self.stats.advance_retries += 1;
                self.send(ids::ADVANCE, p.clone(), data)?;
                asked = Instant::now();
            }
            if !sim_done && started.elapsed() >= SIMULATOR_TIMEOUT {
                return Err(LinkError::Timeout("the simulator", SIMULATOR_TIMEOUT));
            }
            if self.interrupt.load(Ordering::SeqCst) && sim_done {
                return Ok(());
            }
            self.receive(Duration::from_millis(50))?;
        }
    }

    /// Wall clock: receives inputs until `deadline`.
    fn sleep_until(&mut self, deadline: Timestamp) -> Result<(), LinkError> {
        loop {
            let now = UnixClock.now();
            let left = deadline.checked_since(now).map_or(0, TimeDelta::as_nanos);
            if left <= 0 {
                while let Ok(e) = self.events.try_recv() {
                    self.handle(e);
                }
                return Ok(());
            }
            let left = Duration::from_nanos(u64::try_from(left).unwrap_or(0));
            self.receive(left)?;
        }
    }

    /// Waits (receiving inputs) until a whole RGB-D frame has arrived, or `timeout`.
    ///
    /// # Errors
    /// [`LinkError::Timeout`], or a closed dataflow.
    pub fn wait_for_frame(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let started = Instant::now();
        while self.frame.is_none() {
            if started.elapsed() >= timeout {
                return Err(LinkError::Timeout("the camera", timeout));
            }
            if let Clocking::Lockstep = self.clocking {
                let t = self.sim_now;
                self.step_to(t)?;
            } else {
                self.receive(Duration::from_millis(50))?;
            }
        }
        Ok(())
    }
}

/// Time for the mission: the simulator's steps or the wall clock.
#[derive(Debug)]
pub struct LinkPacer(pub Rc<RefCell<MissionLink>>);

impl Clock for LinkPacer {
    fn now(&self) -> Timestamp {
        self.0.borrow().now()
    }
}

impl Pacer for LinkPacer {
    type Error = LinkError;

    fn name(&self) -> &'static str {
        match self.0.borrow().clocking {
            Clocking::Lockstep => "simulator (dataflow)",
            Clocking::Wall => "dataflow",
        }
    }

    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), LinkError> {
        let mut link = self.0.borrow_mut();
        match link.clocking {
            Clocking::Lockstep => link.step_to(deadline),
            Clocking::Wall => link.sleep_until(deadline),
        }
    }
}

/// The camera: the newest RGB-D frame received (the same one again, with its old
/// stamp, until a newer one arrives, as a camera that stalls would give).
#[derive(Debug)]
pub struct LinkCamera {
    link: Rc<RefCell<MissionLink>>,
    frame: OwnedFrame,
}

impl LinkCamera {
    /// The camera, once the first frame is there.
    ///
    /// # Errors
    /// [`LinkError::NoData`] before the first frame ([`MissionLink::wait_for_frame`]).
    pub fn new(link: Rc<RefCell<MissionLink>>) -> Result<Self, LinkError> {
        let frame = link
            .borrow_mut()
            .frame
            .take()
            .ok_or(LinkError::NoData("camera frame"))?;
        Ok(Self { link, frame })
    }
}

impl ErrorType for LinkCamera {
    type Error = LinkError;
}

impl RgbdCamera for LinkCamera {
    fn intrinsics(&self) -> CameraIntrinsics {
        self.frame.intrinsics
    }

    fn capture(&mut self) -> Result<RgbdFrame<'_>, LinkError> {
        if let Some(f) = self.link.borrow_mut().frame.take() {
            self.frame = f;
        }
        let f = &self.frame;
        let (w, h) = f.intrinsics.size();
        let bad = |_| LinkError::NoData("camera frame of the intrinsics' size");
        Ok(RgbdFrame {
            stamp: f.stamp,
            intrinsics: f.intrinsics,
            color: RgbImage::new(w, h, &f.rgb).map_err(bad)?,
            depth: DepthImage::from_millimetres(w, h, &f.depth_mm).map_err(bad)?,
        })
    }
}

/// The segmenter: `mask_request` out, `masks` in.
#[derive(Debug)]
pub struct LinkSegmenter {
    link: Rc<RefCell<MissionLink>>,
    mask: Vec<u8>,
}

impl LinkSegmenter {
    /// The segmenter on `link`.
    #[must_use]
    pub fn new(link: Rc<RefCell<MissionLink>>) -> Self {
        Self {
            link,
            mask: Vec::new(),
        }
    }
}

impl ErrorType for LinkSegmenter {
    type Error = LinkError;
}

impl Segmenter for LinkSegmenter {
    fn submit(
        &mut self,
        frame: &RgbdFrame<'_>,
        query: &str,
    ) -> Result<SegmentRequestId, LinkError> {
        let mut l = self.link.borrow_mut();
        let id = l.next_request;
        l.next_request += 1;
        let now = l.now();
        let (data, params) = contract::encode_mask_request(&MaskRequest {
            query: query.to_owned(),
            captured_at: frame.stamp,
            sent_at: Some(now),
            request: Some(id),
            size: frame.intrinsics.size(),
        });
        l.send(ids::MASK_REQUEST, params, data)?;
        l.stats.requests += 1;
        l.outstanding.insert(
            id,
            Outstanding {
                captured_at: frame.stamp,
                submitted_at: now,
            },
        );
        // Requests a segmenter that is gone never answers are forgotten, oldest first.
        while l.outstanding.len() > MAX_OUTSTANDING {
            l.outstanding.pop_first();
        }
        Ok(SegmentRequestId(id))
    }

    fn poll(&mut self) -> Result<Option<Segmentation<'_>>, LinkError> {
        let mut l = self.link.borrow_mut();
        let now = l.now();
        let Some(i) = l.answers.iter().position(|(_, release)| *release <= now) else {
            return Ok(None);
        };
        let Some((answer, _)) = l.answers.remove(i) else {
            return Ok(None);
        };
        drop(l);
        let (w, h) = answer.size;
        let mask = match answer.mask {
            Some(m) => {
                self.mask = m;
                Some(
                    Mask::new(w, h, &self.mask)
                        .map_err(|_| LinkError::NoData("mask of its stated size"))?,
                )
            }
            None => None,
        };
        Ok(Some(Segmentation {
            request: SegmentRequestId(answer.request.unwrap_or(0)),
            captured_at: answer.captured_at,
            mask,
            score: None,
        }))
    }
}

/// The arm over the dataflow (`joint_state` in, `joint_command` out).
#[derive(Debug)]
pub struct LinkArm(pub Rc<RefCell<MissionLink>>);

impl LinkArm {
    fn command(&mut self, command: &JointCommand) -> Result<(), LinkError> {
        let mut l = self.0.borrow_mut();
        let (data, params) = contract::encode_joint_command(l.now(), command);
        l.send_command(ids::JOINT_COMMAND, params, data)
    }
}

impl ErrorType for LinkArm {
    type Error = LinkError;
}

impl Arm<PIPER_ARM_JOINTS> for LinkArm {
    fn read_state(&mut self) -> Result<JointState<PIPER_ARM_JOINTS>, LinkError> {
        self.0
            .borrow()
            .joint_state
            .ok_or(LinkError::NoData("joint state"))
    }

    fn send_mit(&mut self, commands: &[MitCommand; PIPER_ARM_JOINTS]) -> Result<(), LinkError> {
        self.command(&JointCommand::Mit(*commands))
    }

    fn send_position(
        &mut self,
        position_rad: &JointVector<PIPER_ARM_JOINTS>,
    ) -> Result<(), LinkError> {
        self.command(&JointCommand::Position(*position_rad))
    }

    fn enable(&mut self) -> Result<(), LinkError> {
        self.command(&JointCommand::Enable)
    }

    fn disable(&mut self) -> Result<(), LinkError> {
        self.command(&JointCommand::Disable)
    }

    /// As the `joint_state` says (`enabled` metadata). In lockstep the simulator is
    /// asked for a fresh state first (a step to the time it is at), so that it has
    /// taken the commands sent since.
    fn is_enabled(&mut self) -> Result<bool, LinkError> {
        let mut l = self.0.borrow_mut();
        if let Clocking::Lockstep = l.clocking {
            let now = l.sim_now;
            l.step_to(now)?;
        }
        l.joint_state
            .map(|_| l.joints_enabled)
            .ok_or(LinkError::NoData("joint state"))
    }
}

/// The base over the dataflow (`odometry` in, `twist` out).
#[derive(Debug)]
pub struct LinkBase(pub Rc<RefCell<MissionLink>>);

impl ErrorType for LinkBase {
    type Error = LinkError;
}

impl MobileBase for LinkBase {
    fn send_twist(&mut self, twist: &BaseTwist) -> Result<(), LinkError> {
        let mut l = self.0.borrow_mut();
        let (data, params) = contract::encode_twist(l.now(), twist);
        l.send_command(ids::TWIST, params, data)
    }

    fn read_odometry(&mut self) -> Result<Odometry, LinkError> {
        self.0
            .borrow()
            .odometry
            .ok_or(LinkError::NoData("odometry"))
    }
}

/// The report's ground truth from the simulator's `sim_state` (simulated dataflow
/// only; on the robot nothing knows it).
#[derive(Debug)]
pub struct LinkMonitor {
    link: Rc<RefCell<MissionLink>>,
    ready: Option<Pose3>,
}

impl LinkMonitor {
    /// The monitor; `ready`: the manipulation-ready pose, if known.
    #[must_use]
    pub fn new(link: Rc<RefCell<MissionLink>>, ready: Option<Pose3>) -> Self {
        Self { link, ready }
    }
}

impl tonav::mission::Monitor for LinkMonitor {
    fn task_success(&mut self) -> Option<bool> {
        self.link.borrow().sim_state.map(|s| s.task_success)
    }

    fn base_pose(&mut self) -> Option<Pose3> {
        self.link.borrow().sim_state.map(|s| s.world_from_base)
    }

    fn ready_pose(&mut self) -> Option<Pose3> {
        self.ready
    }

    fn base_collisions(&mut self) -> Option<u64> {
        self.link.borrow().sim_state.map(|s| s.base_collisions)
    }
}
