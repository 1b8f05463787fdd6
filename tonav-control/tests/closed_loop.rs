//! Closed-loop simulations on a kinematic unicycle: the AAM controller reaching `Ready`,
//! the sub-goal executor completing plans, and the safety filter keeping the base out
//! of walls.
// Test helpers outside #[test] functions unwrap and panic on purpose: a failure is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use core::f64::consts::PI;

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;
use tonav_control::{
    AamConfig, AamController, AamMode, ControlError, NormalAlignment, NormalEstimate, SafetyCheck,
    SubgoalConfig, SubgoalExecutor, SubgoalStatus,
};
use tonav_core::{BaseTwist, CameraIntrinsics, NavStep, TargetEstimate, TimeDelta, Timestamp};

/// Planar kinematic unicycle (with an optional lateral speed for the safety filter).
#[derive(Clone, Copy, Debug)]
struct Unicycle {
    x: f64,
    y: f64,
    yaw: f64,
}

impl Unicycle {
    fn step(&mut self, t: &BaseTwist, dt: f64) {
        let (s, c) = self.yaw.sin_cos();
        self.x += (t.vx_m_s * c - t.vy_m_s * s) * dt;
        self.y += (t.vx_m_s * s + t.vy_m_s * c) * dt;
        self.yaw += t.yaw_rate_rad_s * dt;
    }

    fn world_from_base(&self) -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(self.x, self.y, 0.0),
            Vector3::new(0.0, 0.0, self.yaw),
        )
    }
}

/// Deterministic uniform noise in [-1, 1] (xorshift64*).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (r >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn base_from_camera() -> Isometry3<f64> {
    let rot =
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
    Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.2), rot)
}

const DT_NS: u64 = 4_545_455; // 220 Hz

struct ApproachRun {
    ready_after_s: Option<f64>,
    min_depth_m: f64,
    transitions: usize,
    left_ready: bool,
    final_mode: AamMode,
    final_errors: Option<(f64, f64)>,
}

