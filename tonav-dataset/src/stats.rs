//! `meta/stats.json`: per-feature statistics (LeRobot normalises with them).

use serde_json::{Map, Value};

/// Statistics of one feature over every frame, per entry (per channel for images, whose
/// pixel values are scaled to `[0, 1]` as LeRobot does).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Smallest value per entry.
    pub min: Vec<f64>,
    /// Largest value per entry.
    pub max: Vec<f64>,
    /// Mean per entry.
    pub mean: Vec<f64>,
    /// Population standard deviation per entry.
    pub std: Vec<f64>,
    /// Frames counted.
    pub count: u64,
}

/// Running sums from which [`FeatureStats`] follow; merges exactly.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct StatsAccumulator {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    /// Samples per entry (frames for vectors, pixels for images).
    samples: f64,
    /// Frames.
    frames: u64,
}

impl StatsAccumulator {
    /// Adds one frame of a vector feature.
    pub(crate) fn push(&mut self, values: &[f64]) {
        self.ensure(values.len());
        for (i, &v) in values.iter().enumerate() {
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
        }
        self.samples += 1.0;
        self.frames += 1;
    }

    /// Adds one RGB image (interleaved bytes), per channel, scaled to `[0, 1]`.
    pub(crate) fn push_rgb(&mut self, rgb: &[u8]) {
        let n = rgb.len() / 3;
        if n == 0 {
            return;
        }
        self.ensure(3);
        let mut sum = [0.0f64; 3];
        let mut sum_sq = [0.0f64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = f64::from(px[c]) / 255.0;
                sum[c] += v;
                sum_sq[c] += v * v;
                self.min[c] = self.min[c].min(v);
                self.max[c] = self.max[c].max(v);
            }
        }
        for c in 0..3 {
            self.sum[c] += sum[c];
            self.sum_sq[c] += sum_sq[c];
        }
        self.samples += n as f64;
        self.frames += 1;
    }

    fn ensure(&mut self, len: usize) {
        if self.min.len() != len {
            self.min = vec![f64::INFINITY; len];
            self.max = vec![f64::NEG_INFINITY; len];
            self.sum = vec![0.0; len];
            self.sum_sq = vec![0.0; len];
        }
    }

    /// Adds another accumulator's samples.
    pub(crate) fn merge(&mut self, other: &Self) {
        if other.frames == 0 {
            return;
        }
        if self.frames == 0 {
            *self = other.clone();
            return;
        }
        for i in 0..self.min.len().min(other.min.len()) {
            self.min[i] = self.min[i].min(other.min[i]);
            self.max[i] = self.max[i].max(other.max[i]);
            self.sum[i] += other.sum[i];
            self.sum_sq[i] += other.sum_sq[i];
        }
        self.samples += other.samples;
        self.frames += other.frames;
    }

    /// The statistics (empty vectors when nothing was added).
    pub(crate) fn stats(&self) -> FeatureStats {
        let n = self.samples.max(1.0);
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        FeatureStats {
            min: self.min.clone(),
            max: self.max.clone(),
            mean,
            std,
            count: self.frames,
        }
    }

    /// Rebuilds an accumulator from written statistics (`samples_per_frame` is 1 for
    /// vectors, the pixel count for images).
    pub(crate) fn from_stats(stats: &FeatureStats, samples_per_frame: f64) -> Self {
        let samples = stats.count as f64 * samples_per_frame;
        Self {
            min: stats.min.clone(),
            max: stats.max.clone(),
            sum: stats.mean.iter().map(|m| m * samples).collect(),
            sum_sq: stats
                .mean
                .iter()
                .zip(&stats.std)
                .map(|(m, s)| (s * s + m * m) * samples)
                .collect(),
            samples,
            frames: stats.count,
        }
    }
}

impl FeatureStats {
    /// The JSON object LeRobot writes; `image` wraps each entry as `[[v]]` (shape `(3, 1, 1)`).
    pub(crate) fn to_json(&self, image: bool) -> Value {
        let wrap = |v: &[f64]| -> Value {
            if image {
                Value::from(v.iter().map(|x| vec![vec![*x]]).collect::<Vec<_>>())
            } else {
                Value::from(v.to_vec())
            }
        };
        let mut m = Map::new();
        m.insert("min".into(), wrap(&self.min));
        m.insert("max".into(), wrap(&self.max));
        m.insert("mean".into(), wrap(&self.mean));
        m.insert("std".into(), wrap(&self.std));
        m.insert("count".into(), Value::from(vec![self.count]));
        Value::Object(m)
    }

    /// Parses LeRobot's JSON form (nested lists are flattened); `None` if malformed.
    pub(crate) fn from_json(v: &Value) -> Option<Self> {
        fn flat(v: &Value, out: &mut Vec<f64>) -> Option<()> {
            match v {
                Value::Array(a) => a.iter().try_for_each(|x| flat(x, out)),
                Value::Number(n) => {
                    out.push(n.as_f64()?);
                    Some(())
                }
                _ => None,
            }
        }
        let get = |k: &str| -> Option<Vec<f64>> {
            let mut out = Vec::new();
            flat(v.get(k)?, &mut out)?;
            Some(out)
        };
        let count = get("count")?.first().copied()?;
        Some(Self {
            min: get("min")?,
            max: get("max")?,
            mean: get("mean")?,
            std: get("std")?,
            count: count as u64,
        })
    }
}
