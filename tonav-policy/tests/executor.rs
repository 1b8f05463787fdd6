//! Chunk executor: latency alignment, LeRobot temporal ensembling, cross-fade, Hermite
//! interpolation, validation, exhaustion, and the property tests of issue 7.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use proptest::prelude::*;
use tonav_core::{
    ActionVelocity, ActionVelocityChunk, JointLimits, JointVector, TimeDelta, Timestamp,
};
use tonav_policy::executor::{
    ChunkExecutor, ChunkRejection, ChunkVelocities, ExecutorConfig, ExecutorConfigError,
    ExecutorStatus, HoldReason,
};

const H: usize = 30;
const STEP_NS: i64 = 33_333_333;

fn limits() -> JointLimits<2> {
    JointLimits::new(
        JointVector::from([-2.0, -1.5]),
        JointVector::from([2.0, 1.5]),
        JointVector::from([3.0, 3.0]),
        JointVector::from([10.0, 10.0]),
    )
    .unwrap()
}

fn ms(t: u64) -> Timestamp {
    Timestamp::from_millis(t).unwrap()
}

fn ns(t: i64) -> Timestamp {
    Timestamp::from_nanos(u64::try_from(t).unwrap())
}

/// A chunk of `f(t)` / `f'(t)` (t in s) sampled from `stamp`.
fn chunk_of(
    stamp: Timestamp,
    len: usize,
    f: impl Fn(f64) -> ([f64; 2], [f64; 2]),
) -> ActionVelocityChunk<2, H> {
    let mut c = ActionVelocityChunk::new(stamp, TimeDelta::from_nanos(STEP_NS)).unwrap();
    for i in 0..len {
        let t = stamp.as_secs_f64() + i as f64 * STEP_NS as f64 * 1e-9;
        let (q, qd) = f(t);
        c.push(ActionVelocity::new(
            JointVector::from(q),
            JointVector::from(qd),
        ))
        .unwrap();
    }
    c
}

fn linear(t: f64) -> ([f64; 2], [f64; 2]) {
    ([0.3 * t, -0.2 * t], [0.3, -0.2])
}

fn no_fade() -> ExecutorConfig {
    ExecutorConfig {
        crossfade: TimeDelta::ZERO,
        ..ExecutorConfig::default()
    }
}

#[test]
fn regression_sawtooth_chunk_starts_at_now_not_at_sample_0() {
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    // The first chunk, from the observation at 0 s, arrives at once.
    let c0 = chunk_of(ms(0), H, linear);
    exec.submit(&c0, ChunkVelocities::Predicted, ms(0)).unwrap();
    // The next, from the observation at 0.5 s, arrives 70 ms late.
    let c1 = chunk_of(ms(500), H, linear);
    let acc = exec
        .submit(&c1, ChunkVelocities::Predicted, ms(570))
        .unwrap();
    assert_eq!(acc.skipped_samples, 2);
    assert!(acc.ensembled);
    let r = exec.reference(ms(570));
    // Executing sample 0 of c1 would put the arm back at 0.3 * 0.5 = 0.15 (the sawtooth).
    assert!((r.position_rad[0] - 0.3 * 0.57).abs() < 1e-9, "{r:?}");
    assert!((r.velocity_rad_s[0] - 0.3).abs() < 1e-9);
    assert!((r.position_rad[1] + 0.2 * 0.57).abs() < 1e-9);
}

/// LeRobot's `ACTTemporalEnsembler.update`, transcribed for one scalar per step.
struct LeRobotEnsembler {
    w: Vec<f64>,
    wsum: Vec<f64>,
    ens: Vec<f64>,
    count: Vec<usize>,
}

impl LeRobotEnsembler {
    fn new(k: f64, chunk: usize) -> Self {
        let w: Vec<f64> = (0..chunk).map(|i| (-k * i as f64).exp()).collect();
        let wsum = w
            .iter()
            .scan(0.0, |s, x| {
                *s += x;
                Some(*s)
            })
            .collect();
        Self {
            w,
            wsum,
            ens: Vec::new(),
            count: Vec::new(),
        }
    }

