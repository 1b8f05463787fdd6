//! What a mission reports: per stage, per safe stop, and the task's figures of merit.
//!
//! The report serialises with serde; the README documents its JSON form.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use tonav_policy::executor::ChunkRejection;

/// Which planner produced the navigation plan.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum PlannerKind {
    /// A scripted plan (the scenario's `nav_plan`, or a plan file).
    Scripted,
    /// PP-CoT against a chat-completions endpoint.
    PpCot {
        /// The model name.
        model: String,
    },
}

impl core::fmt::Display for PlannerKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Scripted => f.write_str("scripted plan"),
            Self::PpCot { model } => write!(f, "PP-CoT ({model})"),
        }
    }
}

/// What produced the manipulation chunks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ManipulationSourceKind {
    /// A demonstrator trajectory sampled into action-velocity chunks.
    Demonstrator,
    /// An ACT checkpoint.
    Policy {
        /// The checkpoint directory.
        checkpoint: String,
        /// Where the chunks' velocities come from.
        velocity_source: PolicyVelocitySource,
        /// How the inference time was accounted for.
        latency: PolicyLatency,
        /// Forwards run in this mission.
        forwards: u32,
        /// Mean wall time of a forward (with pre- and post-processing), s.
        mean_forward_s: f64,
        /// Longest wall time of a forward, s.
        max_forward_s: f64,
    },
}

/// Where a policy's chunk velocities come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyVelocitySource {
    /// The checkpoint's velocity head.
    Head,
    /// Finite differences of the predicted positions (a plain ACT checkpoint).
    FiniteDifference,
}

/// How a policy's inference time enters the mission's time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum PolicyLatency {
    /// Each chunk arrived after the measured wall time of its forward.
    Measured,
    /// Each chunk arrived a fixed time after its observation.
    Fixed {
        /// The latency, s.
        latency_s: f64,
    },
}

impl core::fmt::Display for ManipulationSourceKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Demonstrator => f.write_str("scripted demonstrator through the chunk executor"),
            Self::Policy {
                checkpoint,
                velocity_source,
                latency,
                forwards,
                mean_forward_s,
                max_forward_s,
            } => {
                write!(f, "ACT checkpoint {checkpoint} (velocities: ")?;
                f.write_str(match velocity_source {
                    PolicyVelocitySource::Head => "velocity head",
                    PolicyVelocitySource::FiniteDifference => "finite differences of positions",
                })?;
                match latency {
                    PolicyLatency::Measured => f.write_str("; latency: measured forward time")?,
                    PolicyLatency::Fixed { latency_s } => {
                        write!(f, "; latency: fixed {:.0} ms", latency_s * 1e3)?;
                    }
                }
                if *forwards > 0 {
                    write!(
                        f,
                        "; {forwards} forwards, mean {:.1} ms, max {:.1} ms",
                        mean_forward_s * 1e3,
                        max_forward_s * 1e3
                    )?;
                }
                f.write_str(")")
            }
        }
    }
}

/// The mission's stages, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Making the navigation plan.
    Plan,
    /// Executing the plan's sub-goals up to `Approach`.
    Subgoals,
    /// The AAM approach to the manipulation-ready pose.
    Approach,
    /// Manipulation.
    Manipulation,
}

impl core::fmt::Display for Stage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Plan => "plan",
            Self::Subgoals => "sub-goals",
            Self::Approach => "approach",
            Self::Manipulation => "manipulation",
        })
    }
}

/// Why the base was stopped: the approach controller's own reason, or one of the
/// mission's stages.
///
/// In the report it is one snake_case string (`"measurement_timeout"`,
/// `"obstacle_blocking"`, …): a controller reason writes its
/// [`tonav_control::SafeStopReason::as_str`] name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum SafeStopReason {
    /// The approach controller stopped the base (the estimate was unreliable, or its
    /// clock went backwards). A safety violation the mission reported to it is
    /// [`SafeStopReason::ObstacleBlocking`] instead ([`SafeStopReason::from_aam`]).
    Controller(tonav_control::SafeStopReason),
    /// The safety filter could not find a safe twist.
    SafetyFilterStopped,
    /// The safety filter held the base back from an obstacle for too long.
    ObstacleBlocking,
    /// An obstacle blocked the approach and no detour around it exists within
    /// `detour.range_m` (or `detour.max_detours` were already driven).
    NoDetour,
    /// A sub-goal did not finish in time.
    SubgoalTimeout,
    /// A sub-goal made no progress.
    SubgoalBlocked,
    /// The approach did not reach `Ready` in time.
    ApproachTimeout,
    /// The approach commanded forward without getting closer (something out of the
    /// camera's view holds the base).
    ApproachStalled,
    /// A device command failed.
    DeviceFault,
    /// The operator interrupted the mission (Ctrl-C).
    Interrupted,
}

