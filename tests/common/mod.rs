//! Shared by the root package's integration tests.
#![allow(clippy::unwrap_used, dead_code, unreachable_pub)]

use std::path::Path;

use tonav::sim::Scenario;

/// The shipped scenario `file` of `tonav-sim/scenarios/` (e.g. `"drawer.toml"`).
pub fn scenario(file: &str) -> Scenario {
    Scenario::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tonav-sim/scenarios")
            .join(file),
    )
    .unwrap()
}
