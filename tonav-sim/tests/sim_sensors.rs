//! The simulated sensors: camera depth against analytic distances, segmenter stamps
//! and latency statistics, odometry drift, and the injected faults.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tonav_core::{BaseTwist, JointVector, TimeDelta, Timestamp};
use tonav_hw::{Arm, MobileBase, RgbdCamera, Segmenter};
use tonav_sim::scenario::{BoxSpec, CommandLoss, ObstacleSpec, OdometryBias, Window};
use tonav_sim::{LatencyDistribution, PlanarPose, Scenario, Sim};

fn scenario(name: &str) -> Scenario {
    let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&path).unwrap()
}

/// The drawer scenario with the robot 2 m in front of the cabinet and a perfect,
/// predictable segmenter (tests switch its imperfections on one at a time).
fn drawer_in_view() -> Scenario {
    let mut sc = scenario("drawer");
    sc.robot.start = PlanarPose {
        x_m: 0.5,
        y_m: 0.5,
        yaw_rad: 0.0,
    };
    let s = &mut sc.segmenter;
    s.drop_probability = 0.0;
    s.outlier_probability = 0.0;
    s.mask_noise_probability = 0.0;
    s.max_pending = 10_000;
    sc
}

fn ms(n: i64) -> TimeDelta {
    TimeDelta::from_millis(n)
}

#[test]
fn centre_depth_equals_the_analytic_wall_distance() {
    let mut sc = scenario("drawer");
    sc.room.furniture.clear();
    // Put the principal point on a pixel centre so that pixel's ray is the optical axis.
    sc.robot.camera.principal_px = Some([80.0, 60.0]);
    for yaw in [0.0f64, 0.3, -0.5] {
        // Facing the west wall (x = -3 m) from the room's centre, away from the cabinet.
        let heading = core::f64::consts::PI + yaw;
        sc.robot.start = PlanarPose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: heading,
        };
        let sim = Sim::new(&sc).unwrap();
        let mut cam = sim.camera().unwrap();
        let frame = cam.capture().unwrap();
        let cam_x = 0.36 * heading.cos();
        let expected = (3.0 + cam_x) / yaw.cos();
        let centre = 60 * 160 + 80;
        let depth = frame.depth.depth_m(centre).unwrap();
        println!("yaw {yaw:+.2}: centre depth {depth:.5} m, analytic {expected:.5} m");
        assert!((depth - expected).abs() < 2e-3, "{depth} vs {expected}");
        let wall = sim
            .instances()
            .unwrap()
            .iter()
            .position(|i| i.name == "wall")
            .unwrap();
        assert_eq!(usize::from(cam.instance_ids()[centre]), wall + 1);
    }
}

#[test]
fn frames_are_stamped_at_capture_and_repeat_within_a_frame_period() {
    let sim = Sim::new(&drawer_in_view()).unwrap();
    let mut cam = sim.camera().unwrap();
    sim.advance(ms(100)).unwrap();
    let t0 = cam.capture().unwrap().stamp;
    assert_eq!(t0, sim.now());
    sim.advance(ms(10)).unwrap();
    assert_eq!(
        cam.capture().unwrap().stamp,
        t0,
        "within 1/30 s: the same frame"
    );
    sim.advance(ms(30)).unwrap();
    assert_eq!(cam.capture().unwrap().stamp, sim.now());
}

