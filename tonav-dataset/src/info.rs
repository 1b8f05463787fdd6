//! `meta/info.json`: the dataset's features, rate and path templates.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::DatasetError;

/// The LeRobot dataset format version written and read.
pub const CODEBASE_VERSION: &str = "v3.0";

/// One feature (column) of the dataset, as `meta/info.json` declares it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureSpec {
    /// `"float32"`, `"float64"`, `"int64"`, `"image"`, `"video"`, `"string"`, ...
    pub dtype: String,
    /// Shape of one frame's value: `[n]` for vectors, `[1]` for scalars,
    /// `[height, width, channels]` for images.
    pub shape: Vec<usize>,
    /// Names of the entries (a list, a dict of lists, or null).
    #[serde(default)]
    pub names: Value,
    /// Any further keys (e.g. a video feature's `info`), kept as they are.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

impl FeatureSpec {
    /// A vector feature of `names.len()` entries of `dtype`.
    #[must_use]
    pub fn vector(dtype: &str, names: &[String]) -> Self {
        Self {
            dtype: dtype.to_owned(),
            shape: vec![names.len()],
            names: Value::from(names.to_vec()),
            extra: BTreeMap::new(),
        }
    }

    /// A scalar feature (shape `[1]`, no names).
    #[must_use]
    pub fn scalar(dtype: &str) -> Self {
        Self {
            dtype: dtype.to_owned(),
            shape: vec![1],
            names: Value::Null,
            extra: BTreeMap::new(),
        }
    }

    /// An RGB image feature of `height` x `width` pixels.
    #[must_use]
    pub fn image(width: u32, height: u32) -> Self {
        Self {
            dtype: "image".to_owned(),
            shape: vec![height as usize, width as usize, 3],
            names: Value::from(vec!["height", "width", "channels"]),
            extra: BTreeMap::new(),
        }
    }

    /// `true` for camera features (`image` or `video`).
    #[must_use]
    pub fn is_camera(&self) -> bool {
        self.dtype == "image" || self.dtype == "video"
    }
}

/// The content of `meta/info.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// Format version, [`CODEBASE_VERSION`].
    pub codebase_version: String,
    /// The robot, e.g. `"piper"`.
    #[serde(default)]
    pub robot_type: Option<String>,
    /// Episodes in the dataset.
    pub total_episodes: u64,
    /// Frames in the dataset.
    pub total_frames: u64,
    /// Distinct tasks.
    pub total_tasks: u64,
    /// Files per `chunk-NNN` folder.
    #[serde(default = "default_chunks_size")]
    pub chunks_size: u64,
    /// Target size of a data file, MB.
    #[serde(default = "default_data_mb")]
    pub data_files_size_in_mb: u64,
    /// Target size of a video file, MB.
    #[serde(default = "default_video_mb")]
    pub video_files_size_in_mb: u64,
    /// Recording rate, Hz (frames per second).
    pub fps: u32,
    /// Named splits, e.g. `"train": "0:10"`.
    #[serde(default)]
    pub splits: BTreeMap<String, String>,
    /// Template of data file paths.
    pub data_path: String,
    /// Template of video file paths (null without video features).
    #[serde(default)]
    pub video_path: Option<String>,
    /// Every feature, by name.
    pub features: BTreeMap<String, FeatureSpec>,
    /// Any further keys, kept as they are.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

fn default_chunks_size() -> u64 {
    1000
}
fn default_data_mb() -> u64 {
    100
}
fn default_video_mb() -> u64 {
    200
}

/// The features every LeRobot frame carries besides the recorded ones: its time and
/// indices.
pub(crate) const INDEX_FEATURES: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// LeRobot's data path template.
pub(crate) const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub(crate) const INFO_PATH: &str = "meta/info.json";
pub(crate) const STATS_PATH: &str = "meta/stats.json";
pub(crate) const TASKS_PATH: &str = "meta/tasks.parquet";
pub(crate) const EPISODES_PATH: &str = "meta/episodes/chunk-000/file-000.parquet";

impl DatasetInfo {
    /// Reads `meta/info.json` under `root` and checks the version and the indices.
    ///
    /// # Errors
    /// I/O, JSON, and [`DatasetError::Corrupt`] for another major version, fps 0, or
    /// a missing index feature.
    pub fn load(root: &Path) -> Result<Self, DatasetError> {
        let path = root.join(INFO_PATH);
        let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
        let info: Self = serde_json::from_str(&text).map_err(|source| DatasetError::Json {
            path: path.clone(),
            source,
        })?;
        if !info.codebase_version.starts_with("v3.") {
            return Err(DatasetError::corrupt(
                &path,
                "codebase_version",
                format!("{} is not {CODEBASE_VERSION}", info.codebase_version),
            ));
        }
        if info.fps == 0 {
            return Err(DatasetError::corrupt(&path, "fps", "must be positive"));
        }
        for key in INDEX_FEATURES {
            if !info.features.contains_key(key) {
                return Err(DatasetError::corrupt(
                    &path,
                    "features",
                    format!("no `{key}`"),
                ));
            }
        }
        Ok(info)
    }

    /// The data file of `(chunk, file)`, relative to the root.
    #[must_use]
    pub fn data_file(&self, chunk_index: u64, file_index: u64) -> String {
        fill(&self.data_path, chunk_index, file_index)
    }
}

/// Fills LeRobot's `{chunk_index:03d}` / `{file_index:03d}` template fields.
pub(crate) fn fill(template: &str, chunk_index: u64, file_index: u64) -> String {
    template
        .replace("{chunk_index:03d}", &format!("{chunk_index:03}"))
        .replace("{file_index:03d}", &format!("{file_index:03}"))
}
