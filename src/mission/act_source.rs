//! The manipulation stage driven by a LeRobot ACT checkpoint (feature `act`).
//!
//! See [`ActSource`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use tonav_core::{DEFAULT_CHUNK_STEP, JointState, PIPER_ARM_JOINTS, TimeDelta, Timestamp};
use tonav_hw::RgbdFrame;
use tonav_policy::act::{ActConfig, ActError, ActPolicy, ImageResize, Observation, VelocitySource};
use tonav_policy::features::{ACTION_VELOCITY, ENVIRONMENT_STATE};
use tonav_policy::thumbnail::{THUMBNAIL_COLS, THUMBNAIL_LEN, THUMBNAIL_ROWS, rgbd_thumbnail};

use super::MissionError;
use super::devices::{ArmChunk, CHUNK_LEN, ChunkSource};
use super::report::{ManipulationSourceKind, PolicyLatency, PolicyVelocitySource};

/// The checkpoint's action feature key.
pub use tonav_policy::features::ACTION as ACTION_KEY;
/// The checkpoint's joint-state feature key.
pub use tonav_policy::features::STATE as STATE_KEY;
/// Largest relative difference between the camera's and the checkpoint's width/height
/// ratios for which the image is resized rather than refused (1 %).
pub const MAX_ASPECT_MISMATCH: f64 = 0.01;

/// Why an ACT checkpoint cannot drive the mission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ActSourceError {
    /// The checkpoint did not load (the policy's own error names the file or key).
    #[error("checkpoint {}: {source}", dir.display())]
    Load {
        /// The checkpoint directory.
        dir: PathBuf,
        /// What the loader said.
        source: ActError,
    },
    /// A feature of the checkpoint does not fit the robot.
    #[error("checkpoint feature `{key}`: {reason}")]
    Mismatch {
        /// The feature key (`observation.state`, `action`, `observation.images.<cam>`).
        key: String,
        /// Why it does not fit.
        reason: String,
    },
    /// An option is invalid.
    #[error("policy option {field}: {reason}")]
    Option {
        /// The option.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// The forward pass or the chunk conversion failed.
    #[error("ACT inference: {0}")]
    Inference(ActError),
}

impl From<ActSourceError> for MissionError {
    fn from(e: ActSourceError) -> Self {
        let key = match &e {
            ActSourceError::Load { dir, .. } => dir.display().to_string(),
            ActSourceError::Mismatch { key, .. } => key.clone(),
            ActSourceError::Option { field, .. } => (*field).to_owned(),
            ActSourceError::Inference(_) => "inference".to_owned(),
        };
        Self::Policy {
            key,
            reason: e.to_string(),
        }
    }
}

/// How the inference time is accounted for in the mission's time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InferenceLatency {
    /// Each chunk arrives after the wall time its forward took (resize, normalisation,
    /// network, conversion).
    Measured,
    /// Each chunk arrives this long after its observation (reproducible runs).
    Fixed(TimeDelta),
}

/// Options of an [`ActSource`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActSourceOptions {
    /// How inference time is accounted for. Default [`InferenceLatency::Measured`].
    pub latency: InferenceLatency,
    /// How long the manipulation runs before the settle time, s. Default 10 s (the
    /// simulator's command sets the scenario's demonstration duration).
    pub duration_s: f64,
    /// The 7th `observation.state` value for a checkpoint trained with the gripper
    /// (the simulated arm has none), in the dataset's gripper units. Default 0.
    pub gripper_state: f64,
}

impl Default for ActSourceOptions {
    fn default() -> Self {
        Self {
            latency: InferenceLatency::Measured,
            duration_s: 10.0,
            gripper_state: 0.0,
        }
    }
}

impl ActSourceOptions {
    fn validate(&self) -> Result<(), ActSourceError> {
        if !(self.duration_s.is_finite() && self.duration_s >= 0.0) {
            return Err(ActSourceError::Option {
                field: "duration_s",
                reason: format!("must be finite and >= 0, got {}", self.duration_s),
            });
        }
        if let InferenceLatency::Fixed(d) = self.latency
            && d.is_negative()
        {
            return Err(ActSourceError::Option {
                field: "latency",
                reason: format!("must be >= 0 s, got {} s", d.as_secs_f64()),
            });
        }
        if !self.gripper_state.is_finite() {
            return Err(ActSourceError::Option {
                field: "gripper_state",
                reason: format!("must be finite, got {}", self.gripper_state),
            });
        }
        Ok(())
    }
}

