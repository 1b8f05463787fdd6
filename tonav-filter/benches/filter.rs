//! 6-state / 3-measurement constant-velocity problem at dt = 1/200 s: ns per
//! predict + update for each delay mode (f64 and f32), against `adskalman` and a plain
//! dense nalgebra Joseph-form filter, in one process. Criterion measures each variant;
//! a final pass times them all back to back (median of 7 x 100k steps) and prints the
//! ratios.

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Instant;

use adskalman::{
    KalmanFilterNoControl, ObservationModel, StateAndCovariance, TransitionModelLinearNoControl,
};
use criterion::{Criterion, criterion_group};
use nalgebra::{
    Isometry3, Matrix3, Matrix3x6, Matrix6, Matrix6x3, OMatrix, OVector, Point3, RealField,
    Translation3, U3, U6, UnitQuaternion, Vector3, Vector6,
};
use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{
    DelayMode, EgoMotionKf, FaceNormalConfig, FaceNormalKf, FilterConfig, NormalObservation,
    PlaneFitConfig, PlaneFitter, PointObservation,
};

const DT_NS: i64 = 5_000_000;
const DT: f64 = 0.005;
const Q_PSD: f64 = 0.5;
const R_STD: f64 = 0.02;
const LEN: usize = 1 << 14;

/// A pre-generated run: per step the camera motion, and the target in every tick's
/// camera frame (observations are read from it with noise).
struct Track {
    moving: Vec<CameraMotion<f64>>,
    target_moving: Vec<Point3<f64>>,
    target_static: Vec<Point3<f64>>,
}

fn track() -> Track {
    let mut state = 0x1234_5678_9abc_def1u64;
    let mut normal = move || {
        // xorshift + a sum of uniforms: plenty for benchmark noise.
        let mut acc = 0.0;
        for _ in 0..4 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            acc += (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        acc * 1.732
    };
    let (mut moving, mut target_moving, mut target_static) = (vec![], vec![], vec![]);
    let mut world_from_camera = Isometry3::<f64>::identity();
    let (mut p, v) = (Vector3::new(0.2, -0.1, 3.0), Vector3::new(0.1, 0.0, -0.05));
    for n in 0..LEN {
        let t = n as f64 * DT;
        let step = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.3 * DT),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3 * (0.7 * t).sin() * DT, 0.0)),
        );
        world_from_camera *= step;
        p += v * DT;
        if n % 4000 == 0 {
            // Keep the target ahead of the camera forever.
            world_from_camera = Isometry3::identity();
            p = Vector3::new(0.2, -0.1, 3.0);
        }
        moving.push(CameraMotion {
            current_from_previous: step.inverse(),
        });
        let noise = Vector3::new(normal(), normal(), normal()) * R_STD;
        target_moving.push(world_from_camera.inverse_transform_point(&Point3::from(p)) + noise);
        target_static.push(Point3::from(p) + noise);
    }
    Track {
        moving,
        target_moving,
        target_static,
    }
}

/// One of this crate's filters on the track: `delay` ticks of latency, ego-motion or not.
struct Ours<T: RealField + Copy, const N: usize> {
    kf: EgoMotionKf<T, N, 8>,
    now: Timestamp,
    n: usize,
    delay: usize,
    ego: bool,
}

impl<T: RealField + Copy, const N: usize> Ours<T, N> {
    fn new(mode: DelayMode, delay: usize, ego: bool) -> Self {
        let config = FilterConfig {
            accel_psd_m2_s3: nalgebra::convert(Q_PSD),
            gate_probability: None,
            correlate_delay_noise: true,
            ..FilterConfig::default()
        }
        .with_delay_mode(mode);
        let now = Timestamp::from_millis(10).unwrap();
        let mut kf = EgoMotionKf::with_capacities(config, now).unwrap();
        let first = PointObservation::isotropic(
            now,
            Point3::new(0.2, -0.1, 3.0).cast::<T>(),
            nalgebra::convert(1.0),
        )
        .unwrap();
        assert!(kf.update(&first).unwrap().is_fused());
        let mut me = Self {
            kf,
            now,
            n: 0,
            delay,
            ego,
        };
        // Fill the history.
        for _ in 0..N + 10 {
            me.step_with(track_cache());
        }
        me
    }

