//! The mission's configuration: every gain and limit, one TOML file.
//!
//! [`MissionConfig::default`] holds the paper's values where it gives them (220 Hz
//! control, kp = 8 N·m/rad, kd = 0.1 N·m·s/rad, chunk step 1/30 s) and the family's
//! documented defaults elsewhere. [`MissionConfig::from_toml_str`] rejects unknown
//! fields and validates every value; an error names the field by its dotted path
//! (`approach.stand_off_m`) and says why.

use serde::{Deserialize, Serialize};
use tonav_control::{
    AamConfig, ImpedanceGains, ImpedanceMode, MitRanges, NormalAlignment, SafetyFilterConfig,
    SubgoalConfig,
};
use tonav_core::{JointVector, TimeDelta};
use tonav_filter::{DelayMode, FilterConfig};
use tonav_policy::executor::ExecutorConfig;

use super::MissionError;

/// A time span in seconds as a [`TimeDelta`], or an error naming `field`.
fn secs(field: &str, s: f64) -> Result<TimeDelta, MissionError> {
    if !(s.is_finite() && s >= 0.0) {
        return Err(MissionError::config(
            field,
            format!("must be finite and >= 0 s, got {s}"),
        ));
    }
    TimeDelta::from_secs_f64(s).map_err(|e| MissionError::config(field, e.to_string()))
}

/// `v` for an error message: as written for ordinary magnitudes, in scientific notation
/// beyond them (`1e300`, not three hundred digits).
fn short_number(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

fn positive(field: &str, v: f64) -> Result<(), MissionError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(MissionError::config(
            field,
            format!("must be finite and > 0, got {}", short_number(v)),
        ))
    }
}

fn positive_at_most(field: &str, v: f64, max: f64, unit: &str) -> Result<(), MissionError> {
    if v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(MissionError::config(
            field,
            format!("must be in (0, {max}] {unit}, got {}", short_number(v)),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), MissionError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(MissionError::config(
            field,
            format!("must be finite and >= 0, got {}", short_number(v)),
        ))
    }
}

/// Control ticks of history the mission's estimator keeps (odometry and filter
/// snapshots): at the default 220 Hz, 1.16 s, against the default 0.5 s
/// `filter.max_measurement_age_s`. [`MissionConfig::validate`] refuses a rate and age
/// whose delays would not fit.
pub const FILTER_HISTORY_TICKS: usize = 256;

/// The control loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopSettings {
    /// Control rate, Hz. Default 220 (the paper's).
    pub control_rate_hz: f64,
}

impl Default for LoopSettings {
    fn default() -> Self {
        Self {
            control_rate_hz: 220.0,
        }
    }
}

/// Perception: segmentation requests, measurement noise, the depth cloud for the
/// safety filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionSettings {
    /// Submit every n-th new camera frame to the segmenter (1 = every frame). Default 3
    /// (10 Hz at 30 Hz): a late segmenter with a few requests in flight drops the oldest
    /// when asked faster than it answers.
    pub segment_every_frames: u32,
    /// Pixel noise of the mask's median pixel, px. Default 2.
    pub pixel_std_px: f64,
    /// Depth noise of the mask's median depth at 0 m, m. Default 0.01.
    pub depth_std_m: f64,
    /// Extra depth noise per metre of depth. Default 0.01 (1 cm at 1 m).
    pub depth_std_per_m: f64,
    /// Nearest valid depth, m. Default 0.1.
    pub min_depth_m: f64,
    /// Farthest valid depth, m. Default 8.
    pub max_depth_m: f64,
    /// Depth-cloud subsampling for the safety filter: every n-th row and column. Default 4.
    pub obstacle_stride_px: u32,
    /// Depth points below this height above the floor are floor, not obstacles, m. Default 0.05.
    pub obstacle_min_height_m: f64,
    /// Depth points above this height cannot hit the base, m. Default 1.0.
    pub obstacle_max_height_m: f64,
    /// Radius of each depth point obstacle, m. Default 0.02.
    pub obstacle_radius_m: f64,
    /// At most this many (nearest) depth points constrain the safety filter. Default 24.
    pub obstacle_max_points: usize,
    /// Depth points that left the camera's view (below it, beside it after a turn, or
    /// closer than `min_depth_m`) still constrain the safety filter for this long, s
    /// (0: only what the newest frame sees). Default 10; at most 600.
    pub obstacle_memory_s: f64,
    /// Remembered points farther than this from the base are forgotten, m. Default 1.5
    /// (the safety filter's default `influence_m`); at most 10.
    pub obstacle_memory_range_m: f64,
}

