//! ACT-style action-velocity chunk policy inference from LeRobot checkpoints (feature `act`).
//!
//! [`ActPolicy::load`] reads what `lerobot-train` writes to `pretrained_model/`:
//! `config.json`, `model.safetensors` and the normaliser statistics named by
//! `policy_preprocessor.json` / `policy_postprocessor.json`. Loading is strict: a missing,
//! unexpected or mis-shaped tensor, a non-f32 tensor, an unsupported config value or a
//! pickled checkpoint is an [`ActError`] naming the key. The CVAE's `vae_encoder*`
//! tensors (its final LayerNorm `vae_encoder.norm` too, in a pre-norm checkpoint) are
//! training-only and skipped. The velocity extension adds
//! `model.velocity_head.{weight,bias}` (a linear layer on the decoder output, beside
//! `model.action_head`) and `action.velocity` statistics in the unnormaliser's file,
//! normalised with the ACTION mode. Checkpoints of type `act_velocity` (the LeRobot
//! plugin in `python/lerobot_policy_act_velocity`) declare the head in
//! `use_velocity_head`; a plain `act` checkpoint has one where its tensors are, and
//! without one its velocities are finite differences of the position chunk
//! ([`VelocitySource::FiniteDifference`]). ACTION-typed outputs other than `action`
//! (LeRobot lists `action.velocity` for any dataset that records it) are accepted and
//! listed in [`ActConfig::extra_outputs`].
//!
//! The forward pass follows LeRobot's `modeling_act.py` in eval mode: latent token from
//! a zero latent, ResNet-18 layer4 features with the 2D sine embedding, encoder layers
//! with positions added to queries and keys only, one decoder pass over zero queries
//! plus learned query positions, the decoder's final LayerNorm, then the heads. The
//! transformer is post-norm (LayerNorm after each residual sum, LeRobot's default) or
//! pre-norm (`pre_norm`: LayerNorm before each attention and feed-forward block, the
//! residual around it, and a final encoder LayerNorm), with ReLU or exact (erf) GELU
//! feed-forward layers (`feedforward_activation`). It is pure Rust: the convolutions are NHWC GEMMs with frozen batch norm folded
//! into the weights at load (Winograd F(4x4, 3x3) for the 3x3 stride-1 ones of layers
//! 1–2, F(2x2, 3x3) for those of layers 3–4, im2col for the others). On x86-64 CPUs with
//! AVX-512F, or else AVX2 and FMA, the weights of every product they outweigh (the
//! transformer, layers 3–4, the Winograd planes) are packed at load for a tile kernel
//! for those instructions ([`KernelChoice`]) that streams them once with the bias,
//! residual and ReLU fused in; the other products are faer's, single-threaded. On
//! aarch64 the NEON tile kernel runs every layer's product on packed weights, and the
//! attention's products run on NEON loops of the engine's own; elsewhere every product
//! is faer's. The packed weights are f32, or bf16 on request
//! ([`LoadOptions::weights`], [`WeightPrecision`]), accumulated in f32. The forward splits the large products (above 2^20
//! multiply-adds), the attention heads and the elementwise passes between the calling
//! thread and one worker thread the policy starts at load ([`ActPolicy::set_threads`]).
//! After load a forward allocates nothing, on one thread or two, with every packed
//! kernel, f32 or bf16, and with faer's products on x86-64 (on aarch64 faer's matrix
//! multiply allocates: [`KernelChoice::Faer`] there is a reference path).

mod checkpoint;
mod image;
mod lanes;
mod net;
mod packed;
mod team;
#[cfg(test)]
mod test_values;
mod winograd;

use std::path::{Path, PathBuf};

use crate::features::{ACTION, ACTION_VELOCITY, ENVIRONMENT_STATE, STATE};
pub use checkpoint::{
    ACT_VELOCITY_TYPE, ActConfig, CameraFeature, MAX_CAMERAS, MAX_CONFIG_SIZE, MAX_IMAGE_SIDE_PX,
    NormMode,
};
use checkpoint::{TensorFile, processor_state_file};
pub use image::ImageResize;
use packed::{Kernel, Pack};
use team::SecondHalf;
use tonav_core::{ActionVelocity, ActionVelocityChunk, JointVector, TimeDelta, Timestamp};

