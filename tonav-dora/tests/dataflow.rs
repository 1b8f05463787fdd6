//! The simulated dataflow under the real dora daemon (`dora run`): the three tasks, and
//! the faults (a segmenter that dies and is restarted, a camera that stalls, malformed
//! messages on the way).
//!
//! These need the dora CLI 1.1.0: `TONAV_DORA` names it (`bash dataflows/test.sh`
//! installs it and runs them); without it they fail and say so.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::Command;

use tonav::mission::sim::{SimRunOptions, run_scenario};
use tonav::mission::{MissionConfig, SafeStopReason};
use tonav_sim::Scenario;

fn dora() -> PathBuf {
    match std::env::var_os("TONAV_DORA") {
        Some(p) => PathBuf::from(p),
        None => panic!(
            "TONAV_DORA must name the dora CLI 1.1.0 (pip install dora-rs-cli==1.1.0 \
             dora-rs==1.1.0); `bash dataflows/test.sh` installs it and runs these tests"
        ),
    }
}

fn scenario_path(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tonav-sim/scenarios")
        .join(file)
}

/// Extra lines for one of the task's nodes.
#[derive(Default)]
struct Faults {
    sim_args: String,
    segmenter_args: String,
    segmenter_extra: String,
    /// A node between the simulator's frames and the mission (a Python script).
    tamper: Option<PathBuf>,
    mission_args: String,
}

/// What a run wrote (the JSON files asked for, in order) and said.
struct Run {
    json: Vec<serde_json::Value>,
    log: String,
}

impl Run {
    /// A single mission's report (the first file).
    fn report(&self) -> &serde_json::Value {
        &self.json[0]
    }

    /// A single mission's link statistics (the second file).
    fn stats(&self) -> &serde_json::Value {
        &self.json[1]
    }
}

fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("dataflow-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn bin(node: &str) -> &'static str {
    match node {
        "mission" => env!("CARGO_BIN_EXE_tonav-dora-mission"),
        "sim" => env!("CARGO_BIN_EXE_tonav-dora-sim"),
        _ => env!("CARGO_BIN_EXE_tonav-dora-sim-segmenter"),
    }
}

/// The drawer's (or another scenario's) three nodes, with faults, from a generated
/// dataflow.
fn run_dataflow(name: &str, scenario: &str, faults: &Faults) -> Run {
    let dir = fresh_dir(name);
    let scenario = scenario_path(scenario);
    let scenario = scenario.display();
    let (frames_from, tamper_node) = match &faults.tamper {
        Some(script) => (
            "tamper",
            format!(
                "
  - id: tamper
    path: {}
    inputs:
      image: sim/image
      depth: sim/depth
      masks: segmenter/masks
    outputs: [image, depth, masks]
",
                script.display()
            ),
        ),
        None => ("sim", String::new()),
    };
    let masks_from = if faults.tamper.is_some() {
        "tamper"
    } else {
        "segmenter"
    };
    let yml = format!(
        "nodes:
  - id: sim
    path: {sim}
    args: --scenario {scenario} {sim_args}
    inputs:
      advance: mission/advance
      twist: mission/twist
      joint_command: mission/joint_command
    outputs: [image, depth, instances, odometry, joint_state, sim_state]

  - id: segmenter
    path: {seg}
    args: --scenario {scenario} {seg_args}
{seg_extra}
    inputs:
      instances: sim/instances
      mask_request: mission/mask_request
    outputs: [masks]
{tamper_node}
  - id: mission
    path: {mission}
    args: --sim --scenario {scenario} --report {dir}/report.json --stats {dir}/stats.json {mission_args}
    inputs:
      image: {frames_from}/image
      depth: {frames_from}/depth
      odometry: sim/odometry
      joint_state: sim/joint_state
      sim_state: sim/sim_state
      masks: {masks_from}/masks
    outputs: [advance, twist, joint_command, mask_request]
",
        sim = bin("sim"),
        seg = bin("segmenter"),
        mission = bin("mission"),
        sim_args = faults.sim_args,
        seg_args = faults.segmenter_args,
        seg_extra = faults.segmenter_extra,
        mission_args = faults.mission_args,
        dir = dir.display(),
    );
    dora_run(&dir, &yml, &["report.json", "stats.json"])
}

