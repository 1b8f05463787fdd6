//! Benchmarks of the control-rate paths: the impedance step for 7 joints (against a
//! hand-written naive version in the same process), the velocity-reference update, the
//! AAM controller step, the sub-goal update and the safety-filter solve with 0, 4 and 16
//! obstacles. Criterion prints the time per call; the impedance ratio is printed at the
//! end from an interleaved in-process measurement.
// Benchmark setup on constant, valid inputs: a failure there is a broken benchmark.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3};
use tonav_control::{
    AamConfig, AamController, Footprint, ImpedanceController, ImpedanceGains, ImpedanceReference,
    MitRanges, Obstacle, SafetyCheck, SafetyFilter, SafetyFilterConfig, SubgoalConfig,
    SubgoalExecutor, VelocityReference, VelocityReferenceConfig,
};
use tonav_core::{
    BaseTwist, CameraIntrinsics, JointLimits, JointState, JointVector, NavStep, TargetEstimate,
    TimeDelta, Timestamp,
};

const N: usize = 7;

fn limits7() -> JointLimits<N> {
    let p = JointLimits::piper();
    let mut lo = [0.0; N];
    let mut hi = [0.0; N];
    for j in 0..6 {
        lo[j] = p.position_min_rad()[j];
        hi[j] = p.position_max_rad()[j];
    }
    hi[6] = 0.07; // gripper, m
    let limits = JointLimits::new(
        JointVector::from(lo),
        JointVector::from(hi),
        JointVector::repeat(3.0),
        JointVector::repeat(10.0),
    );
    match limits {
        Ok(l) => l,
        Err(e) => panic!("limits: {e}"),
    }
}

/// The way the law is usually first written: slices in, a fresh `Vec` out, a second
/// pass for saturation, no validation and no clamping of the references.
#[allow(clippy::too_many_arguments)]
fn naive_impedance(
    kp: &[f64],
    kd: &[f64],
    q_ref: &[f64],
    qd_ref: &[f64],
    tau_ff: &[f64],
    q: &[f64],
    qd: &[f64],
    tau_max: &[f64],
) -> (Vec<f64>, Vec<usize>) {
    let mut tau = Vec::new();
    for j in 0..q.len() {
        tau.push(kp[j] * (q_ref[j] - q[j]) + kd[j] * (qd_ref[j] - qd[j]) + tau_ff[j]);
    }
    let mut saturated = Vec::new();
    for j in 0..tau.len() {
        if tau[j] > tau_max[j] {
            tau[j] = tau_max[j];
            saturated.push(j);
        } else if tau[j] < -tau_max[j] {
            tau[j] = -tau_max[j];
            saturated.push(j);
        }
    }
    (tau, saturated)
}

struct ImpedanceCase {
    ctl: ImpedanceController<N>,
    reference: ImpedanceReference<N>,
    state: JointState<N>,
    kp: Vec<f64>,
    kd: Vec<f64>,
    tau_max: Vec<f64>,
}

fn impedance_case() -> ImpedanceCase {
    let limits = limits7();
    let ctl = match ImpedanceController::new(ImpedanceGains::paper(), limits, MitRanges::PIPER) {
        Ok(c) => c,
        Err(e) => panic!("controller: {e}"),
    };
    let q = JointVector::from([0.1, 1.0, -1.0, 0.2, -0.3, 0.4, 0.03]);
    let mut state = JointState::at_rest(Timestamp::ZERO, q);
    state.velocity_rad_s = JointVector::from([0.1, -0.2, 0.3, 0.0, 0.1, -0.1, 0.0]);
    let reference = ImpedanceReference {
        q_ref_rad: q + JointVector::repeat(0.05),
        qd_ref_rad_s: JointVector::repeat(0.2),
        tau_ff_nm: JointVector::repeat(0.1),
    };
    ImpedanceCase {
        ctl,
        reference,
        state,
        kp: vec![8.0; N],
        kd: vec![0.1; N],
        tau_max: vec![10.0; N],
    }
}

fn bench_impedance(c: &mut Criterion) {
    let k = impedance_case();
    let mut g = c.benchmark_group("impedance_7_joints");
    g.bench_function("tonav_control::ImpedanceController::torque", |b| {
        b.iter(|| black_box(&k.ctl).torque(black_box(&k.reference), black_box(&k.state)))
    });
    g.bench_function("tonav_control::ImpedanceController::mit_commands", |b| {
        b.iter(|| black_box(&k.ctl).mit_commands(black_box(&k.reference)))
    });
    g.bench_function("naive_vec_baseline", |b| {
        b.iter(|| {
            naive_impedance(
                black_box(&k.kp),
                black_box(&k.kd),
                black_box(k.reference.q_ref_rad.as_slice()),
                black_box(k.reference.qd_ref_rad_s.as_slice()),
                black_box(k.reference.tau_ff_nm.as_slice()),
                black_box(k.state.position_rad.as_slice()),
                black_box(k.state.velocity_rad_s.as_slice()),
                black_box(&k.tau_max),
            )
        })
    });
    g.finish();
}

fn bench_velocity_reference(c: &mut Criterion) {
    let cfg = VelocityReferenceConfig::new(JointVector::<N>::repeat(3.0));
    let Ok(mut est) = VelocityReference::new(cfg) else {
        panic!("config")
    };
    let mut t = 1_000_000_000u64;
    let mut q = JointVector::<N>::zeros();
    c.bench_function("velocity_reference_update_7_joints", |b| {
        b.iter(|| {
            t += 4_545_455;
            q[0] += 1e-3;
            black_box(est.update(Timestamp::from_nanos(t), black_box(&q)))
        })
    });
}

