//! Each task's success predicate: the scenario's demonstration completes it from the
//! manipulation-ready pose; holding still does not.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tonav_core::TimeDelta;
use tonav_hw::Arm;
use tonav_sim::{CONTROL_RATE_HZ, Scenario, Sim, TaskStatus, replay_demonstration};

fn scenario(name: &str) -> Scenario {
    let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&path).expect("scenario file")
}

fn at_ready_pose(name: &str) -> (Scenario, Sim) {
    let sc = scenario(name);
    let sim = Sim::new(&sc).unwrap();
    sim.teleport_base(&sc.manipulation.ready_pose).unwrap();
    (sc, sim)
}

fn demonstrated(name: &str) -> TaskStatus {
    let (_, sim) = at_ready_pose(name);
    let before = sim.task_status().unwrap();
    assert!(!before.is_success(), "{name} starts solved: {before:?}");
    let status = replay_demonstration(&sim, CONTROL_RATE_HZ, 1.0).unwrap();
    println!("{name}: {before:?} -> {status:?}");
    status
}

fn idle(name: &str) -> TaskStatus {
    let (sc, sim) = at_ready_pose(name);
    let mut arm = sim.arm();
    arm.enable().unwrap();
    let duration = sc.manipulation.waypoints.last().unwrap().t_s + 1.0;
    sim.advance(TimeDelta::from_secs_f64(duration).unwrap())
        .unwrap();
    let status = sim.task_status().unwrap();
    println!("{name} idle: {status:?}");
    status
}

#[test]
fn demonstration_closes_the_drawer() {
    let s = demonstrated("drawer");
    assert!(s.is_success(), "{s:?}");
}

#[test]
fn idle_robot_leaves_the_drawer_open() {
    let s = idle("drawer");
    assert!(!s.is_success(), "{s:?}");
}

#[test]
fn demonstration_turns_the_lamp_on() {
    let s = demonstrated("lamp");
    assert!(s.is_success(), "{s:?}");
}

#[test]
fn idle_robot_leaves_the_lamp_off() {
    let s = idle("lamp");
    assert!(!s.is_success(), "{s:?}");
}

#[test]
fn demonstration_lowers_the_lid() {
    let s = demonstrated("toilet_lid");
    assert!(s.is_success(), "{s:?}");
}

#[test]
fn idle_robot_leaves_the_lid_open() {
    let s = idle("toilet_lid");
    assert!(!s.is_success(), "{s:?}");
}

/// The approach controller stops near, not exactly at, the ready pose: each
/// demonstration still succeeds from a base pose 3 cm short, 2 cm to the side or
/// 0.05 rad turned (one at a time: the controller centres the target, so a lateral
/// offset and a turn the same way do not add up).
#[test]
fn demonstrations_tolerate_an_imprecise_ready_pose() {
    for name in ["drawer", "lamp", "toilet_lid"] {
        let sc = scenario(name);
        let r = sc.manipulation.ready_pose;
        for (dx, dy, dyaw) in [(-0.03, 0.0, 0.0), (0.0, 0.02, 0.0), (0.0, 0.0, -0.05)] {
            let (c, s) = (r.yaw_rad.cos(), r.yaw_rad.sin());
            let pose = tonav_sim::PlanarPose {
                x_m: r.x_m + c * dx - s * dy,
                y_m: r.y_m + s * dx + c * dy,
                yaw_rad: r.yaw_rad + dyaw,
            };
            let sim = Sim::new(&sc).unwrap();
            sim.teleport_base(&pose).unwrap();
            let status = replay_demonstration(&sim, CONTROL_RATE_HZ, 1.0).unwrap();
            println!("{name} from ({dx:+.2} m, {dy:+.2} m, {dyaw:+.2} rad) off: {status:?}");
            assert!(status.is_success(), "{name}: {status:?}");
        }
    }
}
