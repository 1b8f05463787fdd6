//! The dataset reader reads outside files: a LeRobot-written dataset with one file
//! corrupted (bytes overwritten, or cut short) opens or is refused with an error, and
//! reading every episode, its velocity labels and every image returns, never panics. (A
//! proptest stand-in for a fuzz target: bounded cases in CI, more by hand with
//! `PROPTEST_CASES=2000`.)
// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use tonav_dataset::Dataset;

const FILES: [&str; 5] = [
    "meta/info.json",
    "meta/stats.json",
    "meta/tasks.parquet",
    "meta/episodes/chunk-000/file-000.parquet",
    "data/chunk-000/file-000.parquet",
];

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/dataset_fixture_lerobot")
}

/// A copy of the fixture with `file` replaced by `bytes`.
fn corrupted_copy(file: &str, bytes: &[u8], case: u64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "tonav-dataset-never-panics-{}-{case}",
        std::process::id()
    ));
    for f in FILES {
        let to = dir.join(f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(fixture().join(f), &to).unwrap();
    }
    std::fs::write(dir.join(file), bytes).unwrap();
    dir
}

/// Opens `dir` and reads everything in it, ignoring errors.
fn read_everything(dir: &Path) {
    if let Ok(d) = Dataset::open(dir) {
        let _ = d.verify();
    }
}

#[test]
fn the_fixture_verifies_whole() {
    let d = Dataset::open(fixture()).unwrap();
    let summary = d.verify().unwrap();
    assert_eq!(summary.episodes, d.episodes().len());
    assert_eq!(summary.frames as u64, d.info().total_frames);
    // A frame each of its image features, PNG-decoded.
    let cameras = d
        .info()
        .features
        .values()
        .filter(|f| f.dtype == "image")
        .count();
    assert_eq!(summary.images, summary.frames * cameras);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn a_corrupted_dataset_file_is_an_error_not_a_panic(
        which in 0usize..FILES.len(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        case in any::<u64>(),
    ) {
        let file = FILES[which];
        let mut bytes = std::fs::read(fixture().join(file)).unwrap();
        for (at, value) in &edits {
            let i = at.index(bytes.len());
            bytes[i] = *value;
        }
        if let Some(cut) = cut {
            let len = cut.index(bytes.len());
            bytes.truncate(len);
        }
        let dir = corrupted_copy(file, &bytes, case);
        read_everything(&dir);
        std::fs::remove_dir_all(dir).unwrap();
    }
}
