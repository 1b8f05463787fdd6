//! The training objective of the action-velocity chunk policy (paper, "Loss Functions"):
//!
//! `L = L_pos + lambda_v L_vel + lambda_c L_con + beta L_KL`
//!
//! - `L_pos`: L1 between predicted and reached positions, averaged over the valid
//!   (non-padded) elements of the batch, exactly as LeRobot's ACT computes its `l1_loss`
//!   (`abs_err * valid_mask` summed, divided by the number of valid elements).
//! - `L_vel`: the same L1 on velocities (labels from [`velocity_labels`]).
//! - `L_con = 1/H' sum_h || (q̂_(h+1) - q̂_h) / dt - q̂d_h ||_1` on the *predictions*, the
//!   L1 norm summed over joints, averaged over the `H'` steps whose both samples are valid
//!   and over the batch. The paper's sum runs to `h = H - 1`, which needs `q̂_(t+H)`, one
//!   sample past the chunk; a chunk of `H` predictions has `H - 1` differences, and those
//!   are the terms used.
//! - `L_KL`: KL divergence of the CVAE posterior `N(mu, sigma^2)` to `N(0, I)`, summed over
//!   latent dimensions and averaged over the batch, as LeRobot computes `mean_kld`:
//!   `-0.5 * sum(1 + log sigma^2 - mu^2 - sigma^2)`.
//!
//! Defaults: `lambda_v = 0.1`, `lambda_c = 0.1`, `beta = 10`, `dt = 1/30 s` (the paper).
//! All arrays are flat, row-major `[batch][step][joint]` (`[batch][latent]` for the
//! posterior), in whatever units the policy is trained in (normalised or rad). The
//! training plugin (`python/lerobot_policy_act_velocity`, `losses.py`) implements the
//! same definitions in PyTorch; `tests/loss_fixture.json` holds cases both test suites
//! check to 1e-6. It takes `L_pos` and `L_vel` on normalised values, as LeRobot does,
//! and `L_con` on the unnormalised predictions (rad, rad/s), the units in which
//! `qd = dq/dt` holds.

use core::fmt;

/// Loss weights and the step of the consistency term, validated by [`policy_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    /// `lambda_v`, weight of the velocity term. Default 0.1.
    pub velocity: f64,
    /// `lambda_c`, weight of the consistency term. Default 0.1.
    pub consistency: f64,
    /// `beta`, weight of the KL term. Default 10.
    pub kl: f64,
    /// `dt` of the consistency term, s (the chunk step). Default 1/30 s.
    pub dt_s: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            velocity: 0.1,
            consistency: 0.1,
            kl: 10.0,
            dt_s: 1.0 / 30.0,
        }
    }
}

/// The shape of a batch of chunks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkShape {
    /// Chunks in the batch.
    pub batch: usize,
    /// Steps per chunk, `H`.
    pub steps: usize,
    /// Values per step (joints).
    pub joints: usize,
}

impl ChunkShape {
    /// `batch * steps * joints`, or `None` on overflow.
    #[must_use]
    pub fn len(&self) -> Option<usize> {
        self.batch.checked_mul(self.steps)?.checked_mul(self.joints)
    }

    /// `true` if the shape holds no value.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == Some(0)
    }
}

/// Inputs of [`policy_loss`]: predictions, labels, padding and the CVAE posterior.
#[derive(Clone, Copy, Debug)]
pub struct LossInputs<'a> {
    /// Shape of the four chunk arrays.
    pub shape: ChunkShape,
    /// Predicted positions `q̂`, `[batch][step][joint]`.
    pub predicted_position: &'a [f64],
    /// Predicted velocities `q̂d`, same layout.
    pub predicted_velocity: &'a [f64],
    /// Reached positions `q` (labels), same layout.
    pub label_position: &'a [f64],
    /// Velocity labels `qd` (see [`velocity_labels`]), same layout.
    pub label_velocity: &'a [f64],
    /// `[batch][step]`, `true` where the step is padding past the episode end (LeRobot's
    /// `action_is_pad`); `None` if every step is valid.
    pub is_pad: Option<&'a [bool]>,
    /// Posterior means `mu`, `[batch][latent]`; empty when the VAE is off (no KL term).
    pub mu: &'a [f64],
    /// Posterior `log sigma^2`, same layout as `mu`.
    pub log_sigma_x2: &'a [f64],
}

