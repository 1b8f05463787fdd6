//! Reads a dataset that LeRobot 0.6.1 wrote itself (`scripts/make_dataset_fixture.py`):
//! snappy-compressed parquet, pandas-indexed tasks, HF image structs, per-episode stats.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tonav_dataset::{Dataset, DatasetWriter, velocity_labels};

fn fixture() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/dataset_fixture_lerobot")
}

#[test]
fn reads_every_field_of_a_lerobot_written_dataset() {
    let d = Dataset::open(fixture()).unwrap();
    assert_eq!(d.info().codebase_version, "v3.0");
    assert_eq!(d.info().total_episodes, 2);
    assert_eq!(d.tasks(), ["close the drawer", "turn on the lamp"]);
    assert_eq!(d.stats()["observation.state"].count, 10);
    for e in 0..2 {
        let ep = d.read_episode(e).unwrap();
        assert_eq!(ep.task, d.tasks()[e]);
        assert_eq!(ep.frames.len(), 5);
        for (k, f) in ep.frames.iter().enumerate() {
            assert_eq!(f.frame_index, k as u64);
            assert_eq!(f.index, (5 * e + k) as u64);
            assert_eq!(f.task_index, e as u64);
            assert!((f.timestamp_s - k as f64 / 30.0).abs() < 1e-6);
            let q: Vec<f64> = (0..7)
                .map(|j| f64::from(j as f32 * 0.1 + k as f32 * 0.01 + e as f32))
                .collect();
            let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
            assert!(close(f.state().unwrap(), &q), "{:?}", f.state());
            let a: Vec<f64> = q.iter().map(|x| x + 0.5).collect();
            assert!(close(f.action().unwrap(), &a));
            let v: Vec<f64> = q.iter().map(|x| -x).collect();
            assert!(close(f.action_velocity().unwrap(), &v));
            let img = f
                .image("observation.images.front")
                .unwrap()
                .decode_png()
                .unwrap();
            assert_eq!((img.width, img.height), (16, 12));
            assert!(img.data.iter().all(|&p| p == (k * 10 + e) as u8));
        }
        // The recorded `action.velocity`, frame by frame.
        let labels = velocity_labels(&ep, 30).unwrap();
        for (l, f) in labels.iter().zip(&ep.frames) {
            assert_eq!(l.as_slice(), f.action_velocity().unwrap());
        }
    }
}

#[test]
fn a_lerobot_written_dataset_can_be_appended_to() {
    let dir = std::env::temp_dir().join(format!("tonav-dataset-append-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let copy = |from: &std::path::Path, to: &std::path::Path| {
        for entry in walk(from) {
            let rel = entry.strip_prefix(from).unwrap();
            let target = to.join(rel);
            std::fs::create_dir_all(target.parent().unwrap()).unwrap();
            std::fs::copy(&entry, &target).unwrap();
        }
    };
    copy(&fixture(), &dir);
    let mut w = DatasetWriter::open(&dir).unwrap();
    w.start_episode("turn on the lamp").unwrap();
    let img = tonav_dataset::RgbFrame::new(16, 12, vec![7; 16 * 12 * 3]).unwrap();
    w.add_frame(
        tonav_dataset::Frame::new(0.0, vec![0.0; 7], vec![0.0; 7], vec![0.0; 7]).with_image(img),
    )
    .unwrap();
    w.finish_episode().unwrap();
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.info().total_episodes, 3);
    assert_eq!(d.tasks().len(), 2);
    let ep = d.read_episode(2).unwrap();
    assert_eq!((ep.frames[0].index, ep.frames[0].task_index), (10, 1));
    assert_eq!(d.read_episode(0).unwrap().frames.len(), 5);
    std::fs::remove_dir_all(&dir).ok();
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
