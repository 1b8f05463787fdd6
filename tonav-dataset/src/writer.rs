//! Recording episodes into a LeRobot v3.0 dataset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use super::info::{
    CODEBASE_VERSION, DATA_PATH, DatasetInfo, EPISODES_PATH, FeatureSpec, INDEX_FEATURES,
    INFO_PATH, STATS_PATH, TASKS_PATH,
};
use super::reader::{Dataset, EpisodeMeta, FeatureValue};
use super::stats::{FeatureStats, StatsAccumulator};
use super::table::{Column, replace_file, write_table};
use super::{
    ACTION, ACTION_VELOCITY, DatasetError, ENVIRONMENT_STATE, EncodedImage, RgbFrame, STATE,
};

/// What a new dataset records.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetSpec {
    /// Recording rate, Hz (the paper: 30).
    pub fps: u32,
    /// The robot, written as `robot_type`.
    pub robot_type: String,
    /// Names of the state / action entries (joints in rad, a gripper in m).
    pub joint_names: Vec<String>,
    /// The camera feature's name and size `(key, width, height)`, px; `None` records no
    /// images.
    pub camera: Option<(String, u32, u32)>,
    /// The names of the `observation.environment_state` vector's entries (float32), or
    /// `None` to record none (the default). tonav records the camera's RGB-D thumbnail
    /// there (`tonav_policy::thumbnail`).
    pub environment_state: Option<Vec<String>>,
    /// Further keys of `meta/info.json` (kept as they are, LeRobot ignores them), e.g.
    /// how the demonstrations were recorded. Default none.
    pub extra: BTreeMap<String, serde_json::Value>,
}

impl DatasetSpec {
    /// The Piper arm: `joint_1` ... `joint_6` (rad) and `gripper` (m), and optionally
    /// one camera `observation.images.front` of `(width, height)` px.
    #[must_use]
    pub fn piper_arm(fps: u32, camera: Option<(u32, u32)>) -> Self {
        let mut joint_names: Vec<String> = (1..=6).map(|i| format!("joint_{i}")).collect();
        joint_names.push("gripper".to_owned());
        Self {
            fps,
            robot_type: "piper".to_owned(),
            joint_names,
            camera: camera.map(|(w, h)| ("observation.images.front".to_owned(), w, h)),
            environment_state: None,
            extra: BTreeMap::new(),
        }
    }

    fn info(&self) -> DatasetInfo {
        let mut features = BTreeMap::new();
        for key in [STATE, ACTION, ACTION_VELOCITY] {
            features.insert(
                key.to_owned(),
                FeatureSpec::vector("float32", &self.joint_names),
            );
        }
        if let Some((key, w, h)) = &self.camera {
            features.insert(key.clone(), FeatureSpec::image(*w, *h));
        }
        if let Some(names) = &self.environment_state {
            features.insert(
                ENVIRONMENT_STATE.to_owned(),
                FeatureSpec::vector("float32", names),
            );
        }
        features.insert("timestamp".to_owned(), FeatureSpec::scalar("float32"));
        for key in ["frame_index", "episode_index", "index", "task_index"] {
            features.insert(key.to_owned(), FeatureSpec::scalar("int64"));
        }
        DatasetInfo {
            codebase_version: CODEBASE_VERSION.to_owned(),
            robot_type: Some(self.robot_type.clone()),
            total_episodes: 0,
            total_frames: 0,
            total_tasks: 0,
            chunks_size: 1000,
            data_files_size_in_mb: 100,
            video_files_size_in_mb: 200,
            fps: self.fps,
            splits: BTreeMap::new(),
            data_path: DATA_PATH.to_owned(),
            video_path: None,
            features,
            extra: self.extra.clone(),
        }
    }
}

/// One recorded frame, as the recorder hands it to [`DatasetWriter::add_frame`].
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Time since the episode's start, s (strictly increasing within an episode).
    pub timestamp_s: f64,
    /// Follower reached joint positions, rad (gripper m): `observation.state`.
    pub state: Vec<f32>,
    /// Master command, rad (gripper m): `action`.
    pub action: Vec<f32>,
    /// Master velocity reference, rad/s (gripper m/s): `action.velocity`.
    pub action_velocity: Vec<f32>,
    /// The camera image, if the dataset has a camera.
    pub image: Option<RgbFrame>,
    /// `observation.environment_state`, if the dataset has one.
    pub environment_state: Option<Vec<f32>>,
}

