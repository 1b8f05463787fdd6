//! The chunk executor: 30 Hz action-velocity chunks in, control-rate `(q_ref, qd_ref)` out.
//!
//! A policy predicts a chunk of `H` future samples from an observation taken at time `s`
//! (sample `i` is the target for `s + i * step`) and the chunk arrives tens of milliseconds
//! later. [`ChunkExecutor`] turns that irregular stream into references the impedance law can
//! track at 220 Hz or faster:
//!
//! 1. **Validation** ([`ChunkExecutor::submit`]): a chunk that is empty, stamped in the
//!    future, too old, entirely in the past, older than the one executing, non-finite,
//!    outside the joint or velocity limits, moving faster than the velocity limits between
//!    two samples, or whose value *now* jumps too far from the
//!    current reference is rejected with a [`ChunkRejection`]; the executor then holds the
//!    current reference at zero velocity instead of executing anything of it.
//! 2. **Latency alignment**: samples are indexed by time, not by arrival, so a chunk that
//!    was computed from a 70 ms old observation starts executing at the sample for *now*
//!    (here ≈ sample 2), never at sample 0 (the backward "sawtooth" at chunk switches).
//! 3. **Temporal ensembling** (optional, default on): the overlap of the executing plan and
//!    the new chunk is merged slot by slot with LeRobot's `ACTTemporalEnsembler` update,
//!    weights `w_i = exp(-k i)` with `i = 0` the oldest prediction and `k = 0.01`,
//!    reproduced operation for operation.
//! 4. **Cross-fade** over a configurable window from the reference at the switch instant
//!    (continued at its velocity) to the new plan with a smoothstep weight, so `q_ref` is
//!    continuous and `qd_ref` stays its exact derivative across every chunk switch.
//! 5. **Cubic Hermite interpolation** between the 30 Hz samples using the predicted
//!    velocities (position-only chunks: finite differences of the positions, see
//!    [`ChunkVelocities`]), so `qd_ref` is the derivative of `q_ref`.
//! 6. **Exhaustion**: past the last sample the executor holds the last sample at zero
//!    velocity and says so ([`HoldReason::Exhausted`]).
//!
//! The executor never reads a clock (it takes `now`), never allocates and holds all its
//! state in fixed-size arrays, so it can run inside the control loop.

use core::fmt;

use tonav_core::{ActionVelocityChunk, JointLimits, JointVector, TimeDelta, Timestamp};

/// LeRobot's (and the original ACT's) temporal-ensembling coefficient, `k = 0.01`.
pub const DEFAULT_ENSEMBLE_COEFF: f64 = 0.01;
/// Default cross-fade window at a chunk switch: 100 ms (TONAV's choice; the paper gives none).
pub const DEFAULT_CROSSFADE: TimeDelta = TimeDelta::from_millis(100);
/// Default largest accepted jump between the current reference and a new chunk's value
/// at the arrival instant, per joint: 0.25 rad (TONAV's choice).
pub const DEFAULT_MAX_JUMP_RAD: f64 = 0.25;
/// Default distance beyond a joint's position range within which a chunk's sample is
/// clamped to the range instead of refused: 0.05 rad (TONAV's choice). A learned policy
/// whose demonstrations start at a range end (the Piper's folded pose has joint 2 at its
/// minimum, 0 rad) predicts values a few hundredths of a radian beyond it.
pub const DEFAULT_LIMIT_MARGIN_RAD: f64 = 0.05;
/// Default largest accepted age of a chunk (arrival time minus observation stamp): 300 ms.
pub const DEFAULT_MAX_CHUNK_AGE: TimeDelta = TimeDelta::from_millis(300);

/// Where a chunk's velocities come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkVelocities {
    /// The policy's velocity head predicted them: use the chunk's `velocity_rad_s` as is.
    Predicted,
    /// The chunk is position-only (a plain ACT checkpoint): ignore its velocities and derive
    /// them from the positions by finite differences over the chunk step (central inside,
    /// one-sided at both ends, zero for a single sample).
    FromPositions,
}