    fn update(&mut self, a: &[f64]) -> f64 {
        let chunk = a.len();
        if self.ens.is_empty() {
            self.ens = a.to_vec();
            self.count = vec![1; chunk];
        } else {
            for i in 0..chunk - 1 {
                let c = self.count[i];
                self.ens[i] = (self.ens[i] * self.wsum[c - 1] + a[i] * self.w[c]) / self.wsum[c];
                self.count[i] = (c + 1).min(chunk);
            }
            self.ens.push(a[chunk - 1]);
            self.count.push(1);
        }
        self.count.remove(0);
        self.ens.remove(0)
    }
}

#[test]
fn temporal_ensembling_reproduces_lerobot_step_by_step() {
    for k in [0.01, 0.0, -0.1, 0.5] {
        let config = ExecutorConfig {
            ensemble_coeff: Some(k),
            crossfade: TimeDelta::ZERO,
            max_jump_rad: 10.0,
            ..ExecutorConfig::default()
        };
        let mut exec =
            ChunkExecutor::<2, H>::new(config, limits(), JointVector::<2>::zeros()).unwrap();
        let mut reference = LeRobotEnsembler::new(k, H);
        // Each step a new prediction from the observation at that step, all different.
        for step in 0..80_i64 {
            let stamp = ns(step * STEP_NS);
            let phase = step as f64 * 0.37;
            let c = chunk_of(stamp, H, |t| {
                let q = 0.5 * (t * 2.0 + phase).sin();
                ([q, -q], [0.0, 0.0])
            });
            exec.submit(&c, ChunkVelocities::Predicted, stamp).unwrap();
            let a: Vec<f64> = c.as_slice().iter().map(|s| s.position_rad[0]).collect();
            let expected = reference.update(&a);
            let got = exec.reference(stamp);
            assert!(
                (got.position_rad[0] - expected).abs() < 1e-12,
                "k {k} step {step}: {} vs {expected}",
                got.position_rad[0]
            );
            assert!((got.position_rad[1] + expected).abs() < 1e-12);
        }
    }
}

#[test]
fn ensembling_off_replaces_the_plan() {
    let config = ExecutorConfig {
        ensemble_coeff: None,
        crossfade: TimeDelta::ZERO,
        ..ExecutorConfig::default()
    };
    let mut exec = ChunkExecutor::<2, H>::new(config, limits(), JointVector::<2>::zeros()).unwrap();
    exec.submit(
        &chunk_of(ms(0), H, linear),
        ChunkVelocities::Predicted,
        ms(0),
    )
    .unwrap();
    let shifted = chunk_of(ms(100), H, |t| {
        let (q, qd) = linear(t);
        ([q[0] + 0.1, q[1]], qd)
    });
    let acc = exec
        .submit(&shifted, ChunkVelocities::Predicted, ms(100))
        .unwrap();
    assert!(!acc.ensembled);
    let r = exec.reference(ms(100));
    assert!((r.position_rad[0] - (0.03 + 0.1)).abs() < 1e-9);
}

#[test]
fn hermite_uses_predicted_velocities_between_samples() {
    // q = t^3 has an exact cubic Hermite interpolant from samples of q and q'.
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    let cubic = |t: f64| ([t * t * t, 0.0], [3.0 * t * t, 0.0]);
    exec.submit(
        &chunk_of(ms(0), H, cubic),
        ChunkVelocities::Predicted,
        ms(0),
    )
    .unwrap();
    for t_ms in [1_u64, 17, 50, 333, 901] {
        let r = exec.reference(ms(t_ms));
        let t = t_ms as f64 * 1e-3;
        assert!((r.position_rad[0] - t * t * t).abs() < 1e-12, "t {t}");
        assert!((r.velocity_rad_s[0] - 3.0 * t * t).abs() < 1e-9, "t {t}");
    }
}

#[test]
fn position_only_chunks_use_finite_differences() {
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    // Velocities in the chunk are garbage-free zeros; the positions move at 0.3 rad/s.
    let c = chunk_of(ms(0), H, |t| ([0.3 * t, 0.0], [0.0, 0.0]));
    exec.submit(&c, ChunkVelocities::FromPositions, ms(0))
        .unwrap();
    let r = exec.reference(ms(200));
    assert!((r.velocity_rad_s[0] - 0.3).abs() < 1e-9, "{r:?}");
    assert!((r.position_rad[0] - 0.06).abs() < 1e-9);
    // Predicted (zero) velocities would give a wavy interpolant with qd = 0 at knots.
    let mut pred =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    pred.submit(&c, ChunkVelocities::Predicted, ms(0)).unwrap();
    assert!(pred.reference(ms(0)).velocity_rad_s[0].abs() < 1e-12);
}

