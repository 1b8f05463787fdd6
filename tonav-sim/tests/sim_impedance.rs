//! The physical effect of the paper's Fig. 2: under the impedance law, a fast reference
//! is tracked with more lag by position-only control (`kd = 0`) than with the velocity
//! term (`kd = 0.1` and the reference velocity).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tonav_core::{JointVector, MitCommand, TimeDelta};
use tonav_hw::Arm;
use tonav_sim::{PlanarPose, Scenario, Sim};

/// Tracks `q_ref(t) = q0 + A sin(2 pi f t)` on every joint at 220 Hz for 2 s and
/// returns the RMS tracking error, rad, and the response's phase lag, s, over the last
/// 1.5 s (all joints).
fn track(kd: f64) -> (f64, f64) {
    let path = format!("{}/scenarios/drawer.toml", env!("CARGO_MANIFEST_DIR"));
    let mut sc = Scenario::from_file(&path).unwrap();
    // In the middle of the room, nothing within reach.
    sc.robot.start = PlanarPose {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };
    sc.robot.encoders.position_noise_rad = 0.0;
    sc.robot.encoders.velocity_noise_rad_s = 0.0;
    let sim = Sim::new(&sc).unwrap();
    let mut arm = sim.arm();
    arm.enable().unwrap();
    let q0 = JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]);
    let (amp, freq) = (0.25, 1.0);
    let w = core::f64::consts::TAU * freq;
    // Move to the start of the motion first.
    for _ in 0..220 {
        arm.send_impedance(&q0, &JointVector::zeros(), &JointVector::zeros(), 20.0, 0.5)
            .unwrap();
        sim.advance(TimeDelta::from_nanos(4_545_455)).unwrap();
    }
    // 220 Hz on absolute deadlines (each tick on the last 1 ms physics step before it);
    // the reference is evaluated at the actual simulated time of each tick.
    let start = sim.now();
    let mut times = Vec::new();
    let mut refs = Vec::new();
    let mut got = Vec::new();
    for k in 1..=440u64 {
        let t = sim.now().checked_since(start).unwrap().as_secs_f64();
        let q_ref = q0.add_scalar(amp * (w * t).sin());
        let qd_ref = JointVector::repeat(amp * w * (w * t).cos());
        let q = arm.read_state().unwrap().position_rad;
        times.push(t);
        refs.push(q_ref);
        got.push(q);
        arm.send_impedance(
            &q_ref,
            &qd_ref,
            &JointVector::zeros(),
            MitCommand::PAPER_KP,
            kd,
        )
        .unwrap();
        let deadline = TimeDelta::from_nanos((k as f64 * 1e9 / 220.0).round() as i64);
        sim.run_until(start.saturating_add(deadline)).unwrap();
    }
    let skip = 110;
    let n = (got.len() - skip) as f64 * 6.0;
    let rms = ((skip..got.len())
        .map(|k| (refs[k] - got[k]).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    // Fit q - q0 = a sin(wt) + b cos(wt) per joint: the response's phase lag is
    // atan2(-b, a) / w (averaged over the joints).
    let mut lag = 0.0;
    for j in 0..6 {
        let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, q) in got.iter().enumerate().skip(skip) {
            let t = times[k];
            let (sn, cs) = (w * t).sin_cos();
            let y = q[j] - q0[j];
            ss += sn * sn;
            sc += sn * cs;
            cc += cs * cs;
            ys += y * sn;
            yc += y * cs;
        }
        let det = ss * cc - sc * sc;
        let a = (ys * cc - yc * sc) / det;
        let b = (yc * ss - ys * sc) / det;
        lag += (-b).atan2(a) / w / 6.0;
    }
    (rms, lag)
}

#[test]
fn position_only_control_lags_a_fast_reference_more() {
    let (rms0, lag0) = track(0.0);
    let (rms1, lag1) = track(MitCommand::PAPER_KD);
    println!(
        "1 Hz, 0.25 rad sine on all joints, kp = 8: kd = 0 -> RMS error {:.1} mrad, lag {:.1} ms; \
         kd = 0.1 -> RMS error {:.1} mrad, lag {:.1} ms",
        rms0 * 1e3,
        lag0 * 1e3,
        rms1 * 1e3,
        lag1 * 1e3
    );
    assert!(
        rms0 > 1.1 * rms1,
        "kd = 0 should track worse: {rms0} vs {rms1}"
    );
    assert!(
        lag0 >= lag1,
        "kd = 0 should lag at least as much: {lag0} vs {lag1}"
    );
}