    #[inline]
    fn step_with(&mut self, track: &Track) {
        self.n += 1;
        let i = self.n % LEN;
        self.now = self.now.checked_add(TimeDelta::from_nanos(DT_NS)).unwrap();
        let motion = if self.ego {
            cast_motion::<T>(&track.moving[i])
        } else {
            CameraMotion::identity()
        };
        self.kf.predict(self.now, black_box(&motion)).unwrap();
        if self.n <= self.delay {
            return;
        }
        let j = (self.n - self.delay) % LEN;
        let point = if self.ego {
            track.target_moving[j]
        } else {
            track.target_static[j]
        };
        let capture = self
            .now
            .checked_sub(TimeDelta::from_nanos(DT_NS * self.delay as i64))
            .unwrap();
        let obs = PointObservation {
            capture,
            point_m: black_box(point).cast::<T>(),
            covariance_m2: Matrix3::from_diagonal_element(nalgebra::convert(R_STD * R_STD)),
        };
        let _ = black_box(self.kf.update(&obs).unwrap());
    }
}

fn cast_motion<T: RealField + Copy>(m: &CameraMotion<f64>) -> CameraMotion<T> {
    CameraMotion {
        current_from_previous: m.current_from_previous.cast::<T>(),
    }
}

fn track_cache() -> &'static Track {
    static TRACK: std::sync::OnceLock<Track> = std::sync::OnceLock::new();
    TRACK.get_or_init(track)
}

/// A plain dense nalgebra Joseph-form filter (`F` dense 6x6, optionally with the
/// ego-motion rotation in it).
struct Dense {
    x: Vector6<f64>,
    p: Matrix6<f64>,
    q: Matrix6<f64>,
    h: Matrix3x6<f64>,
    r: Matrix3<f64>,
    n: usize,
    ego: bool,
}

impl Dense {
    fn new(ego: bool) -> Self {
        let mut x = Vector6::zeros();
        x.fixed_rows_mut::<3>(0)
            .copy_from(&Vector3::new(0.2, -0.1, 3.0));
        Self {
            x,
            p: Matrix6::identity(),
            q: q_matrix(),
            h: Matrix3x6::identity(),
            r: Matrix3::from_diagonal_element(R_STD * R_STD),
            n: 0,
            ego,
        }
    }

    #[inline]
    fn step_with(&mut self, track: &Track) {
        self.n += 1;
        let i = self.n % LEN;
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::from_diagonal_element(DT));
        let mut c = Vector6::zeros();
        let z = if self.ego {
            let m = black_box(&track.moving[i]).current_from_previous;
            let rot = m.rotation.to_rotation_matrix().into_inner();
            let mut b = Matrix6::zeros();
            b.fixed_view_mut::<3, 3>(0, 0).copy_from(&rot);
            b.fixed_view_mut::<3, 3>(3, 3).copy_from(&rot);
            f = b * f;
            c.fixed_rows_mut::<3>(0).copy_from(&m.translation.vector);
            track.target_moving[i]
        } else {
            track.target_static[i]
        };
        self.x = f * self.x + c;
        self.p = f * self.p * f.transpose() + self.q;
        let s = self.h * self.p * self.h.transpose() + self.r;
        let s_inv = s.cholesky().unwrap().inverse();
        let pht: Matrix6x3<f64> = self.p * self.h.transpose();
        let k = pht * s_inv;
        let y = black_box(z).coords - self.h * self.x;
        self.x += k * y;
        let i_kh = Matrix6::identity() - k * self.h;
        self.p = i_kh * self.p * i_kh.transpose() + k * self.r * k.transpose();
        black_box(&self.x);
    }
}

fn q_matrix() -> Matrix6<f64> {
    let mut q = Matrix6::zeros();
    for i in 0..3 {
        q[(i, i)] = Q_PSD * DT.powi(3) / 3.0;
        q[(i, i + 3)] = Q_PSD * DT * DT / 2.0;
        q[(i + 3, i)] = Q_PSD * DT * DT / 2.0;
        q[(i + 3, i + 3)] = Q_PSD * DT;
    }
    q
}

struct AdsMotion {
    f: OMatrix<f64, U6, U6>,
    ft: OMatrix<f64, U6, U6>,
    q: OMatrix<f64, U6, U6>,
}

impl TransitionModelLinearNoControl<f64, U6> for AdsMotion {
    fn F(&self) -> &OMatrix<f64, U6, U6> {
        &self.f
    }
    fn FT(&self) -> &OMatrix<f64, U6, U6> {
        &self.ft
    }
    fn Q(&self) -> &OMatrix<f64, U6, U6> {
        &self.q
    }
}

