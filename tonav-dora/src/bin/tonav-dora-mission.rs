//! The mission node: `tonav-dora-mission (--sim | --robot --arm CAN --base go2[:ADDR])
//! --scenario FILE [--seed N] [--config FILE] [--report FILE] [--stats FILE]`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Arg, ArgAction, ArgGroup, Command, value_parser};
use tonav_dora::ScenarioChoice;
use tonav_dora::mission_node::{MissionDevices, MissionNodeOptions, run};

fn parse_base(spec: &str) -> Result<Option<std::net::IpAddr>, String> {
    let (kind, addr) = spec.split_once(':').unwrap_or((spec, ""));
    if kind != "go2" {
        return Err(format!(
            "unknown base {kind:?}: the only base driver is go2"
        ));
    }
    if addr.is_empty() {
        return Ok(None);
    }
    addr.parse().map(Some).map_err(|_| {
        format!("{addr:?} is not an IP address (this machine's on the robot's network)")
    })
}

fn main() -> ExitCode {
    let m = ScenarioChoice::args(
        Command::new("tonav-dora-mission").about("The TONAV-rs mission as a dora node"),
    )
    .arg(
        Arg::new("sim")
            .long("sim")
            .action(ArgAction::SetTrue)
            .help("drive the simulator node's arm and base, in lockstep with it"),
    )
    .arg(
        Arg::new("robot")
            .long("robot")
            .action(ArgAction::SetTrue)
            .requires("arm")
            .help("drive the real arm (SocketCAN) and base (DDS)"),
    )
    .group(
        ArgGroup::new("devices")
            .args(["sim", "robot"])
            .required(true),
    )
    .arg(Arg::new("arm").long("arm").value_name("CAN"))
    .arg(
        Arg::new("base")
            .long("base")
            .value_name("go2[:ADDR]")
            .value_parser(parse_base),
    )
    .arg(Arg::new("config").long("config").value_name("FILE"))
    .arg(Arg::new("report").long("report").value_name("FILE"))
    .arg(Arg::new("stats").long("stats").value_name("FILE"))
    .arg(
        Arg::new("answer-wait-s")
            .long("answer-wait-s")
            .value_parser(value_parser!(f64))
            .default_value("2.0")
            .help("lockstep: wait this long (wall clock) for a mask answer"),
    )
    .get_matches();
    let path = |k: &str| m.get_one::<String>(k).map(PathBuf::from);
    let devices = if m.get_flag("robot") {
        MissionDevices::Robot {
            arm: m.get_one::<String>("arm").cloned().unwrap_or_default(),
            base: m.get_one::<Option<std::net::IpAddr>>("base").copied(),
        }
    } else {
        MissionDevices::Sim
    };
    let options = MissionNodeOptions {
        devices,
        scenario: ScenarioChoice::from_matches(&m),
        config: path("config"),
        report: path("report"),
        stats: path("stats"),
        answer_wait_s: m.get_one::<f64>("answer-wait-s").copied().unwrap_or(2.0),
    };
    match run(&options) {
        Ok(run) => {
            let r = &run.report;
            println!(
                "mission {}: {} (frames {}, answers {}, refused {})",
                r.task,
                if r.success { "success" } else { "failed" },
                run.stats.frames,
                run.stats.answers,
                run.stats.refused.total()
            );
            if r.success {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("tonav-dora-mission: {e}");
            ExitCode::FAILURE
        }
    }
}