/// The four terms and their weighted sum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossTerms {
    /// `L_pos`.
    pub position: f64,
    /// `L_vel`.
    pub velocity: f64,
    /// `L_con`.
    pub consistency: f64,
    /// `L_KL` (0 without a posterior).
    pub kl: f64,
    /// `L_pos + lambda_v L_vel + lambda_c L_con + beta L_KL`.
    pub total: f64,
}

/// What was wrong with the inputs of a loss.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum LossError {
    /// An array's length does not match the shape.
    Length {
        /// Which array.
        what: &'static str,
        /// Length the shape implies.
        expected: usize,
        /// Length given.
        actual: usize,
    },
    /// `mu` and `log_sigma_x2` differ in length or do not split into whole batch rows.
    LatentShape {
        /// `mu.len()`.
        mu: usize,
        /// `log_sigma_x2.len()`.
        log_sigma_x2: usize,
        /// The batch size.
        batch: usize,
    },
    /// A weight or `dt` that is not finite (weights) or not > 0 (`dt`).
    Weight {
        /// Which field.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

impl fmt::Display for LossError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Length {
                what,
                expected,
                actual,
            } => write!(f, "{what}: expected {expected} values, got {actual}"),
            Self::LatentShape {
                mu,
                log_sigma_x2,
                batch,
            } => write!(
                f,
                "posterior: mu has {mu} values, log_sigma_x2 {log_sigma_x2}, batch {batch}"
            ),
            Self::Weight { what, value } => write!(f, "loss weight {what} is invalid: {value}"),
        }
    }
}

impl std::error::Error for LossError {}

fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<(), LossError> {
    if expected == actual {
        Ok(())
    } else {
        Err(LossError::Length {
            what,
            expected,
            actual,
        })
    }
}

/// Masked mean absolute difference over `[batch][step][joint]`.
fn masked_l1(shape: ChunkShape, a: &[f64], b: &[f64], is_pad: Option<&[bool]>) -> f64 {
    let mut sum = 0.0;
    let mut valid = 0_usize;
    for (row, (ra, rb)) in a
        .chunks_exact(shape.joints.max(1))
        .zip(b.chunks_exact(shape.joints.max(1)))
        .enumerate()
    {
        if is_pad.is_some_and(|p| p[row]) {
            continue;
        }
        valid += shape.joints;
        sum += ra.iter().zip(rb).map(|(x, y)| (x - y).abs()).sum::<f64>();
    }
    // LeRobot: `sum / num_valid.clamp_min(1)`.
    sum / valid.max(1) as f64
}

