//! `tonav`: the whole mission end to end, in the built-in simulator by default.
//!
//! ```text
//! cargo run --release --example tonav -- sim --task all
//! cargo run --release --example tonav -- sim --task drawer --seed 7 --json drawer.json
//! cargo run --release --example tonav -- config --print-default > tonav.toml
//! cargo run --release --example tonav -- teleop --master sim --follower sim --record /tmp/teleop
//! cargo run --release --example tonav --features act -- eval --task drawer --policy DIR --seeds 20
//! cargo run --release --example tonav --features go2 -- robot --dry-run --base go2 --task drawer --frames frames.txt
//! ```
//!
//! A thin command line over [`tonav::mission`]: planning, the control loop and the
//! report live in the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Arg, ArgAction, ArgMatches, Command};

#[path = "tonav/ablate.rs"]
mod ablate;
#[path = "tonav/bench.rs"]
mod bench;
#[path = "tonav/eval.rs"]
mod eval;
#[path = "tonav/plot.rs"]
mod plot;
#[cfg(feature = "ppcot")]
#[path = "tonav/ppcot.rs"]
mod ppcot;
#[path = "tonav/robot.rs"]
mod robot;
#[path = "tonav/teleop.rs"]
mod teleop;
use tonav::mission::sim::{SimRunOptions, run_scenario_with};
use tonav::mission::{MissionConfig, MissionError, MissionReport, format_table};
use tonav::sim::Scenario;

const TASKS: [(&str, &str); 3] = [
    ("drawer", "drawer.toml"),
    ("lamp", "lamp.toml"),
    ("toilet-lid", "toilet_lid.toml"),
];

fn cli() -> Command {
    Command::new("tonav")
        .about("TONAV-rs: manipulation-ready navigation and sustained-contact manipulation")
        .subcommand_required(true)
        .subcommand(
            Command::new("sim")
                .about("Runs the mission in the built-in simulator")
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
                        .help("Run this scenario file instead of --task's"),
                )
                .arg(
                    Arg::new("seed")
                        .long("seed")
                        .value_parser(clap::value_parser!(u64)),
                )
                .arg(Arg::new("json").long("json").value_name("FILE"))
                .arg(
                    Arg::new("plot")
                        .long("plot")
                        .value_name("DIR")
                        .help("Write PNG plots per task into DIR"),
                )
                .arg(Arg::new("config").long("config").value_name("FILE"))
                .arg(
                    Arg::new("policy")
                        .long("policy")
                        .value_name("DIR")
                        .help("Manipulate with this LeRobot ACT checkpoint (pretrained_model/; feature act)"),
                )
                .arg(
                    Arg::new("policy-latency-ms")
                        .long("policy-latency-ms")
                        .value_name("MS")
                        .value_parser(clap::value_parser!(f64))
                        .requires("policy")
                        .help("Deliver each ACT chunk MS after its observation (default: the measured forward time)"),
                )
                .arg(
                    Arg::new("ppcot-url")
                        .long("ppcot-url")
                        .value_name("URL")
                        .env("TONAV_PPCOT_URL")
                        .help("Plan with PP-CoT at this chat-completions base URL (feature ppcot)"),
                )
                .arg(
                    Arg::new("ppcot-model")
                        .long("ppcot-model")
                        .value_name("MODEL")
                        .env("TONAV_PPCOT_MODEL")
                        .help("The PP-CoT model name"),
                )
                .arg(
                    Arg::new("ablate")
                        .long("ablate")
                        .action(ArgAction::SetTrue)
                        .help("Run the ablations (delay mode, safety filter, kd = 0) over seeds"),
                )
                .arg(
                    Arg::new("seeds")
                        .long("seeds")
                        .value_parser(clap::value_parser!(u64).range(1..))
                        .default_value("20")
                        .help("Seeds per ablation cell (at least 1)"),
                )
                .arg(
                    Arg::new("threads")
                        .long("threads")
                        .value_parser(clap::value_parser!(usize))
                        .help("Worker threads for --ablate (default: all cores)"),
                )
                .arg(ablate::condition_arg())
                .arg(ablate::perturb_arg())
                .arg(
                    Arg::new("quiet")
                        .long("quiet")
                        .action(ArgAction::SetTrue)
                        .help("Print only the final tables"),
                ),
        )
        .subcommand(
            Command::new("bench-loop")
                .about("Runs the 220 Hz control loop against the simulator in real time")
                .arg(
                    Arg::new("seconds")
                        .long("seconds")
                        .value_parser(positive_finite)
                        .default_value("5"),
                )
                .arg(
                    Arg::new("rate")
                        .long("rate")
                        .value_parser(positive_finite)
                        .default_value("220"),
                ),
        )
        .subcommand(robot::cli())
        .subcommand(
            Command::new("config")
                .about("Prints or checks the mission configuration")
                .arg(
                    Arg::new("print-default")
                        .long("print-default")
                        .action(ArgAction::SetTrue),
                )
                .arg(Arg::new("check").long("check").value_name("FILE")),
        )
        .subcommand(teleop_cli())
        .subcommand(eval::cli())
        .subcommand(
            Command::new("plot-joints")
                .about("Plots joints 1-3 of `tonav eval --trace` CSVs against each other (Fig. 8)")
                .arg(Arg::new("out").long("out").value_name("PNG").required(true))
                .arg(Arg::new("title").long("title").default_value("joints 1-3"))
                .arg(
                    Arg::new("series")
                        .value_name("LABEL=CSV")
                        .num_args(1..)
                        .required(true)
                        .help("A label and a trace file, e.g. ACT=trace/drawer_seed1000000.csv"),
                ),
        )
}