impl Frame {
    /// A frame without an image.
    #[must_use]
    pub fn new(
        timestamp_s: f64,
        state: Vec<f32>,
        action: Vec<f32>,
        action_velocity: Vec<f32>,
    ) -> Self {
        Self {
            timestamp_s,
            state,
            action,
            action_velocity,
            image: None,
            environment_state: None,
        }
    }

    /// The same frame with a camera image.
    #[must_use]
    pub fn with_image(mut self, image: RgbFrame) -> Self {
        self.image = Some(image);
        self
    }
}

/// What [`DatasetWriter::finish_episode`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EpisodeSummary {
    /// The episode's index.
    pub episode_index: u64,
    /// Frames in it.
    pub length: u64,
    /// Its data file.
    pub data_file: PathBuf,
    /// Size of the data file, bytes.
    pub bytes: u64,
}

#[derive(Debug, Default)]
struct EpisodeBuffer {
    task: String,
    timestamps: Vec<f32>,
    last_timestamp_s: Option<f64>,
    state: Vec<f32>,
    action: Vec<f32>,
    velocity: Vec<f32>,
    environment_state: Vec<f32>,
    images: Vec<EncodedImage>,
    stats: BTreeMap<String, StatsAccumulator>,
}

/// Writes episodes into a LeRobot v3.0 dataset folder (see the module docs for the
/// layout and the crash-safety rules).
///
/// Frames of the episode in progress stay in memory (a 160 x 120 PNG is about 20 kB);
/// [`DatasetWriter::finish_episode`] writes them out. Dropping the writer mid-episode
/// discards that episode and leaves the rest intact.
#[derive(Debug)]
pub struct DatasetWriter {
    root: PathBuf,
    info: DatasetInfo,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
    stats: BTreeMap<String, StatsAccumulator>,
    current: Option<EpisodeBuffer>,
}

impl DatasetWriter {
    /// Creates an empty dataset under `root` (the folder may exist but must hold no
    /// dataset).
    ///
    /// # Errors
    /// [`DatasetError::AlreadyExists`], [`DatasetError::InvalidInput`] for fps 0, no
    /// joints or a zero-sized camera, I/O errors.
    pub fn create(root: impl AsRef<Path>, spec: DatasetSpec) -> Result<Self, DatasetError> {
        let root = root.as_ref().to_path_buf();
        if root.join(INFO_PATH).exists() {
            return Err(DatasetError::AlreadyExists(root));
        }
        if spec.fps == 0 || spec.joint_names.is_empty() {
            return Err(DatasetError::InvalidInput {
                field: "spec",
                what: "fps and the joint list must not be zero / empty".to_owned(),
            });
        }
        if let Some((_, w, h)) = &spec.camera
            && (*w == 0 || *h == 0)
        {
            return Err(DatasetError::InvalidInput {
                field: "spec.camera",
                what: format!("{w}x{h} px"),
            });
        }
        let mut writer = Self {
            root,
            info: spec.info(),
            tasks: Vec::new(),
            episodes: Vec::new(),
            stats: BTreeMap::new(),
            current: None,
        };
        writer.write_meta()?;
        Ok(writer)
    }