/// Computes every term of the objective.
///
/// # Errors
/// [`LossError`] naming the array whose length does not fit `shape`, a posterior of the
/// wrong shape, or an invalid weight.
///
/// ```
/// use tonav_policy::losses::{policy_loss, ChunkShape, LossInputs, LossWeights};
/// let shape = ChunkShape { batch: 1, steps: 2, joints: 1 };
/// let terms = policy_loss(
///     &LossInputs {
///         shape,
///         predicted_position: &[0.0, 0.1],
///         predicted_velocity: &[3.0, 3.0],
///         label_position: &[0.0, 0.0],
///         label_velocity: &[3.0, 0.0],
///         is_pad: None,
///         mu: &[],
///         log_sigma_x2: &[],
///     },
///     &LossWeights::default(),
/// )
/// .unwrap();
/// assert!((terms.position - 0.05).abs() < 1e-12); // (0 + 0.1) / 2
/// assert!((terms.velocity - 1.5).abs() < 1e-12); // (0 + 3) / 2
/// assert!(terms.consistency.abs() < 1e-9); // 0.1 / (1/30) - 3 = 0
/// assert!((terms.total - (0.05 + 0.1 * 1.5)).abs() < 1e-9);
/// ```
pub fn policy_loss(inputs: &LossInputs<'_>, weights: &LossWeights) -> Result<LossTerms, LossError> {
    for (what, value) in [
        ("velocity", weights.velocity),
        ("consistency", weights.consistency),
        ("kl", weights.kl),
    ] {
        if !value.is_finite() {
            return Err(LossError::Weight { what, value });
        }
    }
    if !weights.dt_s.is_finite() || weights.dt_s <= 0.0 {
        return Err(LossError::Weight {
            what: "dt_s",
            value: weights.dt_s,
        });
    }
    let shape = inputs.shape;
    let n = shape.len().ok_or(LossError::Length {
        what: "shape",
        expected: usize::MAX,
        actual: 0,
    })?;
    check_len("predicted_position", n, inputs.predicted_position.len())?;
    check_len("predicted_velocity", n, inputs.predicted_velocity.len())?;
    check_len("label_position", n, inputs.label_position.len())?;
    check_len("label_velocity", n, inputs.label_velocity.len())?;
    if let Some(pad) = inputs.is_pad {
        check_len("is_pad", shape.batch * shape.steps, pad.len())?;
    }
    let position = masked_l1(
        shape,
        inputs.predicted_position,
        inputs.label_position,
        inputs.is_pad,
    );
    let velocity = masked_l1(
        shape,
        inputs.predicted_velocity,
        inputs.label_velocity,
        inputs.is_pad,
    );
    let consistency = consistency_loss(shape, inputs, weights.dt_s);
    let kl = kl_to_standard_normal(inputs.mu, inputs.log_sigma_x2, shape.batch)?;
    let total = position
        + weights.velocity * velocity
        + weights.consistency * consistency
        + weights.kl * kl;
    Ok(LossTerms {
        position,
        velocity,
        consistency,
        kl,
        total,
    })
}

fn consistency_loss(shape: ChunkShape, inputs: &LossInputs<'_>, dt_s: f64) -> f64 {
    let (steps, joints) = (shape.steps, shape.joints);
    let valid = |b: usize, h: usize| !inputs.is_pad.is_some_and(|p| p[b * steps + h]);
    let mut sum = 0.0;
    let mut terms = 0_usize;
    for b in 0..shape.batch {
        for h in 0..steps.saturating_sub(1) {
            if !valid(b, h) || !valid(b, h + 1) {
                continue;
            }
            let at = |k: usize| (b * steps + k) * joints;
            let (q0, q1, v0) = (at(h), at(h + 1), at(h));
            let norm: f64 = (0..joints)
                .map(|j| {
                    let slope = (inputs.predicted_position[q1 + j]
                        - inputs.predicted_position[q0 + j])
                        / dt_s;
                    (slope - inputs.predicted_velocity[v0 + j]).abs()
                })
                .sum();
            sum += norm;
            terms += 1;
        }
    }
    sum / terms.max(1) as f64
}

/// Where [`policy_loss_and_gradients`] writes `dL/d(input)` of the total loss, one slot per
/// input value, same layouts as [`LossInputs`].
#[derive(Debug)]
pub struct LossGradients<'a> {
    /// `dL / d q̂`.
    pub predicted_position: &'a mut [f64],
    /// `dL / d q̂d`.
    pub predicted_velocity: &'a mut [f64],
    /// `dL / d mu` (empty when there is no posterior).
    pub mu: &'a mut [f64],
    /// `dL / d log sigma^2` (empty when there is no posterior).
    pub log_sigma_x2: &'a mut [f64],
}

