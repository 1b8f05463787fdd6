//! dora-rs nodes for TONAV-rs, and the message contracts they share with the dora node
//! hub (the RealSense camera node, the SAM2 node).
//!
//! ```
//! use tonav_dora::contract::{MaskAnswer, decode_masks, encode_masks};
//! use tonav_dora::tonav_core::Timestamp;
//!
//! // A mask as the SAM2 hub node sends it (Boolean H·W), stamped with the capture time
//! // of the frame it was computed on.
//! let answer = MaskAnswer {
//!     captured_at: Timestamp::from_nanos(1_766_400_000_000_000_000),
//!     request: Some(3),
//!     size: (2, 2),
//!     mask: Some(vec![0, 1, 1, 0]),
//!     latency_s: None,
//!     lost: false,
//! };
//! let (array, metadata) = encode_masks(&answer);
//! assert_eq!(decode_masks(&array, &metadata)?, answer);
//! # Ok::<(), tonav_dora::contract::Refused>(())
//! ```
//!
//! The binaries:
//! - `tonav-dora-mission` ([`mission_node`]): the mission, with its camera and segmenter
//!   over the dataflow, and the simulator's or the real arm and base;
//! - `tonav-dora-sim` ([`sim_node`]): the built-in simulator;
//! - `tonav-dora-sim-segmenter` ([`segmenter_node`]): its ground-truth segmenter.
//!
//! The dataflows that connect them are in the repository's `dataflows/` folder; the
//! crate's README has the contracts' tables.

pub mod contract;
pub mod link;
pub mod mission_node;
pub mod segmenter_node;
pub mod sim_node;

/// The core types, re-exported for the examples.
pub use tonav_core;

/// Why a node stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// A file, a scenario or an option is wrong.
    #[error("{0}")]
    Setup(String),
    /// dora refused (no daemon, an output that could not be sent).
    #[error("dora: {0}")]
    Dora(String),
    /// The mission failed.
    #[error(transparent)]
    Mission(tonav::mission::MissionError),
}