impl Default for PerceptionSettings {
    fn default() -> Self {
        Self {
            segment_every_frames: 3,
            pixel_std_px: 2.0,
            depth_std_m: 0.01,
            depth_std_per_m: 0.01,
            min_depth_m: 0.1,
            max_depth_m: 8.0,
            obstacle_stride_px: 4,
            obstacle_min_height_m: 0.05,
            obstacle_max_height_m: 1.0,
            obstacle_radius_m: 0.02,
            obstacle_max_points: 24,
            obstacle_memory_s: 10.0,
            obstacle_memory_range_m: 1.5,
        }
    }
}

/// How delayed observations are fused (the filter's [`DelayMode`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelaySetting {
    /// [`DelayMode::Uncompensated`]: no delay handling (the ablation baseline).
    Uncompensated,
    /// [`DelayMode::Transform`]: the paper's transform into the current frame.
    Transform,
    /// [`DelayMode::Exact`]: the transform plus the target's motion over the delay.
    #[default]
    Exact,
    /// [`DelayMode::Replay`]: re-run the filter from the capture time.
    Replay,
}

impl From<DelaySetting> for DelayMode {
    fn from(d: DelaySetting) -> Self {
        match d {
            DelaySetting::Uncompensated => DelayMode::Uncompensated,
            DelaySetting::Transform => DelayMode::Transform,
            DelaySetting::Exact => DelayMode::Exact,
            DelaySetting::Replay => DelayMode::Replay,
        }
    }
}

/// The target estimator ([`FilterConfig`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterSettings {
    /// Target acceleration noise, m²/s³. Default 0.02 (a static target, odometry drift
    /// absorbed by it).
    pub accel_psd_m2_s3: f64,
    /// Odometry translation noise, m²/s. Default 1e-4.
    pub odom_translation_psd_m2_s: f64,
    /// Odometry rotation noise, rad²/s. Default 1e-4.
    pub odom_rotation_psd_rad2_s: f64,
    /// Velocity standard deviation at track start, m/s. Default 0.05.
    pub initial_velocity_std_m_s: f64,
    /// Chi-square gate probability; 0 disables the gate. Default 0.999.
    pub gate_probability: f64,
    /// Capture time jitter, s. Default 0.
    pub capture_jitter_std_s: f64,
    /// Delay handling. Default `exact`.
    pub delay_mode: DelaySetting,
    /// Account for the process noise over the delay. Default true.
    pub correlate_delay_noise: bool,
    /// The estimate is unreliable once the last fused capture is older, s. Default 0.5.
    pub max_measurement_age_s: f64,
    /// The estimate is unreliable while the position covariance trace exceeds this, m².
    /// Default 0.03.
    pub max_position_trace_m2: f64,
}

impl Default for FilterSettings {
    fn default() -> Self {
        Self {
            accel_psd_m2_s3: 0.02,
            odom_translation_psd_m2_s: 1e-4,
            odom_rotation_psd_rad2_s: 1e-4,
            initial_velocity_std_m_s: 0.05,
            gate_probability: 0.999,
            capture_jitter_std_s: 0.0,
            delay_mode: DelaySetting::Exact,
            correlate_delay_noise: true,
            max_measurement_age_s: 0.5,
            max_position_trace_m2: 0.03,
        }
    }
}

impl FilterSettings {
    /// The estimator configuration.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the bad `filter.*` field.
    pub fn to_config(&self) -> Result<FilterConfig<f64>, MissionError> {
        let c = FilterConfig {
            accel_psd_m2_s3: self.accel_psd_m2_s3,
            odom_translation_psd_m2_s: self.odom_translation_psd_m2_s,
            odom_rotation_psd_rad2_s: self.odom_rotation_psd_rad2_s,
            initial_velocity_std_m_s: self.initial_velocity_std_m_s,
            gate_probability: (self.gate_probability != 0.0).then_some(self.gate_probability),
            capture_jitter_std_s: self.capture_jitter_std_s,
            delay_mode: self.delay_mode.into(),
            correlate_delay_noise: self.correlate_delay_noise,
            max_measurement_age_s: self.max_measurement_age_s,
            max_position_trace_m2: self.max_position_trace_m2,
        };
        c.validate()
            .map_err(|e| MissionError::config("filter", e.to_string()))?;
        Ok(c)
    }
}

/// Sub-goal execution: the `[subgoal]` section is the executor's own [`SubgoalConfig`]
/// (its defaults, its validation; durations in seconds, `timeout_slack_s`,
/// `blocked_window_s`, `stop_timeout_s`, `max_step_s`).
pub type SubgoalSettings = SubgoalConfig;

