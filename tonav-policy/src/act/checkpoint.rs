//! Strict reading of a LeRobot ACT `pretrained_model/` directory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use serde::de::{Deserialize, Deserializer, IgnoredAny, MapAccess, Visitor};
use serde_json::Value;

use super::ActError;
use crate::features::{ACTION, ACTION_VELOCITY, ENVIRONMENT_STATE, STATE};

/// The policy type the tonav LeRobot plugin (`python/lerobot_policy_act_velocity`)
/// registers: LeRobot's ACT plus a velocity head.
pub const ACT_VELOCITY_TYPE: &str = "act_velocity";

/// Most cameras a checkpoint may have.
pub const MAX_CAMERAS: usize = 8;

/// Largest camera image side a checkpoint may declare, pixels.
pub const MAX_IMAGE_SIDE_PX: usize = 4096;

/// Largest value of a size in `config.json` (`state_dim`, `chunk_size`, `dim_model`,
/// `dim_feedforward`, layer counts, `latent_dim`, ...): far above any trained ACT, low
/// enough that the buffers sized from them cannot overflow or exhaust memory.
pub const MAX_CONFIG_SIZE: usize = 1 << 16;

/// How a feature is normalised (LeRobot `NormalizationMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormMode {
    /// `(x - mean) / (std + 1e-8)`, inverse `x * std + mean`.
    MeanStd,
    /// `2 (x - min) / (max - min) - 1` (denominator 0 → 1e-8), inverse `(x + 1) / 2 (max - min) + min`.
    MinMax,
    /// Unchanged.
    Identity,
}

/// The activation of the transformer's feed-forward layers (`feedforward_activation`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Activation {
    /// `relu`.
    Relu,
    /// `gelu`: PyTorch's exact (erf) form, `F.gelu`.
    Gelu,
}

/// How the transformer layers are built: the settings of `config.json` that change the
/// forward but not the tensors' shapes. (Kept out of [`ActConfig`], whose fields are
/// public: code outside this crate builds it field by field.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Transformer {
    /// `pre_norm`: LayerNorm before attention and feed-forward (residual around the
    /// normalised sub-layer) and a final encoder LayerNorm `model.encoder.norm`, instead
    /// of LayerNorm after each residual sum (`false`, LeRobot's default).
    pub(crate) pre_norm: bool,
    /// `feedforward_activation`.
    pub(crate) activation: Activation,
}

impl Transformer {
    fn from_config(v: &Value) -> Result<Self, ActError> {
        let pre_norm = field(v, "pre_norm")?
            .as_bool()
            .ok_or_else(|| ActError::ConfigValue {
                key: "pre_norm".into(),
                value: format!("{} (expected true or false)", v["pre_norm"]),
            })?;
        // LeRobot also accepts `glu`, which halves the feed-forward width: its
        // `linear2` then does not fit and the model cannot run.
        let activation = match field(v, "feedforward_activation")?.as_str() {
            Some("relu") => Activation::Relu,
            Some("gelu") => Activation::Gelu,
            _ => {
                return Err(ActError::ConfigValue {
                    key: "feedforward_activation".into(),
                    value: format!(
                        "{} (expected \"relu\" or \"gelu\")",
                        v["feedforward_activation"]
                    ),
                });
            }
        };
        Ok(Self {
            pre_norm,
            activation,
        })
    }
}

/// One camera input: its feature key and its `[3, height, width]` shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraFeature {
    /// Feature key, e.g. `observation.images.front`.
    pub key: String,
    /// Image height, pixels.
    pub height: usize,
    /// Image width, pixels.
    pub width: usize,
}

