//! Reading LeRobot v3.0 datasets (written by TONAV or by LeRobot).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::info::{DatasetInfo, INDEX_FEATURES, STATS_PATH, TASKS_PATH};
use super::stats::FeatureStats;
use super::table::{as_f64, as_f64_list, as_i64, as_image, as_str, field, read_rows};
use super::{ACTION, ACTION_VELOCITY, DatasetError, EncodedImage, STATE};

/// What [`Dataset::verify`] read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DatasetSummary {
    /// Episodes read.
    pub episodes: usize,
    /// Frames read, over all episodes.
    pub frames: usize,
    /// Images decoded, over all frames and cameras.
    pub images: usize,
}

/// One row of `meta/episodes/...parquet`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EpisodeMeta {
    /// The episode's index.
    pub episode_index: u64,
    /// Its tasks (natural-language instructions).
    pub tasks: Vec<String>,
    /// Frames in it.
    pub length: u64,
    /// Data file chunk.
    pub data_chunk_index: u64,
    /// Data file index within the chunk.
    pub data_file_index: u64,
    /// Global index of its first frame.
    pub dataset_from_index: u64,
    /// One past the global index of its last frame.
    pub dataset_to_index: u64,
    /// Chunk of the episode-table file holding this row.
    pub meta_chunk_index: u64,
    /// File of the episode-table file holding this row.
    pub meta_file_index: u64,
}

/// The value of one feature in one frame.
#[derive(Clone, Debug, PartialEq)]
pub enum FeatureValue {
    /// A scalar (shape `[1]`).
    Scalar(f64),
    /// A vector or a flattened array (row-major).
    Vector(Vec<f64>),
    /// A string.
    Text(String),
    /// An image stored in the table.
    Image(EncodedImage),
    /// A video feature: the frame lives in an MP4 file at `timestamp_s` of the episode
    /// (not decoded here).
    Video {
        /// The video file, relative to the root.
        path: String,
        /// The frame's timestamp, s.
        timestamp_s: f64,
    },
}

/// One frame read back.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedFrame {
    /// `timestamp`, s since the episode start.
    pub timestamp_s: f64,
    /// `frame_index` within the episode.
    pub frame_index: u64,
    /// `episode_index`.
    pub episode_index: u64,
    /// `index` in the whole dataset.
    pub index: u64,
    /// `task_index`.
    pub task_index: u64,
    /// Every other feature, by name.
    pub values: BTreeMap<String, FeatureValue>,
}

impl RecordedFrame {
    /// A vector feature.
    #[must_use]
    pub fn vector(&self, key: &str) -> Option<&[f64]> {
        match self.values.get(key)? {
            FeatureValue::Vector(v) => Some(v),
            _ => None,
        }
    }

    /// `observation.state`: the follower's reached joint positions, rad (gripper m).
    #[must_use]
    pub fn state(&self) -> Option<&[f64]> {
        self.vector(STATE)
    }

    /// `action`: the master's command, rad (gripper m).
    #[must_use]
    pub fn action(&self) -> Option<&[f64]> {
        self.vector(ACTION)
    }

    /// `action.velocity`: the master's velocity reference, rad/s (gripper m/s).
    #[must_use]
    pub fn action_velocity(&self) -> Option<&[f64]> {
        self.vector(ACTION_VELOCITY)
    }

    /// An image feature stored in the table.
    #[must_use]
    pub fn image(&self, key: &str) -> Option<&EncodedImage> {
        match self.values.get(key)? {
            FeatureValue::Image(i) => Some(i),
            _ => None,
        }
    }
}

/// One episode read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Its index.
    pub index: u64,
    /// Its (first) task.
    pub task: String,
    /// Its frames, in order.
    pub frames: Vec<RecordedFrame>,
}

/// A LeRobot v3.0 dataset opened for reading.
#[derive(Clone, Debug)]
pub struct Dataset {
    root: PathBuf,
    info: DatasetInfo,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
    stats: BTreeMap<String, FeatureStats>,
}

