//! Shared by the root package's integration tests.
#![allow(clippy::unwrap_used, dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};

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
