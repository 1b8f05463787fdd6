//! Determinism: the same scenario and seed give a bit-identical run; another seed does not.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tonav_core::{BaseTwist, JointVector, MitCommand, TimeDelta};
use tonav_hw::{Arm, MobileBase, RgbdCamera, Segmenter};
use tonav_sim::{JointTrajectory, Scenario, Sim};

/// Drives the base, replays part of the demonstration, captures and segments frames;
/// returns every number the devices reported, as bits.
fn run(seed: u64) -> Vec<u64> {
    let path = format!("{}/scenarios/drawer.toml", env!("CARGO_MANIFEST_DIR"));
    let sc = Scenario::from_file(&path).unwrap();
    let sim = Sim::with_seed(&sc, seed).unwrap();
    let (mut arm, mut base) = (sim.arm(), sim.base());
    let mut cam = sim.camera().unwrap();
    let mut seg = sim.segmenter().unwrap();
    let traj = JointTrajectory::from_manipulation(&sc.manipulation).unwrap();
    arm.enable().unwrap();
    let mut out = Vec::new();
    for k in 0..330 {
        let t = k as f64 / 220.0;
        let s = traj.sample(t);
        arm.send_impedance(
            &s.q_rad,
            &s.qd_rad_s,
            &JointVector::zeros(),
            MitCommand::PAPER_KP,
            MitCommand::PAPER_KD,
        )
        .unwrap();
        base.send_twist(&BaseTwist::new(0.3, 0.0, 0.2)).unwrap();
        let st = arm.read_state().unwrap();
        out.extend(
            st.position_rad
                .iter()
                .chain(st.velocity_rad_s.iter())
                .chain(st.effort_nm.iter())
                .map(|x| x.to_bits()),
        );
        let odo = base.read_odometry().unwrap();
        out.extend(
            odo.world_from_base
                .to_homogeneous()
                .iter()
                .map(|x| x.to_bits()),
        );
        if k % 7 == 0 {
            let frame = cam.capture().unwrap();
            out.push(frame.stamp.as_nanos());
            out.extend(frame.color.data().iter().map(|&b| u64::from(b)));
            seg.submit(&frame, &sc.task.query).unwrap();
        }
        while let Some(a) = seg.poll().unwrap() {
            out.push(a.captured_at.as_nanos());
            out.push(a.mask.map_or(0, |m| m.count() as u64));
        }
        sim.advance(TimeDelta::from_nanos(4_545_455)).unwrap();
    }
    let gt = sim.ground_truth().unwrap();
    out.extend(gt.arm_q_rad.iter().map(|x| x.to_bits()));
    out.extend(
        gt.world_from_base
            .to_homogeneous()
            .iter()
            .map(|x| x.to_bits()),
    );
    out
}

#[test]
fn same_seed_gives_a_bit_identical_run() {
    let a = run(42);
    let b = run(42);
    assert_eq!(a.len(), b.len());
    assert!(a == b, "two runs with the same seed differ");
    let c = run(43);
    assert_ne!(a, c, "another seed should change the noise");
}
