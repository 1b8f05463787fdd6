//! Fuzzes the PP-CoT answer parsers (a vision-language model's free text: think blocks,
//! fences, prose around the JSON): nothing may panic, and a parsed plan respects the
//! limits it was parsed under.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav_plan::{NavPlan, Perception, PlanLimits};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(perception) = Perception::parse_answer(&text, 8) else {
        return;
    };
    let limits = PlanLimits::default();
    if let Ok(plan) = NavPlan::parse_answer(&text, &perception, &limits) {
        assert!(plan.steps().len() <= limits.max_steps);
    }
});
