//! The checkpoint loader reads outside files: whatever the bytes, it returns (a policy
//! or a typed error), never panics; a policy it accepts runs a forward without panicking.
//! (A proptest stand-in for a fuzz target: bounded cases in CI, more by hand with
//! `PROPTEST_CASES=2000`.)
// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod act_common;

use std::path::{Path, PathBuf};

use act_common::{FIXTURE, checkpoint};
use proptest::prelude::*;
use tonav_policy::act::{ActConfig, ActPolicy, Observation};

/// The files of a valid checkpoint of the small fixture, by name (built once).
fn valid_files() -> Vec<(String, Vec<u8>)> {
    static FILES: std::sync::OnceLock<Vec<(String, Vec<u8>)>> = std::sync::OnceLock::new();
    FILES.get_or_init(build_valid_files).clone()
}

fn build_valid_files() -> Vec<(String, Vec<u8>)> {
    let dir = checkpoint(
        FIXTURE,
        "never-panics-src",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|f| {
            let p = f.unwrap().path();
            let name = p.file_name().unwrap().to_str().unwrap().to_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    files.sort();
    std::fs::remove_dir_all(dir).unwrap();
    files
}

/// Writes `files` into a fresh directory for case `case`.
fn write_dir(files: &[(String, Vec<u8>)], case: u64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "tonav-act-never-panics-{}-{case}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, bytes) in files {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    dir
}

/// Loads `dir` and, if it loads, runs one forward on zero inputs of the right sizes.
fn load_and_run(dir: &Path) {
    let Ok(mut policy) = ActPolicy::load(dir) else {
        return;
    };
    let config = policy.config().clone();
    let state = vec![0.0f32; config.state_dim];
    let images: Vec<Vec<f32>> = config
        .cameras
        .iter()
        .map(|c| vec![0.5f32; 3 * c.height * c.width])
        .collect();
    let refs: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    let _ = policy.predict(&Observation {
        state: &state,
        env_state: &[],
        images: &refs,
    });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// One file of a valid checkpoint with some bytes overwritten or cut short.
    #[test]
    fn a_corrupted_checkpoint_file_is_an_error_not_a_panic(
        which in 0usize..16,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        case in any::<u64>(),
    ) {
        let mut files = valid_files();
        let n = files.len();
        let bytes = &mut files[which % n].1;
        for (at, value) in &edits {
            let i = at.index(bytes.len());
            bytes[i] = *value;
        }
        if let Some(cut) = cut {
            let len = cut.index(bytes.len());
            bytes.truncate(len);
        }
        let dir = write_dir(&files, case);
        load_and_run(&dir);
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// `config.json` text of any kind.
    #[test]
    fn any_config_text_is_parsed_or_refused(text in "\\PC{0,300}") {
        let _ = ActConfig::from_json(&text);
    }
}