struct AdsObs {
    h: OMatrix<f64, U3, U6>,
    ht: OMatrix<f64, U6, U3>,
    r: OMatrix<f64, U3, U3>,
}

impl ObservationModel<f64, U6, U3> for AdsObs {
    fn H(&self) -> &OMatrix<f64, U3, U6> {
        &self.h
    }
    fn HT(&self) -> &OMatrix<f64, U6, U3> {
        &self.ht
    }
    fn R(&self) -> &OMatrix<f64, U3, U3> {
        &self.r
    }
}

struct Ads {
    motion: AdsMotion,
    obs: AdsObs,
    est: StateAndCovariance<f64, U6>,
    n: usize,
}

impl Ads {
    fn new() -> Self {
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::from_diagonal_element(DT));
        let h = Matrix3x6::identity();
        let mut x = OVector::<f64, U6>::zeros();
        x.fixed_rows_mut::<3>(0)
            .copy_from(&Vector3::new(0.2, -0.1, 3.0));
        Self {
            motion: AdsMotion {
                f,
                ft: f.transpose(),
                q: q_matrix(),
            },
            obs: AdsObs {
                h,
                ht: h.transpose(),
                r: Matrix3::from_diagonal_element(R_STD * R_STD),
            },
            est: StateAndCovariance::new(x, Matrix6::identity()),
            n: 0,
        }
    }

    #[inline]
    fn step_with(&mut self, track: &Track) {
        self.n += 1;
        let z = black_box(track.target_static[self.n % LEN]).coords;
        let kf = KalmanFilterNoControl::new(&self.motion, &self.obs);
        self.est = kf.step(&self.est, &z).unwrap();
        black_box(&self.est);
    }
}

trait Stepper {
    fn step(&mut self, track: &Track);
}
impl<T: RealField + Copy, const N: usize> Stepper for Ours<T, N> {
    fn step(&mut self, track: &Track) {
        self.step_with(track);
    }
}
impl Stepper for Dense {
    fn step(&mut self, track: &Track) {
        self.step_with(track);
    }
}
impl Stepper for Ads {
    fn step(&mut self, track: &Track) {
        self.step_with(track);
    }
}

fn variants() -> Vec<(&'static str, Box<dyn Stepper>)> {
    vec![
        ("adskalman 0.18 (static camera)", Box::new(Ads::new())),
        (
            "dense nalgebra Joseph (static camera)",
            Box::new(Dense::new(false)),
        ),
        (
            "dense nalgebra Joseph (ego-motion F)",
            Box::new(Dense::new(true)),
        ),
        (
            "tonav f64 Exact (static, no delay)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Exact, 0, false)),
        ),
        (
            "tonav f64 Uncompensated (ego, 50 ms)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Uncompensated, 10, true)),
        ),
        (
            "tonav f64 Transform (ego, 50 ms)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Transform, 10, true)),
        ),
        (
            "tonav f64 Exact (ego, 50 ms)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Exact, 10, true)),
        ),
        (
            "tonav f64 Replay (ego, 50 ms = 10 steps)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Replay, 10, true)),
        ),
        (
            "tonav f64 Replay (ego, 100 steps)",
            Box::new(Ours::<f64, 128>::new(DelayMode::Replay, 100, true)),
        ),
        (
            "tonav f32 Exact (static, no delay)",
            Box::new(Ours::<f32, 128>::new(DelayMode::Exact, 0, false)),
        ),
        (
            "tonav f32 Exact (ego, 50 ms)",
            Box::new(Ours::<f32, 128>::new(DelayMode::Exact, 10, true)),
        ),
        (
            "tonav f32 Replay (ego, 100 steps)",
            Box::new(Ours::<f32, 128>::new(DelayMode::Replay, 100, true)),
        ),
    ]
}

fn bench(c: &mut Criterion) {
    let track = track_cache();
    let mut group = c.benchmark_group("predict+update");
    for (name, mut stepper) in variants() {
        group.bench_function(name, |b| b.iter(|| stepper.step(track)));
    }
    group.finish();
}

