//! `tonav teleop --master IFACE --follower IFACE`: AVTF teleoperation between two Piper
//! arms over SocketCAN (feature `socketcan`, Linux).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tonav::mission::MissionError;

/// Checks both arms as `tonav robot` checks its arm, then teleoperates the follower from
/// the master for at most `seconds` (Ctrl-C ends it sooner) and prints the statistics.
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub(crate) fn hardware(
    master_iface: &str,
    follower_iface: &str,
    seconds: f64,
    position_only: bool,
    interrupt: &Arc<AtomicBool>,
) -> Result<bool, MissionError> {
    use tonav::hw::MonotonicClock;
    use tonav::hw::can::socketcan::SocketCanBus;
    use tonav::hw::piper::{PiperArm, PiperConfig};
    use tonav::mission::WallClockPacer;
    use tonav::mission::robot::{PreflightOptions, check_arm};
    use tonav::teleop::{TeleopConfig, TeleopStats, UntilInterrupted, run_session};

    let clock = MonotonicClock::new();
    let options = PreflightOptions::default();
    let open = |role: &'static str, iface: &str| {
        let bus = SocketCanBus::open(iface).map_err(|e| {
            MissionError::Refused(format!(
                "cannot open the {role}'s CAN interface {iface}: {e} (bring it up first: ip \
                 link set {iface} up type can bitrate 1000000); nothing was sent"
            ))
        })?;
        let mut arm = PiperArm::new(bus, clock, PiperConfig::default())
            .map_err(|e| MissionError::device(role, &e))?;
        let ready = check_arm(
            &mut arm,
            &mut WallClockPacer::new(clock),
            &options,
            interrupt,
        )?;
        println!(
            "{role} on {iface}: firmware {} identified ({:?} MIT frames), drivers enabled",
            ready.firmware, ready.codec
        );
        Ok::<_, MissionError>(arm)
    };
    let master = open("master", master_iface)?;
    let follower = open("follower", follower_iface)?;
    let config = if position_only {
        TeleopConfig::position_only()
    } else {
        TeleopConfig::coupled()
    };
    let cycles = (seconds * config.control_rate_hz).ceil() as u64;
    println!(
        "teleoperating for at most {seconds} s at {} Hz ({}); Ctrl-C ends it, leaving the \
         follower with its last command: hold or disable it with the vendor's tool",
        config.control_rate_hz,
        if position_only {
            "position only"
        } else {
            "position-velocity coupled"
        }
    );
    let result = run_session::<_, _, _, tonav::sim::SimCamera>(
        &config,
        master,
        follower,
        UntilInterrupted(Arc::clone(interrupt)),
        None,
        cycles,
    )
    .map_err(|e| MissionError::Refused(e.to_string()))?;
    let stats =
        TeleopStats::from_samples(&result.samples, config.control_rate_hz, result.control_loop);
    println!("{stats}");
    match result.error {
        None | Some(tonav::teleop::TeleopError::Interrupted) => Ok(true),
        Some(e) => {
            eprintln!("error: {e}");
            Ok(false)
        }
    }
}

#[cfg(not(all(feature = "socketcan", target_os = "linux")))]
pub(crate) fn hardware(
    master_iface: &str,
    follower_iface: &str,
    _seconds: f64,
    _position_only: bool,
    _interrupt: &Arc<AtomicBool>,
) -> Result<bool, MissionError> {
    Err(MissionError::Refused(format!(
        "--master {master_iface} --follower {follower_iface}: this build has no SocketCAN \
         transport (Linux, cargo feature `socketcan`: cargo run --example tonav --features \
         socketcan -- teleop ...); nothing was sent. `--master sim --follower sim` needs \
         neither"
    )))
}
