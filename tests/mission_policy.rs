//! The mission's manipulation stage driven by an ACT checkpoint (feature `act`): the
//! chunks reach the executor, the references stay within the joint limits, the report
//! names the source, inference latency is accounted for in simulated time, and a
//! checkpoint that does not fit the robot is refused naming the key.
//!
//! The checkpoints are the small-config fixtures of `tonav-policy/tests/act_fixture*`
//! (dim 32, ResNet-18 backbone, chunk 10) with deterministic pseudo-random weights
//! written here, and normaliser statistics chosen so the random network's chunks land
//! near one arm configuration. Task success with random weights is not expected and
//! not asserted.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers may panic

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use common::scenario;
use serde_json::{Value, json};
use tonav::core::{JointLimits, JointState, JointVector, TimeDelta, Timestamp};
use tonav::hw::RgbdCamera;
use tonav::mission::sim::{SimRunOptions, demonstration_duration_s, run_scenario_with};
use tonav::mission::{
    ActSource, ActSourceError, ActSourceOptions, ChunkSource, InferenceLatency,
    ManipulationSourceKind, MissionConfig, MissionError, PolicyLatency, PolicyVelocitySource,
};
use tonav::sim::Sim;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tonav-policy/tests");

/// Where the policy's positions are centred: inside the Piper's ranges and within the
/// executor's 0.25 rad jump of the folded arm the scenarios start from.
const ACTION_MEAN_RAD: [f32; 6] = [0.0, 0.15, -0.15, 0.0, 0.0, 0.0];
/// Spread of the positions around it (the random network's outputs are O(1)), rad.
const ACTION_STD_RAD: f32 = 0.01;

/// Deterministic weights of LeRobot's initialisation scale (uniform with variance
/// ~1/fan-in; batch-norm buffers near identity).
fn weights(name: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let mut h = name.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    (0..n)
        .map(|_| {
            h = h
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let u = (h >> 40) as f64 / f64::from(1 << 24) - 0.5;
            let v = if name.ends_with("running_var") {
                1.0 + u
            } else if name.ends_with("running_mean") {
                0.2 * u
            } else if name.ends_with(".weight") && shape.len() == 1 {
                1.0 + 0.2 * u
            } else if shape.len() == 1 {
                0.2 * u
            } else {
                u * 2.0 * (3.0 / (n / shape[0]) as f64).sqrt()
            };
            v as f32
        })
        .collect()
}