/// The approach ([`AamConfig`], times in s) and its mission-level limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ApproachSettings {
    /// Stand-off distance `d*`, m; `None`: the task's (a scenario's `stand_off_m`), else
    /// the control crate's default from the arm's reach.
    pub stand_off_m: Option<f64>,
    /// `AamConfig::align_exit_eu`, normalised image units.
    pub align_exit_eu: f64,
    /// `AamConfig::align_enter_eu`, normalised image units.
    pub align_enter_eu: f64,
    /// `AamConfig::ready_enter_eu`, normalised image units.
    pub ready_enter_eu: f64,
    /// `AamConfig::ready_exit_eu`, normalised image units.
    pub ready_exit_eu: f64,
    /// `AamConfig::ready_enter_ed_m`, m.
    pub ready_enter_ed_m: f64,
    /// `AamConfig::ready_exit_ed_m`, m.
    pub ready_exit_ed_m: f64,
    /// `AamConfig::ready_dwell`, s.
    pub ready_dwell_s: f64,
    /// `AamConfig::yaw_gain_rad_s`, rad/s.
    pub yaw_gain_rad_s: f64,
    /// `AamConfig::forward_gain_1_s`, 1/s.
    pub forward_gain_1_s: f64,
    /// `AamConfig::max_forward_m_s`, m/s.
    pub max_forward_m_s: f64,
    /// `AamConfig::max_reverse_m_s`, m/s.
    pub max_reverse_m_s: f64,
    /// `AamConfig::max_yaw_rate_rad_s`, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// `AamConfig::max_forward_accel_m_s2`, m/s².
    pub max_forward_accel_m_s2: f64,
    /// `AamConfig::max_yaw_accel_rad_s2`, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// `AamConfig::measurement_timeout`, s.
    pub measurement_timeout_s: f64,
    /// `AamConfig::estimate_timeout`, s.
    pub estimate_timeout_s: f64,
    /// `AamConfig::max_position_variance_m2`, m².
    pub max_position_variance_m2: f64,
    /// `AamConfig::recover_variance_fraction`, dimensionless.
    pub recover_variance_fraction: f64,
    /// `AamConfig::max_step_s`, s.
    pub max_step_s: f64,
    /// The approach fails if it has not reached `Ready` after this long, s. Default 40.
    pub timeout_s: f64,
    /// A safe stop that lasts this long ends the mission, s. Default 4.
    pub max_safe_stop_s: f64,
    /// Commanding forward for this long without getting `stall_min_progress_m` closer to
    /// the stand-off is a stall (something the camera no longer sees holds the base): a
    /// safe stop, s. Default 3 (longer than the safety filter's `blocked_time_s`, which
    /// handles what the camera sees).
    pub stall_window_s: f64,
    /// See `stall_window_s`, m. Default 0.02.
    pub stall_min_progress_m: f64,
    /// The `[approach.alignment]` section: with it, the approach also turns the base
    /// onto the object's front-face normal (estimated from the mask's depth) and centres
    /// it on the normal line ([`NormalAlignment`]'s fields and defaults; angles in rad).
    /// Absent (the default): the paper's controller, which ends wherever the line of
    /// sight does.
    pub alignment: Option<NormalAlignment>,
}

impl Default for ApproachSettings {
    fn default() -> Self {
        let c = AamConfig::default();
        Self {
            stand_off_m: None,
            align_exit_eu: c.align_exit_eu,
            align_enter_eu: c.align_enter_eu,
            ready_enter_eu: c.ready_enter_eu,
            ready_exit_eu: c.ready_exit_eu,
            // Tighter than the controller's defaults (0.03 / 0.06 m): a push switch with
            // 12 mm of travel needs the base within a centimetre of its stand-off.
            ready_enter_ed_m: 0.01,
            ready_exit_ed_m: 0.025,
            ready_dwell_s: c.ready_dwell.as_secs_f64(),
            yaw_gain_rad_s: c.yaw_gain_rad_s,
            forward_gain_1_s: c.forward_gain_1_s,
            max_forward_m_s: c.max_forward_m_s,
            max_reverse_m_s: c.max_reverse_m_s,
            max_yaw_rate_rad_s: c.max_yaw_rate_rad_s,
            max_forward_accel_m_s2: c.max_forward_accel_m_s2,
            max_yaw_accel_rad_s2: c.max_yaw_accel_rad_s2,
            measurement_timeout_s: c.measurement_timeout.as_secs_f64(),
            estimate_timeout_s: c.estimate_timeout.as_secs_f64(),
            max_position_variance_m2: c.max_position_variance_m2,
            recover_variance_fraction: c.recover_variance_fraction,
            max_step_s: c.max_step.as_secs_f64(),
            timeout_s: 40.0,
            max_safe_stop_s: 4.0,
            stall_window_s: 3.0,
            stall_min_progress_m: 0.02,
            alignment: None,
        }
    }
}

