//! `tonav eval`: a manipulation source evaluated in closed loop over seeds
//! ([`tonav::mission::evaluation`]).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use clap::{Arg, ArgAction, ArgMatches, Command};
use tonav::mission::MissionError;
use tonav::mission::evaluation::{
    EVAL_FIRST_SEED, EvalOptions, EvalReport, EvalStart, evaluate, format_eval_table,
};
use tonav::mission::sim::{SimRun, SimRunOptions, run_scenario_with, task_name};
use tonav::sim::Scenario;

use super::{check_output_dir, check_output_file, load_config, policy, scenarios};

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
        .arg(
            Arg::new("trace")
                .long("trace")
                .value_name("DIR")
                .help("Write each run's manipulation joints to DIR/<task>_seed<N>.csv (t_s, q1..q6, q_ref1..q6; for `tonav plot-joints`)"),
        )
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
    let trace_dir = m.get_one::<String>("trace").map(PathBuf::from);
    if let Some(dir) = &trace_dir {
        check_output_dir(dir)?;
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
    // Loaded and checked against every scenario's camera and task before anything runs.
    let mut policy = policy::load(m, &tasks)?;
    if let Some(dir) = m.get_one::<String>("policy") {
        check_task(Path::new(dir), &tasks, quiet)?;
    }
    let mut reports: Vec<EvalReport> = Vec::new();
    for nominal in &tasks {
        let report = evaluate(
            nominal,
            &options,
            &mut |scenario, sim_options| {
                let source = policy::prepare(policy.as_mut(), scenario)?;
                let options = SimRunOptions {
                    record_trace: trace_dir.is_some(),
                    ..sim_options.clone()
                };
                let run = run_scenario_with(
                    scenario,
                    &config,
                    &options,
                    source,
                    &mut |_, _| {},
                    interrupt,
                )?;
                if let Some(dir) = &trace_dir {
                    write_joint_trace(&run, dir)?;
                }
                Ok(run)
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

/// Refuses a checkpoint trained on another task's demonstrations, where that can be told:
/// `lerobot-train` writes `train_config.json` beside the weights, naming the dataset's
/// root, and a `tonav teleop --record` dataset names its task in `meta/info.json`
/// ([`tonav::teleop::sim::TASK_KEY`]). Says so when it cannot be told (the dataset moved,
/// or was recorded before the key existed).
fn check_task(dir: &Path, tasks: &[Scenario], quiet: bool) -> Result<(), MissionError> {
    let read = |path: &Path| -> Option<serde_json::Value> {
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
    };
    let root = read(&dir.join("train_config.json")).and_then(|c| {
        c.pointer("/dataset/root")
            .and_then(serde_json::Value::as_str)
            .map(PathBuf::from)
    });
    let trained = root.as_ref().and_then(|r| {
        read(&r.join("meta/info.json")).and_then(|i| {
            i.get(tonav::teleop::sim::TASK_KEY)
                .and_then(serde_json::Value::as_str)
                .map(str::to_owned)
        })
    });
    let Some(trained) = trained else {
        if !quiet {
            println!(
                "policy: its training task is not known (no train_config.json naming a dataset \
                 with `{}`): not checked",
                tonav::teleop::sim::TASK_KEY
            );
        }
        return Ok(());
    };
    for s in tasks {
        let task = task_name(s.task.kind);
        if task != trained {
            return Err(MissionError::config(
                "--policy",
                format!(
                    "the checkpoint was trained on `{trained}` demonstrations ({}), not on `{task}`",
                    root.as_deref().unwrap_or(dir).display()
                ),
            ));
        }
    }
    Ok(())
}

/// Writes the manipulation's joints of `run` to `dir/<task>_seed<N>.csv`.
fn write_joint_trace(run: &SimRun, dir: &Path) -> Result<(), MissionError> {
    use std::fmt::Write as _;
    let path = dir.join(format!("{}_seed{}.csv", run.report.task, run.scenario.seed));
    let mut text =
        String::from("t_s,q1,q2,q3,q4,q5,q6,q_ref1,q_ref2,q_ref3,q_ref4,q_ref5,q_ref6\n");
    for t in &run.trace {
        let (Some(q), Some(r)) = (t.record.q_rad, t.record.q_ref_rad) else {
            continue;
        };
        let _ = write!(text, "{}", t.record.t_s);
        for v in q.iter().chain(r.iter()) {
            let _ = write!(text, ",{v}");
        }
        text.push('\n');
    }
    std::fs::write(&path, text).map_err(|e| MissionError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}
