//! The mission's control loop: sub-goals, approach, manipulation.

use std::sync::atomic::{AtomicBool, Ordering};

use tonav_control::{AamMode, Footprint, NormalEstimate, SafetyFilter, SafetyVerdict, planar_pose};
use tonav_core::nalgebra::{Isometry3, Point3, Vector2, Vector3};
use tonav_core::{
    BaseTwist, CameraIntrinsics, CameraMotion, JointState, JointVector, NavStep, PIPER_ARM_JOINTS,
    Pose3, TimeDelta, Timestamp, wrap_angle,
};
use tonav_filter::{EgoMotionKf, FaceNormalConfig, FaceNormalKf, GateOutcome, PlaneFitConfig};
use tonav_hw::{Arm, MobileBase, Pacer, RgbdCamera, Segmenter};

use super::detour::{DetourGoal, DetourProblem, plan_detour};
use super::devices::{ChunkSource, Monitor, Robot, TickRecord};
use super::manipulation::{ManipulationPlan, ManipulationStage};
use super::perception::{FrameOutcome, ObstacleSetup, PerceptionFrontEnd, TargetSighting};
use super::report::{
    DetourRecord, ManipulationMetrics, ManipulationSourceKind, MissionReport, PerceptionMetrics,
    PlannerKind, PoseError, SafeStopReason, SafeStopRecord, Stage, StageRecord,
};
use super::sensed_region::SensedRegionConfig;
use super::stages::{ApproachLimits, ApproachStage, StageStep, SubgoalStage};
use super::{FILTER_HISTORY_TICKS, MissionConfig, MissionError};

/// What the mission is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionTask {
    /// Short name ("drawer").
    pub name: String,
    /// The instruction ("close the drawer").
    pub instruction: String,
    /// The segmenter's text query for the target ("the drawer").
    pub query: String,
    /// The navigation plan.
    pub plan: Vec<NavStep>,
    /// Who made the plan.
    pub planner: PlannerKind,
    /// The task's stand-off distance, m (used unless the configuration sets one).
    pub stand_off_m: Option<f64>,
    /// The task's impedance gains `(kp N·m/rad, kd N·m·s/rad)`, e.g. those a scenario's
    /// trajectory was made for (used unless the configuration sets them).
    pub gains: Option<(f64, f64)>,
    /// The run's seed, for the report.
    pub seed: Option<u64>,
    /// Where the mission starts: with the navigation (the default) or, for evaluating a
    /// manipulation policy, with the base already at a manipulation-ready pose.
    pub start: MissionStart,
}

/// Where a mission starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MissionStart {
    /// The plan's sub-goals, then the approach, then the manipulation.
    #[default]
    Navigate,
    /// The manipulation at once: the base already stands at a manipulation-ready pose
    /// (put there by whoever runs the mission, e.g. drawn from the approach-end
    /// distribution). The sub-goal and approach stages are not run; the report counts the
    /// navigation as given (`navigation_success`, no `time_to_ready_s` or `ready_e_*`).
    Manipulate,
}

/// Formats a plan step for progress lines and the report.
#[must_use]
pub fn step_text(step: &NavStep) -> String {
    match *step {
        NavStep::Forward { metres } => format!("forward {metres:.2} m"),
        NavStep::Turn { radians } => format!("turn {:.1} deg", radians.to_degrees()),
        NavStep::TurnToward { bearing_rad } => {
            format!("turn toward {:.1} deg", bearing_rad.to_degrees())
        }
        NavStep::Approach => "approach".to_owned(),
        NavStep::Stop => "stop".to_owned(),
        _ => format!("{step:?}"),
    }
}

/// Detour turns smaller than this are left out, rad (1°).
const MIN_DETOUR_TURN_RAD: f64 = 0.017_453_292_519_943_295;

/// Where a detour is to end.
#[derive(Clone, Copy, Debug)]
enum DetourEnd {
    /// Where the approach can resume; the base stands `ready_distance_m` from the
    /// target at `Ready`.
    Target { ready_distance_m: f64 },
    /// At a sub-goal's end, `xy` (odometry frame), heading `yaw_rad`.
    Subgoal { xy: Vector2<f64>, yaw_rad: f64 },
}

/// Which way the base turns at the end of a detour.
#[derive(Clone, Copy, Debug)]
enum Facing {
    /// Towards this point (odometry frame).
    Towards(Vector2<f64>),
    /// To this heading, rad.
    Heading(f64),
}

/// How one approach attempt ended.
enum ApproachEnd {
    /// At `Ready`, with `(e_u, e_d)`.
    Ready((f64, f64)),
    /// A terminal stop.
    Stopped(Stop),
    /// The safety filter held it back; the base stands `ready_distance_m` from the
    /// target at `Ready`.
    Blocked { ready_distance_m: f64 },
}

/// A latched obstacle stop clears once the clearance exceeds the margin by this, m.
const LATCH_CLEAR_M: f64 = 0.15;

/// A track started from an outlier gates every true observation: after this many gate
/// rejections in a row a filter forgets its track and starts again from the next one.
const RESTART_AFTER_REJECTIONS: u32 = 5;

/// Why a stage ended early.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stop {
    reason: SafeStopReason,
}

struct Blocked {
    since: Option<Timestamp>,
    latched: bool,
}

