//! `tonav eval`: a manipulation source evaluated in closed loop over seeds
//! ([`tonav::mission::evaluation`]).

use std::path::Path;
use std::sync::atomic::AtomicBool;

use clap::{Arg, ArgAction, ArgMatches, Command};
use tonav::mission::MissionError;
use tonav::mission::evaluation::{
    EVAL_FIRST_SEED, EvalOptions, EvalReport, EvalStart, evaluate, format_eval_table,
};
use tonav::mission::sim::run_scenario_with;

use super::{check_output_file, load_config, policy, scenarios};

pub(crate) fn cli() -> Command {
    Command::new("eval")
        .about(
            "Evaluates the manipulation (an ACT checkpoint, or the scenario's demonstration \
             replayed blind) over seeds, from randomised starts",
        )
        .arg(
            Arg::new("task")
                .long("task")
                .value_parser(["drawer", "lamp", "toilet-lid", "all"])
                .default_value("all")
                .conflicts_with("scenario"),
        )
        .arg(
            Arg::new("scenario")
                .long("scenario")
                .value_name("FILE")
                .help("Evaluate on this scenario file instead of --task's"),
        )
        .arg(
            Arg::new("policy")
                .long("policy")
                .value_name("DIR")
                .help("The LeRobot ACT checkpoint (pretrained_model/; feature act); without it the scenario's demonstration is replayed blind"),
        )
        .arg(
            Arg::new("policy-latency-ms")
                .long("policy-latency-ms")
                .value_name("MS")
                .value_parser(clap::value_parser!(f64))
                .requires("policy")
                .help("Deliver each chunk MS after its observation (default: the measured forward time)"),
        )
        .arg(
            Arg::new("seeds")
                .long("seeds")
                .value_parser(clap::value_parser!(u64).range(1..))
                .default_value("20")
                .help("Runs per task (at least 1)"),
        )
        .arg(
            Arg::new("first-seed")
                .long("first-seed")
                .value_parser(clap::value_parser!(u64))
                .default_value("1000000")
                .help("The first run's seed (recordings use seeds from 0)"),
        )
        .arg(
            Arg::new("full-navigation")
                .long("full-navigation")
                .action(ArgAction::SetTrue)
                .help("Run the whole mission in the drawn world instead of starting at the drawn ready pose"),
        )
        .arg(Arg::new("json").long("json").value_name("FILE"))
        .arg(Arg::new("config").long("config").value_name("FILE"))
        .arg(
            Arg::new("quiet")
                .long("quiet")
                .action(ArgAction::SetTrue)
                .help("Print only the tables"),
        )
}

/// Runs `tonav eval`; `Ok(false)` if Ctrl-C cut it short.
pub(crate) fn run(m: &ArgMatches, interrupt: &AtomicBool) -> Result<bool, MissionError> {
    let config = load_config(m)?;
    if let Some(path) = m.get_one::<String>("json") {
        check_output_file(Path::new(path))?;
    }
    let quiet = m.get_flag("quiet");
    let options = EvalOptions {
        first_seed: m
            .get_one::<u64>("first-seed")
            .copied()
            .unwrap_or(EVAL_FIRST_SEED),
        seeds: m.get_one::<u64>("seeds").copied().unwrap_or(20),
        start: if m.get_flag("full-navigation") {
            EvalStart::Navigation
        } else {
            EvalStart::ReadyPose
        },
    };
    let tasks = scenarios(m)?;
    // Loaded and checked against every scenario's camera before anything runs.
    let mut policy = policy::load(m, &tasks)?;
    let mut reports: Vec<EvalReport> = Vec::new();
    for nominal in &tasks {
        let report = evaluate(
            nominal,
            &options,
            &mut |scenario, sim_options| {
                let source = policy::prepare(policy.as_mut(), scenario)?;
                run_scenario_with(
                    scenario,
                    &config,
                    sim_options,
                    source,
                    &mut |_, _| {},
                    interrupt,
                )
            },
            &mut |line| {
                if !quiet {
                    println!("{line}");
                }
            },
            interrupt,
        )?;
        println!("{}", format_eval_table(&report));
        let stop = report.interrupted;
        reports.push(report);
        if stop {
            break;
        }
    }
    if let Some(path) = m.get_one::<String>("json") {
        let io = |message: String| MissionError::Io {
            path: path.clone(),
            message,
        };
        let text = serde_json::to_string_pretty(&reports).map_err(|e| io(e.to_string()))?;
        std::fs::write(path, text).map_err(|e| io(e.to_string()))?;
        println!("evaluation written to {path}");
    }
    Ok(!reports.iter().any(|r| r.interrupted))
}