impl SafeStopReason {
    /// The mission's own reasons (besides [`SafeStopReason::Controller`]).
    const MISSION: [Self; 9] = [
        Self::SafetyFilterStopped,
        Self::ObstacleBlocking,
        Self::NoDetour,
        Self::SubgoalTimeout,
        Self::SubgoalBlocked,
        Self::ApproachTimeout,
        Self::ApproachStalled,
        Self::DeviceFault,
        Self::Interrupted,
    ];

    /// The reason for a stop of the approach controller. Its `SafetyViolation` is the
    /// safety filter holding the base back, which the mission reports as
    /// [`SafeStopReason::ObstacleBlocking`] in every stage.
    #[must_use]
    pub fn from_aam(r: tonav_control::SafeStopReason) -> Self {
        match r {
            tonav_control::SafeStopReason::SafetyViolation => Self::ObstacleBlocking,
            r => Self::Controller(r),
        }
    }

    /// `true` for reasons that come from perception (the estimate), not from obstacles
    /// or devices.
    #[must_use]
    pub fn is_perception(self) -> bool {
        matches!(self, Self::Controller(r) if r.is_perception())
    }

    /// The snake_case name the report writes.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Controller(r) => r.as_str(),
            Self::SafetyFilterStopped => "safety_filter_stopped",
            Self::ObstacleBlocking => "obstacle_blocking",
            Self::NoDetour => "no_detour",
            Self::SubgoalTimeout => "subgoal_timeout",
            Self::SubgoalBlocked => "subgoal_blocked",
            Self::ApproachTimeout => "approach_timeout",
            Self::ApproachStalled => "approach_stalled",
            Self::DeviceFault => "device_fault",
            Self::Interrupted => "interrupted",
        }
    }

    /// The reason named `name` ([`SafeStopReason::as_str`]), if any.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        tonav_control::SafeStopReason::ALL
            .into_iter()
            .map(Self::Controller)
            .chain(Self::MISSION)
            .find(|r| r.as_str() == name)
    }
}

impl Serialize for SafeStopReason {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for SafeStopReason {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Self::from_name(&name)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown safe-stop reason `{name}`")))
    }
}

impl core::fmt::Display for SafeStopReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Controller(r) => return r.fmt(f),
            Self::SafetyFilterStopped => "safety filter stopped",
            Self::ObstacleBlocking => "obstacle blocking",
            Self::NoDetour => "obstacle blocking, no detour",
            Self::SubgoalTimeout => "sub-goal timeout",
            Self::SubgoalBlocked => "sub-goal blocked",
            Self::ApproachTimeout => "approach timeout",
            Self::ApproachStalled => "approach stalled",
            Self::DeviceFault => "device fault",
            Self::Interrupted => "interrupted",
        })
    }
}

/// One safe stop: when, in which stage, why, and for how long.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafeStopRecord {
    /// Start, s since the mission started.
    pub t_s: f64,
    /// Stage it happened in.
    pub stage: Stage,
    /// Why.
    pub reason: SafeStopReason,
    /// How long it lasted, s (to the end of the mission if it never cleared).
    pub duration_s: f64,
    /// `true` if the mission ended in this stop.
    pub terminal: bool,
}

/// One stage's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// Which stage.
    pub stage: Stage,
    /// Start, s since the mission started.
    pub start_s: f64,
    /// End, s since the mission started.
    pub end_s: f64,
    /// Whether it succeeded.
    pub success: bool,
    /// A one-line summary.
    pub detail: String,
}

/// The base's final pose against the manipulation-ready pose (ground truth; only when
/// the robot's environment knows it, as the simulator does).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseError {
    /// Heading error, rad (final minus ready, wrapped to (-pi, pi]).
    pub yaw_error_rad: f64,
    /// Position error across the ready heading (positive: left of it), m.
    pub lateral_error_m: f64,
    /// Position error along the ready heading (positive: beyond the ready pose, closer
    /// to the target), m: the stand-off error.
    pub stand_off_error_m: f64,
}