    /// Opens an existing dataset to append episodes, repairing what an interrupted
    /// recording left: temporary files and data files no episode refers to are removed,
    /// and `info.json` / `stats.json` are rebuilt from the episode table when they lag
    /// behind it.
    ///
    /// # Errors
    /// As [`Dataset::open`]; I/O errors while repairing.
    pub fn open(root: impl AsRef<Path>) -> Result<Self, DatasetError> {
        let root = root.as_ref().to_path_buf();
        remove_temporaries(&root)?;
        let dataset = Dataset::open(&root)?;
        let referenced: Vec<PathBuf> = dataset
            .episodes()
            .iter()
            .map(|e| {
                root.join(
                    dataset
                        .info()
                        .data_file(e.data_chunk_index, e.data_file_index),
                )
            })
            .collect();
        for file in parquet_files(&root.join("data"))? {
            if !referenced.contains(&file) {
                std::fs::remove_file(&file).map_err(|e| DatasetError::io(&file, e))?;
            }
        }
        let info = dataset.info().clone();
        let frames: u64 = dataset.episodes().iter().map(|e| e.length).sum();
        let stored = dataset.stats().clone();
        let mut stats = BTreeMap::new();
        let consistent = info.total_episodes == dataset.episodes().len() as u64
            && info.total_frames == frames
            && stored
                .get(STATE)
                .is_some_and(|s| s.count == frames || frames == 0);
        if consistent {
            for (key, s) in &stored {
                let per_frame = info
                    .features
                    .get(key)
                    .filter(|f| f.is_camera())
                    .map_or(1.0, |f| (f.shape.iter().take(2).product::<usize>()) as f64);
                stats.insert(key.clone(), StatsAccumulator::from_stats(s, per_frame));
            }
        } else {
            for e in dataset.episodes() {
                let episode = dataset.read_episode(e.episode_index as usize)?;
                for frame in &episode.frames {
                    for (key, value) in &frame.values {
                        match value {
                            FeatureValue::Vector(v) => {
                                stats.entry(key.clone()).or_default().push(v);
                            }
                            FeatureValue::Image(img) => {
                                if let Ok(rgb) = img.decode_png() {
                                    stats.entry(key.clone()).or_default().push_rgb(&rgb.data);
                                }
                            }
                            _ => {}
                        }
                    }
                }
            }
        }
        let mut writer = Self {
            info,
            tasks: dataset.tasks().to_vec(),
            episodes: dataset.episodes().to_vec(),
            stats,
            current: None,
            root,
        };
        if !consistent {
            writer.write_meta()?;
        }
        Ok(writer)
    }

    /// The dataset's metadata as last written.
    #[must_use]
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// The dataset folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Episodes completed so far.
    #[must_use]
    pub fn episode_count(&self) -> usize {
        self.episodes.len()
    }

    /// Frames buffered in the episode in progress.
    #[must_use]
    pub fn buffered_frames(&self) -> usize {
        self.current.as_ref().map_or(0, |c| c.timestamps.len())
    }

    /// Starts an episode of `task` (a natural-language instruction), discarding an
    /// unfinished one.
    ///
    /// # Errors
    /// [`DatasetError::InvalidInput`] for an empty task.
    pub fn start_episode(&mut self, task: &str) -> Result<(), DatasetError> {
        if task.trim().is_empty() {
            return Err(DatasetError::InvalidInput {
                field: "task",
                what: "empty".to_owned(),
            });
        }
        self.current = Some(EpisodeBuffer {
            task: task.to_owned(),
            ..EpisodeBuffer::default()
        });
        Ok(())
    }

    /// Discards the episode in progress.
    pub fn discard_episode(&mut self) {
        self.current = None;
    }

