//! Property tests of the invariants tonav-core promises.
// Strategy helpers outside `#[test]` functions build known-valid values.
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use proptest::prelude::*;
use tonav_core::{
    ActionVelocity, ActionVelocityChunk, CameraIntrinsics, CameraMotion, CoreError, DepthImage,
    DepthRange, JointLimits, JointVector, Mask, MaskObservation, TimeDelta, Timestamp,
};

fn intrinsics() -> impl Strategy<Value = CameraIntrinsics> {
    (
        50.0..2000.0f64,
        50.0..2000.0f64,
        0.0..1280.0f64,
        0.0..960.0f64,
        1u32..2000,
        1u32..2000,
    )
        .prop_map(|(fx, fy, cx, cy, w, h)| CameraIntrinsics::new(fx, fy, cx, cy, w, h).unwrap())
}

fn pose() -> impl Strategy<Value = Isometry3<f64>> {
    (
        prop::array::uniform3(-5.0..5.0f64),
        prop::array::uniform3(-3.0..3.0f64),
    )
        .prop_map(|(t, r)| Isometry3::new(Vector3::from(t), Vector3::from(r)))
}

/// Sort-based reference median (mean of the two middle values for an even count).
fn reference_median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn back_project_inverts_project(
        k in intrinsics(),
        x in -10.0..10.0f64, y in -10.0..10.0f64, z in 0.01..50.0f64,
    ) {
        let p = Point3::new(x, y, z);
        let uv = k.project(&p).unwrap();
        let back = k.back_project(&uv, z).unwrap();
        prop_assert!((back - p).norm() <= 1e-12 * (1.0 + p.coords.norm()), "{p} -> {uv} -> {back}");
    }

    #[test]
    fn project_rejects_points_not_in_front(k in intrinsics(), x in -10.0..10.0f64, z in -50.0..=0.0f64) {
        prop_assert_eq!(k.project(&Point3::new(x, 0.0, z)), None);
        prop_assert_eq!(k.back_project(&Point2::new(x, 0.0), z), None);
    }

    #[test]
    fn mask_medians_equal_sort_reference(
        w in 1u32..24, h in 1u32..24,
        seed_mask in prop::collection::vec(any::<bool>(), 24 * 24),
        seed_depth in prop::collection::vec(0u16..12_000, 24 * 24),
        metres in any::<bool>(),
    ) {
        let n = (w * h) as usize;
        let mask: Vec<u8> = seed_mask[..n].iter().map(|&b| u8::from(b)).collect();
        let depth_mm = &seed_depth[..n];
        let depth_m: Vec<f32> = depth_mm.iter().map(|&d| f32::from(d) / 1000.0).collect();
        let k = CameraIntrinsics::new(300.0, 310.0, f64::from(w) / 2.0, f64::from(h) / 2.0, w, h).unwrap();
        let range = DepthRange::new(0.3, 9.0).unwrap();
        let depth = if metres {
            DepthImage::from_metres(w, h, &depth_m).unwrap()
        } else {
            DepthImage::from_millimetres(w, h, depth_mm).unwrap()
        };
        let mut scratch = vec![0.0f32; n];
        let got = MaskObservation::from_mask(&Mask::new(w, h, &mask).unwrap(), &depth, &k, &range, &mut scratch);

        let sel: Vec<usize> = (0..n).filter(|&i| mask[i] != 0).collect();
        if sel.is_empty() {
            prop_assert_eq!(got, Err(CoreError::EmptyMask));
            return Ok(());
        }
        let depths: Vec<f64> = sel
            .iter()
            .map(|&i| if metres { f64::from(depth_m[i]) } else { f64::from(depth_mm[i]) / 1000.0 })
            .filter(|&d| d > 0.0 && range.contains(d))
            .collect();
        if depths.is_empty() {
            prop_assert_eq!(got, Err(CoreError::NoValidDepth { mask_pixels: sel.len() }));
            return Ok(());
        }
        let obs = got.unwrap();
        let u = reference_median(sel.iter().map(|&i| (i % w as usize) as f64).collect());
        let v = reference_median(sel.iter().map(|&i| (i / w as usize) as f64).collect());
        let d = if metres {
            reference_median(depths.clone())
        } else {
            // The implementation takes the median in millimetres, then scales.
            reference_median(depths.iter().map(|d| (d * 1000.0).round()).collect()) / 1000.0
        };
        prop_assert_eq!(obs.pixel, Point2::new(u, v));
        prop_assert!((obs.depth_m - d).abs() <= 1e-12, "{} vs {}", obs.depth_m, d);
        prop_assert_eq!(obs.valid_depth_pixels, depths.len());
        prop_assert_eq!(obs.point_camera, k.back_project(&obs.pixel, obs.depth_m).unwrap());
    }

    #[test]
    fn timestamp_arithmetic_never_wraps(t in any::<u64>(), d in any::<i64>(), e in any::<u64>()) {
        let ts = Timestamp::from_nanos(t);
        let dt = TimeDelta::from_nanos(d);
        let in_u64 = |x: i128| (0..=i128::from(u64::MAX)).contains(&x).then_some(x as u64);
        prop_assert_eq!(ts.checked_add(dt).map(Timestamp::as_nanos), in_u64(i128::from(t) + i128::from(d)));
        prop_assert_eq!(ts.checked_sub(dt).map(Timestamp::as_nanos), in_u64(i128::from(t) - i128::from(d)));
        let since = i128::from(t) - i128::from(e);
        let fits = (i128::from(i64::MIN)..=i128::from(i64::MAX)).contains(&since);
        prop_assert_eq!(
            ts.checked_since(Timestamp::from_nanos(e)).map(TimeDelta::as_nanos),
            fits.then_some(since as i64)
        );
        let sat = ts.saturating_add(dt).as_nanos();
        prop_assert_eq!(i128::from(sat), (i128::from(t) + i128::from(d)).clamp(0, i128::from(u64::MAX)));
    }

    #[test]
    fn time_delta_arithmetic_never_wraps(a in any::<i64>(), b in any::<i64>(), f in -1000i64..1000) {
        let (x, y) = (TimeDelta::from_nanos(a), TimeDelta::from_nanos(b));
        let fit = |v: i128| i64::try_from(v).ok();
        prop_assert_eq!(x.checked_add(y).map(TimeDelta::as_nanos), fit(i128::from(a) + i128::from(b)));
        prop_assert_eq!(x.checked_sub(y).map(TimeDelta::as_nanos), fit(i128::from(a) - i128::from(b)));
        prop_assert_eq!(x.checked_mul(f).map(TimeDelta::as_nanos), fit(i128::from(a) * i128::from(f)));
        prop_assert_eq!(x.checked_neg().map(TimeDelta::as_nanos), fit(-i128::from(a)));
    }

    #[test]
    fn seconds_round_trip_to_the_nanosecond(nanos in 0u64..(1u64 << 50)) {
        let t = Timestamp::from_nanos(nanos);
        prop_assert_eq!(Timestamp::from_secs_f64(t.as_secs_f64()).unwrap(), t);
        let signed = nanos as i64 - (1i64 << 49);
        let d = TimeDelta::from_nanos(signed);
        prop_assert_eq!(TimeDelta::from_secs_f64(d.as_secs_f64()).unwrap(), d);
    }

    #[test]
    fn clamped_joints_respect_limits(q in prop::array::uniform6(-100.0..100.0f64)) {
        let l = JointLimits::piper();
        let q = JointVector::from(q);
        prop_assert!(l.contains_position(&l.clamp_position(&q)));
        let v = l.clamp_velocity(&q);
        let e = l.clamp_effort(&q);
        for i in 0..6 {
            prop_assert!(v[i].abs() <= l.velocity_max_rad_s()[i]);
            prop_assert!(e[i].abs() <= l.effort_max_nm()[i]);
        }
    }

    #[test]
    fn chunk_never_exceeds_capacity_and_times_increase(pushes in 0usize..50, step_ns in 1i64..100_000_000) {
        let mut c = ActionVelocityChunk::<7, 30>::new(Timestamp::from_nanos(5), TimeDelta::from_nanos(step_ns)).unwrap();
        let s = ActionVelocity::new(JointVector::repeat(0.1), JointVector::repeat(-0.1));
        for i in 0..pushes {
            let r = c.push(s);
            prop_assert_eq!(r.is_ok(), i < 30);
        }
        prop_assert_eq!(c.len(), pushes.min(30));
        for i in 1..c.len() {
            prop_assert_eq!(
                c.sample_time(i).unwrap().checked_since(c.sample_time(i - 1).unwrap()),
                Some(TimeDelta::from_nanos(step_ns))
            );
        }
        prop_assert_eq!(c.sample_time(c.len()), None);
    }

    #[test]
    fn camera_motion_moves_points_like_the_poses(a in pose(), b in pose(), extr in pose(), p in prop::array::uniform3(-5.0..5.0f64)) {
        let m = CameraMotion::from_odometry(&a, &b, &extr);
        let p_prev = Point3::from(p);
        let world = a * extr * p_prev;
        let expected = (b * extr).inverse() * world;
        prop_assert!((m.current_from_previous * p_prev - expected).norm() < 1e-9);
    }

    #[test]
    fn camera_motion_from_a_rotation_matrix_is_that_motion(a in pose(), s in 1.001..2.0f64) {
        let r = a.rotation.to_rotation_matrix().into_inner();
        let t = a.translation.vector;
        let m = CameraMotion::from_rotation_translation(&r, &t).unwrap();
        let p = Point3::new(0.3, -1.2, 2.5);
        prop_assert!((m.current_from_previous * p - (r * p + t)).norm() < 1e-9);
        // A scaled or reflected matrix is not a rotation.
        let scaled = matches!(
            CameraMotion::from_rotation_translation(&(r * s), &t),
            Err(CoreError::NotARotation { .. })
        );
        let reflected = matches!(
            CameraMotion::from_rotation_translation(&(-r), &t),
            Err(CoreError::NotARotation { .. })
        );
        let mut bad = t;
        bad.x = f64::NAN;
        let nan = matches!(
            CameraMotion::from_rotation_translation(&r, &bad),
            Err(CoreError::NotFinite { .. })
        );
        prop_assert!(scaled && reflected && nan);
    }
}