impl Dataset {
    /// Opens the dataset under `root`: `meta/info.json`, `meta/tasks.parquet`, every
    /// `meta/episodes/*/*.parquet` and `meta/stats.json` (if present).
    ///
    /// # Errors
    /// I/O, JSON and parquet errors; [`DatasetError::Corrupt`] naming the file and field
    /// for missing columns, wrong types, or episodes that are not numbered `0..n`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self, DatasetError> {
        let root = root.as_ref().to_path_buf();
        let info = DatasetInfo::load(&root)?;
        let tasks = read_tasks(&root.join(TASKS_PATH), info.total_tasks)?;
        let mut episodes = Vec::new();
        let meta_dir = root.join("meta/episodes");
        let mut files = Vec::new();
        if let Ok(chunks) = std::fs::read_dir(&meta_dir) {
            for c in chunks.flatten() {
                if let Ok(fs) = std::fs::read_dir(c.path()) {
                    files.extend(
                        fs.flatten()
                            .map(|f| f.path())
                            .filter(|p| p.extension().is_some_and(|x| x == "parquet")),
                    );
                }
            }
        }
        files.sort();
        for file in &files {
            for row in read_rows(file)? {
                let int = |name: &str| -> Result<u64, DatasetError> {
                    field(&row, name)
                        .and_then(as_i64)
                        .and_then(|v| u64::try_from(v).ok())
                        .ok_or_else(|| {
                            DatasetError::corrupt(
                                file,
                                name,
                                "missing or not a non-negative integer",
                            )
                        })
                };
                let tasks_of = match field(&row, "tasks") {
                    Some(parquet::record::Field::ListInternal(l)) => l
                        .elements()
                        .iter()
                        .map(as_str)
                        .collect::<Option<Vec<_>>>()
                        .ok_or_else(|| DatasetError::corrupt(file, "tasks", "not strings"))?,
                    _ => {
                        return Err(DatasetError::corrupt(
                            file,
                            "tasks",
                            "missing or not a list",
                        ));
                    }
                };
                episodes.push(EpisodeMeta {
                    episode_index: int("episode_index")?,
                    tasks: tasks_of,
                    length: int("length")?,
                    data_chunk_index: int("data/chunk_index")?,
                    data_file_index: int("data/file_index")?,
                    dataset_from_index: int("dataset_from_index")?,
                    dataset_to_index: int("dataset_to_index")?,
                    meta_chunk_index: int("meta/episodes/chunk_index")?,
                    meta_file_index: int("meta/episodes/file_index")?,
                });
            }
        }
        episodes.sort_by_key(|e| e.episode_index);
        let first = files.first().cloned().unwrap_or(meta_dir);
        for (i, e) in episodes.iter().enumerate() {
            if e.episode_index != i as u64 {
                return Err(DatasetError::corrupt(
                    &first,
                    "episode_index",
                    format!(
                        "episodes are not numbered 0..n (found {} at {i})",
                        e.episode_index
                    ),
                ));
            }
            if e.dataset_to_index.checked_sub(e.dataset_from_index) != Some(e.length) {
                return Err(DatasetError::corrupt(
                    &first,
                    "dataset_to_index",
                    format!("episode {i}: from/to indices disagree with its length"),
                ));
            }
        }
        let stats = read_stats(&root.join(STATS_PATH))?;
        Ok(Self {
            root,
            info,
            tasks,
            episodes,
            stats,
        })
    }

    /// The folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `meta/info.json`.
    #[must_use]
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// Tasks, by task index.
    #[must_use]
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    /// The episode table.
    #[must_use]
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// `meta/stats.json`, by feature (empty if the file is missing).
    #[must_use]
    pub fn stats(&self) -> &BTreeMap<String, FeatureStats> {
        &self.stats
    }

    /// Reads the whole dataset as a trainer would: every episode, its velocity labels
    /// and every image decoded. Stops at the first error. Use it to check a dataset
    /// before training on it.
    ///
    /// # Errors
    /// As [`Dataset::read_episode`], [`velocity_labels`] and [`EncodedImage::decode_png`].
    pub fn verify(&self) -> Result<DatasetSummary, DatasetError> {
        let mut summary = DatasetSummary::default();
        for i in 0..self.episodes.len() {
            let episode = self.read_episode(i)?;
            velocity_labels(&episode, self.info.fps)?;
            for frame in &episode.frames {
                for value in frame.values.values() {
                    if let FeatureValue::Image(image) = value {
                        image.decode_png()?;
                        summary.images += 1;
                    }
                }
            }
            summary.episodes += 1;
            summary.frames += episode.frames.len();
        }
        Ok(summary)
    }

    /// Reads one episode's frames from its data file.
    ///
    /// # Errors
    /// [`DatasetError::NoSuchEpisode`]; I/O and parquet errors; [`DatasetError::Corrupt`]
    /// naming the data file and column when a value has the wrong type or length, or the
    /// frames do not match the episode table.
    pub fn read_episode(&self, index: usize) -> Result<Episode, DatasetError> {
        let meta = self
            .episodes
            .get(index)
            .ok_or(DatasetError::NoSuchEpisode {
                index,
                count: self.episodes.len(),
            })?;
        let rel = self
            .info
            .data_file(meta.data_chunk_index, meta.data_file_index);
        let path = self.root.join(&rel);
        let mut frames = Vec::new();
        for row in read_rows(&path)? {
            let int = |name: &str| -> Result<u64, DatasetError> {
                field(&row, name)
                    .and_then(as_i64)
                    .and_then(|v| u64::try_from(v).ok())
                    .ok_or_else(|| DatasetError::corrupt(&path, name, "missing or not an integer"))
            };
            if int("episode_index")? != meta.episode_index {
                continue;
            }
            let timestamp_s = field(&row, "timestamp").and_then(as_f64).ok_or_else(|| {
                DatasetError::corrupt(&path, "timestamp", "missing or not a number")
            })?;
            let mut values = BTreeMap::new();
            for (key, spec) in &self.info.features {
                if INDEX_FEATURES.contains(&key.as_str()) {
                    continue;
                }
                let bad = |what: &str| DatasetError::corrupt(&path, key.as_str(), what);
                if spec.dtype == "video" {
                    let video = self.info.video_path.clone().unwrap_or_default();
                    values.insert(
                        key.clone(),
                        FeatureValue::Video {
                            path: super::info::fill(
                                &video.replace("{video_key}", key),
                                meta.data_chunk_index,
                                meta.data_file_index,
                            ),
                            timestamp_s,
                        },
                    );
                    continue;
                }
                let Some(f) = field(&row, key) else {
                    return Err(bad("column missing"));
                };
                let value = if spec.dtype == "image" {
                    FeatureValue::Image(as_image(f).ok_or_else(|| bad("not an image struct"))?)
                } else if spec.dtype == "string" {
                    FeatureValue::Text(as_str(f).ok_or_else(|| bad("not a string"))?)
                } else if spec.shape == [1] && !matches!(f, parquet::record::Field::ListInternal(_))
                {
                    FeatureValue::Scalar(as_f64(f).ok_or_else(|| bad("not a number"))?)
                } else {
                    let mut v = Vec::new();
                    as_f64_list(f, &mut v).ok_or_else(|| bad("not a list of numbers"))?;
                    let expected: usize = spec.shape.iter().product();
                    if v.len() != expected {
                        return Err(bad(&format!(
                            "{} entries, the feature's shape {:?} needs {expected}",
                            v.len(),
                            spec.shape
                        )));
                    }
                    FeatureValue::Vector(v)
                };
                values.insert(key.clone(), value);
            }
            frames.push(RecordedFrame {
                timestamp_s,
                frame_index: int("frame_index")?,
                episode_index: meta.episode_index,
                index: int("index")?,
                task_index: int("task_index")?,
                values,
            });
        }
        frames.sort_by_key(|f| f.frame_index);
        if frames.len() as u64 != meta.length {
            return Err(DatasetError::corrupt(
                &path,
                "episode_index",
                format!(
                    "episode {index} has {} frames, the episode table says {}",
                    frames.len(),
                    meta.length
                ),
            ));
        }
        for (k, f) in frames.iter().enumerate() {
            if f.frame_index != k as u64 || f.index != meta.dataset_from_index + k as u64 {
                return Err(DatasetError::corrupt(
                    &path,
                    "frame_index",
                    format!(
                        "episode {index}: frame {k} has frame_index {} / index {}",
                        f.frame_index, f.index
                    ),
                ));
            }
        }
        let task = meta.tasks.first().cloned().unwrap_or_default();
        Ok(Episode {
            index: meta.episode_index,
            task,
            frames,
        })
    }
}

