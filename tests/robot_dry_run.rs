//! `tonav robot`: the dry run with the Piper and Go2 drivers in the loop against the
//! simulator, and the start-up refusals, which must send no motion frame.

// Test helpers outside #[test] fns panic on broken fixtures by design.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use common::scenario;
use tonav::core::{JointLimits, TimeDelta, Timestamp};
use tonav::hw::can::{CanBus, CanFrame, InMemoryBus};
use tonav::hw::go2::TwistLimits;
use tonav::hw::go2::sport::parse_move_parameter;
use tonav::hw::piper::{
    FirmwareVersion, MIT_KD_RANGE, MIT_KP_RANGE, MitCodec, PiperArm, PiperConfig, ids,
};
use tonav::hw::{Clock, ManualClock};
use tonav::mission::robot::dry_run::{BaseEncoding, DryRunOptions, dry_run};
use tonav::mission::robot::{
    CommandLog, PreflightOptions, SentCommand, check_arm, format_record, is_motion_frame, summarize,
};
use tonav::mission::{MissionConfig, MissionError, Pacer, SafeStopReason, Stage};

/// Fast start-up checks for the refusal tests (simulated time is cheap but not free).
fn quick_preflight() -> PreflightOptions {
    PreflightOptions {
        firmware_timeout: TimeDelta::from_millis(100),
        feedback_timeout: TimeDelta::from_millis(50),
        ..PreflightOptions::default()
    }
}

fn motion_frames(log: &CommandLog) -> Vec<CanFrame> {
    log.can_frames()
        .into_iter()
        .filter(|f| is_motion_frame(f.id()))
        .collect()
}

/// The CAN frame of a printed command line (`  t s  can  15A [8] 7F FF ...  meaning`).
fn parse_can_line(line: &str) -> Option<CanFrame> {
    let rest = line.split_once("  can  ")?.1;
    let (id, rest) = rest.split_once(' ')?;
    let (len, rest) = rest.strip_prefix('[')?.split_once(']')?;
    let len: usize = len.parse().ok()?;
    let bytes: Vec<u8> = rest
        .split_whitespace()
        .take(len)
        .map(|b| u8::from_str_radix(b, 16).ok())
        .collect::<Option<_>>()?;
    CanFrame::new(u16::from_str_radix(id, 16).ok()?, &bytes).ok()
}

/// The drawer scenario's dry run with the Go2 base encoding and the default configuration.
fn drawer_through_go2(
    log: &CommandLog,
    progress: &mut dyn FnMut(Stage, &str),
    interrupt: &AtomicBool,
) -> tonav::mission::robot::dry_run::DryRun {
    let options = DryRunOptions {
        base: BaseEncoding::Go2,
        ..DryRunOptions::default()
    };
    let config = MissionConfig::default();
    dry_run(
        &scenario("drawer.toml"),
        &config,
        &options,
        log,
        progress,
        interrupt,
    )
    .unwrap()
}