/// Tunables of the [`ChunkExecutor`], validated by [`ChunkExecutor::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExecutorConfig {
    /// Temporal-ensembling coefficient `k` of `w_i = exp(-k i)` (`i = 0` the oldest
    /// prediction of a slot), dimensionless; `None` replaces the plan by each new chunk.
    /// Default `Some(0.01)` ([`DEFAULT_ENSEMBLE_COEFF`]).
    pub ensemble_coeff: Option<f64>,
    /// Cross-fade window at every accepted chunk, ≥ 0 (zero switches at once, which makes
    /// `q_ref` jump by up to the ensembled difference). Default 100 ms.
    pub crossfade: TimeDelta,
    /// Largest accepted `|q_chunk(now) - q_ref(now)|` of any joint at arrival, rad, > 0.
    /// Default 0.25 rad.
    pub max_jump_rad: f64,
    /// Largest accepted `now - chunk.start()` at arrival, ≥ 0. Default 300 ms.
    pub max_chunk_age: TimeDelta,
    /// How far beyond a joint's position range a sample may lie and be clamped to the
    /// range (its velocity's outward part then set to 0) instead of the chunk refused,
    /// rad, ≥ 0 (0: any sample outside is refused). Default 0.05 rad
    /// ([`DEFAULT_LIMIT_MARGIN_RAD`]).
    pub limit_margin_rad: f64,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            ensemble_coeff: Some(DEFAULT_ENSEMBLE_COEFF),
            crossfade: DEFAULT_CROSSFADE,
            max_jump_rad: DEFAULT_MAX_JUMP_RAD,
            max_chunk_age: DEFAULT_MAX_CHUNK_AGE,
            limit_margin_rad: DEFAULT_LIMIT_MARGIN_RAD,
        }
    }
}

/// A configuration field that [`ChunkExecutor::new`] refused, with its value.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ExecutorConfigError {
    /// `ensemble_coeff` is not finite.
    EnsembleCoeff(f64),
    /// `crossfade` is negative (value in s).
    Crossfade(f64),
    /// `max_jump_rad` is not finite and > 0.
    MaxJump(f64),
    /// `max_chunk_age` is negative (value in s).
    MaxChunkAge(f64),
    /// `limit_margin_rad` is not finite and >= 0.
    LimitMargin(f64),
}

impl fmt::Display for ExecutorConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EnsembleCoeff(v) => write!(f, "ensemble_coeff must be finite, got {v}"),
            Self::Crossfade(v) => write!(f, "crossfade must be >= 0 s, got {v} s"),
            Self::MaxJump(v) => write!(f, "max_jump_rad must be finite and > 0, got {v}"),
            Self::MaxChunkAge(v) => write!(f, "max_chunk_age must be >= 0 s, got {v} s"),
            Self::LimitMargin(v) => write!(f, "limit_margin_rad must be finite and >= 0, got {v}"),
        }
    }
}

impl std::error::Error for ExecutorConfigError {}

/// Why [`ChunkExecutor::submit`] refused a chunk. Sample indices are chunk indices,
/// joints zero-based.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ChunkRejection {
    /// The chunk holds no sample.
    Empty,
    /// The chunk's observation stamp lies after `now`.
    FromTheFuture {
        /// The chunk's stamp.
        stamp: Timestamp,
        /// The submit time.
        now: Timestamp,
    },
    /// `now - stamp` exceeds [`ExecutorConfig::max_chunk_age`].
    TooOld {
        /// The chunk's age at arrival, s.
        age_s: f64,
    },
    /// Every sample of the chunk lies before `now`.
    Stale {
        /// Time of the chunk's last sample.
        last_sample: Timestamp,
    },
    /// The chunk was computed from an older observation than the plan executing.
    OutOfOrder {
        /// The chunk's stamp.
        stamp: Timestamp,
        /// Stamp of the newest chunk already executing.
        executing: Timestamp,
    },
    /// A position or velocity is NaN or infinite.
    NonFinite {
        /// Sample index.
        sample: usize,
        /// Joint index.
        joint: usize,
    },
    /// A position lies outside the joint's range.
    PositionLimit {
        /// Sample index.
        sample: usize,
        /// Joint index.
        joint: usize,
        /// The position, rad.
        value_rad: f64,
    },
    /// A velocity (predicted or derived) exceeds the joint's velocity limit.
    VelocityLimit {
        /// Sample index.
        sample: usize,
        /// Joint index.
        joint: usize,
        /// The velocity, rad/s.
        value_rad_s: f64,
    },
    /// Two consecutive positions imply a speed above the joint's velocity limit (a
    /// discontinuity inside the chunk), whatever velocities were predicted.
    StepTooLarge {
        /// Index of the first sample of the pair.
        sample: usize,
        /// Joint index.
        joint: usize,
        /// `(q[sample + 1] - q[sample]) / step`, rad/s.
        implied_rad_s: f64,
    },
    /// The chunk's value at `now` is too far from the current reference.
    Jump {
        /// Joint index.
        joint: usize,
        /// `q_chunk(now) - q_ref(now)`, rad.
        jump_rad: f64,
    },
}

