//! The training losses against hand-computed values.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use tonav_policy::losses::{
    ChunkShape, LossError, LossInputs, LossWeights, kl_to_standard_normal, policy_loss,
    velocity_labels,
};

const SHAPE: ChunkShape = ChunkShape {
    batch: 1,
    steps: 3,
    joints: 2,
};
const PRED_POS: [f64; 6] = [0.0, 0.0, 1.0, 0.0, 1.0, 2.0];
const PRED_VEL: [f64; 6] = [2.0, 0.0, 0.0, 3.0, 0.0, 0.0];
const LABEL_POS: [f64; 6] = [0.0, 1.0, 1.0, 1.0, 2.0, 2.0];
const LABEL_VEL: [f64; 6] = [2.0, 1.0, 1.0, 4.0, 0.0, 0.0];

fn inputs<'a>(pad: Option<&'a [bool]>, mu: &'a [f64], ls: &'a [f64]) -> LossInputs<'a> {
    LossInputs {
        shape: SHAPE,
        predicted_position: &PRED_POS,
        predicted_velocity: &PRED_VEL,
        label_position: &LABEL_POS,
        label_velocity: &LABEL_VEL,
        is_pad: pad,
        mu,
        log_sigma_x2: ls,
    }
}

fn weights() -> LossWeights {
    LossWeights {
        dt_s: 0.5,
        ..LossWeights::default()
    }
}

#[test]
fn every_term_matches_the_hand_computation() {
    let mu = [1.0, 0.0];
    let ls = [0.0, 2.0_f64.ln()];
    let t = policy_loss(&inputs(None, &mu, &ls), &weights()).unwrap();
    // |0-0| + |0-1| + |1-1| + |0-1| + |1-2| + |2-2| = 3 over 6 elements.
    assert!((t.position - 0.5).abs() < 1e-15);
    // |2-2| + |0-1| + |0-1| + |3-4| + 0 + 0 = 3 over 6.
    assert!((t.velocity - 0.5).abs() < 1e-15);
    // h=0: (1-0)/0.5 - 2 = 0, (0-0)/0.5 - 0 = 0; h=1: (1-1)/0.5 - 0 = 0, (2-0)/0.5 - 3 = 1.
    // Mean over the 2 differences of the per-step L1 norm: 0.5.
    assert!((t.consistency - 0.5).abs() < 1e-15);
    // -0.5 (1 + 0 - 1 - 1) + -0.5 (1 + ln 2 - 0 - 2) = 0.5 + 0.5 (1 - ln 2).
    let kl = 0.5 + 0.5 * (1.0 - 2.0_f64.ln());
    assert!((t.kl - kl).abs() < 1e-15);
    let total = 0.5 + 0.1 * 0.5 + 0.1 * 0.5 + 10.0 * kl;
    assert!((t.total - total).abs() < 1e-12, "{t:?}");
}

#[test]
fn padded_steps_are_left_out_like_lerobot_action_is_pad() {
    let pad = [false, false, true];
    let t = policy_loss(&inputs(Some(&pad), &[], &[]), &weights()).unwrap();
    assert!((t.position - 2.0 / 4.0).abs() < 1e-15);
    assert!((t.velocity - 3.0 / 4.0).abs() < 1e-15);
    assert!(
        t.consistency.abs() < 1e-15,
        "only h = 0 is valid, and it is consistent"
    );
    assert_eq!(t.kl, 0.0);
    // All padded: LeRobot divides by clamp_min(1), giving 0.
    let t = policy_loss(&inputs(Some(&[true; 3]), &[], &[]), &weights()).unwrap();
    assert_eq!((t.position, t.velocity, t.consistency), (0.0, 0.0, 0.0));
}

#[test]
fn default_weights_are_the_papers() {
    let w = LossWeights::default();
    assert_eq!((w.velocity, w.consistency, w.kl), (0.1, 0.1, 10.0));
    assert!((w.dt_s - 1.0 / 30.0).abs() < 1e-15);
}

#[test]
fn velocity_labels_are_forward_differences_at_the_recording_rate() {
    let q = [0.0, 1.0, 0.1, 1.5, 0.3, 1.5];
    let mut v = [0.0; 6];
    velocity_labels(&q, 2, 0.1, &mut v).unwrap();
    // (q1 - q0) / dt, (q2 - q1) / dt, and the last frame repeats the previous label.
    let expected = [1.0, 5.0, 2.0, 0.0, 2.0, 0.0];
    for (a, b) in v.iter().zip(expected) {
        assert!((a - b).abs() < 1e-12, "{v:?}");
    }
    let mut one = [7.0];
    velocity_labels(&[0.4], 1, 0.1, &mut one).unwrap();
    assert_eq!(one, [0.0]);
}

