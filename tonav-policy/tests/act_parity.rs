//! Parity of the Rust ACT forward with LeRobot 0.6.1 on the committed fixture
//! (`scripts/make_act_fixture.py`): the weights are regenerated here from the same
//! deterministic formula into a real `model.safetensors` laid out by LeRobot's header.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod act_common;

use act_common::{
    FIXTURE, FIXTURE_2CAM, FIXTURE_FULL, FIXTURE_PRENORM, KERNELS, available_kernels, checkpoint,
    flat, observation, observation_images, reference,
};
use tonav_policy::act::{
    ActConfig, ActError, ActPolicy, ChunkPrediction, KernelChoice, LoadOptions, NormMode,
    Observation, VelocitySource, WeightPrecision,
};

/// The checkpoint in `dir` with the matrix kernel forced to `kernel`.
fn load_kernel(dir: &std::path::Path, kernel: KernelChoice) -> ActPolicy {
    let mut options = LoadOptions::default();
    options.kernel = kernel;
    let policy = ActPolicy::load_with(dir, &options).unwrap();
    assert_eq!(policy.kernel(), kernel);
    policy
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Max |d| of the normalised and of the raw position chunk against LeRobot's reference.
fn chunk_errors(out: &ChunkPrediction<'_>, r: &serde_json::Value) -> (f32, f32) {
    (
        max_abs(
            out.positions_normalized,
            &flat(&r["action_chunk_normalized"]),
        ),
        max_abs(out.positions, &flat(&r["action_chunk"])),
    )
}

/// The one-camera fixture as a plain ACT checkpoint.
fn plain(tag: &str) -> std::path::PathBuf {
    checkpoint(FIXTURE, tag, "model.safetensors.header.json", None, |_| {})
}

/// The one-camera fixture with the velocity head and its statistics.
fn with_velocity_head(tag: &str) -> std::path::PathBuf {
    checkpoint(
        FIXTURE,
        tag,
        "model_velocity.safetensors.header.json",
        Some("velocity_policy_postprocessor_step_0_unnormalizer_processor.safetensors"),
        |_| {},
    )
}

/// The chunk for the reference's observation (one camera).
fn predict_reference<'a>(policy: &'a mut ActPolicy, r: &serde_json::Value) -> ChunkPrediction<'a> {
    let (state, img) = observation(r);
    policy
        .predict(&Observation {
            state: &state,
            env_state: &[],
            images: &[&img],
        })
        .unwrap()
}