fn read_tasks(path: &Path, expected: u64) -> Result<Vec<String>, DatasetError> {
    if expected == 0 && !path.exists() {
        return Ok(Vec::new());
    }
    let mut tasks: Vec<(u64, String)> = Vec::new();
    for row in read_rows(path)? {
        let index = field(&row, "task_index")
            .and_then(as_i64)
            .and_then(|v| u64::try_from(v).ok())
            .ok_or_else(|| {
                DatasetError::corrupt(path, "task_index", "missing or not an integer")
            })?;
        let name = ["task", "__index_level_0__"]
            .iter()
            .find_map(|k| field(&row, k).and_then(as_str))
            .ok_or_else(|| DatasetError::corrupt(path, "task", "missing or not a string"))?;
        tasks.push((index, name));
    }
    tasks.sort();
    for (i, (k, _)) in tasks.iter().enumerate() {
        if *k != i as u64 {
            return Err(DatasetError::corrupt(
                path,
                "task_index",
                "tasks are not numbered 0..n",
            ));
        }
    }
    Ok(tasks.into_iter().map(|(_, t)| t).collect())
}

fn read_stats(path: &Path) -> Result<BTreeMap<String, FeatureStats>, DatasetError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(BTreeMap::new());
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|source| DatasetError::Json {
            path: path.to_path_buf(),
            source,
        })?;
    let mut out = BTreeMap::new();
    if let Some(map) = v.as_object() {
        for (k, s) in map {
            let stats = FeatureStats::from_json(s).ok_or_else(|| {
                DatasetError::corrupt(path, k.as_str(), "not min/max/mean/std/count")
            })?;
            out.insert(k.clone(), stats);
        }
    }
    Ok(out)
}

