//! The one error type of `tonav-core`.

/// What was wrong with a value handed to `tonav-core`, naming the value.
///
/// The perception variants ([`CoreError::EmptyMask`], [`CoreError::NoValidDepth`]) are the
/// ordinary "no observation this frame" outcomes of
/// [`MaskObservation::from_mask`](crate::MaskObservation::from_mask): callers usually skip
/// the frame rather than fail.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// A time in seconds that is not finite or does not fit the integer nanosecond range.
    #[error("time {secs} s is not finite or out of the representable range")]
    InvalidTime {
        /// The rejected value, in seconds.
        secs: f64,
    },
    /// A quantity that must be finite was NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NotFinite {
        /// Which quantity.
        what: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A quantity that must be strictly positive was not.
    #[error("{what} must be > 0, got {value}")]
    NotPositive {
        /// Which quantity.
        what: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A lower bound above its upper bound (or equal where a range must be open).
    #[error("{what}: lower bound {min} must be below upper bound {max}")]
    InvalidRange {
        /// Which quantity.
        what: &'static str,
        /// The lower bound.
        min: f64,
        /// The upper bound.
        max: f64,
    },
    /// A joint limit that is not finite or not ordered.
    #[error("joint {joint}: {what} limit is invalid ({value})")]
    InvalidJointLimit {
        /// Zero-based joint index.
        joint: usize,
        /// Which limit (`"position"`, `"velocity"`, `"effort"`).
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// An image dimension of zero or an image buffer whose length does not match its size.
    #[error("{what}: {width}x{height} image needs {expected} values, buffer has {actual}")]
    ImageSize {
        /// Which image.
        what: &'static str,
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// `width * height` times the values per pixel (1, or 3 for RGB8).
        expected: usize,
        /// The buffer length given.
        actual: usize,
    },
    /// Two images (or an image and the camera intrinsics) of different sizes.
    #[error("{what}: size {width}x{height} does not match {other_width}x{other_height}")]
    SizeMismatch {
        /// Which pair.
        what: &'static str,
        /// Width of the first.
        width: u32,
        /// Height of the first.
        height: u32,
        /// Width of the second.
        other_width: u32,
        /// Height of the second.
        other_height: u32,
    },
    /// Caller scratch space too small for the work asked.
    #[error("scratch buffer holds {actual} values, {needed} needed")]
    ScratchTooSmall {
        /// Values needed.
        needed: usize,
        /// Values available.
        actual: usize,
    },
    /// The mask selects no pixel.
    #[error("mask is empty")]
    EmptyMask,
    /// No depth inside the mask is valid (all zero, NaN or outside the valid range).
    #[error("none of the {mask_pixels} mask pixels has a valid depth")]
    NoValidDepth {
        /// Number of pixels in the mask.
        mask_pixels: usize,
    },
    /// A fixed-capacity container is full.
    #[error("capacity of {capacity} is exhausted")]
    CapacityExceeded {
        /// The capacity.
        capacity: usize,
    },
    /// A matrix that should be a rotation is not orthonormal with determinant +1.
    #[error("not a rotation: |R^T R - I| = {orthonormality_error}, det R = {determinant}")]
    NotARotation {
        /// Largest entry of `|R^T R - I|`.
        orthonormality_error: f64,
        /// `det R`.
        determinant: f64,
    },
}