/// `tonav plot-joints`: each series' measured joints 1-3, its time from its first sample.
fn plot_joints_cmd(m: &ArgMatches) -> Result<bool, MissionError> {
    let out = PathBuf::from(
        m.get_one::<String>("out")
            .map_or("joints.png", String::as_str),
    );
    check_output_file(&out)?;
    let mut series = Vec::new();
    for arg in m.get_many::<String>("series").into_iter().flatten() {
        let (label, file) = arg.split_once('=').ok_or_else(|| {
            MissionError::config("plot-joints", format!("`{arg}`: expected LABEL=CSV"))
        })?;
        let io = |message: String| MissionError::Io {
            path: file.to_owned(),
            message,
        };
        let text = std::fs::read_to_string(file).map_err(|e| io(e.to_string()))?;
        let mut points = Vec::new();
        for (n, row) in text.lines().enumerate().skip(1) {
            let v: Vec<f64> = row
                .split(',')
                .map(str::parse)
                .collect::<Result<_, _>>()
                .map_err(|e| io(format!("line {}: {e}", n + 1)))?;
            if v.len() < 4 {
                return Err(io(format!(
                    "line {}: {} values, expected 13",
                    n + 1,
                    v.len()
                )));
            }
            points.push((v[0], [v[1], v[2], v[3]]));
        }
        let Some(&(t0, _)) = points.first() else {
            return Err(io("no samples".into()));
        };
        for p in &mut points {
            p.0 -= t0;
        }
        series.push((label.to_owned(), points));
    }
    let font = plot::init_font();
    let title = m.get_one::<String>("title").map_or("", String::as_str);
    plot::joints_comparison(&series, title, &out, font).map_err(|e| MissionError::Io {
        path: out.display().to_string(),
        message: e.to_string(),
    })?;
    println!("plot written to {}", out.display());
    Ok(true)
}

/// A number that is finite and > 0 (durations, rates).
fn positive_finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        Ok(x) => Err(format!("{x} is not a finite number > 0")),
        Err(e) => Err(e.to_string()),
    }
}

