//! Closed-loop evaluation of a manipulation source over seeds (`tonav eval`, feature
//! `sim`).
//!
//! Each seed draws one variation of the task with [`randomize`] (the object's pose and
//! parameters within [`RandomizationRanges::for_task`], the base's pose around the moved
//! manipulation-ready pose from the measured approach-end distribution): the same
//! distribution the randomised demonstrations of `tonav teleop --randomize` start from.
//! The run then starts with the manipulation from that base pose
//! ([`EvalStart::ReadyPose`]) or drives the whole mission there
//! ([`EvalStart::Navigation`]). Success is the simulator's task test only.
//!
//! Evaluation seeds start at [`EVAL_FIRST_SEED`] by default, away from the recording
//! seeds (a dataset's episodes are seeded `0, 1, 2, …`), so that a policy is not scored
//! on the very starts it was trained on.
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use tonav::mission::MissionConfig;
//! use tonav::mission::evaluation::{EvalOptions, evaluate, format_eval_table};
//! use tonav::mission::sim::run_scenario;
//! use tonav::sim::Scenario;
//!
//! let scenario = Scenario::from_file("tonav-sim/scenarios/drawer.toml")?;
//! let config = MissionConfig::default();
//! let never = AtomicBool::new(false);
//! let options = EvalOptions { seeds: 5, ..EvalOptions::default() };
//! // The scenario's fixed demonstration, replayed blind from each drawn start.
//! let report = evaluate(
//!     &scenario,
//!     &options,
//!     &mut |s, o| run_scenario(s, &config, o, &mut |_, _| {}, &never),
//!     &mut |line| println!("{line}"),
//!     &never,
//! )?;
//! println!("{}", format_eval_table(&report));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};
use tonav_sim::Scenario;
use tonav_sim::expert::{EpisodeParams, ExpertPlanner, RandomizationRanges, randomize};

use super::sim::{SimRun, SimRunOptions};
use super::{ChunkRejectionRecord, ManipulationSourceKind, MissionError, PoseError};

/// The `schema` of an [`EvalReport`]'s JSON.
pub const EVAL_SCHEMA: &str = "tonav-eval/1";

/// The default first evaluation seed (recordings use seeds from 0; `tonav eval
/// --first-seed` defaults to the same value).
pub const EVAL_FIRST_SEED: u64 = 1_000_000;

/// Where each evaluation run starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalStart {
    /// The base at the drawn pose around the manipulation-ready pose; the manipulation
    /// at once.
    #[default]
    ReadyPose,
    /// The whole mission (sub-goals, approach, manipulation) in the drawn world.
    Navigation,
}

/// What to evaluate over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EvalOptions {
    /// The first seed. Default [`EVAL_FIRST_SEED`].
    pub first_seed: u64,
    /// How many seeds (runs). Default 20, as in the paper's tables.
    pub seeds: u64,
    /// Where each run starts. Default [`EvalStart::ReadyPose`].
    pub start: EvalStart,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            first_seed: EVAL_FIRST_SEED,
            seeds: 20,
            start: EvalStart::ReadyPose,
        }
    }
}

/// What was drawn for one run (SI units; offsets in the frames
/// [`randomize`] documents).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalDraw {
    /// Base offset along the ready heading (positive closer), m.
    pub stand_off_m: f64,
    /// Base offset across the ready heading (positive left), m.
    pub lateral_m: f64,
    /// Base heading offset, rad.
    pub yaw_rad: f64,
    /// Object offset along its `x`, m.
    pub object_x_m: f64,
    /// Object offset along its `y`, m.
    pub object_y_m: f64,
    /// Object heading offset, rad.
    pub object_yaw_rad: f64,
}

impl From<&EpisodeParams> for EvalDraw {
    fn from(p: &EpisodeParams) -> Self {
        Self {
            stand_off_m: p.stand_off_m,
            lateral_m: p.lateral_m,
            yaw_rad: p.yaw_rad,
            object_x_m: p.object_x_m,
            object_y_m: p.object_y_m,
            object_yaw_rad: p.object_yaw_rad,
        }
    }
}

