//! A real SIGINT to the `tonav teleop --record` command line (the example binary that
//! `cargo test` builds beside this test): it exits non-zero soon after, and the dataset
//! opens and holds every episode the command reported as recorded.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
#![cfg(feature = "sim")]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tonav::dataset::Dataset;

/// `target/<profile>/examples/tonav`, next to this test's `deps/` folder.
fn tonav_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(|deps| deps.parent()).unwrap();
    let bin = profile_dir
        .join("examples")
        .join(format!("tonav{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} not built: run the tests with `cargo test` (which builds the examples)",
        bin.display()
    );
    bin
}

#[test]
fn sigint_during_a_recording_exits_non_zero_and_keeps_the_recorded_episodes() {
    let dir = std::env::temp_dir().join(format!("tonav-cli-sigint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(tonav_binary())
        .args(["teleop", "--task", "drawer", "--episodes", "20", "--record"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut recorded = 0usize;
    let mut lines = Vec::new();
    let mut interrupted_at = None;
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        if line.contains("recorded episode") {
            recorded += 1;
            if interrupted_at.is_none() {
                // Into the next episode, then the signal (the `kill` utility: no libc
                // binding needed for one signal).
                std::thread::sleep(Duration::from_millis(700));
                let status = Command::new("kill")
                    .args(["-INT", &child.id().to_string()])
                    .status()
                    .unwrap();
                assert!(status.success());
                interrupted_at = Some(Instant::now());
            }
        }
        lines.push(line);
    }
    let status = child.wait().unwrap();
    let stopped_after = interrupted_at.expect("no episode was recorded").elapsed();
    assert!(
        !status.success(),
        "exit {status:?} after SIGINT:\n{}",
        lines.join("\n")
    );
    // Within a control cycle plus closing the dataset; generous for a loaded machine.
    assert!(stopped_after < Duration::from_secs(10), "{stopped_after:?}");
    let d = Dataset::open(dir.join("drawer")).unwrap();
    assert_eq!(
        d.info().total_episodes,
        recorded as u64,
        "{}",
        lines.join("\n")
    );
    for e in 0..recorded {
        assert!(!d.read_episode(e).unwrap().frames.is_empty());
    }
    std::fs::remove_dir_all(&dir).ok();
}
