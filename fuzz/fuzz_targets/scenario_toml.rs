//! Fuzzes the simulator's scenario files: any text parses or is refused with an error;
//! a scenario that parses builds a world (or is refused) and steps it, never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav_core::TimeDelta;
use tonav_sim::{Scenario, Sim};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scenario) = Scenario::from_toml_str(text)
        && let Ok(sim) = Sim::new(&scenario)
    {
        let _ = sim.advance(TimeDelta::from_millis(5));
    }
});