/// One run's row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// The run's seed (the draw's and the simulator's).
    pub seed: u64,
    /// The mission succeeded (navigation, where run, and the simulator's task test).
    pub success: bool,
    /// The navigation reached `Ready` (always `true` from [`EvalStart::ReadyPose`]).
    pub navigation_success: bool,
    /// The manipulation ran to its end (not stopped, not skipped).
    pub manipulation_done: bool,
    /// Times contact was made.
    pub contacts: u32,
    /// Times contact was lost before the task succeeded.
    pub contact_losses: u32,
    /// RMS jerk of the measured joints at 30 Hz, rad/s³ (0 if not manipulated).
    pub rms_jerk_rad_s3: f64,
    /// RMS tracking error `q_ref - q`, rad (0 if not manipulated).
    pub tracking_rms_rad: f64,
    /// Chunks submitted to the executor.
    pub chunks_submitted: u32,
    /// Chunks the executor rejected.
    pub chunks_rejected: u32,
    /// The first chunk the executor rejected, with its reason and detail (absent from
    /// evaluations written before it was added).
    #[serde(default)]
    pub first_rejection: Option<ChunkRejectionRecord>,
    /// Samples of accepted chunks clamped to a joint's range (absent from evaluations
    /// written before it was added: 0).
    #[serde(default)]
    pub chunk_samples_clamped: u64,
    /// The base's final pose against the drawn world's manipulation-ready pose.
    pub final_pose_error: Option<PoseError>,
    /// The run's simulated duration, s.
    pub duration_s: f64,
    /// The manipulation time the source was given before its settle time, s: the
    /// expert's on this draw (absent from evaluations written before it was added, and
    /// where the expert could not plan the draw: the source's own).
    #[serde(default)]
    pub manipulation_time_s: Option<f64>,
    /// What was drawn.
    pub draw: EvalDraw,
}

/// The aggregate over the rows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Runs.
    pub runs: u64,
    /// Successful runs.
    pub successes: u64,
    /// `successes / runs` (0 without runs).
    pub success_rate: f64,
    /// Contact losses, all runs together.
    pub contact_losses: u64,
    /// Mean of the runs' measured-joint RMS jerk over the manipulated runs, rad/s³.
    pub mean_rms_jerk_rad_s3: f64,
    /// Mean of the runs' RMS tracking error over the manipulated runs, rad.
    pub mean_tracking_rms_rad: f64,
    /// Chunks submitted, all runs together.
    pub chunks_submitted: u64,
    /// Chunks rejected, all runs together.
    pub chunks_rejected: u64,
    /// Chunk samples clamped to a joint's range, all runs together (absent from
    /// evaluations written before it was added: 0).
    #[serde(default)]
    pub chunk_samples_clamped: u64,
}

impl EvalSummary {
    /// The aggregate of `rows`.
    #[must_use]
    pub fn of(rows: &[EvalRow]) -> Self {
        let runs = rows.len() as u64;
        let successes = rows.iter().filter(|r| r.success).count() as u64;
        let manipulated: Vec<&EvalRow> = rows.iter().filter(|r| r.manipulation_done).collect();
        let mean = |f: fn(&EvalRow) -> f64| {
            if manipulated.is_empty() {
                0.0
            } else {
                manipulated.iter().map(|r| f(r)).sum::<f64>() / manipulated.len() as f64
            }
        };
        Self {
            runs,
            successes,
            success_rate: if runs == 0 {
                0.0
            } else {
                successes as f64 / runs as f64
            },
            contact_losses: rows.iter().map(|r| u64::from(r.contact_losses)).sum(),
            mean_rms_jerk_rad_s3: mean(|r| r.rms_jerk_rad_s3),
            mean_tracking_rms_rad: mean(|r| r.tracking_rms_rad),
            chunks_submitted: rows.iter().map(|r| u64::from(r.chunks_submitted)).sum(),
            chunks_rejected: rows.iter().map(|r| u64::from(r.chunks_rejected)).sum(),
            chunk_samples_clamped: rows.iter().map(|r| r.chunk_samples_clamped).sum(),
        }
    }
}