impl ApproachSettings {
    /// The controller configuration with stand-off `stand_off_m` (m) unless one is set here.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the bad `approach.*` field.
    pub fn to_config(&self, task_stand_off_m: Option<f64>) -> Result<AamConfig, MissionError> {
        positive("approach.timeout_s", self.timeout_s)?;
        positive("approach.max_safe_stop_s", self.max_safe_stop_s)?;
        positive("approach.stall_window_s", self.stall_window_s)?;
        positive("approach.stall_min_progress_m", self.stall_min_progress_m)?;
        let (field, stand_off_m) = match (self.stand_off_m, task_stand_off_m) {
            (Some(d), _) => ("approach.stand_off_m", d),
            (None, Some(d)) => ("manipulation.stand_off_m (the scenario's)", d),
            (None, None) => ("approach.stand_off_m", tonav_control::DEFAULT_STAND_OFF_M),
        };
        // From farther than the arm reaches, Ready would be reached and the task fail.
        let reach = tonav_control::PIPER_REACH_M;
        if !(stand_off_m.is_finite() && stand_off_m > 0.0 && stand_off_m <= reach) {
            return Err(MissionError::config(
                field,
                format!(
                    "must be in (0, {reach}] m, the Piper's reach, got {}",
                    short_number(stand_off_m)
                ),
            ));
        }
        let c = AamConfig {
            stand_off_m,
            align_exit_eu: self.align_exit_eu,
            align_enter_eu: self.align_enter_eu,
            ready_enter_eu: self.ready_enter_eu,
            ready_exit_eu: self.ready_exit_eu,
            ready_enter_ed_m: self.ready_enter_ed_m,
            ready_exit_ed_m: self.ready_exit_ed_m,
            ready_dwell: secs("approach.ready_dwell_s", self.ready_dwell_s)?,
            yaw_gain_rad_s: self.yaw_gain_rad_s,
            forward_gain_1_s: self.forward_gain_1_s,
            max_forward_m_s: self.max_forward_m_s,
            max_reverse_m_s: self.max_reverse_m_s,
            max_yaw_rate_rad_s: self.max_yaw_rate_rad_s,
            max_forward_accel_m_s2: self.max_forward_accel_m_s2,
            max_yaw_accel_rad_s2: self.max_yaw_accel_rad_s2,
            measurement_timeout: secs(
                "approach.measurement_timeout_s",
                self.measurement_timeout_s,
            )?,
            estimate_timeout: secs("approach.estimate_timeout_s", self.estimate_timeout_s)?,
            max_position_variance_m2: self.max_position_variance_m2,
            recover_variance_fraction: self.recover_variance_fraction,
            max_step: secs("approach.max_step_s", self.max_step_s)?,
            nominal_step: AamConfig::default().nominal_step,
        };
        c.validate()
            .map_err(|e| MissionError::config("approach", e.to_string()))?;
        if let Some(a) = &self.alignment {
            a.validate_for(&c)
                .map_err(|e| MissionError::config("approach.alignment", e.to_string()))?;
        }
        Ok(c)
    }
}

