//! The approach aligned with the object's face normal (`[approach.alignment]`): from a
//! start off the drawer's normal line, the paper's controller ends on the line of sight
//! (turned and beside the manipulation-ready pose), the aligned one on the normal.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may panic

mod common;

use common::scenario;
use tonav::control::NormalAlignment;
use tonav::mission::{MissionConfig, MissionReport};
use tonav::sim::Scenario;

/// The drawer scenario with the robot starting 0.45 m left of the drawer's normal line:
/// after the scripted plan the target is about 12° to the right of the heading.
fn drawer_off_the_normal() -> Scenario {
    let mut s = scenario("drawer.toml");
    s.robot.start.y_m += 0.45;
    s
}

fn run(scenario: &Scenario, config: &MissionConfig) -> MissionReport {
    common::run_mission(scenario, config, 3, false).report
}

fn aligned() -> MissionConfig {
    let mut config = MissionConfig::default();
    config.approach.alignment = Some(NormalAlignment::default());
    config
}

#[test]
fn off_the_normal_the_aligned_approach_ends_on_it_and_the_papers_on_the_line_of_sight() {
    let s = drawer_off_the_normal();
    let paper = run(&s, &MissionConfig::default());
    assert!(paper.navigation_success);
    let e = paper.final_pose_error.unwrap();
    assert!(e.yaw_error_rad.abs() > 6f64.to_radians(), "{e:?}");
    assert!(e.lateral_error_m.abs() > 0.05, "{e:?}");
    assert_eq!(paper.perception.normals_fused, 0);

    let r = run(&s, &aligned());
    assert!(r.navigation_success);
    let e = r.final_pose_error.unwrap();
    assert!(e.yaw_error_rad.abs() < 2f64.to_radians(), "{e:?}");
    assert!(e.lateral_error_m.abs() < 0.03, "{e:?}");
    assert!(e.stand_off_error_m.abs() < 0.02, "{e:?}");
    assert!(r.perception.normals_fused > 10, "{:?}", r.perception);
    assert_eq!(r.base_collisions, Some(0));
    assert_eq!(r.manipulation_success, Some(true));
}

#[test]
fn on_the_normal_the_aligned_approach_still_succeeds() {
    let r = run(&scenario("drawer.toml"), &aligned());
    assert!(r.success, "{r:?}");
    let e = r.final_pose_error.unwrap();
    assert!(e.yaw_error_rad.abs() < 2f64.to_radians(), "{e:?}");
    assert!(e.lateral_error_m.abs() < 0.03, "{e:?}");
}

#[test]
fn the_alignment_section_reads_with_defaults_and_names_bad_fields() {
    let none = MissionConfig::from_toml_str("[approach]\ntimeout_s = 30.0\n").unwrap();
    assert_eq!(none.approach.alignment, None);
    let c = MissionConfig::from_toml_str(
        "[approach.alignment]\nlateral_motion = \"unavailable\"\nheading_gain_1_s = 1.5\n",
    )
    .unwrap();
    let a = c.approach.alignment.unwrap();
    assert_eq!(a.heading_gain_1_s, 1.5);
    assert_eq!(a.lateral_motion, tonav::control::LateralMotion::Unavailable);
    assert_eq!(
        a.lateral_gain_1_s,
        NormalAlignment::default().lateral_gain_1_s
    );
    // Round trip through the TOML form.
    let back = MissionConfig::from_toml_str(&c.to_toml_string().unwrap()).unwrap();
    assert_eq!(back, c);
    let err = MissionConfig::from_toml_str("[approach.alignment]\nheading_gain = 1.5\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("heading_gain"), "{err}");
    // Checked against the approach's own fields when the file is read, not mid-mission.
    let err = MissionConfig::from_toml_str("[approach.alignment]\nview_limit_eu = 0.5\n")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("approach.alignment") && err.contains("view_limit_eu"),
        "{err}"
    );
}