/// The first chunk the executor rejected in a manipulation stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkRejectionRecord {
    /// When, s since the mission started.
    pub t_s: f64,
    /// The rejection's kind ([`ChunkRejection::reason`]).
    pub reason: String,
    /// The executor's message (sample, joint, value and limit where it has them).
    pub detail: String,
}

/// Figures of the manipulation stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ManipulationMetrics {
    /// Chunks submitted to the executor.
    pub chunks_submitted: u32,
    /// Chunks the executor rejected.
    pub chunks_rejected: u32,
    /// The rejected chunks by [`ChunkRejection::reason`] (only the reasons that
    /// occurred); their sum is `chunks_rejected`. Absent from reports written before
    /// it existed, which read back as empty.
    #[serde(default)]
    pub chunks_rejected_by_reason: BTreeMap<String, u32>,
    /// The first rejection, `None` if every chunk was accepted.
    #[serde(default)]
    pub first_rejection: Option<ChunkRejectionRecord>,
    /// Samples of accepted chunks that the executor clamped to a joint's range (they
    /// lay within `manipulation.limit_margin_rad` beyond it). Absent from reports written
    /// before it existed, which read back as 0.
    #[serde(default)]
    pub chunk_samples_clamped: u64,
    /// Times contact was made (joint torque norm above the contact threshold).
    pub contacts: u32,
    /// Times contact was lost before the task succeeded.
    pub contact_losses: u32,
    /// RMS jerk of the measured joint positions resampled at 30 Hz, over joints 1-6,
    /// rad/s³.
    pub rms_jerk_rad_s3: f64,
    /// RMS jerk of the commanded reference at the control rate, rad/s³.
    pub rms_jerk_reference_rad_s3: f64,
    /// RMS of `q_ref - q` over joints 1-6 and the whole stage, rad.
    pub tracking_rms_rad: f64,
    /// Largest `|q_ref - q|` of any joint, rad.
    pub tracking_max_rad: f64,
    /// Ticks on which the impedance reference was clamped to a limit.
    pub clamped_ticks: u32,
}

impl ManipulationMetrics {
    /// Counts a rejected chunk under its reason and keeps the first one's details.
    /// Returns `true` for the first rejection (the one worth printing).
    pub fn record_rejection(&mut self, t_s: f64, rejection: &ChunkRejection) -> bool {
        self.chunks_rejected += 1;
        let reason = rejection.reason();
        // Allocates only for a reason's first rejection.
        match self.chunks_rejected_by_reason.get_mut(reason) {
            Some(n) => *n += 1,
            None => {
                self.chunks_rejected_by_reason.insert(reason.to_owned(), 1);
            }
        }
        let first = self.first_rejection.is_none();
        if first {
            self.first_rejection = Some(ChunkRejectionRecord {
                t_s,
                reason: rejection.reason().to_owned(),
                detail: rejection.to_string(),
            });
        }
        first
    }
}

/// Perception figures over the whole mission.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerceptionMetrics {
    /// Frames submitted to the segmenter.
    pub submitted: u32,
    /// Answers with a usable mask.
    pub masks: u32,
    /// Observations fused by the estimator.
    pub fused: u32,
    /// Observations rejected by the gate.
    pub gated: u32,
    /// Observations that could not be used (empty mask, no depth, too old).
    pub unusable: u32,
    /// Mean delay from capture to fusion, s.
    pub mean_delay_s: f64,
    /// Face normals fused by the normal filter (`[approach.alignment]` only; absent
    /// from reports written before it, read as 0).
    #[serde(default)]
    pub normals_fused: u32,
    /// Face normals not fused: no plane fit of the mask's depth, or rejected by the
    /// normal filter's gate.
    #[serde(default)]
    pub normals_unusable: u32,
}

/// One detour around an obstacle that blocked the approach.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetourRecord {
    /// When it was planned, s from the mission's start.
    pub t_s: f64,
    /// The planned path's length (after the back-off), m.
    pub length_m: f64,
    /// Its straight legs.
    pub legs: usize,
}

