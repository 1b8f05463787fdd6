//! LeRobot v3.0 dataset: write -> read round trips, velocity labels, crash safety.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use proptest::prelude::*;
use tonav_dataset::{
    Dataset, DatasetError, DatasetSpec, DatasetWriter, FeatureValue, Frame, RgbFrame,
    velocity_labels,
};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tonav-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn image(w: u32, h: u32, seed: u8) -> RgbFrame {
    let data = (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
        .collect();
    RgbFrame::new(w, h, data).unwrap()
}

fn frame(k: usize, seed: f32, with_image: bool) -> Frame {
    let q: Vec<f32> = (0..7).map(|j| seed + 0.01 * (k * (j + 1)) as f32).collect();
    let a: Vec<f32> = q.iter().map(|x| x + 0.5).collect();
    let v: Vec<f32> = q.iter().map(|x| -x).collect();
    let f = Frame::new(k as f64 / 30.0, q, a, v);
    if with_image {
        f.with_image(image(16, 12, k as u8))
    } else {
        f
    }
}

#[test]
fn round_trip_checks_every_field() {
    let dir = temp_dir("roundtrip");
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, Some((16, 12)))).unwrap();
    let tasks = [
        "close the drawer",
        "press the lamp switch",
        "close the drawer",
    ];
    let lengths = [5usize, 3, 4];
    let mut written = Vec::new();
    for (e, (task, len)) in tasks.iter().zip(lengths).enumerate() {
        w.start_episode(task).unwrap();
        let frames: Vec<Frame> = (0..len).map(|k| frame(k, e as f32, true)).collect();
        for f in &frames {
            w.add_frame(f.clone()).unwrap();
        }
        let summary = w.finish_episode().unwrap();
        assert_eq!(summary.episode_index, e as u64);
        assert_eq!(summary.length, len as u64);
        written.push(frames);
    }
    let d = Dataset::open(&dir).unwrap();
    let info = d.info();
    assert_eq!(info.codebase_version, "v3.0");
    assert_eq!(info.fps, 30);
    assert_eq!(info.total_episodes, 3);
    assert_eq!(info.total_frames, 12);
    assert_eq!(info.total_tasks, 2);
    assert_eq!(
        info.features["observation.images.front"].shape,
        vec![12, 16, 3]
    );
    assert_eq!(d.tasks(), ["close the drawer", "press the lamp switch"]);
    assert_eq!(d.stats()["observation.state"].count, 12);
    let mut global = 0u64;
    for (e, frames) in written.iter().enumerate() {
        let ep = d.read_episode(e).unwrap();
        assert_eq!(ep.task, tasks[e]);
        assert_eq!(ep.frames.len(), frames.len());
        for (k, (got, want)) in ep.frames.iter().zip(frames).enumerate() {
            assert_eq!(got.frame_index, k as u64);
            assert_eq!(got.episode_index, e as u64);
            assert_eq!(got.index, global);
            assert_eq!(got.task_index, if e == 1 { 1 } else { 0 });
            assert_eq!(got.timestamp_s, f64::from(want.timestamp_s as f32));
            let wide = |v: &[f32]| v.iter().map(|x| f64::from(*x)).collect::<Vec<_>>();
            assert_eq!(got.state().unwrap(), wide(&want.state).as_slice());
            assert_eq!(got.action().unwrap(), wide(&want.action).as_slice());
            assert_eq!(
                got.action_velocity().unwrap(),
                wide(&want.action_velocity).as_slice()
            );
            let img = got.image("observation.images.front").unwrap();
            assert_eq!(&img.decode_png().unwrap(), want.image.as_ref().unwrap());
            global += 1;
        }
    }
    assert!(matches!(
        d.read_episode(3),
        Err(DatasetError::NoSuchEpisode { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

/// A one-episode dataset of the frames `frame(0..4)` in `dir`, read back.
fn four_frames(dir: &std::path::Path, frame: impl Fn(usize) -> Frame) -> tonav_dataset::Episode {
    let mut w = DatasetWriter::create(dir, DatasetSpec::piper_arm(30, None)).unwrap();
    w.start_episode("t").unwrap();
    for k in 0..4 {
        w.add_frame(frame(k)).unwrap();
    }
    w.finish_episode().unwrap();
    Dataset::open(dir).unwrap().read_episode(0).unwrap()
}

#[test]
fn velocity_labels_are_the_recorded_master_velocity() {
    let dir = temp_dir("labels");
    let ep = four_frames(&dir, |k| {
        let q = vec![0.5 * (k * k) as f32; 7];
        Frame::new(k as f64 / 30.0, q, vec![9.0; 7], vec![k as f32; 7])
    });
    let labels = velocity_labels(&ep, 30).unwrap();
    assert_eq!(labels.len(), 4);
    for (k, l) in labels.iter().enumerate() {
        assert!(
            l.iter().all(|x| (x - k as f64).abs() < 1e-9),
            "{l:?} vs {k}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_recorded_velocities_labels_are_forward_differences_of_the_action() {
    let dir = temp_dir("labels-fd");
    let mut ep = four_frames(&dir, |k| {
        let a = vec![0.5 * (k * k) as f32; 7];
        Frame::new(k as f64 / 30.0, vec![0.0; 7], a, vec![0.0; 7])
    });
    // A dataset of another recorder, without `action.velocity`.
    for f in &mut ep.frames {
        f.values.remove(tonav_dataset::ACTION_VELOCITY);
    }
    let labels = velocity_labels(&ep, 30).unwrap();
    let expected = [0.5 * 30.0, 1.5 * 30.0, 2.5 * 30.0, 2.5 * 30.0];
    for (l, e) in labels.iter().zip(expected) {
        assert!(l.iter().all(|x| (x - e).abs() < 1e-4), "{l:?} vs {e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_frames_are_typed_errors() {
    let dir = temp_dir("bad");
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, Some((4, 4)))).unwrap();
    assert!(w.add_frame(frame(0, 0.0, false)).is_err()); // no episode
    w.start_episode("t").unwrap();
    assert!(w.add_frame(frame(0, 0.0, false)).is_err()); // no image
    let mut f = frame(0, 0.0, false).with_image(image(4, 4, 0));
    f.state.pop();
    assert!(matches!(
        w.add_frame(f),
        Err(DatasetError::InvalidInput { field: "state", .. })
    ));
    let mut f = frame(0, 0.0, false).with_image(image(4, 4, 0));
    f.action[0] = f32::NAN;
    assert!(w.add_frame(f).is_err());
    w.add_frame(frame(1, 0.0, false).with_image(image(4, 4, 0)))
        .unwrap();
    // not after the previous frame
    assert!(
        w.add_frame(frame(1, 0.0, false).with_image(image(4, 4, 0)))
            .is_err()
    );
    assert!(matches!(
        DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, None)),
        Err(DatasetError::AlreadyExists(_))
    ));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_corrupt_info_names_the_file_and_field() {
    let dir = temp_dir("corrupt");
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, None)).unwrap();
    w.start_episode("t").unwrap();
    w.add_frame(frame(0, 0.0, false)).unwrap();
    w.finish_episode().unwrap();
    let info = dir.join("meta/info.json");
    let text = std::fs::read_to_string(&info).unwrap();
    std::fs::write(&info, text.replace("\"v3.0\"", "\"v2.1\"")).unwrap();
    let err = Dataset::open(&dir).unwrap_err().to_string();
    assert!(
        err.contains("info.json") && err.contains("codebase_version"),
        "{err}"
    );
    std::fs::write(
        &info,
        text.replace(
            "\"shape\": [\n        7\n      ]",
            "\"shape\": [\n        6\n      ]",
        ),
    )
    .unwrap();
    let err = Dataset::open(&dir)
        .unwrap()
        .read_episode(0)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("file-000.parquet") && err.contains("action"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The child half of the crash test: records two episodes, then dies mid-episode
/// (abort: no destructors, no flushing), leaving a half-written temporary file too.
#[test]
fn crash_child() {
    let Ok(dir) = std::env::var("TONAV_DATASET_CRASH_DIR") else {
        return;
    };
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, Some((8, 6)))).unwrap();
    for e in 0..2 {
        w.start_episode("close the drawer").unwrap();
        for k in 0..5 {
            w.add_frame(frame(k, e as f32, false).with_image(image(8, 6, k as u8)))
                .unwrap();
        }
        w.finish_episode().unwrap();
    }
    w.start_episode("close the drawer").unwrap();
    for k in 0..3 {
        w.add_frame(frame(k, 9.0, false).with_image(image(8, 6, 0)))
            .unwrap();
    }
    // What a kill during the data file write leaves: a partial temporary file and,
    // for a kill between the two renames, a data file no episode refers to.
    let data = PathBuf::from(&dir).join("data/chunk-000");
    std::fs::write(data.join("file-002.parquet.tmp"), b"PAR1 partial").unwrap();
    std::fs::copy(data.join("file-001.parquet"), data.join("file-002.parquet")).unwrap();
    std::process::abort();
}

#[test]
fn a_killed_writer_leaves_every_completed_episode_readable() {
    let dir = temp_dir("crash");
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "crash_child",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("TONAV_DATASET_CRASH_DIR", &dir)
        .status()
        .unwrap();
    assert!(!status.success(), "the child must die");
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.episodes().len(), 2);
    for e in 0..2 {
        assert_eq!(d.read_episode(e).unwrap().frames.len(), 5);
    }
    // Re-opening for writing repairs the folder and appends after the survivors.
    let mut w = DatasetWriter::open(&dir).unwrap();
    assert!(!dir.join("data/chunk-000/file-002.parquet.tmp").exists());
    assert!(!dir.join("data/chunk-000/file-002.parquet").exists());
    assert_eq!(w.episode_count(), 2);
    w.start_episode("close the drawer").unwrap();
    w.add_frame(frame(0, 1.0, false).with_image(image(8, 6, 1)))
        .unwrap();
    w.finish_episode().unwrap();
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.info().total_episodes, 3);
    assert_eq!(d.info().total_frames, 11);
    assert_eq!(d.stats()["observation.state"].count, 11);
    assert_eq!(d.read_episode(2).unwrap().frames[0].index, 10);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn open_rebuilds_lagging_metadata() {
    let dir = temp_dir("lagging");
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, None)).unwrap();
    w.start_episode("t").unwrap();
    w.add_frame(frame(0, 0.0, false)).unwrap();
    w.finish_episode().unwrap();
    let info = std::fs::read(dir.join("meta/info.json")).unwrap();
    let stats = std::fs::read(dir.join("meta/stats.json")).unwrap();
    w.start_episode("t").unwrap();
    w.add_frame(frame(0, 1.0, false)).unwrap();
    w.add_frame(frame(1, 1.0, false)).unwrap();
    w.finish_episode().unwrap();
    // A kill after the episode table was renamed, before stats / info were.
    std::fs::write(dir.join("meta/info.json"), info).unwrap();
    std::fs::write(dir.join("meta/stats.json"), stats).unwrap();
    let w = DatasetWriter::open(&dir).unwrap();
    assert_eq!(w.info().total_episodes, 2);
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.info().total_frames, 3);
    assert_eq!(d.stats()["observation.state"].count, 3);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dropping_the_writer_mid_episode_keeps_the_finished_ones() {
    let dir = temp_dir("drop");
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, None)).unwrap();
    w.start_episode("t").unwrap();
    w.add_frame(frame(0, 0.0, false)).unwrap();
    w.finish_episode().unwrap();
    w.start_episode("t").unwrap();
    w.add_frame(frame(0, 0.0, false)).unwrap();
    drop(w);
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.episodes().len(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    fn any_finite_vectors_round_trip_bit_exactly(
        rows in proptest::collection::vec(proptest::collection::vec(-1e6f32..1e6, 21), 1..20)
    ) {
        let dir = temp_dir("prop");
        let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, None)).unwrap();
        w.start_episode("p").unwrap();
        for (k, r) in rows.iter().enumerate() {
            w.add_frame(Frame::new(k as f64 * 0.1, r[..7].to_vec(), r[7..14].to_vec(), r[14..].to_vec())).unwrap();
        }
        w.finish_episode().unwrap();
        let ep = Dataset::open(&dir).unwrap().read_episode(0).unwrap();
        for (f, r) in ep.frames.iter().zip(&rows) {
            let wide: Vec<f64> = r.iter().map(|x| f64::from(*x)).collect();
            prop_assert_eq!(f.state().unwrap(), &wide[..7]);
            prop_assert_eq!(f.action().unwrap(), &wide[7..14]);
            prop_assert_eq!(f.action_velocity().unwrap(), &wide[14..]);
            prop_assert!(!f.values.values().any(|v| matches!(v, FeatureValue::Image(_))));
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// Writes a small dataset with images to `$TONAV_DATASET_OUT` for the LeRobot check
/// script (`scripts/check_dataset.py`); does nothing without the variable.
#[test]
fn write_sample_for_the_lerobot_check() {
    let Ok(dir) = std::env::var("TONAV_DATASET_OUT") else {
        return;
    };
    let mut w = DatasetWriter::create(&dir, DatasetSpec::piper_arm(30, Some((16, 12)))).unwrap();
    for (e, task) in ["close the drawer", "lower the toilet lid"]
        .iter()
        .enumerate()
    {
        w.start_episode(task).unwrap();
        for k in 0..10 {
            w.add_frame(frame(k, e as f32, true)).unwrap();
        }
        w.finish_episode().unwrap();
    }
}

#[test]
fn an_environment_state_is_recorded_read_back_and_has_statistics() {
    let dir = temp_dir("environment-state");
    let mut spec = DatasetSpec::piper_arm(30, None);
    spec.environment_state = Some(vec!["a".into(), "b".into(), "c".into()]);
    let mut w = DatasetWriter::create(&dir, spec).unwrap();
    w.start_episode("close the drawer").unwrap();
    let env = |k: usize| vec![k as f32, 2.0, -(k as f32)];
    for k in 0..4 {
        let mut f = frame(k, 0.0, false);
        f.environment_state = Some(env(k));
        w.add_frame(f).unwrap();
    }
    // Missing, of the wrong length or not finite: refused, naming the field.
    for bad in [None, Some(vec![1.0, 2.0]), Some(vec![1.0, f32::NAN, 0.0])] {
        let mut f = frame(9, 0.0, false);
        f.environment_state = bad;
        assert!(matches!(
            w.add_frame(f),
            Err(DatasetError::InvalidInput {
                field: "environment_state",
                ..
            })
        ));
    }
    w.finish_episode().unwrap();
    let d = Dataset::open(&dir).unwrap();
    let key = tonav_dataset::ENVIRONMENT_STATE;
    assert_eq!(d.info().features[key].shape, vec![3]);
    let ep = d.read_episode(0).unwrap();
    for (k, f) in ep.frames.iter().enumerate() {
        let want: Vec<f64> = env(k).iter().map(|x| f64::from(*x)).collect();
        assert_eq!(f.vector(key).unwrap(), want.as_slice());
    }
    let s = &d.stats()[key];
    assert_eq!(s.mean, vec![1.5, 2.0, -1.5]);
    // A dataset without one refuses a frame that has one.
    let dir2 = temp_dir("no-environment-state");
    let mut w = DatasetWriter::create(&dir2, DatasetSpec::piper_arm(30, None)).unwrap();
    w.start_episode("t").unwrap();
    let mut f = frame(0, 0.0, false);
    f.environment_state = Some(env(0));
    assert!(w.add_frame(f).is_err());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}