/// Runs one mission. See [`run_mission`].
struct Runner<'a, A, B, C, S, P, M> {
    config: &'a MissionConfig,
    robot: &'a mut Robot<A, B, C, S>,
    pacer: &'a mut P,
    monitor: &'a mut M,
    progress: &'a mut dyn FnMut(Stage, &str),
    interrupt: &'a AtomicBool,
    query: String,
    /// The task's impedance gains (see [`MissionTask::gains`]).
    task_gains: Option<(f64, f64)>,
    intrinsics: CameraIntrinsics,
    period: TimeDelta,
    start: Timestamp,
    now: Timestamp,
    stage: Stage,
    filter: EgoMotionKf<f64, FILTER_HISTORY_TICKS, 8>,
    /// The face-normal filter, with `[approach.alignment]` only.
    face_normal: Option<FaceNormalKf<f64, FILTER_HISTORY_TICKS>>,
    /// The face's centre from the last fused sighting whose mask did not reach the
    /// image's sides, in the odometry frame: the alignment's normal line passes through
    /// it (the mask's median point is off the face's centre when the mask takes in a
    /// side of the object, and follows the camera once the face is wider than the view).
    face_centre_odom: Option<Point3<f64>>,
    odom: Pose3,
    front_end: PerceptionFrontEnd,
    safety: Option<SafetyFilter>,
    last_twist: BaseTwist,
    blocked: Blocked,
    consecutive_gated: u32,
    /// As `consecutive_gated`, for the face-normal filter.
    consecutive_normals_gated: u32,
    perception: PerceptionMetrics,
    delay_sum_s: f64,
    safe_stops: Vec<SafeStopRecord>,
    detours: Vec<DetourRecord>,
    open_stop: Option<usize>,
    fused_this_tick: Option<(f64, [f64; 3])>,
}

fn secs_since(t: Timestamp, start: Timestamp) -> f64 {
    t.checked_since(start).map_or(0.0, TimeDelta::as_secs_f64)
}