/// The parts of LeRobot's `ACTConfig` that the forward pass depends on, validated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActConfig {
    /// `observation.state` dimension.
    pub state_dim: usize,
    /// `action` dimension.
    pub action_dim: usize,
    /// `observation.environment_state` dimension, where the checkpoint has that input
    /// (ACT's environment-state token, between the state's and the images' tokens).
    pub env_state_dim: Option<usize>,
    /// Cameras in LeRobot's order: the key order of `input_features` in `config.json`
    /// (the order [`Observation::images`](super::Observation::images) follows). Empty
    /// only where the checkpoint has an environment state (LeRobot's ACT needs one or
    /// the other).
    pub cameras: Vec<CameraFeature>,
    /// Predicted steps per chunk.
    pub chunk_size: usize,
    /// Transformer width.
    pub dim_model: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// Feed-forward width.
    pub dim_feedforward: usize,
    /// Encoder layers.
    pub n_encoder_layers: usize,
    /// Decoder layers.
    pub n_decoder_layers: usize,
    /// CVAE latent size.
    pub latent_dim: usize,
    /// ACTION-typed output features other than `action`, in the checkpoint's order.
    /// LeRobot lists every dataset key that starts with `action` among a policy's
    /// outputs, so a plain ACT trained on a dataset with `action.velocity` names it
    /// although it has no head for it; such entries are accepted and named here (the
    /// load report), and only the velocity head, if any, reads `action.velocity`.
    pub extra_outputs: Vec<String>,
    /// Whether the checkpoint declares a velocity head: `Some(flag)` from the
    /// `use_velocity_head` field of an `act_velocity` checkpoint (the tonav LeRobot
    /// plugin), `None` for a plain `act` checkpoint, whose velocity head, if any, is
    /// recognised by its tensors.
    pub velocity_head: Option<bool>,
    /// Normalisation of VISUAL, STATE, ENV and ACTION features.
    pub norm_visual: NormMode,
    /// See `norm_visual` (LeRobot's ACT leaves ENV out of its default mapping: then
    /// [`NormMode::Identity`]).
    pub norm_env: NormMode,
    /// See `norm_visual`.
    pub norm_state: NormMode,
    /// See `norm_visual`.
    pub norm_action: NormMode,
}

/// The keys of the top-level object's `input_features` in the order of the JSON text,
/// each once where it first appears (as Python's `json.load` orders a dict; serde_json's
/// [`Value`] sorts its keys). Empty where there is no `input_features` object.
struct InputOrder(Vec<String>);

impl<'de> Deserialize<'de> for InputOrder {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The top-level object: the last `input_features`' keys (the one [`Value`]
        /// keeps), the other values skipped.
        struct Top;
        impl<'de> Visitor<'de> for Top {
            type Value = InputOrder;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<InputOrder, A::Error> {
                let mut order = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    if key == "input_features" {
                        order = map.next_value::<Keys>()?.0;
                    } else {
                        map.next_value::<IgnoredAny>()?;
                    }
                }
                Ok(InputOrder(order))
            }
        }
        d.deserialize_map(Top)
    }
}

/// An object's keys in order, first appearances only (any other value: none).
struct Keys(Vec<String>);

impl<'de> Deserialize<'de> for Keys {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct KeysVisitor;
        impl<'de> Visitor<'de> for KeysVisitor {
            type Value = Keys;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("any JSON value")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Keys, A::Error> {
                let mut keys: Vec<String> = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    map.next_value::<IgnoredAny>()?;
                    if !keys.contains(&key) {
                        keys.push(key);
                    }
                }
                Ok(Keys(keys))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Keys, A::Error> {
                while seq.next_element::<IgnoredAny>()?.is_some() {}
                Ok(Keys(Vec::new()))
            }
            fn visit_bool<E>(self, _: bool) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
            fn visit_i64<E>(self, _: i64) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
            fn visit_u64<E>(self, _: u64) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
            fn visit_f64<E>(self, _: f64) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
            fn visit_str<E>(self, _: &str) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
            fn visit_unit<E>(self) -> Result<Keys, E> {
                Ok(Keys(Vec::new()))
            }
        }
        d.deserialize_any(KeysVisitor)
    }
}

fn field<'a>(v: &'a Value, key: &'static str) -> Result<&'a Value, ActError> {
    v.get(key).ok_or(ActError::ConfigMissing { key })
}

fn usize_field(v: &Value, key: &'static str) -> Result<usize, ActError> {
    field(v, key)?
        .as_u64()
        .and_then(|x| usize::try_from(x).ok())
        .filter(|x| (1..=MAX_CONFIG_SIZE).contains(x))
        .ok_or_else(|| ActError::ConfigValue {
            key: key.to_owned(),
            value: format!("{} (expected 1 to {MAX_CONFIG_SIZE})", v[key]),
        })
}

