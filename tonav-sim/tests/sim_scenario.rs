//! Scenario files: the shipped ones load, bad ones are rejected naming the field, and
//! properties of the trajectory sampler and the base model.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use tonav_core::{BaseTwist, NavStep, TimeDelta};
use tonav_hw::{Error, ErrorKind, MobileBase};
use tonav_sim::{JointTrajectory, Scenario, Sim, SimError, TaskKind, Waypoint};

fn text(name: &str) -> String {
    std::fs::read_to_string(format!(
        "{}/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

#[test]
fn shipped_scenarios_load_and_carry_what_the_sim_binary_needs() {
    for (name, kind) in [
        ("drawer", TaskKind::Drawer),
        ("lamp", TaskKind::Lamp),
        ("toilet_lid", TaskKind::ToiletLid),
    ] {
        let sc = Scenario::from_toml_str(&text(name)).unwrap();
        assert_eq!(sc.name, name);
        assert_eq!(sc.task.kind, kind);
        assert_eq!(sc.physics_dt(), TimeDelta::from_millis(1));
        let plan = sc.nav_plan();
        assert!(matches!(plan.last(), Some(NavStep::Stop)));
        assert!(plan.contains(&NavStep::Approach));
        assert!(!sc.instruction_is_empty());
        assert!(JointTrajectory::from_manipulation(&sc.manipulation).is_some());
        assert!(sc.manipulation.stand_off_m > 0.0);
        let sim = Sim::new(&sc).unwrap();
        let gt = sim.ground_truth().unwrap();
        assert!(!gt.task.is_success(), "{name} starts solved");
        assert!((gt.world_from_base.translation.x - sc.robot.start.x_m).abs() < 1e-12);
    }
}

trait Instruction {
    fn instruction_is_empty(&self) -> bool;
}
impl Instruction for Scenario {
    fn instruction_is_empty(&self) -> bool {
        self.task.instruction.trim().is_empty()
    }
}

fn field_of(err: SimError) -> String {
    match err {
        SimError::InvalidScenario { field, .. } => field,
        SimError::Parse(msg) => msg,
        other => panic!("unexpected error {other:?}"),
    }
}

#[test]
fn bad_values_are_rejected_naming_the_field() {
    let base = text("drawer");
    let cases = [
        (
            "initial_opening_m = 0.15",
            "initial_opening_m = 0.15\ntravel_m = -1.0",
            "task.drawer.travel_m",
        ),
        (
            "initial_opening_m = 0.15",
            "initial_opening_m = 0.5",
            "task.drawer.initial_opening_m",
        ),
        (
            "[room]\n",
            "[physics]\ndt_s = 0.01\n\n[room]\n",
            "physics.dt_s",
        ),
        (
            "{ t_s = 1.5, q_rad = [0.0, 1.119, 0.0,",
            "{ t_s = 1.5, q_rad = [0.0, 1.119, 0.5,",
            "manipulation.waypoints[1].q_rad[2]",
        ),
        (
            "{ t_s = 2.5,",
            "{ t_s = 1.0,",
            "manipulation.waypoints[2].t_s",
        ),
        ("query = \"the drawer\"", "query = \" \"", "task.query"),
        // A query the segmenter would never match (it used to burn the approach timeout).
        (
            "query = \"the drawer\"",
            "query = \"the drawr\"",
            "task.query",
        ),
        (
            "size_m = [6.0, 5.0]",
            "size_m = [6.0, -5.0]",
            "room.size_m[1]",
        ),
        (
            "initial_opening_m = 0.15",
            "initial_opening_m = 0.15\nfriction_n = nan",
            "task.drawer.friction_n",
        ),
        // Values that used to hang the simulator (4e9 erosion passes per mask; a
        // nanosecond physics step).
        (
            "[room]\n",
            "[segmenter]\nmask_noise_max_px = 4294967295\n\n[room]\n",
            "segmenter.mask_noise_max_px",
        ),
        (
            "[room]\n",
            "[physics]\ndt_s = 1e-9\n\n[room]\n",
            "physics.dt_s",
        ),
        (
            "[room]\n",
            "[segmenter]\nmax_pending = 1000000000\n\n[room]\n",
            "segmenter.max_pending",
        ),
        // A replay gain the Piper's MIT frame cannot carry (the mission would refuse it).
        ("kp = 8.0", "kp = 600.0", "manipulation.kp"),
        // A start outside the room, a task object outside it, an arm mounted off the robot.
        (
            "start = { x_m = -1.5, y_m = 0.5,",
            "start = { x_m = -9.5, y_m = 0.5,",
            "robot.start",
        ),
        (
            "pose = { x_m = 2.55, y_m = 0.5,",
            "pose = { x_m = 2.55, y_m = 7.5,",
            "task.pose",
        ),
        (
            "[robot]\n",
            "[robot]\narm = { mount_m = [0.25, 0.0, 1e6] }\n",
            "robot.arm.mount_m[2]",
        ),
    ];
    for (from, to, field) in cases {
        assert!(base.contains(from), "{from}");
        let err = Scenario::from_toml_str(&base.replacen(from, to, 1)).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Other);
        let got = field_of(err);
        assert_eq!(got, field, "for {to:?}");
    }
    // Schema errors (unknown or missing fields, wrong types) name the field too.
    for (from, to, needle) in [
        (
            "initial_opening_m = 0.15",
            "initial_openin_m = 0.15",
            "initial_openin_m",
        ),
        ("query = \"the drawer\"\n", "", "query"),
        ("kp = 8.0", "kp = \"eight\"", "kp"),
        // Extra keys on the field-less plan steps (they used to be ignored).
        (
            "{ step = \"approach\" }",
            "{ step = \"approach\", metres = 1.0 }",
            "metres",
        ),
        (
            "{ step = \"stop\" }",
            "{ step = \"stop\", speed = 2 }",
            "speed",
        ),
    ] {
        let err = Scenario::from_toml_str(&base.replacen(from, to, 1)).unwrap_err();
        let msg = field_of(err);
        assert!(msg.contains(needle), "{msg}");
    }
    match Scenario::from_file("/nonexistent/scenario.toml") {
        Err(SimError::Io { path, .. }) => assert!(path.contains("nonexistent")),
        other => panic!("{other:?}"),
    }
}

fn waypoint(t_s: f64, q: [f64; 6]) -> Waypoint {
    Waypoint {
        t_s,
        q_rad: q,
        gripper_m: 0.0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Between two waypoints every joint stays between its endpoint values, and the
    /// sampled velocity is the derivative of the sampled position.
    #[test]
    fn trajectory_stays_between_waypoints_and_velocity_is_its_derivative(
        a in proptest::array::uniform6(-1.0f64..1.0),
        b in proptest::array::uniform6(-1.0f64..1.0),
        span in 0.2f64..3.0,
        s in 0.01f64..0.99,
    ) {
        let traj = JointTrajectory::new(vec![waypoint(0.0, a), waypoint(span, b)]).unwrap();
        let t = s * span;
        let x = traj.sample(t);
        let h = 1e-6;
        let fd = (traj.sample(t + h).q_rad - traj.sample(t - h).q_rad) / (2.0 * h);
        for j in 0..6 {
            let (lo, hi) = (a[j].min(b[j]), a[j].max(b[j]));
            prop_assert!(x.q_rad[j] >= lo - 1e-12 && x.q_rad[j] <= hi + 1e-12);
            prop_assert!((fd[j] - x.qd_rad_s[j]).abs() < 1e-5 * (1.0 + x.qd_rad_s[j].abs()));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Whatever twists within the limits are commanded, the base's true velocity stays
    /// within its velocity limits and changes no faster than its acceleration limits.
    #[test]
    fn base_respects_velocity_and_acceleration_limits(
        cmds in proptest::collection::vec((-0.8f64..0.8, -0.4f64..0.4, -1.5f64..1.5), 1..6),
    ) {
        let mut sc = Scenario::from_toml_str(&text("drawer")).unwrap();
        sc.robot.start.x_m = 0.0;
        sc.robot.start.y_m = 0.0;
        let cfg = sc.robot.base.clone();
        let sim = Sim::new(&sc).unwrap();
        let mut base = sim.base();
        let mut last = BaseTwist::ZERO;
        for (vx, vy, w) in cmds {
            base.send_twist(&BaseTwist::new(vx, vy, w)).unwrap();
            for _ in 0..40 {
                sim.step().unwrap();
                let t = sim.ground_truth().unwrap().base_twist;
                prop_assert!(t.vx_m_s.abs() <= cfg.max_speed_m_s[0] + 1e-12);
                prop_assert!(t.vy_m_s.abs() <= cfg.max_speed_m_s[1] + 1e-12);
                prop_assert!(t.yaw_rate_rad_s.abs() <= cfg.max_yaw_rate_rad_s + 1e-12);
                let dt = 1e-3;
                prop_assert!((t.vx_m_s - last.vx_m_s).abs() <= cfg.max_accel_m_s2[0] * dt + 1e-12);
                prop_assert!((t.vy_m_s - last.vy_m_s).abs() <= cfg.max_accel_m_s2[1] * dt + 1e-12);
                prop_assert!(
                    (t.yaw_rate_rad_s - last.yaw_rate_rad_s).abs() <= cfg.max_yaw_accel_rad_s2 * dt + 1e-12
                );
                last = t;
            }
        }
    }
}

#[test]
fn the_world_and_its_devices_can_move_to_other_threads() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Sim>();
    send::<tonav_sim::SimArm>();
    send::<tonav_sim::SimBase>();
    send::<tonav_sim::SimCamera>();
    send::<tonav_sim::SimSegmenter>();
}

/// A start pose inside the sofa is refused when the world is built, naming the field (it
/// used to run, and fail later as a "clock" device fault).
#[test]
fn a_start_inside_furniture_is_refused() {
    let base = text("drawer");
    let from = "start = { x_m = -1.5, y_m = 0.5,";
    assert!(base.contains(from));
    let sc = Scenario::from_toml_str(&base.replacen(from, "start = { x_m = -1.5, y_m = -2.0,", 1))
        .unwrap();
    let err = Sim::new(&sc).unwrap_err();
    assert_eq!(field_of(err), "robot.start");
    Sim::new(&Scenario::from_toml_str(&base).unwrap()).unwrap();
}