#[test]
fn exhaustion_holds_the_last_sample_and_says_so() {
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    exec.submit(
        &chunk_of(ms(0), 10, linear),
        ChunkVelocities::Predicted,
        ms(0),
    )
    .unwrap();
    let end = 9.0 * STEP_NS as f64 * 1e-9;
    let inside = exec.reference(ms(250));
    assert!(matches!(inside.status, ExecutorStatus::Tracking { .. }));
    let r = exec.reference(ms(2_000));
    assert_eq!(r.status, ExecutorStatus::Holding(HoldReason::Exhausted));
    assert!((r.position_rad[0] - 0.3 * end).abs() < 1e-9);
    assert_eq!(r.velocity_rad_s, JointVector::<2>::zeros());
}

#[test]
fn initial_state_holds_the_start_position() {
    let start = JointVector::from([0.4, -0.1]);
    let exec = ChunkExecutor::<2, H>::new(ExecutorConfig::default(), limits(), start).unwrap();
    let r = exec.reference(ms(5));
    assert_eq!(r.position_rad, start);
    assert_eq!(r.velocity_rad_s, JointVector::<2>::zeros());
    assert_eq!(r.status, ExecutorStatus::Holding(HoldReason::NoChunk));
}

fn expect_rejection(
    exec: &mut ChunkExecutor<2, H>,
    chunk: &ActionVelocityChunk<2, H>,
    velocities: ChunkVelocities,
    now: Timestamp,
) -> ChunkRejection {
    let before = exec.reference(now);
    let err = exec.submit(chunk, velocities, now).unwrap_err();
    let after = exec.reference(now.checked_add(TimeDelta::from_millis(50)).unwrap());
    assert_eq!(
        after.status,
        ExecutorStatus::Holding(HoldReason::Rejected(err))
    );
    assert_eq!(
        after.position_rad, before.position_rad,
        "holds where it was"
    );
    assert_eq!(after.velocity_rad_s, JointVector::<2>::zeros());
    assert!(!err.to_string().is_empty());
    err
}

fn tracking_exec() -> ChunkExecutor<2, H> {
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::zeros()).unwrap();
    exec.submit(
        &chunk_of(ms(0), H, linear),
        ChunkVelocities::Predicted,
        ms(0),
    )
    .unwrap();
    exec
}

#[test]
fn every_rejection_reason_holds_the_current_reference() {
    let v = ChunkVelocities::Predicted;
    let empty = ActionVelocityChunk::<2, H>::new(ms(100), TimeDelta::from_nanos(STEP_NS)).unwrap();
    assert_eq!(
        expect_rejection(&mut tracking_exec(), &empty, v, ms(100)),
        ChunkRejection::Empty
    );
    let future = chunk_of(ms(200), H, linear);
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &future, v, ms(100)),
        ChunkRejection::FromTheFuture { .. }
    ));
    let old = chunk_of(ms(100), H, linear);
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &old, v, ms(500)),
        ChunkRejection::TooOld { age_s } if (age_s - 0.4).abs() < 1e-9
    ));
    let short = chunk_of(ms(100), 2, linear);
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &short, v, ms(200)),
        ChunkRejection::Stale { .. }
    ));
    let mut exec = tracking_exec();
    exec.submit(&chunk_of(ms(300), H, linear), v, ms(350))
        .unwrap();
    assert!(matches!(
        expect_rejection(&mut exec, &chunk_of(ms(200), H, linear), v, ms(360)),
        ChunkRejection::OutOfOrder { .. }
    ));
    let far = chunk_of(ms(100), H, |t| ([0.3 * t, 0.5 + 0.1 * t], [0.3, 0.1]));
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &far, v, ms(100)),
        ChunkRejection::Jump { joint: 1, .. }
    ));
    let out_of_range = chunk_of(ms(100), H, |t| ([0.3 * t, 1.6], [0.3, 0.0]));
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &out_of_range, v, ms(100)),
        ChunkRejection::PositionLimit { sample: 0, joint: 1, value_rad } if value_rad == 1.6
    ));
    let too_fast = chunk_of(ms(100), H, |t| ([0.3 * t, -0.2 * t], [0.3, -3.5]));
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &too_fast, v, ms(100)),
        ChunkRejection::VelocityLimit { joint: 1, value_rad_s, .. } if value_rad_s == -3.5
    ));
    let spike = chunk_of(ms(100), H, |t| {
        let (mut q, qd) = linear(t);
        if (t - 0.6).abs() < 0.01 {
            q[0] += 0.5;
        }
        (q, qd)
    });
    assert!(matches!(
        expect_rejection(&mut tracking_exec(), &spike, v, ms(100)),
        ChunkRejection::StepTooLarge {
            sample: 14,
            joint: 0,
            ..
        }
    ));
    // Derived velocities are checked too: 4 rad/s in the positions.
    let too_fast_pos = chunk_of(ms(100), H, |t| {
        ([0.03 + 0.0 * t, -0.02 + 4.0 * (t - 0.1)], [0.0, 0.0])
    });
    assert!(matches!(
        expect_rejection(
            &mut tracking_exec(),
            &too_fast_pos,
            ChunkVelocities::FromPositions,
            ms(100)
        ),
        ChunkRejection::VelocityLimit { joint: 1, .. }
    ));
}

