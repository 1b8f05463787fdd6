//! Ablation conditions and variants for `tonav sim --ablate` (the paper's Tables I and
//! II, feature `sim`).
//!
//! A *variant* changes the system: the filter's delay mode, the safety filter, the
//! impedance law's velocity term. A *condition* changes the world (and, where the
//! paper's setting needs it, the approach speed) so that the variant's difference has
//! something to act on; in the benign scenario files every variant succeeds. Each
//! condition is a seeded [`Perturbation`] of the scenario plus configuration changes;
//! success is still judged only by the simulator's task test and the approach's
//! `Ready` criteria.
//!
//! | condition  | what changes | variants compared |
//! |------------|--------------|-------------------|
//! | `nominal`  | nothing (the scenario files) | all |
//! | `latency`  | segmentation 300 ± 80 ms (at least 150 ms) with three 1 s spikes of +350 ms, a hand-over 10–20° off the target, a faster approach (0.45 m/s, 0.8 rad/s, yaw gain 1.2 rad/s) | full, `Transform`, uncompensated |
//! | `obstacle` | a 0.12 × 0.12 × 1.0 m post on the approach path, up to 5 cm off its axis | full, safety filter off |
//! | `contact`  | the demonstration played 2x faster, the object's resistance (mass, friction, damping, spring) doubled | full, kd = 0 |
//! | `off_normal` | the approach takes over 15–45° off the object's normal and up to 0.3 m aside of that ray ([`OffNormalHandover`]) | full (the paper's AAM), with face-normal alignment |
//! | `detour` | the approach takes over on the object's normal 1 m farther back, a 0.12 × 0.12 × 1.0 m post 0.15–0.22 m beside its path (in the body's way, beside the camera's line of sight) with room behind it | full (detours on), detour off |
//!
//! ```no_run
//! use tonav::sim::Scenario;
//! use tonav::mission::MissionConfig;
//! use tonav::mission::ablation::{AblationCondition, AblationVariant, run_cell};
//!
//! let scenario = Scenario::from_file("tonav-sim/scenarios/lamp.toml")?;
//! let never = std::sync::atomic::AtomicBool::new(false);
//! let run = run_cell(&scenario, &MissionConfig::default(), AblationCondition::Latency,
//!                    AblationVariant::DelayUncompensated, 4, &never)?;
//! println!("lateral error {:?}", run.report.final_pose_error);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::sync::atomic::AtomicBool;

use tonav_control::NormalAlignment;
use tonav_sim::perturb::{ApproachObstacle, OffNormalHandover, Perturbation, RandomLatencySpikes};
use tonav_sim::{LatencyDistribution, Scenario};

use super::sim::{SimRun, SimRunOptions, run_scenario};
use super::{DelaySetting, MissionConfig, MissionError};

/// A change to the system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AblationVariant {
    /// The full system: `Exact` delay compensation, safety filter on, kd = 0.1 with the
    /// velocity reference.
    Full,
    /// The paper's delay compensation ([`DelaySetting::Transform`]).
    DelayTransform,
    /// No delay compensation ([`DelaySetting::Uncompensated`]).
    DelayUncompensated,
    /// The safety filter off: the approach's twist goes to the base unchanged.
    SafetyOff,
    /// The impedance law without its velocity term (kd = 0, no `qd_ref`): the paper's
    /// position-only baseline.
    PositionOnly,
    /// The approach also aligns the base with the object's face normal
    /// (`[approach.alignment]` with its defaults).
    NormalAligned,
    /// No detour: an obstacle that blocks the approach ends the mission
    /// (`detour.enabled = false`).
    DetourOff,
}

impl AblationVariant {
    /// Every variant.
    pub const ALL: [Self; 7] = [
        Self::Full,
        Self::DelayTransform,
        Self::DelayUncompensated,
        Self::SafetyOff,
        Self::PositionOnly,
        Self::NormalAligned,
        Self::DetourOff,
    ];

