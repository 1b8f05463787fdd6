//! The face normal: invariants of the robust plane fit (order of the points, rotation of
//! the scene, outliers, the covariance) and of `FaceNormalKf` (convergence under
//! ego-motion with delayed measurements, equality with fusing at the capture time,
//! a symmetric positive-definite covariance, errors that change nothing).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;
use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{
    FaceNormalConfig, FaceNormalKf, FilterError, GateOutcome, NormalObservation, PlaneFit,
    PlaneFitConfig, PlaneFitter, RobustLoss,
};

fn unit(v: Vector3<f64>) -> Unit<Vector3<f64>> {
    Unit::try_new(v, 0.0).unwrap()
}

/// A tangent basis of `n` for the tests (independent of the crate's).
fn basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = unit(helper - n * n.dot(&helper)).into_inner();
    (b1, n.cross(&b1))
}

/// A planar patch seen by the camera: its normal (towards the camera), centre, size.
#[derive(Clone, Debug)]
struct Scene {
    normal: Unit<Vector3<f64>>,
    centre: Point3<f64>,
    half_size_m: f64,
}

fn scene() -> impl Strategy<Value = Scene> {
    (
        -0.7..0.7f64,
        -0.5..0.5f64,
        -0.3..0.3f64,
        -0.2..0.2f64,
        0.8..2.5f64,
        0.1..0.3f64,
    )
        .prop_map(|(yaw, pitch, cx, cy, depth, half_size_m)| {
            let r = UnitQuaternion::from_euler_angles(pitch, yaw, 0.0);
            Scene {
                normal: r * Unit::new_unchecked(-Vector3::z()),
                centre: Point3::new(cx * depth, cy * depth, depth),
                half_size_m,
            }
        })
}

/// `n` points of the patch with depth noise along the line of sight (std `noise_m`), from
/// a seeded generator; the first `outliers` points are moved onto a background surface
/// 0.15-1 m further along their ray, or scattered in front of the face.
fn sample(scene: &Scene, n: usize, noise_m: f64, outliers: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut s = seed | 1;
    let mut uniform = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let (b1, b2) = basis(&scene.normal);
    (0..n)
        .map(|i| {
            let a = (uniform() * 2.0 - 1.0) * scene.half_size_m;
            let b = (uniform() * 2.0 - 1.0) * scene.half_size_m;
            let p = scene.centre + b1 * a + b2 * b;
            let ray = unit(p.coords).into_inner();
            // Gaussian-ish noise: a sum of uniforms, unit variance.
            let g = (0..4).map(|_| uniform() - 0.5).sum::<f64>() * 1.732;
            let p = p + ray * (g * noise_m);
            if i < outliers {
                if i % 3 == 2 {
                    // A flying pixel between the camera and the face.
                    p - ray * (0.1 + 0.5 * uniform())
                } else {
                    p + ray * (0.15 + 0.85 * uniform())
                }
            } else {
                p
            }
        })
        .collect()
}

fn fitter() -> PlaneFitter<f64> {
    PlaneFitter::new(PlaneFitConfig::default()).unwrap()
}

fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

