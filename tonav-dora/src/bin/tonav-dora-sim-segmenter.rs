//! The simulated segmenter node: `tonav-dora-sim-segmenter --scenario FILE [--seed N]
//! [--abort-after-requests N [--fault-marker FILE]]`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Arg, Command, value_parser};
use tonav_dora::segmenter_node::{SegmenterNodeOptions, run};
use tonav_dora::{ScenarioChoice, exit_code};

fn main() -> ExitCode {
    let m = ScenarioChoice::args(
        Command::new("tonav-dora-sim-segmenter")
            .about("The TONAV-rs simulator's ground-truth segmenter as a dora node"),
    )
    .arg(
        Arg::new("abort-after-requests")
            .long("abort-after-requests")
            .value_name("N")
            .value_parser(value_parser!(u64))
            .help("fault for tests: abort the process on the N-th request"),
    )
    .arg(
        Arg::new("fault-marker")
            .long("fault-marker")
            .value_name("FILE")
            .help("with --abort-after-requests: abort only if FILE does not exist (and create it)"),
    )
    .get_matches();
    let options = SegmenterNodeOptions {
        scenario: ScenarioChoice::from_matches(&m),
        abort_after_requests: m.get_one::<u64>("abort-after-requests").copied(),
        fault_marker: m.get_one::<String>("fault-marker").map(PathBuf::from),
    };
    exit_code("tonav-dora-sim-segmenter", run(&options))
}