/// Wall time of the forwards run so far (since the last [`ActSource::prepare`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InferenceStats {
    /// Forwards run.
    pub forwards: u32,
    /// Chunks delivered to the mission.
    pub delivered: u32,
    /// Mean wall time of a forward (with pre- and post-processing), s.
    pub mean_s: f64,
    /// Longest wall time of a forward, s.
    pub max_s: f64,
}

/// Checks the checkpoint's state, action and camera count against the Piper arm and the
/// robot's single camera: one camera input, or none and an environment state of the
/// camera's RGB-D thumbnail ([`tonav_policy::thumbnail`], `tonav teleop --thumbnail`),
/// or both.
///
/// # Errors
/// [`ActSourceError::Mismatch`] naming the key that does not fit.
pub fn check_robot_fit(config: &ActConfig) -> Result<(), ActSourceError> {
    let joints = PIPER_ARM_JOINTS;
    for (key, n) in [
        (STATE_KEY, config.state_dim),
        (ACTION_KEY, config.action_dim),
    ] {
        if n != joints && n != joints + 1 {
            return Err(ActSourceError::Mismatch {
                key: key.to_owned(),
                reason: format!(
                    "shape [{n}]; the Piper arm has {joints} joints ({} values with the gripper)",
                    joints + 1
                ),
            });
        }
    }
    if let Some(n) = config.env_state_dim
        && n != THUMBNAIL_LEN
    {
        return Err(ActSourceError::Mismatch {
            key: ENVIRONMENT_STATE.to_owned(),
            reason: format!(
                "shape [{n}]; the mission feeds the camera's RGB-D thumbnail there \
                 ({THUMBNAIL_LEN} values, as `tonav teleop --thumbnail` records it)"
            ),
        });
    }
    match config.cameras.as_slice() {
        [_] => Ok(()),
        // LeRobot's ACT has an image or an environment state: the config checked it.
        [] => Ok(()),
        [first, second, ..] => Err(ActSourceError::Mismatch {
            key: second.key.clone(),
            reason: format!(
                "the robot has one camera (the base RGB-D camera, fed to `{}`)",
                first.key
            ),
        }),
    }
}

/// Checks a `width_px` x `height_px` camera against the checkpoint's (single) image input
/// and plans the resize.
fn fit_camera(
    config: &ActConfig,
    width_px: u32,
    height_px: u32,
) -> Result<Option<ImageResize>, ActSourceError> {
    check_robot_fit(config)?;
    if config.env_state_dim.is_some()
        && (width_px < THUMBNAIL_COLS as u32 || height_px < THUMBNAIL_ROWS as u32)
    {
        return Err(ActSourceError::Mismatch {
            key: ENVIRONMENT_STATE.to_owned(),
            reason: format!(
                "the camera's {width_px}x{height_px} px image is smaller than the \
                 {THUMBNAIL_COLS}x{THUMBNAIL_ROWS} thumbnail"
            ),
        });
    }
    let Some(cam) = config.cameras.first() else {
        return Ok(None);
    };
    if width_px == 0 || height_px == 0 {
        return Err(ActSourceError::Mismatch {
            key: cam.key.clone(),
            reason: format!("the camera gives an empty {width_px}x{height_px} px image"),
        });
    }
    let (mut a, mut b) = (cam.width, cam.height);
    while b != 0 {
        (a, b) = (b, a % b);
    }
    let (ratio_w, ratio_h) = (cam.width / a.max(1), cam.height / a.max(1));
    let want = cam.width as f64 / cam.height as f64;
    let got = f64::from(width_px) / f64::from(height_px);
    if (got / want - 1.0).abs() > MAX_ASPECT_MISMATCH {
        return Err(ActSourceError::Mismatch {
            key: cam.key.clone(),
            reason: format!(
                "the checkpoint expects 3x{}x{} images (width/height {want:.3}), the camera \
                 gives {width_px}x{height_px} px ({got:.3}); resizing would distort them: set \
                 the camera (scenario robot.camera.width/height) to a {ratio_w}:{ratio_h} size",
                cam.height, cam.width
            ),
        });
    }
    ImageResize::new(width_px, height_px, cam)
        .map(Some)
        .map_err(|e| ActSourceError::Mismatch {
            key: cam.key.clone(),
            reason: e.to_string(),
        })
}