/// Submits a frame every 10 ms for `duration_ms`, polls every 1 ms, and returns
/// `(captured_at, submitted_at, answered_at, mask pixels)` per answer, plus the
/// target's true pixel count per frame stamp.
fn run_segmenter(
    sc: &Scenario,
    duration_ms: i64,
) -> (
    Vec<(Timestamp, Timestamp, Timestamp, usize)>,
    tonav_sim::SegmenterStats,
) {
    let sim = Sim::new(sc).unwrap();
    let mut cam = sim.camera().unwrap();
    let mut seg = sim.segmenter().unwrap();
    let mut submitted = std::collections::BTreeMap::new();
    let mut answers = Vec::new();
    for step in 0..duration_ms + 400 {
        if step % 10 == 0 && step < duration_ms {
            let frame = cam.capture().unwrap();
            let id = seg.submit(&frame, &sc.task.query).unwrap();
            submitted.insert(id, (frame.stamp, sim.now()));
        }
        while let Some(a) = seg.poll().unwrap() {
            let (stamp, at) = submitted[&a.request];
            assert_eq!(
                a.captured_at, stamp,
                "an answer carries its frame's capture stamp"
            );
            answers.push((stamp, at, sim.now(), a.mask.map_or(0, |m| m.count())));
        }
        sim.step().unwrap();
    }
    (answers, seg.stats())
}

#[test]
fn segmenter_latency_statistics_match_the_configuration() {
    for latency in [
        LatencyDistribution::Uniform {
            min_s: 0.1,
            max_s: 0.3,
        },
        LatencyDistribution::Normal {
            mean_s: 0.15,
            std_s: 0.03,
            min_s: 0.05,
        },
    ] {
        let mut sc = drawer_in_view();
        sc.segmenter.latency = latency;
        let (answers, stats) = run_segmenter(&sc, 4000);
        assert_eq!(answers.len(), 400);
        assert_eq!(stats.answered, 400);
        let lat: Vec<f64> = answers
            .iter()
            .map(|(_, at, done, _)| done.checked_since(*at).unwrap().as_secs_f64())
            .collect();
        let n = lat.len() as f64;
        let mean = lat.iter().sum::<f64>() / n;
        let std = (lat.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let (lo, hi) = lat
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)));
        println!(
            "{latency:?}: mean {mean:.4} s (cfg {:.4}), std {std:.4} s (cfg {:.4}), range [{lo:.3}, {hi:.3}]",
            latency.mean_s(),
            latency.std_s()
        );
        // Polling every 1 ms adds up to 1 ms to each latency.
        assert!(
            (mean - latency.mean_s() - 0.0005).abs() < 0.01,
            "mean {mean}"
        );
        assert!(
            (std - latency.std_s()).abs() < 0.2 * latency.std_s(),
            "std {std}"
        );
        if let LatencyDistribution::Uniform { min_s, max_s } = latency {
            assert!(lo >= min_s && hi <= max_s + 0.0011, "[{lo}, {hi}]");
        }
        // Every answer found the drawer.
        assert!(answers.iter().all(|a| a.3 > 0));
    }
}

#[test]
fn segmenter_drops_outliers_and_noise_follow_the_configuration() {
    let mut sc = drawer_in_view();
    sc.segmenter.drop_probability = 0.3;
    let (answers, stats) = run_segmenter(&sc, 4000);
    let answered = answers.len() as f64 / 400.0;
    println!("drop 0.3: answered fraction {answered:.3}, {stats:?}");
    assert!((answered - 0.7).abs() < 0.08);
    assert_eq!(stats.dropped + stats.answered, 400);

    // Outliers: every answer is another object's mask.
    let mut sc = drawer_in_view();
    sc.segmenter.outlier_probability = 1.0;
    let sim = Sim::new(&sc).unwrap();
    let mut cam = sim.camera().unwrap();
    let mut seg = sim.segmenter().unwrap();
    let target = sim.target_instance().unwrap();
    let frame = cam.capture().unwrap();
    seg.submit(&frame, &sc.task.query).unwrap();
    let ids = cam.instance_ids().to_vec();
    sim.advance(ms(400)).unwrap();
    let a = seg.poll().unwrap().unwrap();
    let m = a.mask.unwrap();
    let on_target = m
        .data()
        .iter()
        .zip(&ids)
        .filter(|(b, i)| **b != 0 && **i == target)
        .count();
    assert_eq!(on_target, 0, "an outlier mask covers another object");
    assert!(m.count() > 0);

    // Noise: eroded or dilated masks still overlap the truth.
    let mut sc = drawer_in_view();
    sc.segmenter.mask_noise_probability = 1.0;
    sc.segmenter.mask_noise_max_px = 2;
    let sim = Sim::new(&sc).unwrap();
    let mut cam = sim.camera().unwrap();
    let mut seg = sim.segmenter().unwrap();
    let frame = cam.capture().unwrap();
    seg.submit(&frame, &sc.task.query).unwrap();
    let ids = cam.instance_ids().to_vec();
    sim.advance(ms(400)).unwrap();
    let a = seg.poll().unwrap().unwrap();
    let m = a.mask.unwrap();
    let truth = ids.iter().filter(|i| **i == target).count();
    let inter = m
        .data()
        .iter()
        .zip(&ids)
        .filter(|(b, i)| **b != 0 && **i == target)
        .count();
    let union = truth + m.count() - inter;
    let iou = inter as f64 / union as f64;
    println!("noisy mask: {} px vs {truth} true, IoU {iou:.2}", m.count());
    assert_ne!(m.count(), truth);
    assert!(iou > 0.5);

    // An unknown query finds nothing.
    let mut seg = sim.segmenter().unwrap();
    let frame = cam.capture().unwrap();
    seg.submit(&frame, "the refrigerator").unwrap();
    sim.advance(ms(400)).unwrap();
    assert!(seg.poll().unwrap().unwrap().mask.is_none());
}

