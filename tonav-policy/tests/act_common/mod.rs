//! Shared by the ACT parity tests and the ACT benchmark: rebuilds a LeRobot checkpoint
//! directory from a committed fixture (config, normaliser files, the safetensors header)
//! and the deterministic weight formula of `scripts/make_act_fixture.py`.
#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    unreachable_pub
)]

use std::path::{Path, PathBuf};

use serde_json::Value;
use tonav_policy::act::KernelChoice;

/// The matrix kernels, each forced in turn by the tests and the benchmark, fastest
/// first (the order of `KernelChoice::Auto`'s pick).
pub const KERNELS: [KernelChoice; 4] = [
    KernelChoice::Avx512,
    KernelChoice::Avx2,
    KernelChoice::Neon,
    KernelChoice::Faer,
];

/// The kernels this CPU runs, forced (faer's always; AVX2 and AVX-512 where it has
/// them, NEON on aarch64). Prints the ones it skips.
pub fn available_kernels() -> Vec<KernelChoice> {
    KERNELS
        .into_iter()
        .filter(|k| {
            let ok = k.is_available();
            if !ok {
                eprintln!("kernel {k:?}: not on this CPU, skipped");
            }
            ok
        })
        .collect()
}

/// The small-config fixture (dim 32, 64x96 image, chunk 10).
pub const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/act_fixture");
/// The paper-size fixture (dim 512, 3x240x320 image, 14-dim state/action, chunk 30).
pub const FIXTURE_FULL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/act_fixture_full");
/// The small config with a second camera, `observation.images.wrist`.
pub const FIXTURE_2CAM: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/act_fixture_2cam");
/// The two-camera config with a pre-norm GELU transformer (two decoder layers), MIN_MAX
/// state and action, chunk 100.
pub const FIXTURE_PRENORM: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/act_fixture_prenorm");
/// The small config without a camera and with a 12-value environment state
/// (`--environment-state`).
pub const FIXTURE_ENV: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/act_fixture_env");

/// The small, paper-size and pre-norm fixtures with a tag each, for the checks that run
/// forwards on all three; without the paper-size one when `TONAV_SKIP_FULL_SIZE=1`
/// (`.ci/aarch64-parity.sh` under emulation, where its forward takes tens of seconds;
/// the small fixtures already run every product above faer's small-matrix size).
pub fn forward_fixtures(prefix: &str) -> Vec<(&'static str, String)> {
    let skip_full = std::env::var("TONAV_SKIP_FULL_SIZE").is_ok_and(|v| v == "1");
    if skip_full {
        eprintln!("TONAV_SKIP_FULL_SIZE=1: the paper-size fixture is left out");
    }
    [
        (FIXTURE, "small"),
        (FIXTURE_FULL, "full"),
        (FIXTURE_PRENORM, "prenorm"),
    ]
    .into_iter()
    .filter(|&(f, _)| !(skip_full && f == FIXTURE_FULL))
    .map(|(f, tag)| (f, format!("{prefix}-{tag}")))
    .collect()
}