/// What went wrong loading a checkpoint or running the policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ActError {
    /// A file could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        message: String,
    },
    /// A JSON file did not parse.
    #[error("{file}: invalid JSON: {message}")]
    Json {
        /// The file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A config key is absent.
    #[error("config key `{key}` is missing")]
    ConfigMissing {
        /// The key.
        key: &'static str,
    },
    /// A config key holds a value this engine does not support.
    #[error("config key `{key}` has unsupported value {value}")]
    ConfigValue {
        /// The key.
        key: String,
        /// The value found.
        value: String,
    },
    /// The weights are a pickle (`torch.save`), not safetensors.
    #[error("{file} is a pickled checkpoint; only safetensors is loaded")]
    Pickled {
        /// The file.
        file: PathBuf,
    },
    /// The safetensors container is malformed.
    #[error("{file}: {message}")]
    Safetensors {
        /// The file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A tensor the model needs is absent.
    #[error("{file}: tensor `{key}` is missing")]
    MissingTensor {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        key: String,
    },
    /// A tensor the model does not have is present.
    #[error("{file}: unexpected tensor `{key}`")]
    UnexpectedTensor {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        key: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor `{key}` has shape {actual:?}, expected {expected:?}")]
    TensorShape {
        /// The tensor name.
        key: String,
        /// The shape the config implies.
        expected: Vec<usize>,
        /// The shape in the file.
        actual: Vec<usize>,
    },
    /// A tensor is not f32.
    #[error("tensor `{key}` has dtype {dtype}, only F32 is supported")]
    Dtype {
        /// The tensor name.
        key: String,
        /// The dtype found.
        dtype: String,
    },
    /// An observation of the wrong size.
    #[error("observation `{what}` has {actual} values, expected {expected}")]
    Observation {
        /// Which input.
        what: String,
        /// Values the config implies.
        expected: usize,
        /// Values given.
        actual: usize,
    },
    /// A checkpoint file is larger than [`LoadOptions::max_file_bytes`].
    #[error(
        "{file} has {bytes} bytes, more than the limit of {limit} (LoadOptions::max_file_bytes)"
    )]
    TooLarge {
        /// The file.
        file: PathBuf,
        /// Its size.
        bytes: u64,
        /// The limit.
        limit: u64,
    },
    /// The worker thread could not be started.
    #[error("cannot start the inference worker thread: {message}")]
    Thread {
        /// The OS error.
        message: String,
    },
    /// [`LoadOptions::kernel`] forces a kernel whose instructions this CPU lacks.
    #[error("matrix kernel {kernel:?} needs the CPU feature `{feature}`, which this CPU lacks")]
    Kernel {
        /// The kernel asked for.
        kernel: KernelChoice,
        /// The first CPU feature it needs that is missing (`avx512f`, `avx2`, `fma`,
        /// `neon`).
        feature: &'static str,
    },
    /// [`LoadOptions::weights`] asks for a precision the kernel the load resolved to
    /// does not multiply by: bf16 weights need a packed kernel (AVX-512, AVX2, NEON),
    /// and [`KernelChoice::Faer`] (forced, with `pack_weights = false`, or `Auto` on a
    /// CPU with none of them) multiplies f32 row-major weights only.
    #[error(
        "{precision:?} weights need a packed matrix kernel (AVX-512, AVX2 or NEON); the \
         load resolved to {kernel:?}, which multiplies f32 weights only"
    )]
    Precision {
        /// The kernel the load resolved to.
        kernel: KernelChoice,
        /// The precision asked for.
        precision: WeightPrecision,
    },
    /// The prediction does not fit the requested chunk type.
    #[error("chunk conversion: {message}")]
    Chunk {
        /// What does not fit.
        message: String,
    },
}