/// The whole mission's report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MissionReport {
    /// Task name.
    pub task: String,
    /// The instruction.
    pub instruction: String,
    /// Seed of the run (simulator), if any.
    pub seed: Option<u64>,
    /// The planner.
    pub planner: PlannerKind,
    /// The manipulation source.
    pub manipulation_source: ManipulationSourceKind,
    /// The plan's steps, as text.
    pub plan: Vec<String>,
    /// Stage outcomes, in order.
    pub stages: Vec<StageRecord>,
    /// `true` once the approach reached `Ready`.
    pub navigation_success: bool,
    /// Time from the mission's start to `Ready`, s.
    pub time_to_ready_s: Option<f64>,
    /// Final base pose against the manipulation-ready pose (ground truth), if known.
    pub final_pose_error: Option<PoseError>,
    /// Estimated stand-off error `e_d` at `Ready`, m.
    pub ready_e_d_m: Option<f64>,
    /// Estimated alignment error `e_u` at `Ready`.
    pub ready_e_u: Option<f64>,
    /// Every safe stop.
    pub safe_stops: Vec<SafeStopRecord>,
    /// Base collisions (ground truth, steps in which the base was stopped by contact),
    /// if known.
    pub base_collisions: Option<u64>,
    /// Whether the task succeeded (ground truth), if known.
    pub manipulation_success: Option<bool>,
    /// Manipulation figures (when the stage ran).
    pub manipulation: Option<ManipulationMetrics>,
    /// Perception figures.
    pub perception: PerceptionMetrics,
    /// The detours driven around obstacles that blocked the approach (absent from
    /// reports written before detours, read as none).
    #[serde(default)]
    pub detours: Vec<DetourRecord>,
    /// Total mission time, s.
    pub duration_s: f64,
    /// Whether the whole mission succeeded: Ready reached and the task done (or, where
    /// the task's success is unknown, the manipulation completed).
    pub success: bool,
}