/// The safety filter on the base twist ([`SafetyFilterConfig`], times in s), the
/// robot's footprint, and when a throttled base counts as blocked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetySettings {
    /// `false` sends the controllers' twists unfiltered (an ablation). Default true.
    pub enabled: bool,
    /// `SafetyFilterConfig::max_vx_m_s`, m/s.
    pub max_vx_m_s: f64,
    /// `SafetyFilterConfig::max_vy_m_s`, m/s.
    pub max_vy_m_s: f64,
    /// `SafetyFilterConfig::max_yaw_rate_rad_s`, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// `SafetyFilterConfig::max_accel_m_s2`, m/s².
    pub max_accel_m_s2: f64,
    /// `SafetyFilterConfig::max_yaw_accel_rad_s2`, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// `SafetyFilterConfig::alpha_1_s`, 1/s.
    pub alpha_1_s: f64,
    /// `SafetyFilterConfig::margin_m`, m.
    pub margin_m: f64,
    /// `SafetyFilterConfig::influence_m`, m.
    pub influence_m: f64,
    /// `SafetyFilterConfig::max_step_s`, s.
    pub max_step_s: f64,
    /// Half extents of the footprint box, m. Default the Go2-W's (0.38, 0.22, 0.20).
    pub footprint_half_extents_m: [f64; 3],
    /// Height of the footprint box's centre above the floor, m. Default 0.20.
    pub footprint_center_height_m: f64,
    /// The filter holding the base below `blocked_speed_fraction` of the wanted speed
    /// for this long is a safety violation (a safe stop), s. Default 1.5.
    pub blocked_time_s: f64,
    /// See `blocked_time_s`. Default 0.2.
    pub blocked_speed_fraction: f64,
    /// Wanted speeds below this never count as blocked, m/s. Default 0.05.
    pub blocked_min_speed_m_s: f64,
    /// Keep the base out of floor no recent camera frame has seen (beside and behind the
    /// camera, behind what it sees): the unseen cells next to the seen ones, beside and
    /// behind the body, constrain the filter like obstacles that never push. Default
    /// false: the Go2-W's lateral motion (the face-normal alignment) mostly goes where a
    /// forward camera has not looked, and is then held back (see the README).
    pub unseen_is_obstacle: bool,
    /// The floor the camera has seen (what detours are planned over and, with
    /// `unseen_is_obstacle`, where the base may move) is forgotten after this long, s.
    /// Default 60 (a mission's sub-goals and approach; the floor beside the base at the
    /// end of a 1.75 m leg and a turn was seen ~12 s earlier); at most 600.
    pub seen_memory_s: f64,
    /// Seen floor farther than this from the base is forgotten (coming back, the base
    /// must see it again), m. Default 2.5: a 60° camera sees 1.1 m to the side of its
    /// path within it; at most 10.
    pub seen_range_m: f64,
    /// The floor within this distance of the camera at the start counts as seen (a
    /// forward camera cannot see beside its own body; place the robot with this much
    /// room around it), m. Default 1.0.
    pub clear_at_start_m: f64,
}

impl Default for SafetySettings {
    fn default() -> Self {
        let c = SafetyFilterConfig::default();
        Self {
            enabled: true,
            max_vx_m_s: c.max_vx_m_s,
            max_vy_m_s: c.max_vy_m_s,
            max_yaw_rate_rad_s: c.max_yaw_rate_rad_s,
            max_accel_m_s2: c.max_accel_m_s2,
            max_yaw_accel_rad_s2: c.max_yaw_accel_rad_s2,
            alpha_1_s: c.alpha_1_s,
            margin_m: c.margin_m,
            influence_m: c.influence_m,
            max_step_s: c.max_step.as_secs_f64(),
            footprint_half_extents_m: [0.38, 0.22, 0.20],
            footprint_center_height_m: 0.20,
            blocked_time_s: 1.5,
            blocked_speed_fraction: 0.2,
            blocked_min_speed_m_s: 0.05,
            unseen_is_obstacle: false,
            seen_memory_s: 60.0,
            seen_range_m: 2.5,
            clear_at_start_m: 1.0,
        }
    }
}

impl SafetySettings {
    /// The filter configuration.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the bad `safety.*` field.
    pub fn to_config(&self) -> Result<SafetyFilterConfig, MissionError> {
        for (i, v) in self.footprint_half_extents_m.iter().enumerate() {
            positive(&format!("safety.footprint_half_extents_m[{i}]"), *v)?;
        }
        non_negative(
            "safety.footprint_center_height_m",
            self.footprint_center_height_m,
        )?;
        positive("safety.blocked_time_s", self.blocked_time_s)?;
        if !(self.blocked_speed_fraction > 0.0 && self.blocked_speed_fraction < 1.0) {
            return Err(MissionError::config(
                "safety.blocked_speed_fraction",
                format!("must be in (0, 1), got {}", self.blocked_speed_fraction),
            ));
        }
        positive("safety.blocked_min_speed_m_s", self.blocked_min_speed_m_s)?;
        non_negative("safety.clear_at_start_m", self.clear_at_start_m)?;
        positive_at_most("safety.seen_range_m", self.seen_range_m, 10.0, "m")?;
        positive_at_most("safety.seen_memory_s", self.seen_memory_s, 600.0, "s")?;
        let c = SafetyFilterConfig {
            max_vx_m_s: self.max_vx_m_s,
            max_vy_m_s: self.max_vy_m_s,
            max_yaw_rate_rad_s: self.max_yaw_rate_rad_s,
            max_accel_m_s2: self.max_accel_m_s2,
            max_yaw_accel_rad_s2: self.max_yaw_accel_rad_s2,
            alpha_1_s: self.alpha_1_s,
            margin_m: self.margin_m,
            influence_m: self.influence_m,
            max_step: secs("safety.max_step_s", self.max_step_s)?,
            always_solve: false,
        };
        c.validate()
            .map_err(|e| MissionError::config("safety", e.to_string()))?;
        Ok(c)
    }
}