/// Where the velocities of a prediction come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VelocitySource {
    /// The checkpoint's `velocity_head`.
    Head,
    /// Central finite differences of the position chunk over the chunk step (a plain
    /// LeRobot ACT checkpoint has no velocity head).
    FiniteDifference,
}

impl From<VelocitySource> for crate::executor::ChunkVelocities {
    /// Head velocities are predicted; finite-difference ones are derived from the
    /// positions, which the executor recomputes itself.
    fn from(source: VelocitySource) -> Self {
        match source {
            VelocitySource::Head => Self::Predicted,
            VelocitySource::FiniteDifference => Self::FromPositions,
        }
    }
}

/// Per-feature affine normalisation `x_n = (x - offset) * scale` (and its inverse).
#[derive(Clone, Debug)]
struct Affine {
    offset: Vec<f32>,
    scale: Vec<f32>,
}

impl Affine {
    fn new(
        mode: NormMode,
        stats: &mut TensorFile,
        key: &str,
        shape: &[usize],
    ) -> Result<Self, ActError> {
        let n: usize = shape.iter().product();
        match mode {
            NormMode::Identity => Ok(Self {
                offset: vec![0.0; n],
                scale: vec![1.0; n],
            }),
            NormMode::MeanStd => {
                let mean = stats.take(&format!("{key}.mean"), shape)?;
                let std = stats.take(&format!("{key}.std"), shape)?;
                Ok(Self {
                    offset: mean,
                    scale: std.iter().map(|s| (s + 1e-8).recip()).collect(),
                })
            }
            NormMode::MinMax => {
                // 2 (x - min) / (max - min) - 1 = (x - (min + max) / 2) * 2 / (max - min).
                let min = stats.take(&format!("{key}.min"), shape)?;
                let max = stats.take(&format!("{key}.max"), shape)?;
                let (offset, scale) = min
                    .iter()
                    .zip(&max)
                    .map(|(lo, hi)| {
                        let range = if hi - lo == 0.0 { 1e-8 } else { hi - lo };
                        (lo + range / 2.0, 2.0 / range)
                    })
                    .unzip();
                Ok(Self { offset, scale })
            }
        }
    }

    /// Inverse normalisation parameters for outputs: `x = x_n * gain + bias`.
    fn inverse(
        mode: NormMode,
        stats: &mut TensorFile,
        key: &str,
        n: usize,
    ) -> Result<(Vec<f32>, Vec<f32>), ActError> {
        match mode {
            NormMode::Identity => Ok((vec![1.0; n], vec![0.0; n])),
            NormMode::MeanStd => Ok((
                stats.take(&format!("{key}.std"), &[n])?,
                stats.take(&format!("{key}.mean"), &[n])?,
            )),
            NormMode::MinMax => {
                let min = stats.take(&format!("{key}.min"), &[n])?;
                let max = stats.take(&format!("{key}.max"), &[n])?;
                Ok(min
                    .iter()
                    .zip(&max)
                    .map(|(lo, hi)| ((hi - lo) / 2.0, (hi - lo) / 2.0 + lo))
                    .unzip())
            }
        }
    }
}

/// An observation for one forward pass.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// `observation.state`, raw units (rad, m), `[state_dim]`.
    pub state: &'a [f32],
    /// `observation.environment_state`, raw units, `[env_state_dim]`
    /// ([`ActConfig::env_state_dim`]); empty for a checkpoint without one.
    pub env_state: &'a [f32],
    /// One image per camera in [`ActConfig::cameras`] order, CHW, values in [0, 1]
    /// (8-bit pixels / 255), `[3 * height * width]`.
    pub images: &'a [&'a [f32]],
}

/// One predicted chunk, borrowed from the policy's buffers.
#[derive(Clone, Copy, Debug)]
pub struct ChunkPrediction<'a> {
    /// Steps in the chunk.
    pub steps: usize,
    /// Values per step.
    pub action_dim: usize,
    /// Positions, raw units, `[step][action]`.
    pub positions: &'a [f32],
    /// Velocities, raw units per second, `[step][action]`.
    pub velocities: &'a [f32],
    /// The positions in the normalised space the network predicts (LeRobot's
    /// `predict_action_chunk`).
    pub positions_normalized: &'a [f32],
    /// Where `velocities` came from.
    pub velocity_source: VelocitySource,
}