/// Velocity labels for training, rad/s (gripper m/s), one per frame: the recorded
/// `action.velocity` (the master's velocity, what `tonav teleop --record` writes) where
/// the dataset has that feature, else [`tonav_policy::losses::velocity_labels`] of the recorded
/// `action` at the recording rate (forward differences, the last frame repeating the
/// previous label). The training plugin (`python/lerobot_policy_act_velocity`) uses the
/// same rule.
///
/// # Errors
/// [`DatasetError::InvalidInput`] if a frame lacks `action` (or has `action.velocity`
/// while another frame has none), the lengths differ, or `fps` is zero.
pub fn velocity_labels(episode: &Episode, fps: u32) -> Result<Vec<Vec<f64>>, DatasetError> {
    if fps == 0 {
        return Err(DatasetError::InvalidInput {
            field: "fps",
            what: "zero".to_owned(),
        });
    }
    let rows = |field: &'static str, get: fn(&RecordedFrame) -> Option<&[f64]>| {
        let rows = episode
            .frames
            .iter()
            .map(get)
            .collect::<Option<Vec<_>>>()
            .ok_or(DatasetError::InvalidInput {
                field,
                what: format!("a frame of episode {} has none", episode.index),
            })?;
        let dims = rows.first().map_or(0, |r| r.len());
        if rows.iter().any(|r| r.len() != dims) {
            return Err(DatasetError::InvalidInput {
                field,
                what: "frames have different lengths".to_owned(),
            });
        }
        Ok((rows, dims))
    };
    if episode.frames.iter().any(|f| f.action_velocity().is_some()) {
        let (rows, _) = rows(ACTION_VELOCITY, RecordedFrame::action_velocity)?;
        return Ok(rows.into_iter().map(<[f64]>::to_vec).collect());
    }
    let (rows, dims) = rows(ACTION, RecordedFrame::action)?;
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let flat: Vec<f64> = rows.concat();
    let mut out = vec![0.0; flat.len()];
    tonav_policy::losses::velocity_labels(&flat, dims, 1.0 / f64::from(fps), &mut out).map_err(
        |e| DatasetError::InvalidInput {
            field: ACTION,
            what: e.to_string(),
        },
    )?;
    Ok(out.chunks_exact(dims.max(1)).map(<[f64]>::to_vec).collect())
}