    /// The row label.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Full => "full (Exact, safety on, kd = 0.1)",
            Self::DelayTransform => "delay: Transform (paper)",
            Self::DelayUncompensated => "delay: uncompensated",
            Self::SafetyOff => "safety filter off",
            Self::PositionOnly => "impedance kd = 0 (position only)",
            Self::NormalAligned => "with face-normal alignment",
            Self::DetourOff => "detour off",
        }
    }

    /// Applies the variant to `config`.
    pub fn apply(self, config: &mut MissionConfig) {
        match self {
            Self::Full => {}
            Self::DelayTransform => config.filter.delay_mode = DelaySetting::Transform,
            Self::DelayUncompensated => config.filter.delay_mode = DelaySetting::Uncompensated,
            Self::SafetyOff => config.safety.enabled = false,
            Self::PositionOnly => {
                config.manipulation.kd = Some(0.0);
                config.manipulation.velocity_term = false;
            }
            Self::NormalAligned => config.approach.alignment = Some(NormalAlignment::default()),
            Self::DetourOff => config.detour.enabled = false,
        }
    }
}

/// A change to the world (and the approach speed) under which variants are compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AblationCondition {
    /// The scenario files as they are.
    Nominal,
    /// Late, spiky segmentation while the approach turns and drives faster.
    Latency,
    /// A box on the approach path.
    Obstacle,
    /// Faster demonstrations against stiffer objects.
    Contact,
    /// The approach takes over off the object's face normal.
    OffNormal,
    /// A low box on a longer approach path, with room to pass it.
    Detour,
}

impl AblationCondition {
    /// Every condition.
    pub const ALL: [Self; 6] = [
        Self::Nominal,
        Self::Latency,
        Self::Obstacle,
        Self::Contact,
        Self::OffNormal,
        Self::Detour,
    ];