impl ChunkPrediction<'_> {
    /// The first `N` action dimensions of the first `min(H, steps)` steps as a chunk
    /// stamped with the observation time `stamp`, one sample every `step`.
    ///
    /// # Errors
    /// [`ActError::Chunk`] if `N` exceeds the action dimension or `step` is not positive.
    pub fn to_chunk<const N: usize, const H: usize>(
        &self,
        stamp: Timestamp,
        step: TimeDelta,
    ) -> Result<ActionVelocityChunk<N, H>, ActError> {
        if N > self.action_dim {
            return Err(ActError::Chunk {
                message: format!(
                    "{N} joints requested, the policy predicts {}",
                    self.action_dim
                ),
            });
        }
        let mut chunk = ActionVelocityChunk::new(stamp, step).map_err(|e| ActError::Chunk {
            message: e.to_string(),
        })?;
        for i in 0..self.steps.min(H) {
            let row = i * self.action_dim;
            let q = JointVector::<N>::from_fn(|j, _| f64::from(self.positions[row + j]));
            let v = JointVector::<N>::from_fn(|j, _| f64::from(self.velocities[row + j]));
            chunk
                .push(ActionVelocity::new(q, v))
                .map_err(|e| ActError::Chunk {
                    message: format!("step {i}: {e}"),
                })?;
        }
        Ok(chunk)
    }
}

/// A loaded ACT policy: configuration, weights, normalisers and working buffers.
pub struct ActPolicy {
    config: ActConfig,
    net: net::Network,
    kernel: Kernel,
    precision: WeightPrecision,
    state_norm: Affine,
    image_norm: Vec<Affine>,
    action_gain: Vec<f32>,
    action_bias: Vec<f32>,
    velocity_gain: Vec<f32>,
    velocity_bias: Vec<f32>,
    step_s: f32,
    state_buf: Vec<f32>,
    env_norm: Option<Affine>,
    env_buf: Vec<f32>,
    image_bufs: Vec<Vec<f32>>,
    positions: Vec<f32>,
    velocities: Vec<f32>,
}

impl core::fmt::Debug for ActPolicy {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ActPolicy")
            .field("config", &self.config)
            .field("velocity_head", &self.net.has_velocity_head())
            .field("kernel", &self.kernel)
            .field("precision", &self.precision)
            .finish_non_exhaustive()
    }
}

/// The matrix kernel a policy's products run on ([`LoadOptions::kernel`]).
///
/// The packed kernels multiply by weights packed at load into panels of their width
/// (AVX-512F: 32 columns, AVX2 + FMA: 16), wherever the weights outweigh the
/// activations, faer's matrix multiply the other products; the NEON kernel (aarch64,
/// 16 columns) packs every layer's weights. [`KernelChoice::Faer`] runs every product
/// on faer's matrix multiply. All give the same results to rounding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum KernelChoice {
    /// The fastest this CPU runs: [`KernelChoice::Avx512`] where it has AVX-512F, else
    /// [`KernelChoice::Avx2`] where it has AVX2 and FMA, else [`KernelChoice::Neon`] on
    /// aarch64, else [`KernelChoice::Faer`].
    #[default]
    Auto,
    /// The AVX-512F kernel (x86-64).
    Avx512,
    /// The AVX2 + FMA kernel (x86-64).
    Avx2,
    /// The NEON kernel (aarch64, where every CPU has NEON).
    Neon,
    /// faer's matrix multiply for every product, on row-major weights (any CPU).
    Faer,
}

impl KernelChoice {
    /// Whether this CPU runs the kernel (always for [`KernelChoice::Auto`] and
    /// [`KernelChoice::Faer`]).
    #[must_use]
    pub fn is_available(self) -> bool {
        self.resolve().is_ok()
    }