/// One task's evaluation (`tonav eval --json` writes a list of these).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// [`EVAL_SCHEMA`].
    pub schema: String,
    /// The task's short name.
    pub task: String,
    /// What produced the chunks, as the last run reported it (a policy's forward
    /// figures are that run's).
    pub source: Option<ManipulationSourceKind>,
    /// Where the runs started.
    pub start: EvalStart,
    /// The first seed.
    pub first_seed: u64,
    /// `true` if Ctrl-C ended the evaluation early (the interrupted run is not a row).
    pub interrupted: bool,
    /// One row per finished run, in seed order.
    pub rows: Vec<EvalRow>,
    /// The aggregate over `rows`.
    pub summary: EvalSummary,
}

/// Evaluates over `options.seeds` draws of `nominal`: for each seed, `run` runs the
/// drawn scenario with the [`SimRunOptions`] given (the seed, and for
/// [`EvalStart::ReadyPose`] the base pose to start the manipulation from), e.g. by
/// [`super::sim::run_scenario_with`] with a policy as the chunk source. `progress` gets
/// one line per run. Stops before the next run once `interrupt` is set (a run it cut
/// short is left out and the report is marked `interrupted`).
///
/// # Errors
/// [`MissionError::Config`] for zero seeds or ranges the scenario rejects; whatever
/// `run` returns.
pub fn evaluate(
    nominal: &Scenario,
    options: &EvalOptions,
    run: &mut dyn FnMut(&Scenario, &SimRunOptions) -> Result<SimRun, MissionError>,
    progress: &mut dyn FnMut(&str),
    interrupt: &AtomicBool,
) -> Result<EvalReport, MissionError> {
    if options.seeds == 0 {
        return Err(MissionError::config("seeds", "at least one seed"));
    }
    let ranges = RandomizationRanges::for_task(nominal);
    let planner = ExpertPlanner::new(nominal)
        .map_err(|e| MissionError::config("manipulation.waypoints", e.to_string()))?;
    let mut rows = Vec::new();
    let mut source = None;
    let mut interrupted = false;
    let task = super::sim::task_name(nominal.task.kind).to_owned();
    for i in 0..options.seeds {
        if interrupt.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let seed = options.first_seed.saturating_add(i);
        let (scenario, params) = randomize(nominal, seed, &ranges)
            .map_err(|e| MissionError::config("randomization", e.to_string()))?;
        // Every source gets the time the randomised expert takes on this draw (the
        // demonstrations' pace); a draw it cannot plan keeps the source's own.
        let manipulation_time_s = planner
            .trajectory_at_start(&scenario, &params.base_pose.to_pose3())
            .ok()
            .map(|t| t.duration_s());
        let sim_options = SimRunOptions {
            seed: Some(seed),
            manipulate_from: (options.start == EvalStart::ReadyPose).then_some(params.base_pose),
            manipulation_time_s,
            ..SimRunOptions::default()
        };
        let done = run(&scenario, &sim_options)?;
        if interrupt.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let report = done.report;
        let m = report.manipulation.clone().unwrap_or_default();
        let row = EvalRow {
            seed,
            success: report.success,
            navigation_success: report.navigation_success,
            manipulation_done: report.manipulation.is_some(),
            contacts: m.contacts,
            contact_losses: m.contact_losses,
            rms_jerk_rad_s3: m.rms_jerk_rad_s3,
            tracking_rms_rad: m.tracking_rms_rad,
            chunks_submitted: m.chunks_submitted,
            chunks_rejected: m.chunks_rejected,
            chunk_samples_clamped: m.chunk_samples_clamped,
            first_rejection: m.first_rejection.clone(),
            final_pose_error: report.final_pose_error,
            duration_s: report.duration_s,
            manipulation_time_s,
            draw: EvalDraw::from(&params),
        };
        progress(&format!(
            "{task}: seed {seed}: {}, {} contact losses, jerk {:.2} rad/s^3, tracking {:.4} rad, \
             {}/{} chunks rejected, base {:+.1}/{:+.1} mm {:+.2} deg",
            if row.success { "success" } else { "FAILED" },
            row.contact_losses,
            row.rms_jerk_rad_s3,
            row.tracking_rms_rad,
            row.chunks_rejected,
            row.chunks_submitted,
            row.draw.stand_off_m * 1e3,
            row.draw.lateral_m * 1e3,
            row.draw.yaw_rad.to_degrees(),
        ));
        if let Some(first) = &row.first_rejection {
            progress(&format!(
                "{task}: seed {seed}: first rejection at {:.2} s ({}): {}",
                first.t_s, first.reason, first.detail
            ));
        }
        source = Some(report.manipulation_source);
        rows.push(row);
    }
    Ok(EvalReport {
        schema: EVAL_SCHEMA.to_owned(),
        task,
        source,
        start: options.start,
        first_seed: options.first_seed,
        interrupted,
        summary: EvalSummary::of(&rows),
        rows,
    })
}