    /// Appends a frame to the episode in progress (encoding its image as PNG).
    ///
    /// # Errors
    /// [`DatasetError::InvalidInput`] without an episode, for vectors of the wrong
    /// length or with non-finite entries, a timestamp that is not finite, negative or not
    /// after the previous one, an image of the wrong size or a missing / unexpected
    /// image.
    pub fn add_frame(&mut self, frame: Frame) -> Result<(), DatasetError> {
        let dims = self.info.features.get(STATE).map_or(0, |f| f.shape[0]);
        let env_dims = self.environment_state_dims();
        let camera = self.camera();
        let Some(buf) = self.current.as_mut() else {
            return Err(DatasetError::InvalidInput {
                field: "frame",
                what: "no episode started".to_owned(),
            });
        };
        let t = frame.timestamp_s;
        if !(t.is_finite() && t >= 0.0 && buf.last_timestamp_s.is_none_or(|p| t > p)) {
            return Err(DatasetError::InvalidInput {
                field: "timestamp_s",
                what: format!("{t} is not finite, >= 0 and after the previous frame"),
            });
        }
        for (field, v) in [
            ("state", &frame.state),
            ("action", &frame.action),
            ("action_velocity", &frame.action_velocity),
        ] {
            if v.len() != dims || !v.iter().all(|x| x.is_finite()) {
                return Err(DatasetError::InvalidInput {
                    field,
                    what: format!("needs {dims} finite entries, got {v:?}"),
                });
            }
        }
        match (env_dims, &frame.environment_state) {
            (None, None) => {}
            (Some(n), Some(v)) if v.len() == n && v.iter().all(|x| x.is_finite()) => {}
            (Some(n), v) => {
                return Err(DatasetError::InvalidInput {
                    field: "environment_state",
                    what: format!("needs {n} finite entries, got {v:?}"),
                });
            }
            (None, Some(_)) => {
                return Err(DatasetError::InvalidInput {
                    field: "environment_state",
                    what: "the dataset has no environment state".to_owned(),
                });
            }
        }
        let image = match (&camera, frame.image) {
            (None, None) => None,
            (Some((key, w, h)), Some(img)) => {
                if (img.width, img.height) != (*w, *h) {
                    return Err(DatasetError::InvalidInput {
                        field: "image",
                        what: format!("{}x{} px, the dataset has {w}x{h}", img.width, img.height),
                    });
                }
                Some((key.clone(), img))
            }
            (Some(_), None) => {
                return Err(DatasetError::InvalidInput {
                    field: "image",
                    what: "the dataset has a camera; the frame has no image".to_owned(),
                });
            }
            (None, Some(_)) => {
                return Err(DatasetError::InvalidInput {
                    field: "image",
                    what: "the dataset has no camera".to_owned(),
                });
            }
        };
        if let Some((key, img)) = image {
            buf.images.push(img.to_png()?);
            buf.stats.entry(key).or_default().push_rgb(&img.data);
        }
        for (key, v) in [
            (STATE, &frame.state),
            (ACTION, &frame.action),
            (ACTION_VELOCITY, &frame.action_velocity),
        ] {
            let wide: Vec<f64> = v.iter().map(|x| f64::from(*x)).collect();
            buf.stats.entry(key.to_owned()).or_default().push(&wide);
        }
        if let Some(v) = &frame.environment_state {
            let wide: Vec<f64> = v.iter().map(|x| f64::from(*x)).collect();
            buf.stats
                .entry(ENVIRONMENT_STATE.to_owned())
                .or_default()
                .push(&wide);
            buf.environment_state.extend_from_slice(v);
        }
        buf.last_timestamp_s = Some(t);
        buf.timestamps.push(t as f32);
        buf.state.extend_from_slice(&frame.state);
        buf.action.extend_from_slice(&frame.action);
        buf.velocity.extend_from_slice(&frame.action_velocity);
        Ok(())
    }

    fn environment_state_dims(&self) -> Option<usize> {
        self.info
            .features
            .get(ENVIRONMENT_STATE)
            .and_then(|f| f.shape.first().copied())
    }

    fn camera(&self) -> Option<(String, u32, u32)> {
        self.info
            .features
            .iter()
            .find(|(_, f)| f.dtype == "image")
            .and_then(|(k, f)| {
                let h = u32::try_from(*f.shape.first()?).ok()?;
                let w = u32::try_from(*f.shape.get(1)?).ok()?;
                Some((k.clone(), w, h))
            })
    }

