//! The late segmenter: ground-truth instance masks, delivered late, sometimes dropped,
//! noisy or wrong.

use std::collections::VecDeque;

use tonav_core::{Mask, TimeDelta, Timestamp};

use super::rng::SimRng;
use super::scenario::{FaultConfig, LatencyDistribution, SegmenterConfig};
use super::world::{Sim, streams};
use super::{SimError, World};
use tonav_hw::{ErrorType, RgbdFrame, SegmentRequestId, Segmentation, Segmenter};

/// What the segmenter has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SegmenterStats {
    /// Requests submitted.
    pub submitted: u64,
    /// Answers delivered.
    pub answered: u64,
    /// Requests dropped at random (`drop_probability`).
    pub dropped: u64,
    /// Requests dropped by an observation-drop fault window.
    pub dropped_by_fault: u64,
    /// Requests discarded because too many were in flight.
    pub superseded: u64,
    /// Answers that carried another object's mask.
    pub outliers: u64,
    /// Answers whose mask was eroded or dilated.
    pub noisy: u64,
    /// Answers with no mask (target not in view or unknown query).
    pub not_found: u64,
}

struct Pending {
    id: SegmentRequestId,
    captured_at: Timestamp,
    submitted_at: Timestamp,
    ready_at: Timestamp,
    size: (u32, u32),
    mask: Option<Vec<u8>>,
}

/// The simulated segmenter's error model, apart from the world it looks at: given the
/// instance ids of a rendered frame and the instance a query names, it decides whether
/// the request is lost, draws its latency, and makes the (sometimes wrong or noisy)
/// mask, from the scenario's `[segmenter]` and `[faults]` sections and its own random
/// stream. [`SimSegmenter`] runs it in process; a segmenter in another process (the
/// dora node `tonav-dora-sim-segmenter`) runs it on the ids the simulator publishes, and
/// answers exactly as the in-process one would.
#[derive(Clone)]
pub struct SegmenterModel {
    cfg: SegmenterConfig,
    faults: FaultConfig,
    rng: SimRng,
    stats: SegmenterStats,
}

impl core::fmt::Debug for SegmenterModel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SegmenterModel")
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// What [`SegmenterModel::answer`] decided for one request.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelAnswer {
    /// The request is lost: no answer ever comes.
    Lost,
    /// An answer, ready `latency_s` seconds after the submission, with the mask (one
    /// byte per pixel, 1 = target) or `None` (not found).
    Answer {
        /// From submission to readiness, s.
        latency_s: f64,
        /// The mask, row-major, as the frame.
        mask: Option<Vec<u8>>,
    },
}

impl SegmenterModel {
    /// The model of `scenario`'s segmenter, on its seed's segmenter stream.
    #[must_use]
    pub fn new(scenario: &super::Scenario) -> Self {
        Self {
            cfg: scenario.segmenter.clone(),
            faults: scenario.faults.clone(),
            rng: SimRng::stream(scenario.seed, streams::SEGMENTER),
            stats: SegmenterStats::default(),
        }
    }

    /// Counts of what happened to the requests so far.
    #[must_use]
    pub fn stats(&self) -> SegmenterStats {
        self.stats
    }