/// A safetensors file of F32 tensors.
fn safetensors(path: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)]) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, shape, values) in tensors {
        assert_eq!(shape.iter().product::<usize>(), values.len(), "{name}");
        let start = data.len();
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(
            name.clone(),
            json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    let mut bytes = serde_json::to_vec(&header).unwrap();
    while !bytes.len().is_multiple_of(8) {
        bytes.push(b' ');
    }
    let mut file = (bytes.len() as u64).to_le_bytes().to_vec();
    file.extend_from_slice(&bytes);
    file.extend_from_slice(&data);
    std::fs::write(path, file).unwrap();
}

/// A checkpoint directory from `fixture` (its config, processor files and tensor
/// header), with the camera resized to `image_hw` if given and a velocity head if
/// `velocity`.
fn checkpoint(tag: &str, fixture: &str, image_hw: Option<[usize; 2]>, velocity: bool) -> PathBuf {
    let src = Path::new(FIXTURES).join(fixture);
    let dir =
        std::env::temp_dir().join(format!("tonav-mission-policy-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let read = |f: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(src.join(f)).unwrap()).unwrap()
    };
    let mut config = read("config.json");
    let cameras: Vec<String> = config["input_features"]
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| k.starts_with("observation.images."))
        .cloned()
        .collect();
    if let Some([h, w]) = image_hw {
        for key in &cameras {
            config["input_features"][key]["shape"] = json!([3, h, w]);
        }
    }
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let mut stats = Vec::new();
    for key in &cameras {
        stats.push((
            format!("{key}.mean"),
            vec![3, 1, 1],
            vec![0.485, 0.456, 0.406],
        ));
        stats.push((
            format!("{key}.std"),
            vec![3, 1, 1],
            vec![0.229, 0.224, 0.225],
        ));
    }
    let limits = JointLimits::piper();
    let lo: Vec<f32> = limits
        .position_min_rad()
        .iter()
        .map(|x| *x as f32)
        .collect();
    let hi: Vec<f32> = limits
        .position_max_rad()
        .iter()
        .map(|x| *x as f32)
        .collect();
    stats.push(("observation.state.min".into(), vec![6], lo));
    stats.push(("observation.state.max".into(), vec![6], hi));
    stats.push(("observation.state.mean".into(), vec![6], vec![0.0; 6]));
    stats.push(("observation.state.std".into(), vec![6], vec![1.0; 6]));
    stats.push(("action.mean".into(), vec![6], ACTION_MEAN_RAD.to_vec()));
    stats.push(("action.std".into(), vec![6], vec![ACTION_STD_RAD; 6]));
    stats.push(("action.min".into(), vec![6], vec![-1.0; 6]));
    stats.push(("action.max".into(), vec![6], vec![1.0; 6]));
    for (pipeline, file) in [
        (
            "policy_preprocessor",
            "policy_preprocessor_step_3_normalizer_processor.safetensors",
        ),
        (
            "policy_postprocessor",
            "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
        ),
    ] {
        std::fs::copy(
            src.join(format!("{pipeline}.json")),
            dir.join(format!("{pipeline}.json")),
        )
        .unwrap();
        let mut s = stats.clone();
        if velocity && pipeline == "policy_postprocessor" {
            s.push(("action.velocity.mean".into(), vec![6], vec![0.0; 6]));
            s.push(("action.velocity.std".into(), vec![6], vec![0.1; 6]));
        }
        safetensors(&dir.join(file), &s);
    }
    let header_file = if velocity {
        "model_velocity.safetensors.header.json"
    } else {
        "model.safetensors.header.json"
    };
    let header = read(header_file);
    let tensors: Vec<(String, Vec<usize>, Vec<f32>)> = header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(name, entry)| {
            let shape: Vec<usize> = entry["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as usize)
                .collect();
            let values = weights(name, &shape);
            (name.clone(), shape, values)
        })
        .collect();
    safetensors(&dir.join("model.safetensors"), &tensors);
    dir
}

fn fixed(ms: i64) -> ActSourceOptions {
    ActSourceOptions {
        latency: InferenceLatency::Fixed(TimeDelta::from_millis(ms)),
        ..ActSourceOptions::default()
    }
}

#[test]
fn the_policy_drives_the_manipulation_stage_through_the_executor() {
    // The drawer scenario's 160x120 camera, resized to the checkpoint's 80x60.
    let dir = checkpoint("mission", "act_fixture", Some([60, 80]), true);
    let scenario = scenario("drawer.toml");
    let mut source = ActSource::load(&dir, fixed(80)).unwrap();
    let cam = &scenario.robot.camera;
    let duration_s = demonstration_duration_s(&scenario).unwrap();
    source.prepare(cam.width, cam.height, duration_s).unwrap();
    let options = SimRunOptions {
        seed: Some(1),
        record_trace: true,
        plan: None,
        ..SimRunOptions::default()
    };
    let mut lines = Vec::new();
    let run = run_scenario_with(
        &scenario,
        &MissionConfig::default(),
        &options,
        Some(&mut source),
        &mut |_, l| lines.push(l.to_owned()),
        &AtomicBool::new(false),
    )
    .unwrap();
    let table = tonav::mission::format_table(&run.report);
    for l in &lines {
        println!("{l}");
    }
    println!("{table}");
    let r = &run.report;
    assert!(r.navigation_success, "the stage needs Ready");
    let m = r.manipulation.clone().expect("the manipulation stage ran");
    let stats = source.stats();
    // Rejections are counted by reason, and the first one is printed once.
    assert_eq!(
        m.chunks_rejected_by_reason.values().sum::<u32>(),
        m.chunks_rejected,
        "{m:?}"
    );
    let printed = lines
        .iter()
        .filter(|l| l.contains("chunk rejected ("))
        .count();
    assert_eq!(printed, usize::from(m.chunks_rejected > 0), "{lines:?}");
    assert_eq!(m.first_rejection.is_some(), m.chunks_rejected > 0);
    // Every delivered chunk reached the executor, and most were accepted.
    assert!(m.chunks_submitted >= 10, "{m:?}");
    assert_eq!(m.chunks_submitted, stats.delivered);
    assert!(m.chunks_rejected * 4 <= m.chunks_submitted, "{m:?}");
    // One forward in flight, each delivered at the first 30 Hz tick >= 80 ms later:
    // a forward every third tick.
    let ticks = ((duration_s + MissionConfig::default().manipulation.settle_s) * 30.0).ceil();
    assert!(
        f64::from(stats.forwards) <= ticks / 3.0 + 2.0,
        "{} forwards over {ticks} chunk ticks",
        stats.forwards
    );
    assert!(stats.forwards >= stats.delivered);
    // The report names the source.
    match &r.manipulation_source {
        ManipulationSourceKind::Policy {
            checkpoint,
            velocity_source,
            latency,
            forwards,
            ..
        } => {
            assert_eq!(Path::new(checkpoint), dir.as_path());
            assert_eq!(*velocity_source, PolicyVelocitySource::Head);
            assert_eq!(*latency, PolicyLatency::Fixed { latency_s: 0.08 });
            assert_eq!(*forwards, stats.forwards);
        }
        other => panic!("source {other:?}"),
    }
    assert!(table.contains("ACT checkpoint"), "{table}");
    assert!(table.contains("velocity head"), "{table}");
    let v = serde_json::to_value(r).unwrap();
    assert_eq!(v["manipulation_source"]["kind"], "policy");
    assert_eq!(v["manipulation_source"]["velocity_source"], "head");
    assert_eq!(v["manipulation_source"]["latency"]["mode"], "fixed");
    // The references stay within the joint ranges, and the policy's chunks (centred on
    // ACTION_MEAN_RAD) are what the arm was sent to.
    let limits = JointLimits::piper();
    let refs: Vec<JointVector<6>> = run
        .trace
        .iter()
        .filter_map(|s| s.record.q_ref_rad)
        .collect();
    assert!(!refs.is_empty());
    for q in &refs {
        for j in 0..6 {
            assert!(
                q[j] >= limits.position_min_rad()[j] && q[j] <= limits.position_max_rad()[j],
                "joint {j} reference {q:?}"
            );
        }
    }
    let last = refs.last().unwrap();
    for j in 0..6 {
        assert!(
            (last[j] - f64::from(ACTION_MEAN_RAD[j])).abs() < 0.05,
            "final reference {last:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn chunks_arrive_after_the_latency_stamped_with_their_observation() {
    // A plain checkpoint (no velocity head): finite-difference velocities.
    let dir = checkpoint("latency", "act_fixture", Some([60, 80]), false);
    let scenario = scenario("drawer.toml");
    let sim = Sim::new(&scenario).unwrap();
    let mut camera = sim.camera().unwrap();
    let mut source = ActSource::load(&dir, fixed(80)).unwrap();
    let cam = &scenario.robot.camera;
    source.prepare(cam.width, cam.height, 1.0).unwrap();
    assert!(source.needs_frames());
    let step = TimeDelta::from_nanos(33_333_333);
    let state = JointState::at_rest(Timestamp::ZERO, JointVector::zeros());
    let mut now = Timestamp::ZERO;
    let mut got = Vec::new();
    for _ in 0..7 {
        let frame = camera.capture().unwrap();
        if let Some(c) = source.next_chunk(now, 0.0, &state, Some(&frame)).unwrap() {
            got.push((now, c));
        }
        now = now.saturating_add(step);
    }
    // Observations at ticks 0 and 3 (the first delivered at tick 3, >= 80 ms), 6.
    let ticks: Vec<u64> = got.iter().map(|(t, _)| t.as_nanos() / 33_333_333).collect();
    assert_eq!(ticks, [3, 6]);
    assert_eq!(got[0].1.start(), Timestamp::ZERO);
    assert_eq!(
        got[1].1.start(),
        Timestamp::ZERO.saturating_add(TimeDelta::from_nanos(3 * 33_333_333))
    );
    assert_eq!(source.stats().forwards, 3);
    assert_eq!(source.stats().delivered, 2);
    // The fixture's 10-step chunk, velocities by central differences of the positions.
    let c = &got[0].1;
    assert_eq!(c.len(), 10);
    let s = c.as_slice();
    for i in 1..9 {
        for j in 0..6 {
            let fd = (s[i + 1].position_rad[j] - s[i - 1].position_rad[j]) * 15.0;
            assert!((s[i].velocity_rad_s[j] - fd).abs() < 1e-3, "{i} {j}");
        }
    }
    match source.kind() {
        ManipulationSourceKind::Policy {
            velocity_source, ..
        } => assert_eq!(velocity_source, PolicyVelocitySource::FiniteDifference),
        other => panic!("{other:?}"),
    }
    // Measured latency: the chunk arrives at the first tick at or after the observation
    // plus the forward's measured wall time.
    let mut measured = ActSource::load(&dir, ActSourceOptions::default()).unwrap();
    measured.prepare(cam.width, cam.height, 1.0).unwrap();
    let mut now = Timestamp::ZERO;
    let mut arrival = None;
    let mut wall_s = 0.0;
    for tick in 0..100u64 {
        let frame = camera.capture().unwrap();
        let chunk = measured.next_chunk(now, 0.0, &state, Some(&frame)).unwrap();
        if tick == 0 {
            // The first forward's wall time (a later one starts when it is delivered).
            wall_s = measured.stats().mean_s;
        }
        if let Some(c) = chunk {
            assert_eq!(c.start(), Timestamp::ZERO);
            arrival = Some(tick);
            break;
        }
        now = now.saturating_add(step);
    }
    assert!(wall_s > 0.0);
    let expected = (wall_s / step.as_secs_f64()).ceil() as u64;
    assert_eq!(arrival, Some(expected), "forward took {wall_s} s");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_that_does_not_fit_is_refused_naming_the_key() {
    // The fixture as committed expects 3x64x96 images; the scenarios' camera is 160x120.
    let dir = checkpoint("mismatch", "act_fixture", None, false);
    let scenario = scenario("drawer.toml");
    let cam = &scenario.robot.camera;
    let mut source = ActSource::load(&dir, ActSourceOptions::default()).unwrap();
    for e in [
        source.check_camera(cam.width, cam.height).unwrap_err(),
        source.prepare(cam.width, cam.height, 1.0).unwrap_err(),
    ] {
        match &e {
            ActSourceError::Mismatch { key, reason } => {
                assert_eq!(key, "observation.images.front");
                assert!(reason.contains("160x120"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        let mission: MissionError = e.into();
        assert!(
            mission.to_string().contains("observation.images.front"),
            "{mission}"
        );
        assert!(
            matches!(mission, MissionError::Policy { ref key, .. } if key == "observation.images.front")
        );
    }
    // A 3:2 camera is resized to it.
    source.check_camera(192, 128).unwrap();
    let _ = std::fs::remove_dir_all(&dir);

    // Two cameras: the robot has one.
    let dir = checkpoint("two-cameras", "act_fixture_2cam", Some([60, 80]), false);
    match ActSource::load(&dir, ActSourceOptions::default()).unwrap_err() {
        ActSourceError::Mismatch { key, .. } => assert_eq!(key, "observation.images.wrist"),
        other => panic!("{other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);

    // Not a checkpoint at all.
    let missing = std::env::temp_dir().join("tonav-mission-policy-no-such-dir");
    assert!(matches!(
        ActSource::load(&missing, ActSourceOptions::default()),
        Err(ActSourceError::Load { .. })
    ));
}