    /// Writes the episode in progress and makes it part of the dataset.
    ///
    /// # Errors
    /// [`DatasetError::InvalidInput`] without an episode or with no frames; I/O and
    /// parquet errors (the dataset then still holds every earlier episode).
    pub fn finish_episode(&mut self) -> Result<EpisodeSummary, DatasetError> {
        let Some(buf) = self.current.take() else {
            return Err(DatasetError::InvalidInput {
                field: "episode",
                what: "no episode started".to_owned(),
            });
        };
        let length = buf.timestamps.len() as u64;
        if length == 0 {
            return Err(DatasetError::InvalidInput {
                field: "episode",
                what: "no frames".to_owned(),
            });
        }
        let episode_index = self.episodes.len() as u64;
        let from = self.episodes.last().map_or(0, |e| e.dataset_to_index);
        let task_index = match self.tasks.iter().position(|t| *t == buf.task) {
            Some(i) => i,
            None => {
                self.tasks.push(buf.task.clone());
                self.tasks.len() - 1
            }
        } as i64;
        let chunk = episode_index / self.info.chunks_size.max(1);
        let file = episode_index % self.info.chunks_size.max(1);
        let rel = self.info.data_file(chunk, file);
        let path = self.root.join(&rel);
        let dims = self.info.features.get(STATE).map_or(0, |f| f.shape[0]);
        let n = usize::try_from(length).unwrap_or(usize::MAX);
        let frame_index: Vec<i64> = (0..n as i64).collect();
        let mut columns = vec![
            (
                STATE,
                Column::F32List {
                    width: dims,
                    values: buf.state,
                },
            ),
            (
                ACTION,
                Column::F32List {
                    width: dims,
                    values: buf.action,
                },
            ),
            (
                ACTION_VELOCITY,
                Column::F32List {
                    width: dims,
                    values: buf.velocity,
                },
            ),
        ];
        if let Some(width) = self.environment_state_dims() {
            columns.push((
                ENVIRONMENT_STATE,
                Column::F32List {
                    width,
                    values: buf.environment_state,
                },
            ));
        }
        let camera = self.camera();
        if let Some((key, _, _)) = &camera {
            columns.push((key.as_str(), Column::Image(buf.images)));
        }
        columns.extend([
            ("timestamp", Column::F32(buf.timestamps)),
            ("frame_index", Column::I64(frame_index.clone())),
            ("episode_index", Column::I64(vec![episode_index as i64; n])),
            (
                "index",
                Column::I64(frame_index.iter().map(|k| k + from as i64).collect()),
            ),
            ("task_index", Column::I64(vec![task_index; n])),
        ]);
        let hf = hf_features(&self.info);
        write_table(&path, &columns, Some(("huggingface".to_owned(), hf)))?;
        let meta = EpisodeMeta {
            episode_index,
            tasks: vec![buf.task],
            length,
            data_chunk_index: chunk,
            data_file_index: file,
            dataset_from_index: from,
            dataset_to_index: from + length,
            meta_chunk_index: 0,
            meta_file_index: 0,
        };
        self.write_tasks()?;
        let mut episodes = self.episodes.clone();
        episodes.push(meta);
        write_episodes(&self.root.join(EPISODES_PATH), &episodes)?;
        // The episode table is the commit point: from here on the episode exists.
        self.episodes = episodes;
        for (key, acc) in &buf.stats {
            self.stats.entry(key.clone()).or_default().merge(acc);
        }
        self.write_meta()?;
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        Ok(EpisodeSummary {
            episode_index,
            length,
            data_file: PathBuf::from(rel),
            bytes,
        })
    }

    fn write_tasks(&self) -> Result<(), DatasetError> {
        let path = self.root.join(TASKS_PATH);
        let columns = [
            ("task", Column::Str(self.tasks.clone())),
            (
                "task_index",
                Column::I64((0..self.tasks.len() as i64).collect()),
            ),
        ];
        write_table(&path, &columns, Some(pandas_index("task")))
    }

    /// Writes `stats.json` and then `info.json` from the committed episodes.
    fn write_meta(&mut self) -> Result<(), DatasetError> {
        let mut info = self.info.clone();
        info.total_episodes = self.episodes.len() as u64;
        info.total_frames = self.episodes.iter().map(|e| e.length).sum();
        info.total_tasks = self.tasks.len() as u64;
        info.splits = BTreeMap::from([("train".to_owned(), format!("0:{}", info.total_episodes))]);
        let mut stats = Map::new();
        for (key, acc) in &self.stats {
            let image = info.features.get(key).is_some_and(FeatureSpec::is_camera);
            let s: FeatureStats = acc.stats();
            stats.insert(key.clone(), s.to_json(image));
        }
        for key in INDEX_FEATURES {
            if info.total_frames > 0 {
                stats.insert(
                    key.to_owned(),
                    index_stats(&self.episodes, &self.tasks, key, info.fps),
                );
            }
        }
        let json = |v: &Value, path: &Path| {
            serde_json::to_vec_pretty(v).map_err(|source| DatasetError::Json {
                path: path.to_path_buf(),
                source,
            })
        };
        let stats_path = self.root.join(STATS_PATH);
        replace_file(&stats_path, &json(&Value::Object(stats), &stats_path)?)?;
        let info_path = self.root.join(INFO_PATH);
        let info_value = serde_json::to_value(&info).map_err(|source| DatasetError::Json {
            path: info_path.clone(),
            source,
        })?;
        replace_file(&info_path, &json(&info_value, &info_path)?)?;
        self.info = info;
        Ok(())
    }
}

