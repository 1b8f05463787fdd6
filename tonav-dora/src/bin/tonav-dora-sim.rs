//! The simulator node: `tonav-dora-sim --scenario FILE [--seed N] [--real-time-factor F]
//! [--camera-stall START_S:DURATION_S]`.

use std::process::ExitCode;

use clap::{Arg, Command, value_parser};
use tonav_dora::sim_node::{SimNodeOptions, run};
use tonav_dora::{ScenarioChoice, exit_code};

fn parse_window(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: START_S:DURATION_S"))?;
    let a: f64 = a.parse().map_err(|e| format!("{a:?}: {e}"))?;
    let b: f64 = b.parse().map_err(|e| format!("{b:?}: {e}"))?;
    if a.is_finite() && b.is_finite() && a >= 0.0 && b > 0.0 {
        Ok((a, b))
    } else {
        Err(format!("{s:?}: START_S >= 0 and DURATION_S > 0"))
    }
}

fn main() -> ExitCode {
    let m = ScenarioChoice::args(
        Command::new("tonav-dora-sim").about("The TONAV-rs simulator as a dora node"),
    )
    .arg(
        Arg::new("real-time-factor")
            .long("real-time-factor")
            .value_parser(value_parser!(f64))
            .help("keep simulated time at most F times as fast as the wall clock"),
    )
    .arg(
        Arg::new("camera-stall")
            .long("camera-stall")
            .value_name("START_S:DURATION_S")
            .value_parser(parse_window)
            .help("fault: send no frames in this window of simulated time"),
    )
    .get_matches();
    let options = SimNodeOptions {
        scenario: ScenarioChoice::from_matches(&m),
        real_time_factor: m.get_one::<f64>("real-time-factor").copied(),
        camera_stall_s: m.get_one::<(f64, f64)>("camera-stall").copied(),
    };
    exit_code("tonav-dora-sim", run(&options))
}