impl<'a, A, B, C, S, P, M> Runner<'a, A, B, C, S, P, M>
where
    A: Arm<PIPER_ARM_JOINTS>,
    B: MobileBase,
    C: RgbdCamera,
    S: Segmenter,
    P: Pacer,
    M: Monitor,
{
    fn t_s(&self) -> f64 {
        secs_since(self.now, self.start)
    }

    fn say(&mut self, text: &str) {
        let line = format!(
            "[{:6.2} s] {:<12} {text}",
            self.t_s(),
            self.stage.to_string()
        );
        (self.progress)(self.stage, &line);
    }

    fn send_twist(&mut self, twist: &BaseTwist) -> Result<(), MissionError> {
        self.robot
            .base
            .send_twist(twist)
            .map_err(|e| MissionError::device("base", &e))?;
        self.last_twist = *twist;
        Ok(())
    }

    /// Waits for the next tick, then reads odometry and predicts the filter.
    fn next_tick(&mut self) -> Result<(), MissionError> {
        let next = self.now.saturating_add(self.period);
        let pacer = self.pacer.name();
        self.pacer
            .wait_until(next)
            .map_err(|e| MissionError::device(pacer, &e))?;
        self.now = self.pacer.now().max(next);
        let odo = self
            .robot
            .base
            .read_odometry()
            .map_err(|e| MissionError::device("base", &e))?;
        let motion = CameraMotion::from_odometry(
            &self.odom,
            &odo.world_from_base,
            &self.robot.base_from_camera,
        );
        self.odom = odo.world_from_base;
        if self.now > self.filter.now() {
            // A bad motion (non-finite odometry) skips the prediction; the estimate then
            // goes stale and the approach stops.
            let _ = self.filter.predict(self.now, &motion);
        }
        if let Some(kf) = self.face_normal.as_mut()
            && self.now > kf.now()
        {
            // As above: a bad motion leaves the normal to go stale.
            let _ = kf.predict(self.now, &motion);
        }
        Ok(())
    }

    /// The face normal for the approach: `None` without alignment or before the first
    /// fit, else the filter's normal and whether it is reliable now.
    fn normal_estimate(&self) -> Option<NormalEstimate> {
        let kf = self.face_normal.as_ref()?;
        let n = NormalEstimate::new(kf.normal()?, kf.is_reliable(self.now));
        Some(match self.face_centre_odom {
            Some(p) => n.through(self.world_from_camera().inverse() * p),
            None => n,
        })
    }

    /// The camera's pose in the odometry frame now.
    fn world_from_camera(&self) -> Pose3 {
        self.odom * self.robot.base_from_camera
    }

    /// Camera frames, segmentation requests and answers, the depth cloud; fuses each
    /// sighting of the target and counts what could not be used.
    fn perceive(&mut self) -> Result<(), MissionError> {
        self.fused_this_tick = None;
        let frame = self
            .robot
            .camera
            .capture()
            .map_err(|e| MissionError::device("camera", &e))?;
        if self.front_end.on_frame(&frame, &self.odom) == (FrameOutcome::New { submit: true }) {
            self.robot
                .segmenter
                .submit(&frame, &self.query)
                .map_err(|e| MissionError::device("segmenter", &e))?;
            self.perception.submitted += 1;
        }
        while let Some(answer) = self
            .robot
            .segmenter
            .poll()
            .map_err(|e| MissionError::device("segmenter", &e))?
        {
            if answer.mask.is_some() {
                self.perception.masks += 1;
            }
            match self
                .front_end
                .sighting(answer.captured_at, answer.mask.as_ref())
            {
                Ok(sighting) => self.fuse(&sighting),
                Err(_) => self.perception.unusable += 1,
            }
        }
        Ok(())
    }

    /// Fuses one sighting into the estimator.
    fn fuse(&mut self, sighting: &TargetSighting) {
        let captured_at = sighting.observation.capture;
        match self.filter.update(&sighting.observation) {
            Ok(GateOutcome::Rejected { .. }) => {
                self.perception.gated += 1;
                self.consecutive_gated += 1;
                if self.consecutive_gated >= RESTART_AFTER_REJECTIONS {
                    self.filter.clear_target();
                    self.face_centre_odom = None;
                    self.consecutive_gated = 0;
                }
            }
            Ok(_) => {
                self.perception.fused += 1;
                self.consecutive_gated = 0;
                self.delay_sum_s += secs_since(self.now, captured_at);
                self.fused_this_tick =
                    Some((secs_since(captured_at, self.start), sighting.point_camera_m));
                // The face's centre of a plane the normal filter refused is not the face's.
                if self.fuse_normal(sighting) && sighting.face_centre_odom.is_some() {
                    self.face_centre_odom = sighting.face_centre_odom;
                }
                return;
            }
            Err(_) => self.perception.unusable += 1,
        }
        // A mask whose point was not fused says nothing trustworthy about the face.
        if self.face_normal.is_some() {
            self.perception.normals_unusable += 1;
        }
    }

    /// Fuses the face normal of a sighting whose point was fused; `true` if it was.
    fn fuse_normal(&mut self, sighting: &TargetSighting) -> bool {
        let Some(kf) = self.face_normal.as_mut() else {
            return false;
        };
        let outcome = match &sighting.normal {
            Some(Ok(obs)) => kf.update(obs).ok(),
            Some(Err(_)) | None => None,
        };
        if let Some(GateOutcome::Rejected { .. }) = outcome {
            self.consecutive_normals_gated += 1;
            if self.consecutive_normals_gated >= RESTART_AFTER_REJECTIONS {
                kf.clear();
                self.face_centre_odom = None;
                self.consecutive_normals_gated = 0;
            }
        } else if outcome.is_some() {
            self.consecutive_normals_gated = 0;
        }
        let fused = outcome.is_some_and(|o| o.is_fused());
        if fused {
            self.perception.normals_fused += 1;
        } else {
            self.perception.normals_unusable += 1;
        }
        fused
    }

    /// The safety filter on `desired`; returns the twist to send and whether the base
    /// counts as blocked by an obstacle (latched until the clearance grows again).
    fn safe_twist(&mut self, desired: &BaseTwist) -> (BaseTwist, bool) {
        let s = &self.config.safety;
        let Some(filter) = self.safety.as_mut() else {
            return (*desired, false);
        };
        if desired.is_zero() {
            // A stop is always safe and must be exact (a safe stop commands zero, not a
            // ramp within the filter's acceleration limits).
            filter.reset();
            self.blocked.since = None;
            if self.blocked.latched
                && self.front_end.clearance_m() > self.config.safety.margin_m + LATCH_CLEAR_M
            {
                self.blocked.latched = false;
            }
            return (BaseTwist::ZERO, self.blocked.latched);
        }
        let out = filter.filter(desired, self.period, self.front_end.obstacles());
        let want = desired.vx_m_s.hypot(desired.vy_m_s);
        let got = out.twist.vx_m_s.hypot(out.twist.vy_m_s);
        let throttled = matches!(
            out.verdict,
            SafetyVerdict::Modified { .. } | SafetyVerdict::BrakedBeyondLimits { .. }
        ) && want > s.blocked_min_speed_m_s
            && got < s.blocked_speed_fraction * want;
        if matches!(out.verdict, SafetyVerdict::Stopped(_)) {
            self.blocked.latched = true;
        }
        if throttled {
            let since = *self.blocked.since.get_or_insert(self.now);
            if secs_since(self.now, since) >= s.blocked_time_s {
                self.blocked.latched = true;
            }
        } else {
            self.blocked.since = None;
        }
        let clear = out.min_barrier_m.is_none_or(|h| h > LATCH_CLEAR_M);
        if self.blocked.latched && clear && want <= s.blocked_min_speed_m_s {
            self.blocked.latched = false;
        }
        if self.blocked.latched {
            return (BaseTwist::ZERO, true);
        }
        (out.twist, false)
    }

    fn open_safe_stop(&mut self, reason: SafeStopReason) {
        if let Some(i) = self.open_stop {
            if self.safe_stops[i].reason == reason {
                return;
            }
            self.close_safe_stop();
        }
        self.safe_stops.push(SafeStopRecord {
            t_s: self.t_s(),
            stage: self.stage,
            reason,
            duration_s: 0.0,
            terminal: false,
        });
        self.open_stop = Some(self.safe_stops.len() - 1);
        self.say(&format!("SAFE STOP: {reason}"));
    }

    fn close_safe_stop(&mut self) {
        if let Some(i) = self.open_stop.take() {
            let t = self.t_s();
            let rec = &mut self.safe_stops[i];
            rec.duration_s = t - rec.t_s;
            let text = format!("safe stop cleared after {:.2} s", rec.duration_s);
            self.say(&text);
        }
    }

    fn terminal_stop(&mut self, reason: SafeStopReason) -> Result<Stop, MissionError> {
        if let Some(f) = self.safety.as_mut() {
            f.reset();
        }
        self.send_twist(&BaseTwist::ZERO)?;
        self.open_safe_stop(reason);
        if let Some(i) = self.open_stop {
            self.safe_stops[i].terminal = true;
        }
        Ok(Stop { reason })
    }

    fn record(
        &mut self,
        mode: Option<AamMode>,
        e: Option<(f64, f64)>,
        q: Option<(JointVector<6>, JointVector<6>)>,
    ) {
        let rec = TickRecord {
            t_s: self.t_s(),
            stage: self.stage,
            odometry_xy_yaw: planar_pose(&self.odom),
            twist: self.last_twist,
            mode,
            e_u: e.map(|x| x.0),
            e_d_m: e.map(|x| x.1),
            target_camera_m: self.filter.position().map(|p| [p.x, p.y, p.z]),
            fused: self.fused_this_tick,
            q_rad: q.map(|x| x.0),
            q_ref_rad: q.map(|x| x.1),
        };
        self.monitor.tick(&rec);
    }

    fn interrupted(&self) -> bool {
        self.interrupt.load(Ordering::Relaxed)
    }

    /// The plan's steps up to its `Approach`, each through the sub-goal stage.
    fn subgoals(&mut self, plan: &[NavStep]) -> Result<Result<(), Stop>, MissionError> {
        let mut stage = SubgoalStage::new(self.config.subgoal, plan)?;
        while let Some((i, n, step)) = stage.start_next(self.now, &self.odom)? {
            self.say(&format!("step {}/{n}: {}", i + 1, step_text(&step)));
            let (x0, y0, yaw0) = planar_pose(&self.odom);
            loop {
                self.next_tick()?;
                self.perceive()?;
                if self.interrupted() {
                    return Ok(Err(self.terminal_stop(SafeStopReason::Interrupted)?));
                }
                let desired = match stage.step(self.now, &self.odom)? {
                    StageStep::Continue(twist) => twist,
                    StageStep::Done(()) => break,
                    StageStep::Stop(reason) => return Ok(Err(self.terminal_stop(reason)?)),
                };
                let (twist, blocked) = self.safe_twist(&desired);
                if blocked {
                    let reason = stage.blocked();
                    let ahead = match step {
                        NavStep::Forward { metres } if metres > 0.0 => Some(metres),
                        _ => None,
                    };
                    let Some(metres) = ahead.filter(|_| self.config.detour.enabled) else {
                        return Ok(Err(self.terminal_stop(reason)?));
                    };
                    let end = DetourEnd::Subgoal {
                        xy: Vector2::new(x0, y0) + Vector2::new(yaw0.cos(), yaw0.sin()) * metres,
                        yaw_rad: yaw0,
                    };
                    if let Err(stop) = self.detour(end)? {
                        return Ok(Err(stop));
                    }
                    break;
                }
                self.send_twist(&twist)?;
                self.record(None, None, None);
            }
        }
        self.send_twist(&BaseTwist::ZERO)?;
        Ok(Ok(()))
    }

    /// The AAM approach through the approach stage; `Ok(Ok(errors at Ready))` once
    /// manipulation-ready. An obstacle that blocks it is detoured around
    /// (`[detour]`), and the approach resumes.
    fn approach(
        &mut self,
        stand_off_m: Option<f64>,
    ) -> Result<Result<(f64, f64), Stop>, MissionError> {
        loop {
            match self.approach_until_blocked(stand_off_m, self.config.detour.enabled)? {
                ApproachEnd::Ready(errors) => return Ok(Ok(errors)),
                ApproachEnd::Stopped(stop) => return Ok(Err(stop)),
                ApproachEnd::Blocked { ready_distance_m } => {
                    if let Err(stop) = self.detour(DetourEnd::Target { ready_distance_m })? {
                        return Ok(Err(stop));
                    }
                }
            }
        }
    }

    /// Backs off, plans a path around what blocks the way to `end` ([`plan_detour`]) and
    /// drives it as sub-goals; `Err` with the terminal stop when there is none (or
    /// `detour.max_detours` were driven already).
    fn detour(&mut self, end: DetourEnd) -> Result<Result<(), Stop>, MissionError> {
        let d = self.config.detour;
        self.close_safe_stop();
        self.blocked = Blocked {
            since: None,
            latched: false,
        };
        if self.detours.len() >= d.max_detours as usize {
            self.say(&format!("no detour: {} already driven", self.detours.len()));
            return Ok(Err(self.terminal_stop(SafeStopReason::NoDetour)?));
        }
        let (goal, facing) = match end {
            DetourEnd::Target { ready_distance_m } => {
                let Some(target) = self.filter.position() else {
                    self.say("no detour: the target is not tracked");
                    return Ok(Err(self.terminal_stop(SafeStopReason::NoDetour)?));
                };
                let target_xy = (self.world_from_camera() * target).coords.xy();
                let goal = DetourGoal::SeeTarget {
                    target_xy,
                    resume_distance_m: ready_distance_m + d.resume_margin_m,
                    ready_distance_m,
                };
                (goal, Facing::Towards(target_xy))
            }
            DetourEnd::Subgoal { xy, yaw_rad } => {
                (DetourGoal::Reach { xy }, Facing::Heading(yaw_rad))
            }
        };
        let (x, y, yaw) = planar_pose(&self.odom);
        let start_xy = Vector2::new(x, y) - Vector2::new(yaw.cos(), yaw.sin()) * d.back_off_m;
        let s = &self.config.safety;
        let front_end = &self.front_end;
        let seen = |xy: &Vector2<f64>| front_end.floor_seen(xy);
        let problem = DetourProblem {
            start_xy,
            goal,
            obstacles: front_end.obstacle_points_odom(),
            clearance_m: s.footprint_half_extents_m[1] + s.margin_m,
            turn_clearance_m: front_end.footprint().turning_radius_m() + s.margin_m,
            range_m: d.range_m,
            seen: &seen,
        };
        let Some(plan) = plan_detour(&problem) else {
            self.say(&format!("no detour within {} m", d.range_m));
            return Ok(Err(self.terminal_stop(SafeStopReason::NoDetour)?));
        };
        let mut steps = vec![NavStep::Forward {
            metres: -d.back_off_m,
        }];
        // A turn to `to` from `heading` (turns under a degree left out).
        let turn = |steps: &mut Vec<NavStep>, heading: &mut f64, to: f64| {
            let radians = wrap_angle(to - *heading);
            if radians.abs() > MIN_DETOUR_TURN_RAD {
                steps.push(NavStep::Turn { radians });
            }
            *heading = to;
        };
        let (mut from, mut heading) = (start_xy, yaw);
        for w in &plan.waypoints {
            let v = w - from;
            let before = steps.len();
            turn(&mut steps, &mut heading, v.y.atan2(v.x));
            let turned = steps.len() > before;
            match steps.last_mut() {
                // Straight on from the previous leg: one longer leg.
                Some(NavStep::Forward { metres }) if !turned && *metres > 0.0 => {
                    *metres += v.norm();
                }
                _ => steps.push(NavStep::Forward { metres: v.norm() }),
            }
            from = *w;
        }
        let last = match facing {
            Facing::Towards(p) => (p.y - from.y).atan2(p.x - from.x),
            Facing::Heading(yaw) => yaw,
        };
        turn(&mut steps, &mut heading, last);
        let legs = plan.waypoints.len();
        self.detours.push(DetourRecord {
            t_s: self.t_s(),
            length_m: plan.length_m,
            legs,
        });
        self.say(&format!(
            "detour: back off {:.2} m, then {:.2} m in {legs} legs",
            d.back_off_m, plan.length_m
        ));
        self.subgoals(&steps)
    }

    /// The approach until `Ready`, a stop, or (with `may_detour`) the safety filter
    /// holding it back for `approach.max_safe_stop_s`.
    fn approach_until_blocked(
        &mut self,
        stand_off_m: Option<f64>,
        may_detour: bool,
    ) -> Result<ApproachEnd, MissionError> {
        let a = &self.config.approach;
        let cfg = a.to_config(stand_off_m)?;
        let ready_distance_m = cfg.stand_off_m + self.robot.base_from_camera.translation.vector.x;
        let mut held_since = None;
        let mut stage = ApproachStage::new(
            cfg,
            a.alignment,
            self.intrinsics,
            self.robot.base_from_camera,
            self.now,
            &ApproachLimits {
                timeout_s: a.timeout_s,
                max_safe_stop_s: a.max_safe_stop_s,
                stall_window_s: a.stall_window_s,
                stall_min_progress_m: a.stall_min_progress_m,
            },
            self.filter.has_target(),
        )?;
        self.say(&format!(
            "AAM: stand-off {:.3} m, delay mode {:?}, safety filter {}, face-normal alignment {}",
            cfg.stand_off_m,
            self.filter.config().delay_mode,
            if self.safety.is_some() { "on" } else { "off" },
            if a.alignment.is_some() { "on" } else { "off" }
        ));
        loop {
            self.next_tick()?;
            self.perceive()?;
            if self.interrupted() {
                return Ok(ApproachEnd::Stopped(
                    self.terminal_stop(SafeStopReason::Interrupted)?,
                ));
            }
            let estimate = self.filter.estimate();
            let normal = self.normal_estimate();
            let tick = match stage.step(self.now, estimate.as_ref(), normal.as_ref()) {
                StageStep::Continue(tick) => tick,
                StageStep::Done((eu, ed)) => {
                    self.close_safe_stop();
                    self.say(&format!("mode {:?}", AamMode::Ready));
                    self.send_twist(&BaseTwist::ZERO)?;
                    self.record(Some(AamMode::Ready), Some((eu, ed)), None);
                    self.say(&format!("READY: e_u {eu:+.3}, e_d {:+.1} mm", ed * 1e3));
                    return Ok(ApproachEnd::Ready((eu, ed)));
                }
                StageStep::Stop(SafeStopReason::ObstacleBlocking) if may_detour => {
                    return Ok(ApproachEnd::Blocked { ready_distance_m });
                }
                StageStep::Stop(reason) => {
                    return Ok(ApproachEnd::Stopped(self.terminal_stop(reason)?));
                }
            };
            if tick.mode_changed {
                if let Some(reason) = tick.opens_stop {
                    self.open_safe_stop(reason);
                } else if !matches!(tick.mode, AamMode::SafeStop(_)) {
                    if tick.acquired_now {
                        self.say("target acquired");
                    }
                    self.close_safe_stop();
                    self.say(&format!("mode {:?}", tick.mode));
                }
            }
            let (twist, blocked) = self.safe_twist(&tick.twist);
            held_since = if blocked {
                held_since.or(Some(self.now))
            } else {
                None
            };
            // Held back for `max_safe_stop_s`, whatever the controller's stop says
            // meanwhile (an obstacle in the view also hides the target at times).
            if may_detour
                && held_since.is_some_and(|t| secs_since(self.now, t) >= a.max_safe_stop_s)
            {
                return Ok(ApproachEnd::Blocked { ready_distance_m });
            }
            stage.filtered(blocked);
            self.send_twist(&twist)?;
            self.record(Some(tick.mode), tick.errors, None);
        }
    }

    /// The manipulation through the manipulation stage (chunk executor and impedance law).
    fn manipulate(
        &mut self,
        source: &mut dyn ChunkSource,
    ) -> Result<Result<ManipulationMetrics, Stop>, MissionError> {
        let m = &self.config.manipulation;
        let (kp, kd) = m.effective_gains(self.task_gains);
        let plan = ManipulationPlan {
            gains: m.gains(self.task_gains)?,
            executor: m.executor()?,
            limits: self.robot.arm_limits,
            ranges: self.robot.mit_ranges,
            duration_s: source.duration_s() + m.settle_s,
            period: self.period,
            contact_torque_nm: m.contact_torque_nm,
            contact_debounce_s: m.contact_debounce_s,
        };
        self.say(&format!(
            "{} for {:.1} s + {:.1} s settle, kp {kp} kd {kd} ({})",
            source.kind(),
            source.duration_s(),
            m.settle_s,
            if m.velocity_term {
                "position-velocity"
            } else {
                "position only"
            }
        ));
        let mut state = self.start_arm()?;
        let mut stage = ManipulationStage::new(&plan, self.now, &state.position_rad)?;
        let mut succeeded = false;
        while !stage.is_over(self.now) {
            if self.interrupted() {
                if let Some(hold) = stage.hold(&state.position_rad) {
                    let _ = self.robot.arm.send_mit(&hold);
                }
                return Ok(Err(self.terminal_stop(SafeStopReason::Interrupted)?));
            }
            if stage.chunk_due(self.now) {
                self.submit_chunk(source, &mut stage, &state)?;
            }
            let cmd = match stage.step(self.now)? {
                StageStep::Continue(cmd) => cmd,
                StageStep::Done(()) => break,
                StageStep::Stop(reason) => return Ok(Err(self.terminal_stop(reason)?)),
            };
            self.robot
                .arm
                .send_mit(&cmd.commands)
                .map_err(|e| MissionError::device("arm", &e))?;
            self.next_tick()?;
            self.send_twist(&BaseTwist::ZERO)?;
            state = self
                .robot
                .arm
                .read_state()
                .map_err(|e| MissionError::device("arm", &e))?;
            stage.measured(self.now, &state, succeeded);
            if !succeeded && self.monitor.task_success() == Some(true) {
                succeeded = true;
                self.say("task success reported");
            }
            let q_ref = stage.reference().q_ref_rad;
            self.record(None, None, Some((state.position_rad, q_ref)));
        }
        // Hold where the arm is.
        if let Some(hold) = stage.hold_reference(self.now) {
            self.robot
                .arm
                .send_mit(&hold)
                .map_err(|e| MissionError::device("arm", &e))?;
        }
        Ok(Ok(stage.finish()))
    }

    /// Enables the arm (refusing one that does not report enabled) and reads its state.
    fn start_arm(&mut self) -> Result<JointState<PIPER_ARM_JOINTS>, MissionError> {
        let arm = &mut self.robot.arm;
        arm.enable().map_err(|e| MissionError::device("arm", &e))?;
        if !arm
            .is_enabled()
            .map_err(|e| MissionError::device("arm", &e))?
        {
            return Err(MissionError::Refused(
                "the arm does not report enabled".into(),
            ));
        }
        arm.read_state()
            .map_err(|e| MissionError::device("arm", &e))
    }

    /// Asks the source for the due chunk (with a camera frame if it needs one) and
    /// submits it; the first rejection of each reason is said, every one counted.
    fn submit_chunk(
        &mut self,
        source: &mut dyn ChunkSource,
        stage: &mut ManipulationStage,
        state: &JointState<PIPER_ARM_JOINTS>,
    ) -> Result<(), MissionError> {
        let t_s = stage.elapsed_s(self.now);
        let chunk = if source.needs_frames() {
            let frame = self
                .robot
                .camera
                .capture()
                .map_err(|e| MissionError::device("camera", &e))?;
            source.next_chunk(self.now, t_s, state, Some(&frame))?
        } else {
            source.next_chunk(self.now, t_s, state, None)?
        };
        if let Some(said) = stage.submit(chunk.as_ref(), self.now) {
            self.say(&format!(
                "{said}; later rejections are counted in the report"
            ));
        }
        Ok(())
    }

    /// The runner at the pacer's now, the estimator, safety filter and perception front
    /// end built from `config`.
    fn new(
        config: &'a MissionConfig,
        robot: &'a mut Robot<A, B, C, S>,
        pacer: &'a mut P,
        monitor: &'a mut M,
        progress: &'a mut dyn FnMut(Stage, &str),
        interrupt: &'a AtomicBool,
        task: &MissionTask,
    ) -> Result<Self, MissionError> {
        let intrinsics = robot.camera.intrinsics();
        let start = pacer.now();
        let filter = EgoMotionKf::with_capacities(config.filter.to_config()?, start)
            .map_err(|e| MissionError::config("filter", e.to_string()))?;
        let s = &config.safety;
        let [hx, hy, hz] = s.footprint_half_extents_m;
        let footprint = Footprint::cuboid(
            &Isometry3::translation(0.0, 0.0, s.footprint_center_height_m),
            Vector3::new(hx, hy, hz),
        )
        .map_err(|e| MissionError::config("safety.footprint_half_extents_m", e.to_string()))?;
        let safety = if s.enabled {
            Some(
                SafetyFilter::new(s.to_config()?, footprint)
                    .map_err(|e| MissionError::config("safety", e.to_string()))?,
            )
        } else {
            None
        };
        let odom = robot
            .base
            .read_odometry()
            .map_err(|e| MissionError::device("base", &e))?
            .world_from_base;
        let aligned = config.approach.alignment.is_some();
        let sensed = SensedRegionConfig {
            memory_s: s.seen_memory_s,
            range_m: s.seen_range_m,
            heights_m: (
                config.perception.obstacle_min_height_m,
                config.perception.obstacle_max_height_m,
            ),
            margin_m: s.margin_m,
            clear_at_start_m: s.clear_at_start_m,
        };
        let front_end = PerceptionFrontEnd::new(
            &config.perception,
            intrinsics,
            robot.base_from_camera,
            ObstacleSetup {
                footprint,
                influence_m: s.influence_m,
                margin_m: s.margin_m,
                sensed,
                unseen_is_obstacle: s.enabled && s.unseen_is_obstacle,
            },
            aligned.then(PlaneFitConfig::default),
        )?;
        let face_normal = if aligned {
            Some(
                FaceNormalKf::with_capacity(FaceNormalConfig::default(), start)
                    .map_err(|e| MissionError::config("approach.alignment", e.to_string()))?,
            )
        } else {
            None
        };
        Ok(Self {
            config,
            robot,
            pacer,
            monitor,
            progress,
            interrupt,
            query: task.query.clone(),
            task_gains: task.gains,
            intrinsics,
            period: config.control_period(),
            start,
            now: start,
            stage: Stage::Plan,
            filter,
            face_normal,
            face_centre_odom: None,
            odom,
            front_end,
            safety,
            last_twist: BaseTwist::ZERO,
            blocked: Blocked {
                since: None,
                latched: false,
            },
            consecutive_gated: 0,
            consecutive_normals_gated: 0,
            perception: PerceptionMetrics::default(),
            delay_sum_s: 0.0,
            safe_stops: Vec::new(),
            detours: Vec::new(),
            open_stop: None,
            fused_this_tick: None,
        })
    }

    /// Runs one stage and records it: its span, its success and `detail` of its result.
    fn stage<T>(
        &mut self,
        stage: Stage,
        stages: &mut Vec<StageRecord>,
        run: impl FnOnce(&mut Self) -> Result<Result<T, Stop>, MissionError>,
        detail: impl FnOnce(&T) -> String,
    ) -> Result<Result<T, Stop>, MissionError> {
        self.stage = stage;
        let start_s = self.t_s();
        let result = run(self)?;
        stages.push(StageRecord {
            stage,
            start_s,
            end_s: self.t_s(),
            success: result.is_ok(),
            detail: match &result {
                Ok(v) => detail(v),
                Err(s) => format!("stopped: {}", s.reason),
            },
        });
        Ok(result)
    }

    /// Sub-goals, then the approach, then the manipulation, each only if the one before
    /// succeeded.
    fn run_stages(
        &mut self,
        task: &MissionTask,
        source: &mut dyn ChunkSource,
        stages: &mut Vec<StageRecord>,
    ) -> Result<StagesOutcome, MissionError> {
        let mut outcome = StagesOutcome::default();
        if task.start == MissionStart::Manipulate {
            self.say("starting at the manipulation: the base is at a manipulation-ready pose");
            let man = self.stage(
                Stage::Manipulation,
                stages,
                |r| r.manipulate(source),
                manipulation_detail,
            )?;
            outcome.manipulation = man.ok();
            return Ok(outcome);
        }
        let sub = self.stage(
            Stage::Subgoals,
            stages,
            |r| r.subgoals(&task.plan),
            |()| "all steps done".to_owned(),
        )?;
        if sub.is_err() {
            return Ok(outcome);
        }
        let app = self.stage(
            Stage::Approach,
            stages,
            |r| r.approach(task.stand_off_m),
            |(eu, ed)| format!("Ready: e_u {eu:+.3}, e_d {:+.1} mm", ed * 1e3),
        )?;
        let Ok(errors) = app else { return Ok(outcome) };
        outcome.ready = Some((self.t_s(), errors));
        self.close_safe_stop();
        let man = self.stage(
            Stage::Manipulation,
            stages,
            |r| r.manipulate(source),
            manipulation_detail,
        )?;
        outcome.manipulation = man.ok();
        Ok(outcome)
    }

    /// The mission's report (and its summary line said).
    fn report(
        mut self,
        task: &MissionTask,
        manipulation_source: ManipulationSourceKind,
        plan: Vec<String>,
        stages: Vec<StageRecord>,
        outcome: StagesOutcome,
    ) -> MissionReport {
        let end_t = self.t_s();
        if let Some(i) = self.open_stop.take() {
            let rec = &mut self.safe_stops[i];
            rec.duration_s = end_t - rec.t_s;
        }
        let final_pose_error = match (self.monitor.base_pose(), self.monitor.ready_pose()) {
            (Some(b), Some(r)) => Some(pose_error(&b, &r)),
            _ => None,
        };
        let navigation_success = outcome.ready.is_some() || task.start == MissionStart::Manipulate;
        let manipulation_done = outcome.manipulation.is_some();
        let manipulation_success = if manipulation_done {
            self.monitor.task_success()
        } else {
            None
        };
        let success =
            navigation_success && manipulation_done && manipulation_success.unwrap_or(true);
        let mut perception = self.perception;
        if perception.fused > 0 {
            perception.mean_delay_s = self.delay_sum_s / f64::from(perception.fused);
        }
        let base_collisions = self.monitor.base_collisions();
        let summary = format!(
            "mission {} in {end_t:.1} s",
            if success { "SUCCEEDED" } else { "FAILED" }
        );
        self.say(&summary);
        let ready_errors = outcome.ready.map(|(_, e)| e);
        MissionReport {
            task: task.name.clone(),
            instruction: task.instruction.clone(),
            seed: task.seed,
            planner: task.planner.clone(),
            manipulation_source,
            plan,
            stages,
            navigation_success,
            time_to_ready_s: outcome.ready.map(|(t, _)| t),
            final_pose_error,
            ready_e_u: ready_errors.map(|e| e.0),
            ready_e_d_m: ready_errors.map(|e| e.1),
            safe_stops: self.safe_stops,
            base_collisions,
            manipulation_success,
            manipulation: outcome.manipulation,
            perception,
            detours: self.detours,
            duration_s: end_t,
            success,
        }
    }
}

