//! `tonav robot`: the mission on the robot through the tonav-hw drivers (library:
//! `tonav::mission::robot`), or `--dry-run` against the simulator through the same
//! encoding.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use clap::{Arg, ArgAction, ArgMatches, Command};
use tonav::mission::robot::dry_run::{BaseEncoding, DryRunOptions, dry_run};
use tonav::mission::robot::{CommandLog, format_record, summarize};
use tonav::mission::{MissionError, format_table};
use tonav::sim::Scenario;

pub(crate) fn cli() -> Command {
    Command::new("robot")
        .about(
            "The mission on the robot through the Piper (SocketCAN) and Go2 (DDS) drivers; \
             --dry-run runs it against the simulator through the same encoding",
        )
        .arg(
            Arg::new("arm")
                .long("arm")
                .value_name("CAN")
                .required_unless_present("dry-run")
                .help("SocketCAN interface of the Piper arm, e.g. can0 (up at 1 Mbit/s)"),
        )
        .arg(Arg::new("base").long("base").value_name("go2[:ADDR]").help(
            "The Unitree Go2-W base over DDS; ADDR: this machine's IP address on \
                     the robot's network (default: all interfaces)",
        ))
        .arg(
            Arg::new("task")
                .long("task")
                .value_parser(["drawer", "lamp", "toilet-lid"])
                .required(true),
        )
        .arg(Arg::new("config").long("config").value_name("FILE"))
        .arg(
            Arg::new("dry-run")
                .long("dry-run")
                .action(ArgAction::SetTrue)
                .help(
                    "Run the mission in the simulator with the Piper driver (and, with \
                     --base go2, the Go2 driver) encoding every command; send nothing",
                ),
        )
        .arg(
            Arg::new("frames")
                .long("frames")
                .value_name("FILE")
                .help("Dry run: write the commands to FILE instead of printing them"),
        )
        .arg(
            Arg::new("seed")
                .long("seed")
                .value_parser(clap::value_parser!(u64)),
        )
}

fn io_err(path: &str) -> impl Fn(std::io::Error) -> MissionError + '_ {
    move |e| MissionError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// `go2` or `go2:ADDR` → `Some(address)` (`None` inside: all interfaces).
fn parse_base(spec: Option<&String>) -> Result<Option<Option<std::net::IpAddr>>, MissionError> {
    let Some(spec) = spec else { return Ok(None) };
    let (kind, addr) = spec.split_once(':').unwrap_or((spec.as_str(), ""));
    if kind != "go2" {
        return Err(MissionError::config(
            "--base",
            format!("unknown base {kind:?}: the only base driver is go2"),
        ));
    }
    if addr.is_empty() {
        return Ok(Some(None));
    }
    addr.parse().map(|a| Some(Some(a))).map_err(|_| {
        MissionError::config(
            "--base",
            format!(
                "{addr:?} is not an IP address: give this machine's address on the \
                 robot's network (e.g. go2:192.168.123.99); interface names are not \
                 resolved"
            ),
        )
    })
}

pub(crate) fn run(m: &ArgMatches, interrupt: &AtomicBool) -> Result<bool, MissionError> {
    let config = super::load_config(m)?;
    let task = m.get_one::<String>("task").map_or("drawer", String::as_str);
    let base = parse_base(m.get_one::<String>("base"))?;
    if m.get_flag("dry-run") {
        return dry(m, &config, task, base.is_some(), interrupt);
    }
    let iface = m.get_one::<String>("arm").map_or("can0", String::as_str);
    hardware(iface, base, &config, interrupt)
}

