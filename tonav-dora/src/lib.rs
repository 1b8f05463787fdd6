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

/// The scenario file a node runs (the simulator's world, the segmenter's objects, the
/// mission's task), and the seed to run it with; every node of one run gets the same.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScenarioChoice {
    /// The scenario file (TOML).
    pub path: std::path::PathBuf,
    /// A seed instead of the scenario's.
    pub seed: Option<u64>,
}

impl ScenarioChoice {
    /// Loads the scenario, with the seed set.
    ///
    /// # Errors
    /// [`NodeError::Setup`] naming the file.
    pub fn load(&self) -> Result<tonav_sim::Scenario, NodeError> {
        let mut scenario = tonav_sim::Scenario::from_file(&self.path)
            .map_err(|e| NodeError::Setup(format!("{}: {e}", self.path.display())))?;
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        Ok(scenario)
    }

    /// Adds `--scenario FILE` (required) and `--seed N` to a command line.
    #[must_use]
    pub fn args(command: clap::Command) -> clap::Command {
        command
            .arg(
                clap::Arg::new("scenario")
                    .long("scenario")
                    .value_name("FILE")
                    .required(true),
            )
            .arg(
                clap::Arg::new("seed")
                    .long("seed")
                    .value_parser(clap::value_parser!(u64)),
            )
    }

    /// The choice from a command line built with [`ScenarioChoice::args`].
    #[must_use]
    pub fn from_matches(m: &clap::ArgMatches) -> Self {
        Self {
            path: m
                .get_one::<String>("scenario")
                .map(std::path::PathBuf::from)
                .unwrap_or_default(),
            seed: m.get_one::<u64>("seed").copied(),
        }
    }
}

/// The exit status of a node's `main`: success, or the error said on stderr with the
/// node's name and status 1.
#[must_use]
pub fn exit_code(node: &str, result: Result<(), NodeError>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{node}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The next input of a node's event stream, in the order the inputs arrived; `None`
/// once the node is told to stop or the stream ends.
pub(crate) fn next_input(
    events: &mut dora_node_api::EventStream,
) -> Option<(
    dora_node_api::dora_core::config::DataId,
    dora_node_api::Metadata,
    dora_node_api::DoraArray,
)> {
    use dora_node_api::futures::StreamExt;
    loop {
        match dora_node_api::futures::executor::block_on(events.next())? {
            dora_node_api::Event::Input { id, metadata, data } => {
                return Some((id, metadata, data));
            }
            dora_node_api::Event::Stop(_) => return None,
            _ => {}
        }
    }
}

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

impl From<tonav_sim::SimError> for NodeError {
    fn from(e: tonav_sim::SimError) -> Self {
        Self::Setup(format!("simulator: {e}"))
    }
}