#[test]
fn errors_name_what_is_wrong() {
    let mut short = inputs(None, &[], &[]);
    short.label_velocity = &LABEL_VEL[..5];
    assert_eq!(
        policy_loss(&short, &weights()),
        Err(LossError::Length {
            what: "label_velocity",
            expected: 6,
            actual: 5
        })
    );
    let bad_dt = LossWeights {
        dt_s: 0.0,
        ..LossWeights::default()
    };
    assert!(matches!(
        policy_loss(&inputs(None, &[], &[]), &bad_dt),
        Err(LossError::Weight { what: "dt_s", .. })
    ));
    assert!(matches!(
        kl_to_standard_normal(&[0.0, 1.0], &[0.0], 1),
        Err(LossError::LatentShape { .. })
    ));
    let mut v = [0.0; 3];
    assert!(velocity_labels(&[0.0; 4], 2, 0.1, &mut v).is_err());
    assert!(
        !LossError::Weight {
            what: "kl",
            value: f64::NAN
        }
        .to_string()
        .is_empty()
    );
}

proptest! {
    /// The objective is non-negative, zero exactly for perfect, self-consistent
    /// predictions with a standard-normal posterior, and ignores padded values.
    #[test]
    fn loss_is_nonnegative_and_zero_at_the_labels(
        q in prop::collection::vec(-2.0_f64..2.0, 8),
        noise in prop::collection::vec(-1.0_f64..1.0, 8),
        junk in -100.0_f64..100.0,
    ) {
        let shape = ChunkShape { batch: 2, steps: 2, joints: 2 };
        let dt = 1.0 / 30.0;
        // Velocities consistent with the positions inside each chunk.
        let mut v = vec![0.0; 8];
        for b in 0..2 {
            for j in 0..2 {
                let s = (q[b * 4 + 2 + j] - q[b * 4 + j]) / dt;
                v[b * 4 + j] = s;
                v[b * 4 + 2 + j] = s;
            }
        }
        let zeros = [0.0; 4];
        let perfect = LossInputs {
            shape, predicted_position: &q, predicted_velocity: &v,
            label_position: &q, label_velocity: &v, is_pad: None, mu: &zeros, log_sigma_x2: &zeros,
        };
        let t = policy_loss(&perfect, &LossWeights::default()).unwrap();
        prop_assert!(t.total.abs() < 1e-9, "{t:?}");
        let noisy: Vec<f64> = q.iter().zip(&noise).map(|(a, b)| a + b).collect();
        let t = policy_loss(&LossInputs { predicted_position: &noisy, ..perfect }, &LossWeights::default()).unwrap();
        prop_assert!(t.total >= 0.0 && t.position >= 0.0 && t.consistency >= 0.0);
        // Padding the last step of chunk 1 makes its values irrelevant.
        let pad = [false, false, false, true];
        let mut changed = noisy.clone();
        changed[6] = junk;
        changed[7] = -junk;
        let a = policy_loss(&LossInputs { predicted_position: &noisy, is_pad: Some(&pad), ..perfect }, &LossWeights::default()).unwrap();
        let b = policy_loss(&LossInputs { predicted_position: &changed, is_pad: Some(&pad), ..perfect }, &LossWeights::default()).unwrap();
        prop_assert_eq!(a, b);
    }
}