/// Runs the AAM against a static target at `target_base` (in the start base frame),
/// feeding it the true camera-frame position plus bounded noise.
fn run_approach(
    target_base: Point3<f64>,
    start_yaw: f64,
    noise_lat_m: f64,
    noise_depth_m: f64,
    seed: u64,
    seconds: f64,
) -> ApproachRun {
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    let extrinsic = base_from_camera();
    let mut aam = AamController::new(AamConfig::default(), k, extrinsic).unwrap();
    let mut robot = Unicycle {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let target_world = target_base;
    robot.yaw = start_yaw;
    let mut noise = Noise(seed | 1);
    let mut now = Timestamp::from_nanos(5_000_000_000);
    let dt = DT_NS as f64 / 1e9;
    let mut run = ApproachRun {
        ready_after_s: None,
        min_depth_m: f64::INFINITY,
        transitions: 0,
        left_ready: false,
        final_mode: aam.mode(),
        final_errors: None,
    };
    let mut prev_mode = aam.mode();
    let steps = (seconds / dt) as usize;
    for i in 0..steps {
        let world_from_camera = robot.world_from_base() * extrinsic;
        let p_true = world_from_camera.inverse() * target_world;
        run.min_depth_m = run.min_depth_m.min(p_true.z);
        let p = Point3::new(
            p_true.x + noise_lat_m * noise.next(),
            p_true.y,
            p_true.z + noise_depth_m * noise.next(),
        );
        let est = TargetEstimate {
            stamp: now,
            position_m: p,
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-4,
            last_measurement: Some(Timestamp::from_nanos(now.as_nanos() - 40_000_000)),
        };
        let out = aam.step(now, Some(&est), SafetyCheck::Clear);
        if out.mode != prev_mode {
            run.transitions += 1;
            if prev_mode == AamMode::Ready {
                run.left_ready = true;
            }
            prev_mode = out.mode;
        }
        if out.mode == AamMode::Ready && run.ready_after_s.is_none() {
            run.ready_after_s = Some(i as f64 * dt);
        }
        run.final_mode = out.mode;
        run.final_errors = out.errors.map(|e| (e.e_u, e.e_d_m));
        robot.step(&out.twist, dt);
        now = Timestamp::from_nanos(now.as_nanos() + DT_NS);
    }
    run
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// From random start poses with the target in view, the base reaches `Ready` within
    /// 30 s, never comes closer than `d* - 3 cm`, and stays `Ready`.
    #[test]
    fn aam_reaches_ready_without_overshoot(
        dist in 1.0f64..3.0,
        bearing in -0.25f64..0.25,
        height in 0.1f64..0.3,
        start_yaw in -0.1f64..0.1,
    ) {
        let target = Point3::new(dist * bearing.cos(), dist * bearing.sin(), height);
        let run = run_approach(target, start_yaw, 0.0, 0.0, 1, 35.0);
        let d_star = AamConfig::default().stand_off_m;
        let t = run.ready_after_s;
        prop_assert!(t.is_some_and(|t| t < 30.0), "ready after {t:?}, final {:?}", run.final_mode);
        prop_assert!(run.min_depth_m > d_star - 0.03, "overshoot: min depth {} m", run.min_depth_m);
        prop_assert!(!run.left_ready);
        prop_assert_eq!(run.final_mode, AamMode::Ready);
        let (eu, ed) = run.final_errors.unwrap();
        prop_assert!(eu.abs() < 0.10 && ed.abs() < 0.06);
    }
}

#[test]
fn aam_backs_off_when_too_close() {
    let run = run_approach(Point3::new(0.6, 0.0, 0.2), 0.0, 0.0, 0.0, 1, 20.0);
    assert_eq!(run.final_mode, AamMode::Ready);
    let (_, ed) = run.final_errors.unwrap();
    assert!(ed.abs() < 0.06, "e_d = {ed}");
}

#[test]
fn aam_starts_rotated_and_still_reaches_ready() {
    // Target 2 m ahead in the world, base yawed 0.3 rad away from it.
    let run = run_approach(Point3::new(2.0, 0.0, 0.2), 0.3, 0.0, 0.0, 1, 35.0);
    assert_eq!(run.final_mode, AamMode::Ready);
}

/// Bounded noise on the estimate (±4 mm lateral, ±1 cm in depth on every tick) does not
/// make the mode chatter: Align -> Approach -> Ready, and Ready is never left.
#[test]
fn bounded_noise_does_not_make_the_mode_chatter() {
    for (seed, (dist, bearing)) in [(1.5, 0.2), (2.5, -0.15), (1.2, 0.0), (2.0, 0.1)]
        .into_iter()
        .enumerate()
    {
        let target = Point3::new(dist * f64::cos(bearing), dist * f64::sin(bearing), 0.2);
        let run = run_approach(target, 0.0, 0.004, 0.01, 0x9e37_79b9 + seed as u64, 35.0);
        assert_eq!(run.final_mode, AamMode::Ready, "seed {seed}");
        assert!(!run.left_ready, "seed {seed}: left Ready");
        assert!(
            run.transitions <= 2,
            "seed {seed}: {} transitions",
            run.transitions
        );
    }
}

fn odometry(r: &Unicycle) -> Isometry3<f64> {
    r.world_from_base()
}

/// Runs one step to completion; returns the robot state or the executor's error.
fn run_step(
    exec: &mut SubgoalExecutor,
    robot: &mut Unicycle,
    now: &mut Timestamp,
    step: NavStep,
    efficiency: f64,
    max_s: f64,
) -> Result<SubgoalStatus, ControlError> {
    let dt_ns = 10_000_000u64;
    let dt = dt_ns as f64 / 1e9;
    let c = *exec.config();
    exec.start(step, *now, &odometry(robot))?;
    let mut last = BaseTwist::ZERO;
    for _ in 0..(max_s / dt) as usize {
        *now = Timestamp::from_nanos(now.as_nanos() + dt_ns);
        match exec.update(*now, &odometry(robot))? {
            SubgoalStatus::Running(t) => {
                assert_eq!(t.vy_m_s, 0.0);
                assert!(t.vx_m_s.abs() <= c.max_speed_m_s + 1e-12);
                assert!(t.yaw_rate_rad_s.abs() <= c.max_yaw_rate_rad_s + 1e-12);
                assert!((t.vx_m_s - last.vx_m_s).abs() <= c.max_accel_m_s2 * dt + 1e-12);
                assert!(
                    (t.yaw_rate_rad_s - last.yaw_rate_rad_s).abs()
                        <= c.max_yaw_accel_rad_s2 * dt + 1e-12
                );
                last = t;
                let applied =
                    BaseTwist::new(t.vx_m_s * efficiency, 0.0, t.yaw_rate_rad_s * efficiency);
                robot.step(&applied, dt);
            }
            done => return Ok(done),
        }
    }
    panic!("step {step:?} neither finished nor failed within {max_s} s");
}

fn nav_step() -> impl Strategy<Value = NavStep> {
    prop_oneof![
        // Forward up to 2 m; reverse (blind: no rear sensing) only up to the default
        // `max_reverse_m` of 0.5 m.
        (0.1f64..2.0, any::<bool>()).prop_map(|(m, back)| NavStep::Forward {
            metres: if back { -m / 4.0 } else { m }
        }),
        (0.05f64..3.0, any::<bool>()).prop_map(|(r, neg)| NavStep::Turn {
            radians: if neg { -r } else { r }
        }),
        (-3.0f64..3.0).prop_map(|b| NavStep::TurnToward { bearing_rad: b }),
        Just(NavStep::Stop),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Every step of a random plan completes within its limits and ends within tolerance.
    #[test]
    fn subgoal_plans_complete(
        plan in proptest::collection::vec(nav_step(), 1..6),
        start_yaw in -PI..PI,
    ) {
        let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
        let c = *exec.config();
        let mut robot = Unicycle { x: 0.0, y: 0.0, yaw: start_yaw };
        let mut now = Timestamp::from_nanos(1_000_000_000);
        for step in plan {
            let before = robot;
            let status = run_step(&mut exec, &mut robot, &mut now, step, 1.0, 60.0).unwrap();
            prop_assert_eq!(status, SubgoalStatus::Done);
            match step {
                NavStep::Forward { metres } => {
                    let along = (robot.x - before.x) * before.yaw.cos() + (robot.y - before.y) * before.yaw.sin();
                    prop_assert!((along - metres).abs() <= c.distance_tolerance_m + 1e-9, "{along} vs {metres}");
                }
                NavStep::Turn { radians: a } | NavStep::TurnToward { bearing_rad: a } => {
                    prop_assert!((robot.yaw - before.yaw - a).abs() <= c.angle_tolerance_rad + 1e-9);
                }
                _ => {}
            }
        }
    }
}

#[test]
fn frozen_odometry_is_reported_as_blocked() {
    let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
    let mut robot = Unicycle {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let mut now = Timestamp::from_nanos(0);
    let err = run_step(
        &mut exec,
        &mut robot,
        &mut now,
        NavStep::Forward { metres: 1.0 },
        0.0,
        30.0,
    )
    .unwrap_err();
    assert!(matches!(err, ControlError::StepBlocked { .. }), "{err:?}");
    assert!(exec.active().is_none());
    let err = run_step(
        &mut exec,
        &mut robot,
        &mut now,
        NavStep::Turn { radians: 1.0 },
        0.0,
        30.0,
    )
    .unwrap_err();
    assert!(matches!(err, ControlError::StepBlocked { .. }), "{err:?}");
}

#[test]
fn a_base_that_barely_moves_times_out() {
    let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
    let mut robot = Unicycle {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let mut now = Timestamp::from_nanos(0);
    let err = run_step(
        &mut exec,
        &mut robot,
        &mut now,
        NavStep::Forward { metres: 1.0 },
        0.05,
        60.0,
    )
    .unwrap_err();
    match err {
        ControlError::StepTimeout { elapsed, limit } => {
            assert!(elapsed > limit);
            assert!(limit < TimeDelta::from_millis(15_000));
        }
        e => panic!("expected a timeout, got {e:?}"),
    }
}

#[test]
fn turn_across_the_angle_wrap() {
    let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
    let mut robot = Unicycle {
        x: 0.0,
        y: 0.0,
        yaw: 3.0,
    };
    let mut now = Timestamp::from_nanos(0);
    let st = run_step(
        &mut exec,
        &mut robot,
        &mut now,
        NavStep::Turn { radians: 1.0 },
        1.0,
        30.0,
    )
    .unwrap();
    assert_eq!(st, SubgoalStatus::Done);
    assert!((robot.yaw - 4.0).abs() < 0.03 + 1e-9);
    // A full turn is not mistaken for no turn.
    let before = robot.yaw;
    let st = run_step(
        &mut exec,
        &mut robot,
        &mut now,
        NavStep::Turn { radians: 2.0 * PI },
        1.0,
        60.0,
    )
    .unwrap();
    assert_eq!(st, SubgoalStatus::Done);
    assert!((robot.yaw - before - 2.0 * PI).abs() < 0.03 + 1e-9);
}

#[test]
fn stop_waits_for_the_base_to_settle() {
    let mut exec = SubgoalExecutor::new(SubgoalConfig::default()).unwrap();
    let mut robot = Unicycle {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let mut now = Timestamp::from_nanos(0);
    exec.start(NavStep::Stop, now, &odometry(&robot)).unwrap();
    // The base is still rolling at 0.2 m/s: Stop keeps commanding zero.
    for _ in 0..5 {
        now = Timestamp::from_nanos(now.as_nanos() + 10_000_000);
        robot.step(&BaseTwist::new(0.2, 0.0, 0.0), 0.01);
        assert_eq!(
            exec.update(now, &odometry(&robot)).unwrap(),
            SubgoalStatus::Running(BaseTwist::ZERO)
        );
    }
    now = Timestamp::from_nanos(now.as_nanos() + 10_000_000);
    assert_eq!(
        exec.update(now, &odometry(&robot)).unwrap(),
        SubgoalStatus::Done
    );
}

#[cfg(feature = "qp")]
mod safety {
    use super::*;
    use tonav_control::{
        Footprint, Obstacle, SafetyFilter, SafetyFilterConfig, SafetyVerdict, StopReason,
    };

    const HALF: [f64; 3] = [0.05, 2.0, 0.6];

    fn wall_world(dist: f64, yaw: f64, lateral: f64) -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(dist, lateral, 0.6),
            Vector3::new(0.0, 0.0, yaw),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// A naive constant command straight at a wall (random pose, speed and yaw rate):
        /// the filtered base never enters the wall.
        #[test]
        fn filtered_base_never_enters_the_wall(
            dist in 0.9f64..2.5,
            wall_yaw in -0.8f64..0.8,
            lateral in -0.5f64..0.5,
            speed in 0.1f64..0.5,
            yaw_rate in -0.03f64..0.03,
            sideways in -0.1f64..0.1,
            always_solve in any::<bool>(),
        ) {
            let cfg = SafetyFilterConfig { always_solve, ..SafetyFilterConfig::default() };
            let footprint = Footprint::go2w();
            let mut filter = SafetyFilter::new(cfg, footprint).unwrap();
            let world_from_wall = wall_world(dist, wall_yaw, lateral);
            let half = Vector3::new(HALF[0], HALF[1], HALF[2]);
            let mut robot = Unicycle { x: 0.0, y: 0.0, yaw: 0.0 };
            let naive = BaseTwist::new(speed, sideways, yaw_rate);
            let start = Obstacle::cuboid(&world_from_wall, half).unwrap();
            let initial = SafetyFilter::new(SafetyFilterConfig { margin_m: 0.0, ..cfg }, footprint)
                .unwrap()
                .filter(&BaseTwist::ZERO, TimeDelta::from_millis(10), &[start])
                .min_barrier_m
                .unwrap_or(f64::INFINITY);
            prop_assume!(initial > 0.2, "wall starts too close");
            let dt = 0.01;
            let mut min_clearance = f64::INFINITY;
            let mut acted = 0;
            // Long enough to reach the wall at the commanded speed, plus 4 s.
            let steps = ((dist / speed + 4.0) / dt) as usize;
            for _ in 0..steps {
                let base_from_wall = robot.world_from_base().inverse() * world_from_wall;
                let wall = Obstacle::cuboid(&base_from_wall, half).unwrap();
                let out = filter.filter(&naive, TimeDelta::from_millis(10), &[wall]);
                if out.verdict != SafetyVerdict::Unchanged {
                    acted += 1;
                }
                robot.step(&out.twist, dt);
                // Clearance after the move, measured by parry3d in the new base frame.
                let base_from_wall = robot.world_from_base().inverse() * world_from_wall;
                let probe = Obstacle::cuboid(&base_from_wall, half).unwrap();
                let mut probe_filter = SafetyFilter::new(SafetyFilterConfig { margin_m: 0.0, ..cfg }, footprint).unwrap();
                let clearance = probe_filter
                    .filter(&BaseTwist::ZERO, TimeDelta::from_millis(10), &[probe])
                    .min_barrier_m
                    .unwrap_or(f64::INFINITY);
                min_clearance = min_clearance.min(clearance);
                prop_assert!(clearance > 0.0, "entered the wall: clearance {clearance}");
            }
            prop_assert!(acted > 0, "the filter never acted");
            // With no drift the base must really have reached the wall (the constraint
            // did the work); a drifting base may slide away along an angled wall.
            if yaw_rate == 0.0 && sideways == 0.0 {
                prop_assert!(min_clearance < cfg.margin_m + 0.1, "never got near the wall: {min_clearance}");
            }
        }

        /// The shortcuts (u_des feasible; its box projection feasible) give the QP's own
        /// solution: random commands against random boxes around the base.
        #[test]
        fn shortcuts_agree_with_the_qp(
            vx in -1.0f64..1.0, vy in -0.5f64..0.5, w in -1.5f64..1.5,
            boxes in proptest::collection::vec((0.5f64..1.6, -PI..PI, -1.0f64..1.0), 0..6),
        ) {
            let obs: Vec<Obstacle> = boxes
                .iter()
                .map(|&(r, bearing, yaw)| {
                    let pose = Isometry3::new(
                        Vector3::new(r * bearing.cos(), r * bearing.sin(), 0.3),
                        Vector3::new(0.0, 0.0, yaw),
                    );
                    Obstacle::cuboid(&pose, Vector3::new(0.1, 0.2, 0.3)).unwrap()
                })
                .collect();
            let want = BaseTwist::new(vx, vy, w);
            let dt = TimeDelta::from_millis(50);
            let fast = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w())
                .unwrap()
                .filter(&want, dt, &obs);
            let qp_cfg = SafetyFilterConfig { always_solve: true, ..SafetyFilterConfig::default() };
            let qp = SafetyFilter::new(qp_cfg, Footprint::go2w()).unwrap().filter(&want, dt, &obs);
            let fast_stopped = matches!(fast.verdict, SafetyVerdict::Stopped(_));
            let qp_stopped = matches!(qp.verdict, SafetyVerdict::Stopped(_));
            prop_assert_eq!(fast_stopped, qp_stopped, "{:?} vs {:?}", fast.verdict, qp.verdict);
            prop_assert!((fast.twist.vx_m_s - qp.twist.vx_m_s).abs() < 1e-5);
            prop_assert!((fast.twist.vy_m_s - qp.twist.vy_m_s).abs() < 1e-5);
            prop_assert!((fast.twist.yaw_rate_rad_s - qp.twist.yaw_rate_rad_s).abs() < 1e-5);
        }

        /// With nothing around, the QP itself returns `u_des` (within solver tolerance),
        /// and the fast path returns it bit-exactly.
        #[test]
        fn no_obstacle_returns_the_desired_twist(
            vx in -0.5f64..0.5, vy in -0.3f64..0.3, w in -0.8f64..0.8,
        ) {
            let want = BaseTwist::new(vx, vy, w);
            let solve_cfg = SafetyFilterConfig { always_solve: true, max_step: TimeDelta::from_millis(1000), ..SafetyFilterConfig::default() };
            let mut f = SafetyFilter::new(solve_cfg, Footprint::go2w()).unwrap();
            let out = f.filter(&want, TimeDelta::from_millis(1000), &[]);
            let solved = matches!(out.verdict, SafetyVerdict::Modified { barrier_constraints: 0 });
            prop_assert!(solved);
            prop_assert!((out.twist.vx_m_s - vx).abs() < 1e-9);
            prop_assert!((out.twist.vy_m_s - vy).abs() < 1e-9);
            prop_assert!((out.twist.yaw_rate_rad_s - w).abs() < 1e-9);
            let fast_cfg = SafetyFilterConfig { max_step: TimeDelta::from_millis(1000), ..SafetyFilterConfig::default() };
            let mut f = SafetyFilter::new(fast_cfg, Footprint::go2w()).unwrap();
            let out = f.filter(&want, TimeDelta::from_millis(1000), &[]);
            prop_assert_eq!(out.verdict, SafetyVerdict::Unchanged);
            prop_assert_eq!(out.twist, want);
        }

        /// Whatever is asked, the output obeys the velocity and acceleration limits.
        #[test]
        fn output_obeys_limits(
            cmds in proptest::collection::vec((-3.0f64..3.0, -3.0f64..3.0, -5.0f64..5.0, 1i64..80), 1..30),
        ) {
            let cfg = SafetyFilterConfig::default();
            let mut f = SafetyFilter::new(cfg, Footprint::go2w()).unwrap();
            let mut last = BaseTwist::ZERO;
            for (vx, vy, w, ms) in cmds {
                let dt = TimeDelta::from_millis(ms);
                let out = f.filter(&BaseTwist::new(vx, vy, w), dt, &[]);
                let t = out.twist;
                let h = dt.min(cfg.max_step).as_secs_f64();
                prop_assert!(t.vx_m_s.abs() <= cfg.max_vx_m_s + 1e-9);
                prop_assert!(t.vy_m_s.abs() <= cfg.max_vy_m_s + 1e-9);
                prop_assert!(t.yaw_rate_rad_s.abs() <= cfg.max_yaw_rate_rad_s + 1e-9);
                if !matches!(out.verdict, SafetyVerdict::Stopped(_)) {
                    prop_assert!((t.vx_m_s - last.vx_m_s).abs() <= cfg.max_accel_m_s2 * h + 1e-6);
                    prop_assert!((t.yaw_rate_rad_s - last.yaw_rate_rad_s).abs() <= cfg.max_yaw_accel_rad_s2 * h + 1e-6);
                }
                last = t;
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The selection returns exactly the `k` closest points within the influence
        /// distance, closest first, as a full sort would.
        #[test]
        fn nearest_points_are_the_k_closest(
            pts in proptest::collection::vec((-3.0f64..3.0, -3.0f64..3.0, 0.0f64..0.6), 0..80),
            k in 0usize..20,
        ) {
            let fp = Footprint::go2w();
            let cloud: Vec<Point3<f64>> = pts.iter().map(|&(x, y, z)| Point3::new(x, y, z)).collect();
            let got = tonav_control::nearest_points_as_obstacles(&cloud, &fp, 1.0, 0.0, k).unwrap();
            let mut all: Vec<(f64, usize)> = cloud
                .iter()
                .enumerate()
                .map(|(i, p)| (fp.distance_to_point(p), i))
                .filter(|(d, _)| *d <= 1.0)
                .collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            all.truncate(k);
            let expected: Vec<Obstacle> = all
                .iter()
                .map(|&(_, i)| Obstacle::point(&cloud[i], 0.0).unwrap())
                .collect();
            prop_assert_eq!(got, expected);
        }
    }

    /// Head-on (and angled) walls with a naive constant command and no drift: the base
    /// ends parked just outside the margin, never inside the wall.
    #[test]
    fn naive_command_parks_at_the_margin() {
        let cfg = SafetyFilterConfig::default();
        let footprint = Footprint::go2w();
        for (dist, wall_yaw, speed) in [(1.2, 0.0, 0.3), (2.0, 0.4, 0.5), (1.0, -0.6, 0.1)] {
            let world_from_wall = wall_world(dist, wall_yaw, 0.0);
            let half = Vector3::new(HALF[0], HALF[1], HALF[2]);
            let mut filter = SafetyFilter::new(cfg, footprint).unwrap();
            let mut robot = Unicycle {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            };
            let naive = BaseTwist::new(speed, 0.0, 0.0);
            let mut last_h = f64::INFINITY;
            for _ in 0..3000 {
                let base_from_wall = robot.world_from_base().inverse() * world_from_wall;
                let wall = Obstacle::cuboid(&base_from_wall, half).unwrap();
                let out = filter.filter(&naive, TimeDelta::from_millis(10), &[wall]);
                robot.step(&out.twist, 0.01);
                last_h = out.min_barrier_m.unwrap_or(f64::INFINITY);
                assert!(last_h > -cfg.margin_m, "inside the wall: h = {last_h}");
            }
            // h = clearance - margin converges to 0 from above (to within parry3d's f32
            // rounding, about 1e-7 m here).
            assert!(
                (-1e-5..0.01).contains(&last_h),
                "wall {dist} m at {wall_yaw} rad: h = {last_h}"
            );
        }
    }

    #[test]
    fn infeasible_means_stop() {
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()).unwrap();
        let half = Vector3::new(0.05, 2.0, 0.6);
        // Inside the margin in front and behind: no twist can increase both clearances.
        let front =
            Obstacle::cuboid(&Isometry3::translation(0.38 + 0.02 + 0.05, 0.0, 0.6), half).unwrap();
        let back =
            Obstacle::cuboid(&Isometry3::translation(-0.38 - 0.02 - 0.05, 0.0, 0.6), half).unwrap();
        let out = f.filter(
            &BaseTwist::new(0.2, 0.0, 0.0),
            TimeDelta::from_millis(10),
            &[front, back],
        );
        assert_eq!(out.verdict, SafetyVerdict::Stopped(StopReason::Infeasible));
        assert!(out.twist.is_zero());
        assert!(out.min_barrier_m.is_some_and(|h| h < 0.0));
    }

    #[test]
    fn unknown_space_holds_the_base_but_never_pushes_it() {
        let fp = Footprint::go2w();
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), fp).unwrap();
        let dt = TimeDelta::from_millis(50);
        // 2 cm beside the body, inside the 5 cm margin.
        let beside = Point3::new(0.0, 0.22 + 0.02, 0.2);
        let occupied = Obstacle::point(&beside, 0.0).unwrap();
        let unknown = [Obstacle::unknown_point(&beside, 0.0).unwrap()];
        // Standing still: an occupied point pushes the base away, unknown space does not.
        let still = BaseTwist::ZERO;
        assert!(f.filter(&still, dt, &[occupied]).twist.vy_m_s < -1e-3);
        f.reset();
        let out = f.filter(&still, dt, &unknown);
        assert_eq!(out.verdict, SafetyVerdict::Unchanged);
        // Towards it: held; away and along it: free.
        f.reset();
        assert!(
            f.filter(&BaseTwist::new(0.0, 0.01, 0.0), dt, &unknown)
                .twist
                .vy_m_s
                .abs()
                < 1e-6
        );
        for free in [
            BaseTwist::new(0.0, -0.01, 0.0),
            BaseTwist::new(0.02, 0.0, 0.0),
        ] {
            f.reset();
            assert_eq!(f.filter(&free, dt, &unknown).twist, free);
        }
    }

    #[test]
    fn convex_hull_and_points_constrain_like_boxes() {
        let fp = Footprint::go2w();
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), fp).unwrap();
        let x0 = 0.38 + 0.15;
        let corners: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                Point3::new(
                    x0 + 0.1 * f64::from(i & 1),
                    if i & 2 == 0 { -1.0 } else { 1.0 },
                    if i & 4 == 0 { 0.0 } else { 1.0 },
                )
            })
            .collect();
        let hull = Obstacle::convex_hull(&corners).unwrap();
        let out = f.filter(
            &BaseTwist::new(0.04, 0.0, 0.0),
            TimeDelta::from_millis(50),
            &[hull],
        );
        // h = 0.15 - 0.05 = 0.1 m: at most alpha h = 0.15 m/s, so 0.04 passes.
        assert_eq!(out.verdict, SafetyVerdict::Unchanged);
        assert!((out.min_barrier_m.unwrap() - 0.10).abs() < 1e-4);
        let cloud = [
            Point3::new(0.38 + 0.06, 0.0, 0.2),
            Point3::new(3.0, 0.0, 0.2),
        ];
        let pts = tonav_control::nearest_points_as_obstacles(&cloud, &fp, 1.5, 0.0, 16).unwrap();
        assert_eq!(pts.len(), 1);
        f.reset();
        let out = f.filter(
            &BaseTwist::new(0.04, 0.0, 0.0),
            TimeDelta::from_millis(50),
            &pts,
        );
        assert!(matches!(
            out.verdict,
            SafetyVerdict::Modified {
                barrier_constraints: 1
            }
        ));
        assert!(out.twist.vx_m_s <= 1.5 * 0.01 + 1e-6);
    }
}

