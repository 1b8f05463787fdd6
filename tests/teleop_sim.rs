//! AVTF teleoperation in the simulator: coupled tracking lags less than position-only,
//! and a recorded episode reads back as a LeRobot dataset.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
#![cfg(feature = "sim")]

mod common;

use tonav::dataset::{Dataset, velocity_labels};
use tonav::hw::{Arm, Tick};
use tonav::sim::Scenario;
use tonav::sim::{Sim, SimCamera};
use tonav::teleop::sim::{
    OperatorConfig, run_sim_episode, run_sim_episode_over_can, run_sim_episode_with,
};
use tonav::teleop::{Recording, TeleopConfig, TeleopError, World, run_session};

fn drawer() -> Scenario {
    common::scenario("drawer.toml")
}

#[test]
fn coupled_teleoperation_lags_less_than_position_only_at_2x() {
    let scenario = drawer();
    let operator = OperatorConfig {
        speed: 2.0,
        follower_at_ready_pose: false,
        ..OperatorConfig::default()
    };
    let coupled = run_sim_episode(&scenario, 0, &TeleopConfig::coupled(), &operator, None).unwrap();
    let position = run_sim_episode(
        &scenario,
        0,
        &TeleopConfig::position_only(),
        &operator,
        None,
    )
    .unwrap();
    eprintln!("coupled:       {}", coupled.stats);
    eprintln!("position-only: {}", position.stats);
    let (c, p) = (
        coupled.stats.mean_lag_s.unwrap(),
        position.stats.mean_lag_s.unwrap(),
    );
    assert!(c < p, "coupled lag {c} s, position-only {p} s");
    let rms = |s: &tonav::teleop::TeleopStats| s.rms_error_rad.iter().sum::<f64>();
    assert!(rms(&coupled.stats) < rms(&position.stats));
}

#[test]
fn two_piper_drivers_over_virtual_buses_teleoperate_the_task_like_the_direct_arms() {
    // The paper's AVTF setup: both arms through the Piper driver and the CAN protocol
    // (the follower's only commands are the MIT frames the emulated controller decodes).
    let scenario = drawer();
    let operator = OperatorConfig::default();
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let config = TeleopConfig::coupled();
    let can = run_sim_episode_over_can(&scenario, 0, &config, &operator, &never).unwrap();
    let direct = run_sim_episode_with(&scenario, 0, &config, &operator, None, &never).unwrap();
    eprintln!("over CAN: {}", can.stats);
    eprintln!("direct:   {}", direct.stats);
    assert!(can.success && direct.success);
    // The protocol's quantisation (0.001°, 0.001 rad/s) and one cycle of feedback delay
    // cost little tracking.
    let rms = |s: &tonav::teleop::TeleopStats| s.rms_error_rad.iter().sum::<f64>();
    assert!(
        rms(&can.stats) < 1.5 * rms(&direct.stats) + 0.01,
        "{} vs {}",
        rms(&can.stats),
        rms(&direct.stats)
    );
}