/// Manipulation: impedance gains, the chunk executor, contact detection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ManipulationSettings {
    /// Position gain on every joint, N·m/rad. `None` (omit): the task's (a scenario's
    /// `manipulation.kp`, the gain its trajectory was made for), else 8 (the paper's).
    /// A value here wins over the task's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<f64>,
    /// Velocity gain on every joint, N·m·s/rad. `None` (omit): the task's (a scenario's
    /// `manipulation.kd`), else 0.1 (the paper's; 0 is the position-only baseline).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f64>,
    /// `true`: `tau = kp (q_ref - q) + kd (qd_ref - qd)`; `false`: the reference velocity
    /// is ignored (`kd` damps the measured velocity only). Default true.
    pub velocity_term: bool,
    /// Time to keep holding the last reference after the trajectory ends, s. Default 1.
    pub settle_s: f64,
    /// A joint torque norm above this is contact, N·m. Default 0.6.
    pub contact_torque_nm: f64,
    /// Contact must hold (or be gone) this long to count as made (or lost), s. Default 0.1.
    pub contact_debounce_s: f64,
    /// Temporal-ensembling coefficient; `None` (omit) replaces the plan by each chunk.
    /// Default 0.01.
    pub ensemble_coeff: Option<f64>,
    /// Cross-fade at chunk switches, s. Default 0.1.
    pub crossfade_s: f64,
    /// Largest accepted jump of a chunk from the current reference, rad. Default 0.25.
    pub max_jump_rad: f64,
    /// Largest accepted chunk age at arrival, s. Default 0.3.
    pub max_chunk_age_s: f64,
    /// How far beyond a joint's range a chunk's sample is clamped to it instead of the
    /// chunk refused, rad (0: refuse any). Default 0.05.
    pub limit_margin_rad: f64,
}

impl Default for ManipulationSettings {
    fn default() -> Self {
        let e = ExecutorConfig::default();
        Self {
            kp: None,
            kd: None,
            velocity_term: true,
            settle_s: 1.0,
            contact_torque_nm: 0.6,
            contact_debounce_s: 0.1,
            ensemble_coeff: e.ensemble_coeff,
            crossfade_s: e.crossfade.as_secs_f64(),
            max_jump_rad: e.max_jump_rad,
            max_chunk_age_s: e.max_chunk_age.as_secs_f64(),
            limit_margin_rad: e.limit_margin_rad,
        }
    }
}

impl ManipulationSettings {
    /// The `(kp, kd)` the manipulation runs with: this section's where given, else the
    /// task's (`task`: a scenario's replay gains), else the paper's 8 and 0.1.
    #[must_use]
    pub fn effective_gains(&self, task: Option<(f64, f64)>) -> (f64, f64) {
        let (task_kp, task_kd) = task.unzip();
        (
            self.kp
                .or(task_kp)
                .unwrap_or(tonav_core::MitCommand::PAPER_KP),
            self.kd
                .or(task_kd)
                .unwrap_or(tonav_core::MitCommand::PAPER_KD),
        )
    }