fn signum0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// [`policy_loss`] and the (sub)gradient of its total with respect to the predictions and
/// the posterior parameters, for a training loop's backward pass. `|x|` has derivative
/// `sign(x)`, taken as 0 at 0; padded steps get zero gradient.
///
/// # Errors
/// As [`policy_loss`], and [`LossError::Length`] naming a gradient slice whose length
/// differs from its input's.
///
/// ```
/// use tonav_policy::losses::{policy_loss_and_gradients, ChunkShape, LossGradients, LossInputs, LossWeights};
/// let shape = ChunkShape { batch: 1, steps: 1, joints: 2 };
/// let (mut gp, mut gv) = ([0.0; 2], [0.0; 2]);
/// let terms = policy_loss_and_gradients(
///     &LossInputs {
///         shape,
///         predicted_position: &[1.0, -1.0],
///         predicted_velocity: &[0.0, 0.0],
///         label_position: &[0.0, 0.0],
///         label_velocity: &[0.0, 0.0],
///         is_pad: None,
///         mu: &[],
///         log_sigma_x2: &[],
///     },
///     &LossWeights::default(),
///     &mut LossGradients { predicted_position: &mut gp, predicted_velocity: &mut gv, mu: &mut [], log_sigma_x2: &mut [] },
/// )
/// .unwrap();
/// assert_eq!(terms.position, 1.0);
/// assert_eq!(gp, [0.5, -0.5]); // sign(q̂ - q) / 2 elements
/// ```
pub fn policy_loss_and_gradients(
    inputs: &LossInputs<'_>,
    weights: &LossWeights,
    grads: &mut LossGradients<'_>,
) -> Result<LossTerms, LossError> {
    let terms = policy_loss(inputs, weights)?;
    check_len(
        "grads.predicted_position",
        inputs.predicted_position.len(),
        grads.predicted_position.len(),
    )?;
    check_len(
        "grads.predicted_velocity",
        inputs.predicted_velocity.len(),
        grads.predicted_velocity.len(),
    )?;
    check_len("grads.mu", inputs.mu.len(), grads.mu.len())?;
    check_len(
        "grads.log_sigma_x2",
        inputs.log_sigma_x2.len(),
        grads.log_sigma_x2.len(),
    )?;
    let shape = inputs.shape;
    let (steps, joints) = (shape.steps, shape.joints);
    let valid = |row: usize| !inputs.is_pad.is_some_and(|p| p[row]);
    let rows = shape.batch * steps;
    let n_valid = ((0..rows).filter(|r| valid(*r)).count() * joints).max(1) as f64;
    grads.predicted_position.fill(0.0);
    grads.predicted_velocity.fill(0.0);
    for row in (0..rows).filter(|r| valid(*r)) {
        for j in 0..joints {
            let e = row * joints + j;
            grads.predicted_position[e] =
                signum0(inputs.predicted_position[e] - inputs.label_position[e]) / n_valid;
            grads.predicted_velocity[e] = weights.velocity
                * signum0(inputs.predicted_velocity[e] - inputs.label_velocity[e])
                / n_valid;
        }
    }
    let mut terms_con = 0_usize;
    for b in 0..shape.batch {
        for h in 0..steps.saturating_sub(1) {
            if valid(b * steps + h) && valid(b * steps + h + 1) {
                terms_con += 1;
            }
        }
    }
    let scale = weights.consistency / terms_con.max(1) as f64;
    for b in 0..shape.batch {
        for h in 0..steps.saturating_sub(1) {
            let (r0, r1) = (b * steps + h, b * steps + h + 1);
            if !valid(r0) || !valid(r1) {
                continue;
            }
            for j in 0..joints {
                let (e0, e1) = (r0 * joints + j, r1 * joints + j);
                let residual = (inputs.predicted_position[e1] - inputs.predicted_position[e0])
                    / weights.dt_s
                    - inputs.predicted_velocity[e0];
                let g = scale * signum0(residual);
                grads.predicted_position[e1] += g / weights.dt_s;
                grads.predicted_position[e0] -= g / weights.dt_s;
                grads.predicted_velocity[e0] -= g;
            }
        }
    }
    let batch = shape.batch.max(1) as f64;
    for ((gm, gl), (m, l)) in grads
        .mu
        .iter_mut()
        .zip(grads.log_sigma_x2.iter_mut())
        .zip(inputs.mu.iter().zip(inputs.log_sigma_x2))
    {
        *gm = weights.kl * m / batch;
        *gl = weights.kl * -0.5 * (1.0 - l.exp()) / batch;
    }
    Ok(terms)
}