#[test]
fn faults_drop_observations_freeze_the_camera_and_spike_latency() {
    let mut sc = drawer_in_view();
    sc.segmenter.latency = LatencyDistribution::Fixed { s: 0.1 };
    sc.faults.observation_drops = vec![Window {
        start_s: 1.0,
        duration_s: 0.5,
    }];
    sc.faults.latency_spikes = vec![tonav_sim::scenario::LatencySpike {
        start_s: 2.0,
        duration_s: 0.5,
        extra_s: 0.4,
    }];
    sc.faults.camera_freezes = vec![Window {
        start_s: 3.0,
        duration_s: 0.5,
    }];
    let (answers, stats) = run_segmenter(&sc, 4000);
    assert_eq!(stats.dropped_by_fault, 50);
    assert!(
        answers
            .iter()
            .all(|(_, at, _, _)| !(1.0..1.5).contains(&at.as_secs_f64()))
    );
    for (stamp, at, done, _) in &answers {
        let lat = done.checked_since(*at).unwrap().as_secs_f64();
        let spiked = (2.0..2.5).contains(&at.as_secs_f64());
        let expected = if spiked { 0.5 } else { 0.1 };
        assert!((lat - expected).abs() < 0.0015, "latency {lat} at {at:?}");
        // During the freeze every frame carries the stamp of the last one before it.
        if (3.0..3.5).contains(&at.as_secs_f64()) {
            assert!(stamp.as_secs_f64() < 3.0, "frozen frame stamped {stamp:?}");
        }
    }
}

#[test]
fn odometry_drifts_with_noise_and_bias() {
    let mut sc = drawer_in_view();
    sc.robot.odometry.speed_noise_m_s = 0.0;
    sc.robot.odometry.yaw_rate_noise_rad_s = 0.0;
    sc.robot.odometry.speed_scale_error = 0.0;
    sc.faults.odometry_bias = Some(OdometryBias {
        start_s: 0.0,
        vx_m_s: 0.0,
        vy_m_s: 0.02,
        yaw_rate_rad_s: 0.0,
    });
    let sim = Sim::new(&sc).unwrap();
    let mut base = sim.base();
    let tcp0 = sim.ground_truth().unwrap().tcp_world.translation.vector;
    for _ in 0..100 {
        base.send_twist(&BaseTwist::new(0.4, 0.0, 0.0)).unwrap();
        sim.advance(ms(20)).unwrap();
    }
    let odo = base.read_odometry().unwrap();
    let truth = sim.ground_truth().unwrap();
    assert_eq!(odo.stamp, sim.now());
    let dy = odo.world_from_base.translation.y - truth.world_from_base.translation.y;
    println!("2 s with a 0.02 m/s lateral bias: odometry off by {dy:.4} m");
    assert!((dy - 0.04).abs() < 1e-3);
    let dx = truth.world_from_base.translation.x - 0.5;
    assert!(dx > 0.6 && dx < 0.8, "drove {dx} m");
    // The arm rides along on the base.
    let tcp1 = truth.tcp_world.translation.vector;
    assert!(
        ((tcp1 - tcp0).x - dx).abs() < 5e-3,
        "arm moved {:?}, base {dx}",
        tcp1 - tcp0
    );
    // Out-of-range commands are refused.
    assert!(base.send_twist(&BaseTwist::new(5.0, 0.0, 0.0)).is_err());
    assert!(
        base.send_twist(&BaseTwist::new(f64::NAN, 0.0, 0.0))
            .is_err()
    );
}