    /// The impedance gains ([`ManipulationSettings::effective_gains`]).
    ///
    /// # Errors
    /// [`MissionError::Config`] for a gain outside the Piper's MIT range (kp 0–500
    /// N·m/rad, kd 0–5 N·m·s/rad, [`MitRanges::PIPER`]), naming `manipulation.kp` /
    /// `manipulation.kd` (the task's gain when it is the task's).
    pub fn gains(&self, task: Option<(f64, f64)>) -> Result<ImpedanceGains<6>, MissionError> {
        let (kp, kd) = self.effective_gains(task);
        let (kp_field, kd_field) = (
            if self.kp.is_some() {
                "manipulation.kp"
            } else {
                "task manipulation.kp"
            },
            if self.kd.is_some() {
                "manipulation.kd"
            } else {
                "task manipulation.kd"
            },
        );
        // Within what the Piper's MIT frame can carry, so that a bad gain is refused
        // when the configuration loads (or the mission starts), not after the approach.
        let ranges = MitRanges::PIPER;
        for (field, value, max, unit) in [
            (kp_field, kp, ranges.kp_max, "N·m/rad"),
            (kd_field, kd, ranges.kd_max, "N·m·s/rad"),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(MissionError::config(
                    field,
                    format!(
                        "must be in [0, {max}] {unit} (the Piper's MIT range), got {}",
                        short_number(value)
                    ),
                ));
            }
        }
        Ok(ImpedanceGains {
            kp: JointVector::repeat(kp),
            kd: JointVector::repeat(kd),
            mode: if self.velocity_term {
                ImpedanceMode::PositionVelocity
            } else {
                ImpedanceMode::PositionOnly
            },
        })
    }

    /// The chunk executor configuration.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the bad `manipulation.*` field.
    pub fn executor(&self) -> Result<ExecutorConfig, MissionError> {
        non_negative("manipulation.settle_s", self.settle_s)?;
        positive("manipulation.contact_torque_nm", self.contact_torque_nm)?;
        non_negative("manipulation.contact_debounce_s", self.contact_debounce_s)?;
        if let Some(k) = self.ensemble_coeff
            && !k.is_finite()
        {
            return Err(MissionError::config(
                "manipulation.ensemble_coeff",
                format!("must be finite, got {k}"),
            ));
        }
        positive("manipulation.max_jump_rad", self.max_jump_rad)?;
        non_negative("manipulation.limit_margin_rad", self.limit_margin_rad)?;
        Ok(ExecutorConfig {
            ensemble_coeff: self.ensemble_coeff,
            crossfade: secs("manipulation.crossfade_s", self.crossfade_s)?,
            max_jump_rad: self.max_jump_rad,
            max_chunk_age: secs("manipulation.max_chunk_age_s", self.max_chunk_age_s)?,
            limit_margin_rad: self.limit_margin_rad,
        })
    }
}

/// Every gain and limit of the mission, one TOML table per section (`[loop]`,
/// `[perception]`, `[filter]`, `[subgoal]`, `[approach]`, `[safety]`,
/// `[manipulation]`). The defaults are the paper's values where it gives them (220 Hz,
/// kp = 8 N·m/rad, kd = 0.1 N·m·s/rad) and the family's documented defaults elsewhere;
/// unknown fields are rejected and every error names its field by dotted path.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionConfig {
    /// The control loop.
    #[serde(rename = "loop")]
    pub control: LoopSettings,
    /// Perception.
    pub perception: PerceptionSettings,
    /// The target estimator.
    pub filter: FilterSettings,
    /// Sub-goal execution.
    pub subgoal: SubgoalSettings,
    /// The approach.
    pub approach: ApproachSettings,
    /// The safety filter.
    pub safety: SafetySettings,
    /// Detours around obstacles that block the approach.
    pub detour: DetourSettings,
    /// Manipulation.
    pub manipulation: ManipulationSettings,
}

/// Detours around an obstacle that blocks the approach (`[detour]`): when the safety
/// filter holds the base back, the mission backs off, plans the shortest path on the
/// remembered obstacles (and, with `safety.unseen_is_obstacle`, the seen floor) to the
/// nearest place from which the line to the target is clear, drives it as sub-goals and
/// resumes the approach.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetourSettings {
    /// `false`: a blocked approach ends the mission (`obstacle_blocking`). Default true.
    pub enabled: bool,
    /// At most this many detours per mission; the next block stops with `no_detour`.
    /// Default 2.
    pub max_detours: u32,
    /// The path stays within this distance of where it starts, m. Default 2.0.
    pub range_m: f64,
    /// Reverse this far before planning (room to turn away from the obstacle), m; at
    /// most `subgoal.max_reverse_m`. Default 0.25.
    pub back_off_m: f64,
    /// The detour ends at least this much farther from the target than the base stands
    /// at `Ready` (room for the approach to settle), m. Default 0.4.
    pub resume_margin_m: f64,
}

impl Default for DetourSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            max_detours: 2,
            range_m: 2.0,
            back_off_m: 0.25,
            resume_margin_m: 0.4,
        }
    }
}

/// The field a TOML error names when it concerns the text as a whole.
const TEXT: &str = "(TOML text)";

