//! Shared by the root package's integration tests.
#![allow(clippy::unwrap_used, dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use tonav::mission::MissionConfig;
use tonav::mission::sim::{SimRun, SimRunOptions, run_scenario};
use tonav::sim::Scenario;

/// The path of the shipped scenario `file` of `tonav-sim/scenarios/`.
pub fn scenario_path(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tonav-sim/scenarios")
        .join(file)
}

/// The shipped scenario `file` of `tonav-sim/scenarios/` (e.g. `"drawer.toml"`).
pub fn scenario(file: &str) -> Scenario {
    Scenario::from_file(scenario_path(file)).unwrap()
}

/// Runs `scenario` with `config` and seed `seed` (with the trace if `record`) and prints
/// the mission's log and table (cargo test shows them for a failing test).
pub fn run_mission(scenario: &Scenario, config: &MissionConfig, seed: u64, record: bool) -> SimRun {
    let options = SimRunOptions {
        seed: Some(seed),
        record_trace: record,
        plan: None,
        ..SimRunOptions::default()
    };
    let mut lines = Vec::new();
    let run = run_scenario(
        scenario,
        config,
        &options,
        &mut |_, l| lines.push(l.to_owned()),
        &AtomicBool::new(false),
    )
    .unwrap();
    for l in &lines {
        println!("{l}");
    }
    println!("{}", tonav::mission::format_table(&run.report));
    run
}