/// A chunk computed but not yet delivered.
#[derive(Debug)]
struct Pending {
    ready_at: Timestamp,
    chunk: ArmChunk,
}

/// The manipulation's chunks from a LeRobot ACT checkpoint, a [`ChunkSource`]: at every
/// 30 Hz chunk tick of the manipulation stage it builds LeRobot's observation from the
/// arm's joint state and the base camera's colour image (and, for a checkpoint with an
/// environment state, the camera's RGB-D thumbnail), runs the [`ActPolicy`] forward
/// and hands the predicted chunk (positions, and the velocity head's velocities or
/// finite differences of the positions) to the chunk executor, stamped with the
/// observation's time.
///
/// # Inference time
/// A forward takes tens of milliseconds on the robot's CPU; the control loop must not
/// wait for it. In the deterministic simulator the loop's time is the simulator's, so
/// the source accounts for the inference time in simulated time, as a single inference
/// worker would see it: a chunk computed from the observation at `t` is delivered at the
/// first chunk tick at or after `t + latency`, and the next observation is taken at that
/// tick (one inference in flight at a time). `latency` is the forward's measured wall
/// time ([`InferenceLatency::Measured`], the default: what this CPU does, so runs are
/// not bit-for-bit repeatable) or a fixed value ([`InferenceLatency::Fixed`]:
/// reproducible runs). The executor's latency alignment then starts each chunk at the
/// step that corresponds to its arrival. The forward itself runs synchronously in the
/// caller's thread, which in the simulator costs wall time, not simulated time.
///
/// # What a checkpoint must look like
/// - `observation.state` and `action` of 6 values (the Piper's joints, rad) or 7 (the
///   joints and the gripper: the 7th state value is
///   [`ActSourceOptions::gripper_state`], the 7th action value is ignored — the mission
///   does not drive the gripper);
/// - one camera (any key, e.g. `observation.images.front`), fed with the base
///   camera's colour image; a camera of a different size but the same aspect ratio
///   (within [`MAX_ASPECT_MISMATCH`]) is resized bilinearly (half-pixel centres, no
///   antialiasing), any other is refused;
/// - and/or an `observation.environment_state` of [`THUMBNAIL_LEN`] values, fed with
///   the base camera's RGB-D thumbnail ([`rgbd_thumbnail`]; recorded by `tonav teleop
///   --thumbnail`): a policy that sees the scene without an image backbone;
/// - the chunk is cut to the executor's [`CHUNK_LEN`] steps of 1/30 s.
///
/// A checkpoint that does not fit is an [`ActSourceError::Mismatch`] naming the feature
/// key, at load ([`ActSource::load`]) or when the camera is bound
/// ([`ActSource::check_camera`], [`ActSource::prepare`]).
pub struct ActSource {
    policy: ActPolicy,
    dir: PathBuf,
    options: ActSourceOptions,
    /// The bound camera's size and the resize to the checkpoint's image, if it has one.
    camera: Option<((u32, u32), Option<ImageResize>)>,
    state: Vec<f32>,
    image: Vec<f32>,
    thumbnail: Vec<f32>,
    pending: Option<Pending>,
    stats: InferenceStats,
    forward_sum_s: f64,
}