impl ChunkRejection {
    /// The rejection's kind as a snake_case name (`empty`, `from_the_future`, `too_old`,
    /// `stale`, `out_of_order`, `non_finite`, `position_limit`, `velocity_limit`,
    /// `step_too_large`, `jump`): what reports count rejections by.
    ///
    /// ```
    /// use tonav_policy::executor::ChunkRejection;
    /// assert_eq!(ChunkRejection::Jump { joint: 0, jump_rad: 0.5 }.reason(), "jump");
    /// ```
    #[must_use]
    pub fn reason(&self) -> &'static str {
        match self {
            Self::Empty => "empty",
            Self::FromTheFuture { .. } => "from_the_future",
            Self::TooOld { .. } => "too_old",
            Self::Stale { .. } => "stale",
            Self::OutOfOrder { .. } => "out_of_order",
            Self::NonFinite { .. } => "non_finite",
            Self::PositionLimit { .. } => "position_limit",
            Self::VelocityLimit { .. } => "velocity_limit",
            Self::StepTooLarge { .. } => "step_too_large",
            Self::Jump { .. } => "jump",
        }
    }
}

impl fmt::Display for ChunkRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "chunk is empty"),
            Self::FromTheFuture { stamp, now } => {
                write!(f, "chunk stamp {stamp} lies after now ({now})")
            }
            Self::TooOld { age_s } => write!(f, "chunk is {age_s} s old at arrival"),
            Self::Stale { last_sample } => {
                write!(f, "every sample lies in the past (last at {last_sample})")
            }
            Self::OutOfOrder { stamp, executing } => write!(
                f,
                "chunk stamp {stamp} is older than the executing chunk's ({executing})"
            ),
            Self::NonFinite { sample, joint } => {
                write!(f, "sample {sample}, joint {joint}: value is not finite")
            }
            Self::PositionLimit {
                sample,
                joint,
                value_rad,
            } => write!(
                f,
                "sample {sample}, joint {joint}: position {value_rad} rad outside the joint range"
            ),
            Self::VelocityLimit {
                sample,
                joint,
                value_rad_s,
            } => write!(
                f,
                "sample {sample}, joint {joint}: velocity {value_rad_s} rad/s exceeds the limit"
            ),
            Self::StepTooLarge {
                sample,
                joint,
                implied_rad_s,
            } => write!(
                f,
                "samples {sample}..{}, joint {joint}: positions imply {implied_rad_s} rad/s, above the limit",
                sample + 1
            ),
            Self::Jump { joint, jump_rad } => write!(
                f,
                "joint {joint}: chunk starts {jump_rad} rad away from the current reference"
            ),
        }
    }
}

impl std::error::Error for ChunkRejection {}

/// Why the executor is holding a reference at zero velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HoldReason {
    /// No chunk was accepted since construction or [`ChunkExecutor::reset`].
    NoChunk,
    /// The executing plan ran out of samples before a new chunk was accepted.
    Exhausted,
    /// The last submitted chunk was rejected (holding where the reference was then).
    Rejected(ChunkRejection),
}

/// What the executor is doing at the instant a [`Reference`] was computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExecutorStatus {
    /// Interpolating the plan of the newest accepted chunk.
    Tracking {
        /// Observation stamp of the newest chunk merged into the plan.
        chunk_stamp: Timestamp,
    },
    /// Holding a fixed position at zero velocity (possibly still fading into it).
    Holding(HoldReason),
}

/// A control-rate reference: where the joints should be and how fast they should move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference<const N: usize> {
    /// `q_ref`, rad, always within the joint ranges.
    pub position_rad: JointVector<N>,
    /// `qd_ref`, rad/s, always within the velocity limits; the time derivative of
    /// `position_rad` except at the instants listed in [`ChunkExecutor::reference`].
    pub velocity_rad_s: JointVector<N>,
    /// What produced this reference.
    pub status: ExecutorStatus,
    /// `true` while a cross-fade from the previous reference is in progress.
    pub blending: bool,
    /// `true` if a joint had to be clamped to its range (its velocity is then zero) or to
    /// its velocity limit, so `qd_ref` is not the derivative of `q_ref` for that joint.
    pub clamped: bool,
}

/// What [`ChunkExecutor::submit`] did with an accepted chunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Accepted {
    /// Whole chunk steps between the chunk's stamp and `now` (the latency skip): execution
    /// starts inside the segment following this sample, not at sample 0.
    pub skipped_samples: usize,
    /// `true` if the chunk was merged with the executing plan by temporal ensembling,
    /// `false` if it replaced the plan (ensembling off, or nothing to merge with).
    pub ensembled: bool,
    /// Samples with a joint beyond its position range (within
    /// [`ExecutorConfig::limit_margin_rad`]) that were clamped to it.
    pub clamped_samples: usize,
}

