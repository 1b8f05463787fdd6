//! The mission's navigation stages as state machines of one shape: each control tick,
//! `step(now, inputs)` says [`StageStep::Continue`] with what to command,
//! [`StageStep::Done`] with the stage's result, or [`StageStep::Stop`] with the reason.
//! They own no device: the mission loop reads the devices, runs the perception front end,
//! feeds the stage, applies the safety filter and reports (as [`crate::teleop`]'s
//! controller is driven by its loop).

use tonav_control::{
    AamConfig, AamController, AamMode, ControlError, NormalAlignment, NormalEstimate, SafetyCheck,
    SubgoalConfig, SubgoalExecutor, SubgoalStatus,
};
use tonav_core::{BaseTwist, CameraIntrinsics, NavStep, Pose3, TargetEstimate, Timestamp};

use super::{MissionError, SafeStopReason};

/// What a stage decided on one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum StageStep<C, T> {
    /// Keep going, commanding this.
    Continue(C),
    /// The stage is over: its result.
    Done(T),
    /// The stage failed safe: stop the base for this reason.
    Stop(SafeStopReason),
}

/// The sub-goal stage: the plan's steps up to its `Approach`, one after the other,
/// through the [`SubgoalExecutor`].
pub(crate) struct SubgoalStage {
    exec: SubgoalExecutor,
    steps: Vec<NavStep>,
    next: usize,
}

impl SubgoalStage {
    /// The steps of `plan` before its first `Approach` (the approach stage takes over there).
    ///
    /// # Errors
    /// [`MissionError::Config`] for a bad configuration, [`MissionError::Plan`] naming the
    /// first step the executor would refuse (too long, a reverse beyond
    /// `max_reverse_m`, not finite).
    pub(crate) fn new(config: SubgoalConfig, plan: &[NavStep]) -> Result<Self, MissionError> {
        let exec = SubgoalExecutor::new(config)
            .map_err(|e| MissionError::config("subgoal", e.to_string()))?;
        let steps: Vec<NavStep> = plan
            .iter()
            .copied()
            .take_while(|s| !matches!(s, NavStep::Approach))
            .collect();
        // Every step is checked before anything moves (a step refused halfway through
        // the plan would leave the robot somewhere in the room).
        for (i, step) in steps.iter().enumerate() {
            SubgoalExecutor::new(config)
                .and_then(|mut probe| probe.start(*step, Timestamp::ZERO, &Pose3::identity()))
                .map_err(|e| MissionError::Plan(format!("step {}: {e}", i + 1)))?;
        }
        Ok(Self {
            exec,
            steps,
            next: 0,
        })
    }

    /// Starts the next step from the base pose `odom` at `now`: its index (from 0), the
    /// number of steps and the step; `None` once every step is done.
    ///
    /// # Errors
    /// [`MissionError::Plan`] for a step the executor refuses.
    pub(crate) fn start_next(
        &mut self,
        now: Timestamp,
        odom: &Pose3,
    ) -> Result<Option<(usize, usize, NavStep)>, MissionError> {
        let Some(&step) = self.steps.get(self.next) else {
            return Ok(None);
        };
        self.exec
            .start(step, now, odom)
            .map_err(|e| MissionError::Plan(e.to_string()))?;
        self.next += 1;
        Ok(Some((self.next - 1, self.steps.len(), step)))
    }

    /// One tick of the running step: the twist it wants (before the safety filter),
    /// `Done` when the step is, or the stop a timeout or a blocked step calls for.
    ///
    /// # Errors
    /// [`MissionError::Plan`] for any other executor error.
    pub(crate) fn step(
        &mut self,
        now: Timestamp,
        odom: &Pose3,
    ) -> Result<StageStep<BaseTwist, ()>, MissionError> {
        Ok(match self.exec.update(now, odom) {
            Ok(SubgoalStatus::Running(t)) => StageStep::Continue(t),
            Ok(SubgoalStatus::Done | SubgoalStatus::HandOver) => StageStep::Done(()),
            Err(ControlError::StepTimeout { .. }) => {
                StageStep::Stop(SafeStopReason::SubgoalTimeout)
            }
            Err(ControlError::StepBlocked { .. }) => {
                StageStep::Stop(SafeStopReason::SubgoalBlocked)
            }
            Err(e) => return Err(MissionError::Plan(e.to_string())),
        })
    }

    /// The safety filter held the base back from an obstacle for too long: the step is
    /// abandoned and the stage stops.
    pub(crate) fn blocked(&mut self) -> SafeStopReason {
        self.exec.abort();
        SafeStopReason::ObstacleBlocking
    }
}

