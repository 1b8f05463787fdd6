//! What the end-to-end binary relies on: the scripted plan brings the target into view,
//! and the manipulation-ready pose sees the target at the scenario's stand-off distance.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tonav_core::{BaseTwist, DepthRange, Mask, MaskObservation, NavStep, TimeDelta};
use tonav_hw::{MobileBase, RgbdCamera};
use tonav_sim::{Scenario, Sim};

fn scenario(name: &str) -> Scenario {
    let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&path).unwrap()
}

fn yaw_of(p: &tonav_core::Pose3) -> f64 {
    p.rotation.euler_angles().2
}

/// Executes `Forward` and `Turn` steps open-loop on odometry (a crude stand-in for the
/// sub-goal executor); stops at `Approach`.
fn drive_plan(sim: &Sim, plan: &[NavStep]) {
    let mut base = sim.base();
    let dt = TimeDelta::from_millis(5);
    for step in plan {
        let start = base.read_odometry().unwrap().world_from_base;
        match *step {
            NavStep::Forward { metres } => loop {
                let now = base.read_odometry().unwrap().world_from_base;
                let done = (now.translation.vector - start.translation.vector).norm();
                let left = metres.abs() - done;
                if left < 0.01 {
                    break;
                }
                let v = (0.8 * left).clamp(0.05, 0.5) * metres.signum();
                base.send_twist(&BaseTwist::new(v, 0.0, 0.0)).unwrap();
                sim.advance(dt).unwrap();
            },
            NavStep::Turn { radians } => loop {
                let now = base.read_odometry().unwrap().world_from_base;
                let turned = tonav_core::wrap_angle(yaw_of(&now) - yaw_of(&start));
                let left = radians - turned;
                if left.abs() < 0.01 {
                    break;
                }
                let w = (1.5 * left).clamp(-1.0, 1.0);
                base.send_twist(&BaseTwist::new(0.0, 0.0, w)).unwrap();
                sim.advance(dt).unwrap();
            },
            NavStep::Approach | NavStep::Stop => break,
            _ => panic!("unexpected step {step:?}"),
        }
    }
    base.stop().unwrap();
    sim.advance(TimeDelta::from_millis(500)).unwrap();
}

/// The target's observation in the current frame (ground-truth mask).
fn observe(sim: &Sim) -> Option<MaskObservation> {
    let mut cam = sim.camera().unwrap();
    let target = sim.target_instance().unwrap();
    let frame = cam.capture().unwrap();
    let (w, h) = frame.intrinsics.size();
    let mask: Vec<u8> = cam
        .instance_ids()
        .iter()
        .map(|&i| u8::from(i == target))
        .collect();
    let mut scratch = vec![0.0f32; mask.len()];
    let frame = cam.capture().unwrap();
    MaskObservation::from_mask(
        &Mask::new(w, h, &mask).unwrap(),
        &frame.depth,
        &frame.intrinsics,
        &DepthRange::default(),
        &mut scratch,
    )
    .ok()
}

#[test]
fn the_scripted_plan_brings_the_target_into_view() {
    for name in ["drawer", "lamp", "toilet_lid"] {
        let sc = scenario(name);
        let sim = Sim::new(&sc).unwrap();
        drive_plan(&sim, &sc.nav_plan());
        let obs =
            observe(&sim).unwrap_or_else(|| panic!("{name}: target not in view after the plan"));
        let gt = sim.ground_truth().unwrap();
        println!(
            "{name}: after the plan the base is at ({:.2}, {:.2}), target {} px at {:.2} m, pixel ({:.0}, {:.0})",
            gt.world_from_base.translation.x,
            gt.world_from_base.translation.y,
            obs.mask_pixels,
            obs.depth_m,
            obs.pixel.x,
            obs.pixel.y
        );
        assert!(obs.mask_pixels >= 20, "{name}: {obs:?}");
        assert!(
            obs.depth_m > sc.manipulation.stand_off_m,
            "{name}: already closer than the stand-off"
        );
    }
}

#[test]
fn the_ready_pose_sees_the_target_at_the_stand_off_distance() {
    for name in ["drawer", "lamp", "toilet_lid"] {
        let sc = scenario(name);
        let sim = Sim::new(&sc).unwrap();
        sim.teleport_base(&sc.manipulation.ready_pose).unwrap();
        sim.step().unwrap();
        let obs =
            observe(&sim).unwrap_or_else(|| panic!("{name}: target not in view at the ready pose"));
        println!(
            "{name}: at the ready pose the target is {} px at {:.3} m (stand-off {:.3} m), pixel ({:.0}, {:.0})",
            obs.mask_pixels, obs.depth_m, sc.manipulation.stand_off_m, obs.pixel.x, obs.pixel.y
        );
        assert!(
            (obs.depth_m - sc.manipulation.stand_off_m).abs() < 0.03,
            "{name}: {obs:?}"
        );
    }
}