#[test]
fn drawer_dry_run_goes_through_the_piper_and_go2_encoding() {
    let log = CommandLog::new();
    let mut lines = Vec::new();
    let run = drawer_through_go2(
        &log,
        &mut |_, line| lines.push(line.to_owned()),
        &AtomicBool::new(false),
    );
    let r = &run.report;
    assert!(r.navigation_success, "{r:#?}\n{}", lines.join("\n"));
    assert!(r.time_to_ready_s.is_some());
    assert!(r.success, "{r:#?}\n{}", lines.join("\n"));
    assert_eq!(run.readiness.firmware, FirmwareVersion::new(1, 8, 8));
    assert_eq!(run.readiness.codec, MitCodec::V188);
    // The virtual arm took every MIT command the driver sent.
    assert!(run.piper.mit_applied > 100, "{:?}", run.piper);
    assert_eq!(run.piper.mit_ignored, 0, "{:?}", run.piper);
    assert_eq!(run.piper.refused_by_arm, 0, "{:?}", run.piper);

    let frames = log.can_frames();
    assert_eq!(
        frames[0].id(),
        ids::FIRMWARE,
        "the firmware query goes first"
    );
    let first_mit = frames
        .iter()
        .position(|f| (ids::MIT_CTRL_1..=0x15F).contains(&f.id()))
        .unwrap();
    assert!(
        frames[..first_mit]
            .iter()
            .any(|f| f.id() == ids::MOTION_CTRL_2 && f.data()[1] == 0x06),
        "a MIT mode frame (move mode 0x06) precedes the MIT frames"
    );
    // Every MIT frame decodes back to a command within the joint limits (plus one
    // quantisation step) and the wire ranges of the gains.
    let limits = JointLimits::piper();
    let steps = MitCodec::V188.steps();
    let mut mit = 0usize;
    for f in frames
        .iter()
        .filter(|f| (ids::MIT_CTRL_1..=0x15F).contains(&f.id()))
    {
        let (joint, c) = MitCodec::V188.decode(f).unwrap();
        let j = usize::from(joint - 1);
        assert!(
            c.p_des_rad >= limits.position_min_rad()[j] - steps[0]
                && c.p_des_rad <= limits.position_max_rad()[j] + steps[0],
            "joint {joint}: {c:?}"
        );
        assert!(
            c.v_des_rad_s.abs() <= limits.velocity_max_rad_s()[j] + steps[1],
            "joint {joint}: {c:?}"
        );
        assert!((MIT_KP_RANGE.0..=MIT_KP_RANGE.1).contains(&c.kp));
        assert!((MIT_KD_RANGE.0..=MIT_KD_RANGE.1).contains(&c.kd));
        mit += 1;
    }
    assert_eq!(mit % 6, 0);
    assert_eq!(mit as u64, run.piper.mit_applied * 6);
    // The printed lines carry the frames: id and bytes parse back to the recorded frame.
    for r in log.records() {
        let SentCommand::Can(f) = r.command else {
            continue;
        };
        let line = format_record(&r, run.start, Some(MitCodec::V188));
        assert_eq!(parse_can_line(&line), Some(f), "{line}");
    }

    // Base commands are the Go2 driver's sport requests; every Move is within its limits.
    let records = log.records();
    let moves: Vec<_> = records
        .iter()
        .filter_map(|r| match &r.command {
            SentCommand::Sport {
                api_id: 1008,
                parameter,
                payload_bytes,
            } => {
                assert!(*payload_bytes > 40, "{payload_bytes}");
                Some(parse_move_parameter(parameter).unwrap())
            }
            _ => None,
        })
        .collect();
    assert!(moves.len() > 100, "{}", moves.len());
    for t in &moves {
        TwistLimits::default().check(t).unwrap();
    }
    assert!(
        moves.iter().any(|t| t.vx_m_s > 0.05),
        "the base moved forward"
    );
    assert!(moves.last().unwrap().is_zero(), "{:?}", moves.last());
    // The summary counts every command once; MIT frames of joint 1 go out at the
    // control rate (220 Hz in simulated time) during the manipulation.
    let summary = summarize(&records, run.start);
    let total: u64 = summary.iter().map(|c| c.count).sum();
    assert_eq!(total as usize, records.len());
    let j1 = summary.iter().find(|c| c.key == "can 15A").unwrap();
    assert_eq!(j1.count, run.piper.mit_applied);
    let rate = 1.0 / MissionConfig::default().control_period().as_secs_f64();
    assert!((j1.rate_hz - rate).abs() < 0.02 * rate, "{j1:?}");
    // Not before Ready (the devices' clock is the simulator's, which may trail the
    // loop's tick time by less than a world step).
    assert!(
        j1.first_s >= r.time_to_ready_s.unwrap() - 0.002,
        "{j1:?} {r:?}"
    );
}

/// Runs the drawer dry run with `options` (quick pre-flight) and returns the refusal's
/// text with what was sent.
fn refusal(options: DryRunOptions) -> (String, CommandLog) {
    let log = CommandLog::new();
    let err = dry_run(
        &scenario("drawer.toml"),
        &MissionConfig::default(),
        &DryRunOptions {
            preflight: quick_preflight(),
            ..options
        },
        &log,
        &mut |_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap_err();
    let MissionError::Refused(text) = err else {
        panic!("{err:?}")
    };
    (text, log)
}

#[test]
fn an_arm_that_is_not_enabled_is_refused_without_a_motion_frame() {
    let (text, log) = refusal(DryRunOptions {
        arm_enabled: false,
        ..DryRunOptions::default()
    });
    assert!(text.contains("does not report enabled"), "{text}");
    assert!(text.contains("1, 2, 3, 4, 5, 6"), "{text}");
    assert!(motion_frames(&log).is_empty(), "{:?}", motion_frames(&log));
    assert!(
        log.records()
            .iter()
            .all(|r| matches!(r.command, SentCommand::Can(f) if f.id() == ids::FIRMWARE)),
        "only the firmware query was sent"
    );
}

#[test]
fn an_arm_whose_firmware_is_not_identified_is_refused_without_a_motion_frame() {
    let (text, log) = refusal(DryRunOptions {
        firmware: None,
        ..DryRunOptions::default()
    });
    assert!(text.contains("firmware was not identified"), "{text}");
    assert!(motion_frames(&log).is_empty());
    assert_eq!(log.len(), 1, "{:?}", log.records());
}

/// A pacer on a manual clock: waiting moves the clock.
struct ManualPacer(Arc<ManualClock>);

impl Clock for ManualPacer {
    fn now(&self) -> Timestamp {
        self.0.now()
    }
}

impl Pacer for ManualPacer {
    type Error = core::convert::Infallible;
    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), Self::Error> {
        self.0.set(deadline);
        Ok(())
    }
}