proptest! {
    /// The gradient matches central finite differences of the total loss (away from the
    /// kinks of |x|, which random inputs avoid almost surely).
    #[test]
    fn gradients_match_finite_differences(
        pp in prop::collection::vec(-1.0_f64..1.0, 12),
        pv in prop::collection::vec(-1.0_f64..1.0, 12),
        lp in prop::collection::vec(-1.0_f64..1.0, 12),
        lv in prop::collection::vec(-1.0_f64..1.0, 12),
        mu in prop::collection::vec(-1.0_f64..1.0, 4),
        ls in prop::collection::vec(-1.0_f64..1.0, 4),
        pad_last in any::<bool>(),
    ) {
        use tonav_policy::losses::{LossGradients, policy_loss_and_gradients};
        let shape = ChunkShape { batch: 2, steps: 3, joints: 2 };
        let pad = [false, false, false, false, false, pad_last];
        let w = LossWeights { dt_s: 0.5, ..LossWeights::default() };
        let total = |pp: &[f64], pv: &[f64], mu: &[f64], ls: &[f64]| {
            policy_loss(&LossInputs {
                shape, predicted_position: pp, predicted_velocity: pv, label_position: &lp,
                label_velocity: &lv, is_pad: Some(&pad), mu, log_sigma_x2: ls,
            }, &w).unwrap().total
        };
        let (mut gp, mut gv, mut gm, mut gl) = (vec![0.0; 12], vec![0.0; 12], vec![0.0; 4], vec![0.0; 4]);
        let t = policy_loss_and_gradients(
            &LossInputs { shape, predicted_position: &pp, predicted_velocity: &pv, label_position: &lp,
                label_velocity: &lv, is_pad: Some(&pad), mu: &mu, log_sigma_x2: &ls },
            &w,
            &mut LossGradients { predicted_position: &mut gp, predicted_velocity: &mut gv, mu: &mut gm, log_sigma_x2: &mut gl },
        ).unwrap();
        prop_assert_eq!(t.total, total(&pp, &pv, &mu, &ls));
        let d = 1e-7;
        let check = |grad: &[f64], base: &[f64], f: &dyn Fn(&[f64]) -> f64| -> Result<(), TestCaseError> {
            for i in 0..base.len() {
                let (mut hi, mut lo) = (base.to_vec(), base.to_vec());
                hi[i] += d;
                lo[i] -= d;
                let numeric = (f(&hi) - f(&lo)) / (2.0 * d);
                prop_assert!((numeric - grad[i]).abs() < 1e-5, "slot {}: numeric {} vs {}", i, numeric, grad[i]);
            }
            Ok(())
        };
        check(&gp, &pp, &|x| total(x, &pv, &mu, &ls))?;
        check(&gv, &pv, &|x| total(&pp, x, &mu, &ls))?;
        check(&gm, &mu, &|x| total(&pp, &pv, x, &ls))?;
        check(&gl, &ls, &|x| total(&pp, &pv, &mu, x))?;
    }
}

/// The fixture shared with the training plugin (`python/lerobot_policy_act_velocity`,
/// written by its `scripts/make_loss_fixture.py` from the PyTorch loss): both sides
/// must give its expected terms to 1e-6.
#[test]
fn policy_loss_matches_the_training_plugin_on_the_shared_fixture() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/loss_fixture.json"
    ))
    .unwrap();
    let fixture: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert!(cases.len() >= 3, "the fixture has {} cases", cases.len());
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let count = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap() as usize;
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let shape = ChunkShape {
            batch: count(&case["shape"], "batch"),
            steps: count(&case["shape"], "steps"),
            joints: count(&case["shape"], "joints"),
        };
        let is_pad: Option<Vec<bool>> = case["is_pad"]
            .as_array()
            .map(|a| a.iter().map(|x| x.as_bool().unwrap()).collect());
        let (pp, pv, lp, lv, mu, ls) = (
            floats(&case["predicted_position"]),
            floats(&case["predicted_velocity"]),
            floats(&case["label_position"]),
            floats(&case["label_velocity"]),
            floats(&case["mu"]),
            floats(&case["log_sigma_x2"]),
        );
        let w = &case["weights"];
        let weights = LossWeights {
            velocity: w["velocity"].as_f64().unwrap(),
            consistency: w["consistency"].as_f64().unwrap(),
            kl: w["kl"].as_f64().unwrap(),
            dt_s: w["dt_s"].as_f64().unwrap(),
        };
        let terms = policy_loss(
            &LossInputs {
                shape,
                predicted_position: &pp,
                predicted_velocity: &pv,
                label_position: &lp,
                label_velocity: &lv,
                is_pad: is_pad.as_deref(),
                mu: &mu,
                log_sigma_x2: &ls,
            },
            &weights,
        )
        .unwrap();
        let e = &case["expected"];
        for (what, got) in [
            ("position", terms.position),
            ("velocity", terms.velocity),
            ("consistency", terms.consistency),
            ("kl", terms.kl),
            ("total", terms.total),
        ] {
            let want = e[what].as_f64().unwrap();
            assert!(
                (got - want).abs() <= 1e-6,
                "case {name}: {what} {got} (Rust) vs {want} (PyTorch)"
            );
        }
    }
}