fn require(v: &Value, key: &'static str, expected: &Value) -> Result<(), ActError> {
    let got = field(v, key)?;
    if got == expected {
        Ok(())
    } else {
        Err(ActError::ConfigValue {
            key: key.to_owned(),
            value: got.to_string(),
        })
    }
}

fn norm_mode(key: String, v: Option<&Value>) -> Result<NormMode, ActError> {
    match v.and_then(Value::as_str) {
        Some("MEAN_STD") => Ok(NormMode::MeanStd),
        Some("MIN_MAX") => Ok(NormMode::MinMax),
        Some("IDENTITY") | None => Ok(NormMode::Identity),
        Some(other) => Err(ActError::ConfigValue {
            key,
            value: other.to_owned(),
        }),
    }
}

fn shape_of(feature: &Value, key: &str) -> Result<Vec<usize>, ActError> {
    feature
        .get("shape")
        .and_then(Value::as_array)
        .and_then(|a| {
            a.iter()
                .map(|x| x.as_u64().and_then(|x| usize::try_from(x).ok()))
                .collect::<Option<Vec<_>>>()
        })
        .ok_or_else(|| ActError::ConfigValue {
            key: format!("{key}.shape"),
            value: feature.to_string(),
        })
}

impl ActConfig {
    /// Parses and validates a LeRobot `config.json`. Post-norm and pre-norm
    /// transformers (`pre_norm`) with ReLU or GELU feed-forward layers
    /// (`feedforward_activation`) are supported.
    ///
    /// # Errors
    /// [`ActError::ConfigMissing`] / [`ActError::ConfigValue`] naming the key of a missing
    /// or unsupported value (type other than `act` / `act_velocity`, a non-boolean
    /// `pre_norm`, an activation other than `relu` and `gelu`, a backbone other than
    /// resnet18, dilation, cameras of different sizes, neither a
    /// camera nor an environment state, an output feature that is not ACTION-typed, …).
    pub fn from_json(text: &str) -> Result<Self, ActError> {
        Self::parse(text).map(|(config, _)| config)
    }

