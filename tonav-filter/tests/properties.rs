//! Property tests of the estimator's invariants.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::*;
use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{DelayMode, EgoMotionKf, FilterConfig, GateOutcome, PointObservation};

const MODES: [DelayMode; 4] = [
    DelayMode::Uncompensated,
    DelayMode::Transform,
    DelayMode::Exact,
    DelayMode::Replay,
];

fn config(mode: DelayMode, accel_psd: f64, gate: bool) -> FilterConfig<f64> {
    FilterConfig {
        accel_psd_m2_s3: accel_psd,
        gate_probability: gate.then_some(0.999),
        ..FilterConfig::default()
    }
    .with_delay_mode(mode)
}

/// Inputs that must be rejected with an error (or by the gate) without any change.
fn bad_inputs(kf_now: Timestamp, oldest: Timestamp, position: Option<Point3<f64>>) -> Vec<Event> {
    let good_cov = Matrix3::from_diagonal_element(1e-4);
    let p = position.unwrap_or(Point3::new(0.0, 0.0, 2.0));
    let mut out = vec![
        // Time that does not advance.
        Event::Predict(kf_now, CameraMotion::identity()),
        // A non-finite motion and a non-unit rotation.
        Event::Predict(
            kf_now.checked_add(TimeDelta::from_millis(1)).unwrap(),
            CameraMotion {
                current_from_previous: Isometry3::from_parts(
                    Translation3::new(f64::NAN, 0.0, 0.0),
                    UnitQuaternion::identity(),
                ),
            },
        ),
        Event::Predict(
            kf_now.checked_add(TimeDelta::from_millis(1)).unwrap(),
            CameraMotion {
                current_from_previous: Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::new_unchecked(Quaternion::new(1.5, 0.0, 0.0, 0.0)),
                ),
            },
        ),
        // From the future.
        Event::Update(PointObservation {
            capture: kf_now.checked_add(TimeDelta::from_nanos(1)).unwrap(),
            point_m: p,
            covariance_m2: good_cov,
        }),
        // Non-finite point, indefinite and asymmetric covariances.
        Event::Update(PointObservation {
            capture: kf_now,
            point_m: Point3::new(f64::INFINITY, 0.0, 1.0),
            covariance_m2: good_cov,
        }),
        Event::Update(PointObservation {
            capture: kf_now,
            point_m: p,
            covariance_m2: Matrix3::from_diagonal(&Vector3::new(1e-4, -1e-4, 1e-4)),
        }),
        Event::Update(PointObservation {
            capture: kf_now,
            point_m: p,
            covariance_m2: Matrix3::new(1e-4, 5e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4),
        }),
        Event::Update(PointObservation {
            capture: kf_now,
            point_m: p,
            covariance_m2: Matrix3::from_diagonal(&Vector3::new(1e-4, f64::NAN, 1e-4)),
        }),
    ];
    if let Some(before) = oldest.checked_sub(TimeDelta::from_nanos(1)) {
        out.push(Event::Update(PointObservation {
            capture: before,
            point_m: p,
            covariance_m2: good_cov,
        }));
    }
    if position.is_some() {
        // 50 m off: the gate must reject it.
        out.push(Event::Update(PointObservation {
            capture: kf_now,
            point_m: p + Vector3::new(50.0, 0.0, 0.0),
            covariance_m2: good_cov,
        }));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// P stays exactly symmetric and positive definite over random sequences of predicts,
    /// delayed updates and rejected inputs, and every rejected input (error or gate)
    /// leaves the estimator bit-identical.
    #[test]
    fn covariance_stays_spd_and_rejections_change_nothing(
        spec in scenario(30, 3, 60),
        mode_index in 0..4usize,
        bad_at in prop::collection::vec(0..60usize, 0..6),
    ) {
        let mode = MODES[mode_index];
        let mut kf: EgoMotionKf<f64, 24, 4> =
            EgoMotionKf::with_capacities(config(mode, 0.5, true), Timestamp::from_nanos(START_NS)).unwrap();
        for (n, event) in events(&spec, false).iter().enumerate() {
            if bad_at.contains(&n) {
                for bad in bad_inputs(kf.now(), kf.oldest_usable_capture(), kf.position()) {
                    let before = format!("{kf:?}");
                    let result = apply(&mut kf, &bad);
                    let rejected = matches!(result, Err(_) | Ok(Some(GateOutcome::Rejected { .. })));
                    prop_assert!(rejected, "{mode:?}: {bad:?} was not rejected: {result:?}");
                    prop_assert_eq!(&before, &format!("{kf:?}"), "{:?} changed the state", bad);
                }
            }
            let before = format!("{kf:?}");
            match apply(&mut kf, event) {
                Ok(Some(GateOutcome::Rejected { .. })) | Err(_) => {
                    prop_assert_eq!(&before, &format!("{kf:?}"));
                }
                Ok(_) => {}
            }
            assert_spd(&kf);
        }
    }

    /// With zero delay (and a moving camera) all modes give the same estimate.
    #[test]
    fn zero_delay_modes_agree(spec in scenario(0, 2, 50), accel_psd in 0.0..2.0f64) {
        let evs = events(&spec, true);
        let mut filters = MODES.map(|m| {
            EgoMotionKf::<f64, 64, 64>::with_capacities(config(m, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap()
        });
        for event in &evs {
            for kf in &mut filters {
                apply(kf, event).unwrap();
            }
        }
        for kf in &filters[1..] {
            let (mean_gap, cov_gap) = relative_gap(&filters[0], kf);
            prop_assert!(mean_gap < 1e-9 && cov_gap < 1e-9, "{:?}: {mean_gap:e} {cov_gap:e}", kf.config().delay_mode);
        }
    }

    /// Without process noise `Exact` equals `Replay` (the oracle) to rounding, for any
    /// delays, captures between ticks and out-of-order arrivals.
    #[test]
    fn exact_equals_replay_without_process_noise(spec in scenario(20, 3, 60)) {
        let evs = events(&spec, false);
        let mut exact: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Exact, 0.0, false), Timestamp::from_nanos(START_NS)).unwrap();
        let mut replay: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Replay, 0.0, false), Timestamp::from_nanos(START_NS)).unwrap();
        for event in &evs {
            let a = apply(&mut exact, event).unwrap();
            let b = apply(&mut replay, event).unwrap();
            prop_assert_eq!(a.is_some(), b.is_some());
            let (mean_gap, cov_gap) = relative_gap(&exact, &replay);
            prop_assert!(mean_gap < 1e-7 && cov_gap < 1e-7, "{mean_gap:e} {cov_gap:e}");
        }
    }

    /// With process noise and at most one observation in flight, `Exact` (with its
    /// default `correlate_delay_noise`) equals `Replay` to rounding too.
    #[test]
    fn exact_equals_replay_with_one_observation_in_flight(
        spec in scenario(20, 4, 60),
        accel_psd in 0.01..2.0f64,
    ) {
        let evs = one_in_flight(&events(&spec, false));
        let mut exact: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Exact, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap();
        let mut replay: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Replay, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap();
        for event in &evs {
            apply(&mut exact, event).unwrap();
            apply(&mut replay, event).unwrap();
            let (m, c) = relative_gap(&exact, &replay);
            prop_assert!(m < 1e-7 && c < 1e-7, "{m:e} {c:e}");
        }
    }

    /// With process noise and several observations in flight (delays up to 10 ticks,
    /// an observation every ~6 ticks, out-of-order arrivals, observations consistent
    /// with the simulated truth), `Exact` stays close to `Replay`: position and
    /// velocity within 0.75 of `Replay`'s standard deviation, covariances within 40% of
    /// their scale. Measured over 3000 cases: worst 0.48 / 0.39 / 0.26 (without
    /// `correlate_delay_noise`: 0.72 / 0.68 / 0.42).
    #[test]
    fn exact_is_close_to_replay_with_process_noise(spec in scenario(10, 6, 60), accel_psd in 0.01..2.0f64) {
        let evs = events(&spec, true);
        let mut exact: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Exact, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap();
        let mut replay: EgoMotionKf<f64, 64, 64> =
            EgoMotionKf::with_capacities(config(DelayMode::Replay, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap();
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for event in &evs {
            apply(&mut exact, event).unwrap();
            apply(&mut replay, event).unwrap();
            let (p, v) = split_gap(&exact, &replay);
            let (_, c) = relative_gap(&exact, &replay);
            worst = (worst.0.max(p), worst.1.max(v), worst.2.max(c));
        }
        prop_assert!(worst.0 < 0.75 && worst.1 < 0.75 && worst.2 < 0.4, "{worst:?}");
    }

    /// `Replay` is independent of the order in which observations arrive: delivering
    /// all of them at the end, shuffled, gives the same estimate as in capture order.
    #[test]
    fn replay_is_arrival_order_independent(
        spec in scenario(10, 3, 40),
        accel_psd in 0.0..2.0f64,
        seed in any::<u64>(),
    ) {
        let evs = events(&spec, false);
        let predicts: Vec<Event> = evs.iter().copied().filter(|e| matches!(e, Event::Predict(..))).collect();
        let mut updates: Vec<Event> = evs.iter().copied().filter(|e| matches!(e, Event::Update(..))).collect();
        let run = |order: &[Event]| {
            let mut kf: EgoMotionKf<f64, 64, 64> =
                EgoMotionKf::with_capacities(config(DelayMode::Replay, accel_psd, false), Timestamp::from_nanos(START_NS)).unwrap();
            for e in predicts.iter().chain(order) {
                apply(&mut kf, e).unwrap();
            }
            kf
        };
        updates.sort_by_key(|e| match e { Event::Update(o) => o.capture, Event::Predict(t, _) => *t });
        let in_order = run(&updates);
        // Fisher-Yates with a small LCG.
        let mut state = seed | 1;
        for i in (1..updates.len()).rev() {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            updates.swap(i, (state >> 33) as usize % (i + 1));
        }
        let shuffled = run(&updates);
        let (m, c) = relative_gap(&in_order, &shuffled);
        prop_assert!(m < 1e-7 && c < 1e-7, "{m:e} {c:e}");
    }
}