fn dry(
    m: &ArgMatches,
    config: &tonav::mission::MissionConfig,
    task: &str,
    go2: bool,
    interrupt: &AtomicBool,
) -> Result<bool, MissionError> {
    let file = super::TASKS
        .iter()
        .find(|(name, _)| *name == task)
        .map_or("drawer.toml", |(_, f)| *f);
    let path = super::scenario_dir().join(file);
    let scenario = Scenario::from_file(&path).map_err(|e| MissionError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let options = DryRunOptions {
        seed: m.get_one::<u64>("seed").copied(),
        base: if go2 {
            BaseEncoding::Go2
        } else {
            BaseEncoding::Twist
        },
        ..DryRunOptions::default()
    };
    println!(
        "--- dry run, task {} (seed {}): {}",
        scenario.name,
        options.seed.unwrap_or(scenario.seed),
        scenario.task.instruction
    );
    println!(
        "    nothing is sent to hardware; sensing from the simulator; manipulation: \
         scripted demonstrator through the chunk executor and the impedance law"
    );
    if let Some(file) = m.get_one::<String>("frames") {
        // Refused before the run, not after it.
        super::check_output_file(Path::new(file))?;
    }
    let log = CommandLog::new();
    let run = dry_run(
        &scenario,
        config,
        &options,
        &log,
        &mut |_, line| println!("{line}"),
        interrupt,
    );
    let records = log.records();
    let codec = run.as_ref().ok().map(|r| r.readiness.codec);
    let start = run
        .as_ref()
        .map_or(tonav::core::Timestamp::ZERO, |r| r.start);
    let write_all = |out: &mut dyn Write| -> std::io::Result<()> {
        for r in &records {
            writeln!(out, "{}", format_record(r, start, codec))?;
        }
        out.flush()
    };
    match m.get_one::<String>("frames") {
        Some(file) => {
            let f = std::fs::File::create(Path::new(file)).map_err(io_err(file))?;
            write_all(&mut std::io::BufWriter::new(f)).map_err(io_err(file))?;
            println!("{} commands written to {file}", records.len());
        }
        None => {
            println!("\ncommands (time since start, wire form, meaning):");
            write_all(&mut std::io::stdout().lock()).map_err(io_err("stdout"))?;
        }
    }
    let run = run?;
    let duration_s = run.report.duration_s;
    println!("\ncommands sent over {duration_s:.1} s (simulated time):");
    println!(
        "  {:<22} {:>7}  {:>8}  {:>8}  {:>9}",
        "id", "count", "first s", "last s", "rate"
    );
    for c in summarize(&records, run.start) {
        println!(
            "  {:<22} {:>7}  {:>8.3}  {:>8.3}  {:>6.1} Hz",
            c.key, c.count, c.first_s, c.last_s, c.rate_hz
        );
    }
    let p = run.piper;
    println!(
        "virtual arm: {} MIT commands applied, {} ignored, {} refused, {} feedback cycles",
        p.mit_applied, p.mit_ignored, p.refused_by_arm, p.feedback_cycles
    );
    println!("\n{}", format_table(&run.report));
    Ok(run.report.success)
}

#[cfg(all(feature = "socketcan", target_os = "linux"))]
fn hardware(
    iface: &str,
    base: Option<Option<std::net::IpAddr>>,
    _config: &tonav::mission::MissionConfig,
    interrupt: &AtomicBool,
) -> Result<bool, MissionError> {
    use tonav::hw::MonotonicClock;
    use tonav::hw::can::socketcan::SocketCanBus;
    use tonav::hw::piper::{PiperArm, PiperConfig};
    use tonav::mission::WallClockPacer;
    use tonav::mission::robot::{PreflightOptions, check_arm, perception_missing};

    let bus = SocketCanBus::open(iface).map_err(|e| {
        MissionError::Refused(format!(
            "cannot open the CAN interface {iface}: {e} (bring it up first: ip link set \
             {iface} up type can bitrate 1000000); nothing was sent"
        ))
    })?;
    let clock = MonotonicClock::new();
    let mut pacer = WallClockPacer::new(clock);
    let mut arm = PiperArm::new(bus, clock, PiperConfig::default())
        .map_err(|e| MissionError::device("arm", &e))?;
    let options = PreflightOptions::default();
    let ready = check_arm(&mut arm, &mut pacer, &options, interrupt)?;
    println!(
        "arm on {iface}: firmware {} identified ({:?} MIT frames), drivers enabled",
        ready.firmware, ready.codec
    );
    let base_line = match base {
        None => None,
        Some(addr) => Some(go2_check(addr, &mut pacer, &options, interrupt)?),
    };
    // Nothing was commanded (only the firmware query went out), so a Ctrl-C or this
    // refusal leaves nothing to stop; the Go2 driver, dropped here, sends StopMove only
    // if it was streaming a twist, which it never was.
    Err(perception_missing(&ready, base_line.as_deref()))
}

#[cfg(not(all(feature = "socketcan", target_os = "linux")))]
fn hardware(
    iface: &str,
    _base: Option<Option<std::net::IpAddr>>,
    _config: &tonav::mission::MissionConfig,
    _interrupt: &AtomicBool,
) -> Result<bool, MissionError> {
    Err(MissionError::Refused(format!(
        "--arm {iface}: this build has no SocketCAN transport (Linux, cargo feature \
         `socketcan`: cargo run --example tonav --features socketcan,go2 -- robot ...); \
         nothing was sent. `--dry-run` needs neither"
    )))
}

#[cfg(all(feature = "socketcan", target_os = "linux", feature = "go2"))]
fn go2_check(
    addr: Option<std::net::IpAddr>,
    pacer: &mut tonav::mission::WallClockPacer,
    options: &tonav::mission::robot::PreflightOptions,
    interrupt: &AtomicBool,
) -> Result<String, MissionError> {
    use tonav::hw::go2::{DdsConfig, Go2Config, Go2DdsBase};
    let dds = DdsConfig {
        only_networks: addr.into_iter().collect(),
        ..DdsConfig::default()
    };
    let mut base = Go2DdsBase::connect(&dds, Go2Config::default())
        .map_err(|e| MissionError::device("base", &e))?;
    let odo = tonav::mission::robot::check_base(&mut base, pacer, options, interrupt)?;
    let t = odo.world_from_base.translation.vector;
    println!(
        "base Go2 (DDS domain {}): odometry at ({:.2}, {:.2}) m",
        dds.domain_id, t.x, t.y
    );
    Ok("Go2".to_owned())
}

#[cfg(all(feature = "socketcan", target_os = "linux", not(feature = "go2")))]
fn go2_check(
    _addr: Option<std::net::IpAddr>,
    _pacer: &mut tonav::mission::WallClockPacer,
    _options: &tonav::mission::robot::PreflightOptions,
    _interrupt: &AtomicBool,
) -> Result<String, MissionError> {
    Err(MissionError::Refused(
        "--base go2: this build has no Go2 driver (cargo feature `go2`); nothing was sent".into(),
    ))
}