/// What an aligned approach reached.
#[derive(Clone, Copy, Debug)]
struct AlignedRun {
    ready_after_s: Option<f64>,
    left_ready: bool,
    final_mode: AamMode,
    /// Camera's offset from the normal line at the end, m.
    lateral_m: f64,
    /// Base heading from the face's inward normal at the end, rad.
    yaw_rad: f64,
    /// Camera-to-target distance along the normal minus `d*` at the end, m.
    stand_off_m: f64,
    /// Closest the camera came to the face plane, along the normal, m.
    min_along_normal_m: f64,
    /// Largest |vy| seen while the normal was withheld, m/s, and at the end of the gap.
    vy_in_gap: (f64, f64),
}

/// The approach tolerances a manipulation asks for: the stand-off within 1.5 cm (the
/// paper's defaults admit 3 cm), the rest default.
fn manipulation_config() -> AamConfig {
    AamConfig {
        ready_enter_ed_m: 0.015,
        ready_exit_ed_m: 0.03,
        ..AamConfig::default()
    }
}

/// The object: target point at the world origin (0.25 m up), its face normal along world
/// -x (the normal line is the x axis). The holonomic base starts with its camera at
/// `(-dist, offset)` and its heading `heading_rad` off the inward normal (+x). The
/// controller gets the true target and normal (plus bounded noise); during
/// `[gap.0, gap.1)` s the normal is reported unreliable.
fn run_aligned(
    dist: f64,
    offset: f64,
    heading_rad: f64,
    noise: Option<u64>,
    gap: (f64, f64),
    seconds: f64,
) -> AlignedRun {
    let k = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
    let extrinsic = base_from_camera();
    let mut aam = AamController::with_alignment(
        manipulation_config(),
        NormalAlignment::default(),
        k,
        extrinsic,
    )
    .unwrap();
    let cam_x = extrinsic.translation.vector.x;
    let mut robot = Unicycle {
        x: -dist - cam_x * heading_rad.cos(),
        y: offset - cam_x * heading_rad.sin(),
        yaw: heading_rad,
    };
    let target_world = Point3::new(0.0, 0.0, 0.25);
    let normal_world = -Vector3::x();
    let mut noise = noise.map(Noise);
    let mut now = Timestamp::from_nanos(5_000_000_000);
    let dt = DT_NS as f64 / 1e9;
    let d_star = aam.config().stand_off_m;
    let mut run = AlignedRun {
        ready_after_s: None,
        left_ready: false,
        final_mode: aam.mode(),
        lateral_m: f64::NAN,
        yaw_rad: f64::NAN,
        stand_off_m: f64::NAN,
        min_along_normal_m: f64::INFINITY,
        vy_in_gap: (0.0, 0.0),
    };
    for i in 0..(seconds / dt) as usize {
        let t_s = i as f64 * dt;
        let world_from_camera = robot.world_from_base() * extrinsic;
        let cam = world_from_camera.translation.vector;
        run.min_along_normal_m = run.min_along_normal_m.min(-cam.x);
        let camera_from_world = world_from_camera.inverse();
        let mut p = camera_from_world * target_world;
        let mut n = camera_from_world.rotation * normal_world;
        if let Some(nz) = noise.as_mut() {
            p.x += 0.004 * nz.next();
            p.z += 0.01 * nz.next();
            n = UnitQuaternion::from_euler_angles(0.0, 0.5f64.to_radians() * nz.next(), 0.0) * n;
        }
        let est = TargetEstimate {
            stamp: now,
            position_m: p,
            velocity_m_s: Vector3::zeros(),
            covariance: Matrix6::identity() * 1e-4,
            last_measurement: Some(Timestamp::from_nanos(now.as_nanos() - 40_000_000)),
        };
        let in_gap = t_s >= gap.0 && t_s < gap.1;
        let normal = NormalEstimate::new(Unit::new_unchecked(n), !in_gap);
        let out = aam.step_with_normal(now, Some(&est), Some(&normal), SafetyCheck::Clear);
        if in_gap {
            run.vy_in_gap.0 = run.vy_in_gap.0.max(out.twist.vy_m_s.abs());
            run.vy_in_gap.1 = out.twist.vy_m_s.abs();
        }
        if run.final_mode == AamMode::Ready && out.mode != AamMode::Ready {
            run.left_ready = true;
        }
        if out.mode == AamMode::Ready && run.ready_after_s.is_none() {
            run.ready_after_s = Some(t_s);
        }
        run.final_mode = out.mode;
        robot.step(&out.twist, dt);
        now = Timestamp::from_nanos(now.as_nanos() + DT_NS);
    }
    let cam = (robot.world_from_base() * extrinsic).translation.vector;
    run.lateral_m = cam.y;
    run.yaw_rad = robot.yaw;
    run.stand_off_m = -cam.x - d_star;
    run
}