    /// The kernel this choice runs on this CPU, or the CPU feature it lacks.
    fn resolve(self) -> Result<Kernel, ActError> {
        let kernel = match self {
            Self::Auto => return Ok(Kernel::best()),
            Self::Avx512 => Kernel::Avx512,
            Self::Avx2 => Kernel::Avx2,
            Self::Neon => Kernel::Neon,
            Self::Faer => Kernel::Faer,
        };
        match kernel.missing_feature() {
            None => Ok(kernel),
            Some(feature) => Err(ActError::Kernel {
                kernel: self,
                feature,
            }),
        }
    }

    fn of(kernel: Kernel) -> Self {
        match kernel {
            Kernel::Avx512 => Self::Avx512,
            Kernel::Avx2 => Self::Avx2,
            Kernel::Neon => Self::Neon,
            Kernel::Faer => Self::Faer,
        }
    }
}

/// How the packed weights are stored ([`LoadOptions::weights`]).
///
/// bf16 keeps an f32's sign, exponent and top 7 mantissa bits (each weight rounded to
/// nearest, ties to even, at load): half the bytes the forward streams through the
/// packed kernels, a relative rounding of up to 2^-8 per weight. The kernels widen each
/// loaded weight to f32 and accumulate in f32; activations, biases and normalisations
/// stay f32. The products that stay on faer's row-major weights (on x86-64 the early
/// convolutions, whose weights are smaller than their activations) stay f32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum WeightPrecision {
    /// f32, as in the checkpoint (default): LeRobot's output within 1e-4.
    #[default]
    F32,
    /// bf16, opt-in: needs a packed kernel ([`ActError::Precision`] otherwise). On the
    /// test fixtures the normalised chunk differs from LeRobot's by up to 1.2e-2 (AVX2)
    /// or 1.4e-2 (NEON), on the paper-size one; the parity tests bound it by 2e-2.
    Bf16,
}

/// How [`ActPolicy::load_with`] builds the policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct LoadOptions {
    /// Chunk step for finite-difference velocities (no velocity head); default 1/30 s,
    /// the paper's.
    pub step: TimeDelta,
    /// Pack the weights that outweigh their activations for a packed kernel (default
    /// `true`): the older switch, kept for compatibility. `false` means
    /// [`KernelChoice::Faer`] whatever [`LoadOptions::kernel`] says (every product
    /// through faer on row-major weights: the same results to rounding, slower); `true`
    /// runs [`LoadOptions::kernel`].
    pub pack_weights: bool,
    /// The matrix kernel (default [`KernelChoice::Auto`]: AVX-512F, else AVX2 + FMA, else
    /// NEON, else faer), when [`LoadOptions::pack_weights`] is `true`. Forcing a kernel the
    /// CPU lacks is [`ActError::Kernel`] at load.
    pub kernel: KernelChoice,
    /// How the packed weights are stored (default [`WeightPrecision::F32`]);
    /// [`WeightPrecision::Bf16`] with a kernel that packs none (faer's) is
    /// [`ActError::Precision`] at load.
    pub weights: WeightPrecision,
    /// Largest checkpoint file read (`model.safetensors`, the normaliser files), bytes;
    /// a larger one is refused before it is read ([`ActError::TooLarge`]). Default
    /// 4 GiB (LeRobot's full-size ACT is about 210 MB).
    pub max_file_bytes: u64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            step: TimeDelta::from_nanos(33_333_333),
            pack_weights: true,
            kernel: KernelChoice::Auto,
            weights: WeightPrecision::F32,
            max_file_bytes: 4 << 30,
        }
    }
}

impl ActPolicy {
    /// Loads a LeRobot `pretrained_model/` directory. Finite-difference velocities (no
    /// velocity head) use the paper's chunk step, 1/30 s.
    ///
    /// # Errors
    /// [`ActError`] naming the file, key or tensor that is missing, unexpected,
    /// mis-shaped or unsupported.
    pub fn load(dir: &Path) -> Result<Self, ActError> {
        Self::load_with(dir, &LoadOptions::default())
    }