/// `tonav teleop`: AVTF teleoperation (library: `tonav::teleop`).
fn teleop_cli() -> Command {
    let arm = |name: &'static str| {
        Arg::new(name)
            .long(name)
            .value_name("sim|IFACE")
            .default_value("sim")
            .help(
                "sim (the simulator, a scripted operator), or a SocketCAN interface with a \
                 Piper on it (feature socketcan; both arms then, e.g. --master can0 \
                 --follower can1)",
            )
    };
    Command::new("teleop")
        .about("Master-follower teleoperation (scripted operator in the simulator): Fig. 2 statistics, LeRobot recording")
        .arg(arm("master"))
        .arg(arm("follower"))
        .arg(Arg::new("task").long("task").value_parser(["drawer", "lamp", "toilet-lid", "all"]).default_value("all"))
        .arg(Arg::new("record").long("record").value_name("DIR").help("Record DIR/<task>/ LeRobot v3.0 datasets"))
        .arg(Arg::new("episodes").long("episodes").value_parser(clap::value_parser!(usize)).default_value("10"))
        .arg(Arg::new("position-only").long("position-only").action(ArgAction::SetTrue))
        .arg(
            Arg::new("thumbnail")
                .long("thumbnail")
                .action(ArgAction::SetTrue)
                .help("With --record in the simulator: also record observation.environment_state, the camera's 16x12 RGB-D thumbnail (768 values), for policies trained without the image (CPU-sized; see README, Table II)"),
        )
        .arg(
            Arg::new("seconds")
                .long("seconds")
                .value_parser(positive_finite)
                .default_value("60")
                .help("With two CAN interfaces: how long the session runs at most, s (Ctrl-C ends it sooner)"),
        )
        .arg(
            Arg::new("randomize")
                .long("randomize")
                .action(ArgAction::SetTrue)
                .help("Randomised scripted-expert demonstrations (object pose and parameters, base pose from the approach-end distribution; IK from the actual base pose) instead of the Fig. 2 comparison and the fixed replay; with --record, each episode's draw goes to DIR/<task>/meta/tonav_episodes.jsonl"),
        )
}

fn teleop_cmd(m: &ArgMatches, interrupt: &Arc<AtomicBool>) -> Result<bool, MissionError> {
    let arm = |name| m.get_one::<String>(name).map_or("sim", String::as_str);
    match (arm("master"), arm("follower")) {
        ("sim", "sim") => {}
        ("sim", _) | (_, "sim") => {
            return Err(MissionError::Refused(
                "--master and --follower are both `sim` or both CAN interfaces".into(),
            ));
        }
        (master, follower) => {
            if m.get_flag("thumbnail") {
                return Err(MissionError::Refused(
                    "--thumbnail records the simulator's camera; with CAN arms no camera is recorded".into(),
                ));
            }
            let seconds = m.get_one::<f64>("seconds").copied().unwrap_or(60.0);
            return teleop::hardware(
                master,
                follower,
                seconds,
                m.get_flag("position-only"),
                interrupt,
            );
        }
    }
    let task = m.get_one::<String>("task").map_or("all", String::as_str);
    let cmd = tonav::teleop::sim::TeleopCommand {
        tasks: TASKS
            .iter()
            .filter(|(name, _)| task == "all" || task == *name)
            .map(|(name, file)| ((*name).to_owned(), scenario_dir().join(file)))
            .collect(),
        record: m.get_one::<String>("record").map(PathBuf::from),
        position_only: m.get_flag("position-only"),
        thumbnail: m.get_flag("thumbnail"),
        episodes: m.get_one::<usize>("episodes").copied().unwrap_or(10),
    };
    let run = if m.get_flag("randomize") {
        tonav::teleop::sim::run_randomized_command_with
    } else {
        tonav::teleop::sim::run_command_with
    };
    match run(&cmd, &mut |line| println!("{line}"), interrupt) {
        Ok(()) => Ok(true),
        Err(e) => {
            eprintln!("error: {e}");
            Ok(false)
        }
    }
}

