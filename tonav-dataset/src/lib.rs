//! Demonstration datasets in the LeRobot v3.0 layout.
//!
//! [`DatasetWriter`] records teleoperated episodes so that LeRobot's own loader
//! (`lerobot.datasets.LeRobotDataset`) reads them; [`Dataset`] reads the same layout back,
//! and also datasets written by LeRobot itself (their parquet tables; video features are
//! reported as [`FeatureValue::Video`] references, not decoded). [`velocity_labels`]
//! computes the training velocity labels: finite differences of the *reached* follower
//! positions (`observation.state`) at the recording rate.
//!
//! # Layout written
//! ```text
//! meta/info.json                          codebase_version "v3.0", fps, features, path templates
//! meta/stats.json                         min / max / mean / std / count per feature
//! meta/tasks.parquet                      task (string), task_index (int64)
//! meta/episodes/chunk-000/file-000.parquet  one row per episode
//! data/chunk-000/file-NNN.parquet         one file per episode (file index = episode index
//!                                         modulo chunks_size), one row group
//! ```
//! Frame columns: `observation.state` (follower reached joint positions, rad, gripper m),
//! `action` (master command, same units), `action.velocity` (master velocity reference,
//! rad/s, m/s), optionally one image column per camera, `timestamp` (s since the episode
//! start, float32), `frame_index`, `episode_index`, `index`, `task_index` (int64).
//!
//! **Images are an `image` feature (PNG bytes inside the parquet table)**, the layout
//! LeRobot uses when it records without a video encoder: TONAV has no video encoder
//! in pure Rust, and lossless PNG keeps the frames bit-exact for tests. Convert to a video
//! dataset with LeRobot's tools if size matters.
//!
//! # Crash safety
//! Every file is written under a temporary name (`*.tmp`, which LeRobot's `*.parquet`
//! globs do not match) and renamed into place; the episode table is renamed last, and it
//! is what makes an episode exist. An interrupted recording therefore loses at most the
//! episode in progress. [`DatasetWriter::open`] resumes a dataset and removes what an
//! interruption left behind (temporary files, a data file no episode refers to).
//!
//! ```
//! use tonav_dataset::{Dataset, DatasetSpec, DatasetWriter, Frame};
//! let dir = std::env::temp_dir().join(format!("tonav-doc-{}", std::process::id()));
//! # let _ = std::fs::remove_dir_all(&dir);
//! let spec = DatasetSpec::piper_arm(30, None);
//! let mut writer = DatasetWriter::create(&dir, spec)?;
//! writer.start_episode("close the drawer")?;
//! for k in 0..3 {
//!     let q = vec![0.1 * k as f32; 7];
//!     writer.add_frame(Frame::new(k as f64 / 30.0, q.clone(), q, vec![0.0; 7]))?;
//! }
//! writer.finish_episode()?;
//! let dataset = Dataset::open(&dir)?;
//! assert_eq!(dataset.info().total_frames, 3);
//! let episode = dataset.read_episode(0)?;
//! assert_eq!(episode.task, "close the drawer");
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), tonav_dataset::DatasetError>(())
//! ```

mod image;
mod info;
mod reader;
mod stats;
mod table;
mod writer;

pub use image::{EncodedImage, RgbFrame};
pub use info::{CODEBASE_VERSION, DatasetInfo, FeatureSpec};
pub use reader::{
    Dataset, DatasetSummary, Episode, EpisodeMeta, FeatureValue, RecordedFrame, velocity_labels,
};
pub use stats::FeatureStats;
pub use writer::{DatasetSpec, DatasetWriter, EpisodeSummary, Frame};

use std::path::PathBuf;

pub use tonav_policy::features::{ACTION, ACTION_VELOCITY, ENVIRONMENT_STATE, STATE};

/// What went wrong reading or writing a dataset. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// An operating-system error on a file.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A parquet file could not be written or read.
    #[error("{path}: parquet: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The error.
        source: parquet::errors::ParquetError,
    },
    /// A JSON file could not be parsed or written.
    #[error("{path}: json: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The error.
        source: serde_json::Error,
    },
    /// A file's content is not what the layout says.
    #[error("{path}: field `{field}`: {what}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The column or key.
        field: String,
        /// What was wrong.
        what: String,
    },
    /// A frame or episode given to the writer is not valid.
    #[error("invalid {field}: {what}")]
    InvalidInput {
        /// The frame field or argument.
        field: &'static str,
        /// What was wrong.
        what: String,
    },
    /// `create` on a folder that already holds a dataset.
    #[error("{0}: a dataset already exists here (open it to append)")]
    AlreadyExists(PathBuf),
    /// An episode index that the dataset does not have.
    #[error("episode {index} does not exist (the dataset has {count})")]
    NoSuchEpisode {
        /// The index asked for.
        index: usize,
        /// Episodes in the dataset.
        count: usize,
    },
    /// A PNG image could not be encoded or decoded.
    #[error("{what}: png: {message}")]
    Png {
        /// Which image.
        what: String,
        /// The codec's message.
        message: String,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn corrupt(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        what: impl Into<String>,
    ) -> Self {
        Self::Corrupt {
            path: path.into(),
            field: field.into(),
            what: what.into(),
        }
    }
}
