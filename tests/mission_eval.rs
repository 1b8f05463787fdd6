//! `tonav eval`'s library side: runs start where the draw puts them, are reproducible by
//! seed, honour Ctrl-C, and the report reads back from its JSON. (A trained checkpoint
//! driven through `tonav eval` end to end is tested in the Python suite,
//! `test_tonav_runs_checkpoints.py`, which trains one.)

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may panic

mod common;

use std::sync::atomic::{AtomicBool, Ordering};

use common::scenario;
use tonav::mission::evaluation::{
    EVAL_SCHEMA, EvalOptions, EvalReport, EvalStart, evaluate, format_eval_table,
};
use tonav::mission::sim::run_scenario;
use tonav::mission::{ManipulationSourceKind, MissionConfig, MissionError, Stage};

fn eval(file: &str, options: &EvalOptions, interrupt: &AtomicBool) -> EvalReport {
    let config = MissionConfig::default();
    let nominal = scenario(file);
    let mut lines = Vec::new();
    let report = evaluate(
        &nominal,
        options,
        &mut |s, o| run_scenario(s, &config, o, &mut |_, _| {}, interrupt),
        &mut |l| lines.push(l.to_owned()),
        interrupt,
    )
    .unwrap();
    assert_eq!(lines.len(), report.rows.len(), "{lines:?}");
    report
}

#[test]
fn runs_start_at_the_drawn_pose_and_repeat_by_seed() {
    let never = AtomicBool::new(false);
    let options = EvalOptions {
        first_seed: 40,
        seeds: 3,
        start: EvalStart::ReadyPose,
    };
    let report = eval("lamp.toml", &options, &never);
    assert_eq!(report.schema, EVAL_SCHEMA);
    assert_eq!(report.task, "lamp");
    assert_eq!(report.source, Some(ManipulationSourceKind::Demonstrator));
    assert_eq!(
        report.rows.iter().map(|r| r.seed).collect::<Vec<_>>(),
        [40, 41, 42]
    );
    for row in &report.rows {
        // No navigation ran: the base stays where the draw put it, so its final error
        // against the drawn world's ready pose is the drawn offset itself.
        let e = row.final_pose_error.expect("the simulator knows the pose");
        assert!(row.navigation_success && row.manipulation_done, "{row:?}");
        assert!(
            (e.lateral_error_m - row.draw.lateral_m).abs() < 2e-3,
            "{e:?} vs {:?}",
            row.draw
        );
        assert!((e.yaw_error_rad - row.draw.yaw_rad).abs() < 2e-3, "{e:?}");
        assert!(row.chunks_submitted > 0, "{row:?}");
    }
    // The draws differ between seeds.
    assert_ne!(report.rows[0].draw, report.rows[1].draw);
    // The same seeds give the same runs.
    assert_eq!(eval("lamp.toml", &options, &never).rows, report.rows);
    // The report reads back from its JSON, and the table has a line per run.
    let text = serde_json::to_string(&report).unwrap();
    assert_eq!(serde_json::from_str::<EvalReport>(&text).unwrap(), report);
    assert_eq!(format_eval_table(&report).lines().count(), 2 + 3 + 1);
}

#[test]
fn a_full_navigation_run_approaches_first() {
    let never = AtomicBool::new(false);
    let options = EvalOptions {
        first_seed: 3,
        seeds: 1,
        start: EvalStart::Navigation,
    };
    let config = MissionConfig::default();
    let nominal = scenario("lamp.toml");
    let mut stages = Vec::new();
    let report = evaluate(
        &nominal,
        &options,
        &mut |s, o| {
            assert_eq!(o.manipulate_from, None);
            let run = run_scenario(s, &config, o, &mut |_, _| {}, &never)?;
            stages = run.report.stages.iter().map(|s| s.stage).collect();
            Ok(run)
        },
        &mut |_| {},
        &never,
    )
    .unwrap();
    assert!(stages.contains(&Stage::Approach), "{stages:?}");
    assert_eq!(report.start, EvalStart::Navigation);
    assert!(report.rows[0].navigation_success, "{:?}", report.rows[0]);
}

#[test]
fn ctrl_c_ends_the_evaluation_with_the_finished_runs() {
    let interrupt = AtomicBool::new(false);
    let config = MissionConfig::default();
    let nominal = scenario("lamp.toml");
    let mut runs = 0;
    let report = evaluate(
        &nominal,
        &EvalOptions {
            seeds: 5,
            ..EvalOptions::default()
        },
        &mut |s, o| {
            runs += 1;
            let run = run_scenario(s, &config, o, &mut |_, _| {}, &interrupt);
            if runs == 2 {
                interrupt.store(true, Ordering::Relaxed);
            }
            run
        },
        &mut |_| {},
        &interrupt,
    )
    .unwrap();
    assert!(report.interrupted);
    assert_eq!((runs, report.rows.len(), report.summary.runs), (2, 1, 1));
}

#[test]
fn zero_seeds_and_run_errors_are_errors() {
    let never = AtomicBool::new(false);
    let nominal = scenario("lamp.toml");
    let zero = evaluate(
        &nominal,
        &EvalOptions {
            seeds: 0,
            ..EvalOptions::default()
        },
        &mut |_, _| unreachable!(),
        &mut |_| {},
        &never,
    );
    assert!(matches!(zero, Err(MissionError::Config { .. })), "{zero:?}");
    let failing = evaluate(
        &nominal,
        &EvalOptions::default(),
        &mut |_, _| Err(MissionError::Refused("no arm".into())),
        &mut |_| {},
        &never,
    );
    assert!(
        matches!(failing, Err(MissionError::Refused(_))),
        "{failing:?}"
    );
}

#[test]
fn every_source_gets_the_time_the_expert_takes_on_the_draw() {
    use tonav::sim::expert::{ExpertPlanner, RandomizationRanges, randomize};
    let never = AtomicBool::new(false);
    let options = EvalOptions {
        first_seed: 2,
        seeds: 1,
        start: EvalStart::ReadyPose,
    };
    let nominal = scenario("toilet_lid.toml");
    let report = eval("toilet_lid.toml", &options, &never);
    let row = &report.rows[0];
    let (drawn, params) = randomize(&nominal, 2, &RandomizationRanges::for_task(&nominal)).unwrap();
    let expert = ExpertPlanner::new(&nominal)
        .unwrap()
        .trajectory_at_start(&drawn, &params.base_pose.to_pose3())
        .unwrap();
    let time = row.manipulation_time_s.expect("the expert plans this draw");
    assert!(
        (time - expert.duration_s()).abs() < 1e-9,
        "{time} vs {}",
        expert.duration_s()
    );
    // The lid's moved draws need the expert slowed below the velocity limits: longer
    // than the scenario's own demonstration.
    let own = tonav::mission::sim::demonstration_duration_s(&nominal).unwrap();
    assert!(time > own, "{time} vs {own}");
    assert!(row.duration_s >= time, "{row:?}");
}