/// A chunk that passed [`ChunkExecutor::submit`]'s checks.
struct Validated<const N: usize, const H: usize> {
    /// Its copy clamped to the position range and the number of clamped samples; `None`
    /// if nothing was clamped.
    clamped: Option<(ActionVelocityChunk<N, H>, usize)>,
    /// Its velocities (predicted or derived), rad/s, clamped alike.
    velocity: [JointVector<N>; H],
    /// Whole chunk steps between its stamp and `now`.
    skipped: usize,
}

/// The executing plan: ensembled samples on a regular time grid.
#[derive(Clone, Copy, Debug)]
struct Plan<const N: usize, const H: usize> {
    /// Time of slot 0.
    origin: Timestamp,
    /// Grid step, ns (> 0).
    step_ns: i64,
    /// Slots in use.
    len: usize,
    position: [JointVector<N>; H],
    velocity: [JointVector<N>; H],
    /// Number of predictions merged into each slot (LeRobot's `ensembled_actions_count`).
    count: [usize; H],
    /// Observation stamp of the newest chunk merged in.
    source: Timestamp,
}

/// Where evaluating a plan landed.
enum PlanEval<const N: usize> {
    Inside(JointVector<N>, JointVector<N>),
    Before(JointVector<N>),
    After(JointVector<N>),
}

impl<const N: usize, const H: usize> Plan<N, H> {
    fn eval(&self, now: Timestamp) -> PlanEval<N> {
        let last = self.len.saturating_sub(1);
        let Some(offset) = now.checked_since(self.origin) else {
            // ±292 years away: treat as the nearest end.
            return if now > self.origin {
                PlanEval::After(self.position[last])
            } else {
                PlanEval::Before(self.position[0])
            };
        };
        if offset.is_negative() {
            return PlanEval::Before(self.position[0]);
        }
        let x = offset.as_nanos() as f64 / self.step_ns as f64;
        let j = x.floor();
        if j >= last as f64 {
            if x == last as f64 {
                // Exactly on the last knot: its sample, still tracking.
                return PlanEval::Inside(self.position[last], self.velocity[last]);
            }
            return PlanEval::After(self.position[last]);
        }
        let j = j as usize;
        let h = self.step_ns as f64 * 1e-9;
        let (q, qd) = hermite(
            (&self.position[j], &self.velocity[j]),
            (&self.position[j + 1], &self.velocity[j + 1]),
            h,
            x - j as f64,
        );
        PlanEval::Inside(q, qd)
    }
}

/// Cubic Hermite segment from `(p0, m0)` to `(p1, m1)` over `h` seconds at fraction `u`:
/// position and its time derivative.
fn hermite<const N: usize>(
    (p0, m0): (&JointVector<N>, &JointVector<N>),
    (p1, m1): (&JointVector<N>, &JointVector<N>),
    h: f64,
    u: f64,
) -> (JointVector<N>, JointVector<N>) {
    let u2 = u * u;
    let u3 = u2 * u;
    let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
    let h10 = u3 - 2.0 * u2 + u;
    let h01 = -2.0 * u3 + 3.0 * u2;
    let h11 = u3 - u2;
    let d00 = (6.0 * u2 - 6.0 * u) / h;
    let d10 = 3.0 * u2 - 4.0 * u + 1.0;
    let d01 = (-6.0 * u2 + 6.0 * u) / h;
    let d11 = 3.0 * u2 - 2.0 * u;
    let q = p0 * h00 + m0 * (h10 * h) + p1 * h01 + m1 * (h11 * h);
    let qd = p0 * d00 + m0 * d10 + p1 * d01 + m1 * d11;
    (q, qd)
}

/// A cross-fade in progress: from the reference at `start`, continued at its velocity.
#[derive(Clone, Copy, Debug)]
struct Fade<const N: usize> {
    start: Timestamp,
    position: JointVector<N>,
    velocity: JointVector<N>,
}

#[derive(Clone, Copy, Debug)]
enum Mode<const N: usize> {
    Hold {
        position: JointVector<N>,
        reason: HoldReason,
    },
    Track,
}