fn scenario_dir() -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("tonav-sim/scenarios");
    if built.is_dir() {
        built
    } else {
        PathBuf::from("tonav-sim/scenarios")
    }
}

fn load_config(m: &ArgMatches) -> Result<MissionConfig, MissionError> {
    match m.get_one::<String>("config") {
        Some(path) => MissionConfig::from_path(path),
        None => Ok(MissionConfig::default()),
    }
}

fn scenarios(m: &ArgMatches) -> Result<Vec<Scenario>, MissionError> {
    let load = |p: &Path| {
        Scenario::from_file(p).map_err(|e| MissionError::Io {
            path: p.display().to_string(),
            message: e.to_string(),
        })
    };
    if let Some(file) = m.get_one::<String>("scenario") {
        return Ok(vec![load(Path::new(file))?]);
    }
    let task = m.get_one::<String>("task").map_or("all", String::as_str);
    TASKS
        .iter()
        .filter(|(name, _)| task == "all" || task == *name)
        .map(|(_, file)| load(&scenario_dir().join(file)))
        .collect()
}

fn sim(m: &ArgMatches, interrupt: &AtomicBool) -> Result<bool, MissionError> {
    let config = load_config(m)?;
    if m.get_flag("ablate") {
        if m.get_one::<String>("policy").is_some() {
            return Err(MissionError::config(
                "--policy",
                "--ablate runs the scenarios' demonstrators; run --policy without --ablate",
            ));
        }
        let seeds = m.get_one::<u64>("seeds").copied().unwrap_or(20);
        let threads = m.get_one::<usize>("threads").copied().unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        });
        let finished = ablate::ablate(
            &config,
            &scenarios(m)?,
            &ablate::conditions(m),
            seeds,
            threads,
            interrupt,
        );
        return Ok(finished);
    }
    let quiet = m.get_flag("quiet");
    let perturb = ablate::perturbation(m);
    let config = match perturb {
        Some(condition) => {
            let mut config = config;
            condition.configure(&mut config);
            config
        }
        None => config,
    };
    let options = SimRunOptions {
        seed: m.get_one::<u64>("seed").copied(),
        record_trace: m.get_one::<String>("plot").is_some(),
        plan: None,
        ..SimRunOptions::default()
    };
    let plot_dir = m.get_one::<String>("plot").map(PathBuf::from);
    // Output places are checked before anything runs: a run's results are not lost to
    // an output path that could never be written.
    if let Some(dir) = &plot_dir {
        check_output_dir(dir)?;
    }
    if let Some(path) = m.get_one::<String>("json") {
        check_output_file(Path::new(path))?;
    }
    let font = plot_dir.is_some() && plot::init_font();
    if plot_dir.is_some() && !font {
        eprintln!("warning: no TrueType font found (set TONAV_PLOT_FONT): plots without labels");
    }
    let model = match (
        m.get_one::<String>("ppcot-url"),
        m.get_one::<String>("ppcot-model"),
    ) {
        (Some(url), Some(model)) => Some((url.clone(), model.clone())),
        (None, None) => None,
        _ => {
            return Err(MissionError::config(
                "ppcot",
                "give both --ppcot-url and --ppcot-model (or neither)",
            ));
        }
    };
    // Loaded and checked against every scenario's camera before anything runs.
    let mut policy = policy::load(m, &scenarios(m)?)?;
    let mut reports: Vec<MissionReport> = Vec::new();
    let mut output_errors: Vec<MissionError> = Vec::new();
    for scenario in scenarios(m)? {
        let scenario = match perturb {
            Some(condition) => {
                let seed = options.seed.unwrap_or(scenario.seed);
                condition.perturbed(&scenario, seed)?
            }
            None => scenario,
        };
        let mut options = options.clone();
        let planner_line = match &model {
            None => {
                "scripted plan (the scenario's nav_plan; no PP-CoT model configured)".to_owned()
            }
            Some((url, name)) => {
                options.plan = Some(plan_with_ppcot(&scenario, url, name)?);
                format!("PP-CoT, model {name} at {url}")
            }
        };
        if !quiet {
            println!(
                "--- task {} (seed {}): {}",
                scenario.name,
                options.seed.unwrap_or(scenario.seed),
                scenario.task.instruction
            );
            println!(
                "    planner: {planner_line}; manipulation: {}",
                policy::describe(policy.as_ref())
            );
        }
        let source = policy::prepare(policy.as_mut(), &scenario)?;
        let run = run_scenario_with(
            &scenario,
            &config,
            &options,
            source,
            &mut |_, line| {
                if !quiet {
                    println!("{line}");
                }
            },
            interrupt,
        )?;
        if let Some(dir) = &plot_dir {
            // A plot that fails (the disk filled up, the directory went away) is reported
            // at the end; the tables, the other tasks and --json still come.
            if let Err(e) = plot::plot_run(&run, dir, font) {
                eprintln!(
                    "error: plots of {} into {}: {e}",
                    run.report.task,
                    dir.display()
                );
                output_errors.push(MissionError::Io {
                    path: dir.display().to_string(),
                    message: e.to_string(),
                });
            } else if !quiet {
                println!(
                    "plots written to {}/{}_*.png",
                    dir.display(),
                    run.report.task
                );
            }
        }
        reports.push(run.report);
        if interrupt.load(Ordering::Relaxed) {
            break;
        }
    }
    println!();
    for r in &reports {
        println!("{}", format_table(r));
    }
    if let Some(path) = m.get_one::<String>("json") {
        let text = serde_json::to_string_pretty(&reports).map_err(|e| MissionError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(path, text).map_err(|e| MissionError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        println!("report written to {path}");
    }
    let ok = reports.iter().all(|r| r.success);
    println!(
        "{} of {} tasks succeeded",
        reports.iter().filter(|r| r.success).count(),
        reports.len()
    );
    match output_errors.into_iter().next() {
        Some(e) => Err(e),
        None => Ok(ok),
    }
}

/// `dir` exists as a directory (created if missing) in which a file can be written.
fn check_output_dir(dir: &Path) -> Result<(), MissionError> {
    let err = |message: String| MissionError::Io {
        path: dir.display().to_string(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create the directory: {e}")))?;
    let probe = dir.join(format!(".tonav-write-check-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| err(format!("cannot write into it: {e}")))?;
    std::fs::remove_file(&probe).map_err(|e| err(e.to_string()))
}

/// `path` can be written: not a directory, in an existing directory that takes files.
fn check_output_file(path: &Path) -> Result<(), MissionError> {
    if path.is_dir() {
        return Err(MissionError::Io {
            path: path.display().to_string(),
            message: "is a directory".into(),
        });
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(MissionError::Io {
            path: path.display().to_string(),
            message: format!("the directory {} does not exist", parent.display()),
        });
    }
    check_output_dir(parent).map_err(|e| MissionError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

#[cfg(feature = "ppcot")]
fn plan_with_ppcot(
    scenario: &Scenario,
    url: &str,
    model: &str,
) -> Result<(Vec<tonav::core::NavStep>, tonav::mission::PlannerKind), MissionError> {
    ppcot::plan(scenario, url, model)
}

#[cfg(not(feature = "ppcot"))]
fn plan_with_ppcot(
    _scenario: &Scenario,
    _url: &str,
    _model: &str,
) -> Result<(Vec<tonav::core::NavStep>, tonav::mission::PlannerKind), MissionError> {
    Err(MissionError::Refused(
        "PP-CoT needs the `ppcot` feature: cargo run --example tonav --features ppcot".into(),
    ))
}

/// `tonav sim --policy DIR` (feature `act`): the manipulation stage driven by an ACT
/// checkpoint through the chunk executor.
#[cfg(feature = "act")]
mod policy {
    use std::path::Path;

    use clap::ArgMatches;
    use tonav::core::TimeDelta;
    use tonav::mission::sim::demonstration_duration_s;
    use tonav::mission::{
        ActSource, ActSourceOptions, ChunkSource, InferenceLatency, MissionError,
    };
    use tonav::sim::Scenario;

    /// The checkpoint of `--policy`, checked against every scenario's camera.
    pub(crate) fn load(
        m: &ArgMatches,
        scenarios: &[Scenario],
    ) -> Result<Option<ActSource>, MissionError> {
        // (`--policy-latency-ms` requires `--policy`: clap refuses it alone.)
        let Some(dir) = m.get_one::<String>("policy") else {
            return Ok(None);
        };
        let latency = match m.get_one::<f64>("policy-latency-ms") {
            None => InferenceLatency::Measured,
            Some(ms) => InferenceLatency::Fixed(
                TimeDelta::from_secs_f64(ms * 1e-3)
                    .ok()
                    .filter(|d| !d.is_negative())
                    .ok_or_else(|| {
                        MissionError::config("--policy-latency-ms", format!("{ms}: must be >= 0"))
                    })?,
            ),
        };
        let options = ActSourceOptions {
            latency,
            ..ActSourceOptions::default()
        };
        let source = ActSource::load(Path::new(dir), options)?;
        if !m.get_flag("quiet") {
            println!("policy: {}", source.load_report());
        }
        for s in scenarios {
            let c = &s.robot.camera;
            source.check_camera(c.width, c.height).map_err(|e| {
                MissionError::config(format!("--policy (scenario {})", s.name), e.to_string())
            })?;
        }
        Ok(Some(source))
    }

    /// The manipulation source, for the header line.
    pub(crate) fn describe(policy: Option<&ActSource>) -> String {
        policy.map_or_else(
            || "scripted demonstrator through the chunk executor and the impedance law (no --policy)".to_owned(),
            |p| format!("{} through the chunk executor and the impedance law", p.kind()),
        )
    }

    /// Binds the policy to `scenario`'s camera and its demonstration's duration.
    pub(crate) fn prepare<'a>(
        policy: Option<&'a mut ActSource>,
        scenario: &Scenario,
    ) -> Result<Option<&'a mut dyn ChunkSource>, MissionError> {
        let Some(p) = policy else { return Ok(None) };
        let c = &scenario.robot.camera;
        p.prepare(c.width, c.height, demonstration_duration_s(scenario)?)?;
        Ok(Some(p as &mut dyn ChunkSource))
    }
}

/// Without the `act` feature `--policy` is refused.
#[cfg(not(feature = "act"))]
mod policy {
    use clap::ArgMatches;
    use tonav::mission::{ChunkSource, MissionError};
    use tonav::sim::Scenario;

    /// Never a policy; `--policy` is an error naming the feature.
    pub(crate) enum NoPolicy {}

    pub(crate) fn load(
        m: &ArgMatches,
        _scenarios: &[Scenario],
    ) -> Result<Option<NoPolicy>, MissionError> {
        match m.get_one::<String>("policy") {
            None => Ok(None),
            Some(dir) => Err(MissionError::Refused(format!(
                "--policy {dir} needs the `act` feature: cargo run --release --example tonav \
                 --features act -- sim --policy {dir}"
            ))),
        }
    }

    pub(crate) fn describe(_policy: Option<&NoPolicy>) -> String {
        "scripted demonstrator through the chunk executor and the impedance law (no --policy)"
            .to_owned()
    }

    pub(crate) fn prepare<'a>(
        _policy: Option<&'a mut NoPolicy>,
        _scenario: &Scenario,
    ) -> Result<Option<&'a mut dyn ChunkSource>, MissionError> {
        Ok(None)
    }
}

fn config_cmd(m: &ArgMatches) -> Result<bool, MissionError> {
    if let Some(path) = m.get_one::<String>("check") {
        MissionConfig::from_path(path)?;
        println!("{path}: valid");
        return Ok(true);
    }
    if m.get_flag("print-default") {
        print!("{}", MissionConfig::default().to_toml_string()?);
        return Ok(true);
    }
    Err(MissionError::config(
        "config",
        "give --print-default or --check FILE",
    ))
}

fn bench_cmd(m: &ArgMatches, interrupt: &Arc<AtomicBool>) -> Result<bool, MissionError> {
    let seconds = m.get_one::<f64>("seconds").copied().unwrap_or(5.0);
    let rate = m.get_one::<f64>("rate").copied().unwrap_or(220.0);
    let scenario =
        Scenario::from_file(scenario_dir().join("drawer.toml")).map_err(|e| MissionError::Io {
            path: "drawer.toml".into(),
            message: e.to_string(),
        })?;
    let report =
        bench::bench_loop(&scenario, rate, seconds, interrupt).map_err(|e| MissionError::Io {
            path: "bench-loop".into(),
            message: e.to_string(),
        })?;
    bench::print_report(rate, &report);
    if interrupt.load(Ordering::Relaxed) {
        eprintln!("interrupted: the base was sent a zero twist");
        return Ok(false);
    }
    Ok(true)
}

fn main() -> ExitCode {
    let matches = cli().get_matches();
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        // Ctrl-C: the mission loop sees the flag at its next tick, commands zero twist,
        // holds the arm where it is, and reports the interruption; teleoperation and
        // bench-loop stop within a cycle too (a recording keeps its finished episodes).
        let flag = Arc::clone(&interrupt);
        if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
            eprintln!("warning: no Ctrl-C handler ({e})");
        }
    }
    let result = match matches.subcommand() {
        Some(("sim", m)) => sim(m, &interrupt),
        Some(("bench-loop", m)) => bench_cmd(m, &interrupt),
        Some(("robot", m)) => robot::run(m, &interrupt),
        Some(("config", m)) => config_cmd(m),
        Some(("teleop", m)) => teleop_cmd(m, &interrupt),
        Some(("eval", m)) => eval::run(m, &interrupt),
        Some(("plot-joints", m)) => plot_joints_cmd(m),
        _ => Ok(false),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::cli;

    fn refused(args: &[&str]) -> String {
        match cli().try_get_matches_from(args) {
            Ok(_) => panic!("{args:?} was accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn output_places_that_cannot_be_written_are_refused_up_front() {
        use std::path::Path;
        let dir = std::env::temp_dir().join(format!("tonav-out-check-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("existing.txt");
        std::fs::write(&file, "x").unwrap();
        // `--plot FILE` where FILE is a file: refused before the run, not after it.
        assert!(super::check_output_dir(&file).is_err());
        super::check_output_dir(&dir.join("plots")).unwrap();
        assert!(dir.join("plots").is_dir());
        assert!(super::check_output_file(&dir).is_err());
        assert!(super::check_output_file(&dir.join("missing/report.json")).is_err());
        super::check_output_file(&dir.join("report.json")).unwrap();
        super::check_output_file(Path::new("report.json")).unwrap();
        assert!(
            !dir.join("report.json").exists(),
            "the check writes nothing"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bench_loop_stops_at_once_on_ctrl_c() {
        use std::sync::Arc;
        use std::sync::atomic::AtomicBool;
        let scenario =
            tonav::sim::Scenario::from_file(super::scenario_dir().join("drawer.toml")).unwrap();
        let interrupt = Arc::new(AtomicBool::new(true));
        // 20 s (4400 steps) asked for, interrupted from the start: it ends at once.
        let report = super::bench::bench_loop(&scenario, 220.0, 20.0, &interrupt).unwrap();
        assert!(report.steps <= 1, "{report:?}");
    }

    #[test]
    fn ablate_starts_no_run_after_ctrl_c_and_says_so() {
        use std::sync::atomic::AtomicBool;
        let scenario =
            tonav::sim::Scenario::from_file(super::scenario_dir().join("drawer.toml")).unwrap();
        let conditions = [tonav::mission::ablation::AblationCondition::Latency];
        let config = tonav::mission::MissionConfig::default();
        let finished = super::ablate::ablate(
            &config,
            &[scenario],
            &conditions,
            20,
            1,
            &AtomicBool::new(true),
        );
        assert!(!finished);
    }

    #[test]
    fn teleop_between_real_arms_needs_two_can_interfaces_and_names_what_failed() {
        use std::sync::Arc;
        use std::sync::atomic::AtomicBool;
        let never = Arc::new(AtomicBool::new(false));
        let run = |args: &[&str]| {
            let m = cli().try_get_matches_from(args).unwrap();
            let Some(("teleop", t)) = m.subcommand() else {
                panic!("{m:?}");
            };
            super::teleop_cmd(t, &never)
        };
        let half = run(&["tonav", "teleop", "--master", "can0"]).unwrap_err();
        assert!(half.to_string().contains("both"), "{half}");
        // No such interface here (or no SocketCAN in this build): refused, nothing sent.
        let e = run(&[
            "tonav",
            "teleop",
            "--master",
            "tonav-none0",
            "--follower",
            "tonav-none1",
        ])
        .unwrap_err();
        assert!(e.to_string().contains("nothing was sent"), "{e}");
    }

    #[test]
    fn meaningless_arguments_are_refused_not_ignored() {
        assert!(refused(&["tonav", "sim", "--ablate", "--seeds", "0"]).contains("--seeds"));
        for bad in ["nan", "0", "-1", "inf"] {
            for flag in ["--seconds", "--rate"] {
                let e = refused(&["tonav", "bench-loop", &format!("{flag}={bad}")]);
                assert!(e.contains(flag), "{e}");
            }
        }
        let both = refused(&["tonav", "sim", "--task", "lamp", "--scenario", "x.toml"]);
        assert!(both.contains("--scenario"), "{both}");
        let alone = refused(&["tonav", "sim", "--policy-latency-ms", "50"]);
        assert!(alone.contains("--policy"), "{alone}");
        // What stays valid.
        cli()
            .try_get_matches_from(["tonav", "sim", "--scenario", "x.toml"])
            .unwrap();
        cli()
            .try_get_matches_from(["tonav", "bench-loop", "--seconds", "0.5"])
            .unwrap();
        cli()
            .try_get_matches_from(["tonav", "sim", "--ablate", "--seeds", "1"])
            .unwrap();
        // One ablation run: a condition's name, never with --ablate.
        let m = cli()
            .try_get_matches_from(["tonav", "sim", "--perturb", "off_normal", "--seed", "4"])
            .unwrap();
        let Some(("sim", sim)) = m.subcommand() else {
            panic!("{m:?}");
        };
        assert_eq!(
            super::ablate::perturbation(sim),
            Some(tonav::mission::ablation::AblationCondition::OffNormal)
        );
        let both = refused(&["tonav", "sim", "--ablate", "--perturb", "latency"]);
        assert!(both.contains("--perturb"), "{both}");
        assert!(refused(&["tonav", "sim", "--perturb", "hard"]).contains("--perturb"));
    }

    #[test]
    fn eval_refuses_zero_seeds_and_defaults_to_the_library_first_seed() {
        assert!(refused(&["tonav", "eval", "--seeds", "0"]).contains("--seeds"));
        let alone = refused(&["tonav", "eval", "--policy-latency-ms", "50"]);
        assert!(alone.contains("--policy"), "{alone}");
        let m = cli().try_get_matches_from(["tonav", "eval"]).unwrap();
        let (_, e) = m.subcommand().unwrap();
        assert_eq!(
            e.get_one::<u64>("first-seed").copied(),
            Some(tonav::mission::evaluation::EVAL_FIRST_SEED)
        );
    }
}
