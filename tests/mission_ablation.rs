//! The ablation conditions separate the variants they are meant to separate
//! (`tonav sim --ablate`, [`tonav::mission::ablation`]).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may panic

mod common;

use common::scenario;
use tonav::mission::ablation::{AblationCondition, AblationVariant, run_cell};
use tonav::mission::{MissionConfig, MissionReport};

fn run(
    file: &str,
    condition: AblationCondition,
    variant: AblationVariant,
    seed: u64,
) -> MissionReport {
    let r = run_cell(
        &scenario(file),
        &MissionConfig::default(),
        condition,
        variant,
        seed,
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap()
    .report;
    // Printed on failure.
    println!("{}", tonav::mission::format_table(&r));
    r
}

/// Late observations fused as if they were fresh disagree with the odometry-propagated
/// prediction while the base turns toward the target: the gate rejects them, the track
/// restarts from stale points, and the approach does not settle. With the capture-time
/// transform (`Exact`) the same observations are consistent.
#[test]
fn uncompensated_delay_fails_the_latency_condition_where_exact_reaches_ready() {
    let exact = run(
        "lamp.toml",
        AblationCondition::Latency,
        AblationVariant::Full,
        1,
    );
    let unc = run(
        "lamp.toml",
        AblationCondition::Latency,
        AblationVariant::DelayUncompensated,
        1,
    );
    assert!(exact.navigation_success, "Exact did not reach Ready");
    assert!(exact.success, "Exact did not do the task");
    assert!(
        unc.perception.gated >= 2 * exact.perception.gated + 5,
        "gated: uncompensated {} vs Exact {}",
        unc.perception.gated,
        exact.perception.gated
    );
    assert!(!unc.navigation_success, "uncompensated reached Ready");
}

#[test]
fn the_conditions_leave_the_scenario_files_alone_and_nominal_changes_nothing() {
    use tonav::sim::perturb::Perturbation;
    assert!(AblationCondition::Nominal.perturbation().is_none());
    let mut c = MissionConfig::default();
    AblationCondition::Nominal.configure(&mut c);
    assert_eq!(c, MissionConfig::default());
    for cond in AblationCondition::ALL {
        assert_eq!(AblationCondition::from_name(cond.name()), Some(cond));
        assert_eq!(cond.variants()[0], AblationVariant::Full);
        let p: Perturbation = cond.perturbation();
        let mut s = scenario("drawer.toml");
        p.apply(&mut s).unwrap();
    }
}