fn assert_covariance_ok(fit: &PlaneFit<f64>) {
    let c = fit.normal_covariance;
    assert_eq!(c, c.transpose(), "not exactly symmetric");
    let n = fit.normal.into_inner();
    let scale = c.amax();
    assert!((c * n).amax() <= 1e-9 * scale, "not orthogonal to n: {c}");
    let (b1, b2) = basis(&n);
    let t = nalgebra::Matrix2::new(
        b1.dot(&(c * b1)),
        b1.dot(&(c * b2)),
        b2.dot(&(c * b1)),
        b2.dot(&(c * b2)),
    );
    assert!(
        t[(0, 0)] > 0.0 && t.determinant() > 0.0,
        "not PD on the tangent plane: {t}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// The fit does not depend on the order of the points (to rounding).
    #[test]
    fn fit_is_invariant_to_point_order(
        scene in scene(),
        seed in any::<u64>(),
        outliers in 0..60usize,
        order in Just((0..256usize).collect::<Vec<_>>()).prop_shuffle(),
    ) {
        let points = sample(&scene, 256, 0.004, outliers, seed);
        let mut a = points.clone();
        let mut b: Vec<_> = order.iter().map(|&i| points[i]).collect();
        let (fa, fb) = (fitter().fit(&mut a).unwrap(), fitter().fit(&mut b).unwrap());
        prop_assert!(angle(&fa.normal, &fb.normal) < 1e-9, "{:?} vs {:?}", fa.normal, fb.normal);
        prop_assert!((fa.distance_m - fb.distance_m).abs() < 1e-9);
        prop_assert_eq!(fa.inliers, fb.inliers);
        prop_assert!((fa.normal_covariance - fb.normal_covariance).amax()
            <= 1e-6 * fa.normal_covariance.amax());
    }

    /// Rotating the whole scene about the camera centre rotates the fitted normal with
    /// it: fit the rotated points, rotate the normal back, and it is the same.
    #[test]
    fn fit_is_equivariant_under_rotation(
        scene in scene(),
        seed in any::<u64>(),
        outliers in 0..60usize,
        axis_angle in prop::array::uniform3(-1.5..1.5f64),
    ) {
        let r = UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle));
        let points = sample(&scene, 256, 0.004, outliers, seed);
        let mut rotated: Vec<_> = points.iter().map(|p| r * p).collect();
        let mut plain = points;
        let f0 = fitter().fit(&mut plain).unwrap();
        let f1 = fitter().fit(&mut rotated).unwrap();
        let back = r.inverse() * f1.normal;
        prop_assert!(angle(&f0.normal, &back) < 1e-8, "{:?} vs {:?}", f0.normal, back);
        prop_assert!((f0.distance_m - f1.distance_m).abs() < 1e-8);
        let cov_back = r.inverse().to_rotation_matrix().matrix()
            * f1.normal_covariance
            * r.to_rotation_matrix().matrix();
        prop_assert!((f0.normal_covariance - cov_back).amax()
            <= 1e-5 * f0.normal_covariance.amax());
    }

    /// Up to 30% outliers (background behind the face, flying pixels in front) move
    /// the Tukey normal by little more than the noise does: within 5 standard deviations
    /// (or 0.01 rad) of the truth and within 4 standard deviations of the fit on the inliers alone; the
    /// covariance is symmetric and positive definite on the tangent plane. Huber's
    /// loss keeps a bounded pull from every outlier (it is not redescending): it is held
    /// to 5% outliers and 0.05 rad.
    #[test]
    fn outliers_do_not_move_the_normal(
        scene in scene(),
        seed in any::<u64>(),
        outlier_fraction in 0.0..0.3f64,
        huber in any::<bool>(),
    ) {
        let n = 256;
        let fraction = if huber { outlier_fraction / 6.0 } else { outlier_fraction };
        let outliers = (fraction * n as f64) as usize;
        let config = PlaneFitConfig {
            loss: if huber { RobustLoss::huber() } else { RobustLoss::tukey() },
            ..PlaneFitConfig::default()
        };
        let fitter = PlaneFitter::new(config).unwrap();
        let mut all = sample(&scene, n, 0.004, outliers, seed);
        let mut clean = all[outliers..].to_vec();
        let fit = fitter.fit(&mut all).unwrap();
        let reference = fitter.fit(&mut clean).unwrap();
        assert_covariance_ok(&fit);
        assert_covariance_ok(&reference);
        let truth = scene.normal.into_inner();
        let std = reference.normal_covariance.trace().sqrt();
        let to_truth = if huber { 0.05 } else { (5.0 * std).max(0.01) };
        prop_assert!(angle(&fit.normal, &truth) < to_truth,
            "{} off the truth (std {std})", angle(&fit.normal, &truth));
        let allowed = if huber { 0.05 } else { 4.0 * std };
        prop_assert!(angle(&fit.normal, &reference.normal) < allowed,
            "{} from the inlier-only fit (std {std})", angle(&fit.normal, &reference.normal));
        prop_assert!(fit.inliers + outliers >= n - n / 50 - outliers / 3);
        prop_assert!(fit.converged);
    }
}

/// The covariance is calibrated: over many noise draws the normalised squared error of
/// the normal (2 dof) averages about 2.
#[test]
fn normal_covariance_is_consistent() {
    let scene = Scene {
        normal: unit(Vector3::new(0.3, -0.1, -1.0)),
        centre: Point3::new(0.1, 0.0, 1.5),
        half_size_m: 0.2,
    };
    let runs = 400;
    let mut nees = 0.0;
    for seed in 1..=runs {
        let mut points = sample(&scene, 128, 0.005, 0, seed * 7919);
        let fit = fitter().fit(&mut points).unwrap();
        let n = fit.normal.into_inner();
        let (b1, b2) = basis(&n);
        let c = fit.normal_covariance;
        let t = nalgebra::Matrix2::new(
            b1.dot(&(c * b1)),
            b1.dot(&(c * b2)),
            b2.dot(&(c * b1)),
            b2.dot(&(c * b2)),
        );
        let truth = scene.normal.into_inner();
        let e = nalgebra::Vector2::new(b1.dot(&truth), b2.dot(&truth));
        nees += e.dot(&(t.try_inverse().unwrap() * e));
    }
    let anees = nees / runs as f64;
    // 95% band of the mean of 400 chi-square(2) draws: 2 ± 0.196; a little slack for
    // the noise's non-Gaussian (sum of four uniforms) shape.
    assert!((1.7..2.3).contains(&anees), "ANEES {anees}");
}