pub fn fnv1a(name: &str) -> u32 {
    name.bytes().fold(0x811C_9DC5_u32, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// `fixture_value` of the Python script, element by element.
pub fn fixture_value(name: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let seed = u64::from(fnv1a(name));
    (0..n as u64)
        .map(|i| {
            let mut h = (i.wrapping_mul(2_654_435_761).wrapping_add(seed * 40_503)) & 0xFFFF_FFFF;
            h ^= h >> 15;
            h = (h * 2_246_822_519) & 0xFFFF_FFFF;
            h ^= h >> 13;
            let u = (h >> 8) as f64 / f64::from(1 << 24) - 0.5;
            let v = if name.ends_with("running_var") {
                0.5 + (u + 0.5)
            } else if name.ends_with("running_mean") {
                0.2 * u
            } else if name.ends_with(".weight") && shape.len() == 1 {
                1.0 + 0.2 * u
            } else if shape.len() == 1 {
                0.2 * u
            } else {
                let fan_in = n / shape[0];
                u * (2.0 * (3.0 / fan_in as f64).sqrt())
            };
            v as f32
        })
        .collect()
}

/// Writes a checkpoint directory: the fixture's files plus `model.safetensors` rebuilt
/// from `header` (optionally edited by `edit`).
pub fn checkpoint(
    fixture: &str,
    tag: &str,
    header_file: &str,
    post_file: Option<&str>,
    edit: impl Fn(&mut serde_json::Map<String, Value>),
) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tonav-act-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in std::fs::read_dir(fixture).unwrap() {
        let f = f.unwrap().path();
        let name = f.file_name().unwrap().to_str().unwrap().to_owned();
        if !name.contains("header") && !name.starts_with("velocity_") && name != "reference.json" {
            std::fs::copy(&f, dir.join(&name)).unwrap();
        }
    }
    if let Some(post) = post_file {
        std::fs::copy(
            Path::new(fixture).join(post),
            dir.join(post.trim_start_matches("velocity_")),
        )
        .unwrap();
    }
    let text = std::fs::read_to_string(Path::new(fixture).join(header_file)).unwrap();
    let mut header: serde_json::Map<String, Value> = serde_json::from_str(&text).unwrap();
    edit(&mut header);
    // Lay the tensors out again in name order (edits may change sizes).
    let mut data = Vec::new();
    let names: Vec<String> = header
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect();
    for name in names {
        let entry = header.get_mut(&name).unwrap();
        let shape: Vec<usize> = entry["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        let start = data.len();
        for v in fixture_value(&name, &shape) {
            data.extend_from_slice(&v.to_le_bytes());
        }
        entry["data_offsets"] = serde_json::json!([start, data.len()]);
    }
    let mut bytes = serde_json::to_vec(&header).unwrap();
    while !bytes.len().is_multiple_of(8) {
        bytes.push(b' ');
    }
    let mut file = (bytes.len() as u64).to_le_bytes().to_vec();
    file.extend_from_slice(&bytes);
    file.extend_from_slice(&data);
    std::fs::write(dir.join("model.safetensors"), file).unwrap();
    dir
}

pub fn reference(fixture: &str) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(Path::new(fixture).join("reference.json")).unwrap(),
    )
    .unwrap()
}

/// A 1-D array of numbers.
pub fn vector(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

pub fn flat(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
        })
        .collect()
}

/// A CHW image of `(h, w)` whose pixel at channel `c`, row `y`, column `x` is
/// `byte(c, y, x) mod 256` scaled to [0, 1].
fn pattern(h: usize, w: usize, byte: impl Fn(usize, usize, usize) -> usize) -> Vec<f32> {
    let mut img = vec![0.0_f32; 3 * h * w];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                img[(c * h + y) * w + x] = (byte(c, y, x) % 256) as f32 / 255.0;
            }
        }
    }
    img
}

fn image_hw(r: &Value) -> (usize, usize) {
    (
        r["image_hw"][0].as_u64().unwrap() as usize,
        r["image_hw"][1].as_u64().unwrap() as usize,
    )
}

/// The reference's raw state and its (front) camera image, `image_rule`.
pub fn observation(r: &Value) -> (Vec<f32>, Vec<f32>) {
    let state: Vec<f32> = r["state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    let (h, w) = image_hw(r);
    (state, pattern(h, w, |c, y, x| 7 * y + 3 * x + 50 * c))
}

/// The reference's environment state (`env_state`), empty where it has none.
pub fn env_state(r: &Value) -> Vec<f32> {
    r.get("env_state").map_or_else(Vec::new, vector)
}

/// The reference's raw state and one image per camera (none for a camera-free fixture), in the fixture's camera order:
/// the front image, then the wrist image (`wrist_image_rule`) where there is one.
pub fn observation_images(r: &Value) -> (Vec<f32>, Vec<Vec<f32>>) {
    if r.get("image_hw").is_none() {
        return (vector(&r["state"]), Vec::new());
    }
    let (state, front) = observation(r);
    let mut images = vec![front];
    if r.get("wrist_image_rule").is_some() {
        let (h, w) = image_hw(r);
        images.push(pattern(h, w, |c, y, x| 5 * y + 11 * x + 70 * c + 90));
    }
    (state, images)
}