    /// The short name (`--condition NAME`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::Latency => "latency",
            Self::Obstacle => "obstacle",
            Self::Contact => "contact",
            Self::OffNormal => "off_normal",
            Self::Detour => "detour",
        }
    }

    /// The condition named `name`.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// What the condition does, one line.
    #[must_use]
    pub fn description(self) -> &'static str {
        match self {
            Self::Nominal => "the scenario files unchanged",
            Self::Latency => {
                "segmentation latency normal 300 +- 80 ms (>= 150 ms) with three 1 s spikes \
                 of +350 ms in 5-25 s; hand-over 10-20 deg off the target; approach up to 0.45 m/s and 0.8 rad/s (yaw gain 1.2 rad/s)"
            }
            Self::Obstacle => {
                "a 0.12 x 0.12 x 1.0 m post on the approach path (near face >= 0.3 m ahead \
                 of the base at the hand-over, centre up to 5 cm off the path)"
            }
            Self::Contact => {
                "demonstration played 2x faster; object resistance x2 (drawer mass, friction, \
                 damping; switch spring; lid mass, hinge damping)"
            }
            Self::OffNormal => {
                "the approach takes over 15-45 deg off the object's face normal (random side), \
                 shifted up to 0.3 m across that ray, facing the object"
            }
            Self::Detour => {
                "the approach takes over on the object's face normal 1 m farther back; a 0.12 x \
                 0.12 x 1.0 m post 0.15-0.22 m beside its path (in the body's way, beside the \
                 camera's line of sight; near face >= 0.5 m ahead, far face >= 0.9 m before \
                 the ready pose's front)"
            }
        }
    }

    /// The variants this condition separates (the full system first).
    #[must_use]
    pub fn variants(self) -> &'static [AblationVariant] {
        use AblationVariant as V;
        match self {
            Self::Nominal => &V::ALL,
            Self::Latency => &[V::Full, V::DelayTransform, V::DelayUncompensated],
            Self::Obstacle => &[V::Full, V::SafetyOff],
            Self::Contact => &[V::Full, V::PositionOnly],
            Self::OffNormal => &[V::Full, V::NormalAligned],
            Self::Detour => &[V::Full, V::DetourOff],
        }
    }

    /// The scenario perturbation (drawn from the run's seed).
    #[must_use]
    pub fn perturbation(self) -> Perturbation {
        match self {
            Self::Nominal => Perturbation::default(),
            Self::Latency => Perturbation {
                latency: Some(LatencyDistribution::Normal {
                    mean_s: 0.3,
                    std_s: 0.08,
                    min_s: 0.15,
                }),
                latency_spikes: Some(RandomLatencySpikes {
                    count: 3,
                    window_s: [5.0, 25.0],
                    duration_s: 1.0,
                    extra_s: 0.35,
                }),
                handover_heading_error_rad: Some([10f64.to_radians(), 20f64.to_radians()]),
                ..Perturbation::default()
            },
            Self::Obstacle => Perturbation {
                approach_obstacle: Some(ApproachObstacle::default()),
                ..Perturbation::default()
            },
            Self::Contact => Perturbation {
                demo_speed_factor: Some(2.0),
                object_resistance_factor: Some(2.0),
                ..Perturbation::default()
            },
            Self::OffNormal => Perturbation {
                off_normal_handover: Some(OffNormalHandover::default()),
                ..Perturbation::default()
            },
            Self::Detour => Perturbation {
                off_normal_handover: Some(OffNormalHandover {
                    angle_rad: [0.0, 0.0],
                    max_aside_m: 0.0,
                    extra_distance_m: 1.0,
                    ..OffNormalHandover::default()
                }),
                approach_obstacle: Some(ApproachObstacle {
                    clear_of_front_m: 0.5,
                    clear_of_ready_m: 0.9,
                    min_lateral_offset_m: 0.15,
                    max_lateral_offset_m: 0.22,
                    ..ApproachObstacle::default()
                }),
                ..Perturbation::default()
            },
        }
    }

    /// `scenario` with seed `seed` and this condition's perturbation drawn from it.
    ///
    /// # Errors
    /// [`MissionError::Device`] if the perturbed scenario is invalid.
    pub fn perturbed(self, scenario: &Scenario, seed: u64) -> Result<Scenario, MissionError> {
        let mut scenario = scenario.clone();
        scenario.seed = seed;
        self.perturbation()
            .apply(&mut scenario)
            .map_err(|e| MissionError::device("simulator", &e))?;
        Ok(scenario)
    }

    /// The configuration changes of the condition (before the variant's).
    pub fn configure(self, config: &mut MissionConfig) {
        if self == Self::Latency {
            let a = &mut config.approach;
            a.max_forward_m_s = 0.45;
            a.max_yaw_rate_rad_s = 0.8;
            a.yaw_gain_rad_s = 1.2;
        }
    }
}

/// The scenario and configuration of one ablation cell: `scenario` with seed `seed`
/// perturbed by `condition`, `base` changed by the condition and then by `variant`
/// (`tonav sim --perturb` runs one of these with the demonstrator, as a plain run).
///
/// # Errors
/// [`MissionError::Device`] if the perturbed scenario is invalid.
pub fn prepare_cell(
    scenario: &Scenario,
    base: &MissionConfig,
    condition: AblationCondition,
    variant: AblationVariant,
    seed: u64,
) -> Result<(Scenario, MissionConfig), MissionError> {
    let scenario = condition.perturbed(scenario, seed)?;
    let mut config = base.clone();
    condition.configure(&mut config);
    variant.apply(&mut config);
    Ok((scenario, config))
}

/// Runs one ablation cell ([`prepare_cell`]) with seed `seed`. Setting `interrupt`
/// (Ctrl-C) stops the mission at its next tick, as in [`run_scenario`].
///
/// # Errors
/// As [`prepare_cell`] and [`run_scenario`].
pub fn run_cell(
    scenario: &Scenario,
    base: &MissionConfig,
    condition: AblationCondition,
    variant: AblationVariant,
    seed: u64,
    interrupt: &AtomicBool,
) -> Result<SimRun, MissionError> {
    let (scenario, config) = prepare_cell(scenario, base, condition, variant, seed)?;
    let options = SimRunOptions {
        seed: Some(seed),
        record_trace: false,
        plan: None,
        ..SimRunOptions::default()
    };
    run_scenario(&scenario, &config, &options, &mut |_, _| {}, interrupt)
}
