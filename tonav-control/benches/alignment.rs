//! Benchmark of one AAM step with the face-normal alignment (heading and lateral axes)
//! against the paper's two-error step in the same process. Criterion prints the time per
//! call of each; the last line is an interleaved comparison (median of 9 rounds of 200k
//! calls each) with the ratio. The budget is 2 µs per step.
// Benchmark setup on constant, valid inputs: a failure there is a broken benchmark.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use tonav_control::{AamConfig, AamController, NormalAlignment, NormalEstimate, SafetyCheck};
use tonav_core::{CameraIntrinsics, TargetEstimate, Timestamp};

struct Case {
    paper: AamController,
    aligned: AamController,
    normal: NormalEstimate,
    t: u64,
}

fn case() -> Case {
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    let extrinsic = Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot);
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    let paper = AamController::new(AamConfig::default(), k, extrinsic).unwrap();
    let aligned = AamController::with_alignment(
        AamConfig::default(),
        NormalAlignment::default(),
        k,
        extrinsic,
    )
    .unwrap();
    // A face turned 20° from the line of sight: the aligned step stays in `Approach` with
    // all three axes active.
    let normal = NormalEstimate::new(
        Unit::try_new(Vector3::new(0.34, 0.0, -0.94), 1e-9).unwrap(),
        true,
    );
    Case {
        paper,
        aligned,
        normal,
        t: 1_000_000_000,
    }
}

fn estimate(now: Timestamp) -> TargetEstimate {
    TargetEstimate {
        stamp: now,
        position_m: Point3::new(0.05, 0.02, 1.2),
        velocity_m_s: Vector3::zeros(),
        covariance: Matrix6::identity() * 1e-4,
        last_measurement: Some(now),
    }
}

fn paper_step(c: &mut Case) {
    c.t += 4_545_455;
    let now = Timestamp::from_nanos(c.t);
    let est = estimate(now);
    black_box(c.paper.step(now, Some(black_box(&est)), SafetyCheck::Clear));
}

fn aligned_step(c: &mut Case) {
    c.t += 4_545_455;
    let now = Timestamp::from_nanos(c.t);
    let est = estimate(now);
    black_box(c.aligned.step_with_normal(
        now,
        Some(black_box(&est)),
        Some(black_box(&c.normal)),
        SafetyCheck::Clear,
    ));
}

fn main() {
    let mut crit = Criterion::default().configure_from_args();
    let mut c = case();
    crit.bench_function("aam_step_paper", |b| b.iter(|| paper_step(&mut c)));
    let mut c = case();
    crit.bench_function("aam_step_aligned", |b| b.iter(|| aligned_step(&mut c)));
    crit.final_summary();

    let mut c = case();
    // Warm both into Approach.
    for _ in 0..1000 {
        paper_step(&mut c);
        aligned_step(&mut c);
    }
    let (rounds, calls) = (9, 200_000);
    let (mut paper, mut aligned) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
    for _ in 0..rounds {
        let t0 = Instant::now();
        for _ in 0..calls {
            paper_step(&mut c);
        }
        paper.push(t0.elapsed().as_nanos() as f64 / calls as f64);
        let t0 = Instant::now();
        for _ in 0..calls {
            aligned_step(&mut c);
        }
        aligned.push(t0.elapsed().as_nanos() as f64 / calls as f64);
    }
    paper.sort_by(f64::total_cmp);
    aligned.sort_by(f64::total_cmp);
    let (p, a) = (paper[rounds / 2], aligned[rounds / 2]);
    println!(
        "AAM step (median of {rounds} x {calls} calls): paper two-error {p:.1} ns, with face-normal alignment {a:.1} ns, aligned / paper = {:.2}x (budget 2000 ns)",
        a / p
    );
}