/// The manipulation stage's record detail.
fn manipulation_detail(m: &ManipulationMetrics) -> String {
    format!(
        "{} chunks, tracking RMS {:.4} rad",
        m.chunks_submitted, m.tracking_rms_rad
    )
}

/// The final base pose against the ready pose, in the ready pose's frame.
#[must_use]
pub fn pose_error(world_from_base: &Pose3, world_from_ready: &Pose3) -> PoseError {
    let (x, y, yaw) = planar_pose(world_from_base);
    let (rx, ry, ryaw) = planar_pose(world_from_ready);
    let (dx, dy) = (x - rx, y - ry);
    let (s, c) = ryaw.sin_cos();
    PoseError {
        yaw_error_rad: tonav_core::wrap_angle(yaw - ryaw),
        lateral_error_m: -s * dx + c * dy,
        stand_off_error_m: c * dx + s * dy,
    }
}

/// Runs a whole mission: the plan's sub-goals, the AAM approach with the
/// delayed-measurement filter, the hybrid controller and the safety filter, then the
/// manipulation through the chunk executor and the impedance law; and reports.
///
/// `progress` gets one line per event; `interrupt` (Ctrl-C) stops the base and holds
/// the arm at the next tick. A mission that fails (a safe stop, a failed task) is a
/// report with `success: false`; an error means it could not run.
///
/// # Errors
/// [`MissionError::Config`] for an invalid configuration, [`MissionError::Device`] for
/// a failing device, [`MissionError::Refused`] if the arm does not enable.
#[allow(clippy::too_many_arguments)]
pub fn run_mission<A, B, C, S, P, M>(
    config: &MissionConfig,
    robot: &mut Robot<A, B, C, S>,
    pacer: &mut P,
    task: &MissionTask,
    source: &mut dyn ChunkSource,
    monitor: &mut M,
    progress: &mut dyn FnMut(Stage, &str),
    interrupt: &AtomicBool,
) -> Result<MissionReport, MissionError>
where
    A: Arm<PIPER_ARM_JOINTS>,
    B: MobileBase,
    C: RgbdCamera,
    S: Segmenter,
    P: Pacer,
    M: Monitor,
{
    config.validate()?;
    // The task's stand-off and gains too, before anything moves (not at the approach).
    config.approach.to_config(task.stand_off_m)?;
    config.manipulation.gains(task.gains)?;
    let mut runner = Runner::new(config, robot, pacer, monitor, progress, interrupt, task)?;
    let plan_text: Vec<String> = task.plan.iter().map(step_text).collect();
    runner.say(&format!(
        "{} ({} steps): {}",
        task.planner,
        task.plan.len(),
        plan_text.join(", ")
    ));
    let mut stages = vec![StageRecord {
        stage: Stage::Plan,
        start_s: 0.0,
        end_s: 0.0,
        success: !task.plan.is_empty(),
        detail: format!("{}: {}", task.planner, plan_text.join(", ")),
    }];
    let outcome = runner.run_stages(task, source, &mut stages)?;
    Ok(runner.report(task, source.kind(), plan_text, stages, outcome))
}