// ---------------------------------------------------------------------------------
// FaceNormalKf

const START_NS: u64 = 2_000_000_000;

#[derive(Clone, Debug)]
struct Step {
    dt_ns: u64,
    rot: [f64; 3],
    trans: [f64; 3],
    /// Observation captured `delay` ticks before arrival, with this tangent noise.
    obs: Option<(usize, [f64; 2])>,
}

fn steps(max_delay: usize) -> impl Strategy<Value = Vec<Step>> {
    prop::collection::vec(
        (
            2_000_000..8_000_000u64,
            prop::array::uniform3(-0.02..0.02f64),
            prop::array::uniform3(-0.01..0.01f64),
            prop::option::weighted(0.2, (0..=max_delay, prop::array::uniform2(-1.0..1.0f64))),
        )
            .prop_map(|(dt_ns, rot, trans, obs)| Step {
                dt_ns,
                rot,
                trans,
                obs,
            }),
        60..200,
    )
}

/// The run: per tick the stamp, the camera motion, the true normal in that tick's
/// frame, and the observations arriving (captured at an earlier tick).
struct Run {
    stamps: Vec<Timestamp>,
    motions: Vec<CameraMotion<f64>>,
    truth: Vec<Vector3<f64>>,
    arrivals: Vec<Vec<NormalObservation<f64>>>,
}

fn run(world_normal: Vector3<f64>, spec: &[Step], std_rad: f64) -> Run {
    let mut stamps = vec![Timestamp::from_nanos(START_NS)];
    let mut camera_from_world = Isometry3::<f64>::identity();
    let mut truth = vec![world_normal];
    let mut motions = vec![CameraMotion::identity()];
    let mut arrivals = vec![vec![]];
    for (k, step) in spec.iter().enumerate() {
        let motion = Isometry3::from_parts(
            Translation3::from(Vector3::from(step.trans)),
            UnitQuaternion::from_scaled_axis(Vector3::from(step.rot)),
        );
        camera_from_world = motion * camera_from_world;
        stamps.push(
            stamps[k]
                .checked_add(TimeDelta::from_nanos(step.dt_ns as i64))
                .unwrap(),
        );
        truth.push(camera_from_world.rotation * world_normal);
        motions.push(CameraMotion {
            current_from_previous: motion,
        });
        let mut here = vec![];
        if let Some((delay, noise)) = step.obs {
            let capture = (k + 1).saturating_sub(delay);
            let n = truth[capture];
            let (b1, b2) = basis(&n);
            let tangent = (b1 * noise[0] + b2 * noise[1]) * std_rad;
            let noisy = UnitQuaternion::from_scaled_axis(n.cross(&tangent)) * unit(n);
            here.push(NormalObservation::isotropic(stamps[capture], noisy, std_rad).unwrap());
        }
        arrivals.push(here);
    }
    Run {
        stamps,
        motions,
        truth,
        arrivals,
    }
}

fn assert_filter_spd<const N: usize>(kf: &FaceNormalKf<f64, N>) {
    if let Some(p) = kf.tangent_covariance() {
        assert_eq!(p, p.transpose(), "tangent covariance not exactly symmetric");
        assert!(p[(0, 0)] > 0.0 && p.determinant() > 0.0, "not PD: {p}");
        let n = kf.normal().unwrap().into_inner();
        assert!((n.norm() - 1.0).abs() < 1e-12);
        let (b1, b2) = kf.tangent_basis().unwrap();
        assert!(b1.dot(&n).abs() < 1e-12 && b2.dot(&n).abs() < 1e-12);
        assert!(b1.dot(&b2).abs() < 1e-12);
        assert!((b1.cross(&b2) - n).norm() < 1e-12);
    }
}