impl core::fmt::Debug for ActSource {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ActSource")
            .field("dir", &self.dir)
            .field("options", &self.options)
            .field("policy", &self.policy)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl ActSource {
    /// Loads the LeRobot `pretrained_model/` directory `dir` and checks that it fits the
    /// Piper arm and a single camera ([`check_robot_fit`]).
    ///
    /// # Errors
    /// [`ActSourceError::Load`] if the checkpoint does not load,
    /// [`ActSourceError::Mismatch`] naming the key that does not fit,
    /// [`ActSourceError::Option`] for invalid options.
    pub fn load(dir: &Path, options: ActSourceOptions) -> Result<Self, ActSourceError> {
        options.validate()?;
        let policy = ActPolicy::load(dir).map_err(|source| ActSourceError::Load {
            dir: dir.to_path_buf(),
            source,
        })?;
        let config = policy.config();
        check_robot_fit(config)?;
        let image = config
            .cameras
            .first()
            .map_or_else(Vec::new, |cam| vec![0.0; 3 * cam.height * cam.width]);
        let state = vec![0.0; config.state_dim];
        let thumbnail = vec![0.0; config.env_state_dim.map_or(0, |_| THUMBNAIL_LEN)];
        Ok(Self {
            policy,
            dir: dir.to_path_buf(),
            options,
            camera: None,
            state,
            image,
            thumbnail,
            pending: None,
            stats: InferenceStats::default(),
            forward_sum_s: 0.0,
        })
    }

    /// The checkpoint's validated configuration.
    #[must_use]
    pub fn config(&self) -> &ActConfig {
        self.policy.config()
    }

    /// What was loaded, in one line: the checkpoint's inputs and sizes, where its
    /// velocities come from and the ACTION-typed outputs it lists without a head for
    /// them (ignored, see [`ActConfig::extra_outputs`]).
    #[must_use]
    pub fn load_report(&self) -> String {
        let c = self.policy.config();
        let head = self.policy.velocity_source() == VelocitySource::Head;
        let mut cameras: Vec<String> = c
            .cameras
            .iter()
            .map(|cam| format!("{} {}x{}", cam.key, cam.width, cam.height))
            .collect();
        if let Some(n) = c.env_state_dim {
            cameras.push(format!("{ENVIRONMENT_STATE} {n} (the RGB-D thumbnail)"));
        }
        let mut line = format!(
            "checkpoint {}: state {}, action {}, {}, chunk {}, dim {}; velocities from {}",
            self.dir.display(),
            c.state_dim,
            c.action_dim,
            cameras.join(", "),
            c.chunk_size,
            c.dim_model,
            if head {
                "the velocity head"
            } else {
                "finite differences of the positions"
            }
        );
        let ignored: Vec<&str> = c
            .extra_outputs
            .iter()
            .map(String::as_str)
            .filter(|k| !(head && *k == ACTION_VELOCITY))
            .collect();
        if !ignored.is_empty() {
            line.push_str(&format!(
                "; outputs without a head (ignored): {}",
                ignored.join(", ")
            ));
        }
        line
    }

    /// The checkpoint directory.
    #[must_use]
    pub fn checkpoint(&self) -> &Path {
        &self.dir
    }

    /// Where the chunks' velocities come from.
    #[must_use]
    pub fn velocity_source(&self) -> VelocitySource {
        self.policy.velocity_source()
    }

    /// The options.
    #[must_use]
    pub fn options(&self) -> &ActSourceOptions {
        &self.options
    }

    /// The forwards since the last [`ActSource::prepare`].
    #[must_use]
    pub fn stats(&self) -> InferenceStats {
        self.stats
    }

    /// Checks a `width_px` x `height_px` camera against the checkpoint's image input
    /// without binding it.
    ///
    /// # Errors
    /// [`ActSourceError::Mismatch`] naming the camera key.
    pub fn check_camera(&self, width_px: u32, height_px: u32) -> Result<(), ActSourceError> {
        fit_camera(self.policy.config(), width_px, height_px).map(|_| ())
    }

    /// Readies the source for one mission: binds the camera, sets the manipulation's
    /// duration, drops a chunk still in flight and clears the statistics.
    ///
    /// # Errors
    /// As [`ActSource::check_camera`]; [`ActSourceError::Option`] for a duration that is
    /// not finite and >= 0.
    pub fn prepare(
        &mut self,
        width_px: u32,
        height_px: u32,
        duration_s: f64,
    ) -> Result<(), ActSourceError> {
        let options = ActSourceOptions {
            duration_s,
            ..self.options
        };
        options.validate()?;
        self.camera = Some((
            (width_px, height_px),
            fit_camera(self.policy.config(), width_px, height_px)?,
        ));
        self.options = options;
        self.pending = None;
        self.stats = InferenceStats::default();
        self.forward_sum_s = 0.0;
        Ok(())
    }

    /// Runs one forward on the observation (`stamp`, `state`, `image`) and returns the
    /// chunk stamped with `stamp` and the wall time it took, s.
    fn infer(
        &mut self,
        stamp: Timestamp,
        state: &JointState<PIPER_ARM_JOINTS>,
        frame: &RgbdFrame<'_>,
    ) -> Result<(ArmChunk, f64), ActSourceError> {
        let image = &frame.color;
        let size = (image.width(), image.height());
        if self.camera.is_none() {
            self.camera = Some((size, fit_camera(self.policy.config(), size.0, size.1)?));
        }
        let input_key = || {
            let c = self.policy.config();
            c.cameras
                .first()
                .map_or_else(|| ENVIRONMENT_STATE.to_owned(), |cam| cam.key.clone())
        };
        let Some((_, fit)) = self.camera.as_ref().filter(|(bound, _)| *bound == size) else {
            let (w, h) = self.camera.as_ref().map_or((0, 0), |(bound, _)| *bound);
            return Err(ActSourceError::Mismatch {
                key: input_key(),
                reason: format!(
                    "a {}x{} px frame arrived, the source was prepared for {w}x{h} px",
                    size.0, size.1,
                ),
            });
        };
        let started = Instant::now();
        if let Some(fit) = fit {
            fit.fill(image, &mut self.image)
                .map_err(|e| ActSourceError::Mismatch {
                    key: input_key(),
                    reason: e.to_string(),
                })?;
        }
        if !self.thumbnail.is_empty() {
            let mut t = [0.0; THUMBNAIL_LEN];
            rgbd_thumbnail(image, &frame.depth, &mut t).map_err(|e| ActSourceError::Mismatch {
                key: ENVIRONMENT_STATE.to_owned(),
                reason: e.to_string(),
            })?;
            self.thumbnail.copy_from_slice(&t);
        }
        for (j, s) in self.state.iter_mut().enumerate() {
            *s = if j < PIPER_ARM_JOINTS {
                state.position_rad[j] as f32
            } else {
                self.options.gripper_state as f32
            };
        }
        let images = [self.image.as_slice()];
        let n_images = usize::from(!self.image.is_empty());
        let prediction = self
            .policy
            .predict(&Observation {
                state: &self.state,
                env_state: &self.thumbnail,
                images: &images[..n_images],
            })
            .map_err(ActSourceError::Inference)?;
        let chunk = prediction
            .to_chunk::<PIPER_ARM_JOINTS, CHUNK_LEN>(stamp, DEFAULT_CHUNK_STEP)
            .map_err(ActSourceError::Inference)?;
        let wall_s = started.elapsed().as_secs_f64();
        self.stats.forwards += 1;
        self.forward_sum_s += wall_s;
        self.stats.mean_s = self.forward_sum_s / f64::from(self.stats.forwards);
        self.stats.max_s = self.stats.max_s.max(wall_s);
        Ok((chunk, wall_s))
    }

    fn latency(&self, wall_s: f64) -> Result<TimeDelta, ActSourceError> {
        match self.options.latency {
            InferenceLatency::Fixed(d) => Ok(d),
            InferenceLatency::Measured => {
                TimeDelta::from_secs_f64(wall_s).map_err(|e| ActSourceError::Option {
                    field: "latency",
                    reason: format!("measured {wall_s} s: {e}"),
                })
            }
        }
    }

    fn take_due(&mut self, now: Timestamp) -> Option<ArmChunk> {
        if self.pending.as_ref().is_some_and(|p| p.ready_at <= now) {
            self.stats.delivered += 1;
            self.pending.take().map(|p| p.chunk)
        } else {
            None
        }
    }
}

impl ChunkSource for ActSource {
    fn kind(&self) -> ManipulationSourceKind {
        ManipulationSourceKind::Policy {
            checkpoint: self.dir.display().to_string(),
            velocity_source: match self.policy.velocity_source() {
                VelocitySource::Head => PolicyVelocitySource::Head,
                VelocitySource::FiniteDifference => PolicyVelocitySource::FiniteDifference,
            },
            latency: match self.options.latency {
                InferenceLatency::Measured => PolicyLatency::Measured,
                InferenceLatency::Fixed(d) => PolicyLatency::Fixed {
                    latency_s: d.as_secs_f64(),
                },
            },
            forwards: self.stats.forwards,
            mean_forward_s: self.stats.mean_s,
            max_forward_s: self.stats.max_s,
        }
    }