/// Statistics of the index columns, computed from the episode table.
fn index_stats(episodes: &[EpisodeMeta], tasks: &[String], key: &str, fps: u32) -> Value {
    let mut acc = StatsAccumulator::default();
    for e in episodes {
        let task = e
            .tasks
            .first()
            .and_then(|t| tasks.iter().position(|x| x == t))
            .unwrap_or(0);
        for k in 0..e.length {
            let v = match key {
                "timestamp" => k as f64 / f64::from(fps),
                "frame_index" => k as f64,
                "episode_index" => e.episode_index as f64,
                "index" => (e.dataset_from_index + k) as f64,
                _ => task as f64,
            };
            acc.push(&[v]);
        }
    }
    acc.stats().to_json(false)
}

/// The `huggingface` schema metadata: the HF `datasets` feature types of the columns.
fn hf_features(info: &DatasetInfo) -> String {
    let mut features = Map::new();
    for (key, f) in &info.features {
        let v = if f.dtype == "image" {
            serde_json::json!({"_type": "Image"})
        } else if f.shape == [1] {
            serde_json::json!({"dtype": f.dtype, "_type": "Value"})
        } else {
            serde_json::json!({
                "feature": {"dtype": f.dtype, "_type": "Value"},
                "length": f.shape.first().copied().unwrap_or(0),
                "_type": "Sequence"
            })
        };
        features.insert(key.clone(), v);
    }
    serde_json::json!({"info": {"features": features}}).to_string()
}

/// The `pandas` schema metadata that makes `pd.read_parquet` use `column` as the index
/// (LeRobot reads `meta/tasks.parquet` that way).
fn pandas_index(column: &str) -> (String, String) {
    let meta = serde_json::json!({
        "index_columns": [column],
        "column_indexes": [],
        "columns": [
            {"name": column, "field_name": column, "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null}
        ],
        "pandas_version": "2.2.0"
    });
    ("pandas".to_owned(), meta.to_string())
}

fn write_episodes(path: &Path, episodes: &[EpisodeMeta]) -> Result<(), DatasetError> {
    let col =
        |f: fn(&EpisodeMeta) -> u64| Column::I64(episodes.iter().map(|e| f(e) as i64).collect());
    let columns = [
        ("episode_index", col(|e| e.episode_index)),
        (
            "tasks",
            Column::StrList(episodes.iter().map(|e| e.tasks.clone()).collect()),
        ),
        ("length", col(|e| e.length)),
        ("data/chunk_index", col(|e| e.data_chunk_index)),
        ("data/file_index", col(|e| e.data_file_index)),
        ("dataset_from_index", col(|e| e.dataset_from_index)),
        ("dataset_to_index", col(|e| e.dataset_to_index)),
        ("meta/episodes/chunk_index", col(|e| e.meta_chunk_index)),
        ("meta/episodes/file_index", col(|e| e.meta_file_index)),
    ];
    write_table(path, &columns, None)
}

fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    let Ok(chunks) = std::fs::read_dir(dir) else {
        return Ok(out);
    };
    for chunk in chunks {
        let chunk = chunk.map_err(|e| DatasetError::io(dir, e))?.path();
        let Ok(files) = std::fs::read_dir(&chunk) else {
            continue;
        };
        for f in files {
            let f = f.map_err(|e| DatasetError::io(&chunk, e))?.path();
            if f.extension().is_some_and(|x| x == "parquet") {
                out.push(f);
            }
        }
    }
    out.sort();
    Ok(out)
}

fn remove_temporaries(root: &Path) -> Result<(), DatasetError> {
    let mut stack = vec![root.join("meta"), root.join("data")];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries {
            let p = entry.map_err(|e| DatasetError::io(&dir, e))?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "tmp") {
                std::fs::remove_file(&p).map_err(|e| DatasetError::io(&p, e))?;
            }
        }
    }
    Ok(())
}