/// One tick of the approach: what to command and what changed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ApproachTick {
    /// The controller's twist (before the safety filter).
    pub(crate) twist: BaseTwist,
    /// The controller's mode after this tick.
    pub(crate) mode: AamMode,
    /// `(e_u, e_d)` when the estimate was usable.
    pub(crate) errors: Option<(f64, f64)>,
    /// The mode differs from the previous tick's.
    pub(crate) mode_changed: bool,
    /// This tick is the first with a usable target.
    pub(crate) acquired_now: bool,
    /// The safe stop this tick opens (a mode change into `SafeStop` once the target was
    /// acquired, or for a reason other than perception: waiting for the first
    /// measurement is acquisition, not a stop).
    pub(crate) opens_stop: Option<SafeStopReason>,
}

/// The approach stage: the [`AamController`] until `Ready`, with the mission's limits on
/// how long it may take and how long one safe stop may last.
pub(crate) struct ApproachStage {
    aam: AamController,
    started: Timestamp,
    timeout_s: f64,
    max_safe_stop_s: f64,
    stall: StallWatch,
    acquired: bool,
    violated: bool,
    last_mode: Option<AamMode>,
    stopped_since: Option<(Timestamp, SafeStopReason)>,
}

impl ApproachStage {
    /// The stage from `now`; `has_target`: the estimator already tracks the target;
    /// with `alignment`, the controller also aligns the base with the face normal.
    ///
    /// # Errors
    /// [`MissionError::Config`] for a bad controller configuration.
    pub(crate) fn new(
        config: AamConfig,
        alignment: Option<NormalAlignment>,
        intrinsics: CameraIntrinsics,
        base_from_camera: Pose3,
        now: Timestamp,
        limits: &ApproachLimits,
        has_target: bool,
    ) -> Result<Self, MissionError> {
        let aam = match alignment {
            Some(a) => AamController::with_alignment(config, a, intrinsics, base_from_camera),
            None => AamController::new(config, intrinsics, base_from_camera),
        }
        .map_err(|e| MissionError::config("approach", e.to_string()))?;
        Ok(Self {
            aam,
            started: now,
            timeout_s: limits.timeout_s,
            max_safe_stop_s: limits.max_safe_stop_s,
            stall: StallWatch {
                window_s: limits.stall_window_s,
                min_progress_m: limits.stall_min_progress_m,
                since: None,
            },
            acquired: has_target,
            violated: false,
            last_mode: None,
            stopped_since: None,
        })
    }

    /// One tick with the filtered target (and face normal, used only with an
    /// alignment): `Continue` with the tick, `Done((e_u, e_d))` at `Ready`, or `Stop`
    /// when one safe stop outlasts `max_safe_stop_s` or the stage its `timeout_s`.
    pub(crate) fn step(
        &mut self,
        now: Timestamp,
        estimate: Option<&TargetEstimate>,
        normal: Option<&NormalEstimate>,
    ) -> StageStep<ApproachTick, (f64, f64)> {
        let out = self.aam.step_with_normal(
            now,
            estimate,
            normal,
            SafetyCheck::violated_if(self.violated),
        );
        let errors = out.errors.map(|e| (e.e_u, e.e_d_m));
        let mode_changed = self.last_mode != Some(out.mode);
        self.last_mode = Some(out.mode);
        let mut tick = ApproachTick {
            twist: out.twist,
            mode: out.mode,
            errors,
            mode_changed,
            acquired_now: false,
            opens_stop: None,
        };
        if mode_changed {
            match out.mode {
                AamMode::SafeStop(r) => {
                    let reason = SafeStopReason::from_aam(r);
                    if self.acquired || !reason.is_perception() {
                        tick.opens_stop = Some(reason);
                        self.stopped_since = Some((now, reason));
                    }
                }
                _ => {
                    tick.acquired_now = !self.acquired;
                    self.acquired = true;
                    self.stopped_since = None;
                }
            }
        }
        if out.mode == AamMode::Ready {
            return StageStep::Done(errors.unwrap_or((f64::NAN, f64::NAN)));
        }
        if let Some((since, reason)) = self.stopped_since
            && secs_between(since, now) >= self.max_safe_stop_s
        {
            return StageStep::Stop(reason);
        }
        if secs_between(self.started, now) >= self.timeout_s {
            return StageStep::Stop(SafeStopReason::ApproachTimeout);
        }
        let driving = out.mode == AamMode::Approach && out.twist.vx_m_s > STALL_MIN_COMMAND_M_S;
        if self.stall.stalled(now, driving.then_some(errors).flatten()) {
            return StageStep::Stop(SafeStopReason::ApproachStalled);
        }
        StageStep::Continue(tick)
    }

    /// The safety filter's verdict on this tick's twist: `blocked` (held back from an
    /// obstacle for too long) is a violated constraint for the next tick.
    pub(crate) fn filtered(&mut self, blocked: bool) {
        self.violated = blocked;
    }
}

