//! Monte Carlo study of the delay modes: a camera driving and turning at 200 Hz, a
//! target moving with random acceleration, noisy 3-D observations every 35 ms that
//! arrive 0 / 50 / 150 / 300 ms late. Prints RMSE and NEES per mode and delay.
//!
//! ```text
//! cargo run -p tonav-filter --example monte_carlo --release [runs]
//! ```

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use tonav_filter::core_types::{CameraMotion, TimeDelta, Timestamp};
use tonav_filter::{
    DelayMode, EgoMotionKf, FilterConfig, FilterError, GateOutcome, PointObservation,
};

/// Control period, ns (200 Hz).
pub(crate) const TICK_NS: i64 = 5_000_000;
/// A camera frame is captured every this many ticks (35 ms, ~28.6 Hz).
pub(crate) const FRAME_EVERY: usize = 7;
/// Simulated seconds per run.
pub(crate) const SECONDS: f64 = 5.0;
/// Seconds after the first fused observation before errors are scored.
pub(crate) const SETTLE_S: f64 = 1.0;
/// The delays studied, ms.
pub(crate) const DELAYS_MS: [i64; 4] = [0, 50, 150, 300];
/// The modes studied, worst first.
pub(crate) const MODES: [DelayMode; 4] = [
    DelayMode::Uncompensated,
    DelayMode::Transform,
    DelayMode::Exact,
    DelayMode::Replay,
];
/// Target acceleration spectral density, m²/s³ (truth and filter agree).
pub(crate) const ACCEL_PSD: f64 = 0.05;
/// Initial target velocity standard deviation, m/s (truth and filter agree).
pub(crate) const VELOCITY_STD: f64 = 0.3;
/// Observation noise standard deviations (x, y, depth), m.
pub(crate) const OBS_STD: [f64; 3] = [0.01, 0.01, 0.02];

/// Small deterministic generator (xorshift64*) with Box-Muller normals.
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub(crate) fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }
}

/// Aggregate figures of one (mode, delay) cell.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Cell {
    /// Position RMSE over scored ticks and runs, m.
    pub(crate) rmse_m: f64,
    /// NEES of `[p; v]` averaged over scored ticks and runs (6 for a consistent filter).
    pub(crate) anees: f64,
    /// Fraction of scored ticks whose run-averaged NEES lies in the 95% band.
    pub(crate) in_band: f64,
    /// Mean position error along the target's true velocity direction, m (a lagging
    /// estimate has a negative value).
    pub(crate) along_velocity_bias_m: f64,
    /// Mean of `|v_true| Δ`: the lag a filter that ignores the target's motion during
    /// the delay would show, m.
    pub(crate) expected_lag_m: f64,
    /// Observations fused / rejected by the gate.
    pub(crate) fused: usize,
    /// Observations rejected by the gate.
    pub(crate) rejected: usize,
}

/// Two-sided 95% band of the run-averaged NEES (6 dof) over `runs` runs, by the
/// Wilson-Hilferty approximation of the chi-square quantiles of `6 runs` dof.
pub(crate) fn nees_band(runs: usize) -> (f64, f64) {
    let k = 6.0 * runs as f64;
    let quantile = |z: f64| {
        let a = 2.0 / (9.0 * k);
        k * (1.0 - a + z * a.sqrt()).powi(3)
    };
    let z = 1.959_963_984_540_054;
    (quantile(-z) / runs as f64, quantile(z) / runs as f64)
}