/// Runs `yml` with `dora run` in `dir` and reads the JSON files the run wrote there.
fn dora_run(dir: &Path, yml: &str, outputs: &[&str]) -> Run {
    let file = dir.join("dataflow.yml");
    std::fs::write(&file, yml).expect("write the dataflow");
    let out = Command::new(dora())
        .args(["run", "dataflow.yml", "--stop-after", "900s"])
        .current_dir(dir)
        .output()
        .expect("run dora");
    let log = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let json = outputs
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(dir.join(f))
                .unwrap_or_else(|e| panic!("{f}: {e}; dora run said:\n{log}"));
            serde_json::from_str(&text).expect("json")
        })
        .collect();
    Run { json, log }
}

fn in_process(scenario: &str) -> tonav::mission::MissionReport {
    let s = Scenario::from_file(scenario_path(scenario)).expect("scenario");
    run_scenario(
        &s,
        &MissionConfig::default(),
        &SimRunOptions::default(),
        &mut |_, _| {},
        &std::sync::atomic::AtomicBool::new(false),
    )
    .expect("in-process run")
    .report
}

fn f64_at(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

fn check_task(name: &str, file: &str, r: &serde_json::Value, stats: &serde_json::Value, log: &str) {
    assert_eq!(r["success"], true, "{name}: {r}\n{log}");
    assert_eq!(stats["refused"], serde_json::json!({}), "{name}: {stats}");
    // The same navigation as in process, within noise (depth in millimetres, as the
    // camera sends it, is the one difference).
    let reference = in_process(file);
    assert!(reference.success);
    let t = f64_at(r, &["time_to_ready_s"]);
    let t0 = reference.time_to_ready_s.expect("reference time");
    assert!(
        (t - t0).abs() <= 0.1 * t0 + 0.5,
        "{name}: time to ready {t} vs {t0}"
    );
    let e = reference.final_pose_error.expect("reference pose error");
    let lat = f64_at(r, &["final_pose_error", "lateral_error_m"]);
    let off = f64_at(r, &["final_pose_error", "stand_off_error_m"]);
    let yaw = f64_at(r, &["final_pose_error", "yaw_error_rad"]);
    assert!(
        (lat - e.lateral_error_m).abs() <= 0.02,
        "{name}: lateral {lat} vs {}",
        e.lateral_error_m
    );
    assert!(
        (off - e.stand_off_error_m).abs() <= 0.02,
        "{name}: stand-off {off} vs {}",
        e.stand_off_error_m
    );
    assert!(
        (yaw - e.yaw_error_rad).abs() <= 0.035,
        "{name}: yaw {yaw} vs {}",
        e.yaw_error_rad
    );
    assert_eq!(r["base_collisions"], 0, "{name}");
}

/// `dataflows/sim.yml` itself, its release binaries and output folder swapped for the
/// test's: the three tasks side by side.
#[test]
fn the_three_tasks_succeed_through_dataflows_sim_yml() {
    let dir = fresh_dir("sim-yml");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("the repository");
    let yml = std::fs::read_to_string(repo.join("dataflows/sim.yml")).expect("sim.yml");
    let mut yml = yml
        .replace("../tonav-sim/", &format!("{}/tonav-sim/", repo.display()))
        .replace("../out/dataflow/", &format!("{}/", dir.display()));
    for node in ["mission", "sim-segmenter", "sim"] {
        yml = yml.replace(
            &format!("../target/release/tonav-dora-{node}\n"),
            &format!("{}\n", bin(node)),
        );
    }
    assert!(
        !yml.contains("../"),
        "a path of sim.yml was not swapped:\n{yml}"
    );
    let tasks = [
        ("drawer", "drawer.toml"),
        ("lamp", "lamp.toml"),
        ("toilet-lid", "toilet_lid.toml"),
    ];
    let outputs: Vec<String> = tasks
        .iter()
        .flat_map(|(name, _)| [format!("{name}-report.json"), format!("{name}-stats.json")])
        .collect();
    let outputs: Vec<&str> = outputs.iter().map(String::as_str).collect();
    let run = dora_run(&dir, &yml, &outputs);
    for (i, (name, file)) in tasks.iter().enumerate() {
        check_task(name, file, &run.json[2 * i], &run.json[2 * i + 1], &run.log);
    }
}

/// `robot.yml` and the two-machine dataflow pass the dora CLI's own check.
#[test]
fn the_robot_dataflows_validate() {
    let dataflows = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataflows");
    for file in ["robot.yml", "robot-two-machines.yml"] {
        let out = Command::new(dora())
            .args(["validate", file])
            .current_dir(&dataflows)
            .output()
            .expect("run dora validate");
        assert!(
            out.status.success(),
            "{file}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// The run's measurement-timeout safe stops; there must be one, and none terminal.
fn measurement_timeout_stops(run: &Run) -> Vec<serde_json::Value> {
    let r = run.report();
    let reason = SafeStopReason::Controller(tonav::control::SafeStopReason::MeasurementTimeout);
    let stops: Vec<serde_json::Value> = r["safe_stops"]
        .as_array()
        .expect("safe_stops")
        .iter()
        .filter(|s| s["reason"] == serde_json::to_value(reason).expect("reason"))
        .cloned()
        .collect();
    assert!(
        !stops.is_empty(),
        "no measurement-timeout stop: {r}\n{}",
        run.log
    );
    assert!(stops.iter().all(|s| s["terminal"] == false), "{stops:?}");
    stops
}

#[test]
fn a_segmenter_killed_mid_approach_safe_stops_the_mission_until_it_is_restarted() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("segmenter-fault-marker");
    let _ = std::fs::remove_file(&dir);
    let run = run_dataflow(
        "segmenter-killed",
        "drawer.toml",
        &Faults {
            segmenter_args: format!("--abort-after-requests 15 --fault-marker {}", dir.display()),
            segmenter_extra: "    restart_policy: on-failure\n    restart_delay: 2.0".into(),
            // Keep simulated time near the wall clock, so that the restart takes
            // simulated seconds, as it would on the robot.
            sim_args: "--real-time-factor 1.0".into(),
            mission_args: "--answer-wait-s 0.2".into(),
            ..Faults::default()
        },
    );
    let r = run.report();
    assert!(dir.exists(), "the segmenter never aborted:\n{}", run.log);
    measurement_timeout_stops(&run);
    assert_eq!(
        r["success"], true,
        "no recovery after the restart: {r}\n{}",
        run.log
    );
}

#[test]
fn a_stalled_camera_safe_stops_the_mission_until_frames_come_again() {
    let run = run_dataflow(
        "camera-stall",
        "drawer.toml",
        &Faults {
            sim_args: "--camera-stall 12.0:2.0".into(),
            ..Faults::default()
        },
    );
    let r = run.report();
    measurement_timeout_stops(&run);
    assert_eq!(r["success"], true, "{r}\n{}", run.log);
}

#[test]
fn malformed_messages_are_counted_and_refused_by_reason() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/nodes/tamper.py");
    let run = run_dataflow(
        "malformed",
        "drawer.toml",
        &Faults {
            tamper: Some(script),
            ..Faults::default()
        },
    );
    let refused = &run.stats()["refused"];
    // tamper.py spoils every 25th image (wrong encoding), depth (wrong size) and
    // mask answer (no stamp): each is refused with its reason, and the mission goes on.
    assert!(
        refused["image"]["wrong_encoding"].as_u64().unwrap_or(0) >= 1,
        "{refused}"
    );
    assert!(
        refused["depth"]["wrong_size"].as_u64().unwrap_or(0) >= 1,
        "{refused}"
    );
    assert!(
        refused["masks"]["missing_stamp"].as_u64().unwrap_or(0) >= 1,
        "{refused}"
    );
    assert_eq!(
        run.report()["success"],
        true,
        "{}\n{}",
        run.report(),
        run.log
    );
}