/// Formats a report as the table `tonav sim` prints.
#[must_use]
pub fn format_table(r: &MissionReport) -> String {
    use core::fmt::Write as _;
    let yes = |b: bool| if b { "yes" } else { "NO" };
    let opt = |v: Option<f64>, unit: &str, prec: usize| {
        v.map_or_else(|| "-".to_owned(), |x| format!("{x:.prec$} {unit}"))
    };
    let mut rows: Vec<(String, String)> = vec![("planner".into(), r.planner.to_string())];
    rows.push((
        "manipulation source".into(),
        r.manipulation_source.to_string(),
    ));
    rows.push((
        "navigation success".into(),
        yes(r.navigation_success).into(),
    ));
    rows.push(("time to Ready".into(), opt(r.time_to_ready_s, "s", 2)));
    match &r.final_pose_error {
        Some(e) => {
            rows.push((
                "alignment error (yaw, lateral)".into(),
                format!(
                    "{:.2} deg, {:.1} mm",
                    e.yaw_error_rad.to_degrees(),
                    e.lateral_error_m * 1e3
                ),
            ));
            rows.push((
                "stand-off error".into(),
                format!("{:.1} mm", e.stand_off_error_m * 1e3),
            ));
        }
        None => rows.push(("final pose error".into(), "- (no ground truth)".into())),
    }
    if let (Some(eu), Some(ed)) = (r.ready_e_u, r.ready_e_d_m) {
        rows.push((
            "estimated e_u, e_d at Ready".into(),
            format!("{eu:+.3}, {:+.1} mm", ed * 1e3),
        ));
    }
    let stops = if r.safe_stops.is_empty() {
        "0".to_owned()
    } else {
        let list: Vec<String> = r
            .safe_stops
            .iter()
            .map(|s| {
                // Two decimals: a perception gap of a few ticks (two observations in
                // a row lost, gated or late: the newest fused one passes the
                // measurement timeout) lasts tens of milliseconds, then the approach
                // resumes.
                format!(
                    "{} at {:.1} s for {:.2} s{}",
                    s.reason,
                    s.t_s,
                    s.duration_s,
                    if s.terminal { " (final)" } else { ", resumed" }
                )
            })
            .collect();
        format!("{}: {}", r.safe_stops.len(), list.join("; "))
    };
    rows.push(("safe stops".into(), stops));
    rows.push((
        "base collisions".into(),
        r.base_collisions
            .map_or_else(|| "-".to_owned(), |c| c.to_string()),
    ));
    rows.push((
        "manipulation success".into(),
        r.manipulation_success
            .map_or_else(|| "-".to_owned(), |b| yes(b).to_owned()),
    ));
    if let Some(m) = &r.manipulation {
        rows.push((
            "contact losses".into(),
            format!("{} (contacts {})", m.contact_losses, m.contacts),
        ));
        rows.push((
            "RMS jerk (measured @30 Hz / reference)".into(),
            format!(
                "{:.2} / {:.2} rad/s^3",
                m.rms_jerk_rad_s3, m.rms_jerk_reference_rad_s3
            ),
        ));
        rows.push((
            "tracking error (RMS / max)".into(),
            format!("{:.4} / {:.4} rad", m.tracking_rms_rad, m.tracking_max_rad),
        ));
        rows.push((
            "chunks (submitted / rejected)".into(),
            format!("{} / {}", m.chunks_submitted, m.chunks_rejected),
        ));
        if m.chunk_samples_clamped > 0 {
            rows.push((
                "chunk samples clamped to the joint range".into(),
                m.chunk_samples_clamped.to_string(),
            ));
        }
        if !m.chunks_rejected_by_reason.is_empty() {
            let reasons: Vec<String> = m
                .chunks_rejected_by_reason
                .iter()
                .map(|(reason, n)| format!("{reason} {n}"))
                .collect();
            rows.push(("rejected chunks by reason".into(), reasons.join(", ")));
        }
        if let Some(first) = &m.first_rejection {
            rows.push((
                "first rejection".into(),
                format!("{:.2} s: {}", first.t_s, first.detail),
            ));
        }
    }
    let p = &r.perception;
    rows.push((
        "observations (masks / fused / gated)".into(),
        format!(
            "{} / {} / {}, mean delay {:.0} ms",
            p.masks,
            p.fused,
            p.gated,
            p.mean_delay_s * 1e3
        ),
    ));
    if p.normals_fused + p.normals_unusable > 0 {
        rows.push((
            "face normals (fused / unusable)".into(),
            format!("{} / {}", p.normals_fused, p.normals_unusable),
        ));
    }
    rows.push(("mission time".into(), format!("{:.1} s", r.duration_s)));
    rows.push((
        "MISSION".into(),
        if r.success {
            "SUCCESS".into()
        } else {
            "FAILED".into()
        },
    ));
    let width = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
    let mut out = String::new();
    let title = format!("== {} ({}) ==", r.task, r.instruction);
    let _ = writeln!(out, "{title}");
    for (k, v) in rows {
        let _ = writeln!(out, "  {k:<width$}  {v}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::SafeStopReason;

    /// Every name the README's report schema lists, as reports written before the mission
    /// reason wrapped the controller's spelled them.
    const SCHEMA_NAMES: [&str; 17] = [
        "measurement_timeout",
        "uncertain",
        "no_estimate",
        "no_measurement",
        "estimate_stale",
        "non_finite",
        "behind_camera",
        "out_of_image",
        "safety_filter_stopped",
        "obstacle_blocking",
        "subgoal_timeout",
        "subgoal_blocked",
        "approach_timeout",
        "approach_stalled",
        "device_fault",
        "interrupted",
        "clock_not_monotonic",
    ];

    #[test]
    fn reports_written_before_still_read_and_write_the_same_names() {
        for name in SCHEMA_NAMES {
            let json = format!("\"{name}\"");
            let r: SafeStopReason = serde_json::from_str(&json).unwrap();
            assert_eq!(serde_json::to_string(&r).unwrap(), json);
        }
        assert!(serde_json::from_str::<SafeStopReason>("\"no_such_reason\"").is_err());
    }

    #[test]
    fn every_reason_has_its_own_name() {
        let all: Vec<SafeStopReason> = tonav_control::SafeStopReason::ALL
            .into_iter()
            .map(SafeStopReason::Controller)
            .chain(SafeStopReason::MISSION)
            .collect();
        for r in &all {
            assert_eq!(SafeStopReason::from_name(r.as_str()), Some(*r), "{r}");
        }
        let mut names: Vec<&str> = all.iter().map(|r| r.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all.len());
        assert_eq!(
            SafeStopReason::from_aam(tonav_control::SafeStopReason::SafetyViolation),
            SafeStopReason::ObstacleBlocking
        );
    }
}
