//! Perception that runs beside the devices, not a device itself: the asynchronous
//! [`Segmenter`] trait (the SAM2 role), which turns a camera frame and a text query into
//! a late mask. Implementations: the simulator's ground-truth segmenter, or a client of
//! a segmentation server. (Also re-exported at the crate root.)

use tonav_core::{Mask, Timestamp};

use crate::{ErrorType, RgbdFrame};

/// Identifies one submitted segmentation request; ids increase with each submission.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SegmentRequestId(pub u64);

/// The answer to one request, borrowed from the segmenter until the next poll.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segmentation<'a> {
    /// The request this answers.
    pub request: SegmentRequestId,
    /// The *capture* stamp of the frame the mask was computed on (not the time the
    /// answer arrived): a delayed-measurement filter needs exactly this.
    pub captured_at: Timestamp,
    /// The target's mask, same size as the frame; `None` if the target was not found.
    pub mask: Option<Mask<'a>>,
    /// The segmenter's confidence in `[0, 1]`, if it gives one.
    pub score: Option<f64>,
}

/// A segmenter that works in the background: submit a frame and a text query, then
/// poll for the mask, which comes back late (tens to hundreds of ms).
///
/// Neither method blocks. An implementation may drop a pending request when a newer
/// one is submitted (the control loop only wants the freshest mask); every answer
/// names its request and the capture stamp of its frame.
pub trait Segmenter: ErrorType {
    /// Submits `frame` (copied as needed; the borrow ends on return) with a text
    /// `query` naming the target ("the drawer handle").
    ///
    /// # Errors
    /// [`crate::ErrorKind::Disconnected`] if the backend is gone, others per implementation.
    fn submit(
        &mut self,
        frame: &RgbdFrame<'_>,
        query: &str,
    ) -> Result<SegmentRequestId, Self::Error>;

    /// The next finished answer, if any.
    ///
    /// # Errors
    /// As [`Segmenter::submit`].
    fn poll(&mut self) -> Result<Option<Segmentation<'_>>, Self::Error>;
}

impl<T: Segmenter + ?Sized> Segmenter for &mut T {
    fn submit(
        &mut self,
        frame: &RgbdFrame<'_>,
        query: &str,
    ) -> Result<SegmentRequestId, Self::Error> {
        T::submit(self, frame, query)
    }
    fn poll(&mut self) -> Result<Option<Segmentation<'_>>, Self::Error> {
        T::poll(self)
    }
}