#[test]
fn plain_lerobot_checkpoint_matches_lerobot_within_1e4() {
    let dir = plain("plain");
    let r = reference(FIXTURE);
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        let out = predict_reference(&mut policy, &r);
        let (err_norm, err) = chunk_errors(&out, &r);
        eprintln!("parity, {kernel:?}: max |d| normalised chunk {err_norm:e}, raw chunk {err:e}");
        assert!(err_norm <= 1e-4, "{kernel:?}: {err_norm}");
        assert!(err <= 1e-4, "{kernel:?}: {err}");
    }
    let mut policy = ActPolicy::load(&dir).unwrap();
    assert_eq!(policy.velocity_source(), VelocitySource::FiniteDifference);
    let out = predict_reference(&mut policy, &r);
    // Finite-difference velocities: central differences over 1/30 s.
    let a = out.action_dim;
    let fd = (out.positions[2 * a] - out.positions[0]) / (2.0 / 30.0);
    assert!((out.velocities[a] - fd).abs() < 1e-3);
    let chunk = out
        .to_chunk::<6, 30>(tonav_core::Timestamp::ZERO, tonav_core::DEFAULT_CHUNK_STEP)
        .unwrap();
    assert_eq!(chunk.len(), 10);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn velocity_head_checkpoint_matches_lerobot_decoder_plus_head() {
    let dir = with_velocity_head("vel");
    let r = reference(FIXTURE);
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        assert_eq!(policy.velocity_source(), VelocitySource::Head);
        let out = predict_reference(&mut policy, &r);
        assert!(chunk_errors(&out, &r).0 <= 1e-4, "{kernel:?}");
        let err = max_abs(out.velocities, &flat(&r["velocity_chunk"]));
        assert!(err <= 1e-4, "{kernel:?}: {err}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn strict_loading_names_the_key() {
    let missing = checkpoint(
        FIXTURE,
        "missing",
        "model.safetensors.header.json",
        None,
        |h| {
            h.remove("model.backbone.layer3.1.bn2.running_var");
        },
    );
    assert!(matches!(
        ActPolicy::load(&missing).unwrap_err(),
        ActError::MissingTensor { key, .. } if key == "model.backbone.layer3.1.bn2.running_var"
    ));
    let unexpected = checkpoint(
        FIXTURE,
        "unexpected",
        "model.safetensors.header.json",
        None,
        |h| {
            let e = h["model.action_head.bias"].clone();
            h.insert("model.gripper_head.bias".into(), e);
        },
    );
    assert!(matches!(
        ActPolicy::load(&unexpected).unwrap_err(),
        ActError::UnexpectedTensor { key, .. } if key == "model.gripper_head.bias"
    ));
    let shape = checkpoint(
        FIXTURE,
        "shape",
        "model.safetensors.header.json",
        None,
        |h| {
            h["model.decoder_pos_embed.weight"]["shape"] = serde_json::json!([11, 32]);
        },
    );
    assert!(matches!(
        ActPolicy::load(&shape).unwrap_err(),
        ActError::TensorShape { key, expected, actual } if key == "model.decoder_pos_embed.weight" && expected == [10, 32] && actual == [11, 32]
    ));
    // A velocity head without its statistics.
    let no_stats = checkpoint(
        FIXTURE,
        "nostats",
        "model_velocity.safetensors.header.json",
        None,
        |_| {},
    );
    assert!(matches!(
        ActPolicy::load(&no_stats).unwrap_err(),
        ActError::MissingTensor { key, .. } if key == "action.velocity.std"
    ));
    // A pickle in place of the safetensors file.
    std::fs::write(missing.join("model.safetensors"), [0x80, 0x02, b'c']).unwrap();
    assert!(matches!(
        ActPolicy::load(&missing).unwrap_err(),
        ActError::Pickled { .. }
    ));
    // Unsupported config values.
    let cfg = std::fs::read_to_string(shape.join("config.json")).unwrap();
    std::fs::write(
        shape.join("config.json"),
        cfg.replace("\"MIN_MAX\"", "\"QUANTILES\""),
    )
    .unwrap();
    assert!(
        matches!(ActPolicy::load(&shape).unwrap_err(), ActError::ConfigValue { key, .. } if key == "normalization_mapping.STATE")
    );
    for d in [missing, unexpected, shape, no_stats] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// The value of `key` in a fixture's `config.json` replaced by `value`, through
/// [`ActConfig::from_json`].
fn parse_with(fixture: &str, key: &str, value: serde_json::Value) -> Result<ActConfig, ActError> {
    let text = std::fs::read_to_string(format!("{fixture}/config.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v[key] = value;
    ActConfig::from_json(&v.to_string())
}

#[test]
fn transformer_settings_other_than_pre_norm_and_relu_or_gelu_are_refused_naming_the_key() {
    for fixture in [FIXTURE, FIXTURE_PRENORM] {
        for (key, value) in [
            ("feedforward_activation", serde_json::json!("relu")),
            ("feedforward_activation", serde_json::json!("gelu")),
            ("pre_norm", serde_json::json!(false)),
            ("pre_norm", serde_json::json!(true)),
        ] {
            parse_with(fixture, key, value).unwrap();
        }
        // `glu` halves the feed-forward width (LeRobot's model cannot run with it);
        // `silu`, `gelu_tanh` and the others are not LeRobot's.
        for (key, value) in [
            ("feedforward_activation", serde_json::json!("glu")),
            ("feedforward_activation", serde_json::json!("silu")),
            ("feedforward_activation", serde_json::json!("gelu_tanh")),
            ("feedforward_activation", serde_json::json!("GELU")),
            ("feedforward_activation", serde_json::json!(null)),
            ("pre_norm", serde_json::json!("true")),
            ("pre_norm", serde_json::json!(1)),
        ] {
            let err = parse_with(fixture, key, value.clone()).unwrap_err();
            assert!(
                matches!(&err, ActError::ConfigValue { key: k, value: v } if k == key && v.contains(&value.to_string())),
                "{key} = {value}: {err:?}"
            );
            eprintln!("{err}");
        }
    }
    // Through the loader too.
    let dir = plain("silu");
    edit_config(&dir, |v| v["feedforward_activation"] = "silu".into());
    assert!(matches!(
        ActPolicy::load(&dir).unwrap_err(),
        ActError::ConfigValue { key, .. } if key == "feedforward_activation"
    ));
    std::fs::remove_dir_all(dir).unwrap();
}

/// A pre-norm checkpoint needs the final encoder LayerNorm, a post-norm one has none:
/// `pre_norm` and the tensors must agree. The CVAE encoder's tensors (its own final
/// LayerNorm included) are known and unused.
#[test]
fn pre_norm_and_the_encoder_norm_tensors_must_agree() {
    let header = "model.safetensors.header.json";
    let text = std::fs::read_to_string(format!("{FIXTURE_PRENORM}/{header}")).unwrap();
    assert!(text.contains("\"model.vae_encoder.norm.weight\""));
    let no_norm = checkpoint(FIXTURE_PRENORM, "prenorm-no-norm", header, None, |h| {
        h.remove("model.encoder.norm.weight");
    });
    assert!(matches!(
        ActPolicy::load(&no_norm).unwrap_err(),
        ActError::MissingTensor { key, .. } if key == "model.encoder.norm.weight"
    ));
    // The post-norm fixture declared pre-norm lacks it too.
    let post = plain("post-as-pre");
    edit_config(&post, |v| v["pre_norm"] = true.into());
    assert!(matches!(
        ActPolicy::load(&post).unwrap_err(),
        ActError::MissingTensor { key, .. } if key == "model.encoder.norm.weight"
    ));
    // The pre-norm fixture declared post-norm has it to spare.
    let pre = checkpoint(FIXTURE_PRENORM, "pre-as-post", header, None, |_| {});
    edit_config(&pre, |v| v["pre_norm"] = false.into());
    assert!(matches!(
        ActPolicy::load(&pre).unwrap_err(),
        ActError::UnexpectedTensor { key, .. } if key.starts_with("model.encoder.norm.")
    ));
    for d in [no_norm, post, pre] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// Rewrites `dir/config.json` through `edit`.
fn edit_config(dir: &std::path::Path, edit: impl Fn(&mut serde_json::Value)) {
    let path = dir.join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn action_typed_outputs_without_a_head_are_accepted_and_named() {
    // What `lerobot-train --policy.type=act` writes for a tonav-recorded dataset.
    let dir = plain("extra");
    edit_config(&dir, |v| {
        v["output_features"]["action.velocity"] =
            serde_json::json!({"type": "ACTION", "shape": [6]});
    });
    let policy = ActPolicy::load(&dir).unwrap();
    assert_eq!(policy.config().extra_outputs, ["action.velocity"]);
    assert_eq!(policy.velocity_source(), VelocitySource::FiniteDifference);
    // Not ACTION-typed, or an `action.velocity` that does not match `action`: refused.
    edit_config(&dir, |v| {
        v["output_features"]["action.velocity"]["type"] = "STATE".into();
    });
    assert!(matches!(
        ActPolicy::load(&dir).unwrap_err(),
        ActError::ConfigValue { key, .. } if key == "output_features.action.velocity"
    ));
    edit_config(&dir, |v| {
        v["output_features"]["action.velocity"] =
            serde_json::json!({"type": "ACTION", "shape": [5]});
    });
    assert!(matches!(
        ActPolicy::load(&dir).unwrap_err(),
        ActError::ConfigValue { key, .. } if key == "output_features.action.velocity.shape"
    ));
    // The robot's `action` is still checked.
    edit_config(&dir, |v| {
        v["output_features"] = serde_json::json!({"action": {"type": "ACTION", "shape": [2, 3]}});
    });
    assert!(matches!(
        ActPolicy::load(&dir).unwrap_err(),
        ActError::ConfigValue { key, .. } if key == "output_features.action.shape"
    ));
    edit_config(&dir, |v| v["type"] = "diffusion".into());
    assert!(matches!(
        ActPolicy::load(&dir).unwrap_err(),
        ActError::ConfigValue { key, .. } if key == "type"
    ));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn an_act_velocity_checkpoint_declares_its_head() {
    let as_plugin = |v: &mut serde_json::Value, head: bool| {
        v["type"] = "act_velocity".into();
        v["use_velocity_head"] = head.into();
        v["output_features"]["action.velocity"] =
            serde_json::json!({"type": "ACTION", "shape": [6]});
    };
    let vel = with_velocity_head("plugin-vel");
    edit_config(&vel, |v| as_plugin(v, true));
    let policy = ActPolicy::load(&vel).unwrap();
    assert_eq!(policy.velocity_source(), VelocitySource::Head);
    assert_eq!(policy.config().velocity_head, Some(true));
    // The head's tensors with `use_velocity_head: false` are unexpected.
    edit_config(&vel, |v| as_plugin(v, false));
    assert!(matches!(
        ActPolicy::load(&vel).unwrap_err(),
        ActError::UnexpectedTensor { key, .. } if key.starts_with("model.velocity_head")
    ));
    // A declared head without its tensors is missing.
    let plain = plain("plugin-plain");
    edit_config(&plain, |v| as_plugin(v, true));
    assert!(matches!(
        ActPolicy::load(&plain).unwrap_err(),
        ActError::MissingTensor { key, .. } if key.starts_with("model.velocity_head")
    ));
    edit_config(&plain, |v| as_plugin(v, false));
    assert_eq!(
        ActPolicy::load(&plain).unwrap().velocity_source(),
        VelocitySource::FiniteDifference
    );
    edit_config(&plain, |v| {
        v.as_object_mut().unwrap().remove("use_velocity_head");
    });
    assert!(matches!(
        ActPolicy::load(&plain).unwrap_err(),
        ActError::ConfigMissing {
            key: "use_velocity_head"
        }
    ));
    for d in [vel, plain] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn crafted_checkpoints_are_refused_before_they_are_read_or_allocated() {
    use tonav_policy::act::{ActConfig, MAX_CAMERAS};
    let text = std::fs::read_to_string(format!("{FIXTURE}/config.json")).unwrap();
    let base: serde_json::Value = serde_json::from_str(&text).unwrap();
    let refused = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = base.clone();
        edit(&mut v);
        match ActConfig::from_json(&v.to_string()) {
            Err(ActError::ConfigValue { key, .. }) => key,
            other => panic!("accepted or another error: {other:?}"),
        }
    };
    // More cameras than supported (they used to be cut silently to 8).
    let key = refused(&|v| {
        let cam = v["input_features"]["observation.images.front"].clone();
        for i in 0..=MAX_CAMERAS {
            v["input_features"][format!("observation.images.cam{i}")] = cam.clone();
        }
    });
    assert_eq!(key, "input_features");
    // Image and network sizes that would drive huge allocations.
    let key = refused(&|v| {
        v["input_features"]["observation.images.front"]["shape"] =
            serde_json::json!([3, 100_000, 96]);
    });
    assert_eq!(key, "input_features.observation.images.front");
    assert_eq!(
        refused(&|v| v["chunk_size"] = 1_000_000_000_000_u64.into()),
        "chunk_size"
    );
    assert_eq!(
        refused(&|v| v["dim_feedforward"] = (1_u64 << 40).into()),
        "dim_feedforward"
    );
    let key = refused(&|v| {
        v["output_features"]["action"]["shape"] = serde_json::json!([1_u64 << 40]);
    });
    assert_eq!(key, "output_features.action.shape");

    // A processor file that points outside the checkpoint directory.
    let dir = plain("crafted");
    let pipeline = dir.join("policy_preprocessor.json");
    let original = std::fs::read_to_string(&pipeline).unwrap();
    let state_file = "policy_preprocessor_step_3_normalizer_processor.safetensors";
    for outside in [
        "../outside.safetensors",
        "/etc/passwd",
        "a/../../b.safetensors",
    ] {
        std::fs::write(&pipeline, original.replace(state_file, outside)).unwrap();
        assert!(
            matches!(
                ActPolicy::load(&dir).unwrap_err(),
                ActError::ConfigValue { key, .. } if key.contains("state_file")
            ),
            "{outside}"
        );
    }
    std::fs::write(&pipeline, original).unwrap();
    // A file over the size limit is refused before it is read.
    let mut options = LoadOptions::default();
    options.max_file_bytes = 1 << 10;
    assert!(matches!(
        ActPolicy::load_with(&dir, &options).unwrap_err(),
        ActError::TooLarge { file, limit: 1024, .. } if file.ends_with("model.safetensors")
    ));
    ActPolicy::load(&dir).unwrap();
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn wrong_observation_sizes_are_errors() {
    let dir = plain("obs");
    let mut policy = ActPolicy::load(&dir).unwrap();
    let img = vec![0.0; 3 * 64 * 96];
    assert!(matches!(
        policy
            .predict(&Observation {
                state: &[0.0; 5],
                env_state: &[],
                images: &[&img]
            })
            .unwrap_err(),
        ActError::Observation {
            expected: 6,
            actual: 5,
            ..
        }
    ));
    assert!(matches!(
        policy
            .predict(&Observation {
                state: &[0.0; 6],
                env_state: &[],
                images: &[&img[..10]]
            })
            .unwrap_err(),
        ActError::Observation { .. }
    ));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn full_size_checkpoint_matches_lerobot_within_1e4() {
    let dir = checkpoint(
        FIXTURE_FULL,
        "full",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let policy = ActPolicy::load(&dir).unwrap();
    let cfg = policy.config().clone();
    assert_eq!(
        (cfg.dim_model, cfg.n_heads, cfg.dim_feedforward),
        (512, 8, 3200)
    );
    assert_eq!(
        (cfg.chunk_size, cfg.state_dim, cfg.action_dim),
        (30, 14, 14)
    );
    drop(policy);
    let r = reference(FIXTURE_FULL);
    let (state, img) = observation(&r);
    // The configurations of the engine: each matrix kernel this CPU has (AVX-512, AVX2,
    // faer's), on the calling thread with its worker and on the calling thread alone.
    // Under emulation, where one paper-size forward takes minutes, TONAV_FULL_SIZE_ONE=1
    // (.ci/aarch64-parity.sh) keeps the first: the architecture's own kernel (NEON on
    // aarch64) with its worker.
    let one = std::env::var("TONAV_FULL_SIZE_ONE").is_ok_and(|v| v == "1");
    let mut kernels = available_kernels();
    let mut thread_counts = vec![2, 1];
    if one {
        kernels.truncate(1);
        thread_counts.truncate(1);
        eprintln!("TONAV_FULL_SIZE_ONE=1: only {kernels:?} with 2 threads");
    }
    for kernel in kernels {
        let mut policy = load_kernel(&dir, kernel);
        for &threads in &thread_counts {
            policy.set_threads(threads).unwrap();
            let out = policy
                .predict(&Observation {
                    state: &state,
                    env_state: &[],
                    images: &[&img],
                })
                .unwrap();
            let (err_norm, err) = chunk_errors(&out, &r);
            eprintln!(
                "full-size parity, {kernel:?}, {threads} thread(s): max |d| normalised \
                 chunk {err_norm:e}, raw chunk {err:e}"
            );
            assert!(err_norm <= 1e-4, "{kernel:?}, {threads}: {err_norm}");
            assert!(err <= 1e-4, "{kernel:?}, {threads}: {err}");
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn two_cameras_match_lerobot_camera_after_camera() {
    let dir = checkpoint(
        FIXTURE_2CAM,
        "2cam",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let policy = ActPolicy::load(&dir).unwrap();
    let keys: Vec<&str> = policy
        .config()
        .cameras
        .iter()
        .map(|c| c.key.as_str())
        .collect();
    assert_eq!(
        keys,
        ["observation.images.front", "observation.images.wrist"]
    );
    drop(policy);
    let r = reference(FIXTURE_2CAM);
    let (state, images) = observation_images(&r);
    let images: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    assert_eq!(images.len(), 2);
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        let out = policy
            .predict(&Observation {
                state: &state,
                env_state: &[],
                images: &images,
            })
            .unwrap();
        let err = chunk_errors(&out, &r).0;
        assert!(err <= 1e-4, "{kernel:?}: {err}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// The two-camera fixture's `config.json` text with the cameras' names swapped, so
/// that `observation.images.wrist` comes first in the file (its entry, like the other,
/// is `[3, 64, 96]`) and the names do not sort in file order.
fn wrist_first(text: &str) -> String {
    let (front, wrist) = ("observation.images.front", "observation.images.wrist");
    assert_eq!(text.matches(front).count(), 1);
    assert!(text.find(front) < text.find(wrist));
    let swapped = text
        .replace(front, "@front@")
        .replace(wrist, front)
        .replace("@front@", wrist);
    assert!(swapped.find(wrist) < swapped.find(front));
    swapped
}

/// LeRobot orders the cameras as `input_features` lists them in `config.json` (Python
/// dicts keep insertion order), not by name: the config keeps the file's order, and the
/// images given in that order match LeRobot (each camera has its own normaliser
/// statistics, so a mix-up would show).
#[test]
fn cameras_follow_the_config_file_order_not_the_names() {
    let text =
        std::fs::read_to_string(std::path::Path::new(FIXTURE_2CAM).join("config.json")).unwrap();
    let text = wrist_first(&text);
    let keys =
        |cfg: &ActConfig| -> Vec<String> { cfg.cameras.iter().map(|c| c.key.clone()).collect() };
    let cfg = ActConfig::from_json(&text).unwrap();
    assert_eq!(
        keys(&cfg),
        ["observation.images.wrist", "observation.images.front"]
    );
    // A key repeated in `input_features` keeps its first place (as in Python).
    let repeated = text.replacen(
        "\"observation.state\"",
        "\"observation.images.front\": {\"type\": \"VISUAL\", \"shape\": [3, 64, 96]}, \
         \"observation.state\"",
        1,
    );
    let cfg = ActConfig::from_json(&repeated).unwrap();
    assert_eq!(
        keys(&cfg),
        ["observation.images.front", "observation.images.wrist"]
    );

    let dir = checkpoint(
        FIXTURE_2CAM,
        "2cam-order",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    std::fs::write(dir.join("config.json"), &text).unwrap();
    let mut policy = ActPolicy::load(&dir).unwrap();
    assert_eq!(
        keys(policy.config()),
        ["observation.images.wrist", "observation.images.front"]
    );
    let r = reference(FIXTURE_2CAM);
    let (state, images) = observation_images(&r);
    // The reference's front and wrist images, in the config's order.
    let (front, wrist) = (images[0].as_slice(), images[1].as_slice());
    let out = policy
        .predict(&Observation {
            state: &state,
            env_state: &[],
            images: &[wrist, front],
        })
        .unwrap();
    let err = chunk_errors(&out, &r).0;
    eprintln!("wrist-first config: max |d| normalised chunk {err:e}");
    assert!(err <= 1e-4, "{err}");
    // In the names' order the statistics would be applied to the wrong images.
    let out = policy
        .predict(&Observation {
            state: &state,
            env_state: &[],
            images: &[front, wrist],
        })
        .unwrap();
    assert!(chunk_errors(&out, &r).0 > 1e-3);
    std::fs::remove_dir_all(dir).unwrap();
}

/// Issue 21: a pre-norm transformer (LayerNorm before attention and feed-forward, the
/// final encoder LayerNorm) with exact GELU feed-forward layers, two decoder layers,
/// two cameras, MIN_MAX state and action, a 100-step chunk; on one thread and two,
/// with each matrix kernel this CPU has.
#[test]
fn prenorm_gelu_checkpoint_matches_lerobot_within_1e4() {
    let header = "model.safetensors.header.json";
    let dir = checkpoint(FIXTURE_PRENORM, "prenorm", header, None, |_| {});
    let r = reference(FIXTURE_PRENORM);
    assert_eq!(r["pre_norm"], true);
    assert_eq!(r["feedforward_activation"], "gelu");
    let policy = ActPolicy::load(&dir).unwrap();
    let cfg = policy.config().clone();
    drop(policy);
    assert_eq!((cfg.chunk_size, cfg.n_decoder_layers), (100, 2));
    assert_eq!(
        (cfg.norm_state, cfg.norm_action),
        (NormMode::MinMax, NormMode::MinMax)
    );
    // LeRobot's camera order, the key order of `input_features`.
    let keys: Vec<&str> = cfg.cameras.iter().map(|c| c.key.as_str()).collect();
    let lerobot: Vec<&str> = r["camera_order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap())
        .collect();
    assert_eq!(keys, lerobot);
    let (state, images) = observation_images(&r);
    let images: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    let obs = Observation {
        state: &state,
        env_state: &[],
        images: &images,
    };
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        for threads in [2, 1] {
            policy.set_threads(threads).unwrap();
            let out = policy.predict(&obs).unwrap();
            assert_eq!(out.steps, 100);
            let (err_norm, err) = chunk_errors(&out, &r);
            eprintln!(
                "pre-norm GELU parity, {kernel:?}, {threads} thread(s): max |d| normalised \
                 chunk {err_norm:e}, raw chunk {err:e}"
            );
            assert!(err_norm <= 1e-4, "{kernel:?}, {threads}: {err_norm}");
            assert!(err <= 1e-4, "{kernel:?}, {threads}: {err}");
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// The paper-size network made pre-norm GELU (with a final encoder LayerNorm added):
/// large enough that the pre-norm LayerNorm and the GELU passes split between the two
/// threads. There is no LeRobot reference for it (the small pre-norm fixture has one);
/// the engine's configurations agree, and the chunk is not the post-norm one.
#[test]
fn full_size_prenorm_gelu_gives_one_chunk_on_every_configuration() {
    let header = "model.safetensors.header.json";
    let dir = checkpoint(FIXTURE_FULL, "full-prenorm", header, None, |h| {
        let norm = h["model.decoder.norm.weight"].clone();
        h.insert("model.encoder.norm.weight".into(), norm.clone());
        h.insert("model.encoder.norm.bias".into(), norm);
    });
    edit_config(&dir, |v| {
        v["pre_norm"] = true.into();
        v["feedforward_activation"] = "gelu".into();
    });
    let r = reference(FIXTURE_FULL);
    let (state, img) = observation(&r);
    let obs = Observation {
        state: &state,
        env_state: &[],
        images: &[&img],
    };
    let mut chunks = Vec::new();
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        for threads in [2, 1] {
            policy.set_threads(threads).unwrap();
            chunks.push(policy.predict(&obs).unwrap().positions_normalized.to_vec());
        }
    }
    for other in &chunks[1..] {
        let err = max_abs(&chunks[0], other);
        assert!(err <= 1e-5, "{err}");
    }
    assert!(chunks[0].iter().all(|v| v.is_finite()));
    let post_norm = max_abs(&chunks[0], &flat(&r["action_chunk_normalized"]));
    assert!(post_norm > 1e-2, "{post_norm}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn identity_action_normalisation_passes_the_network_output_through() {
    let dir = plain("identity");
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let cfg = cfg.replace("\"ACTION\": \"MEAN_STD\"", "\"ACTION\": \"IDENTITY\"");
    assert!(cfg.contains("IDENTITY"));
    std::fs::write(dir.join("config.json"), cfg).unwrap();
    let mut policy = ActPolicy::load(&dir).unwrap();
    let r = reference(FIXTURE);
    let out = predict_reference(&mut policy, &r);
    assert_eq!(out.positions, out.positions_normalized);
    assert!(chunk_errors(&out, &r).0 <= 1e-4);
    std::fs::remove_dir_all(dir).unwrap();
}

/// The policy (with its worker thread) can move to an inference thread.
#[test]
fn policy_is_send() {
    fn send<T: Send>() {}
    send::<ActPolicy>();
}

/// The forward with packed weights (the default kernel, and each packed kernel this CPU
/// has) and with every product on faer's row-major path (`pack_weights = false`, which
/// overrides `kernel`) give the same chunk: on the small fixture the packed kernel runs
/// the transformer and the deep layers, faer the early ones.
#[test]
fn packed_and_row_major_weights_give_the_same_chunk() {
    let dir = plain("packed");
    let r = reference(FIXTURE);
    let (state, img) = observation(&r);
    let obs = Observation {
        state: &state,
        env_state: &[],
        images: &[&img],
    };
    let mut chunks = Vec::new();
    let mut options = LoadOptions::default();
    for kernel in available_kernels() {
        options.kernel = kernel;
        let mut policy = ActPolicy::load_with(&dir, &options).unwrap();
        chunks.push(policy.predict(&obs).unwrap().positions_normalized.to_vec());
    }
    let mut policy = ActPolicy::load(&dir).unwrap();
    assert_eq!(policy.kernel(), available_kernels()[0]);
    chunks.push(policy.predict(&obs).unwrap().positions_normalized.to_vec());
    for kernel in KERNELS {
        options.pack_weights = false;
        options.kernel = kernel;
        let mut policy = ActPolicy::load_with(&dir, &options).unwrap();
        assert_eq!(policy.kernel(), KernelChoice::Faer);
        chunks.push(policy.predict(&obs).unwrap().positions_normalized.to_vec());
    }
    for other in &chunks[1..] {
        let err = max_abs(&chunks[0], other);
        assert!(err <= 1e-5, "{err}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Forcing a kernel whose instructions the CPU lacks is an error at load naming the
/// kernel and the missing feature; `Auto` and `Faer` load anywhere.
#[test]
fn a_forced_kernel_the_cpu_lacks_is_refused_at_load() {
    let dir = plain("kernel");
    for kernel in KERNELS {
        let mut options = LoadOptions::default();
        options.kernel = kernel;
        match ActPolicy::load_with(&dir, &options) {
            Ok(policy) => {
                assert!(kernel.is_available());
                assert_eq!(policy.kernel(), kernel);
            }
            Err(e) => {
                assert!(!kernel.is_available());
                eprintln!("{kernel:?}: {e}");
                let ActError::Kernel {
                    kernel: named,
                    feature,
                } = &e
                else {
                    panic!("{e:?}");
                };
                assert_eq!(*named, kernel);
                let expected: &[&str] = match kernel {
                    KernelChoice::Avx512 => &["avx512f"],
                    KernelChoice::Neon => &["neon"],
                    _ => &["avx2", "fma"],
                };
                assert!(expected.contains(feature), "{feature}");
                assert!(e.to_string().contains(feature));
            }
        }
    }
    assert!(KernelChoice::Auto.is_available() && KernelChoice::Faer.is_available());
    let policy = ActPolicy::load(&dir).unwrap();
    assert_ne!(policy.kernel(), KernelChoice::Auto);
    #[cfg(target_arch = "x86_64")]
    assert_eq!(
        KernelChoice::Avx512.is_available(),
        std::arch::is_x86_feature_detected!("avx512f")
    );
    #[cfg(target_arch = "x86_64")]
    assert!(!KernelChoice::Neon.is_available());
    #[cfg(target_arch = "aarch64")]
    assert_eq!(policy.kernel(), KernelChoice::Neon);
    std::fs::remove_dir_all(dir).unwrap();
}

/// The packed kernels this CPU runs (faer's packs nothing).
fn packed_kernels() -> Vec<KernelChoice> {
    available_kernels()
        .into_iter()
        .filter(|&k| k != KernelChoice::Faer)
        .collect()
}

/// Largest |d| from LeRobot's chunk (normalised and raw) with bf16 weights, over every
/// fixture with a LeRobot reference here. Measured (the same on one thread and two),
/// normalised / raw: AVX2 (x86-64) small fixture 4.4e-3 / 3.5e-3, paper-size
/// 1.17e-2 / 8.2e-3, pre-norm GELU 1.06e-2 / 1.11e-2; NEON (aarch64 under qemu, which
/// also stores the early convolutions as bf16) 6.2e-3 / 3.7e-3, 1.40e-2 / 9.2e-3,
/// 1.11e-2 / 1.22e-2 (the test prints them); f32 weights stay within 1e-4.
const BF16_TOLERANCE: f32 = 2e-2;

/// bf16 weights (`LoadOptions::weights`), with each packed kernel this CPU has, on one
/// thread and two: LeRobot's chunk within [`BF16_TOLERANCE`] on the small, paper-size
/// and pre-norm GELU fixtures, and not the f32 weights' chunk (the weights really are
/// rounded: the two differ by more than the f32 parity's 1e-4 bound allows between
/// kernels).
#[test]
fn bf16_weights_match_lerobot_within_2e2() {
    let header = "model.safetensors.header.json";
    let mut worst = (0.0_f32, 0.0_f32);
    for (fixture, tag) in act_common::forward_fixtures("bf16") {
        let dir = checkpoint(fixture, &tag, header, None, |_| {});
        let r = reference(fixture);
        let (state, images) = observation_images(&r);
        let images: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
        let obs = Observation {
            state: &state,
            env_state: &[],
            images: &images,
        };
        for kernel in packed_kernels() {
            let mut f32_policy = load_kernel(&dir, kernel);
            assert_eq!(f32_policy.weight_precision(), WeightPrecision::F32);
            let f32_chunk = f32_policy
                .predict(&obs)
                .unwrap()
                .positions_normalized
                .to_vec();
            drop(f32_policy);
            let mut options = LoadOptions::default();
            options.kernel = kernel;
            options.weights = WeightPrecision::Bf16;
            let mut policy = ActPolicy::load_with(&dir, &options).unwrap();
            assert_eq!(policy.kernel(), kernel);
            assert_eq!(policy.weight_precision(), WeightPrecision::Bf16);
            for threads in [2, 1] {
                policy.set_threads(threads).unwrap();
                let out = policy.predict(&obs).unwrap();
                let (err_norm, err) = chunk_errors(&out, &r);
                let from_f32 = max_abs(out.positions_normalized, &f32_chunk);
                eprintln!(
                    "bf16 parity, {tag}, {kernel:?}, {threads} thread(s): max |d| \
                     normalised chunk {err_norm:e}, raw chunk {err:e}; from the f32 \
                     weights' chunk {from_f32:e}"
                );
                assert!(
                    err_norm <= BF16_TOLERANCE,
                    "{tag} {kernel:?} {threads}: {err_norm}"
                );
                assert!(err <= BF16_TOLERANCE, "{tag} {kernel:?} {threads}: {err}");
                assert!(from_f32 > 1e-4, "{tag} {kernel:?}: bf16 chunk = f32 chunk");
                worst = (worst.0.max(err_norm), worst.1.max(err));
            }
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
    eprintln!(
        "bf16 parity, worst over fixtures, kernels and threads: normalised {:e}, raw {:e}",
        worst.0, worst.1
    );
}

/// bf16 weights need a packed kernel: with faer's (forced, or `pack_weights = false`)
/// the load is refused with a typed error naming both.
#[test]
fn bf16_weights_with_faer_are_refused_at_load() {
    let dir = plain("bf16-faer");
    let mut options = LoadOptions::default();
    options.weights = WeightPrecision::Bf16;
    for (kernel, pack) in [(KernelChoice::Faer, true), (KernelChoice::Auto, false)] {
        options.kernel = kernel;
        options.pack_weights = pack;
        let e = ActPolicy::load_with(&dir, &options).unwrap_err();
        assert_eq!(
            e,
            ActError::Precision {
                kernel: KernelChoice::Faer,
                precision: WeightPrecision::Bf16,
            }
        );
        eprintln!("{e}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn an_environment_state_input_is_read_with_or_without_a_camera() {
    use tonav_policy::act::{ActConfig, NormMode};
    let text = std::fs::read_to_string(format!("{FIXTURE}/config.json")).unwrap();
    let base: serde_json::Value = serde_json::from_str(&text).unwrap();
    let parse = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = base.clone();
        edit(&mut v);
        ActConfig::from_json(&v.to_string())
    };
    let env = serde_json::json!({"type": "ENV", "shape": [768]});
    let c = parse(&|v| {
        v["input_features"]["observation.environment_state"] = env.clone();
        v["normalization_mapping"]["ENV"] = "MEAN_STD".into();
    })
    .unwrap();
    assert_eq!((c.env_state_dim, c.cameras.len()), (Some(768), 1));
    assert_eq!(c.norm_env, NormMode::MeanStd);
    // Without a camera: the environment state alone (LeRobot's ACT takes either).
    let c = parse(&|v| {
        let inputs = v["input_features"].as_object_mut().unwrap();
        inputs.retain(|k, _| !k.starts_with("observation.images"));
        inputs.insert("observation.environment_state".into(), env.clone());
    })
    .unwrap();
    assert_eq!((c.env_state_dim, c.cameras.len()), (Some(768), 0));
    assert_eq!(c.norm_env, NormMode::Identity);
    // Neither: refused, naming the camera.
    assert!(matches!(
        parse(&|v| {
            let inputs = v["input_features"].as_object_mut().unwrap();
            inputs.retain(|k, _| !k.starts_with("observation.images"));
        }),
        Err(ActError::ConfigMissing {
            key: "input_features.observation.images.*"
        })
    ));
    // An ENV feature under another key, or of another shape, is refused by key.
    for (key, feature) in [
        ("observation.environment", env.clone()),
        (
            "observation.environment_state",
            serde_json::json!({"type": "ENV", "shape": [4, 4]}),
        ),
    ] {
        match parse(&|v| v["input_features"][key] = feature.clone()) {
            Err(ActError::ConfigValue { key: k, .. }) => {
                assert_eq!(k, format!("input_features.{key}"))
            }
            other => panic!("{key}: {other:?}"),
        }
    }
}

#[test]
fn environment_state_checkpoint_matches_lerobot_within_1e4() {
    // LeRobot's ACT without a camera: latent, state and environment-state tokens only.
    let fixture = act_common::FIXTURE_ENV;
    let dir = checkpoint(
        fixture,
        "env",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let r = reference(fixture);
    let state = act_common::vector(&r["state"]);
    let env = act_common::env_state(&r);
    assert_eq!(env.len(), 12);
    for kernel in available_kernels() {
        let mut policy = load_kernel(&dir, kernel);
        let config = policy.config().clone();
        assert_eq!((config.env_state_dim, config.cameras.len()), (Some(12), 0));
        assert_eq!(config.norm_env, NormMode::MeanStd);
        let out = policy
            .predict(&Observation {
                state: &state,
                env_state: &env,
                images: &[],
            })
            .unwrap();
        let (err_norm, err) = chunk_errors(&out, &r);
        eprintln!("environment state, {kernel:?}: max |d| {err_norm:e} / {err:e}");
        assert!(
            err_norm <= 1e-4 && err <= 1e-4,
            "{kernel:?}: {err_norm} {err}"
        );
        // The environment state is read: another one gives another chunk.
        let other: Vec<f32> = env.iter().map(|x| 1.0 - x).collect();
        let moved = policy
            .predict(&Observation {
                state: &state,
                env_state: &other,
                images: &[],
            })
            .unwrap();
        assert!(max_abs(moved.positions, &flat(&r["action_chunk"])) > 1e-3);
        // Of the wrong length: refused, naming it.
        assert!(matches!(
            policy.predict(&Observation {
                state: &state,
                env_state: &env[..11],
                images: &[],
            }),
            Err(ActError::Observation { what, expected: 12, actual: 11 })
                if what == "observation.environment_state"
        ));
    }
    std::fs::remove_dir_all(dir).unwrap();
}