#[test]
fn a_recorded_episode_reads_back_with_consistent_velocity_labels() {
    let dir = std::env::temp_dir().join(format!("tonav-teleop-rec-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scenario = drawer();
    let spec = tonav::dataset::DatasetSpec::piper_arm(30, Some((160, 120)));
    let writer = tonav::dataset::DatasetWriter::create(&dir, spec).unwrap();
    let operator = OperatorConfig {
        speed: 2.0,
        ..OperatorConfig::default()
    };
    let ep = run_sim_episode(
        &scenario,
        3,
        &TeleopConfig::coupled(),
        &operator,
        Some(writer),
    )
    .unwrap();
    let (_, frames) = ep.recorded.unwrap();
    assert!(frames > 0);
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.info().total_episodes, 1);
    let e = d.read_episode(0).unwrap();
    assert_eq!(e.task, scenario.task.instruction);
    assert_eq!(e.frames.len() as u64, frames);
    // One frame per recording period of the samples' clock, none skipped: a recorder
    // thread that ran late caught up from the queued samples.
    for (k, f) in e.frames.iter().enumerate() {
        assert!(
            (f.timestamp_s - k as f64 / 30.0).abs() < 1e-6,
            "frame {k}: {}",
            f.timestamp_s
        );
    }
    let control_s = ep.stats.ticks as f64 / TeleopConfig::coupled().control_rate_hz;
    assert!(
        (frames as f64 - control_s * 30.0).abs() <= 2.0,
        "{frames} frames over {control_s} s of control samples"
    );
    for f in &e.frames {
        assert_eq!(f.state().unwrap().len(), 7);
        let img = f
            .image("observation.images.front")
            .unwrap()
            .decode_png()
            .unwrap();
        assert_eq!((img.width, img.height), (160, 120));
    }
    let labels = velocity_labels(&e, 30).unwrap();
    assert_eq!(labels.len(), e.frames.len());
    // Labels are bounded by what the arm can do (3 rad/s joint limit, with margin for
    // the finite difference of a lagging, noisy follower).
    assert!(labels.iter().flatten().all(|v| v.abs() < 6.0));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn invalid_settings_are_typed_errors() {
    let mut config = TeleopConfig::coupled();
    config.record_rate_hz = 0;
    let err = run_sim_episode(&drawer(), 0, &config, &OperatorConfig::default(), None);
    assert!(matches!(err, Err(TeleopError::InvalidConfig { .. })));
    let operator = OperatorConfig {
        speed: 0.0,
        ..OperatorConfig::default()
    };
    let err = run_sim_episode(&drawer(), 0, &TeleopConfig::coupled(), &operator, None);
    assert!(matches!(err, Err(TeleopError::InvalidConfig { .. })));
}

/// `TONAV_TELEOP_RECORD=DIR`: the `tonav teleop --record DIR` run (Fig. 2 numbers and
/// ten recorded episodes per task); does nothing without the variable.
#[test]
fn record_all_tasks_when_asked() {
    let Ok(dir) = std::env::var("TONAV_TELEOP_RECORD") else {
        return;
    };
    let root = env!("CARGO_MANIFEST_DIR");
    let tasks = [
        ("drawer", "drawer.toml"),
        ("lamp", "lamp.toml"),
        ("toilet-lid", "toilet_lid.toml"),
    ]
    .iter()
    .map(|(n, f)| {
        (
            (*n).to_owned(),
            format!("{root}/tonav-sim/scenarios/{f}").into(),
        )
    })
    .collect();
    let cmd = tonav::teleop::sim::TeleopCommand {
        tasks,
        record: Some(dir.into()),
        position_only: false,
        thumbnail: false,
        episodes: 10,
    };
    tonav::teleop::sim::run_command(&cmd, &mut |line| eprintln!("{line}")).unwrap();
}

/// Ends the session after `ticks` control cycles.
struct Ticks(u64);

impl World for Ticks {
    fn before_tick(&mut self, tick: &Tick) -> Result<bool, TeleopError> {
        Ok(tick.cycle < self.0)
    }
}

#[test]
fn stopping_a_recording_session_never_loses_the_recorder_result() {
    // The recorder used to be stopped from outside, which could end its loop before the
    // step that hands the recording back ran ("recorder ended without a result").
    let scenario = drawer();
    let dir = std::env::temp_dir().join(format!("tonav-teleop-stop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = tonav::dataset::DatasetSpec::piper_arm(30, None);
    let mut writer = Some(tonav::dataset::DatasetWriter::create(&dir, spec).unwrap());
    let mut config = TeleopConfig::coupled();
    config.control_rate_hz = 1000.0;
    config.record_rate_hz = 200;
    for attempt in 0..40_u64 {
        let sim = Sim::with_seed(&scenario, attempt).unwrap();
        let (mut master, mut follower) = (sim.arm(), sim.arm());
        master.enable().unwrap();
        follower.enable().unwrap();
        let recording = Recording::<SimCamera> {
            writer: writer.take().unwrap(),
            task: "stop".into(),
            camera: None,
        };
        let result = run_session(
            &config,
            master,
            follower,
            Ticks(attempt % 7),
            Some(recording),
            1000,
        )
        .unwrap_or_else(|e| panic!("attempt {attempt}: {e}"));
        let (rec, _frames) = result.recording.expect("the recording is handed back");
        writer = Some(rec.writer);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A dataset with one finished episode (fast operator), for the interrupt property, and
/// how long that episode took on the wall clock.
fn dataset_with_one_episode() -> &'static (std::path::PathBuf, std::time::Duration) {
    static DATASET: std::sync::OnceLock<(std::path::PathBuf, std::time::Duration)> =
        std::sync::OnceLock::new();
    DATASET.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("tonav-teleop-sigint-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = tonav::dataset::DatasetSpec::piper_arm(30, Some((160, 120)));
        let writer = tonav::dataset::DatasetWriter::create(&dir, spec).unwrap();
        let started = std::time::Instant::now();
        run_sim_episode(
            &drawer(),
            0,
            &TeleopConfig::coupled(),
            &fast_operator(),
            Some(writer),
        )
        .unwrap();
        (dir, started.elapsed())
    })
}

fn fast_operator() -> OperatorConfig {
    OperatorConfig {
        speed: 4.0,
        ..OperatorConfig::default()
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 20,
        ..proptest::prelude::ProptestConfig::default()
    })]

    /// Ctrl-C at 20 random moments of a recording (from its start to a little past its
    /// end), each time on the writer reopened from disk as a new `tonav teleop --record`
    /// run would: the dataset always opens and holds every episode that finished, each
    /// whole; the one in progress is discarded.
    #[test]
    fn ctrl_c_at_any_moment_keeps_every_finished_episode(moment in 0.0f64..1.2) {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, Ordering};
        let (dir, episode_time) = dataset_with_one_episode();
        let before = Dataset::open(dir).unwrap();
        let before_episodes = before.info().total_episodes as usize;
        let before_frames: Vec<usize> = (0..before_episodes)
            .map(|e| before.read_episode(e).unwrap().frames.len())
            .collect();
        let writer = tonav::dataset::DatasetWriter::open(dir).unwrap();
        let interrupt = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&interrupt);
        let after = episode_time.mul_f64(moment);
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(after);
            flag.store(true, Ordering::Relaxed);
        });
        let r = run_sim_episode_with(
            &drawer(),
            before_episodes as u64,
            &TeleopConfig::coupled(),
            &fast_operator(),
            Some(writer),
            &interrupt,
        );
        stopper.join().unwrap();
        let d = Dataset::open(dir).unwrap();
        let finished = match r {
            Err(TeleopError::Interrupted) => None,
            Ok(ep) => Some(ep.recorded.unwrap().1),
            Err(e) => panic!("after {after:?}: {e}"),
        };
        let expected = (before_episodes + usize::from(finished.is_some())) as u64;
        proptest::prop_assert_eq!(d.info().total_episodes, expected, "after {:?}", after);
        for (e, n) in before_frames.iter().enumerate() {
            proptest::prop_assert_eq!(d.read_episode(e).unwrap().frames.len(), *n);
        }
        if let Some(frames) = finished {
            let last = d.read_episode(before_episodes).unwrap();
            proptest::prop_assert_eq!(last.frames.len() as u64, frames);
        }
    }
}