    /// As [`ActConfig::from_json`], with the transformer's settings.
    pub(crate) fn parse(text: &str) -> Result<(Self, Transformer), ActError> {
        let v: Value = serde_json::from_str(text).map_err(|e| ActError::Json {
            file: "config.json".into(),
            message: e.to_string(),
        })?;
        let velocity_head = match field(&v, "type")?.as_str() {
            Some("act") => None,
            Some(ACT_VELOCITY_TYPE) => {
                Some(field(&v, "use_velocity_head")?.as_bool().ok_or_else(|| {
                    ActError::ConfigValue {
                        key: "use_velocity_head".into(),
                        value: v["use_velocity_head"].to_string(),
                    }
                })?)
            }
            _ => {
                return Err(ActError::ConfigValue {
                    key: "type".into(),
                    value: format!(
                        "{} (expected \"act\" or \"{ACT_VELOCITY_TYPE}\")",
                        v["type"]
                    ),
                });
            }
        };
        require(&v, "n_obs_steps", &Value::from(1))?;
        require(&v, "vision_backbone", &Value::from("resnet18"))?;
        require(
            &v,
            "replace_final_stride_with_dilation",
            &Value::from(false),
        )?;
        let transformer = Transformer::from_config(&v)?;
        let inputs =
            field(&v, "input_features")?
                .as_object()
                .ok_or_else(|| ActError::ConfigValue {
                    key: "input_features".into(),
                    value: v["input_features"].to_string(),
                })?;
        // The Value parsed, so the text does; its object's keys are `inputs`' keys.
        let order = serde_json::from_str::<InputOrder>(text).map_err(|e| ActError::Json {
            file: "config.json".into(),
            message: e.to_string(),
        })?;
        let mut state_dim = None;
        let mut env_state_dim = None;
        let mut cameras = Vec::new();
        for (key, feature) in order.0.iter().filter_map(|k| inputs.get_key_value(k)) {
            let kind = feature.get("type").and_then(Value::as_str).unwrap_or("");
            let shape = shape_of(feature, key)?;
            match (kind, shape.as_slice()) {
                ("STATE", [n]) if key == STATE && (1..=MAX_CONFIG_SIZE).contains(n) => {
                    state_dim = Some(*n);
                }
                ("ENV", [n]) if key == ENVIRONMENT_STATE && (1..=MAX_CONFIG_SIZE).contains(n) => {
                    env_state_dim = Some(*n);
                }
                ("VISUAL", [3, h, w])
                    if (1..=MAX_IMAGE_SIDE_PX).contains(h)
                        && (1..=MAX_IMAGE_SIDE_PX).contains(w) =>
                {
                    cameras.push(CameraFeature {
                        key: key.clone(),
                        height: *h,
                        width: *w,
                    });
                }
                _ => {
                    return Err(ActError::ConfigValue {
                        key: format!("input_features.{key}"),
                        value: feature.to_string(),
                    });
                }
            }
        }
        let state_dim = state_dim.ok_or(ActError::ConfigMissing {
            key: "input_features.observation.state",
        })?;
        if cameras.len() > MAX_CAMERAS {
            return Err(ActError::ConfigValue {
                key: "input_features".into(),
                value: format!("{} cameras (at most {MAX_CAMERAS})", cameras.len()),
            });
        }
        if cameras.is_empty() && env_state_dim.is_none() {
            return Err(ActError::ConfigMissing {
                key: "input_features.observation.images.*",
            });
        }
        if let Some(first) = cameras.first()
            && let Some(c) = cameras
                .iter()
                .find(|c| (c.height, c.width) != (first.height, first.width))
        {
            return Err(ActError::ConfigValue {
                key: format!("input_features.{}.shape", c.key),
                value: format!(
                    "[3, {}, {}] differs from the first camera",
                    c.height, c.width
                ),
            });
        }
        let outputs = field(&v, "output_features")?;
        let action = outputs.get(ACTION).ok_or(ActError::ConfigMissing {
            key: "output_features.action",
        })?;
        let action_shape = shape_of(action, "output_features.action")?;
        let (Some(&action_dim @ 1..=MAX_CONFIG_SIZE), 1) =
            (action_shape.first(), action_shape.len())
        else {
            return Err(ActError::ConfigValue {
                key: "output_features.action.shape".into(),
                value: format!("{action_shape:?}"),
            });
        };
        let mut extra_outputs = Vec::new();
        for (key, feature) in outputs.as_object().into_iter().flatten() {
            if key == ACTION {
                continue;
            }
            if feature.get("type").and_then(Value::as_str) != Some("ACTION") {
                return Err(ActError::ConfigValue {
                    key: format!("output_features.{key}"),
                    value: format!("{feature} (only ACTION-typed outputs are accepted)"),
                });
            }
            if key == ACTION_VELOCITY && shape_of(feature, key)? != [action_dim] {
                return Err(ActError::ConfigValue {
                    key: format!("output_features.{key}.shape"),
                    value: format!(
                        "{} (expected [{action_dim}], the shape of `action`)",
                        feature["shape"]
                    ),
                });
            }
            extra_outputs.push(key.clone());
        }
        let norm = field(&v, "normalization_mapping")?;
        let config = Self {
            state_dim,
            action_dim,
            env_state_dim,
            cameras,
            extra_outputs,
            velocity_head,
            chunk_size: usize_field(&v, "chunk_size")?,
            dim_model: usize_field(&v, "dim_model")?,
            n_heads: usize_field(&v, "n_heads")?,
            dim_feedforward: usize_field(&v, "dim_feedforward")?,
            n_encoder_layers: usize_field(&v, "n_encoder_layers")?,
            n_decoder_layers: usize_field(&v, "n_decoder_layers")?,
            latent_dim: usize_field(&v, "latent_dim")?,
            norm_visual: norm_mode("normalization_mapping.VISUAL".into(), norm.get("VISUAL"))?,
            norm_state: norm_mode("normalization_mapping.STATE".into(), norm.get("STATE"))?,
            norm_env: norm_mode("normalization_mapping.ENV".into(), norm.get("ENV"))?,
            norm_action: norm_mode("normalization_mapping.ACTION".into(), norm.get("ACTION"))?,
        };
        if !config.dim_model.is_multiple_of(config.n_heads) || !config.dim_model.is_multiple_of(2) {
            return Err(ActError::ConfigValue {
                key: "n_heads".into(),
                value: format!(
                    "{} does not divide dim_model {}",
                    config.n_heads, config.dim_model
                ),
            });
        }
        Ok((config, transformer))
    }
}