/// Whether the target is comfortably in the image at the start (`|e_u| < 0.8`).
fn in_view(dist: f64, offset: f64, heading_rad: f64) -> bool {
    // Bearing of the target from the camera, in the base frame.
    let bearing = f64::atan2(-offset, dist) - heading_rad;
    (600.0 * bearing.tan() / 320.0).abs() < 0.8 && bearing.abs() < 1.0
}

/// Over a grid of starts 15–45° off the normal and up to ±0.3 m aside (those with the
/// target in view), the aligned approach reaches `Ready` and stays there, within 2 cm of
/// the normal line, 2° of the normal and 1.5 cm of the stand-off (with
/// [`manipulation_config`]); it never gets closer than 3 cm inside `d*`. Run with `--nocapture` for the figures.
#[test]
fn aligned_approach_reaches_ready_on_the_normal_from_many_starts() {
    let d_star = manipulation_config().stand_off_m;
    let (mut n, mut worst_lat, mut worst_yaw, mut worst_d, mut worst_t) =
        (0, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut sum_t = 0.0;
    let mut min_clearance = f64::INFINITY;
    for dist in [1.0, 1.25, 1.5, 1.75, 2.0] {
        for offset in [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3] {
            for step in 0..14 {
                let deg = if step < 7 {
                    15.0 + 5.0 * f64::from(step)
                } else {
                    -15.0 - 5.0 * f64::from(step - 7)
                };
                let heading = f64::to_radians(deg);
                if !in_view(dist, offset, heading) {
                    continue;
                }
                let run = run_aligned(dist, offset, heading, None, (-1.0, -1.0), 40.0);
                let label = format!("start {dist} m, {offset:+} m, {deg:+}°: {run:?}");
                assert_eq!(run.final_mode, AamMode::Ready, "{label}");
                assert!(!run.left_ready, "{label}");
                assert!(run.lateral_m.abs() <= 0.02, "{label}");
                assert!(run.yaw_rad.abs() <= 2f64.to_radians(), "{label}");
                assert!(run.stand_off_m.abs() <= 0.015, "{label}");
                assert!(run.min_along_normal_m > d_star - 0.03, "{label}");
                n += 1;
                let t = run.ready_after_s.unwrap();
                sum_t += t;
                worst_t = worst_t.max(t);
                worst_lat = worst_lat.max(run.lateral_m.abs());
                worst_yaw = worst_yaw.max(run.yaw_rad.abs());
                worst_d = worst_d.max(run.stand_off_m.abs());
                min_clearance = min_clearance.min(run.min_along_normal_m - d_star);
            }
        }
    }
    assert!(n >= 100, "only {n} starts had the target in view");
    println!(
        "aligned approach, {n} starts: all Ready; worst |lateral| {:.1} mm, |yaw| {:.2}°, |stand-off| {:.1} mm; \
         time to Ready mean {:.1} s, worst {:.1} s; closest {:.1} mm from d*",
        worst_lat * 1e3,
        worst_yaw.to_degrees(),
        worst_d * 1e3,
        sum_t / f64::from(n),
        worst_t,
        min_clearance * 1e3
    );
}

/// The same with bounded noise on every tick (±4 mm lateral, ±1 cm depth on the target,
/// ±0.5° on the normal): still `Ready` without leaving it.
#[test]
fn aligned_approach_under_bounded_noise() {
    for (seed, (dist, offset, deg)) in [
        (1.5, 0.3, -30.0),
        (1.2, -0.3, 20.0),
        (2.0, 0.1, -25.0),
        (1.0, -0.2, 15.0),
    ]
    .into_iter()
    .enumerate()
    {
        assert!(in_view(dist, offset, f64::to_radians(deg)));
        let run = run_aligned(
            dist,
            offset,
            f64::to_radians(deg),
            Some(0x9e37_79b9 + seed as u64),
            (-1.0, -1.0),
            40.0,
        );
        let label = format!("seed {seed}: {run:?}");
        assert_eq!(run.final_mode, AamMode::Ready, "{label}");
        assert!(!run.left_ready, "{label}");
        assert!(
            run.lateral_m.abs() <= 0.02 && run.yaw_rad.abs() <= 2f64.to_radians(),
            "{label}"
        );
        assert!(run.stand_off_m.abs() <= 0.02, "{label}");
    }
}

/// The normal is reported unreliable for 3 s in the middle of the approach: the lateral
/// speed ramps to zero within its acceleration limit and stays zero, `Ready` waits for
/// the normal, and the approach then completes.
#[test]
fn aligned_approach_survives_a_lost_normal() {
    let run = run_aligned(1.5, 0.3, f64::to_radians(-30.0), None, (1.5, 4.5), 40.0);
    let a = NormalAlignment::default();
    assert!(run.vy_in_gap.0 <= a.max_lateral_m_s + 1e-12);
    assert_eq!(run.vy_in_gap.1, 0.0, "{run:?}");
    assert!(run.ready_after_s.is_some_and(|t| t > 4.5), "{run:?}");
    assert_eq!(run.final_mode, AamMode::Ready);
    assert!(
        run.lateral_m.abs() <= 0.02 && run.yaw_rad.abs() <= 2f64.to_radians(),
        "{run:?}"
    );
}