/// What the navigation and manipulation stages achieved.
#[derive(Default)]
struct StagesOutcome {
    /// When the approach reached `Ready`, s, and its errors there `(e_u, e_d)`.
    ready: Option<(f64, (f64, f64))>,
    /// The manipulation's metrics, if it ran to its end.
    manipulation: Option<ManipulationMetrics>,
}

#[cfg(test)]
mod tests {
    use super::super::CHUNK_LEN;
    use super::*;
    use tonav_core::nalgebra::{Translation3, UnitQuaternion};

    fn planar(x: f64, y: f64, yaw: f64) -> Pose3 {
        Pose3::from_parts(
            Translation3::new(x, y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    #[test]
    fn pose_error_is_in_the_ready_frame() {
        // Ready pose facing +y at (1, 1); the base 2 cm short of it, 1 cm to its left
        // (-x in the world), turned 0.1 rad left.
        let ready = planar(1.0, 1.0, core::f64::consts::FRAC_PI_2);
        let base = planar(0.99, 0.98, core::f64::consts::FRAC_PI_2 + 0.1);
        let e = pose_error(&base, &ready);
        assert!((e.stand_off_error_m + 0.02).abs() < 1e-12, "{e:?}");
        assert!((e.lateral_error_m - 0.01).abs() < 1e-12, "{e:?}");
        assert!((e.yaw_error_rad - 0.1).abs() < 1e-12, "{e:?}");
        // Headings across the +-pi seam.
        let e = pose_error(&planar(0.0, 0.0, 3.1), &planar(0.0, 0.0, -3.1));
        assert!((e.yaw_error_rad - (6.2 - core::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn demonstrator_chunks_sample_its_trajectory_at_the_chunk_step() {
        // q(t) = 2 t rad, qd = 2 rad/s on joint 1 for 1 s.
        let sample = |t: f64| {
            let t = t.clamp(0.0, 1.0);
            let mut q = JointVector::zeros();
            let mut qd = JointVector::zeros();
            q[0] = 2.0 * t;
            qd[0] = if t < 1.0 { 2.0 } else { 0.0 };
            (q, qd)
        };
        let mut source = super::super::DemonstratorSource::new(sample, 1.0).unwrap();
        assert_eq!(source.duration_s(), 1.0);
        let state = tonav_core::JointState::at_rest(Timestamp::ZERO, JointVector::zeros());
        let chunk = source
            .next_chunk(Timestamp::ZERO, 0.25, &state, None)
            .unwrap()
            .unwrap();
        assert_eq!(chunk.len(), CHUNK_LEN);
        for (i, s) in chunk.as_slice().iter().enumerate() {
            let t = 0.25 + i as f64 / 30.0;
            let want = if t < 1.0 { 2.0 } else { 0.0 };
            assert!((s.position_rad[0] - 2.0 * t.min(1.0)).abs() < 1e-6, "{i}");
            assert!((s.velocity_rad_s[0] - want).abs() < 1e-6, "{i}");
        }
    }
}