#[test]
fn display_formats_seconds() {
    assert_eq!(
        Timestamp::from_nanos(1_000_000_001).to_string(),
        "1.000000001 s"
    );
    assert_eq!(TimeDelta::from_millis(-1500).to_string(), "-1.500000000 s");
}

#[cfg(feature = "serde")]
#[test]
fn serde_round_trip() {
    use tonav_core::{BaseTwist, JointState, NavStep};
    let js = JointState::<3>::at_rest(
        Timestamp::from_nanos(42),
        JointVector::from([0.1, -0.2, 0.3]),
    );
    let text = serde_json::to_string(&js).unwrap();
    assert_eq!(serde_json::from_str::<JointState<3>>(&text).unwrap(), js);
    let steps = [
        NavStep::Forward { metres: 1.5 },
        NavStep::TurnToward { bearing_rad: -0.3 },
        NavStep::Stop,
    ];
    let text = serde_json::to_string(&steps).unwrap();
    assert_eq!(serde_json::from_str::<Vec<NavStep>>(&text).unwrap(), steps);
    let t = BaseTwist::new(0.2, 0.0, -0.1);
    assert_eq!(
        serde_json::from_str::<BaseTwist>(&serde_json::to_string(&t).unwrap()).unwrap(),
        t
    );
    assert_eq!(
        serde_json::to_string(&Timestamp::from_nanos(7)).unwrap(),
        "7"
    );
}