/// Turns a stream of time-stamped action-velocity chunks of `H` samples for `N` joints into
/// control-rate references; see the [module docs](self) for what it does to them.
///
/// ```
/// use tonav_core::{ActionVelocity, ActionVelocityChunk, JointLimits, JointVector, TimeDelta, Timestamp, DEFAULT_CHUNK_STEP};
/// use tonav_policy::executor::{ChunkExecutor, ChunkVelocities, ExecutorConfig, ExecutorStatus};
///
/// let limits = JointLimits::<1>::new(
///     JointVector::from([-1.0]), JointVector::from([1.0]),
///     JointVector::from([2.0]), JointVector::from([5.0]),
/// ).unwrap();
/// let mut exec = ChunkExecutor::<1, 30>::new(ExecutorConfig::default(), limits, JointVector::zeros()).unwrap();
///
/// // A chunk computed from the observation at t = 1 s: move at 0.3 rad/s.
/// let obs = Timestamp::from_millis(1_000).unwrap();
/// let mut chunk = ActionVelocityChunk::<1, 30>::new(obs, DEFAULT_CHUNK_STEP).unwrap();
/// for i in 0..30 {
///     let t = i as f64 / 30.0;
///     chunk.push(ActionVelocity::new(JointVector::from([0.3 * t]), JointVector::from([0.3]))).unwrap();
/// }
/// // It arrives 70 ms later: execution starts at the sample for *now* (sample 2), not sample 0.
/// let now = Timestamp::from_millis(1_070).unwrap();
/// let accepted = exec.submit(&chunk, ChunkVelocities::Predicted, now).unwrap();
/// assert_eq!(accepted.skipped_samples, 2);
///
/// // After the 100 ms cross-fade the reference follows the chunk at its own time.
/// let later = Timestamp::from_millis(1_500).unwrap();
/// let r = exec.reference(later);
/// assert!((r.position_rad[0] - 0.15).abs() < 1e-6);
/// assert!((r.velocity_rad_s[0] - 0.3).abs() < 1e-6);
/// assert!(matches!(r.status, ExecutorStatus::Tracking { .. }));
/// ```
#[derive(Clone, Debug)]
pub struct ChunkExecutor<const N: usize, const H: usize> {
    config: ExecutorConfig,
    limits: JointLimits<N>,
    /// `w_i = exp(-k i)` and their running sums `W_i`, `i = 0..=H`.
    weights: [f64; H],
    weights_cumsum: [f64; H],
    mode: Mode<N>,
    plan: Plan<N, H>,
    fade: Option<Fade<N>>,
}

impl<const N: usize, const H: usize> ChunkExecutor<N, H> {
    /// An executor holding `initial_position_rad` (clamped into the joint ranges) until the
    /// first chunk is accepted.
    ///
    /// # Errors
    /// [`ExecutorConfigError`] naming the first invalid field of `config`.
    pub fn new(
        config: ExecutorConfig,
        limits: JointLimits<N>,
        initial_position_rad: JointVector<N>,
    ) -> Result<Self, ExecutorConfigError> {
        if let Some(k) = config.ensemble_coeff
            && !k.is_finite()
        {
            return Err(ExecutorConfigError::EnsembleCoeff(k));
        }
        if config.crossfade.is_negative() {
            return Err(ExecutorConfigError::Crossfade(
                config.crossfade.as_secs_f64(),
            ));
        }
        if !config.max_jump_rad.is_finite() || config.max_jump_rad <= 0.0 {
            return Err(ExecutorConfigError::MaxJump(config.max_jump_rad));
        }
        if config.max_chunk_age.is_negative() {
            return Err(ExecutorConfigError::MaxChunkAge(
                config.max_chunk_age.as_secs_f64(),
            ));
        }
        if !config.limit_margin_rad.is_finite() || config.limit_margin_rad < 0.0 {
            return Err(ExecutorConfigError::LimitMargin(config.limit_margin_rad));
        }
        // LeRobot: `exp(-k * arange(chunk))` and its `cumsum`, in that order.
        let k = config.ensemble_coeff.unwrap_or(0.0);
        let mut weights = [0.0; H];
        let mut weights_cumsum = [0.0; H];
        let mut sum = 0.0;
        for (i, (w, c)) in weights
            .iter_mut()
            .zip(weights_cumsum.iter_mut())
            .enumerate()
        {
            *w = (-k * i as f64).exp();
            sum += *w;
            *c = sum;
        }
        let zero = JointVector::zeros();
        let mut exec = Self {
            config,
            limits,
            weights,
            weights_cumsum,
            mode: Mode::Track,
            plan: Plan {
                origin: Timestamp::ZERO,
                step_ns: 1,
                len: 0,
                position: [zero; H],
                velocity: [zero; H],
                count: [0; H],
                source: Timestamp::ZERO,
            },
            fade: None,
        };
        exec.reset(initial_position_rad);
        Ok(exec)
    }

