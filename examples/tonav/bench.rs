//! `tonav bench-loop`: the 220 Hz approach loop (simulator step, odometry, filter
//! prediction, camera and segmenter, AAM controller, safety filter) under the
//! tonav-hw fixed-rate loop runner, in real time; prints the runner's statistics.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use tonav::control::{
    AamConfig, AamController, Footprint, SafetyCheck, SafetyFilter, SafetyFilterConfig,
};
use tonav::core::{BaseTwist, CameraMotion, TimeDelta};
use tonav::filter::{EgoMotionKf, FilterConfig};
use tonav::hw::{
    FixedRateLoop, LoopConfig, LoopReport, MobileBase, MonotonicClock, RgbdCamera, Segmenter,
    Summary,
};
use tonav::sim::{Scenario, Sim, SimError};

fn us(d: TimeDelta) -> f64 {
    d.as_nanos() as f64 / 1e3
}

fn line(name: &str, s: &Summary) {
    println!(
        "  {name:<16} n {:>6}  p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us",
        s.count,
        us(s.p50),
        us(s.p99),
        us(s.max)
    );
}

/// Runs the loop for `seconds` at `rate_hz` on the scenario.
pub(crate) fn bench_loop(
    scenario: &Scenario,
    rate_hz: f64,
    seconds: f64,
    interrupt: &Arc<AtomicBool>,
) -> Result<LoopReport, Box<dyn std::error::Error>> {
    let interrupt = Arc::clone(interrupt);
    let sim = Sim::new(scenario)?;
    let mut base = sim.base();
    let mut camera = sim.camera()?;
    let mut segmenter = sim.segmenter()?;
    let base_from_camera = sim.base_from_camera()?;
    let mut filter: EgoMotionKf = EgoMotionKf::with_capacities(FilterConfig::default(), sim.now())?;
    let mut aam = AamController::new(AamConfig::default(), camera.intrinsics(), base_from_camera)?;
    let mut safety = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w())?;
    let query = scenario.task.query.clone();
    let mut config = LoopConfig::at_rate("tonav-control", rate_hz)?;
    config.max_cycles = Some((rate_hz * seconds).ceil() as u64);
    let period = TimeDelta::from_nanos((1e9 / rate_hz).round() as i64);
    let mut odom = base.read_odometry()?.world_from_base;
    let mut last_frame = None;
    let mut frames = 0u64;
    let handle = FixedRateLoop::spawn(config, MonotonicClock::new(), move |_tick| {
        if interrupt.load(Ordering::Relaxed) {
            // Ctrl-C: stop the base and end the loop.
            let _ = base.send_twist(&BaseTwist::ZERO);
            return ControlFlow::Break(());
        }
        let mut step = || -> Result<(), SimError> {
            sim.advance(period)?;
            let o = base.read_odometry()?;
            let motion = CameraMotion::from_odometry(&odom, &o.world_from_base, &base_from_camera);
            odom = o.world_from_base;
            let _ = filter.predict(sim.now(), &motion);
            let frame = camera.capture()?;
            if last_frame != Some(frame.stamp) {
                last_frame = Some(frame.stamp);
                frames += 1;
                if frames.is_multiple_of(3) {
                    segmenter.submit(&frame, &query)?;
                }
            }
            while segmenter.poll()?.is_some() {}
            let out = aam.step(sim.now(), filter.estimate().as_ref(), SafetyCheck::Clear);
            let safe = safety.filter(&out.twist, period, &[]);
            base.send_twist(&safe.twist)?;
            Ok(())
        };
        match step() {
            Ok(()) => ControlFlow::Continue(()),
            Err(_) => ControlFlow::Break(()),
        }
    })?;
    Ok(handle.wait()?)
}

/// Prints a loop report.
pub(crate) fn print_report(rate_hz: f64, r: &LoopReport) {
    println!("control loop at {rate_hz} Hz against the simulator (drawer scenario):");
    println!(
        "  steps {}, missed deadlines {}, skipped cycles {}",
        r.steps, r.missed_deadlines, r.skipped_cycles
    );
    line("wake latency", &r.wake_latency);
    line("period jitter", &r.period_jitter);
    line("step duration", &r.step_duration);
}