/// Median ns/step over 7 repetitions of `steps` steps, all variants interleaved per
/// repetition so that machine noise hits them alike.
fn ratio_table(steps: usize) {
    let track = track_cache();
    let mut all = variants();
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); all.len()];
    for _ in 0..7 {
        for (k, (name, stepper)) in all.iter_mut().enumerate() {
            let n = if name.contains("100 steps") {
                steps / 20
            } else {
                steps
            };
            let t = Instant::now();
            for _ in 0..n {
                stepper.step(track);
            }
            samples[k].push(t.elapsed().as_nanos() as f64 / n as f64);
        }
    }
    let medians: Vec<f64> = samples
        .iter_mut()
        .map(|s| {
            s.sort_by(f64::total_cmp);
            s[s.len() / 2]
        })
        .collect();
    let ads = medians[0];
    let dense_ego = medians[2];
    println!(
        "\nns per predict+update (median of 7 x {steps} steps; Replay 100: {} steps)",
        steps / 20
    );
    println!(
        "{:<44} {:>10} {:>14} {:>16}",
        "variant", "ns/step", "adskalman / x", "dense ego / x"
    );
    for ((name, _), m) in all.iter().zip(&medians) {
        println!(
            "{:<44} {:>10.1} {:>14.2} {:>16.2}",
            name,
            m,
            ads / m,
            dense_ego / m
        );
    }
}

/// 256 points of a face 1.2 m ahead turned 0.3 rad, 2 mm depth noise along the rays,
/// the given fraction of them on a background 0.2-0.8 m behind.
fn face_points(outlier_every: usize) -> Vec<Point3<f64>> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..256)
        .map(|i| {
            let (a, b) = (uniform() - 0.5, uniform() - 0.5);
            let p = Vector3::new(
                0.3 * a * 0.3f64.cos(),
                0.2 * b,
                1.2 + 0.3 * a * 0.3f64.sin(),
            );
            let ray = p / p.norm();
            let noise = (uniform() + uniform() + uniform() + uniform() - 2.0) * 1.732 * 0.002;
            let mut q = p + ray * noise;
            if outlier_every > 0 && i % outlier_every == 0 {
                q += ray * (0.2 + 0.6 * uniform());
            }
            Point3::from(q)
        })
        .collect()
}

/// The in-process baseline of the fit: one least-squares (PCA) plane, centroid and
/// scatter in two passes and nalgebra's 3x3 symmetric eigen-decomposition.
fn least_squares_normal(points: &[Point3<f64>]) -> Vector3<f64> {
    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let mut s = Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        s += d * d.transpose();
    }
    let e = nalgebra::SymmetricEigen::new(s);
    e.eigenvectors.column(e.eigenvalues.imin()).into_owned()
}

/// `FaceNormalKf` at 200 Hz with a yawing camera, one normal per tick captured 10
/// ticks (50 ms) earlier.
struct NormalStepper {
    kf: FaceNormalKf<f64, 64>,
    now: Timestamp,
    n: u32,
    step: CameraMotion<f64>,
}

impl NormalStepper {
    fn new() -> Self {
        let now = Timestamp::from_millis(1_000).unwrap();
        let mut me = Self {
            kf: FaceNormalKf::with_capacity(FaceNormalConfig::default(), now).unwrap(),
            now,
            n: 0,
            step: CameraMotion {
                current_from_previous: Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, -0.001),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.002, 0.0)),
                ),
            },
        };
        for _ in 0..80 {
            me.step();
        }
        me
    }

    fn normal_at(n: u32) -> nalgebra::Unit<Vector3<f64>> {
        // The face normal in the camera frame of tick `n` (yaw 0.002 rad per tick).
        let yaw = -0.2 + 0.002 * f64::from(n % 200);
        UnitQuaternion::from_scaled_axis(Vector3::y() * yaw)
            * nalgebra::Unit::new_unchecked(-Vector3::z())
    }

    fn step(&mut self) {
        self.n += 1;
        if self.n.is_multiple_of(200) {
            // Keep the scenario bounded: restart the filter's view.
            self.kf.clear();
        }
        self.now = self.now.checked_add(TimeDelta::from_nanos(DT_NS)).unwrap();
        self.kf.predict(self.now, black_box(&self.step)).unwrap();
        let capture = self
            .now
            .checked_sub(TimeDelta::from_nanos(10 * DT_NS))
            .unwrap();
        let obs = NormalObservation::isotropic(capture, Self::normal_at(self.n), 0.02).unwrap();
        let _ = black_box(self.kf.update(black_box(&obs)));
    }
}