fn arm_feedback(arm: &mut InMemoryBus, firmware: Option<&[u8]>, enabled: bool) {
    if let Some(v) = firmware {
        for chunk in [v, b"  "].concat().chunks(8) {
            arm.transmit(&CanFrame::new(ids::FIRMWARE, chunk).unwrap())
                .unwrap();
        }
    }
    for k in 0..3u16 {
        arm.transmit(&CanFrame::with_data8(0x2A5 + k, [0; 8]))
            .unwrap();
    }
    for m in 1..=6u16 {
        let status = if enabled { 0x40 } else { 0x00 };
        arm.transmit(&CanFrame::with_data8(
            0x260 + m,
            [0, 240, 0, 30, 30, status, 0, 0],
        ))
        .unwrap();
    }
}

/// The hardware path's check over an in-memory bus: the host writes the firmware query
/// and nothing else, whether it refuses or accepts.
#[test]
fn check_arm_over_an_in_memory_bus_writes_only_the_firmware_query() {
    // (firmware answer, drivers enabled, expected refusal)
    type Case = (Option<&'static [u8]>, bool, Option<&'static str>);
    let cases: [Case; 3] = [
        (None, true, Some("firmware was not identified")),
        (Some(b"S-V1.8-5"), false, Some("does not report enabled")),
        (Some(b"S-V1.8-5"), true, None),
    ];
    for (firmware, enabled, refusal) in cases {
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(1)));
        let (host, mut arm_end) = InMemoryBus::pair(256);
        arm_feedback(&mut arm_end, firmware, enabled);
        let mut arm = PiperArm::new(host, Arc::clone(&clock), PiperConfig::default()).unwrap();
        let mut pacer = ManualPacer(Arc::clone(&clock));
        let got = check_arm(
            &mut arm,
            &mut pacer,
            &PreflightOptions::default(),
            &AtomicBool::new(false),
        );
        match (refusal, &got) {
            (Some(want), Err(MissionError::Refused(text))) => {
                assert!(text.contains(want), "{text}");
            }
            (None, Ok(ready)) => {
                assert_eq!(ready.firmware, FirmwareVersion::new(1, 8, 5));
                assert_eq!(ready.codec, MitCodec::Legacy);
            }
            _ => panic!("{firmware:?} {enabled}: {got:?}"),
        }
        let written: Vec<CanFrame> = std::iter::from_fn(|| arm_end.receive().unwrap()).collect();
        assert_eq!(written.len(), 1, "{written:?}");
        assert_eq!(written[0].id(), ids::FIRMWARE);
        assert!(!written.iter().any(|f| is_motion_frame(f.id())));
    }
}

/// Ctrl-C during manipulation: the arm is held (zero velocity reference) and the base
/// commanded to zero, as in `tonav sim`.
#[test]
fn ctrl_c_holds_the_arm_and_zeroes_the_twist() {
    let log = CommandLog::new();
    let interrupt = AtomicBool::new(false);
    let run = drawer_through_go2(
        &log,
        &mut |stage, line| {
            if stage == Stage::Manipulation && line.contains("for") {
                interrupt.store(true, Ordering::Relaxed);
            }
        },
        &interrupt,
    );
    assert!(
        run.report
            .safe_stops
            .iter()
            .any(|s| s.reason == SafeStopReason::Interrupted && s.terminal),
        "{:#?}",
        run.report.safe_stops
    );
    let frames = log.can_frames();
    let mit: Vec<_> = frames
        .iter()
        .filter(|f| (ids::MIT_CTRL_1..=0x15F).contains(&f.id()))
        .collect();
    assert!(mit.len() >= 6);
    let step_v = MitCodec::V188.steps()[1];
    for f in &mit[mit.len() - 6..] {
        let (_, c) = MitCodec::V188.decode(f).unwrap();
        assert!(c.v_des_rad_s.abs() <= step_v, "hold: {c:?}");
    }
    let last_base = log
        .records()
        .into_iter()
        .rev()
        .find_map(|r| match r.command {
            SentCommand::Sport { parameter, .. } => Some(parameter),
            _ => None,
        })
        .unwrap();
    assert!(
        parse_move_parameter(&last_base).unwrap().is_zero(),
        "{last_base}"
    );
}
