//! The scripted expert (issue 16, item 1): randomised demonstrations that succeed from
//! perturbed base poses and object parameters, driven through the AVTF teleoperation
//! path, and their recording with the mode and per-episode draws marked.
#![cfg(feature = "sim")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tonav::sim::Scenario;
use tonav::sim::expert::{ExpertPlanner, RandomizationRanges};
use tonav::teleop::TeleopConfig;
use tonav::teleop::sim::{
    EPISODE_PARAMS_FILE, POSITION_ONLY, TELEOP_MODE_KEY, TeleopCommand,
    run_randomized_command_with, run_randomized_episode,
};

fn scenario_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tonav-sim/scenarios")
        .join(format!("{name}.toml"))
}

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(scenario_path(name)).unwrap()
}

/// The expert, coupled, from 5 randomised starts of `name`: every one succeeds, and the
/// starts really differ (base offsets and object poses drawn apart).
fn expert_succeeds_from_randomised_starts(name: &str) {
    let nominal = scenario(name);
    let planner = ExpertPlanner::new(&nominal).unwrap();
    let ranges = RandomizationRanges::for_task(&nominal);
    let never = Arc::new(AtomicBool::new(false));
    let mut laterals = Vec::new();
    for seed in 0..5 {
        let (ep, p) = run_randomized_episode(
            &nominal,
            &planner,
            seed,
            &ranges,
            &TeleopConfig::coupled(),
            None,
            &never,
        )
        .unwrap();
        eprintln!("{name} seed {seed}: success {} {p:?}", ep.success);
        assert!(ep.success, "{name} seed {seed} failed: {p:?}");
        assert!(p.lateral_m >= ranges.lateral_m.min && p.lateral_m <= ranges.lateral_m.max);
        laterals.push(p.lateral_m);
    }
    let spread = laterals.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - laterals.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        spread > 0.2 * (ranges.lateral_m.max - ranges.lateral_m.min),
        "{laterals:?}"
    );
}

#[test]
fn expert_closes_the_drawer_from_randomised_starts() {
    expert_succeeds_from_randomised_starts("drawer");
}

#[test]
fn expert_turns_on_the_lamp_from_randomised_starts() {
    expert_succeeds_from_randomised_starts("lamp");
}

#[test]
fn expert_lowers_the_toilet_lid_from_randomised_starts() {
    expert_succeeds_from_randomised_starts("toilet_lid");
}

/// A randomised position-only recording reads back with its mode in `meta/info.json`,
/// one draw per episode in the side file, and, appended to, continues the seeds.
#[test]
fn randomised_recording_marks_mode_and_per_episode_draws() {
    let dir = std::env::temp_dir().join(format!("tonav-expert-rec-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let cmd = TeleopCommand {
        tasks: vec![("lamp".into(), scenario_path("lamp"))],
        record: Some(dir.clone()),
        position_only: true,
        thumbnail: false,
        episodes: 2,
    };
    let never = Arc::new(AtomicBool::new(false));
    let mut lines = Vec::new();
    run_randomized_command_with(&cmd, &mut |l| lines.push(l.to_owned()), &never).unwrap();
    // Appending continues the seeds (2) rather than repeating a draw.
    let more = TeleopCommand {
        episodes: 1,
        ..cmd.clone()
    };
    run_randomized_command_with(&more, &mut |l| lines.push(l.to_owned()), &never).unwrap();
    eprintln!("{}", lines.join("\n"));
    let root = dir.join("lamp");
    let ds = tonav::dataset::Dataset::open(&root).unwrap();
    assert_eq!(ds.episodes().len(), 3);
    assert_eq!(
        ds.info()
            .extra
            .get(TELEOP_MODE_KEY)
            .and_then(|v| v.as_str()),
        Some(POSITION_ONLY)
    );
    let text = std::fs::read_to_string(root.join(EPISODE_PARAMS_FILE)).unwrap();
    let rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 3);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["episode_index"].as_u64(), Some(i as u64));
        assert_eq!(r["seed"].as_u64(), Some(i as u64));
        assert_eq!(r["mode"].as_str(), Some(POSITION_ONLY));
        let frames = r["frames"].as_u64().unwrap();
        assert_eq!(frames, ds.episodes()[i].length);
        for k in ["stand_off_m", "lateral_m", "yaw_rad", "button_height_m"] {
            assert!(r[k].as_f64().unwrap().is_finite(), "{k}: {r}");
        }
        assert!(r["base_pose"]["x_m"].as_f64().is_some(), "{r}");
    }
    assert_ne!(rows[0]["lateral_m"], rows[1]["lateral_m"]);
    // The episodes' images come from the policy camera's resolution.
    let ep = ds.read_episode(0).unwrap();
    let img = ep.frames[0]
        .image("observation.images.front")
        .unwrap()
        .decode_png()
        .unwrap();
    assert_eq!((img.width, img.height), (160, 120));
    std::fs::remove_dir_all(&dir).ok();
}