/// Tensors of one safetensors file, as f32, by name.
pub(crate) struct TensorFile {
    pub(crate) file: PathBuf,
    pub(crate) tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

impl TensorFile {
    /// Reads a safetensors file of at most `max_bytes` (f32 tensors only); a pickle is
    /// refused.
    pub(crate) fn read(path: &Path, max_bytes: u64) -> Result<Self, ActError> {
        let io = |e: std::io::Error| ActError::Io {
            file: path.to_owned(),
            message: e.to_string(),
        };
        let size = std::fs::metadata(path).map_err(io)?.len();
        if size > max_bytes {
            return Err(ActError::TooLarge {
                file: path.to_owned(),
                bytes: size,
                limit: max_bytes,
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let st = match SafeTensors::deserialize(&bytes) {
            Ok(st) => st,
            Err(e) => {
                // Pickle protocols 2-5 start with 0x80 and the protocol byte; `torch.save`
                // zip archives with a local-file header.
                let pickle = bytes.first() == Some(&0x80) && matches!(bytes.get(1), Some(2..=5));
                if pickle || bytes.starts_with(b"PK\x03\x04") {
                    return Err(ActError::Pickled {
                        file: path.to_owned(),
                    });
                }
                return Err(ActError::Safetensors {
                    file: path.to_owned(),
                    message: e.to_string(),
                });
            }
        };
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(ActError::Dtype {
                    key: name,
                    dtype: format!("{:?}", view.dtype()),
                });
            }
            let data = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        Ok(Self {
            file: path.to_owned(),
            tensors,
        })
    }

    /// Removes and returns tensor `key`, checking its shape.
    pub(crate) fn take(&mut self, key: &str, shape: &[usize]) -> Result<Vec<f32>, ActError> {
        let (got, data) = self
            .tensors
            .remove(key)
            .ok_or_else(|| ActError::MissingTensor {
                file: self.file.clone(),
                key: key.to_owned(),
            })?;
        if got != shape {
            return Err(ActError::TensorShape {
                key: key.to_owned(),
                expected: shape.to_vec(),
                actual: got,
            });
        }
        Ok(data)
    }
}

/// Finds the state file of the `registry` step (`normalizer_processor` /
/// `unnormalizer_processor`) in a processor pipeline JSON.
pub(crate) fn processor_state_file(
    dir: &Path,
    pipeline: &str,
    registry: &str,
) -> Result<PathBuf, ActError> {
    let path = dir.join(format!("{pipeline}.json"));
    let text = std::fs::read_to_string(&path).map_err(|e| ActError::Io {
        file: path.clone(),
        message: e.to_string(),
    })?;
    let v: Value = serde_json::from_str(&text).map_err(|e| ActError::Json {
        file: path.clone(),
        message: e.to_string(),
    })?;
    v.get("steps")
        .and_then(Value::as_array)
        .and_then(|steps| {
            steps
                .iter()
                .find(|s| s.get("registry_name").and_then(Value::as_str) == Some(registry))
        })
        .and_then(|s| s.get("state_file").and_then(Value::as_str))
        .ok_or(ActError::ConfigMissing {
            key: "steps[normalizer].state_file",
        })
        .and_then(|f| inside(dir, f, pipeline))
}

/// `dir/name`, if `name` is a plain relative path that stays inside `dir` (no root, no
/// `..`): a processor file must not make the loader read outside the checkpoint.
fn inside(dir: &Path, name: &str, pipeline: &str) -> Result<PathBuf, ActError> {
    use std::path::Component;
    let relative = Path::new(name);
    let plain = !name.is_empty()
        && relative
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    if plain {
        Ok(dir.join(relative))
    } else {
        Err(ActError::ConfigValue {
            key: format!("{pipeline}.json steps[].state_file"),
            value: format!("{name:?} (must be a file inside the checkpoint directory)"),
        })
    }
}