/// The approach stage's limits (the mission configuration's `[approach]` section).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ApproachLimits {
    /// The stage fails after this long without `Ready`, s.
    pub(crate) timeout_s: f64,
    /// One safe stop lasting this long ends the stage, s.
    pub(crate) max_safe_stop_s: f64,
    /// Driving forward this long without `stall_min_progress_m` of progress is a stall, s.
    pub(crate) stall_window_s: f64,
    /// See `stall_window_s`, m.
    pub(crate) stall_min_progress_m: f64,
}

/// A forward command below this does not count as driving for the stall check, m/s.
const STALL_MIN_COMMAND_M_S: f64 = 0.02;

/// Notices commanding forward without getting closer to the stand-off.
struct StallWatch {
    window_s: f64,
    min_progress_m: f64,
    /// Since when, and at which `|e_d|`, the base has been driving without progress.
    since: Option<(Timestamp, f64)>,
}

impl StallWatch {
    /// `errors`: this tick's `(e_u, e_d)` while the controller drives forward, `None`
    /// otherwise (which restarts the watch). `true` once stalled.
    fn stalled(&mut self, now: Timestamp, errors: Option<(f64, f64)>) -> bool {
        let Some((_, e_d)) = errors else {
            self.since = None;
            return false;
        };
        match self.since {
            Some((_, ref_e_d)) if e_d.abs() < ref_e_d - self.min_progress_m => {
                self.since = Some((now, e_d.abs()));
                false
            }
            Some((t, _)) => secs_between(t, now) >= self.window_s,
            None => {
                self.since = Some((now, e_d.abs()));
                false
            }
        }
    }
}

fn secs_between(earlier: Timestamp, later: Timestamp) -> f64 {
    later
        .checked_since(earlier)
        .map_or(0.0, tonav_core::TimeDelta::as_secs_f64)
}

