//! Shared by the root package's integration tests.
#![allow(clippy::unwrap_used, dead_code, unreachable_pub)]

use std::path::Path;

use tonav::hw::sim::Scenario;

/// The shipped scenario `file` of `tonav-hw/scenarios/` (e.g. `"drawer.toml"`).
pub fn scenario(file: &str) -> Scenario {
    Scenario::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tonav-hw/scenarios")
            .join(file),
    )
    .unwrap()
}