#[test]
fn a_new_chunk_after_a_rejection_resumes_from_the_hold() {
    let mut exec = tracking_exec();
    let bad = chunk_of(ms(100), H, |t| ([0.3 * t, -0.2 * t], [0.3, -9.0]));
    exec.submit(&bad, ChunkVelocities::Predicted, ms(100))
        .unwrap_err();
    let good = chunk_of(ms(150), H, linear);
    let acc = exec
        .submit(&good, ChunkVelocities::Predicted, ms(160))
        .unwrap();
    assert!(!acc.ensembled, "nothing to ensemble with while holding");
    assert!(matches!(
        exec.reference(ms(200)).status,
        ExecutorStatus::Tracking { .. }
    ));
}

#[test]
fn config_errors_name_the_field() {
    let bad = |c: ExecutorConfig| {
        ChunkExecutor::<2, H>::new(c, limits(), JointVector::<2>::zeros()).unwrap_err()
    };
    let d = ExecutorConfig::default();
    assert!(matches!(
        bad(ExecutorConfig {
            ensemble_coeff: Some(f64::NAN),
            ..d
        }),
        ExecutorConfigError::EnsembleCoeff(_)
    ));
    assert_eq!(
        bad(ExecutorConfig {
            crossfade: TimeDelta::from_millis(-1),
            ..d
        }),
        ExecutorConfigError::Crossfade(-0.001)
    );
    assert_eq!(
        bad(ExecutorConfig {
            max_jump_rad: 0.0,
            ..d
        }),
        ExecutorConfigError::MaxJump(0.0)
    );
    assert!(matches!(
        bad(ExecutorConfig {
            max_chunk_age: TimeDelta::from_millis(-5),
            ..d
        }),
        ExecutorConfigError::MaxChunkAge(_)
    ));
}

#[test]
fn crossfade_is_continuous_at_the_switch_and_ends_on_the_new_plan() {
    let mut exec = ChunkExecutor::<2, H>::new(
        ExecutorConfig::default(),
        limits(),
        JointVector::<2>::zeros(),
    )
    .unwrap();
    exec.submit(
        &chunk_of(ms(0), H, linear),
        ChunkVelocities::Predicted,
        ms(0),
    )
    .unwrap();
    let offset = chunk_of(ms(300), H, |t| {
        let (q, qd) = linear(t);
        ([q[0] + 0.2, q[1]], qd)
    });
    let before = exec.reference(ms(340));
    exec.submit(&offset, ChunkVelocities::Predicted, ms(340))
        .unwrap();
    let at = exec.reference(ms(340));
    assert!(at.blending);
    assert!((at.position_rad - before.position_rad).norm() < 1e-12);
    assert!((at.velocity_rad_s - before.velocity_rad_s).norm() < 1e-12);
    let after = exec.reference(ms(460));
    assert!(!after.blending);
    // Ensembled: the slots at 340 ms+ had one prediction each from both chunks.
    let w1 = (-0.01_f64).exp();
    let expected = 0.3 * 0.46 + 0.2 * w1 / (1.0 + w1);
    assert!((after.position_rad[0] - expected).abs() < 1e-9, "{after:?}");
}