fn world_normal() -> impl Strategy<Value = Vector3<f64>> {
    (-0.8..0.8f64, -0.5..0.5f64)
        .prop_map(|(yaw, pitch)| UnitQuaternion::from_euler_angles(pitch, yaw, 0.0) * -Vector3::z())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// A static face seen by a turning, moving camera through noisy normals that arrive
    /// up to 20 ticks late: the filtered normal, in the current frame, converges to the
    /// truth there; the covariance stays symmetric positive definite throughout.
    #[test]
    fn fused_normal_converges_under_ego_motion_with_delays(
        world in world_normal(),
        spec in steps(20),
    ) {
        let std_rad = 0.03;
        let r = run(world, &spec, std_rad);
        let config = FaceNormalConfig { normal_psd_rad2_s: 1e-5, ..FaceNormalConfig::default() };
        let mut kf: FaceNormalKf<f64, 32> =
            FaceNormalKf::with_capacity(config, r.stamps[0]).unwrap();
        let mut fused = 0;
        for k in 1..r.stamps.len() {
            kf.predict(r.stamps[k], &r.motions[k]).unwrap();
            assert_filter_spd(&kf);
            for obs in &r.arrivals[k] {
                if kf.update(obs).unwrap().is_fused() {
                    fused += 1;
                }
                assert_filter_spd(&kf);
            }
        }
        let last = r.truth.len() - 1;
        if fused >= 8 {
            let err = angle(&kf.normal().unwrap(), &r.truth[last]);
            let std = kf.trace_rad2().unwrap().sqrt();
            // Well within the noise of the mean of `fused` observations, and within
            // 4 of the filter's own standard deviations.
            prop_assert!(err < 4.0 * std_rad / (fused as f64).sqrt() + 1e-3,
                "error {err} after {fused} fused");
            prop_assert!(err < 4.0 * std.max(1e-4), "error {err} vs std {std}");
        }
    }

    /// With one observation in flight at a time and captures on tick stamps, fusing
    /// it late is exactly fusing it at its capture time and predicting to now.
    #[test]
    fn delayed_update_equals_fusing_at_capture(
        world in world_normal(),
        spec in steps(6),
        psd in 0.0..1e-2f64,
        odom in 0.0..1e-3f64,
    ) {
        let r = run(world, &spec, 0.05);
        let config = FaceNormalConfig {
            normal_psd_rad2_s: psd,
            odom_rotation_psd_rad2_s: odom,
            gate_probability: None,
            ..FaceNormalConfig::default()
        };
        let mut late: FaceNormalKf<f64, 16> =
            FaceNormalKf::with_capacity(config, r.stamps[0]).unwrap();
        let mut oracle: FaceNormalKf<f64, 16> =
            FaceNormalKf::with_capacity(config, r.stamps[0]).unwrap();
        // The observations that keep one in flight: captured at or after the previous
        // arrival.
        let mut last_arrival = r.stamps[0];
        let mut by_capture: Vec<Vec<NormalObservation<f64>>> = vec![vec![]; r.stamps.len()];
        let mut kept: Vec<Vec<NormalObservation<f64>>> = vec![vec![]; r.stamps.len()];
        // (Captures at the start stamp are fused by the oracle before the first tick.)
        for k in 1..r.stamps.len() {
            for obs in &r.arrivals[k] {
                if obs.capture >= last_arrival {
                    last_arrival = r.stamps[k];
                    kept[k].push(*obs);
                    let c = r.stamps.iter().position(|s| *s == obs.capture).unwrap();
                    by_capture[c].push(*obs);
                }
            }
        }
        for obs in &by_capture[0] {
            let _ = oracle.update(obs).unwrap();
        }
        for k in 1..r.stamps.len() {
            late.predict(r.stamps[k], &r.motions[k]).unwrap();
            oracle.predict(r.stamps[k], &r.motions[k]).unwrap();
            for obs in &by_capture[k] {
                let _ = oracle.update(obs).unwrap();
            }
            for obs in &kept[k] {
                let _ = late.update(obs).unwrap();
            }
        }
        match (late.normal(), oracle.normal()) {
            (Some(a), Some(b)) => {
                prop_assert!(angle(&a, &b) < 1e-9, "{:?} vs {:?}", a, b);
                let (ca, cb) = (late.covariance().unwrap(), oracle.covariance().unwrap());
                prop_assert!((ca - cb).amax() <= 1e-9 * cb.amax(), "{ca} vs {cb}");
            }
            (None, None) => {}
            (a, b) => prop_assert!(false, "one filter has a normal: {a:?} vs {b:?}"),
        }
    }
}