#[cfg(test)]
mod tests {
    use tonav_core::nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3};
    use tonav_core::{TimeDelta, Timestamp};

    use super::*;

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_millis(ms).unwrap()
    }

    fn at_x(x: f64) -> Pose3 {
        Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity())
    }

    #[test]
    fn subgoals_run_the_plan_up_to_its_approach() {
        let plan = [
            NavStep::Forward { metres: 0.1 },
            NavStep::Approach,
            NavStep::Forward { metres: 5.0 },
        ];
        let mut stage = SubgoalStage::new(SubgoalConfig::default(), &plan).unwrap();
        let first = stage.start_next(t(0), &at_x(0.0)).unwrap();
        assert_eq!(first, Some((0, 1, NavStep::Forward { metres: 0.1 })));
        // Moving forward it wants forward speed; at the goal it is done.
        let StageStep::Continue(twist) = stage.step(t(5), &at_x(0.0)).unwrap() else {
            panic!("the step should run");
        };
        assert!(twist.vx_m_s > 0.0);
        let mut x = 0.0;
        let mut ms = 5;
        let done = loop {
            ms += 5;
            x = f64::min(x + 0.002, 0.1);
            match stage.step(t(ms), &at_x(x)).unwrap() {
                StageStep::Continue(_) => assert!(ms < 10_000, "never done"),
                other => break other,
            }
        };
        assert_eq!(done, StageStep::Done(()));
        // The approach and what follows belong to the approach stage.
        assert_eq!(stage.start_next(t(ms), &at_x(x)).unwrap(), None);
    }

    #[test]
    fn a_plan_with_a_long_reverse_is_refused_before_anything_moves() {
        let plan = [
            NavStep::Forward { metres: 1.0 },
            NavStep::Forward { metres: -2.0 },
        ];
        let err = SubgoalStage::new(SubgoalConfig::default(), &plan)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("step 2") && err.contains("max_reverse_m"),
            "{err}"
        );
    }

    #[test]
    fn a_step_that_makes_no_progress_stops_the_stage() {
        let config = SubgoalConfig {
            blocked_window: TimeDelta::from_millis(500),
            ..SubgoalConfig::default()
        };
        let mut stage = SubgoalStage::new(config, &[NavStep::Forward { metres: 1.0 }]).unwrap();
        stage.start_next(t(0), &at_x(0.0)).unwrap();
        let stop = (1..2_000u64)
            .map(|i| stage.step(t(i * 5), &at_x(0.0)).unwrap())
            .find(|s| !matches!(s, StageStep::Continue(_)));
        assert_eq!(stop, Some(StageStep::Stop(SafeStopReason::SubgoalBlocked)));
        assert_eq!(stage.blocked(), SafeStopReason::ObstacleBlocking);
    }

    fn intrinsics() -> CameraIntrinsics {
        CameraIntrinsics::new(100.0, 100.0, 80.0, 60.0, 160, 120).unwrap()
    }

    fn target(at: Timestamp, z: f64) -> TargetEstimate {
        TargetEstimate {
            stamp: at,
            position_m: Point3::new(0.0, 0.0, z),
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-6,
            last_measurement: Some(at),
        }
    }

    fn approach(timeout_s: f64, max_safe_stop_s: f64) -> ApproachStage {
        let config = AamConfig {
            stand_off_m: 0.5,
            ..AamConfig::default()
        };
        ApproachStage::new(
            config,
            None,
            intrinsics(),
            // The camera looks along the base's x axis (optical z = base x).
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]),
            ),
            t(0),
            &ApproachLimits {
                timeout_s,
                max_safe_stop_s,
                stall_window_s: 3.0,
                stall_min_progress_m: 0.02,
            },
            false,
        )
        .unwrap()
    }

    #[test]
    fn waiting_for_the_first_measurement_is_not_a_stop_but_losing_the_target_is() {
        let mut stage = approach(30.0, 1.0);
        // No target yet: the controller is in SafeStop, but nothing is opened.
        let StageStep::Continue(tick) = stage.step(t(5), None, None) else {
            panic!("should continue");
        };
        assert!(matches!(tick.mode, AamMode::SafeStop(_)));
        assert_eq!(tick.opens_stop, None);
        // The target appears 2 m ahead: acquired, aligned or approaching.
        let StageStep::Continue(tick) = stage.step(t(10), Some(&target(t(10), 2.0)), None) else {
            panic!("should continue");
        };
        assert!(tick.acquired_now && tick.mode_changed);
        // It vanishes: a safe stop opens, and outlasting 1 s ends the stage.
        let StageStep::Continue(tick) = stage.step(t(15), None, None) else {
            panic!("should continue");
        };
        assert_eq!(
            tick.opens_stop,
            Some(SafeStopReason::Controller(
                tonav_control::SafeStopReason::NoEstimate
            ))
        );
        let end = (4..400u64)
            .map(|i| stage.step(t(i * 5), None, None))
            .find(|s| !matches!(s, StageStep::Continue(_)));
        assert_eq!(
            end,
            Some(StageStep::Stop(SafeStopReason::Controller(
                tonav_control::SafeStopReason::NoEstimate
            )))
        );
    }

    #[test]
    fn the_approach_times_out_and_reports_ready_with_its_errors() {
        let mut stage = approach(0.5, 10.0);
        let end = (1..200u64)
            .map(|i| stage.step(t(i * 5), Some(&target(t(i * 5), 2.0)), None))
            .find(|s| !matches!(s, StageStep::Continue(_)));
        assert_eq!(end, Some(StageStep::Stop(SafeStopReason::ApproachTimeout)));
        // At the stand-off, centred, it becomes Ready after the dwell.
        let mut stage = approach(30.0, 10.0);
        let end = (1..2_000u64)
            .map(|i| stage.step(t(i * 5), Some(&target(t(i * 5), 0.5)), None))
            .find(|s| !matches!(s, StageStep::Continue(_)));
        let Some(StageStep::Done((eu, ed))) = end else {
            panic!("{end:?}");
        };
        assert!(eu.abs() < 1e-9 && ed.abs() < 1e-9, "{eu} {ed}");
    }

    #[test]
    fn driving_forward_without_getting_closer_is_a_stall() {
        // The target stays 2 m ahead while the controller drives at it.
        let mut stage = approach(30.0, 10.0);
        let end = (1..2_000u64)
            .map(|i| stage.step(t(i * 5), Some(&target(t(i * 5), 2.0)), None))
            .find(|s| !matches!(s, StageStep::Continue(_)));
        assert_eq!(end, Some(StageStep::Stop(SafeStopReason::ApproachStalled)));
        // Getting closer, however slowly above 2 cm per window, is no stall.
        let mut stage = approach(8.0, 10.0);
        let end = (1..2_000u64)
            .map(|i| {
                let z = 2.0 - 0.01 * (i * 5) as f64 / 1000.0;
                stage.step(t(i * 5), Some(&target(t(i * 5), z)), None)
            })
            .find(|s| !matches!(s, StageStep::Continue(_)));
        assert_eq!(end, Some(StageStep::Stop(SafeStopReason::ApproachTimeout)));
    }

    #[test]
    fn a_blocked_base_is_a_safety_violation_on_the_next_tick() {
        let mut stage = approach(30.0, 10.0);
        assert!(matches!(
            stage.step(t(5), Some(&target(t(5), 2.0)), None),
            StageStep::Continue(_)
        ));
        stage.filtered(true);
        let StageStep::Continue(tick) = stage.step(t(10), Some(&target(t(10), 2.0)), None) else {
            panic!("should continue");
        };
        assert_eq!(tick.opens_stop, Some(SafeStopReason::ObstacleBlocking));
        assert!(tick.twist.is_zero());
    }
}