    /// The answer to a request submitted `t_s` seconds into the run, for a frame whose
    /// instance ids are `ids` (`width` × `height`, row-major, 0 = nothing), looking for
    /// `instance` (`None`: the query names nothing).
    pub fn answer(
        &mut self,
        t_s: f64,
        ids: &[u16],
        width: usize,
        height: usize,
        instance: Option<u16>,
    ) -> ModelAnswer {
        self.stats.submitted += 1;
        // Fixed draw order, whatever the outcomes, so runs replay exactly.
        let lost = self.rng.chance(self.cfg.drop_probability);
        let outlier = self.rng.chance(self.cfg.outlier_probability);
        let outlier_pick = self.rng.uniform();
        let noisy = self.rng.chance(self.cfg.mask_noise_probability);
        let grow = self.rng.chance(0.5);
        let amount = 1 + self.rng.below(self.cfg.mask_noise_max_px.max(1) as usize);
        let mut latency_s = draw_latency(&self.cfg.latency, &mut self.rng);
        if self
            .faults
            .observation_drops
            .iter()
            .any(|win| win.contains(t_s))
        {
            self.stats.dropped_by_fault += 1;
            return ModelAnswer::Lost;
        }
        if lost {
            self.stats.dropped += 1;
            return ModelAnswer::Lost;
        }
        for spike in &self.faults.latency_spikes {
            if (spike.start_s..spike.start_s + spike.duration_s).contains(&t_s) {
                latency_s += spike.extra_s;
            }
        }
        let mut instance = instance;
        if outlier && let Some(target) = instance {
            let mut others: Vec<u16> = ids
                .iter()
                .copied()
                .filter(|&i| i != 0 && i != target)
                .collect();
            others.sort_unstable();
            others.dedup();
            if !others.is_empty() {
                let k = ((outlier_pick * others.len() as f64) as usize).min(others.len() - 1);
                instance = Some(others[k]);
                self.stats.outliers += 1;
            }
        }
        let mask = instance.and_then(|inst| {
            let mut m: Vec<u8> = ids.iter().map(|&i| u8::from(i == inst)).collect();
            if noisy && self.cfg.mask_noise_max_px > 0 {
                let mut scratch = Vec::with_capacity(m.len());
                for _ in 0..amount {
                    morph(&mut m, &mut scratch, width, height, grow);
                }
                self.stats.noisy += 1;
            }
            m.contains(&1).then_some(m)
        });
        if mask.is_none() {
            self.stats.not_found += 1;
        }
        ModelAnswer::Answer {
            latency_s: latency_s.max(0.0),
            mask,
        }
    }

    /// The confidence the segmenter gives its masks.
    #[must_use]
    pub fn score(&self) -> f64 {
        self.cfg.score
    }

    /// Requests in flight beyond this many are discarded, oldest first.
    #[must_use]
    pub fn max_pending(&self) -> usize {
        self.cfg.max_pending
    }

    fn superseded(&mut self) {
        self.stats.superseded += 1;
    }

    fn answered(&mut self) {
        self.stats.answered += 1;
    }
}

/// A [`Segmenter`] over the simulator's ground-truth instance ids: given a frame the
/// simulated camera rendered and a text query naming an object, it answers with that
/// object's mask after a random latency, stamped with the frame's capture time (the
/// [`SegmenterModel`] decides).
///
/// A query names an object if it contains one of the object's labels (case-insensitive;
/// the task object's labels come from the scenario's `task.labels`). Request ids
/// increase from 1. Answers come out in order of readiness.
pub struct SimSegmenter {
    sim: Sim,
    model: SegmenterModel,
    next_id: u64,
    pending: VecDeque<Pending>,
    out: Vec<u8>,
    last_latency: Option<TimeDelta>,
}

impl core::fmt::Debug for SimSegmenter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SimSegmenter")
            .field("pending", &self.pending.len())
            .field("stats", &self.model.stats)
            .finish_non_exhaustive()
    }
}

fn draw_latency(d: &LatencyDistribution, rng: &mut SimRng) -> f64 {
    match *d {
        LatencyDistribution::Fixed { s } => s,
        LatencyDistribution::Uniform { min_s, max_s } => rng.uniform_in(min_s, max_s),
        LatencyDistribution::Normal {
            mean_s,
            std_s,
            min_s,
        } => {
            for _ in 0..16 {
                let x = mean_s + rng.gauss(std_s);
                if x >= min_s {
                    return x;
                }
            }
            min_s
        }
    }
}

/// One erosion (`grow = false`) or dilation step with the 4-neighbourhood.
fn morph(mask: &mut [u8], scratch: &mut Vec<u8>, w: usize, h: usize, grow: bool) {
    scratch.clear();
    scratch.extend_from_slice(mask);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let n = [
                (u > 0).then(|| scratch[i - 1]),
                (u + 1 < w).then(|| scratch[i + 1]),
                (v > 0).then(|| scratch[i - w]),
                (v + 1 < h).then(|| scratch[i + w]),
            ];
            if grow {
                if scratch[i] == 0 && n.contains(&Some(1)) {
                    mask[i] = 1;
                }
            } else if scratch[i] == 1 && n.iter().any(|x| *x != Some(1)) {
                mask[i] = 0;
            }
        }
    }
}

impl SimSegmenter {
    pub(crate) fn new(sim: Sim, world: &World) -> Self {
        Self {
            sim,
            model: SegmenterModel::new(&world.scenario),
            next_id: 1,
            pending: VecDeque::new(),
            out: Vec::new(),
            last_latency: None,
        }
    }