/// The report as a text table: one line per run, then the aggregate.
#[must_use]
pub fn format_eval_table(r: &EvalReport) -> String {
    let mut s = String::new();
    let source = match &r.source {
        Some(ManipulationSourceKind::Policy {
            checkpoint,
            velocity_source,
            ..
        }) => format!("policy {checkpoint} (velocities: {velocity_source:?})"),
        Some(ManipulationSourceKind::Demonstrator) => {
            "the scenario's demonstration, replayed blind".to_owned()
        }
        None => "none ran".to_owned(),
    };
    let _ = writeln!(
        s,
        "{}: {source}, start {:?}, {} seeds from {}{}",
        r.task,
        r.start,
        r.summary.runs,
        r.first_seed,
        if r.interrupted { " (interrupted)" } else { "" }
    );
    let _ = writeln!(
        s,
        "  {:>9} {:>7} {:>7} {:>11} {:>10} {:>9} {:>10} {:>10}",
        "seed",
        "success",
        "losses",
        "jerk rad/s3",
        "track rad",
        "rejected",
        "lateral mm",
        "yaw deg"
    );
    for row in &r.rows {
        let _ = writeln!(
            s,
            "  {:>9} {:>7} {:>7} {:>11.2} {:>10.4} {:>9} {:>10.1} {:>10.2}",
            row.seed,
            if row.success { "yes" } else { "no" },
            row.contact_losses,
            row.rms_jerk_rad_s3,
            row.tracking_rms_rad,
            format!("{}/{}", row.chunks_rejected, row.chunks_submitted),
            row.draw.lateral_m * 1e3,
            row.draw.yaw_rad.to_degrees(),
        );
    }
    let a = &r.summary;
    let _ = write!(
        s,
        "  success {}/{} ({:.0} %), contact losses {}, mean jerk {:.2} rad/s^3, mean tracking \
         {:.4} rad, chunks rejected {}/{}",
        a.successes,
        a.runs,
        a.success_rate * 100.0,
        a.contact_losses,
        a.mean_rms_jerk_rad_s3,
        a.mean_tracking_rms_rad,
        a.chunks_rejected,
        a.chunks_submitted
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(success: bool, manipulated: bool, jerk: f64) -> EvalRow {
        EvalRow {
            seed: 0,
            success,
            navigation_success: true,
            manipulation_done: manipulated,
            contacts: 1,
            contact_losses: u32::from(!success),
            rms_jerk_rad_s3: jerk,
            tracking_rms_rad: jerk / 100.0,
            chunks_submitted: 10,
            chunks_rejected: u32::from(!success),
            first_rejection: None,
            chunk_samples_clamped: 0,
            final_pose_error: None,
            duration_s: 1.0,
            manipulation_time_s: None,
            draw: EvalDraw {
                stand_off_m: 0.0,
                lateral_m: 0.0,
                yaw_rad: 0.0,
                object_x_m: 0.0,
                object_y_m: 0.0,
                object_yaw_rad: 0.0,
            },
        }
    }

    #[test]
    fn the_summary_averages_only_manipulated_runs() {
        let s = EvalSummary::of(&[
            row(true, true, 2.0),
            row(false, true, 4.0),
            row(false, false, 99.0),
        ]);
        assert_eq!((s.runs, s.successes), (3, 1));
        assert!((s.success_rate - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.contact_losses, 2);
        assert!((s.mean_rms_jerk_rad_s3 - 3.0).abs() < 1e-12);
        assert_eq!((s.chunks_submitted, s.chunks_rejected), (30, 2));
        let empty = EvalSummary::of(&[]);
        assert_eq!(
            (empty.runs, empty.success_rate, empty.mean_rms_jerk_rad_s3),
            (0, 0.0, 0.0)
        );
    }
}