    /// Drops the plan and any cross-fade and holds `position_rad` (clamped into the joint
    /// ranges) at zero velocity, as after construction.
    pub fn reset(&mut self, position_rad: JointVector<N>) {
        self.plan.len = 0;
        self.fade = None;
        self.mode = Mode::Hold {
            position: self.limits.clamp_position(&position_rad),
            reason: HoldReason::NoChunk,
        };
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> &ExecutorConfig {
        &self.config
    }

    /// The joint limits in use.
    #[must_use]
    pub fn limits(&self) -> &JointLimits<N> {
        &self.limits
    }

    /// The reference at `now` (does not change the executor).
    ///
    /// `qd_ref` is the time derivative of `q_ref` everywhere except at these instants,
    /// where `q_ref` stays continuous but its derivative jumps: the start of a hold after a
    /// rejection, the end of the plan (exhaustion), a chunk accepted with a zero cross-fade
    /// window (where `q_ref` itself may jump), and joints reported as `clamped`.
    #[must_use]
    pub fn reference(&self, now: Timestamp) -> Reference<N> {
        let zero = JointVector::zeros();
        let (q, qd, status) = match self.mode {
            Mode::Hold { position, reason } => (position, zero, ExecutorStatus::Holding(reason)),
            Mode::Track => {
                let tracking = ExecutorStatus::Tracking {
                    chunk_stamp: self.plan.source,
                };
                match self.plan.eval(now) {
                    PlanEval::Inside(q, qd) => (q, qd, tracking),
                    PlanEval::Before(q) => (q, zero, tracking),
                    PlanEval::After(q) => (q, zero, ExecutorStatus::Holding(HoldReason::Exhausted)),
                }
            }
        };
        let (mut q, mut qd, blending) = self.apply_fade(now, q, qd);
        let mut clamped = false;
        for i in 0..N {
            let (lo, hi) = (
                self.limits.position_min_rad()[i],
                self.limits.position_max_rad()[i],
            );
            if q[i] < lo || q[i] > hi {
                q[i] = q[i].clamp(lo, hi);
                qd[i] = 0.0;
                clamped = true;
            }
            let vmax = self.limits.velocity_max_rad_s()[i];
            if qd[i].abs() > vmax {
                qd[i] = qd[i].clamp(-vmax, vmax);
                clamped = true;
            }
        }
        Reference {
            position_rad: q,
            velocity_rad_s: qd,
            status,
            blending,
            clamped,
        }
    }

    fn apply_fade(
        &self,
        now: Timestamp,
        q: JointVector<N>,
        qd: JointVector<N>,
    ) -> (JointVector<N>, JointVector<N>, bool) {
        let Some(fade) = self.fade else {
            return (q, qd, false);
        };
        let window_s = self.config.crossfade.as_secs_f64();
        let elapsed_s = now
            .checked_since(fade.start)
            .map_or(f64::INFINITY, TimeDelta::as_secs_f64);
        if window_s <= 0.0 || elapsed_s >= window_s {
            return (q, qd, false);
        }
        let u = (elapsed_s / window_s).max(0.0);
        let s = u * u * (3.0 - 2.0 * u);
        let ds = if elapsed_s > 0.0 {
            6.0 * u * (1.0 - u) / window_s
        } else {
            0.0
        };
        let q_from = fade.position + fade.velocity * elapsed_s;
        let diff = q - q_from;
        let q_out = q_from + diff * s;
        let qd_out = fade.velocity + (qd - fade.velocity) * s + diff * ds;
        (q_out, qd_out, true)
    }

    /// Validates `chunk` (stamped with the time of the observation it was computed from)
    /// at arrival time `now` and, if it passes, merges it into the plan and starts a
    /// cross-fade from the current reference to it.
    ///
    /// # Errors
    /// A [`ChunkRejection`] saying what was wrong; the executor then drops its plan and
    /// holds the reference it had at `now`, at zero velocity, until a chunk is accepted.
    pub fn submit(
        &mut self,
        chunk: &ActionVelocityChunk<N, H>,
        velocities: ChunkVelocities,
        now: Timestamp,
    ) -> Result<Accepted, ChunkRejection> {
        let current = self.reference(now);
        match self.validate(chunk, velocities, now, &current.position_rad) {
            Ok(Validated {
                clamped,
                velocity: chunk_velocity,
                skipped,
            }) => {
                let clamped_samples = clamped.as_ref().map_or(0, |(_, n)| *n);
                let chunk = clamped.as_ref().map_or(chunk, |(c, _)| c);
                let ensembled = self.merge(chunk, &chunk_velocity, skipped, now);
                self.fade = (self.config.crossfade.is_positive()).then_some(Fade {
                    start: now,
                    position: current.position_rad,
                    velocity: current.velocity_rad_s,
                });
                self.mode = Mode::Track;
                Ok(Accepted {
                    skipped_samples: skipped,
                    ensembled,
                    clamped_samples,
                })
            }
            Err(rejection) => {
                self.plan.len = 0;
                self.fade = None;
                self.mode = Mode::Hold {
                    position: current.position_rad,
                    reason: HoldReason::Rejected(rejection),
                };
                Err(rejection)
            }
        }
    }

    /// Checks a chunk; on success returns what [`Validated`] holds.
    fn validate(
        &self,
        chunk: &ActionVelocityChunk<N, H>,
        velocities: ChunkVelocities,
        now: Timestamp,
        current: &JointVector<N>,
    ) -> Result<Validated<N, H>, ChunkRejection> {
        let samples = chunk.as_slice();
        let len = samples.len();
        if len == 0 {
            return Err(ChunkRejection::Empty);
        }
        let stamp = chunk.start();
        if stamp > now {
            return Err(ChunkRejection::FromTheFuture { stamp, now });
        }
        let age = now.checked_since(stamp).unwrap_or(TimeDelta::MAX);
        if age > self.config.max_chunk_age {
            return Err(ChunkRejection::TooOld {
                age_s: age.as_secs_f64(),
            });
        }
        let step_ns = chunk.step().as_nanos();
        let skipped = usize::try_from(age.as_nanos() / step_ns)
            .unwrap_or(usize::MAX)
            .min(len - 1);
        let last_sample = chunk.sample_time(len - 1).unwrap_or(Timestamp::MAX);
        if last_sample < now {
            return Err(ChunkRejection::Stale { last_sample });
        }
        if matches!(self.mode, Mode::Track) && self.plan.len > 0 && stamp < self.plan.source {
            return Err(ChunkRejection::OutOfOrder {
                stamp,
                executing: self.plan.source,
            });
        }
        let h = chunk.step().as_secs_f64();
        let mut velocity = [JointVector::zeros(); H];
        for (i, v) in velocity.iter_mut().enumerate().take(len) {
            *v = match velocities {
                ChunkVelocities::Predicted => samples[i].velocity_rad_s,
                ChunkVelocities::FromPositions => finite_difference(samples, i, h),
            };
        }
        let mut positions = [JointVector::zeros(); H];
        let mut clamped_samples = 0;
        let margin = self.config.limit_margin_rad;
        let (lo, hi) = (
            self.limits.position_min_rad(),
            self.limits.position_max_rad(),
        );
        for (i, (s, v)) in samples.iter().zip(velocity.iter_mut()).enumerate() {
            let mut clamped = false;
            for j in 0..N {
                let (q, qd) = (s.position_rad[j], v[j]);
                if !q.is_finite() || !qd.is_finite() {
                    return Err(ChunkRejection::NonFinite {
                        sample: i,
                        joint: j,
                    });
                }
                if q < lo[j] - margin || q > hi[j] + margin {
                    return Err(ChunkRejection::PositionLimit {
                        sample: i,
                        joint: j,
                        value_rad: q,
                    });
                }
                positions[i][j] = q.clamp(lo[j], hi[j]);
                if q < lo[j] {
                    v[j] = qd.max(0.0);
                    clamped = true;
                } else if q > hi[j] {
                    v[j] = qd.min(0.0);
                    clamped = true;
                }
                let vmax = self.limits.velocity_max_rad_s()[j];
                if v[j].abs() > vmax {
                    return Err(ChunkRejection::VelocityLimit {
                        sample: i,
                        joint: j,
                        value_rad_s: v[j],
                    });
                }
                if let Some(next) = samples.get(i + 1) {
                    let next_q = next.position_rad[j].clamp(lo[j], hi[j]);
                    let implied = (next_q - positions[i][j]) / h;
                    if implied.abs() > vmax {
                        return Err(ChunkRejection::StepTooLarge {
                            sample: i,
                            joint: j,
                            implied_rad_s: implied,
                        });
                    }
                }
            }
            clamped_samples += usize::from(clamped);
        }
        let clamped = if clamped_samples == 0 {
            None
        } else {
            // The same start and step as `chunk`, which were valid; at most H samples.
            let mut c = ActionVelocityChunk::new(chunk.start(), chunk.step())
                .map_err(|_| ChunkRejection::Empty)?;
            for (q, qd) in positions.iter().zip(&velocity).take(len) {
                c.push(tonav_core::ActionVelocity::new(*q, *qd))
                    .map_err(|_| ChunkRejection::Empty)?;
            }
            Some((c, clamped_samples))
        };
        let checked = clamped.as_ref().map_or(chunk, |(c, _)| c);
        let (q_now, _) = chunk_at(checked, &velocity, age.as_nanos());
        for j in 0..N {
            let jump = q_now[j] - current[j];
            if jump.abs() > self.config.max_jump_rad {
                return Err(ChunkRejection::Jump {
                    joint: j,
                    jump_rad: jump,
                });
            }
        }
        Ok(Validated {
            clamped,
            velocity,
            skipped,
        })
    }

    /// Merges a validated chunk into the plan; returns whether it was ensembled.
    fn merge(
        &mut self,
        chunk: &ActionVelocityChunk<N, H>,
        velocity: &[JointVector<N>; H],
        skipped: usize,
        now: Timestamp,
    ) -> bool {
        let samples = chunk.as_slice();
        let can_merge = self.config.ensemble_coeff.is_some()
            && matches!(self.mode, Mode::Track)
            && matches!(self.plan.eval(now), PlanEval::Inside(..));
        if !can_merge {
            // A fresh plan on the chunk's own grid, from the sample at or before `now`.
            let plan = &mut self.plan;
            plan.step_ns = chunk.step().as_nanos();
            plan.origin = chunk.sample_time(skipped).unwrap_or(chunk.start());
            plan.len = samples.len() - skipped;
            for k in 0..plan.len {
                plan.position[k] = samples[skipped + k].position_rad;
                plan.velocity[k] = velocity[skipped + k];
                plan.count[k] = 1;
            }
            plan.source = chunk.start();
            return false;
        }
        // Drop the slots before the one at or before `now` (LeRobot pops one per step).
        let plan = &mut self.plan;
        let offset = now.checked_since(plan.origin).unwrap_or(TimeDelta::ZERO);
        let first = usize::try_from(offset.as_nanos() / plan.step_ns)
            .unwrap_or(0)
            .min(plan.len.saturating_sub(1));
        plan.position.copy_within(first..plan.len, 0);
        plan.velocity.copy_within(first..plan.len, 0);
        plan.count.copy_within(first..plan.len, 0);
        plan.len -= first;
        plan.origin = plan
            .origin
            .checked_add(TimeDelta::from_nanos(
                plan.step_ns.saturating_mul(first as i64),
            ))
            .unwrap_or(plan.origin);
        let chunk_end_ns = chunk
            .step()
            .as_nanos()
            .saturating_mul(samples.len() as i64 - 1);
        for k in 0..H {
            let Some(slot_time) = plan
                .origin
                .checked_add(TimeDelta::from_nanos(plan.step_ns.saturating_mul(k as i64)))
            else {
                break;
            };
            let Some(rel) = slot_time.checked_since(chunk.start()) else {
                break;
            };
            let rel_ns = rel.as_nanos();
            if rel_ns < 0 {
                continue; // the chunk starts after this slot: keep the old value
            }
            if rel_ns > chunk_end_ns || k > plan.len {
                break;
            }
            let (a_q, a_qd) = chunk_at(chunk, velocity, rel_ns);
            if k == plan.len {
                plan.position[k] = a_q;
                plan.velocity[k] = a_qd;
                plan.count[k] = 1;
                plan.len += 1;
            } else {
                // LeRobot ACTTemporalEnsembler.update, for one slot:
                // ens = (ens * W[c - 1] + a * w[c]) / W[c]; c = min(c + 1, chunk_size)
                let c = plan.count[k].min(H - 1);
                let (w_prev, w_new, w_all) = (
                    self.weights_cumsum[c - 1],
                    self.weights[c],
                    self.weights_cumsum[c],
                );
                plan.position[k] = (plan.position[k] * w_prev + a_q * w_new) / w_all;
                plan.velocity[k] = (plan.velocity[k] * w_prev + a_qd * w_new) / w_all;
                plan.count[k] = (plan.count[k] + 1).min(H);
            }
        }
        plan.source = chunk.start();
        true
    }
}

/// The chunk's position and velocity `rel_ns` after its stamp (Hermite between samples;
/// clamped to the last sample).
fn chunk_at<const N: usize, const H: usize>(
    chunk: &ActionVelocityChunk<N, H>,
    velocity: &[JointVector<N>; H],
    rel_ns: i64,
) -> (JointVector<N>, JointVector<N>) {
    let samples = chunk.as_slice();
    let last = samples.len() - 1;
    let step_ns = chunk.step().as_nanos();
    let x = (rel_ns.max(0) as f64) / step_ns as f64;
    let j = x.floor() as usize;
    if j >= last {
        return (samples[last].position_rad, velocity[last]);
    }
    hermite(
        (&samples[j].position_rad, &velocity[j]),
        (&samples[j + 1].position_rad, &velocity[j + 1]),
        step_ns as f64 * 1e-9,
        x - j as f64,
    )
}

/// Finite-difference velocity of sample `i` over step `h` s: central inside, one-sided at
/// the ends, zero for a single sample.
fn finite_difference<const N: usize>(
    samples: &[tonav_core::ActionVelocity<N>],
    i: usize,
    h: f64,
) -> JointVector<N> {
    let n = samples.len();
    if n < 2 {
        return JointVector::zeros();
    }
    let (a, b, span) = if i == 0 {
        (0, 1, h)
    } else if i + 1 == n {
        (n - 2, n - 1, h)
    } else {
        (i - 1, i + 1, 2.0 * h)
    };
    (samples[b].position_rad - samples[a].position_rad) / span
}