fn bench_aam(c: &mut Criterion) {
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    let extrinsic = Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot);
    let Ok(k) = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480) else {
        panic!("intrinsics")
    };
    let Ok(mut aam) = AamController::new(AamConfig::default(), k, extrinsic) else {
        panic!("aam")
    };
    let mut t = 1_000_000_000u64;
    c.bench_function("aam_controller_step", |b| {
        b.iter(|| {
            t += 4_545_455;
            let now = Timestamp::from_nanos(t);
            let est = TargetEstimate {
                stamp: now,
                position_m: Point3::new(0.05, 0.02, 1.2),
                velocity_m_s: Vector3::zeros(),
                covariance: Matrix6::identity() * 1e-4,
                last_measurement: Some(now),
            };
            black_box(aam.step(now, Some(black_box(&est)), SafetyCheck::Clear))
        })
    });
}

fn bench_subgoal(c: &mut Criterion) {
    let Ok(mut exec) = SubgoalExecutor::new(SubgoalConfig::default()) else {
        panic!("config")
    };
    let mut t = 0u64;
    let odom = Isometry3::identity();
    c.bench_function("subgoal_update_forward", |b| {
        b.iter(|| {
            if exec.active().is_none() {
                // Far enough that the step runs for the whole measurement.
                let _ = exec.start(
                    NavStep::Forward { metres: 10.0 },
                    Timestamp::from_nanos(t),
                    &odom,
                );
            }
            t += 1_000;
            black_box(exec.update(Timestamp::from_nanos(t), black_box(&odom)))
        })
    });
}

/// `n` boxes spread around the base, all within the influence distance, with the
/// desired twist pushing towards them so every barrier row is in play.
fn obstacles(n: usize) -> Vec<Obstacle> {
    (0..n)
        .filter_map(|i| {
            let a = i as f64 / n.max(1) as f64 * std::f64::consts::TAU;
            let r = 0.9 + 0.05 * (i % 3) as f64;
            Obstacle::cuboid(
                &Isometry3::new(
                    Vector3::new(r * a.cos(), r * a.sin(), 0.3),
                    Vector3::new(0.0, 0.0, a),
                ),
                Vector3::new(0.1, 0.2, 0.3),
            )
            .ok()
        })
        .collect()
}

fn bench_safety(c: &mut Criterion) {
    let cfg = SafetyFilterConfig {
        always_solve: true,
        ..SafetyFilterConfig::default()
    };
    let Ok(mut filter) = SafetyFilter::new(cfg, Footprint::go2w()) else {
        panic!("filter")
    };
    let mut g = c.benchmark_group("safety_filter_solve");
    for n in [0usize, 4, 16] {
        let obs = obstacles(n);
        let want = BaseTwist::new(0.6, 0.1, 0.3);
        g.bench_function(format!("{n}_obstacles"), |b| {
            b.iter(|| {
                filter.reset();
                black_box(filter.filter(
                    black_box(&want),
                    TimeDelta::from_millis(50),
                    black_box(&obs),
                ))
            })
        });
    }
    g.finish();
    // The usual case: a slow command that already keeps its distance (no solver call;
    // the cost is the parry3d queries and the row pruning).
    let Ok(mut filter) = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()) else {
        panic!("filter")
    };
    let mut g = c.benchmark_group("safety_filter_no_solve");
    for n in [0usize, 4, 16] {
        let obs = obstacles(n);
        let want = BaseTwist::new(0.02, 0.0, 0.01);
        g.bench_function(format!("{n}_obstacles"), |b| {
            b.iter(|| {
                filter.reset();
                black_box(filter.filter(
                    black_box(&want),
                    TimeDelta::from_millis(50),
                    black_box(&obs),
                ))
            })
        });
    }
    g.finish();
}

/// Interleaved in-process timing of the crate's impedance step and the naive baseline:
/// 9 rounds of 200k calls each, median per call.
fn impedance_ratio() {
    let k = impedance_case();
    let rounds = 9;
    let calls = 200_000;
    let mut ours = Vec::with_capacity(rounds);
    let mut naive = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let t0 = Instant::now();
        for _ in 0..calls {
            let _ =
                black_box(black_box(&k.ctl).torque(black_box(&k.reference), black_box(&k.state)));
        }
        ours.push(t0.elapsed().as_nanos() as f64 / calls as f64);
        let t0 = Instant::now();
        for _ in 0..calls {
            black_box(naive_impedance(
                black_box(&k.kp),
                black_box(&k.kd),
                black_box(k.reference.q_ref_rad.as_slice()),
                black_box(k.reference.qd_ref_rad_s.as_slice()),
                black_box(k.reference.tau_ff_nm.as_slice()),
                black_box(k.state.position_rad.as_slice()),
                black_box(k.state.velocity_rad_s.as_slice()),
                black_box(&k.tau_max),
            ));
        }
        naive.push(t0.elapsed().as_nanos() as f64 / calls as f64);
    }
    ours.sort_by(f64::total_cmp);
    naive.sort_by(f64::total_cmp);
    let (o, n) = (ours[rounds / 2], naive[rounds / 2]);
    println!(
        "impedance step, 7 joints (median of {rounds} x {calls} calls): tonav-control {o:.1} ns, naive Vec baseline {n:.1} ns, naive / tonav-control = {:.2}x",
        n / o
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench_impedance(&mut c);
    bench_velocity_reference(&mut c);
    bench_aam(&mut c);
    bench_subgoal(&mut c);
    bench_safety(&mut c);
    c.final_summary();
    impedance_ratio();
}