/// Runs `runs` simulations of one mode at one delay (seeds `seed .. seed + runs`: every
/// cell sees the same trajectories and noise).
#[allow(clippy::needless_range_loop)] // `n` is the tick number, not just an index
pub(crate) fn simulate(
    mode: DelayMode,
    delay_ms: i64,
    runs: usize,
    seed: u64,
) -> Result<Cell, FilterError> {
    let ticks = (SECONDS * 1e9 / TICK_NS as f64) as usize;
    let delay_ticks = (delay_ms * 1_000_000 / TICK_NS) as usize;
    let first_arrival = FRAME_EVERY + delay_ticks;
    let score_from = first_arrival + (SETTLE_S * 1e9 / TICK_NS as f64) as usize;
    let dt = TICK_NS as f64 * 1e-9;
    let mut nees_sum = vec![0.0; ticks + 1];
    let (mut se, mut nees_all, mut scored) = (0.0, 0.0, 0usize);
    let (mut bias, mut lag) = (0.0, 0.0);
    let (mut fused, mut rejected) = (0usize, 0usize);
    let config = FilterConfig {
        accel_psd_m2_s3: ACCEL_PSD,
        initial_velocity_std_m_s: VELOCITY_STD,
        ..FilterConfig::default()
    }
    .with_delay_mode(mode);
    // The process noise of one tick, per axis: Cholesky of q [[dt³/3, dt²/2], [dt²/2, dt]].
    let l11 = (ACCEL_PSD * dt.powi(3) / 3.0).sqrt();
    let l21 = ACCEL_PSD * dt * dt / 2.0 / l11;
    let l22 = (ACCEL_PSD * dt - l21 * l21).sqrt();
    for run in 0..runs {
        let mut rng = Rng::new(seed + run as u64);
        let start = Timestamp::from_nanos(1_000_000_000);
        let mut kf: EgoMotionKf<f64, 128, 16> = EgoMotionKf::with_capacities(config, start)?;
        // World = the first camera frame (x right, y down, z forward).
        let mut world_from_camera = Isometry3::<f64>::identity();
        let mut target_p = Vector3::new(0.3 * rng.normal(), 0.1 * rng.normal(), 4.0);
        let mut target_v = Vector3::from_fn(|_, _| VELOCITY_STD * rng.normal());
        let speed = 0.2 + 0.2 * rng.uniform();
        let (yaw_amp, yaw_freq, yaw_phase) = (0.4, 0.8, core::f64::consts::TAU * rng.uniform());
        let mut pending: Vec<(usize, PointObservation<f64>)> = Vec::new();
        let mut now = start;
        for n in 1..=ticks {
            let t = n as f64 * dt;
            now = now
                .checked_add(TimeDelta::from_nanos(TICK_NS))
                .unwrap_or(now);
            // Camera: forward along its own z, yawing about its own y (down) axis.
            let yaw_rate = yaw_amp * (yaw_freq * t + yaw_phase).sin();
            let step = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, speed * dt),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.0, yaw_rate * dt, 0.0)),
            );
            world_from_camera *= step;
            let motion = CameraMotion {
                current_from_previous: step.inverse(),
            };
            // Target: constant velocity plus white-noise acceleration (exact discretisation).
            for axis in 0..3 {
                let (a, b) = (rng.normal(), rng.normal());
                target_p[axis] += target_v[axis] * dt + l11 * a;
                target_v[axis] += l21 * a + l22 * b;
            }
            kf.predict(now, &motion)?;
            let truth_p = world_from_camera.inverse_transform_point(&Point3::from(target_p));
            let truth_v = world_from_camera.inverse_transform_vector(&target_v);
            if n % FRAME_EVERY == 0 {
                let noisy = truth_p
                    + Vector3::new(
                        OBS_STD[0] * rng.normal(),
                        OBS_STD[1] * rng.normal(),
                        OBS_STD[2] * rng.normal(),
                    );
                let cov = nalgebra::Matrix3::from_diagonal(&Vector3::from(OBS_STD.map(|s| s * s)));
                pending.push((n + delay_ticks, PointObservation::new(now, noisy, cov)?));
            }
            while let Some(&(arrival, obs)) = pending.first() {
                if arrival > n {
                    break;
                }
                pending.remove(0);
                match kf.update(&obs)? {
                    GateOutcome::Rejected { .. } => rejected += 1,
                    _ => fused += 1,
                }
            }
            if n < score_from {
                continue;
            }
            let (Some(p), Some(v), Some(cov)) = (kf.position(), kf.velocity(), kf.covariance())
            else {
                continue;
            };
            let err = Vector6::new(
                p.x - truth_p.x,
                p.y - truth_p.y,
                p.z - truth_p.z,
                v.x - truth_v.x,
                v.y - truth_v.y,
                v.z - truth_v.z,
            );
            let nees = nees(&cov, &err);
            nees_sum[n] += nees;
            nees_all += nees;
            se += err.fixed_rows::<3>(0).norm_squared();
            let speed = truth_v.norm();
            if speed > 1e-9 {
                bias += err.fixed_rows::<3>(0).dot(&truth_v) / speed;
            }
            lag += speed * delay_ms as f64 * 1e-3;
            scored += 1;
        }
    }
    let (lo, hi) = nees_band(runs);
    let scored_ticks = ticks + 1 - score_from.min(ticks + 1);
    let in_band = nees_sum[score_from.min(ticks + 1)..]
        .iter()
        .filter(|s| (lo..=hi).contains(&(**s / runs as f64)))
        .count();
    let denom = scored.max(1) as f64;
    Ok(Cell {
        rmse_m: (se / denom).sqrt(),
        anees: nees_all / denom,
        in_band: in_band as f64 / scored_ticks.max(1) as f64,
        along_velocity_bias_m: bias / denom,
        expected_lag_m: lag / denom,
        fused,
        rejected,
    })
}