#[test]
fn determinism_same_inputs_bit_identical_outputs() {
    let run = || {
        let mut exec = ChunkExecutor::<2, H>::new(
            ExecutorConfig::default(),
            limits(),
            JointVector::<2>::zeros(),
        )
        .unwrap();
        let mut out = Vec::new();
        for k in 0..20_u64 {
            let c = chunk_of(ms(k * 90), H, |t| {
                ([0.4 * (t * 3.0).sin(), 0.1], [1.2 * (t * 3.0).cos(), 0.0])
            });
            let _ = exec.submit(&c, ChunkVelocities::Predicted, ms(k * 90 + 40));
            for j in 0..20 {
                out.push(exec.reference(ms(k * 90 + 40 + j * 4)).position_rad);
            }
        }
        out
    };
    assert_eq!(run(), run());
}

// ---- property tests ----------------------------------------------------------------------

/// One chunk of a random stream: when it arrives after the previous one, how late it is,
/// how much this prediction disagrees with the smooth motion, and whether it is wild.
#[derive(Clone, Debug)]
struct Arrival {
    gap_ms: u64,
    latency_ms: u64,
    offset: [f64; 2],
    wild: Option<(usize, f64)>,
}

fn arrivals(max: usize) -> impl Strategy<Value = Vec<Arrival>> {
    prop::collection::vec(arrival(), 1..max)
}

fn arrival() -> impl Strategy<Value = Arrival> {
    (
        prop_oneof![4 => 5_u64..120, 1 => 120_u64..1500],
        0_u64..200,
        prop::array::uniform2(-0.15_f64..0.15),
        prop::option::weighted(0.15, (0_usize..H, -4.0_f64..4.0)),
    )
        .prop_map(|(gap_ms, latency_ms, offset, wild)| Arrival {
            gap_ms,
            latency_ms,
            offset,
            wild,
        })
}

/// Smooth motion inside the limits: |q| <= 1.3, |qd| <= 1.3 rad/s.
fn motion(amp: [f64; 2], omega: [f64; 2]) -> impl Fn(f64, [f64; 2]) -> ([f64; 2], [f64; 2]) {
    move |t, off| {
        let q = |j: usize| amp[j] * (omega[j] * t).sin() + off[j];
        let qd = |j: usize| amp[j] * omega[j] * (omega[j] * t).cos();
        ([q(0), q(1)], [qd(0), qd(1)])
    }
}

struct Run {
    /// (time, reference) at every 1 ms tick.
    ticks: Vec<(Timestamp, tonav_policy::executor::Reference<2>)>,
    /// (time, before submit, after submit, accepted).
    switches: Vec<(
        Timestamp,
        tonav_policy::executor::Reference<2>,
        tonav_policy::executor::Reference<2>,
        bool,
    )>,
}

