//! Real-time factor of a simulated episode: 60 s of simulated time with physics at
//! 1 kHz, the base camera rendering 160 x 120 frames at 30 Hz into the late segmenter,
//! and base and arm commands streamed at the paper's 220 Hz control rate.
//!
//! Run with `cargo bench -p tonav-sim --bench sim_rtf`. The machine is
//! shared, so the numbers are noisy; the real-time factor printed first comes from one
//! timed episode, criterion's statistics from several.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use tonav_core::{BaseTwist, JointVector, MitCommand, TimeDelta};
use tonav_hw::{Arm, MobileBase, RgbdCamera, Segmenter};
use tonav_sim::{JointTrajectory, Scenario, Sim};

const EPISODE_S: f64 = 60.0;

fn scenario() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/drawer.toml");
    match Scenario::from_file(path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cannot load {path}: {e}");
            std::process::exit(1);
        }
    }
}

/// One episode; returns the number of frames rendered.
fn episode(sc: &Scenario) -> Result<u64, tonav_sim::SimError> {
    let sim = Sim::new(sc)?;
    let (mut arm, mut base) = (sim.arm(), sim.base());
    let mut cam = sim.camera()?;
    let mut seg = sim.segmenter()?;
    let traj = JointTrajectory::from_manipulation(&sc.manipulation).ok_or(
        tonav_sim::SimError::InvalidScenario {
            field: "manipulation.waypoints".into(),
            reason: "not a trajectory".into(),
        },
    )?;
    arm.enable()?;
    let start = sim.now();
    let mut tick: u64 = 0;
    let frame_every = 1e9 / 30.0;
    let mut next_frame = 0.0;
    let mut frames = 0;
    while sim.now().as_secs_f64() < EPISODE_S {
        let t = sim.now().as_secs_f64();
        // Wander: forward, then turn, repeatedly.
        let twist = if (t as u64) % 4 < 3 {
            BaseTwist::new(0.3, 0.0, 0.0)
        } else {
            BaseTwist::new(0.0, 0.0, 0.8)
        };
        base.send_twist(&twist)?;
        let s = traj.sample(t % traj.duration_s());
        arm.send_impedance(
            &s.q_rad,
            &s.qd_rad_s,
            &JointVector::zeros(),
            MitCommand::PAPER_KP,
            MitCommand::PAPER_KD,
        )?;
        black_box(arm.read_state()?);
        black_box(base.read_odometry()?);
        if sim.now().as_nanos() as f64 >= next_frame {
            let frame = cam.capture()?;
            seg.submit(&frame, &sc.task.query)?;
            frames += 1;
            next_frame += frame_every;
        }
        while let Some(answer) = seg.poll()? {
            black_box(answer.mask.map(|m| m.count()));
        }
        // 220 Hz on absolute deadlines.
        tick += 1;
        let deadline = TimeDelta::from_nanos((tick as f64 * 1e9 / 220.0).round() as i64);
        sim.run_until(start.saturating_add(deadline))?;
    }
    Ok(frames)
}

/// User + system CPU time of this process, s (Linux `/proc/self/stat`; `None` elsewhere).
fn cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

fn bench(c: &mut Criterion) {
    let sc = scenario();
    let cpu0 = cpu_time_s();
    let start = Instant::now();
    let frames = match episode(&sc) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("episode failed: {e}");
            std::process::exit(1);
        }
    };
    let wall = start.elapsed().as_secs_f64();
    println!(
        "sim_rtf: {EPISODE_S} s episode ({frames} frames of 160x120, physics at 1 kHz) in \
         {wall:.2} s wall: real-time factor {:.1}x (target >= 10x; shared machine, noisy)",
        EPISODE_S / wall
    );
    if let (Some(a), Some(b)) = (cpu0, cpu_time_s()) {
        let cpu = (b - a).max(0.01);
        println!(
            "sim_rtf: {cpu:.2} s of CPU time: real-time factor {:.1}x per core (less sensitive to \
             how busy the machine is)",
            EPISODE_S / cpu
        );
    }
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(100));
    group.measurement_time(Duration::from_secs(30));
    group.bench_function("episode_60s_camera_30hz_physics_1khz", |b| {
        b.iter(|| black_box(episode(&sc).is_ok()));
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