fn nees(cov: &Matrix6<f64>, err: &Vector6<f64>) -> f64 {
    match cov.cholesky() {
        Some(ch) => err.dot(&ch.solve(err)),
        None => f64::INFINITY,
    }
}

/// Every cell of the study: `table[d][m]` for `DELAYS_MS[d]`, `MODES[m]`.
pub(crate) fn study(runs: usize, seed: u64) -> Result<[[Cell; 4]; 4], FilterError> {
    let mut table = [[Cell::default(); 4]; 4];
    for (d, row) in table.iter_mut().enumerate() {
        for (m, cell) in row.iter_mut().enumerate() {
            *cell = simulate(MODES[m], DELAYS_MS[d], runs, seed)?;
        }
    }
    Ok(table)
}

/// The study as a text table.
pub(crate) fn format_table(table: &[[Cell; 4]; 4], runs: usize) -> String {
    use core::fmt::Write;
    let (lo, hi) = nees_band(runs);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Monte Carlo: {runs} runs x {SECONDS} s at 200 Hz, frames every {} ms, q = {ACCEL_PSD} m^2/s^3; \
         NEES 95% band for the {runs}-run average: [{lo:.2}, {hi:.2}] (6 dof)",
        FRAME_EVERY as i64 * TICK_NS / 1_000_000
    );
    let _ = writeln!(
        s,
        "{:>6} | {:>13} | {:>8} | {:>12} | {:>7} | {:>8} | {:>13} | {:>14}",
        "delay",
        "mode",
        "RMSE mm",
        "lag bias mm",
        "|v|Δ mm",
        "ANEES",
        "ticks in band",
        "fused/rejected"
    );
    for (d, row) in table.iter().enumerate() {
        for (m, c) in row.iter().enumerate() {
            let _ = writeln!(
                s,
                "{:>4}ms | {:>13} | {:>8.2} | {:>12.2} | {:>7.1} | {:>8.2} | {:>12.0}% | {:>8}/{:<5}",
                DELAYS_MS[d],
                format!("{:?}", MODES[m]),
                c.rmse_m * 1e3,
                c.along_velocity_bias_m * 1e3,
                c.expected_lag_m * 1e3,
                c.anees,
                c.in_band * 100.0,
                c.fused,
                c.rejected
            );
        }
    }
    s
}

#[allow(dead_code)]
fn main() -> Result<(), FilterError> {
    let runs = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(100);
    let table = study(runs, 2026)?;
    print!("{}", format_table(&table, runs));
    Ok(())
}