fn simulate(
    config: ExecutorConfig,
    arrivals: &[Arrival],
    amp: [f64; 2],
    omega: [f64; 2],
    velocities: ChunkVelocities,
    saturate: bool,
    mut at_state: impl FnMut(&ChunkExecutor<2, H>, Timestamp, Timestamp),
) -> Run {
    let f = motion(amp, omega);
    let start = JointVector::from(f(1.0, [0.0, 0.0]).0);
    let mut exec = ChunkExecutor::<2, H>::new(config, limits(), start).unwrap();
    let mut now_ms = 1_000_u64;
    let mut tick_ms = now_ms;
    let mut run = Run {
        ticks: Vec::new(),
        switches: Vec::new(),
    };
    let mut last_switch = ms(0);
    for a in arrivals {
        let arrive = now_ms + a.gap_ms;
        // Control ticks up to (excluding) the arrival, with the state as it is.
        while tick_ms < arrive {
            run.ticks.push((ms(tick_ms), exec.reference(ms(tick_ms))));
            tick_ms += 1;
        }
        at_state(&exec, last_switch, ms(arrive));
        let stamp = ms(arrive - a.latency_ms.min(arrive));
        // Closed loop, like a policy: the chunk starts where the arm was at the
        // observation (the reference then), plus this prediction's disagreement.
        let seen = exec.reference(stamp).position_rad;
        let base = f(stamp.as_secs_f64(), [0.0, 0.0]).0;
        let mut chunk =
            ActionVelocityChunk::<2, H>::new(stamp, TimeDelta::from_nanos(STEP_NS)).unwrap();
        for i in 0..H {
            let t = stamp.as_secs_f64() + i as f64 * STEP_NS as f64 * 1e-9;
            let (mut q, qd) = f(t, a.offset);
            for j in 0..2 {
                q[j] += seen[j] - base[j];
            }
            if saturate {
                // Samples pinned at the limits with outward velocities: the Hermite
                // segments next to them overshoot, so the output clamp must act.
                q[0] = q[0].clamp(-2.0, 2.0);
                q[1] = q[1].clamp(-1.5, 1.5);
            }
            if let Some((k, v)) = a.wild
                && k == i
            {
                q[1] = v;
            }
            chunk
                .push(ActionVelocity::new(
                    JointVector::from(q),
                    JointVector::from(qd),
                ))
                .unwrap();
        }
        let before = exec.reference(ms(arrive));
        let accepted = exec.submit(&chunk, velocities, ms(arrive)).is_ok();
        let after = exec.reference(ms(arrive));
        run.switches.push((ms(arrive), before, after, accepted));
        last_switch = ms(arrive);
        now_ms = arrive;
    }
    at_state(&exec, last_switch, ms(now_ms + 1_500));
    while tick_ms < now_ms + 1_500 {
        run.ticks.push((ms(tick_ms), exec.reference(ms(tick_ms))));
        tick_ms += 1;
    }
    run
}

fn config_strategy() -> impl Strategy<Value = ExecutorConfig> {
    (
        prop::option::of(-0.2_f64..0.5),
        10_i64..300,
        prop_oneof![
            Just(ChunkVelocities::Predicted),
            Just(ChunkVelocities::FromPositions)
        ],
    )
        .prop_map(|(k, fade_ms, _)| ExecutorConfig {
            ensemble_coeff: k,
            crossfade: TimeDelta::from_millis(fade_ms),
            ..ExecutorConfig::default()
        })
}

