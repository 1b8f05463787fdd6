//! Scenario files are outside input: any text parses into a scenario or an error naming
//! the field, and a scenario that validates builds a world that steps, never panics. (A
//! proptest stand-in for a fuzz target: bounded cases in CI, more by hand with
//! `PROPTEST_CASES=2000`.)
// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use tonav_core::TimeDelta;
use tonav_sim::{Scenario, Sim};

fn shipped(name: &str) -> String {
    std::fs::read_to_string(format!(
        "{}/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// Characters that turn numbers into other numbers, keys into other keys and tables
/// into broken ones.
const ALPHABET: &[char] = &[
    '0', '1', '9', '-', '.', 'e', '_', '=', '[', ']', '{', '}', '"', ',', '\n', ' ', 'x',
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// A shipped scenario with a few characters replaced, removed or inserted.
    #[test]
    fn an_edited_scenario_is_refused_or_runs(
        file in prop::sample::select(vec!["drawer", "lamp", "toilet_lid"]),
        edits in proptest::collection::vec(
            (any::<usize>(), prop::sample::select(ALPHABET.to_vec()), 0u8..3),
            1..6,
        ),
    ) {
        let text = tonav_testkit::edit_text(&shipped(file), &edits);
        if let Ok(scenario) = Scenario::from_toml_str(&text)
            && let Ok(sim) = Sim::new(&scenario)
        {
            let _ = sim.advance(TimeDelta::from_millis(20));
        }
    }

    /// Text of any kind.
    #[test]
    fn any_text_is_parsed_or_refused(text in "\\PC{0,300}") {
        let _ = Scenario::from_toml_str(&text);
    }
}
