//! Fuzzes the LeRobot v3 dataset reader: the committed LeRobot-written fixture with one
//! of its five files replaced by the input (its first byte picks the file) opens or is
//! refused with an error, and `Dataset::verify` (every episode, its velocity labels and
//! every image) returns, never panics. Seeds: `.ci/fuzz.sh seeds` (the fixture's own files).
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use tonav_dataset::Dataset;

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tonav-dataset/tests/dataset_fixture_lerobot");

/// The fixture's files, in the order the input's first byte selects them.
pub const FILES: [&str; 5] = [
    "meta/info.json",
    "meta/stats.json",
    "meta/tasks.parquet",
    "meta/episodes/chunk-000/file-000.parquet",
    "data/chunk-000/file-000.parquet",
];

/// A per-process copy of the fixture, restored before each input.
fn work_dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        std::env::temp_dir().join(format!("tonav-fuzz-dataset-{}", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    let dir = work_dir();
    for f in FILES {
        let to = dir.join(f);
        std::fs::create_dir_all(to.parent().expect("a file in a folder")).expect("temp dir");
        std::fs::copy(PathBuf::from(FIXTURE).join(f), &to).expect("fixture file");
    }
    std::fs::write(dir.join(FILES[usize::from(which) % FILES.len()]), bytes).expect("temp file");
    if let Ok(d) = Dataset::open(dir) {
        let _ = d.verify();
    }
});
