//! The one error type of `tonav-filter`.

use tonav_core::Timestamp;

/// What was wrong with a value handed to the estimator, naming the value.
///
/// Every method that returns this error leaves the estimator exactly as it was before
/// the call (bit for bit). A measurement that is merely *implausible* is not an error:
/// the chi-square gate reports it as [`GateOutcome::Rejected`](crate::GateOutcome).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FilterError {
    /// A quantity that must be finite was NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NotFinite {
        /// Which quantity.
        what: &'static str,
        /// The rejected value (converted to `f64`).
        value: f64,
    },
    /// A quantity that must be strictly positive (or non-negative) was not.
    #[error("{what} must be {bound}, got {value}")]
    OutOfRange {
        /// Which quantity.
        what: &'static str,
        /// The rejected value (converted to `f64`).
        value: f64,
        /// The admissible range, in words (`"> 0"`, `">= 0"`, `"in (0, 1)"`).
        bound: &'static str,
    },
    /// A covariance matrix whose transpose differs from it by more than rounding.
    #[error(
        "{what} is not symmetric: entries ({row}, {col}) and ({col}, {row}) differ by {asymmetry}"
    )]
    NotSymmetric {
        /// Which matrix.
        what: &'static str,
        /// Row of the worst entry.
        row: usize,
        /// Column of the worst entry.
        col: usize,
        /// `|a[row][col] - a[col][row]|`.
        asymmetry: f64,
    },
    /// A covariance matrix that is not positive definite.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A rotation whose quaternion is not of unit norm.
    #[error("camera motion rotation quaternion has norm {norm}, expected 1")]
    NotUnitRotation {
        /// The quaternion's norm.
        norm: f64,
    },
    /// `predict` was called with a time that is not after the last prediction.
    #[error("time must increase: {now:?} is not after the filter time {last:?}")]
    TimeNotIncreasing {
        /// The time given.
        now: Timestamp,
        /// The filter's current time.
        last: Timestamp,
    },
    /// An observation captured after the filter's current time.
    #[error("observation captured at {capture:?} lies after the filter time {now:?}")]
    ObservationFromFuture {
        /// The observation's capture time.
        capture: Timestamp,
        /// The filter's current time.
        now: Timestamp,
    },
    /// An observation captured before the oldest instant the history can still handle.
    #[error(
        "observation captured at {capture:?} is older than the history allows (oldest usable {oldest:?})"
    )]
    ObservationTooOld {
        /// The observation's capture time.
        capture: Timestamp,
        /// The oldest capture time the estimator accepts now.
        oldest: Timestamp,
    },
    /// A history capacity (const generic) too small to work with.
    #[error("{what} capacity must be at least {min}, got {capacity}")]
    CapacityTooSmall {
        /// Which capacity.
        what: &'static str,
        /// The capacity given.
        capacity: usize,
        /// The minimum.
        min: usize,
    },
    /// Fewer points than a fit needs.
    #[error("{what} needs at least {min} points, got {got}")]
    TooFewPoints {
        /// Which fit.
        what: &'static str,
        /// The number of points given.
        got: usize,
        /// The minimum.
        min: usize,
    },
    /// Points whose spread does not determine a plane seen from the camera: coincident
    /// or collinear points (a small ratio of the second to the largest principal
    /// spread), or a plane through the camera centre (seen edge-on).
    #[error("degenerate geometry: {what} is {value}, must be at least {min}")]
    DegenerateGeometry {
        /// Which measure of the spread.
        what: &'static str,
        /// Its value (dimensionless).
        value: f64,
        /// The least value accepted.
        min: f64,
    },
    /// A robust fit kept too small a fraction of the points as inliers.
    #[error(
        "only {inliers} of {points} points are inliers (at least a fraction {min_fraction} needed)"
    )]
    TooManyOutliers {
        /// Points within the inlier threshold of the fitted model.
        inliers: usize,
        /// Points given.
        points: usize,
        /// The least inlier fraction accepted.
        min_fraction: f64,
    },
    /// A direction that must be a unit vector is not (to a relative `1e-6`).
    #[error("{what} has norm {norm}, expected 1")]
    NotUnitVector {
        /// Which direction.
        what: &'static str,
        /// Its norm.
        norm: f64,
    },
}