fn bench_face_normal(c: &mut Criterion) {
    let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
    let mut group = c.benchmark_group("face_normal");
    for (name, every) in [
        ("fit 256 points, no outliers", 0),
        ("fit 256 points, 1/7 outliers", 7),
    ] {
        let template = face_points(every);
        let mut buf = template.clone();
        group.bench_function(name, |b| {
            b.iter(|| {
                buf.copy_from_slice(&template);
                black_box(fitter.fit(black_box(&mut buf)).unwrap())
            })
        });
    }
    let template = face_points(0);
    group.bench_function("baseline: least-squares PCA plane, 256 points", |b| {
        b.iter(|| black_box(least_squares_normal(black_box(&template))))
    });
    let mut stepper = NormalStepper::new();
    group.bench_function("FaceNormalKf predict + 50 ms delayed update", |b| {
        b.iter(|| stepper.step())
    });
    group.finish();
}

/// Median ns over 7 interleaved repetitions: the fit against its least-squares baseline,
/// the normal filter's step against the position filter's (`Exact`, ego-motion, 50 ms).
fn face_normal_table(reps: usize) {
    let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
    let clean = face_points(0);
    let dirty = face_points(7);
    let mut buf = clean.clone();
    let mut normal = NormalStepper::new();
    let mut position = Ours::<f64, 128>::new(DelayMode::Exact, 10, true);
    let track = track_cache();
    let mut samples = [vec![], vec![], vec![], vec![], vec![]];
    for _ in 0..7 {
        let t = Instant::now();
        for _ in 0..reps {
            black_box(least_squares_normal(black_box(&clean)));
        }
        samples[0].push(t.elapsed().as_nanos() as f64 / reps as f64);
        for (k, template) in [(1, &clean), (2, &dirty)] {
            let t = Instant::now();
            for _ in 0..reps {
                buf.copy_from_slice(template);
                black_box(fitter.fit(black_box(&mut buf)).unwrap());
            }
            samples[k].push(t.elapsed().as_nanos() as f64 / reps as f64);
        }
        let t = Instant::now();
        for _ in 0..reps * 20 {
            normal.step();
        }
        samples[3].push(t.elapsed().as_nanos() as f64 / (reps * 20) as f64);
        let t = Instant::now();
        for _ in 0..reps * 20 {
            position.step_with(track);
        }
        samples[4].push(t.elapsed().as_nanos() as f64 / (reps * 20) as f64);
    }
    let m: Vec<f64> = samples
        .iter_mut()
        .map(|s| {
            s.sort_by(f64::total_cmp);
            s[s.len() / 2]
        })
        .collect();
    println!("\nface normal, ns (median of 7 interleaved repetitions)");
    println!(
        "{:<58} {:>10.1}",
        "least-squares PCA plane, 256 points (baseline)", m[0]
    );
    println!(
        "{:<58} {:>10.1}  ({:.1}x baseline)",
        "robust fit, 256 points, no outliers",
        m[1],
        m[1] / m[0]
    );
    println!(
        "{:<58} {:>10.1}  ({:.1}x baseline)",
        "robust fit, 256 points, 1/7 outliers",
        m[2],
        m[2] / m[0]
    );
    println!(
        "{:<58} {:>10.1}",
        "FaceNormalKf predict + 50 ms delayed update", m[3]
    );
    println!(
        "{:<58} {:>10.1}",
        "EgoMotionKf Exact predict + update, ego-motion, 50 ms", m[4]
    );
}

criterion_group! {
    name = face_normal_benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench_face_normal
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--profile") {
        // Spin one variant (for `perf record`): --profile <name substring>.
        let want = args.get(i + 1).cloned().unwrap_or_default();
        let steps: usize = args
            .get(i + 2)
            .and_then(|s| s.parse().ok())
            .unwrap_or(3_000_000);
        let track = track_cache();
        for (name, mut stepper) in variants() {
            if name.contains(want.as_str()) {
                println!("profiling {name}");
                for _ in 0..steps {
                    stepper.step(track);
                }
                return;
            }
        }
        return;
    }
    if args.iter().any(|a| a == "--face-normal-only") {
        // The interleaved table alone (criterion's own pass: `-- face_normal`).
        face_normal_table(2_000);
        return;
    }
    let quick = args.iter().any(|a| a == "--ratios-only");
    if !quick {
        benches();
        face_normal_benches();
        criterion::Criterion::default()
            .configure_from_args()
            .final_summary();
    }
    ratio_table(100_000);
    face_normal_table(2_000);
}