impl MissionConfig {
    /// Parses and validates a configuration file's text.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the field (a parse error names the line and key).
    pub fn from_toml_str(text: &str) -> Result<Self, MissionError> {
        let c: Self =
            toml::from_str(text).map_err(|e| MissionError::config(TEXT, e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a configuration file.
    ///
    /// # Errors
    /// [`MissionError::Io`], or as [`MissionConfig::from_toml_str`].
    pub fn from_path(path: impl AsRef<std::path::Path>) -> Result<Self, MissionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| MissionError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        // Name the file in every error: the parse error in place of the text, a bad
        // field before its dotted path.
        Self::from_toml_str(&text).map_err(|e| match e {
            MissionError::Config { field, reason } => MissionError::Config {
                field: if field == TEXT {
                    path.display().to_string()
                } else {
                    format!("{}: {field}", path.display())
                },
                reason,
            },
            other => other,
        })
    }

    /// The configuration as TOML text (what `tonav config --print-default` prints).
    ///
    /// # Errors
    /// [`MissionError::Config`] if serialisation fails (it does not for valid values).
    pub fn to_toml_string(&self) -> Result<String, MissionError> {
        toml::to_string(self).map_err(|e| MissionError::config(TEXT, e.to_string()))
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`MissionError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), MissionError> {
        let r = self.control.control_rate_hz;
        if !(r.is_finite() && (1.0..=10_000.0).contains(&r)) {
            return Err(MissionError::config(
                "loop.control_rate_hz",
                format!("must be in [1, 10000] Hz, got {r}"),
            ));
        }
        let p = &self.perception;
        if p.segment_every_frames == 0 {
            return Err(MissionError::config(
                "perception.segment_every_frames",
                "must be >= 1",
            ));
        }
        positive("perception.pixel_std_px", p.pixel_std_px)?;
        positive("perception.depth_std_m", p.depth_std_m)?;
        non_negative("perception.depth_std_per_m", p.depth_std_per_m)?;
        positive("perception.min_depth_m", p.min_depth_m)?;
        if !(p.max_depth_m.is_finite() && p.max_depth_m > p.min_depth_m) {
            return Err(MissionError::config(
                "perception.max_depth_m",
                "must be finite and above min_depth_m",
            ));
        }
        if p.obstacle_stride_px == 0 {
            return Err(MissionError::config(
                "perception.obstacle_stride_px",
                "must be >= 1",
            ));
        }
        non_negative("perception.obstacle_min_height_m", p.obstacle_min_height_m)?;
        if !(p.obstacle_max_height_m.is_finite()
            && p.obstacle_max_height_m > p.obstacle_min_height_m)
        {
            return Err(MissionError::config(
                "perception.obstacle_max_height_m",
                "must be finite and above obstacle_min_height_m",
            ));
        }
        non_negative("perception.obstacle_radius_m", p.obstacle_radius_m)?;
        if !(0.0..=600.0).contains(&p.obstacle_memory_s) {
            return Err(MissionError::config(
                "perception.obstacle_memory_s",
                format!("must be in [0, 600] s, got {}", p.obstacle_memory_s),
            ));
        }
        positive_at_most(
            "perception.obstacle_memory_range_m",
            p.obstacle_memory_range_m,
            10.0,
            "m",
        )?;
        self.filter.to_config()?;
        self.check_filter_history()?;
        self.subgoal
            .validate()
            .map_err(|e| MissionError::config("subgoal", e.to_string()))?;
        self.approach.to_config(None)?;
        self.safety.to_config()?;
        let d = &self.detour;
        positive_at_most("detour.range_m", d.range_m, 5.0, "m")?;
        non_negative("detour.back_off_m", d.back_off_m)?;
        if d.back_off_m > self.subgoal.max_reverse_m {
            return Err(MissionError::config(
                "detour.back_off_m",
                format!(
                    "must be at most subgoal.max_reverse_m ({} m), got {}",
                    self.subgoal.max_reverse_m,
                    short_number(d.back_off_m)
                ),
            ));
        }
        non_negative("detour.resume_margin_m", d.resume_margin_m)?;
        self.manipulation.gains(None)?;
        self.manipulation.executor()?;
        Ok(())
    }

    /// The estimator keeps one snapshot per control tick for
    /// [`FILTER_HISTORY_TICKS`] ticks: a measurement delayed by up to
    /// `filter.max_measurement_age_s` (the longest delay worth fusing) must still find its
    /// capture instant in that history, or it would be dropped as unusable.
    fn check_filter_history(&self) -> Result<(), MissionError> {
        // Two ticks of margin: the tick before the capture and the current one.
        let needed =
            (self.control.control_rate_hz * self.filter.max_measurement_age_s).ceil() + 2.0;
        if needed > FILTER_HISTORY_TICKS as f64 {
            return Err(MissionError::config(
                "filter.max_measurement_age_s",
                format!(
                    "at loop.control_rate_hz = {} a delay of {} s spans {needed} control ticks, \
                     more than the estimator's history of {FILTER_HISTORY_TICKS}; lower the \
                     rate or the age",
                    short_number(self.control.control_rate_hz),
                    short_number(self.filter.max_measurement_age_s),
                ),
            ));
        }
        Ok(())
    }

    /// The control period.
    #[must_use]
    pub fn control_period(&self) -> TimeDelta {
        TimeDelta::from_nanos((1e9 / self.control.control_rate_hz).round() as i64)
    }
}