#[test]
fn recordings_that_cannot_be_made_are_refused_before_anything_runs() {
    use tonav::teleop::sim::{TeleopCommand, open_recording, run_command};
    let dir = std::env::temp_dir().join(format!("tonav-teleop-upfront-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let tasks = vec![
        ("drawer".to_owned(), common::scenario_path("drawer.toml")),
        ("lamp".to_owned(), common::scenario_path("lamp.toml")),
    ];
    // The second task's dataset holds position-only demonstrations: a coupled recording
    // of both tasks is refused before the first task's statistics run.
    let spec = tonav::dataset::DatasetSpec::piper_arm(30, None);
    drop(open_recording(&dir.join("lamp"), spec, true, &mut |_| {}).unwrap());
    let mut lines = Vec::new();
    let cmd = TeleopCommand {
        tasks: tasks.clone(),
        record: Some(dir.clone()),
        position_only: false,
        thumbnail: false,
        episodes: 1,
    };
    let err = run_command(&cmd, &mut |l| lines.push(l.to_owned())).unwrap_err();
    assert!(matches!(err, TeleopError::InvalidConfig { .. }), "{err}");
    assert!(
        lines.is_empty(),
        "work was done before the refusal: {lines:?}"
    );
    // A record directory that is a file.
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let cmd = TeleopCommand {
        record: Some(file),
        ..cmd
    };
    let mut lines = Vec::new();
    assert!(run_command(&cmd, &mut |l| lines.push(l.to_owned())).is_err());
    assert!(lines.is_empty(), "{lines:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn coupled_and_position_only_demonstrations_never_mix_in_one_dataset() {
    use tonav::teleop::sim::{COUPLED, TELEOP_MODE_KEY, open_recording};
    let dir = std::env::temp_dir().join(format!("tonav-teleop-modes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = || tonav::dataset::DatasetSpec::piper_arm(30, None);
    let mut lines = Vec::new();
    let w = open_recording(&dir, spec(), false, &mut |l| lines.push(l.to_owned())).unwrap();
    assert_eq!(w.info().extra[TELEOP_MODE_KEY], COUPLED);
    drop(w);
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.info().extra[TELEOP_MODE_KEY], COUPLED);
    // The same mode appends; the other is refused, naming the flag.
    open_recording(&dir, spec(), false, &mut |l| lines.push(l.to_owned())).unwrap();
    let err = open_recording(&dir, spec(), true, &mut |l| lines.push(l.to_owned())).unwrap_err();
    assert!(
        matches!(
            &err,
            TeleopError::InvalidConfig {
                what: "--position-only",
                ..
            }
        ),
        "{err}"
    );
    assert!(lines.is_empty(), "{lines:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_dataset_is_recorded_with_the_thumbnail_throughout_or_without_it() {
    use tonav::teleop::sim::open_recording;
    let dir = std::env::temp_dir().join(format!("tonav-teleop-thumb-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let with = || {
        let mut spec = tonav::dataset::DatasetSpec::piper_arm(30, Some((160, 120)));
        spec.environment_state = Some(tonav::policy::thumbnail::thumbnail_names());
        spec
    };
    let without = || tonav::dataset::DatasetSpec::piper_arm(30, Some((160, 120)));
    let w = open_recording(&dir, with(), false, &mut |_| {}).unwrap();
    assert_eq!(
        w.info().features[tonav::dataset::ENVIRONMENT_STATE].shape,
        vec![tonav::policy::thumbnail::THUMBNAIL_LEN]
    );
    drop(w);
    open_recording(&dir, with(), false, &mut |_| {}).unwrap();
    let err = open_recording(&dir, without(), false, &mut |_| {}).unwrap_err();
    assert!(
        matches!(
            &err,
            TeleopError::InvalidConfig {
                what: "--thumbnail",
                ..
            }
        ) && err.to_string().contains("with the thumbnail"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