/// `mean_b sum_l -0.5 (1 + log sigma^2 - mu^2 - sigma^2)`: the KL divergence of the
/// diagonal Gaussian posterior to `N(0, I)`, as LeRobot's ACT computes it. Empty inputs
/// give 0 (no VAE).
///
/// # Errors
/// [`LossError::LatentShape`] if `mu` and `log_sigma_x2` differ in length or do not split
/// into `batch` rows.
pub fn kl_to_standard_normal(
    mu: &[f64],
    log_sigma_x2: &[f64],
    batch: usize,
) -> Result<f64, LossError> {
    let bad = LossError::LatentShape {
        mu: mu.len(),
        log_sigma_x2: log_sigma_x2.len(),
        batch,
    };
    if mu.len() != log_sigma_x2.len() {
        return Err(bad);
    }
    if mu.is_empty() {
        return Ok(0.0);
    }
    if batch == 0 || !mu.len().is_multiple_of(batch) {
        return Err(bad);
    }
    let sum: f64 = mu
        .iter()
        .zip(log_sigma_x2)
        .map(|(m, l)| -0.5 * (1.0 + l - m * m - l.exp()))
        .sum();
    Ok(sum / batch as f64)
}

/// Velocity labels by finite differences of positions recorded every `dt_s` seconds
/// (the recording rate, 1/30 s in the paper), for a dataset that did not record
/// velocities: the forward difference `(q_(k+1) - q_k) / dt`, the form
/// [`policy_loss`]'s consistency term uses, with the last frame repeating the previous
/// label (zeros for a single frame). `positions` and `out` are `[frame][joint]`. The
/// training plugin (`python/lerobot_policy_act_velocity`) applies the same rule.
///
/// # Errors
/// [`LossError::Length`] if `positions` or `out` is not a whole number of `joints`-rows of
/// the same length, [`LossError::Weight`] if `dt_s` is not finite and > 0.
///
/// ```
/// use tonav_policy::losses::velocity_labels;
/// let mut v = [0.0; 3];
/// velocity_labels(&[0.0, 0.1, 0.3], 1, 0.1, &mut v).unwrap();
/// assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] - 2.0).abs() < 1e-12 && (v[2] - 2.0).abs() < 1e-12);
/// ```
pub fn velocity_labels(
    positions: &[f64],
    joints: usize,
    dt_s: f64,
    out: &mut [f64],
) -> Result<(), LossError> {
    if !dt_s.is_finite() || dt_s <= 0.0 {
        return Err(LossError::Weight {
            what: "dt_s",
            value: dt_s,
        });
    }
    if joints == 0 || !positions.len().is_multiple_of(joints) {
        return Err(LossError::Length {
            what: "positions",
            expected: positions.len().next_multiple_of(joints.max(1)),
            actual: positions.len(),
        });
    }
    check_len("out", positions.len(), out.len())?;
    let frames = positions.len() / joints;
    for k in 0..frames {
        let (a, b) = match k {
            _ if frames == 1 => (0, 0),
            _ if k + 1 == frames => (k - 1, k),
            _ => (k, k + 1),
        };
        for j in 0..joints {
            out[k * joints + j] = (positions[b * joints + j] - positions[a * joints + j]) / dt_s;
        }
    }
    Ok(())
}