#[test]
fn an_obstacle_on_the_approach_path_stops_the_base() {
    let mut sc = drawer_in_view();
    sc.faults.obstacles = vec![ObstacleSpec {
        shape: BoxSpec {
            name: "box".into(),
            center_m: [1.5, 0.5, 0.2],
            half_extents_m: [0.1, 0.3, 0.2],
            yaw_rad: 0.0,
            color: [0.8, 0.1, 0.1],
        },
        appear_s: 0.5,
    }];
    let sim = Sim::new(&sc).unwrap();
    let mut base = sim.base();
    for _ in 0..200 {
        base.send_twist(&BaseTwist::new(0.5, 0.0, 0.0)).unwrap();
        sim.advance(ms(20)).unwrap();
    }
    let gt = sim.ground_truth().unwrap();
    let front = gt.world_from_base.translation.x + 0.35;
    println!(
        "base front stopped at x = {front:.3} m, {} blocked steps",
        gt.base_collisions
    );
    assert!(gt.base_collisions > 0);
    assert!(front <= 1.4 + 1e-6 && front > 1.3, "front at {front}");
}

#[test]
fn lost_arm_commands_leave_the_last_command_in_force() {
    let mut sc = drawer_in_view();
    sc.faults.arm_command_loss = vec![CommandLoss {
        start_s: 0.5,
        duration_s: 10.0,
        probability: 1.0,
    }];
    let sim = Sim::new(&sc).unwrap();
    let mut arm = sim.arm();
    assert_eq!(
        tonav_hw::Error::kind(&arm.send_position(&JointVector::zeros()).unwrap_err()),
        tonav_hw::ErrorKind::NotEnabled
    );
    arm.enable().unwrap();
    sim.advance(ms(600)).unwrap();
    let target = JointVector::from([0.3, 0.5, -0.5, 0.0, 0.0, 0.0]);
    arm.send_position(&target).unwrap(); // "sent", but lost on the bus
    sim.advance(ms(1000)).unwrap();
    let q = arm.read_state().unwrap().position_rad;
    assert!(
        q.norm() < 0.05,
        "the arm moved although every command was lost: {q:?}"
    );
    // A bad command is refused before anything is sent.
    let bad = JointVector::from([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(
        tonav_hw::Error::kind(&arm.send_position(&bad).unwrap_err()),
        tonav_hw::ErrorKind::LimitExceeded
    );
}

#[test]
fn encoders_are_quantised_and_noisy() {
    let sc = drawer_in_view();
    let sim = Sim::new(&sc).unwrap();
    let mut arm = sim.arm();
    let q = sc.robot.encoders.position_quantum_rad;
    let a = arm.read_state().unwrap();
    let b = arm.read_state().unwrap();
    assert_ne!(
        a.position_rad, b.position_rad,
        "noise differs between reads"
    );
    for x in a.position_rad.iter() {
        let k = x / q;
        assert!((k - k.round()).abs() < 1e-6, "{x} is not a multiple of {q}");
        assert!(x.abs() < 5.0 * sc.robot.encoders.position_noise_rad + q);
    }
    assert_eq!(a.stamp, sim.now());
}

#[test]
fn loops_run_at_their_rate_in_simulated_time() {
    let sim = Sim::new(&drawer_in_view()).unwrap();
    let mut stamps = Vec::new();
    let end = Timestamp::from_nanos(1_000_000_000);
    let out: Option<()> = sim
        .run_at_rate(220.0, end, |now| {
            stamps.push(now);
            core::ops::ControlFlow::Continue(())
        })
        .unwrap();
    assert!(out.is_none());
    assert_eq!(sim.now(), end);
    assert_eq!(stamps.len(), 220);
    for pair in stamps.windows(2) {
        let d = pair[1].checked_since(pair[0]).unwrap();
        assert!(d == ms(4) || d == ms(5), "tick spacing {d:?}");
    }
    let stopped = sim
        .run_at_rate(100.0, Timestamp::from_nanos(5_000_000_000), |now| {
            if now.as_secs_f64() >= 1.5 {
                core::ops::ControlFlow::Break(now)
            } else {
                core::ops::ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!(stopped, Some(Timestamp::from_nanos(1_500_000_000)));
    assert!(
        sim.run_at_rate(
            f64::NAN,
            end,
            |_| core::ops::ControlFlow::<()>::Continue(())
        )
        .is_err()
    );
}

/// The segmenter model run apart from the world (as the dora segmenter node runs it, on
/// the instance ids the simulator publishes) answers every request as the in-process
/// segmenter does: the same losses, latencies and masks, with the scenario's
/// imperfections (drops, outliers, mask noise) on.
#[test]
fn the_segmenter_model_apart_from_the_world_answers_as_the_segmenter_does() {
    let mut sc = scenario("drawer");
    sc.robot.start = PlanarPose {
        x_m: 0.5,
        y_m: 0.5,
        yaw_rad: 0.0,
    };
    sc.segmenter.max_pending = 10_000;
    sc.segmenter.drop_probability = 0.2;
    sc.segmenter.outlier_probability = 0.2;
    sc.segmenter.mask_noise_probability = 0.5;
    let sim = Sim::new(&sc).unwrap();
    let mut cam = sim.camera().unwrap();
    let mut seg = sim.segmenter().unwrap();
    let mut model = tonav_sim::SegmenterModel::new(&sc);
    let instances = sim.instances().unwrap();
    let target = sim.target_instance().unwrap();
    let mut expected = std::collections::BTreeMap::new();
    let mut answered = std::collections::BTreeMap::new();
    for step in 0..2000 {
        if step % 10 == 0 && step < 1600 {
            let frame = cam.capture().unwrap();
            let (w, h) = frame.intrinsics.size();
            let id = seg.submit(&frame, &sc.task.query).unwrap();
            let inst = tonav_sim::instance_named(&sc.task.query, &instances, target);
            let t_s = sim.now().as_secs_f64();
            let answer = model.answer(t_s, cam.instance_ids(), w as usize, h as usize, inst);
            expected.insert(id, (sim.now(), answer));
        }
        while let Some(a) = seg.poll().unwrap() {
            let mask = a.mask.map(|m| m.data().to_vec());
            answered.insert(a.request, (seg.last_latency().unwrap(), mask));
        }
        sim.step().unwrap();
    }
    let mut lost = 0;
    for (id, (_, e)) in &expected {
        match (e, answered.get(id)) {
            (tonav_sim::ModelAnswer::Lost, None) => lost += 1,
            (tonav_sim::ModelAnswer::Answer { latency_s, mask }, Some((latency, got))) => {
                assert!((latency.as_secs_f64() - latency_s).abs() < 1e-9, "{id:?}");
                assert_eq!(got, mask, "{id:?}");
            }
            (e, got) => panic!("{id:?}: model {e:?}, segmenter {got:?}"),
        }
    }
    assert!(
        lost > 0 && lost < expected.len(),
        "{lost} of {} lost",
        expected.len()
    );
    assert_eq!(model.stats().outliers, seg.stats().outliers);
    assert_eq!(model.stats().noisy, seg.stats().noisy);
}