fn velocity_source() -> impl Strategy<Value = ChunkVelocities> {
    prop_oneof![
        Just(ChunkVelocities::Predicted),
        Just(ChunkVelocities::FromPositions)
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// For any arrival times and latencies: q_ref is unchanged by a submit at the submit
    /// instant (and so is qd_ref when the chunk is accepted), and q_ref moves by a bounded amount between 1 ms ticks.
    #[test]
    fn references_are_continuous_across_chunk_switches(
        config in config_strategy(),
        arrivals in arrivals(25),
        amp in prop::array::uniform2(0.1_f64..1.0),
        omega in prop::array::uniform2(0.2_f64..1.3),
        velocities in velocity_source(),
    ) {
        let run = simulate(config, &arrivals, amp, omega, velocities, false, |_, _, _| {});
        for (t, before, after, ok) in &run.switches {
            prop_assert!((after.position_rad - before.position_rad).amax() < 1e-12, "q jump at {t}");
            if *ok {
                // A rejected chunk holds at zero velocity: only qd may jump there.
                prop_assert!((after.velocity_rad_s - before.velocity_rad_s).amax() < 1e-12, "qd jump at {t}");
            }
        }
        // Bound between ticks: Hermite slope <= 3.5 V (V = 3 rad/s, the velocity limit),
        // plus the fade's 1.5 / W times the gap it closes (<= max jump + offsets + drift).
        let w = config.crossfade.as_secs_f64();
        let gap = config.max_jump_rad + 0.3 + 2.0 * 3.0 * w;
        let slope = 3.5 * 3.0 + 3.0 + 1.5 * gap / w;
        for pair in run.ticks.windows(2) {
            let dq = (pair[1].1.position_rad - pair[0].1.position_rad).amax();
            prop_assert!(dq <= slope * 1e-3 + 1e-12, "dq {dq} at {} (bound {})", pair[0].0, slope * 1e-3);
        }
    }

    /// qd_ref is the time derivative of q_ref (central difference over ±1 µs) away from
    /// submit instants, exhaustion and clamping.
    #[test]
    fn velocity_reference_is_the_derivative_of_the_position_reference(
        config in config_strategy(),
        arrivals in arrivals(15),
        amp in prop::array::uniform2(0.1_f64..1.0),
        omega in prop::array::uniform2(0.2_f64..1.3),
        velocities in velocity_source(),
        probes in prop::collection::vec(0.0_f64..1.0, 8),
    ) {
        let mut checked = 0_usize;
        let mut failures = Vec::new();
        simulate(config, &arrivals, amp, omega, velocities, false, |exec, from, to| {
            let span = to.checked_since(from).map_or(0, |d| d.as_nanos());
            if span < 10_000 { return; }
            for p in &probes {
                let t = from.checked_add(TimeDelta::from_nanos(5_000 + (p * (span - 10_000) as f64) as i64)).unwrap();
                let d = TimeDelta::from_nanos(1_000);
                let (lo, mid, hi) = (exec.reference(t.checked_sub(d).unwrap()), exec.reference(t), exec.reference(t.checked_add(d).unwrap()));
                if lo.clamped || mid.clamped || hi.clamped || lo.status != hi.status {
                    continue;
                }
                let numeric = (hi.position_rad - lo.position_rad) / 2e-6;
                let err = (numeric - mid.velocity_rad_s).amax();
                checked += 1;
                if err > 1e-5 * (1.0 + mid.velocity_rad_s.amax()) {
                    failures.push((t, err, mid));
                }
            }
        });
        prop_assert!(failures.is_empty(), "{failures:?}");
        prop_assert!(checked > 0);
    }

    /// Whatever arrives (wild samples included), q_ref stays within the joint ranges and
    /// qd_ref within the velocity limits.
    #[test]
    fn references_never_leave_the_limits(
        config in config_strategy(),
        arrivals in arrivals(25),
        amp in prop::array::uniform2(0.1_f64..1.6),
        omega in prop::array::uniform2(0.2_f64..2.5),
        velocities in velocity_source(),
    ) {
        let run = simulate(config, &arrivals, amp, omega, velocities, true, |_, _, _| {});
        let l = limits();
        for (t, r) in &run.ticks {
            prop_assert!(l.contains_position(&r.position_rad), "{t}: {r:?}");
            for j in 0..2 {
                prop_assert!(r.velocity_rad_s[j].abs() <= l.velocity_max_rad_s()[j], "{t}: {r:?}");
            }
        }
    }
}

proptest! {
    /// Stamps anywhere on the clock (up to `Timestamp::MAX`), any chunk step and any
    /// `now`: submit and reference never panic and stay within the limits.
    #[test]
    fn extreme_stamps_and_steps_never_panic(
        stamp in any::<u64>(),
        step_ns in 1_i64..i64::MAX,
        now_offset in any::<u64>(),
        len in 1_usize..H,
        q in -1.0_f64..1.0,
    ) {
        let config = ExecutorConfig { max_chunk_age: TimeDelta::MAX, max_jump_rad: 10.0, ..ExecutorConfig::default() };
        let mut exec = ChunkExecutor::<2, H>::new(config, limits(), JointVector::<2>::zeros()).unwrap();
        let mut c = ActionVelocityChunk::<2, H>::new(Timestamp::from_nanos(stamp), TimeDelta::from_nanos(step_ns)).unwrap();
        for _ in 0..len {
            c.push(ActionVelocity::new(JointVector::from([q, -q]), JointVector::<2>::zeros())).unwrap();
        }
        let now = Timestamp::from_nanos(stamp.saturating_add(now_offset % 4));
        for v in [ChunkVelocities::Predicted, ChunkVelocities::FromPositions] {
            let _ = exec.submit(&c, v, now);
            let _ = exec.submit(&c, v, now);
            for t in [now, Timestamp::MAX, Timestamp::ZERO, Timestamp::from_nanos(now_offset)] {
                let r = exec.reference(t);
                prop_assert!(limits().contains_position(&r.position_rad));
            }
        }
    }
}

/// Against LeRobot's own `ACTTemporalEnsembler` (lerobot 0.6.1, torch; fixture from
/// `scripts/make_te_fixture.py`): one chunk per step from the observation at that step,
/// executed at that step. LeRobot's weights are float32, hence the 1e-6 tolerance.
#[test]
fn temporal_ensembling_matches_lerobot_act_temporal_ensembler() {
    let text = include_str!("executor_fixture/lerobot_temporal_ensembling.json");
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    assert_eq!(v["chunk_size"], 10);
    let config = ExecutorConfig {
        ensemble_coeff: Some(v["coeff"].as_f64().unwrap()),
        crossfade: TimeDelta::ZERO,
        max_jump_rad: 10.0,
        ..ExecutorConfig::default()
    };
    let one = JointLimits::<1>::new(
        JointVector::from([-2.0]),
        JointVector::from([2.0]),
        JointVector::from([1e6]),
        JointVector::from([1.0]),
    )
    .unwrap();
    let mut exec = ChunkExecutor::<1, 10>::new(config, one, JointVector::zeros()).unwrap();
    let chunks = v["chunks"].as_array().unwrap();
    let actions = v["actions"].as_array().unwrap();
    assert_eq!(chunks.len(), 40);
    for (step, (chunk, expected)) in chunks.iter().zip(actions).enumerate() {
        let stamp = ns(step as i64 * STEP_NS);
        let mut c =
            ActionVelocityChunk::<1, 10>::new(stamp, TimeDelta::from_nanos(STEP_NS)).unwrap();
        for q in chunk.as_array().unwrap() {
            c.push(ActionVelocity::new(
                JointVector::from([q.as_f64().unwrap()]),
                JointVector::zeros(),
            ))
            .unwrap();
        }
        exec.submit(&c, ChunkVelocities::Predicted, stamp).unwrap();
        let got = exec.reference(stamp).position_rad[0];
        let expected = expected.as_f64().unwrap();
        assert!(
            (got - expected).abs() < 1e-6,
            "step {step}: {got} vs LeRobot {expected}"
        );
    }
}

#[test]
fn samples_just_beyond_the_range_are_clamped_to_it_and_counted() {
    // Joint 1 starts at its maximum (1.5 rad) and the chunk overshoots it by 0.03 rad,
    // moving outwards: within the 0.05 rad margin, so clamped, not refused.
    let mut exec =
        ChunkExecutor::<2, H>::new(no_fade(), limits(), JointVector::<2>::from([0.0, 1.5]))
            .unwrap();
    let over = chunk_of(ms(0), H, |t| ([0.0, 1.53 - 0.1 * t], [0.0, 0.2]));
    let accepted = exec
        .submit(&over, ChunkVelocities::Predicted, ms(0))
        .unwrap();
    assert!(accepted.clamped_samples > 0 && accepted.clamped_samples < H);
    for t in [0, 33, 100, 250] {
        let r = exec.reference(ms(t));
        assert!(r.position_rad[1] <= 1.5, "{t} ms: {:?}", r.position_rad);
        if r.position_rad[1] == 1.5 {
            // No velocity further out at the clamped samples.
            assert!(r.velocity_rad_s[1] <= 0.0, "{t} ms: {:?}", r.velocity_rad_s);
        }
    }
    // Beyond the margin: refused as before; with no margin any overshoot is.
    let far = chunk_of(ms(0), H, |_| ([0.0, 1.56], [0.0, 0.0]));
    assert!(matches!(
        exec.submit(&far, ChunkVelocities::Predicted, ms(10)),
        Err(ChunkRejection::PositionLimit {
            sample: 0,
            joint: 1,
            ..
        })
    ));
    let strict = ExecutorConfig {
        limit_margin_rad: 0.0,
        ..no_fade()
    };
    let mut exec =
        ChunkExecutor::<2, H>::new(strict, limits(), JointVector::<2>::from([0.0, 1.5])).unwrap();
    assert!(matches!(
        exec.submit(&over, ChunkVelocities::Predicted, ms(0)),
        Err(ChunkRejection::PositionLimit {
            sample: 0,
            joint: 1,
            ..
        })
    ));
    // A chunk inside the range is not clamped.
    let inside = chunk_of(ms(0), H, |t| ([0.0, 1.4 - 0.1 * t], [0.0, -0.1]));
    assert_eq!(
        exec.submit(&inside, ChunkVelocities::Predicted, ms(0))
            .unwrap()
            .clamped_samples,
        0
    );
    assert!(matches!(
        ChunkExecutor::<2, H>::new(
            ExecutorConfig {
                limit_margin_rad: -0.1,
                ..no_fade()
            },
            limits(),
            JointVector::<2>::zeros()
        ),
        Err(tonav_policy::executor::ExecutorConfigError::LimitMargin(_))
    ));
}