    /// As [`ActPolicy::load`], with the chunk step used for finite-difference velocities.
    ///
    /// # Errors
    /// As [`ActPolicy::load`]; [`ActError::Chunk`] if `step` is not positive.
    pub fn load_with_step(dir: &Path, step: TimeDelta) -> Result<Self, ActError> {
        Self::load_with(
            dir,
            &LoadOptions {
                step,
                ..LoadOptions::default()
            },
        )
    }

    /// As [`ActPolicy::load`], with [`LoadOptions`].
    ///
    /// ```no_run
    /// use tonav_policy::act::{ActPolicy, KernelChoice, LoadOptions};
    ///
    /// // The AVX2 kernel, as on a CPU with AVX2 but not AVX-512F.
    /// let mut options = LoadOptions::default();
    /// options.kernel = KernelChoice::Avx2;
    /// let policy = ActPolicy::load_with("pretrained_model".as_ref(), &options)?;
    /// assert_eq!(policy.kernel(), KernelChoice::Avx2);
    /// # Ok::<(), tonav_policy::act::ActError>(())
    /// ```
    ///
    /// # Errors
    /// As [`ActPolicy::load_with_step`]; [`ActError::Kernel`] if
    /// [`LoadOptions::kernel`] forces a kernel this CPU lacks; [`ActError::Precision`]
    /// if [`LoadOptions::weights`] is bf16 and the kernel is faer's.
    pub fn load_with(dir: &Path, options: &LoadOptions) -> Result<Self, ActError> {
        let step = options.step;
        if !step.is_positive() {
            return Err(ActError::Chunk {
                message: format!("step {} s is not positive", step.as_secs_f64()),
            });
        }
        let kernel = if options.pack_weights {
            options.kernel.resolve()?
        } else {
            Kernel::Faer
        };
        let precision = options.weights;
        if kernel == Kernel::Faer && precision != WeightPrecision::F32 {
            return Err(ActError::Precision {
                kernel: KernelChoice::Faer,
                precision,
            });
        }
        let pack = Pack { kernel, precision };
        let cfg_path = dir.join("config.json");
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| ActError::Io {
            file: cfg_path,
            message: e.to_string(),
        })?;
        let (config, transformer) = ActConfig::parse(&text)?;
        let model_path = dir.join("model.safetensors");
        for pickled in ["pytorch_model.bin", "model.pt", "model.pth"] {
            if !model_path.exists() && dir.join(pickled).exists() {
                return Err(ActError::Pickled {
                    file: dir.join(pickled),
                });
            }
        }
        let limit = options.max_file_bytes;
        let mut tensors = TensorFile::read(&model_path, limit)?;
        let threads = std::thread::available_parallelism().map_or(1, usize::from);
        let net = net::Network::load(&config, transformer, &mut tensors, threads.min(2), pack)?;
        if let Some(key) = tensors
            .tensors
            .keys()
            .find(|k| !k.starts_with("model.vae_encoder"))
        {
            return Err(ActError::UnexpectedTensor {
                file: tensors.file.clone(),
                key: key.clone(),
            });
        }
        let mut pre = TensorFile::read(
            &processor_state_file(dir, "policy_preprocessor", "normalizer_processor")?,
            limit,
        )?;
        let state_norm = Affine::new(config.norm_state, &mut pre, STATE, &[config.state_dim])?;
        let env_norm = config
            .env_state_dim
            .map(|n| Affine::new(config.norm_env, &mut pre, ENVIRONMENT_STATE, &[n]))
            .transpose()?;
        let image_norm = config
            .cameras
            .iter()
            .map(|c| Affine::new(config.norm_visual, &mut pre, &c.key, &[3, 1, 1]))
            .collect::<Result<Vec<_>, _>>()?;
        let mut post = TensorFile::read(
            &processor_state_file(dir, "policy_postprocessor", "unnormalizer_processor")?,
            limit,
        )?;
        let (action_gain, action_bias) =
            Affine::inverse(config.norm_action, &mut post, ACTION, config.action_dim)?;
        let (velocity_gain, velocity_bias) = if net.has_velocity_head() {
            // LeRobot normalises every ACTION-typed feature with the ACTION mode.
            Affine::inverse(
                config.norm_action,
                &mut post,
                ACTION_VELOCITY,
                config.action_dim,
            )?
        } else {
            (Vec::new(), Vec::new())
        };
        let image_bufs = config
            .cameras
            .iter()
            .map(|c| vec![0.0; 3 * c.height * c.width])
            .collect();
        let mut policy = Self {
            state_buf: vec![0.0; config.state_dim],
            env_buf: vec![0.0; config.env_state_dim.unwrap_or(0)],
            env_norm,
            image_bufs,
            positions: vec![0.0; config.chunk_size * config.action_dim],
            velocities: vec![0.0; config.chunk_size * config.action_dim],
            config,
            net,
            kernel,
            precision,
            state_norm,
            image_norm,
            action_gain,
            action_bias,
            velocity_gain,
            velocity_bias,
            step_s: step.as_secs_f64() as f32,
        };
        policy.warm_up()?;
        Ok(policy)
    }

    /// Passes on zeros: size every working buffer and, with two threads, run every job
    /// once on each thread (its second halves on the worker, then on the caller), so
    /// that state a thread creates lazily (faer's GEMM workspace) exists before the first
    /// real forward, whichever thread timing then hands a job to: later forwards
    /// allocate nothing.
    fn warm_up(&mut self) -> Result<(), ActError> {
        let state = vec![0.0; self.config.state_dim];
        let env_state = self.env_buf.clone();
        let images: Vec<Vec<f32>> = self.image_bufs.clone();
        let refs: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
        let passes: &[SecondHalf] = if self.net.threads() > 1 {
            &[SecondHalf::Worker, SecondHalf::Caller]
        } else {
            &[SecondHalf::Either]
        };
        let mut result = Ok(());
        for &who in passes {
            self.net.set_second_half(who);
            result = self
                .predict(&Observation {
                    state: &state,
                    env_state: &env_state,
                    images: &refs,
                })
                .map(|_| ());
            if result.is_err() {
                break;
            }
        }
        self.net.set_second_half(SecondHalf::Either);
        result
    }

    /// The validated configuration.
    #[must_use]
    pub fn config(&self) -> &ActConfig {
        &self.config
    }

    /// The matrix kernel the products run on, as decided at load (never
    /// [`KernelChoice::Auto`]).
    #[must_use]
    pub fn kernel(&self) -> KernelChoice {
        KernelChoice::of(self.kernel)
    }

    /// How the packed weights are stored, as asked at load ([`LoadOptions::weights`]).
    #[must_use]
    pub fn weight_precision(&self) -> WeightPrecision {
        self.precision
    }

    /// Whether the checkpoint has a velocity head.
    #[must_use]
    pub fn velocity_source(&self) -> VelocitySource {
        if self.net.has_velocity_head() {
            VelocitySource::Head
        } else {
            VelocitySource::FiniteDifference
        }
    }

    /// Sets the threads a forward runs on: 1 (the calling thread alone) or 2 (the calling
    /// thread and a worker thread owned by the policy; larger values mean 2, 0 means 1).
    /// [`ActPolicy::load`] uses 2 where the machine has two cores or more. Runs one
    /// forward on zeros to size the new worker's buffers.
    ///
    /// # Errors
    /// [`ActError::Thread`] if the worker thread cannot be started.
    pub fn set_threads(&mut self, threads: usize) -> Result<(), ActError> {
        self.net.set_threads(threads)?;
        self.warm_up()
    }

    /// Threads a forward runs on (see [`ActPolicy::set_threads`]).
    #[must_use]
    pub fn threads(&self) -> usize {
        self.net.threads()
    }

    /// Floating-point operations of one forward (2 per multiply-add, matrix products and
    /// convolutions only).
    #[must_use]
    pub fn flops_per_forward(&self) -> u64 {
        self.net.flops()
    }

    /// Normalises the observation, runs the network and un-normalises its outputs.
    ///
    /// # Errors
    /// [`ActError::Observation`] if the state or an image has the wrong length or the
    /// number of images differs from the number of cameras.
    pub fn predict(&mut self, obs: &Observation<'_>) -> Result<ChunkPrediction<'_>, ActError> {
        let cfg = &self.config;
        if obs.state.len() != cfg.state_dim {
            return Err(ActError::Observation {
                what: STATE.into(),
                expected: cfg.state_dim,
                actual: obs.state.len(),
            });
        }
        if obs.env_state.len() != self.env_buf.len() {
            return Err(ActError::Observation {
                what: ENVIRONMENT_STATE.into(),
                expected: self.env_buf.len(),
                actual: obs.env_state.len(),
            });
        }
        if obs.images.len() != cfg.cameras.len() {
            return Err(ActError::Observation {
                what: "images".into(),
                expected: cfg.cameras.len(),
                actual: obs.images.len(),
            });
        }
        for ((img, cam), (buf, norm)) in obs
            .images
            .iter()
            .zip(&cfg.cameras)
            .zip(self.image_bufs.iter_mut().zip(&self.image_norm))
        {
            let plane = cam.height * cam.width;
            if img.len() != 3 * plane {
                return Err(ActError::Observation {
                    what: cam.key.clone(),
                    expected: 3 * plane,
                    actual: img.len(),
                });
            }
            for c in 0..3 {
                let (o, s) = (norm.offset[c], norm.scale[c]);
                for (d, x) in buf[c * plane..(c + 1) * plane]
                    .iter_mut()
                    .zip(&img[c * plane..(c + 1) * plane])
                {
                    *d = (x - o) * s;
                }
            }
        }
        for ((d, x), (o, s)) in self
            .state_buf
            .iter_mut()
            .zip(obs.state)
            .zip(self.state_norm.offset.iter().zip(&self.state_norm.scale))
        {
            *d = (x - o) * s;
        }
        if let Some(norm) = &self.env_norm {
            for ((d, x), (o, s)) in self
                .env_buf
                .iter_mut()
                .zip(obs.env_state)
                .zip(norm.offset.iter().zip(&norm.scale))
            {
                *d = (x - o) * s;
            }
        }
        // The config admits at most MAX_CAMERAS cameras.
        let mut images: [&[f32]; MAX_CAMERAS] = [&[]; MAX_CAMERAS];
        let n_cam = self.image_bufs.len();
        for (slot, buf) in images.iter_mut().zip(&self.image_bufs) {
            *slot = buf;
        }
        self.net
            .forward(&self.state_buf, &self.env_buf, &images[..n_cam]);
        let a = cfg.action_dim;
        for (i, (p, n)) in self.positions.iter_mut().zip(&self.net.actions).enumerate() {
            *p = n * self.action_gain[i % a] + self.action_bias[i % a];
        }
        let source = self.velocity_source();
        match source {
            VelocitySource::Head => {
                for (i, (v, n)) in self
                    .velocities
                    .iter_mut()
                    .zip(&self.net.velocities)
                    .enumerate()
                {
                    *v = n * self.velocity_gain[i % a] + self.velocity_bias[i % a];
                }
            }
            VelocitySource::FiniteDifference => {
                let steps = cfg.chunk_size;
                for i in 0..steps {
                    let (lo, hi, span) = match (i, steps) {
                        (_, 1) => (0, 0, 1.0),
                        (0, _) => (0, 1, 1.0),
                        (i, n) if i + 1 == n => (i - 1, i, 1.0),
                        (i, _) => (i - 1, i + 1, 2.0),
                    };
                    for j in 0..a {
                        self.velocities[i * a + j] = (self.positions[hi * a + j]
                            - self.positions[lo * a + j])
                            / (span * self.step_s);
                    }
                }
            }
        }
        Ok(ChunkPrediction {
            steps: cfg.chunk_size,
            action_dim: a,
            positions: &self.positions,
            velocities: &self.velocities,
            positions_normalized: &self.net.actions,
            velocity_source: source,
        })
    }
}