    /// Counts of what happened to the requests so far.
    #[must_use]
    pub fn stats(&self) -> SegmenterStats {
        self.model.stats
    }

    /// The latency drawn for the last answer [`Segmenter::poll`] returned (from its
    /// submission to the time it became ready).
    #[must_use]
    pub fn last_latency(&self) -> Option<TimeDelta> {
        self.last_latency
    }

    /// Requests in flight.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.pending.len()
    }
}

/// The instance a text query names: the task's target (`target`, an id from 1; 0 =
/// the world has none, and then nothing is named) if the query names it, else the
/// first instance it names, else `None`.
#[must_use]
pub fn instance_named(query: &str, instances: &[super::Instance], target: u16) -> Option<u16> {
    let matches = |i: usize| query_names(query, &instances[i].labels);
    let t = usize::from(target.checked_sub(1)?);
    if t < instances.len() && matches(t) {
        return Some(target);
    }
    (0..instances.len())
        .find(|&i| matches(i))
        .and_then(|i| u16::try_from(i + 1).ok())
}

/// Whether a text query names an object with these labels: it contains one of them,
/// case-insensitively (the simulated segmenter's rule, and the scenario check's).
///
/// ```
/// use tonav_sim::query_names;
/// assert!(query_names("Close the Drawer", &["drawer".to_owned()]));
/// assert!(!query_names("the drawr", &["drawer".to_owned()]));
/// ```
#[must_use]
pub fn query_names(query: &str, labels: &[String]) -> bool {
    let q = query.to_lowercase();
    labels
        .iter()
        .any(|l| !l.is_empty() && q.contains(&l.to_lowercase()))
}

impl ErrorType for SimSegmenter {
    type Error = SimError;
}

impl Segmenter for SimSegmenter {
    fn submit(&mut self, frame: &RgbdFrame<'_>, query: &str) -> Result<SegmentRequestId, SimError> {
        let id = SegmentRequestId(self.next_id);
        self.next_id += 1;
        let sim = self.sim.clone();
        let world = sim.lock()?;
        let now = world.time;
        let t_s = world.time_s();
        let gt = world
            .ground_truth
            .iter()
            .rev()
            .find(|g| g.stamp == frame.stamp)
            .ok_or(SimError::UnknownFrame { stamp: frame.stamp })?;
        let instance = instance_named(query, &world.instances, world.target_instance);
        let (w, h) = (gt.width, gt.height);
        let answer = self
            .model
            .answer(t_s, &gt.ids, w as usize, h as usize, instance);
        drop(world);
        let ModelAnswer::Answer { latency_s, mask } = answer else {
            return Ok(id);
        };
        let latency = TimeDelta::from_nanos((latency_s * 1e9).round() as i64);
        self.pending.push_back(Pending {
            id,
            captured_at: frame.stamp,
            submitted_at: now,
            ready_at: now.saturating_add(latency),
            size: (w, h),
            mask,
        });
        if self.pending.len() > self.model.max_pending() {
            self.pending.pop_front();
            self.model.superseded();
        }
        Ok(id)
    }

    fn poll(&mut self) -> Result<Option<Segmentation<'_>>, SimError> {
        let now = self.sim.now();
        let best = self
            .pending
            .iter()
            .enumerate()
            .filter(|(_, p)| p.ready_at <= now)
            .min_by_key(|(_, p)| (p.ready_at, p.id))
            .map(|(i, _)| i);
        let Some(p) = best.and_then(|i| self.pending.remove(i)) else {
            return Ok(None);
        };
        self.model.answered();
        self.last_latency = p.ready_at.checked_since(p.submitted_at);
        let has_mask = p.mask.is_some();
        if let Some(m) = p.mask {
            self.out = m;
        }
        let (w, h) = p.size;
        let mask = if has_mask {
            Some(
                Mask::new(w, h, &self.out).map_err(|_| SimError::UnknownFrame {
                    stamp: p.captured_at,
                })?,
            )
        } else {
            None
        };
        Ok(Some(Segmentation {
            request: p.id,
            captured_at: p.captured_at,
            mask,
            score: has_mask.then_some(self.model.score()),
        }))
    }
}