#[test]
fn errors_and_rejections_change_nothing() {
    let t0 = Timestamp::from_millis(100).unwrap();
    let mut kf: FaceNormalKf<f64, 8> =
        FaceNormalKf::with_capacity(FaceNormalConfig::default(), t0).unwrap();
    let n = unit(Vector3::new(0.1, 0.0, -1.0));
    let mut now = t0;
    for _ in 0..20 {
        now = now.checked_add(TimeDelta::from_millis(5)).unwrap();
        kf.predict(now, &CameraMotion::identity()).unwrap();
    }
    let first = kf.update(&NormalObservation::isotropic(now, n, 0.02).unwrap());
    assert_eq!(first, Ok(GateOutcome::Initialised));
    let before = kf.clone();
    let bad_cov = Matrix3::from_diagonal(&Vector3::new(1e-4, -1e-4, 1e-4));
    let cases: Vec<Result<GateOutcome<f64>, FilterError>> = vec![
        // From the future, older than the history.
        kf.update(&NormalObservation {
            capture: now.checked_add(TimeDelta::from_nanos(1)).unwrap(),
            normal: n,
            covariance_rad2: Matrix3::identity() * 1e-4,
        }),
        kf.update(&NormalObservation {
            capture: t0,
            normal: n,
            covariance_rad2: Matrix3::identity() * 1e-4,
        }),
        // Not unit, not finite, an indefinite covariance, one with no tangent spread.
        kf.update(&NormalObservation {
            capture: now,
            normal: Unit::new_unchecked(Vector3::new(0.0, 0.0, -2.0)),
            covariance_rad2: Matrix3::identity() * 1e-4,
        }),
        kf.update(&NormalObservation {
            capture: now,
            normal: Unit::new_unchecked(Vector3::new(f64::NAN, 0.0, -1.0)),
            covariance_rad2: Matrix3::identity() * 1e-4,
        }),
        kf.update(&NormalObservation {
            capture: now,
            normal: n,
            covariance_rad2: bad_cov,
        }),
        kf.update(&NormalObservation {
            capture: now,
            normal: n,
            covariance_rad2: n.into_inner() * n.transpose(),
        }),
        kf.predict(now, &CameraMotion::identity())
            .map(|()| GateOutcome::Initialised),
    ];
    for case in &cases {
        assert!(case.is_err(), "{case:?}");
    }
    assert_eq!(kf, before);
    // Gated out: a value, nothing changes.
    let away = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.6) * n;
    let outcome = kf
        .update(&NormalObservation::isotropic(now, away, 0.02).unwrap())
        .unwrap();
    assert!(matches!(outcome, GateOutcome::Rejected { nis } if nis > 13.8));
    assert_eq!(kf, before);
    // Health: fresh and tight now, stale half a second later.
    assert!(kf.is_reliable(now));
    let later = now.checked_add(TimeDelta::from_millis(600)).unwrap();
    assert!(!kf.is_reliable(later));
    let h = kf.health(later);
    assert!(h.has_normal && h.trace_rad2.unwrap() < 0.01);
    kf.clear();
    assert!(!kf.has_normal() && kf.normal().is_none());
}

#[test]
fn config_and_capacity_errors() {
    let t0 = Timestamp::from_millis(1).unwrap();
    assert!(matches!(
        FaceNormalKf::<f64, 1>::with_capacity(FaceNormalConfig::default(), t0),
        Err(FilterError::CapacityTooSmall { .. })
    ));
    let bad = FaceNormalConfig::<f64> {
        normal_psd_rad2_s: -1.0,
        ..FaceNormalConfig::default()
    };
    assert!(matches!(
        FaceNormalKf::new(bad, t0),
        Err(FilterError::OutOfRange {
            what: "normal_psd_rad2_s",
            ..
        })
    ));
    let bad = FaceNormalConfig::<f64> {
        gate_probability: Some(1.0),
        ..FaceNormalConfig::default()
    };
    assert!(FaceNormalKf::new(bad, t0).is_err());
}

/// A plane fit feeds the filter directly, in `f32` too.
#[test]
fn plane_fit_feeds_the_filter_in_f32() {
    let scene = Scene {
        normal: unit(Vector3::new(-0.2, 0.1, -1.0)),
        centre: Point3::new(0.0, 0.05, 1.2),
        half_size_m: 0.15,
    };
    let mut points: Vec<Point3<f32>> = sample(&scene, 200, 0.003, 30, 99)
        .iter()
        .map(|p| p.cast::<f32>())
        .collect();
    let fit = PlaneFitter::<f32>::new(PlaneFitConfig::default())
        .unwrap()
        .fit(&mut points)
        .unwrap();
    assert!(angle(&fit.normal.cast::<f64>(), &scene.normal) < 0.01);
    let t0 = Timestamp::from_millis(50).unwrap();
    let mut kf = FaceNormalKf::<f32>::new(FaceNormalConfig::default(), t0).unwrap();
    let obs = NormalObservation::from_plane_fit(t0, &fit).unwrap();
    assert_eq!(kf.update(&obs), Ok(GateOutcome::Initialised));
    assert!(kf.normal().unwrap().dot(&fit.normal) > 1.0 - 1e-6);
}