    fn duration_s(&self) -> f64 {
        self.options.duration_s
    }

    /// Delivers the chunk in flight if its latency has passed; when none is in flight
    /// (then or before), runs a forward on this observation.
    fn next_chunk(
        &mut self,
        stamp: Timestamp,
        _t_s: f64,
        state: &JointState<PIPER_ARM_JOINTS>,
        frame: Option<&RgbdFrame<'_>>,
    ) -> Result<Option<ArmChunk>, MissionError> {
        let mut out = self.take_due(stamp);
        if self.pending.is_none() {
            let frame = frame.ok_or_else(|| ActSourceError::Mismatch {
                key: "observation".to_owned(),
                reason: "no camera frame was given".into(),
            })?;
            let (chunk, wall_s) = self.infer(stamp, state, frame)?;
            let ready_at = stamp.saturating_add(self.latency(wall_s)?);
            self.pending = Some(Pending { ready_at, chunk });
            if out.is_none() {
                out = self.take_due(stamp);
            }
        }
        Ok(out)
    }

    fn needs_frames(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonav_policy::act::{CameraFeature, NormMode};

    fn config(state: usize, action: usize, cameras: &[(&str, usize, usize)]) -> ActConfig {
        ActConfig {
            state_dim: state,
            action_dim: action,
            env_state_dim: None,
            cameras: cameras
                .iter()
                .map(|&(key, height, width)| CameraFeature {
                    key: key.to_owned(),
                    height,
                    width,
                })
                .collect(),
            extra_outputs: Vec::new(),
            velocity_head: None,
            chunk_size: 10,
            dim_model: 32,
            n_heads: 4,
            dim_feedforward: 64,
            n_encoder_layers: 2,
            n_decoder_layers: 1,
            latent_dim: 8,
            norm_visual: NormMode::MeanStd,
            norm_state: NormMode::MinMax,
            norm_env: NormMode::Identity,
            norm_action: NormMode::MeanStd,
        }
    }

    fn mismatch_key(r: Result<impl core::fmt::Debug, ActSourceError>) -> String {
        match r {
            Err(ActSourceError::Mismatch { key, .. }) => key,
            other => panic!("expected a mismatch, got {other:?}"),
        }
    }

    #[test]
    fn six_or_seven_values_and_one_camera_fit_the_robot() {
        let front = [("observation.images.front", 60, 80)];
        check_robot_fit(&config(6, 6, &front)).unwrap();
        check_robot_fit(&config(7, 7, &front)).unwrap();
        assert_eq!(
            mismatch_key(check_robot_fit(&config(14, 6, &front))),
            STATE_KEY
        );
        assert_eq!(
            mismatch_key(check_robot_fit(&config(6, 14, &front))),
            ACTION_KEY
        );
        let two = [
            ("observation.images.front", 60, 80),
            ("observation.images.wrist", 60, 80),
        ];
        assert_eq!(
            mismatch_key(check_robot_fit(&config(6, 6, &two))),
            "observation.images.wrist"
        );
    }

    #[test]
    fn a_camera_of_another_aspect_ratio_is_refused_by_key() {
        let c = config(6, 6, &[("observation.images.front", 64, 96)]);
        assert_eq!(
            mismatch_key(fit_camera(&c, 160, 120)),
            "observation.images.front"
        );
        match fit_camera(&c, 160, 120) {
            Err(ActSourceError::Mismatch { reason, .. }) => {
                assert!(
                    reason.contains("3x64x96") && reason.contains("3:2"),
                    "{reason}"
                );
            }
            other => panic!("{other:?}"),
        }
        fit_camera(&c, 192, 128).unwrap();
        fit_camera(&c, 96, 64).unwrap();
    }

    #[test]
    fn a_thumbnail_checkpoint_needs_no_camera_input_and_the_thumbnails_size() {
        let mut c = config(7, 7, &[]);
        c.env_state_dim = Some(THUMBNAIL_LEN);
        check_robot_fit(&c).unwrap();
        assert!(fit_camera(&c, 160, 120).unwrap().is_none());
        assert_eq!(mismatch_key(fit_camera(&c, 15, 12)), ENVIRONMENT_STATE);
        c.env_state_dim = Some(6);
        assert_eq!(mismatch_key(check_robot_fit(&c)), ENVIRONMENT_STATE);
        // With a camera too, both are fed.
        let mut both = config(7, 7, &[("observation.images.front", 60, 80)]);
        both.env_state_dim = Some(THUMBNAIL_LEN);
        assert!(fit_camera(&both, 160, 120).unwrap().is_some());
    }

    #[test]
    fn options_are_validated() {
        let bad = ActSourceOptions {
            latency: InferenceLatency::Fixed(TimeDelta::from_millis(-1)),
            ..ActSourceOptions::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ActSourceError::Option {
                field: "latency",
                ..
            })
        ));
        let bad = ActSourceOptions {
            duration_s: f64::NAN,
            ..ActSourceOptions::default()
        };
        assert!(bad.validate().is_err());
        ActSourceOptions::default().validate().unwrap();
    }
}
